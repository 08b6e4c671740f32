"""The fused torque-mode step (owmr_gym.envs._envjit.step_torque) against the unfused path.

The fused kernel must compute exactly what the general path (clip kernel, plant
stepper, measure kernel) computes, leave the core's state consistent for the
general path (which runs resets, partial steps and error recovery), and leave
the state untouched when it fails.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import owmr_gym  # noqa: F401  (registers the ids)
from owmr_gym.envs.vector import OWMRVectorEnv

pytest.importorskip("numba")

IDS = ["owmr_gym/Regulation-v1", "owmr_gym/Tracking-v1"]


def _fused_env(env_id, **kw):
    env = gym.make(env_id, **kw)
    core = env.unwrapped._core
    if not core._fused or core._kernel is None:
        pytest.skip("the numba path is off (OWMR_BACKEND=numpy)")
    return env


def _same(r1, r2, where):
    o1, rew1, t1, tr1, i1 = r1
    o2, rew2, t2, tr2, i2 = r2
    np.testing.assert_array_equal(o1, o2, err_msg=where)
    assert (rew1, t1, tr1) == (rew2, t2, tr2), where
    assert i1.keys() == i2.keys()
    for k in i1:
        np.testing.assert_array_equal(i1[k], i2[k], err_msg=f"{where}: info[{k!r}]")


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"observe_force": True},
        {"observation_mode": "full"},
        {"integrator": "rk4", "substeps": 4},  # v0's integration through the same kernel
    ],
)
def test_fused_step_equals_the_general_path_bit_for_bit(env_id, kw):
    """Mixing fused and general steps in one env (every third step general) must give
    the all-general trajectory: catches a fused step that leaves the core's arrays
    (state, f, f_cs, zeta', tau_prev, steps) inconsistent for the general path."""
    e1 = _fused_env(env_id, **kw)
    e2 = gym.make(env_id, **kw)
    c1, c2 = e1.unwrapped._core, e2.unwrapped._core
    c2._fused = False
    rng = np.random.default_rng(0)
    (o1, i1), (o2, i2) = e1.reset(seed=5), e2.reset(seed=5)
    _same((o1, 0, 0, 0, i1), (o2, 0, 0, 0, i2), "reset")
    fused_steps = 0
    for k in range(150):
        a = rng.uniform(-1.5, 1.5, 6).astype(np.float32)  # some entries clipped
        c1._fused = k % 3 != 2
        fused_steps += c1._fused
        r1, r2 = e1.step(a), e2.step(a)
        _same(r1, r2, f"step {k}")
        for name in ("S", "f", "f_cs", "zd", "tau_prev", "steps", "xr", "xrd", "xrdd"):
            np.testing.assert_array_equal(getattr(c1, name), getattr(c2, name), err_msg=name)
        if r1[2] or r1[3]:
            e1.reset(seed=k)
            e2.reset(seed=k)
    assert fused_steps == 100


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_fused_step_rejects_a_non_finite_action_and_keeps_the_state(bad):
    env = _fused_env(IDS[1])
    env.reset(seed=1)
    env.step(np.full(6, 0.3, np.float32))
    core = env.unwrapped._core
    before = {k: getattr(core, k).copy() for k in ("S", "f", "f_cs", "steps", "xr", "xrd")}
    a = np.zeros(6, np.float32)
    a[4] = bad
    with pytest.raises(ValueError, match=r"action must be finite.*index \[4\]"):
        env.step(a)
    for k, v in before.items():
        np.testing.assert_array_equal(getattr(core, k), v, err_msg=k)
    # and the env goes on as if the bad call never happened
    e2 = gym.make(IDS[1])
    e2.reset(seed=1)
    e2.step(np.full(6, 0.3, np.float32))
    _same(env.step(np.full(6, -0.2, np.float32)), e2.step(np.full(6, -0.2, np.float32)), "after")


def test_fused_vector_env_equals_unfused_vector_env_with_autoreset():
    """N robots in one fused call, with terminations and autoresets
    (a tight speed limit, short episodes)."""
    N = 5
    v1 = OWMRVectorEnv("regulation", N, max_episode_steps=40, max_speed=0.05)
    v2 = OWMRVectorEnv("regulation", N, max_episode_steps=40, max_speed=0.05)
    if not v1._core._fused:
        pytest.skip("the numba path is off (OWMR_BACKEND=numpy)")
    v2._core._fused = False
    o1, _ = v1.reset(seed=2)
    o2, _ = v2.reset(seed=2)
    np.testing.assert_array_equal(o1, o2)
    rng = np.random.default_rng(1)
    ended = 0
    for k in range(120):
        a = rng.uniform(-1, 1, (N, 6)).astype(np.float32)
        r1, r2 = v1.step(a), v2.step(a)
        for x, y in zip(r1[:4], r2[:4], strict=True):
            np.testing.assert_array_equal(x, y, err_msg=f"step {k}")
        for key in ("full_obs", "f_cs", "tau", "termination_reason"):
            np.testing.assert_array_equal(r1[4][key], r2[4][key], err_msg=key)
        ended += int(np.sum(r1[2] | r1[3]))
    assert ended >= 2  # terminations and autoresets were exercised


def test_every_action_type_gives_the_same_step():
    """float32 / float64 arrays go straight to the fused kernel; lists, ints and
    float16 take the checked path: all must give the same result."""
    acts = [
        np.array([1, 0, -1, 0, 1, 0], dtype=np.int64),
        [1.0, 0.0, -1.0, 0.0, 1.0, 0.0],
        np.array([1, 0, -1, 0, 1, 0], dtype=np.float16),
        np.array([1, 0, -1, 0, 1, 0], dtype=np.float32),
        np.array([1, 0, -1, 0, 1, 0], dtype=np.float64),
        np.array([[1, 0, -1, 0, 1, 0]] * 2, dtype=np.float64)[:, ::-1][0, ::-1],  # strided
    ]
    results = []
    for a in acts:
        env = _fused_env(IDS[0])
        env.reset(seed=4)
        results.append([env.step(a) for _ in range(3)])
    for res in results[1:]:
        for r1, r2 in zip(results[0], res, strict=True):
            _same(r1, r2, "action type")


def test_parallel_fused_step_equals_the_serial_one():
    """set_parallel(True): the vector env's fused step runs its rows on numba's threads;
    the robots are independent, so every output equals the serial run bit for bit, and a
    bad action is still a ValueError that leaves the state unchanged."""
    from owmr_gym import backend as bk

    N = bk.PARALLEL_MIN_BATCH
    rng = np.random.default_rng(7)
    acts = rng.uniform(-1.2, 1.2, (6, N, 6)).astype(np.float32)
    runs = []
    old = bk.get_parallel()
    try:
        for parallel in (False, True):
            bk.set_parallel(parallel)
            v = OWMRVectorEnv("tracking", N, max_episode_steps=4)
            if not v._core._fused:
                pytest.skip("the numba path is off (OWMR_BACKEND=numpy)")
            out = [v.reset(seed=3)[0]]
            out += [v.step(a) for a in acts]
            runs.append(out)
            bad = acts[0].copy()
            bad[N - 1, 2] = np.nan
            S = v._core.S.copy()
            with pytest.raises(ValueError, match="finite"):
                v.step(bad)
            np.testing.assert_array_equal(v._core.S, S)
    finally:
        bk.set_parallel(old)
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    for r0, r1 in zip(runs[0][1:], runs[1][1:], strict=True):
        for x, y in zip(r0[:4], r1[:4], strict=True):
            np.testing.assert_array_equal(x, y)
        for key in ("full_obs", "f_cs", "termination_reason"):
            np.testing.assert_array_equal(r0[4][key], r1[4][key])


def test_compact_plant_and_other_modes_take_the_general_path():
    """The fused kernel runs the torque mode on the numba plant only: the compact plant
    (numpy under the default backend setting) and the wrench / residual modes keep the
    general path."""
    core = gym.make(IDS[0], plant="compact").unwrapped._core
    assert core._fused == (core._stepper.backend == "numba")
    for mode in ("wrench", "residual"):
        assert gym.make(IDS[0], action_mode=mode).unwrapped._core._fused is False
