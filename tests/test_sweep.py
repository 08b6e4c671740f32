"""owmr sweep on a real local Ray: tiny trials, a failing trial, resume after an interruption,
compare --ray equal to the serial run, the hyperparameter search, bad input.

Budgets are tiny (1024 steps, 2 envs, 40-step episodes, 1 evaluation episode) and Ray gets
at most 2 CPUs: the machine is shared.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("ray")
pytest.importorskip("stable_baselines3")

from agents.cli import main
from agents.compare import compare
from agents.policies import MODEL_FILE, load_agent
from agents.runs import STATS_FILE
from agents.sweep import MANIFEST, TRIAL_FILE, make_grid, search, sweep
from agents.train import load_hyperparams, train

TINY = """
owmr_gym/Regulation-v2: &tiny
  n_envs: 2
  n_timesteps: 512
  policy: 'MlpPolicy'
  env_kwargs:
    action_mode: torque
    max_episode_steps: 40
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 128
  batch_size: 128
  n_epochs: 1
  policy_kwargs: "dict(net_arch=[8])"
owmr_gym/Tracking-v2: *tiny
"""
GRID = {"timesteps": 512, "eval_freq": 256, "eval_episodes": 1}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("hp")
    (d / "tiny.yml").write_text(TINY)
    (d / "broken.yml").write_text(TINY.replace("n_envs: 2", "n_envs: 0"))
    return d


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray of 2 CPUs for the in-process tests (each sweep / compare uses it)."""
    from agents._ray import ray_session

    with ray_session(num_cpus=2) as ray:
        yield ray


@pytest.fixture(scope="module")
def swept(files, tmp_path_factory, local_ray):
    """2 good + 2 failing trials (n_envs: 0 in the second YAML) on a local Ray of 2 CPUs."""
    out = tmp_path_factory.mktemp("sweep") / "s"
    grid = make_grid(
        "regulation", "ppo", None, 2, hyperparams=[files / "tiny.yml", files / "broken.yml"],
        **GRID,
    )  # fmt: skip
    lines: list[str] = []
    res = sweep(grid, out, num_cpus=2, log=lines.append)
    return grid, out, res, lines


def test_sweep_runs_trials_records_failures(swept, files, tmp_path):
    _, out, res, lines = swept
    good = ["regulation_ppo_torque_s0_tiny", "regulation_ppo_torque_s1_tiny"]
    bad = ["regulation_ppo_torque_s0_broken", "regulation_ppo_torque_s1_broken"]
    assert sorted(res.done) == good and sorted(res.failed) == bad and not res.pending
    for tid in bad:
        assert "n_envs must be a positive integer" in res.failed[tid]
        assert f"failed {tid}: ValueError: n_envs must be" in "\n".join(lines)
    assert any("2 done, 0 running, 2 failed, 0 pending (of 4)" in s for s in lines), lines
    summary = json.loads((out / "summary.json").read_text())
    assert sorted(summary["done"]) == good and sorted(summary["failed"]) == bad
    # each run is an `owmr train` run directory: the same model as train() with those args
    for tid, seed in zip(good, (0, 1), strict=True):
        run = out / "runs" / tid
        cfg = json.loads((run / "config.json").read_text())
        assert (cfg["task"], cfg["algo"], cfg["seed"], cfg["timesteps"]) == (
            "regulation", "ppo", seed, 512,
        )  # fmt: skip
        assert cfg["env_kwargs"]["action_mode"] == "torque"
        assert (run / STATS_FILE).is_file() and (run / "evaluations.npz").is_file()
        assert load_agent(run).config["seed"] == seed
    ref = train(
        "regulation", "ppo", "torque", 512, 1, tmp_path / "direct", hyperparams=files / "tiny.yml",
        eval_freq=256, eval_episodes=1, progress_bar=False,
    )  # fmt: skip
    a = load_agent(ref.out).model.policy.state_dict()
    b = load_agent(out / "runs" / good[1]).model.policy.state_dict()
    for k in a:
        np.testing.assert_array_equal(a[k].numpy(), b[k].numpy(), err_msg=k)


