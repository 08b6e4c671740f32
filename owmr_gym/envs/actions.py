"""Actions -> motor torques: the action check and the three action modes.

Every mode clips the action to [-1, 1] (``action_clipped`` counts the entries),
maps it to torques tau (N, 2n) [N m] and clips tau to +-torque_limit
(``saturation_count`` counts the motors at the limit):

- :class:`TorqueMap`: tau = a * torque_limit;
- :class:`WrenchMap`: a body-frame wrench through the min-norm allocation (eq. 4)
  plus a null-space command: v2 (``null_space="projector"``) a torque-space command u
  (2n,) through the projector N onto Ker(Jbar^T) (``kinematics.smooth_allocation``),
  v0/v1 (``"svd"``) 2n - 3 coefficients on an SVD basis (``kinematics.allocation``);
- :class:`ResidualMap`: the reference controller's torque plus a residual, on every
  motor (``residual_space="full"``) or through N only (``"null"``, scaled by
  :func:`null_alpha` so that the torque limits never clip it); the base is the
  controller's raw torque (``residual_base="raw"``) or that torque clipped to the
  limits (``"clipped"``); or (``residual_space="cap"``) the reference torque saturated
  at a cap the action lowers below the limit on each motor; or (``"blend"``) per motor
  a point between the torques of two reference controllers.

Each map has ``dim``, the length of its action (2n, or 3 + 2n in v2's wrench mode).

Nothing here writes the env state (a ``ValueError`` leaves the env unchanged) except
what the residual map's controller step writes: its integrators (``core._ints`` for a
controller with a law, else the controller's own) and the flags of rows whose
controller torque was not finite (``core._ctrl_bad``), which the step then terminates.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..kinematics import allocation, null_projector, smooth_allocation
from .config import EnvConfig, real_array

__all__ = [
    "ACTION_MAPS",
    "ResidualMap",
    "TorqueMap",
    "WrenchMap",
    "action_dim",
    "check_action",
    "null_alpha",
    "torques",
]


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


class _Map:
    """What every action map offers :func:`torques`: ``map_counted(core, ac)`` ->
    (tau (N, 2n), held), held the motors the map holds at their limit that the clip would
    not count (only a clipped residual base has any: 0 here)."""

    def __call__(self, core: Any, ac: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def map_counted(self, core: Any, ac: np.ndarray) -> tuple[np.ndarray, Any]:
        return self(core, ac), 0


class TorqueMap(_Map):
    """tau = a * torque_limit (a clipped to [-1, 1])."""

    def __init__(self, cfg: EnvConfig) -> None:
        self.lim = cfg.torque_limit
        self.dim = 2 * cfg.params.n

    def __call__(self, core: Any, ac: np.ndarray) -> np.ndarray:
        return ac * self.lim


class WrenchMap(_Map):
    """a[:, :3] * wrench_limit: body-frame wrench (F_x, F_y, M_z), rotated to the world
    frame and mapped by J^T = Jbar (Jbar^T Jbar)^-1 (eq. 4); a[:, 3:] * null_limit: the
    null-space command. ``null_space="projector"`` (v2): u (N, 2n) [N m], torques N u with
    N = 1 - J^T Jbar^T (continuous in the state; action (N, 3 + 2n)). ``"svd"`` (v0, v1):
    the coefficients (N, 2n - 3) on an orthonormal SVD basis of Ker(Jbar^T) (action
    (N, 2n)), whose columns flip sign along trajectories."""

    def __init__(self, cfg: EnvConfig) -> None:
        self.cfg = cfg
        n = cfg.params.n
        self.m = 3 + 2 * n
        self.svd = cfg.null_space == "svd"
        self.dim = 2 * n if self.svd else 3 + 2 * n

    def __call__(self, core: Any, ac: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        S = core.S
        xi, zeta = S[:, :3], S[:, 3 : self.m]
        c, s = np.cos(S[:, 2]), np.sin(S[:, 2])
        wb = ac[:, :3] * cfg.wrench_limit  # body-frame wrench (F_x, F_y, M_z)
        w = np.stack([c * wb[:, 0] - s * wb[:, 1], s * wb[:, 0] + c * wb[:, 1], wb[:, 2]], -1)
        if self.svd:  # v0 / v1, unchanged
            Jt, Nb = allocation(xi, zeta, cfg.params)  # J^T (N, 2n, 3), basis (N, 2n, 2n-3)
        else:  # v2: J^T (N, 2n, 3), projector N (N, 2n, 2n)
            Jt, Nb = smooth_allocation(xi, zeta, cfg.params)
        return np.einsum("nij,nj->ni", Jt, w) + np.einsum(
            "nij,nj->ni", Nb, ac[:, 3:] * cfg.null_limit
        )


def null_alpha(tau_ref: np.ndarray, v: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """The largest alpha in [0, 1] per robot with |tau_ref + alpha v| <= limit on every motor.

    tau_ref (N, 2n) [N m] the reference torque, v (N, 2n) [N m] the null-space torque,
    limit (2n,) [N m]. Returns (N,). alpha = 0 where tau_ref itself exceeds a limit (the
    clip then disturbs the motion anyway) or is not finite; alpha = 1 where the whole v
    fits. One alpha scales the whole v, so alpha v stays in Ker(Jbar^T)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        room = np.where(v > 0, limit - tau_ref, limit + tau_ref)  # >= 0 within the limits
        ratio = np.where(v != 0, room / np.abs(v), np.inf)
        alpha = np.minimum(1.0, ratio.min(axis=-1))
    inside = (np.abs(tau_ref) <= limit).all(axis=-1)  # False for NaN too
    return np.where(inside & (alpha > 0), alpha, 0.0)


