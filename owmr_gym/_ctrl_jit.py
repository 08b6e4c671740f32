"""numba kernels of the reference control laws (issue 10): PD+, inverse dynamics, IFC.

The compiled twins of ``baselines.pdplus`` (eq. 13), ``baselines.inverse_dynamics``
(eq. 17) and ``baselines.ifc`` (eq. 19, eq. 11, eq. 7), which stay the reference and
the documentation of the laws. A law arrives as packed arrays
(:meth:`owmr_gym.control_law.LawSpec.kernel_args`: ``lpar`` float64, ``lipar`` int64,
layout there). The rows of Jbar and Jbar' xi' come from the plant's one numba function
of eq. (3) (:func:`owmr_gym._jit._wheel`) and the eq. (7) estimate from the compact
plant's kernel (:func:`owmr_gym._jit.eval_batch_compact`), so no equation of the plant
is restated here. They agree with the numpy controllers to 1e-12 (relative); the eq.
(7) estimate to eps * cond(A A^T) (~1e-11), as that kernel does.

Shapes: one robot, n wheels, full observation row fo (15 + 9n,) (owmr_gym.fullobs
layout), packed integrators (k,) (motion first, then the integral of f_cs (3n)).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._jit import NJIT_OPTS, _wheel, eval_batch_compact
from ._spec import Disturbance, eval_row_offsets
from .control_law import Law, LawFlag

__all__ = ["law_row", "law_batch", "law_scratch", "null_project"]

PDPLUS, INVDYN = int(Law.PDPLUS), int(Law.INVDYN)
WRAP, IFC, ESTIMATED = int(LawFlag.WRAP), int(LawFlag.IFC), int(LawFlag.ESTIMATED)
CONTROLLABLE, NULL_TORQUE = int(LawFlag.CONTROLLABLE), int(LawFlag.NULL_TORQUE)
NO_DIST = int(Disturbance.NONE)
#: singular values of B below this fraction of the largest are dropped (baselines.ifc)
RANK_TOL = 1e-9

_eval_offsets = njit(inline="always", **NJIT_OPTS)(eval_row_offsets)


@njit(inline="always", **NJIT_OPTS)
def jbar_rows(s, prm, n, Jb, a, cb, sb):
    """Jbar (2n, 3) (eq. 2-3), a = Jbar' xi' (2n,) and cos/sin beta_i (n,) at the state
    s (its first 2n + 6 entries), into the outputs (from :func:`owmr_gym._jit._wheel`)."""
    r, d, D = prm[0], prm[1], prm[2]
    m = 3 + 2 * n
    ct, st = math.cos(s[2]), math.sin(s[2])
    for i in range(n):
        c, s_, _pd, _ed, a_phi, a_eta, p0, p1, p2, b0, b1, b2, _ce, _se = _wheel(
            s, i, prm, n, ct, st, s[m], s[m + 1], s[m + 2], 1.0 / r, 1.0 / d, D, D / r,
            D / d, False,
        )  # fmt: skip
        Jb[2 * i, 0], Jb[2 * i, 1], Jb[2 * i, 2] = p0, p1, p2
        Jb[2 * i + 1, 0], Jb[2 * i + 1, 1], Jb[2 * i + 1, 2] = b0, b1, b2 - 1.0  # j_eta
        a[2 * i], a[2 * i + 1] = a_phi, a_eta
        cb[i], sb[i] = c, s_


@njit(inline="always", **NJIT_OPTS)
def inv_gram(Jb, G):
    """G = (Jbar^T Jbar)^-1 (3, 3) by cofactors (kinematics._inv3_sym)."""
    a = b = c = e = f = i = 0.0
    for k in range(Jb.shape[0]):
        x0, x1, x2 = Jb[k, 0], Jb[k, 1], Jb[k, 2]
        a += x0 * x0
        b += x0 * x1
        c += x0 * x2
        e += x1 * x1
        f += x1 * x2
        i += x2 * x2
    c00, c01, c02 = e * i - f * f, c * f - b * i, b * f - c * e
    c11, c12, c22 = a * i - c * c, b * c - a * f, a * e - b * b
    det = a * c00 + b * c01 + c * c02
    G[0, 0], G[0, 1], G[0, 2] = c00 / det, c01 / det, c02 / det
    G[1, 0], G[1, 1], G[1, 2] = c01 / det, c11 / det, c12 / det
    G[2, 0], G[2, 1], G[2, 2] = c02 / det, c12 / det, c22 / det


@njit(inline="always", **NJIT_OPTS)
def null_project(Jb, G, v, out):
    """out = N v, N = 1 - Jbar (Jbar^T Jbar)^-1 Jbar^T the projector onto Ker(Jbar^T)
    (kinematics.null_projector); Jb (2n, 3), G its inverse Gram matrix, v, out (2n,)."""
    w0 = w1 = w2 = 0.0
    for k in range(Jb.shape[0]):
        w0 += Jb[k, 0] * v[k]
        w1 += Jb[k, 1] * v[k]
        w2 += Jb[k, 2] * v[k]
    g0 = G[0, 0] * w0 + G[0, 1] * w1 + G[0, 2] * w2
    g1 = G[1, 0] * w0 + G[1, 1] * w1 + G[1, 2] * w2
    g2 = G[2, 0] * w0 + G[2, 1] * w1 + G[2, 2] * w2
    for k in range(Jb.shape[0]):
        out[k] = v[k] - (Jb[k, 0] * g0 + Jb[k, 1] * g1 + Jb[k, 2] * g2)


@njit(inline="always", **NJIT_OPTS)
def _internal(f, th, prm, n, fcs):
    """f_cs = Pr_s Qhat^T f (3n,) from f (3n,) (eq. 9-11, dynamics._internal)."""
    D = prm[2]
    mx = my = mt = 0.0
    for i in range(n):
        ang = prm[7 + i] + th
        fx, fy = f[3 * i], f[3 * i + 1]
        tz = f[3 * i + 2] - D * math.sin(ang) * fx + D * math.cos(ang) * fy  # Q_i^T f_i
        fcs[3 * i], fcs[3 * i + 1], fcs[3 * i + 2] = fx, fy, tz
        mx += fx
        my += fy
        mt += tz
    mx /= n
    my /= n
    mt /= n
    for i in range(n):
        fcs[3 * i] -= mx
        fcs[3 * i + 1] -= my
        fcs[3 * i + 2] -= mt


@njit(**NJIT_OPTS)
def _controllable(fcs, th, prm, n, Jb, G, cb, sb):
    """fcs <- Pc fcs, Pc the projector onto Im(B), B = d f_cs / d tau restricted to
    Ker(Jbar^T) (baselines.ifc.controllable_projector). On the full plant a null-space
    torque leaves xi'' unchanged, so df_i = P_i^-T (du_phi, du_beta) (eq. 5) and
    B N^T = L N with L the (3n, 2n) map du -> df_cs: the same image and singular values
    as the reference's B on an orthonormal basis of Ker(Jbar^T)."""
    r, d = prm[0], prm[1]
    nq = 2 * n
    Bm = np.zeros((3 * n, nq))
    col = np.empty(nq)
    e = np.zeros(nq)
    df = np.zeros(3 * n)
    dcs = np.empty(3 * n)
    for j in range(nq):
        e[j] = 1.0
        null_project(Jb, G, e, col)  # N e_j
        e[j] = 0.0
        for i in range(n):
            up, ub = col[2 * i], col[2 * i + 1]
            df[3 * i] = -cb[i] * up / r + sb[i] * ub / d
            df[3 * i + 1] = -sb[i] * up / r - cb[i] * ub / d
            df[3 * i + 2] = -ub
        _internal(df, th, prm, n, dcs)
        for k in range(3 * n):
            Bm[k, j] = dcs[k]
    U, S, _ = np.linalg.svd(Bm, full_matrices=False)
    smax = 0.0
    for q in range(S.shape[0]):
        smax = max(smax, S[q])
    proj = np.zeros(3 * n)
    for q in range(S.shape[0]):
        if S[q] > RANK_TOL * smax:
            c = 0.0
            for k in range(3 * n):
                c += U[k, q] * fcs[k]
            for k in range(3 * n):
                proj[k] += U[k, q] * c
    for k in range(3 * n):
        fcs[k] = proj[k]


