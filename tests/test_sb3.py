"""owmr_gym.sb3: the native vector env as an SB3 VecEnv equals DummyVecEnv over single envs.

Every comparison is against SB3's own ``make_vec_env`` (DummyVecEnv of Monitor-wrapped
``gym.make`` envs) with the same seeds; short time limits and a small speed bound force
truncations and terminations at different steps in different envs.
"""

from __future__ import annotations

import csv
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO
from stable_baselines3.common import env_util
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

import owmr_gym  # noqa: F401
from owmr_gym.sb3 import OWMRVecEnv, make_vec_env

REG = "owmr_gym/Regulation-v2"
TRK = "owmr_gym/Tracking-v2"
#: short episodes; max_speed small enough that random torques leave the safe set early
MODES = {
    "torque": (REG, {"max_episode_steps": 13, "max_speed": 0.01}),
    "residual": (TRK, {"max_episode_steps": 7, "max_speed": 0.02, "action_mode": "residual"}),
}


def _pair(env_id, kw, n=3, seed=11, **mk):
    ref = env_util.make_vec_env(env_id, n_envs=n, seed=seed, env_kwargs=kw, **mk)
    ours = make_vec_env(env_id, n_envs=n, seed=seed, env_kwargs=kw, **mk)
    return ref, ours


def _same(a, b, where):
    assert type(a) is type(b) or np.isscalar(a), f"{where}: {type(a)} vs {type(b)}"
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=where)


def _same_info(a: dict, b: dict, where: str) -> None:
    assert set(a) == set(b), f"{where}: keys {sorted(set(a) ^ set(b))} differ"
    for k in a:
        if k == "episode":
            assert a[k]["r"] == b[k]["r"] and a[k]["l"] == b[k]["l"], (where, a[k], b[k])
            assert set(a[k]) == set(b[k]) == {"r", "l", "t"}
        else:
            np.testing.assert_array_equal(
                np.asarray(a[k]), np.asarray(b[k]), err_msg=f"{where} {k}"
            )


def _rollout_equal(ref, ours, steps=30, seed=0):
    rng = np.random.default_rng(seed)
    o1, o2 = ref.reset(), ours.reset()
    _same(o1, o2, "reset obs")
    for i in range(ref.num_envs):
        _same_info(ref.reset_infos[i], ours.reset_infos[i], f"reset info {i}")
    counts = {"term": 0, "trunc": 0}
    for t in range(steps):
        a = rng.uniform(-1.5, 1.5, size=(ref.num_envs, *ref.action_space.shape))
        a = a.astype(np.float32)
        o1, r1, d1, i1 = ref.step(a)
        o2, r2, d2, i2 = ours.step(a)
        _same(o1, o2, f"obs at {t}")
        _same(r1, r2, f"reward at {t}")
        assert r1.dtype == r2.dtype and d1.dtype == d2.dtype
        _same(d1, d2, f"dones at {t}")
        for i in range(ref.num_envs):
            _same_info(i1[i], i2[i], f"info of env {i} at step {t}")
            if d1[i]:
                counts["trunc" if i1[i]["TimeLimit.truncated"] else "term"] += 1
                _same_info(ref.reset_infos[i], ours.reset_infos[i], f"reset info {i} at {t}")
    return counts


@pytest.mark.parametrize("mode", sorted(MODES))
def test_equals_dummy_vec_env_through_autoresets(mode):
    env_id, kw = MODES[mode]
    ref, ours = _pair(env_id, kw)
    counts = _rollout_equal(ref, ours)
    assert counts["term"] > 0 and counts["trunc"] > 0, counts  # both kinds of episode end
    # a second reset (no new seed) continues every env's RNG as the single envs do
    counts = _rollout_equal(ref, ours, steps=12, seed=1)
    assert ours.env_is_wrapped(Monitor) == [True] * 3
    ref.close()
    ours.close()


