"""Dynamics (Section III): the full plant (all three rows of eq. 5 per wheel) and the
compact plant (eq. 6-7 as printed), disturbance conventions (eq. 20), batching.

Every identity is checked against matrices built from the public kinematics
functions, not against the plant's own internal terms.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import WHEEL_COUNTS, random_states, states, torques
from hypothesis import given
from hypothesis import strategies as st

from owmr_gym import (
    DISTURBANCES,
    PLANTS,
    NumericalError,
    RobotParams,
    control_step,
    forward_dynamics,
    internal_force,
    kinetic_energy,
    make_state,
    motor_power,
    split_state,
    state_derivative,
)
from owmr_gym import kinematics as K
from owmr_gym.dynamics import disturbance_torque

NS = pytest.mark.parametrize("n", WHEEL_COUNTS)
ALL_N = pytest.mark.parametrize("n", (2, *WHEEL_COUNTS))


def _notes_start(p: RobotParams) -> np.ndarray:
    """Notes, section 1: xi = (0, 0, 0.3), eta = (0.2, -0.4, 1.0), xi' = (0.5, -0.2, 0.3)."""
    return make_state([0.0, 0.0, 0.3], [0.0, 0.2, 0.0, -0.4, 0.0, 1.0], [0.5, -0.2, 0.3], p)


def _max_rate(s, p):
    xi, zeta, xi_dot = split_state(s, p)
    zd = K.zeta_dot(xi, zeta, xi_dot, p)
    return max(1.0, float(np.max(np.abs(zd))), float(np.max(np.abs(xi_dot))))


def _along(fn, s, ds, h):
    """Central difference of fn along the state derivative ds."""
    return (fn(s + h * ds) - fn(s - h * ds)) / (2 * h)


# --------------------------------------------------------------------------- #
# Full plant
# --------------------------------------------------------------------------- #
@ALL_N
@given(data=st.data())
def test_full_body_equation(n, data):
    """M_C xi'' = Q^T f (eq. 5, body row) to 1e-9 relative, random states and torques."""
    p = RobotParams(n=n)
    s = data.draw(states(n, speed=2.0, turn=2.0))
    tau = data.draw(torques(n, lim=10.0))
    dist = data.draw(st.sampled_from(DISTURBANCES))
    out = forward_dynamics(s, tau, p, "full", dist)
    QT = K.qt_matrix(s[:3], p)
    lhs = p.M_C @ out.xi_ddot
    rhs = QT @ out.f
    scale = np.linalg.norm(np.abs(QT) @ np.abs(out.f))  # size of the summands of Q^T f
    assert np.linalg.norm(lhs - rhs) <= 1e-9 * scale + 1e-300


@ALL_N
@given(data=st.data())
def test_full_wheel_rows(n, data):
    """Each wheel's three rows of eq. (5), chi_i = (phi_i, eta_i, theta), beta_i'' = eta_i'' +
    theta'':  I_wb phi'' = u_r - (P_i^T f_i)_1,  I_bw beta'' = u_s - (P_i^T f_i)_2,
    I_bw beta'' = -(P_i^T f_i)_3; and zeta'' = Jbar xi'' + Jbar' xi' (eq. 6, third row)."""
    p = RobotParams(n=n)
    s = data.draw(states(n, speed=2.0, turn=2.0))
    tau = data.draw(torques(n, lim=10.0))
    dist = data.draw(st.sampled_from(DISTURBANCES))
    out = forward_dynamics(s, tau, p, "full", dist)
    xi, zeta, xi_dot = split_state(s, p)
    u = tau - out.tau_d
    PiT_f = np.einsum("nji,nj->ni", K.p_matrices(xi, zeta, p), out.f.reshape(n, 3))
    phi_dd = out.zeta_ddot[0::2]
    beta_dd = out.zeta_ddot[1::2] + out.xi_ddot[2]
    scale = 1.0 + np.max(np.abs(PiT_f)) + np.max(np.abs(u))
    np.testing.assert_allclose(p.I_wb * phi_dd, u[0::2] - PiT_f[:, 0], atol=1e-10 * scale)
    np.testing.assert_allclose(p.I_bw * beta_dd, u[1::2] - PiT_f[:, 1], atol=1e-10 * scale)
    np.testing.assert_allclose(p.I_bw * beta_dd, -PiT_f[:, 2], atol=1e-10 * scale)
    Jb, Jd = K.jbar(xi, zeta, p), K.jbar_dot(xi, zeta, xi_dot, p)
    zdd = Jb @ out.xi_ddot + Jd @ xi_dot
    np.testing.assert_allclose(out.zeta_ddot, zdd, atol=1e-10 * (1 + np.max(np.abs(zdd))))
    np.testing.assert_allclose(out.zeta_dot, Jb @ xi_dot, atol=1e-12 * _max_rate(s, p))


