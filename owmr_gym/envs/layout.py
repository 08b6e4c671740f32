"""Where everything sits: observation bounds, the default observation's index plan, and
the measurement kernel's packed parameters, for one :class:`~owmr_gym.envs.config.EnvConfig`.

The full observation's offsets come from :func:`owmr_gym.fullobs.layout` (the one
definition of that layout); nothing here re-derives them.

The default observation is ONE gather from a pool of computed columns::

    pool = [bx (k) | by (k) | sin (2+n) | cos (2+n) | zeta' (2n) | theta', theta_r', theta_r''
            | f_cs (3n)]

with bx, by the k planar world vectors (position error, velocity, [reference
velocity, reference acceleration], [n wheel forces]) rotated into the body frame
and sin/cos of (theta, theta - theta_r, eta_1..eta_n).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..contact import normal_loads
from ..dynamics import kinetic_weights
from ..fullobs import FullObsLayout, layout
from ._refgen import V_MAX, W_MAX
from .config import EnvConfig

__all__ = ["ObsLayout", "obs_layout"]


@dataclass(frozen=True)
class ObsLayout:
    """Observation space and index plan of one env configuration (all arrays read-only use)."""

    n: int  #: wheels
    fo: FullObsLayout  #: offsets in the full observation (15 + 9n,)
    default_obs: bool  #: observation_mode == "default"
    tracking: bool
    observe_force: bool
    obs_dim: int  #: D
    obs_dtype: type  #: np.float32 (default) or np.float64 (full)
    obs_low: np.ndarray  #: (D,)
    obs_high: np.ndarray  #: (D,)
    nvec: int  #: k, planar world vectors rotated into the body frame
    obs_idx: np.ndarray  #: (D,) pool column of each default-observation entry (int)
    lims: np.ndarray  #: (3,) safe set: max_position_error, max_speed, max_yaw_rate
    wts: np.ndarray  #: (3,) reward weights: posture, force, energy
    k_w: np.ndarray  #: (3 + 2n,) kinetic-energy weights (dynamics.kinetic_weights)
    cone_inv: np.ndarray  #: (n,) 1 / (mu N_i) [1/N]: friction_utilisation = |(f_ix, f_iy)| * it
    #: the measure kernel's parameters: lims | wts | k_w | obs_high | obs_idx | cone_inv
    prm: np.ndarray
    flags: int  #: 1 tracking, 2 observe_force, 4 default observation


def _bounds(cfg: EnvConfig, tracking: bool) -> tuple[int, type, np.ndarray, np.ndarray]:
    p, n = cfg.params, cfg.params.n
    if cfg.observation_mode == "full":
        dim = layout(n).size
        # finite bounds: the plant raises NumericalError above |state| = 1e12; forces and
        # torques are finite (a non-finite value terminates the episode)
        big = np.finfo(np.float64).max / 4
        lo = np.full(dim, -big)
        return dim, np.float64, lo, -lo
    v, w = cfg.max_speed, cfg.max_yaw_rate
    e = cfg.max_position_error
    phi_d = (v + p.D * w) / p.r  # |phi_i'| <= (|v| + D |theta'|)/r inside the safe set
    eta_d = (v + p.D * w) / p.d + w  # |eta_i'| <= (|v| + D |theta'|)/d + |theta'|
    hi = [e, e, 1, 1, v, v, w] + [1.0] * (2 * n) + [phi_d, eta_d] * n
    if tracking:
        hi += [2 * V_MAX, 2 * V_MAX, 2 * W_MAX, 2 * V_MAX, 2 * V_MAX, 2 * W_MAX]
    if cfg.observe_force:
        hi += [cfg.force_obs_limit] * (3 * n)
    if not max(hi) <= float(np.finfo(np.float32).max):
        raise ValueError(
            "the observation bounds overflow float32: lower max_position_error, max_speed, "
            f"max_yaw_rate or force_obs_limit (got {e!r}, {v!r}, {w!r}, {cfg.force_obs_limit!r})"
        )
    high = np.asarray(hi, dtype=np.float32)
    return high.size, np.float32, -high, high


def _index_plan(n: int, tracking: bool, observe_force: bool) -> tuple[int, np.ndarray]:
    """(k, obs_idx): the pool column of every default-observation entry (module docstring)."""
    k = 2 + (2 if tracking else 0) + (n if observe_force else 0)
    bx, by = 0, k
    sn, cn = 2 * k, 2 * k + 2 + n
    zd = 2 * k + 4 + 2 * n
    sc = zd + 2 * n  # theta', theta_r', theta_r''
    fc = sc + 3
    idx = [bx, by, sn + 1, cn + 1, bx + 1, by + 1, sc]
    idx += [sn + 2 + i for i in range(n)] + [cn + 2 + i for i in range(n)]
    idx += [zd + i for i in range(2 * n)]
    if tracking:
        idx += [bx + 2, by + 2, sc + 1, bx + 3, by + 3, sc + 2]
    if observe_force:
        v0 = 4 if tracking else 2
        for i in range(n):  # per wheel: planar part in the body frame, then the moment
            idx += [bx + v0 + i, by + v0 + i, fc + 3 * i + 2]
    return k, np.asarray(idx)


def obs_layout(cfg: EnvConfig) -> ObsLayout:
    """The :class:`ObsLayout` of ``cfg``; ``ValueError`` if its bounds overflow float32."""
    tracking = cfg.task == "tracking"
    default = cfg.observation_mode == "default"
    dim, dtype, lo, hi = _bounds(cfg, tracking)
    k, idx = _index_plan(cfg.params.n, tracking, cfg.observe_force)
    lims = np.array([cfg.max_position_error, cfg.max_speed, cfg.max_yaw_rate])
    wts = np.array([cfg.posture_weight, cfg.force_weight, cfg.energy_weight])
    k_w = kinetic_weights(cfg.params)
    cone_inv = 1.0 / (cfg.params.mu * normal_loads(cfg.params))
    # for the kernel: limits, weights, kinetic weights, obs bounds, pool indices, 1/(mu N_i)
    khi = hi if default else np.zeros(0)
    kidx = idx if default else np.zeros(0)
    prm = np.concatenate([lims, wts, k_w, khi, kidx, cone_inv]).astype(float)
    flags = (1 if tracking else 0) | (2 if cfg.observe_force else 0) | (4 if default else 0)
    return ObsLayout(
        n=cfg.params.n,
        fo=layout(cfg.params.n),
        default_obs=default,
        tracking=tracking,
        observe_force=cfg.observe_force,
        obs_dim=dim,
        obs_dtype=dtype,
        obs_low=lo,
        obs_high=hi,
        nvec=k,
        obs_idx=idx,
        lims=lims,
        wts=wts,
        k_w=k_w,
        cone_inv=cone_inv,
        prm=prm,
        flags=flags,
    )
