"""Closed-loop simulation: any torque law, from an initial state, for a duration.

This is the one loop the controllers' tests, ``owmr reproduce`` and the
notebooks use; it calls the same plant functions as the environments.

Timing convention (zero-order hold): at t_k = k dt the law sees a
:class:`Measurement` of the state and of the interactive force measured just
before the new torque is applied, f(s_k, tau_{k-1}) (tau_{-1} = 0), returns
tau_k, which is held over [t_k, t_k + dt). The recorded ``f`` and ``f_cs`` of
step k are those at the end of the step, f(s_{k+1}, tau_k), i.e. exactly what
the law measures at step k + 1 (and what the env reports in ``info``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ._spec import PlantSpec, check_integration, check_substeps
from .checks import as_array, check_choice, check_positive
from .contact import friction_forces, friction_kinetic_energy, to_friction_state
from .dynamics import (
    DISTURBANCES,
    PLANTS,
    _kinetic,
    check_state,
    forward_dynamics,
    split_state,
)
from .integrate import (
    DEFAULT_RTOL,
    PlantStepper,
    default_substeps,
)
from .params import RobotParams

__all__ = ["Measurement", "Trajectory", "simulate"]


@dataclass(frozen=True)
class Measurement:
    """What a torque law sees at t_k (batch axes ``...`` as the initial state).

    Attributes:
        t: time t_k [s]; dt: control period [s]
        state: (..., 2n+6); xi, zeta, xi_dot, zeta_dot: its parts (world frame)
        f: (..., 3n) interactive force measured before the new torque, f(s_k, tau_{k-1})
        f_cs: (..., 3n) its corrected internal part (eq. 11)
        tau_prev: (..., 2n) the torque held over the previous period
    """

    t: float
    dt: float
    state: np.ndarray
    xi: np.ndarray
    zeta: np.ndarray
    xi_dot: np.ndarray
    zeta_dot: np.ndarray
    f: np.ndarray
    f_cs: np.ndarray
    tau_prev: np.ndarray


@dataclass(frozen=True)
class Trajectory:
    """Time series of a closed-loop run; T control steps, batch axes ``...``.

    Attributes:
        t: (T+1,) [s]
        state: (T+1, ..., 2n+6)
        tau: (T, ..., 2n) commanded torque held over step k [N m]
        f, f_cs: (T, ..., 3n) interactive force and corrected internal force at the end of step k
        energy_index: (T, ...) tau^T tau of step k (eq. 21) [N^2 m^2]
        kinetic_energy: (T+1, ...) [J]
        work: (T, ...) net motor work zeta'^T (tau - tau_d) over step k [J] (the
            integration method's own quadrature)
        contact "friction" only (None on the rigid plant), where ``state`` holds the
        rigid part (xi, zeta, xi') of the friction state (owmr_gym.contact):
        wheel_rates: (T+1, ..., 2n) the true zeta' [rad/s]
        slip_speed: (T, ..., n) |v_i| at the end of step k [m/s]
        slip_work: (T, ...) energy dissipated by slip over step k [J]
    """

    t: np.ndarray
    state: np.ndarray
    tau: np.ndarray
    f: np.ndarray
    f_cs: np.ndarray
    energy_index: np.ndarray
    kinetic_energy: np.ndarray
    work: np.ndarray
    params: RobotParams
    wheel_rates: np.ndarray | None = None
    slip_speed: np.ndarray | None = None
    slip_work: np.ndarray | None = None

    @property
    def xi(self) -> np.ndarray:
        """(T+1, ..., 3) posture."""
        return split_state(self.state, self.params)[0]

    @property
    def zeta(self) -> np.ndarray:
        """(T+1, ..., 2n) wheel angles."""
        return split_state(self.state, self.params)[1]

    @property
    def xi_dot(self) -> np.ndarray:
        """(T+1, ..., 3) body velocity."""
        return split_state(self.state, self.params)[2]

    @property
    def f_cs_norm(self) -> np.ndarray:
        """(T, ...) ||f_cs|| at the end of each step."""
        return np.linalg.norm(self.f_cs, axis=-1)

    def energy_balance(self) -> float:
        """max over batch of |K(T) - K(0) - sum(work)| / max(K), a conservation check."""
        dk = self.kinetic_energy[-1] - self.kinetic_energy[0] - self.work.sum(axis=0)
        scale = np.maximum(np.max(self.kinetic_energy, axis=0), 1e-12)
        return float(np.max(np.abs(dk) / scale))


TorqueLaw = Callable[[Measurement], object]


def simulate(
    law: TorqueLaw,
    state0: object,
    duration: float,
    p: RobotParams | None = None,
    *,
    dt: float = 0.01,
    substeps: int | None = None,
    plant: str = "full",
    disturbance: str = "none",
    backend: str | None = None,
    method: str = "dop853",
    rtol: float = DEFAULT_RTOL,
    atol: float | None = None,
    spec: PlantSpec | None = None,
    contact: str = "rigid",
) -> Trajectory:
    """Run ``law`` in closed loop on ``plant`` from ``state0`` for ``duration`` [s].

    law: callable taking a :class:`Measurement`, returning tau (..., 2n) [N m].
    state0: (..., 2n+6). ``duration`` must be a whole number of control periods ``dt``.
    ``method``, ``rtol``, ``atol``: the integration of each control period
    (:func:`owmr_gym.integrate.control_step`). The default ``"dop853"`` adapts its
    step within the period (error control at rtol, default 1e-7): the paper's closed
    loops stay within 1e-6 of solve_ivp and the zero-torque energy drift within the
    plant tests' 1e-6 over 10 s. ``"rk4"`` takes ``substeps`` fixed steps; rtol/atol
    are then unused.
    ``substeps``: ``"dop853"``: the first trial step is dt / substeps (``None``: 1);
    ``"rk4"``: steps per control period, ``None`` taking the fewest with
    h <= :data:`~owmr_gym.integrate.DEFAULT_MAX_STEP` (2.5 ms; 4 at dt = 0.01 s),
    the step at which the paper's closed loops stay within 1e-6 of solve_ivp.
    ``spec``: all of these (dt, substeps, plant, disturbance, method, rtol, atol and
    max_steps) as one :class:`~owmr_gym.integrate.PlantSpec`, instead of the keywords
    (which must then be left at their defaults).
    ``contact``: "rigid" (default, no slip) or "friction" (:mod:`owmr_gym.contact`; state0
    may be a rigid state (..., 2n+6), which then starts rolling without slip, or a friction
    state (..., 4n+6); the law's Measurement holds the rigid part and the true zeta');
    a field of ``spec`` when that is given.
    ``backend`` selects the plant implementation (:mod:`owmr_gym.backend`; None: the
    module setting).
    Raises ``ValueError`` for bad input (or a law returning a bad torque) and
    :class:`~owmr_gym.checks.NumericalError` on blow-up.
    """
    p = p or RobotParams()
    if spec is None:
        check_choice(plant, "plant", PLANTS)
        check_choice(disturbance, "disturbance", DISTURBANCES)
        method, rtol, atol, _ = check_integration(method, rtol, atol, 1)
    elif type(spec) is not PlantSpec:
        raise ValueError(f"spec must be a PlantSpec or None, got {type(spec).__name__}")
    else:
        given = (dt, substeps, plant, disturbance, method, rtol, atol, contact)
        if given != (0.01, None, "full", "none", "dop853", DEFAULT_RTOL, None, "rigid"):
            raise ValueError(
                "give simulate's plant options either as spec= or as keywords (dt, "
                "substeps, plant, disturbance, method, rtol, atol, contact), not both"
            )
    friction = (spec.contact if spec is not None else contact) == "friction"
    if friction:
        s0 = as_array(state0, "state0", _friction_tail(state0, p))
        s = (to_friction_state(s0, p) if s0.shape[-1] == p.state_dim else s0).copy()
    else:
        s = check_state(state0, p, "state0").copy()
    if spec is None:
        dt = check_positive(dt, "dt (control period)")
    else:
        dt = spec.dt
    duration = check_positive(duration, "duration", allow_zero=True)
    if spec is None:
        if substeps is None:
            substeps = 1 if method == "dop853" else default_substeps(dt)
        substeps = check_substeps(substeps)
        spec = PlantSpec(
            dt=dt, substeps=substeps, plant=plant, disturbance=disturbance, method=method,
            rtol=rtol, atol=atol, contact=contact,
        )  # fmt: skip
    if friction:
        return _simulate_friction(law, s, duration, dt, p, spec, backend)
    steps = round(duration / dt)
    if abs(steps * dt - duration) > 1e-9 * max(duration, dt):
        raise ValueError(
            f"duration = {duration} s must be a whole number of control periods dt = {dt} s"
        )
    # plant_step with the options checked once (same results and errors per call)
    stepper = PlantStepper(p, spec, backend=backend)
    plant, disturbance = spec.plant, spec.disturbance
    batch = s.shape[:-1]
    nf = 3 * p.n
    T = steps
    states = np.empty((T + 1, *batch, p.state_dim))
    taus = np.empty((T, *batch, 2 * p.n))
    fs = np.empty((T, *batch, nf))
    fcss = np.empty((T, *batch, nf))
    works = np.empty((T, *batch))
    states[0] = s
    tau_prev = np.zeros((*batch, 2 * p.n))
    out = forward_dynamics(s, tau_prev, p, plant, disturbance, backend=backend)
    f, f_cs = out.f, out.f_cs
    for k in range(T):
        xi, zeta, xi_dot = split_state(s, p)
        meas = Measurement(
            t=k * dt, dt=dt, state=s, xi=xi, zeta=zeta, xi_dot=xi_dot,
            zeta_dot=out.zeta_dot, f=f, f_cs=f_cs, tau_prev=tau_prev,
        )  # fmt: skip
        tau = as_array(law(meas), f"torque returned by the law at t = {k * dt:g} s", 2 * p.n)
        try:
            tau = np.broadcast_to(tau, (*batch, 2 * p.n))
        except ValueError as exc:
            raise ValueError(
                f"torque returned by the law at t = {k * dt:g} s must broadcast to shape "
                f"{(*batch, 2 * p.n)} (the batch of state0), got shape {tau.shape}"
            ) from exc
        out = stepper(s, tau)
        s, f, f_cs = out.state, out.f, out.f_cs
        states[k + 1], taus[k], fs[k], fcss[k], works[k] = s, tau, f, f_cs, out.work
        tau_prev = tau
    return Trajectory(
        t=np.arange(T + 1) * dt,
        state=states,
        tau=taus,
        f=fs,
        f_cs=fcss,
        energy_index=np.sum(taus**2, axis=-1),
        kinetic_energy=_kinetic(states, p),
        work=works,
        params=p,
    )


def _friction_tail(state0: object, p: RobotParams) -> int:
    """The last-axis size a friction run accepts for state0: 2n+6 (rigid) or 4n+6."""
    shape = np.shape(state0)
    return 4 * p.n + 6 if shape and shape[-1] == 4 * p.n + 6 else p.state_dim


def _simulate_friction(law, s, duration, dt, p, spec, backend) -> Trajectory:
    """simulate() on the friction plant: s (..., 4n+6) friction state, spec validated."""
    stepper = PlantStepper(p, spec, backend=backend)
    steps = round(duration / dt)
    if abs(steps * dt - duration) > 1e-9 * max(duration, dt):
        raise ValueError(
            f"duration = {duration} s must be a whole number of control periods dt = {dt} s"
        )
    batch = s.shape[:-1]
    n, S = p.n, p.state_dim
    m = 3 + 2 * n
    T = steps
    full = np.empty((T + 1, *batch, s.shape[-1]))
    taus = np.empty((T, *batch, 2 * n))
    fs = np.empty((T, *batch, 3 * n))
    fcss = np.empty((T, *batch, 3 * n))
    works = np.empty((T, *batch))
    slips = np.empty((T, *batch, n))
    slipw = np.empty((T, *batch))
    full[0] = s
    tau_prev = np.zeros((*batch, 2 * n))
    f, f_cs = friction_forces(s, tau_prev, p, spec.disturbance)
    for k in range(T):
        meas = Measurement(
            t=k * dt, dt=dt, state=s[..., :S], xi=s[..., :3], zeta=s[..., 3:m],
            xi_dot=s[..., m : m + 3], zeta_dot=s[..., m + 3 :], f=f, f_cs=f_cs,
            tau_prev=tau_prev,
        )  # fmt: skip
        tau = as_array(law(meas), f"torque returned by the law at t = {k * dt:g} s", 2 * n)
        try:
            tau = np.broadcast_to(tau, (*batch, 2 * n))
        except ValueError as exc:
            raise ValueError(
                f"torque returned by the law at t = {k * dt:g} s must broadcast to shape "
                f"{(*batch, 2 * n)} (the batch of state0), got shape {tau.shape}"
            ) from exc
        out = stepper(s, tau)
        s, f, f_cs = out.state, out.f, out.f_cs
        full[k + 1], taus[k], fs[k], fcss[k], works[k] = s, tau, f, f_cs, out.work
        slips[k], slipw[k] = out.slip_speed, out.slip_work
        tau_prev = tau
    return Trajectory(
        t=np.arange(T + 1) * dt,
        state=np.ascontiguousarray(full[..., :S]),
        tau=taus,
        f=fs,
        f_cs=fcss,
        energy_index=np.sum(taus**2, axis=-1),
        kinetic_energy=friction_kinetic_energy(full, p),
        work=works,
        params=p,
        wheel_rates=np.ascontiguousarray(full[..., m + 3 :]),
        slip_speed=slips,
        slip_work=slipw,
    )
