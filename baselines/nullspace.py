"""Beyond the paper: null-space torque allocation (notes, section 5).

Given a motion controller's command tau_m, keep its motion part Jbar^T tau_m and
choose the null-space part n in Ker(Jbar^T) that minimises

    ||f_cs(tau_m + N n)||^2 + lam (tau_m + N n)^T (tau_m + N n)

at the current state (N an orthonormal basis of Ker(Jbar^T), (2n, 2n-3)).
f is affine in tau at a given state, so f_cs(tau_m + N n) = c + B n with
c = f_cs(tau_m) and B obtained by calling the model plant's ``forward_dynamics``
(never re-deriving it), and the minimiser is closed-form (Tikhonov):

    n* = -(B^T B + lam 1)^-1 (B^T c + lam N^T tau_m),   tau = tau_m + N n*.

lam -> infinity gives the minimum-norm allocation tau = (1 - N N^T) tau_m (the
least-squares torque with the same Jbar^T tau); lam = 0 the least ||f_cs||.
Sweeping lam traces the internal-force / energy-index front: along it ||f_cs||
is non-decreasing and tau^T tau non-increasing in lam.

On the full plant, torques in Ker(Jbar^T) do not change xi'' (exactly, without
disturbance), so the motion of the wrapped controller is kept. The dead zone
acts on each motor torque, so with it the net Jbar^T u does change slightly.
"""

from __future__ import annotations

import numpy as np

from owmr_gym.checks import check_choice
from owmr_gym.dynamics import PLANTS, make_state
from owmr_gym.fullobs import FullObs

from .base import Controller
from .ifc import null_space_force_map

__all__ = ["DEFAULT_LAMBDA", "NullSpaceAllocation", "allocate"]

#: [(N / (N m))^2] default weight lam of tau^T tau (the reproduction's "+nsa" rows, the
#: agents' null-space policy)
DEFAULT_LAMBDA = 1.0


def check_lambda(lam: object) -> float | np.ndarray:
    """lam as a float, or a 1-D array of per-row weights (a sweep in one batch); all >= 0."""
    try:
        a = np.asarray(lam, dtype=float)
    except (TypeError, ValueError):
        a = np.array(np.nan)
    if a.ndim > 1 or a.size == 0 or not np.all(np.isfinite(a)) or np.any(a < 0.0):
        raise ValueError(
            f"lam must be a finite number >= 0 or a 1-D array of them (one per batch row), "
            f"got {lam!r}"
        )
    return float(a) if a.ndim == 0 else a


def allocate(
    state: np.ndarray, tau_m: np.ndarray, p, lam: float | np.ndarray, plant: str = "full"
) -> np.ndarray:
    """Null-space allocation of tau_m at ``state``: tau (..., 2n), same Jbar^T tau as tau_m.

    state: (..., 2n+6); tau_m: (..., 2n) [N m]; lam >= 0 [(N / (N m))^2], a scalar
    or an array broadcasting against the batch shape ``...``;
    plant: the model whose ``forward_dynamics`` gives f_cs (the controller's model).
    """
    c, B, N = null_space_force_map(state, tau_m, p, plant)
    Bt = np.swapaxes(B, -1, -2)
    m = B.shape[-1]
    lam_a = np.asarray(lam, dtype=float)
    rhs = np.einsum("...ij,...j->...i", Bt, c) + lam_a[..., None] * np.einsum(
        "...ji,...j->...i", N, tau_m
    )
    H = Bt @ B + lam_a[..., None, None] * np.eye(m)
    # n* = -(B^T B + lam 1)^-1 (B^T c + lam N^T tau_m); the pseudo-inverse also covers
    # lam = 0 with a rank-deficient B (least ||f_cs||, then least ||n||)
    nstar = -np.einsum("...ij,...j->...i", np.linalg.pinv(H, hermitian=True), rhs)
    return tau_m + np.einsum("...ij,...j->...i", N, nstar)


class NullSpaceAllocation(Controller):
    """Wrap a motion controller and re-allocate its torque in Ker(Jbar^T).

    Args:
        motion: a :class:`~baselines.base.Controller` (PD+ or inverse dynamics,
            normally without IFC) whose command tau_m is re-allocated.
        lam: weight of tau^T tau against ||f_cs||^2, >= 0 [(N / (N m))^2]; a 1-D
            array gives one weight per batch row (a lambda sweep in one batched run).
        model_plant: model used for f_cs(tau) ("full", the rigid-body model, by
            default; "compact" for eq. (6)-(7)); evaluated with ``motion.params``.
        dt: control period for :meth:`predict` (default: ``motion.dt``).

    The wrapped controller's integrators are held by this object (its
    :meth:`reset` clears them); the wrapped object's own state is not used.
    """

    def __init__(
        self,
        motion: Controller,
        lam: float | np.ndarray = DEFAULT_LAMBDA,
        model_plant: str = "full",
        dt: float | None = None,
    ) -> None:
        if not isinstance(motion, Controller) or isinstance(motion, NullSpaceAllocation):
            raise ValueError(
                f"motion must be a motion Controller (PDPlus, InverseDynamics), "
                f"got {type(motion).__name__}"
            )
        if motion.torque_cap is not None:  # the allocation would move tau past the cap
            raise ValueError(
                "motion must be uncapped (torque_cap=None): the allocation changes the torque "
                "after the motion controller's cap"
            )
        self.motion = motion
        self.lam = check_lambda(lam)
        self.model_plant = check_choice(model_plant, "model_plant", PLANTS)
        super().__init__(
            motion.params, None, "measured", motion.dt if dt is None else dt,
            motion.reference, motion.wrap_angle,
        )  # fmt: skip
        self.integrator_sizes = dict(motion.integrator_sizes)

    def _motion(self, fo: FullObs, dt: float, ints: dict[str, np.ndarray]):
        tau_m, new = self.motion._step(fo, dt, ints)
        s = make_state(fo.xi, fo.zeta, fo.xi_dot, self.params)
        return allocate(s, tau_m, self.params, self.lam, self.model_plant), new

    def __repr__(self) -> str:
        return (
            f"NullSpaceAllocation({self.motion!r}, lam={self.lam!r}, "
            f"model_plant={self.model_plant!r})"
        )
