"""Integration over one control period with a zero-order hold on the torque.

Pure functions of (state, torque, params, dt): no clock, RNG or reward, and no
state carried from one call to the next.

Methods (:data:`METHODS`, keyword ``method``):

``"rk4"`` (default)
    the control period ``dt`` [s] is split into ``substeps`` classical RK4
    steps of ``h = dt / substeps``; ``rtol``/``atol`` are not used.
``"dop853"``
    an adaptive, error-controlled Dormand-Prince 8(5,3) integration of the
    period (Hairer, Norsett, Wanner, Solving ODEs I, sec. II.10): the first
    trial step is ``dt / substeps``, then the step follows the local error
    against ``atol + rtol * |y|`` and the last step lands exactly on ``dt``.
    The step shrinks where the castors swing fast (about v/d) and grows where
    the motion is smooth.

The disturbance tau_d depends only on the commanded torque, which is held over
the control period, so it is evaluated once per control step and the
right-hand side is smooth within it.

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
from ._spec import (
    ATOL_PER_RTOL,
    BLOWUP_LIMIT,
    BLOWUP_MESSAGE,
    DEFAULT_RTOL,
    ERR_EXP,
    LAST_STRETCH,
    MAX_FACTOR,
    MAX_STEPS_PER_PERIOD,
    METHODS,
    MIN_FACTOR,
    MIN_STEP_FRACTION,
    PLANTS,
    SAFETY,
    PlantSpec,
    check_integration,
    check_substeps,
    dop853_tableau,
    max_steps_message,
    nonfinite_message,
    underflow_message,
)
from .checks import NumericalError, check_choice, check_positive
from .contact_step import friction_step, friction_step_rows
from .dynamics import (
    _derivative,
    _tau_d,
    broadcast_batch,
    check_state,
    check_torque,
    forward_dynamics,
)
from .params import RobotParams, RowParams

__all__ = [
    "METHODS",
    "DEFAULT_RTOL",
    "ATOL_PER_RTOL",
    "MAX_STEPS_PER_PERIOD",
    "DEFAULT_MAX_STEP",
    "PlantSpec",
    "as_spec",
    "default_substeps",
    "substeps_for",
    "rk4_step",
    "control_step",
    "StepResult",
    "plant_step",
    "PlantStepper",
    "RowParams",
]


#: [s] largest RK4 step :func:`owmr_gym.simulate.simulate` takes by default. Measured
#: against solve_ivp (DOP853, rtol 1e-10) over 10 s of the paper's closed loops at
#: dt = 0.01 s: the inverse-dynamics tracking transient (eq. 17 from (2, 2, 0)) is off by
#: 2.0e-5 at h = 10 ms and 1.05e-6 at 5 ms, within 1e-6 from h = 2.5 ms on (issue 6);
#: PD+ regulation is 3e-9 already at 10 ms.
DEFAULT_MAX_STEP = 2.5e-3

# METHODS, DEFAULT_RTOL, ATOL_PER_RTOL, MAX_STEPS_PER_PERIOD and the DOP853 constants are
# defined (with their measurements) in owmr_gym._spec, shared with the numba kernels.

# names other modules used before owmr_gym._spec existed (envs.core, the tests)
_check_integration = check_integration
_check_substeps = check_substeps
_dop853_tableau = dop853_tableau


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


def _dop853(s, u, p, plant, dt, h0, rtol, atol, max_steps):
    """Adaptive DOP853 over one control period [0, dt] with net torque u held
    (numpy reference of owmr_gym._jit._step1_dop853, same operations in the same order).

    s (..., S), u (..., 2n) with equal batch shapes. Every robot has its own step
    sequence (per-row step sizes and accept masks: each row gets the result it gets
    alone). Returns (state (..., S), work (...), accepted (...), rejected (...)), the
    work being the B-weighted quadrature of zeta'^T u, the same quadrature as the state.
    """
    with np.errstate(all="ignore"):  # non-finite trial steps are rejected, not warned
        return _dop853_impl(s, u, p, plant, dt, h0, rtol, atol, max_steps)


def _dop853_impl(s, u, p, plant, dt, h0, rtol, atol, max_steps):
    """Body of :func:`_dop853` (floating-point warnings not yet silenced)."""
    A, Bw, _C, E3, E5 = dop853_tableau()
    S, nu = s.shape[-1], u.shape[-1]
    lead = s.shape[:-1]
    y = np.array(s, dtype=np.float64).reshape(-1, S)  # a copy: the input is never modified
    uu = np.ascontiguousarray(u, dtype=np.float64).reshape(-1, nu)
    R = y.shape[0]
    t = np.zeros(R)
    h = np.full(R, float(h0))
    work = np.zeros(R)
    n_acc = np.zeros(R, dtype=np.int64)
    n_rej = np.zeros(R, dtype=np.int64)
    rejected = np.zeros(R, dtype=bool)  # the current step was rejected at least once
    done = np.zeros(R, dtype=bool)
    f = _derivative(y, uu, p, plant)[0]  # FSAL: stage 1 of every step
    if not np.all(np.isfinite(f)):
        raise NumericalError(nonfinite_message("xi_ddot"))
    while True:
        i = np.flatnonzero(~done)
        if i.size == 0:
            break
        if np.any(n_acc[i] + n_rej[i] >= max_steps):
            raise NumericalError(max_steps_message(max_steps, dt, rtol, atol))
        yi, ui, ti, hi = y[i], uu[i], t[i], h[i]
        last = ti + LAST_STRETCH * hi >= dt
        hi = np.where(last, dt - ti, hi)  # the last step lands on dt
        if np.any(hi < MIN_STEP_FRACTION * dt):
            raise NumericalError(underflow_message(dt, rtol, atol))
        hc = hi[:, None]
        K = [f[i]]
        for st in range(1, 12):  # stages 2..12
            acc = np.zeros_like(yi)
            for q in range(st):
                if A[st, q] != 0.0:
                    acc = acc + A[st, q] * K[q]
            K.append(_derivative(yi + hc * acc, ui, p, plant)[0])
        acc = np.zeros_like(yi)
        for q in range(12):
            if Bw[q] != 0.0:
                acc = acc + Bw[q] * K[q]
        y_new = yi + hc * acc
        w = hi * np.sum(acc[:, 3 : 3 + nu] * ui, axis=-1)  # B-weighted zeta'^T u
        f_new = _derivative(y_new, ui, p, plant)[0]
        K.append(f_new)
        # combined 5th/3rd-order error estimate, RMS norm scaled by atol + rtol |y|
        e5 = np.zeros_like(yi)
        e3 = np.zeros_like(yi)
        for q in range(13):
            if E5[q] != 0.0:
                e5 = e5 + E5[q] * K[q]
            if E3[q] != 0.0:
                e3 = e3 + E3[q] * K[q]
        scale = atol + rtol * np.maximum(np.abs(yi), np.abs(y_new))
        n5 = np.zeros(i.size)
        n3 = np.zeros(i.size)
        for j in range(S):
            a5 = e5[:, j] / scale[:, j]
            a3 = e3[:, j] / scale[:, j]
            n5 = n5 + a5 * a5
            n3 = n3 + a3 * a3
        den = n5 + 0.01 * n3
        err = np.where(den == 0.0, 0.0, hi * n5 / np.sqrt(den * S))
        finite = np.all(np.isfinite(y_new), axis=-1) & np.all(np.isfinite(f_new), axis=-1)
        err = np.where(finite, err, np.nan)
        ok = err < 1.0
        g = SAFETY * err**ERR_EXP  # err 0 -> inf, NaN -> NaN
        fac = np.where(ok, np.minimum(MAX_FACTOR, g), np.fmax(MIN_FACTOR, g))
        fac = np.where(ok & rejected[i], np.minimum(1.0, fac), fac)  # no growth after a rejection
        a = i[ok]
        y[a] = y_new[ok]
        f[a] = f_new[ok]
        work[a] = work[a] + w[ok]
        t[a] = np.where(last[ok], dt, ti[ok] + hi[ok])
        done[a] = last[ok]
        n_acc[a] += 1
        n_rej[i[~ok]] += 1
        rejected[i] = ~ok
        h[i] = hi * fac
    return y.reshape(s.shape), work.reshape(lead), n_acc.reshape(lead), n_rej.reshape(lead)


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


_OPTION_DEFAULTS = (1, "full", "none", "rk4", DEFAULT_RTOL, None, MAX_STEPS_PER_PERIOD, "rigid")


def as_spec(
    dt: float | PlantSpec,
    substeps: int = 1,
    plant: str = "full",
    disturbance: str = "none",
    method: str = "rk4",
    rtol: float = DEFAULT_RTOL,
    atol: float | None = None,
    max_steps: int = MAX_STEPS_PER_PERIOD,
    contact: str = "rigid",
) -> PlantSpec:
    """The :class:`PlantSpec` of the keyword form of the plant functions: ``dt`` itself if
    it is one (then every other option must be left at its default; ``ValueError``
    otherwise), else ``PlantSpec(dt=dt, substeps=substeps, ...)`` (validated)."""
    if type(dt) is PlantSpec:
        given = (substeps, plant, disturbance, method, rtol, atol, max_steps, contact)
        for v, d in zip(given, _OPTION_DEFAULTS, strict=True):
            if not (v is d or (type(v) is type(d) and v == d)):
                raise ValueError(
                    "give the plant options either as a PlantSpec or as keywords "
                    f"(substeps, plant, disturbance, method, rtol, atol, max_steps, contact), not "
                    "both; "
                    f"got a PlantSpec and {v!r}"
                )
        return dt
    return PlantSpec(
        dt=dt, substeps=substeps, plant=plant, disturbance=disturbance, method=method,
        rtol=rtol, atol=atol, max_steps=max_steps, contact=contact,
    )  # fmt: skip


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
        if not (type(h) is float and 0.0 < h < math.inf):
            h = check_positive(h, "h (integration step)")
        spec = PlantSpec(dt=h, plant=plant)
        return _backend.step(s, u, p, spec, False, name_tau="u")[0]
    s, u = broadcast_batch(check_state(s, p), check_torque(u, p, "u"))
    h = check_positive(h, "h (integration step)")
    with np.errstate(all="ignore"):
        out = _rk4(s, u, p, plant, h)[0]
    _check_blowup(out)
    return out


def _control_numpy(s: object, tau: object, p: RobotParams, spec: PlantSpec):
    """The numpy reference of one control period: (new state (..., S), work (...))."""
    s, tau = broadcast_batch(check_state(s, p), check_torque(tau, p))
    plant = spec.plant
    u = tau - _tau_d(tau, p, spec.disturbance)
    h = spec.h
    with np.errstate(all="ignore"):
        if spec.method == "dop853":
            s, work = _dop853(s, u, p, plant, spec.dt, h, spec.rtol, spec.atol, spec.max_steps)[:2]
        else:
            work = np.zeros(s.shape[:-1])
            for _ in range(spec.substeps):
                s, w = _rk4(s, u, p, plant, h)
                work = work + w
    _check_blowup(s)
    return s, work


def control_step(
    s: object,
    tau: object,
    p: RobotParams,
    dt: float | PlantSpec,
    substeps: int = 1,
    plant: str = "full",
    disturbance: str = "none",
    *,
    return_work: bool = False,
    backend: str | None = None,
    method: str = "rk4",
    rtol: float = DEFAULT_RTOL,
    atol: float | None = None,
    max_steps: int = MAX_STEPS_PER_PERIOD,
    contact: str = "rigid",
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Advance the state by one control period ``dt`` [s] with tau held (zero-order hold).

    s: (..., 2n+6); tau: (..., 2n) commanded motor torques [N m]. The options are a
    :class:`PlantSpec` given in place of ``dt`` (``control_step(s, tau, p, spec)``) or,
    equivalently, the keywords: ``method`` (:data:`METHODS`): ``"rk4"`` splits the
    period into ``substeps`` RK4 steps (``rtol``, ``atol``, ``max_steps`` unused);
    ``"dop853"`` integrates it adaptively from a first trial step dt / substeps to the
    local error tolerance ``atol + rtol * |y|`` per state component (``atol`` None:
    ATOL_PER_RTOL * rtol), at most ``max_steps`` steps per period. With
    ``return_work`` also returns the work done by the net motor torques over the
    period, shape (...) [J], by the method's own quadrature (on the full plant it
    equals the change of kinetic energy to integration accuracy).

    Raises ``ValueError`` for bad input (state unchanged: the input is never
    modified) and :class:`NumericalError` if the result is not finite (or, for
    "dop853", the step count or size runs out of bounds).
    ``backend`` (``None``, ``"auto"``, ``"numpy"``, ``"numba"``): see
    :mod:`owmr_gym.backend`; on the full plant the numba kernels agree with the numpy
    reference to 1e-12 (relative).
    """
    spec = as_spec(dt, substeps, plant, disturbance, method, rtol, atol, max_steps, contact)
    if spec.contact == "friction":
        r = _friction(s, tau, p, spec, backend)
        return (r.state, r.work) if return_work else r.state
    if _backend.resolve(backend, spec.plant) == "numba":
        s, work = _backend.step(s, tau, p, spec, False)[:2]
    else:
        s, work = _control_numpy(s, tau, p, spec)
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
        slip_work: (...) energy dissipated by slip over the period [J]; contact
            "friction" only (None on the rigid plant, which does not slip)
        slip_speed: (..., n) |v_i| at the end of the period [m/s]; contact "friction"
            only (None on the rigid plant)

    With contact "friction" the state is the friction plant's (..., 4n+6) (xi, zeta, xi',
    zeta') and f = (F_ix, F_iy, -u_is) (:mod:`owmr_gym.contact`).
    """

    state: np.ndarray
    work: np.ndarray
    f: np.ndarray
    f_cs: np.ndarray
    zeta_dot: np.ndarray
    tau_d: np.ndarray
    slip_work: np.ndarray | None = None
    slip_speed: np.ndarray | None = None


def _friction(s: object, tau: object, p: RobotParams, spec: PlantSpec, backend) -> StepResult:
    """One period of the friction plant (contact "friction"), as a StepResult."""
    r = friction_step(
        s, tau, p, spec.dt, spec.substeps, spec.disturbance, backend=backend,
        method=spec.method, rtol=spec.rtol, atol=spec.atol, max_steps=spec.max_steps,
    )  # fmt: skip
    return StepResult(r.state, r.work, r.f, r.f_cs, r.zeta_dot, r.tau_d, r.slip_work,
                      r.slip_speed)  # fmt: skip


def _plant_numpy(s: object, tau: object, p: RobotParams, spec: PlantSpec) -> StepResult:
    """The numpy reference of :func:`plant_step`."""
    s_new, work = _control_numpy(s, tau, p, spec)
    out = forward_dynamics(s_new, tau, p, spec.plant, spec.disturbance, backend="numpy")
    return StepResult(s_new, work, out.f, out.f_cs, out.zeta_dot, out.tau_d)


def plant_step(
    s: object,
    tau: object,
    p: RobotParams,
    dt: float | PlantSpec,
    substeps: int = 1,
    plant: str = "full",
    disturbance: str = "none",
    *,
    backend: str | None = None,
    method: str = "rk4",
    rtol: float = DEFAULT_RTOL,
    atol: float | None = None,
    max_steps: int = MAX_STEPS_PER_PERIOD,
    contact: str = "rigid",
) -> StepResult:
    """One control period with tau held, plus the forces at its end: the env's step.

    Same arguments (a :class:`PlantSpec` or the keywords) and errors as
    :func:`control_step`. ``f`` is f(s_{k+1}, tau_k), what a force sensor reads at the
    end of the period (and the next controller input). For many calls with the same
    options, :class:`PlantStepper` skips the per-call option checks.
    ``contact="friction"`` (or a PlantSpec with it): the friction plant of
    :mod:`owmr_gym.contact` (s: (..., 4n+6), :func:`owmr_gym.contact.to_friction_state`
    makes one); the result also carries ``slip_work`` and ``slip_speed``. It is stiff:
    use ``method="dop853"`` (RK4 at the envs' 5 ms substep is unstable there).
    """
    spec = as_spec(dt, substeps, plant, disturbance, method, rtol, atol, max_steps, contact)
    if spec.contact == "friction":
        return _friction(s, tau, p, spec, backend)
    if _backend.resolve(backend, spec.plant) == "numba":
        return StepResult(*_backend.step(s, tau, p, spec, True))
    return _plant_numpy(s, tau, p, spec)


class PlantStepper:
    """``plant_step`` with its options bound once: the lowest-overhead entry point.

    ``stepper = PlantStepper(p, spec)`` with a :class:`PlantSpec`, or with the keywords
    ``PlantStepper(p, dt, substeps, plant, disturbance, method="rk4", rtol=DEFAULT_RTOL,
    atol=None, max_steps=MAX_STEPS_PER_PERIOD)``, and ``backend=None`` in both forms;
    ``stepper(s, tau)`` returns the same :class:`StepResult` as ``plant_step(s, tau, p,
    spec)`` (same errors: ``ValueError`` for a wrong shape or NaN/inf input,
    ``NumericalError`` on blow-up). s: (..., 2n+6), tau: (..., 2n) [N m].

    Attributes: ``p``, ``spec``, ``backend`` (the resolved one, "numba" or "numpy"),
    and the spec's fields (``dt``, ``substeps``, ``plant``, ``disturbance``, ``method``,
    ``rtol``, ``atol``, ``max_steps``) for convenience.
    """

    def __init__(
        self,
        p: RobotParams,
        dt: float | PlantSpec,
        substeps: int = 1,
        plant: str = "full",
        disturbance: str = "none",
        *,
        backend: str | None = None,
        method: str = "rk4",
        rtol: float | None = None,
        atol: float | None = None,
        max_steps: int | None = None,
        contact: str = "rigid",
    ) -> None:
        spec = as_spec(
            dt, substeps, plant, disturbance, method,
            DEFAULT_RTOL if rtol is None else rtol, atol,
            MAX_STEPS_PER_PERIOD if max_steps is None else max_steps, contact,
        )  # fmt: skip
        self.p = p
        self.spec = spec
        self.dt, self.substeps = spec.dt, spec.substeps
        self.plant, self.disturbance = spec.plant, spec.disturbance
        self.method, self.rtol, self.atol, self.max_steps = (
            spec.method, spec.rtol, spec.atol, spec.max_steps,
        )  # fmt: skip
        self.contact = spec.contact
        self._backend_arg = backend
        self.backend = _backend.resolve(backend, spec.plant)
        if self.backend == "numba" and spec.contact == "rigid":
            self._args = _backend.kernel_args(p, spec)
            pc, dc, mc = spec.codes
            self._one = (self._args.prm, spec.h, spec.substeps, dc, True, pc, mc, spec.dt,
                         spec.rtol, spec.atol, spec.max_steps)  # fmt: skip
            self._S, self._nu = p.state_dim, 2 * p.n

    def kernel_args(self) -> _backend.KernelArgs:
        """The kernel's fixed arguments (:class:`owmr_gym.backend.KernelArgs`: packed
        parameters ``prm``, ``fpar`` = (h, dt, rtol, atol), ``ipar`` = (substeps,
        disturbance, plant, method codes, max_steps)) for code that calls the plant kernel
        itself (the envs' fused step). Fresh arrays each call. ``ValueError`` unless the
        stepper runs on the numba backend."""
        if self.backend != "numba" or self.contact != "rigid":
            raise ValueError(
                "kernel_args() needs the numba backend and the rigid contact; this stepper "
                f"runs on {self.backend!r} with contact {self.contact!r}"
            )
        a = self._args
        return _backend.KernelArgs(a.prm, a.fpar.copy(), a.ipar.copy())

    def __call__(self, s: object, tau: object, params: RowParams | None = None) -> StepResult:
        """One period of every robot: s (..., S), tau (..., 2n) -> :class:`StepResult`.

        ``params`` (issue 14, ``randomize``): None (every robot is ``self.p``) or a
        :class:`~owmr_gym.params.RowParams` of B robots for s (B, S), tau (B, 2n); robot b
        then steps with ``params.params[b]`` (same n as ``self.p``) and gets exactly the
        numbers a stepper of its own gives it (numba: one batch kernel call with the packed
        rows (B, P); numpy: one reference call per group of robots sharing a RobotParams)."""
        if params is not None:
            return self._rows(s, tau, params)
        if self.contact == "friction":
            return _friction(s, tau, self.p, self.spec, self._backend_arg)
        if self.backend != "numba":
            return _plant_numpy(s, tau, self.p, self.spec)
        if _backend.one_robot(s, tau, self._S, self._nu):  # straight to the kernel
            out, st = _backend.step_one(s, tau, *self._one)
            if st:
                _backend.raise_status(st, s, tau, self.p, spec=self.spec)
            return StepResult(*_backend.split_step(out, self.p.n, True))
        return StepResult(*_backend.step(s, tau, self.p, self.spec, True))

    def _rows(self, s: object, tau: object, params: RowParams) -> StepResult:
        """:meth:`__call__` with one RobotParams per robot (see there)."""
        if type(params) is not RowParams:
            raise ValueError(f"params must be a RowParams or None, got {type(params).__name__}")
        if params.n != self.p.n:
            raise ValueError(f"params has n = {params.n} wheels, the stepper n = {self.p.n}")
        spec = self.spec
        if self.contact == "friction":
            r = friction_step_rows(
                s, tau, params, spec.dt, spec.substeps, spec.disturbance,
                backend=self._backend_arg, method=spec.method, rtol=spec.rtol, atol=spec.atol,
                max_steps=spec.max_steps,
            )  # fmt: skip
            return StepResult(r.state, r.work, r.f, r.f_cs, r.zeta_dot, r.tau_d, r.slip_work,
                              r.slip_speed)  # fmt: skip
        if self.backend == "numba":
            prm = params.packed(_backend.pack_rows)
            return StepResult(*_backend.step_rows(s, tau, prm, self.p, spec, True))
        s, tau = broadcast_batch(check_state(s, self.p), check_torque(tau, self.p))
        B = len(params)
        if s.ndim != 2 or s.shape[0] != B:
            raise ValueError(
                f"per-robot parameters need s (B, {self.p.state_dim}) and tau (B, {2 * self.p.n})"
                f" with B = {B} robots; got batch shape {s.shape[:-1]}"
            )
        groups = params.groups()
        if len(groups) == 1:
            return _plant_numpy(s, tau, groups[0][0], spec)
        parts = [(rows, _plant_numpy(s[rows], tau[rows], q, spec)) for q, rows in groups]
        fields = []
        for name in ("state", "work", "f", "f_cs", "zeta_dot", "tau_d"):
            a0 = getattr(parts[0][1], name)
            out = np.empty((B, *a0.shape[1:]), dtype=a0.dtype)
            for rows, r in parts:
                out[rows] = getattr(r, name)
            fields.append(out)
        return StepResult(*fields)


def _check_blowup(s: np.ndarray, limit: float = BLOWUP_LIMIT) -> None:
    if not np.all(np.isfinite(s)) or np.max(np.abs(s), initial=0.0) > limit:
        raise NumericalError(BLOWUP_MESSAGE)
