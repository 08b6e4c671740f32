"""What the envs compute: determinism, reward terms, observation layout, the paper's
scenarios, the residual closed loop equal to owmr_gym.simulate, the wrench null space,
the safe set, and the native vector env equal to N single envs (across autoreset)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import owmr_gym  # noqa: F401  (registers the ids)
from owmr_gym import RobotParams, forward_dynamics, simulate
from owmr_gym.fullobs import unpack
from owmr_gym.scenarios import regulation_goal, regulation_start, tracking_reference, tracking_start

IDS = ("owmr_gym/Regulation-v1", "owmr_gym/Tracking-v1")
REG, TRK = IDS


def _rollout(env, seed, actions, options=None):
    obs, info = env.reset(seed=seed, options=options)
    out = [(obs, 0.0, False, False, info)]
    for a in actions:
        out.append(env.step(a))
    return out


def _same(t1, t2):
    for (o1, r1, te1, tr1, i1), (o2, r2, te2, tr2, i2) in zip(t1, t2, strict=True):
        if not (np.array_equal(o1, o2) and r1 == r2 and te1 == te2 and tr1 == tr2):
            return False
        if not np.array_equal(i1["full_obs"], i2["full_obs"]):
            return False
    return True


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("mode", ["torque", "wrench", "residual"])
def test_same_seed_same_trajectory_bit_for_bit_different_seeds_differ(env_id, mode):
    acts = np.random.default_rng(0).uniform(-1, 1, (15, 6)).astype(np.float32)
    a = _rollout(gym.make(env_id, action_mode=mode), 11, acts)
    b = _rollout(gym.make(env_id, action_mode=mode), 11, acts)
    c = _rollout(gym.make(env_id, action_mode=mode), 12, acts)
    assert _same(a, b)
    assert not np.array_equal(a[0][0], c[0][0])
    assert not np.array_equal(a[-1][4]["xi"], c[-1][4]["xi"])


@pytest.mark.parametrize("env_id", IDS)
def test_reward_terms_add_up_and_match_their_definitions(env_id):
    w = {"posture_weight": 0.7, "force_weight": 0.03, "energy_weight": 0.2}
    env = gym.make(env_id, observe_force=True, **w)
    env.reset(seed=4)
    rng = np.random.default_rng(1)
    for _ in range(20):
        _, r, _, _, info = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
        terms = info["reward_posture"] + info["reward_force"] + info["reward_energy"]
        assert r == pytest.approx(terms, rel=1e-12, abs=1e-12)
        pe = info["posture_error"]
        assert abs(pe[2]) <= math.pi
        assert info["reward_posture"] == pytest.approx(-0.7 * np.linalg.norm(pe), rel=1e-12)
        assert info["f_cs_norm"] == pytest.approx(np.linalg.norm(info["f_cs"]), rel=1e-12)
        assert info["reward_force"] == pytest.approx(-0.03 * info["f_cs_norm"], rel=1e-12)
        assert info["energy_index"] == pytest.approx(info["tau"] @ info["tau"], rel=1e-12)
        assert info["reward_energy"] == pytest.approx(-0.2 * info["energy_index"], rel=1e-12)
        assert info["reward_force"] < 0 and info["reward_energy"] < 0


@pytest.mark.parametrize("env_id", IDS)
def test_observation_and_info_agree_with_the_plant(env_id):
    """Default obs = documented body-frame layout of the info quantities; f_cs at the end of
    the step is f_cs(s_{k+1}, tau_k); full_obs is the owmr_gym.fullobs layout."""
    p = RobotParams()
    env = gym.make(env_id, observe_force=True, force_obs_limit=1e6)
    env.reset(seed=5)
    rng = np.random.default_rng(2)
    for _ in range(5):
        obs, _, _, _, info = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
    fo = unpack(info["full_obs"], p)
    for k in ("xi", "zeta", "xi_dot", "zeta_dot"):
        np.testing.assert_array_equal(getattr(fo, k), info[k])
    np.testing.assert_array_equal(fo.tau_prev, info["tau"])
    s = np.concatenate([info["xi"], info["zeta"], info["xi_dot"]])
    out = forward_dynamics(s, info["tau"], p, "full", "deadzone")
    np.testing.assert_allclose(fo.f, out.f, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(info["f_cs"], out.f_cs, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(info["zeta_dot"], out.zeta_dot, rtol=1e-12, atol=1e-12)
    th = info["xi"][2]
    Rt = np.array([[math.cos(th), math.sin(th)], [-math.sin(th), math.cos(th)]])
    pe = info["posture_error"]
    eta = info["zeta"][1::2]
    want = [
        *(Rt @ pe[:2]), math.sin(pe[2]), math.cos(pe[2]), *(Rt @ info["xi_dot"][:2]),
        info["xi_dot"][2], *np.sin(eta), *np.cos(eta), *info["zeta_dot"],
    ]  # fmt: skip
    if env_id == TRK:
        want += [*(Rt @ fo.xi_r_dot[:2]), fo.xi_r_dot[2], *(Rt @ fo.xi_r_ddot[:2]), fo.xi_r_ddot[2]]
    fw = info["f_cs"].reshape(3, 3)
    want += [v for i in range(3) for v in (*(Rt @ fw[i, :2]), fw[i, 2])]
    np.testing.assert_allclose(obs, np.asarray(want, np.float32), rtol=1e-6, atol=1e-5)
    assert info["kinetic_energy"] > 0
    full = gym.make(env_id, observation_mode="full")
    o, i = full.reset(seed=5)
    np.testing.assert_array_equal(o, i["full_obs"])
    assert o.dtype == np.float64


def test_paper_scenarios_exact():
    p = RobotParams()
    _, info = gym.make(REG).reset(seed=0, options={"scenario": "paper"})
    np.testing.assert_array_equal(info["xi"], [5.0, 4.0, math.pi])
    np.testing.assert_array_equal(info["zeta"], [0, 1, 0, 2, 0, 3])
    np.testing.assert_array_equal(info["xi_dot"], [0, 0, 0])
    np.testing.assert_array_equal(unpack(info["full_obs"], p).xi_r, [0, 0, 0])
    env = gym.make(TRK)
    _, info = env.reset(seed=0, options={"scenario": "paper"})
    np.testing.assert_array_equal(info["xi"], [2.0, 2.0, 0.0])
    np.testing.assert_array_equal(info["zeta"], [0, 1, 0, 2, 0, 3])
    np.testing.assert_array_equal(info["xi_dot"], [0, 0, 0])
    for _ in range(7):
        _, _, _, _, info = env.step(np.zeros(6, np.float32))
    t = info["t"]
    assert t == pytest.approx(7 * 0.02)
    fo = unpack(info["full_obs"], p)
    # eq. (22) and its derivatives, written out
    np.testing.assert_allclose(
        fo.xi_r,
        [4 + 4 * math.sin(t / 40), 3 + 3 * math.sin(t / 20), math.pi * (1 + math.sin(t / 40))],
    )
    np.testing.assert_allclose(
        fo.xi_r_dot,
        [math.cos(t / 40) / 10, 3 * math.cos(t / 20) / 20, math.pi * math.cos(t / 40) / 40],
    )
    np.testing.assert_allclose(
        fo.xi_r_ddot,
        [-math.sin(t / 40) / 400, -3 * math.sin(t / 20) / 400, -math.pi * math.sin(t / 40) / 1600],
    )


@pytest.mark.parametrize("env_id", IDS)
def test_options_set_the_initial_state_missing_parts_drawn_as_usual(env_id):
    env = gym.make(env_id)
    _, base = env.reset(seed=9)
    _, info = env.reset(seed=9, options={"xi": (0.3, -0.2, 1.0), "xi_dot": (0.1, 0.0, 0.2)})
    np.testing.assert_array_equal(info["xi"], [0.3, -0.2, 1.0])
    np.testing.assert_array_equal(info["xi_dot"], [0.1, 0.0, 0.2])
    np.testing.assert_array_equal(info["zeta"], base["zeta"])  # drawn as without options
    np.testing.assert_array_equal(info["full_obs"][-9:], base["full_obs"][-9:])  # reference
    assert np.all(np.abs(base["zeta"]) <= math.pi)
    assert np.all(base["xi_dot"] == 0)
    _, info = env.reset(seed=9, options={"zeta": np.arange(6.0)})
    np.testing.assert_array_equal(info["zeta"], np.arange(6.0))
    np.testing.assert_array_equal(info["xi"], base["xi"])


def test_random_starts_and_references_follow_the_documented_distributions():
    env = gym.make(REG)
    d = [np.hypot(*env.reset(seed=s)[1]["xi"][:2]) for s in range(30)]
    assert max(d) <= 2.0 and min(d) >= 0
    env = gym.make(TRK)
    p = RobotParams()
    for s in range(30):
        _, info = env.reset(seed=s)
        fo = unpack(info["full_obs"], p)
        assert np.hypot(*(fo.xi - fo.xi_r)[:2]) <= 0.5 + 1e-12
        assert np.hypot(*fo.xi_r_dot[:2]) <= 0.5 + 1e-12 and abs(fo.xi_r_dot[2]) <= 0.5 + 1e-12
    # every kind is drawn
    kinds = [gym.make(TRK, reference_kinds=(k,)) for k in ("sines", "circle", "figure8")]
    for e in kinds:
        _, info = e.reset(seed=0)
        assert np.all(np.isfinite(info["full_obs"]))
    circ = kinds[1].unwrapped
    circ.reset(seed=3)
    ref = circ._core.refs[0]
    ts = np.linspace(0, 30, 50)
    c = ref.offset[:2]
    radii = [np.hypot(*(ref(t)[0][:2] - c)) for t in ts]
    assert np.ptp(radii) < 1e-9  # a circle


@pytest.mark.parametrize("integrator", ["dop853", "rk4"])
@pytest.mark.parametrize(
    ("env_id", "ctrl", "ifc"),
    [(REG, "PDPlus", False), (REG, "PDPlus", True), (TRK, "InverseDynamics", True)],
)
def test_paper_scenario_zero_residual_reproduces_simulate(env_id, ctrl, ifc, integrator):
    """Residual mode, zero residual, paper start = owmr_gym.simulate with the same controller
    (dt = 0.01, substeps = 1, dead zone, same integrator): the closed loop of
    ``owmr reproduce`` (rk4) and of the env's default integration (dop853)."""
    import baselines

    p = RobotParams()
    T = 150
    env = gym.make(
        env_id, action_mode="residual", ifc=ifc, dt=0.01, substeps=1, torque_limit=1e6,
        max_episode_steps=T, integrator=integrator,
    )  # fmt: skip
    _, info = env.reset(seed=0, options={"scenario": "paper"})
    xs, taus, fcs = [info["xi"]], [], []
    for _ in range(T):
        _, _, term, _, info = env.step(np.zeros(6, np.float32))
        assert not term
        xs.append(info["xi"])
        taus.append(info["tau"])
        fcs.append(info["f_cs"])
    reg = env_id == REG
    gains = None
    if ifc:
        gains = baselines.IFCGains.regulation() if reg else baselines.IFCGains.tracking()
    law = getattr(baselines, ctrl)(params=p, ifc=gains, dt=0.01).as_law(
        regulation_goal() if reg else tracking_reference()
    )
    start = regulation_start(p) if reg else tracking_start(p)
    tr = simulate(
        law, start, T * 0.01, p, dt=0.01, substeps=1, plant="full", disturbance="deadzone",
        method=integrator,
    )  # fmt: skip
    np.testing.assert_array_equal(np.array(xs), tr.xi)
    np.testing.assert_array_equal(np.array(taus), tr.tau)
    np.testing.assert_array_equal(np.array(fcs), tr.f_cs)
    assert np.max(np.abs(tr.tau)) > 0.1  # the controller did act


