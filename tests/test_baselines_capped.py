"""The reference controllers' output cap (Controller.torque_cap) and the @fieldcap gain set:
the clip itself, its checks, the env's residual mode running it, the search that tunes it
(baselines.tuning with cap) and the names and policy lists built on it."""

from __future__ import annotations

import json
from dataclasses import asdict

import gymnasium as gym
import numpy as np
import pytest

from baselines import IFCGains, InverseDynamics, NullSpaceAllocation, PDPlus
from baselines.gains import InverseDynamicsGains, PDPlusGains
from owmr_gym import RobotParams, controllers
from owmr_gym.checks import NumericalError
from owmr_gym.fullobs import FullObs, pack
from owmr_gym.tasks import FIELD_IDS, TASK_NAMES

P = RobotParams()
LIMIT = np.tile([1.0, 0.5], P.n)  # the envs' default torque limit (2n,) [N m]
LAWS = [
    (PDPlus, {"gains": PDPlusGains(Kp=(40.0, 40.0, 10.0), Kd=(30.0, 30.0, 8.0))}),
    (PDPlus, {"ifc": IFCGains.regulation()}),
    (InverseDynamics, {}),
    (InverseDynamics, {"ifc": IFCGains.tracking()}),
]
IDS = [f"{c.__name__}{'+ifc' if 'ifc' in kw else ''}" for c, kw in LAWS]


def random_obs(rng: np.random.Generator, batch: tuple[int, ...] = ()) -> np.ndarray:
    """Packed full observations (..., 15+9n), scaled so that many torques pass any cap."""
    n = P.n
    sizes = (3, 2 * n, 3, 2 * n, 3 * n, 2 * n, 3, 3, 3)
    return pack(FullObs(*(3.0 * rng.normal(size=(*batch, k)) for k in sizes)))


def _pair(cls, kw, cap):
    return cls(dt=0.02, **kw), cls(dt=0.02, torque_cap=cap, **kw)


# --------------------------------------------------------------------------- the clip
@pytest.mark.parametrize(("cls", "kw"), LAWS, ids=IDS)
def test_cap_clips_exactly_and_leaves_the_inside_alone(cls, kw):
    """Over a batch of random observations and several episodes' worth of integrator
    steps: a torque beyond the cap is exactly +-cap (its sign kept), one inside is the
    uncapped controller's bit for bit, and the integrators are the uncapped ones (the cap
    acts on the output only)."""
    rng = np.random.default_rng(0)
    cap = rng.uniform(0.05, 0.6, 2 * P.n)
    free, capped = _pair(cls, kw, cap)
    beyond = 0
    for step in range(6):
        obs = random_obs(rng, (64,))
        es = np.full(64, step == 0)
        t0, _ = free.predict(obs, episode_start=es)
        t1, _ = capped.predict(obs, episode_start=es)
        out = np.abs(t0) > cap
        beyond += int(out.sum())
        np.testing.assert_array_equal(t1[~out], t0[~out])
        np.testing.assert_array_equal(t1[out], (np.sign(t0) * cap)[out])
        assert np.all(np.abs(t1) <= cap)
        for k, v in free.integrators.items():
            np.testing.assert_array_equal(capped.integrators[k], v)
    assert 0 < beyond < 6 * 64 * 2 * P.n  # both branches ran


@pytest.mark.parametrize(("cls", "kw"), LAWS, ids=IDS)
def test_every_entry_point_applies_the_cap(cls, kw):
    """predict with a packed state (the env's), __call__ and the numpy torque law of
    simulate() all clip: the cap is the last step of the one law step they share."""
    rng = np.random.default_rng(1)
    cap = np.full(2 * P.n, 0.1)
    free, capped = _pair(cls, kw, cap)
    obs = random_obs(rng, (8,))
    state = np.zeros((8, free.state_size))
    want = np.clip(free.predict(obs, state=state)[0], -cap, cap)
    got, new = capped.predict(obs, state=state)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(new, free.predict(obs, state=state)[1])
    free.reset()
    np.testing.assert_array_equal(capped(obs, 0.02), np.clip(free(obs, 0.02), -cap, cap))


