"""TQC (sb3-contrib) as a third algorithm (issue 11): the algorithm table is the one list of
algorithms; `owmr train --algo tqc` trains, checkpoints and resumes with its replay buffer;
the safe loader loads the model without unpickling anything and predicts exactly as
sb3-contrib's own loader; `owmr evaluate` / compare score it, batched equal to serial; a
missing sb3-contrib is an error naming the rl extra; the TQC YAML files have every env id."""

from __future__ import annotations

import ast
import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("sb3_contrib")

from agents import algos
from agents.cli import build_parser, main
from agents.evaluate import evaluate
from agents.policies import load_agent
from agents.train import HYPERPARAMS_DIR, load_hyperparams, make_config, train_run

REPO = Path(__file__).resolve().parents[1]
NULL_IDS = (
    "owmr_gym/Regulation-v2",
    "owmr_gym/Tracking-v2",
    "owmr_gym/RegulationField-v0",
    "owmr_gym/TrackingField-v0",
)
#: a tiny TQC: non-default quantile critics (3 x 5, 1 dropped) and a pickled policy_kwargs
#: (the activation class), normalised observations, the null-space residual mode
TINY = """
owmr_gym/Tracking-v2: &tiny
  n_envs: 2
  n_timesteps: 300
  policy: 'MlpPolicy'
  env_kwargs:
    action_mode: residual
    controller: invdyn@tuned
    residual_space: 'null'
    observe_force: true
    max_episode_steps: 60
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  learning_starts: 100
  batch_size: 32
  buffer_size: 2000
  top_quantiles_to_drop_per_net: 1
  policy_kwargs: "dict(net_arch=[16, 16], activation_fn=nn.Tanh, n_quantiles=5, n_critics=3)"
owmr_gym/TrackingField-v0: *tiny
"""


