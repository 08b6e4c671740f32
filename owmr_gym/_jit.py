"""numba kernels: the fast path of the plant (issue 6).

This module is the ONE sanctioned second implementation of the plant's hot path. It
restates the numpy reference in :mod:`owmr_gym.dynamics` (``_zeta_dot_and_a``,
``_accel_full``, ``_force_full``, ``_internal``, ``_tau_d``) and :mod:`owmr_gym.integrate`
(``_rk4`` and ``_dop853``, the zero-order hold and the work quadrature) as scalar code,
so that one robot pays no numpy per-call overhead. It is not a bitwise transcription:
it takes cos/sin of beta_i by the addition formulas, multiplies by reciprocals and sums
in its own order, so on the full plant it agrees with the reference to 1e-12 (relative),
which ``tests/test_fast.py`` and ``tests/test_adaptive.py`` check on random batches. The
compact plant (``_compact``, eq. 6-7) has a kernel too (Cholesky of A A^T instead of
LAPACK's LU; it agrees with the reference to eps * cond(A A^T), so ``backend="auto"``
does not use it). The numpy code stays the reference and the documentation of the
equations; each equation has one function here (:func:`_wheel`: eq. 3 and its time
derivative, and the rows of Jbar; :func:`_accel`: eq. 5; :func:`_accel_compact`:
eq. 6-7; :func:`_forces`: eq. 5 per wheel and eq. 9-11; :func:`_net_torque`: eq. 20).

Nothing here validates shapes or options: :class:`owmr_gym._spec.PlantSpec` and the
dispatch in :mod:`owmr_gym.backend` do. The kernels do check finiteness and report it
as an integer status (:class:`owmr_gym._spec.Status`) that the caller turns into
``ValueError`` / ``NumericalError``.

Layouts (one robot, n wheels, S = 2n + 6):

- ``prm`` (7 + 5n,): r, d, D, m0, I0, I_wb, I_bw, alpha_1..alpha_n, tau_L (2n),
  cos alpha_i (n), sin alpha_i (n); the ``*_rows`` batch kernels take one such row per
  robot, prm (B, 7 + 5n), robot b stepping with prm[b] (``randomize``, issue 14)
- ``dist``, ``plant``, ``method``: the codes of :class:`~owmr_gym._spec.Disturbance`,
  :class:`~owmr_gym._spec.Plant`, :class:`~owmr_gym._spec.Method`
- step output row: :func:`owmr_gym._spec.step_row_offsets` (state | f | f_cs | zeta' |
  tau_d | work), the same function compiled here as :func:`_step_offsets`
- method RK4: :func:`_step1`; DOP853: :func:`_step1_dop853` (adaptive,
  integrate._dop853 is its reference)

Importing this module imports numba; the kernels compile on first call and are cached
on disk (``cache=True``: later processes load them). Where the cache goes: numba's
own choice (``NUMBA_CACHE_DIR``, else ``__pycache__`` beside this file, else numba's
user-wide cache directory); when none of those is writable (a read-only install with
a read-only home) this module points ``NUMBA_CACHE_DIR`` at a per-user directory under
the system's temporary directory, and when even that fails it compiles without a
cache. Either fallback is said once on stderr; caching never makes an import fail.
The first compilation in a process that finds no cache prints one line on stderr.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile

import numpy as np

from ._spec import (
    BLOWUP_LIMIT,
    ERR_EXP,
    LAST_STRETCH,
    MAX_FACTOR,
    MIN_FACTOR,
    MIN_STEP_FRACTION,
    SAFETY,
    Disturbance,
    Method,
    Plant,
    Status,
    dop853_tableau,
    eval_row_offsets,
    step_row_offsets,
)

__all__ = [
    "CACHE",
    "pack_params",
    "scratch",
    "step_dispatch",
    "step_one",
    "step_one_dop853",
    "step_batch",
    "step_batch_parallel",
    "step_batch_rows",
    "step_batch_rows_parallel",
    "eval_batch",
    "STEP_ONE",
    "STEP_ONE_DOP853",
    "STEP_BATCH",
    "STEP_BATCH_PARALLEL",
    "STEP_BATCH_ROWS",
    "STEP_BATCH_ROWS_PARALLEL",
    "EVAL_BATCH",
]


def _say(msg: str) -> None:
    print(f"owmr_gym: {msg}", file=sys.stderr, flush=True)


def _can_cache_here() -> bool:
    """Whether numba finds a writable cache location for this file by itself (its
    locators in order: NUMBA_CACHE_DIR, __pycache__ beside the file, the user-wide
    cache directory), tried by decorating a probe with cache=True."""
    from numba import njit

    def _probe():  # pragma: no cover - never called
        return 0

    try:
        njit(cache=True)(_probe)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return False
    return True


def _setup_cache() -> bool:
    """Make caching work or switch it off (module docstring); True if kernels cache."""
    if _can_cache_here():
        return True
    if not os.environ.get("NUMBA_CACHE_DIR"):
        uid = os.getuid() if hasattr(os, "getuid") else os.getpid()
        d = os.path.join(tempfile.gettempdir(), f"owmr_gym-numba-cache-{uid}")
        try:
            os.makedirs(d, mode=0o700, exist_ok=True)
        except OSError:
            pass
        else:
            import numba.core.config as ncfg

            os.environ["NUMBA_CACHE_DIR"] = d
            ncfg.CACHE_DIR = d
            if _can_cache_here():
                _say(
                    "neither the package directory nor the user cache directory is "
                    f"writable; caching the compiled kernels in {d} (NUMBA_CACHE_DIR)"
                )
                return True
            del os.environ["NUMBA_CACHE_DIR"]
            ncfg.CACHE_DIR = ""
    _say(
        "no writable cache directory for the compiled kernels (set NUMBA_CACHE_DIR to a "
        "writable one); compiling them without a cache, in every process"
    )
    return False


#: whether the kernels are cached on disk (see the module docstring)
CACHE = _setup_cache()


def _announce_compilation() -> None:
    """Print one line when numba first compiles (not loads from cache) a kernel of
    owmr_gym in this process: a listener on numba's public ``numba:compile`` event."""
    from numba.core import event

    class _Once(event.Listener):
        done = False

        def on_start(self, ev):
            if self.done:
                return
            disp = ev.data.get("dispatcher") if isinstance(ev.data, dict) else None
            mod = getattr(getattr(disp, "py_func", None), "__module__", "") or ""
            if mod.startswith("owmr_gym"):
                self.done = True
                where = "cached for later runs" if CACHE else "not cached (see above)"
                _say(f"compiling the plant kernels, once, (10-30 s on 2 cores; {where}) ...")

        def on_end(self, ev):
            pass

    event.register("numba:compile", _Once())


