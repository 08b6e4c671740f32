"""numba entry points of the plant (issue 6), called by :mod:`owmr_gym.backend`: one robot
or a batch, one control period or one plant evaluation, each once per plant (full,
compact; the tuples at the end index them by :class:`~owmr_gym._spec.Plant` code).

The integrators (:mod:`owmr_gym._jit_integrate`) and the plant evaluations
(:mod:`owmr_gym._jit_plant`) are inlined here, so each entry point compiles only its own
plant. The batch loops are one template each (:func:`_batch`, :func:`_robot`) over the
plant's one-robot step (``step_dispatch`` or its compact twin) and over the parameters:
``prm`` is either one packed row (7 + 5n,) for every robot, or one row per robot
(B, 7 + 5n) (``randomize``, issue 14), robot b stepping with row b; both are read as
rows (R, 7 + 5n), robot b with row b % R (R = 1 or B, which the backend checks), so
robot b's numbers are those of a one-robot call with its own row (the same compiled
plant step on a C-contiguous row). ``step_batch_rows*`` are therefore the ``step_batch*``
entry points themselves.

Batch layouts: s0 (B, 2n + 6), tau (B, 2n), out (B, width) step output rows
(:func:`owmr_gym._spec.step_row_offsets`) or evaluation rows
(:func:`~owmr_gym._spec.eval_row_offsets`), cnt (B, 2) int64 accepted / rejected steps
(DOP853). The serial loops return (status, row) of the first failing robot (OK, -1 if
none; rows after it are not computed); the parallel ones (prange) compute every robot
and write its status into ``status`` (B,).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ._jit_cache import NJIT_OPTS
from ._jit_integrate import (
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
    COMPACT,
    FULL,
    OK,
    _accel,
    _accel_compact,
    _eval_offsets,
    _finite,
    _forces,
    _net_torque,
)

__all__ = [
    "step_one", "step_one_compact", "step_one_dop853", "step_one_dop853_compact",
    "step_batch", "step_batch_compact", "step_batch_parallel", "step_batch_parallel_compact",
    "step_batch_rows", "step_batch_rows_compact", "step_batch_rows_parallel",
    "step_batch_rows_parallel_compact", "eval_batch", "eval_batch_compact", "STEP_ONE",
    "STEP_ONE_DOP853", "STEP_BATCH", "STEP_BATCH_PARALLEL", "STEP_BATCH_ROWS",
    "STEP_BATCH_ROWS_PARALLEL", "EVAL_BATCH",
]  # fmt: skip

_opts = NJIT_OPTS


# --------------------------------------------------------------------------- #
# One robot
# --------------------------------------------------------------------------- #
@njit(inline="always", **_opts)
def _one_rk4(plant, deriv, s0, tau, prm, h, substeps, dist, forces):
    S = s0.shape[0]
    out, sc, wk, cw, _cnt = scratch(S, (S - 6) // 2)
    return out, _step1(s0, tau, prm, h, substeps, dist, forces, plant, deriv, out, sc, wk, cw)


@njit(inline="always", **_opts)
def _one_dop853(plant, deriv, s0, tau, prm, dt, h0, rtol, atol, max_steps, dist, forces):
    S = s0.shape[0]
    out, sc, wk, cw, cnt = scratch(S, (S - 6) // 2)
    st = _step1_dop853(s0, tau, prm, dt, h0, rtol, atol, max_steps, dist, forces, plant, deriv,
                       out, sc, wk, cw, cnt)  # fmt: skip
    return out, st, cnt


@njit(**_opts)
def step_one(s0, tau, prm, h, substeps, dist, forces):
    """One robot by RK4 on the full plant: returns (out row, status); see _step1.
    (Kept to the RK4 arguments: numba's dispatch cost grows with the argument count and
    this is the single-env hot path; :func:`step_one_dop853` is the adaptive twin.)"""
    return _one_rk4(FULL, _accel, s0, tau, prm, h, substeps, dist, forces)


@njit(**_opts)
def step_one_compact(s0, tau, prm, h, substeps, dist, forces):
    """:func:`step_one` on the compact plant."""
    return _one_rk4(COMPACT, _accel_compact, s0, tau, prm, h, substeps, dist, forces)


@njit(**_opts)
def step_one_dop853(s0, tau, prm, dt, h0, rtol, atol, max_steps, dist, forces):
    """One robot by DOP853 on the full plant: returns (out row, status, cnt (2,)
    accepted/rejected steps); see _step1_dop853."""
    return _one_dop853(FULL, _accel, s0, tau, prm, dt, h0, rtol, atol, max_steps, dist, forces)


@njit(**_opts)
def step_one_dop853_compact(s0, tau, prm, dt, h0, rtol, atol, max_steps, dist, forces):
    """:func:`step_one_dop853` on the compact plant."""
    return _one_dop853(COMPACT, _accel_compact, s0, tau, prm, dt, h0, rtol, atol, max_steps,
                       dist, forces)  # fmt: skip


# --------------------------------------------------------------------------- #
# Batches: one template over the plant's one-robot step and the parameter rows
# --------------------------------------------------------------------------- #
@njit(inline="always", **_opts)
def _rows(prm):
    """The parameters as rows (R, P): one row (P,) as (1, P), rows (B, P) as they are."""
    return prm.reshape((-1, prm.shape[-1]))


@njit(inline="always", **_opts)
def _batch(one, s0, tau, prm, h, substeps, dist, forces, method, dt, rtol, atol, max_steps, out,
           cnt):  # fmt: skip
    """B robots through ``one`` (step_dispatch or its compact twin), in order, robot b with
    parameter row b % R (module docstring)."""
    B, S = s0.shape
    rows = _rows(prm)
    R = rows.shape[0]
    _row, sc, wk, cw, _cnt = scratch(S, (S - 6) // 2)
    for b in range(B):
        st = one(
            s0[b], tau[b], rows[b % R], h, substeps, dist, forces, method, dt, rtol, atol,
            max_steps, out[b], sc, wk, cw, cnt[b],
        )  # fmt: skip
        if st != OK:
            return st, b
    return OK, -1


@njit(inline="always", **_opts)
def _robot(one, b, s0, tau, rows, h, substeps, dist, forces, method, dt, rtol, atol, max_steps,
           out, cnt):  # fmt: skip
    """Robot b through ``one`` with a work space of its own (the body of the parallel
    loops, one thread per robot); its status."""
    S = s0.shape[1]
    _row, sc, wk, cw, _cnt = scratch(S, (S - 6) // 2)
    return one(
        s0[b], tau[b], rows[b % rows.shape[0]], h, substeps, dist, forces, method, dt, rtol,
        atol, max_steps, out[b], sc, wk, cw, cnt[b],
    )  # fmt: skip


@njit(**_opts)
def step_batch(s0, tau, prm, h, substeps, dist, forces, method, dt, rtol, atol, max_steps, out,
               cnt):  # fmt: skip
    """B robots on the full plant, prm one row for all or one row per robot (module
    docstring). Returns (status, row) of the first failing robot (status OK, row -1 if
    none); rows after a failure are not computed."""
    return _batch(step_dispatch, s0, tau, prm, h, substeps, dist, forces, method, dt, rtol,
                  atol, max_steps, out, cnt)  # fmt: skip


@njit(**_opts)
def step_batch_compact(s0, tau, prm, h, substeps, dist, forces, method, dt, rtol, atol,
                       max_steps, out, cnt):  # fmt: skip
    """:func:`step_batch` on the compact plant."""
    return _batch(_step_dispatch_compact, s0, tau, prm, h, substeps, dist, forces, method, dt,
                  rtol, atol, max_steps, out, cnt)  # fmt: skip


@njit(parallel=True, **_opts)
def step_batch_parallel(s0, tau, prm, h, substeps, dist, forces, method, dt, rtol, atol,
                        max_steps, out, cnt, status):  # fmt: skip
    """step_batch over numba threads (prange); every robot is computed and its
    status written to ``status`` (B,). The result of each robot is the same as
    in step_batch (the robots are independent)."""
    rows = _rows(prm)
    for b in prange(s0.shape[0]):
        status[b] = _robot(step_dispatch, b, s0, tau, rows, h, substeps, dist, forces, method,
                           dt, rtol, atol, max_steps, out, cnt)  # fmt: skip


@njit(parallel=True, **_opts)
def step_batch_parallel_compact(s0, tau, prm, h, substeps, dist, forces, method, dt, rtol,
                                atol, max_steps, out, cnt, status):  # fmt: skip
    """:func:`step_batch_parallel` on the compact plant."""
    rows = _rows(prm)
    for b in prange(s0.shape[0]):
        status[b] = _robot(_step_dispatch_compact, b, s0, tau, rows, h, substeps, dist, forces,
                           method, dt, rtol, atol, max_steps, out, cnt)  # fmt: skip


#: with per-robot parameters prm (B, 7 + 5n): the same entry points (module docstring)
step_batch_rows, step_batch_rows_compact = step_batch, step_batch_compact
step_batch_rows_parallel = step_batch_parallel
step_batch_rows_parallel_compact = step_batch_parallel_compact


# --------------------------------------------------------------------------- #
# Plant evaluation
# --------------------------------------------------------------------------- #
@njit(inline="always", **_opts)
def _eval(s, tau, prm, dist, want_forces, plant, deriv, out):
    B, S = s.shape
    n = (S - 6) // 2
    m = 3 + 2 * n
    _r, _sc, wk, cw, _cnt = scratch(S, n)
    u = np.empty(2 * n)
    o_zdd, o_f, o_fc, o_fcs, o_fcm, o_td, _w = _eval_offsets(n)
    for b in range(B):
        sb_ = s[b]
        row = out[b]
        if not (_finite(sb_) and _finite(tau[b])):
            return BAD_INPUT, b
        _net_torque(tau[b], prm, n, dist, u, row[o_td : o_td + 2 * n])
        ds = row[:S]
        deriv(sb_, u, prm, n, ds, wk, cw)
        if not (math.isfinite(ds[m]) and math.isfinite(ds[m + 1]) and math.isfinite(ds[m + 2])):
            return BAD_ACCEL, b
        if want_forces:
            ok = _forces(
                sb_, u, prm, n, ds, wk, row[o_f : o_f + 3 * n], row[o_fcs : o_fcs + 3 * n],
                row[o_fc : o_fc + 3 * n], row[o_zdd : o_zdd + 2 * n],
                row[o_fcm : o_fcm + 3 * n], plant,
            )  # fmt: skip
            if not ok:
                return BAD_FORCE, b
    return OK, -1


@njit(**_opts)
def eval_batch(s, tau, prm, dist, want_forces, out):
    """Plant evaluation of B robots at (s, tau) on the full plant
    (dynamics.forward_dynamics).

    out (B, width) row layout (:func:`owmr_gym._spec.eval_row_offsets`): ds (S) |
    zeta'' (2n) | f (3n) | f_c (3n) | f_cs (3n) | f_cm (3n) | tau_d (2n); with
    ``want_forces`` False only ds and tau_d are filled.
    Returns (status, row) as step_batch.
    """
    return _eval(s, tau, prm, dist, want_forces, FULL, _accel, out)


@njit(**_opts)
def eval_batch_compact(s, tau, prm, dist, want_forces, out):
    """:func:`eval_batch` on the compact plant."""
    return _eval(s, tau, prm, dist, want_forces, COMPACT, _accel_compact, out)


#: the entry points by Plant code (owmr_gym._spec.Plant: 0 full, 1 compact)
STEP_ONE = (step_one, step_one_compact)
STEP_ONE_DOP853 = (step_one_dop853, step_one_dop853_compact)
STEP_BATCH = (step_batch, step_batch_compact)
STEP_BATCH_PARALLEL = (step_batch_parallel, step_batch_parallel_compact)
STEP_BATCH_ROWS = STEP_BATCH  # prm (B, 7 + 5n): the same entry points
STEP_BATCH_ROWS_PARALLEL = STEP_BATCH_PARALLEL
EVAL_BATCH = (eval_batch, eval_batch_compact)
