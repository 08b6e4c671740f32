"""The IFC fed the plant's true force *at the torque it is about to apply* (``"+ifc-now"``).

The ``"+ifc"`` rows feed the IFC the force measured before the new torque,
f(s_k, tau_(k-1)) (``Measurement.f``). This module builds the other reading, in which the
IFC uses f(s_k, tau_k) with tau_k = tau_m + tau_s the torque it returns. That is an
algebraic loop, and it is solved exactly at every control period:

- **The plant's force is affine in the net torque at a given state.** On both plants
  f(s, tau) = f0(s) + A(s) u with u = tau - tau_d(tau) the net torque
  (``owmr_gym.dynamics``: f is the solution of a linear system in u). f0 and the 2n
  columns of A come from one batched plant evaluation at u = 0 and u = e_j.
- **The IFC's torque is affine in the force.** Eq. (19) with the backward rectangle rule
  of :meth:`~baselines.ifc.InternalForceFeedback.torque` gives
  tau_s(f) = -P^T Qhat^-T Omega (I_(k-1) + dt Pr_s Qhat^T f) = a + G f, and
  I_k = I_(k-1) + J f. a, G and J come from one batched call of the IFC itself at
  (f = 0, I = I_(k-1)) and (f = e_j, I = 0), so the law is the library's eq. (19).
- **The dead zone is piecewise linear.** With ``disturbance="deadzone"``, u_j =
  sign(tau_j) max(|tau_j| - tau_Lj, 0): on a region sigma in {-1, 0, +1}^(2n) (which
  side of the dead zone each motor is on), u = S (tau - sigma tau_L) with S =
  diag(|sigma|). The fixed point tau_s = a + G (f0 + A u(tau_m + tau_s)) is then, with
  H = G A and c = a + G f0,

      (I - H S) tau_s = c + H S (tau_m - sigma tau_L),

  one 2n x 2n linear solve. The region is guessed from the previous period's torque, the
  system is solved, the region of tau_m + tau_s is read off, and the solve is repeated
  until the region does not change (an active-set iteration; each step is exact, so it
  ends at the exact fixed point; it nearly always takes one solve). No region being
  consistent after :data:`MAX_SWEEPS` sweeps raises ``NumericalError``.

The force fed back then equals the plant's force at the applied torque to round-off
(tested). This is a simulation reading (it needs the plant itself inside the loop); it
lives here, not in the env.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from owmr_gym.checks import NumericalError
from owmr_gym.dynamics import forward_dynamics
from owmr_gym.params import RobotParams
from owmr_gym.simulate import Measurement

from ..ifc import InternalForceFeedback

__all__ = ["MAX_SWEEPS", "plant_force_map", "ifc_force_map", "solve", "current_force_law"]

#: active-set sweeps before giving up (each is one exact linear solve)
MAX_SWEEPS = 50


def plant_force_map(state: np.ndarray, p: RobotParams, plant: str) -> tuple[np.ndarray, np.ndarray]:
    """(f0 (..., 3n), A (..., 3n, 2n)) with f(state, u) = f0 + A u for the net torque u."""
    m = 2 * p.n
    U = np.concatenate([np.zeros((1, m)), np.eye(m)])  # u = 0, e_1, ..., e_2n
    st = np.broadcast_to(state[..., None, :], (*state.shape[:-1], m + 1, state.shape[-1]))
    F = forward_dynamics(st, np.broadcast_to(U, (*state.shape[:-1], m + 1, m)), p, plant).f
    f0 = F[..., 0, :]
    return f0, np.swapaxes(F[..., 1:, :] - f0[..., None, :], -1, -2)


def ifc_force_map(
    ifc: InternalForceFeedback, m: Measurement, integral: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(a (..., 2n), G (..., 2n, 3n), J (..., 3n, 3n)): tau_s(f) = a + G f and
    I_k = integral + J f for the IFC ``ifc`` (measured force) at the state of ``m``."""
    nf = 3 * ifc.params.n
    lead = m.xi.shape[:-1]
    F = np.concatenate([np.zeros((1, nf)), np.eye(nf)])  # f = 0, e_1, ..., e_3n
    F = np.broadcast_to(F, (*lead, nf + 1, nf))
    Iin = np.zeros((*lead, nf + 1, nf))
    Iin[..., 0, :] = integral

    def rep(x: np.ndarray) -> np.ndarray:
        return np.broadcast_to(x[..., None, :], (*lead, nf + 1, x.shape[-1]))

    ts, Iout = ifc.torque(rep(m.xi), rep(m.zeta), rep(m.xi_dot), F, rep(m.tau_prev), Iin, m.dt)
    a = ts[..., 0, :]
    return a, np.swapaxes(ts[..., 1:, :], -1, -2), np.swapaxes(Iout[..., 1:, :], -1, -2)


