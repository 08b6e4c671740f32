"""numba kernels of the plant's equations, one robot at a time (issue 6): the scalar
twins of the numpy reference in :mod:`owmr_gym.dynamics` (``_zeta_dot_and_a``,
``_accel_full``, ``_force_full``, ``_internal``, ``_tau_d``) and
:mod:`owmr_gym.kinematics`, one function per equation: :func:`_wheel` (eq. 3 and its
time derivative, the rows of Jbar), :func:`_accel` (eq. 5), :func:`_accel_compact`
(eq. 6-7), :func:`_forces` (eq. 5 per wheel and eq. 9-11), :func:`_net_torque` (eq. 20).

It is not a bitwise transcription: it takes cos/sin of beta_i by the addition formulas,
multiplies by reciprocals and sums in its own order, so on the full plant it agrees with
the reference to 1e-12 (relative), which ``tests/test_fast.py`` and
``tests/test_adaptive.py`` check on random batches. The compact plant's kernel solves
by Cholesky of A A^T instead of LAPACK's LU; it agrees with the reference to
eps * cond(A A^T), so ``backend="auto"`` does not use it.

Layouts (one robot, n wheels, S = 2n + 6): ``prm`` (7 + 5n,) = :func:`pack_params`: r, d,
D, m0, I0, I_wb, I_bw, alpha_1..alpha_n, tau_L (2n), cos alpha_i (n), sin alpha_i (n);
``dist``, ``plant``: the codes of :class:`~owmr_gym._spec.Disturbance`,
:class:`~owmr_gym._spec.Plant`; the output rows: :func:`owmr_gym._spec.step_row_offsets`
and :func:`~owmr_gym._spec.eval_row_offsets`, compiled here as :func:`_step_offsets`,
:func:`_eval_offsets`. The integrators are in :mod:`owmr_gym._jit_integrate`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._jit_cache import NJIT_OPTS
from ._spec import (
    BLOWUP_LIMIT,
    Disturbance,
    Method,
    Plant,
    Status,
    eval_row_offsets,
    step_row_offsets,
)

__all__ = ["pack_params"]  # the kernels are private: the entry points are in _jit_batch

OK, BAD_INPUT, BLOWUP, BAD_ACCEL, BAD_FORCE, MAX_STEPS, STEP_UNDERFLOW = (int(c) for c in Status)
RK4, DOP853 = int(Method.RK4), int(Method.DOP853)
FULL, COMPACT = int(Plant.FULL), int(Plant.COMPACT)
NO_DIST, DEADZONE = int(Disturbance.NONE), int(Disturbance.DEADZONE)

_opts = NJIT_OPTS

#: step_row_offsets, eval_row_offsets (owmr_gym._spec) compiled: the one definition of
#: the output rows' layouts
_step_offsets = njit(inline="always", **_opts)(step_row_offsets)
_eval_offsets = njit(inline="always", **_opts)(eval_row_offsets)


def pack_params(p) -> np.ndarray:
    """``prm`` vector of a RobotParams (see the module docstring)."""
    head = [p.r, p.d, p.D, p.m0, p.I0, p.I_wb, p.I_bw]
    a = p.alpha_arr
    parts = [head, a, p.tau_L, np.cos(a), np.sin(a)]
    return np.ascontiguousarray(np.concatenate(parts), dtype=np.float64)


@njit(**_opts)
def _net_torque(tau, prm, n, dist, u, tau_d):
    """u = tau - tau_d (eq. 20, the three readings of dynamics._tau_d)."""
    off = 7 + n
    for k in range(2 * n):
        t = tau[k]
        sg = 1.0 if t > 0.0 else (-1.0 if t < 0.0 else 0.0)
        if dist == NO_DIST:
            td = 0.0
        elif dist == DEADZONE:
            td = sg * min(abs(t), prm[off + k])  # dead zone
        else:
            td = -sg * prm[off + k]  # eq. (20) as printed
        tau_d[k] = td
        u[k] = t - td


@njit(inline="always", **_opts)
def _wheel(s, i, prm, n, ct, st, xd, yd, td, ir, id_, D, Dr, Dd, div):
    """Wheel i at state s: (cb, sb, phi_d, eta_d, a_phi, a_eta, p0, p1, p2, b0, b1, b2, ce,
    se): :func:`_wheel_at` with cos/sin eta_i of s and cos/sin alpha_i of prm."""
    eta = s[4 + 2 * i]
    return _wheel_at(math.cos(eta), math.sin(eta), prm[7 + 3 * n + i], prm[7 + 4 * n + i], ct,
                     st, xd, yd, td, ir, id_, D, Dr, Dd, prm[0], prm[1], div)  # fmt: skip


@njit(inline="always", **_opts)
def _wheel_at(ce, se, ca, sa, ct, st, xd, yd, td, ir, id_, D, Dr, Dd, r, d, div):
    """Wheel i from ce, se = cos/sin eta_i, ca, sa = cos/sin alpha_i, ct, st = cos/sin
    theta and xi' = (xd, yd, td): (cb, sb, phi_d, eta_d, a_phi, a_eta, p0, p1, p2, b0, b1,
    b2, ce, se).

    cos/sin of beta_i = alpha_i + eta_i + theta by the addition formulas: 2n + 2 trig
    calls instead of 4n.
    phi_i', eta_i' (eq. 3) and a = Jbar' xi' (its time derivative), as
    kinematics._zeta_dot_and_a; (p0, p1, p2) = j_phi_i and (b0, b1, b2) = j_beta_i =
    j_eta_i + e_3, the rows of Jbar (eq. 2-3, kinematics._wheel_rows). ir, id_ = 1/r,
    1/d, Dr, Dd = D/r, D/d: reciprocals, since multiplications are cheaper (the full
    plant, ``div`` False); ``div`` True divides by r and d instead, the rounding the
    compact plant's kernel has always had (owmr reproduce's compact rows are pinned to
    it to 1e-12). The same equations either way; the branch folds away when inlined.
    No array and no call: the rows-side-by-side evaluation (:mod:`._jit_lockstep`) runs
    it for many robots in one vectorised loop."""
    cat = ca * ct - sa * st
    sat = sa * ct + ca * st
    cb = cat * ce - sat * se
    sb = sat * ce + cat * se
    u_par = cb * xd + sb * yd
    u_perp = sb * xd - cb * yd
    if div:
        phi_d = -(u_par + D * se * td) / r
        beta_d = (u_perp - D * ce * td) / d
        eta_d = beta_d - td
        a_phi = (u_perp * beta_d - D * ce * eta_d * td) / r
        a_eta = (u_par * beta_d + D * se * eta_d * td) / d
        return (cb, sb, phi_d, eta_d, a_phi, a_eta, -cb / r, -sb / r, -D / r * se, sb / d,
                -cb / d, -D / d * ce, ce, se)  # fmt: skip
    phi_d = -(u_par + D * se * td) * ir
    beta_d = (u_perp - D * ce * td) * id_
    eta_d = beta_d - td
    a_phi = (u_perp * beta_d - D * ce * eta_d * td) * ir
    a_eta = (u_par * beta_d + D * se * eta_d * td) * id_
    p0 = -cb * ir
    p1 = -sb * ir
    p2 = -Dr * se
    b0 = sb * id_
    b1 = -cb * id_
    b2 = -Dd * ce
    return cb, sb, phi_d, eta_d, a_phi, a_eta, p0, p1, p2, b0, b1, b2, ce, se


@njit(inline="always", **_opts)
def _add_wheel(acc, p0, p1, p2, b0, b1, b2, a_phi, a_eta, u_phi, u_eta, I_wb, I_bw):
    """Eq. (5) reduced to xi'': wheel i's terms added to acc = (M00, M01, M02, M11, M12,
    M22, r0, r1, r2), the reduced mass matrix Jbar^T M_zeta Jbar (upper triangle) and the
    right-hand side; u_phi, u_eta the wheel's net torques. Returns the new acc."""
    M00, M01, M02, M11, M12, M22, r0, r1, r2 = acc
    M00 += I_wb * (p0 * p0) + I_bw * (b0 * b0)
    M01 += I_wb * (p0 * p1) + I_bw * (b0 * b1)
    M02 += I_wb * (p0 * p2) + I_bw * (b0 * b2)
    M11 += I_wb * (p1 * p1) + I_bw * (b1 * b1)
    M12 += I_wb * (p1 * p2) + I_bw * (b1 * b2)
    M22 += I_wb * (p2 * p2) + I_bw * (b2 * b2)
    cr = u_phi - I_wb * a_phi
    ia = I_bw * a_eta
    r0 += p0 * cr + b0 * u_eta - b0 * ia
    r1 += p1 * cr + b1 * u_eta - b1 * ia
    r2 += p2 * cr + (b2 - 1.0) * u_eta - b2 * ia
    return M00, M01, M02, M11, M12, M22, r0, r1, r2


