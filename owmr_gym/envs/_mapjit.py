"""numba kernels of the fused residual and wrench steps (issue 10).

:func:`step_mapped` is :func:`owmr_gym.envs._envjit.step_torque` for the other action
modes: per robot it maps the action to the torque as :mod:`owmr_gym.envs.actions` does
(the numpy reference), clips it and counts the saturated motors as
:func:`owmr_gym.envs.actions.torques`, steps the plant (:func:`._envjit.plant_row`) and
measures, in ONE call per env step. The fixed arguments arrive packed
(:func:`._envjit.pack_args`: the law's lpar and the action scale mpar are fp's extra
float blocks, the law's lipar ip's extra ints). The modes (``ip[IP_MODE]``):

- RESIDUAL_FULL: tau = b + clip(a) * residual_scale * torque_limit;
- RESIDUAL_NULL: tau = b + alpha N u, u = clip(a) * residual_scale * torque_limit,
  alpha = :func:`~owmr_gym.envs.actions.null_alpha` against b, then the ulp clip;
  b = tau_ref, or with CLIPPED_BASE added to the mode code (``residual_base="clipped"``)
  b = clip(tau_ref) to +-torque_limit (a motor whose tau_ref is beyond its limit and
  whose torque ends at it counts as saturated, as in :func:`.actions.torques`);
- RESIDUAL_CAP: tau = clip(tau_ref, -c, c), c = max(0, torque_limit + min(0, u)), u as
  above; the saturated count is the motors the cap cuts (abs(tau_ref) > c);
- RESIDUAL_BLEND: tau = tau_ref + (1 + clip(a)) / 2 (tau_B - tau_ref) per motor, tau_B
  the second law's torque (``residual_space="blend"``); b = that blend, clipped with
  CLIPPED_BASE. The packed law block holds both laws: lpar = lpar_A | lpar_B, lipar =
  lipar_A | lipar_B with B's offsets shifted by len(lpar_A) (B reads the period dt at
  lpar[0], A's: one env dt), and the integrators are one array per row, A's width
  lipar_A[4] first, then B's;
- WRENCH (v2, the projector): tau = J^T w + N u, w the body wrench clip(a[:3]) *
  wrench_limit rotated to the world frame, u = clip(a[3:]) * null_limit (eq. 4).

tau_ref is the reference controller's compiled law (:func:`owmr_gym._ctrl_jit.law_row`)
on the row's full observation and integrators (rows with the episode-start flag start
from zero). N = 1 - Jbar (Jbar^T Jbar)^-1 Jbar^T at the row's state with the plant's
parameters. Agrees with the numpy path to 1e-12 (tests/test_ctrl_jit_env.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .._ctrl_jit import inv_gram, jbar_rows, law_row, law_scratch, null_project
from .._jit_cache import CACHE
from .._jit_integrate import scratch
from ._envjit import (
    BAD_ACTION,
    IP_HEAD,
    IP_MEND,
    IP_MODE,
    IP_XTRA,
    clip_row,
    close,
    first_failure,
    plant_row,
    plant_rows,
)
from ._envjit import unpack as _unpack

__all__ = [
    "step_mapped", "step_mapped_rows", "step_mapped_parallel", "torques_mapped",
    "RESIDUAL_FULL", "RESIDUAL_NULL", "WRENCH", "RESIDUAL_CAP", "RESIDUAL_BLEND", "CLIPPED_BASE",
    "BAD_CONTROL", "LAW_INTS",
]  # fmt: skip

RESIDUAL_FULL, RESIDUAL_NULL, WRENCH, RESIDUAL_CAP = 0, 1, 2, 3  #: mode codes (ip[IP_MODE])
CLIPPED_BASE = 4  #: added to a residual mode code: the residual's base is clip(tau_ref)
RESIDUAL_BLEND = 8  #: a mode code too (CLIPPED_BASE may be added)
LAW_INTS = 10  #: the length of one law's lipar (control_law.LIPAR)
BAD_CONTROL = -2  #: status: the controller's torque is not finite (nothing written)


@njit(cache=CACHE, nogil=True, inline="always")
def _torque(j, mode, a, x0, s0, ints, zero, starting, lim, pprm, lpar, lipar, mpar, t, new,
            cnt, buf, v, Jb, G, za, cb, sb, tb, lw):  # fmt: skip
    """Row j's torque into t (2n,) (a view of fo's tau slot) and its counts into cnt[j]
    (clipped entries, saturated motors); new[j] the controller's new integrators. x0[j]
    is the row's full observation, s0 its state (2n + 6,). Returns 0, BAD_ACTION or
    BAD_CONTROL. tb (2n,) scratch: the raw tau_ref of a clipped base, a blend's tau_B; lw
    the law's work space."""
    nq = lim.shape[0]
    n = nq // 2
    clipped = (mode & CLIPPED_BASE) != 0  # residual_base="clipped"
    if clipped:
        mode = mode - CLIPPED_BASE
    c, finite = clip_row(a, j, mpar, buf, 0)  # clip(a) * (scale | wrench and null limits)
    if not finite:
        return BAD_ACTION
    cnt[j, 0] = c
    if mode == RESIDUAL_NULL or mode == WRENCH:  # Jbar and its Gram inverse at the state
        jbar_rows(s0, pprm, n, Jb, za, cb, sb)
        inv_gram(Jb, G)
    if mode == WRENCH:
        th = s0[2]
        ct, st = math.cos(th), math.sin(th)
        w0 = ct * buf[0] - st * buf[1]  # body wrench -> world frame
        w1 = st * buf[0] + ct * buf[1]
        w2 = buf[2]
        g0 = G[0, 0] * w0 + G[0, 1] * w1 + G[0, 2] * w2
        g1 = G[1, 0] * w0 + G[1, 1] * w1 + G[1, 2] * w2
        g2 = G[2, 0] * w0 + G[2, 1] * w1 + G[2, 2] * w2
        null_project(Jb, G, buf[3:], v)
        for k in range(nq):  # Eq. (4): tau = J^T w + N u, J^T = Jbar (Jbar^T Jbar)^-1
            t[k] = (Jb[k, 0] * g0 + Jb[k, 1] * g1 + Jb[k, 2] * g2) + v[k]
    elif mode == RESIDUAL_BLEND:  # actions.ResidualMap: tau_ref + w (tau_B - tau_ref)
        src = zero if starting[j] else ints[j]
        ka = lipar[4]
        nw = new[j]
        if not law_row(x0[j], src[:ka], nw[:ka], t, j, lpar, lipar, lw):
            return BAD_CONTROL
        if not law_row(x0[j], src[ka:], nw[ka:], tb, j, lpar, lipar[LAW_INTS:], lw):
            return BAD_CONTROL
        for k in range(nq):
            t[k] = t[k] + 0.5 * (1.0 + buf[k]) * (tb[k] - t[k])
            if not math.isfinite(t[k]):  # two finite laws whose blend overflows, as numpy
                return BAD_CONTROL
        if clipped:
            for k in range(nq):
                tb[k] = t[k]
                t[k] = max(min(t[k], lim[k]), -lim[k])
    else:
        src = zero if starting[j] else ints[j]
        if not law_row(x0[j], src, new[j], t, j, lpar, lipar, lw):
            return BAD_CONTROL
        if mode == RESIDUAL_CAP:  # actions.ResidualMap._capped: tau_ref within the cap
            s = 0
            for k in range(nq):
                ck = max(lim[k] + min(buf[k], 0.0), 0.0)
                if abs(t[k]) > ck:
                    s += 1
                t[k] = max(min(t[k], ck), -ck)
            cnt[j, 1] = s
            return 0
        if clipped:  # the base within the limits (tau_ref is finite here)
            for k in range(nq):
                tb[k] = t[k]
                t[k] = max(min(t[k], lim[k]), -lim[k])
        if mode == RESIDUAL_FULL:
            for k in range(nq):
                t[k] = t[k] + buf[k]
        else:  # actions.null_alpha: the largest alpha in [0, 1] keeping tau_ref + alpha v inside
            null_project(Jb, G, buf, v)
            alpha = 1.0
            inside = True
            for k in range(nq):
                inside = inside and abs(t[k]) <= lim[k]
                if v[k] != 0.0:
                    room = lim[k] - t[k] if v[k] > 0.0 else lim[k] + t[k]
                    alpha = min(alpha, room / abs(v[k]))
            if not (inside and alpha > 0.0):
                alpha = 0.0
            for k in range(nq):
                x = t[k] + alpha * v[k]
                if inside:  # the ulp clip of actions.ResidualMap
                    x = max(min(x, lim[k]), -lim[k])
                t[k] = x
    s = 0
    for k in range(nq):  # actions.torques: count, then clip to the limits
        if abs(t[k]) > lim[k] or (clipped and abs(tb[k]) > lim[k] and abs(t[k]) >= lim[k]):
            s += 1
        t[k] = max(min(t[k], lim[k]), -lim[k])
    cnt[j, 1] = s
    return 0


