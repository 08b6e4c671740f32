"""The gain search of baselines.tuning: its scoring path, its first trial, its files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.evaluate import evaluate
from baselines import IFCGains, InverseDynamics, PDPlus
from baselines.gains import InverseDynamicsGains, PDPlusGains
from baselines.tuning import (
    FAILURE_PENALTY,
    TUNE_SEEDS,
    VALIDATION_SEEDS,
    _objective,
    _paper_params,
    score,
    tune,
    tuned_gains,
)


@pytest.mark.parametrize(
    ("task", "base", "cls", "gains", "ifc"),
    [
        ("regulation", "pdplus", PDPlus, PDPlusGains(Kp=(40, 40, 10), Kd=(30, 30, 8)), None),
        ("tracking", "invdyn", InverseDynamics, InverseDynamicsGains(), IFCGains.tracking()),
    ],
)
def test_score_equals_the_controller_policy_in_torque_mode(task, base, cls, gains, ifc):
    """The search scores a controller through the vector env's residual mode with a zero
    residual; that must be the return agents.evaluate gives the same controller acting
    in torque mode on single envs with the same seeds (same torque, same clip, same reward).
    The residual mode runs the compiled law (equal to the numpy controller to 1e-12 per
    step, tests/test_ctrl_jit*.py), so whole episodes agree to 1e-9, not bit for bit."""
    env_id = {"regulation": "owmr_gym/Regulation-v0", "tracking": "owmr_gym/Tracking-v0"}[task]
    seeds = (5, 6, 7)
    got = score(task, base, gains, ifc, seeds, env_id=env_id)
    ref = evaluate(cls(gains=gains, ifc=ifc, dt=0.02), task, len(seeds), seeds[0], env_id=env_id)
    assert ref.env_id == env_id
    np.testing.assert_allclose(got["return"], [e["return"] for e in ref.episodes], rtol=1e-8)
    np.testing.assert_array_equal(got["failed"], [bool(e["failures"]) for e in ref.episodes])


def test_failures_are_flagged_and_penalised():
    """A gain set that drives the robot out of the safe set fails; an early failure must
    not score better than finishing (fewer penalised steps), hence the penalty."""
    wild = PDPlusGains(Kp=(5e4, 5e4, 5e4), Kd=(0.0, 0.0, 0.0), G=0.0)
    res = score("regulation", "pdplus", wild, None, (1, 2), env_kwargs={"torque_limit": 50.0})
    assert res["failed"].all()
    assert _objective(res) == pytest.approx(float(np.mean(res["return"])) + FAILURE_PENALTY)


def test_first_trial_is_the_paper_and_best_is_no_worse():
    rec = tune("tracking", "invdyn", with_ifc=True, trials=2, seeds=(3, 4))
    assert rec["tune_objective"] >= rec["paper_tune_objective"]
    paper = _paper_params("tracking", "invdyn", True)
    assert paper["Omega_xy"] == IFCGains.tracking().Omega[0]
    assert set(rec["params"]) == set(paper)
    assert rec["ifc_gains"]["Omega"][0] == rec["params"]["Omega_xy"]


def test_seed_sets_are_disjoint_from_evaluation_seeds():
    tune_s, val_s = set(TUNE_SEEDS), set(VALIDATION_SEEDS)
    assert not tune_s & val_s
    assert min(tune_s | val_s) >= 1000  # owmr compare evaluates on seeds 0..K-1


def test_tuned_gains_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="owmr tune"):
        tuned_gains("regulation", "pdplus", path=tmp_path / "none.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        tuned_gains("regulation", "pdplus", path=bad)
    empty = tmp_path / "empty.json"
    empty.write_text(json.dumps({"results": {}}))
    with pytest.raises(ValueError, match="no valid entry for regulation / pdplus"):
        tuned_gains("regulation", "pdplus", path=empty)
    with pytest.raises(ValueError, match="unknown control law"):
        tuned_gains("regulation", "lqr", path=empty)


def test_tuned_gains_round_trip(tmp_path):
    g = PDPlusGains(Kp=(1.0, 1.0, 2.0), Kd=(3.0, 3.0, 4.0), G=0.1)
    om = IFCGains(Omega=(5.0, 5.0, 2.0) * 3)
    from dataclasses import asdict

    f = tmp_path / "t.json"
    rec = {"gains": asdict(g), "ifc_gains": asdict(om)}
    f.write_text(json.dumps({"results": {"regulation": {"pdplus+ifc": rec}}}))
    g2, om2 = tuned_gains("regulation", "pdplus", True, path=f)
    assert g2 == g and om2 == om


@pytest.mark.parametrize("alias", ["inverse-dynamics-ifc-tuned", "invdyn+ifc@tuned"])
def test_tuned_controllers_through_the_grammar(alias):
    """The `@tuned` gain set builds the law with the frozen gains of tuned.json, and the
    env's residual mode (zero residual) with it scores what the search scored."""
    import gymnasium as gym

    from owmr_gym import controllers

    spec = controllers.parse(alias, "tracking")
    assert spec.name == "invdyn+ifc@tuned" and spec.gains == "tuned"
    g, om = tuned_gains("tracking", "invdyn", True)
    ctrl = controllers.make(alias, task="tracking", dt=0.02)
    assert ctrl.gains == g
    np.testing.assert_array_equal(ctrl._ifc.omega, np.asarray(om.Omega))
    want = score("tracking", "invdyn", g, om, (11,))["return"][0]
    env = gym.make("owmr_gym/Tracking-v1", action_mode="residual", controller=alias)
    env.reset(seed=11)
    total, done = 0.0, False
    while not done:
        _, r, term, trunc, _ = env.step(np.zeros(6))
        total, done = total + r, term or trunc
    assert total == pytest.approx(want, rel=1e-12)