@njit(inline="always", **_opts)
def _xi_ddot(acc, m0, I0):
    """xi'' = M_red^-1 rhs from the summed wheel terms acc (:func:`_add_wheel`) and the
    body's m0, I0: the closed-form symmetric 3x3 inverse (kinematics._inv3_sym)."""
    M00, M01, M02, M11, M12, M22, r0, r1, r2 = acc
    M00 += m0
    M11 += m0
    M22 += I0
    c00 = M11 * M22 - M12 * M12
    c01 = M02 * M12 - M01 * M22
    c02 = M01 * M12 - M02 * M11
    c11 = M00 * M22 - M02 * M02
    c12 = M01 * M02 - M00 * M12
    c22 = M00 * M11 - M01 * M01
    idet = 1.0 / (M00 * c00 + M01 * c01 + M02 * c02)
    return (
        (c00 * r0 + c01 * r1 + c02 * r2) * idet,
        (c01 * r0 + c11 * r1 + c12 * r2) * idet,
        (c02 * r0 + c12 * r1 + c22 * r2) * idet,
    )


@njit(**_opts)
def _accel(s, u, prm, n, ds, wk, cw):
    """Full plant (eq. 5, all three rows): ds = (xi', zeta', xi'') into ``ds``.

    Also leaves per wheel in ``wk`` (n, 7): cos b, sin b, a_phi, a_eta, cos eta, sin eta
    (what :func:`_forces` reads), and returns nothing; xi'' is ds[S-3:]. ``cw`` is
    unused: the signature of :func:`_accel_compact`, so that either can be the ``deriv``
    of the integrators. (Not inlined into the integrators: 5-7 % faster periods, but the
    13 copies nearly doubled the kernels' compile time.) The equations are
    :func:`_wheel_at`, :func:`_add_wheel` and :func:`_xi_ddot`, which
    :func:`owmr_gym._jit_lockstep.accel_block` runs for many robots at once.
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
    acc = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for i in range(n):
        cb, sb, phi_d, eta_d, a_phi, a_eta, p0, p1, p2, b0, b1, b2, ce, se = _wheel(
            s, i, prm, n, ct, st, xd, yd, td, ir, id_, D, Dr, Dd, False
        )
        ds[3 + 2 * i] = phi_d
        ds[4 + 2 * i] = eta_d
        wk[i, 0] = cb
        wk[i, 1] = sb
        wk[i, 2] = a_phi
        wk[i, 3] = a_eta
        wk[i, 4] = ce
        wk[i, 5] = se
        acc = _add_wheel(acc, p0, p1, p2, b0, b1, b2, a_phi, a_eta, u[2 * i], u[2 * i + 1],
                         I_wb, I_bw)  # fmt: skip
    xdd, ydd, tdd = _xi_ddot(acc, prm[3], prm[4])
    ds[0] = xd
    ds[1] = yd
    ds[2] = td
    ds[m] = xdd
    ds[m + 1] = ydd
    ds[m + 2] = tdd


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
    ir = 1.0 / r
    id_ = 1.0 / d
    Dr = D / r
    Dd = D / d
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
        cb, sb, phi_d, eta_d, a_phi, a_eta, j0, j1, j2, k0, k1, k2, _ce, _se = _wheel(
            s, i, prm, n, ct, st, xd, yd, td, ir, id_, D, Dr, Dd, True
        )
        ds[3 + 2 * i] = phi_d
        ds[4 + 2 * i] = eta_d
        wk[i, 0] = cb
        wk[i, 1] = sb
        wk[i, 2] = a_phi
        wk[i, 3] = a_eta
        # rows of M_zeta Jbar for this wheel (j_eta = j_beta - e_3)
        p0 = I_wb * j0
        p1 = I_wb * j1
        p2 = I_wb * j2
        e0 = I_bw * k0
        e1 = I_bw * k1
        e2 = I_bw * (k2 - 1.0)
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
def _forces(s, u, prm, n, ds, wk, f, fcs, fc, zdd, fcm, plant):
    """After the plant evaluation (_accel or _accel_compact) at (s, u), with the ``wk`` it
    left: f (full: eq. 5 per wheel, closed-form P_i^-T; compact: the eq. (7) solution
    left in wk[:, 4:7]),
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
        cb, sb, a_phi, a_eta = wk[i, 0], wk[i, 1], wk[i, 2], wk[i, 3]
        if plant == FULL:  # cos/sin eta_i as _accel left them (the same calls at s)
            ce, se = wk[i, 4], wk[i, 5]
        else:
            eta = s[4 + 2 * i]
            ce = math.cos(eta)
            se = math.sin(eta)
        phi_dd = (-cb / r) * x0 + (-sb / r) * x1 + (-D / r * se) * x2 + a_phi
        beta_dd = (sb / d) * x0 + (-cb / d) * x1 + (-D / d * ce) * x2 + a_eta
        if plant == FULL:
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
def _blown(s):
    """True if the state is not finite or |s| exceeds BLOWUP_LIMIT somewhere."""
    for j in range(s.shape[0]):
        v = s[j]
        if not (math.isfinite(v) and abs(v) <= BLOWUP_LIMIT):
            return True
    return False
