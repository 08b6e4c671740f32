"""``owmr bench`` accuracy rows: the paper's closed loops against ``solve_ivp`` and the
zero-torque energy drift."""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from baselines import InverseDynamics, PDPlus
from owmr_gym.dynamics import forward_dynamics, kinetic_energy, split_state, state_derivative
from owmr_gym.integrate import control_step
from owmr_gym.params import RobotParams
from owmr_gym.scenarios import coasting_start, regulation_start, tracking_start
from owmr_gym.simulate import Measurement, simulate

from .plant import V0_INTEGRATION
from .timing import Row

__all__ = ["accuracy_rows", "closed_loop_error", "energy_drift"]


def closed_loop_error(law, s0, duration, p, dt, substeps, disturbance, method="rk4") -> float:
    """max_t |s - s_ref| / max_t |s_ref| for ``law`` in closed loop (simulate with
    ``method`` and ``substeps``), where s_ref
    integrates each control period with solve_ivp (DOP853, rtol 1e-10, atol 1e-12),
    torque held, and the law sees the same measurements as in simulate()."""
    tr = simulate(
        law, s0, duration, p, dt=dt, substeps=substeps, disturbance=disturbance, method=method
    )
    s = np.array(s0, dtype=float)
    tau_prev = np.zeros(2 * p.n)
    out = forward_dynamics(s, tau_prev, p, "full", disturbance)
    err, scale = 0.0, float(np.max(np.abs(s)))
    for k in range(round(duration / dt)):
        xi, zeta, xi_dot = split_state(s, p)
        m = Measurement(
            t=k * dt, dt=dt, state=s, xi=xi, zeta=zeta, xi_dot=xi_dot, zeta_dot=out.zeta_dot,
            f=out.f, f_cs=out.f_cs, tau_prev=tau_prev,
        )  # fmt: skip
        tau = np.asarray(law(m), dtype=float)
        sol = solve_ivp(
            lambda _t, y, tau=tau: state_derivative(y, tau, p, "full", disturbance),
            (0.0, dt), s, method="DOP853", rtol=1e-10, atol=1e-12,
        )  # fmt: skip
        s = sol.y[:, -1]
        out = forward_dynamics(s, tau, p, "full", disturbance)
        tau_prev = tau
        err = max(err, float(np.max(np.abs(tr.state[k + 1] - s))))
        scale = max(scale, float(np.max(np.abs(s))))
    return err / scale


def energy_drift(p, dt, substeps, duration, method="rk4") -> float:
    """max over the control periods of |K(t) - K(0)| / K(0), zero torque from the
    notes' start (section 6), as the plant tests measure it."""
    s = coasting_start(p)
    k0 = kinetic_energy(s, p)
    tau = np.zeros(2 * p.n)
    worst = 0.0
    for _ in range(round(duration / dt)):
        s = control_step(s, tau, p, dt, substeps, method=method)
        worst = max(worst, float(abs(kinetic_energy(s, p) - k0) / k0))
    return worst


def accuracy_rows(env_dt, env_substeps, duration, env_method="rk4") -> list[Row]:
    """The paper's closed loops at their control period (0.01 s, Section V) with
    simulate()'s default integration, one RK4 step per period (owmr reproduce) and
    RK4 at h = 2.5 ms; the zero-torque energy drift with the env's integration, v0's
    and RK4 at h = 1e-3 s."""
    p = RobotParams()
    rows = []
    dt = 0.01
    configs = [
        ("dop853", 1, "simulate default"),
        ("rk4", 1, "one RK4 step per period, owmr reproduce"),
        ("rk4", 4, "RK4 h=2.5 ms"),
    ]
    for method, sub, label in configs:
        cfg = f"dt={dt:g}, {method}, substeps={sub} ({label}), {duration:g} s, dead zone"
        for name, ctrl, s0 in [
            ("regulation, PD+ (eq. 13)", PDPlus(params=p, dt=dt), regulation_start(p)),
            ("tracking, inverse dynamics (eq. 17)", InverseDynamics(params=p, dt=dt),
             tracking_start(p)),
        ]:  # fmt: skip
            e = closed_loop_error(ctrl.as_law(), s0, duration, p, dt, sub, "deadzone", method)
            rows.append(Row(f"accuracy: {name}", cfg, e, "rel. error", None, "<= 1e-6"))
    drifts = [(env_dt, env_substeps, env_method, "env default")]
    if (env_method, env_substeps) != V0_INTEGRATION:
        drifts.append((env_dt, V0_INTEGRATION[1], V0_INTEGRATION[0], "v0 envs"))
    drifts.append((0.01, 10, "rk4", "h=1e-3 s"))
    for d_, s_, m_, label in drifts:
        drift = energy_drift(p, d_, s_, duration, m_)
        cfg = f"dt={d_:g}, {m_}, substeps={s_} ({label}), {duration:g} s"
        rows.append(
            Row(
                "accuracy: zero-torque energy drift", cfg, drift, "rel.", None, "1e-6 (plant tests)"
            )
        )
    return rows