@NS
@given(data=st.data())
def test_zeta_ddot_is_derivative_of_zeta_dot(n, data):
    """zeta'' equals a finite difference of zeta'(s) along the plant's own motion ds/dt."""
    p = RobotParams(n=n)
    s = data.draw(states(n))
    tau = data.draw(torques(n))
    ds = state_derivative(s, tau, p)
    out = forward_dynamics(s, tau, p)
    w = _max_rate(s, p) + np.max(np.abs(out.xi_ddot))
    h = 1e-6 / w

    def zd(x):
        xi, zeta, xi_dot = split_state(x, p)
        return K.zeta_dot(xi, zeta, xi_dot, p)

    fd = _along(zd, s, ds, h)
    np.testing.assert_allclose(fd, out.zeta_ddot, atol=1e-6 * (1 + np.max(np.abs(fd))))
    # and ds/dt = (xi', zeta', xi'')
    np.testing.assert_allclose(ds[3 + 2 * n :], out.xi_ddot, rtol=1e-12, atol=1e-12 * w)
    np.testing.assert_allclose(ds[3 : 3 + 2 * n], out.zeta_dot, rtol=1e-12, atol=1e-12 * w)
    np.testing.assert_array_equal(ds[:3], s[3 + 2 * n :])


@pytest.mark.parametrize("plant", PLANTS)
@given(data=st.data())
def test_affine_in_torque(plant, data):
    """At a fixed state, xi'' and f are affine in tau (disturbance none)."""
    p = RobotParams()
    s = data.draw(states(3))
    t1, t2 = data.draw(torques(3)), data.draw(torques(3))
    lam = data.draw(st.floats(-2.0, 3.0))
    o1, o2 = forward_dynamics(s, t1, p, plant), forward_dynamics(s, t2, p, plant)
    om = forward_dynamics(s, lam * t1 + (1 - lam) * t2, p, plant)
    for name in ("xi_ddot", "f", "f_cs", "zeta_ddot"):
        a, b = getattr(o1, name), getattr(o2, name)
        mix = lam * a + (1 - lam) * b
        scale = 1.0 + max(abs(lam), abs(1 - lam)) * (np.max(np.abs(a)) + np.max(np.abs(b)))
        np.testing.assert_allclose(getattr(om, name), mix, atol=1e-9 * scale, err_msg=name)


@ALL_N
@given(data=st.data())
def test_full_energy_rate_equals_motor_power(n, data):
    """dK/dt along the full plant's motion = zeta'^T (tau - tau_d), any torque/disturbance;
    K uses beta_i' = eta_i' + theta'."""
    p = RobotParams(n=n)
    s = data.draw(states(n))
    tau = data.draw(torques(n))
    dist = data.draw(st.sampled_from(DISTURBANCES))
    ds = state_derivative(s, tau, p, "full", dist)
    h = 1e-6 / (_max_rate(s, p) + np.max(np.abs(ds)))
    dK = _along(lambda x: kinetic_energy(x, p), s, ds, h)
    power = motor_power(s, tau, p, dist)
    xi, zeta, xi_dot = split_state(s, p)
    u = tau - disturbance_torque(tau, p, dist)
    scale = 1.0 + np.sum(np.abs(K.zeta_dot(xi, zeta, xi_dot, p) * u)) + kinetic_energy(s, p)
    assert abs(dK - power) <= 1e-6 * scale, (dK, power)


