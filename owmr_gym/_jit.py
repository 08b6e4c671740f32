"""numba kernels: the fast path of the plant (issue 6), one room per job.

The ONE sanctioned second implementation of the plant's hot path: the numpy reference
in :mod:`owmr_gym.dynamics` and :mod:`owmr_gym.integrate` restated as scalar code, so
that one robot pays no numpy per-call overhead. It agrees with the reference to 1e-12
(relative) on the full plant (``tests/test_fast.py``, ``tests/test_adaptive.py``); the
numpy code stays the reference and the documentation of the equations. The rooms, each
importing only the ones above it in this list:

- :mod:`owmr_gym._jit_cache`: where the compiled kernels are cached (``CACHE``), the one
  line said while they compile, the njit options (``NJIT_OPTS``), the sources stamp that
  drops caches compiled from other sources (``drop_stale``);
- :mod:`owmr_gym._jit_plant`: the plant's equations, one function each (``_wheel``:
  eq. 3, ``_accel``: eq. 5, ``_accel_compact``: eq. 6-7, ``_forces``: eq. 5 per wheel
  and eq. 9-11, ``_net_torque``: eq. 20), the packed parameters (``pack_params``) and
  the integer codes of :mod:`owmr_gym._spec`;
- :mod:`owmr_gym._jit_dop853`: DOP853's weighted sums (stage inputs, solution, error
  estimate) written out from the tableau, and the step-size factor;
- :mod:`owmr_gym._jit_integrate`: one control period of one robot (RK4 ``_step1``,
  adaptive DOP853 ``_step1_dop853``), ``step_dispatch`` by method code (the envs' fused
  steps call it) and its work space ``scratch``;
- :mod:`owmr_gym._jit_batch`: the entry points :mod:`owmr_gym.backend` calls (one robot,
  a batch with one parameter row for all or one per robot, serial or on numba's
  threads, the plant evaluation), by plant code;
- :mod:`owmr_gym._jit_reference` (beside them, importing only ``_jit_cache``): the
  samples of a sinusoidal reference, the compiled twin of
  ``SinusoidalReference.__call__`` (the envs' reference cache).

This module gathers their names, so ``owmr_gym._jit.X`` keeps meaning what it always
did; new code imports from the room that defines a name. Importing it imports numba
(:mod:`owmr_gym._jit_cache` says how the kernels compile and cache). Nothing here
validates shapes or options (:class:`owmr_gym._spec.PlantSpec` and the dispatch in
:mod:`owmr_gym.backend` do); the kernels check finiteness and report an integer status
(:class:`owmr_gym._spec.Status`) that the caller turns into ``ValueError`` /
``NumericalError``.
"""

from __future__ import annotations

from ._jit_batch import (
    EVAL_BATCH,
    STEP_BATCH,
    STEP_BATCH_PARALLEL,
    STEP_BATCH_ROWS,
    STEP_BATCH_ROWS_PARALLEL,
    STEP_ONE,
    STEP_ONE_DOP853,
    eval_batch,
    eval_batch_compact,
    step_batch,
    step_batch_compact,
    step_batch_parallel,
    step_batch_parallel_compact,
    step_batch_rows,
    step_batch_rows_compact,
    step_batch_rows_parallel,
    step_batch_rows_parallel_compact,
    step_one,
    step_one_compact,
    step_one_dop853,
    step_one_dop853_compact,
)
from ._jit_cache import CACHE, NJIT_OPTS
from ._jit_dop853 import dop853_error, dop853_factor, dop853_solution, dop853_stage_input
from ._jit_integrate import (
    _begin,
    _dispatch,
    _end_forces,
    _step1,
    _step1_dop853,
    _step_dispatch_compact,
    scratch,
    step_dispatch,
)
from ._jit_plant import (
    BAD_ACCEL,
    BAD_FORCE,
    BAD_INPUT,
    BLOWUP,
    COMPACT,
    DEADZONE,
    DOP853,
    FULL,
    MAX_STEPS,
    NO_DIST,
    OK,
    RK4,
    STEP_UNDERFLOW,
    _accel,
    _accel_compact,
    _blown,
    _eval_offsets,
    _finite,
    _forces,
    _net_torque,
    _step_offsets,
    _wheel,
    pack_params,
)

__all__ = [
    "CACHE",
    "NJIT_OPTS",
    "pack_params",
    "scratch",
    "step_dispatch",
    "step_one",
    "step_one_compact",
    "step_one_dop853",
    "step_one_dop853_compact",
    "step_batch",
    "step_batch_compact",
    "step_batch_parallel",
    "step_batch_parallel_compact",
    "step_batch_rows",
    "step_batch_rows_compact",
    "step_batch_rows_parallel",
    "step_batch_rows_parallel_compact",
    "eval_batch",
    "eval_batch_compact",
    "STEP_ONE",
    "STEP_ONE_DOP853",
    "STEP_BATCH",
    "STEP_BATCH_PARALLEL",
    "STEP_BATCH_ROWS",
    "STEP_BATCH_ROWS_PARALLEL",
    "EVAL_BATCH",
    # the rooms' building blocks, used by the other kernel modules and the tests
    "OK", "BAD_INPUT", "BLOWUP", "BAD_ACCEL", "BAD_FORCE", "MAX_STEPS", "STEP_UNDERFLOW",
    "RK4", "DOP853", "FULL", "COMPACT", "NO_DIST", "DEADZONE",
    "_wheel", "_accel", "_accel_compact", "_forces", "_net_torque", "_finite", "_blown",
    "_step_offsets", "_eval_offsets", "_begin", "_end_forces", "_step1", "_step1_dop853",
    "_dispatch", "_step_dispatch_compact", "dop853_stage_input", "dop853_solution",
    "dop853_error", "dop853_factor",
]  # fmt: skip