def _tiny(tmp: Path) -> Path:
    f = tmp / "tiny_tqc.yml"
    f.write_text(TINY)
    return f


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A TQC run trained by `owmr train --algo tqc` (300 steps)."""
    tmp = tmp_path_factory.mktemp("tqc")
    out = tmp / "run"
    argv = ["train", "--task", "tracking", "--algo", "tqc", "--hyperparams", str(_tiny(tmp))]
    assert main([*argv, "--out", str(out), "--eval-episodes", "1", "--no-progress"]) == 0
    return out


# ---- the table -------------------------------------------------------------------------


def test_the_algorithm_table_is_the_one_source():
    from agents import modelfile, policies, sb3load, sweep, train

    names = tuple(algos.ALGOS)
    assert names == algos.NAMES == ("ppo", "sac", "tqc", "ars")
    assert train.ALGOS == modelfile.ALGORITHMS == policies.AGENT_NAMES == names
    assert tuple(sb3load.SAFE_POLICIES) == names
    assert sweep.ALGOS == names
    sub = next(a for a in build_parser()._actions if a.dest == "command").choices
    algo_opt = next(a for a in sub["train"]._actions if a.dest == "algo")
    assert tuple(algo_opt.choices) == names
    assert "tqc" in sub["sweep"].format_help()
    assert "TQC" in sub["train"].format_help()
    for name, a in algos.ALGOS.items():  # every entry names importable classes
        assert a.name == name and a.label == name.upper()
        cls, pol = algos.algo_class(name), algos.policy_class(name)
        assert pol.__name__ == a.policy.split(":")[1]
        # the policy a saved model names: SB3's MlpPolicy; ARS's LinearPolicy (PairedARS
        # is sb3-contrib's ARS, so its models are ARS models)
        alias = "LinearPolicy" if a.search else "MlpPolicy"
        assert cls.policy_aliases[alias] is pol
        base = cls.__mro__[1] if a.search else cls
        assert base.__name__ == a.label
        assert a.off_policy == (name in ("sac", "tqc")) and a.search == (name == "ars")
    with pytest.raises(ValueError, match="unknown algo 'td3'; allowed: ppo, sac, tqc, ars"):
        make_config("tracking", "td3")


def _string_tuples(path: Path) -> list[tuple[int, list[str]]]:
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Tuple | ast.List | ast.Set):
            vals = [e.value for e in node.elts if isinstance(e, ast.Constant)]
            if {"ppo", "sac"} <= set(vals):
                out.append((node.lineno, vals))
    return out


#: modules of other work that still list the algorithms by hand (reported to the lead)
KNOWN_LISTS: set[str] = set()


def test_no_module_lists_the_algorithms_by_hand():
    found = {
        str(p.relative_to(REPO)): hits
        for p in sorted((REPO / "agents").rglob("*.py"))
        if p.name != "algos.py" and (hits := _string_tuples(p))
    }
    assert set(found) <= KNOWN_LISTS, found


def test_sb3_contrib_is_imported_only_when_tqc_is_used():
    code = (
        "import sys; import agents.train, agents.evaluate, agents.policies, agents.sweep; "
        "from agents.cli import build_parser; build_parser(); "
        "from agents.train import make_config; make_config('tracking', 'ppo'); "
        "print('IMPORTED' if 'sb3_contrib' in sys.modules else 'NOT')"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       cwd=REPO, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().endswith("NOT")


def test_a_missing_sb3_contrib_names_the_rl_extra(monkeypatch, tmp_path, capsys, run):
    monkeypatch.setitem(sys.modules, "sb3_contrib", None)  # `import sb3_contrib` now fails
    for mod in [m for m in sys.modules if m.startswith("sb3_contrib.")]:
        monkeypatch.delitem(sys.modules, mod)
    with pytest.raises(algos.MissingAlgorithm, match=r"TQC needs the sb3-contrib .* rl extra"):
        algos.algo_class("tqc")
    with pytest.raises(ImportError, match="owmr-gym\\[rl\\]"):
        make_config("tracking", "tqc", hyperparams=_tiny(tmp_path))
    with pytest.raises(ValueError, match="sb3-contrib"):  # also a ValueError: one CLI line
        load_agent(run)
    out = tmp_path / "never"
    argv = ["train", "--task", "tracking", "--algo", "tqc", "--out", str(out), "--no-progress"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "sb3-contrib" in err and "rl extra" in err
    assert not out.exists()
    assert main(["evaluate", "--task", "tracking", "--policy", str(run), "--episodes", "1"]) == 2
    assert "rl extra" in capsys.readouterr().err
    with pytest.raises(algos.MissingAlgorithm):  # a resume checks before it writes anything
        before = (run / "config.json").read_text()
        train_run(None, run, resume=True, timesteps=400, progress_bar=False)
    assert (run / "config.json").read_text() == before
    assert make_config("tracking", "sac")["algo"] == "sac"  # the others need no sb3-contrib


# ---- training, the safe loader, evaluation ---------------------------------------------


def test_owmr_train_tqc_writes_a_run(run):
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["algo"] == "tqc" and cfg["status"] == "finished" and cfg["num_timesteps"] == 300
    assert cfg["versions"]["sb3_contrib"] == __import__("sb3_contrib").__version__
    assert (run / "model.zip").is_file() and (run / "vecnormalize.json").is_file()
    ck = sorted((run / "checkpoints").glob("rl_model_replay_buffer_*_steps.npz"))
    assert [p.name for p in ck] == ["rl_model_replay_buffer_300_steps.npz"]  # newest only


def test_the_safe_loader_loads_tqc_without_unpickling_and_predicts_as_sb3_contrib(run, monkeypatch):
    import cloudpickle
    from sb3_contrib import TQC

    from agents.modelfile import zip_data

    pickled = sorted(k for k, v in zip_data(run / "model.zip").items()
                     if isinstance(v, dict) and ":serialized:" in v)  # fmt: skip
    # what TQC's file pickles beyond PPO's fields: the replay buffer class, train_freq,
    # the entropy target (np.float32) and here the policy keywords (the activation class)
    assert {"policy_kwargs", "target_entropy", "replay_buffer_class", "train_freq"} <= set(pickled)

    def refuse(*a, **k):
        raise AssertionError("the safe loader unpickled a field")

    with monkeypatch.context() as m:
        m.setattr(cloudpickle, "loads", refuse)
        pol = load_agent(run)
    ref = TQC.load(run / "model.zip", device="cpu")  # sb3-contrib's own (unpickling) loader
    model = pol.model
    assert type(model) is TQC and model.top_quantiles_to_drop_per_net == 1
    critic = model.policy.critic
    assert critic.n_quantiles == 5 and critic.n_critics == 3 and critic.quantiles_total == 15
    assert [net[-1].out_features for net in critic.q_networks] == [5, 5, 5]
    assert model.target_entropy == ref.target_entropy == -float(np.prod(model.action_space.shape))
    import torch.nn as nn

    assert any(isinstance(m, nn.Tanh) for m in model.policy.actor.modules())
    for (k, a), (k2, b) in zip(
        model.policy.state_dict().items(), ref.policy.state_dict().items(), strict=True
    ):
        assert k == k2 and bool((a == b).all()), k
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(64, *ref.observation_space.shape)).astype(np.float32)
    np.testing.assert_array_equal(
        model.predict(obs, deterministic=True)[0], ref.predict(obs, deterministic=True)[0]
    )
    for o in obs[:8]:  # one observation at a time, as the serial evaluation asks
        np.testing.assert_array_equal(
            model.predict(o[None], deterministic=True)[0],
            ref.predict(o[None], deterministic=True)[0],
        )
    assert np.any(model.predict(obs, deterministic=True)[0] != 0)


def test_a_tqc_model_with_another_policy_class_is_refused(run, tmp_path):
    import shutil
    import zipfile

    d = tmp_path / "custom"
    shutil.copytree(run, d, ignore=shutil.ignore_patterns("checkpoints", "best", "tb"))
    with zipfile.ZipFile(run / "model.zip") as z:
        members = {n: z.read(n) for n in z.namelist()}
    data = json.loads(members["data"])
    data["policy_class"]["__init__"] = "<function MyPolicy.__init__ at 0x0>"
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(d / "model.zip", "w") as z:
        for n, b in members.items():
            z.writestr(n, b)
    with pytest.raises(ValueError, match=r"uses policy .*MyPolicy, not sb3-contrib's .*TQCPolicy"):
        load_agent(d)


def _assert_same(a, b) -> None:
    assert len(a.episodes) == len(b.episodes)
    for x, y in zip(a.episodes, b.episodes, strict=True):
        assert x.keys() == y.keys()
        for k in x:
            assert type(x[k]) is type(y[k]), k
            assert x[k] == y[k] or (math.isnan(x[k]) and math.isnan(y[k])), (k, x[k], y[k])
    assert a.summary == b.summary
    for x, y in zip(a.traces, b.traces, strict=True):
        for k in x:
            np.testing.assert_array_equal(x[k], y[k], err_msg=k)


@pytest.mark.parametrize("env_id", ["owmr_gym/Tracking-v2", "owmr_gym/TrackingField-v0"])
def test_tqc_evaluation_batched_equals_serial(run, env_id):
    pol = load_agent(run)
    assert pol.batched and pol.exact_batch
    kw = {"env_kwargs": {"max_episode_steps": 40}, "env_id": env_id, "record": True}
    s = evaluate(pol, "tracking", 3, 7, batch=False, **kw)
    b = evaluate(pol, "tracking", 3, 7, batch=2 if "Field" in env_id else True, **kw)
    _assert_same(s, b)
    assert s.env_kwargs["residual_space"] == "null" and s.episodes[0]["length"] == 40


def test_owmr_evaluate_and_compare_score_a_tqc_run(run, tmp_path, capsys):
    argv = ["evaluate", "--task", "tracking", "--policy", str(run), "--episodes", "1", "--json"]
    assert main(argv) == 0
    ev = json.loads(capsys.readouterr().out)
    assert ev["policy"] == str(run) and ev["env_kwargs"]["residual_space"] == "null"
    from agents.compare import compare

    res = compare("tracking", seeds=1, lambdas=(), agents=[run], plots=False, log=None,
                  env_kwargs={"max_episode_steps": 30})  # fmt: skip
    agent = [r for r in res.rows if r.kind == "agent"]
    assert len(agent) == 1 and agent[0].name.startswith("TQC null-space residual")


class _SigintAt:
    """An SB3 callback that sends this process a real SIGINT once at ``at`` steps."""

    def __new__(cls, at: int):
        from stable_baselines3.common.callbacks import BaseCallback

        class Cb(BaseCallback):
            sent = False

            def _on_step(self) -> bool:
                if not self.sent and self.num_timesteps >= at:
                    self.sent = True
                    os.kill(os.getpid(), signal.SIGINT)
                return True

        return Cb()


def test_tqc_resumes_from_its_checkpoint_with_its_replay_buffer(tmp_path):
    from agents.runs import checkpoint

    cfg = make_config("tracking", "tqc", hyperparams=_tiny(tmp_path), eval_freq=1000,
                      eval_episodes=1, checkpoint_freq=100, n_envs=1)  # fmt: skip
    out = tmp_path / "tqc"
    res = train_run(cfg, out, progress_bar=False, callbacks=[_SigintAt(150)], log=None)
    n = res.config["num_timesteps"]
    assert res.interrupted and n == 151
    ck = checkpoint(out, n)
    assert ck.replay.is_file() and not checkpoint(out, 100).replay.exists()
    with np.load(ck.replay, allow_pickle=False) as z:
        saved = z["observations"].copy()
    assert len(saved) == n - 1
    from sb3_contrib import TQC

    updates = TQC.load(ck.model, device="cpu")._n_updates
    resumed = train_run(None, out, resume=True, progress_bar=False)
    assert resumed.config["num_timesteps"] == 300 and resumed.config["resumed_at"] == [n]
    assert resumed.config["status"] == "finished"
    final = TQC.load(out / "model.zip", device="cpu")
    assert final.num_timesteps == 300 and final._n_updates == updates + (300 - n)
    with np.load(checkpoint(out, 300).replay, allow_pickle=False) as z:
        np.testing.assert_array_equal(z["observations"][: n - 1], saved)  # the buffer went on
        assert len(z["observations"]) == (n - 1) + (300 - n - 1)
    assert load_agent(out).model.num_timesteps == 300


# ---- the YAML files --------------------------------------------------------------------


def _mirror(tqc: dict, sac: dict) -> None:
    """tqc is sac plus TQC's own keys (n_quantiles / n_critics in policy_kwargs)."""
    from agents.kwargs import parse_kwargs

    t = dict(tqc)
    assert t.pop("top_quantiles_to_drop_per_net") == 2
    pk_t, pk_s = parse_kwargs(t.pop("policy_kwargs")), parse_kwargs(sac["policy_kwargs"])
    assert {k: v for k, v in pk_t.items() if k not in ("n_quantiles", "n_critics")} == pk_s
    assert (pk_t["n_quantiles"], pk_t["n_critics"]) == (25, 2)
    assert t == {k: v for k, v in sac.items() if k != "policy_kwargs"}