_announce_compilation()

from numba import njit, prange  # noqa: E402  (after the cache set-up)

OK, BAD_INPUT, BLOWUP, BAD_ACCEL, BAD_FORCE, MAX_STEPS, STEP_UNDERFLOW = (int(c) for c in Status)
RK4, DOP853 = int(Method.RK4), int(Method.DOP853)
FULL, COMPACT = int(Plant.FULL), int(Plant.COMPACT)
NO_DIST, DEADZONE = int(Disturbance.NONE), int(Disturbance.DEADZONE)

# DOP853 tableau and step control: the ONE definition is in owmr_gym._spec
# (scipy.integrate.DOP853's public attributes); numba freezes them as constants.
_DA, _DB, _DC, _DE3, _DE5 = dop853_tableau()

_opts = {"cache": CACHE, "nogil": True, "error_model": "numpy"}
#: the options of every kernel here and in owmr_gym.envs._envjit
NJIT_OPTS = dict(_opts)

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
    """Wheel i at state s: (cb, sb, phi_d, eta_d, a_phi, a_eta, p0, p1, p2, b0, b1, b2).

    cos/sin of beta_i = alpha_i + eta_i + theta by the addition formulas (cos/sin
    alpha_i are in prm; ct, st = cos/sin theta): 2n + 2 trig calls instead of 4n.
    phi_i', eta_i' (eq. 3) and a = Jbar' xi' (its time derivative), as
    kinematics._zeta_dot_and_a; (p0, p1, p2) = j_phi_i and (b0, b1, b2) = j_beta_i =
    j_eta_i + e_3, the rows of Jbar (eq. 2-3, kinematics._wheel_rows). ir, id_ = 1/r,
    1/d, Dr, Dd = D/r, D/d: reciprocals, since multiplications are cheaper (the full
    plant, ``div`` False); ``div`` True divides by r and d instead, the rounding the
    compact plant's kernel has always had (owmr reproduce's compact rows are pinned to
    it to 1e-12). The same equations either way; the branch folds away when inlined."""
    eta = s[4 + 2 * i]
    ce = math.cos(eta)
    se = math.sin(eta)
    ca = prm[7 + 3 * n + i]
    sa = prm[7 + 4 * n + i]
    cat = ca * ct - sa * st
    sat = sa * ct + ca * st
    cb = cat * ce - sat * se
    sb = sat * ce + cat * se
    u_par = cb * xd + sb * yd
    u_perp = sb * xd - cb * yd
    if div:
        r, d = prm[0], prm[1]
        phi_d = -(u_par + D * se * td) / r
        beta_d = (u_perp - D * ce * td) / d
        eta_d = beta_d - td
        a_phi = (u_perp * beta_d - D * ce * eta_d * td) / r
        a_eta = (u_par * beta_d + D * se * eta_d * td) / d
        return (cb, sb, phi_d, eta_d, a_phi, a_eta, -cb / r, -sb / r, -D / r * se, sb / d,
                -cb / d, -D / d * ce)  # fmt: skip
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
    return cb, sb, phi_d, eta_d, a_phi, a_eta, p0, p1, p2, b0, b1, b2