def test_kinetic_energy_definition(params):
    """K = xi'^T M_C xi'/2 + sum_i (I_wb phi_i'^2 + I_bw (eta_i' + theta')^2)/2 at the notes' start
    (75.86 J; the eta'-only form of eq. 6 would give 76.44 J, notes section 1)."""
    p = params
    s = _notes_start(p)
    xi, zeta, xi_dot = split_state(s, p)
    zd = K.zeta_dot(xi, zeta, xi_dot, p)
    k_body = 0.5 * xi_dot @ p.M_C @ xi_dot
    k_wheels = 0.5 * (p.I_wb * np.sum(zd[0::2] ** 2) + p.I_bw * np.sum((zd[1::2] + xi_dot[2]) ** 2))
    assert kinetic_energy(s, p) == pytest.approx(k_body + k_wheels, rel=1e-14)
    assert kinetic_energy(s, p) == pytest.approx(75.86, abs=0.005)
    assert k_body + 0.5 * np.sum(p.M_zeta * zd**2) == pytest.approx(76.44, abs=0.005)


def test_torques_in_ker_jbar_t_do_not_move_the_body(rng, params_n):
    """Notes, section 5: tau + N n (N a basis of Ker(Jbar^T)) changes f_cs, not the motion."""
    p = params_n
    s = random_states(rng, p, 16)
    tau = rng.uniform(-3, 3, (16, 2 * p.n))
    N = K.null_space_jbar_t(s[:, :3], s[:, 3 : 3 + 2 * p.n], p)
    nn = rng.uniform(-3, 3, (16, 2 * p.n - 3))
    tau2 = tau + np.einsum("bij,bj->bi", N, nn)
    o1, o2 = forward_dynamics(s, tau, p), forward_dynamics(s, tau2, p)
    np.testing.assert_allclose(o2.xi_ddot, o1.xi_ddot, atol=1e-11)
    assert np.min(np.linalg.norm(o2.f_cs - o1.f_cs, axis=-1)) > 1e-3


def test_plant_output_decomposition_matches_internal_force(rng, params):
    s = random_states(rng, params, 8)
    out = forward_dynamics(s, rng.uniform(-2, 2, (8, 6)), params)
    fc, fcm, fcs = internal_force(out.f, s[:, :3], params)
    for a, b in ((out.f_c, fc), (out.f_cm, fcm), (out.f_cs, fcs)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.max(np.abs(fc)))


# --------------------------------------------------------------------------- #
# Compact plant (eq. 6-7)
# --------------------------------------------------------------------------- #
def _compact_A(s, p):
    """A = M_zeta Jbar M_C^-1 Q^T + P^T from the public kinematics (eq. 7)."""
    xi, zeta, _ = split_state(s, p)
    Jb, QT, PT = K.jbar(xi, zeta, p), K.qt_matrix(xi, p), K.pt_matrix(xi, zeta, p)
    return np.diag(p.M_zeta) @ Jb @ np.linalg.inv(p.M_C) @ QT + PT


@NS
@given(data=st.data())
def test_compact_rows_and_min_norm(n, data):
    """Compact plant: M_zeta zeta'' = u - P^T f, M_C xi'' = Q^T f, zeta'' = Jbar xi'' + Jbar' xi'
    (eq. 6), with f the minimum-norm solution of eq. (7): A f = u - M_zeta Jbar' xi' and f is
    orthogonal to Ker(A)."""
    p = RobotParams(n=n)
    s = data.draw(states(n))
    tau = data.draw(torques(n))
    dist = data.draw(st.sampled_from(DISTURBANCES))
    out = forward_dynamics(s, tau, p, "compact", dist)
    xi, zeta, xi_dot = split_state(s, p)
    u = tau - out.tau_d
    PT, QT = K.pt_matrix(xi, zeta, p), K.qt_matrix(xi, p)
    Jb, Jd = K.jbar(xi, zeta, p), K.jbar_dot(xi, zeta, xi_dot, p)
    scale = 1.0 + np.max(np.abs(PT @ out.f)) + np.max(np.abs(u))
    np.testing.assert_allclose(p.M_zeta * out.zeta_ddot, u - PT @ out.f, atol=1e-9 * scale)
    np.testing.assert_allclose(p.M_C @ out.xi_ddot, QT @ out.f, atol=1e-9 * scale)
    np.testing.assert_allclose(out.zeta_ddot, Jb @ out.xi_ddot + Jd @ xi_dot, atol=1e-9 * scale)
    A = _compact_A(s, p)
    np.testing.assert_allclose(A @ out.f, u - p.M_zeta * (Jd @ xi_dot), atol=1e-9 * scale)
    _, sv, Vt = np.linalg.svd(A)
    assert sv[-1] > 1e-8 * sv[0]  # A has full row rank 2n: (7) is solvable
    ker = Vt[2 * n :]  # (n, 3n) basis of Ker(A)
    np.testing.assert_allclose(ker @ out.f, 0.0, atol=1e-9 * (1 + np.linalg.norm(out.f)))
    np.testing.assert_allclose(out.f, np.linalg.pinv(A) @ (A @ out.f), atol=1e-8 * scale)


