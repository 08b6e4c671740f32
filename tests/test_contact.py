"""The friction plant (owmr_gym.contact, owmr_gym.contact_step), numpy reference.

Properties checked: the rigid plant's equations are Eq. (C3) with its interactive force
as the ground force; energy balance with the slip dissipation; the rigid plant is the
limit mu -> infinity (first order, measured); creep without slip under small torques;
slip under a large squeeze in Ker(Jbar^T), which the rigid plant absorbs at rest;
normal loads; friction utilisation; bad input.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest
from conftest import WHEEL_COUNTS

from owmr_gym import NumericalError, RobotParams, forward_dynamics, plant_step
from owmr_gym.contact import (
    _fderiv,
    _slip,
    contact_force,
    creep_speed,
    friction_derivative,
    friction_forces,
    friction_kinetic_energy,
    friction_utilisation,
    normal_loads,
    slip_power,
    slip_speed,
    to_friction_state,
    to_rigid_state,
)
from owmr_gym.contact_step import friction_step
from owmr_gym.dynamics import kinetic_weights
from owmr_gym.kinematics import allocation, null_space_jbar_t

DT = 0.02


def random_fstate(p, batch, seed, speed=0.5):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-3.0, 3.0, size=(batch, 3 + 2 * p.n))
    qd = rng.normal(0.0, speed, size=(batch, 3 + 2 * p.n))
    return np.concatenate([q, qd], axis=-1), rng


def rest_state(p):
    """At rest, castors at assorted steering angles (xi = 0, zeta' = 0)."""
    s = np.zeros(p.state_dim)
    s[4 : 3 + 2 * p.n : 2] = np.linspace(-0.5, 1.0, p.n)
    return s


@pytest.mark.parametrize("n", WHEEL_COUNTS)
def test_rigid_plant_is_eq_c3_with_its_ground_force(n):
    """zeta' = Jbar xi' gives zero slip (Eq. C1 = eq. 3), and the rigid plant's
    accelerations satisfy Eq. (C3) with F_i = f_i(1:2), f_itau = -u_is: its horizontal
    interactive force IS the ground force (what friction_utilisation reads)."""
    p = RobotParams(n=n)
    rng = np.random.default_rng(n)
    s = rng.normal(size=(7, p.state_dim))
    tau = rng.normal(size=(7, 2 * n))
    out = forward_dynamics(s, tau, p, backend="numpy")
    sf = to_friction_state(s, p)
    vx, vy, cb, sb, ca, sa = _slip(sf, p)
    assert np.max(np.abs(vx)) < 1e-14 and np.max(np.abs(vy)) < 1e-14
    fw = out.f.reshape(7, n, 3)
    fx, fy = fw[..., 0], fw[..., 1]
    np.testing.assert_array_equal(fw[..., 2], -tau[:, 1::2])
    xdd = np.stack(
        [
            fx.sum(-1) / p.m0,
            fy.sum(-1) / p.m0,
            (np.sum(p.D * (ca * fy - sa * fx), -1) - tau[:, 1::2].sum(-1)) / p.I0,
        ],
        -1,
    )
    phidd = (tau[:, 0::2] + p.r * (cb * fx + sb * fy)) / p.I_wb
    etadd = (tau[:, 1::2] + p.d * (cb * fy - sb * fx)) / p.I_bw - xdd[:, 2:3]
    scale = np.max(np.abs(out.zeta_ddot))
    np.testing.assert_allclose(xdd, out.xi_ddot, atol=1e-12 * scale)
    np.testing.assert_allclose(phidd, out.zeta_ddot[:, 0::2], atol=1e-12 * scale)
    np.testing.assert_allclose(etadd, out.zeta_ddot[:, 1::2], atol=1e-12 * scale)


@pytest.mark.parametrize("n", WHEEL_COUNTS)
def test_power_balance_is_exact(n):
    """dK/dt = zeta'^T u - P_slip at every state, and P_slip = -sum F_i . v_i >= 0."""
    p = RobotParams(n=n)
    s, rng = random_fstate(p, 9, seed=n)
    u = rng.normal(size=(9, 2 * n))
    ds, power, _fx, _fy = _fderiv(s, u, p)
    m = 3 + 2 * n
    w, wd = s[:, m:].copy(), ds[:, m:].copy()
    w[:, 4::2] += w[:, 2:3]  # beta_i'
    wd[:, 4::2] += wd[:, 2:3]
    dK = np.sum(2.0 * kinetic_weights(p) * w * wd, axis=-1)
    rhs = np.sum(s[:, m + 3 :] * u, axis=-1) - power
    np.testing.assert_allclose(dK, rhs, rtol=1e-12, atol=1e-12 * np.max(np.abs(power)))
    F = contact_force(s, p)
    v = np.stack(_slip(s, p)[:2], axis=-1)
    np.testing.assert_allclose(slip_power(s, p), -np.sum(F * v, axis=(-1, -2)), rtol=1e-13)
    assert np.all(power >= 0.0)
    np.testing.assert_allclose(power, slip_power(s, p), rtol=1e-15)
    np.testing.assert_allclose(ds, friction_derivative(s, u, p), rtol=1e-15)


@pytest.mark.parametrize("disturbance", ["none", "deadzone"])
def test_energy_balance_over_a_sequence(disturbance):
    """Over 15 periods of random torques: commanded motor work tau^T delta zeta =
    delta K + slip dissipation + dead-zone loss tau_d^T delta zeta, to the integrator's
    tolerance; the net work of the quadrature equals u^T delta zeta."""
    p = RobotParams()
    rng = np.random.default_rng(4)
    s = to_friction_state(rest_state(p), p)
    K0 = friction_kinetic_energy(s, p)
    m = 3 + 2 * p.n
    motor = slip = dead = 0.0
    scale = 0.0
    for _ in range(15):
        tau = rng.uniform(-3.0, 3.0, size=2 * p.n)
        r = friction_step(s, tau, p, DT, 4, disturbance, backend="numpy")
        dz = r.state[3:m] - s[3:m]
        np.testing.assert_allclose(r.work, (tau - r.tau_d) @ dz, rtol=1e-9)
        motor += tau @ dz
        dead += r.tau_d @ dz
        slip += r.slip_work
        scale += abs(tau @ dz)
        assert r.slip_work >= 0.0
        s = r.state
    dK = friction_kinetic_energy(s, p) - K0
    assert slip > 0.05 * scale  # the torques are large enough to slip
    assert abs(motor - (dK + slip + dead)) < 1e-6 * scale
    if disturbance == "deadzone":
        assert dead != 0.0


def _run_pair(p, s0, tau, periods):
    """max |xi_friction - xi_rigid| over ``periods`` periods under a held torque."""
    sr, sf = s0.copy(), to_friction_state(s0, p)
    diff, util = 0.0, 0.0
    for _ in range(periods):
        rr = plant_step(sr, tau, p, DT, 4, method="dop853", backend="numpy")
        sr = rr.state
        util = max(util, float(np.max(friction_utilisation(rr.f, p))))
        sf = friction_step(sf, tau, p, DT, 4, backend="numpy").state
        diff = max(diff, float(np.max(np.abs(sf[:3] - sr[:3]))))
    return diff, util


def test_rigid_plant_is_the_limit_of_large_mu():
    """Inside the cone the difference to the rigid plant shrinks like 1 / mu (the creep
    speed is v_slip rho / sqrt(1 - rho^2), rho ~ 1 / mu). Measured (10 periods):
    2.4e-4, 1.2e-4, 6.0e-5 m at mu = 0.8, 1.6, 3.2."""
    p0 = RobotParams()
    s0 = rest_state(p0)
    JT, _ = allocation(s0[:3], s0[3:9], p0)
    tau = JT @ np.array([30.0, -15.0, 2.0])  # a body wrench [N, N, N m], min-norm torques
    diffs = []
    for mu in (0.8, 1.6, 3.2):
        d, util = _run_pair(replace(p0, mu=mu), s0, tau, 10)
        assert util < 0.5  # the rigid plant stays well inside the cone
        diffs.append(d)
    assert diffs[0] > diffs[1] > diffs[2] > 0.0
    for a, b in itertools.pairwise(diffs):
        assert 1.8 < a / b < 2.2  # first order in 1 / mu


def _squeeze(p, s0, magnitude):
    N = null_space_jbar_t(s0[:3], s0[3 : 3 + 2 * p.n], p)
    t = N @ np.ones(N.shape[-1])
    return magnitude * t / np.linalg.norm(t)


def test_no_slip_under_a_small_squeeze():
    """A small torque in Ker(Jbar^T) (0.5 N m): the rigid plant stays at rest with the
    ground force well inside the cone; the friction plant only creeps, at a slip speed
    below creep_speed(utilisation) << v_slip, and the body barely moves."""
    p = RobotParams()
    s0 = rest_state(p)
    tau = _squeeze(p, s0, 0.5)
    rr = plant_step(s0, tau, p, DT, 4, method="dop853", backend="numpy")
    np.testing.assert_allclose(rr.state[:3], 0.0, atol=1e-12)
    rho_rigid = friction_utilisation(rr.f, p)
    rho = float(np.max(rho_rigid))
    assert rho < 0.1
    s = to_friction_state(s0, p)
    for _ in range(10):
        r = friction_step(s, tau, p, DT, 4, backend="numpy")
        s = r.state
        assert np.max(r.slip_speed) <= 1.05 * creep_speed(rho, p)
    assert np.max(r.slip_speed) < 0.1 * p.v_slip
    assert np.max(np.abs(s[:3])) < 1e-3  # creep only: measured 3.6e-4 rad in 0.2 s
    np.testing.assert_allclose(friction_utilisation(r.f, p), rho_rigid, rtol=0.05)


def test_slip_under_a_large_squeeze():
    """A large torque in Ker(Jbar^T) (60 N m): the rigid plant absorbs it with no motion at
    all, needing ground forces far outside the cone; the friction plant slips (slip speed
    >> v_slip), dissipates energy, and its contact forces sit at the cone's edge."""
    p = RobotParams()
    s0 = rest_state(p)
    tau = _squeeze(p, s0, 60.0)
    rr = plant_step(s0, tau, p, DT, 4, method="dop853", backend="numpy")
    np.testing.assert_allclose(rr.state, s0, atol=1e-12)  # no motion at all
    assert np.max(friction_utilisation(rr.f, p)) > 1.5
    s = to_friction_state(s0, p)
    slip = 0.0
    for _ in range(5):
        r = friction_step(s, tau, p, DT, 4, backend="numpy")
        s, slip = r.state, slip + r.slip_work
    assert np.max(r.slip_speed) > 10.0 * p.v_slip
    assert slip > 1.0  # [J]
    rho = friction_utilisation(r.f, p)
    assert np.max(rho) > 0.99 and np.all(rho < 1.0)


@pytest.mark.parametrize("n", WHEEL_COUNTS)
def test_normal_loads_balance_the_weight(n):
    p = RobotParams(n=n, m0=50.0, g=9.8)
    N = normal_loads(p)
    assert N.shape == (n,)
    np.testing.assert_allclose(N.sum(), 50.0 * 9.8, rtol=1e-14)
    a = p.alpha_arr
    np.testing.assert_allclose([N @ np.cos(a), N @ np.sin(a)], 0.0, atol=1e-12)
    np.testing.assert_allclose(N, 490.0 / n, rtol=1e-12)  # evenly spaced wheels


def test_normal_loads_uneven_and_tipping():
    p = RobotParams(alpha=(0.0, 2.0, -2.0))
    N = normal_loads(p)
    a = p.alpha_arr
    np.testing.assert_allclose([N.sum(), N @ np.cos(a), N @ np.sin(a)], [p.m0 * p.g, 0, 0],
                               atol=1e-10)  # fmt: skip
    assert N[0] < N[1]  # wheel 1 alone on its side of C carries less
    with pytest.raises(ValueError, match="support polygon"):
        normal_loads(RobotParams(alpha=(0.0, 0.5, -0.5)))  # all on one side of C


def test_utilisation_of_the_friction_plant_is_below_one():
    p = RobotParams()
    s, rng = random_fstate(p, 20, seed=1, speed=2.0)
    tau = rng.normal(size=(20, 6))
    f, f_cs = friction_forces(s, tau, p)
    rho = friction_utilisation(f, p)
    F = contact_force(s, p)
    np.testing.assert_allclose(rho, np.linalg.norm(F, axis=-1) / (p.mu * normal_loads(p)))
    v = slip_speed(s, p)
    np.testing.assert_allclose(rho, v / np.sqrt(v**2 + p.v_slip**2), rtol=1e-12)
    assert np.all(rho < 1.0)
    np.testing.assert_allclose(f_cs.reshape(20, 3, 3).sum(axis=1), 0.0, atol=1e-9)


def test_creep_speed():
    p = RobotParams(v_slip=0.01)
    assert creep_speed(0.0, p) == 0.0
    assert math.isclose(creep_speed(0.6, p), 0.01 * 0.6 / 0.8)
    with pytest.raises(ValueError, match=r"\[0, 1\)"):
        creep_speed(1.0, p)


def test_state_conversions_round_trip():
    p = RobotParams(n=4)
    s = np.random.default_rng(0).normal(size=(3, p.state_dim))
    sf = to_friction_state(s, p)
    assert sf.shape == (3, 4 * 4 + 6)
    np.testing.assert_array_equal(to_rigid_state(sf, p), s)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"mu": 0.0}, "mu must be finite and > 0"),
        ({"mu": float("nan")}, "mu must be finite and > 0"),
        ({"mu": -0.3}, "mu must be finite and > 0"),
        ({"v_slip": 0.0}, "v_slip must be finite and > 0"),
        ({"v_slip": float("inf")}, "v_slip must be finite and > 0"),
        ({"g": -9.81}, "g must be finite and > 0"),
        ({"mu": "0.8"}, "mu must be a real number"),
        ({"mu": True}, "mu must be a real number"),
    ],
)
def test_bad_friction_parameters(kw, match):
    with pytest.raises(ValueError, match=match):
        RobotParams(**kw)