def test_tuned_gain_set_errors():
    from owmr_gym import controllers

    with pytest.raises(ValueError, match="unknown gain set 'fast'"):
        controllers.parse("invdyn@fast")
    with pytest.raises(ValueError, match="not 'invdyn\\+nsa@tuned'"):
        controllers.make("invdyn+nsa@tuned", task="tracking", dt=0.02)
    with pytest.raises(ValueError, match="give no gains"):
        controllers.make("pdplus@tuned", task="regulation", dt=0.02, gains=PDPlusGains())


def test_field_gain_set_lives_under_its_own_key(tmp_path):
    """`@field` gains are read from results[TASK-field] and never from the ideal entry; a
    missing field entry names the command that makes it."""
    from dataclasses import asdict

    from baselines.tuning import env_id_of, results_key
    from owmr_gym.tasks import FIELD_IDS, TASKS

    assert results_key("tracking") == "tracking"
    assert results_key("tracking", "field") == "tracking-field"
    assert env_id_of("tracking", "field") == FIELD_IDS["tracking"]
    assert env_id_of("regulation") == TASKS["regulation"].env_id
    with pytest.raises(ValueError, match="unknown searched gain set 'paper'"):
        results_key("tracking", "paper")
    ideal = InverseDynamicsGains(Kp=(1.0, 1.0, 2.0))
    field = InverseDynamicsGains(Kp=(3.0, 3.0, 4.0))
    f = tmp_path / "t.json"
    rec = lambda g: {"gains": asdict(g), "ifc_gains": None}  # noqa: E731
    f.write_text(json.dumps({"results": {"tracking": {"invdyn": rec(ideal)}}}))
    assert tuned_gains("tracking", "invdyn", path=f)[0] == ideal
    with pytest.raises(ValueError, match=r"tracking-field / invdyn.*--field"):
        tuned_gains("tracking", "invdyn", path=f, gain_set="field")
    data = json.loads(f.read_text())
    data["results"]["tracking-field"] = {"invdyn": rec(field)}
    f.write_text(json.dumps(data))
    assert tuned_gains("tracking", "invdyn", path=f, gain_set="field")[0] == field
    assert tuned_gains("tracking", "invdyn", path=f)[0] == ideal