def test_cap_at_or_above_every_torque_changes_nothing_bit_for_bit():
    """A cap no torque reaches gives the uncapped controller's torques exactly (k = 1
    in the search is the uncapped gain set)."""
    rng = np.random.default_rng(2)
    free, capped = _pair(InverseDynamics, {"ifc": IFCGains.tracking()}, np.full(2 * P.n, 1e9))
    for _ in range(3):
        obs = random_obs(rng, (16,))
        np.testing.assert_array_equal(capped.predict(obs)[0], free.predict(obs)[0])


def test_a_non_finite_torque_is_not_hidden_by_the_cap():
    """A controller that blew up must still be seen to (the env terminates the row,
    __call__ raises): the cap maps finite torques only."""
    ctrl = PDPlus(PDPlusGains(Kp=1e308), dt=0.02, torque_cap=LIMIT)  # Kp xi_e overflows
    obs = random_obs(np.random.default_rng(3))
    with np.errstate(over="ignore", invalid="ignore"):
        tau, _ = ctrl.predict(obs)
        assert not np.isfinite(tau).all()
        with pytest.raises(NumericalError, match="non-finite torque"):
            ctrl(obs, 0.02)


@pytest.mark.parametrize(
    ("cap", "msg"),
    [
        (0.5, r"shape \(6,\).*got 0.5 \(shape \(\)\)"),
        ((1.0, 0.5), r"shape \(6,\).*shape \(2,\)"),
        (np.ones((2, 6)), r"shape \(2, 6\)"),
        ([1.0, 0.5, 1.0, 0.5, 1.0, np.nan], r"finite torques > 0.*nan"),
        ([1.0, 0.5, 1.0, 0.5, 1.0, np.inf], r"finite torques > 0.*inf"),
        ([1.0, 0.5, 1.0, 0.5, 1.0, 0.0], r"> 0.*0\.0\]"),
        ([1.0, -0.5, 1.0, 0.5, 1.0, 0.5], r"> 0.*-0\.5"),
        ("cap", r"torque_cap must be None or 6 finite torques > 0 \[N m\].*'cap'"),
        ({"a": 1}, r"torque_cap must be None or 6"),
    ],
)
def test_bad_caps_are_refused_naming_what_is_allowed(cap, msg):
    for cls in (PDPlus, InverseDynamics):
        with pytest.raises(ValueError, match=msg):
            cls(torque_cap=cap)


def test_the_cap_is_a_read_only_copy():
    cap = LIMIT.copy()
    ctrl = InverseDynamics(torque_cap=cap)
    cap[:] = 9.0
    np.testing.assert_array_equal(ctrl.torque_cap, LIMIT)
    with pytest.raises(ValueError, match="read-only"):
        ctrl.torque_cap[0] = 2.0
    assert "torque_cap=[1.0, 0.5" in repr(ctrl) and "torque_cap" not in repr(InverseDynamics())


def test_a_capped_controller_has_no_compiled_law():
    """The compiled laws (and the env's fused residual step) do not know the cap: a capped
    controller's law() is None, so every caller takes the numpy path that clips."""
    assert InverseDynamics().law() is not None
    ctrl = InverseDynamics(torque_cap=LIMIT)
    assert ctrl.law() is None
    with pytest.raises(ValueError, match="no compiled law"):
        ctrl.as_law(compiled=True)


def test_null_space_allocation_refuses_a_capped_motion():
    with pytest.raises(ValueError, match="motion must be uncapped"):
        NullSpaceAllocation(InverseDynamics(torque_cap=LIMIT))


# --------------------------------------------------------------------------- the env
@pytest.mark.parametrize(
    ("env_id", "name", "cls", "kw"),
    [
        ("owmr_gym/Tracking-v2", "invdyn", InverseDynamics, {}),  # fusable without the cap
        (FIELD_IDS["tracking"], "invdyn", InverseDynamics, {"ifc": IFCGains.tracking()}),
        (FIELD_IDS["regulation"], "pdplus", PDPlus, {}),
    ],
)
def test_env_residual_mode_applies_the_capped_controllers_torques(env_id, name, cls, kw):
    """The env in residual mode with a zero residual applies exactly the torques of the
    same capped numpy controller fed the env's full observation (measured, on the field
    env), step by step; the controller's own law() is None there."""
    cap = 0.6 * LIMIT
    gains = kw.get("gains", cls().gains)
    env = gym.make(env_id, action_mode="residual", controller=name, ifc=kw.get("ifc", False),
                   controller_kwargs={"gains": gains, "torque_cap": cap},
                   max_episode_steps=40)  # fmt: skip
    assert env.unwrapped._core._law is None
    twin = cls(dt=env.unwrapped.cfg.dt, torque_cap=cap, **kw)
    _, info = env.reset(seed=4)
    start, done, steps, hit = True, False, 0, 0
    while not done:
        want = twin.predict(info["full_obs"][None], episode_start=np.array([start]))[0][0]
        _, _, term, trunc, info = env.step(np.zeros(2 * P.n))
        np.testing.assert_array_equal(info["tau"], want)
        hit += int(np.sum(np.abs(want) == cap))
        start, done, steps = False, term or trunc, steps + 1
    assert steps == 40 and hit > 0  # the cap was active on some motor-steps


