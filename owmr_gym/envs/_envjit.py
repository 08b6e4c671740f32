"""numba kernels of the env's per-step work (issue 6), imported only when numba is used.

:meth:`owmr_gym.envs.core.EnvCore._measure_numpy` is the reference of :func:`measure`
(observation, reward, safe set), which removes ~40 small numpy calls from every
single-env step. :func:`step_torque` fuses, for the default torque action mode,
the action clip, the plant step (:func:`owmr_gym._jit_integrate.step_dispatch`, the plant's own
kernel: no physics is written here) and :func:`measure` into ONE call, so a
single-robot step pays numba's dispatch once instead of three times plus the
Python between them. It computes exactly what the unfused path computes (the
same kernels, the same order), which the tests check bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .._jit_cache import CACHE
from .._jit_integrate import scratch, step_dispatch
from .._jit_lockstep import step_rows
from .._jit_plant import _step_offsets
from ._kernels import (
    RES_ENERGY_INDEX,
    RES_ETHETA,
    RES_EX,
    RES_EY,
    RES_F_CS_NORM,
    RES_FRICTION,
    RES_KINETIC_ENERGY,
    RES_POSTURE_ERROR_NORM,
    RES_REWARD,
    RES_REWARD_ENERGY,
    RES_REWARD_FORCE,
    RES_REWARD_POSTURE,
    RES_TERMINATION,
)

__all__ = [
    "measure", "clip_actions", "clip_row", "step_torque", "step_torque_parallel", "plant_row",
    "close", "BAD_ACTION", "pack_args", "unpack", "FP_HEAD", "IP_MODE", "IP_MEND", "IP_XTRA",
    "IP_HEAD", "plant_rows", "first_failure", "SIDE_BY_SIDE_MIN", "step_torque_rows",
]  # fmt: skip

BAD_ACTION = -1  #: status of step_torque: a non-finite action (nothing computed)


@njit(cache=CACHE, nogil=True)
def measure(fo, fcs, n, flags, prm, obs, res):
    """Per row j of the full observation fo (N, 15+9n) (owmr_gym.fullobs layout) and
    f_cs (N, 3n): obs[j] (float32, clipped to +-hi), res[j] (columns RES_* of
    owmr_gym.envs._kernels: posture error (3), ||perr||, ||f_cs||, tau^T tau, kinetic
    energy, reward_posture, reward_force, reward_energy, reward, termination code,
    then the n friction utilisations |(f_ix, f_iy)| / (mu N_i)), code 0 inside the safe
    set, 1 position error, 2 speed, 3 yaw rate.
    flags: 1 tracking, 2 observe_force, 4 default observation.
    prm = (3 safe-set limits, 3 reward weights, 3 + 2n kinetic-energy weights,
    D observation bounds hi, D pool indices, n cone inverses 1 / (mu N_i))
    (:attr:`owmr_gym.envs.layout.ObsLayout.prm`)."""
    D = obs.shape[1]
    ohi = 9 + 2 * n  # after 3 limits, 3 weights, 3 + 2n kinetic weights
    oidx = ohi + D
    ocone = oidx + D
    tracking, observe_force, default_obs = flags & 1, flags & 2, flags & 4
    N = fo.shape[0]
    m = 3 + 2 * n
    ozd, otau, oxr = m + 3, m + 3 + 2 * n + 3 * n, m + 3 + 7 * n
    of = ozd + 2 * n
    oxrd, oxrdd = oxr + 3, oxr + 6
    k = 2 + (2 if tracking else 0) + (n if observe_force else 0)
    P = 2 * k + 2 * (2 + n) + 2 * n + 3 + 3 * n
    pool = np.empty(P)
    V = np.empty((k, 2))
    for j in range(N):
        th = fo[j, 2]
        c, s = math.cos(th), math.sin(th)
        e0, e1 = fo[j, 0] - fo[j, oxr], fo[j, 1] - fo[j, oxr + 1]
        de = th - fo[j, oxr + 2]
        se, ce = math.sin(de), math.cos(de)
        eth = math.atan2(se, ce)
        res[j, RES_EX], res[j, RES_EY], res[j, RES_ETHETA] = e0, e1, eth
        res[j, RES_POSTURE_ERROR_NORM] = math.sqrt(e0 * e0 + e1 * e1 + eth * eth)
        acc = 0.0
        for i in range(3 * n):
            acc += fcs[j, i] * fcs[j, i]
        res[j, RES_F_CS_NORM] = math.sqrt(acc)
        acc = 0.0
        for i in range(2 * n):
            acc += fo[j, otau + i] * fo[j, otau + i]
        res[j, RES_ENERGY_INDEX] = acc  # eq. (21)
        # kinetic energy: sum kw * w^2, w = (x', y', theta', phi_i', eta_i' + theta')
        acc = 0.0
        for i in range(3):
            acc += fo[j, m + i] * fo[j, m + i] * prm[6 + i]
        for i in range(n):
            bd = fo[j, ozd + 2 * i + 1] + fo[j, m + 2]
            acc += fo[j, ozd + 2 * i] ** 2 * prm[9 + 2 * i] + bd * bd * prm[10 + 2 * i]
        res[j, RES_KINETIC_ENERGY] = acc
        res[j, RES_REWARD_POSTURE] = -prm[3] * res[j, RES_POSTURE_ERROR_NORM]
        res[j, RES_REWARD_FORCE] = -prm[4] * res[j, RES_F_CS_NORM]
        res[j, RES_REWARD_ENERGY] = -prm[5] * res[j, RES_ENERGY_INDEX]
        res[j, RES_REWARD] = (
            res[j, RES_REWARD_POSTURE] + res[j, RES_REWARD_FORCE] + res[j, RES_REWARD_ENERGY]
        )
        vx, vy, w = fo[j, m], fo[j, m + 1], fo[j, m + 2]
        dist = math.hypot(e0, e1)
        if dist > prm[0]:
            res[j, RES_TERMINATION] = 1.0
        elif math.hypot(vx, vy) > prm[1]:
            res[j, RES_TERMINATION] = 2.0
        elif abs(w) > prm[2]:
            res[j, RES_TERMINATION] = 3.0
        else:
            res[j, RES_TERMINATION] = 0.0
        for i in range(n):  # owmr_gym.contact.friction_utilisation
            fu = math.hypot(fo[j, of + 3 * i], fo[j, of + 3 * i + 1])
            res[j, RES_FRICTION + i] = fu * prm[ocone + i]
        if not default_obs:
            continue
        V[0, 0], V[0, 1], V[1, 0], V[1, 1] = e0, e1, vx, vy
        if tracking:
            V[2, 0], V[2, 1] = fo[j, oxrd], fo[j, oxrd + 1]
            V[3, 0], V[3, 1] = fo[j, oxrdd], fo[j, oxrdd + 1]
        if observe_force:
            for i in range(n):
                V[k - n + i, 0], V[k - n + i, 1] = fcs[j, 3 * i], fcs[j, 3 * i + 1]
        for i in range(k):
            pool[i] = c * V[i, 0] + s * V[i, 1]
            pool[k + i] = c * V[i, 1] - s * V[i, 0]
        b = 2 * k
        pool[b], pool[b + 1] = s, se
        pool[b + 2 + n], pool[b + 3 + n] = c, ce
        for i in range(n):
            eta = fo[j, 4 + 2 * i]
            pool[b + 2 + i] = math.sin(eta)
            pool[b + 4 + n + i] = math.cos(eta)
        b += 4 + 2 * n
        for i in range(2 * n):
            pool[b + i] = fo[j, ozd + i]
        b += 2 * n
        pool[b], pool[b + 1], pool[b + 2] = w, fo[j, oxrd + 2], fo[j, oxrdd + 2]
        b += 3
        for i in range(3 * n):
            pool[b + i] = fcs[j, i]
        for i in range(D):
            v = pool[int(prm[oidx + i])]
            h = prm[ohi + i]
            if v > h:
                v = h
            elif v < -h:
                v = -h
            obs[j, i] = v


@njit(cache=CACHE, nogil=True, inline="always")
def clip_row(a, j, lim, out, k0):
    """out[k0 + i] = clip(a[j, i], -1, 1) * lim[i]; returns (clipped entries, all finite).
    A NaN passes the clip unchanged (the caller rejects the row)."""
    c = 0
    finite = True
    for i in range(a.shape[1]):
        v = a[j, i]
        if not math.isfinite(v):
            finite = False
        if v > 1.0:
            v, c = 1.0, c + 1
        elif v < -1.0:
            v, c = -1.0, c + 1
        out[k0 + i] = v * lim[i]
    return c, finite


@njit(cache=CACHE, nogil=True)
def clip_actions(a, lim):
    """(tau = clip(a, -1, 1) * lim, nclip[j] = clipped entries of row j, all finite)."""
    tau = np.empty_like(a)
    nclip = np.empty(a.shape[0], dtype=np.int64)
    finite = True
    for j in range(a.shape[0]):
        c, ok = clip_row(a, j, lim, tau[j], 0)
        nclip[j] = c
        finite = finite and ok
    return tau, nclip, finite


#: the packed arguments of the fused kernels (:func:`pack_args`): fp = (h, dt, rtol,
#: atol) | torque limits (2n) | plant parameters (7 + 5n) | measure parameters (mprm) |
#: extra floats; ip = ipar (substeps, dist, plant, method, max_steps) | n | flags | mode |
#: end of mprm in fp | start of the second extra float block in fp | extra ints. One
#: float and one int array instead of nine arguments: numba's dispatch cost grows with
#: the argument count, and this is the single env's hot path.
FP_HEAD = 4
IP_MODE, IP_MEND, IP_XTRA, IP_HEAD = 7, 8, 9, 10


def pack_args(fpar, lim, pprm, mprm, ipar, n, flags, mode=0, lpar=None, mpar=None, lipar=None):
    """(fp float64, ip int64): the fused kernels' packed fixed arguments (see FP_HEAD).
    fpar, ipar: ``PlantStepper.kernel_args()``; lim (2n,) torque limits; pprm the plant
    parameters; mprm the measure kernel's (``ObsLayout.prm``); the mapped kernels'
    mode and law (lpar, lipar) and action scale (mpar) (:mod:`._mapjit`)."""
    lpar = np.zeros(0) if lpar is None else lpar
    mpar = np.zeros(0) if mpar is None else mpar
    lipar = np.zeros(0, np.int64) if lipar is None else lipar
    fp = np.concatenate([fpar, lim, pprm, mprm, lpar, mpar]).astype(np.float64)
    mend = len(fpar) + len(lim) + len(pprm) + len(mprm)
    head = [*ipar, n, flags, mode, mend, mend + len(lpar)]
    ip = np.concatenate([np.array(head, np.int64), lipar]).astype(np.int64)
    return np.ascontiguousarray(fp), np.ascontiguousarray(ip)


@njit(cache=CACHE, nogil=True, inline="always")
def unpack(fp, ip):
    """(lim (2n,), pprm (7 + 5n,), mprm) of :func:`pack_args` (views)."""
    n = ip[5]
    o_pprm = FP_HEAD + 2 * n
    o_mprm = o_pprm + 7 + 5 * n
    return fp[FP_HEAD:o_pprm], fp[o_pprm:o_mprm], fp[o_mprm : ip[IP_MEND]]


@njit(cache=CACHE, nogil=True, inline="always")
def _row(j, a, x0, lim, pprm, fp, ip, ref, fo, fcs, cnt, row, sc, wk, cw, nst):
    """Row j of :func:`step_torque`: clip its action into fo's tau, then
    :func:`plant_row`. Returns the status (0, BAD_ACTION or the plant kernel's)."""
    n = ip[5]
    st = _clip_tau(j, a, lim, fo, cnt, n)
    if st != 0:
        return st
    return plant_row(j, x0[j, : 2 * n + 6], pprm, fp, ip, ref, fo, fcs, row, sc, wk, cw, nst)


@njit(cache=CACHE, nogil=True, inline="always")
def _clip_tau(j, a, lim, fo, cnt, n):
    """Row j's clipped action into fo[j]'s tau slot and its counts into cnt[j] (the
    clipped entries are the saturated motors); 0 or BAD_ACTION."""
    otau = 2 * n + 6 + 5 * n  # after state, zeta' (2n), f (3n)
    c, finite = clip_row(a, j, lim, fo[j], otau)
    if not finite:
        return BAD_ACTION
    cnt[j, 0] = c
    cnt[j, 1] = c
    return 0


@njit(cache=CACHE, nogil=True, inline="always")
def plant_row(j, s0, pprm, fp, ip, ref, fo, fcs, row, sc, wk, cw, nst):
    """Step row j's plant from the state s0 (2n+6,) under the torque already in fo[j]'s
    tau slot (scratch row, sc, wk, cw, nst), then copy state, zeta', f, f_cs and the
    reference ref[j] (9,) into fo / fcs. Returns the status (0 or the plant kernel's).
    Shared by every fused step (:func:`plant_rows` for many rows)."""
    h, dt, rtol, atol = fp[0], fp[1], fp[2], fp[3]
    substeps, dist, method = ip[0], ip[1], ip[3]  # ip[2], the plant, is FULL
    max_steps, n = ip[4], ip[5]
    Sd = s0.shape[0]
    otau = Sd + 5 * n
    st = step_dispatch(
        s0, fo[j, otau : otau + 2 * n], pprm, h, substeps, dist, True, method, dt, rtol,
        atol, max_steps, row, sc, wk, cw, nst,
    )  # fmt: skip
    if st != 0:
        return st
    _store_row(j, row, n, ref, fo, fcs)
    return 0


@njit(cache=CACHE, nogil=True, inline="always")
def _store_row(j, row, n, ref, fo, fcs):
    """The plant's out row of row j (state, f, f_cs, zeta') and ref[j] into fo / fcs."""
    Sd = 2 * n + 6
    nq = 2 * n
    of = Sd + nq
    oxr = of + 3 * n + nq
    for i in range(Sd):
        fo[j, i] = row[i]
    for i in range(3 * n):
        fo[j, of + i] = row[Sd + i]
        fcs[j, i] = row[Sd + 3 * n + i]
    for i in range(nq):
        fo[j, Sd + i] = row[Sd + 6 * n + i]
    for i in range(9):
        fo[j, oxr + i] = ref[j, i]


#: the fewest rows the env steps side by side (the ``*_rows`` kernels, :func:`plant_rows`);
#: fewer (the single env) step one at a time
SIDE_BY_SIDE_MIN = 4


@njit(cache=CACHE, nogil=True)
def plant_rows(status, x0, pprm, fp, ip, ref, fo, fcs):
    """:func:`plant_row` for every row j with status[j] == 0, the rows side by side
    (:func:`owmr_gym._jit_lockstep.step_rows`: the same bits); status[j] becomes the
    plant's status, and the rows that succeed are copied into fo / fcs."""
    N = x0.shape[0]
    n = ip[5]
    rows = np.empty(N, np.int64)
    m = np.int64(0)  # not a literal 0: numba would compile step_rows twice
    for j in range(N):
        if status[j] == 0:
            rows[m] = j
            m += 1
    out = np.empty((N, _step_offsets(n)[5]))
    st = step_rows(x0, fo, 2 * n + 6 + 5 * n, rows, m, pprm, fp[0], ip[0], ip[1], ip[3],
                   fp[1], fp[2], fp[3], ip[4], out)  # fmt: skip
    for t in range(m):
        j = rows[t]
        status[j] = st[t]
        if st[t] == 0:
            _store_row(j, out[j], n, ref, fo, fcs)


@njit(cache=CACHE, nogil=True, inline="always")
def first_failure(status):
    """(status, j) of the first row j whose status is not 0, or (0, -1)."""
    for j in range(status.shape[0]):
        if status[j] != 0:
            return status[j], j
    return 0, -1


@njit(cache=CACHE, nogil=True, inline="always")
def close(n, flags, mprm, fo, fcs, obs, res, steps, starting):
    """After every row succeeded: observation, reward and safe set (:func:`measure`),
    steps += 1, starting = False; returns the number of rows that left the safe set."""
    measure(fo, fcs, n, flags, mprm, obs, res)
    ended = 0
    for j in range(fo.shape[0]):
        steps[j] += 1
        starting[j] = False
        if res[j, RES_TERMINATION] != 0.0:
            ended += 1
    return ended


@njit(cache=CACHE, nogil=True)
def step_torque(a, x0, fp, ip, ref, fo, fcs, obs, res, cnt, steps, starting):
    """One control period of N robots in the torque action mode, into fresh outputs.

    a (N, 2n) actions in [-1, 1] (clipped as :func:`clip_actions`), x0 (N, 15+9n) the
    full observations at the start of the period (only their states, the first 2n + 6
    columns, are read); fp, ip the packed fixed arguments (:func:`pack_args`: the plant
    must be "full": :func:`owmr_gym._jit.step_dispatch` steps the full plant, and the
    arguments of :func:`measure`); ref (N, 9) the reference (xi_r, xi_r', xi_r'') at the
    END of the period.

    Writes fo (N, 15+9n) (owmr_gym.fullobs layout: new state, zeta', f, tau,
    reference), fcs (N, 3n), obs and res as :func:`measure`, cnt (N, 2) clipped
    entries per row (twice: the saturated motors are the clipped entries); on success
    only, adds 1 to steps (N,) (int64, the caller's step counters) and clears starting
    (N,) (bool, the caller's episode-start flags).

    Returns (status, value): (0, number of rows that left the safe set) on
    success, (BAD_ACTION, j) if row j's action is not finite, or the plant
    kernel's status and row j (the first failing row; rows run in order). Reads no output
    before writing it and writes nothing else, so on failure the caller's
    state is untouched.
    """
    n = ip[5]
    lim, pprm, mprm = unpack(fp, ip)
    row, sc, wk, cw, nst = scratch(2 * n + 6, n)
    for j in range(x0.shape[0]):
        st = _row(j, a, x0, lim, pprm, fp, ip, ref, fo, fcs, cnt, row, sc, wk, cw, nst)
        if st != 0:
            return st, j
    return 0, close(n, ip[6], mprm, fo, fcs, obs, res, steps, starting)


@njit(cache=CACHE, nogil=True)
def step_torque_rows(a, x0, fp, ip, ref, fo, fcs, obs, res, cnt, steps, starting):
    """:func:`step_torque` with the plant of all rows side by side (:func:`plant_rows`):
    the same results and status (the first failing row's), the actions clipped first.
    For SIDE_BY_SIDE_MIN rows or more (a kernel of its own, so that the single env
    does not compile it)."""
    n = ip[5]
    N = x0.shape[0]
    lim, pprm, mprm = unpack(fp, ip)
    status = np.empty(N, np.int64)
    for j in range(N):
        status[j] = _clip_tau(j, a, lim, fo, cnt, n)
    plant_rows(status, x0, pprm, fp, ip, ref, fo, fcs)
    st, j = first_failure(status)
    if st != 0:
        return st, j
    return 0, close(n, ip[6], mprm, fo, fcs, obs, res, steps, starting)


@njit(parallel=True, cache=CACHE, nogil=True)
def step_torque_parallel(a, x0, fp, ip, ref, fo, fcs, obs, res, cnt, steps, starting):
    """:func:`step_torque` with the rows on numba's threads (prange): the same results
    (the robots are independent), every row computed; the status of the first failing
    row, if any (then nothing else is written: no measure, steps or flags)."""
    N = x0.shape[0]
    n = ip[5]
    lim, pprm, mprm = unpack(fp, ip)
    status = np.zeros(N, dtype=np.int64)
    for j in prange(N):
        row, sc, wk, cw, nst = scratch(2 * n + 6, n)
        status[j] = _row(j, a, x0, lim, pprm, fp, ip, ref, fo, fcs, cnt, row, sc, wk, cw, nst)
    st, j = first_failure(status)
    if st != 0:
        return st, j
    return 0, close(n, ip[6], mprm, fo, fcs, obs, res, steps, starting)