def test_over_sync_vector_env_equals_dummy_vec_env():
    """Any SAME_STEP vector env works: Gymnasium's SyncVectorEnv of single envs."""
    env_id, kw = MODES["torque"]
    ref = env_util.make_vec_env(env_id, n_envs=3, seed=11, env_kwargs=kw)
    sync = gym.vector.SyncVectorEnv(
        [lambda: gym.make(env_id, **kw) for _ in range(3)],
        autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
    )
    ours = OWMRVecEnv(sync)
    ours.seed(11)
    counts = _rollout_equal(ref, ours)
    assert counts["term"] > 0 and counts["trunc"] > 0


def test_monitor_files_and_vec_monitor(tmp_path):
    env_id, kw = MODES["torque"]
    ref, ours = _pair(env_id, kw, seed=3, start_index=2)
    ref.close()
    ref = env_util.make_vec_env(
        env_id, n_envs=3, seed=3, env_kwargs=kw, start_index=2, monitor_dir=str(tmp_path / "a")
    )
    ours = make_vec_env(
        env_id, n_envs=3, seed=3, env_kwargs=kw, start_index=2, monitor_dir=str(tmp_path / "b")
    )
    _rollout_equal(ref, ours, steps=20)
    ref.close()
    ours.close()
    for rank in (2, 3, 4):
        rows = []
        for d in "ab":
            with open(tmp_path / d / f"{rank}.monitor.csv") as fh:
                head = fh.readline()
                assert head.startswith("#") and env_id in head
                rows.append([(r["r"], r["l"]) for r in csv.DictReader(fh)])
        assert rows[0] == rows[1] and rows[0], rank
    # VecMonitor over it (built-in monitor off) writes what it writes over DummyVecEnv
    a = VecMonitor(DummyVecEnv([lambda: gym.make(env_id, **kw) for _ in range(3)]))
    b = VecMonitor(make_vec_env(env_id, 3, env_kwargs=kw, vec_env_kwargs={"monitor": False}))
    assert b.venv.env_is_wrapped(Monitor) == [False] * 3
    a.seed(8)
    b.seed(8)
    a.reset()
    b.reset()
    ends = 0
    for _ in range(20):
        act = np.full((3, 6), 0.7, dtype=np.float32)
        _, _, d, ia = a.step(act)
        _, _, _, ib = b.step(act)
        for i in np.flatnonzero(d):
            ends += 1
            assert (ia[i]["episode"]["r"], ia[i]["episode"]["l"]) == (
                ib[i]["episode"]["r"],
                ib[i]["episode"]["l"],
            )
    assert ends >= 3


def _learn(venv, eval_env, tmp, name):
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=32,
        batch_size=32,
        n_epochs=1,
        seed=4,
        device="cpu",
        policy_kwargs={"net_arch": [8]},
    )
    cb = EvalCallback(eval_env, n_eval_episodes=2, eval_freq=16, log_path=str(tmp / name))
    model.learn(96, callback=cb)
    return model


def test_ppo_vecnormalize_evalcallback_save_load_equal_to_dummy(tmp_path):
    """Same seeds: PPO under VecNormalize learns the same weights, EvalCallback logs the
    same evaluations, evaluate_policy gives the same returns, and a saved model reloads."""
    import torch

    torch.set_num_threads(1)
    env_id, kw = MODES["residual"]
    models, evals = [], []
    for name, mk in (("ref", env_util.make_vec_env), ("ours", make_vec_env)):
        venv = VecNormalize(mk(env_id, n_envs=2, seed=0, env_kwargs=kw), gamma=0.99)
        ev = VecNormalize(mk(env_id, n_envs=1, seed=99, env_kwargs=kw), training=False)
        models.append(_learn(venv, ev, tmp_path, name))
        evals.append(np.load(tmp_path / name / "evaluations.npz"))
    for p, q in zip(models[0].policy.parameters(), models[1].policy.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)
    np.testing.assert_array_equal(evals[0]["results"], evals[1]["results"])
    np.testing.assert_array_equal(evals[0]["ep_lengths"], evals[1]["ep_lengths"])
    vn = [m.get_vec_normalize_env() for m in models]
    np.testing.assert_array_equal(vn[0].obs_rms.mean, vn[1].obs_rms.mean)
    np.testing.assert_array_equal(vn[0].ret_rms.var, vn[1].ret_rms.var)

    res = [
        evaluate_policy(models[0], mk(env_id, n_envs=2, seed=7, env_kwargs=kw), 5)
        for mk in (env_util.make_vec_env, make_vec_env)
    ]
    assert res[0] == res[1]

    models[1].save(tmp_path / "m.zip")
    vn[1].save(str(tmp_path / "vn.pkl"))
    env = VecNormalize.load(str(tmp_path / "vn.pkl"), make_vec_env(env_id, 2, 7, env_kwargs=kw))
    env.training = False
    loaded = PPO.load(tmp_path / "m.zip", env=env, device="cpu")
    obs = env.reset()
    np.testing.assert_array_equal(
        loaded.predict(obs, deterministic=True)[0], models[1].predict(obs, deterministic=True)[0]
    )
    loaded.learn(32)  # the reloaded model trains on it