def _region(tau: np.ndarray, tau_L: np.ndarray) -> np.ndarray:
    return np.where(tau > tau_L, 1, np.where(tau < -tau_L, -1, 0)).astype(np.int8)


def solve(
    tau_m: np.ndarray,
    c: np.ndarray,
    H: np.ndarray,
    tau_L: np.ndarray,
    disturbance: str,
    guess: np.ndarray,
) -> tuple[np.ndarray, int]:
    """tau_s (..., 2n) with tau_s = c + H u(tau_m + tau_s) exactly (module doc), and the
    number of linear solves taken. ``guess``: a torque whose dead-zone region starts
    the active-set iteration (e.g. the previous period's torque)."""
    m = tau_m.shape[-1]
    eye = np.eye(m)
    if disturbance == "none":
        rhs = c + np.einsum("...ij,...j->...i", H, tau_m)
        return np.linalg.solve(eye - H, rhs[..., None])[..., 0], 1
    if disturbance != "deadzone":
        raise ValueError(
            f"the current-torque reading supports disturbance 'none' or 'deadzone', got "
            f"{disturbance!r}"
        )
    sigma = _region(guess, tau_L)
    for sweep in range(1, MAX_SWEEPS + 1):
        S = np.abs(sigma).astype(float)  # (..., 2n)
        HS = H * S[..., None, :]
        rhs = c + np.einsum("...ij,...j->...i", HS, tau_m - sigma * tau_L)
        tau_s = np.linalg.solve(eye - HS, rhs[..., None])[..., 0]
        new = _region(tau_m + tau_s, tau_L)
        if np.array_equal(new, sigma):
            return tau_s, sweep
        sigma = new
    raise NumericalError(
        f"current-torque IFC: no consistent dead-zone region after {MAX_SWEEPS} solves"
    )


def current_force_law(
    law: Callable[[Measurement], np.ndarray],
    rows: np.ndarray,
    ifc: InternalForceFeedback,
    p: RobotParams,
    plant: str,
    disturbance: str,
    record: list[dict[str, Any]] | None = None,
) -> Callable[[Measurement], np.ndarray]:
    """``law`` (whose rows ``rows`` must return the motion torque tau_m alone) with
    tau_s of the IFC ``ifc`` fed f(s_k, tau_k) added to those rows (module doc).

    ``p``, ``plant``, ``disturbance``: the plant's own model (this reading reads the
    plant's force). The IFC's integral is kept here and reset at t = 0. ``record``: if a
    list, one dict per period with the force fed back ``f``, the applied torque ``tau``
    and the number of solves ``sweeps`` of those rows (for tests).
    """
    if ifc.force_source != "measured":
        raise ValueError("the current-torque reading feeds the plant's true force")
    tau_L = p.tau_L
    st: dict[str, Any] = {}

    def wrapped(m: Measurement) -> np.ndarray:
        tau = np.array(law(m), dtype=float)
        if m.t == 0.0 or not st:
            st["I"] = np.zeros((len(rows), 3 * p.n))
        sub = Measurement(
            t=m.t, dt=m.dt, state=m.state[rows], xi=m.xi[rows], zeta=m.zeta[rows],
            xi_dot=m.xi_dot[rows], zeta_dot=m.zeta_dot[rows], f=m.f[rows],
            f_cs=m.f_cs[rows], tau_prev=m.tau_prev[rows],
        )  # fmt: skip
        tau_m = tau[rows]
        f0, A = plant_force_map(sub.state, p, plant)
        a, G, J = ifc_force_map(ifc, sub, st["I"])
        H = G @ A
        c = a + np.einsum("...ij,...j->...i", G, f0)
        tau_s, sweeps = solve(tau_m, c, H, tau_L, disturbance, sub.tau_prev)
        tau_now = tau_m + tau_s
        u = (
            tau_now
            if disturbance == "none"
            else np.sign(tau_now) * np.maximum(np.abs(tau_now) - tau_L, 0.0)
        )
        f_star = f0 + np.einsum("...ij,...j->...i", A, u)
        st["I"] = st["I"] + np.einsum("...ij,...j->...i", J, f_star)
        tau[rows] = tau_now
        if record is not None:
            record.append({"f": f_star, "tau": tau_now.copy(), "sweeps": sweeps,
                           "tau_s": tau_s})  # fmt: skip
        return tau

    return wrapped
