"""owmr compare writes each agent row's interface into results.json (what was trained:
algorithm, action mode, base controller, residual space and scale, hyperparameter file,
training env, seed and steps, aggregate membership), and groups training seeds by it.

The agents are untrained PPO models saved with a hand-written config.json (a model's
interface is its config, not its weights), scored on 5-step episodes.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents.compare import (
    CONFIGURATION_FIELDS,
    INTERFACE_SCHEMA,
    compare,
    load_rows,
    residual_controller,
)

REPO = Path(__file__).resolve().parents[1]
ENV = "owmr_gym/Tracking-v2"


def _agent(d: Path, env_kwargs: dict, seed: int, hp: str | None, steps: int, **cfg) -> Path:
    """An untrained PPO saved as a run directory whose config.json says how it was trained."""
    from stable_baselines3 import PPO

    from agents._torch import setup_torch
    from agents.policies import gym_make

    setup_torch()
    env = gym_make(ENV, max_episode_steps=5, **env_kwargs)
    model = PPO("MlpPolicy", env, n_steps=8, batch_size=8, seed=seed, device="cpu")
    model.num_timesteps = steps  # what the saved model says it trained
    d.mkdir(parents=True)
    model.save(d / "model.zip")
    config = {"task": "tracking", "env_id": ENV, "algo": "ppo", "seed": seed,
              "timesteps": 10 * steps, "env_kwargs": env_kwargs, **cfg}  # fmt: skip
    if hp is not None:
        config["hyperparams_file"] = hp
    (d / "config.json").write_text(json.dumps(config))
    return d


RES = {"action_mode": "residual", "controller": "inverse_dynamics", "residual_scale": 0.2}
NULL = {"action_mode": "residual", "controller": "invdyn@tuned", "residual_space": "null"}


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("iface")
    agents = [
        _agent(tmp / "res0", RES, 0, "/hp/ppo_residual.yml", 640),
        _agent(tmp / "res1", RES, 1, "/hp/ppo_residual.yml", 1280),
        # same label up to the seed, but trained on another version: another configuration
        _agent(tmp / "res_v1", RES, 0, "/hp/ppo_residual.yml", 320, env_id="owmr_gym/Tracking-v1"),
        _agent(tmp / "res_v1b", RES, 1, "/hp/ppo_residual.yml", 320, env_id="owmr_gym/Tracking-v1"),
        _agent(tmp / "null0", NULL, 3, "agents/hyperparams/ppo_null.yml", 64),
        _agent(tmp / "torque", {"action_mode": "torque"}, 7, None, 96),
    ]
    out = tmp / "out"
    res = compare("tracking", seeds=2, out=out, lambdas=(), agents=agents,
                  env_kwargs={"max_episode_steps": 5}, log=None, plots=False)  # fmt: skip
    js = json.loads((out / "results.json").read_text())
    return res, js, out, agents


def _by_source(js: dict) -> dict[str, dict]:
    return {Path(r["interface"]["source"]).name: r for r in js["rows"] if r["kind"] == "agent"}


def test_agent_rows_record_their_interface(scored):
    _, js, _, agents = scored
    assert js["interface_schema"] == INTERFACE_SCHEMA
    rows = _by_source(js)
    assert set(rows) == {a.name for a in agents}
    conf = "PPO residual x0.2 on inverse-dynamics [ppo_residual]"
    agg = f"{conf}, trained on Tracking-v2, 2 training seeds"
    r0 = rows["res0"]["interface"]
    assert {k: v for k, v in r0.items() if k != "env_kwargs"} == {
        "algo": "ppo",
        "action_mode": "residual",
        "controller": "invdyn",  # the canonical name, not the config's "inverse_dynamics"
        "residual_space": "full",
        "residual_scale": 0.2,
        "residual_base": "raw",
        "blend_controller": None,
        "hyperparams": "ppo_residual",
        "hyperparams_file": "/hp/ppo_residual.yml",
        "frame_stack": 1,  # recorded by the loader (no key in these configs: none)
        "trained_env_id": ENV,
        "seed": 0,
        "timesteps": 6400,  # the run's budget (config.json)
        "model_timesteps": 640,  # what the scored model trained (the model file)
        "configuration": conf,
        "source": str(agents[0]),
        "aggregate": agg,
    }
    assert r0["env_kwargs"] == RES
    r1 = rows["res1"]["interface"]
    assert (r1["seed"], r1["model_timesteps"], r1["aggregate"]) == (1, 1280, agg)
    v1 = rows["res_v1"]["interface"]
    assert v1["trained_env_id"] == "owmr_gym/Tracking-v1"
    assert v1["aggregate"] == f"{conf}, trained on Tracking-v1, 2 training seeds"
    null = rows["null0"]["interface"]
    assert (null["controller"], null["residual_space"], null["residual_scale"]) == (
        "invdyn@tuned", "null", 1.0)  # fmt: skip
    assert (null["hyperparams"], null["seed"], null["model_timesteps"]) == ("ppo_null", 3, 64)
    torque = rows["torque"]["interface"]
    assert torque["action_mode"] == "torque" and torque["hyperparams"] is None
    assert torque["controller"] is torque["residual_space"] is torque["residual_scale"] is None
    assert (torque["seed"], torque["aggregate"]) == (7, None)
    # the reference rows have no interface
    assert all(r["interface"] is None for r in js["rows"] if r["kind"] == "controller")


def test_aggregate_rows_list_their_members(scored):
    """Seeds group by the interface: the v1-trained agents, whose labels up to " (" equal
    the v2 seeds', form their own aggregate (grouping by label averaged all four), and the
    two aggregates' names say which env each was trained on."""
    res, js, out, _ = scored
    rows = _by_source(js)
    aggs = {r["policy"]: r for r in js["rows"] if r["kind"] == "agent-aggregate"}
    conf = "PPO residual x0.2 on inverse-dynamics [ppo_residual]"
    assert aggs.keys() == {f"{conf}, trained on Tracking-v{v}, 2 training seeds" for v in (1, 2)}
    for v, (a, b) in {2: ("res0", "res1"), 1: ("res_v1", "res_v1b")}.items():
        agg = aggs[f"{conf}, trained on Tracking-v{v}, 2 training seeds"]
        assert agg["members"] == [rows[a]["policy"], rows[b]["policy"]] and agg["n"] == 2
        assert agg["interface"] == {
            **{k: rows[a]["interface"][k] for k in CONFIGURATION_FIELDS},
            "configuration": f"{conf}, trained on Tracking-v{v}",
        }
        assert agg["interface"]["trained_env_id"] == f"owmr_gym/Tracking-v{v}"
        ms = [res.results[m] for m in agg["members"]]
        mean = np.mean([[e["return"] for e in m.episodes] for m in ms], axis=1).mean()
        assert agg["mean"]["return"] == pytest.approx(mean, rel=1e-12)  # over those two
    assert rows["null0"]["interface"]["aggregate"] is None  # one seed: no aggregate
    # the rows read back keep the interface and the members
    back = {r.name: r for r in load_rows(out / "results.json")}
    for name, agg in aggs.items():
        assert back[name].members == agg["members"]
    assert back[rows["null0"]["policy"]].interface == rows["null0"]["interface"]