@njit(cache=CACHE, nogil=True, inline="always")
def _work(Sd, n, width, na):
    """Per-thread scratch of one row: zeros (k,), buf (A,), v (2n,), Jb (2n, 3), G (3, 3),
    a (2n,), cos / sin beta (n,), tb (2n,), the law's work space (law_scratch)."""
    nq = 2 * n
    return (np.zeros(width), np.empty(na), np.empty(nq), np.empty((nq, 3)), np.empty((3, 3)),
            np.empty(nq), np.empty(n), np.empty(n), np.empty(nq), law_scratch(n))  # fmt: skip


@njit(cache=CACHE, nogil=True, inline="always")
def _dims(x0, ip):
    """(N rows, n wheels, state size 2n + 6, mode code, the tau column in fo)."""
    n = ip[5]
    Sd = 2 * n + 6
    return x0.shape[0], n, Sd, ip[IP_MODE], Sd + 5 * n


@njit(cache=CACHE, nogil=True, inline="always")
def _unpack_mapped(fp, ip):
    """(lim, pprm, mprm, lpar, lipar, mpar) of the packed arguments (views)."""
    lim, pprm, mprm = _unpack(fp, ip)
    return lim, pprm, mprm, fp[ip[IP_MEND] : ip[IP_XTRA]], ip[IP_HEAD:], fp[ip[IP_XTRA] :]


