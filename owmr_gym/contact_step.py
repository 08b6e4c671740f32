"""One control period of the friction plant (:mod:`owmr_gym.contact`), zero-order hold on tau.

The integration methods are those of :mod:`owmr_gym.integrate` (``"rk4"``:
``substeps`` classical RK4 steps; ``"dop853"``: adaptive Dormand-Prince 8(5,3)
with the same tableau, error norm and step control, first trial step dt /
substeps), run on the friction state (xi, zeta, xi', zeta') of shape (..., 4n + 6).
Besides the state, each method integrates two quadratures with its own weights
(they take no part in the error control, like the rigid plant's work):

- ``work``: the net motor work int zeta'^T u dt [J], u = tau - tau_d (eq. 20);
- ``slip_work``: the energy dissipated by slip, int P_slip dt >= 0 [J]
  (:func:`owmr_gym.contact.slip_power`),

so that work = delta K + slip_work to the integration accuracy, and the commanded
motor work tau^T delta zeta = work + tau_d^T delta zeta (the dead-zone loss).

Stiffness: the slip modes relax at a rate up to lambda ~ 0.44 mu N_i / v_slip
[1/s] (0.44 kg^-1 is the largest eigenvalue of G M^-1 G^T, G the Jacobian of the
slip velocities (Eq. C1), for Table I); DOP853 takes steps of about 6 / lambda
there and RK4 is unstable beyond h = 2.8 / lambda, so ``"dop853"`` is the default
here. Measured steps per period: README, section "Friction-limited contacts".

``backend`` (``None``, ``"auto"``, ``"numpy"``, ``"numba"``) as in
:mod:`owmr_gym.backend`; the numba kernels are in :mod:`owmr_gym._contact_jit`
and agree with this numpy reference to 1e-12 (tests/test_contact_jit.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import backend as _backend
from ._spec import (
    BLOWUP_LIMIT,
    BLOWUP_MESSAGE,
    DEFAULT_RTOL,
    DISTURBANCES,
    ERR_EXP,
    LAST_STRETCH,
    MAX_FACTOR,
    MAX_STEPS_PER_PERIOD,
    MIN_FACTOR,
    MIN_STEP_FRACTION,
    SAFETY,
    broadcast_batch,
    check_integration,
    check_substeps,
    check_torque,
    dop853_tableau,
    max_steps_message,
    nonfinite_message,
    underflow_message,
)
from .checks import NumericalError, check_choice, check_positive
from .contact import _check_fstate, _fderiv, _interactive, _law, _slip
from .dynamics import _internal, _tau_d
from .params import RobotParams, RowParams

__all__ = ["FrictionStepResult", "friction_step", "friction_step_rows"]


@dataclass(frozen=True)
class FrictionStepResult:
    """One control period of the friction plant (batch axes ``...``).

    Attributes:
        state:      (..., 4n+6) friction state (xi, zeta, xi', zeta') at the end of the period
        work:       (...) net motor work int zeta'^T (tau - tau_d) dt over the period [J]
        slip_work:  (...) energy dissipated by slip over the period, >= 0 [J]
        f:          (..., 3n) interactive force (F_ix, F_iy, -u_is) at the end, world frame
        f_cs:       (..., 3n) its corrected internal part (eq. 9-11)
        zeta_dot:   (..., 2n) wheel rates at the end (a copy of the state's last 2n entries)
        tau_d:      (..., 2n) disturbance torque applied during the period (eq. 20)
        slip_speed: (..., n) |v_i| at the end [m/s] (Eq. C1)
        steps:      (..., 2) int, accepted and rejected integration steps in the period
    """

    state: np.ndarray
    work: np.ndarray
    slip_work: np.ndarray
    f: np.ndarray
    f_cs: np.ndarray
    zeta_dot: np.ndarray
    tau_d: np.ndarray
    slip_speed: np.ndarray
    steps: np.ndarray


def _rk4(y, u, p, h):
    """One RK4 step: (state, work, slip work) increments with u held."""
    nu = u.shape[-1]
    m = 3 + nu  # zeta' sits at y[3:3+2n] of the derivative, as in the rigid plant
    k1, p1 = _fderiv(y, u, p)[:2]
    k2, p2 = _fderiv(y + 0.5 * h * k1, u, p)[:2]
    k3, p3 = _fderiv(y + 0.5 * h * k2, u, p)[:2]
    k4, p4 = _fderiv(y + h * k3, u, p)[:2]
    acc = k1 + 2.0 * k2 + 2.0 * k3 + k4
    y_new = y + (h / 6.0) * acc
    work = (h / 6.0) * np.sum(acc[..., 3:m] * u, axis=-1)
    slip = (h / 6.0) * (p1 + 2.0 * p2 + 2.0 * p3 + p4)
    return y_new, work, slip


def _dop853(s, u, p, dt, h0, rtol, atol, max_steps):
    """Adaptive DOP853 over [0, dt] with u held: the step control of integrate._dop853
    (same operations in the same order) on the friction plant, plus the slip quadrature.

    s (B, S), u (B, 2n). Returns (state, work, slip_work, accepted, rejected)."""
    A, Bw, _C, E3, E5 = dop853_tableau()
    S, nu = s.shape[-1], u.shape[-1]
    y = np.array(s, dtype=np.float64)  # a copy: the input is never modified
    uu = np.ascontiguousarray(u, dtype=np.float64)
    R = y.shape[0]
    t = np.zeros(R)
    h = np.full(R, float(h0))
    work = np.zeros(R)
    slip = np.zeros(R)
    n_acc = np.zeros(R, dtype=np.int64)
    n_rej = np.zeros(R, dtype=np.int64)
    rejected = np.zeros(R, dtype=bool)
    done = np.zeros(R, dtype=bool)
    f, pw = _fderiv(y, uu, p)[:2]  # FSAL: stage 1 of every step
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(pw))):
        raise NumericalError(nonfinite_message("state derivative"))
    while True:
        i = np.flatnonzero(~done)
        if i.size == 0:
            break
        if np.any(n_acc[i] + n_rej[i] >= max_steps):
            raise NumericalError(max_steps_message(max_steps, dt, rtol, atol))
        yi, ui, ti, hi = y[i], uu[i], t[i], h[i]
        last = ti + LAST_STRETCH * hi >= dt
        hi = np.where(last, dt - ti, hi)
        if np.any(hi < MIN_STEP_FRACTION * dt):
            raise NumericalError(underflow_message(dt, rtol, atol))
        hc = hi[:, None]
        K = [f[i]]
        P = [pw[i]]
        for st in range(1, 12):  # stages 2..12
            acc = np.zeros_like(yi)
            for q in range(st):
                if A[st, q] != 0.0:
                    acc = acc + A[st, q] * K[q]
            k, pk = _fderiv(yi + hc * acc, ui, p)[:2]
            K.append(k)
            P.append(pk)
        acc = np.zeros_like(yi)
        pacc = np.zeros(i.size)
        for q in range(12):
            if Bw[q] != 0.0:
                acc = acc + Bw[q] * K[q]
                pacc = pacc + Bw[q] * P[q]
        y_new = yi + hc * acc
        w = hi * np.sum(acc[:, 3 : 3 + nu] * ui, axis=-1)  # B-weighted zeta'^T u
        sw = hi * pacc  # B-weighted slip power
        f_new, p_new = _fderiv(y_new, ui, p)[:2]
        K.append(f_new)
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
        err = np.where(finite & np.isfinite(p_new), err, np.nan)
        ok = err < 1.0
        g = SAFETY * err**ERR_EXP
        fac = np.where(ok, np.minimum(MAX_FACTOR, g), np.fmax(MIN_FACTOR, g))
        fac = np.where(ok & rejected[i], np.minimum(1.0, fac), fac)
        a = i[ok]
        y[a] = y_new[ok]
        f[a] = f_new[ok]
        pw[a] = p_new[ok]
        work[a] = work[a] + w[ok]
        slip[a] = slip[a] + sw[ok]
        t[a] = np.where(last[ok], dt, ti[ok] + hi[ok])
        done[a] = last[ok]
        n_acc[a] += 1
        n_rej[i[~ok]] += 1
        rejected[i] = ~ok
        h[i] = hi * fac
    return y, work, slip, n_acc, n_rej


def friction_step(
    s: object,
    tau: object,
    p: RobotParams,
    dt: float,
    substeps: int = 1,
    disturbance: str = "none",
    *,
    backend: str | None = None,
    method: str = "dop853",
    rtol: float = DEFAULT_RTOL,
    atol: float | None = None,
    max_steps: int = MAX_STEPS_PER_PERIOD,
) -> FrictionStepResult:
    """Advance the friction plant by one control period ``dt`` [s] with tau held.

    s: (..., 4n+6) friction state (:func:`owmr_gym.contact.to_friction_state` makes one
    from a rigid state); tau: (..., 2n) commanded torques [N m]. ``method``, ``substeps``,
    ``rtol``, ``atol``, ``max_steps`` as :func:`owmr_gym.integrate.control_step` (here
    ``"dop853"`` is the default: the contact is stiff, module docstring). Raises
    ``ValueError`` for bad input (nothing is modified) and
    :class:`~owmr_gym.checks.NumericalError` on blow-up or when the step bounds run out.
    """
    check_choice(disturbance, "disturbance", DISTURBANCES)
    method, rtol, atol, max_steps = check_integration(method, rtol, atol, max_steps)
    dt = check_positive(dt, "dt (control period)")
    substeps = check_substeps(substeps)
    if _backend.resolve(backend, "full") == "numba":
        from ._contact_jit import step as _fast_step

        return FrictionStepResult(
            *_fast_step(s, tau, p, dt, substeps, disturbance, method, rtol, atol, max_steps)
        )
    return _numpy(s, tau, p, dt, substeps, disturbance, method, rtol, atol, max_steps)


def friction_step_rows(
    s: object,
    tau: object,
    params: RowParams,
    dt: float,
    substeps: int = 1,
    disturbance: str = "none",
    *,
    backend: str | None = None,
    method: str = "dop853",
    rtol: float = DEFAULT_RTOL,
    atol: float | None = None,
    max_steps: int = MAX_STEPS_PER_PERIOD,
) -> FrictionStepResult:
    """:func:`friction_step` with one RobotParams per robot: s (B, 4n+6), tau (B, 2n),
    ``params`` a :class:`~owmr_gym.params.RowParams` of B robots; robot b steps with
    ``params.params[b]`` and gets exactly the numbers :func:`friction_step` gives it alone
    with those parameters (numba: one kernel call, :func:`owmr_gym._contact_jit.step_batch_rows`;
    numpy: one reference call per group of robots sharing a RobotParams object)."""
    check_choice(disturbance, "disturbance", DISTURBANCES)
    method, rtol, atol, max_steps = check_integration(method, rtol, atol, max_steps)
    dt = check_positive(dt, "dt (control period)")
    substeps = check_substeps(substeps)
    if type(params) is not RowParams:
        raise ValueError(f"params must be a RowParams, got {type(params).__name__}")
    p = params.params[0]
    if _backend.resolve(backend, "full") == "numba":
        from ._contact_jit import pack_rows
        from ._contact_jit import step as _fast_step

        prm = params.packed(pack_rows)
        return FrictionStepResult(
            *_fast_step(s, tau, p, dt, substeps, disturbance, method, rtol, atol, max_steps, prm)
        )
    s, tau = broadcast_batch(_check_fstate(s, p), check_torque(tau, p))
    if s.ndim != 2 or s.shape[0] != len(params):
        raise ValueError(
            f"per-robot parameters need s (B, {s.shape[-1]}) and tau (B, {tau.shape[-1]}) with "
            f"B = {len(params)} robots; got batch shape {s.shape[:-1]}"
        )
    groups = params.groups()
    if len(groups) == 1:
        return _numpy(s, tau, p, dt, substeps, disturbance, method, rtol, atol, max_steps)
    parts = [
        (
            rows,
            _numpy(s[rows], tau[rows], q, dt, substeps, disturbance, method, rtol, atol, max_steps),
        )
        for q, rows in groups
    ]
    return FrictionStepResult(*_scatter(parts, len(params)))


def _scatter(parts, B):
    """The fields of dataclass results ``parts`` [(rows, result)] in row order (B rows)."""
    names = list(type(parts[0][1]).__dataclass_fields__)
    fields = []
    for name in names:
        a0 = getattr(parts[0][1], name)
        out = np.empty((B, *a0.shape[1:]), dtype=a0.dtype)
        for rows, r in parts:
            out[rows] = getattr(r, name)
        fields.append(out)
    return fields


def _numpy(s, tau, p, dt, substeps, disturbance, method, rtol, atol, max_steps):
    """The numpy reference of :func:`friction_step` (options validated)."""
    s, tau = broadcast_batch(_check_fstate(s, p), check_torque(tau, p))
    lead, S, nu = s.shape[:-1], s.shape[-1], tau.shape[-1]
    y, tt = s.reshape(-1, S), tau.reshape(-1, nu)
    tau_d = _tau_d(tt, p, disturbance)
    u = tt - tau_d
    h = dt / substeps
    with np.errstate(all="ignore"):
        if method == "dop853":
            y, work, slip, n_acc, n_rej = _dop853(y, u, p, dt, h, rtol, atol, max_steps)
        else:
            work = np.zeros(y.shape[0])
            slip = np.zeros(y.shape[0])
            for _ in range(substeps):
                y, w, sw = _rk4(y, u, p, h)
                work, slip = work + w, slip + sw
            n_acc = np.full(y.shape[0], substeps, dtype=np.int64)
            n_rej = np.zeros(y.shape[0], dtype=np.int64)
    if not np.all(np.isfinite(y)) or np.max(np.abs(y), initial=0.0) > BLOWUP_LIMIT:
        raise NumericalError(BLOWUP_MESSAGE)
    vx, vy = _slip(y, p)[:2]
    f = _interactive(*_law(vx, vy, p)[:2], u)
    f_cs = _internal(f, y[:, 2], p)[2]
    sh = lambda a, *tail: a.reshape((*lead, *tail))  # noqa: E731
    return FrictionStepResult(
        sh(y, S), sh(work), sh(slip), sh(f, 3 * p.n), sh(f_cs, 3 * p.n),
        sh(y[:, S - nu :].copy(), nu), sh(tau_d, nu), sh(np.hypot(vx, vy), p.n),
        sh(np.stack([n_acc, n_rej], axis=-1), 2),
    )  # fmt: skip
