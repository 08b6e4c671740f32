"""``residual_space="blend"`` (residual mode): per motor a point between two reference
controllers, tau = tau_A + w (tau_B - tau_A), w = (1 + a) / 2, tau_B from
``blend_controller`` with its own integrators.

(1) a = -1 is the controller alone bit for bit and a = +1 the blend controller alone
(to round-off), single env and vector env through autoresets, both with integrators;
(2) the applied torque is exactly the blend of the two controllers replayed on the same
full observations, clipped to the limits; (3) on the ideal envs the blend runs in the
fused kernel (both laws per row; tests/test_ctrl_jit_env.py checks it against the numpy
path to 1e-12), on the field envs on the general path, and the option is on the
interface the agents record;
(4) bad values are ValueErrors naming what is allowed.
"""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
from _records import run_record as _run

import owmr_gym  # noqa: F401  (registers the ids)
from owmr_gym.envs.config import RESIDUAL_ONLY

TRK, REG, FIELD = "owmr_gym/Tracking-v2", "owmr_gym/Regulation-v2", "owmr_gym/TrackingField-v0"
RES = {"action_mode": "residual"}


def _blend(a="invdyn+ifc", b="pdplus+ifc", **kw):
    return {**RES, "residual_space": "blend", "controller": a, "blend_controller": b, **kw}


@pytest.mark.parametrize("env_id", [REG, TRK])
def test_ends_are_the_two_controllers(env_id):
    steps = 200
    blend = gym.make(env_id, **_blend(max_episode_steps=70))
    alone_a = gym.make(env_id, **RES, controller="invdyn+ifc", max_episode_steps=70)
    if blend.unwrapped._core._fused_map is None:  # the blend's path (numba off: numpy)
        alone_a.unwrapped._core._fused_map = None
    alone_b = gym.make(env_id, **RES, controller="pdplus+ifc", max_episode_steps=70)
    alone_b.unwrapped._core._fused_map = None
    minus, plus = np.full((steps, 6), -1.0), np.full((steps, 6), 1.0)
    zeros = np.zeros((steps, 6))
    for u, v in zip(_run(blend, minus, 4), _run(alone_a, zeros, 4), strict=True):
        np.testing.assert_array_equal(u, v)
    rec_b, rec_ref = _run(blend, plus, 4), _run(alone_b, zeros, 4)
    for k, (u, v) in enumerate(zip(rec_b, rec_ref, strict=True)):
        np.testing.assert_allclose(u, v, rtol=1e-9, atol=1e-9, err_msg=f"entry {k}")


def test_plus_one_is_the_blend_controller_in_the_vector_env_through_autoresets():
    kw = {"max_episode_steps": 40}
    venv = gym.make_vec(TRK, 3, vectorization_mode="vector_entry_point", **_blend(**kw))
    ref = gym.make_vec(TRK, 3, vectorization_mode="vector_entry_point", **RES,
                       controller="pdplus+ifc", **kw)  # fmt: skip
    ref.unwrapped._core._fused_map = None
    acts = np.ones((130, 3, 6))
    a, b = _run(venv, acts, 9), _run(ref, np.zeros_like(acts), 9)
    assert sum(int(np.sum(x)) for x in a[4::7]) >= 6  # autoresets happened
    for k, (u, v) in enumerate(zip(a, b, strict=True)):
        np.testing.assert_allclose(u, v, rtol=1e-9, atol=1e-9, err_msg=f"entry {k}")


def test_torque_is_the_blend_of_the_replayed_controllers():
    env = gym.make(FIELD, **_blend("invdyn@field", "pdplus@field"), max_episode_steps=150)
    core = env.unwrapped._core
    lim = np.asarray(env.unwrapped.cfg.torque_limit)
    ca, cb = copy.deepcopy(core.ctrl), copy.deepcopy(core.ctrl_b)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    sa = sb = None
    sat = 0
    for i in range(150):
        fo = core.full_obs().copy()
        a = rng.uniform(-1.3, 1.3, size=6)
        es = np.array([i == 0])
        ta, sa = ca.predict(fo, state=sa, episode_start=es)
        tb, sb = cb.predict(fo, state=sb, episode_start=es)
        _, _, term, trunc, info = env.step(a)
        w = 0.5 * (1.0 + np.clip(a, -1, 1))
        tau = np.asarray(ta).ravel() + w * (np.asarray(tb).ravel() - np.asarray(ta).ravel())
        np.testing.assert_allclose(info["tau"], np.clip(tau, -lim, lim), rtol=0, atol=1e-12)
        assert info["saturation_count"] == int(np.sum(np.abs(tau) > lim))
        sat += info["saturation_count"]
        assert not term
        assert trunc == (i == 149)  # max_episode_steps
    assert sat > 0  # the clip was exercised


def test_paths_and_recorded_interface():
    from owmr_gym.backend import get_backend

    env = gym.make(TRK, **_blend())
    assert (env.unwrapped._core._fused_map is None) == (get_backend() == "numpy")
    assert gym.make(FIELD, **_blend()).unwrapped._core._fused_map is None  # field: general
    assert "blend_controller" in RESIDUAL_ONLY  # the agents' interface keys derive from it
    assert env.unwrapped.cfg.blend_controller == "pdplus+ifc"  # canonical name


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({**RES, "residual_space": "blend"}, "needs blend_controller"),
        ({**RES, "blend_controller": "pdplus"}, "applies to residual_space='blend' only"),
        ({"blend_controller": "pdplus"}, "applies to action_mode='residual' only"),
        ({**RES, "residual_space": "blend", "blend_controller": 3}, "must be a controller name"),
        ({**RES, "residual_space": "blend", "blend_controller": "pdplus+xyz"}, "modifier"),
    ],
)
def test_bad_blend_options_are_clear_errors(kw, match):
    with pytest.raises(ValueError, match=match):
        gym.make(TRK, **kw)
