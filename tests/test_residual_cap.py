"""``residual_space="cap"`` (residual mode): the agent lowers each motor's torque cap
below its limit, tau = clip(tau_ref, -c, c), c = max(0, torque_limit + min(0, u)),
u = a * residual_scale * torque_limit.

(1) a >= 0 gives the raw residual env with a zero action bit for bit (trajectory and
saturation counts); (2) the applied torque is exactly the reference torque clipped at the
cap, every motor, every step (the controller replayed on the same full observations);
(3) the fused kernel equals the numpy path to 1e-12, single and vector env, through
autoresets, and the residual base makes no difference; (4) on the field task a constant
cap equals the env with torque_limit scaled the same (the headroom script's oracle);
(5) bad values are ValueErrors naming what is allowed.
"""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
from _records import run_record as _run

import owmr_gym  # noqa: F401  (registers the ids)
from owmr_gym.control_law import compiled_available
from owmr_gym.envs.config import RESIDUAL_SPACES

TRK, REG, FIELD = "owmr_gym/Tracking-v2", "owmr_gym/Regulation-v2", "owmr_gym/TrackingField-v0"
CAP = {"action_mode": "residual", "residual_space": "cap", "residual_scale": 0.6}
RAW = {"action_mode": "residual"}
RTOL = 1e-12

needs_numba = pytest.mark.skipif(not compiled_available(), reason="the fused path needs numba")


def _numpy_path(env):
    env.unwrapped._core._fused_map = None  # the numpy reference: actions.ResidualMap
    return env


def test_cap_is_a_declared_residual_space():
    assert "cap" in RESIDUAL_SPACES


@pytest.mark.parametrize("env_id", [REG, TRK])
@pytest.mark.parametrize("fused", [True, False])
def test_nonnegative_action_is_the_raw_base(env_id, fused):
    """a >= 0 leaves the cap at the limit: the zero-residual raw env, bit for bit."""
    rng = np.random.default_rng(1)
    acts = rng.uniform(0.0, 1.5, size=(120, 6))  # entries above 1 are clipped to 1
    cap, raw = gym.make(env_id, **CAP), gym.make(env_id, **RAW)
    if not fused:
        _numpy_path(cap), _numpy_path(raw)
    a = _run(cap, acts, 3)
    b = _run(raw, np.zeros_like(acts), 3)
    for k, (u, v) in enumerate(zip(a, b, strict=True)):  # saturation counts included
        np.testing.assert_array_equal(u, v, err_msg=f"entry {k}")


@pytest.mark.parametrize("fused", [True, False])
def test_torque_is_reference_clipped_at_the_cap(fused):
    """Replay the env's own controller on each step's full observation: the applied
    torque is clip(tau_ref, +-c) and saturation_count the motors with abs(tau_ref) > c."""
    env = gym.make(TRK, **CAP, torque_limit=(0.6, 0.3))  # tight: the cap often bites
    if not fused:
        _numpy_path(env)
    core = env.unwrapped._core
    lim = np.asarray(env.unwrapped.cfg.torque_limit)
    ctrl = copy.deepcopy(core.ctrl)
    ctrl.reset()
    env.reset(seed=5)
    rng = np.random.default_rng(2)
    state, cut_total = None, 0
    for i in range(150):
        fo = core.full_obs().copy()
        a = rng.uniform(-1.2, 1.0, size=6)
        ref, state = ctrl.predict(fo, state=state, episode_start=np.array([i == 0]))
        ref = np.asarray(ref, dtype=float).reshape(-1)
        _, _, term, trunc, info = env.step(a)
        c = np.maximum(lim + np.minimum(np.clip(a, -1, 1) * 0.6 * lim, 0.0), 0.0)
        np.testing.assert_allclose(info["tau"], np.clip(ref, -c, c), rtol=0, atol=1e-12)
        assert np.all(np.abs(info["tau"]) <= c + 1e-15)
        cut = int(np.sum(np.abs(ref) > c))
        assert info["saturation_count"] == cut
        assert info["action_clipped"] == int(np.sum(np.abs(a) > 1))
        cut_total += cut
        assert not (term or trunc)
    assert cut_total > 50  # the test exercised the cap


