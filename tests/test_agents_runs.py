"""Run directories: checkpoints scored with their own statistics and config, SIGINT and
--resume, existing and non-writable --out. Tiny budgets (a few hundred steps)."""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.callbacks import BaseCallback

from agents import runs as runs_mod
from agents.cli import main
from agents.evaluate import evaluate
from agents.policies import PRETRAINED_DIR, AgentPolicy, load_agent
from agents.runs import checkpoint, checkpoints
from agents.train import make_config, train_run
from agents.vecnorm import load_stats

TINY = """
owmr_gym/Regulation-v2:
  n_envs: 2
  n_timesteps: 1024
  policy: 'MlpPolicy'
  env_kwargs: {action_mode: residual, max_episode_steps: 100}
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 128
  batch_size: 64
  n_epochs: 2
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=[16, 16])"
"""
SHORT = {"max_episode_steps": 30}
STOP_AT = 300  #: the interrupt arrives once this many env steps are done


class _SigintAt(BaseCallback):
    """Sends this process a real SIGINT once ``num_timesteps >= at`` (once)."""

    def __init__(self, at: int) -> None:
        super().__init__()
        self.at, self.sent = at, False

    def _on_step(self) -> bool:
        if not self.sent and self.num_timesteps >= self.at:
            self.sent = True
            os.kill(os.getpid(), signal.SIGINT)
        return True


def _config(tmp, **kw):
    hp = tmp / "tiny.yml"
    hp.write_text(TINY)
    kw.setdefault("eval_freq", 256)
    kw.setdefault("checkpoint_freq", 256)
    return make_config("regulation", "ppo", hyperparams=hp, eval_episodes=1, **kw)


@pytest.fixture(scope="module")
def interrupted(tmp_path_factory):
    """A run stopped by SIGINT after STOP_AT steps, and a copy of it resumed to the end."""
    tmp = tmp_path_factory.mktemp("runs")
    notices: list[str] = []
    out = tmp / "run"
    before = signal.getsignal(signal.SIGINT)  # (SIG_IGN in a job started in the background)
    res = train_run(
        _config(tmp), out, progress_bar=False, log=notices.append, callbacks=[_SigintAt(STOP_AT)]
    )
    snapshot = tmp / "snapshot"  # the interrupted run as it was left
    shutil.copytree(out, snapshot)
    resumed = train_run(None, out, resume=True, progress_bar=False, log=notices.append)
    return {"res": res, "notices": notices, "snapshot": snapshot, "resumed": resumed,
            "handler_before": before}  # fmt: skip


def test_sigint_saves_a_checkpoint_and_says_how_to_resume(interrupted):
    res, snap = interrupted["res"], interrupted["snapshot"]
    # the run's own handler is gone again: SIGINT is handled as before the run
    assert res.interrupted and signal.getsignal(signal.SIGINT) is interrupted["handler_before"]
    n = res.config["num_timesteps"]
    assert STOP_AT <= n < STOP_AT + 8  # stopped at the next env step (2 envs)
    (notice,) = interrupted["notices"][:1]
    assert "\n" not in notice and f"interrupted at {n} of 1024 steps" in notice
    assert f"rl_model_{n}_steps.zip" in notice and "owmr train --resume " in notice
    cfg = json.loads((snap / "config.json").read_text())
    assert cfg["status"] == "interrupted" and cfg["num_timesteps"] == n
    assert not (snap / "model.zip").exists()  # no final model: the checkpoint is the result
    ck = checkpoint(snap, n)
    for f in (ck.model, ck.stats, ck.config):
        assert f.is_file(), f
    assert [c.steps for c in checkpoints(snap)] == [256, n]


def test_an_interrupted_checkpoint_is_scored_with_its_own_interface_and_statistics(interrupted):
    """Earlier versions scored it in torque mode without normalisation (no root config)."""
    snap = interrupted["snapshot"]
    n = interrupted["res"].config["num_timesteps"]
    with pytest.raises(FileNotFoundError, match=f"no final model.zip .*rl_model_{n}_steps.zip"):
        load_agent(snap)  # the run directory itself: points to its checkpoints
    ck = checkpoint(snap, 256)
    pol = load_agent(ck.model)
    assert pol.env_kwargs["action_mode"] == "residual" and pol.env_id == "owmr_gym/Regulation-v2"
    assert pol.vecnorm.to_json() == load_stats(ck.stats).to_json()
    ev = evaluate(ck.model, "regulation", 1, seed=4, env_kwargs=SHORT)
    assert ev.env_kwargs["action_mode"] == "residual"