def test_compare_ray_equals_serial(swept, local_ray):
    res = swept[2]
    kw = dict(lambdas=(0.0, 1e3), agents=res.runs, env_kwargs={"max_episode_steps": 60})
    ser = compare("regulation", 2, plots=False, log=None, **kw)
    par = compare("regulation", 2, plots=False, log=None, ray={"num_cpus": 2}, **kw)
    assert [r.name for r in ser.rows] == [r.name for r in par.rows]
    from agents.compare import REFERENCE_POLICIES

    # controllers (paper and tuned gains), the lambda sweep, two agents, their aggregate
    assert len(ser.rows) == len(REFERENCE_POLICIES) + 2 + 2 + 1
    for r, q in zip(ser.rows, par.rows, strict=True):
        assert r.mean == q.mean and r.ci95 == q.ci95, r.name
    for name, e in ser.results.items():
        assert e.episodes == par.results[name].episodes, name
        for t1, t2 in zip(e.traces, par.results[name].traces, strict=True):
            for k in t1:
                np.testing.assert_array_equal(t1[k], t2[k], err_msg=f"{name} {k}")


def test_resume_after_interruption(files, tmp_path, local_ray):
    """Ctrl-C (SIGINT) after the first of three one-at-a-time trials; resume trains only
    the trials that did not finish, and refuses the options of another grid."""
    out = tmp_path / "s"
    grid = make_grid("regulation", "ppo", None, 3, hyperparams=files / "tiny.yml", **GRID)
    first = out / "runs" / "regulation_ppo_torque_s0" / TRIAL_FILE

    def interrupt() -> None:  # as Ctrl-C in the terminal, once the first trial is done
        t0 = time.time()
        while not first.is_file() and time.time() - t0 < 150:
            time.sleep(0.1)
        os.kill(os.getpid(), signal.SIGINT)

    th = threading.Thread(target=interrupt, daemon=True)
    th.start()
    res = sweep(grid, out, cpus_per_trial=2, log=None)  # 2 CPUs per trial: one at a time
    th.join()
    assert "regulation_ppo_torque_s0" in res.done and res.pending, res
    model0 = out / "runs" / "regulation_ppo_torque_s0" / MODEL_FILE
    stamp = (model0.stat().st_mtime_ns, model0.read_bytes())
    assert main(["sweep", "--resume", str(out), "--task", "tracking"]) == 2
    assert main(["sweep", "--task", "regulation", "--out", str(out)]) == 2  # no silent mixing
    res2 = sweep(None, out, resume=True, log=None)
    assert sorted(res2.done) == [f"regulation_ppo_torque_s{i}" for i in range(3)]
    assert res2.skipped == res.done and not res2.failed
    assert (model0.stat().st_mtime_ns, model0.read_bytes()) == stamp  # not retrained
    assert sweep(None, out, resume=True, log=None).skipped == res2.done  # nothing left to run


def test_search_writes_best_zoo_entry(files, tmp_path, local_ray):
    entry = search(
        "regulation", "ppo", 2, tmp_path / "h", timesteps=512, hyperparams=files / "tiny.yml",
        eval_freq=256, eval_episodes=1, num_cpus=2, log=None,
    )  # fmt: skip
    f = tmp_path / "h" / "best_hyperparams.yml"
    loaded = load_hyperparams("ppo", "owmr_gym/Regulation-v2", f)
    assert loaded == entry
    assert loaded["policy_kwargs"] == "dict(net_arch=[8])" and loaded["n_envs"] == 2
    rec = json.loads((tmp_path / "h" / "search.json").read_text())
    assert len(rec["trials"]) == 2 and rec["score"] == max(t["best"] for t in rec["trials"])
    assert {k: loaded[k] for k in rec["best"]} == rec["best"]
    assert 1e-5 <= loaded["learning_rate"] <= 1e-3 and loaded["n_steps"] in (128, 256, 512, 1024)