@njit(**_opts)
def _accel(s, u, prm, n, ds, wk, cw):
    """Full plant (eq. 5, all three rows): ds = (xi', zeta', xi'') into ``ds``.

    Also leaves per wheel in ``wk`` (n, 6): cos b, sin b, a_phi, a_eta, and
    returns nothing; xi'' is ds[S-3:]. ``cw`` is unused: the signature of
    :func:`_accel_compact`, so that either can be the ``deriv`` of the integrators.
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
        cb, sb, phi_d, eta_d, a_phi, a_eta, p0, p1, p2, b0, b1, b2 = _wheel(
            s, i, prm, n, ct, st, xd, yd, td, ir, id_, D, Dr, Dd, False
        )
        ds[3 + 2 * i] = phi_d
        ds[4 + 2 * i] = eta_d
        wk[i, 0] = cb
        wk[i, 1] = sb
        wk[i, 2] = a_phi
        wk[i, 3] = a_eta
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
        cb, sb, phi_d, eta_d, a_phi, a_eta, j0, j1, j2, k0, k1, k2 = _wheel(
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
    """After the plant evaluation (_accel or _accel_compact) at (s, u): f (full: eq. 5
    per wheel, closed-form P_i^-T; compact: the eq. (7) solution left in wk[:, 4:7]),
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
def _blown(s):
    """True if the state is not finite or |s| exceeds BLOWUP_LIMIT somewhere."""
    for j in range(s.shape[0]):
        v = s[j]
        if not (math.isfinite(v) and abs(v) <= BLOWUP_LIMIT):
            return True
    return False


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
def dop853_stage_input(y, h, sc, st, tmp):
    """tmp = y + h sum_q a[st, q] sc[q] (q < st): the input of DOP853 stage st + 1."""
    S = y.shape[0]
    for j in range(S):
        tmp[j] = 0.0
    for q in range(st):
        a = _DA[st, q]
        if a != 0.0:
            for j in range(S):
                tmp[j] = tmp[j] + a * sc[q, j]
    for j in range(S):
        tmp[j] = y[j] + h * tmp[j]


