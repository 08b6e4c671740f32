"""numba kernels of the friction plant (issue 14): the fast path of :mod:`owmr_gym.contact_step`.

Scalar transcriptions of the numpy reference (:func:`owmr_gym.contact._fderiv`, Eq. C1-C3,
and the RK4 / DOP853 periods of :mod:`owmr_gym.contact_step`); they agree with it to
1e-12 (relative), which ``tests/test_contact_jit.py`` checks. The step control, the
DOP853 tableau, the net torque (eq. 20) and the finiteness checks are those of the
plant's kernels (:mod:`owmr_gym._jit_integrate`, :mod:`owmr_gym._jit_plant`), the codes
and constants those of :mod:`owmr_gym._spec` (imported, not restated).

Layouts (one robot, n wheels, S = 4n + 6):

- ``prm`` (8 + 6n,): ``_jit_plant.pack_params(p)`` (7 + 5n: r, d, D, m0, I0, I_wb, I_bw,
  alpha (n), tau_L (2n), cos alpha (n), sin alpha (n)) then v_slip, mu N_i (n)
- step output row (S + 11n + 2,): state (S) | work | slip work | f (3n) | f_cs (3n) |
  tau_d (2n) | slip speed (n)
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._jit_cache import NJIT_OPTS
from ._jit_dop853 import dop853_error, dop853_factor, dop853_solution, dop853_stage_input
from ._jit_plant import _blown, _finite, _net_torque, pack_params
from ._spec import (
    BLOWUP_MESSAGE,
    LAST_STRETCH,
    MIN_STEP_FRACTION,
    Disturbance,
    Method,
    Status,
    broadcast_batch,
    check_torque,
    dop853_tableau,
    max_steps_message,
    nonfinite_message,
    underflow_message,
)
from .checks import NumericalError
from .contact import _check_fstate, normal_loads

OK, BAD_INPUT, BLOWUP, BAD_ACCEL = (int(Status.OK), int(Status.BAD_INPUT), int(Status.BLOWUP),
                                    int(Status.BAD_ACCEL))  # fmt: skip
MAX_STEPS, STEP_UNDERFLOW = int(Status.MAX_STEPS), int(Status.STEP_UNDERFLOW)
DOP853 = int(Method.DOP853)

_DA, _DB, _DC, _DE3, _DE5 = dop853_tableau()
_opts = NJIT_OPTS
_PRM_KEY = "_owmr_contact_prm"


def pack(p) -> np.ndarray:
    """``prm`` of the friction kernels (module docstring), cached on the RobotParams."""
    prm = p.__dict__.get(_PRM_KEY)
    if prm is None:
        base = pack_params(p)
        prm = np.concatenate([base, [p.v_slip], p.mu * normal_loads(p)])
        prm = np.ascontiguousarray(prm, dtype=np.float64)
        p.__dict__[_PRM_KEY] = prm
    return prm


@njit(**_opts)
def _fderiv(s, u, prm, n, ds, wk):
    """Friction plant ds/dt into ``ds`` (Eq. C1-C3); returns the slip power [W].
    Leaves per wheel in wk (n, 3): F_x, F_y, |v_i|."""
    r, d, D = prm[0], prm[1], prm[2]
    im0 = 1.0 / prm[3]
    I0, I_wb, I_bw = prm[4], prm[5], prm[6]
    o_c = 7 + 3 * n
    o_s = 7 + 4 * n
    vs = prm[7 + 5 * n]
    o_mn = 8 + 5 * n
    m = 3 + 2 * n
    theta = s[2]
    xd, yd, td = s[m], s[m + 1], s[m + 2]
    ct = math.cos(theta)
    st = math.sin(theta)
    sx = 0.0
    sy = 0.0
    tq = 0.0
    us_sum = 0.0
    power = 0.0
    for j in range(m):
        ds[j] = s[m + j]
    for i in range(n):
        eta = s[4 + 2 * i]
        ce = math.cos(eta)
        se = math.sin(eta)
        ca0 = prm[o_c + i]
        sa0 = prm[o_s + i]
        ca = ca0 * ct - sa0 * st  # cos(alpha_i + theta)
        sa = sa0 * ct + ca0 * st
        cb = ca * ce - sa * se  # cos beta_i
        sb = sa * ce + ca * se
        phid = s[m + 3 + 2 * i]
        betad = s[m + 4 + 2 * i] + td
        vx = xd - D * sa * td + r * cb * phid - d * sb * betad  # Eq. (C1)
        vy = yd + D * ca * td + r * sb * phid + d * cb * betad
        v2 = vx * vx + vy * vy
        g = prm[o_mn + i] / math.sqrt(v2 + vs * vs)  # Eq. (C2)
        fx = -g * vx
        fy = -g * vy
        power += g * v2
        sx += fx
        sy += fy
        tq += D * (ca * fy - sa * fx)
        us = u[2 * i + 1]
        us_sum += us
        ds[m + 3 + 2 * i] = (u[2 * i] + r * (cb * fx + sb * fy)) / I_wb  # Eq. (C3)
        ds[m + 4 + 2 * i] = (us + d * (cb * fy - sb * fx)) / I_bw  # beta'' for now
        wk[i, 0] = fx
        wk[i, 1] = fy
        wk[i, 2] = math.sqrt(v2)
    tdd = (tq - us_sum) / I0
    ds[m] = sx * im0
    ds[m + 1] = sy * im0
    ds[m + 2] = tdd
    for i in range(n):
        ds[m + 4 + 2 * i] -= tdd  # eta'' = beta'' - theta''
    return power


@njit(**_opts)
def _end(y, u, prm, n, ds, wk, out):
    """f = (F_x, F_y, -u_s), f_cs (eq. 9-11) and |v_i| at the end state into the out row."""
    S = y.shape[0]
    D = prm[2]
    _fderiv(y, u, prm, n, ds, wk)
    o_f = S + 2
    o_fcs = o_f + 3 * n
    o_v = o_fcs + 5 * n
    mx = 0.0
    my = 0.0
    mt = 0.0
    for i in range(n):
        fx, fy, ft = wk[i, 0], wk[i, 1], -u[2 * i + 1]
        out[o_f + 3 * i] = fx
        out[o_f + 3 * i + 1] = fy
        out[o_f + 3 * i + 2] = ft
        ang = prm[7 + i] + y[2]
        tz = ft - D * math.sin(ang) * fx + D * math.cos(ang) * fy  # Q_i^T f_i
        out[o_fcs + 3 * i] = fx
        out[o_fcs + 3 * i + 1] = fy
        out[o_fcs + 3 * i + 2] = tz
        mx += fx
        my += fy
        mt += tz
        out[o_v + i] = wk[i, 2]
    for i in range(n):
        out[o_fcs + 3 * i] -= mx / n
        out[o_fcs + 3 * i + 1] -= my / n
        out[o_fcs + 3 * i + 2] -= mt / n


@njit(**_opts)
def _rk4(y, u, prm, n, h, substeps, sc, wk):
    """``substeps`` RK4 steps in place on y; returns (work, slip work)."""
    S = y.shape[0]
    k1, k2, k3, k4, tmp = sc[0], sc[1], sc[2], sc[3], sc[4]
    work = 0.0
    slip = 0.0
    for _ in range(substeps):
        p1 = _fderiv(y, u, prm, n, k1, wk)
        for j in range(S):
            tmp[j] = y[j] + 0.5 * h * k1[j]
        p2 = _fderiv(tmp, u, prm, n, k2, wk)
        for j in range(S):
            tmp[j] = y[j] + 0.5 * h * k2[j]
        p3 = _fderiv(tmp, u, prm, n, k3, wk)
        for j in range(S):
            tmp[j] = y[j] + h * k3[j]
        p4 = _fderiv(tmp, u, prm, n, k4, wk)
        pw = 0.0
        for k in range(2 * n):
            pw += (k1[3 + k] + 2.0 * k2[3 + k] + 2.0 * k3[3 + k] + k4[3 + k]) * u[k]
        work = work + (h / 6.0) * pw
        slip = slip + (h / 6.0) * (p1 + 2.0 * p2 + 2.0 * p3 + p4)
        for j in range(S):
            y[j] = y[j] + (h / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    return work, slip


@njit(**_opts)
def _dop853(y, u, prm, n, dt, h0, rtol, atol, max_steps, sc, pk, wk, cnt):
    """Adaptive DOP853 over [0, dt] in place on y (contact_step._dop853 is the reference);
    sc (15, S) scratch (rows 0-12 stages, 13 stage input, 14 new state), pk (13,) stage
    slip powers. Writes cnt[0], cnt[1]; returns (status, work, slip work)."""
    S = y.shape[0]
    tmp = sc[13]
    yn = sc[14]
    pk[0] = _fderiv(y, u, prm, n, sc[0], wk)
    if not (_finite(sc[0]) and math.isfinite(pk[0])):
        return BAD_ACCEL, 0.0, 0.0
    t = 0.0
    h = h0
    work = 0.0
    slip = 0.0
    rejected = False
    n_acc = 0
    n_rej = 0
    status = OK
    while True:
        if n_acc + n_rej >= max_steps:
            status = MAX_STEPS
            break
        last = t + LAST_STRETCH * h >= dt
        if last:
            h = dt - t
        if h < MIN_STEP_FRACTION * dt:
            status = STEP_UNDERFLOW
            break
        for st in range(1, 12):
            dop853_stage_input(y, h, sc, st, tmp)
            pk[st] = _fderiv(tmp, u, prm, n, sc[st], wk)
        dop853_solution(y, h, sc, tmp, yn)
        pacc = 0.0
        for q in range(12):
            b = _DB[q]
            if b != 0.0:
                pacc = pacc + b * pk[q]
        pw = 0.0
        for k in range(2 * n):
            pw += tmp[3 + k] * u[k]
        pk[12] = _fderiv(yn, u, prm, n, sc[12], wk)
        err = dop853_error(y, yn, sc, h, rtol, atol)
        if not math.isfinite(pk[12]):
            err = math.nan
        fac = dop853_factor(err, rejected)
        if err < 1.0:
            work = work + h * pw
            slip = slip + h * pacc
            for j in range(S):
                y[j] = yn[j]
                sc[0, j] = sc[12, j]
            pk[0] = pk[12]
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
    return status, work, slip


@njit(inline="always", **_opts)
def _one(s0, tau, prm, n, h, substeps, dist, method, dt, rtol, atol, max_steps, row, cnt, sc, pk,
         wk, u):  # fmt: skip
    """One robot's control period into its out row (S + 11n + 2,) and cnt (2,); the status."""
    S = s0.shape[0]
    o_td = S + 2 + 6 * n
    if not (_finite(s0) and _finite(tau)):
        return BAD_INPUT
    _net_torque(tau, prm, n, dist, u, row[o_td : o_td + 2 * n])
    y = row[:S]
    for j in range(S):
        y[j] = s0[j]
    if method == DOP853:
        st, work, slip = _dop853(y, u, prm, n, dt, h, rtol, atol, max_steps, sc, pk, wk, cnt)
        if st != OK:
            return st
    else:
        work, slip = _rk4(y, u, prm, n, h, substeps, sc, wk)
        cnt[0] = substeps
        cnt[1] = 0
    row[S] = work
    row[S + 1] = slip
    if _blown(y):
        return BLOWUP
    _end(y, u, prm, n, sc[0], wk, row)
    return OK


