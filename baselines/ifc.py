"""Integral internal-force feedback (IFC), eq. (19), composable with any motion controller.

    tau_s = P^T Qhat^-T F_cs,   F_cs = f_cs_des - Omega int_0^t (f_cs - f_cs_des) ds,   f_cs_des = 0

Readings of the printed equation (notes, section 2): P_C^T is undefined and is
read as P^T (2n x 3n, eq. 6); Qhat^-T is (Qhat^T)^-1 (eq. 9); f_cs_des = 0
(Section IV-C).

Force sources (``force_source``):

``"measured"`` (default)
    the interactive force in the observation, ``FullObs.f`` = f(s_k, tau_{k-1}),
    i.e. what a force sensor at F_i reads (in simulation: the plant's true f).
    Default because it is the physical quantity the loop is meant to regulate
    and it does not depend on the compact model, which is not a physical plant
    (notes, section 1).
``"estimated"``
    the eq. (7) estimate from the compact model with the controller's own
    parameters, the measured state and the previous torque:
    ``forward_dynamics(s_k, tau_{k-1}, params, plant="compact").f`` (the
    controller does not know the disturbance, so none is assumed).

Anti-windup (``IFCGains.integral_subspace``): Ker(Q_c^T) has 3n - 3 = 6
dimensions but torques in Ker(Jbar^T), the only ones that do not move the body,
span 2n - 3 = 3, so some internal-force directions cannot be driven to zero and
an integral on all of them can wind up (notes, section 2). Moreover tau_s of
eq. (19) is not in Ker(Jbar^T): Jbar^T P^T Qhat^-T F has a theta component, so
the IFC also pushes the body and a constant F_cs left by the integral shifts
the motion equilibrium. ``IFCGains.torque_subspace = "null"`` removes that part.
With
``"controllable"`` the integrand is f_cs projected orthogonally onto
Im(dF_cs/dtau N), N an orthonormal basis of Ker(Jbar^T), evaluated at the
current state. That map is obtained by calling the rigid-body plant
(``forward_dynamics(plant="full")``, controller's parameters): for a null-space
torque the body acceleration does not change, so the response of f is purely
kinematic, df_i = P_i^-T (du_i, 0), and no inertia or velocity enters.
"""

from __future__ import annotations

import numpy as np

from owmr_gym.checks import check_choice
from owmr_gym.dynamics import forward_dynamics, internal_force, make_state
from owmr_gym.kinematics import null_space_jbar_t, p_matrices, q_matrices
from owmr_gym.params import RobotParams

from .gains import IFCGains, expand_gain

__all__ = [
    "FORCE_SOURCES",
    "InternalForceFeedback",
    "controllable_projector",
    "null_space_force_map",
]

FORCE_SOURCES = ("measured", "estimated")