def test_attributes_and_bad_input():
    env = make_vec_env(REG, n_envs=2, seed=0)
    assert env.get_attr("dt") == [0.02, 0.02]
    assert env.get_attr("action_space")[0] == env.action_space
    assert env.get_attr("render_mode") == ["rgb_array"] * 2
    env.set_attr("foo", 1)
    assert env.vector_env.foo == 1
    with pytest.raises(ValueError, match="all envs at once"):
        env.set_attr("foo", 2, indices=[0])
    with pytest.raises(ValueError, match="all envs at once"):
        env.env_method("render", indices=0)
    env.reset()
    imgs = env.get_images()
    assert len(imgs) == 2 and imgs[0].ndim == 3
    env.set_options([{}, {"x": 1}])
    with pytest.raises(ValueError, match="one options dict"):
        env.reset()
    with pytest.raises(ValueError, match="registered env id"):
        make_vec_env(lambda: gym.make(REG))
    with pytest.raises(ValueError, match="wrapper_class"):
        make_vec_env(REG, wrapper_class=Monitor)
    with pytest.raises(ValueError, match="vec_env_cls"):
        make_vec_env(REG, vec_env_cls=DummyVecEnv)
    with pytest.raises(ValueError, match="reset_keywords"):
        make_vec_env(REG, monitor_kwargs={"reset_keywords": ("a",)})
    with pytest.raises(ValueError, match="n_envs"):
        make_vec_env(REG, n_envs=0)
    with pytest.raises(ValueError, match="VectorEnv"):
        OWMRVecEnv(gym.make(REG))
    with pytest.raises(ValueError, match=r"needs a vector env in AutoresetMode\.SAME_STEP"):
        OWMRVecEnv(gym.make_vec(REG, 2, vectorization_mode="vector_entry_point"))  # NEXT_STEP