def _reference(core: Any, fo: np.ndarray, es: np.ndarray, ctrl: str, law: str,
               ints: str) -> np.ndarray:  # fmt: skip
    """The torque (N, 2n) [N m] of the core's controller ``core.<ctrl>`` on the full
    observation fo; a controller with a law (``core.<law>``) gets its integrators from
    ``core.<ints>`` (N, k) and hands the new ones back, any other keeps its own."""
    c = getattr(core, ctrl)
    if getattr(core, law, None) is None:  # the controller keeps its own integrators
        return np.asarray(c.predict(fo, episode_start=es)[0], dtype=float)
    out, new = c.predict(fo, state=getattr(core, ints), episode_start=es)
    if new is not None:  # the integrators live in the core; the fused kernel reads them too
        setattr(core, ints, np.asarray(new, dtype=float))
    return np.asarray(out, dtype=float)


class ResidualMap(_Map):
    """tau = b + u with u = a * residual_scale * torque_limit (N, 2n) [N m] and the base b
    the core's reference controller's torque tau_ref on the full observation:
    ``residual_base="raw"`` b = tau_ref, ``"clipped"`` b = clip(tau_ref) to +-torque_limit
    (then a residual moves the applied torque on every motor-step, also where tau_ref is
    far beyond the limit). ``residual_space="null"``: tau = b + alpha N u instead, N the
    projector onto Ker(Jbar^T) at the current state and alpha = :func:`null_alpha`
    against b (so the clip to torque_limit never cuts the null part and, without the dead
    zone, the residual leaves xi'' unchanged: the motion is the one b alone gives; with
    a raw base alpha = 0 wherever tau_ref saturates, with a clipped one alpha > 0 unless
    N u pushes a motor at its limit further out). A row whose controller torque or
    torque is not finite gets zero torque and is flagged in ``core._ctrl_bad`` (the step
    terminates it; an infinite tau_ref is not clipped to a finite base). A controller
    with a law (``core._law``, :func:`.controller.controller_law`)
    gets its integrators from ``core._ints`` (N, k) and hands the new ones back (the
    one state the fused kernel, :mod:`._mapjit`, reads and writes too).

    ``residual_space="cap"``: tau = clip(tau_ref, -c, c) with c = max(0, torque_limit +
    min(0, u)) (N, 2n) [N m], u as above: a >= 0 leaves the limit, a < 0 lowers the cap
    (to (1 - residual_scale) torque_limit at a = -1); the base option does not matter
    (c <= torque_limit). ``held`` counts the motors the cap cuts (abs(tau_ref) > c), so a
    zero action counts as the raw base does.

    ``residual_space="blend"``: tau = tau_ref + w (tau_B - tau_ref), w = (1 + a) / 2 per
    motor, tau_B (N, 2n) [N m] the torque of the core's second controller ``core.ctrl_b``
    (``blend_controller``; its integrators ``core._ints_b``) on the same observation;
    then clipped to the limits as every mode (a = -1: the controller, a = 1: B)."""

    def __init__(self, cfg: EnvConfig) -> None:
        self.scale = cfg.residual_scale * cfg.torque_limit
        self.null = cfg.residual_space == "null"
        self.cap = cfg.residual_space == "cap"
        self.blend = cfg.residual_space == "blend"
        self.clip_base = cfg.residual_base == "clipped"
        self.lim = cfg.torque_limit
        self.params = cfg.params
        self.m = 3 + 2 * cfg.params.n
        self.dim = 2 * cfg.params.n

    def __call__(self, core: Any, ac: np.ndarray) -> np.ndarray:
        return self.map_counted(core, ac)[0]

    def map_counted(self, core: Any, ac: np.ndarray) -> tuple[np.ndarray, Any]:
        """(tau (N, 2n), held): held (N,) the motors a clipped base holds AT the limit
        (tau_ref beyond it, abs(tau) = the limit), which :func:`torques` counts as
        saturated too, so that a zero action gives the raw base's saturation_count;
        0 with the raw base."""
        fo = core.full_obs()
        es = core.episode_start.copy()
        tau0 = _reference(core, fo, es, "ctrl", "_law", "_ints")
        if self.blend:  # per motor w = (1 + a) / 2 of the way from tau_ref to tau_B
            tau_b = _reference(core, fo, es, "ctrl_b", "_law_b", "_ints_b")
            tau0 = tau0 + 0.5 * (1.0 + ac) * (tau_b - tau0)
        if self.cap:  # the reference torque saturated at the agent's cap (<= the limit)
            return self._capped(core, tau0, ac)
        over = None
        if self.clip_base:  # the base within the limits; a non-finite tau_ref stays so
            lim = self.lim
            over = np.abs(tau0) > lim
            tau0 = np.where(np.isfinite(tau0), np.maximum(np.minimum(tau0, lim), -lim), tau0)
        if self.blend:
            tau = tau0
        elif self.null:
            S = core.S
            Np = null_projector(S[:, :3], S[:, 3 : self.m], self.params)  # (N, 2n, 2n)
            v = np.einsum("nij,nj->ni", Np, ac * self.scale)
            alpha = null_alpha(tau0, v, self.lim)
            tau = tau0 + alpha[:, None] * v
            # round-off of tau_ref + alpha v may pass a limit by an ulp: clip those rows
            # (not the ones whose tau_ref saturates: the step counts and clips them)
            room = (np.abs(tau0) <= self.lim).all(axis=-1)[:, None]
            tau = np.where(room, np.maximum(np.minimum(tau, self.lim), -self.lim), tau)
        else:
            tau = tau0 + ac * self.scale
        ok = np.isfinite(tau).all(axis=-1)
        if not ok.all():  # the controller blew up on some robot: zero torque, terminate
            core._ctrl_bad = ~ok
            tau = np.where(ok[:, None], tau, 0.0)
        if over is None:
            return tau, 0
        held = np.add.reduce(over & (np.abs(tau) == self.lim), axis=-1, dtype=np.int64)
        return tau, held

    def _capped(self, core: Any, tau0: np.ndarray, ac: np.ndarray) -> tuple[np.ndarray, Any]:
        """(clip(tau0, +-c), the motors the cap cuts) for the cap space; a row whose tau0
        is not finite gets zero torque and is flagged in ``core._ctrl_bad``."""
        c = np.maximum(self.lim + np.minimum(ac * self.scale, 0.0), 0.0)  # (N, 2n) [N m]
        tau = np.maximum(np.minimum(tau0, c), -c)
        ok = np.isfinite(tau0).all(axis=-1)
        if not ok.all():  # the controller blew up on some robot: zero torque, terminate
            core._ctrl_bad = ~ok
            tau = np.where(ok[:, None], tau, 0.0)
        held = np.add.reduce((np.abs(tau0) > c) & ok[:, None], axis=-1, dtype=np.int64)
        return tau, held


