"""The measurement at the end of a step: observation, posture error, forces, energy,
rewards and the safe set, as numpy; the reference of the numba kernel
:func:`owmr_gym.envs._envjit.measure` (tests/test_env_physics.py checks they agree).

Result record ``res`` (N, res_width(n)), columns named once in
:mod:`owmr_gym.envs._kernels` (``RES_*``, shared with the kernel; :data:`RES` gives them
as labels); its column RES_TERMINATION is the termination code, named by
:data:`TERMINATION_REASONS`, and the n columns from RES_FRICTION on are the wheels'
friction utilisation.
"""

from __future__ import annotations

import numpy as np

from ._kernels import (
    RES_ENERGY_INDEX,
    RES_F_CS_NORM,
    RES_FRICTION,
    RES_KINETIC_ENERGY,
    RES_POSTURE_ERROR,
    RES_POSTURE_ERROR_NORM,
    RES_REWARD,
    RES_REWARD_ENERGY,
    RES_REWARD_FORCE,
    RES_REWARD_POSTURE,
    RES_TERMINATION,
    res_width,
)
from .layout import ObsLayout

__all__ = ["RES", "TERMINATION_REASONS", "NUMERICAL_ERROR", "REFERENCE_ERROR", "measure_numpy",
           "reasons"]  # fmt: skip

#: the scalar columns of the per-row result array ``res`` (then n friction utilisations)
RES = ("posture_error x", "y", "theta", "posture_error_norm", "f_cs_norm", "energy_index",
       "kinetic_energy", "reward_posture", "reward_force", "reward_energy", "reward",
       "code")  # fmt: skip
NUMERICAL_ERROR = -1  #: code: the plant blew up (owmr_gym.NumericalError)
REFERENCE_ERROR = -2  #: code: the reference xi_r(t) or its derivatives turned non-finite
#: termination code -> reason (0: not terminated); 1-3 are the kernel's safe-set codes
TERMINATION_REASONS = {
    0: "",
    1: "position_error",
    2: "speed",
    3: "yaw_rate",
    NUMERICAL_ERROR: "numerical_error",
    REFERENCE_ERROR: "reference_error",
}


def reasons(res: np.ndarray) -> np.ndarray:
    """(N,) object array of termination reasons ("" for none) from the termination column."""
    reason = np.full(len(res), "", dtype=object)
    code = res[:, RES_TERMINATION]
    for j in np.flatnonzero(code):
        reason[j] = TERMINATION_REASONS[int(code[j])]
    return reason


def measure_numpy(fo: np.ndarray, fcs: np.ndarray, lay: ObsLayout) -> tuple[np.ndarray, np.ndarray]:
    """(obs (N, D) float32, res (N, 12 + n)) at full observations fo (N, 15+9n) and
    corrected internal forces f_cs (N, 3n) (world frame); the step's torques are fo's
    tau_prev. The same numbers as the kernel to rounding."""
    L = lay.fo
    n, m = lay.n, L.xi_dot.start
    N = len(fo)
    S = fo[:, L.state]
    zd = fo[:, L.zeta_dot]
    tau = fo[:, L.tau_prev]
    xr, xrd, xrdd = fo[:, L.xi_r], fo[:, L.xi_r_dot], fo[:, L.xi_r_ddot]
    ang = np.empty((N, 2 + n))
    ang[:, 0] = S[:, 2]
    ang[:, 1] = S[:, 2] - xr[:, 2]
    ang[:, 2:] = S[:, 4:m:2]
    sn, cn = np.sin(ang), np.cos(ang)
    V = np.empty((N, lay.nvec, 2))  # world-frame planar vectors
    V[:, 0] = S[:, :2] - xr[:, :2]  # position error
    V[:, 1] = S[:, m : m + 2]  # velocity
    if lay.tracking:
        V[:, 2] = xrd[:, :2]
        V[:, 3] = xrdd[:, :2]
    if lay.observe_force:
        V[:, lay.nvec - n :] = fcs.reshape(N, n, 3)[:, :, :2]
    c, s = cn[:, 0:1], sn[:, 0:1]
    bx = c * V[..., 0] + s * V[..., 1]  # rotated by -theta: body frame
    by = c * V[..., 1] - s * V[..., 0]
    perr = np.empty((N, 3))
    perr[:, :2] = V[:, 0]
    perr[:, 2] = np.arctan2(sn[:, 1], cn[:, 1])  # wrapped to (-pi, pi]
    if lay.default_obs:
        pool = np.concatenate(
            [bx, by, sn, cn, zd, S[:, m + 2 :], xrd[:, 2:], xrdd[:, 2:], fcs], axis=-1
        )
        obs = pool[:, lay.obs_idx]
        np.minimum(obs, lay.obs_high, out=obs)  # ufuncs: cheaper than np.clip
        np.maximum(obs, lay.obs_low, out=obs)
        obs = obs.astype(np.float32)
    else:
        obs = np.empty((N, 0), dtype=np.float32)
    res = np.empty((N, res_width(n)))
    res[:, RES_POSTURE_ERROR] = perr
    fw = fo[:, L.f].reshape(N, n, 3)  # owmr_gym.contact.friction_utilisation
    res[:, RES_FRICTION : RES_FRICTION + n] = np.hypot(fw[..., 0], fw[..., 1]) * lay.cone_inv
    g = np.empty((N, 3))  # safe set: ||position error||, ||(x', y')||, |theta'|
    g[:, 0] = np.hypot(V[:, 0, 0], V[:, 0, 1])
    g[:, 1] = np.hypot(V[:, 1, 0], V[:, 1, 1])
    g[:, 2] = np.abs(S[:, m + 2])
    viol = g > lay.lims
    res[:, RES_TERMINATION] = np.where(viol.any(axis=-1), 1 + np.argmax(viol, axis=-1), 0)
    res[:, RES_POSTURE_ERROR_NORM] = np.sqrt(np.add.reduce(perr * perr, axis=-1))
    res[:, RES_F_CS_NORM] = np.sqrt(np.add.reduce(fcs * fcs, axis=-1))
    res[:, RES_ENERGY_INDEX] = np.add.reduce(tau * tau, axis=-1)  # eq. (21): tau^T tau
    w = np.concatenate([S[:, m:], zd], axis=-1)
    w[:, 4::2] += S[:, m + 2 : m + 3]  # eta_i' -> beta_i' = eta_i' + theta'
    res[:, RES_KINETIC_ENERGY] = np.add.reduce(w * w * lay.k_w, axis=-1)  # not @ (BLAS)
    posture_weight, force_weight, energy_weight = lay.wts
    rp = res[:, RES_REWARD_POSTURE] = -posture_weight * res[:, RES_POSTURE_ERROR_NORM]
    rf = res[:, RES_REWARD_FORCE] = -force_weight * res[:, RES_F_CS_NORM]
    re = res[:, RES_REWARD_ENERGY] = -energy_weight * res[:, RES_ENERGY_INDEX]
    res[:, RES_REWARD] = rp + rf + re
    return obs, res
