"""``owmr reproduce``: runner, metrics, claims as data, loose ends, outputs (short horizons)."""

from __future__ import annotations

import json
import math
import re
from dataclasses import replace

import numpy as np
import pytest

from agents.cli import build_parser
from baselines import reproduce as rp
from baselines.gains import IFCGains
from baselines.ifc import InternalForceFeedback
from baselines.pdplus import PDPlus
from baselines.reproduction import claims as C
from baselines.reproduction import convergence as CV
from baselines.reproduction import loose_ends as L
from baselines.reproduction import runner as R
from baselines.reproduction.metrics import posture_error, settle
from owmr_gym.dynamics import internal_force
from owmr_gym.kinematics import qhat_t, qt_matrix
from owmr_gym.params import RobotParams
from owmr_gym.scenarios import regulation_goal, regulation_start
from owmr_gym.simulate import simulate


def test_settle_definition():
    t = np.arange(6.0)
    assert settle(t, np.array([5, 3, 0.5, 2, 0.1, 0.05]), 1.0) == 4.0
    assert settle(t, np.array([0.1] * 6), 1.0) == 0.0
    assert settle(t, np.array([0.1, 0.1, 0.1, 0.1, 0.1, 2]), 1.0) is None


@pytest.fixture(scope="module")
def short_runs():
    """The paper's six rows (both force sources) on the full plant for 10 s at dt = 0.01 s."""
    res = R.run_batch(R.PAPER_ROWS, "full", 0.01, [10.0] * len(R.PAPER_ROWS))
    return dict(zip(R.PAPER_ROWS, res, strict=True))