def null_space_force_map(
    state: np.ndarray,
    tau: np.ndarray,
    p: RobotParams,
    plant: str = "full",
    N: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """f_cs at (state, tau) and its response to null-space torques.

    state: (..., 2n+6); tau: (..., 2n). Returns (c, B, N): c = f_cs(tau) (..., 3n),
    B (..., 3n, 2n-3) with f_cs(tau + N v) = c + B v exactly (f is affine in tau
    at a given state; no disturbance is assumed), and N (..., 2n, 2n-3) an
    orthonormal basis of Ker(Jbar^T). Computed by calling ``forward_dynamics``
    on ``plant`` at tau and tau + N[:, j] in one batched call. ``N``: the basis, if
    the caller has it already (``kinematics.null_space_jbar_t`` at this state).
    """
    n = p.n
    xi, zeta = state[..., :3], state[..., 3 : 3 + 2 * n]
    if N is None:
        N = null_space_jbar_t(xi, zeta, p)  # (..., 2n, m)
    m = N.shape[-1]
    taus = np.concatenate([tau[..., None, :], tau[..., None, :] + np.swapaxes(N, -1, -2)], -2)
    states = np.broadcast_to(state[..., None, :], (*state.shape[:-1], m + 1, state.shape[-1]))
    out = forward_dynamics(states, taus, p, plant=plant)
    c = out.f_cs[..., 0, :]
    B = np.swapaxes(out.f_cs[..., 1:, :] - c[..., None, :], -1, -2)  # (..., 3n, m)
    return c, B, N


def controllable_projector(
    state: np.ndarray, p: RobotParams, N: np.ndarray | None = None
) -> np.ndarray:
    """Orthogonal projector onto the internal-force directions null-space torques reach.

    state: (..., 2n+6). Returns (..., 3n, 3n), the projector onto Im(B) with B of
    :func:`null_space_force_map` (full rigid-body plant, controller's parameters;
    ``N`` as there).
    """
    tau0 = np.zeros((*state.shape[:-1], 2 * p.n))
    _, B, _ = null_space_force_map(state, tau0, p, plant="full", N=N)
    U, S, _ = np.linalg.svd(B, full_matrices=False)
    keep = S > 1e-9 * np.max(S, axis=-1, keepdims=True)
    U = U * keep[..., None, :]
    return U @ np.swapaxes(U, -1, -2)


class InternalForceFeedback:
    """The IFC part tau_s of eq. (19); holds no state (the integral is passed in).

    gains: :class:`IFCGains`; p: the controller's robot model; force_source: see module doc.
    """

    def __init__(self, gains: IFCGains, p: RobotParams, force_source: str = "measured") -> None:
        if not isinstance(gains, IFCGains):
            raise ValueError(f"ifc must be an IFCGains or None, got {type(gains).__name__}")
        self.gains = gains
        self.params = p
        self.force_source = check_choice(force_source, "force_source", FORCE_SOURCES)
        self.omega = expand_gain(gains.Omega, "Omega", 3 * p.n, tile=3)  # (3n,)
        if gains.row_scale is not None:  # one Omega per robot of a batch: (B, 3n)
            self.omega = np.asarray(gains.row_scale)[:, None] * self.omega

    def force(
        self,
        xi: np.ndarray,
        zeta: np.ndarray,
        xi_dot: np.ndarray,
        f: np.ndarray,
        tau_prev: np.ndarray,
        state: np.ndarray | None = None,
    ) -> np.ndarray:
        """The interactive force fed back, (..., 3n): measured, or the eq. (7) estimate
        (``state``: make_state(xi, zeta, xi_dot), if the caller has it)."""
        if self.force_source == "measured":
            return f
        s = make_state(xi, zeta, xi_dot, self.params) if state is None else state
        return forward_dynamics(s, tau_prev, self.params, plant="compact").f  # Eq. (7)

    def torque(
        self,
        xi: np.ndarray,
        zeta: np.ndarray,
        xi_dot: np.ndarray,
        f: np.ndarray,
        tau_prev: np.ndarray,
        integral: np.ndarray,
        dt: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(tau_s (..., 2n), updated integral of f_cs (..., 3n)).

        The integral is updated first (backward rectangle rule,
        I_k = I_{k-1} + f_cs,k dt) and tau_k uses I_k.
        """
        p = self.params
        if self.omega.ndim == 2 and integral.shape[:-1] != self.omega.shape[:1]:
            raise ValueError(
                f"this IFC has one Omega per robot (IFCGains.row_scale, B = "
                f"{self.omega.shape[0]}) but the batch has shape {integral.shape[:-1]}"
            )
        controllable = self.gains.integral_subspace == "controllable"
        null = self.gains.torque_subspace == "null"
        # the state and the Ker(Jbar^T) basis at most once per step
        s = (
            make_state(xi, zeta, xi_dot, p)
            if (controllable or self.force_source != "measured")
            else None
        )
        N = null_space_jbar_t(xi, zeta, p) if (controllable or null) else None
        f_used = self.force(xi, zeta, xi_dot, f, tau_prev, state=s)
        f_cs = internal_force(f_used, xi, p)[2]  # Eq. (11): f_cs = Pr_s Qhat^T f
        if controllable:
            Pc = controllable_projector(s, p, N=N)
            f_cs = np.einsum("...ij,...j->...i", Pc, f_cs)
        integral = integral + f_cs * dt
        F_cs = -self.omega * integral  # Eq. (19), f_cs_des = 0
        # Eq. (19): tau_s = P^T Qhat^-T F_cs, block by block (both are block-diagonal).
        # Q_i^-T keeps the x, y parts of F_cs,i and the third column of P_i^T(1:2, :)
        # is zero, so tau_s uses only the x, y parts: Omega's moment entries have no effect.
        lead = F_cs.shape[:-1]
        QiT = np.swapaxes(q_matrices(xi, p), -1, -2)  # (..., n, 3, 3) blocks of Qhat^T
        q = np.linalg.solve(QiT, F_cs.reshape(*lead, p.n, 3, 1))  # Qhat^-T F_cs
        PiT = np.swapaxes(p_matrices(xi, zeta, p), -1, -2)[..., :2, :]  # blocks of P^T
        tau_s = (PiT @ q).reshape(*lead, 2 * p.n)
        if null:
            tau_s = np.einsum("...ij,...kj,...k->...i", N, N, tau_s)  # N N^T tau_s
        return tau_s, integral
