"""Fixed-step RK4 integration with a zero-order hold on the torque.

Pure functions of (state, torque, params, dt): no clock, RNG or reward.

Step sizes: the control period ``dt`` [s] is split into ``substeps`` RK4 steps
of ``h = dt / substeps``. The disturbance tau_d depends only on the commanded
torque, which is held over the control period, so it is evaluated once per
control step and the right-hand side is smooth within it.

Step-size guidance (notes, section 6): the castor mode swings at about
(velocity across the wheel)/d, so free or badly driven motion needs
h <= 1e-3 s for energy drift below 1e-6 over 10 s, while the paper's closed
loops are accurate at h = 1e-2 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import backend as _backend
from .backend import PlantStepper
from .checks import NumericalError, check_choice, check_positive
from .dynamics import (
    DISTURBANCES,
    PLANTS,
    _derivative,
    _tau_d,
    broadcast_batch,
    check_state,
    check_torque,
    forward_dynamics,
)
from .params import RobotParams

__all__ = [
    "DEFAULT_MAX_STEP",
    "default_substeps",
    "substeps_for",
    "rk4_step",
    "control_step",
    "StepResult",
    "plant_step",
    "PlantStepper",
]


#: [s] largest RK4 step :func:`owmr_gym.simulate.simulate` takes by default. Measured
#: against solve_ivp (DOP853, rtol 1e-10) over 10 s of the paper's closed loops at
#: dt = 0.01 s: the inverse-dynamics tracking transient (eq. 17 from (2, 2, 0)) is off by
#: 2.0e-5 at h = 10 ms and 1.05e-6 at 5 ms, within 1e-6 from h = 2.5 ms on (issue 6);
#: PD+ regulation is 3e-9 already at 10 ms.
DEFAULT_MAX_STEP = 2.5e-3


def default_substeps(dt: float, h_max: float = DEFAULT_MAX_STEP) -> int:
    """Fewest substeps with h = dt / substeps <= h_max (at least 1)."""
    dt = check_positive(dt, "dt (control period)")
    h_max = check_positive(h_max, "h_max")
    return max(1, math.ceil(dt / h_max - 1e-9))


def substeps_for(dt: float, h: float, *, tol: float = 1e-9) -> int:
    """Number of substeps of size ``h`` in a control period ``dt``.

    Raises ``ValueError`` unless dt / h is a whole number (to relative ``tol``).
    """
    dt = check_positive(dt, "dt (control period)")
    h = check_positive(h, "h (integration step)")
    k = round(dt / h)
    if k < 1 or abs(k * h - dt) > tol * dt:
        raise ValueError(
            f"the control period dt = {dt} s must be a whole number of integration "
            f"steps h = {h} s; dt/h = {dt / h:.6g}"
        )
    return int(k)


def _check_substeps(substeps: object) -> int:
    if isinstance(substeps, bool) or not isinstance(substeps, int | np.integer) or substeps < 1:
        raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
    return int(substeps)


def _rk4(s, u, p, plant, h):
    """One RK4 step of size h with net torque u held; also the RK4 quadrature of
    the net motor power zeta'^T u over the step (the work done on the robot)."""
    k1, z1 = _derivative(s, u, p, plant)
    k2, z2 = _derivative(s + 0.5 * h * k1, u, p, plant)
    k3, z3 = _derivative(s + 0.5 * h * k2, u, p, plant)
    k4, z4 = _derivative(s + h * k3, u, p, plant)
    s_new = s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    work = (h / 6.0) * np.sum((z1 + 2.0 * z2 + 2.0 * z3 + z4) * u, axis=-1)
    return s_new, work


def rk4_step(
    s: object,
    u: object,
    p: RobotParams,
    h: float,
    plant: str = "full",
    *,
    backend: str | None = None,
) -> np.ndarray:
    """One classical RK4 step of size ``h`` [s] under the held NET torque ``u`` = tau - tau_d.

    s: (..., 2n+6) state; u: (..., 2n) [N m]. Returns the new state (..., 2n+6).
    ``backend``: see :mod:`owmr_gym.backend` (numba kernels or the numpy reference).
    """
    check_choice(plant, "plant", PLANTS)
    if _backend.resolve(backend, plant) == "numba":
        return _backend.step(
            s, u, p, h, 1, "none", False, plant=plant, name_tau="u", dt_name="h (integration step)"
        )[0]
    s, u = broadcast_batch(check_state(s, p), check_torque(u, p, "u"))
    h = check_positive(h, "h (integration step)")
    with np.errstate(all="ignore"):
        out = _rk4(s, u, p, plant, h)[0]
    _check_blowup(out)
    return out


