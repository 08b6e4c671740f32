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

TRK = "owmr_gym/Tracking-v1"
REG = "owmr_gym/Regulation-v1"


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
