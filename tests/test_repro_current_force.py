"""The reproduction's IFC fed the force at the current torque, the above-cone share and
the convergence study's bookkeeping (issues 14 and 15), on short horizons."""

from __future__ import annotations

import json

import numpy as np
import pytest

from baselines import reproduce as rp
from baselines.ifc import InternalForceFeedback
from baselines.reproduction import convergence as CV
from baselines.reproduction import current_force as CF
from baselines.reproduction import loose_ends as L
from baselines.reproduction import runner as R
from owmr_gym.contact import normal_loads
from owmr_gym.dynamics import forward_dynamics
from owmr_gym.params import RobotParams
from owmr_gym.simulate import simulate


def _now_run(task: str, plant: str, duration: float, dt: float = 0.01):
    """The task's motion controller plus the current-torque IFC, with every period recorded."""
    p = RobotParams()
    tk = R.TASKS[task]
    ref = tk.reference()
    motion = R.make_controller(tk.motion, task, p, dt).as_law(ref)
    ifc = InternalForceFeedback(tk.ifc(), p)
    rec: list[dict] = []
    law = CF.current_force_law(motion, np.array([0]), ifc, p, plant, tk.disturbance, rec)
    s0 = tk.start(p)[None]
    tr = simulate(law, s0, duration, p, dt=dt, plant=plant, disturbance=tk.disturbance,
                  method="dop853", rtol=R.RTOL)  # fmt: skip
    return p, ifc, tr, rec


@pytest.mark.parametrize(
    ("task", "plant"), [("tracking", "full"), ("tracking", "compact"), ("regulation", "full")]
)
def test_current_torque_reading_is_its_own_fixed_point(task, plant):
    """The force fed back equals the plant's force at the applied torque (round-off), and
    the torque added is the library's eq. (19) at that force."""
    p, ifc, tr, rec = _now_run(task, plant, 1.0)
    assert len(rec) == tr.tau.shape[0]
    integral = np.zeros((1, 3 * p.n))
    worst_f = worst_t = 0.0
    for k, r in enumerate(rec):
        s = tr.state[k]
        np.testing.assert_array_equal(r["tau"], tr.tau[k])  # the torque that was applied
        f_plant = forward_dynamics(s, tr.tau[k], p, plant, R.TASKS[task].disturbance).f
        scale = max(1.0, float(np.max(np.abs(f_plant))))
        worst_f = max(worst_f, float(np.max(np.abs(r["f"] - f_plant))) / scale)
        xi, zeta, xd = s[:, :3], s[:, 3 : 3 + 2 * p.n], s[:, 3 + 2 * p.n :]
        tau_prev = tr.tau[k - 1] if k else np.zeros((1, 2 * p.n))
        ts, integral = ifc.torque(xi, zeta, xd, r["f"], tau_prev, integral, 0.01)
        worst_t = max(worst_t, float(np.max(np.abs(ts - r["tau_s"]))) / max(1.0, np.abs(ts).max()))
    assert worst_f < 1e-9
    assert worst_t < 1e-9
    # the dead zone is active here (small torques late in regulation), and one solve
    # nearly always suffices
    assert max(r["sweeps"] for r in rec) <= 3


def test_solve_satisfies_the_piecewise_linear_fixed_point(rng):
    m = 6
    tau_L = RobotParams().tau_L
    for _ in range(200):
        H = 0.3 * rng.standard_normal((4, m, m)) / np.sqrt(m)
        c = 0.05 * rng.standard_normal((4, m))
        tau_m = 0.05 * rng.standard_normal((4, m))
        z, _ = CF.solve(tau_m, c, H, tau_L, "deadzone", tau_m)
        t = tau_m + z
        u = np.sign(t) * np.maximum(np.abs(t) - tau_L, 0.0)
        np.testing.assert_allclose(z, c + np.einsum("...ij,...j->...i", H, u), atol=1e-14)
    z, n = CF.solve(tau_m, c, H, tau_L, "none", tau_m)
    np.testing.assert_allclose(z, c + np.einsum("...ij,...j->...i", H, tau_m + z), atol=1e-14)
    assert n == 1
    with pytest.raises(ValueError, match="disturbance"):
        CF.solve(tau_m, c, H, tau_L, "eq20-literal", tau_m)


def test_current_torque_rows_batched_equal_single_runs_and_differ_from_previous_torque():
    rows = [("tracking", "invdyn"), ("tracking", "invdyn+ifc"), ("tracking", "invdyn+ifc-now")]
    batch = R.run_batch(rows, "full", 0.01, [2.0] * 3)
    single = R.run_scenario("tracking", "invdyn+ifc-now", "full", 0.01, 2.0)
    np.testing.assert_allclose(batch[2][0].tau, single[0].tau, rtol=1e-9, atol=1e-9)
    assert not np.allclose(batch[2][0].tau[1:], batch[1][0].tau[1:])
    assert batch[2][1]["energy_integral"] != batch[1][1]["energy_integral"]


def test_cli_has_the_current_torque_flag():
    from agents.cli import build_parser

    a = build_parser().parse_args(["reproduce", "--current-torque", "--out", "x"])
    assert a.current_torque is True and a.convergence is False
    jobs = rp.plan(((0.01, "full", "tracking"),), now=False)
    assert [r[1] for r in jobs[0][2]] == ["invdyn", "invdyn+ifc", "invdyn+ifc-est"]
    jobs = rp.plan(((0.01, "full", "tracking"),), now=True)
    assert sorted(r[1] for j in jobs for r in j[2]) == sorted(
        ["invdyn", "invdyn+ifc", "invdyn+ifc-est", "invdyn+ifc-now"]
    )


