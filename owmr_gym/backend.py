"""Backend switch between the numpy reference and the numba fast path.

The public plant functions (:func:`owmr_gym.integrate.control_step`,
:func:`~owmr_gym.integrate.plant_step`, :func:`~owmr_gym.integrate.rk4_step`,
:class:`~owmr_gym.integrate.PlantStepper`, :func:`owmr_gym.dynamics.forward_dynamics`,
:func:`~owmr_gym.dynamics.state_derivative`) take a keyword ``backend=``:

``None`` (default)
    use the module setting (below).
``"auto"``
    the numba kernels of :mod:`owmr_gym._jit` when numba imports and
    ``plant="full"``; the numpy reference otherwise.
``"numpy"``
    always the numpy reference (the documentation of the equations).
``"numba"``
    the kernels, for both plants; ``ImportError`` if numba is missing. The
    compact plant's kernel solves eq. (7) by Cholesky and agrees with the
    reference (LAPACK LU) only to eps * cond(A A^T), about 1e-10 relative
    (cond is 5e4-9e5), which is why ``"auto"`` keeps the compact plant on numpy;
    ask for it explicitly (it is about 50x faster for small batches).

The module setting starts from the environment variable ``OWMR_BACKEND``
(``auto`` if unset), read when this module is first imported, and is changed
with :func:`set_backend`. On the full plant both paths agree to 1e-12
(``tests/test_fast.py``); both validate their inputs the same way (``ValueError``) and raise
:class:`~owmr_gym.checks.NumericalError` on blow-up.

Batches can also run on numba's threads: :func:`set_parallel` or
``OWMR_PARALLEL=1`` (default off), for batches of at least
:func:`get_parallel_min_batch` robots (``OWMR_PARALLEL_MIN_BATCH``, default
:data:`PARALLEL_MIN_BATCH`; :func:`use_threads` says whether a batch does).

numba is a dependency, but it is imported, and the kernels compiled (or loaded from the
on-disk cache, see :mod:`owmr_gym._jit_cache`), only on the first fast call, so
``import owmr_gym`` stays cheap and ``OWMR_BACKEND=numpy`` never imports it.

This module is the layer between the two implementations: it imports
:mod:`owmr_gym._spec` (options, codes, messages) and, lazily, :mod:`owmr_gym._jit`; the
numpy reference modules import it to dispatch, never the other way round. It calls the
kernels (the entry points of :mod:`owmr_gym._jit_batch`, gathered in :mod:`owmr_gym._jit`:
``step_one`` (RK4, one robot), ``step_one_dop853`` (DOP853, one robot), ``step_batch`` /
``step_batch_parallel`` (either, by a method code; one parameter row for all robots, or
one per robot for :func:`step_rows`), ``eval_batch``) and turns their status codes into
the reference's exceptions.
"""

from __future__ import annotations

import math
import os
from typing import NamedTuple

import numpy as np

from ._spec import (
    BLOWUP_MESSAGE,
    Disturbance,
    Method,
    Plant,
    PlantSpec,
    Status,
    broadcast_batch,
    check_state,
    check_torque,
    eval_row_offsets,
    max_steps_message,
    nonfinite_message,
    step_row_offsets,
    underflow_message,
)
from .checks import NumericalError, check_choice

__all__ = [
    "BACKENDS",
    "get_backend",
    "set_backend",
    "PARALLEL_MIN_BATCH",
    "get_parallel",
    "get_parallel_min_batch",
    "set_parallel",
    "use_threads",
    "resolve",
    "numba_available",
    "KernelArgs",
    "kernel_args",
    "pack_rows",
    "step_rows",
]

BACKENDS = ("auto", "numpy", "numba")

_setting: str = os.environ.get("OWMR_BACKEND", "auto").strip().lower() or "auto"
_parallel: bool = os.environ.get("OWMR_PARALLEL", "0").strip().lower() in ("1", "true", "yes", "on")
#: the default of the parallel threshold: batches below it stay serial (on two shared
#: cores threads cost more than they save below it); ``OWMR_PARALLEL_MIN_BATCH`` or
#: ``set_parallel(..., min_batch=)`` change it
PARALLEL_MIN_BATCH = 256