@njit(inline="always", **NJIT_OPTS)
def law_scratch(n):
    """:func:`law_row`'s work space for n wheels (allocated once per batch, not per row):
    Jb (2n, 3), a (2n,), cos / sin beta (n,), G (3, 3), f and f_cs (3n,), the internal
    force torque and its null-space projection (2n,)."""
    nq = 2 * n
    return (np.empty((nq, 3)), np.empty(nq), np.empty(n), np.empty(n), np.empty((3, 3)),
            np.empty(3 * n), np.empty(3 * n), np.empty(nq), np.empty(nq))  # fmt: skip


@njit(**NJIT_OPTS)
def law_row(fo, ints, new, tau, j, lpar, lipar, w):
    """One robot's torque tau (2n,) [N m] and new integrators new (k,) from its full
    observation fo (15+9n,) and integrators ints (k,) (read only), row j of its batch
    (for a per-robot Omega); w the work space (:func:`law_scratch`). Returns True if tau
    and new are finite."""
    law, n, flags, rows = lipar[0], lipar[1], lipar[2], lipar[3]
    km, og, omz, oom, oprm = lipar[5], lipar[6], lipar[7], lipar[8], lipar[9]
    dt = lpar[0]
    prm = lpar[oprm : oprm + 7 + 5 * n]
    nq = 2 * n
    S = nq + 6
    m = 3 + nq
    ozd, of = S, S + nq
    otau = of + 3 * n
    oxr = otau + nq
    Jb, a, cb, sb, G, f, fcs, ts, tn = w
    jbar_rows(fo, prm, n, Jb, a, cb, sb)
    inv_gram(Jb, G)
    e0, e1, e2 = fo[0] - fo[oxr], fo[1] - fo[oxr + 1], fo[2] - fo[oxr + 2]
    if flags & WRAP:
        e2 = math.atan2(math.sin(e2), math.cos(e2))
    k0, k1, k2 = lpar[og], lpar[og + 1], lpar[og + 2]
    d0, d1, d2 = lpar[og + 3], lpar[og + 4], lpar[og + 5]
    if law == PDPLUS:  # Eq. (13): tau_m = -J^T (Kp xi_e + Kd xi') - G zeta'
        v0, v1, v2 = k0 * e0 + d0 * fo[m], k1 * e1 + d1 * fo[m + 1], k2 * e2 + d2 * fo[m + 2]
        w0 = G[0, 0] * v0 + G[0, 1] * v1 + G[0, 2] * v2
        w1 = G[1, 0] * v0 + G[1, 1] * v1 + G[1, 2] * v2
        w2 = G[2, 0] * v0 + G[2, 1] * v1 + G[2, 2] * v2
        for k in range(nq):
            tau[k] = (
                -(Jb[k, 0] * w0 + Jb[k, 1] * w1 + Jb[k, 2] * w2) - lpar[og + 6 + k] * fo[ozd + k]
            )
    else:  # Eq. (17): tau_m = M_zeta (Jbar (xi_r'' - Kd xi_e' - Kp xi_e - Ki I) + Jbar' xi')
        i0, i1, i2 = ints[0] + e0 * dt, ints[1] + e1 * dt, ints[2] + e2 * dt
        new[0], new[1], new[2] = i0, i1, i2
        ki0, ki1, ki2 = lpar[og + 6], lpar[og + 7], lpar[og + 8]
        c0 = fo[oxr + 6] - d0 * (fo[m] - fo[oxr + 3]) - k0 * e0 - ki0 * i0
        c1 = fo[oxr + 7] - d1 * (fo[m + 1] - fo[oxr + 4]) - k1 * e1 - ki1 * i1
        c2 = fo[oxr + 8] - d2 * (fo[m + 2] - fo[oxr + 5]) - k2 * e2 - ki2 * i2
        for k in range(nq):
            tau[k] = lpar[omz + k] * (Jb[k, 0] * c0 + Jb[k, 1] * c1 + Jb[k, 2] * c2 + a[k])
    if flags & IFC:
        if flags & ESTIMATED:  # Eq. (7): the compact model at (s_k, tau_{k-1}), no disturbance
            s2 = np.empty((1, S))
            t2 = np.empty((1, nq))
            for k in range(S):
                s2[0, k] = fo[k]
            for k in range(nq):
                t2[0, k] = fo[otau + k]
            offs = _eval_offsets(n)
            out = np.empty((1, offs[6]))
            # an int64, not the literal: the plant's eq. (5) kernels compile once, not twice
            st, _b = eval_batch_compact(s2, t2, prm, np.int64(NO_DIST), True, out)
            for k in range(3 * n):
                f[k] = out[0, offs[1] + k] if st == 0 else np.nan
        else:
            for k in range(3 * n):
                f[k] = fo[of + k]
        _internal(f, fo[2], prm, n, fcs)  # Eq. (11): f_cs = Pr_s Qhat^T f
        if flags & CONTROLLABLE:
            _controllable(fcs, fo[2], prm, n, Jb, G, cb, sb)
        r, d = prm[0], prm[1]
        oo = oom + (j * 3 * n if rows > 0 else 0)
        for i in range(n):
            # Eq. (19): F_cs = -Omega int f_cs; tau_s = P^T Qhat^-T F_cs per wheel (Q_i^-T
            # keeps the x, y parts, P_i^T(1:2, :) has a zero third column)
            q0 = -lpar[oo + 3 * i] * (ints[km + 3 * i] + fcs[3 * i] * dt)
            q1 = -lpar[oo + 3 * i + 1] * (ints[km + 3 * i + 1] + fcs[3 * i + 1] * dt)
            for c in range(3):
                new[km + 3 * i + c] = ints[km + 3 * i + c] + fcs[3 * i + c] * dt
            ts[2 * i] = -r * cb[i] * q0 - r * sb[i] * q1
            ts[2 * i + 1] = d * sb[i] * q0 - d * cb[i] * q1
        if flags & NULL_TORQUE:
            null_project(Jb, G, ts, tn)
            for k in range(nq):
                ts[k] = tn[k]
        for k in range(nq):
            tau[k] += ts[k]  # Eq. (12): tau = tau_m + tau_s
    ok = True
    for k in range(nq):
        ok = ok and math.isfinite(tau[k])
    for k in range(new.shape[0]):
        ok = ok and math.isfinite(new[k])
    return ok


@njit(**NJIT_OPTS)
def law_batch(fo, ints, starting, tau, new, lpar, lipar):
    """:func:`law_row` for every row: fo (N, 15+9n), ints (N, k) (read only; the rows
    with starting (N,) bool True start from zero), into tau (N, 2n) and new (N, k).
    Returns the number of rows whose result is not finite."""
    N, k = ints.shape
    zero = np.zeros(k)
    w = law_scratch(lipar[1])
    bad = 0
    for j in range(N):
        src = zero if starting[j] else ints[j]
        if not law_row(fo[j], src, new[j], tau[j], j, lpar, lipar, w):
            bad += 1
    return bad