def test_bad_arguments_are_clear_errors_before_anything_moves():
    """info_keywords, indices, set_attr, seed, options and a wrapped env's actions are
    checked when given: a clear error, and the env's state (steps, episode counters)
    as it was."""
    with pytest.raises(ValueError, match=r"unknown info_keywords \['nope'\]"):
        make_vec_env(REG, n_envs=2, monitor_kwargs={"info_keywords": ("nope",)})
    with pytest.raises(ValueError, match="sequence of info entry names"):
        make_vec_env(REG, n_envs=2, monitor_kwargs={"info_keywords": "f_cs_norm"})
    env = make_vec_env(
        REG, n_envs=2, seed=0, env_kwargs={"max_episode_steps": 2},
        monitor_kwargs={"info_keywords": ("f_cs_norm",)},
    )  # fmt: skip
    env.reset()
    a = np.zeros((2, 6), np.float32)
    env.step(a)
    infos = env.step(a)[3]  # the episodes end: the keyword is copied into the episode info
    assert [i["episode"]["f_cs_norm"] for i in infos] == [i["f_cs_norm"] for i in infos]
    assert env._ep_length.tolist() == [0, 0]
    for bad in (7, [0, 9], -1, "ab", [0.5]):
        with pytest.raises(IndexError, match=r"OWMRVecEnv\.get_attr"):
            env.get_attr("dt", indices=bad)
    assert env.get_attr("dt", indices=np.int64(1)) == [0.02]
    core = env.vector_env._core
    for name, value in (("dt", float("nan")), ("num_envs", 7), ("max_episode_steps", -5)):
        with pytest.raises(AttributeError, match=f"'{name}' is the vector env's own"):
            env.set_attr(name, value)
    assert env.vector_env.num_envs == 2 and env.get_attr("dt") == [0.02, 0.02]
    env.set_attr("note", 1)
    env.set_attr("note", 2)  # an attribute the user added may be set again
    assert env.vector_env.note == 2
    for bad in (-1, 1.5, "3", True):
        with pytest.raises(ValueError, match="seed must be None or an integer >= 0"):
            env.seed(bad)
    assert env.seed(np.int64(3)) == [3, 4]
    for bad in ([{}], 5, [{}, 1]):
        with pytest.raises(ValueError, match="set_options takes"):
            env.set_options(bad)
    for other in ("CartPole-v1", "Pendulum-v1"):  # another vector entry point, or none
        with pytest.raises(ValueError, match=f"takes an owmr_gym env id.*{other}"):
            make_vec_env(other, n_envs=2)
    with pytest.raises(ValueError, match="seed must be"):
        make_vec_env(REG, seed="1")
    with pytest.raises(ValueError, match="start_index"):
        make_vec_env(REG, start_index=2.5)
    assert make_vec_env(REG, n_envs=np.int64(2)).num_envs == 2
    steps = core.steps.copy()
    env.step(a)
    assert core.steps.tolist() == (steps + 1).tolist()  # nothing above moved the env

    # a Gymnasium SyncVectorEnv underneath: its envs step one by one, so the actions are
    # checked before any of them does
    same_step = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}
    sync = gym.make_vec(REG, num_envs=3, vectorization_mode="sync", vector_kwargs=same_step)
    wrapped = OWMRVecEnv(sync)
    wrapped.reset()
    before = [e.unwrapped._core.steps.copy() for e in sync.envs]
    bad = np.zeros((3, 6), np.float32)
    bad[2, 0] = np.nan
    with pytest.raises(ValueError, match=r"must be finite; env\(s\) \[2\]"):
        wrapped.step(bad)
    with pytest.raises(ValueError, match=r"shape \(3, 6\)"):
        wrapped.step(np.zeros((2, 6), np.float32))
    assert [e.unwrapped._core.steps.tolist() for e in sync.envs] == [b.tolist() for b in before]


def test_owmr_gym_does_not_import_sb3():
    code = (
        "import sys, gymnasium as gym, owmr_gym; "
        "gym.make_vec('owmr_gym/Regulation-v2', 2, vectorization_mode='vector_entry_point'); "
        "assert 'stable_baselines3' not in sys.modules; import owmr_gym.sb3; "
        "assert 'stable_baselines3' in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_owmr_train_default_native_equals_dummy(tmp_path, monkeypatch):
    """owmr train builds its envs with owmr_gym.sb3 by default: the same model as with the
    DummyVecEnv of single envs (config vec_env="dummy"), through resets and evaluations."""
    import torch

    from agents.policies import load_agent
    from agents.train import make_config, train_run

    yml = tmp_path / "tiny.yml"
    yml.write_text(
        "owmr_gym/Tracking-v2:\n  n_envs: 2\n  n_timesteps: 256\n  policy: MlpPolicy\n"
        "  env_kwargs: {action_mode: residual, max_episode_steps: 30, max_speed: 0.05}\n"
        "  normalize: \"{'norm_obs': True, 'norm_reward': True}\"\n  n_steps: 64\n"
        "  batch_size: 64\n  n_epochs: 1\n  policy_kwargs: 'dict(net_arch=[8])'\n"
    )
    cfg = make_config("tracking", "ppo", None, 256, 2, hyperparams=yml, eval_freq=64,
                      eval_episodes=2)  # fmt: skip
    import owmr_gym.sb3 as sb3

    made = []
    spy = lambda *a, **k: made.append(a) or make_vec_env(*a, **k)  # noqa: E731
    monkeypatch.setattr(sb3, "make_vec_env", spy)
    runs = {}
    for kind in ("native", "dummy"):
        c = dict(cfg) if kind == "native" else {**cfg, "vec_env": "dummy"}
        runs[kind] = train_run(c, tmp_path / kind, progress_bar=False, handle_sigint=False)
    assert len(made) == 2  # the default run's training and evaluation envs, none for dummy
    a, b = (load_agent(runs[k].out).model.policy.state_dict() for k in ("native", "dummy"))
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0)
    ev = [np.load(tmp_path / k / "evaluations.npz") for k in ("native", "dummy")]
    np.testing.assert_array_equal(ev[0]["results"], ev[1]["results"])