@pytest.mark.parametrize("ifc", [False, True])
def test_cap_at_the_torque_limit_scores_the_uncapped_controller_bit_for_bit(ifc):
    """k = 1 (cap = the env's torque limit): the env clips there anyway, so the search's
    k = 1 trial of a gain set scores exactly what the uncapped gain set scores."""
    from baselines.tuning import score, torque_limit_of

    eid = FIELD_IDS["tracking"]
    lim = torque_limit_of(eid)
    np.testing.assert_array_equal(lim, LIMIT)
    om = IFCGains.tracking() if ifc else None
    g = InverseDynamicsGains()
    a = score("tracking", "invdyn", g, om, (7, 8), env_id=eid)
    b = score("tracking", "invdyn", g, om, (7, 8), env_id=eid, torque_cap=lim)
    np.testing.assert_array_equal(a["return"], b["return"])
    c = score("tracking", "invdyn", g, om, (7, 8), env_id=eid, torque_cap=0.5 * lim)
    assert not np.array_equal(a["return"], c["return"])


# --------------------------------------------------------------------------- names
def test_fieldcap_names_round_trip():
    from agents.policies import CONTROLLER_NAMES

    assert controllers.CAPPED_GAIN_SETS == {"fieldcap": "field"}
    assert "fieldcap" in controllers.SEARCHED_GAIN_SETS and "fieldcap" in controllers.GAIN_SETS
    for alias, law in controllers.SEARCHED_LAWS.items():
        name = alias + "-field-capped"
        spec = controllers.parse(name)
        assert spec == controllers.parse(f"{law}@fieldcap")
        assert spec.gains == "fieldcap" and spec.ifc == ("+ifc" in law)
        assert spec.name == f"{law}@fieldcap" == controllers.canonical(name)
        assert controllers.parse(spec.name) == spec
        assert spec.name in controllers.names(gain_sets=True) and name in CONTROLLER_NAMES
    with pytest.raises(ValueError, match=r"not 'invdyn\+nsa@fieldcap'"):
        controllers.make("invdyn+nsa@fieldcap", task="tracking", dt=0.02)
    with pytest.raises(ValueError, match="give no gains/ifc/torque_cap"):
        controllers.make("invdyn@fieldcap", task="tracking", dt=0.02, torque_cap=LIMIT)


def test_compare_lists_the_capped_references_on_field_envs_only():
    from agents.compare import (
        FIELD_CAPPED_POLICIES,
        FIELD_POLICIES,
        FIELD_TUNED_POLICIES,
        GAIN_LABELS,
        PAPER_POLICIES,
        REFERENCE_POLICIES,
        reference_policies,
    )

    assert FIELD_CAPPED_POLICIES == tuple(f"{n}-field-capped" for n in PAPER_POLICIES)
    assert FIELD_POLICIES == FIELD_TUNED_POLICIES + FIELD_CAPPED_POLICIES
    assert {GAIN_LABELS[n] for n in FIELD_CAPPED_POLICIES} == {"field-capped"}
    for eid in FIELD_IDS.values():
        assert reference_policies(eid) == REFERENCE_POLICIES + FIELD_POLICIES
    assert not set(FIELD_CAPPED_POLICIES) & set(reference_policies("owmr_gym/Tracking-v2"))
    for n in FIELD_CAPPED_POLICIES:  # every listed name is a controller of the grammar
        assert controllers.parse(n, "tracking").gains == "fieldcap"


