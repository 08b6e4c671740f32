"""Fixed-step RK4 with a zero-order hold on the torque: conservation, agreement with
scipy's solve_ivp, convergence order, step-size checks and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import pd_law, random_states
from scipy.integrate import solve_ivp

from owmr_gym import (
    NumericalError,
    RobotParams,
    control_step,
    forward_dynamics,
    kinetic_energy,
    make_state,
    plant_step,
    rk4_step,
    simulate,
    state_derivative,
    substeps_for,
)
from owmr_gym.dynamics import disturbance_torque
from owmr_gym.references import constant_reference
from owmr_gym.scenarios import coasting_start, regulation_start, tracking_reference, tracking_start


def _free_rolling_start(p: RobotParams) -> np.ndarray:
    """Notes, section 1/6: xi = (0, 0, 0.3), eta = (0.2, -0.4, 1.0), xi' = (0.5, -0.2, 0.3):
    misaligned castors, so the steering swings at about v/d."""
    return coasting_start(p)


def _energy_drift(p, h, T=10.0, every=0.1):
    """Max relative |K(t) - K(0)| / K(0) over [0, T], zero torque, full plant, RK4 step h."""
    s = _free_rolling_start(p)
    k0 = kinetic_energy(s, p)
    n_sub = substeps_for(every, h)
    drift = 0.0
    for _ in range(round(T / every)):
        s = control_step(s, np.zeros(6), p, every, n_sub)
        drift = max(drift, abs(kinetic_energy(s, p) - k0) / k0)
    return drift


def test_energy_conserved_free_rolling(params):
    """Zero torque, no disturbance, full plant: relative drift of K < 1e-6 over 10 s at
    h = 1e-3 s (measured 1.9e-7; notes section 6: 1.5e-7)."""
    assert _energy_drift(params, h=1e-3) < 1e-6


@pytest.mark.parametrize("n", [4, 6])
def test_energy_conserved_more_wheels(n):
    """n = 4, 6 go through the same code: zero torque, misaligned castors, 2 s at h = 1e-3 s."""
    p = RobotParams(n=n)
    eta = np.linspace(-1.0, 1.2, n)
    zeta = np.stack([np.zeros(n), eta], -1).ravel()
    s = make_state([0.0, 0.0, 0.3], zeta, [0.5, -0.2, 0.3], p)
    k0 = kinetic_energy(s, p)
    drift = 0.0
    for _ in range(20):
        s = control_step(s, np.zeros(2 * n), p, 0.1, 100)
        drift = max(drift, abs(kinetic_energy(s, p) - k0) / k0)
    assert drift < 1e-6
    assert np.max(np.abs(s[3 : 3 + 2 * n][1::2] - eta)) > 0.1  # the castors did swing


def test_energy_drift_needs_the_fine_step(params):
    """Records notes section 6: the castor mode makes h = 1e-2 s drift far more (7.6e-3 in the
    notes), so the 1e-3 s step above is needed for free motion, not a formality."""
    assert _energy_drift(params, h=1e-2) > 1e-4


@pytest.mark.parametrize("disturbance", ["none", "deadzone", "eq20-literal"])
def test_rk4_work_equals_energy_change(params, rng, disturbance):
    """Under random torques held per period, the RK4 quadrature of zeta'^T (tau - tau_d)
    equals K(T) - K(0) (full plant, h = 1e-3 s; both sides carry O(h^4) error)."""
    p = params
    s0 = random_states(rng, p, 8, speed=0.5)
    s, work = s0, np.zeros(8)
    for _ in range(100):
        tau = rng.uniform(-2, 2, (8, 6))
        s, w = control_step(s, tau, p, 0.01, 10, disturbance=disturbance, return_work=True)
        work += w
    k0, k1 = kinetic_energy(s0, p), kinetic_energy(s, p)
    assert np.max(np.abs(k1 - k0 - work) / np.maximum(k0, k1)) < 1e-5
    assert np.min(np.abs(k1 - k0)) > 1e-3  # the torques did change K: not a vacuous check


# --------------------------------------------------------------------------- #
# Agreement with solve_ivp in closed loop (ZOH torque, each period separately)
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize(
    "start, ref, disturbance",
    [
        (regulation_start, lambda: constant_reference([0.0, 0.0, 0.0]), "deadzone"),
        (tracking_start, tracking_reference, "none"),
    ],
    ids=["regulation", "tracking"],
)
def test_agrees_with_solve_ivp(params, start, ref, disturbance):
    """Default integration (dt = 0.01 s, default substeps: 4) vs solve_ivp (DOP853, rtol 1e-10,
    atol 1e-12) with the same zero-order-hold torque, each control period integrated
    separately, over 10 s from the paper's starts: posture agrees to 1e-6 relative
    (measured about 2e-9 regulation, 3e-8 tracking)."""
    p, dt, T = params, 0.01, 10.0
    s0 = start(p)
    law = pd_law(p, ref())
    tr = simulate(lambda m: law(m.state, m.t), s0, T, p, dt=dt, disturbance=disturbance)
    s = s0.copy()
    xi_ref = [s[:3]]
    for k in range(round(T / dt)):
        tau = law(s, k * dt)  # the law sees the reference trajectory's own state
        sol = solve_ivp(
            lambda _t, y, tau=tau: state_derivative(y, tau, p, "full", disturbance),
            (k * dt, (k + 1) * dt),
            s,
            method="DOP853",
            rtol=1e-10,
            atol=1e-12,
        )
        assert sol.success
        s = sol.y[:, -1]
        xi_ref.append(s[:3])
    xi_ref = np.array(xi_ref)
    err = np.linalg.norm(tr.xi - xi_ref, axis=-1) / np.linalg.norm(xi_ref, axis=-1)
    assert np.max(err) < 1e-6, np.max(err)
    assert np.max(np.linalg.norm(tr.xi[-1] - tr.xi[0])) > 0.05  # the robot really moved


def test_rk4_fourth_order(params):
    """Halving h divides the error by about 2^4 (full plant, held torque, 0.2 s)."""
    p = params
    s0 = _free_rolling_start(p)
    tau = np.array([0.3, -0.1, 0.2, 0.05, -0.4, 0.1])
    T = 0.2
    sol = solve_ivp(
        lambda _t, y: state_derivative(y, tau, p), (0, T), s0, method="DOP853", rtol=1e-13,
        atol=1e-14,
    )  # fmt: skip
    exact = sol.y[:, -1]
    errs = [np.max(np.abs(control_step(s0, tau, p, T, k) - exact)) for k in (80, 160, 320)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((orders > 3.7) & (orders < 4.5)), orders


def test_control_step_is_substeps_of_rk4(params, rng):
    """control_step = `substeps` RK4 steps of h = dt/substeps with u = tau - tau_d held."""
    p = params
    s = random_states(rng, p, 4)
    tau = rng.uniform(-0.05, 0.05, (4, 6))
    u = tau - disturbance_torque(tau, p, "deadzone")
    x = s
    for _ in range(5):
        x = rk4_step(x, u, p, 0.002)
    np.testing.assert_allclose(
        control_step(s, tau, p, 0.01, 5, disturbance="deadzone"), x, rtol=1e-13, atol=1e-13
    )


def test_valid_call_leaves_input_alone(params, rng):
    s = random_states(rng, params, 4)
    tau = rng.uniform(-1, 1, (4, 6))
    keep_s, keep_t = s.copy(), tau.copy()
    out = control_step(s, tau, params, 0.01, 2, disturbance="deadzone")
    res = plant_step(s, tau, params, 0.01, 2, disturbance="deadzone")
    np.testing.assert_array_equal(s, keep_s)
    np.testing.assert_array_equal(tau, keep_t)
    out[...] = 0.0
    res.state[...] = 0.0
    np.testing.assert_array_equal(s, keep_s)  # the result does not alias the input


def test_plant_step_reports_end_of_period_forces(params, rng):
    p = params
    s = random_states(rng, p, 3)
    tau = rng.uniform(-1, 1, (3, 6))
    res = plant_step(s, tau, p, 0.01, 2, disturbance="deadzone")
    s1, w = control_step(s, tau, p, 0.01, 2, disturbance="deadzone", return_work=True)
    np.testing.assert_allclose(res.state, s1, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(res.work, w, rtol=1e-12, atol=1e-14)
    out = forward_dynamics(s1, tau, p, disturbance="deadzone")  # f(s_{k+1}, tau_k)
    np.testing.assert_allclose(res.f, out.f, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(res.f_cs, out.f_cs, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(res.zeta_dot, out.zeta_dot, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(res.tau_d, disturbance_torque(tau, p, "deadzone"))


@pytest.mark.parametrize("plant", ["full", "compact"])
def test_batched_equals_loop_and_deterministic(params, rng, plant):
    p = params
    s = random_states(rng, p, (2, 3))
    tau = rng.uniform(-1, 1, (2, 3, 6))
    a = control_step(s, tau, p, 0.01, 3, plant, "deadzone")
    b = control_step(s, tau, p, 0.01, 3, plant, "deadzone")
    np.testing.assert_array_equal(a, b)  # same inputs, same bits
    for i in range(2):
        for j in range(3):
            single = control_step(s[i, j], tau[i, j], p, 0.01, 3, plant, "deadzone")
            np.testing.assert_allclose(a[i, j], single, rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------- #
# Step sizes and bad input
# --------------------------------------------------------------------------- #
def test_substeps_for():
    assert substeps_for(0.01, 0.001) == 10
    assert substeps_for(0.01, 0.01) == 1
    assert substeps_for(0.1, 0.1 / 7) == 7
    for dt, h in [(0.01, 0.003), (0.01, 0.02), (0.01, 0.004)]:
        with pytest.raises(ValueError, match="must be a whole number of integration steps"):
            substeps_for(dt, h)
    for dt, h in [(0.0, 0.001), (-0.01, 0.001), (math.nan, 0.001), (0.01, 0.0), (0.01, math.inf)]:
        with pytest.raises(ValueError, match=r"must be finite and > 0"):
            substeps_for(dt, h)


def _bad_calls(p):
    """(description, callable(s, tau)) for each public integration entry point."""
    return [
        ("control_step", lambda s, t, **kw: control_step(s, t, p, 0.01, **kw)),
        ("plant_step", lambda s, t, **kw: plant_step(s, t, p, 0.01, **kw)),
    ]


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("where", ["state", "tau"])
def test_non_finite_input_leaves_input_unchanged(params, bad, where):
    s = _free_rolling_start(params)
    tau = np.full(6, 0.1)
    (s if where == "state" else tau)[4] = bad
    keep_s, keep_t = s.copy(), tau.copy()
    for name, call in _bad_calls(params):
        with pytest.raises(ValueError, match=rf"{where} must be finite"):
            call(s, tau)
        np.testing.assert_array_equal(s, keep_s, err_msg=name)
        np.testing.assert_array_equal(tau, keep_t, err_msg=name)
    with pytest.raises(ValueError, match="must be finite"):
        rk4_step(s, tau, params, 0.01)


@pytest.mark.parametrize(
    "kwargs, msg",
    [
        ({"plant": "reduced"}, r"unknown plant 'reduced'; allowed: 'full', 'compact'"),
        ({"disturbance": "coulomb"}, r"unknown disturbance 'coulomb'; allowed"),
        ({"substeps": 0}, r"substeps must be an integer >= 1, got 0"),
        ({"substeps": 1.5}, r"substeps must be an integer >= 1, got 1.5"),
        ({"substeps": -2}, r"substeps must be an integer >= 1"),
        ({"substeps": True}, r"substeps must be an integer >= 1, got True"),
        ({"substeps": "2"}, r"substeps must be an integer >= 1"),
    ],
)
def test_bad_options(params, kwargs, msg):
    s = _free_rolling_start(params)
    keep = s.copy()
    for _, call in _bad_calls(params):
        with pytest.raises(ValueError, match=msg):
            call(s, np.zeros(6), **kwargs)
    np.testing.assert_array_equal(s, keep)


def test_bad_shapes_and_steps(params):
    s = _free_rolling_start(params)
    with pytest.raises(ValueError, match=r"state must have shape \(\.\.\., 12\)"):
        control_step(s[:10], np.zeros(6), params, 0.01)
    with pytest.raises(ValueError, match=r"tau must have shape \(\.\.\., 6\), got shape \(3, 2\)"):
        control_step(s, np.zeros((3, 2)), params, 0.01)
    with pytest.raises(ValueError, match=r"u must have shape"):
        rk4_step(s, np.zeros(5), params, 0.01)
    for dt in (0.0, -0.01, math.nan, math.inf):
        with pytest.raises(ValueError, match=r"dt \(control period\) must be finite and > 0"):
            control_step(s, np.zeros(6), params, dt)
    with pytest.raises(ValueError, match=r"h \(integration step\) must be finite and > 0"):
        rk4_step(s, np.zeros(6), params, 0.0)


def test_blow_up_is_numerical_error(params):
    s = _free_rolling_start(params)
    keep = s.copy()
    with pytest.raises(NumericalError):
        control_step(s, np.full(6, 1e200), params, 1.0)
    with pytest.raises(NumericalError):
        plant_step(s, np.full(6, 1e200), params, 1.0)
    with pytest.raises(NumericalError):
        rk4_step(s, np.full(6, 1e200), params, 1.0)
    np.testing.assert_array_equal(s, keep)


@pytest.mark.parametrize("backend", ["numpy", "auto"])
def test_batch_shapes_broadcast_or_raise_clearly(backend):
    p = RobotParams()
    rng = np.random.default_rng(5)
    s = make_state(
        rng.normal(size=(4, 3)), rng.normal(size=(4, 6)), 0.1 * rng.normal(size=(4, 3)), p
    )
    tau = rng.normal(size=6)
    out = plant_step(s, tau, p, 0.01, backend=backend)
    ref = plant_step(s, np.broadcast_to(tau, (4, 6)), p, 0.01, backend=backend)
    np.testing.assert_array_equal(out.state, ref.state)
    s0 = s.copy()
    with pytest.raises(
        ValueError, match=r"batch shape \(4,\) of the state and \(3,\) of the torque"
    ):
        plant_step(s, rng.normal(size=(3, 6)), p, 0.01, backend=backend)
    np.testing.assert_array_equal(s, s0)


@pytest.mark.parametrize("task", ["regulation", "tracking"])
def test_paper_closed_loops_at_the_default_step_agree_with_solve_ivp(params, task):
    """simulate()'s default step (h <= DEFAULT_MAX_STEP = 2.5 ms, 4 substeps at dt = 0.01 s)
    keeps the paper's own closed loops (PD+ eq. 13, inverse dynamics eq. 17, dead zone)
    within 1e-6 of solve_ivp over 10 s (issue 6). Measured 1.2e-11 and 6.1e-8; one substep
    (h = 10 ms) gives 2.0e-5 on the tracking transient, which is why the default is finer."""
    from agents.bench.accuracy import closed_loop_error
    from baselines import InverseDynamics, PDPlus
    from owmr_gym.integrate import DEFAULT_MAX_STEP, default_substeps

    p, dt = params, 0.01
    k = default_substeps(dt)
    assert k == 4 and dt / k <= DEFAULT_MAX_STEP
    if task == "regulation":
        ctrl, s0 = PDPlus(params=p, dt=dt), regulation_start(p)
    else:
        ctrl, s0 = InverseDynamics(params=p, dt=dt), tracking_start(p)
    assert closed_loop_error(ctrl.as_law(), s0, 10.0, p, dt, k, "deadzone") < 1e-6


def test_default_substeps():
    from owmr_gym.integrate import default_substeps

    assert [default_substeps(dt) for dt in (0.001, 0.0025, 0.01, 0.02, 0.05)] == [1, 1, 4, 8, 20]
    assert default_substeps(0.01, h_max=1e-3) == 10
    with pytest.raises(ValueError, match="dt"):
        default_substeps(0.0)


def test_coasting_start_is_the_notes_state_and_needs_three_wheels(params):
    s = coasting_start(params)
    np.testing.assert_array_equal(s[:3], (0.0, 0.0, 0.3))
    np.testing.assert_array_equal(s[4:9:2], (0.2, -0.4, 1.0))  # eta_1..eta_3
    np.testing.assert_array_equal(s[-3:], (0.5, -0.2, 0.3))
    with pytest.raises(ValueError, match="n = 3 wheels, got n = 4"):
        coasting_start(RobotParams(n=4))
