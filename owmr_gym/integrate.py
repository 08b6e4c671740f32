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

import functools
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
    "METHODS",
    "DEFAULT_RTOL",
    "ATOL_PER_RTOL",
    "MAX_STEPS_PER_PERIOD",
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


#: integration methods of :func:`control_step` / :func:`plant_step` (module docstring)
METHODS = ("rk4", "dop853")

#: relative tolerance of ``method="dop853"``. Measured at the env period dt = 0.02 s with 4
#: substeps (first trial step 5 ms), atol = ATOL_PER_RTOL * rtol, numba kernel (issue 6):
#: zero-torque energy drift from the notes' start (bench.energy_drift), max over 10 s, is
#: 5.9e-7 / 2.7e-7 / 6.3e-8 / 1.6e-8 / 1.3e-8 at rtol 1e-6 / 3e-7 / 1e-7 / 3e-8 / 1e-8, at
#: 25.6 / 25.9 / 26.2 / 26.8 / 28.7 evaluations per period (about 2.1 steps; RK4 x 4 takes
#: 17 and drifts 2.4e-4). The paper's closed loops (PD+ regulation, inverse-dynamics
#: tracking, dead zone, 10 s) stay within 3e-11 of solve_ivp at all of them. 1e-7 is the
#: cheapest with a wide (16x) margin on the 1e-6 drift goal; tighter costs ~1-10% more.
#: With 1 substep (first trial step = dt) at 1e-7: 17.8 evaluations, drift 2.3e-7.
DEFAULT_RTOL = 1e-7

#: default absolute tolerance of ``method="dop853"`` is ``ATOL_PER_RTOL * rtol``, in state
#: units (m, rad, m/s, rad/s): it only matters for components near zero (velocities
#: ~0.1-1 m/s, angles ~1 rad), where it keeps the control relative down to 1e-3 of them.
#: (Measured at rtol 1e-7: atol = rtol, 1e-3 rtol, 1e-6 rtol give drift 1.0e-7, 6.3e-8,
#: 6.0e-8 at the same 26.2 evaluations per period.)
ATOL_PER_RTOL = 1e-3

#: cap on the DOP853 steps (accepted + rejected) in one control period; beyond it
#: NumericalError (the state is blowing up or the tolerance is out of reach)
MAX_STEPS_PER_PERIOD = 10_000

# DOP853 step-size control (Hairer, Norsett, Wanner, Solving ODEs I, sec. II.4, II.10)
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0
_ERR_EXP = -1.0 / 8.0  # the error estimate is of order 8 in h (7 + 1)
_MIN_STEP_FRACTION = 1e-12  # a step below this fraction of dt is an underflow: NumericalError
_LAST_STRETCH = 1.01  # Hairer's DOP853: take the rest of the period if t + 1.01 h >= dt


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


def _check_method(method: object) -> str:
    return check_choice(method, "method", METHODS)


def _check_tols(rtol: object, atol: object) -> tuple[float, float]:
    """(rtol, atol) as floats: rtol finite in (0, 1), atol finite > 0 or None
    (then ATOL_PER_RTOL * rtol)."""
    if type(rtol) is float and 0.0 < rtol < 1.0:  # the common case, no conversion
        r = rtol
    else:
        r = math.nan
        if not isinstance(rtol, bool):
            try:
                r = float(rtol)  # type: ignore[arg-type]
            except (TypeError, ValueError):
                pass
        if not (0.0 < r < 1.0):
            raise ValueError(
                f"rtol (relative tolerance of method 'dop853') must be a finite number in "
                f"(0, 1), got {rtol!r}"
            )
    if atol is None:
        return r, ATOL_PER_RTOL * r
    a = math.nan
    if not isinstance(atol, bool):
        try:
            a = float(atol)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            pass
    if not (0.0 < a < math.inf):
        raise ValueError(
            f"atol (absolute tolerance of method 'dop853') must be a finite number > 0 "
            f"or None (ATOL_PER_RTOL * rtol), got {atol!r}"
        )
    return r, a


def _check_max_steps(max_steps: object) -> int:
    if isinstance(max_steps, bool) or not isinstance(max_steps, int | np.integer) or max_steps < 1:
        raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
    return int(max_steps)


def _check_integration(method, rtol, atol, max_steps) -> tuple[str, float, float, int]:
    """Validated (method, rtol, atol, max_steps); the tolerances are checked for every
    method (so a bad value never passes silently), used only by "dop853"."""
    return _check_method(method), *_check_tols(rtol, atol), _check_max_steps(max_steps)


def _max_steps_message(max_steps: int, dt: float, rtol: float, atol: float) -> str:
    return (
        f"method 'dop853' needed more than max_steps = {max_steps} steps in one control "
        f"period dt = {dt} s (rtol = {rtol}, atol = {atol}): the state is blowing up or the "
        "tolerance is out of reach; reduce the torque, loosen rtol/atol or raise max_steps"
    )


def _underflow_message(dt: float, rtol: float, atol: float) -> str:
    return (
        f"method 'dop853': the step fell below {_MIN_STEP_FRACTION:g} of the control period "
        f"dt = {dt} s (rtol = {rtol}, atol = {atol}): the integration is blowing up "
        "(non-finite or exploding state); reduce the torque or check the state"
    )


_ACCEL_MESSAGE = (
    "the plant produced a non-finite xi_ddot (numerical blow-up); "
    "reduce the step or the torque, or check the state"
)