def _check_min_batch(value: object, what: str) -> int:
    """``value`` as the parallel threshold: an integer >= 1, else a ValueError naming
    ``what`` (the setter's keyword or the environment variable) and what is allowed."""
    v = value
    if isinstance(v, str) and what.startswith("OWMR_"):  # an environment variable's text
        try:
            v = int(v.strip())
        except ValueError:
            v = None
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
        raise ValueError(
            f"{what} must be an integer >= 1 (the smallest batch of robots that runs on "
            f"numba's threads; default {PARALLEL_MIN_BATCH}), got {value!r}"
        )
    return int(v)


_min_batch: int = _check_min_batch(
    os.environ.get("OWMR_PARALLEL_MIN_BATCH", str(PARALLEL_MIN_BATCH)), "OWMR_PARALLEL_MIN_BATCH"
)
_jit = None  # the loaded owmr_gym._jit module, once imported
_jit_failed: BaseException | None = None


def set_backend(name: str) -> None:
    """Set the module-wide default backend: ``"auto"``, ``"numpy"`` or ``"numba"``."""
    global _setting
    check_choice(name, "backend", BACKENDS)
    if name == "numba":
        _load(required=True)
    _setting = name


def set_parallel(enabled: bool, min_batch: int | None = None) -> None:
    """Run batches of >= ``min_batch`` robots on numba's threads (default off, or
    ``OWMR_PARALLEL=1``): plant_step's batches and the vector env's fused step.

    ``min_batch`` (None: keep the current one, ``OWMR_PARALLEL_MIN_BATCH`` or
    :data:`PARALLEL_MIN_BATCH` = 256): the smallest batch that uses the threads, an
    integer >= 1; lower it (e.g. 64) to put an SB3 vector env of that many robots on
    the threads. Off by default: on a small shared machine the RL learner needs the
    other cores, and on a loaded machine a thread that waits for a core stalls the
    whole step. With numba's OpenMP layer (the default where libgomp is present) the
    idle threads spin between steps: at 64 robots on two loaded cores a step measured
    5-15 ms against 0.24 ms serial; ``OMP_WAIT_POLICY=passive`` (set before the process
    starts) or ``NUMBA_THREADING_LAYER=workqueue`` avoid that. Results are identical
    either way (robots are independent); the thread count is numba's
    (``NUMBA_NUM_THREADS``, numba.set_num_threads)."""
    global _parallel, _min_batch
    if not isinstance(enabled, bool):
        raise ValueError(f"set_parallel expects True or False, got {enabled!r}")
    if min_batch is not None:
        _min_batch = _check_min_batch(min_batch, "min_batch")
    _parallel = enabled


def get_parallel() -> bool:
    """Whether batches run on numba's threads (see :func:`set_parallel`)."""
    return _parallel


def get_parallel_min_batch() -> int:
    """The smallest batch that runs on numba's threads when they are on (see
    :func:`set_parallel`)."""
    return _min_batch


def use_threads(batch: int) -> bool:
    """Whether a batch of ``batch`` robots runs on numba's threads: the one rule, used by
    plant_step's batches and the envs' fused steps."""
    return _parallel and batch >= _min_batch


def get_backend() -> str:
    """The module-wide default backend (``OWMR_BACKEND`` or the last :func:`set_backend`)."""
    return _setting


def numba_available() -> bool:
    """True if the numba kernels import (this imports numba)."""
    return _load(required=False) is not None


def _load(required: bool):
    global _jit, _jit_failed
    if _jit is None and _jit_failed is None:
        try:
            from . import _jit as mod
        except ImportError as exc:  # numba missing or broken
            _jit_failed = exc
        else:
            _jit = mod
    if _jit is None and required:
        raise ImportError(
            "backend 'numba' needs numba (a dependency of owmr-gym: pip install numba); "
            f"importing it failed: {_jit_failed}"
        )
    return _jit