def test_rendered_paths_equal_the_single_envs_through_autoresets():
    """The vector env keeps the drawn paths as one (N, 2) array per step (not N tuples):
    every robot's path equals its single env's through autoresets, the history before
    the oldest path is dropped, and the frames are the single envs' frames."""
    env_id, kw = MODES["torque"]
    ref, ours = _pair(env_id, kw)
    venv = ours.vector_env
    rng = np.random.default_rng(8)
    ref.reset(), ours.reset()
    for t in range(30):
        a = rng.uniform(-1.5, 1.5, size=(3, *ref.action_space.shape)).astype(np.float32)
        ref.step(a), ours.step(a)
        for i in range(3):
            want = ref.envs[i].unwrapped._path
            assert venv._path(i) == want, (t, i)
            assert all(type(x) is float for pt in venv._path(i) for x in pt)
        assert len(venv._xy) <= kw["max_episode_steps"] + 1
    for got, want in zip(ours.get_images(), ref.get_images(), strict=True):
        np.testing.assert_array_equal(got, want)
    ref.close(), ours.close()


@pytest.mark.parametrize("mode", sorted(MODES))
def test_info_keys_keep_only_the_named_entries_and_change_nothing_else(mode):
    """info_keys=() (training: the vector env then builds no info, ``step(...,
    infos=False)``) and a subset: the same observations, rewards, dones, terminal
    observations and episode statistics as the full infos, through autoresets; the
    per-env dicts hold exactly the named entries plus SB3's own."""
    env_id, kw = MODES[mode]
    sb3_own = {"TimeLimit.truncated", "terminal_observation", "episode"}
    for keys in ((), ("f_cs_norm", "t")):
        full = make_vec_env(env_id, n_envs=3, seed=4, env_kwargs=kw)
        few = make_vec_env(env_id, n_envs=3, seed=4, env_kwargs=kw,
                           vec_env_kwargs={"info_keys": keys})  # fmt: skip
        assert few._lean == (keys == ())
        rng = np.random.default_rng(2)
        _same(full.reset(), few.reset(), "reset obs")
        assert all(set(i) == set(keys) for i in few.reset_infos)
        ended = 0
        for t in range(20):
            a = rng.uniform(-1.5, 1.5, size=(3, *full.action_space.shape)).astype(np.float32)
            (o1, r1, d1, i1), (o2, r2, d2, i2) = full.step(a), few.step(a)
            _same(o1, o2, f"obs {t}")
            _same(r1, r2, f"reward {t}")
            _same(d1, d2, f"dones {t}")
            for a_, b_ in zip(i1, i2, strict=True):
                assert set(b_) <= set(keys) | sb3_own and set(keys) <= set(b_)
                assert set(a_) & sb3_own == set(b_) & sb3_own  # SB3's entries all there
                _same_info({k: a_[k] for k in b_}, b_, f"info {t}")
            for a_, b_ in zip(full.reset_infos, few.reset_infos, strict=True):
                assert set(b_) == set(keys)
                _same_info({k: a_[k] for k in b_}, b_, f"reset info {t}")
            ended += int(d1.sum())
        assert ended > 0  # autoresets happened
        few.close()
        full.close()
    with pytest.raises(ValueError, match="unknown info_keys \\['nope'\\]"):
        make_vec_env(env_id, n_envs=2, env_kwargs=kw, vec_env_kwargs={"info_keys": ["nope"]})
    with pytest.raises(ValueError, match="info_keywords \\['t'\\] must be among info_keys"):
        make_vec_env(env_id, n_envs=2, env_kwargs=kw, monitor_kwargs={"info_keywords": ("t",)},
                     vec_env_kwargs={"info_keys": ()})  # fmt: skip
