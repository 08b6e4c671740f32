"""Field-condition env options (issue 14, items 2-5): contact="friction" and the
friction info keys on every plant."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import owmr_gym  # noqa: F401 (registers the envs)
from owmr_gym import RobotParams
from owmr_gym.contact import friction_utilisation, slip_speed
from owmr_gym.envs import OWMRVectorEnv
from owmr_gym.tasks import TASKS

TRK = TASKS["tracking"].env_id  # the latest (v2)
REG = TASKS["regulation"].env_id


def _actions(env, k, seed=1):
    rng = np.random.default_rng(seed)
    return [rng.uniform(-1, 1, env.action_space.shape).astype(np.float32) for _ in range(k)]


def _rollout(env_id, k=15, seed=0, **kw):
    env = gym.make(env_id, **kw)
    o, info = env.reset(seed=seed)
    out = [(o, 0.0, info)]
    for a in _actions(env, k):
        o, r, _, _, info = env.step(a)
        out.append((o, r, info))
    return env, out


@pytest.mark.parametrize("env_id", [REG, TRK])
def test_explicit_rigid_contact_is_the_default_env_bit_for_bit(env_id):
    _, a = _rollout(env_id)
    _, b = _rollout(env_id, contact="rigid")
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b, strict=True):
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb
        for k in ia:
            np.testing.assert_array_equal(ia[k], ib[k], err_msg=k)


def test_rigid_info_friction_utilisation_is_the_contact_function_of_f():
    env, out = _rollout(TRK)
    L = env.unwrapped._core.lay.fo
    p = env.unwrapped.params
    for _, _, info in out:
        want = friction_utilisation(info["full_obs"][L.f], p)
        np.testing.assert_allclose(info["friction_utilisation"], want, rtol=1e-14, atol=0)
        np.testing.assert_array_equal(info["slip_speed"], np.zeros(p.n))
    assert out[-1][2]["friction_utilisation"].max() > 0  # the step's f is not zero


def test_friction_env_info_is_the_plant_state_and_its_cone_bounds_hold():
    env, out = _rollout(TRK, contact="friction")
    core = env.unwrapped._core
    p = env.unwrapped.params
    s = core.plant_state()
    assert s.shape == (1, 4 * p.n + 6)
    info = out[-1][2]
    np.testing.assert_allclose(info["slip_speed"], slip_speed(s, p)[0], rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(info["zeta_dot"], s[0, p.state_dim :])  # the state's own
    assert env.observation_space.shape == gym.make(TRK).observation_space.shape
    for _, _, i in out:
        assert np.all(i["friction_utilisation"] < 1.0)
    assert info["slip_speed"].max() > 0
    assert not core._fused  # the general path


def test_friction_env_tends_to_the_rigid_env_as_mu_grows():
    _, rig = _rollout(TRK, k=20)
    xr = np.array([i["xi"] for _, _, i in rig])
    errs = []
    for mu in (0.8, 8.0, 80.0):
        _, fr = _rollout(TRK, k=20, contact="friction", params=RobotParams(mu=mu))
        errs.append(np.abs(np.array([i["xi"] for _, _, i in fr]) - xr).max())
    # measured: 2.0e-4, 2.0e-5, 2.0e-6 m (the difference shrinks like v_slip / mu)
    assert errs[0] > 5 * errs[1] > 25 * errs[2]
    assert errs[2] < 1e-5


def test_friction_env_same_seed_same_trajectory():
    _, a = _rollout(REG, seed=3, contact="friction")
    _, b = _rollout(REG, seed=3, contact="friction")
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b, strict=True):
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb
        np.testing.assert_array_equal(ia["slip_speed"], ib["slip_speed"])


def test_friction_vector_env_equals_single_envs():
    N, k = 3, 10
    venv = OWMRVectorEnv("tracking", N, contact="friction")
    singles = [gym.make(TRK, contact="friction") for _ in range(N)]
    ov, iv = venv.reset(seed=7)
    os_ = [e.reset(seed=7 + i) for i, e in enumerate(singles)]
    for i in range(N):
        np.testing.assert_array_equal(ov[i], os_[i][0])
    rng = np.random.default_rng(0)
    for _ in range(k):
        a = rng.uniform(-1, 1, (N, venv.single_action_space.shape[0]))
        ov, rv, _, _, iv = venv.step(a)
        for i, e in enumerate(singles):
            o, r, _, _, info = e.step(a[i])
            np.testing.assert_array_equal(ov[i], o)
            assert rv[i] == r
            for key in ("slip_speed", "friction_utilisation", "zeta_dot", "f_cs"):
                np.testing.assert_array_equal(iv[key][i], info[key], err_msg=key)


def test_contact_option_bad_input():
    with pytest.raises(ValueError, match="contact"):
        gym.make(REG, contact="sticky")
    with pytest.raises(ValueError, match='needs plant="full"'):
        gym.make(REG, contact="friction", plant="compact")


# ----------------------------------------------------------------------------- sensors
def test_sensor_defaults_are_the_ideal_env_bit_for_bit():
    _, a = _rollout(TRK)
    env, b = _rollout(TRK, obs_noise=0.0, force_noise=0.0, force_delay=0)
    assert env.unwrapped._core._fused  # still the fused path
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b, strict=True):
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb
        for k in ia:
            np.testing.assert_array_equal(ia[k], ib[k], err_msg=k)


NOISY = {"obs_noise": 0.01, "force_noise": 5.0, "force_delay": 2, "observe_force": True}


def test_sensor_noise_same_seed_same_noise_and_true_reward_and_info():
    _, ideal = _rollout(TRK, seed=4, observe_force=True)
    _, a = _rollout(TRK, seed=4, **NOISY)
    _, b = _rollout(TRK, seed=4, **NOISY)
    _, c = _rollout(TRK, seed=5, **NOISY)
    for (oi, ri, ii), (oa, ra, ia), (ob, rb, ib) in zip(ideal, a, b, strict=True):
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ia["full_obs"], ib["full_obs"])
        assert ri == ra == rb  # the reward is the true one (torque mode: same trajectory)
        for k in ("xi", "zeta", "xi_dot", "zeta_dot", "f_cs", "tau", "friction_utilisation"):
            np.testing.assert_array_equal(ii[k], ia[k], err_msg=k)
        assert not np.array_equal(oi, oa)
    assert not np.array_equal(a[-1][0], c[-1][0])


def test_obs_noise_has_the_given_std_per_field():
    env = gym.make(REG, obs_noise={"xi": 0.02, "zeta_dot": 0.5})
    L = env.unwrapped._core.lay.fo
    _, info = env.reset(seed=0)
    d = {"xi": [], "zeta": [], "xi_dot": [], "zeta_dot": []}
    for _ in range(300):
        _, _, _, _, info = env.step(np.zeros(env.action_space.shape, np.float32))
        for k in d:
            d[k].append(info["full_obs"][getattr(L, k)] - info[k])
    assert abs(np.std(d["xi"]) / 0.02 - 1) < 0.1
    assert abs(np.std(d["zeta_dot"]) / 0.5 - 1) < 0.1
    assert np.all(np.array(d["zeta"]) == 0) and np.all(np.array(d["xi_dot"]) == 0)


@pytest.mark.parametrize("k", [1, 3])
def test_force_delay_returns_the_force_of_k_steps_back_exactly(k):
    kw = {"observation_mode": "full", "observe_force": False}
    _, ideal = _rollout(TRK, k=12, seed=2, **kw)
    env, out = _rollout(TRK, k=12, seed=2, force_delay=k, **kw)
    L = env.unwrapped._core.lay.fo
    f_true = [i["full_obs"][L.f] for _, _, i in ideal]
    for t, (o, _, info) in enumerate(out):
        np.testing.assert_array_equal(info["full_obs"][L.f], f_true[max(t - k, 0)])
        np.testing.assert_array_equal(o, info["full_obs"])  # full mode: the measurement
        mask = np.ones(L.size, bool)
        mask[L.f] = False
        np.testing.assert_array_equal(info["full_obs"][mask], ideal[t][2]["full_obs"][mask])


def test_force_delay_reaches_observe_force_and_the_residual_controller():
    _, ideal = _rollout(REG, seed=1, observe_force=True)
    env, out = _rollout(REG, seed=1, observe_force=True, force_delay=1)
    core = env.unwrapped._core
    for t in range(1, len(out)):  # the observation of today's state and last step's f_cs
        fo, fcs = ideal[t][2]["full_obs"][None], ideal[t - 1][2]["f_cs"][None]
        np.testing.assert_array_equal(out[t][0], core._measure_kernel(fo, fcs)[0][0])
        assert not np.array_equal(out[t][0], ideal[t][0])
    kw = {"action_mode": "residual", "ifc": True}
    _, r0 = _rollout(REG, seed=1, **kw)
    _, r1 = _rollout(REG, seed=1, force_delay=1, **kw)
    _, r2 = _rollout(REG, seed=1, force_delay=1, **kw)
    assert not np.array_equal(r0[-1][2]["xi"], r1[-1][2]["xi"])  # the IFC sees the delay
    np.testing.assert_array_equal(r1[-1][2]["xi"], r2[-1][2]["xi"])


def test_noisy_vector_env_equals_single_envs():
    N = 2
    venv = OWMRVectorEnv("regulation", N, **NOISY)
    singles = [gym.make(REG, **NOISY) for _ in range(N)]
    ov, _ = venv.reset(seed=11)
    for i, e in enumerate(singles):
        np.testing.assert_array_equal(ov[i], e.reset(seed=11 + i)[0])
    rng = np.random.default_rng(0)
    for _ in range(8):
        a = rng.uniform(-1, 1, (N, venv.single_action_space.shape[0]))
        ov, rv, _, _, iv = venv.step(a)
        for i, e in enumerate(singles):
            o, r, _, _, info = e.step(a[i])
            np.testing.assert_array_equal(ov[i], o)
            assert rv[i] == r
            np.testing.assert_array_equal(iv["full_obs"][i], info["full_obs"])


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"force_delay": -1}, "force_delay must be in"),
        ({"force_delay": 1.0}, "force_delay must be an integer"),
        ({"force_delay": True}, "force_delay must be an integer"),
        ({"force_delay": 10**6}, "force_delay must be in"),
        ({"force_noise": float("nan")}, "force_noise must be finite and >= 0"),
        ({"force_noise": -1.0}, "force_noise must be finite and >= 0"),
        ({"force_noise": True}, "force_noise must be a real number"),
        ({"obs_noise": -0.1}, "obs_noise must be finite and >= 0"),
        ({"obs_noise": False}, "obs_noise must be a real number"),
        ({"obs_noise": {"x": 0.1}}, "obs_noise keys must be among"),
        ({"obs_noise": {"xi": float("inf")}}, r"obs_noise\['xi'\] must be finite"),
    ],
)
def test_sensor_options_bad_input(kw, match):
    with pytest.raises(ValueError, match=match):
        gym.make(REG, **kw)


# ----------------------------------------------------------------------------- randomize
RAND = {"m0": (48.0, 72.0), "I0": (0.24, 0.36), "mu": (0.3, 0.8), "tau_Lr": (0.0, 0.04)}


def _params_of(env):
    return env.unwrapped._core.row_params


def test_randomize_draws_per_episode_within_the_ranges_same_seed_same_draw():
    env = gym.make(REG, randomize=RAND)
    draws = []
    for seed in (0, 0, 1):
        env.reset(seed=seed)
        q = _params_of(env)[0]
        draws.append(tuple(getattr(q, k) for k in RAND))
        for k, (lo, hi) in RAND.items():
            assert lo <= getattr(q, k) <= hi
    assert draws[0] == draws[1] != draws[2]
    env.reset()  # the next episode (same generator): a new draw
    assert tuple(getattr(_params_of(env)[0], k) for k in RAND) != draws[2]


def test_randomize_keeps_the_starts_and_a_point_range_is_the_env_with_those_params():
    _, ideal = _rollout(TRK, seed=6)
    env, pt = _rollout(TRK, seed=6, randomize={"m0": (60.0, 60.0), "mu": (0.8, 0.8)})
    assert not env.unwrapped._core._fused  # the per-robot path
    for (oa, ra, ia), (ob, rb, ib) in zip(ideal, pt, strict=True):
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb
        for k in ia:  # K: the per-robot weights are summed in another order (1 ulp)
            if k == "kinetic_energy":
                np.testing.assert_allclose(ia[k], ib[k], rtol=1e-15, atol=0)
            else:
                np.testing.assert_array_equal(ia[k], ib[k], err_msg=k)
    heavy = RobotParams(m0=90.0, mu=0.5)
    _, a = _rollout(TRK, seed=6, params=heavy)
    _, b = _rollout(TRK, seed=6, randomize={"m0": (90.0, 90.0), "mu": (0.5, 0.5)})
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b, strict=True):
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb
        for k in ("xi", "xi_dot", "friction_utilisation", "kinetic_energy", "f_cs"):
            np.testing.assert_allclose(ia[k], ib[k], rtol=1e-13, atol=1e-13, err_msg=k)
    assert not np.array_equal(a[-1][2]["xi"], ideal[-1][2]["xi"])


def test_randomize_residual_controller_keeps_the_nominal_model():
    kw = {"action_mode": "residual", "controller": "invdyn"}
    # the paper's controllers ignore M_C (m0, I0); Jbar and M_zeta use r
    big = RobotParams(r=0.11)
    _, known = _rollout(TRK, seed=2, params=big, **kw)  # the controller knows r = 0.11
    env, mism = _rollout(TRK, seed=2, randomize={"r": (0.11, 0.11)}, **kw)
    assert env.unwrapped._core.ctrl.params == RobotParams()  # the nominal prior
    assert _params_of(env)[0].r == 0.11
    assert not np.array_equal(known[-1][2]["xi"], mism[-1][2]["xi"])


def test_randomized_friction_vector_env_equals_single_envs_per_robot_draws():
    N, kw = 3, {"randomize": RAND, "contact": "friction"}
    venv = OWMRVectorEnv("tracking", N, **kw)
    singles = [gym.make(TRK, **kw) for _ in range(N)]
    ov, _ = venv.reset(seed=21)
    for i, e in enumerate(singles):
        np.testing.assert_array_equal(ov[i], e.reset(seed=21 + i)[0])
        assert _params_of(venv)[i] == _params_of(e)[0]
    assert len({q.m0 for q in _params_of(venv)}) == N  # one draw per robot
    rng = np.random.default_rng(0)
    for _ in range(6):
        a = rng.uniform(-1, 1, (N, venv.single_action_space.shape[0]))
        ov, rv, _, _, iv = venv.step(a)
        for i, e in enumerate(singles):
            o, r, _, _, info = e.step(a[i])
            np.testing.assert_array_equal(ov[i], o)
            assert rv[i] == r
            for key in ("friction_utilisation", "slip_speed", "kinetic_energy"):
                np.testing.assert_array_equal(iv[key][i], info[key], err_msg=key)


@pytest.mark.parametrize(
    ("rand", "match"),
    [
        ({"mass": (1, 2)}, "unknown parameter"),
        ({"D": (0.1, 0.2)}, "unknown parameter"),
        ({"m0": (72.0, 48.0)}, "low must be <= high"),
        ({"m0": (-1.0, 60.0)}, "m0 must be finite and > 0"),
        ({"mu": (0.0, 0.5)}, "mu must be finite and > 0"),
        ({"d": (0.01, 0.2)}, "must stay below D"),
        ({"tau_Ls": (-0.01, 0.0)}, "tau_Ls must be finite and >= 0"),
        ({"m0": (float("nan"), 60.0)}, "must be finite"),
        ({"m0": 60.0}, "must be a pair"),
        ({"m0": (True, 60.0)}, "must be a pair"),
        ([("m0", (1, 2))], "must be None or a dict"),
    ],
)
def test_randomize_bad_input(rand, match):
    with pytest.raises(ValueError, match=match):
        gym.make(REG, randomize=rand)


# ----------------------------------------------------------------------------- field tasks
FIELD = {"regulation": "owmr_gym/RegulationField-v0", "tracking": "owmr_gym/TrackingField-v0"}


@pytest.mark.parametrize("task", ["regulation", "tracking"])
def test_field_tasks_are_the_ideal_envs_with_the_field_defaults(task):
    from owmr_gym.envs.field import FIELD_DEFAULTS
    from owmr_gym.tasks import TASKS

    spec = TASKS[task]
    assert spec.field_env_id == FIELD[task]
    assert FIELD[task] not in spec.env_ids  # LATEST and the version family unchanged
    env = gym.make(FIELD[task])
    assert env.spec.max_episode_steps == gym.make(spec.env_id).spec.max_episode_steps
    cfg = env.unwrapped.cfg
    for k, v in FIELD_DEFAULTS.items():
        assert getattr(cfg, k) == v, k
    assert "What differs from the ideal task" in type(env.unwrapped).__doc__
    _, a = _rollout(FIELD[task], k=8, seed=3)
    _, b = _rollout(spec.env_id, k=8, seed=3, **FIELD_DEFAULTS)
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b, strict=True):
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb
        np.testing.assert_array_equal(ia["full_obs"], ib["full_obs"])
    # an override wins; the rigid field env is the ideal env with the sensor/randomize options
    e = gym.make(FIELD[task], contact="rigid", randomize=None, force_noise=0.0, force_delay=0)
    assert e.unwrapped._core._fused


@pytest.mark.parametrize("task", ["regulation", "tracking"])
def test_field_env_signature_and_docs_table_are_the_config_with_the_field_defaults(task):
    """The field classes' typed signatures (and their vector entry points') are EnvConfig's
    options of the task, with FIELD_DEFAULTS as defaults; the docs table shows the same;
    passing every signature default explicitly gives the default field config."""
    import dataclasses
    import inspect
    import re

    from owmr_gym.envs import field as fm
    from owmr_gym.envs.config import EnvConfig, defaults, make_config, valid_kwargs

    cls = type(gym.make(FIELD[task]).unwrapped)
    want = {**defaults(task), **fm.FIELD_DEFAULTS}
    fields = {f.name: f for f in dataclasses.fields(EnvConfig)}
    vec = {"regulation": fm.make_regulation_field_vec, "tracking": fm.make_tracking_field_vec}
    for fn, head in (
        (cls, ["render_mode"]),
        (vec[task], ["num_envs", "max_episode_steps", "render_mode", "autoreset_mode"]),
    ):
        params = dict(inspect.signature(fn).parameters)
        assert list(params)[: len(head)] == head
        kw = {k: p for k, p in params.items() if k not in head}
        assert tuple(kw) == valid_kwargs(task)
        for name, p in kw.items():
            assert p.kind is inspect.Parameter.KEYWORD_ONLY, name
            assert p.default is want[name] or p.default == want[name], name
            assert p.annotation == fields[name].type, name
    args = cls.__doc__.split("## Arguments", 1)[1]
    table = dict(re.findall(r"^\s*\| ``(\w+)`` \| ([^|]+) \|", args, re.M))
    assert set(table) == set(valid_kwargs(task)) | {"render_mode"}
    assert table["contact"].strip() == '``"friction"``'
    assert table["force_noise"].strip() == "5.0" and table["force_delay"].strip() == "1"
    assert table["randomize"].strip() == repr(fm.FIELD_DEFAULTS["randomize"])
    sig = inspect.signature(cls).parameters
    explicit = make_config(task, {k: p.default for k, p in sig.items() if k != "render_mode"})
    implicit = gym.make(FIELD[task]).unwrapped.cfg
    for f in dataclasses.fields(EnvConfig):
        np.testing.assert_array_equal(getattr(explicit, f.name), getattr(implicit, f.name))


def test_field_vector_entry_point_equals_single_envs():
    N = 2
    venv = gym.make_vec(FIELD["tracking"], num_envs=N, vectorization_mode="vector_entry_point")
    singles = [gym.make(FIELD["tracking"]) for _ in range(N)]
    ov, _ = venv.reset(seed=5)
    for i, e in enumerate(singles):
        np.testing.assert_array_equal(ov[i], e.reset(seed=5 + i)[0])
    rng = np.random.default_rng(0)
    for _ in range(5):
        a = rng.uniform(-1, 1, (N, 6))
        ov, rv, _, _, _ = venv.step(a)
        for i, e in enumerate(singles):
            o, r, _, _, _ = e.step(a[i])
            np.testing.assert_array_equal(ov[i], o)
            assert rv[i] == r


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
@pytest.mark.parametrize(
    "kw",
    [
        {"max_episode_steps": 4, **NOISY, "randomize": RAND, "contact": "friction"},
        {"max_episode_steps": 3, "force_delay": 2, "observation_mode": "full",
         "action_mode": "residual", "ifc": True},
    ],
)  # fmt: skip
def test_field_vector_env_equals_single_envs_across_autoreset(mode, kw):
    """Delay lines, noise draws and parameter draws restart with each autoreset."""
    N = 3
    venv = gym.make_vec(
        TRK, num_envs=N, vectorization_mode="vector_entry_point", autoreset_mode=mode, **kw
    )
    envs = [gym.make(TRK, **kw) for _ in range(N)]
    ov, _ = venv.reset(seed=31)
    for i, e in enumerate(envs):
        np.testing.assert_array_equal(ov[i], e.reset(seed=31 + i)[0])
    rng = np.random.default_rng(4)
    pending = [False] * N
    for _ in range(10):
        a = rng.uniform(-1, 1, (N, 6)).astype(np.float32)
        ov, rv, tv, trv, iv = venv.step(a)
        for i, e in enumerate(envs):
            if mode == "NextStep" and pending[i]:
                o, info = e.reset()
                r, te, tr = 0.0, False, False
            else:
                o, r, te, tr, info = e.step(a[i])
                if mode == "SameStep" and (te or tr):
                    o, info = e.reset()
            pending[i] = te or tr
            np.testing.assert_array_equal(ov[i], o)
            assert (rv[i], tv[i], trv[i]) == (r, te, tr)
            for k in ("full_obs", "slip_speed", "friction_utilisation", "xi"):
                np.testing.assert_array_equal(iv[k][i], info[k], err_msg=k)


def test_field_env_pickles_mid_episode_and_continues_identically():
    import pickle

    env = gym.make(FIELD["tracking"])
    env.reset(seed=8)
    acts = _actions(env, 6)
    for a in acts[:3]:
        env.step(a)
    twin = pickle.loads(pickle.dumps(env))
    for a in acts[3:]:
        o1, r1, *_, i1 = env.step(a)
        o2, r2, *_, i2 = twin.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2
        np.testing.assert_array_equal(i1["full_obs"], i2["full_obs"])
