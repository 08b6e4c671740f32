"""The notebooks in notebooks/ run end to end on their small budget, and their numbers are sane.

Each notebook reads ``OWMR_NB_BUDGET`` (``small`` here) and prints, in its last
code cell (tagged ``results``), one line ``OWMR_RESULTS {json}`` with the key
numbers of the run; the tests execute the notebook with nbclient (kernel
python3, working directory notebooks/) and check those numbers against
properties that a broken env, controller, trainer or evaluation would violate.

Deselect with ``-m "not notebooks"`` (they take about a minute together).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

pytestmark = pytest.mark.notebooks

ROOT = Path(__file__).resolve().parents[1]
NB_DIR = ROOT / "notebooks"
NOTEBOOKS = ("quickstart", "reproduction", "train_ppo", "energy_comparison")
MARK = "OWMR_RESULTS "


def _results(nb) -> dict:
    """The JSON printed by the cell tagged ``results``."""
    cells = [c for c in nb.cells if "results" in c.get("metadata", {}).get("tags", [])]
    assert len(cells) == 1, "a notebook needs exactly one code cell tagged 'results'"
    text = "".join(o.get("text", "") for o in cells[0].outputs if o.output_type == "stream")
    lines = [ln for ln in text.splitlines() if ln.startswith(MARK)]
    assert len(lines) == 1, f"the results cell printed no single {MARK!r} line: {text[:300]!r}"
    return json.loads(lines[0][len(MARK) :])


def _execute(name: str, monkeypatch: pytest.MonkeyPatch) -> dict:
    """Execute notebooks/NAME.ipynb in memory on the small budget; its results dict."""
    monkeypatch.setenv("OWMR_NB_BUDGET", "small")
    # the kernel inherits the environment: make the source tree importable without an install
    pp = os.environ.get("PYTHONPATH")
    monkeypatch.setenv("PYTHONPATH", str(ROOT) + (os.pathsep + pp if pp else ""))
    nb = nbformat.read(NB_DIR / f"{name}.ipynb", as_version=4)
    client = nbclient.NotebookClient(
        nb,
        timeout=600,
        kernel_name="python3",
        record_timing=False,
        resources={"metadata": {"path": str(NB_DIR)}},
    )
    client.execute()  # raises CellExecutionError (with the traceback) if any cell fails
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in errors if o.output_type == "error"]
    res = _results(nb)
    assert res["budget"] == "small"
    return res


# --------------------------------------------------------------------------- committed files
@pytest.mark.parametrize("name", NOTEBOOKS)
def test_committed_with_outputs(name):
    """The committed notebook is executed in order (every code cell has a count and the
    counts increase) and carries its results line, from the small budget (no kernel run)."""
    nb = nbformat.read(NB_DIR / f"{name}.ipynb", as_version=4)
    nbformat.validate(nb)
    counts = [c.execution_count for c in nb.cells if c.cell_type == "code"]
    assert None not in counts, "a code cell was not executed"
    assert counts == sorted(counts) and len(set(counts)) == len(counts)
    res = _results(nb)
    assert res["budget"] == "small"
    md = " ".join(c.source for c in nb.cells if c.cell_type == "markdown")
    assert "OWMR_NB_BUDGET=small" in md, "a markdown cell must say which budget made the outputs"


# --------------------------------------------------------------------------- execution
def test_quickstart(monkeypatch):
    r = _execute("quickstart", monkeypatch)
    assert r["same_seed_same_start"] is True
    assert r["steps"] == 250  # 5 s at dt = 0.02 s, no early termination
    # the reward is the sum of its info terms (each already weighted and signed)
    assert r["reward_terms_max_abs_diff"] < 1e-9
    # the IFC (eq. 19) cuts the internal-force integral of PD+ (measured ~3x in 5 s)
    assert 0 < r["fcs_integral_pdplus_ifc"] < 0.5 * r["fcs_integral_pdplus"]
    h, w, c = r["frame_shape"]
    assert c == 3 and h >= 100 and w >= 100
    assert r["frame_std"] > 1.0  # the frame shows something, not a blank canvas
    # motor work over 0.5 s (RK4, h = 1 ms) equals the change of kinetic energy
    assert r["energy_balance_rel_error"] < 1e-6


def test_reproduction(monkeypatch):
    r = _execute("reproduction", monkeypatch)
    assert r["durations"] == {"regulation": 20.0, "tracking": 20.0}
    assert r["energy_index_is_tau_sq"] is True
    for plant in ("full", "compact"):
        g = lambda key, plant=plant: r[f"{plant}/{key}"]  # noqa: E731
        # V-A.4: the IFC lowers the internal-force integral in regulation (measured ~5x)
        assert g("regulation/pdplus+ifc/f_cs_integral") < 0.5 * g("regulation/pdplus/f_cs_integral")
        # V-A.3 and V-A.2 hold in the first 20 s on both plants
        assert g("regulation/pdplus+ifc/energy_integral") < g("regulation/pdplus/energy_integral")
        assert g("regulation/pdplus+ifc/peak_speed") < g("regulation/pdplus/peak_speed")
        # regulation is under way from ||e(0)|| = |(5, 4, pi)| = 7.13, tracking has converged
        assert g("regulation/pdplus/final_error") < math.hypot(5.0, 4.0, math.pi)
        assert g("tracking/invdyn/final_error") < 0.1
        # the claims lists are the claims module's output for this plant, per force source
        assert {"V-A.3", "V-A.4"} <= set(g("measured/claims_holding"))
        assert {"V-A.3", "V-A.4"} <= set(g("estimated/claims_holding"))
        # the eq. (7) estimate also cuts the regulation internal force (measured ~5x)
        ifc_est = g("regulation/pdplus+ifc-est/f_cs_integral")
        assert ifc_est < 0.5 * g("regulation/pdplus/f_cs_integral")
    # on the full plant the two readings of the IFC's force are different controllers
    a = r["full/tracking/invdyn+ifc/energy_integral"]
    b = r["full/tracking/invdyn+ifc-est/energy_integral"]
    assert abs(a - b) > 1e-3 * a


def test_train_ppo(monkeypatch):
    r = _execute("train_ppo", monkeypatch)
    assert r["num_timesteps"] == r["timesteps_requested"] == 8192
    assert {"model.zip", "vecnormalize.json", "config.json"} <= set(r["files"])
    assert r["action_mode"] == "residual"
    # every policy saw the same episodes
    seeds = list(r["episode_seeds"].values())
    assert all(s == seeds[0] for s in seeds) and len(seeds[0]) == r["eval_episodes"]
    # the frozen agent is deterministic, and returns add up from the reward terms
    assert r["agent_eval_repeatable"] is True
    assert r["return_terms_max_abs_diff"] < 1e-6
    s = r["summary"]
    base = r["base_policy"]  # the controller the residual agent adds to (from the YAML)
    assert base in s and "PPO (trained here)" in s
    assert {"pd-plus-ifc", "inverse-dynamics-ifc"} <= set(s)
    for m in s.values():
        assert all(math.isfinite(v) for v in m.values())
        assert m["return"] < 0 and m["failures"] == 0
    pd_plus = s.get("pd-plus") or s["pd-plus (residual base)"]
    assert s["pd-plus-ifc"]["internal_force_integral"] < pd_plus["internal_force_integral"]
    # two PPO updates leave a residual agent close to the controller it adds to (its mean
    # residual starts at ~0): a wrong base controller or action scaling would show here
    ppo, ref = s["PPO (trained here)"]["return"], s[base]["return"]
    assert abs(ppo - ref) < 0.1 * abs(ref)
    # the learning curve is the evaluation log's mean per point; a line per reference
    assert r["curve_timesteps"] == [2048, 4096, 6144, 8192]
    assert r["curve_mean"] == pytest.approx(r["eval_log_mean"], rel=1e-12)
    lines = r["reference_lines"]
    assert base.split(" (")[0] in lines and all(math.isfinite(v) and v < 0 for v in lines.values())
    # the benchmark's committed learning curves, read back as owmr plot wrote them
    files = sorted((ROOT / "docs" / "benchmark").glob("*/curves/*.json"))
    assert len(r["benchmark_curves"]) == len(files) >= 1
    for f in files:
        c, got = (
            json.loads(f.read_text()),
            r["benchmark_curves"][f"{f.parent.parent.name}/{f.stem}"],
        )
        assert got["final_mean"] == round(c["mean"][-1], 1) and got["seeds"] == len(c["runs"])
        assert got["best_reference_return"] == round(max(c["references"].values()), 1)
        assert got["verdict"] == c["flatness"]["verdict"]


def test_energy_comparison(monkeypatch):
    from agents.compare import pretrained_agents

    r = _execute("energy_comparison", monkeypatch)
    # the traces' integral of tau^T tau equals the table's energy index
    assert r["cumulative_vs_summary_max_rel_diff"] < 1e-9
    lams = r["lambdas"]
    for task in ("regulation", "tracking"):
        rows = {k.split("/", 1)[1]: v for k, v in r.items() if k.startswith(task + "/")}
        front = rows.pop("pareto_front")
        assert front and set(front) <= set(rows)
        seeds = [v["seeds"] for v in rows.values()]
        assert all(s == list(range(r["seeds"])) for s in seeds)  # same episodes for all
        for name in ("pd-plus", "pd-plus-ifc", "inverse-dynamics", "inverse-dynamics-ifc"):
            assert rows[name]["kind"] == "controller"
        assert sum(v["kind"] == "null-space" for v in rows.values()) == len(lams)
        # every pretrained agent of the task is in the comparison (none is fine too)
        n_agents = len(pretrained_agents(task))
        assert sum(v["kind"] == "agent" for v in rows.values()) == n_agents
    reg = {k.split("/", 1)[1]: v for k, v in r.items() if k.startswith("regulation/")}
    assert reg["pd-plus-ifc"]["internal_force_integral"] < reg["pd-plus"]["internal_force_integral"]
    lo, hi = reg[f"null-space λ={min(lams):g}"], reg[f"null-space λ={max(lams):g}"]
    # the sweep trades internal force for energy: lambda = 0 has less f_cs and more tau^T tau
    assert lo["internal_force_integral"] < hi["internal_force_integral"]
    assert lo["energy_index"] > hi["energy_index"]
    # large lambda is the min-norm torque of PD+'s motion part: about PD+'s own energy
    assert (
        abs(hi["energy_index"] - reg["pd-plus"]["energy_index"])
        < 0.02 * reg["pd-plus"]["energy_index"]
    )