def test_a_checkpoint_never_borrows_the_final_statistics(interrupted):
    run = interrupted["resumed"].out
    ck = checkpoint(run, 256)
    final, own = load_stats(run / "vecnormalize.json"), load_stats(ck.stats)
    assert final.obs_rms.count > own.obs_rms.count  # they differ: the choice matters
    ours = evaluate(ck.model, "regulation", 1, seed=4, env_kwargs=SHORT)
    model = load_agent(ck.model).model
    cfg = json.loads(ck.config.read_text())
    right = evaluate(AgentPolicy(model, own, cfg, "x"), "regulation", 1, seed=4, env_kwargs=SHORT)
    wrong = evaluate(AgentPolicy(model, final, cfg, "x"), "regulation", 1, seed=4, env_kwargs=SHORT)
    assert ours.episodes == right.episodes != wrong.episodes


def test_resume_continues_steps_statistics_and_checkpoints(interrupted):
    res, resumed = interrupted["res"], interrupted["resumed"]
    n = res.config["num_timesteps"]
    cfg = resumed.config
    assert not resumed.interrupted and cfg["status"] == "finished"
    assert cfg["resumed_at"] == [n] and cfg["num_timesteps"] >= 1024
    steps = [c.steps for c in checkpoints(resumed.out)]
    assert steps[:2] == [256, n] and {512, 768} <= set(steps) and steps[-1] >= 1024
    # the statistics went on from the checkpoint's: count = before + 2 reset obs + steps since
    c_n = load_stats(checkpoint(resumed.out, n).stats).obs_rms.count
    c_512 = load_stats(checkpoint(resumed.out, 512).stats).obs_rms.count
    assert c_512 == pytest.approx(c_n + 2 + (512 - n), abs=1e-9)
    assert json.loads(checkpoint(resumed.out, 512).config.read_text())["num_timesteps"] == 512
    assert (resumed.out / "model.zip").is_file() and (resumed.out / "vecnormalize.json").is_file()
    # a finished run does not resume without a larger budget
    with pytest.raises(ValueError, match="pass a larger --timesteps"):
        train_run(None, resumed.out, resume=True, progress_bar=False)


def test_resume_refuses_another_configuration_and_the_cli_says_what_to_drop(
    interrupted, tmp_path, capsys
):
    snap = interrupted["snapshot"]
    other = _config(tmp_path, seed=3)
    with pytest.raises(ValueError, match="seed differ"):
        train_run(other, snap, resume=True, progress_bar=False)
    assert main(["train", "--resume", str(snap), "--algo", "sac"]) == 2
    assert "drop --algo" in capsys.readouterr().err
    with pytest.raises(ValueError, match=r"no config\.json"):
        train_run(None, tmp_path / "nothing", resume=True)