def test_make_page_reads_compares_results(scored):
    """The page's base table of compare's own output: the aggregate's seeds and its base
    controller (the alias ``inverse_dynamics`` -> the ``inverse-dynamics`` reference row)."""
    from agents.stats import paired_difference

    _, js, out, _ = scored
    spec = importlib.util.spec_from_file_location("make_page", REPO / "docs/benchmark/make_page.py")
    mp = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mp)
    table = mp.base_table(mp.load_results(out / "results.json"), out / "results.json")
    conf = "PPO residual x0.2 on inverse-dynamics [ppo_residual], trained on Tracking-v2"
    (line,) = [ln for ln in table.splitlines() if ln.startswith(f"| {conf} |")]
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[1:3] == ["2", "inverse-dynamics"]
    (agg,) = [r for r in js["rows"] if r["policy"] == f"{conf}, 2 training seeds"]
    a = np.mean([[e["return"] for e in js["episodes"][m]] for m in agg["members"]], axis=0)
    b = np.array([e["return"] for e in js["episodes"]["inverse-dynamics"]])
    assert cells[3].startswith(f"{paired_difference(a, b)['mean']:+.1f} [")


def test_residual_controller_is_the_envs():
    """The canonical name of the controller the env adds the residual to."""
    assert residual_controller({}, "tracking") == "invdyn"  # the task's default motion
    assert residual_controller({}, "regulation") == "pdplus"
    assert residual_controller({"controller": "inverse_dynamics"}, "tracking") == "invdyn"
    assert residual_controller({"controller": "pd-plus-ifc-tuned"}, "tracking") == (
        "pdplus+ifc@tuned")  # fmt: skip
    assert residual_controller({"controller": "invdyn", "ifc": True}, "tracking") == "invdyn+ifc"
    assert residual_controller({"controller": "invdyn+ifc", "ifc": False}, "tracking") == (
        "invdyn+ifc")  # fmt: skip
    with pytest.raises(ValueError, match="name its IFC variant, controller='pdplus\\+ifc@field'"):
        residual_controller({"controller": "pdplus@field", "ifc": True}, "regulation")