def control_step(
    s: object,
    tau: object,
    p: RobotParams,
    dt: float,
    substeps: int = 1,
    plant: str = "full",
    disturbance: str = "none",
    *,
    return_work: bool = False,
    backend: str | None = None,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Advance the state by one control period ``dt`` [s] with tau held (zero-order hold).

    s: (..., 2n+6); tau: (..., 2n) commanded motor torques [N m]. The period is
    split into ``substeps`` RK4 steps. With ``return_work`` also returns the
    work done by the net motor torques over the period, shape (...) [J]
    (on the full plant it equals the change of kinetic energy).

    Raises ``ValueError`` for bad input (state unchanged: the input is never
    modified) and :class:`NumericalError` if the result is not finite.
    ``backend`` (``None``, ``"auto"``, ``"numpy"``, ``"numba"``): see
    :mod:`owmr_gym.backend`; on the full plant the numba kernels agree with the numpy
    reference to 1e-12 (relative).
    """
    check_choice(plant, "plant", PLANTS)
    check_choice(disturbance, "disturbance", DISTURBANCES)
    if _backend.resolve(backend, plant) == "numba":
        s, work = _backend.step(s, tau, p, dt, substeps, disturbance, False, plant=plant)[:2]
        return (s, work) if return_work else s
    s, tau = broadcast_batch(check_state(s, p), check_torque(tau, p))
    dt = check_positive(dt, "dt (control period)")
    substeps = _check_substeps(substeps)
    u = tau - _tau_d(tau, p, disturbance)
    h = dt / substeps
    work = np.zeros(s.shape[:-1])
    with np.errstate(all="ignore"):
        for _ in range(substeps):
            s, w = _rk4(s, u, p, plant, h)
            work = work + w
    _check_blowup(s)
    return (s, work) if return_work else s


@dataclass(frozen=True)
class StepResult:
    """Result of one control period (batch axes ``...``).

    Attributes:
        state: (..., 2n+6) state at the end of the period
        work: (...) net motor work over the period [J]
        f: (..., 3n) interactive force at the end of the period under the held torque
        f_cs: (..., 3n) its corrected internal part (eq. 11)
        zeta_dot: (..., 2n) wheel rates at the end of the period
        tau_d: (..., 2n) disturbance torque applied during the period (eq. 20)
    """

    state: np.ndarray
    work: np.ndarray
    f: np.ndarray
    f_cs: np.ndarray
    zeta_dot: np.ndarray
    tau_d: np.ndarray


def plant_step(
    s: object,
    tau: object,
    p: RobotParams,
    dt: float,
    substeps: int = 1,
    plant: str = "full",
    disturbance: str = "none",
    *,
    backend: str | None = None,
) -> StepResult:
    """One control period with tau held, plus the forces at its end: the env's step.

    Same arguments and errors as :func:`control_step`. ``f`` is f(s_{k+1}, tau_k),
    what a force sensor reads at the end of the period (and the next
    controller input). For many calls with the same options,
    :class:`owmr_gym.backend.PlantStepper` (also exported here) skips the
    per-call option checks.
    """
    check_choice(plant, "plant", PLANTS)
    check_choice(disturbance, "disturbance", DISTURBANCES)
    if _backend.resolve(backend, plant) == "numba":
        return StepResult(*_backend.step(s, tau, p, dt, substeps, disturbance, True, plant=plant))
    s_new, work = control_step(
        s, tau, p, dt, substeps, plant, disturbance, return_work=True, backend="numpy"
    )
    out = forward_dynamics(s_new, tau, p, plant, disturbance, backend="numpy")
    return StepResult(s_new, work, out.f, out.f_cs, out.zeta_dot, out.tau_d)


def _check_blowup(s: np.ndarray, limit: float = 1e12) -> None:
    if not np.all(np.isfinite(s)) or np.max(np.abs(s), initial=0.0) > limit:
        raise NumericalError(
            "integration blew up (non-finite or |state| > 1e12); the torque or the "
            "step is too large for this state: use more substeps"
        )
