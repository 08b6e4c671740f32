"""numba kernels: the fast path of the full plant (issue 6).

This module is the ONE sanctioned second implementation of the full plant's
hot path. It transcribes, operation for operation, the numpy reference in
:mod:`owmr_gym.dynamics` (``_zeta_dot_and_a``, ``_accel_full``,
``_force_full``, ``_internal``, ``_tau_d``) and :mod:`owmr_gym.integrate`
(``_rk4``, the zero-order hold and the work quadrature) as scalar code, so that
one robot pays no numpy per-call overhead. The compact plant (``_compact``,
eq. 6-7) has a kernel too (Cholesky of A A^T instead of LAPACK's LU; it agrees
with the reference to eps * cond(A A^T), so ``backend="auto"`` does not use it).
``tests/test_fast.py`` checks that both paths agree to 1e-12 (relative) on
random batches (compact: to eps * cond); the numpy code stays
the reference and the documentation of the equations.

Nothing here validates shapes or options: the dispatch in
:mod:`owmr_gym.backend` does. The kernels do check finiteness and report it
as an integer status (``OK``, ``BAD_INPUT``, ``BLOWUP``, ``BAD_ACCEL``,
``BAD_FORCE``) that the caller turns into ``ValueError`` / ``NumericalError``.

Layouts (one robot, n wheels, S = 2n + 6):

- ``prm`` (7 + 5n,): r, d, D, m0, I0, I_wb, I_bw, alpha_1..alpha_n, tau_L (2n),
  cos alpha_i (n), sin alpha_i (n)
- ``dist``: 0 "none", 1 "deadzone", 2 "eq20-literal"
- step output row (S + 10n + 1,): state (S) | f (3n) | f_cs (3n) |
  zeta' (2n) | tau_d (2n) | work (1)

Importing this module imports numba; the kernels compile on first call
(``cache=True``: later processes load them from ``__pycache__``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

OK, BAD_INPUT, BLOWUP, BAD_ACCEL, BAD_FORCE = 0, 1, 2, 3, 4
BLOWUP_LIMIT = 1e12  # |state| above this is a blow-up (as integrate._check_blowup)

_opts = {"cache": True, "nogil": True, "error_model": "numpy"}


def pack_params(p) -> np.ndarray:
    """``prm`` vector of a RobotParams (see the module docstring)."""
    head = [p.r, p.d, p.D, p.m0, p.I0, p.I_wb, p.I_bw]
    a = p.alpha_arr
    parts = [head, a, p.tau_L, np.cos(a), np.sin(a)]
    return np.ascontiguousarray(np.concatenate(parts), dtype=np.float64)


# --------------------------------------------------------------------------- #
# Scalar building blocks (one robot)
# --------------------------------------------------------------------------- #
@njit(**_opts)
def _net_torque(tau, prm, n, dist, u, tau_d):
    """u = tau - tau_d (eq. 20, the three readings of dynamics._tau_d)."""
    off = 7 + n
    for k in range(2 * n):
        t = tau[k]
        sg = 1.0 if t > 0.0 else (-1.0 if t < 0.0 else 0.0)
        if dist == 0:
            td = 0.0
        elif dist == 1:
            td = sg * min(abs(t), prm[off + k])  # dead zone
        else:
            td = -sg * prm[off + k]  # eq. (20) as printed
        tau_d[k] = td
        u[k] = t - td


@njit(**_opts)
def _accel(s, u, prm, n, ds, wk):
    """Full plant (eq. 5, all three rows): ds = (xi', zeta', xi'') into ``ds``.

    Also leaves per wheel in ``wk`` (n, 6): cos b, sin b, a_phi, a_eta, and
    returns nothing; xi'' is ds[S-3:].
    """
    r, d, D = prm[0], prm[1], prm[2]
    I_wb, I_bw = prm[5], prm[6]
    ir = 1.0 / r  # reciprocals: multiplications are cheaper than divisions
    id_ = 1.0 / d
    Dr = D / r
    Dd = D / d
    m = 3 + 2 * n
    theta = s[2]
    xd, yd, td = s[m], s[m + 1], s[m + 2]
    ct = math.cos(theta)
    st = math.sin(theta)
    M00 = 0.0
    M01 = 0.0
    M02 = 0.0
    M11 = 0.0
    M12 = 0.0
    M22 = 0.0
    r0 = 0.0
    r1 = 0.0
    r2 = 0.0
    for i in range(n):
        eta = s[4 + 2 * i]
        ce = math.cos(eta)
        se = math.sin(eta)
        # cos/sin of beta_i = alpha_i + eta_i + theta by the addition formulas
        # (cos/sin alpha_i are in prm): 2n + 2 trig calls instead of 4n
        ca = prm[7 + 3 * n + i]
        sa = prm[7 + 4 * n + i]
        cat = ca * ct - sa * st
        sat = sa * ct + ca * st
        cb = cat * ce - sat * se
        sb = sat * ce + cat * se
        # eq. (3) and its time derivative (kinematics._zeta_dot_and_a)
        u_par = cb * xd + sb * yd
        u_perp = sb * xd - cb * yd
        phi_d = -(u_par + D * se * td) * ir
        beta_d = (u_perp - D * ce * td) * id_
        eta_d = beta_d - td
        a_phi = (u_perp * beta_d - D * ce * eta_d * td) * ir
        a_eta = (u_par * beta_d + D * se * eta_d * td) * id_
        ds[3 + 2 * i] = phi_d
        ds[4 + 2 * i] = eta_d
        wk[i, 0] = cb
        wk[i, 1] = sb
        wk[i, 2] = a_phi
        wk[i, 3] = a_eta
        # rows j_phi, j_beta = j_eta + e_3 of Jbar
        p0 = -cb * ir
        p1 = -sb * ir
        p2 = -Dr * se
        b0 = sb * id_
        b1 = -cb * id_
        b2 = -Dd * ce
        M00 += I_wb * (p0 * p0) + I_bw * (b0 * b0)
        M01 += I_wb * (p0 * p1) + I_bw * (b0 * b1)
        M02 += I_wb * (p0 * p2) + I_bw * (b0 * b2)
        M11 += I_wb * (p1 * p1) + I_bw * (b1 * b1)
        M12 += I_wb * (p1 * p2) + I_bw * (b1 * b2)
        M22 += I_wb * (p2 * p2) + I_bw * (b2 * b2)
        cr = u[2 * i] - I_wb * a_phi
        us = u[2 * i + 1]
        ia = I_bw * a_eta
        r0 += p0 * cr + b0 * us - b0 * ia
        r1 += p1 * cr + b1 * us - b1 * ia
        r2 += p2 * cr + (b2 - 1.0) * us - b2 * ia
    M00 += prm[3]
    M11 += prm[3]
    M22 += prm[4]
    # M_red xi'' = rhs, closed-form symmetric 3x3 inverse (kinematics._inv3_sym)
    c00 = M11 * M22 - M12 * M12
    c01 = M02 * M12 - M01 * M22
    c02 = M01 * M12 - M02 * M11
    c11 = M00 * M22 - M02 * M02
    c12 = M01 * M02 - M00 * M12
    c22 = M00 * M11 - M01 * M01
    idet = 1.0 / (M00 * c00 + M01 * c01 + M02 * c02)
    ds[0] = xd
    ds[1] = yd
    ds[2] = td
    ds[m] = (c00 * r0 + c01 * r1 + c02 * r2) * idet
    ds[m + 1] = (c01 * r0 + c11 * r1 + c12 * r2) * idet
    ds[m + 2] = (c02 * r0 + c12 * r1 + c22 * r2) * idet


@njit(**_opts)
def _accel_compact(s, u, prm, n, ds, wk, cw):
    """Compact plant, eq. (6)-(7) as printed (dynamics._compact): ds into ``ds``,
    per wheel in ``wk`` (n, 7): cos b, sin b, a_phi, a_eta, f_i (3).

    f = A^T (A A^T)^-1 (u - M_zeta Jbar' xi'), A = M_zeta Jbar M_C^-1 Q^T + P^T
    (2n x 3n, in cw[:, :3n]), A A^T by Cholesky (in cw[:, 3n:5n]); xi'' = M_C^-1 Q^T f.
    """
    r, d, D = prm[0], prm[1], prm[2]
    I_wb, I_bw = prm[5], prm[6]
    im0 = 1.0 / prm[3]
    iI0 = 1.0 / prm[4]
    m = 3 + 2 * n
    theta = s[2]
    xd, yd, td = s[m], s[m + 1], s[m + 2]
    ct = math.cos(theta)
    st = math.sin(theta)
    nf = 3 * n
    nq = 2 * n
    for j in range(nq):
        for k in range(nf):
            cw[j, k] = 0.0
    for i in range(n):
        eta = s[4 + 2 * i]
        ce = math.cos(eta)
        se = math.sin(eta)
        ca = prm[7 + 3 * n + i]
        sa = prm[7 + 4 * n + i]
        cat = ca * ct - sa * st  # cos(alpha_i + theta)
        sat = sa * ct + ca * st
        cb = cat * ce - sat * se
        sb = sat * ce + cat * se
        u_par = cb * xd + sb * yd
        u_perp = sb * xd - cb * yd
        phi_d = -(u_par + D * se * td) / r
        beta_d = (u_perp - D * ce * td) / d
        eta_d = beta_d - td
        a_phi = (u_perp * beta_d - D * ce * eta_d * td) / r
        a_eta = (u_par * beta_d + D * se * eta_d * td) / d
        ds[3 + 2 * i] = phi_d
        ds[4 + 2 * i] = eta_d
        wk[i, 0] = cb
        wk[i, 1] = sb
        wk[i, 2] = a_phi
        wk[i, 3] = a_eta
        # rows of M_zeta Jbar for this wheel
        p0 = I_wb * (-cb / r)
        p1 = I_wb * (-sb / r)
        p2 = I_wb * (-D / r * se)
        e0 = I_bw * (sb / d)
        e1 = I_bw * (-cb / d)
        e2 = I_bw * (-D / d * ce - 1.0)
        # times M_C^-1 Q_j^T for every wheel j (columns 3j..3j+2)
        for jw in range(n):
            caj = prm[7 + 3 * n + jw]
            saj = prm[7 + 4 * n + jw]
            sj = saj * ct + caj * st  # sin(alpha_j + theta)
            cj = caj * ct - saj * st
            q20 = -D * sj * iI0
            q21 = D * cj * iI0
            c0 = 3 * jw
            cw[2 * i, c0] += p0 * im0 + p2 * q20
            cw[2 * i, c0 + 1] += p1 * im0 + p2 * q21
            cw[2 * i, c0 + 2] += p2 * iI0
            cw[2 * i + 1, c0] += e0 * im0 + e2 * q20
            cw[2 * i + 1, c0 + 1] += e1 * im0 + e2 * q21
            cw[2 * i + 1, c0 + 2] += e2 * iI0
        # + P^T: blockdiag(P_i^T(1:2, :))
        cw[2 * i, 3 * i] += -r * cb
        cw[2 * i, 3 * i + 1] += -r * sb
        cw[2 * i + 1, 3 * i] += d * sb
        cw[2 * i + 1, 3 * i + 1] += -d * cb
    # G = A A^T (lower triangle), b = u - M_zeta a
    g0 = nf
    yb = nf + nq
    for j in range(nq):
        for k in range(j + 1):
            acc = 0.0
            for c in range(nf):
                acc += cw[j, c] * cw[k, c]
            cw[j, g0 + k] = acc
        mz = I_wb if j % 2 == 0 else I_bw
        cw[j, yb] = u[j] - mz * wk[j // 2, 2 + j % 2]
    # Cholesky G = L L^T in place, then L L^T y = b
    for j in range(nq):
        acc = cw[j, g0 + j]
        for k in range(j):
            acc -= cw[j, g0 + k] * cw[j, g0 + k]
        Ljj = math.sqrt(acc)
        cw[j, g0 + j] = Ljj
        for i2 in range(j + 1, nq):
            acc = cw[i2, g0 + j]
            for k in range(j):
                acc -= cw[i2, g0 + k] * cw[j, g0 + k]
            cw[i2, g0 + j] = acc / Ljj
    for j in range(nq):
        acc = cw[j, yb]
        for k in range(j):
            acc -= cw[j, g0 + k] * cw[k, yb]
        cw[j, yb] = acc / cw[j, g0 + j]
    for j in range(nq - 1, -1, -1):
        acc = cw[j, yb]
        for k in range(j + 1, nq):
            acc -= cw[k, g0 + j] * cw[k, yb]
        cw[j, yb] = acc / cw[j, g0 + j]
    # f = A^T y, xi'' = M_C^-1 Q^T f
    q0 = 0.0
    q1 = 0.0
    q2 = 0.0
    for jw in range(n):
        fv0 = 0.0
        fv1 = 0.0
        fv2 = 0.0
        for j in range(nq):
            yj = cw[j, yb]
            fv0 += cw[j, 3 * jw] * yj
            fv1 += cw[j, 3 * jw + 1] * yj
            fv2 += cw[j, 3 * jw + 2] * yj
        wk[jw, 4] = fv0
        wk[jw, 5] = fv1
        wk[jw, 6] = fv2
        caj = prm[7 + 3 * n + jw]
        saj = prm[7 + 4 * n + jw]
        sj = saj * ct + caj * st
        cj = caj * ct - saj * st
        q0 += fv0
        q1 += fv1
        q2 += -D * sj * fv0 + D * cj * fv1 + fv2
    ds[0] = xd
    ds[1] = yd
    ds[2] = td
    ds[m] = im0 * q0
    ds[m + 1] = im0 * q1
    ds[m + 2] = iI0 * q2


@njit(**_opts)
def _deriv(s, u, prm, n, ds, wk, cw, plant):
    """ds/dt of ``plant`` (0 full, 1 compact) into ``ds``."""
    if plant == 0:
        _accel(s, u, prm, n, ds, wk)
    else:
        _accel_compact(s, u, prm, n, ds, wk, cw)


@njit(**_opts)
def _forces(s, u, prm, n, ds, wk, f, fcs, fc, zdd, fcm, plant):
    """After _deriv at (s, u): f (full: eq. 5 per wheel, closed-form P_i^-T;
    compact: the eq. (7) solution left in wk[:, 4:7]),
    f_c = Q_hat^T f, f_cs = Pr_s f_c (eq. 9-11), zeta'' = Jbar xi'' + a; all into outputs.
    ``fc``, ``zdd`` and ``fcm`` (f_cm = Pr_m f_c) may be length-0 arrays (not wanted).
    Returns False if not finite."""
    r, d, D = prm[0], prm[1], prm[2]
    I_wb, I_bw = prm[5], prm[6]
    m = 3 + 2 * n
    theta = s[2]
    x0, x1, x2 = ds[m], ds[m + 1], ds[m + 2]
    ok = math.isfinite(x0) and math.isfinite(x1) and math.isfinite(x2)
    mx = 0.0
    my = 0.0
    mt = 0.0
    for i in range(n):
        eta = s[4 + 2 * i]
        cb, sb, a_phi, a_eta = wk[i, 0], wk[i, 1], wk[i, 2], wk[i, 3]
        ce = math.cos(eta)
        se = math.sin(eta)
        phi_dd = (-cb / r) * x0 + (-sb / r) * x1 + (-D / r * se) * x2 + a_phi
        beta_dd = (sb / d) * x0 + (-cb / d) * x1 + (-D / d * ce) * x2 + a_eta
        if plant == 0:
            b1 = u[2 * i] - I_wb * phi_dd
            b2 = u[2 * i + 1] - I_bw * beta_dd
            fx = -cb * b1 / r + sb * b2 / d
            fy = -sb * b1 / r - cb * b2 / d
            ft = -u[2 * i + 1]
        else:
            fx = wk[i, 4]
            fy = wk[i, 5]
            ft = wk[i, 6]
        f[3 * i] = fx
        f[3 * i + 1] = fy
        f[3 * i + 2] = ft
        if zdd.shape[0] > 0:
            zdd[2 * i] = phi_dd
            zdd[2 * i + 1] = beta_dd - x2  # eta'' = beta'' - theta''
        ang = prm[7 + i] + theta
        tz = ft - D * math.sin(ang) * fx + D * math.cos(ang) * fy  # Q_i^T f_i
        fcs[3 * i] = fx
        fcs[3 * i + 1] = fy
        fcs[3 * i + 2] = tz
        mx += fx
        my += fy
        mt += tz
    mx /= n
    my /= n
    mt /= n
    for i in range(n):
        if fc.shape[0] > 0:
            fc[3 * i] = fcs[3 * i]
            fc[3 * i + 1] = fcs[3 * i + 1]
            fc[3 * i + 2] = fcs[3 * i + 2]
        if fcm.shape[0] > 0:
            fcm[3 * i] = mx
            fcm[3 * i + 1] = my
            fcm[3 * i + 2] = mt
        fcs[3 * i] -= mx  # Pr_s = 1 - Pr_m, Pr_m f_c = mean over wheels
        fcs[3 * i + 1] -= my
        fcs[3 * i + 2] -= mt
    for k in range(3 * n):
        ok = ok and math.isfinite(f[k])
    return ok


@njit(**_opts)
def _finite(x):
    for k in range(x.shape[0]):
        if not math.isfinite(x[k]):
            return False
    return True


@njit(**_opts)
def _step1(s0, tau, prm, h, substeps, dist, forces, plant, out, sc, wk, cw):
    """One control period of one robot: RK4 with u held, work, end-of-period forces.

    s0 (S,), tau (2n,), out row (S + 10n + 1,) as in the module docstring,
    sc (7, S) scratch, wk (n, 7) and cw (2n, 5n + 1) scratch. Returns a status code.
    """
    S = s0.shape[0]
    n = (S - 6) // 2
    m = 3 + 2 * n
    if not (_finite(s0) and _finite(tau)):
        return BAD_INPUT
    o_f = S
    o_fcs = S + 3 * n
    o_zd = S + 6 * n
    o_td = S + 8 * n
    o_w = S + 10 * n
    u = sc[5, : 2 * n]
    _net_torque(tau, prm, n, dist, u, out[o_td : o_td + 2 * n])
    s = out[:S]
    for j in range(S):
        s[j] = s0[j]
    k1, k2, k3, k4, tmp = sc[0], sc[1], sc[2], sc[3], sc[4]
    work = 0.0
    for _ in range(substeps):
        # integrate._rk4: classical RK4, zero-order hold on u
        _deriv(s, u, prm, n, k1, wk, cw, plant)
        for j in range(S):
            tmp[j] = s[j] + 0.5 * h * k1[j]
        _deriv(tmp, u, prm, n, k2, wk, cw, plant)
        for j in range(S):
            tmp[j] = s[j] + 0.5 * h * k2[j]
        _deriv(tmp, u, prm, n, k3, wk, cw, plant)
        for j in range(S):
            tmp[j] = s[j] + h * k3[j]
        _deriv(tmp, u, prm, n, k4, wk, cw, plant)
        pw = 0.0
        for k in range(2 * n):
            pw += (k1[3 + k] + 2.0 * k2[3 + k] + 2.0 * k3[3 + k] + k4[3 + k]) * u[k]
        work = work + (h / 6.0) * pw
        for j in range(S):
            s[j] = s[j] + (h / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    out[o_w] = work
    for j in range(S):
        v = s[j]
        if not (math.isfinite(v) and abs(v) <= BLOWUP_LIMIT):
            return BLOWUP
    if forces:
        _deriv(s, u, prm, n, k1, wk, cw, plant)
        for k in range(2 * n):
            out[o_zd + k] = k1[3 + k]
        fc = sc[6, :0]
        ok = _forces(
            s,
            u,
            prm,
            n,
            k1,
            wk,
            out[o_f : o_f + 3 * n],
            out[o_fcs : o_fcs + 3 * n],
            fc,
            fc,
            fc,
            plant,
        )
        if not (math.isfinite(k1[m]) and math.isfinite(k1[m + 1]) and math.isfinite(k1[m + 2])):
            return BAD_ACCEL
        if not ok:
            return BAD_FORCE
    return OK


# --------------------------------------------------------------------------- #
# Entry points called by owmr_gym.backend
# --------------------------------------------------------------------------- #
@njit(**_opts)
def step_one(s0, tau, prm, h, substeps, dist, forces, plant):
    """One robot: returns (out row, status); see _step1. plant: 0 full, 1 compact."""
    S = s0.shape[0]
    n = (S - 6) // 2
    out = np.empty(S + 10 * n + 1)
    sc = np.empty((7, max(S, 3 * n)))
    wk = np.empty((n, 7))
    cw = np.empty((2 * n, 5 * n + 1))
    st = _step1(s0, tau, prm, h, substeps, dist, forces, plant, out, sc, wk, cw)
    return out, st


@njit(**_opts)
def step_batch(s0, tau, prm, h, substeps, dist, forces, plant, out):
    """B robots: s0 (B, S), tau (B, 2n), out (B, S + 10n + 1). Returns (status, row)
    of the first failing robot (status OK, row -1 if none); rows after a failure
    are not computed."""
    B, S = s0.shape
    n = (S - 6) // 2
    sc = np.empty((7, max(S, 3 * n)))
    wk = np.empty((n, 7))
    cw = np.empty((2 * n, 5 * n + 1))
    for b in range(B):
        st = _step1(s0[b], tau[b], prm, h, substeps, dist, forces, plant, out[b], sc, wk, cw)
        if st != OK:
            return st, b
    return OK, -1


@njit(**_opts)
def eval_batch(s, tau, prm, dist, want_forces, plant, out):
    """Plant evaluation of B robots at (s, tau) (dynamics.forward_dynamics).

    out (B, S + 16n) row layout: ds (S) | zeta'' (2n) | f (3n) | f_c (3n) |
    f_cs (3n) | f_cm (3n) | tau_d (2n); with ``want_forces`` False only ds and tau_d
    are filled.
    Returns (status, row) as step_batch.
    """
    B, S = s.shape
    n = (S - 6) // 2
    m = 3 + 2 * n
    wk = np.empty((n, 7))
    cw = np.empty((2 * n, 5 * n + 1))
    u = np.empty(2 * n)
    o_zdd = S
    o_f = S + 2 * n
    o_fc = o_f + 3 * n
    o_fcs = o_fc + 3 * n
    o_fcm = o_fcs + 3 * n
    o_td = o_fcm + 3 * n
    for b in range(B):
        sb_ = s[b]
        row = out[b]
        if not (_finite(sb_) and _finite(tau[b])):
            return BAD_INPUT, b
        _net_torque(tau[b], prm, n, dist, u, row[o_td : o_td + 2 * n])
        ds = row[:S]
        _deriv(sb_, u, prm, n, ds, wk, cw, plant)
        if not (math.isfinite(ds[m]) and math.isfinite(ds[m + 1]) and math.isfinite(ds[m + 2])):
            return BAD_ACCEL, b
        if want_forces:
            ok = _forces(
                sb_,
                u,
                prm,
                n,
                ds,
                wk,
                row[o_f : o_f + 3 * n],
                row[o_fcs : o_fcs + 3 * n],
                row[o_fc : o_fc + 3 * n],
                row[o_zdd : o_zdd + 2 * n],
                row[o_fcm : o_fcm + 3 * n],
                plant,
            )
            if not ok:
                return BAD_FORCE, b
    return OK, -1


@njit(parallel=True, cache=True, nogil=True, error_model="numpy")
def step_batch_parallel(s0, tau, prm, h, substeps, dist, forces, plant, out, status):
    """step_batch over numba threads (prange); every robot is computed and its
    status written to ``status`` (B,). The result of each robot is the same as
    in step_batch (the robots are independent)."""
    B, S = s0.shape
    n = (S - 6) // 2
    for b in prange(B):
        sc = np.empty((7, max(S, 3 * n)))
        wk = np.empty((n, 7))
        cw = np.empty((2 * n, 5 * n + 1))
        status[b] = _step1(s0[b], tau[b], prm, h, substeps, dist, forces, plant, out[b], sc, wk, cw)
