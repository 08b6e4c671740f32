"""agents.train: PPO smoke runs on both tasks, save/load/evaluate, reproducibility, bad models.

Tiny budgets: a zoo-format YAML with 2 envs, short rollouts and 100-step episodes.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents.cli import main
from agents.evaluate import METRICS, evaluate, make_env
from agents.policies import load_agent
from agents.train import load_hyperparams, train
from agents.vecnorm import load_stats

REPO = Path(__file__).resolve().parents[1]
TINY = """
owmr_gym/Regulation-v2: &tiny
  n_envs: 2
  n_timesteps: 512
  policy: 'MlpPolicy'
  env_kwargs:
    action_mode: {mode}
    max_episode_steps: 100
  normalize: "{{'norm_obs': True, 'norm_reward': True}}"
  n_steps: 128
  batch_size: 64
  n_epochs: 2
  learning_rate: lin_3e-4
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=[16, 16])"
owmr_gym/Tracking-v2: *tiny
owmr_gym/Regulation-v0: *tiny
owmr_gym/Tracking-v0: *tiny
"""


def _tiny(tmp: Path, mode: str = "residual") -> Path:
    f = tmp / "tiny_ppo.yml"
    f.write_text(TINY.format(mode=mode))
    return f


def _train(task, tmp, seed=0, out="run", mode="residual", **kw):
    return train(
        task,
        "ppo",
        None,
        None,
        seed,
        tmp / out,
        hyperparams=_tiny(tmp, mode),
        eval_freq=256,
        eval_episodes=1,
        checkpoint_freq=256,
        progress_bar=False,
        **kw,
    )


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("agents")
    return {task: _train(task, tmp, out=f"{task}_run") for task in ("regulation", "tracking")}


@pytest.mark.parametrize("task", ["regulation", "tracking"])
def test_ppo_smoke_saves_loads_and_evaluates(runs, task):
    res = runs[task]
    out = res.out
    for f in (
        "model.zip",
        "vecnormalize.json",
        "config.json",
        "evaluations.npz",
        "best/model.zip",
        "best/vecnormalize.json",
        "best/config.json",
    ):
        assert (out / f).is_file(), f
    assert sorted((out / "checkpoints").glob("*_steps.zip"))
    assert sorted((out / "checkpoints").glob("*vecnormalize*_steps.json"))
    assert not list(out.rglob("*.pkl"))  # nothing the project writes is a pickle
    assert list((out / "tb").rglob("events.out.tfevents.*"))
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["task"] == task and cfg["algo"] == "ppo" and cfg["num_timesteps"] >= 512
    assert cfg["env_id"] == f"owmr_gym/{task.capitalize()}-v2"  # the latest version
    assert cfg["status"] == "finished"
    assert cfg["env_kwargs"]["action_mode"] == "residual"
    assert cfg["torch_threads"] == 1
    for k in ("stable_baselines3", "torch", "gymnasium"):
        assert cfg["versions"][k]
    pol = load_agent(out)
    # frozen statistics; norm_reward records the training setting (rewards are never scaled)
    assert pol.vecnorm is not None and not pol.vecnorm.training and pol.vecnorm.norm_reward
    ev = evaluate(out, task, episodes=2, seed=3, env_kwargs={"max_episode_steps": 40})
    assert ev.env_kwargs["action_mode"] == "residual"  # the agent's interface is kept
    assert all(np.isfinite(ev.summary[k]) for k in METRICS)
    # frozen statistics: evaluating again gives the same numbers and leaves the file's stats alone
    again = evaluate(out, task, episodes=2, seed=3, env_kwargs={"max_episode_steps": 40})
    assert again.episodes == ev.episodes
    stats = load_stats(out / "vecnormalize.json")
    np.testing.assert_array_equal(stats.obs_rms.mean, pol.vecnorm.obs_rms.mean)


def test_agent_evaluation_matches_sb3_evaluate_policy(runs):
    """Our loop = SB3's evaluate_policy on a VecNormalize(training=False) env, same seed."""
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    out = runs["tracking"].out
    kw = {"max_episode_steps": 50, "action_mode": "residual"}
    ours = evaluate(out, "tracking", episodes=1, seed=21, env_kwargs={"max_episode_steps": 50})
    venv = VecNormalize(DummyVecEnv([lambda: make_env("tracking", kw)]), norm_reward=False)
    load_stats(out / "vecnormalize.json").apply_to(venv)  # SB3's own normalisation code
    venv.training, venv.norm_reward = False, False
    venv.seed(21)
    model = load_agent(out).model
    rets, lens = evaluate_policy(
        model, venv, n_eval_episodes=1, deterministic=True, return_episode_rewards=True, warn=False
    )
    assert lens[0] == ours.episodes[0]["length"] == 50
    assert rets[0] == pytest.approx(ours.episodes[0]["return"], rel=1e-5)


