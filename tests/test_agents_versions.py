"""Env versions: the latest by default, --env-id to choose, the recorded id of a model, and
hyperparameter files keyed by every registered id (read as rl_zoo3 reads them)."""

from __future__ import annotations

import json

import pytest

from agents.cli import main
from agents.compare import compare
from agents.evaluate import evaluate
from agents.policies import ENV_IDS, PRETRAINED_DIR, env_ids, task_of
from agents.train import HYPERPARAMS_DIR, make_config
from owmr_gym.envs._registration import LATEST

SHORT = {"max_episode_steps": 10}


def test_defaults_are_the_latest_registered_versions():
    assert (
        ENV_IDS
        == LATEST
        == {
            "regulation": "owmr_gym/Regulation-v2",
            "tracking": "owmr_gym/Tracking-v2",
        }
    )
    assert env_ids("regulation") == (
        "owmr_gym/Regulation-v0",
        "owmr_gym/Regulation-v1",
        "owmr_gym/Regulation-v2",
        "owmr_gym/RegulationField-v0",
    )
    assert task_of("owmr_gym/Tracking-v0") == "tracking"
    with pytest.raises(ValueError, match="unknown env id 'Pendulum-v1'; registered: owmr_gym/"):
        task_of("Pendulum-v1")
    assert evaluate("pd-plus", "regulation", 1, env_kwargs=SHORT).env_id == LATEST["regulation"]
    v0 = evaluate("pd-plus", "regulation", 1, env_kwargs=SHORT, env_id="owmr_gym/Regulation-v0")
    assert v0.env_id == "owmr_gym/Regulation-v0"
    with pytest.raises(ValueError, match="is not a regulation env"):
        evaluate("pd-plus", "regulation", 1, env_id="owmr_gym/Tracking-v1")


#: rl_zoo3's own reader, run in a subprocess: importing rl_zoo3 patches gymnasium's
#: TimeLimit for the whole process (its gym_patches), which would leak into other tests
ZOO_READER = """
import json, sys
from types import SimpleNamespace
from rl_zoo3.exp_manager import ExperimentManager
from rl_zoo3.utils import EnvironmentName
out = {}
for env_id in sys.argv[3:]:
    mgr = SimpleNamespace(
        config=sys.argv[1], env_name=EnvironmentName(env_id), algo=sys.argv[2],
        _is_atari=False, storage=None, study_name=None, trial_id=None,
        custom_hyperparams=None, env_kwargs={}, _eval_env_kwargs_args=None,
    )
    out[env_id] = ExperimentManager.read_hyperparameters(mgr)[0]
print("ZOO " + json.dumps(out))
"""


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_rl_zoo3_finds_hyperparameters_for_every_registered_id(algo):
    """rl_zoo3's own ExperimentManager.read_hyperparameters on agents/hyperparams/ALGO.yml."""
    import importlib.util
    import subprocess
    import sys

    if importlib.util.find_spec("rl_zoo3") is None:
        pytest.skip("rl_zoo3 is not installed")
    ids = env_ids("regulation") + env_ids("tracking")
    assert set(LATEST.values()) < set(ids)
    conf = str(HYPERPARAMS_DIR / f"{algo}.yml")
    r = subprocess.run(
        [sys.executable, "-c", ZOO_READER, conf, algo, *ids], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr[-2000:]
    found = json.loads(r.stdout.split("ZOO ", 1)[1])
    assert sorted(found) == sorted(ids)
    for env_id, hp in found.items():
        assert hp["env_kwargs"]["action_mode"] == "residual", env_id
        cfg = make_config(task_of(env_id), algo, env_id=env_id)
        assert cfg["env_id"] == env_id and cfg["hyperparams"] == hp


def test_make_config_records_the_env_and_rejects_another_tasks_id():
    cfg = make_config("tracking", "ppo")
    assert cfg["env_id"] == LATEST["tracking"] and cfg["env_kwargs"]["action_mode"] == "residual"
    assert make_config("tracking", env_id="owmr_gym/Tracking-v0")["env_id"].endswith("-v0")
    with pytest.raises(ValueError, match="is not a tracking env"):
        make_config("tracking", env_id="owmr_gym/Regulation-v1")


def test_a_model_is_scored_on_its_recorded_env_unless_told(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    d = PRETRAINED_DIR / "tracking" / "ppo"
    recorded = json.loads((d / "config.json").read_text())["env_id"]
    other = "owmr_gym/Tracking-v1" if recorded != "owmr_gym/Tracking-v1" else LATEST["tracking"]
    assert main(["evaluate", "--task", "tracking", "--policy", str(d), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["env_id"] == recorded
    rc = main(["evaluate", "--task", "tracking", "--policy", "ppo", "--env-id", other])
    assert rc == 0 and f"on {other}" in capsys.readouterr().out
    assert main(["evaluate", "--task", "regulation", "--policy", str(d)]) == 2
    assert f"trained for {recorded}, not for regulation" in capsys.readouterr().err


def test_compare_runs_every_policy_on_one_env(tmp_path):
    """compare runs every policy on one env: the task's latest version unless told; an
    agent trained on another env is labelled with it."""
    pytest.importorskip("stable_baselines3")
    agent = PRETRAINED_DIR / "regulation" / "sac"
    trained = json.loads((agent / "config.json").read_text())["env_id"]
    kw = dict(seeds=1, lambdas=(), env_kwargs=SHORT, plots=False, log=None)
    none = compare("regulation", agents=[], **kw)
    assert none.env_id == LATEST["regulation"]  # no agents: the latest version
    theirs = compare("regulation", agents=[agent], **kw)
    assert theirs.env_id == LATEST["regulation"]  # agents do not move it
    assert {r.env_id for r in theirs.results.values()} == {LATEST["regulation"]}
    if trained != LATEST["regulation"]:
        assert theirs.rows[-1].name.endswith(f"trained on {trained.split('/')[-1]})")
    told = compare("regulation", agents=[agent], env_id="owmr_gym/Regulation-v1", out=tmp_path,
                   **kw)  # fmt: skip
    assert {r.env_id for r in told.results.values()} == {"owmr_gym/Regulation-v1"}
    js = json.loads((tmp_path / "results.json").read_text())
    assert js["env_id"] == "owmr_gym/Regulation-v1"
    assert "owmr_gym/Regulation-v1" in (tmp_path / "results.md").read_text()


def test_field_ids_belong_to_their_task():
    """owmr evaluate / compare / train accept the field-conditions envs (--env-id)."""
    from agents.policies import env_ids, task_of
    from owmr_gym.tasks import TASKS

    for name, spec in TASKS.items():
        assert spec.field_env_id in env_ids(name)
        assert task_of(spec.field_env_id) == name
