"""The paper's controllers (baselines): convergence, IFC effect, interface, errors.

Long-horizon claims run once per module (fixtures) at a coarser control period
where the property still shows (the closed loops are smooth: the regulation
numbers at dt = 0.05 s agree with dt = 0.01 s to 4 digits).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from baselines import (
    IFCGains,
    InverseDynamics,
    InverseDynamicsGains,
    NullSpaceAllocation,
    PDPlus,
    PDPlusGains,
    controllable_projector,
)
from baselines.reproduce import posture_error, run_batch, run_scenario
from owmr_gym import RobotParams, forward_dynamics, make_state, simulate
from owmr_gym.fullobs import FullObs, full_obs_dim, pack
from owmr_gym.kinematics import jbar, pt_matrix, qhat_t
from owmr_gym.scenarios import regulation_goal, regulation_start, tracking_reference

E0_REG = math.hypot(5.0, 4.0, math.pi)  # ||xi0 - xi_r|| of Section V-A


def random_obs(rng, p, batch=()):
    """A random full observation (FullObs) with batch shape ``batch``."""
    n = p.n
    sizes = (3, 2 * n, 3, 2 * n, 3 * n, 2 * n, 3, 3, 3)
    return FullObs(*(rng.normal(size=(*batch, k)) for k in sizes))


# --------------------------------------------------------------------------- #
# Long-horizon behaviour (Section V)
# --------------------------------------------------------------------------- #
@pytest.fixture(scope="module")
def regulation_runs():
    """PD+ from the paper's start for 450 s at dt = 0.05 s, without and with the dead zone."""
    return {
        dist: run_scenario("regulation", "pdplus", "full", 0.05, 450.0, dist)
        for dist in ("none", "deadzone")
    }


def test_pdplus_without_disturbance_converges_below_1e_2(regulation_runs):
    tr, m = regulation_runs["none"]
    en = np.linalg.norm(posture_error(tr, regulation_goal()), axis=-1)
    assert en[0] == pytest.approx(E0_REG)
    assert m["final_error"] < 1e-2
    # and it is still converging, not just passing through
    assert np.all(np.diff(en[-2000:]) <= 1e-12)


def test_pdplus_with_deadzone_bounded_and_ends_near_goal(regulation_runs):
    tr, m = regulation_runs["deadzone"]
    en = np.linalg.norm(tr.xi - np.array([0.0, 0.0, 0.0]), axis=-1)
    assert np.max(en) <= E0_REG * (1 + 1e-9)  # never further away than the start
    assert m["final_error"] < 0.05 * E0_REG  # near the goal, within the dead-zone band
    assert np.max(np.abs(tr.xi_dot[-1])) < 1e-3  # and (almost) at rest
    # the dead zone leaves an offset the undisturbed run does not have
    assert m["final_error"] > regulation_runs["none"][1]["final_error"]


def test_pdplus_lyapunov_function_decreases():
    """Proposition 1, eq. (14): V = K + xi_e^T Kp xi_e / 2 is non-increasing (no disturbance)."""
    p = RobotParams()
    ctrl = PDPlus(params=p)
    tr = simulate(ctrl.as_law(), regulation_start(p), 20.0, p, dt=0.01, plant="full")
    V = tr.kinetic_energy + 0.5 * np.sum(2.5 * tr.xi**2, axis=-1)
    assert np.max(np.diff(V)) <= 1e-9 * V[0]
    assert V[-1] < 0.7 * V[0]  # and it does dissipate