def test_compact_does_not_conserve_energy(params):
    """Records that the compact plant is NOT energy-consistent, so nobody swaps it for the
    full plant silently. From the notes' start with zero torque, K (with beta') grows from
    75.86 J to about 135.5 J in 1 s (solve_ivp gives 135.50 J too), while the full plant
    keeps it (test_integrate)."""
    p = params
    s = _notes_start(p)
    zero = np.zeros(6)
    # instantaneous: dK/dt = zeta'^T tau = 0 on the full plant; about -66 W on the compact one
    for plant, expect_zero in (("full", True), ("compact", False)):
        ds = state_derivative(s, zero, p, plant)
        dK = _along(lambda x: kinetic_energy(x, p), s, ds, 1e-7)
        assert (abs(dK) < 1e-5) == expect_zero, (plant, dK)
    # over 1 s (RK4, h = 1e-3 s)
    k0 = kinetic_energy(s, p)
    sc = control_step(s, zero, p, 1.0, 1000, plant="compact")
    k_compact = kinetic_energy(sc, p)
    assert k_compact > 1.5 * k0, (k0, k_compact)
    assert k_compact == pytest.approx(135.50, abs=0.05)


def test_compact_and_full_agree_on_body_row_but_differ(rng, params):
    """Both plants satisfy M_C xi'' = Q^T f, but they are different models."""
    s = random_states(rng, params, 8)
    tau = rng.uniform(-2, 2, (8, 6))
    of, oc = forward_dynamics(s, tau, params, "full"), forward_dynamics(s, tau, params, "compact")
    assert np.min(np.linalg.norm(of.xi_ddot - oc.xi_ddot, axis=-1)) > 1e-6


# --------------------------------------------------------------------------- #
# Disturbance conventions (eq. 20, notes section 2)
# --------------------------------------------------------------------------- #
@given(tau=torques(3, lim=0.1))
def test_deadzone_reduces_magnitude_never_flips_sign(tau):
    p = RobotParams()
    tau_d = disturbance_torque(tau, p, "deadzone")
    u = tau - tau_d
    assert np.all(np.sign(u) * np.sign(tau) >= 0)  # never past zero
    np.testing.assert_allclose(np.abs(u), np.maximum(np.abs(tau) - p.tau_L, 0.0), atol=1e-15)
    assert np.all(np.abs(u) <= np.abs(tau))


@given(tau=torques(3, lim=0.1))
def test_eq20_literal_adds(tau):
    p = RobotParams()
    tau_d = disturbance_torque(tau, p, "eq20-literal")
    np.testing.assert_array_equal(tau_d, -np.sign(tau) * p.tau_L)  # eq. (20) as printed
    np.testing.assert_allclose(tau - tau_d, tau + np.sign(tau) * p.tau_L, atol=1e-15)
    assert np.all(np.abs(tau - tau_d) >= np.abs(tau))
    np.testing.assert_array_equal(disturbance_torque(tau, p, "none"), 0.0)