def test_same_seed_same_model_different_seed_differs(tmp_path, runs):
    import torch

    a = _train("regulation", tmp_path, seed=0, out="a")
    ref = runs["regulation"]  # same seed, same config, trained earlier in another directory
    pa, pr = load_agent(a.out).model.policy, load_agent(ref.out).model.policy
    sa, sr = pa.state_dict(), pr.state_dict()
    assert sa.keys() == sr.keys()
    assert all(torch.equal(sa[k], sr[k]) for k in sa)
    ea = evaluate(a.out, "regulation", episodes=1, seed=1, env_kwargs={"max_episode_steps": 30})
    er = evaluate(ref.out, "regulation", episodes=1, seed=1, env_kwargs={"max_episode_steps": 30})
    assert ea.episodes == er.episodes
    b = _train("regulation", tmp_path, seed=1, out="b")
    sb = load_agent(b.out).model.policy.state_dict()
    assert not all(torch.equal(sa[k], sb[k]) for k in sa)


def test_bad_models_are_one_line_errors(runs, tmp_path, capsys):
    reg = runs["regulation"].out
    # a model trained for another env
    assert main(["evaluate", "--task", "tracking", "--policy", str(reg), "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "trained for owmr_gym/Regulation-v2" in err and "\n" not in err
    # the same model without its config: caught by the observation space
    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copy(reg / "model.zip", bare / "model.zip")
    assert main(["evaluate", "--task", "tracking", "--policy", str(bare), "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "observations of shape (19,)" in err and "(25,)" in err and "\n" not in err
    # a truncated (corrupt) model file
    broken = tmp_path / "broken"
    broken.mkdir()
    data = (reg / "model.zip").read_bytes()
    (broken / "model.zip").write_bytes(data[: len(data) // 2])
    assert main(["evaluate", "--task", "regulation", "--policy", str(broken)]) == 2
    err = capsys.readouterr().err.strip()
    assert "broken" in err and "\n" not in err and "Traceback" not in err
    # corrupt VecNormalize statistics
    badvn = tmp_path / "badvn"
    shutil.copytree(reg, badvn, ignore=shutil.ignore_patterns("tb", "checkpoints", "best"))
    (badvn / "vecnormalize.json").write_bytes(b"garbage")
    assert main(["evaluate", "--task", "regulation", "--policy", str(badvn)]) == 2
    err = capsys.readouterr().err.strip()
    assert "VecNormalize" in err and "\n" not in err


def test_train_bad_arguments(tmp_path, capsys):
    with pytest.raises(ValueError, match="unknown algo"):
        train("regulation", "dqn")
    with pytest.raises(ValueError, match="unknown task"):
        train("parking")
    with pytest.raises(FileNotFoundError, match="no hyperparameter file"):
        train("regulation", hyperparams=tmp_path / "none.yml")
    other = tmp_path / "other.yml"
    other.write_text("Pendulum-v1:\n  n_timesteps: 10\n")
    with pytest.raises(ValueError, match="no entry for owmr_gym/Regulation-v2"):
        load_hyperparams("ppo", "owmr_gym/Regulation-v2", other)
    with pytest.raises(ValueError, match="unknown keyword"):
        train("regulation", env_kwargs={"colour": 1}, out=tmp_path / "x")
    assert not (tmp_path / "x").exists()  # nothing written for a bad configuration
    assert main(["train", "--task", "regulation", "--timesteps", "0"]) == 2
    assert "--timesteps" in capsys.readouterr().err
    assert main(["train", "--task", "regulation", "--env-kwargs", "observe_force"]) == 2
    assert "KEY:VALUE" in capsys.readouterr().err
    # bad values in a hyperparameter file or the arguments name the key, write nothing
    for body, key in [
        ("n_envs: 0", "n_envs"),
        ("n_timesteps: -5", "n_timesteps"),
        ("n_envs: 2.5", "n_envs"),
        ("learning_rate: lin_abc", "learning_rate"),
        ("clip_range: fast", "clip_range"),
    ]:
        bad = tmp_path / "bad.yml"
        bad.write_text(f"owmr_gym/Regulation-v2:\n  policy: 'MlpPolicy'\n  {body}\n")
        with pytest.raises(ValueError, match=key):
            train("regulation", hyperparams=bad, out=tmp_path / "y")
    for kw, key in [({"n_envs": 0}, "n_envs"), ({"eval_episodes": 0}, "eval_episodes")]:
        with pytest.raises(ValueError, match=key):
            train("regulation", out=tmp_path / "y", **kw)
    assert not (tmp_path / "y").exists()


def test_a_model_of_another_algorithm_is_a_clear_error(tmp_path):
    """A TD3 model (not PPO, not SAC) must not be loaded as PPO."""
    import gymnasium as gym
    from stable_baselines3 import TD3

    TD3("MlpPolicy", gym.make("Pendulum-v1"), device="cpu").save(tmp_path / "td3.zip")
    msg = r"not a PPO, SAC, TQC or ARS model.*td3.*ppo, sac, tqc, ars"
    with pytest.raises(ValueError, match=msg):
        load_agent(tmp_path / "td3.zip")


def test_cli_train_then_evaluate(tmp_path, capsys):
    out = tmp_path / "cli"
    rc = main(
        [
            "train",
            "--task",
            "tracking",
            "--algo",
            "ppo",
            "--action-mode",
            "wrench",
            "--timesteps",
            "256",
            "--seed",
            "2",
            "--out",
            str(out),
            "--hyperparams",
            str(_tiny(tmp_path)),
            "--eval-episodes",
            "1",
            "--env-kwargs",
            "observe_force:True",
        ]
    )
    assert rc == 0
    assert "trained PPO on owmr_gym/Tracking-v2 (wrench mode)" in capsys.readouterr().out
    kw = json.loads((out / "config.json").read_text())["env_kwargs"]
    assert kw["action_mode"] == "wrench" and kw["observe_force"] is True
    assert load_agent(out).model.observation_space.shape == (34,)  # 25 + f_cs (9)
    rc = main(["evaluate", "--task", "tracking", "--policy", str(out), "--episodes", "1", "--json"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert res["env_kwargs"]["action_mode"] == "wrench"
    assert set(METRICS) <= set(res["summary"])


def test_rl_zoo3_trains_with_the_same_yaml(tmp_path):
    """The documented zoo command with agents/hyperparams/ppo.yml (one PPO iteration)."""
    import importlib.util

    if importlib.util.find_spec("rl_zoo3") is None:  # not imported here: it patches gymnasium
        pytest.skip("rl_zoo3 is not installed")
    cmd = [
        sys.executable,
        "-m",
        "rl_zoo3.train",
        "--algo",
        "ppo",
        "--env",
        "owmr_gym/Regulation-v2",
        "--gym-packages",
        "owmr_gym",
        "--conf-file",
        str(REPO / "agents" / "hyperparams" / "ppo.yml"),
        "-n",
        "4096",
        "--seed",
        "0",
        "--eval-freq",
        "-1",
        "--log-folder",
        str(tmp_path),
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "env_kwargs={'action_mode': 'residual'" in r.stdout  # the YAML's env_kwargs
    model = next(tmp_path.glob("ppo/owmr_gym-Regulation-v2_*/owmr_gym-Regulation-v2.zip"))
    with pytest.raises(ValueError, match="allow-pickle"):  # rl_zoo3 pickles its statistics
        load_agent(model)
    pol = load_agent(model, allow_pickle=True)
    assert pol.config["source"] == "rl_zoo3" and pol.env_kwargs["action_mode"] == "residual"
    assert pol.env_kwargs["controller"] == "inverse_dynamics"  # read back from the zoo's config
    assert pol.vecnorm is not None
    assert pol.env_id == "owmr_gym/Regulation-v2"
    ev = evaluate(
        model, "regulation", episodes=1, env_kwargs={"max_episode_steps": 20}, allow_pickle=True
    )
    assert ev.env_id == "owmr_gym/Regulation-v2"
    assert ev.env_kwargs["action_mode"] == "residual" and ev.episodes[0]["length"] == 20


def test_sac_smoke_through_the_same_evaluation(tmp_path):
    hp = tmp_path / "tiny_sac.yml"
    hp.write_text(
        "owmr_gym/Tracking-v2:\n  n_timesteps: 300\n  policy: 'MlpPolicy'\n"
        "  env_kwargs: {action_mode: residual, max_episode_steps: 100}\n"
        "  normalize: true\n  learning_starts: 100\n  batch_size: 32\n"
        "  policy_kwargs: 'dict(net_arch=[16, 16], activation_fn=nn.Tanh)'\n"
    )
    res = train(
        "tracking",
        "sac",
        seed=0,
        out=tmp_path / "sac",
        hyperparams=hp,
        eval_freq=150,
        eval_episodes=1,
        progress_bar=False,
    )
    pol = load_agent(res.out)  # the pickled policy_kwargs rebuilt from the run's config
    assert pol.config["algo"] == "sac" and type(pol.model).__name__ == "SAC"
    import torch.nn as nn

    assert pol.model.policy_kwargs["activation_fn"] is nn.Tanh
    assert any(isinstance(m, nn.Tanh) for m in pol.model.policy.actor.modules())
    ev = evaluate(res.out, "tracking", episodes=1, env_kwargs={"max_episode_steps": 30})
    assert ev.env_kwargs["action_mode"] == "residual" and ev.episodes[0]["length"] == 30


def test_publish_rejects_bad_runs_with_clear_errors(tmp_path):
    from agents.publish import publish

    with pytest.raises(ValueError, match="does not exist: not a training run"):
        publish(tmp_path, "regulation", "x", which="best")
    (tmp_path / "config.json").write_text("{bad")
    with pytest.raises(ValueError, match="is not valid JSON"):
        publish(tmp_path, "regulation", "x", which="final")
    (tmp_path / "config.json").write_text('{"task": "tracking"}')
    with pytest.raises(ValueError, match="trained for 'tracking', not 'regulation'"):
        publish(tmp_path, "regulation", "x", which="final")
    (tmp_path / "config.json").write_text('{"task": "regulation"}')
    (tmp_path / "model.zip").write_bytes(b"")  # no VecNormalize statistics beside it
    with pytest.raises(ValueError, match="no 'final' model with VecNormalize statistics"):
        publish(tmp_path, "regulation", "x", which="final")
    with pytest.raises(ValueError, match="no model with its VecNormalize statistics"):
        publish(tmp_path, "regulation", "x", which="select")


@pytest.mark.parametrize("mode", ["torque", "wrench"])
def test_yaml_residual_settings_do_not_leak_into_other_modes(mode):
    """ppo.yml's residual entries name a controller; overriding the action mode must drop
    them (the env rejects controller= outside residual mode); a user's own is kept, and
    rejected with the env's reason."""
    from agents.train import make_config
    from owmr_gym.envs.config import RESIDUAL_ONLY

    cfg = make_config("regulation", "ppo", action_mode=mode, timesteps=64)
    assert cfg["env_kwargs"]["action_mode"] == mode
    assert not set(cfg["env_kwargs"]) & set(RESIDUAL_ONLY)
    res = make_config("regulation", "ppo", action_mode="residual", timesteps=64)
    assert (
        res["env_kwargs"]["controller"]
        == load_hyperparams("ppo", res["env_id"])["env_kwargs"]["controller"]
    )
    with pytest.raises(ValueError, match="applies to action_mode='residual' only"):
        make_config("regulation", "ppo", mode, 64, env_kwargs={"controller": "pdplus"})


def test_default_evaluation_waits_for_a_ppo_rollout():
    """The default periodic evaluation and checkpoint never come before PPO's first update
    (n_steps x n_envs env steps): earlier ones would all score the initial policy."""
    from agents.train import make_config

    cfg = make_config("regulation", "ppo", timesteps=4096)
    rollout = cfg["hyperparams"]["n_steps"] * cfg["n_envs"]
    assert cfg["eval_freq"] >= rollout and cfg["checkpoint_freq"] >= rollout
    big = make_config("regulation", "ppo", timesteps=100 * rollout)
    assert big["eval_freq"] == 10 * rollout  # a tenth of a long budget
    own = make_config("regulation", "ppo", timesteps=4096, eval_freq=64, checkpoint_freq=32)
    assert (own["eval_freq"], own["checkpoint_freq"]) == (64, 32)  # explicit values kept


def test_env_kwargs_items_parse_as_yaml_values():
    """--env-kwargs of owmr train and owmr sweep (one parser): KEY:VALUE, values as YAML."""
    from agents.train_cli import parse_env_kwargs
    from owmr_gym.cli import UsageError

    got = parse_env_kwargs(["torque_limit:[1.0, 0.5]", "observe_force:true", "dt:0.01"])
    assert got == {"torque_limit": [1.0, 0.5], "observe_force": True, "dt": 0.01}
    assert parse_env_kwargs(None) == {}
    for bad in ("torque_limit", ":1", "x:[1, 2"):
        with pytest.raises(UsageError, match="--env-kwargs"):
            parse_env_kwargs([bad])


def test_a_budget_off_the_ppo_rollout_grid_is_said():
    from agents.train import make_config

    cfg = make_config("regulation", "ppo", timesteps=4096)
    rollout = cfg["hyperparams"]["n_steps"] * cfg["n_envs"]
    with pytest.warns(UserWarning, match=f"trains {rollout} steps"):
        make_config("regulation", "ppo", timesteps=rollout // 2)


def test_an_agent_is_scored_with_its_whole_interface(tmp_path):
    """A null-space residual agent that observes f_cs is evaluated in exactly that
    interface (residual_space, residual_scale, observe_force kept from its config) while
    the physics keywords are the evaluation's."""
    kw = {"residual_space": "null", "residual_scale": 0.3, "observe_force": True}
    res = _train("tracking", tmp_path, out="null", env_kwargs=kw)
    ev = evaluate(res.out, "tracking", episodes=1, seed=5, env_kwargs={"max_episode_steps": 20})
    for k, v in kw.items():
        assert ev.env_kwargs[k] == v, k
    assert ev.env_kwargs["action_mode"] == "residual"
    assert ev.episodes[0]["length"] == 20
    with pytest.raises(ValueError, match=r"residual_space='full' but policy .* needs residual_sp"):
        evaluate(res.out, "tracking", episodes=1, env_kwargs={"residual_space": "full"})