@njit(cache=CACHE, nogil=True, inline="always")
def _mapped_row(j, a, x0, ints, starting, fp, ip, ref, fo, fcs, new, cnt, dims, law, w, sr):
    """Row j of the row-by-row kernels: its torque (:func:`_torque`, into fo's tau
    columns), then its plant (:func:`._envjit.plant_row`); the status. dims, law, w, sr:
    (n, Sd, mode, otau), (lim, pprm, lpar, lipar, mpar), :func:`_work`'s and
    :func:`scratch`'s tuples."""
    n, Sd, mode, otau = dims
    lim, pprm, lpar, lipar, mpar = law
    zero, buf, v, Jb, G, za, cb, sb, tb, lw = w
    row, sc, wk, cw, nst = sr
    s0 = x0[j, :Sd]
    st = _torque(j, mode, a, x0, s0, ints, zero, starting, lim, pprm, lpar, lipar, mpar,
                 fo[j, otau : otau + 2 * n], new, cnt, buf, v, Jb, G, za, cb, sb, tb,
                 lw)  # fmt: skip
    if st == 0:
        st = plant_row(j, s0, pprm, fp, ip, ref, fo, fcs, row, sc, wk, cw, nst)
    return st


@njit(cache=CACHE, nogil=True)
def step_mapped(a, x0, ints, fp, ip, ref, fo, fcs, obs, res, cnt, new, steps, starting):
    """One control period of N robots in the residual or wrench mode, into fresh outputs.

    a (N, A) actions; x0 (N, 15+9n) the full observations at the start of the period
    (the residual law reads them; the wrench mode only their states), ints (N, k) the
    controller's integrators (read only); fp, ip the packed fixed arguments
    (:func:`._envjit.pack_args`, mode ip[IP_MODE]; the extra blocks: lpar, lipar the law
    (:meth:`owmr_gym.control_law.LawSpec.kernel_args`), mpar (A,) the action scale:
    residual_scale * torque_limit, or (wrench_limit (3), null_limit (2n))); ref as
    :func:`._envjit.step_torque`.

    Writes fo, fcs, obs, res as step_torque, cnt (N, 2) the clipped entries and the
    saturated motors, new (N, k) the integrators after the step; on success only, adds
    1 to steps and clears starting. Returns (status, value): (0, rows that left the safe
    set), or (BAD_ACTION / BAD_CONTROL / the plant's status, j) for the first failing
    row j; then the caller's state is untouched (it reruns the general path)."""
    N, n, Sd, mode, otau = _dims(x0, ip)
    lim, pprm, mprm, lpar, lipar, mpar = _unpack_mapped(fp, ip)
    dims, law = (n, Sd, mode, otau), (lim, pprm, lpar, lipar, mpar)
    sr = scratch(Sd, n)
    w = _work(Sd, n, ints.shape[1], a.shape[1])
    for j in range(N):
        st = _mapped_row(j, a, x0, ints, starting, fp, ip, ref, fo, fcs, new, cnt, dims, law,
                         w, sr)  # fmt: skip
        if st != 0:
            return st, j
    return 0, close(n, ip[6], mprm, fo, fcs, obs, res, steps, starting)