def test_run_field_keeps_the_ideal_entries_and_starts_from_them(tmp_path, monkeypatch):
    """`owmr tune --field` writes results[TASK-field] on the field env, keeps every other
    entry, stamps each record with its command, and enqueues the ideal tuned gains as a
    start of the motion-only search (so it can only improve on them)."""
    import baselines.tuning as tuning

    calls = []

    def fake_tune(task, base, with_ifc, trials, seed, start=None, seeds=None, progress=False,
                  env_id=None, cap=False):  # fmt: skip
        assert not cap  # the uncapped field search
        calls.append((task, base, with_ifc, start, env_id))
        return {"params": {"p": len(calls)}, "gains": {}, "ifc_gains": None}

    monkeypatch.setattr(tuning, "tune", fake_tune)
    f = tmp_path / "t.json"
    ideal = {"command": "owmr tune --task both", "results": {"regulation": {
        "pdplus": {"params": {"Kp_xy": 7.0}}, "invdyn": {"params": {"Kp_xy": 9.0}}}}}  # fmt: skip
    f.write_text(json.dumps(ideal))
    data = tuning.run(["regulation"], 3, 0, f, "owmr tune --field", gain_set="field")
    assert data["results"]["regulation"] == ideal["results"]["regulation"]  # untouched
    assert data["command"] == "owmr tune --task both"  # the ideal search's command stays
    got = data["results"]["regulation-field"]
    assert set(got) == {"pdplus", "pdplus+ifc", "invdyn", "invdyn+ifc"}
    assert all(r["command"] == "owmr tune --field" for r in got.values())
    assert json.loads(f.read_text()) == data
    eid = "owmr_gym/RegulationField-v0"
    assert calls == [
        ("regulation", "pdplus", False, {"Kp_xy": 7.0}, eid),
        ("regulation", "pdplus", True, {"p": 1}, eid),  # the IFC search: best motion gains
        ("regulation", "invdyn", False, {"Kp_xy": 9.0}, eid),
        ("regulation", "invdyn", True, {"p": 3}, eid),
    ]
    with pytest.raises(ValueError, match="unknown searched gain set"):
        tuning.run(["regulation"], 3, 0, f, "x", gain_set="paper")


def test_field_gain_set_in_the_grammar():
    from owmr_gym import controllers

    spec = controllers.parse("inverse-dynamics-ifc-field-tuned", "tracking")
    assert spec == controllers.ControllerSpec("invdyn", "ifc", "field")
    assert spec.name == "invdyn+ifc@field"
    assert {"pdplus@field", "invdyn+ifc@field"} <= set(controllers.names(gain_sets=True))
    with pytest.raises(ValueError, match="not 'invdyn\\+nsa@field'"):
        controllers.make("invdyn+nsa@field", task="tracking", dt=0.02)


def test_field_gains_through_the_grammar():
    """`@field` builds the law with results[TASK-field]'s gains, which differ from the
    ideal ones, and the field env's residual mode with it scores what the search scored."""
    import gymnasium as gym

    from baselines.tuning import env_id_of
    from owmr_gym import controllers

    g, om = tuned_gains("tracking", "invdyn", True, gain_set="field")
    assert (g, om) != tuned_gains("tracking", "invdyn", True)
    ctrl = controllers.make("inverse-dynamics-ifc-field-tuned", task="tracking", dt=0.02)
    assert ctrl.gains == g
    np.testing.assert_array_equal(ctrl._ifc.omega, np.asarray(om.Omega))
    eid = env_id_of("tracking", "field")
    want = score("tracking", "invdyn", g, om, (12,), env_id=eid)["return"][0]
    env = gym.make(eid, action_mode="residual", controller="invdyn+ifc@field")
    env.reset(seed=12)
    total, done = 0.0, False
    while not done:
        _, r, term, trunc, _ = env.step(np.zeros(6))
        total, done = total + r, term or trunc
    assert total == pytest.approx(want, rel=1e-12)