def test_bad_input_leaves_state_alone():
    p = RobotParams()
    s = to_friction_state(rest_state(p), p)
    keep = s.copy()
    with pytest.raises(ValueError, match=r"state must have shape \(\.\.\., 18\)"):
        friction_step(s[:12], np.zeros(6), p, DT, backend="numpy")
    with pytest.raises(ValueError, match="tau must be finite"):
        friction_step(s, np.full(6, np.nan), p, DT, backend="numpy")
    with pytest.raises(ValueError, match="unknown method"):
        friction_step(s, np.zeros(6), p, DT, method="euler")
    with pytest.raises(ValueError, match="unknown disturbance"):
        friction_step(s, np.zeros(6), p, DT, disturbance="coulomb")
    with pytest.raises(ValueError, match="dt"):
        friction_step(s, np.zeros(6), p, -1.0)
    np.testing.assert_array_equal(s, keep)


def test_step_bound_is_enforced():
    """A very stiff contact (v_slip 1e-6 m/s) cannot be integrated in 50 steps: a clear
    NumericalError, not a silent hang."""
    p = RobotParams(v_slip=1e-6)
    s = to_friction_state(rest_state(p), p)
    with pytest.raises(NumericalError, match="max_steps = 50"):
        friction_step(s, np.ones(6), p, DT, 4, max_steps=50, backend="numpy")