def test_headline_shows_a_field_capped_column_when_scored():
    """docs/benchmark/make_page.py derives its headline columns from the compare lists:
    a section with field-capped rows gets their column and the difference to field-tuned."""
    import importlib.util
    from pathlib import Path

    from agents.compare import GAIN_LABELS, INTERFACE_SCHEMA

    path = Path(__file__).resolve().parents[1] / "docs" / "benchmark" / "make_page.py"
    spec = importlib.util.spec_from_file_location("make_page", path)
    mp = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mp)
    rows = [{"policy": n, "kind": "controller", "mean": {"return": -float(i)}}
            for i, n in enumerate(GAIN_LABELS)]  # fmt: skip
    js = {"rows": rows, "best_reference": "pd-plus", "interface_schema": INTERFACE_SCHEMA}
    lines = mp.headline("tracking", js).splitlines()
    head = next(ln for ln in lines if ln.startswith("| control law"))
    assert head.endswith("| field-tuned: return | field-capped: return "
                         "| field-capped minus field-tuned (means) |")  # fmt: skip
    # returns -i in GAIN_LABELS's order: paper 2, tuned 6, field-tuned 10, field-capped 14
    assert "| inverse-dynamics | -2.0 | -6.0 | -10.0 | -14.0 | -4.0 |" in lines
    rows[:] = [r for r in rows if GAIN_LABELS[r["policy"]] in ("paper gains", "tuned")]
    head = next(ln for ln in mp.headline("tracking", js).splitlines() if "control law" in ln)
    assert head.endswith("| tuned: return | tuned minus paper (means) |")  # as before


# --------------------------------------------------------------------------- the search
def test_capped_search_starts_from_the_extended_gains_at_each_start_fraction(monkeypatch):
    """The first trials of a capped search: the paper's gains uncapped (k = 1), then each
    start without a cap at every k of CAP_STARTS, then a start with its own k as it is;
    the result records the cap in k and in N m and the first start's scores at k = 1."""
    import optuna

    import baselines.tuning as tuning

    seen = []

    def fake_score(task, base, gains, ifc, seeds, env_id=None, env_kwargs=None, torque_cap=None):
        seen.append((gains, ifc, None if torque_cap is None else np.array(torque_cap)))
        k = 1.0 if torque_cap is None else float(torque_cap[0])
        val = -100.0 * abs(k - 0.72) - abs(np.log(gains.Kp[0] / 10.0))  # best at k = 0.72
        return {"return": np.full(len(seeds), val), "failed": np.zeros(len(seeds), bool)}

    monkeypatch.setattr(tuning, "score", fake_score)
    field = {"Kp_xy": 10.0, "Kp_theta": 30.0, "Kd_xy": 20.0, "Kd_theta": 50.0,
             "Ki_xy": 0.03, "Ki_theta": 0.003}  # fmt: skip
    own = {**field, "Kp_xy": 12.0, "cap_fraction": 0.65}
    rec = tuning.tune("tracking", "invdyn", False, trials=12, start=[field, own], seeds=(1, 2),
                      env_id=FIELD_IDS["tracking"], cap=True)  # fmt: skip
    caps = [None if c is None else c / LIMIT for _, _, c in seen[:8]]
    assert all(np.allclose(c, c[0]) for c in caps if c is not None)
    ks = [float(c[0]) for c in caps]
    assert ks == [1.0, *tuning.CAP_STARTS, 0.65]
    assert [g.Kp[0] for g, _, _ in seen[1:7]] == [10.0] * 6 and seen[7][0].Kp[0] == 12.0
    paper = optuna.trial.FixedTrial(tuning._paper_params("tracking", "invdyn", False))
    assert seen[0][0] == tuning._suggest(paper, "invdyn", False)[0]
    assert rec["start_params"] == {**field, "cap_fraction": 1.0}
    assert rec["tune_objective"] >= max(rec["start_tune_objective"], -100.0 * abs(0.7 - 0.72))
    k = rec["cap_fraction"]
    assert rec["params"]["cap_fraction"] == k and tuning.CAP_RANGE[0] <= k <= 1.0
    np.testing.assert_allclose(rec["torque_cap"], k * LIMIT, rtol=0, atol=0)
    assert rec["torque_limit"] == LIMIT.tolist()
    with pytest.raises(ValueError, match="needs the gains it extends"):
        tuning.tune("tracking", "invdyn", trials=1, cap=True)


