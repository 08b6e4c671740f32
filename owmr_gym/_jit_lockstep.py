"""numba kernels: one DOP853 control period of many robots side by side (issue 10).

:func:`step_rows` is :func:`owmr_gym._jit_integrate.step_dispatch` for a batch: the same
results bit for bit, row by row. A robot's period is a chain of 13 dependent plant
evaluations, so one robot at a time leaves most of the core idle; here the robots of a
block (:data:`~owmr_gym._jit_dop853.LANES`) advance together, stage by stage, in the
structure-of-arrays layout of :mod:`owmr_gym._jit_dop853`: the libm calls (cos/sin of
theta and the steering angles) run in one loop, then eq. (5)'s arithmetic in another
that the compiler vectorises over the robots (:func:`accel_block`), then DOP853's
weighted sums (:mod:`owmr_gym._jit_dop853`'s block sums, vectorised too).

It relies on what every env period shows: the first trial step is the whole period
(``substeps`` 1) and is accepted. Each robot's result is checked exactly as the scalar
kernel checks it; a robot whose first stage is not finite, whose error estimate rejects
the step (or is NaN), or that fails at the end runs the scalar kernel from its start
state, which gives the same bits and the same status as it always did. Robots of other
wheel counts than :data:`NW`, RK4, or a first step shorter than the period take the
scalar kernel throughout.

The plant's arithmetic per robot is the scalar kernel's own
(:func:`._jit_plant._wheel_at`, :func:`._jit_plant._add_wheel`,
:func:`._jit_plant._xi_ddot`), in the same order, and vectorised lanes round as scalars
do (no fast-math, no contraction): eq. (5) has no second copy here. DOP853's sums for a
block are loops over the same tableau with the same terms in the same order as the
scalar ones (and the error norm's few lines are written for the block again);
tests/test_lockstep.py holds both to the same bits.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._jit_cache import NJIT_OPTS
from ._jit_dop853 import LANES, SLOPES, error_block, solution_block, stage_input_block
from ._jit_integrate import _begin, _end_forces, scratch, step_dispatch
from ._jit_plant import (
    BAD_INPUT,
    BLOWUP,
    DOP853,
    FULL,
    _add_wheel,
    _blown,
    _step_offsets,
    _wheel_at,
    _xi_ddot,
)
from ._spec import LAST_STRETCH, MIN_STEP_FRACTION

__all__ = ["NW", "accel_block", "block_scratch", "lockstep_ok", "step_rows"]

NW = 3  #: the wheel count of the side-by-side kernels (the paper's robot; others: scalar)
_P, _Q = LANES, SLOPES
_S = 2 * NW + 6  #: the state size at NW wheels
_M = 3 + 2 * NW  #: the offset of xi' in the state
_TR = 6 * NW  #: WK's rows of cos/sin theta (after 6 per wheel)
_opts = NJIT_OPTS


@njit(inline="always", **_opts)
def _block_wheel(i, l, y, u, K, WK, acc, ct, st, xd, yd, td, ca, sa, ir, id_, D, Dr, Dd,
                 r, d, I_wb, I_bw):  # fmt: skip
    """Wheel i of robot l in :func:`accel_block`: its zeta' into K (the slope's view), its cb, sb,
    a_phi, a_eta into WK (ce, se are there already); returns acc with its terms added."""
    o = 6 * i * _P + l
    cb, sb, phi_d, eta_d, a_phi, a_eta, p0, p1, p2, b0, b1, b2, _ce, _se = _wheel_at(
        WK[o + 4 * _P], WK[o + 5 * _P], ca, sa, ct, st, xd, yd, td, ir, id_, D, Dr, Dd, r, d,
        False,
    )  # fmt: skip
    K[(3 + 2 * i) * _Q * _P + l] = phi_d
    K[(4 + 2 * i) * _Q * _P + l] = eta_d
    WK[o] = cb
    WK[o + _P] = sb
    WK[o + 2 * _P] = a_phi
    WK[o + 3 * _P] = a_eta
    return _add_wheel(acc, p0, p1, p2, b0, b1, b2, a_phi, a_eta, u[2 * i * _P + l],
                      u[(2 * i + 1) * _P + l], I_wb, I_bw)  # fmt: skip


@njit(**_opts)
def accel_block(y, u, K, WK, nb, prm):
    """Eq. (5) of the full plant for robots 0..nb-1 (nb <= LANES) side by side, NW wheels:
    :func:`._jit_plant._accel` per robot, the same bits.

    y (S LANES,) the states (component k of robot l at [k LANES + l]), u (2n LANES,) the
    net torques; writes one slope: K = the view K_all[q LANES:] of the slopes (S SLOPES
    LANES,) (ds_k at K_all[(k SLOPES + q) LANES + l]; a view, so that every index is a
    constant offset plus l and the loop vectorises) and WK ((6n + 2) LANES,): per wheel
    i rows 6i..6i+5 = cos b, sin b, a_phi, a_eta, cos eta, sin eta (what ``_accel``
    leaves in wk[i, :6]), rows 6n, 6n + 1 cos / sin theta."""
    for l in range(nb):  # the libm calls first, in loops of their own
        th = y[2 * _P + l]
        WK[_TR * _P + l] = math.cos(th)
        WK[(_TR + 1) * _P + l] = math.sin(th)
    for i in range(NW):
        for l in range(nb):
            eta = y[(4 + 2 * i) * _P + l]
            WK[(6 * i + 4) * _P + l] = math.cos(eta)
            WK[(6 * i + 5) * _P + l] = math.sin(eta)
    r, d, D = prm[0], prm[1], prm[2]
    I_wb, I_bw, m0, I0 = prm[5], prm[6], prm[3], prm[4]
    ir = 1.0 / r  # as _accel: reciprocals
    id_ = 1.0 / d
    Dr = D / r
    Dd = D / d
    ca0, ca1, ca2 = prm[7 + 3 * NW], prm[8 + 3 * NW], prm[9 + 3 * NW]
    sa0, sa1, sa2 = prm[7 + 4 * NW], prm[8 + 4 * NW], prm[9 + 4 * NW]
    for l in range(nb):  # the arithmetic: no call, constant offsets (vectorised)
        ct = WK[_TR * _P + l]
        st = WK[(_TR + 1) * _P + l]
        xd = y[_M * _P + l]
        yd = y[(_M + 1) * _P + l]
        td = y[(_M + 2) * _P + l]
        acc = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        acc = _block_wheel(0, l, y, u, K, WK, acc, ct, st, xd, yd, td, ca0, sa0, ir, id_,
                           D, Dr, Dd, r, d, I_wb, I_bw)  # fmt: skip
        acc = _block_wheel(1, l, y, u, K, WK, acc, ct, st, xd, yd, td, ca1, sa1, ir, id_,
                           D, Dr, Dd, r, d, I_wb, I_bw)  # fmt: skip
        acc = _block_wheel(2, l, y, u, K, WK, acc, ct, st, xd, yd, td, ca2, sa2, ir, id_,
                           D, Dr, Dd, r, d, I_wb, I_bw)  # fmt: skip
        xdd, ydd, tdd = _xi_ddot(acc, m0, I0)
        K[l] = xd
        K[_Q * _P + l] = yd
        K[2 * _Q * _P + l] = td
        K[_M * _Q * _P + l] = xdd
        K[(_M + 1) * _Q * _P + l] = ydd
        K[(_M + 2) * _Q * _P + l] = tdd


@njit(inline="always", **_opts)
def lockstep_ok(n, method, h, dt, max_steps):
    """True if :func:`step_rows` can take the rows side by side: NW wheels, DOP853, and a
    first trial step that is the whole period (as _step1_dop853 decides it at t = 0)."""
    return (
        n == NW
        and method == DOP853
        and max_steps >= 1
        and 0.0 + LAST_STRETCH * h >= dt
        and not (dt - 0.0 < MIN_STEP_FRACTION * dt)
    )


@njit(inline="always", **_opts)
def block_scratch():
    """The work space of :func:`step_rows` (one block): y0, x, yn, bs (S LANES,), u (2n
    LANES,), K (S SLOPES LANES,), WK ((6n + 2) LANES,), err (LANES,), acc (5 LANES,),
    lanes (LANES,) int64, and the gathered row of one robot: u (2n,), ds (S,), wk (n, 7)."""
    S, P = _S, _P
    return (np.empty(S * P), np.empty(S * P), np.empty(S * P), np.empty(S * P),
            np.empty(2 * NW * P), np.empty(S * _Q * P), np.empty((_TR + 2) * P), np.empty(P),
            np.empty(5 * P), np.empty(P, np.int64), np.empty(2 * NW), np.empty(S),
            np.empty((NW, 7)))  # fmt: skip


@njit(inline="always", **_opts)
def _one(j, X0, T, ot, prm, h, substeps, dist, method, dt, rtol, atol, max_steps, out, sc, wk,
         cw, nst):  # fmt: skip
    """Row j by the scalar kernel (step_dispatch, with forces) into out[j]; its status."""
    n = (prm.shape[0] - 7) // 5
    return step_dispatch(X0[j, : 2 * n + 6], T[j, ot : ot + 2 * n], prm, h, substeps, dist,
                         True, method, dt, rtol, atol, max_steps, out[j], sc, wk, cw,
                         nst)  # fmt: skip


@njit(**_opts)
def step_rows(X0, T, ot, rows, m, prm, h, substeps, dist, method, dt, rtol, atol, max_steps,
              out):  # fmt: skip
    """One control period of the full plant with end-of-period forces for the robots
    rows[:m]: per row j, out[j] and the status :func:`._jit_integrate.step_dispatch`
    gives for the state X0[j, :S] under the torque T[j, ot : ot + 2n] (the same bits).
    X0 (N, >= S), T (N, >= ot + 2n), out (N, step_row_offsets width); prm, h ... max_steps
    as step_dispatch. Returns the statuses (m,) in the order of rows."""
    n = (prm.shape[0] - 7) // 5
    S = 2 * n + 6
    nq = 2 * n
    status = np.zeros(m, np.int64)
    _row, sc, wk, cw, nst = scratch(S, n)  # the scalar kernel's
    if not lockstep_ok(n, method, h, dt, max_steps):
        for t in range(m):
            j = rows[t]
            status[t] = _one(j, X0, T, ot, prm, h, substeps, dist, method, dt, rtol, atol,
                             max_steps, out, sc, wk, cw, nst)  # fmt: skip
        return status
    y0, x, yn, bs, u, K, WK, err, acc, lanes, ur, ds, wr = block_scratch()
    hh = dt - 0.0  # the first step, the last: h = dt - t at t = 0
    o_w = _step_offsets(n)[4]
    for b in range(0, m, _P):
        nb = np.int64(0)  # not a literal 0: numba would compile the callees twice
        for t in range(b, min(b + _P, m)):
            j = rows[t]
            if not _begin(X0[j, :S], T[j, ot : ot + nq], prm, n, dist, out[j], ur):
                status[t] = BAD_INPUT
                continue
            for k in range(S):
                y0[k * _P + nb] = X0[j, k]
            for k in range(nq):
                u[k * _P + nb] = ur[k]
            lanes[nb] = t
            nb += 1
        if nb == 0:
            continue
        accel_block(y0, u, K, WK, nb, prm)  # stage 1
        for st in range(1, 12):  # stages 2..12
            stage_input_block(y0, hh, K, st, x, S, nb)
            accel_block(x, u, K[st * _P :], WK, nb, prm)
        solution_block(y0, hh, K, bs, yn, S, nb)
        accel_block(yn, u, K[12 * _P :], WK, nb, prm)  # FSAL: f at the new point
        error_block(y0, yn, K, hh, rtol, atol, S, nb, err, acc)
        for l in range(nb):
            t = lanes[l]
            j = rows[t]
            ok = err[l] < 1.0
            for k in range(S):  # _step1_dop853's check of stage 1
                ok = ok and math.isfinite(K[(k * _Q) * _P + l])
            if not ok:  # rejected, or a check fails: the scalar kernel, from the start
                status[t] = _one(j, X0, T, ot, prm, h, substeps, dist, method, dt, rtol,
                                 atol, max_steps, out, sc, wk, cw, nst)  # fmt: skip
                continue
            pw = 0.0
            for k in range(nq):
                pw += bs[(3 + k) * _P + l] * u[k * _P + l]  # B-weighted zeta'^T u
            o = out[j]
            for k in range(S):
                o[k] = yn[k * _P + l]
            o[o_w] = 0.0 + hh * pw
            if _blown(o[:S]):
                status[t] = BLOWUP
                continue
            for k in range(nq):
                ur[k] = u[k * _P + l]
            for k in range(S):
                ds[k] = K[(k * _Q + 12) * _P + l]
            for i in range(n):
                for c in range(6):
                    wr[i, c] = WK[(6 * i + c) * _P + l]
            status[t] = _end_forces(o[:S], ur, prm, n, ds, wr, o, FULL)
    return status
