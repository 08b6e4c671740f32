"""The native vector env against Gymnasium's SyncVectorEnv over single envs: the same
results in both autoreset modes, the same API (render, ResetNeeded, info dtypes), and
rejected calls that change nothing."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import owmr_gym  # noqa: F401  (registers the ids)

REG, TRK = "owmr_gym/Regulation-v1", "owmr_gym/Tracking-v1"
MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)


def _vec(env_id, n, mode=AutoresetMode.NEXT_STEP, **kw):
    return gym.make_vec(
        env_id, num_envs=n, vectorization_mode="vector_entry_point", autoreset_mode=mode, **kw
    )


def _sync(env_id, n, mode=AutoresetMode.NEXT_STEP, **kw):
    return gym.make_vec(
        env_id, num_envs=n, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}, **kw
    )


def _same_info(got: dict, want: dict, where: str) -> None:
    assert got.keys() == want.keys(), (where, got.keys() ^ want.keys())
    for k, w in want.items():
        g = got[k]
        if isinstance(w, dict):
            _same_info(g, w, f"{where}[{k!r}]")
        elif k == "final_obs":
            for gi, wi in zip(g, w, strict=True):
                assert (gi is None) == (wi is None), where
                if wi is not None:
                    np.testing.assert_array_equal(gi, wi, err_msg=f"{where} final_obs")
        else:
            assert g.dtype == w.dtype, (where, k, g.dtype, w.dtype)
            np.testing.assert_array_equal(g, w, err_msg=f"{where}[{k!r}]")


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize(
    ("env_id", "kw"),
    [
        (REG, {"max_episode_steps": 6}),  # truncations
        (REG, {"start_radius": 1.0, "max_position_error": 0.6, "max_episode_steps": 40}),
        (TRK, {"action_mode": "residual", "ifc": True, "max_episode_steps": 5}),
        (TRK, {"observation_mode": "full", "max_speed": 0.2, "max_episode_steps": 30}),
    ],
)
def test_vector_env_equals_sync_vector_env_through_autoresets(mode, env_id, kw):
    """Observations, rewards, dones and every info entry (dtype, value, mask; in
    SAME_STEP also final_obs and final_info) equal SyncVectorEnv's, step by step."""
    N = 3
    venv, sync = _vec(env_id, N, mode, **kw), _sync(env_id, N, mode, **kw)
    assert venv.metadata["autoreset_mode"] == sync.metadata["autoreset_mode"] == mode
    (ov, iv), (os_, is_) = venv.reset(seed=5), sync.reset(seed=5)
    np.testing.assert_array_equal(ov, os_)
    _same_info(iv, is_, "reset")
    rng = np.random.default_rng(1)
    ended = 0
    for k in range(30):
        a = rng.choice([-1.0, 1.0], (N, 6)).astype(np.float32)
        rv, rs = venv.step(a), sync.step(a)
        names = ("obs", "reward", "terminated", "truncated")
        for x, y, name in zip(rv[:4], rs[:4], names, strict=True):
            np.testing.assert_array_equal(x, y, err_msg=f"step {k}: {name}")
        _same_info(rv[4], rs[4], f"step {k}")
        ended += int(np.sum(rv[2] | rv[3]))
    assert ended >= N  # autoresets were exercised


def test_termination_reason_is_an_object_array_like_sync():
    venv = _vec(REG, 2)
    _, info = venv.reset(seed=0)
    assert info["termination_reason"].dtype == object
    assert info["termination_reason"].tolist() == ["", ""]


def test_step_before_reset_and_after_a_rejected_reset_raises_reset_needed():
    venv = _vec(REG, 2)
    with pytest.raises(gym.error.ResetNeeded):
        venv.step(np.zeros((2, 6), np.float32))
    venv.reset(seed=0)
    venv.step(np.zeros((2, 6), np.float32))
    with pytest.raises(ValueError, match="goal"):
        venv.reset(options={"goal": 1})
    with pytest.raises(gym.error.ResetNeeded):
        venv.step(np.zeros((2, 6), np.float32))


def test_rejected_seed_list_reseeds_no_row():
    """reset(seed=[10, 11, 12, -1]) is rejected before any row is touched: a following
    reset() continues every row's RNG stream as if the call had not happened."""
    N = 4
    a, b = _vec(TRK, N), _vec(TRK, N)
    a.reset(seed=0)
    b.reset(seed=0)
    with pytest.raises(ValueError, match=r"seed\[3\].*-1"):
        a.reset(seed=[10, 11, 12, -1])
    np.testing.assert_array_equal(a.reset()[0], b.reset()[0])


@pytest.mark.parametrize(
    ("seed", "match"),
    [
        (1.5, "seed must be None, an integer >= 0 or a list"),
        (True, "seed must be None, an integer >= 0 or a list"),
        (-3, "seed must be None or an integer >= 0"),
        ([1, 2.5], r"seed\[1\]"),
        ([1], "num_envs = 2 entries"),
    ],
)
def test_bad_vector_seeds_are_clear_value_errors(seed, match):
    venv = _vec(REG, 2)
    venv.reset(seed=0)
    s = venv.unwrapped._core.S.copy()
    with pytest.raises(ValueError, match=match):
        venv.reset(seed=seed)
    np.testing.assert_array_equal(venv.unwrapped._core.S, s)


@pytest.mark.parametrize("mode", ["Disabled", "nope", 3])
def test_unsupported_autoreset_modes_are_rejected(mode):
    with pytest.raises(ValueError, match=r"autoreset_mode must be AutoresetMode\.NEXT_STEP"):
        _vec(REG, 2, mode)


def test_autoreset_mode_accepts_the_string_values():
    assert _vec(REG, 2, "SameStep").metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert _vec(REG, 2).metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize("obs_mode", ["default", "full"])
def test_writing_into_observations_or_infos_never_changes_the_next_step(mode, obs_mode):
    """The observations are the caller's (writeable, fresh; in the full mode a copy of the
    state's full observation); the info's state arrays are read-only views (a write raises).
    Attempting both changes nothing of what follows, through autoresets."""
    kw = {"observation_mode": obs_mode, "max_episode_steps": 4}
    runs = []
    for attempt in (False, True):
        v = _vec("owmr_gym/Tracking-v2", 3, mode, **kw)
        v.reset(seed=2)
        out = []
        for k in range(9):
            obs, rew, term, trunc, info = v.step(np.full((3, 6), 0.2 * (k % 3), np.float32))
            out.append((obs.copy(), rew, term, trunc))
            assert obs.flags.writeable
            for key in (
                "xi",
                "zeta",
                "xi_dot",
                "tau",
                "f_cs",
                "full_obs",
                "posture_error",
                "slip_speed",
            ):
                assert not info[key].flags.writeable, key
                if attempt:
                    with pytest.raises(ValueError, match="read-only"):
                        info[key][...] = 9.0
            if attempt:
                obs[...] = -3.0
        runs.append(out)
    for k, (a, b) in enumerate(zip(*runs, strict=True)):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y, err_msg=f"step {k}")