@njit(inline="always", **_opts)
def dop853_solution(y, h, sc, tmp, yn):
    """tmp = sum_q b_q sc[q] (the B-weighted slope), yn = y + h tmp: the 8th-order step."""
    S = y.shape[0]
    for j in range(S):
        tmp[j] = 0.0
    for q in range(12):
        b = _DB[q]
        if b != 0.0:
            for j in range(S):
                tmp[j] = tmp[j] + b * sc[q, j]
    for j in range(S):
        yn[j] = y[j] + h * tmp[j]


@njit(inline="always", **_opts)
def dop853_error(y, yn, sc, h, rtol, atol):
    """Hairer's combined 5th/3rd-order error estimate of the step y -> yn (RMS norm scaled
    by atol + rtol max(|y|, |yn|)); NaN if yn or the FSAL slope sc[12] is not finite."""
    S = y.shape[0]
    n5 = 0.0
    n3 = 0.0
    finite = True
    for j in range(S):
        e5 = 0.0
        e3 = 0.0
        for q in range(13):
            c5 = _DE5[q]
            if c5 != 0.0:
                e5 = e5 + c5 * sc[q, j]
            c3 = _DE3[q]
            if c3 != 0.0:
                e3 = e3 + c3 * sc[q, j]
        ay = abs(y[j])
        ayn = abs(yn[j])
        scale = atol + rtol * (ay if ay >= ayn else ayn)
        a5 = e5 / scale
        a3 = e3 / scale
        n5 = n5 + a5 * a5
        n3 = n3 + a3 * a3
        finite = finite and math.isfinite(yn[j]) and math.isfinite(sc[12, j])
    den = n5 + 0.01 * n3
    err = 0.0 if den == 0.0 else h * n5 / math.sqrt(den * S)
    return err if finite else math.nan


@njit(inline="always", **_opts)
def dop853_factor(err, rejected):
    """Step-size factor after a step with error ``err``: growth capped (none right after a
    rejection) when accepted (err < 1), shrink floored otherwise (NaN -> the floor)."""
    if err < 1.0:
        g = math.inf if err == 0.0 else SAFETY * err**ERR_EXP
        fac = g if g < MAX_FACTOR else MAX_FACTOR
        if rejected and fac > 1.0:
            fac = 1.0
        return fac
    g = SAFETY * err**ERR_EXP
    return g if g > MIN_FACTOR else MIN_FACTOR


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


# --------------------------------------------------------------------------- #
# Entry points called by owmr_gym.backend (and owmr_gym.envs._envjit)
# --------------------------------------------------------------------------- #
# The integrators above take the plant evaluation as an argument (``deriv``: _accel or
# _accel_compact) and are inlined into the entry points below (inline="always"), so
# ``deriv`` is a compile-time constant there: each entry point exists once per plant and
# numba compiles only the plant that is used (the envs and backend="auto" never compile
# the compact plant), and every entry point stays cacheable (a function value passed to
# a call that is not inlined would be a "dynamic global", which numba cannot cache). The
# tuples at the end index the entry points by Plant code.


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