def test_capped_search_can_only_improve_on_the_field_gains():
    """A real (tiny) capped search on the field env: its k = 1 start is the field gains'
    own objective, bit for bit, and the result is no worse."""
    from baselines.tuning import _objective, score, tune

    eid = FIELD_IDS["tracking"]
    g = InverseDynamicsGains(Kp=(9.9, 9.9, 30.4), Kd=(20.5, 20.5, 56.8), Ki=(0.03, 0.03, 0.003))
    start = {"Kp_xy": 9.9, "Kp_theta": 30.4, "Kd_xy": 20.5, "Kd_theta": 56.8, "Ki_xy": 0.03,
             "Ki_theta": 0.003}  # fmt: skip
    seeds = (10_000, 10_001)
    rec = tune("tracking", "invdyn", False, trials=3, start=start, seeds=seeds, env_id=eid,
               cap=True)  # fmt: skip
    want = _objective(score("tracking", "invdyn", g, None, seeds, env_id=eid))
    assert rec["start_tune_objective"] == want
    assert rec["tune_objective"] >= want
    assert rec["params"]["cap_fraction"] in (1.0, 0.9)  # the paper's k = 1 scores far worse


def test_run_fieldcap_starts_from_the_field_entries(tmp_path, monkeypatch):
    """`owmr tune --field --cap` writes results[TASK-fieldcap], keeps every other entry,
    starts each law from its @field gains (the IFC search also from the best capped
    motion-only gains with the @field Omega) and fails before any work without them."""
    import baselines.tuning as tuning

    calls = []

    def fake_tune(task, base, with_ifc, trials, seed, start=None, seeds=None, progress=False,
                  env_id=None, cap=False):  # fmt: skip
        calls.append((base, with_ifc, start, env_id, cap))
        return {"params": {"Kp_xy": float(len(calls)), "cap_fraction": 0.7}, "gains": {},
                "ifc_gains": None}  # fmt: skip

    monkeypatch.setattr(tuning, "tune", fake_tune)
    f = tmp_path / "t.json"
    field = {b: {"params": {"Kp_xy": i}} for i, b in enumerate(("pdplus", "invdyn"))}
    field |= {f"{b}+ifc": {"params": {"Kp_xy": 5 + i, "Omega_xy": 0.1 + i}}
              for i, b in enumerate(("pdplus", "invdyn"))}  # fmt: skip
    data0 = {"command": "owmr tune", "results": {"regulation": {"x": 1},
                                                 "regulation-field": field}}  # fmt: skip
    f.write_text(json.dumps(data0))
    with pytest.raises(ValueError, match=r"tracking.*--field` first"):
        tuning.run(list(TASK_NAMES), 3, 0, f, "c", gain_set="fieldcap")
    assert calls == [] and json.loads(f.read_text()) == data0
    data = tuning.run(["regulation"], 3, 0, f, "owmr tune --field --cap", gain_set="fieldcap")
    eid = FIELD_IDS["regulation"]
    assert calls == [
        ("pdplus", False, {"Kp_xy": 0}, eid, True),
        ("pdplus", True, [{"Kp_xy": 5, "Omega_xy": 0.1},
                          {"Kp_xy": 1.0, "cap_fraction": 0.7, "Omega_xy": 0.1}], eid, True),
        ("invdyn", False, {"Kp_xy": 1}, eid, True),
        ("invdyn", True, [{"Kp_xy": 6, "Omega_xy": 1.1},
                          {"Kp_xy": 3.0, "cap_fraction": 0.7, "Omega_xy": 1.1}], eid, True),
    ]  # fmt: skip
    assert {k: v for k, v in data["results"].items() if k != "regulation-fieldcap"} == (
        data0["results"]
    )
    got = data["results"]["regulation-fieldcap"]
    assert set(got) == {"pdplus", "pdplus+ifc", "invdyn", "invdyn+ifc"}
    assert all(r["command"] == "owmr tune --field --cap" for r in got.values())
    assert data["command"] == "owmr tune"


def test_cli_cap_needs_field(tmp_path):
    import argparse

    from baselines.tuning import _flags, _run, add_parser

    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["tune", "--cap", "--out", str(tmp_path / "t.json")])
    with pytest.raises(ValueError, match=r"--cap .* with --field"):
        _run(args)
    assert not (tmp_path / "t.json").exists()
    assert (_flags("tuned"), _flags("field"), _flags("fieldcap")) == (
        "",
        " --field",
        " --field --cap",
    )