ACTION_MAPS = {"torque": TorqueMap, "wrench": WrenchMap, "residual": ResidualMap}


def action_dim(cfg: EnvConfig) -> int:
    """The action length of ``cfg``'s action mode: 2n, or 3 + 2n in wrench mode with the
    projector (v2)."""
    return ACTION_MAPS[cfg.action_mode](cfg).dim


def torques(core: Any, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(tau (N, 2n), action_clipped (N,), saturation_count (N,)) for actions a (N, A)
    of ``core`` (an :class:`~owmr_gym.envs.core.EnvCore`). Writes no state."""
    lim = core.cfg.torque_limit
    if core.checks_finite_in_torques:  # torque mode on the kernel: one call
        tau, n_clip, finite = core._kernel.clip_actions(a, lim)
        if not finite:  # raise naming the entry in the caller's shape (one robot: 1-D)
            check_action(*((a[0], a.shape[1:]) if a.shape[0] == 1 else (a, a.shape)))
        return tau, n_clip, n_clip
    fm = getattr(core, "_fused_map", None)
    if fm is not None and fm.active(core):  # residual / wrench: the fused kernel's own map
        return fm.torques(core, a)
    ac = np.maximum(np.minimum(a, 1.0), -1.0)  # ufuncs: cheaper than np.clip
    n_clip = np.add.reduce(ac != a, axis=-1, dtype=np.int64)
    tau, held = core.action_map.map_counted(core, ac)
    if core.cfg.action_mode == "torque":
        return tau, n_clip, n_clip
    sat = np.add.reduce(np.abs(tau) > lim, axis=-1, dtype=np.int64) + held
    return np.maximum(np.minimum(tau, lim), -lim), n_clip, sat