def test_inverse_dynamics_tracking_error_bounded_after_transient():
    tr, m = run_scenario("tracking", "invdyn", "full", 0.01, 120.0)
    en = np.linalg.norm(posture_error(tr, tracking_reference()), axis=-1)
    k = round(60.0 / 0.01)
    assert en[0] > 3.0  # the paper's start is far from the reference
    assert np.max(en[k:]) < 0.02  # bounded after the transient
    assert m["max_error_second_half"] == pytest.approx(np.max(en[len(en) // 2 :]))


@pytest.mark.parametrize("variant", ["+ifc", "+ifc-est", "+ifc-dec"])
def test_ifc_reduces_integral_internal_force_in_regulation(variant):
    rows = [("regulation", "pdplus"), ("regulation", "pdplus" + variant)]
    (_, m0), (_, m1) = run_batch(rows, "full", 0.01, [30.0, 30.0])
    assert m1["f_cs_integral"] < 0.5 * m0["f_cs_integral"]


def test_batched_rows_equal_single_runs():
    """run_batch shares one controller for rows with/without IFC (Omega = 0): same numbers."""
    rows = [("regulation", "pdplus"), ("regulation", "pdplus+ifc"), ("tracking", "invdyn+ifc")]
    batch = run_batch(rows, "full", 0.01, [3.0, 3.0, 3.0])
    for (task, name), (tr, m) in zip(rows, batch, strict=True):
        tr1, m1 = run_scenario(task, name, "full", 0.01, 3.0)
        np.testing.assert_allclose(tr.state, tr1.state, rtol=0, atol=1e-12)
        np.testing.assert_allclose(tr.tau, tr1.tau, rtol=0, atol=1e-12)
        assert m == pytest.approx(m1, rel=1e-9, abs=1e-12)


# --------------------------------------------------------------------------- #
# IFC identities
# --------------------------------------------------------------------------- #
def _ifc_call(ctrl, fo, dt=0.01):
    ints = ctrl._state_for(fo.xi.shape[:-1])
    return ctrl._ifc.torque(fo.xi, fo.zeta, fo.xi_dot, fo.f, fo.tau_prev, ints["f_cs"], dt)


def test_ifc_torque_is_pt_qhat_inverse_transpose_of_F(rng, params):
    """Eq. (19): tau_s = P^T (Qhat^T)^-1 F_cs with F_cs = -Omega int f_cs (9x9 matrices)."""
    ctrl = PDPlus(params=params, ifc=IFCGains())
    fo = random_obs(rng, params, (5,))
    tau_s, integral = _ifc_call(ctrl, fo, 0.1)
    from owmr_gym.dynamics import internal_force

    f_cs = internal_force(fo.f, fo.xi, params)[2]
    np.testing.assert_allclose(integral, 0.1 * f_cs, atol=1e-15)
    F = -np.tile([10.0, 10.0, 2.0], 3) * integral
    want = pt_matrix(fo.xi, fo.zeta, params) @ np.linalg.solve(qhat_t(fo.xi, params), F[..., None])
    np.testing.assert_allclose(tau_s, want[..., 0], rtol=1e-12, atol=1e-12)


def test_ifc_null_torque_does_not_move_the_body(rng, params):
    """torque_subspace='null': Jbar^T tau_s = 0, so the full plant's xi'' is unchanged."""
    ctrl = PDPlus(params=params, ifc=IFCGains(torque_subspace="null"))
    fo = random_obs(rng, params, (4,))
    tau_s, _ = _ifc_call(ctrl, fo, 0.5)
    Jb = jbar(fo.xi, fo.zeta, params)
    np.testing.assert_allclose(np.einsum("...ji,...j->...i", Jb, tau_s), 0.0, atol=1e-12)
    s = make_state(fo.xi, fo.zeta, 0.1 * fo.xi_dot, params)
    tau = rng.normal(size=(4, 6))
    a0 = forward_dynamics(s, tau, params).xi_ddot
    a1 = forward_dynamics(s, tau + tau_s, params).xi_ddot
    np.testing.assert_allclose(a1, a0, atol=1e-9)
    # the paper's tau_s does move the body (its theta component), which is why the option exists
    paper = PDPlus(params=params, ifc=IFCGains())
    tau_p, _ = _ifc_call(paper, fo, 0.5)
    assert np.max(np.abs(np.einsum("...ji,...j->...i", Jb, tau_p))) > 1e-3


def test_controllable_projector_and_decoupled_loop_rate(rng, params):
    """The anti-windup projector is an orthogonal projector of rank 2n - 3 inside Ker(Q_c^T),
    and with both options the force loop there is exactly df_cs/dt = -Omega_xy f_cs."""
    s = make_state(rng.normal(size=3), rng.normal(size=6), 0.2 * rng.normal(size=3), params)
    Pc = controllable_projector(s, params)
    np.testing.assert_allclose(Pc @ Pc, Pc, atol=1e-12)
    np.testing.assert_allclose(Pc, Pc.T, atol=1e-12)
    assert round(np.trace(Pc)) == 2 * params.n - 3
    np.testing.assert_allclose(np.tile(np.eye(3), (1, 3)) @ Pc, 0.0, atol=1e-12)  # in Ker(Q_c^T)
    # closed force loop: f_cs response to the IFC torque for an integral I in Im(Pc)
    xi, zeta = s[:3], s[3:9]
    from baselines.ifc import null_space_force_map

    _, B, N = null_space_force_map(s, np.zeros(6), params)
    M = pt_matrix(xi, zeta, params) @ np.linalg.inv(qhat_t(xi, params))
    U = np.linalg.svd(Pc)[0][:, :3]
    omega = np.tile([10.0, 10.0, 2.0], 3)
    L = U.T @ B @ N.T @ M @ np.diag(omega) @ U
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(L).real), [10.0] * 3, rtol=1e-9)


def test_estimated_force_equals_measured_on_matching_compact_plant(params):
    """force_source='estimated' is eq. (7) with the controller's model: on the compact
    plant with the same params and no disturbance it reproduces the measured run."""
    s0 = regulation_start(params)
    runs = []
    for src in ("measured", "estimated"):
        c = PDPlus(params=params, ifc=IFCGains(), force_source=src)
        runs.append(simulate(c.as_law(), s0, 1.0, params, plant="compact"))
    np.testing.assert_allclose(runs[1].state, runs[0].state, rtol=0, atol=1e-10)
    # on the full plant the estimate differs from the true force: different torques
    c = [PDPlus(params=params, ifc=IFCGains(), force_source=x) for x in ("measured", "estimated")]
    tr = [simulate(ci.as_law(), s0, 1.0, params, plant="full") for ci in c]
    assert np.max(np.abs(tr[0].tau - tr[1].tau)) > 1e-6


def test_controller_uses_its_own_params(rng, params):
    """Model mismatch is one argument: the controller's params, not the plant's, set tau."""
    fo = random_obs(rng, params, (3,))
    a = PDPlus(params=params)(fo, 0.01)
    b = PDPlus(params=replace(params, d=0.02))(fo, 0.01)
    assert np.max(np.abs(a - b)) > 1e-6
    tr = simulate(
        InverseDynamics(params=replace(params, I_wb=0.2)).as_law(), regulation_start(params),
        1.0, params,
    )  # fmt: skip
    assert np.all(np.isfinite(tr.state))


def test_inverse_dynamics_matches_eq17_on_its_own_model(rng, params):
    """Eq. (17)-(18): on the model M_zeta zeta'' = tau the commanded wheel acceleration is
    zeta0'', so Jbar^T M_zeta zeta0'' = Jbar^T tau_m (definition) and the outer loop is the PID."""
    ctrl = InverseDynamics(params=params, ifc=None)
    fo = random_obs(rng, params, (4,))
    tau = ctrl(fo, 0.01)
    e = posture_error_like(fo)
    acc = fo.xi_r_ddot - 2.5 * (fo.xi_dot - fo.xi_r_dot) - 5.0 * e - 0.25 * 0.01 * e
    from owmr_gym.kinematics import jbar_dot

    Jb = jbar(fo.xi, fo.zeta, params)
    zdd = np.einsum("...ij,...j->...i", Jb, acc) + np.einsum(
        "...ij,...j->...i", jbar_dot(fo.xi, fo.zeta, fo.xi_dot, params), fo.xi_dot
    )
    np.testing.assert_allclose(tau, params.M_zeta * zdd, rtol=1e-12, atol=1e-12)


def posture_error_like(fo):
    e = fo.xi - fo.xi_r
    e[..., 2] = np.arctan2(np.sin(e[..., 2]), np.cos(e[..., 2]))
    return e


# --------------------------------------------------------------------------- #
# Interface: reset, predict, batches
# --------------------------------------------------------------------------- #
def _controllers(p):
    return [
        PDPlus(params=p),
        PDPlus(params=p, ifc=IFCGains()),
        InverseDynamics(params=p),
        InverseDynamics(params=p, ifc=IFCGains.tracking(), force_source="estimated"),
        InverseDynamics(params=p, ifc=IFCGains(integral_subspace="controllable")),
        NullSpaceAllocation(InverseDynamics(params=p, ifc=IFCGains()), lam=0.5),
    ]


@pytest.mark.parametrize("k", range(6))
def test_reset_clears_every_integrator(rng, params, k):
    ctrl = _controllers(params)[k]
    fresh = _controllers(params)[k]
    obs = [pack(random_obs(rng, params, (2,))) for _ in range(4)]
    for o in obs[:3]:
        ctrl.predict(o)
    if ctrl.integrator_sizes:
        assert any(np.any(v != 0) for v in ctrl.integrators.values())
    ctrl.reset()
    assert all(np.all(v == 0) for v in ctrl.integrators.values())
    np.testing.assert_array_equal(ctrl.predict(obs[3])[0], fresh.predict(obs[3])[0])


@pytest.mark.parametrize("k", range(6))
def test_predict_on_a_batch_equals_row_by_row(rng, params, k):
    obs = [pack(random_obs(rng, params, (4,))) for _ in range(3)]
    batched = _controllers(params)[k]
    out = [batched.predict(o)[0] for o in obs]
    for i in range(4):
        single = _controllers(params)[k]
        for j, o in enumerate(obs):
            a, state = single.predict(o[i])
            assert state is None
            np.testing.assert_allclose(a, out[j][i], rtol=1e-12, atol=1e-12)


def test_predict_episode_start_resets_only_those_rows(rng, params):
    obs = [pack(random_obs(rng, params, (3,))) for _ in range(4)]
    ctrl = InverseDynamics(params=params, ifc=IFCGains())
    ref = InverseDynamics(params=params, ifc=IFCGains())
    for o in obs[:3]:
        ctrl.predict(o)
        ref.predict(o)
    es = np.array([True, False, True])
    a, _ = ctrl.predict(obs[3], episode_start=es)
    b, _ = ref.predict(obs[3])
    fresh, _ = InverseDynamics(params=params, ifc=IFCGains()).predict(obs[3])
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_array_equal(a[es], fresh[es])
    assert np.max(np.abs(a[0] - b[0])) > 1e-9  # the reset mattered


def test_call_and_predict_agree_and_use_dt(rng, params):
    fo = random_obs(rng, params, (2,))
    a = InverseDynamics(params=params, dt=0.05)(fo, 0.05)
    b = InverseDynamics(params=params, dt=0.05).predict(pack(fo))[0]
    c = InverseDynamics(params=params, dt=0.01).predict(pack(fo))[0]
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a - c)) > 0  # the integral term uses dt