@functools.cache
def _dop853_tableau() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A (12, 12), B (12,), C (12,), E3 (13,), E5 (13,)) of Dormand-Prince 8(5,3)
    (Hairer, Norsett, Wanner, Solving ODEs I, sec. II.10), read from scipy's public
    class attributes scipy.integrate.DOP853.A/.B/.C/.E3/.E5. E3/E5 weigh the 12
    stages and, as 13th entry, f at the new point (FSAL); read-only copies."""
    from scipy.integrate import DOP853

    arrs = tuple(
        np.array(getattr(DOP853, k), dtype=np.float64, order="C")
        for k in ("A", "B", "C", "E3", "E5")
    )
    for a in arrs:
        a.setflags(write=False)
    A, B, C, E3, E5 = arrs
    if A.shape != (12, 12) or B.shape != (12,) or E3.shape != (13,) or E5.shape != (13,):
        raise ImportError("scipy.integrate.DOP853 has an unexpected tableau layout")
    return A, B, C, E3, E5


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
    A, Bw, _C, E3, E5 = _dop853_tableau()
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
        raise NumericalError(_ACCEL_MESSAGE)
    while True:
        i = np.flatnonzero(~done)
        if i.size == 0:
            break
        if np.any(n_acc[i] + n_rej[i] >= max_steps):
            raise NumericalError(_max_steps_message(max_steps, dt, rtol, atol))
        yi, ui, ti, hi = y[i], uu[i], t[i], h[i]
        last = ti + _LAST_STRETCH * hi >= dt
        hi = np.where(last, dt - ti, hi)  # the last step lands on dt
        if np.any(hi < _MIN_STEP_FRACTION * dt):
            raise NumericalError(_underflow_message(dt, rtol, atol))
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
        g = _SAFETY * err**_ERR_EXP  # err 0 -> inf, NaN -> NaN
        fac = np.where(ok, np.minimum(_MAX_FACTOR, g), np.fmax(_MIN_FACTOR, g))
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
    method: str = "rk4",
    rtol: float = DEFAULT_RTOL,
    atol: float | None = None,
    max_steps: int = MAX_STEPS_PER_PERIOD,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Advance the state by one control period ``dt`` [s] with tau held (zero-order hold).

    s: (..., 2n+6); tau: (..., 2n) commanded motor torques [N m]. ``method``
    (:data:`METHODS`): ``"rk4"`` splits the period into ``substeps`` RK4 steps
    (``rtol``, ``atol``, ``max_steps`` unused); ``"dop853"`` integrates it adaptively
    from a first trial step dt / substeps to the local error tolerance
    ``atol + rtol * |y|`` per state component (``atol`` None: ATOL_PER_RTOL * rtol),
    at most ``max_steps`` steps per period. With ``return_work`` also returns the
    work done by the net motor torques over the period, shape (...) [J], by the
    method's own quadrature (on the full plant it equals the change of kinetic
    energy to integration accuracy).

    Raises ``ValueError`` for bad input (state unchanged: the input is never
    modified) and :class:`NumericalError` if the result is not finite (or, for
    "dop853", the step count or size runs out of bounds).
    ``backend`` (``None``, ``"auto"``, ``"numpy"``, ``"numba"``): see
    :mod:`owmr_gym.backend`; on the full plant the numba kernels agree with the numpy
    reference to 1e-12 (relative).
    """
    check_choice(plant, "plant", PLANTS)
    check_choice(disturbance, "disturbance", DISTURBANCES)
    method, rtol, atol, max_steps = _check_integration(method, rtol, atol, max_steps)
    if _backend.resolve(backend, plant) == "numba":
        s, work = _backend.step(
            s, tau, p, dt, substeps, disturbance, False, plant=plant, method=method,
            rtol=rtol, atol=atol, max_steps=max_steps,
        )[:2]  # fmt: skip
        return (s, work) if return_work else s
    s, tau = broadcast_batch(check_state(s, p), check_torque(tau, p))
    dt = check_positive(dt, "dt (control period)")
    substeps = _check_substeps(substeps)
    u = tau - _tau_d(tau, p, disturbance)
    h = dt / substeps
    with np.errstate(all="ignore"):
        if method == "dop853":
            s, work = _dop853(s, u, p, plant, dt, h, rtol, atol, max_steps)[:2]
        else:
            work = np.zeros(s.shape[:-1])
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
    method: str = "rk4",
    rtol: float = DEFAULT_RTOL,
    atol: float | None = None,
    max_steps: int = MAX_STEPS_PER_PERIOD,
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
    method, rtol, atol, max_steps = _check_integration(method, rtol, atol, max_steps)
    if _backend.resolve(backend, plant) == "numba":
        return StepResult(
            *_backend.step(
                s, tau, p, dt, substeps, disturbance, True, plant=plant, method=method,
                rtol=rtol, atol=atol, max_steps=max_steps,
            )
        )  # fmt: skip
    s_new, work = control_step(
        s, tau, p, dt, substeps, plant, disturbance, return_work=True, backend="numpy",
        method=method, rtol=rtol, atol=atol, max_steps=max_steps,
    )  # fmt: skip
    out = forward_dynamics(s_new, tau, p, plant, disturbance, backend="numpy")
    return StepResult(s_new, work, out.f, out.f_cs, out.zeta_dot, out.tau_d)


def _check_blowup(s: np.ndarray, limit: float = 1e12) -> None:
    if not np.all(np.isfinite(s)) or np.max(np.abs(s), initial=0.0) > limit:
        raise NumericalError(
            "integration blew up (non-finite or |state| > 1e12); the torque or the "
            "step is too large for this state: use more substeps"
        )