def test_ray_imported_only_by_the_commands_that_use_it():
    code = (
        "import sys, agents.cli, agents.sweep, agents.compare; agents.cli.build_parser(); "
        "assert 'ray' not in sys.modules, 'ray imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).parents[1])


def test_compare_cli_ray_flags():
    from agents.cli import build_parser

    a = build_parser().parse_args(["compare", "--task", "regulation", "--ray", "--num-cpus", "2"])
    assert (a.ray, a.num_cpus, a.address) == (True, 2, None)
    assert build_parser().parse_args(["compare", "--task", "regulation"]).ray is False


def _closed_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_bad_input(swept, files, tmp_path, capsys):
    _, out, _, _ = swept
    hp = str(files / "tiny.yml")
    with pytest.raises(ValueError, match="unknown algorithm 'td3' in the grid; allowed: ppo"):
        make_grid("regulation", ["ppo", "td3"])
    with pytest.raises(ValueError, match="unknown task 'parking' in the grid"):
        make_grid(["regulation", "parking"])
    with pytest.raises(ValueError, match="unknown action mode 'force'"):
        make_grid("regulation", "ppo", "force")
    with pytest.raises(ValueError, match="zero trials"):
        make_grid("regulation", "ppo", None, 0)
    with pytest.raises(ValueError, match="zero trials"):
        make_grid("regulation", [])
    port = _closed_port()
    grid = make_grid("regulation", "ppo", None, 1, hyperparams=hp, **GRID)
    with pytest.raises(ValueError, match=f"cannot reach a Ray cluster at '127.0.0.1:{port}'"):
        sweep(grid, tmp_path / "a", address=f"127.0.0.1:{port}", log=None)
    assert main(["sweep", "--task", "regulation", "--address", f"127.0.0.1:{port}",
                 "--out", str(tmp_path / "b")]) == 2  # fmt: skip
    assert "cannot reach a Ray cluster" in capsys.readouterr().err
    # a directory of another sweep: neither resumed with other options nor overwritten
    with pytest.raises(ValueError, match="holds another sweep"):
        sweep(grid, out, resume=True, log=None)
    with pytest.raises(ValueError, match="holds another sweep"):
        sweep(grid, out, log=None)
    with pytest.raises(ValueError, match="not a sweep directory"):
        sweep(None, tmp_path, resume=True, log=None)
    m = json.loads((out / MANIFEST).read_text())
    assert len(m["trials"]) == 4 and m["grid_hash"] == swept[0].hash
    assert main(["sweep", "--task", "regulation", "--algo", "a2c", "--out", str(tmp_path)]) == 2
    assert "unknown algorithm 'a2c'" in capsys.readouterr().err
    assert main(["sweep", "--task", "regulation", "--seeds", "0"]) == 2
    assert "zero trials" in capsys.readouterr().err
    assert main(["sweep", "--search", "--task", "regulation", "--algo", "ppo"]) == 2
    assert "--search needs --timesteps" in capsys.readouterr().err
    with pytest.raises(ValueError, match="JSON values"):
        make_grid("regulation", env_kwargs={"params": object()})


def test_a_field_grid_trains_on_the_field_envs(files, tmp_path):
    """--field: the trials train on each task's field env (TaskSpec.field_env_id), have
    their own ids, and a grid without it keeps the manifest (hence the hash) it had."""
    from dataclasses import asdict

    from agents.sweep import Grid, _train_trial
    from owmr_gym.tasks import TASKS

    (files / "field.yml").write_text(
        TINY + "owmr_gym/RegulationField-v0: *tiny\nowmr_gym/TrackingField-v0: *tiny\n"
    )
    ideal = make_grid("regulation", "ppo", None, 1, hyperparams=files / "field.yml", **GRID)
    field = make_grid("regulation", "ppo", None, 1, hyperparams=files / "field.yml", field=True,
                      **GRID)  # fmt: skip
    assert "field" not in ideal.to_json() and Grid.from_json(ideal.to_json()) == ideal
    old = {k: v for k, v in asdict(ideal).items() if k != "field"}  # a manifest of before
    assert Grid.from_json({**old, "hyperparams_sha256": [None]}).hash == ideal.hash
    assert field.hash != ideal.hash and Grid.from_json(field.to_json()) == field
    (t,) = field.trials()
    assert t.id == "regulation-field_ppo_torque_s0" and ideal.trials()[0].id != t.id
    _, how = _train_trial(asdict(t), field.to_json(), tmp_path / t.id)
    assert how == "trained"
    cfg = json.loads((tmp_path / t.id / "config.json").read_text())
    assert cfg["env_id"] == TASKS["regulation"].field_env_id == "owmr_gym/RegulationField-v0"
    with pytest.raises(ValueError, match="field must be True or False"):
        make_grid("regulation", "ppo", None, 1, hyperparams=files / "field.yml", field=1, **GRID)


def test_extend_a_finished_sweep_to_a_larger_budget(files, tmp_path, local_ray, capsys):
    """--resume DIR --timesteps N: every finished trial continues from its newest
    checkpoint (its first evaluations are kept, not retrained), the manifest records the
    budget history, a second run has nothing to do, and a smaller budget is refused."""
    out = tmp_path / "s"
    grid = make_grid("regulation", "ppo", None, 1, hyperparams=files / "tiny.yml", **GRID)
    sweep(grid, out, num_cpus=2, log=None)
    run = out / "runs" / "regulation_ppo_torque_s0"
    before = np.load(run / "evaluations.npz")
    t_before, r_before = before["timesteps"].copy(), before["results"].copy()
    lines: list[str] = []
    res = sweep(None, out, resume=True, timesteps=1024, log=lines.append)
    assert res.done == ["regulation_ppo_torque_s0"] and not res.skipped and not res.failed
    assert "sweep: budget extended from 512 to 1024 steps per trial" in lines
    st = json.loads((run / TRIAL_FILE).read_text())
    assert st["result"]["how"] == "extended" and st["result"]["num_timesteps"] >= 1024
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["timesteps"] == 1024 and cfg["resumed_at"] == [512]
    after = np.load(run / "evaluations.npz")
    n = len(t_before)
    np.testing.assert_array_equal(after["timesteps"][:n], t_before)  # the curve goes on
    np.testing.assert_array_equal(after["results"][:n], r_before)
    assert after["timesteps"][-1] >= 1024 > t_before[-1]
    m = json.loads((out / MANIFEST).read_text())
    assert [b["timesteps"] for b in m["budgets"]] == [512, 1024]
    assert m["grid"]["timesteps"] == 1024 and m["grid_hash"] == m["budgets"][-1]["grid_hash"]
    assert m["budgets"][0]["grid_hash"] == grid.hash != m["grid_hash"]
    again = sweep(None, out, resume=True, timesteps=1024, log=None)  # the same budget: done
    assert again.skipped == ["regulation_ppo_torque_s0"]
    with pytest.raises(ValueError, match=r"does not extend .* budget is 1024 steps"):
        sweep(None, out, resume=True, timesteps=768, log=None)
    with pytest.raises(ValueError, match="timesteps must be a positive integer"):
        sweep(None, out, resume=True, timesteps=2.5e3, log=None)
    with pytest.raises(ValueError, match="needs resume=True"):
        sweep(grid, tmp_path / "new", timesteps=2048, log=None)
    assert json.loads((out / MANIFEST).read_text()) == m  # refused extensions wrote nothing
    # a run without a complete checkpoint fails by name; it is never retrained from scratch
    for f in (run / "checkpoints").iterdir():
        f.unlink()
    model = (run / MODEL_FILE).read_bytes()
    assert main(["sweep", "--resume", str(out), "--timesteps", "1536"]) == 1
    assert "cannot extend regulation_ppo_torque_s0 to 1536 steps" in capsys.readouterr().out
    assert (run / MODEL_FILE).read_bytes() == model