@njit(**_opts)
def step_batch(s0, tau, prm, h, substeps, dist, method, dt, rtol, atol, max_steps, out, cnt):
    """B robots, one control period each: s0 (B, S), tau (B, 2n), out (B, S + 11n + 2),
    cnt (B, 2) int64 (accepted, rejected steps); prm one packed row (8 + 6n,) for every
    robot or one row per robot (B, 8 + 6n) (``randomize``, issue 14), robot b stepping
    with row b % R of the rows (R, 8 + 6n) (the same compiled plant functions, so robot
    b's numbers are those of a one-robot call with its own row). Returns (status, row) of
    the first failing robot ((OK, -1) if none); rows after it are not computed."""
    B, S = s0.shape
    n = (S - 6) // 4
    rows = prm.reshape((-1, prm.shape[-1]))
    R = rows.shape[0]
    sc = np.empty((15, S))
    pk = np.empty(13)
    wk = np.empty((n, 3))
    u = np.empty(2 * n)
    for b in range(B):
        st = _one(s0[b], tau[b], rows[b % R], n, h, substeps, dist, method, dt, rtol, atol,
                  max_steps, out[b], cnt[b], sc, pk, wk, u)  # fmt: skip
        if st != OK:
            return st, b
    return OK, -1


#: with one parameter row per robot, prm (B, 8 + 6n): the same entry point
step_batch_rows = step_batch