def test_current_torque_is_not_a_controller_of_the_grammar():
    with pytest.raises(ValueError, match="not a controller"):
        R.make_controller("invdyn+ifc-now", "tracking")
    assert R.FORCE_SOURCE["+ifc-now"] == "current"


def test_above_cone_share_is_recomputed_from_the_same_trajectory():
    rows = [("tracking", "invdyn"), ("tracking", "invdyn+ifc-now")]
    res = R._job(0.01, "full", rows, 0.01, L.row_checks)  # keep_dt = dt: the full-rate run
    p = RobotParams()
    N = normal_loads(p)
    for tr, m in res:
        fw = tr.f.reshape(tr.f.shape[0], p.n, 3)
        u = np.hypot(fw[..., 0], fw[..., 1]) / (0.8 * N)
        fu = m["friction_use"]
        assert fu["mu"] == 0.8
        assert fu["share_periods"] == pytest.approx(np.mean(np.any(u > 1.0, axis=-1)), abs=0)
        assert fu["share_wheel_periods"] == pytest.approx(np.mean(u > 1.0), abs=0)
        assert fu["peak"] == pytest.approx(u.max(), rel=1e-14)
        assert fu["time_above"] == pytest.approx(fu["share_periods"] * 252.0)
        # the inverse-dynamics transient needs more than the floor gives (issue 14)
        assert fu["share_periods"] > 0 and fu["first_above"] == pytest.approx(0.01)


def test_table_settled_from_and_converged():
    def runs(v):
        return {("full", "tracking", "invdyn"): {"energy_integral": v}}

    by = {0.01: runs(2.0), 0.005: runs(1.5), 0.0025: runs(1.495), 0.001: runs(1.494)}
    (r,) = CV.table(by, keys=("energy_integral",))
    assert r["dts"] == [0.01, 0.005, 0.0025, 0.001]
    assert r["settled_from"] == 0.005 and r["converged"]
    assert r["change"] == pytest.approx(0.001 / 1.494)
    by[0.0005] = runs(1.4)  # moves by 7 % at the finest halving: not converged
    (r,) = CV.table(by, keys=("energy_integral",))
    assert r["settled_from"] is None and not r["converged"]
    # a row not run at some period gets None there and is judged on its own periods
    by2 = {0.01: runs(1.0), 0.005: {}, 0.001: runs(1.001)}
    (r,) = CV.table(by2, keys=("energy_integral",))
    assert r["values"] == [1.0, None, 1.001] and r["dts"] == [0.01, 0.001] and r["converged"]
    mr = CV.main_runs(by)
    assert mr[("full", "tracking", "invdyn")] == {"energy_integral": 1.4, "dt": 0.0005}
    cl = [{"id": "a", "plant": "full", "force_source": "measured", "dt": d} for d in (0.01, 0.001)]
    assert CV.main_claims(cl) == [cl[1]]


@pytest.fixture
def short_tasks(monkeypatch):
    short = {k: R.Task(**{**v.__dict__, "duration": 1.0}) for k, v in R.TASKS.items()}
    monkeypatch.setattr(R, "TASKS", short)
    monkeypatch.setattr(rp, "TASKS", short)


def test_convergence_study_values_equal_direct_runs_and_page_reports_them(
    tmp_path, short_tasks, monkeypatch
):
    cells = ((0.01, "full", "tracking"), (0.005, "full", "tracking"), (0.01, "full", "regulation"))
    monkeypatch.setattr(rp, "STUDY", cells)
    data = rp.reproduce(tmp_path, convergence=True, plots=False, workers=1)
    js = json.loads((tmp_path / "reproduction.json").read_text())
    assert js["settings"]["current_torque"] is True
    by = {}
    for r in js["runs"]:
        by.setdefault(r["dt"], {})[(r["plant"], r["task"], r["controller"])] = r
    rows = CV.table(by, keys=("energy_integral",))
    direct = R.run_scenario("tracking", "invdyn+ifc-now", "full", 0.005)[1]
    r = next(x for x in rows if x["controller"] == "invdyn+ifc-now")
    assert r["values"][-1] == pytest.approx(direct["energy_integral"], rel=1e-9)
    direct = R.run_scenario("tracking", "invdyn+ifc", "full", 0.01)[1]
    r = next(x for x in rows if x["controller"] == "invdyn+ifc")
    assert r["values"][0] == pytest.approx(direct["energy_integral"], rel=1e-9)
    md = (tmp_path / "reproduction.md").read_text()
    assert "full, true f (current tau)" in md
    assert "## Above the friction cone (rigid plants, mu = 0.8)" in md
    assert "### Which rows are converged" in md
    assert "full tracking at dt = 0.005 s" in md and "full regulation at dt = 0.01 s" in md
    # claims on the main results: tracking at 0.005 s, regulation at 0.01 s
    mc = {(c["id"], c["force_source"]): c["dt"] for c in CV.main_claims(data["claims"])}
    assert mc[("V-B.3", "current")] == 0.005 and mc[("V-A.3", "current")] == 0.01