@njit(**_opts)
def step_one(s0, tau, prm, h, substeps, dist, forces):
    """One robot by RK4 on the full plant: returns (out row, status); see _step1.
    (Kept to the RK4 arguments: numba's dispatch cost grows with the argument count and
    this is the single-env hot path; :func:`step_one_dop853` is the adaptive twin.)"""
    S = s0.shape[0]
    out, sc, wk, cw, _cnt = scratch(S, (S - 6) // 2)
    st = _step1(s0, tau, prm, h, substeps, dist, forces, FULL, _accel, out, sc, wk, cw)
    return out, st


@njit(**_opts)
def step_one_compact(s0, tau, prm, h, substeps, dist, forces):
    """:func:`step_one` on the compact plant."""
    S = s0.shape[0]
    out, sc, wk, cw, _cnt = scratch(S, (S - 6) // 2)
    st = _step1(s0, tau, prm, h, substeps, dist, forces, COMPACT, _accel_compact, out, sc, wk,
                cw)  # fmt: skip
    return out, st


@njit(**_opts)
def step_one_dop853(s0, tau, prm, dt, h0, rtol, atol, max_steps, dist, forces):
    """One robot by DOP853 on the full plant: returns (out row, status, cnt (2,)
    accepted/rejected steps); see _step1_dop853."""
    S = s0.shape[0]
    out, sc, wk, cw, cnt = scratch(S, (S - 6) // 2)
    st = _step1_dop853(s0, tau, prm, dt, h0, rtol, atol, max_steps, dist, forces, FULL, _accel,
                       out, sc, wk, cw, cnt)  # fmt: skip
    return out, st, cnt


@njit(**_opts)
def step_one_dop853_compact(s0, tau, prm, dt, h0, rtol, atol, max_steps, dist, forces):
    """:func:`step_one_dop853` on the compact plant."""
    S = s0.shape[0]
    out, sc, wk, cw, cnt = scratch(S, (S - 6) // 2)
    st = _step1_dop853(s0, tau, prm, dt, h0, rtol, atol, max_steps, dist, forces, COMPACT,
                       _accel_compact, out, sc, wk, cw, cnt)  # fmt: skip
    return out, st, cnt


@njit(inline="always", **_opts)
def _batch(one, s0, tau, prm, h, substeps, dist, forces, method, dt, rtol, atol, max_steps, out,
           cnt):  # fmt: skip
    """B robots through ``one`` (step_dispatch or its compact twin), in order."""
    B, S = s0.shape
    _row, sc, wk, cw, _cnt = scratch(S, (S - 6) // 2)
    for b in range(B):
        st = one(
            s0[b], tau[b], prm, h, substeps, dist, forces, method, dt, rtol, atol, max_steps,
            out[b], sc, wk, cw, cnt[b],
        )  # fmt: skip
        if st != OK:
            return st, b
    return OK, -1


@njit(**_opts)
def step_batch(s0, tau, prm, h, substeps, dist, forces, method, dt, rtol, atol, max_steps, out,
               cnt):  # fmt: skip
    """B robots on the full plant: s0 (B, S), tau (B, 2n), out (B, width), cnt (B, 2)
    int64. Returns (status, row) of the first failing robot (status OK, row -1 if none);
    rows after a failure are not computed."""
    return _batch(step_dispatch, s0, tau, prm, h, substeps, dist, forces, method, dt, rtol,
                  atol, max_steps, out, cnt)  # fmt: skip


@njit(**_opts)
def step_batch_compact(s0, tau, prm, h, substeps, dist, forces, method, dt, rtol, atol,
                       max_steps, out, cnt):  # fmt: skip
    """:func:`step_batch` on the compact plant."""
    return _batch(_step_dispatch_compact, s0, tau, prm, h, substeps, dist, forces, method, dt,
                  rtol, atol, max_steps, out, cnt)  # fmt: skip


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


@njit(parallel=True, **_opts)
def step_batch_parallel(s0, tau, prm, h, substeps, dist, forces, method, dt, rtol, atol,
                        max_steps, out, cnt, status):  # fmt: skip
    """step_batch over numba threads (prange); every robot is computed and its
    status written to ``status`` (B,). The result of each robot is the same as
    in step_batch (the robots are independent)."""
    B, S = s0.shape
    n = (S - 6) // 2
    for b in prange(B):
        _row, sc, wk, cw, _cnt = scratch(S, n)
        status[b] = step_dispatch(
            s0[b], tau[b], prm, h, substeps, dist, forces, method, dt, rtol, atol, max_steps,
            out[b], sc, wk, cw, cnt[b],
        )  # fmt: skip


@njit(parallel=True, **_opts)
def step_batch_parallel_compact(s0, tau, prm, h, substeps, dist, forces, method, dt, rtol,
                                atol, max_steps, out, cnt, status):  # fmt: skip
    """:func:`step_batch_parallel` on the compact plant."""
    B, S = s0.shape
    n = (S - 6) // 2
    for b in prange(B):
        _row, sc, wk, cw, _cnt = scratch(S, n)
        status[b] = _step_dispatch_compact(
            s0[b], tau[b], prm, h, substeps, dist, forces, method, dt, rtol, atol, max_steps,
            out[b], sc, wk, cw, cnt[b],
        )  # fmt: skip


@njit(inline="always", **_opts)
def _batch_rows(one, s0, tau, prm, h, substeps, dist, forces, method, dt, rtol, atol, max_steps,
                out, cnt):  # fmt: skip
    """:func:`_batch` with one parameter row per robot: prm (B, 7 + 5n), robot b steps with
    prm[b] (a C-contiguous row: the same ``one`` specialisation as the shared-params batch,
    so robot b's numbers are those of a one-robot step_batch call with prm[b])."""
    B, S = s0.shape
    _row, sc, wk, cw, _cnt = scratch(S, (S - 6) // 2)
    for b in range(B):
        st = one(
            s0[b], tau[b], prm[b], h, substeps, dist, forces, method, dt, rtol, atol, max_steps,
            out[b], sc, wk, cw, cnt[b],
        )  # fmt: skip
        if st != OK:
            return st, b
    return OK, -1


@njit(**_opts)
def step_batch_rows(s0, tau, prm, h, substeps, dist, forces, method, dt, rtol, atol, max_steps,
                    out, cnt):  # fmt: skip
    """:func:`step_batch` (full plant) with per-robot parameters prm (B, 7 + 5n)."""
    return _batch_rows(step_dispatch, s0, tau, prm, h, substeps, dist, forces, method, dt, rtol,
                       atol, max_steps, out, cnt)  # fmt: skip


@njit(**_opts)
def step_batch_rows_compact(s0, tau, prm, h, substeps, dist, forces, method, dt, rtol, atol,
                            max_steps, out, cnt):  # fmt: skip
    """:func:`step_batch_rows` on the compact plant."""
    return _batch_rows(_step_dispatch_compact, s0, tau, prm, h, substeps, dist, forces, method,
                       dt, rtol, atol, max_steps, out, cnt)  # fmt: skip


@njit(parallel=True, **_opts)
def step_batch_rows_parallel(s0, tau, prm, h, substeps, dist, forces, method, dt, rtol, atol,
                             max_steps, out, cnt, status):  # fmt: skip
    """:func:`step_batch_parallel` with per-robot parameters prm (B, 7 + 5n)."""
    B, S = s0.shape
    n = (S - 6) // 2
    for b in prange(B):
        _row, sc, wk, cw, _cnt = scratch(S, n)
        status[b] = step_dispatch(
            s0[b], tau[b], prm[b], h, substeps, dist, forces, method, dt, rtol, atol, max_steps,
            out[b], sc, wk, cw, cnt[b],
        )  # fmt: skip


@njit(parallel=True, **_opts)
def step_batch_rows_parallel_compact(s0, tau, prm, h, substeps, dist, forces, method, dt, rtol,
                                     atol, max_steps, out, cnt, status):  # fmt: skip
    """:func:`step_batch_rows_parallel` on the compact plant."""
    B, S = s0.shape
    n = (S - 6) // 2
    for b in prange(B):
        _row, sc, wk, cw, _cnt = scratch(S, n)
        status[b] = _step_dispatch_compact(
            s0[b], tau[b], prm[b], h, substeps, dist, forces, method, dt, rtol, atol, max_steps,
            out[b], sc, wk, cw, cnt[b],
        )  # fmt: skip


#: the entry points by Plant code (owmr_gym._spec.Plant: 0 full, 1 compact)
STEP_ONE = (step_one, step_one_compact)
STEP_ONE_DOP853 = (step_one_dop853, step_one_dop853_compact)
STEP_BATCH = (step_batch, step_batch_compact)
STEP_BATCH_PARALLEL = (step_batch_parallel, step_batch_parallel_compact)
STEP_BATCH_ROWS = (step_batch_rows, step_batch_rows_compact)
STEP_BATCH_ROWS_PARALLEL = (step_batch_rows_parallel, step_batch_rows_parallel_compact)
EVAL_BATCH = (eval_batch, eval_batch_compact)