def resolve(backend: str | None, plant: str) -> str:
    """The backend that runs: ``"numba"`` or ``"numpy"`` for ``backend`` and ``plant``."""
    b = _setting if backend is None else backend
    if b not in BACKENDS:
        where = "OWMR_BACKEND" if backend is None else "backend"
        raise ValueError(f"unknown {where} {b!r}; allowed: {', '.join(map(repr, BACKENDS))}")
    if b == "numpy" or (plant != "full" and b == "auto"):
        return "numpy"
    return "numba" if _load(required=(b == "numba")) is not None else "numpy"


_PRM_KEY = "_owmr_jit_prm"
_F64 = np.dtype(np.float64)


def _params(p) -> np.ndarray:
    """Packed parameter vector, cached on the (frozen) RobotParams instance
    the way functools.cached_property caches (in its __dict__)."""
    prm = p.__dict__.get(_PRM_KEY)
    if prm is None:
        prm = _jit.pack_params(p)
        p.__dict__[_PRM_KEY] = prm
    return prm


def _as_float(x):
    """x as a float64 ndarray without a copy when it already is one."""
    if type(x) is np.ndarray and x.dtype == np.float64:
        return x
    return None


def _prepare(s, tau, p, name_s="state", name_tau="tau"):
    """(s2d, tau2d, lead) C-contiguous (B, S), (B, 2n) arrays and the batch shape.

    Shapes are checked here; finiteness is checked by the kernels (cheaply).
    Anything that is not already a float64 ndarray goes through the reference
    validation (owmr_gym.checks.as_array)."""
    S, nu = p.state_dim, 2 * p.n
    s_ = _as_float(s)
    if s_ is None or s_.ndim == 0 or s_.shape[-1] != S:
        s_ = check_state(s, p, name_s)
    t_ = _as_float(tau)
    if t_ is None or t_.ndim == 0 or t_.shape[-1] != nu:
        t_ = check_torque(tau, p, name_tau)
    s_, t_ = broadcast_batch(s_, t_)
    lead = s_.shape[:-1]
    return np.ascontiguousarray(s_), np.ascontiguousarray(t_), lead


def _raise_bad_input(s, tau, p, name_s="state", name_tau="tau"):
    check_state(s, p, name_s)
    check_torque(tau, p, name_tau)
    raise ValueError(f"{name_s} and {name_tau} must be finite (no NaN or inf)")


def raise_status(st, s, tau, p, name_s="state", name_tau="tau", spec=None):
    """Raise the error of kernel status ``st`` (:class:`~owmr_gym._spec.Status`); ``spec``
    the PlantSpec of a "dop853" call (for its step-count / step-size messages)."""
    if st == Status.BAD_INPUT:
        _raise_bad_input(s, tau, p, name_s, name_tau)
    if st == Status.BLOWUP:
        raise NumericalError(BLOWUP_MESSAGE)
    if st == Status.MAX_STEPS:
        raise NumericalError(max_steps_message(spec.max_steps, spec.dt, spec.rtol, spec.atol))
    if st == Status.STEP_UNDERFLOW:
        raise NumericalError(underflow_message(spec.dt, spec.rtol, spec.atol))
    raise NumericalError(
        nonfinite_message("xi_ddot" if st == Status.BAD_ACCEL else "interactive force f")
    )


class KernelArgs(NamedTuple):
    """The plant kernel's fixed arguments for one robot model and one :class:`PlantSpec`
    (what :func:`owmr_gym._jit.step_dispatch` takes besides the state and the torque):

    prm: (7 + 5n,) float64, the packed RobotParams (:func:`owmr_gym._jit.pack_params`)
    fpar: (4,) float64, (h, dt, rtol, atol) [s, s, -, state units]
    ipar: (5,) int64, (substeps, disturbance code, plant code, method code, max_steps)
    """

    prm: np.ndarray
    fpar: np.ndarray
    ipar: np.ndarray


