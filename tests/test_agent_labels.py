"""agents.compare_agents: the agent labels, with the residual base of an agent trained on
the default controller derived from the one declaration (owmr_gym.tasks TaskSpec.controller
and owmr_gym.controllers.ALIASES) instead of a second list of names. Every label is the
one it was: those of every committed results.json and of the shipped agents, and those of
the function before (kept here, frozen) over a grid of interfaces."""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from types import SimpleNamespace

import pytest

from agents.compare_agents import (
    agent_configuration,
    agent_interface,
    agent_label,
    default_base_label,
)
from owmr_gym.tasks import TASKS

ROOT = Path(__file__).resolve().parents[1]
RESULTS = sorted((ROOT / "docs" / "benchmark").glob("*/results.json"))
PRETRAINED = sorted((ROOT / "agents" / "pretrained").glob("*/*/config.json"))


def _frozen_configuration(pol, task: str) -> str:
    """agent_configuration as it was (hard-coded default names): the reference."""
    mode = pol.env_kwargs.get("action_mode", "torque")
    if mode == "residual":
        base = pol.env_kwargs.get("controller") or (
            "pdplus" if task == "regulation" else "inverse_dynamics"
        )
        ifc = "+ifc" if pol.env_kwargs.get("ifc") else ""
        space = "null-space " if pol.env_kwargs.get("residual_space") == "null" else ""
        scale = pol.env_kwargs.get("residual_scale", 1.0)
        scale = "" if scale == 1.0 else f" x{scale:g}"
        mode = f"{space}residual{scale} on {base.replace('_', '-')}{ifc}"
    hp = pol.config.get("hyperparams_file")
    conf = f" [{Path(hp).stem}]" if hp else ""
    return f"{pol.config.get('algo', 'agent').upper()} {mode}{conf}"


def _pol(env_kwargs, config, env_id=None, frame_stack=1):
    return SimpleNamespace(
        env_kwargs=env_kwargs, config=config, env_id=env_id, frame_stack=frame_stack
    )


def test_the_default_base_is_the_tasks_default_motion_as_the_old_keyword_spelled_it():
    assert default_base_label("regulation") == "pdplus" == TASKS["regulation"].controller
    assert default_base_label("tracking") == "inverse_dynamics"  # the v0 / v1 spelling
    assert TASKS["tracking"].controller == "invdyn"
    with pytest.raises(ValueError):
        default_base_label("parking")


@pytest.mark.parametrize("path", RESULTS, ids=lambda p: p.parent.name)
def test_every_committed_agent_label_is_unchanged(path):
    page = json.loads(path.read_text())
    rows = [r for r in page["rows"] if r["kind"] == "agent"]
    assert rows
    for r in rows:
        it = r["interface"]
        cfg = {"algo": it["algo"], "seed": it["seed"], "hyperparams_file": it["hyperparams_file"]}
        pol = _pol(it["env_kwargs"], cfg, it["trained_env_id"], it["frame_stack"])
        assert agent_configuration(pol, page["task"]) == it["configuration"]
        assert agent_label(pol, page["task"], page["env_id"]) == r["policy"]
        assert agent_interface(pol, page["task"])["configuration"] == it["configuration"]


def test_the_shipped_agents_and_a_grid_of_interfaces_keep_their_labels():
    assert PRETRAINED
    for f in PRETRAINED:
        cfg = json.loads(f.read_text())
        pol = _pol(cfg.get("env_kwargs") or {}, cfg, cfg.get("env_id"))
        task = cfg["task"]
        assert agent_configuration(pol, task) == _frozen_configuration(pol, task), f
    sac = json.loads((ROOT / "agents/pretrained/tracking/sac/config.json").read_text())
    label = agent_configuration(_pol(sac["env_kwargs"], sac), "tracking")
    assert label == "SAC residual on inverse-dynamics [sac]"  # the default base
    grid = itertools.product(
        ("regulation", "tracking"),
        (None, "pdplus", "invdyn@field", "inverse_dynamics", "pdplus+ifc"),
        (False, True),
        (None, "full", "null"),
        (None, 1.0, 0.2, 2.0),
        ("residual", "torque"),
    )
    for task, ctrl, ifc, space, scale, mode in grid:
        kw = {"action_mode": mode, "controller": ctrl, "ifc": ifc, "residual_space": space}
        if scale is not None:
            kw["residual_scale"] = scale
        pol = _pol(kw, {"algo": "ppo", "hyperparams_file": "/x/ppo_null.yml"})
        assert agent_configuration(pol, task) == _frozen_configuration(pol, task)