@pytest.mark.parametrize("env_id", IDS)
def test_wrench_null_space_command_changes_force_not_acceleration(env_id):
    p = RobotParams()
    env = gym.make(env_id, action_mode="wrench", disturbance="none", torque_limit=100.0)
    wrench = np.array([0.3, -0.2, 0.1], np.float32)
    res = {}
    for nu in ((0, 0, 0), (0.8, -0.5, 0.3)):
        _, info0 = env.reset(seed=6)
        s0 = np.concatenate([info0["xi"], info0["zeta"], info0["xi_dot"]])
        _, _, _, _, info = env.step(np.concatenate([wrench, np.array(nu, np.float32)]))
        out = forward_dynamics(s0, info["tau"], p, "full", "none")
        res[nu] = (info["tau"], out.xi_ddot, out.f_cs, info["f_cs"])
    (t0, a0, g0, e0), (t1, a1, g1, e1) = res.values()
    assert np.linalg.norm(t1 - t0) > 0.1
    np.testing.assert_allclose(a1, a0, rtol=0, atol=1e-12)  # xi'' unchanged
    assert np.linalg.norm(g1 - g0) > 1.0 and np.linalg.norm(e1 - e0) > 1.0  # f_cs changed
    # the wrench part is the min-norm allocation J^T w of the body-frame wrench
    from owmr_gym.kinematics import j_pinv, jbar

    xi, zeta = s0[:3], s0[3:9]
    c, s = math.cos(xi[2]), math.sin(xi[2])
    wb = wrench * np.array([30.0, 30.0, 6.0])
    w = np.array([c * wb[0] - s * wb[1], s * wb[0] + c * wb[1], wb[2]])
    np.testing.assert_allclose(t0, j_pinv(xi, zeta, p).T @ w, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(jbar(xi, zeta, p).T @ (t1 - t0), 0, atol=1e-12)


def test_safe_set_terminates_with_reason_and_truncation_is_time_limit_only():
    env = gym.make(REG, max_episode_steps=3)
    for opts, reason in (
        ({"xi": (10.5, 0.0, 0.0)}, "position_error"),
        ({"xi_dot": (3.2, 0.0, 0.0)}, "speed"),
        ({"xi_dot": (0.0, 0.0, 7.0)}, "yaw_rate"),
    ):
        env.reset(seed=0, options=opts)
        _, _, term, trunc, info = env.step(np.zeros(6, np.float32))
        assert term and not trunc and info["termination_reason"] == reason
    env.reset(seed=0)
    flags = [env.step(np.zeros(6, np.float32))[2:5] for _ in range(3)]
    assert [f[:2] for f in flags] == [(False, False), (False, False), (False, True)]
    assert flags[-1][2]["termination_reason"] == ""


def test_numerical_blow_up_terminates_and_keeps_the_last_finite_state():
    env = gym.make(REG, dt=2.0, substeps=1, torque_limit=1e9, max_speed=1e9, max_yaw_rate=1e9)
    env.reset(seed=0, options={"xi_dot": (2.0, 1.0, 1.0)})
    for _ in range(10):
        s = env.unwrapped._core.S.copy()
        obs, r, term, _, info = env.step(np.ones(6, np.float32))
        if term:
            break
    assert term and info["termination_reason"] == "numerical_error"
    np.testing.assert_array_equal(env.unwrapped._core.S, s)
    assert np.all(np.isfinite(obs)) and np.isfinite(r)


@pytest.mark.parametrize(
    ("env_id", "kw"),
    [
        (REG, {"action_mode": "torque", "max_episode_steps": 5}),
        (REG, {"action_mode": "wrench", "max_episode_steps": 6, "observation_mode": "full"}),
        (TRK, {"action_mode": "residual", "ifc": True, "max_episode_steps": 5}),
        # terminations (start outside the safe set for some robots) autoreset too
        (REG, {"start_radius": 1.0, "max_position_error": 0.6, "max_episode_steps": 50}),
    ],
)
def test_vector_env_equals_single_envs_across_autoreset(env_id, kw):
    N = 3
    venv = gym.make_vec(env_id, num_envs=N, vectorization_mode="vector_entry_point", **kw)
    envs = [gym.make(env_id, **kw) for _ in range(N)]
    ov, iv = venv.reset(seed=21)
    singles = [e.reset(seed=21 + i) for i, e in enumerate(envs)]
    np.testing.assert_array_equal(ov, np.stack([o for o, _ in singles]))
    rng = np.random.default_rng(3)
    pending = [False] * N
    n_auto = 0
    for _ in range(14):
        a = rng.uniform(-1.1, 1.1, (N, 6)).astype(np.float32)
        ov, rv, tv, trv, iv = venv.step(a)
        for i, e in enumerate(envs):
            if pending[i]:  # NEXT_STEP autoreset: this step resets robot i, action ignored
                o, info = e.reset()
                r, te, tr = 0.0, False, False
                n_auto += 1
            else:
                o, r, te, tr, info = e.step(a[i])
            pending[i] = te or tr
            np.testing.assert_array_equal(ov[i], o)
            assert (rv[i], tv[i], trv[i]) == (r, te, tr)
            ours = {k for k in iv if not k.startswith("_")}
            # every entry of the env's info (wrappers that other imports install, such as
            # a "TimeLimit.truncated" key, may add more to the single env's)
            assert ours <= info.keys() and len(ours) == 20  # 18 + friction_utilisation, slip_speed
            for k in ours:  # every info entry, with the same value and its mask set
                np.testing.assert_array_equal(iv[k][i], info[k], err_msg=k)
                assert iv[f"_{k}"][i], k
    assert n_auto >= N  # autoreset was exercised


@pytest.mark.parametrize("env_id", IDS)
def test_numba_and_numpy_bookkeeping_agree_and_kinetic_energy_is_the_plants(env_id):
    """The optional numba kernel of the env's per-step bookkeeping equals the numpy reference,
    and info["kinetic_energy"] equals owmr_gym.kinetic_energy of the state."""
    from owmr_gym import kinetic_energy

    p = RobotParams()
    kw = {"observe_force": True, "force_obs_limit": 50.0, "max_speed": 0.2}
    e1, e2 = gym.make(env_id, **kw), gym.make(env_id, **kw)
    e2.unwrapped._core._kernel = None  # numpy path
    e2.unwrapped._core._fused = False
    e1.reset(seed=8)
    e2.reset(seed=8)
    rng = np.random.default_rng(4)
    for _ in range(40):
        a = rng.uniform(-1.2, 1.2, 6).astype(np.float32)
        o1, r1, t1, _, i1 = e1.step(a)
        o2, r2, t2, _, i2 = e2.step(a)
        np.testing.assert_allclose(o1, o2, rtol=1e-6, atol=1e-6)
        assert r1 == pytest.approx(r2, rel=1e-12, abs=1e-12) and t1 == t2
        assert i1["termination_reason"] == i2["termination_reason"]
        for k in ("kinetic_energy", "energy_index", "f_cs_norm", "reward_posture"):
            assert i1[k] == pytest.approx(i2[k], rel=1e-12, abs=1e-12)
        assert i1["action_clipped"] == i2["action_clipped"]
        s = np.concatenate([i1["xi"], i1["zeta"], i1["xi_dot"]])
        assert i1["kinetic_energy"] == pytest.approx(float(kinetic_energy(s, p)), rel=1e-12)
        if t1:
            e1.reset(seed=9)
            e2.reset(seed=9)


def test_controller_blow_up_in_residual_mode_terminates_with_reason():
    env = gym.make(REG, action_mode="residual")
    env.reset(seed=0)
    ctrl = env.unwrapped._core.ctrl
    ctrl.predict = lambda obs, **kw: (np.full((len(obs), 6), np.nan), None)
    _, r, term, _, info = env.step(np.zeros(6, np.float32))
    assert term and info["termination_reason"] == "numerical_error"
    np.testing.assert_array_equal(info["tau"], 0.0)
    assert np.isfinite(r)