def kernel_args(p, spec: PlantSpec) -> KernelArgs:
    """:class:`KernelArgs` of robot ``p`` under ``spec`` (loads the kernels)."""
    _load(required=True)
    pc, dc, mc = spec.codes
    fpar = np.array([spec.h, spec.dt, spec.rtol, spec.atol], dtype=np.float64)
    ipar = np.array([spec.substeps, dc, pc, mc, spec.max_steps], dtype=np.int64)
    return KernelArgs(_params(p), fpar, ipar)


def step(s, tau, p, spec: PlantSpec, forces: bool, *, name_tau: str = "tau"):
    """Fast control period: (state, work, f, f_cs, zeta_dot, tau_d) with batch shape.

    ``spec`` is validated already (a PlantSpec); shapes and finiteness of s and tau are
    checked here (``ValueError``) and ``NumericalError`` raised on blow-up, like the
    reference. ``forces`` False leaves f, f_cs, zeta_dot as None."""
    prm = p.__dict__.get(_PRM_KEY)
    if prm is None:
        prm = _params(p)
    n = p.n
    S = 2 * n + 6
    pc, dist, mc = spec.codes
    h, substeps, dt = spec.h, spec.substeps, spec.dt
    rtol, atol, max_steps = spec.rtol, spec.atol, spec.max_steps
    if one_robot(s, tau, S, 2 * n):  # the common case of an env: no reshaping at all
        s2, t2 = s, tau
    else:
        s2, t2, lead = _prepare(s, tau, p, "state", name_tau)
    if s2.ndim == 1:
        out, st = step_one(s2, t2, prm, h, substeps, dist, forces, pc, mc, dt, rtol, atol,
                            max_steps)  # fmt: skip
        if st:
            raise_status(st, s, tau, p, "state", name_tau, spec)
    else:
        B = math.prod(lead)
        width = step_row_offsets(n)[-1]
        out = np.empty((B, width))
        cnt = np.zeros((B, 2), dtype=np.int64)
        args = (
            s2.reshape(B, S), t2.reshape(B, 2 * n), prm, h, substeps, dist, forces, mc, dt,
            rtol, atol, max_steps, out, cnt,
        )  # fmt: skip
        st = _batch(pc, B, args)
        if st:
            raise_status(st, s, tau, p, "state", name_tau, spec)
        out = out.reshape((*lead, width))
    return split_step(out, n, forces)


def pack_rows(params) -> np.ndarray:
    """The packed parameters of robots ``params`` (a sequence of B RobotParams with one n),
    one row each: (B, 7 + 5n) float64, C-contiguous (loads the kernels)."""
    _load(required=True)
    return np.ascontiguousarray(np.stack([_params(q) for q in params]), dtype=np.float64)


def step_rows(s, tau, prm, p, spec: PlantSpec, forces: bool):
    """:func:`step` with one parameter row per robot: s (B, 2n+6), tau (B, 2n), prm
    (B, 7 + 5n) from :func:`pack_rows`, robot b stepping with prm[b]; each robot's numbers
    are those of :func:`step` with its own RobotParams (the same compiled plant step).
    ``p`` (any of the robots; its n) names the shapes in error messages."""
    n = p.n
    S = 2 * n + 6
    s2, t2, lead = _prepare(s, tau, p, "state", "tau")
    if len(lead) != 1 or prm.ndim != 2 or prm.shape[0] != lead[0]:
        raise ValueError(
            f"per-robot parameters need s (B, {S}), tau (B, {2 * n}) and B parameter rows; "
            f"got batch shape {lead} and parameters of shape {prm.shape}"
        )
    B = lead[0]
    pc, dist, mc = spec.codes
    out = np.empty((B, step_row_offsets(n)[-1]))
    cnt = np.zeros((B, 2), dtype=np.int64)
    args = (
        s2, t2, prm, spec.h, spec.substeps, dist, forces, mc, spec.dt, spec.rtol, spec.atol,
        spec.max_steps, out, cnt,
    )  # fmt: skip
    st = _batch(pc, B, args)
    if st:
        raise_status(st, s, tau, p, "state", "tau", spec)
    return split_step(out, n, forces)