def test_metrics_add_up_from_the_trajectory(short_runs):
    tr, m = short_runs[("regulation", "pdplus+ifc")]
    assert m["energy_integral"] == pytest.approx(np.sum(np.sum(tr.tau**2, -1)) * 0.01)
    fn = np.linalg.norm(tr.f_cs, axis=-1)
    assert m["f_cs_integral"] == pytest.approx(np.sum(fn) * 0.01)
    assert m["f_cs_peak"] == pytest.approx(np.max(fn))
    assert m["f_cs_settling_time"] == settle(tr.t[1:], fn, 0.01 * np.max(fn))
    e = posture_error(tr, R.TASKS["regulation"].reference())
    assert m["final_error"] == pytest.approx(np.linalg.norm(e[-1]))
    assert m["initial_error"] == pytest.approx(math.hypot(5.0, 4.0, math.pi))
    assert m["rms_error"] <= np.max(np.linalg.norm(e, axis=-1))
    assert m["peak_speed"] == pytest.approx(np.max(np.hypot(tr.xi_dot[:, 0], tr.xi_dot[:, 1])))
    assert m["peak_torque"] == pytest.approx(np.max(np.abs(tr.tau)))
    late = tr.f_cs[len(tr.t) // 2 :]
    assert m["f_cs_rms_second_half"] == pytest.approx(np.sqrt(np.mean(np.sum(late**2, -1))))
    assert m["duration"] == pytest.approx(10.0)


@pytest.mark.parametrize(
    "row", [("regulation", "pdplus"), ("regulation", "pdplus+ifc"), ("tracking", "invdyn+ifc-est")]
)
def test_batched_rows_equal_single_runs(short_runs, row):
    """A row that shares a batched controller (IFCGains.row_scale 0 for "without IFC")
    has the torques of its own single run."""
    tr, _ = R.run_scenario(*row, duration=10.0)
    np.testing.assert_allclose(short_runs[row][0].tau, tr.tau, rtol=1e-11, atol=1e-12)


def test_force_sources_differ_on_the_full_plant(short_runs):
    a = short_runs[("tracking", "invdyn+ifc")][0].tau
    b = short_runs[("tracking", "invdyn+ifc-est")][0].tau
    assert np.max(np.abs(a - b)) > 1e-3


def test_integration_within_the_period_is_converged(short_runs):
    """DOP853 at rtol RTOL vs 1e-12 (same control period): every metric within 1e-6."""
    rows = [("tracking", "invdyn"), ("tracking", "invdyn+ifc")]  # the fast transient
    tight = R.run_batch(rows, "full", 0.01, [10.0, 10.0], rtol=1e-12)
    for row, (_, m) in zip(rows, tight, strict=True):
        for k in rp.REPORTED:
            from baselines.reproduction.metrics import relative_change

            assert relative_change(short_runs[row][1][k], m[k]) < 1e-6, (row, k)


# --------------------------------------------------------------------------- claims as data
def _m(**kw):
    base = {"energy_integral": 1.0, "f_cs_integral": 1.0, "f_cs_peak": 1.0}
    return {**base, **kw}


def test_claim_check_inequality_margin_and_borderline():
    lt = C.Claim("X", "regulation", "s", "q", lambda a, b: b["energy_integral"] /
                 a["energy_integral"], "<", 0.95, lambda a, b: "")  # fmt: skip
    r = lt.check(_m(), _m(energy_integral=0.5))
    assert r["holds"] and r["value"] == 0.5
    assert r["margin"] == pytest.approx((0.95 - 0.5) / 0.95) and not r["borderline"]
    r = lt.check(_m(), _m(energy_integral=0.96))
    assert not r["holds"] and r["margin"] < 0 and r["borderline"]
    gt = replace(lt, inequality=">", threshold=0.1)
    r = gt.check(_m(), _m(energy_integral=0.3))
    assert r["holds"] and r["margin"] == pytest.approx(2.0)
    nan = replace(lt, value=lambda a, b: math.nan)
    assert nan.check(_m(), _m())["holds"] is False
    with pytest.raises(ValueError, match="inequality"):
        replace(lt, inequality="<=")


def test_a_never_settled_run_fails_a_settling_claim():
    cl = next(c for c in C.CLAIMS if c.id == "V-A.5")
    r = cl.check({"f_cs_settling_time": 10.0}, {"f_cs_settling_time": None})
    assert not r["holds"] and r["value"] == math.inf
    assert cl.check({"f_cs_settling_time": 10.0}, {"f_cs_settling_time": 5.0})["holds"]


def test_evaluate_pairs_rows_by_force_source():
    """Each (plant, force source) column compares the right two rows."""
    runs = {
        ("full", "regulation", "pdplus"): _m(),
        ("full", "regulation", "pdplus+ifc"): _m(energy_integral=0.5),
        ("full", "regulation", "pdplus+ifc-est"): _m(energy_integral=2.0),
    }
    only = tuple(c for c in C.CLAIMS if c.id == "V-A.3")
    meas = C.evaluate(runs, "full", "measured", only)
    est = C.evaluate(runs, "full", "estimated", only)
    assert meas[0]["value"] == 0.5 and meas[0]["holds"]
    assert est[0]["value"] == 2.0 and not est[0]["holds"]
    assert C.evaluate(runs, "compact", "measured", only) == []  # rows missing: skipped


def test_every_claim_evaluates_on_a_run(short_runs):
    runs = {("full", *k): v[1] for k, v in short_runs.items()}
    out = C.evaluate_all(runs)
    assert len(out) == 2 * len(C.CLAIMS)
    assert {c["force_source"] for c in out} == {"measured", "estimated"}
    for c in out:
        assert c["holds"] == (c["margin"] > 0)
        assert math.isfinite(c["value"]) or not c["holds"]


def test_convergence_table_and_verdicts(short_runs):
    m = short_runs[("regulation", "pdplus")][1]

    def runs(e):
        return {("full", "regulation", "pdplus"): m,
                ("full", "regulation", "pdplus+ifc"): {**m, "energy_integral": e * m[
                    "energy_integral"]}}  # fmt: skip

    rows = CV.table({0.01: runs(0.9), 0.005: runs(0.99)}, keys=("energy_integral",))
    r = next(x for x in rows if x["controller"] == "pdplus+ifc")
    assert r["values"] == [0.9 * m["energy_integral"], 0.99 * m["energy_integral"]]
    assert r["change"] == pytest.approx(0.09 / 0.99)
    vd = CV.verdicts({0.01: runs(0.9), 0.005: runs(0.99)})
    assert vd[("V-A.3", "full", "measured")] == [True, False]  # the verdict flips with dt


# --------------------------------------------------------------------------- per-row Omega
def test_row_scale_gives_one_omega_per_robot(short_runs):
    p = RobotParams()
    tr = short_runs[("regulation", "pdplus+ifc")][0]
    k = [50, 120]
    args = (tr.xi[k], tr.zeta[k], tr.xi_dot[k], tr.f[k], tr.tau[k], np.ones((2, 9)), 0.01)
    plain = InternalForceFeedback(IFCGains(), p).torque(*args)[0]
    rows = InternalForceFeedback(IFCGains(row_scale=(1.0, 0.0)), p).torque(*args)[0]
    np.testing.assert_array_equal(rows[0], plain[0])
    np.testing.assert_array_equal(rows[1], 0.0)  # Omega = 0: no IFC torque at all
    with pytest.raises(ValueError, match="one Omega per robot"):
        InternalForceFeedback(IFCGains(row_scale=(1.0, 0.0, 1.0)), p).torque(*args)
    with pytest.raises(ValueError, match="row_scale must be one factor per robot"):
        IFCGains(row_scale=1.0)
    with pytest.raises(ValueError, match="row_scale must be >= 0"):
        IFCGains(row_scale=(1.0, -1.0))
    with pytest.raises(ValueError, match="row_scale needs an IFC"):
        R.make_controller("pdplus", "regulation", row_scale=(1.0,))


def test_omega_moment_entries_have_no_effect():
    """The third column of P_i^T(1:2, :) is zero: Omega's moment entries (every third) do
    not change tau_s, so a closed loop with them at 0 or x100 has the same torques."""
    p = RobotParams()
    taus = []
    for m in (2.0, 0.0, 200.0):
        ifc = IFCGains(Omega=(10.0, 10.0, m) * 3)
        law = PDPlus(params=p, ifc=ifc).as_law(regulation_goal())
        tr = simulate(law, regulation_start(p), 2.0, p, plant="full", disturbance="deadzone")
        taus.append(tr.tau)
    np.testing.assert_allclose(taus[1], taus[0], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(taus[2], taus[0], rtol=1e-12, atol=1e-15)
    # the force entries do act
    law = PDPlus(params=p, ifc=IFCGains(Omega=(5.0, 10.0, 2.0) * 3)).as_law(regulation_goal())
    tr = simulate(law, regulation_start(p), 2.0, p, plant="full", disturbance="deadzone")
    assert np.max(np.abs(tr.tau - taus[0])) > 1e-4


# --------------------------------------------------------------------------- loose ends
def test_eq8_and_eq11_agree_on_internal_forces_and_differ_by_the_motion_part(rng):
    p = RobotParams()
    xi = rng.normal(size=(50, 3))
    f = rng.normal(size=(50, 9))
    QT = qt_matrix(xi, p)
    Q = np.swapaxes(QT, -1, -2)
    f_m = (Q @ np.linalg.solve(QT @ Q, QT @ f[..., None]))[..., 0]
    f_s = f - f_m
    # f in Ker(Q^T): both readings are Qhat^T f
    np.testing.assert_allclose(L.fcs_eq8(f_s, xi, p), internal_force(f_s, xi, p)[2], atol=1e-12)
    # in general: f_cs(11) - f_cs(8) = Pr_s Qhat^T f_m, not zero
    fc_m = np.einsum("...ij,...j->...i", qhat_t(xi, p), f_m)
    prs_fcm = fc_m - np.tile(fc_m.reshape(50, 3, 3).mean(axis=1), 3)
    d = internal_force(f, xi, p)[2] - L.fcs_eq8(f, xi, p)
    np.testing.assert_allclose(d, prs_fcm, atol=1e-12)
    assert np.median(np.linalg.norm(d, axis=-1)) > 1e-3
    # both lie in Ker(Q_c^T): the wheel sum of f_cs is zero
    np.testing.assert_allclose(L.fcs_eq8(f, xi, p).reshape(50, 3, 3).sum(axis=1), 0, atol=1e-12)


def test_third_force_component_is_minus_the_net_steering_torque(short_runs):
    for row in (("regulation", "pdplus+ifc"), ("tracking", "invdyn")):
        assert L.steering_reaction(short_runs[row][0], "deadzone") < 1e-9
    tr = short_runs[("regulation", "pdplus+ifc")][0]
    checks = L.row_checks("full", "regulation", "pdplus+ifc", tr)
    assert checks["omega_moment_effect"] < 1e-12
    assert 0.0 < checks["eq8_vs_eq11"]["median"] <= checks["eq8_vs_eq11"]["max"]


# --------------------------------------------------------------------------- outputs
@pytest.fixture
def short_tasks(monkeypatch):
    short = {k: R.Task(**{**v.__dict__, "duration": 2.0}) for k, v in R.TASKS.items()}
    monkeypatch.setattr(R, "TASKS", short)
    monkeypatch.setattr(rp, "TASKS", short)


def test_reproduce_writes_json_markdown_and_figures(tmp_path, short_tasks):
    data = rp.reproduce(tmp_path, dts=(0.01,), plots=True)
    js = json.loads((tmp_path / "reproduction.json").read_text())
    assert {(r["plant"], r["task"], r["controller"]) for r in js["runs"]} == {
        (p, t, c) for p in ("full", "compact") for t, c in R.PAPER_ROWS
    }
    assert len(js["claims"]) == len(data["claims"]) == 4 * len(C.CLAIMS)
    md = (tmp_path / "reproduction.md").read_text()
    for c in C.CLAIMS:
        assert f"| {c.id} |" in md
    for col in ("full, true f", "full, eq. (7) f", "compact, true f", "compact, eq. (7) f"):
        assert col in md
    assert "Not converged in dt" in md
    for name in ("regulation_full.png", "tracking_compact.png"):
        png = tmp_path / "figures" / name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"figures/{name}" in md
    # the gains are quoted from the run's settings (baselines/gains.py), not restated
    assert "diag(25, 25, 10) per wheel" in md
    js["settings"]["gains"]["ifc_tracking"]["Omega"] = [30.0, 30.0, 10.0] * 3
    # the claims are re-evaluated from the JSON's numbers
    for r in js["runs"]:
        if r["controller"] == "pdplus+ifc":
            r["energy_integral"] = 1e-9
    (tmp_path / "reproduction.json").write_text(json.dumps(js))
    again = rp.render_from_json(tmp_path)
    md = (tmp_path / "reproduction.md").read_text()
    assert "diag(30, 30, 10) per wheel" in md and "diag(25, 25, 10)" not in md
    v = [c for c in again["claims"] if c["id"] == "V-A.3" and c["force_source"] == "measured"]
    assert all(c["holds"] and c["value"] < 1e-8 for c in v)


def test_cli_registers_reproduce_and_rejects_bad_options():
    parser = build_parser()
    args = parser.parse_args(["reproduce", "--out", "x", "--convergence"])
    assert args.func is rp.main and args.convergence and args.out == "x"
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


def test_unwritable_out_fails_before_any_work(tmp_path, capsys):
    """A file where --out's directory should be: one-line error, nothing computed."""
    from agents import cli

    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc = cli.main(["reproduce", "--out", str(blocker / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and "is a file, not a directory" in err
    assert "wrote" not in capsys.readouterr().out


def test_a_cached_rerun_says_how_many_batches_it_read(tmp_path, short_tasks):
    """A rerun with --cache reads every batch back (same numbers) and the page says its
    wall time covers only the batches it computed, not the study."""
    cache = tmp_path / "cache"
    first = rp.reproduce(tmp_path / "a", dts=(0.01,), plots=False, cache=cache)
    st = first["settings"]
    assert st["batches"] >= 2 and st["batches_cached"] == 0
    assert len(list(cache.glob("job-*.pkl"))) == st["batches"]
    again = rp.reproduce(tmp_path / "b", dts=(0.01,), plots=False, cache=cache)
    assert again["settings"]["batches_cached"] == st["batches"]
    assert again["runs"] == first["runs"]
    md = (tmp_path / "b" / "reproduction.md").read_text()
    assert f"all {st['batches']} batches were read from the cache" in md
    assert "batches were read" not in (tmp_path / "a" / "reproduction.md").read_text()
    from baselines.reproduction.report import _cached_note

    assert "2 of 5 batches" in _cached_note({"batches": 5, "batches_cached": 2})
    assert "covers the other 3" in _cached_note({"batches": 5, "batches_cached": 2})
    job = (0.01, "full", [("tracking", "invdyn")], None)
    assert R.cache_path(cache, job) == R.cache_path(cache, job)
    assert R.cache_path(cache, job) != R.cache_path(cache, (0.005, *job[1:]))


def test_a_corrupt_cache_file_names_itself(tmp_path):
    job = (0.01, "full", [("tracking", "invdyn")], None)
    path = R.cache_path(tmp_path, job)
    path.write_bytes(b"\x80\x04not a pickle")
    with pytest.raises(ValueError, match=r"corrupt or from another version.*remove it"):
        R._cached_job(tmp_path, *job, None)
    path.write_bytes(b"")  # truncated
    with pytest.raises(ValueError, match=re.escape(path.name)):
        R._cached_job(tmp_path, *job, None)