def test_as_law_resets_at_t0_so_runs_repeat(params):
    law = InverseDynamics(params=params, ifc=IFCGains.tracking()).as_law()
    s0 = regulation_start(params)
    a = simulate(law, s0, 0.5, params)
    b = simulate(law, s0, 0.5, params)
    np.testing.assert_array_equal(a.state, b.state)


# --------------------------------------------------------------------------- #
# Bad input
# --------------------------------------------------------------------------- #
def test_nan_state_raises_and_keeps_integrators(rng, params):
    ctrl = InverseDynamics(params=params, ifc=IFCGains())
    fo = random_obs(rng, params, (2,))
    ctrl(fo, 0.01)
    before = ctrl.integrators
    bad = replace(fo, xi=np.array([[np.nan, 0, 0], [0, 0, 0]]))
    with pytest.raises(ValueError, match=r"xi.*finite"):
        ctrl(bad, 0.01)
    obs = pack(fo)
    obs[0, 5] = np.inf
    with pytest.raises(ValueError, match="finite"):
        ctrl.predict(obs)
    after = ctrl.integrators
    for k in before:
        np.testing.assert_array_equal(before[k], after[k])


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: PDPlusGains(Kp=(1.0, 2.0)), "Kp.*3"),
        (lambda: PDPlusGains(Kd=np.eye(4)), "Kd.*3"),
        (lambda: PDPlusGains(Kp=np.ones((2, 3))), "square"),
        (lambda: PDPlusGains(Kp=[[1.0, 0.1, 0], [0, 1, 0], [0, 0, 1]]), "diagonal"),
        (lambda: PDPlusGains(Kp=(1.0, -2.0, 1.0)), "Kp.*>= 0"),
        (lambda: PDPlusGains(G=-0.5), "G.*>= 0"),
        (lambda: InverseDynamicsGains(Ki=(0.1, np.nan, 0.1)), "Ki.*finite"),
        (lambda: IFCGains(Omega=(1.0,) * 8), "Omega"),
        (lambda: IFCGains(Omega=-1.0), "Omega.*>= 0"),
        (lambda: IFCGains(integral_subspace="some"), "integral_subspace"),
        (lambda: IFCGains(torque_subspace="x"), "torque_subspace"),
        (lambda: PDPlus(gains=PDPlusGains(G=(0.5,) * 8)), "G.*8.*6"),
        (lambda: PDPlus(ifc=IFCGains(Omega=(1.0,) * 12)), "Omega.*12.*9"),
        (lambda: PDPlus(force_source="sensor"), "force_source"),
        (lambda: PDPlus(dt=0.0), "dt"),
        (lambda: PDPlus(gains=InverseDynamicsGains()), "PDPlusGains"),
        (lambda: NullSpaceAllocation(PDPlus(), lam=-1.0), "lam"),
        (lambda: NullSpaceAllocation(object()), "motion"),
    ],
)
def test_bad_gains_and_options_raise_clear_value_errors(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_gains_accept_scalar_diagonal_and_matrix():
    assert PDPlusGains(Kp=2.5).Kp == 2.5
    assert PDPlusGains(Kp=np.diag([1.0, 2.0, 3.0])).Kp == (1.0, 2.0, 3.0)
    # a per-wheel Omega triple tiles over the wheels
    c = PDPlus(params=RobotParams(n=4), gains=PDPlusGains(G=0.5), ifc=IFCGains(Omega=(1, 2, 3)))
    np.testing.assert_array_equal(c._ifc.omega, np.tile([1.0, 2.0, 3.0], 4))


def test_bad_shapes_dt_and_episode_start_raise(rng, params):
    ctrl = PDPlus(params=params, ifc=IFCGains())
    with pytest.raises(ValueError, match=str(full_obs_dim(params))):
        ctrl.predict(np.zeros(10))
    fo = random_obs(rng, params, (3,))
    with pytest.raises(ValueError, match="dt"):
        ctrl(fo, -0.01)
    with pytest.raises(ValueError, match="episode_start"):
        ctrl.predict(pack(fo), episode_start=np.array([True, False]))
    with pytest.raises(ValueError, match="zeta"):
        ctrl(replace(fo, zeta=np.zeros((3, 5))), 0.01)
    ctrl(fo, 0.01)  # integrators now hold batch shape (3,)
    with pytest.raises(ValueError, match="reset"):
        ctrl(random_obs(rng, params, (2,)), 0.01)