@pytest.mark.parametrize(("name", "sac_name"), [("tqc_null", "sac_null"), ("tqc", "sac")])
def test_the_tqc_yaml_files_have_every_env_id_and_build_a_tqc(name, sac_name):
    import yaml
    from sb3_contrib import TQC

    from agents.policies import task_of
    from agents.train import _translate

    path = HYPERPARAMS_DIR / f"{name}.yml"
    ids = list(yaml.safe_load(path.read_text()))
    sac_path = HYPERPARAMS_DIR / f"{sac_name}.yml"
    if name == "tqc_null":
        assert tuple(ids) == NULL_IDS
    if sac_path.is_file():  # sac_null.yml: the lead's; its ids are the ones TQC mirrors
        sac = yaml.safe_load(sac_path.read_text())
        assert ids == list(sac)
        for env_id in ids:
            _mirror(load_hyperparams("tqc", env_id, path), sac[env_id])
    for env_id in ids:
        cfg = make_config(task_of(env_id), "tqc", env_id=env_id, hyperparams=path)
        assert cfg["env_id"] == env_id and cfg["hyperparams_file"] == str(path)
        if name == "tqc_null":
            assert cfg["env_kwargs"]["residual_space"] == "null"
            assert cfg["env_kwargs"]["controller"] == "invdyn@tuned"
            assert cfg["n_envs"] == 16
    # the entry builds a TQC with its quantile critics (a small buffer: 1e6 would be GBs)
    hp = _translate(load_hyperparams("tqc", ids[0], path), "tqc")
    from agents.policies import gym_make

    env = gym_make(ids[0], **hp["env_kwargs"])
    mk = {**hp["model_kwargs"], "buffer_size": 100}
    model = TQC(hp["policy"], env, device="cpu", **mk)
    assert model.policy.critic.quantiles_total == 50 and model.top_quantiles_to_drop_per_net == 2
    assert model.train_freq.frequency == 1 and model.gradient_steps == 1
    env.close()


