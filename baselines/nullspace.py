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

from owmr_gym.checks import check_choice, check_positive
from owmr_gym.dynamics import PLANTS, make_state
from owmr_gym.fullobs import FullObs

from .base import Controller
from .ifc import null_space_force_map

__all__ = ["NullSpaceAllocation", "allocate"]


def allocate(
    state: np.ndarray, tau_m: np.ndarray, p, lam: float, plant: str = "full"
) -> np.ndarray:
    """Null-space allocation of tau_m at ``state``: tau (..., 2n), same Jbar^T tau as tau_m.

    state: (..., 2n+6); tau_m: (..., 2n) [N m]; lam >= 0 [(N / (N m))^2];
    plant: the model whose ``forward_dynamics`` gives f_cs (the controller's model).
    """
    c, B, N = null_space_force_map(state, tau_m, p, plant)
    Bt = np.swapaxes(B, -1, -2)
    m = B.shape[-1]
    rhs = np.einsum("...ij,...j->...i", Bt, c) + lam * np.einsum("...ji,...j->...i", N, tau_m)
    H = Bt @ B + lam * np.eye(m)
    if lam > 0.0:
        nstar = -np.linalg.solve(H, rhs[..., None])[..., 0]
    else:  # least ||f_cs||; pseudo-inverse in case B loses rank
        nstar = -np.einsum("...ij,...j->...i", np.linalg.pinv(H), rhs)
    return tau_m + np.einsum("...ij,...j->...i", N, nstar)


class NullSpaceAllocation(Controller):
    """Wrap a motion controller and re-allocate its torque in Ker(Jbar^T).

    Args:
        motion: a :class:`~baselines.base.Controller` (PD+ or inverse dynamics,
            normally without IFC) whose command tau_m is re-allocated.
        lam: weight of tau^T tau against ||f_cs||^2, >= 0 [(N / (N m))^2].
        model_plant: model used for f_cs(tau) ("full", the rigid-body model, by
            default; "compact" for eq. (6)-(7)); evaluated with ``motion.params``.
        dt: control period for :meth:`predict` (default: ``motion.dt``).

    The wrapped controller's integrators are held by this object (its
    :meth:`reset` clears them); the wrapped object's own state is not used.
    """

    def __init__(
        self,
        motion: Controller,
        lam: float = 1.0,
        model_plant: str = "full",
        dt: float | None = None,
    ) -> None:
        if not isinstance(motion, Controller) or isinstance(motion, NullSpaceAllocation):
            raise ValueError(
                f"motion must be a motion Controller (PDPlus, InverseDynamics), "
                f"got {type(motion).__name__}"
            )
        self.motion = motion
        self.lam = check_positive(lam, "lam", allow_zero=True)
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
            f"NullSpaceAllocation({self.motion!r}, lam={self.lam:g}, "
            f"model_plant={self.model_plant!r})"
        )