def test_structured_spaces_have_their_own_labels():
    """A blend and a cap agent are not labelled as residuals (and a null-space one still
    is); the blend names both controllers, the cap its scale."""
    from types import SimpleNamespace

    from agents.compare_agents import agent_configuration

    def label(**kw):
        cfg = {"algo": "ppo", "hyperparams_file": "h/ppo_x.yml"}
        pol = SimpleNamespace(env_kwargs={"action_mode": "residual", **kw}, config=cfg)
        return agent_configuration(pol, "tracking")

    assert label(controller="invdyn@field", residual_space="blend",
                 blend_controller="pdplus@field") == (
        "PPO blend of invdyn@field and pdplus@field [ppo_x]")  # fmt: skip
    assert label(controller="invdyn@field", residual_space="cap", residual_scale=0.7) == (
        "PPO torque cap x0.7 on invdyn@field [ppo_x]"
    )
    assert label(controller="invdyn@tuned", residual_space="null") == (
        "PPO null-space residual on invdyn@tuned [ppo_x]"
    )
    assert label(residual_scale=0.2) == "PPO residual x0.2 on inverse-dynamics [ppo_x]"


def test_the_second_controller_and_the_base_make_a_configuration():
    """Two blend agents that differ only in their second controller, or two residual agents
    only in residual_base, are different configurations (their own aggregates)."""
    from types import SimpleNamespace

    from agents.compare_agents import agent_interface

    def key(**kw):
        cfg = {"algo": "ppo", "hyperparams_file": "h/ppo_x.yml", "seed": 0}
        env = {"action_mode": "residual", "controller": "invdyn@field", **kw}
        pol = SimpleNamespace(env_kwargs=env, config=cfg, env_id=None, frame_stack=1)
        itf = agent_interface(pol, "tracking")
        return tuple(itf[k] for k in CONFIGURATION_FIELDS), itf

    a, itf = key(residual_space="blend", blend_controller="pdplus@field")
    b, _ = key(residual_space="blend", blend_controller="pd-plus@tuned")
    assert a != b and itf["blend_controller"] == "pdplus@field" and itf["residual_base"] == "raw"
    assert key(residual_base="clipped")[0] != key()[0]
    assert key()[1]["blend_controller"] is None