def test_rl_zoo3_reads_the_tqc_yaml_files():
    import importlib.util

    if importlib.util.find_spec("rl_zoo3") is None:
        pytest.skip("rl_zoo3 is not installed")
    code = (
        "import json, sys\n"
        "from types import SimpleNamespace\n"
        "from rl_zoo3.exp_manager import ExperimentManager\n"
        "from rl_zoo3.utils import EnvironmentName\n"
        "out = {}\n"
        "for conf in sys.argv[1:]:\n"
        "    import yaml\n"
        "    for env_id in yaml.safe_load(open(conf)):\n"
        "        mgr = SimpleNamespace(config=conf, env_name=EnvironmentName(env_id), algo='tqc',\n"
        "            _is_atari=False, storage=None, study_name=None, trial_id=None,\n"
        "            custom_hyperparams=None, env_kwargs={}, _eval_env_kwargs_args=None)\n"
        "        hp = ExperimentManager.read_hyperparameters(mgr)[0]\n"
        "        out[conf + ' ' + env_id] = hp['top_quantiles_to_drop_per_net']\n"
        "print('ZOO ' + json.dumps(out))\n"
    )
    confs = [str(HYPERPARAMS_DIR / f) for f in ("tqc.yml", "tqc_null.yml")]
    r = subprocess.run([sys.executable, "-c", code, *confs], capture_output=True, text=True,
                       timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    found = json.loads(r.stdout.split("ZOO ", 1)[1])
    assert len(found) >= 12 and set(found.values()) == {2}
