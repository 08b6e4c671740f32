"""EnvCore.episode_params / the single env's episode_params: the RobotParams a robot steps
with in its current episode (drawn under ``randomize``, else the nominal ones), and
docs/benchmark/headroom.py, which reads the floor's mu through it instead of the core's
private rows: the same mu as the committed headroom.json, and a 2-episode run with the
file's structure whose reproduce self-check passes."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import owmr_gym  # noqa: F401  (registers the ids)
from owmr_gym import RobotParams
from owmr_gym.envs.field import FIELD_DEFAULTS

ROOT = Path(__file__).resolve().parents[1]
REG, TRK_FIELD, REG_FIELD = (
    "owmr_gym/Regulation-v2",
    "owmr_gym/TrackingField-v0",
    "owmr_gym/RegulationField-v0",
)


@pytest.fixture(scope="module")
def headroom():
    spec = importlib.util.spec_from_file_location("headroom", ROOT / "docs/benchmark/headroom.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_nominal_env_steps_with_its_params():
    env = gym.make(REG)
    u = env.unwrapped
    assert u.episode_params is u.params  # before the first reset too
    env.reset(seed=0)
    assert u.episode_params is u.params == RobotParams()


def test_a_randomized_env_reports_each_episodes_draw():
    env = gym.make(TRK_FIELD)
    u = env.unwrapped
    assert u.episode_params is u.params  # nothing drawn yet
    ranges = FIELD_DEFAULTS["randomize"]
    seen = []
    for seed in (3, 3, 4):
        env.reset(seed=seed)
        q = u.episode_params
        assert isinstance(q, RobotParams) and q is u._core.row_params[0]
        for k, (lo, hi) in ranges.items():
            assert lo <= getattr(q, k) <= hi
        seen.append(q)
    assert seen[0] == seen[1] != seen[2]
    assert u.params == RobotParams()  # the controller's model stays nominal
    env.step(np.zeros(env.action_space.shape))
    assert u.episode_params is seen[2]  # a step draws nothing


def test_the_vector_core_has_one_per_row_and_bad_rows_are_errors():
    venv = gym.make_vec(REG_FIELD, 3, vectorization_mode="vector_entry_point")
    venv.reset(seed=1)
    core = venv.unwrapped._core
    got = [core.episode_params(i) for i in range(3)]
    assert got == core.row_params and len({q.mu for q in got}) == 3
    for bad, err in ((3, IndexError), (-1, IndexError), (1.0, TypeError), (True, TypeError)):
        with pytest.raises(err, match="row"):
            core.episode_params(bad)


@pytest.mark.parametrize("section", ["regulation-field", "tracking-field"])
def test_headroom_draws_the_committed_mu(headroom, section):
    committed = json.loads((ROOT / "docs/benchmark" / section / "headroom.json").read_text())
    got = headroom.drawn_mu(committed["env_id"], 4)
    assert got == committed["mu"][:4]  # bit for bit


def test_headroom_on_two_episodes_keeps_its_structure_and_reproduces_the_page(headroom):
    """regulation-field (the quicker section): the 2-episode output has the committed
    file's keys, its first two episodes' mu and best cap, and the returns of the page."""
    section = "regulation-field"
    committed = json.loads((ROOT / "docs/benchmark" / section / "headroom.json").read_text())
    res = headroom.run_section(section, 2)  # SystemExit if a self-check fails
    assert set(res) == set(committed)
    for k in ("arms", "saturation", "vs_field", "returns", "mean_return"):
        assert set(res[k]) == set(committed[k]), k
    assert res["seeds"] == [0, 1] and res["episodes"] == 2
    assert res["mu"] == committed["mu"][:2] and res["best_cap"] == committed["best_cap"][:2]
    assert res["reproduces_page"]["max_abs_difference"] <= headroom.REPRODUCE_TOL
    for arm, r in res["returns"].items():
        assert r == pytest.approx(committed["returns"][arm][:2], rel=1e-9, abs=1e-9), arm