@njit(**_opts)
def eval_batch(s, tau, prm, dist, out, power):
    """ds/dt (B, S) into out and the slip power (B,) into power, at (s, tau)."""
    B, S = s.shape
    n = (S - 6) // 4
    wk = np.empty((n, 3))
    u = np.empty(2 * n)
    td = np.empty(2 * n)
    for b in range(B):
        _net_torque(tau[b], prm, n, dist, u, td)
        power[b] = _fderiv(s[b], u, prm, n, out[b], wk)


_F64 = np.dtype(np.float64)


def _ready(x: object, size: int) -> bool:
    """x is a float64 ndarray with last axis ``size`` (the kernel checks finiteness)."""
    return type(x) is np.ndarray and x.dtype == _F64 and x.ndim >= 1 and x.shape[-1] == size


def pack_rows(params) -> np.ndarray:
    """:func:`pack` of B robots with one n, one row each: (B, 8 + 6n) float64."""
    return np.ascontiguousarray(np.stack([pack(q) for q in params]), dtype=np.float64)


def step(s, tau, p, dt, substeps, disturbance, method, rtol, atol, max_steps, prm=None):
    """Validated fast control period: the fields of
    :class:`owmr_gym.contact_step.FrictionStepResult`, in order (options come validated).
    Float64 arrays of the right sizes and equal batch shapes go to the kernel as they are
    (it checks finiteness; a non-finite input then gets the reference's ValueError).
    ``prm``: None (every robot is ``p``) or one parameter row per robot, (B, 8 + 6n) from
    :func:`pack_rows`, for s (B, 4n+6) and tau (B, 2n) (``p`` then only gives n)."""
    n = p.n
    S = 4 * n + 6
    if not (_ready(s, S) and _ready(tau, 2 * n) and s.shape[:-1] == tau.shape[:-1]):
        s, tau = broadcast_batch(_check_fstate(s, p), check_torque(tau, p))
    lead = s.shape[:-1]
    B = math.prod(lead)
    s2 = np.ascontiguousarray(s).reshape(B, S)
    t2 = np.ascontiguousarray(tau).reshape(B, 2 * n)
    out = np.empty((B, S + 11 * n + 2))
    cnt = np.empty((B, 2), dtype=np.int64)
    args = (dt / substeps, substeps, Disturbance.code(disturbance), Method.code(method), dt,
            rtol, atol, max_steps, out, cnt)  # fmt: skip
    if prm is None:
        st, _row = step_batch(s2, t2, pack(p), *args)
    else:
        if len(lead) != 1 or prm.ndim != 2 or prm.shape[0] != B:
            raise ValueError(
                f"per-robot parameters need s (B, {S}), tau (B, {2 * n}) and B parameter "
                f"rows; got batch shape {lead} and parameters of shape {prm.shape}"
            )
        st, _row = step_batch_rows(s2, t2, prm, *args)
    if st:
        if st == BAD_INPUT:
            _check_fstate(s, p)
            check_torque(tau, p)
        _raise(st, dt, rtol, atol, max_steps)
    out = out.reshape((*lead, S + 11 * n + 2))
    o = [S, S + 1, S + 2, S + 2 + 3 * n, S + 2 + 6 * n, S + 2 + 8 * n, S + 2 + 9 * n]
    return (
        out[..., :S], out[..., o[0]], out[..., o[1]], out[..., o[2] : o[3]],
        out[..., o[3] : o[4]], out[..., S - 2 * n : S].copy(), out[..., o[4] : o[5]],
        out[..., o[5] : o[6]], cnt.reshape((*lead, 2)),
    )  # fmt: skip


def _raise(st, dt, rtol, atol, max_steps):
    """The exception of a kernel status (step() has turned a BAD_INPUT into the reference's
    ValueError already; the last branch here is a fallback)."""
    if st == BLOWUP:
        raise NumericalError(BLOWUP_MESSAGE)
    if st == MAX_STEPS:
        raise NumericalError(max_steps_message(max_steps, dt, rtol, atol))
    if st == STEP_UNDERFLOW:
        raise NumericalError(underflow_message(dt, rtol, atol))
    if st == BAD_INPUT:
        raise ValueError("state and tau must be finite (no NaN or inf)")
    raise NumericalError(nonfinite_message("state derivative"))
