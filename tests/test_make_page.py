"""docs/benchmark/make_page.py reads each agent configuration's training seeds and base
controller from the interface compare records in results.json, never from the labels; a
results.json without the interface is refused with the file and the command to rewrite it."""

from __future__ import annotations

import copy
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from agents.compare import CONFIGURATION_FIELDS, INTERFACE_SCHEMA
from agents.stats import paired_difference

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def mp():
    spec = importlib.util.spec_from_file_location("make_page", REPO / "docs/benchmark/make_page.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


RNG = np.random.default_rng(0)
E = 12  # episodes
RETURNS = {
    "inverse-dynamics": RNG.normal(-200, 20, E),
    "inverse-dynamics-tuned": RNG.normal(-150, 20, E),  # the best reference
    "pd-plus": RNG.normal(-400, 20, E),
    "pd-plus-tuned": RNG.normal(-300, 20, E),
    # seeds of the null-space configuration, and one more agent whose label lies
    "agent A": RNG.normal(-160, 20, E),
    "agent B": RNG.normal(-170, 20, E),
    "PPO residual on pdplus [x] (seed 9)": RNG.normal(-900, 20, E),
}
AGG = "PPO residual on pdplus [x], 2 training seeds"  # an edited label: says pdplus


def _iface(ctrl, seed, agg, **kw):
    return {"algo": "ppo", "action_mode": "residual", "controller": ctrl,
            "residual_space": "null", "residual_scale": 1.0, "residual_base": "raw",
            "blend_controller": None, "hyperparams": "ppo_null",
            "frame_stack": 1,
            "trained_env_id": "owmr_gym/Tracking-v2", "seed": seed,
            "env_kwargs": {"action_mode": "residual", "controller": ctrl, **kw},
            "configuration": "PPO null-space residual on invdyn@tuned [ppo_null]",
            "aggregate": agg}  # fmt: skip


def _row(name, kind, interface=None, members=None):
    m = float(np.mean(RETURNS[name])) if name in RETURNS else -100.0
    return {"policy": name, "kind": kind, "gains": "", "n": E, "lambda": None, "detail": "",
            "mean": {"return": m}, "ci95": {"return": [m - 1, m + 1]},
            "vs_best_reference": None, "across_seeds": None, "interface": interface,
            "members": members}  # fmt: skip


def synthetic() -> dict:
    """Labels that mislead: the aggregate's name says "on pdplus" and its members' labels
    share nothing with it, while a non-member agent's label starts like the aggregate's.
    The interface says: members agent A and B, residual on invdyn@tuned."""
    rows = [_row(n, "controller") for n in list(RETURNS)[:4]]
    rows += [
        _row("agent A", "agent", _iface("invdyn@tuned", 0, AGG)),
        _row("agent B", "agent", _iface("invdyn@tuned", 1, AGG)),
        _row("PPO residual on pdplus [x] (seed 9)", "agent", _iface("pdplus", 9, None)),
    ]
    agg = _iface("invdyn@tuned", None, None)
    agg = {k: agg[k] for k in (*CONFIGURATION_FIELDS, "configuration")}
    rows.append(_row(AGG, "agent-aggregate", agg, ["agent A", "agent B"]))
    eps = {
        n: [{"return": float(x), "seed": i} for i, x in enumerate(r)] for n, r in RETURNS.items()
    }
    eps[AGG] = []
    return {"task": "tracking", "env_id": "owmr_gym/Tracking-v2", "seeds": E,
            "scenario": "random", "best_reference": "inverse-dynamics-tuned",
            "interface_schema": INTERFACE_SCHEMA, "rows": rows, "episodes": eps}  # fmt: skip


def _cells(table: str) -> list[list[str]]:
    body = [ln for ln in table.splitlines() if ln.startswith("| ") and "---" not in ln][1:]
    return [[c.strip() for c in ln.strip("|").split("|")] for ln in body]


def _paired(a, ref):
    d = paired_difference(a, RETURNS[ref])
    return f"{d['mean']:+.1f} [{d['t_low']:+.1f}, {d['t_high']:+.1f}]"


def test_base_table_groups_and_picks_the_base_by_the_interface(mp):
    (row,) = _cells(mp.base_table(synthetic()))
    a = np.mean([RETURNS["agent A"], RETURNS["agent B"]], axis=0)  # the members only
    assert row[0] == "PPO null-space residual on invdyn@tuned [ppo_null]"  # its configuration
    assert row[1] == "2"
    assert row[2] == "inverse-dynamics-tuned"  # invdyn@tuned, not the label's pdplus
    assert row[3] == _paired(a, "inverse-dynamics-tuned")
    assert row[4] == f"{np.median(a - RETURNS['inverse-dynamics-tuned']):+.2f}"
    assert row[6] == _paired(a, "inverse-dynamics-tuned")  # also the best reference here
    worst = np.sort(a - RETURNS["inverse-dynamics-tuned"])[:3].sum() / E
    assert row[9] == f"{worst:+.1f}"


def test_base_controller_follows_the_interface_not_the_name(mp):
    """The same rows with the members' interface saying paper-gain inverse dynamics: the
    base column follows (the labels did not change); a residual on a controller with
    gains of its own (controller_kwargs) has no reference row."""
    js = synthetic()
    for r in js["rows"]:
        if r["policy"] in ("agent A", "agent B"):
            r["interface"]["controller"] = "invdyn"
    (row,) = _cells(mp.base_table(js))
    a = np.mean([RETURNS["agent A"], RETURNS["agent B"]], axis=0)
    assert row[2] == "inverse-dynamics" and row[3] == _paired(a, "inverse-dynamics")
    for r in js["rows"]:
        if r["policy"] == "agent A":
            r["interface"]["env_kwargs"]["controller_kwargs"] = {"gains": [1, 2, 3]}
    (row,) = _cells(mp.base_table(js))
    assert row[2] == "n/a" and row[3] == "n/a"


def test_headline_points_members_to_their_aggregate(mp):
    js = synthetic()
    for r in js["rows"]:
        if r["kind"].startswith("agent"):
            d = {"mean": -1.0, "t_low": -2.0, "t_high": 0.0, "boot_low": -2.0, "boot_high": 0.0}
            r["vs_best_reference"] = {**d, "wins": 1, "n": E}
    lines = {ln.split(" | ")[0][2:]: ln for ln in mp.headline("tracking", js).splitlines()
             if ln.startswith("| ")}  # fmt: skip
    assert "(see the aggregate row)" in lines["agent A"]
    assert "(see the aggregate row)" in lines["agent B"]
    assert "(see the aggregate row)" not in lines["PPO residual on pdplus [x] (seed 9)"]


def test_results_without_the_interface_are_refused(mp, tmp_path):
    old = synthetic()
    del old["interface_schema"]
    for r in old["rows"]:
        del r["interface"], r["members"]
    f = tmp_path / "tracking" / "results.json"
    f.parent.mkdir()
    f.write_text(json.dumps(old))
    cmd = (f"owmr compare --task tracking --env-id owmr_gym/Tracking-v2 --seeds {E} "
           f"--agents MODEL ... --out {f.parent}")  # fmt: skip
    for call in (lambda: mp.load_results(f), lambda: mp.base_table(old, f),
                 lambda: mp.headline("tracking", old, f)):  # fmt: skip
        with pytest.raises(ValueError) as exc:
            call()
        assert str(f) in str(exc.value) and cmd in str(exc.value)
    # the schema marker alone is not enough: an agent row without its interface
    half = synthetic()
    half["rows"][4]["interface"] = None
    with pytest.raises(ValueError, match="'agent A'"):
        mp.base_table(half, f)
    # nor members the agent rows do not confirm
    bad = synthetic()
    bad["rows"][-1]["members"] = ["agent A", "PPO residual on pdplus [x] (seed 9)"]
    with pytest.raises(ValueError, match="does not say it belongs there"):
        mp.base_table(bad, f)
    assert mp.base_table(copy.deepcopy(synthetic()), f)  # the intact file is read


def _headroom(field, rigid, mu, policy="inverse-dynamics-tuned", env_id="owmr_gym/Tracking-v2"):
    arms = {"field": {}, "rigid wheels": {"contact": "rigid"}}
    d = paired_difference(rigid, field)
    return {
        "command": "python docs/benchmark/headroom.py --episodes 12", "env_id": env_id,
        "policy": policy, "episodes": len(field), "arms": arms,
        "mean_return": {"field": float(np.mean(field)), "rigid wheels": float(np.mean(rigid))},
        "vs_field": {"rigid wheels": {**{k: d[k] for k in ("mean", "t_low", "t_high", "wins",
                                                          "n")}, "median": 0.0}},
        "returns": {"field": list(field), "rigid wheels": list(rigid)}, "mu": list(mu),
    }  # fmt: skip


def test_headroom_table_reads_its_file_and_refuses_a_stale_one(mp, tmp_path, monkeypatch):
    """The headroom rows are the file's; the slippery-floor share is computed from its
    per-episode returns and mu; a file for other episodes or another best reference (a
    re-scored page) is refused, naming the script."""
    js = synthetic()
    field = [e["return"] for e in js["episodes"]["inverse-dynamics-tuned"]]
    gain = np.arange(1.0, E + 1.0)  # episode i gains i + 1
    mu = np.linspace(0.8, 0.15, E)  # the last episodes are the most slippery
    d = tmp_path / "benchmark" / "sec"
    d.mkdir(parents=True)
    monkeypatch.setattr(mp, "DOCS", tmp_path)
    assert mp.headroom_table("sec", js) is None  # no file: no section
    f = d / "headroom.json"
    f.write_text(json.dumps(_headroom(field, list(np.add(field, gain)), mu)))
    text = mp.headroom_table("sec", js)
    row = next(line for line in text.splitlines() if line.startswith("| rigid wheels"))
    assert f"{gain.mean():+.1f} [" in row and f"{E} of {E}" in row
    low = gain[-10:].sum()  # the 10 lowest mu are the last 10 episodes
    assert f"carry {low / gain.sum():.0%}" in text and f"({low:+.1f} of {gain.sum():+.1f}" in text
    stale = [*field[:-1], field[-1] + 1.0]  # one episode differs from the page's
    f.write_text(json.dumps(_headroom(stale, list(np.add(stale, gain)), mu)))
    with pytest.raises(ValueError, match=r"re-run python docs/benchmark/headroom\.py"):
        mp.headroom_table("sec", js)
    f.write_text(json.dumps(_headroom(field, field, mu, policy="pd-plus-tuned")))
    with pytest.raises(ValueError, match="computed for pd-plus-tuned"):
        mp.headroom_table("sec", js)


def _structured(js, agents, best_return=None):
    d = paired_difference(RETURNS["agent A"], RETURNS["inverse-dynamics-tuned"])
    keep = ("mean", "t_low", "t_high", "wins", "n", "excludes_zero")
    return {
        "command": "python docs/benchmark/structured.py --sections sec",
        "env_id": js["env_id"], "best_reference": js["best_reference"],
        "best_reference_return": float(np.mean(RETURNS["inverse-dynamics-tuned"]))
        if best_return is None else best_return,
        "episodes": E, "seeds": list(range(E)), "tune_seeds": [10000, 10031],
        "base": js["best_reference"],
        "structures": {"blend": {
            "policy": "blend w=0.75 of invdyn@tuned -> pdplus@tuned", "mean_return": -140.0,
            "env_kwargs": {"controller": "invdyn@tuned"},
            "vs_best_reference": {k: d[k] for k in keep},
            "agents_vs_constant": {a: {"mean_return": -100.0, **{k: d[k] for k in keep}}
                                   for a in agents},
        }},
    }  # fmt: skip


def test_structured_table_reads_its_file_and_refuses_a_stale_one(mp, tmp_path, monkeypatch):
    js = synthetic()
    d = tmp_path / "benchmark" / "sec"
    d.mkdir(parents=True)
    monkeypatch.setattr(mp, "DOCS", tmp_path)
    assert mp.structured_table("sec", js) is None  # no file: no section
    f = d / "structured.json"
    f.write_text(json.dumps(_structured(js, [AGG])))
    text = mp.structured_table("sec", js)
    row = next(line for line in text.splitlines() if line.startswith("| blend"))
    assert _paired(RETURNS["agent A"], "inverse-dynamics-tuned") in row and AGG in row
    wrong_mean = _structured(js, [AGG])
    wrong_mean["structures"]["blend"]["agents_vs_constant"][AGG]["mean_return"] = -99.0
    no_base = _structured(js, [AGG])
    no_base.pop("base")
    for stale in (_structured(js, ["an agent not on the page"]), _structured(js, [AGG], -1.0),
                  wrong_mean, no_base):  # fmt: skip
        f.write_text(json.dumps(stale))
        with pytest.raises(ValueError, match=r"re-run python docs/benchmark/structured\.py"):
            mp.structured_table("sec", js)
    # an aggregate of the structure's space and base that the file leaves out: refused
    f.write_text(json.dumps(_structured(js, [])))
    assert "(none on the page)" in mp.structured_table("sec", js)
    js["rows"][-1]["interface"] = {**js["rows"][-1]["interface"], "residual_space": "blend"}
    with pytest.raises(ValueError, match=r"re-run python docs/benchmark/structured\.py"):
        mp.structured_table("sec", js)


def test_structured_agents_are_the_page_aggregates_of_that_space(monkeypatch):
    """The agents a structure is compared with are the aggregates whose interface has that
    residual space, their per-episode return the mean over the members."""
    monkeypatch.syspath_prepend(str(REPO / "docs/benchmark"))  # as when run as a script
    path = REPO / "docs/benchmark/structured.py"
    spec = importlib.util.spec_from_file_location("structured", path)
    st = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(st)
    js = synthetic()
    assert st._agent_returns(js, "blend") == {}
    got = st._agent_returns(js, "null")
    assert list(got) == [AGG]
    assert list(st._agent_returns(js, "null", "tracking", "invdyn@tuned")) == [AGG]
    assert st._agent_returns(js, "null", "tracking", "invdyn@field") == {}  # another base
    np.testing.assert_allclose(got[AGG], (RETURNS["agent A"] + RETURNS["agent B"]) / 2)
    # the constant policies: blend w is (1 + a) / 2 and cap k is 1 + scale * a
    b = st.structure("blend", "invdyn@tuned", "tracking", 0.75)
    assert b.env_kwargs["blend_controller"] == "pdplus@tuned"
    np.testing.assert_allclose((1 + b.action) / 2, 0.75, rtol=1e-6)
    c = st.structure("cap", "invdyn@field", "tracking", 0.6)
    np.testing.assert_allclose(1 + st.CAP_SCALE * np.minimum(c.action, 0), 0.6, rtol=1e-6)


def test_structured_base_is_the_best_reference_without_a_cap(mp):
    """A capped reference is the cap structure itself: the structures' and the headroom's
    controller is the best reference of any other gain set, even when a capped one scores
    better (agents.compare.best_uncapped, and make_page's copy of the rule agrees)."""
    from agents.compare import best_uncapped

    js = synthetic()
    assert best_uncapped(js) == mp._best_uncapped(js) == "inverse-dynamics-tuned"
    capped = _row("inverse-dynamics-field-capped", "controller")
    capped["gains"], capped["mean"] = "field-capped", {"return": -1.0}
    js["rows"].append(capped)
    assert best_uncapped(js) == mp._best_uncapped(js) == "inverse-dynamics-tuned"


def test_sharpness_table_reads_its_file_and_refuses_a_stale_one(mp, tmp_path, monkeypatch):
    """The rows are the file's steps (cost interval from its mean and se with the t
    quantile of its episodes; the per-direction cost range; slope medians and the count of
    directions over |t| = 2 from its per-direction entries, not from its summary fields);
    a file measured around another best reference or on another env is refused."""
    js = synthetic()
    d = tmp_path / "benchmark" / "sec"
    d.mkdir(parents=True)
    monkeypatch.setattr(mp, "DOCS", tmp_path)
    assert mp.sharpness_table("sec", js) is None  # no file: no section
    slopes = [{"mean": m, "se": 1.0, "t": m} for m in (-3.0, 0.5, 1.0, 2.5)]
    step = {"nu": 0.005, "zero_return": -150.0, "cost": {"mean": -2.0, "se": 0.5, "t": -4.0},
            "cost_by_direction": [-3.5, -1.0, -2.0, -1.5],
            "slopes": slopes, "abs_t_median": 99.0, "abs_t_over_2": 99}  # fmt: skip
    sh = {"command": "python docs/benchmark/sharpness.py --sections sec", "env_id": js["env_id"],
          "best_reference": js["best_reference"], "env_kwargs": {"controller": "invdyn@tuned"},
          "hyperparams": "agents/hyperparams/ars_residual_field.yml", "directions": 4,
          "episodes": 32, "zero_policy_return": -150.0, "steps": {"0.005": step}}  # fmt: skip
    f = d / "sharpness.json"
    f.write_text(json.dumps(sh))
    row = next(r for r in mp.sharpness_table("sec", js).splitlines() if r.startswith("| 0.005"))
    assert row == "| 0.005 | -2.00 [-3.02, -0.98] | -3.50 .. -1.00 | 1.75 | 1.8 | 2 of 4 |"
    for bad in ({"best_reference": "pd-plus-tuned"}, {"env_id": "owmr_gym/TrackingField-v0"}):
        f.write_text(json.dumps({**sh, **bad}))
        with pytest.raises(ValueError, match=r"re-run python docs/benchmark/sharpness\.py"):
            mp.sharpness_table("sec", js)