def test_tuned_setting_of_a_capped_set(tmp_path):
    """A capped record loads with its cap; one without its cap is an error that names the
    command that makes it; uncapped sets load no cap."""
    from baselines.tuning import tuned_gains, tuned_setting, tuned_torque_cap

    g = InverseDynamicsGains(Kp=(3.0, 3.0, 4.0))
    rec = {"gains": asdict(g), "ifc_gains": None, "torque_cap": (0.7 * LIMIT).tolist()}
    f = tmp_path / "t.json"
    f.write_text(json.dumps({"results": {"tracking-fieldcap": {"invdyn": rec},
                                         "tracking-field": {"invdyn": rec}}}))  # fmt: skip
    g2, om, cap = tuned_setting("tracking", "invdyn", path=f, gain_set="fieldcap")
    assert g2 == g and om is None
    np.testing.assert_array_equal(cap, 0.7 * LIMIT)
    assert tuned_torque_cap("tracking", "invdyn", path=f, gain_set="field") is None
    assert tuned_gains("tracking", "invdyn", path=f, gain_set="fieldcap") == (g, None)
    del rec["torque_cap"]
    f.write_text(json.dumps({"results": {"tracking-fieldcap": {"invdyn": rec}}}))
    with pytest.raises(ValueError, match=r"tracking-fieldcap / invdyn.*--field --cap"):
        tuned_setting("tracking", "invdyn", path=f, gain_set="fieldcap")


# --------------------------------------------------------------------------- tuned.json
@pytest.mark.parametrize("task", TASK_NAMES)
@pytest.mark.parametrize("law", list(controllers.SEARCHED_LAWS.values()))
def test_tuned_fieldcap_entries_build_their_capped_controllers(task, law):
    """Each results[TASK-fieldcap] record of tuned.json: its cap is k x the field env's
    torque limit, within the searched range, and the grammar builds the law with those
    gains, Omega and cap; its search tried the @field gains first (start_params)."""
    from baselines.tuning import CAP_RANGE, TUNED_FILE, _key, results_key

    spec = controllers.parse(f"{law}@fieldcap")
    data = json.loads(TUNED_FILE.read_text())["results"]
    rec = data[results_key(task, "fieldcap")][_key(spec.motion, spec.ifc)]
    k = rec["cap_fraction"]
    assert CAP_RANGE[0] <= k <= CAP_RANGE[1] and rec["params"]["cap_fraction"] == k
    np.testing.assert_allclose(rec["torque_cap"], k * np.asarray(rec["torque_limit"]), rtol=1e-15)
    assert rec["env_id"] == FIELD_IDS[task] and rec["command"].endswith("--field --cap")
    field = data[results_key(task, "field")][_key(spec.motion, spec.ifc)]["params"]
    assert rec["start_params"] == {**field, "cap_fraction": 1.0}
    assert rec["tune_objective"] >= rec["start_tune_objective"]
    ctrl = controllers.make(f"{law}@fieldcap", task=task, dt=0.02)
    np.testing.assert_array_equal(ctrl.torque_cap, rec["torque_cap"])
    assert json.loads(json.dumps(asdict(ctrl.gains))) == rec["gains"]
    if spec.ifc:
        assert json.loads(json.dumps(asdict(ctrl.ifc))) == rec["ifc_gains"]
    else:
        assert ctrl.ifc is None and rec["ifc_gains"] is None


def test_fieldcap_through_the_grammar_scores_what_the_search_scored():
    """`inverse-dynamics-ifc-field-capped` in the field env's residual mode (zero residual)
    returns what the search's score() gives its stored gains, Omega and cap."""
    from baselines.tuning import env_id_of, score, tuned_setting

    g, om, cap = tuned_setting("tracking", "invdyn", True, gain_set="fieldcap")
    assert cap is not None and np.all(cap < LIMIT)  # the search chose k < 1 here
    eid = env_id_of("tracking", "fieldcap")
    want = score("tracking", "invdyn", g, om, (12,), env_id=eid, torque_cap=cap)["return"][0]
    env = gym.make(eid, action_mode="residual", controller="inverse-dynamics-ifc-field-capped")
    assert env.unwrapped.cfg.controller == "invdyn+ifc@fieldcap"
    np.testing.assert_array_equal(env.unwrapped._core.ctrl.torque_cap, cap)
    env.reset(seed=12)
    total, done = 0.0, False
    while not done:
        _, r, term, trunc, _ = env.step(np.zeros(6))
        total, done = total + r, term or trunc
    assert total == pytest.approx(want, rel=1e-12)