def _batch(pc: int, B: int, args: tuple) -> int:
    """Run the batch kernel of plant code ``pc`` on ``args`` (s, tau, prm (one row or B
    rows), ..., out, cnt) for B robots, on numba's threads if enabled and B is large;
    the status of the first failing robot (0 if none)."""
    if use_threads(B):
        status = np.zeros(B, dtype=np.int64)
        _jit.STEP_BATCH_PARALLEL[pc](*args, status)
        bad = np.flatnonzero(status)
        return int(status[bad[0]]) if bad.size else 0
    return _jit.STEP_BATCH[pc](*args)[0]


def step_one(s, tau, prm, h, substeps, dist, forces, pc, mc, dt, rtol, atol, max_steps):
    """One robot's control period by plant code ``pc`` and method code ``mc``: (out row,
    status). Two kernels per plant, not one with a method argument: RK4's is the lighter
    call (_jit.step_one)."""
    if mc == Method.RK4:
        return _jit.STEP_ONE[pc](s, tau, prm, h, substeps, dist, forces)
    out, st, _cnt = _jit.STEP_ONE_DOP853[pc](s, tau, prm, dt, h, rtol, atol, max_steps, dist,
                                             forces)  # fmt: skip
    return out, st


def one_robot(s: object, tau: object, S: int, nu: int) -> bool:
    """True for one robot given as 1-D float64 arrays of the right sizes (any strides):
    the kernel can take them as they are (finiteness is checked inside it)."""
    return (
        type(s) is np.ndarray
        and type(tau) is np.ndarray
        and s.ndim == 1
        and tau.ndim == 1
        and s.dtype == _F64
        and tau.dtype == _F64
        and s.shape[0] == S
        and tau.shape[0] == nu
    )


_STEP_OFFSETS: dict[int, tuple[int, ...]] = {}  # step_row_offsets(n) by n (a per-call cost)


def split_step(out, n, forces):
    """(state, work, f, f_cs, zeta_dot, tau_d) views of step output rows (..., width)
    (layout: :func:`owmr_gym._spec.step_row_offsets`); f, f_cs, zeta_dot None
    unless ``forces``."""
    offs = _STEP_OFFSETS.get(n)
    if offs is None:
        offs = _STEP_OFFSETS[n] = step_row_offsets(n)
    o_f, o_fcs, o_zd, o_td, o_w, _ = offs
    state = out[..., :o_f]
    work = out[..., o_w]
    tau_d = out[..., o_td:o_w]
    if not forces:
        return state, work, None, None, None, tau_d
    return state, work, out[..., o_f:o_fcs], out[..., o_fcs:o_zd], out[..., o_zd:o_td], tau_d


def evaluate(s, tau, p, disturbance, forces, plant="full"):
    """Fast plant evaluation: (ds, zeta_ddot, f, f_c, f_cs, f_cm, tau_d) with batch shape
    (forces False: only ds and tau_d, the rest None)."""
    s2, t2, lead = _prepare(s, tau, p)
    prm = p.__dict__.get(_PRM_KEY)
    if prm is None:
        prm = _params(p)
    n = p.n
    S = 2 * n + 6
    B = math.prod(lead)
    o_zdd, o_f, o_fc, o_fcs, o_fcm, o_td, width = eval_row_offsets(n)
    out = np.empty((B, width))
    st, _row = _jit.EVAL_BATCH[Plant.code(plant)](
        s2.reshape(B, S), t2.reshape(B, 2 * n), prm, Disturbance.code(disturbance), forces, out
    )
    if st:
        raise_status(st, s, tau, p)
    out = out.reshape((*lead, width))
    ds, tau_d = out[..., :S], out[..., o_td:]
    if not forces:
        return ds, None, None, None, None, None, tau_d
    return (
        ds, out[..., o_zdd:o_f], out[..., o_f:o_fc], out[..., o_fc:o_fcs],
        out[..., o_fcs:o_fcm], out[..., o_fcm:o_td], tau_d,
    )  # fmt: skip