@needs_numba
@pytest.mark.parametrize("env_id", [REG, TRK])
@pytest.mark.parametrize("base", ["raw", "clipped"])
def test_fused_equals_numpy_single(env_id, base):
    fused = gym.make(env_id, **CAP, residual_base=base, max_episode_steps=60)
    ref = _numpy_path(gym.make(env_id, **CAP, max_episode_steps=60))
    assert fused.unwrapped._core._fused_map is not None
    acts = np.random.default_rng(4).uniform(-1.3, 1.3, size=(150, 6))
    for k, (u, v) in enumerate(zip(_run(fused, acts, 7), _run(ref, acts, 7), strict=True)):
        np.testing.assert_allclose(u, v, rtol=RTOL, atol=1e-12, err_msg=f"entry {k}")


@needs_numba
def test_fused_equals_numpy_vector_through_autoresets():
    kw = dict(CAP, max_episode_steps=40, controller="invdyn+ifc")
    fused = gym.make_vec(TRK, 4, vectorization_mode="vector_entry_point", **kw)
    ref = gym.make_vec(TRK, 4, vectorization_mode="vector_entry_point", **kw)
    _numpy_path(ref)
    assert fused.unwrapped._core._fused_map is not None
    acts = np.random.default_rng(6).uniform(-1, 1, size=(100, 4, 6))
    a, b = _run(fused, acts, 11), _run(ref, acts, 11)
    ends = sum(int(np.sum(x)) for x in a[4::7])  # truncations: the autoresets ran
    assert ends >= 8
    for k, (u, v) in enumerate(zip(a, b, strict=True)):
        np.testing.assert_allclose(u, v, rtol=RTOL, atol=1e-12, err_msg=f"entry {k}")


def test_constant_cap_is_a_scaled_torque_limit_on_the_field_task():
    """A constant a = -(1 - k) / residual_scale is the controller with its torques
    saturated at k x torque_limit: the same episode as the env with torque_limit k x."""
    k = 0.7
    a = np.full(6, -(1 - k) / CAP["residual_scale"])
    env = gym.make(FIELD, **CAP, controller="invdyn@field", max_episode_steps=120)
    lim = np.asarray(env.unwrapped.cfg.torque_limit)
    low = gym.make(FIELD, **RAW, controller="invdyn@field", torque_limit=k * lim,
                   max_episode_steps=120)  # fmt: skip
    o1, _ = env.reset(seed=2)
    o2, _ = low.reset(seed=2)
    total = 0.0
    for _ in range(120):
        o1, r1, t1, tr1, i1 = env.step(a)
        o2, r2, t2, tr2, i2 = low.step(np.zeros(6))
        np.testing.assert_allclose(o1, o2, rtol=1e-6, atol=1e-6)  # float32 observations
        assert (t1, tr1) == (t2, tr2)
        np.testing.assert_allclose(i1["tau"], i2["tau"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(i1["full_obs"], i2["full_obs"], rtol=1e-12, atol=1e-12)
        assert r1 == pytest.approx(r2, rel=1e-12, abs=1e-12)
        total += r1
        if t1 or tr1:
            break
    assert total < 0


@pytest.mark.parametrize("bad", ["caps", "CAP", 3])
def test_unknown_space_is_a_clear_error(bad):
    with pytest.raises(ValueError, match="residual_space") as e:
        gym.make(TRK, action_mode="residual", residual_space=bad)
    assert "'cap'" in str(e.value)


def test_nan_action_leaves_state_unchanged():
    env = gym.make(TRK, **CAP)
    env.reset(seed=0)
    before = env.unwrapped._core.full_obs().copy()
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([0, np.nan, 0, 0, 0, 0]))
    np.testing.assert_array_equal(env.unwrapped._core.full_obs(), before)
