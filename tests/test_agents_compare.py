"""agents.compare: the benchmark table, CSV, plots and the Pareto front."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from agents.cli import main
from agents.compare import REFERENCE_POLICIES, _aggregate, compare, pareto_front
from agents.evaluate import METRICS, evaluate


def test_pareto_front_is_the_non_dominated_set():
    rng = np.random.default_rng(0)
    for _ in range(20):
        P = rng.random((15, 2))
        P[3] = P[4]  # a duplicate: neither dominates the other
        front = set(pareto_front(P).tolist())
        for i in range(len(P)):
            dominated = any(np.all(P[j] <= P[i]) and np.any(P[j] < P[i]) for j in range(len(P)))
            assert (i in front) == (not dominated)
        f = P[pareto_front(P)]
        assert np.all(np.diff(f[:, 0]) >= 0) and np.all(np.diff(f[:, 1]) <= 0)  # monotone


def test_compare_writes_table_csv_plots(tmp_path):
    pytest.importorskip("matplotlib")
    kw = {"max_episode_steps": 25}
    res = compare(
        "regulation", seeds=2, out=tmp_path, lambdas=(0.0, 1e4), agents=[], env_kwargs=kw, log=None
    )
    names = [r.name for r in res.rows]
    assert names == [*REFERENCE_POLICIES, "null-space λ=0", "null-space λ=10000"]
    for f in (
        "results.md",
        "results.csv",
        "results.json",
        "energy_index.png",
        "cumulative_energy.png",
        "internal_force.png",
        "posture_error.png",
        "pareto.png",
    ):
        assert (tmp_path / f).is_file() and (tmp_path / f).stat().st_size > 0, f
    # every row is the evaluation function's summary on the same seeds
    direct = evaluate("pd-plus-ifc", "regulation", episodes=2, seed=0, env_kwargs=kw)
    row = res.rows[1]
    assert row.mean == direct.summary
    with (tmp_path / "results.csv").open() as fh:
        table = list(csv.DictReader(fh))
    assert [t["policy"] for t in table] == names
    for t, r in zip(table, res.rows, strict=True):
        for k in METRICS:
            assert float(t[f"{k}_mean"]) == pytest.approx(r.mean[k], rel=1e-12, abs=1e-15)
    md = (tmp_path / "results.md").read_text()
    assert all(f"| {r.label} |" in md for r in res.rows)
    js = json.loads((tmp_path / "results.json").read_text())
    assert len(js["episodes"]["pd-plus"]) == 2
    # the sweep: lambda = 0 gives less internal force than min-norm-like lambda = 1e4
    lo, hi = res.rows[4], res.rows[5]
    assert lo.mean["internal_force_integral"] < hi.mean["internal_force_integral"]


def test_aggregate_is_the_mean_over_training_seeds():
    res = [
        evaluate(n, "tracking", episodes=2, seed=0, env_kwargs={"max_episode_steps": 15})
        for n in ("inverse-dynamics", "inverse-dynamics-ifc", "pd-plus")
    ]
    from agents.compare import _row

    rows = [_row(r.policy, "agent", r) for r in res]
    agg = _aggregate("x", rows)
    for k in METRICS:
        assert agg.mean[k] == pytest.approx(np.mean([r.mean[k] for r in rows]))
        lo, hi = agg.ci95[k]
        assert lo <= agg.mean[k] <= hi
    assert agg.n == 3 and agg.kind == "agent-aggregate"


def test_compare_bad_input(tmp_path, capsys):
    with pytest.raises(ValueError, match="seeds"):
        compare("regulation", seeds=0)
    with pytest.raises(ValueError, match="lambdas"):
        compare("regulation", lambdas=(-1.0,))
    with pytest.raises(ValueError, match="unknown task"):
        compare("parking")
    assert main(["compare", "--task", "tracking", "--seeds", "0", "--out", str(tmp_path)]) == 2
    assert "--seeds" in capsys.readouterr().err
    assert (
        main(
            [
                "compare",
                "--task",
                "tracking",
                "--seeds",
                "1",
                "--out",
                str(tmp_path),
                "--agents",
                str(tmp_path / "missing"),
            ]
        )
        == 2
    )
    assert "no such model" in capsys.readouterr().err


def test_terminal_summary_is_compact_and_sorted_by_return(tmp_path, capsys):
    from agents.compare_tables import SUMMARY_COLUMNS, summary_table

    args = ["--seeds", "2", "--out", str(tmp_path), "--lambdas", "0", "--agents", "--no-plots"]
    rc = main(["compare", "--task", "regulation", *args])
    assert rc == 0
    out = capsys.readouterr().out
    assert "|" not in out  # not the ten-column markdown table
    js = json.loads((tmp_path / "results.json").read_text())
    rows = sorted(js["rows"], key=lambda r: -r["mean"]["return"])
    lines = out.strip().splitlines()
    head = next(i for i, ln in enumerate(lines) if ln.lstrip().startswith("#"))
    body = lines[head + 2 : head + 2 + len(rows)]
    labels = [f"{r['policy']} ({r['gains']})" if r["gains"] else r["policy"] for r in rows]
    assert [ln.split("  ")[1].strip() for ln in body] == labels
    for ln, r in zip(body, rows, strict=True):
        m, (lo, hi) = r["mean"]["return"], r["ci95"]["return"]
        assert f"{m:.1f} [{lo:.1f}, {min(hi, 0.0):.1f}]" in ln  # mean with its 95% interval
        assert f"{r['mean']['energy_index']:.4g}" in ln
    for _, header in SUMMARY_COLUMNS:
        assert header in lines[head]
    assert "posture err. RMS" in (tmp_path / "results.md").read_text()  # full table there
    assert f"full tables (every metric): {tmp_path / 'results.md'}" in out
    # a return's interval never reaches above zero
    from agents.compare import Row

    r = Row("x", "controller", 2, {k: -1.0 for k in js["rows"][0]["mean"]}, {})
    r.ci95 = {k: (-3.0, 1.0) for k in r.mean}
    assert "-1.0 [-3.0, 0.0]" in summary_table([r])


def test_paired_statistics_against_the_best_reference(tmp_path):
    """vs_best is paired_difference of the per-episode returns against the best reference
    (the best mean return among the reference rows), its upper bounds clipped; the tuned
    rows are there, labelled; the tables and JSON carry it."""
    from agents.compare import TUNED_POLICIES
    from agents.compare_tables import summary_table
    from agents.stats import paired_difference

    kw = {"max_episode_steps": 20}
    res = compare(
        "tracking",
        seeds=4,
        out=tmp_path,
        lambdas=(0.0,),
        agents=[],
        env_kwargs=kw,
        log=None,
        plots=False,
    )
    names = [r.name for r in res.rows]
    assert all(t in names for t in TUNED_POLICIES)
    assert {r.gains for r in res.rows if r.kind == "controller"} == {"paper gains", "tuned"}
    best = max(res.rows, key=lambda r: r.mean["return"])  # all rows are references here
    assert res.best_reference == best.name and best.vs_best is None
    b = np.array([e["return"] for e in res.results[best.name].episodes])
    for r in res.rows:
        if r is best:
            continue
        a = np.array([e["return"] for e in res.results[r.name].episodes])
        d = paired_difference(a, b)
        assert r.vs_best["mean"] == pytest.approx(d["mean"], rel=1e-12)
        assert r.vs_best["t_low"] == pytest.approx(d["t_low"], rel=1e-12)
        assert r.vs_best["t_high"] == pytest.approx(min(d["t_high"], -b.mean()), rel=1e-12)
        assert r.vs_best["mean"] <= 0.0  # nothing beats the best reference
    js = json.loads((tmp_path / "results.json").read_text())
    assert js["best_reference"] == best.name
    row = next(x for x in js["rows"] if x["policy"] == TUNED_POLICIES[0])
    assert row["gains"] == "tuned" and "t_low" in row["vs_best_reference"]
    md = (tmp_path / "results.md").read_text()
    assert f"Paired differences against the best reference ({best.name})" in md
    assert "pd-plus-tuned (tuned)" in md and "pd-plus (paper gains)" in md
    table = summary_table(res.rows)
    assert "vs best ref" in table and "best ref" in table.splitlines()[2]


def test_seed_statistics_are_the_rliable_aggregates():
    """IQM over (seeds, episodes) and P(agent > reference) per episode, by hand."""
    from scipy.stats import trim_mean

    from agents.compare import seed_statistics

    kw = {"max_episode_steps": 12}
    runs = [
        evaluate(n, "tracking", episodes=4, seed=0, env_kwargs=kw)
        for n in ("inverse-dynamics", "inverse-dynamics-tuned", "pd-plus-tuned")
    ]
    ref = evaluate("pd-plus", "tracking", episodes=4, seed=0, env_kwargs=kw)
    st = seed_statistics(runs, ref, reps=200)
    x = np.array([[e["return"] for e in r.episodes] for r in runs])
    y = np.array([e["return"] for e in ref.episodes])
    assert st["iqm"] == pytest.approx(min(trim_mean(x, 0.25, axis=None), 0.0), rel=1e-12)
    assert st["iqm_low"] <= st["iqm"] <= st["iqm_high"] <= 0.0
    poi = np.mean((x > y).mean(axis=0) + 0.5 * (x == y).mean(axis=0))
    assert st["poi"] == pytest.approx(poi, rel=1e-12)
    assert st["seeds"] == 3 and st["episodes"] == 4
    one = seed_statistics(runs[:1], ref, reps=200)
    assert np.isnan(one["iqm_low"]) and np.isnan(one["poi_high"])


def test_pareto_labels_never_overlap_and_stay_inside():
    """Crowded markers (coinciding policies) get labels that overlap neither each other nor
    a marker, inside the axes box."""
    from agents.compare_plots import _spread

    rng = np.random.default_rng(1)
    pts = np.vstack([rng.normal(300, 4, (10, 2)), rng.uniform(50, 550, (6, 2))])
    sizes = np.column_stack([rng.uniform(8, 30, len(pts)), np.full(len(pts), 12.0)])
    box = (0.0, 0.0, 600.0, 600.0)
    lab = _spread(pts, sizes, box, 15.0)
    boxes = [(x, y, x + w, y + h) for (x, y), (w, h) in zip(lab, sizes, strict=True)]
    for i, a in enumerate(boxes):
        assert box[0] <= a[0] and a[2] <= box[2] and box[1] <= a[1] and a[3] <= box[3]
        for b in boxes[i + 1 :]:
            assert not (a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3])
        for x, y in pts:  # no label over a marker (half-size 0.45 * 15)
            m = 0.45 * 15.0
            assert not (a[0] < x + m and x - m < a[2] and a[1] < y + m and y - m < a[3])


def test_compare_scores_on_the_latest_version_and_labels_older_agents():
    """Without env_id every policy runs on the task's latest env (not the one the shipped
    v0 agents recorded); an agent trained elsewhere says so in its label."""
    from agents.policies import ENV_IDS

    kw = {"max_episode_steps": 10}
    res = compare("regulation", seeds=1, lambdas=(), agents=["sac"], env_kwargs=kw, log=None,
                  plots=False)  # fmt: skip
    assert res.env_id == ENV_IDS["regulation"] == "owmr_gym/Regulation-v2"
    (agent,) = [r for r in res.rows if r.kind == "agent"]
    assert "trained on Regulation-v0" in agent.name  # the shipped SAC is a v0 agent
    assert res.results[agent.name].env_id == "owmr_gym/Regulation-v2"


def test_field_env_adds_the_field_tuned_references(tmp_path):
    """On a field env the comparison holds the references to gains searched there too
    (`-field-tuned` and `-field-capped`, labelled), and such a row is that controller's own
    evaluation."""
    from agents.compare import (
        FIELD_CAPPED_POLICIES,
        FIELD_POLICIES,
        FIELD_TUNED_POLICIES,
        TUNED_POLICIES,
        reference_policies,
    )
    from owmr_gym.tasks import FIELD_IDS

    assert reference_policies("owmr_gym/Tracking-v2") == REFERENCE_POLICIES
    assert reference_policies(None) == REFERENCE_POLICIES
    assert reference_policies(FIELD_IDS["tracking"]) == REFERENCE_POLICIES + FIELD_POLICIES
    eid = FIELD_IDS["tracking"]
    kw = {"max_episode_steps": 15}
    res = compare(
        "tracking", seeds=2, out=None, lambdas=(0.0,), agents=[], env_kwargs=kw, log=None,
        env_id=eid, plots=False,
    )  # fmt: skip
    gains = {r.name: r.gains for r in res.rows if r.kind == "controller"}
    assert {gains[n] for n in FIELD_TUNED_POLICIES} == {"field-tuned"}
    assert {gains[n] for n in FIELD_CAPPED_POLICIES} == {"field-capped"}
    assert {gains[n] for n in TUNED_POLICIES} == {"tuned"}
    name = "inverse-dynamics-field-tuned"
    one = evaluate("invdyn@field", "tracking", 2, 0, env_kwargs=kw, env_id=eid)
    got = [e["return"] for e in res.results[name].episodes]
    assert got == [e["return"] for e in one.episodes]
    tuned = [e["return"] for e in res.results["inverse-dynamics-tuned"].episodes]
    assert got != tuned  # another gain set, another controller


def test_agent_labels_name_the_configuration():
    """Two configurations in one mode (e.g. two null-space YAMLs) must not share a label:
    the label carries the hyperparameter file's stem, and seeds of one configuration
    group into one aggregate (the label up to ' (')."""
    from types import SimpleNamespace

    from agents.compare_agents import agent_label as _agent_label

    def pol(hp, seed, env_id="owmr_gym/TrackingField-v0"):
        kw = {"action_mode": "residual", "controller": "invdyn@tuned", "residual_space": "null"}
        cfg = {"algo": "ppo", "seed": seed, "hyperparams_file": hp}
        return SimpleNamespace(env_kwargs=kw, config=cfg, env_id=env_id)

    a = _agent_label(pol("/x/ppo_null.yml", 0), "tracking", "owmr_gym/TrackingField-v0")
    b = _agent_label(pol("/y/ppo_null_quiet.yml", 0), "tracking", "owmr_gym/TrackingField-v0")
    c = _agent_label(pol("/x/ppo_null.yml", 1), "tracking", "owmr_gym/TrackingField-v0")
    assert a == "PPO null-space residual on invdyn@tuned [ppo_null] (seed 0)"
    assert a != b and a.split(" (")[0] == c.split(" (")[0] != b.split(" (")[0]
    d = _agent_label(pol(None, 2, "owmr_gym/Tracking-v2"), "tracking", "owmr_gym/TrackingField-v0")
    assert d == "PPO null-space residual on invdyn@tuned (seed 2, trained on Tracking-v2)"