@njit(cache=CACHE, nogil=True)
def step_mapped_rows(a, x0, ints, fp, ip, ref, fo, fcs, obs, res, cnt, new, steps, starting):
    """:func:`step_mapped` with the plant of all rows side by side
    (:func:`._envjit.plant_rows`): the same results and status (the first failing row's),
    every row's torque first. For SIDE_BY_SIDE_MIN rows or more (a kernel of its own, so
    that the single env does not compile it)."""
    N, n, Sd, mode, otau = _dims(x0, ip)
    lim, pprm, mprm, lpar, lipar, mpar = _unpack_mapped(fp, ip)
    zero, buf, v, Jb, G, za, cb, sb, tb, lw = _work(Sd, n, ints.shape[1], a.shape[1])
    status = np.empty(N, np.int64)
    for j in range(N):
        status[j] = _torque(j, mode, a, x0, x0[j, :Sd], ints, zero, starting, lim, pprm, lpar,
                            lipar, mpar, fo[j, otau : otau + 2 * n], new, cnt, buf, v, Jb, G,
                            za, cb, sb, tb, lw)  # fmt: skip
    plant_rows(status, x0, pprm, fp, ip, ref, fo, fcs)
    st, j = first_failure(status)
    if st != 0:
        return st, j
    return 0, close(n, ip[6], mprm, fo, fcs, obs, res, steps, starting)


@njit(parallel=True, cache=CACHE, nogil=True)
def step_mapped_parallel(a, x0, ints, fp, ip, ref, fo, fcs, obs, res, cnt, new, steps,
                         starting):  # fmt: skip
    """:func:`step_mapped` with the rows on numba's threads (prange): the same results,
    every row computed; the status of the first failing row, if any (then nothing else
    is written: no measure, steps or flags)."""
    N, n, Sd, mode, otau = _dims(x0, ip)
    lim, pprm, mprm, lpar, lipar, mpar = _unpack_mapped(fp, ip)
    dims, law = (n, Sd, mode, otau), (lim, pprm, lpar, lipar, mpar)
    status = np.zeros(N, dtype=np.int64)
    for j in prange(N):
        sr = scratch(Sd, n)  # per row: the threads share nothing
        w = _work(Sd, n, ints.shape[1], a.shape[1])
        status[j] = _mapped_row(j, a, x0, ints, starting, fp, ip, ref, fo, fcs, new, cnt,
                                dims, law, w, sr)  # fmt: skip
    st, j = first_failure(status)
    if st != 0:
        return st, j
    return 0, close(n, ip[6], mprm, fo, fcs, obs, res, steps, starting)


@njit(cache=CACHE, nogil=True)
def torques_mapped(a, x0, ints, fp, ip, starting, tau, cnt, new, status):
    """The torque map of :func:`step_mapped` alone, for the general path (a step of some
    rows, or after a failed fused step): per row j, tau[j], cnt[j], new[j] and
    status[j] (0, BAD_ACTION or BAD_CONTROL), every row computed. The same inlined code
    as the fused step, so both paths give the same numbers bit for bit."""
    N = x0.shape[0]
    n = ip[5]
    Sd = 2 * n + 6
    mode = ip[IP_MODE]
    lim, pprm, _mprm, lpar, lipar, mpar = _unpack_mapped(fp, ip)
    zero, buf, v, Jb, G, za, cb, sb, tb, lw = _work(Sd, n, ints.shape[1], a.shape[1])
    for j in range(N):
        status[j] = _torque(j, mode, a, x0, x0[j, :Sd], ints, zero, starting, lim, pprm, lpar,
                            lipar, mpar, tau[j], new, cnt, buf, v, Jb, G, za, cb,
                            sb, tb, lw)  # fmt: skip