def test_disturbance_examples():
    p = RobotParams()
    tau = np.array([0.05, -0.005, -0.5, 0.0, 0.01, 0.02])
    # tau_L = (0.02, 0.01, 0.02, 0.01, 0.02, 0.01)
    np.testing.assert_allclose(
        tau - disturbance_torque(tau, p, "deadzone"), [0.03, 0.0, -0.48, 0.0, 0.0, 0.01]
    )
    np.testing.assert_allclose(
        tau - disturbance_torque(tau, p, "eq20-literal"), [0.07, -0.015, -0.52, 0.0, 0.03, 0.03]
    )


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("dist", DISTURBANCES)
def test_plant_applies_net_torque(plant, dist, rng, params):
    """The plant under (tau, dist) equals the plant under u = tau - tau_d with no disturbance;
    motor_power uses the same u."""
    s = random_states(rng, params, 6)
    tau = rng.uniform(-0.05, 0.05, (6, 6))
    out = forward_dynamics(s, tau, params, plant, dist)
    u = tau - disturbance_torque(tau, params, dist)
    np.testing.assert_array_equal(out.tau_d, disturbance_torque(tau, params, dist))
    ref = forward_dynamics(s, u, params, plant, "none")
    np.testing.assert_allclose(out.xi_ddot, ref.xi_ddot, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(out.f, ref.f, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(
        motor_power(s, tau, params, dist), motor_power(s, u, params), rtol=1e-12, atol=1e-15
    )


# --------------------------------------------------------------------------- #
# Batching, n = 4, 6, bad input
# --------------------------------------------------------------------------- #
@NS
@pytest.mark.parametrize("plant", PLANTS)
def test_batched_equals_loop(n, plant, rng):
    p = RobotParams(n=n)
    s = random_states(rng, p, (3, 4))
    tau = rng.uniform(-2, 2, (3, 4, 2 * n))
    out = forward_dynamics(s, tau, p, plant, "deadzone")
    ds = state_derivative(s, tau, p, plant, "deadzone")
    ke, pw = kinetic_energy(s, p), motor_power(s, tau, p, "deadzone")
    for i in range(3):
        for j in range(4):
            o = forward_dynamics(s[i, j], tau[i, j], p, plant, "deadzone")
            for name in o.__dataclass_fields__:
                np.testing.assert_allclose(
                    getattr(out, name)[i, j], getattr(o, name), rtol=1e-12, atol=1e-12
                )
            np.testing.assert_allclose(
                ds[i, j], state_derivative(s[i, j], tau[i, j], p, plant, "deadzone"), rtol=1e-12
            )
            assert ke[i, j] == pytest.approx(kinetic_energy(s[i, j], p), rel=1e-13)
            assert pw[i, j] == pytest.approx(
                motor_power(s[i, j], tau[i, j], p, "deadzone"), rel=1e-12, abs=1e-14
            )
    assert out.f.shape == (3, 4, 3 * n) and out.xi_ddot.shape == (3, 4, 3)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
@pytest.mark.parametrize("where", ["state", "tau"])
def test_non_finite_input(bad, where, params):
    s = _notes_start(params)
    tau = np.ones(6)
    arr = s if where == "state" else tau
    arr[2] = bad
    keep_s, keep_t = s.copy(), tau.copy()
    for fn in (forward_dynamics, state_derivative):
        with pytest.raises(ValueError, match=rf"{where} must be finite"):
            fn(s, tau, params)
    np.testing.assert_array_equal(s, keep_s)
    np.testing.assert_array_equal(tau, keep_t)


def test_bad_shapes_and_options(params):
    s = _notes_start(params)
    msg = r"state must have shape \(\.\.\., 12\), got shape \(11,\)"
    with pytest.raises(ValueError, match=msg):
        forward_dynamics(s[:-1], np.zeros(6), params)
    with pytest.raises(ValueError, match=r"tau must have shape \(\.\.\., 6\), got shape \(8,\)"):
        forward_dynamics(s, np.zeros(8), params)
    with pytest.raises(ValueError, match=r"unknown plant 'reduced'; allowed: 'full', 'compact'"):
        forward_dynamics(s, np.zeros(6), params, plant="reduced")
    with pytest.raises(ValueError, match=r"unknown disturbance 'friction'; allowed: 'none'"):
        state_derivative(s, np.zeros(6), params, disturbance="friction")
    with pytest.raises(ValueError, match="unknown disturbance"):
        motor_power(s, np.zeros(6), params, disturbance="dead zone")
    with pytest.raises(ValueError, match="state must have shape"):
        kinetic_energy(np.zeros((2, 10)), params)
    with pytest.raises(ValueError, match="numeric array"):
        forward_dynamics(s, "torque", params)


def test_overflow_is_numerical_error(params):
    s = _notes_start(params)
    s[-3:] = 1e200  # finite input, but the plant's quadratic terms overflow
    with pytest.raises(NumericalError):
        forward_dynamics(s, np.zeros(6), params)
    with pytest.raises(NumericalError):
        state_derivative(s, np.zeros(6), params)
