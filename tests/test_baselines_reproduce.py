"""``owmr reproduce``: metrics, step-size insensitivity, outputs (short horizons)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.cli import build_parser
from baselines import reproduce as rp


def test_settle_definition():
    t = np.arange(6.0)
    assert rp._settle(t, np.array([5, 3, 0.5, 2, 0.1, 0.05]), 1.0) == 4.0
    assert rp._settle(t, np.array([0.1] * 6), 1.0) == 0.0
    assert rp._settle(t, np.array([0.1, 0.1, 0.1, 0.1, 0.1, 2]), 1.0) is None


@pytest.fixture(scope="module")
def short_runs():
    """The paper's rows on the full plant for 20 s with 1 and 2 RK4 substeps per period."""
    rows = rp.PAPER_ROWS
    out = {}
    for sub in (1, 2):
        res = rp.run_batch(rows, "full", 0.01, [20.0] * len(rows), substeps=sub)
        out[sub] = {("full", *k): v for k, v in zip(rows, res, strict=True)}
    return out


def test_metrics_add_up_from_the_trajectory(short_runs):
    tr, m = short_runs[1][("full", "regulation", "pdplus+ifc")]
    assert m["energy_integral"] == pytest.approx(np.sum(np.sum(tr.tau**2, -1)) * 0.01)
    fn = np.linalg.norm(tr.f_cs, axis=-1)
    assert m["f_cs_integral"] == pytest.approx(np.sum(fn) * 0.01)
    assert m["f_cs_peak"] == pytest.approx(np.max(fn))
    e = rp.posture_error(tr, rp.TASKS["regulation"].reference())
    assert m["final_error"] == pytest.approx(np.linalg.norm(e[-1]))
    assert m["rms_error"] <= np.max(np.linalg.norm(e, axis=-1))
    assert m["peak_speed"] == pytest.approx(np.max(np.hypot(tr.xi_dot[:, 0], tr.xi_dot[:, 1])))
    assert m["duration"] == pytest.approx(20.0)


def test_halving_the_step_changes_no_reported_number_by_more_than_1_percent(short_runs):
    """The RK4 step halved at the same control period (0.01 s): every metric within 1 %,
    including the tracking transient (speeds over 2 m/s) of the first 20 s."""
    sc = rp.step_check(short_runs[1], short_runs[2])
    assert set(sc["per_metric"]) <= set(rp.REPORTED)
    assert sc["max_rel_change"] < 0.01, sc


def test_reproduce_writes_json_markdown_and_figures(tmp_path, monkeypatch):
    short = {k: rp.Task(**{**v.__dict__, "duration": 2.0}) for k, v in rp.TASKS.items()}
    monkeypatch.setattr(rp, "TASKS", short)
    data = rp.reproduce(tmp_path, dt=0.01, check_step=False, extras=False, plots=True)
    js = json.loads((tmp_path / "reproduction.json").read_text())
    assert len(js["runs"]) == 8  # 4 rows x 2 plants
    assert {(r["plant"], r["task"], r["controller"]) for r in js["runs"]} == {
        (p, t, c) for p in ("full", "compact") for t, c in rp.PAPER_ROWS
    }
    assert len(js["claims"]) == len(data["claims"]) == 20
    md = (tmp_path / "reproduction.md").read_text()
    for c in js["claims"]:
        assert c["id"] in md
    for r in js["runs"]:  # every number of the JSON table is in the Markdown table
        assert rp._fmt(r["energy_integral"]) in md
    for name in ("regulation_full.png", "tracking_compact.png"):
        png = tmp_path / "figures" / name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"figures/{name}" in md


def test_cli_registers_reproduce_and_rejects_bad_options():
    parser = build_parser()
    args = parser.parse_args(["reproduce", "--out", "x", "--check-step"])
    assert args.func is rp.main and args.check_step and args.out == "x"
    with pytest.raises(SystemExit):
        parser.parse_args(["reproduce", "--bogus"])


def test_unknown_task_or_controller_raise():
    with pytest.raises(ValueError, match="task"):
        rp.run_scenario("parking", "pdplus")
    with pytest.raises(ValueError, match="controller"):
        rp.run_scenario("regulation", "lqr")
    with pytest.raises(ValueError, match="whole number"):
        rp.run_scenario("regulation", "pdplus", duration=0.015)


def test_from_json_bad_files_exit_2_without_traceback(tmp_path, capsys):
    from agents import cli

    assert cli.main(["reproduce", "--out", str(tmp_path), "--from-json"]) == 2
    assert "cannot read" in capsys.readouterr().err
    (tmp_path / "reproduction.json").write_text('{"runs": [{"plant": "full"}]}')
    assert cli.main(["reproduce", "--out", str(tmp_path), "--from-json"]) == 2
    err = capsys.readouterr().err
    assert "not a complete `owmr reproduce` result" in err and "Traceback" not in err
