"""Actions -> motor torques: the action check and the three action modes.

Every mode clips the action to [-1, 1] (``action_clipped`` counts the entries),
maps it to torques tau (N, 2n) [N m] and clips tau to +-torque_limit
(``saturation_count`` counts the motors at the limit):

- :class:`TorqueMap`: tau = a * torque_limit;
- :class:`WrenchMap`: a body-frame wrench through the min-norm allocation (eq. 4)
  plus a null-space command (``kinematics.allocation``);
- :class:`ResidualMap`: the reference controller's torque plus a residual.

Nothing here writes the env state (a ``ValueError`` leaves the env unchanged); the
residual map only flags rows whose controller torque was not finite
(``core._ctrl_bad``), which the step then terminates.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..kinematics import allocation
from .config import EnvConfig, real_array

__all__ = ["ACTION_MAPS", "ResidualMap", "TorqueMap", "WrenchMap", "check_action", "torques"]


def check_action(a: object, shape: tuple[int, ...], finite: bool = True) -> np.ndarray:
    """``a`` as float64 of exactly ``shape``; ValueError for a wrong shape, a non-number
    (complex included) or NaN/inf."""
    arr = real_array(a, f"action (shape {shape})")
    if arr.shape != shape:
        raise ValueError(f"action must have shape {shape}, got shape {arr.shape}")
    if finite and not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0].tolist()
        raise ValueError(
            f"action must be finite (no NaN or inf); found {arr[tuple(bad)]} at index {bad}"
        )
    return arr


class TorqueMap:
    """tau = a * torque_limit (a clipped to [-1, 1])."""

    def __init__(self, cfg: EnvConfig) -> None:
        self.lim = cfg.torque_limit

    def __call__(self, core: Any, ac: np.ndarray) -> np.ndarray:
        return ac * self.lim


class WrenchMap:
    """a[:, :3] * wrench_limit: body-frame wrench (F_x, F_y, M_z), rotated to the world
    frame and mapped by J^T = Jbar (Jbar^T Jbar)^-1 (eq. 4); a[:, 3:] * null_limit: the
    coefficients on an orthonormal basis of Ker(Jbar^T)."""

    def __init__(self, cfg: EnvConfig) -> None:
        self.cfg = cfg
        self.m = 3 + 2 * cfg.params.n

    def __call__(self, core: Any, ac: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        S = core.S
        xi, zeta = S[:, :3], S[:, 3 : self.m]
        c, s = np.cos(S[:, 2]), np.sin(S[:, 2])
        wb = ac[:, :3] * cfg.wrench_limit  # body-frame wrench (F_x, F_y, M_z)
        w = np.stack([c * wb[:, 0] - s * wb[:, 1], s * wb[:, 0] + c * wb[:, 1], wb[:, 2]], -1)
        Jt, Nb = allocation(xi, zeta, cfg.params)  # J^T (N, 2n, 3), Ker(Jbar^T) (N, 2n, 2n-3)
        return np.einsum("nij,nj->ni", Jt, w) + np.einsum(
            "nij,nj->ni", Nb, ac[:, 3:] * cfg.null_limit
        )


class ResidualMap:
    """tau = tau_ref + a * residual_scale * torque_limit, tau_ref from the core's reference
    controller on the full observation; a row whose torque is not finite gets zero torque
    and is flagged in ``core._ctrl_bad`` (the step terminates it)."""

    def __init__(self, cfg: EnvConfig) -> None:
        self.scale = cfg.residual_scale * cfg.torque_limit

    def __call__(self, core: Any, ac: np.ndarray) -> np.ndarray:
        fo = core.full_obs()
        tau0 = np.asarray(
            core.ctrl.predict(fo, episode_start=core.episode_start.copy())[0], dtype=float
        )
        tau = tau0 + ac * self.scale
        ok = np.isfinite(tau).all(axis=-1)
        if not ok.all():  # the controller blew up on some robot: zero torque, terminate
            core._ctrl_bad = ~ok
            tau = np.where(ok[:, None], tau, 0.0)
        return tau


ACTION_MAPS = {"torque": TorqueMap, "wrench": WrenchMap, "residual": ResidualMap}


def torques(core: Any, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(tau (N, 2n), action_clipped (N,), saturation_count (N,)) for actions a (N, A)
    of ``core`` (an :class:`~owmr_gym.envs.core.EnvCore`). Writes no state."""
    lim = core.cfg.torque_limit
    if core.checks_finite_in_torques:  # torque mode on the kernel: one call
        tau, n_clip, finite = core._kernel.clip_actions(a, lim)
        if not finite:  # raise naming the entry in the caller's shape (one robot: 1-D)
            check_action(*((a[0], a.shape[1:]) if a.shape[0] == 1 else (a, a.shape)))
        return tau, n_clip, n_clip
    ac = np.maximum(np.minimum(a, 1.0), -1.0)  # ufuncs: cheaper than np.clip
    n_clip = np.add.reduce(ac != a, axis=-1, dtype=np.int64)
    tau = core.action_map(core, ac)
    if core.cfg.action_mode == "torque":
        return tau, n_clip, n_clip
    sat = np.add.reduce(np.abs(tau) > lim, axis=-1, dtype=np.int64)
    return np.maximum(np.minimum(tau, lim), -lim), n_clip, sat
