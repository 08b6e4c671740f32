"""numba kernels of one control period of one robot (issue 6): the integrators.

The scalar twins of :mod:`owmr_gym.integrate`'s ``_rk4`` and ``_dop853`` (the numpy
references: the zero-order hold on the net torque, the work quadrature, the adaptive
step control), over the plant evaluations of :mod:`owmr_gym._jit_plant`: :func:`_step1`
(RK4), :func:`_step1_dop853` (adaptive DOP853, the same operations in the same order as
``integrate._dop853``, its weighted sums from :mod:`owmr_gym._jit_dop853`, which the
friction plant's kernels share). :func:`step_dispatch` runs either on the
full plant by a method code (the envs' fused steps call it), and :func:`scratch` makes
its work space.

The integrators take the plant evaluation as an argument (``deriv``: ``_accel`` or
``_accel_compact``) and are inlined into their callers (inline="always"), so ``deriv``
is a compile-time constant there: each entry point exists once per plant and numba
compiles only the plant that is used (the envs and backend="auto" never compile the
compact plant), and every entry point stays cacheable (a function value passed to a call
that is not inlined would be a "dynamic global", which numba cannot cache).

Nothing here validates shapes or options (:class:`owmr_gym._spec.PlantSpec` and
:mod:`owmr_gym.backend` do); finiteness is checked and reported as an integer status
(:class:`owmr_gym._spec.Status`). The step output row: state | f | f_cs | zeta' | tau_d |
work (:func:`owmr_gym._spec.step_row_offsets`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._jit_cache import NJIT_OPTS
from ._jit_dop853 import dop853_error, dop853_factor, dop853_solution, dop853_stage_input
from ._jit_plant import (
    BAD_ACCEL,
    BAD_FORCE,
    BAD_INPUT,
    BLOWUP,
    COMPACT,
    FULL,
    MAX_STEPS,
    OK,
    RK4,
    STEP_UNDERFLOW,
    _accel,
    _accel_compact,
    _blown,
    _finite,
    _forces,
    _net_torque,
    _step_offsets,
)
from ._spec import LAST_STRETCH, MIN_STEP_FRACTION

__all__ = ["step_dispatch", "scratch"]

_opts = NJIT_OPTS


@njit(**_opts)
def _begin(s0, tau, prm, n, dist, out, u):
    """Start of a control period (both methods): False if s0 or tau is not finite;
    else u = tau - tau_d (eq. 20) with tau_d into its place in the out row, and
    out[:S] = s0 (the state that the method then advances in place)."""
    S = s0.shape[0]
    if not (_finite(s0) and _finite(tau)):
        return False
    o_td = _step_offsets(n)[3]
    _net_torque(tau, prm, n, dist, u, out[o_td : o_td + 2 * n])
    for j in range(S):
        out[j] = s0[j]
    return True


@njit(**_opts)
def _end_forces(s, u, prm, n, ds, wk, out, plant):
    """End of a control period: zeta', f and f_cs at the end state s from the plant
    evaluation ds (and wk) there, into the out row; the status (OK or BAD_FORCE)."""
    o_f, o_fcs, o_zd = _step_offsets(n)[:3]
    for k in range(2 * n):
        out[o_zd + k] = ds[3 + k]
    none = out[:0]
    ok = _forces(
        s, u, prm, n, ds, wk, out[o_f : o_f + 3 * n], out[o_fcs : o_fcs + 3 * n],
        none, none, none, plant,
    )  # fmt: skip
    return OK if ok else BAD_FORCE


@njit(inline="always", **_opts)
def _step1(s0, tau, prm, h, substeps, dist, forces, plant, deriv, out, sc, wk, cw):
    """One control period of one robot: RK4 with u held, work, end-of-period forces.

    s0 (S,), tau (2n,), out row (S + 10n + 1,) as in the module docstring,
    sc (7, S) scratch, wk (n, 7) and cw (2n, 5n + 1) scratch. Returns a status code.
    """
    S = s0.shape[0]
    n = (S - 6) // 2
    m = 3 + 2 * n
    u = sc[5, : 2 * n]
    if not _begin(s0, tau, prm, n, dist, out, u):
        return BAD_INPUT
    o_w = _step_offsets(n)[4]
    s = out[:S]
    k1, k2, k3, k4, tmp = sc[0], sc[1], sc[2], sc[3], sc[4]
    work = 0.0
    for _ in range(substeps):
        # integrate._rk4: classical RK4, zero-order hold on u
        deriv(s, u, prm, n, k1, wk, cw)
        for j in range(S):
            tmp[j] = s[j] + 0.5 * h * k1[j]
        deriv(tmp, u, prm, n, k2, wk, cw)
        for j in range(S):
            tmp[j] = s[j] + 0.5 * h * k2[j]
        deriv(tmp, u, prm, n, k3, wk, cw)
        for j in range(S):
            tmp[j] = s[j] + h * k3[j]
        deriv(tmp, u, prm, n, k4, wk, cw)
        pw = 0.0
        for k in range(2 * n):
            pw += (k1[3 + k] + 2.0 * k2[3 + k] + 2.0 * k3[3 + k] + k4[3 + k]) * u[k]
        work = work + (h / 6.0) * pw
        for j in range(S):
            s[j] = s[j] + (h / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    out[o_w] = work
    if _blown(s):
        return BLOWUP
    if not forces:
        return OK
    deriv(s, u, prm, n, k1, wk, cw)
    if not (math.isfinite(k1[m]) and math.isfinite(k1[m + 1]) and math.isfinite(k1[m + 2])):
        return BAD_ACCEL
    return _end_forces(s, u, prm, n, k1, wk, out, plant)


@njit(inline="always", **_opts)
def _step1_dop853(s0, tau, prm, dt, h0, rtol, atol, max_steps, dist, forces, plant, deriv,
                  out, sc, wk, cw, cnt):  # fmt: skip
    """One control period of one robot by adaptive DOP853, u held; work; end-of-period forces.

    Transcribes integrate._dop853 (the reference: same operations in the same order).
    s0 (S,), tau (2n,) commanded torque; prm, dist, plant as :func:`_step1`; dt [s] the
    control period, h0 [s] the first trial step (dt / substeps), rtol, atol (> 0) the
    tolerances, max_steps the cap on (accepted + rejected) steps. Writes the out row
    (S + 10n + 1,) in the layout of :func:`_step1` (state | f | f_cs | zeta' | tau_d |
    work; with ``forces`` False f, f_cs, zeta' are left unwritten) and cnt[0], cnt[1] =
    accepted, rejected steps (cnt int64, length >= 2). Scratch: sc (16, L), L >= S
    (rows 0-12 the stages, row 12 = f at the new point (FSAL), 13 stage input, 14 the
    new state, 15 u = tau - tau_d; L >= max(S, 3n) as for _step1 is fine), wk (n, 7),
    cw (2n, 5n + 1). The end-of-period forces reuse the FSAL evaluation (f at the end
    point under the held torque). Returns a status code (OK, BAD_INPUT, BLOWUP,
    BAD_ACCEL, BAD_FORCE, MAX_STEPS, STEP_UNDERFLOW).
    """
    S = s0.shape[0]
    n = (S - 6) // 2
    cnt[0] = 0
    cnt[1] = 0
    u = sc[15, : 2 * n]
    if not _begin(s0, tau, prm, n, dist, out, u):
        return BAD_INPUT
    o_w = _step_offsets(n)[4]
    y = out[:S]
    tmp = sc[13]
    yn = sc[14]
    deriv(y, u, prm, n, sc[0], wk, cw)  # stage 1 (FSAL afterwards)
    for j in range(S):
        if not math.isfinite(sc[0, j]):
            return BAD_ACCEL
    t = 0.0
    h = h0
    work = 0.0
    rejected = False
    n_acc = 0
    n_rej = 0
    while True:
        if n_acc + n_rej >= max_steps:
            cnt[0] = n_acc
            cnt[1] = n_rej
            return MAX_STEPS
        last = t + LAST_STRETCH * h >= dt
        if last:
            h = dt - t  # the last step lands on dt
        if h < MIN_STEP_FRACTION * dt:
            cnt[0] = n_acc
            cnt[1] = n_rej
            return STEP_UNDERFLOW
        for st in range(1, 12):  # stages 2..12
            dop853_stage_input(y, h, sc, st, tmp)
            deriv(tmp, u, prm, n, sc[st], wk, cw)
        dop853_solution(y, h, sc, tmp, yn)
        pw = 0.0
        for k in range(2 * n):
            pw += tmp[3 + k] * u[k]  # B-weighted zeta'^T u
        deriv(yn, u, prm, n, sc[12], wk, cw)
        err = dop853_error(y, yn, sc, h, rtol, atol)
        fac = dop853_factor(err, rejected)
        if err < 1.0:
            work = work + h * pw
            for j in range(S):
                y[j] = yn[j]
                sc[0, j] = sc[12, j]
            n_acc += 1
            rejected = False
            if last:
                break
            t = t + h
        else:
            rejected = True
            n_rej += 1
        h = h * fac
    cnt[0] = n_acc
    cnt[1] = n_rej
    out[o_w] = work
    if _blown(y):
        return BLOWUP
    if not forces:
        return OK
    # sc[0] (and wk) hold the FSAL evaluation at the end point under u
    return _end_forces(y, u, prm, n, sc[0], wk, out, plant)


@njit(inline="always", **_opts)
def _dispatch(s0, tau, prm, h, substeps, dist, forces, plant, deriv, method, dt, rtol, atol,
              max_steps, out, sc, wk, cw, cnt):  # fmt: skip
    """_step1 (method RK4: h, substeps) or _step1_dop853 (DOP853: dt, first step h, rtol,
    atol, max_steps); sc (16, max(S, 3n)) serves both."""
    if method == RK4:
        return _step1(s0, tau, prm, h, substeps, dist, forces, plant, deriv, out, sc, wk, cw)
    return _step1_dop853(
        s0, tau, prm, dt, h, rtol, atol, max_steps, dist, forces, plant, deriv, out, sc, wk,
        cw, cnt,
    )  # fmt: skip


@njit(**_opts)
def step_dispatch(s0, tau, prm, h, substeps, dist, forces, method, dt, rtol, atol, max_steps,
                  out, sc, wk, cw, cnt):  # fmt: skip
    """One control period of one robot on the FULL plant by method code (the env's fused
    step calls this; it fuses only plant "full"), scratch from :func:`scratch`; the
    status."""
    return _dispatch(
        s0, tau, prm, h, substeps, dist, forces, FULL, _accel, method, dt, rtol, atol,
        max_steps, out, sc, wk, cw, cnt,
    )  # fmt: skip


@njit(**_opts)
def _step_dispatch_compact(s0, tau, prm, h, substeps, dist, forces, method, dt, rtol, atol,
                           max_steps, out, sc, wk, cw, cnt):  # fmt: skip
    """:func:`step_dispatch` on the compact plant (for the batch loops)."""
    return _dispatch(
        s0, tau, prm, h, substeps, dist, forces, COMPACT, _accel_compact, method, dt, rtol,
        atol, max_steps, out, sc, wk, cw, cnt,
    )  # fmt: skip


@njit(inline="always", **_opts)
def scratch(S, n):
    """The plant kernels' work space for one robot of S = 2n + 6 states: (row, sc, wk, cw,
    cnt), the out row (step_row_offsets width), the stages sc (16, max(S, 3n)) (RK4 uses
    the first 7 rows), wk (n, 7), cw (2n, 5n + 1) and the step counts cnt (2,) int64."""
    row = np.empty(_step_offsets(n)[5])
    sc = np.empty((16, max(S, 3 * n)))
    wk = np.empty((n, 7))
    cw = np.empty((2 * n, 5 * n + 1))
    cnt = np.zeros(2, dtype=np.int64)
    return row, sc, wk, cw, cnt
