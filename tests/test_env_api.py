"""Gymnasium API of owmr_gym/Regulation-v2 and owmr_gym/Tracking-v2 (the latest): registration,
both env checkers in every action mode (warnings are errors), bad input, pickling, rendering."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import owmr_gym

IDS = ("owmr_gym/Regulation-v2", "owmr_gym/Tracking-v2")
MODES = ("torque", "wrench", "residual")


def test_registered_ids_and_register_envs():
    gym.register_envs(owmr_gym)
    for env_id in IDS:
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == 1000
        assert spec.vector_entry_point is not None
        env = gym.make(env_id)
        assert env.unwrapped.dt == pytest.approx(0.02)
        assert env.spec.max_episode_steps == 1000
        venv = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point")
        assert venv.num_envs == 2 and venv.observation_space.shape[0] == 2
        assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
        sync = gym.make_vec(env_id, num_envs=2, vectorization_mode="sync")
        assert sync.single_observation_space == venv.single_observation_space


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("mode", MODES)
def test_env_checkers_pass_without_warnings(env_id, mode):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(env_id, action_mode=mode, render_mode="rgb_array")
        check_env(env.unwrapped)
        sb3_check_env(gym.make(env_id, action_mode=mode, observe_force=True))
        sb3_check_env(gym.make(env_id, action_mode=mode, observation_mode="full"))


@pytest.mark.parametrize("env_id", IDS)
def test_observation_bounds_are_finite(env_id):
    for kw in ({}, {"observe_force": True}, {"observation_mode": "full"}):
        env = gym.make(env_id, **kw)
        sp = env.observation_space
        assert np.all(np.isfinite(sp.low)) and np.all(np.isfinite(sp.high))
        obs, _ = env.reset(seed=0)
        assert sp.contains(obs)


def test_unknown_kwargs_and_bad_values_raise_with_valid_list():
    with pytest.raises(ValueError, match=r"unknown keyword.*'bogus'.*valid ones:.*torque_limit"):
        gym.make(IDS[0], bogus=1)
    with pytest.raises(ValueError, match="reference_kinds"):  # tracking-only keyword
        gym.make(IDS[0], reference_kinds=("circle",))
    with pytest.raises(ValueError, match="action_mode"):
        gym.make(IDS[0], action_mode="velocity")
    with pytest.raises(ValueError, match="observation_mode"):
        gym.make(IDS[1], observation_mode="pixels")
    with pytest.raises(ValueError, match="torque_limit"):
        gym.make(IDS[0], torque_limit=(1.0, -1.0))
    with pytest.raises(ValueError, match="torque_limit"):
        gym.make(IDS[0], torque_limit=(1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="dt"):
        gym.make(IDS[0], dt=0.0)
    with pytest.raises(ValueError, match="substeps"):
        gym.make(IDS[0], substeps=0)
    with (
        pytest.warns(UserWarning, match="render_mode"),  # gymnasium's own warning first
        pytest.raises(ValueError, match="render_mode"),
    ):
        gym.make(IDS[0], render_mode="ascii")
    with pytest.raises(ValueError, match="unknown keyword"):
        gym.make_vec(IDS[1], num_envs=2, vectorization_mode="vector_entry_point", bogus=1)


@pytest.mark.parametrize("env_id", IDS)
def test_unknown_or_bad_reset_options_raise_and_keep_state(env_id):
    env = gym.make(env_id)
    env.reset(seed=1)
    s = env.unwrapped._core.S.copy()
    with pytest.raises(ValueError, match=r"unknown reset option.*'goal'.*valid ones: scenario"):
        env.reset(options={"goal": (1, 2, 3)})
    with pytest.raises(ValueError, match="scenario"):
        env.reset(options={"scenario": "nope"})
    with pytest.raises(ValueError, match="'xi'"):
        env.reset(options={"xi": (1.0, 2.0)})
    with pytest.raises(ValueError, match="'zeta'"):
        env.reset(options={"zeta": [np.nan] * 6})
    np.testing.assert_array_equal(env.unwrapped._core.S, s)
    if env_id.endswith("Regulation-v2"):
        with pytest.raises(ValueError, match=r"unknown reset option.*'reference'"):
            env.reset(options={"reference": None})


@pytest.mark.parametrize("vector", [False, True])
def test_a_start_state_the_plant_cannot_evaluate_is_a_value_error_needing_a_reset(vector):
    """Finite reset options can still be absurd (a speed of 1e200 m/s): the plant's
    first evaluation blows up. That is a ValueError naming the option, and the env needs
    a new reset (stepping raises ResetNeeded; it does not run on a half-reset state)."""
    if vector:
        env = gym.make_vec(IDS[1], num_envs=3, vectorization_mode="vector_entry_point")
    else:
        env = gym.make(IDS[1])
    env.reset(seed=0)
    env.step(env.action_space.sample() * 0)
    with pytest.raises(ValueError, match=r"cannot evaluate the start state.*given: xi_dot"):
        env.reset(options={"xi_dot": [1e200, 0.0, 0.0]})
    with pytest.raises(gym.error.ResetNeeded):
        env.step(env.action_space.sample() * 0)
    obs, _ = env.reset(seed=0, options={"xi_dot": [0.1, 0.0, 0.0]})  # a sound one works
    assert np.all(np.isfinite(obs))
    assert np.all(np.isfinite(env.step(env.action_space.sample() * 0)[0]))


@pytest.mark.parametrize("mode", MODES)
def test_bad_actions_raise_and_leave_state_unchanged(mode):
    env = gym.make(IDS[1], action_mode=mode)
    A = env.action_space.shape[0]  # 2n; 3 + 2n in v2's wrench mode
    env.reset(seed=3)
    env.step(np.zeros(A, np.float32))
    core = env.unwrapped._core
    before = (core.S.copy(), core.f.copy(), core.tau_prev.copy(), core.steps.copy())
    nan, inf = np.zeros(A), np.zeros(A)
    nan[2], inf[1] = np.nan, np.inf
    bad = [np.zeros(A - 1), np.zeros((1, A)), nan, inf, "abc"]
    for a in bad:
        with pytest.raises(ValueError, match="action"):
            env.step(a)
    after = (core.S, core.f, core.tau_prev, core.steps)
    for x, y in zip(before, after, strict=True):
        np.testing.assert_array_equal(x, y)
    # the episode continues exactly as an untouched twin's
    twin = gym.make(IDS[1], action_mode=mode)
    twin.reset(seed=3)
    twin.step(np.zeros(A, np.float32))
    a = np.full(A, 0.3, np.float32)
    np.testing.assert_array_equal(env.step(a)[0], twin.step(a)[0])


def test_out_of_range_actions_are_clipped_and_counted():
    env = gym.make(IDS[0], torque_limit=(2.0, 0.5))
    env.reset(seed=0)
    a = np.array([1.5, -3.0, 0.5, 1.0, -1.0, 0.2], np.float32)
    _, _, _, _, info = env.step(a)
    assert info["action_clipped"] == 2
    assert info["saturation_count"] == 2
    np.testing.assert_allclose(info["tau"], np.clip(a, -1, 1) * np.tile([2.0, 0.5], 3))
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.clip(a, -1, 1))
    assert info["action_clipped"] == 0


def test_wrench_and_residual_torques_saturate_at_the_limit():
    env = gym.make(IDS[0], action_mode="wrench", torque_limit=0.2)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.ones(9, np.float32))
    assert np.all(np.abs(info["tau"]) <= 0.2)
    assert info["saturation_count"] > 0 and info["action_clipped"] == 0


@pytest.mark.parametrize("env_id", IDS)
def test_pickle_roundtrip_continues_identically(env_id):
    env = gym.make(env_id, action_mode="residual", ifc=True, render_mode="rgb_array")
    env.reset(seed=7)
    rng = np.random.default_rng(0)
    for _ in range(3):
        env.step(rng.uniform(-1, 1, 6).astype(np.float32))
    env.render()
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(3):
        a = rng.uniform(-1, 1, 6).astype(np.float32)
        o1, r1, *_, i1 = env.step(a)
        o2, r2, *_, i2 = clone.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2
        np.testing.assert_array_equal(i1["full_obs"], i2["full_obs"])
    venv = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    vclone = pickle.loads(pickle.dumps(venv))
    a = np.full((2, 6), 0.5, np.float32)
    np.testing.assert_array_equal(venv.step(a)[0], vclone.step(a)[0])


@pytest.mark.parametrize("env_id", IDS)
def test_render_rgb_array_headless_changes_when_robot_moves(env_id):
    env = gym.make(env_id, render_mode="rgb_array", observe_force=True)
    env.reset(seed=2)
    f0 = env.render()
    assert isinstance(f0, np.ndarray) and f0.dtype == np.uint8
    assert f0.ndim == 3 and f0.shape[2] == 3 and f0.shape[0] > 100
    assert len(np.unique(f0.reshape(-1, 3), axis=0)) > 3  # something is drawn
    for _ in range(40):
        env.step(np.array([1, 0.3, 1, 0.3, 1, 0.3], np.float32))
    f1 = env.render()
    assert f1.shape == f0.shape
    assert np.count_nonzero(np.any(f1 != f0, axis=-1)) > 50
    np.testing.assert_array_equal(env.render(), f1)  # rendering does not change the state
    env.close()
    # the vector env renders every robot, as SyncVectorEnv over single envs does
    venv = gym.make_vec(env_id, num_envs=2, render_mode="rgb_array")
    sync = gym.make_vec(env_id, num_envs=2, vectorization_mode="sync", render_mode="rgb_array")
    venv.reset(seed=0)
    sync.reset(seed=0)
    for _ in range(5):
        a = np.tile(np.array([1, 0.3, -1, 0.3, 1, -0.3], np.float32), (2, 1))
        venv.step(a)
        sync.step(a)
    frames, want = venv.render(), sync.render()
    assert isinstance(frames, tuple) and len(frames) == 2
    assert frames[0].shape == f0.shape
    for got, ref in zip(frames, want, strict=True):
        np.testing.assert_array_equal(got, ref)


def test_human_mode_headless_is_silent(monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(IDS[0], render_mode="human")
        env.reset(seed=0)
        assert env.render() is None
        env.step(np.zeros(6, np.float32))
        env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_observations_stay_in_the_box_over_full_scale_rollouts(env_id):
    """Bang-bang actions drive the robot to the safe-set bounds; every observation stays in
    the Box (entries saturate at their documented bounds)."""
    env = gym.make(env_id, observe_force=True, force_obs_limit=5.0, max_speed=0.3)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    hit = 0
    for _ in range(300):
        obs, _, term, trunc, _ = env.step(rng.choice([-1.0, 1.0], 6).astype(np.float32))
        assert env.observation_space.contains(obs)
        hit += int(np.any(np.abs(obs) == env.observation_space.high))
        if term or trunc:
            env.reset()
    assert hit > 0  # some entry did saturate (the force sensor at 5 N)


def test_reference_kinds_not_a_sequence_is_a_value_error():
    with pytest.raises(ValueError, match="reference_kinds must be a kind or a sequence"):
        gym.make("owmr_gym/Tracking-v1", reference_kinds=5)


def test_nan_action_names_the_entry_in_the_action_shape():
    env = gym.make("owmr_gym/Regulation-v1")
    env.reset(seed=0)
    a = np.zeros(6, dtype=np.float32)
    a[2] = np.nan
    with pytest.raises(ValueError, match=r"at index \[2\]"):
        env.step(a)


def test_info_deepcopy_is_deep_and_independent():
    """The info's cheap deepcopy (StepInfo, for DummyVecEnv) must be as deep as the
    generic one: equal values, no shared writeable array memory (the env's own arrays
    are read-only views of its state: shared, and a write into them raises), nested
    containers copied."""
    import copy

    from owmr_gym.envs.base import StepInfo

    env = gym.make("owmr_gym/Tracking-v1")
    env.reset(seed=0)
    info = env.step(np.full(6, 0.5, np.float32))[4]
    assert isinstance(info, StepInfo) and isinstance(info, dict)
    info["episode"] = {"r": [1.0, 2.0], "l": 2}  # what a Monitor adds at an episode's end
    c = copy.deepcopy(info)
    assert type(c) is StepInfo and c.keys() == info.keys()
    for k, v in info.items():
        if isinstance(v, np.ndarray):
            np.testing.assert_array_equal(c[k], v)
            assert c[k].dtype == v.dtype, k
            assert c[k] is v if not v.flags.writeable else not np.shares_memory(c[k], v), k
        else:
            assert c[k] == v, k
    assert not info["tau"].flags.writeable and not info["slip_speed"].flags.writeable
    info["mine"] = np.zeros(3)  # a writeable entry a wrapper adds: copied
    c = copy.deepcopy(info)
    c["episode"]["r"].append(3.0)
    c["mine"][:] = 99.0
    with pytest.raises(ValueError, match="read-only"):
        c["tau"][:] = 99.0
    assert info["episode"]["r"] == [1.0, 2.0]
    assert not np.any(info["mine"] == 99.0) and not np.any(info["tau"] == 99.0)
    # a list holding the same info twice keeps the aliasing (memo), as the generic deepcopy
    pair = copy.deepcopy([info, info])
    assert pair[0] is pair[1]
    back = pickle.loads(pickle.dumps(info))
    assert type(back) is StepInfo
    np.testing.assert_array_equal(back["full_obs"], info["full_obs"])


@pytest.mark.parametrize("task", ["Regulation", "Tracking"])
def test_v0_is_v1_with_the_fixed_rk4_step(task):
    """v0 = v1 with integrator="rk4", substeps=4 (single and vector env), bit for bit."""
    v0, v1 = f"owmr_gym/{task}-v0", f"owmr_gym/{task}-v1"
    assert gym.spec(v0).kwargs == {"null_space": "svd", "integrator": "rk4", "substeps": 4}
    assert gym.spec(v1).kwargs == {"null_space": "svd"}
    e0, e1 = gym.make(v0), gym.make(v1, integrator="rk4", substeps=4)
    assert (e0.unwrapped.integrator, e0.unwrapped.substeps) == ("rk4", 4)
    assert (gym.make(v1).unwrapped.integrator, gym.make(v1).unwrapped.substeps) == ("dop853", 1)
    vv0 = gym.make_vec(v0, num_envs=2, vectorization_mode="vector_entry_point")
    assert vv0.unwrapped.integrator == "rk4"
    np.testing.assert_array_equal(e0.reset(seed=3)[0], e1.reset(seed=3)[0])
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = rng.uniform(-1, 1, 6).astype(np.float32)
        r0, r1 = e0.step(a), e1.step(a)
        np.testing.assert_array_equal(r0[0], r1[0])
        np.testing.assert_array_equal(r0[4]["full_obs"], r1[4]["full_obs"])


def test_v1_keeps_the_zero_torque_energy_of_the_plant_tests():
    """Why v1 exists: coasting with zero torque (no disturbance), the kinetic energy
    must stay within 1e-6 (relative) over 10 s, as in the plant tests; v0's fixed
    5 ms RK4 step does not (notes, section 6)."""
    from owmr_gym.scenarios import COASTING_XI0, COASTING_XI_DOT0, COASTING_ZETA0

    start = {"xi": COASTING_XI0, "zeta": COASTING_ZETA0, "xi_dot": COASTING_XI_DOT0}
    drift = {}
    for v in ("v0", "v1"):
        env = gym.make(f"owmr_gym/Regulation-{v}", disturbance="none")
        k0 = env.reset(seed=0, options=start)[1]["kinetic_energy"]
        worst = 0.0
        for _ in range(500):  # 10 s
            info = env.step(np.zeros(6, np.float32))[4]
            worst = max(worst, abs(info["kinetic_energy"] - k0) / k0)
        drift[v] = worst
    assert drift["v1"] < 1e-6 < 1e-5 < drift["v0"], drift


def test_bad_integrator_options_name_the_keyword():
    with pytest.raises(ValueError, match=r"integrator 'euler'.*rk4.*dop853"):
        gym.make("owmr_gym/Regulation-v1", integrator="euler")
    for bad in (0.0, -1e-7, float("nan"), 2.0):
        with pytest.raises(ValueError, match="rtol"):
            gym.make("owmr_gym/Regulation-v1", rtol=bad)


def _residual_ctrl(env_id, **kw):
    return gym.make(env_id, action_mode="residual", **kw).unwrapped._core.ctrl


def test_residual_controller_names_follow_the_one_grammar():
    """controller= takes the grammar and its aliases; ifc= adds the task's IFC; the
    config holds the canonical name."""
    import baselines

    reg, trk = IDS
    assert type(_residual_ctrl(reg)) is baselines.PDPlus  # the task's default
    assert type(_residual_ctrl(trk)) is baselines.InverseDynamics
    env = gym.make(reg, action_mode="residual", controller="inverse_dynamics")  # v1 spelling
    assert env.unwrapped.cfg.controller == "invdyn"
    assert repr(env.unwrapped._core.ctrl) == repr(_residual_ctrl(reg, controller="invdyn"))
    on = _residual_ctrl(trk, ifc=True)
    assert on.ifc == baselines.ifc_gains("tracking")
    assert repr(on) == repr(_residual_ctrl(trk, controller="invdyn+ifc"))
    est = _residual_ctrl(reg, controller="+ifc-est")
    assert est.force_source == "estimated" and est.ifc == baselines.ifc_gains("regulation")
    om = baselines.IFCGains(Omega=3.0)
    assert _residual_ctrl(reg, ifc=om).ifc == om
    nsa = _residual_ctrl(trk, controller="null-space", controller_kwargs={"lam": 0.5})
    assert type(nsa) is baselines.NullSpaceAllocation and nsa.lam == 0.5
    gains = baselines.PDPlusGains(Kp=2.0)
    assert _residual_ctrl(reg, controller_kwargs={"gains": gains}).gains == gains
    # a searched gain set has its own IFC variant: ifc= with it is refused by name (it
    # used to build the paper's gains and Omega silently); the variant itself is built
    for gs in ("tuned", "field"):
        with pytest.raises(ValueError, match=f"controller='invdyn\\+ifc@{gs}'"):
            gym.make(trk, action_mode="residual", controller=f"invdyn@{gs}", ifc=True)
        with pytest.raises(ValueError, match="gain set"):
            gym.make(trk, action_mode="residual", controller=f"invdyn@{gs}", ifc=om)
        var = _residual_ctrl(trk, controller=f"invdyn+ifc@{gs}")
        g, omega = baselines.tuning.tuned_gains("tracking", "invdyn", True, gain_set=gs)
        assert var.gains == g and var.ifc == omega and var.ifc != baselines.ifc_gains("tracking")


def test_residual_controller_object_is_used_as_given():
    import baselines

    ctrl = baselines.InverseDynamics(dt=0.02)
    env = gym.make(IDS[1], action_mode="residual", controller=ctrl)
    assert env.unwrapped._core.ctrl is ctrl
    ref = gym.make(IDS[1], action_mode="residual")
    for e in (env, ref):
        e.reset(seed=3)
    a = np.full(6, 0.1, np.float32)
    for _ in range(3):
        np.testing.assert_array_equal(env.step(a)[0], ref.step(a)[0])


@pytest.mark.parametrize(
    "kw, msg",
    [
        ({"controller": "pid"}, r"unknown controller 'pid'; allowed: .*'pdplus'"),
        ({"controller": 3}, r"controller must be a controller name .* got int"),
        ({"controller": "+nsa", "ifc": True}, r"ifc= cannot be combined with .*'invdyn\+nsa'"),
        ({"ifc": "yes"}, r"ifc must be True, False or an IFC gains object"),
        ({"controller": "pdplus", "controller_kwargs": {"lam": 1.0}}, r"lam .* only to '\+nsa'"),
        ({"controller_kwargs": {"dt": 0.1}}, r"controller_kwargs must not contain 'dt'"),
    ],
)
def test_bad_residual_controller_options_say_what_is_allowed(kw, msg):
    with pytest.raises(ValueError, match=msg):
        gym.make(IDS[1], action_mode="residual", **kw)


def test_residual_controller_object_with_other_options_is_refused():
    import baselines

    with pytest.raises(ValueError, match="leave ifc= and controller_kwargs= at their defaults"):
        gym.make(IDS[0], action_mode="residual", controller=baselines.PDPlus(dt=0.02), ifc=True)
    with pytest.raises(ValueError, match=r"dt = 0.01 s but the env's control period is 0.02 s"):
        gym.make(IDS[0], action_mode="residual", controller=baselines.PDPlus(dt=0.01))