def test_an_existing_run_is_refused_unless_resume_or_overwrite(interrupted, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(interrupted["snapshot"], run)
    before = (run / "config.json").read_bytes()
    with pytest.raises(ValueError, match="already holds a training run: pass --resume"):
        train_run(_config(tmp_path), run, progress_bar=False)
    rc = main(["train", "--task", "regulation", "--out", str(run), "--timesteps", "64"])
    assert rc == 2 and "--overwrite" in capsys.readouterr().err
    assert (run / "config.json").read_bytes() == before  # untouched
    (run / "notes.txt").write_text("mine")
    res = train_run(
        _config(tmp_path, timesteps=128, checkpoint_freq=128),
        run,
        overwrite=True,
        progress_bar=False,
    )
    assert res.config["num_timesteps"] == 256  # one rollout of 2 x 128
    assert [c.steps for c in checkpoints(run)] == [128, 256]  # none of the old run's left
    assert (run / "notes.txt").read_text() == "mine"  # only the run's own entries are replaced


def test_unwritable_out_is_an_error_before_any_work(tmp_path, monkeypatch, capsys):
    import agents.compare
    import agents.train_cli

    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(ValueError, match="is a file, not a directory"):
        runs_mod.check_writable(blocker / "out")

    def no_work(*a, **k):
        raise AssertionError("work started before the output directory was checked")

    def denied(*a, **k):
        raise PermissionError(errno.EACCES, "Permission denied")

    monkeypatch.setattr(agents.train_cli, "make_config", no_work)
    monkeypatch.setattr(agents.compare, "evaluate", no_work)
    import owmr_gym.checks

    monkeypatch.setattr(owmr_gym.checks.tempfile, "mkstemp", denied)  # a read-only directory
    out = tmp_path / "ro" / "run"
    assert main(["train", "--task", "regulation", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "not writable" in err and "Permission denied" in err and "\n" not in err.strip()
    assert main(["compare", "--task", "tracking", "--seeds", "1", "--out", str(out)]) == 2
    assert "not writable" in capsys.readouterr().err
    assert main(["reproduce", "--out", str(out)]) == 2
    assert "not writable" in capsys.readouterr().err
    assert not out.exists() and not (tmp_path / "ro").exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only directories")
def test_read_only_directory(tmp_path):
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o500)
    try:
        with pytest.raises(ValueError, match="not writable"):
            runs_mod.check_writable(d / "run")
    finally:
        d.chmod(0o700)


def test_checkpoint_without_its_statistics_or_any_config_is_refused(interrupted, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(interrupted["snapshot"], run)
    ck = checkpoint(run, 256)
    ck.stats.unlink()
    with pytest.raises(ValueError, match="statistics are missing: refusing"):
        load_agent(ck.model)
    with pytest.raises(ValueError, match="statistics are missing"):
        evaluate(ck.model, "regulation", 1, env_kwargs=SHORT)
    ck.config.unlink()
    (run / "config.json").unlink()
    with pytest.raises(ValueError, match="has no config"):
        load_agent(ck.model)


def test_legacy_checkpoint_uses_its_own_pickle_only_with_allow_pickle(interrupted, tmp_path):
    """The layout of earlier versions: rl_model_vecnormalize_N_steps.pkl, the run's config."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from agents.evaluate import make_env

    run = tmp_path / "run"
    shutil.copytree(interrupted["snapshot"], run)
    ck = checkpoint(run, 256)
    own = load_stats(ck.stats)
    vn = VecNormalize(DummyVecEnv([lambda: make_env("regulation")]))
    own.apply_to(vn)
    vn.save(str(ck.legacy_stats))
    VecNormalize(DummyVecEnv([lambda: make_env("regulation")])).save(
        str(run / "vecnormalize.pkl")  # the run's final statistics: must not be borrowed
    )
    ck.stats.unlink()
    ck.config.unlink()
    with pytest.raises(ValueError, match="allow-pickle"):
        load_agent(ck.model)
    pol = load_agent(ck.model, allow_pickle=True)
    assert pol.vecnorm.to_json() == own.to_json() and pol.env_kwargs["action_mode"] == "residual"


def test_a_sac_config_beside_a_ppo_model_is_a_clear_error(tmp_path):
    d = tmp_path / "mixed"
    shutil.copytree(PRETRAINED_DIR / "regulation" / "ppo", d)
    cfg = json.loads((d / "config.json").read_text())
    (d / "config.json").write_text(json.dumps({**cfg, "algo": "sac"}))
    with pytest.raises(ValueError, match=r"is for SAC but .*model\.zip is a PPO model"):
        load_agent(d)


def test_sac_resumes_with_its_replay_buffer(tmp_path):
    hp = tmp_path / "sac.yml"
    hp.write_text(
        "owmr_gym/Tracking-v2:\n  n_timesteps: 200\n  policy: 'MlpPolicy'\n"
        "  env_kwargs: {action_mode: residual, max_episode_steps: 50}\n"
        "  normalize: true\n  learning_starts: 50\n  batch_size: 16\n  buffer_size: 1000\n"
        "  policy_kwargs: 'dict(net_arch=[8, 8])'\n"
    )
    cfg = make_config(
        "tracking", "sac", hyperparams=hp, eval_freq=1000, eval_episodes=1, checkpoint_freq=100
    )
    out = tmp_path / "sac"
    res = train_run(cfg, out, progress_bar=False, callbacks=[_SigintAt(120)], log=None)
    n = res.config["num_timesteps"]
    assert res.interrupted and n == 121
    ck = checkpoint(out, n)
    assert ck.replay.is_file() and not checkpoint(out, 100).replay.exists()  # newest only
    with np.load(ck.replay, allow_pickle=False) as z:
        saved = z["observations"].copy()
    # checkpoints are taken in the step callback, before SB3 stores that step's transition
    assert len(saved) == n - 1
    resumed = train_run(None, out, resume=True, progress_bar=False)
    assert resumed.config["num_timesteps"] == 200
    with np.load(checkpoint(out, 200).replay, allow_pickle=False) as z:
        np.testing.assert_array_equal(z["observations"][: n - 1], saved)  # the buffer went on
        assert len(z["observations"]) == (n - 1) + (200 - n - 1)


def test_publish_copies_a_models_own_files_and_records_their_checksums(
    interrupted, tmp_path, monkeypatch
):
    import agents.publish as publish_mod
    from agents import manifest

    root = tmp_path / "pretrained"
    for mod in (publish_mod, manifest):
        monkeypatch.setattr(mod, "PRETRAINED_DIR", root)
        monkeypatch.setattr(mod, "MANIFEST_FILE", root / "MANIFEST.json")
    run = interrupted["resumed"].out
    dst = publish_mod.publish(run, "regulation", "mine", which="best")
    assert sorted(f.name for f in dst.iterdir()) == [
        "config.json",
        "model.zip",
        "vecnormalize.json",
    ]
    assert (dst / "vecnormalize.json").read_bytes() == (run / "best/vecnormalize.json").read_bytes()
    (entry,) = json.loads((root / "MANIFEST.json").read_text())
    assert entry["path"] == "regulation/mine" and entry["env_id"] == "owmr_gym/Regulation-v2"
    assert entry["files"] == {f.name: manifest.sha256(f) for f in dst.iterdir()}
    assert load_agent(dst).env_id == "owmr_gym/Regulation-v2"  # verified against the manifest
    (dst / "config.json").write_text((dst / "config.json").read_text() + " ")
    with pytest.raises(ValueError, match="checksum mismatch"):
        load_agent(dst)
