"""``owmr reproduce``: the paper's two simulations (Section V), reproduced and checked.

Section V-A: regulation from xi0 = (5, 4, pi), zeta0 = (0, 1, 0, 2, 0, 3) to
xi_r = 0 with PD+ (eq. 13), with and without the IFC (eq. 19), dead-zone
disturbance. Section V-B: tracking of eq. (22) from (2, 2, 0) with inverse
dynamics (eq. 17), with and without the IFC. Each on the full plant (eq. 5,
the physical one) and on the compact one (eq. 6-7, the paper's), with
dt = 0.01 s, one RK4 substep, through :func:`owmr_gym.simulate.simulate`.

The scenario runner :func:`run_scenario` is reusable (the environment tests
compare an env rollout against it). Several rows of one plant run in one
batched :func:`simulate` call (:func:`run_batch`); each row has its own
controller, so the numbers are those of single runs.

Metric definitions (:func:`metrics`; posture error e = xi - xi_r with the
orientation wrapped to (-pi, pi], ||e|| mixes m and rad as the paper's xi_e):

- ``energy_integral``: int tau^T tau dt, the integral of the index (21) [N^2 m^2 s]
- ``f_cs_peak``, ``f_cs_integral``: max_t ||f_cs|| [N], int ||f_cs|| dt [N s]
- ``settling_time``: the earliest t after which ||e|| stays within 2 % of ||e(0)|| [s]
  (``None``: not settled within the run)
- ``f_cs_settling_time``: the earliest t after which ||f_cs|| stays below 0.05 N [s]
- ``final_error``: ||e(T)||; ``rms_error``: sqrt(mean_t ||e||^2) over the run;
  ``max_error_second_half``: max ||e|| over [T/2, T] (the bound after the transient)
- ``peak_speed``: max sqrt(x'^2 + y'^2) [m/s]; ``peak_turn_rate``: max |theta'| [rad/s]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from owmr_gym.checks import check_choice, check_positive
from owmr_gym.dynamics import DISTURBANCES, PLANTS
from owmr_gym.params import RobotParams
from owmr_gym.scenarios import (
    regulation_goal,
    regulation_start,
    tracking_reference,
    tracking_start,
)
from owmr_gym.simulate import Measurement, Trajectory, simulate

from .base import Controller, wrap_angle
from .gains import IFCGains
from .inverse_dynamics import InverseDynamics
from .nullspace import NullSpaceAllocation
from .pdplus import PDPlus
from .tasks import ifc_gains, motion_controller

__all__ = [
    "TASKS",
    "VARIANTS",
    "CONTROLLERS",
    "F_CS_SETTLE",
    "SETTLE_FRACTION",
    "NSA_LAMBDA",
    "make_controller",
    "metrics",
    "run_batch",
    "run_scenario",
    "reproduce",
    "add_parser",
]

SETTLE_FRACTION = 0.02  #: posture settling band, fraction of ||e(0)||
F_CS_SETTLE = 0.05  #: [N] internal-force settling threshold
NSA_LAMBDA = 1.0  #: [(N/(N m))^2] default weight of the null-space allocation rows


@dataclass(frozen=True)
class Task:
    """A scenario of Section V: start state, reference, horizon, motion controller."""

    name: str
    start: Any  # RobotParams -> state (12,)
    reference: Any  # () -> reference callable
    duration: float  # [s]
    motion: str  # default motion controller ("pdplus" or "invdyn": baselines.tasks)
    disturbance: str = "deadzone"

    def ifc(self) -> IFCGains:
        """IFC gains with the section's Omega (:func:`baselines.tasks.ifc_gains`)."""
        return ifc_gains(self.name)


def _motion(task: str) -> str:
    return "pdplus" if motion_controller(task) is PDPlus else "invdyn"


TASKS: dict[str, Task] = {
    # V-A; notes 3: PD+ needs about 200 s
    "regulation": Task(
        "regulation", regulation_start, regulation_goal, 200.0, _motion("regulation")
    ),
    # V-B; one period of eq. (22) is 2 pi 40 s = 251.3 s
    "tracking": Task("tracking", tracking_start, tracking_reference, 252.0, _motion("tracking")),
}

#: controller-name suffix -> description. Names are "<motion><suffix>", motion "pdplus" or "invdyn".
VARIANTS: dict[str, str] = {
    "": "motion controller alone",
    "+ifc": "with the IFC of eq. (19), measured f (paper's scheme)",
    "+ifc-est": "with the IFC fed the eq. (7) estimate (compact model, previous torque)",
    "+ifc-dec": "with the IFC, integral on the controllable subspace and tau_s in Ker(Jbar^T)",
    "+nsa": f"null-space allocation of the motion command (lambda = {NSA_LAMBDA:g})",
}
CONTROLLERS = tuple(m + v for m in ("pdplus", "invdyn") for v in VARIANTS)


def make_controller(
    name: str, task: str, params: RobotParams | None = None, dt: float = 0.01
) -> Controller:
    """The controller ``name`` (one of :data:`CONTROLLERS`) with the gains of ``task``'s section."""
    check_choice(name, "controller", CONTROLLERS)
    tk = TASKS[check_choice(task, "task", tuple(TASKS))]
    motion, _, suffix = name.partition("+")
    suffix = "+" + suffix if suffix else ""
    cls = PDPlus if motion == "pdplus" else InverseDynamics
    ifc = None
    force_source = "measured"
    if suffix.startswith("+ifc"):
        ifc = tk.ifc()
        if suffix == "+ifc-dec":
            ifc = replace(ifc, integral_subspace="controllable", torque_subspace="null")
        if suffix == "+ifc-est":
            force_source = "estimated"
    ctrl = cls(params=params, ifc=ifc, force_source=force_source, dt=dt)
    if suffix == "+nsa":
        return NullSpaceAllocation(ctrl, lam=NSA_LAMBDA)
    return ctrl


def posture_error(traj: Trajectory, reference: Any) -> np.ndarray:
    """e(t_k) = xi - xi_r, orientation wrapped, shape (T+1, 3)."""
    try:  # SinusoidalReference broadcasts over an array of times (T+1, 1, 1)
        xr = np.asarray(reference(traj.t[:, None, None])[0], dtype=float)
        if xr.shape != (len(traj.t), 3):
            raise ValueError
    except (ValueError, TypeError):
        xr = np.array([reference(t)[0] for t in traj.t])
    e = traj.xi - xr
    e[:, 2] = wrap_angle(e[:, 2])
    return e


def _settle(t: np.ndarray, x: np.ndarray, band: float) -> float | None:
    """Earliest t_k with x_j <= band for all j >= k; None if x ends above the band."""
    above = np.nonzero(x > band)[0]
    if above.size == 0:
        return float(t[0])
    k = above[-1] + 1
    return None if k >= len(t) else float(t[k])


def metrics(traj: Trajectory, reference: Any) -> dict[str, Any]:
    """The numbers behind the claims of Section V for one run (definitions: module doc)."""
    dt = float(traj.t[1] - traj.t[0])
    e = posture_error(traj, reference)
    en = np.linalg.norm(e, axis=-1)
    fn = traj.f_cs_norm  # at the end of each step, t_1 ... t_T
    half = len(traj.t) // 2
    return {
        "duration": float(traj.t[-1]),
        "energy_integral": float(np.sum(traj.energy_index) * dt),
        "f_cs_peak": float(np.max(fn)),
        "f_cs_integral": float(np.sum(fn) * dt),
        "settling_time": _settle(traj.t, en, SETTLE_FRACTION * en[0]),
        "f_cs_settling_time": _settle(traj.t[1:], fn, F_CS_SETTLE),
        "final_error": float(en[-1]),
        "final_error_xyz": [float(v) for v in e[-1]],
        "rms_error": float(np.sqrt(np.mean(en**2))),
        "max_error_second_half": float(np.max(en[half:])),
        "peak_speed": float(np.max(np.linalg.norm(traj.xi_dot[:, :2], axis=-1))),
        "peak_turn_rate": float(np.max(np.abs(traj.xi_dot[:, 2]))),
    }


def _row(traj: Trajectory, i: int, steps: int) -> Trajectory:
    return Trajectory(
        t=traj.t[: steps + 1],
        state=traj.state[: steps + 1, i],
        tau=traj.tau[:steps, i],
        f=traj.f[:steps, i],
        f_cs=traj.f_cs[:steps, i],
        energy_index=traj.energy_index[:steps, i],
        kinetic_energy=traj.kinetic_energy[: steps + 1, i],
        work=traj.work[:steps, i],
        params=traj.params,
    )


def _groups(
    rows: list[tuple[str, str]], cp: RobotParams, dt: float, refs: list[Any]
) -> list[tuple[np.ndarray, Any]]:
    """Torque laws for sub-batches of rows: [(row indices, law)].

    Rows of one task with the same motion controller, without IFC ("") or with
    the paper's IFC ("+ifc"), share one batched controller in which a row
    without IFC has Omega = 0: then F_cs = 0 and tau_s = 0 exactly, so the row's
    torque is the motion torque alone (checked against single runs in the
    tests). This halves the controller cost of the paper's rows. Every other
    row gets its own controller.
    """
    out: list[tuple[np.ndarray, Any]] = []
    pending: dict[tuple[str, str], list[int]] = {}
    for i, (task, name) in enumerate(rows):
        motion, _, suffix = name.partition("+")
        if suffix in ("", "ifc"):
            pending.setdefault((task, motion), []).append(i)
        else:
            out.append((np.array([i]), make_controller(name, task, cp, dt).as_law(refs[i])))
    for (task, motion), idx in pending.items():
        ctrl = make_controller(motion + "+ifc", task, cp, dt)
        assert ctrl._ifc is not None
        on = np.array([rows[i][1].endswith("+ifc") for i in idx])
        ctrl._ifc.omega = np.where(on[:, None], ctrl._ifc.omega, 0.0)  # (rows, 3n)
        out.append((np.array(idx), ctrl.as_law(refs[idx[0]])))
    return out


def run_batch(
    rows: list[tuple[str, str]],
    plant: str = "full",
    dt: float = 0.01,
    durations: list[float] | None = None,
    disturbance: str | None = None,
    params: RobotParams | None = None,
    controller_params: RobotParams | None = None,
    substeps: int = 1,
) -> list[tuple[Trajectory, dict[str, Any]]]:
    """Run several (task, controller) rows on one plant in one batched ``simulate``.

    Each row keeps its own controller and reference, so its numbers are those of
    a single run. ``durations`` default to the tasks' horizons; the batch runs
    for the longest and each row is cut to its own. ``disturbance`` defaults
    to the tasks' ("deadzone"; all rows share one). ``params`` is the plant's
    model, ``controller_params`` the controllers' (default: the same).
    ``substeps``: RK4 steps per control period. Returns [(trajectory, metrics)]
    in the order of ``rows``.
    """
    check_choice(plant, "plant", PLANTS)
    dt = check_positive(dt, "dt")
    if not rows:
        raise ValueError("run_batch needs at least one (task, controller) row")
    p = params or RobotParams()
    cp = controller_params or p
    tasks = [TASKS[check_choice(t, "task", tuple(TASKS))] for t, _ in rows]
    durs = [tk.duration for tk in tasks] if durations is None else [float(d) for d in durations]
    if len(durs) != len(rows):
        raise ValueError(f"durations must have one entry per row ({len(rows)}), got {len(durs)}")
    dist = disturbance or tasks[0].disturbance
    if disturbance is None and len({tk.disturbance for tk in tasks}) > 1:
        raise ValueError("rows with different disturbances cannot share a batch")
    check_choice(dist, "disturbance", DISTURBANCES)
    steps = []
    for d in durs:
        k = round(check_positive(d, "duration") / dt)
        if abs(k * dt - d) > 1e-9 * d:
            raise ValueError(f"duration {d} s must be a whole number of periods dt = {dt} s")
        steps.append(k)
    refs = [tk.reference() for tk in tasks]
    groups = _groups(rows, cp, dt, refs)
    s0 = np.stack([tk.start(p) for tk in tasks])
    nb = len(rows)

    t_end = np.array(steps) * dt  # rows are cut at their own horizon

    def law(m: Measurement) -> np.ndarray:
        out = np.zeros((nb, 2 * p.n))
        for idx, lw in groups:
            if m.t >= np.max(t_end[idx]) - 1e-9:
                continue  # past these rows' horizon: their samples are discarded
            mi = Measurement(
                t=m.t, dt=m.dt, state=m.state[idx], xi=m.xi[idx], zeta=m.zeta[idx],
                xi_dot=m.xi_dot[idx], zeta_dot=m.zeta_dot[idx], f=m.f[idx], f_cs=m.f_cs[idx],
                tau_prev=m.tau_prev[idx],
            )  # fmt: skip
            out[idx] = lw(mi)
        return out

    tr = simulate(
        law, s0, max(steps) * dt, p, dt=dt, substeps=substeps, plant=plant, disturbance=dist,
        backend=_plant_backend(plant), method="rk4",
    )  # fmt: skip
    res = []
    for i, k in enumerate(steps):
        tri = _row(tr, i, k)
        res.append((tri, metrics(tri, refs[i])))
    return res


def _plant_backend(plant: str) -> str | None:
    """The compact plant on its numba kernel when numba is there (``"auto"`` keeps it on
    numpy because the kernel's Cholesky solve agrees with LAPACK only to eps * cond(A A^T),
    about 1e-10). On these scenarios the reported numbers agree to about 1e-12 relative
    (measured: every metric of the default run), and the run is 2.4x faster (36 s -> 15 s
    here). ``OWMR_BACKEND=numpy`` still forces the reference."""
    from owmr_gym import backend as _backend

    if plant == "compact" and _backend.get_backend() == "auto" and _backend.numba_available():
        return "numba"
    return None


def run_scenario(
    task: str,
    controller_name: str,
    plant: str = "full",
    dt: float = 0.01,
    duration: float | None = None,
    disturbance: str | None = None,
    params: RobotParams | None = None,
    controller_params: RobotParams | None = None,
    substeps: int = 1,
) -> tuple[Trajectory, dict[str, Any]]:
    """One scenario of Section V: (trajectory, metrics). See :func:`run_batch`.

    task: "regulation" or "tracking"; controller_name: one of :data:`CONTROLLERS`
    (e.g. "pdplus", "pdplus+ifc", "invdyn", "invdyn+ifc"); duration defaults to
    the task's horizon (200 s, 252 s); disturbance to "deadzone".
    """
    return run_batch(
        [(task, controller_name)], plant, dt, None if duration is None else [duration],
        disturbance, params, controller_params, substeps,
    )[0]  # fmt: skip


# --------------------------------------------------------------------------- #
# The reproduction: runs, claims, figures, table
# --------------------------------------------------------------------------- #
PAPER_ROWS = [
    ("regulation", "pdplus"),
    ("regulation", "pdplus+ifc"),
    ("tracking", "invdyn"),
    ("tracking", "invdyn+ifc"),
]
EXTRA_ROWS = [  # beyond the paper's choices, full plant only
    ("regulation", "pdplus+ifc-est"),
    ("regulation", "pdplus+ifc-dec"),
    ("regulation", "pdplus+nsa"),
    ("tracking", "invdyn+ifc-est"),
    ("tracking", "invdyn+ifc-dec"),
    ("tracking", "invdyn+nsa"),
]
REPORTED = (
    "energy_integral", "f_cs_peak", "f_cs_integral", "settling_time", "f_cs_settling_time",
    "final_error", "rms_error", "max_error_second_half", "peak_speed", "peak_turn_rate",
)  # fmt: skip


def run_all(
    dt: float = 0.01, extras: bool = False, substeps: int = 1, workers: int = 1
) -> dict[tuple[str, str, str], Any]:
    """All rows: {(plant, task, controller): (trajectory, metrics)}.

    ``workers`` > 1 runs the full and the compact batch in separate processes (the
    numbers do not change: each batch is the same computation).
    """
    jobs = [(plant, PAPER_ROWS + (EXTRA_ROWS if extras and plant == "full" else []))
            for plant in PLANTS]  # fmt: skip
    if workers > 1:  # one process per plant: the two batches are independent
        import concurrent.futures as cf
        import multiprocessing as mp

        ctx = mp.get_context("spawn" if os.name == "nt" else "fork")
        with cf.ProcessPoolExecutor(min(workers, len(jobs)), mp_context=ctx) as ex:
            futs = [ex.submit(run_batch, rows, plant, dt, None, None, None, None, substeps)
                    for plant, rows in jobs]  # fmt: skip
            results = [f.result() for f in futs]
    else:
        results = [run_batch(rows, plant, dt, substeps=substeps) for plant, rows in jobs]
    out: dict[tuple[str, str, str], Any] = {}
    for (plant, rows), runs in zip(jobs, results, strict=True):
        for (task, ctrl), r in zip(rows, runs, strict=True):
            out[(plant, task, ctrl)] = r
    return out


def lambda_sweep(
    lams: tuple[float, ...] = (0.0, 0.1, 1.0, 10.0, 100.0, 1e4),
    duration: float = 60.0,
    dt: float = 0.01,
) -> list[dict[str, float]]:
    """Null-space allocation of PD+ on the regulation scenario (full plant), one row per lambda.

    Returns [{lam, energy_integral, f_cs_integral, final_error}] for the first ``duration`` s.
    """
    p = RobotParams()
    lam = np.asarray(lams, dtype=float)
    ctrl = NullSpaceAllocation(PDPlus(params=p, dt=dt), lam=lam)
    ref = regulation_goal()
    s0 = np.tile(regulation_start(p), (lam.size, 1))
    tr = simulate(
        ctrl.as_law(ref), s0, duration, p, dt=dt, substeps=1, plant="full", disturbance="deadzone",
        method="rk4",
    )  # one RK4 step per period, as every reproduce run  # fmt: skip
    res = []
    for i, li in enumerate(lam):
        m = metrics(_row(tr, i, tr.tau.shape[0]), ref)
        res.append({"lam": float(li), **{k: m[k] for k in ("energy_integral", "f_cs_integral")}})
    return res


def _ratio(a: float, b: float) -> float:
    return a / b if b else math.inf


def claims(res: dict, plant: str) -> list[dict[str, Any]]:
    """Each claim of Section V checked on ``plant`` with the paper's controllers."""
    g = {k[1:]: v[1] for k, v in res.items() if k[0] == plant}
    ra, rb = g[("regulation", "pdplus")], g[("regulation", "pdplus+ifc")]
    ta, tb = g[("tracking", "invdyn")], g[("tracking", "invdyn+ifc")]
    e0_reg = math.hypot(5.0, 4.0, math.pi)
    out = []

    def add(cid: str, text: str, holds: bool, evidence: str) -> None:
        out.append({"id": cid, "plant": plant, "claim": text, "holds": bool(holds),
                    "evidence": evidence})  # fmt: skip

    add("V-A.1", "the IFC does not affect the stability of the motion controller (regulation)",
        rb["final_error"] < 0.1 * e0_reg and rb["max_error_second_half"] < 0.2 * e0_reg,
        f"final ||e|| {ra['final_error']:.3g} without, {rb['final_error']:.3g} with "
        f"(start {e0_reg:.3g}); max ||e|| over the 2nd half {ra['max_error_second_half']:.3g} / "
        f"{rb['max_error_second_half']:.3g}")  # fmt: skip
    add("V-A.2", "the IFC reduces the overshoot of the speed response (regulation)",
        rb["peak_speed"] < ra["peak_speed"] and rb["peak_turn_rate"] < ra["peak_turn_rate"],
        f"peak speed {ra['peak_speed']:.4g} -> {rb['peak_speed']:.4g} m/s, peak |theta'| "
        f"{ra['peak_turn_rate']:.4g} -> {rb['peak_turn_rate']:.4g} rad/s")  # fmt: skip
    add("V-A.3", "the IFC reduces the energy index int tau^T tau (regulation)",
        rb["energy_integral"] < ra["energy_integral"],
        f"{ra['energy_integral']:.4g} -> {rb['energy_integral']:.4g} "
        f"(x{_ratio(rb['energy_integral'], ra['energy_integral']):.3f})")  # fmt: skip
    add("V-A.4", "internal forces are much larger without the IFC (regulation)",
        rb["f_cs_integral"] < 0.5 * ra["f_cs_integral"] and rb["f_cs_peak"] < ra["f_cs_peak"],
        f"int ||f_cs|| {ra['f_cs_integral']:.4g} -> {rb['f_cs_integral']:.4g} "
        f"(x{_ratio(rb['f_cs_integral'], ra['f_cs_integral']):.3f}), peak "
        f"{ra['f_cs_peak']:.4g} -> {rb['f_cs_peak']:.4g} N")  # fmt: skip
    fa, fb = ra["f_cs_settling_time"], rb["f_cs_settling_time"]
    add("V-A.5", "the internal force converges in both cases, faster with the IFC (regulation)",
        fa is not None and fb is not None and fb < fa,
        f"||f_cs|| < {F_CS_SETTLE} N for good after {_t(fa)} without, {_t(fb)} with")  # fmt: skip
    add("V-B.1", "the trajectory is tracked, errors bounded, with and without the IFC",
        max(ta["max_error_second_half"], tb["max_error_second_half"]) < 0.1,
        f"max ||e|| over the 2nd half {ta['max_error_second_half']:.3g} without, "
        f"{tb['max_error_second_half']:.3g} with")  # fmt: skip
    add("V-B.2", "tracking errors similar with and without the IFC, better transient with it",
        tb["rms_error"] <= ta["rms_error"],
        f"RMS ||e|| {ta['rms_error']:.4g} without, {tb['rms_error']:.4g} with; settling "
        f"{_t(ta['settling_time'])} / {_t(tb['settling_time'])}")  # fmt: skip
    add("V-B.3", "the IFC effectively reduces the energy index integral (tracking)",
        tb["energy_integral"] < ta["energy_integral"],
        f"{ta['energy_integral']:.4g} -> {tb['energy_integral']:.4g} "
        f"(x{_ratio(tb['energy_integral'], ta['energy_integral']):.3f})")  # fmt: skip
    add("V-B.4", "the IFC reduces the internal forces significantly (tracking)",
        tb["f_cs_integral"] < ta["f_cs_integral"] and tb["f_cs_peak"] < ta["f_cs_peak"],
        f"int ||f_cs|| {ta['f_cs_integral']:.4g} -> {tb['f_cs_integral']:.4g} "
        f"(x{_ratio(tb['f_cs_integral'], ta['f_cs_integral']):.3f}), peak "
        f"{ta['f_cs_peak']:.4g} -> {tb['f_cs_peak']:.4g} N")  # fmt: skip
    add("V-B.5", "with the IFC the internal force is not zeroed but fluctuates around zero",
        tb["f_cs_settling_time"] is None,
        f"||f_cs|| < {F_CS_SETTLE} N for good after: {_t(tb['f_cs_settling_time'])}")  # fmt: skip
    return out


def _t(v: float | None) -> str:
    return "never (not settled)" if v is None else f"{v:.4g} s"


def _fmt(v: Any) -> str:
    if v is None:
        return "not settled"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def table_markdown(res: dict) -> str:
    """The metrics of every row as a Markdown table; ``res`` maps (plant, task, controller)
    to (trajectory or None, metrics)."""
    cols = ["plant", "task", "controller", *REPORTED]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for (plant, task, ctrl), (_, m) in res.items():
        lines.append("| " + " | ".join([plant, task, ctrl, *(_fmt(m[k]) for k in REPORTED)]) + " |")
    return "\n".join(lines)


def render_from_json(out: Path) -> dict[str, Any]:
    """Rebuild the claims and ``reproduction.md`` from ``out/reproduction.json`` (no runs).

    The figures already in ``out/figures`` are linked, not redrawn.
    """
    from . import _report

    out = Path(out)
    path = out / "reproduction.json"
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot read {path}: {exc}") from exc
    try:
        res = {(r["plant"], r["task"], r["controller"]): (None, r) for r in data["runs"]}
        data["claims"] = claims(res, "full") + claims(res, "compact")
        table = table_markdown(res)
    except (KeyError, TypeError) as exc:
        raise ValueError(
            f"{path} is not a complete `owmr reproduce` result (missing {exc}); rerun "
            "`owmr reproduce` without --from-json"
        ) from None
    figs = sorted(p.name for p in (out / "figures").glob("*.png"))
    path.write_text(json.dumps(data, indent=1, default=float) + "\n")
    (out / "reproduction.md").write_text(_report.render(data, table, figs))
    return data


def figures(res: dict, out: Path, sweep: list[dict] | None = None) -> list[str]:
    """PNG figures laid out like Fig. 3 (a)-(e) and Fig. 4 (a)-(e), one pair per plant."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    names = []
    styles = ["-.", "--", "-"]  # F1, F2, F3 as in the paper
    for plant in PLANTS:
        for task, base, axis in (("regulation", "pdplus", 0), ("tracking", "invdyn", 1)):
            ta = res[(plant, task, base)][0]
            tb = res[(plant, task, base + "+ifc")][0]
            ref = TASKS[task].reference()
            fig, axs = plt.subplots(5, 1, figsize=(7, 12), sharex=True)
            lab = ("without IFC", "with IFC")
            if task == "regulation":
                for tr, ls, lb in ((ta, "-.", lab[0]), (tb, "-", lab[1])):
                    axs[0].plot(tr.t, np.linalg.norm(tr.xi_dot[:, :2], axis=-1), ls, label=lb)
                    axs[1].plot(tr.t, tr.xi_dot[:, 2], ls, label=lb)
                    axs[2].plot(tr.t[1:], tr.energy_index, ls, label=lb)
                axs[0].set_ylabel("(a) v [m/s]")
                axs[1].set_ylabel("(b) theta' [rad/s]")
                axs[2].set_ylabel("(c) tau^T tau")
                comp = "X"
            else:
                for tr, ls, lb in ((ta, "-.", lab[0]), (tb, "-", lab[1])):
                    e = posture_error(tr, ref)
                    axs[0].plot(tr.t, e[:, 0], ls, label=lb)
                    axs[1].plot(tr.t, e[:, 2], ls, label=lb)
                    axs[2].plot(tr.t[1:], np.cumsum(tr.energy_index) * (tr.t[1] - tr.t[0]), ls,
                                label=lb)  # fmt: skip
                axs[0].set_ylabel("(a) x - x_r [m]")
                axs[1].set_ylabel("(b) theta - theta_r [rad]")
                axs[2].set_ylabel("(c) int tau^T tau dt")
                comp = "Y"
            # the first steps of the tracking transient reach hundreds of N: clip the axis to
            # the range after 10 s (the peaks are in the table) so that (d)-(e) stay readable
            k10 = round(10.0 / (ta.t[1] - ta.t[0]))
            late = slice(k10 if k10 < len(ta.tau) else 0, None)
            lim = 1.2 * max(np.max(np.abs(tr.f_cs[late, axis::3])) for tr in (ta, tb)) + 1e-9
            for ax, tr, tag in ((axs[3], ta, "(d) without IFC"), (axs[4], tb, "(e) with IFC")):
                for i in range(3):
                    ax.plot(tr.t[1:], tr.f_cs[:, 3 * i + axis], styles[i], label=f"F{i + 1}")
                ax.set_ylabel(f"{tag}\nf_cs {comp} [N]")
                if task == "tracking":
                    ax.set_ylim(-lim, lim)
                    ax.set_title("axis clipped to the range after t = 10 s", fontsize=7)
                ax.legend(loc="upper right", fontsize=8)
            axs[0].legend(loc="upper right", fontsize=8)
            axs[-1].set_xlabel("t [s]")
            fig.suptitle(f"{task} ({'Fig. 3' if task == 'regulation' else 'Fig. 4'} layout), "
                         f"{plant} plant, dead zone, dt = {ta.t[1] - ta.t[0]:g} s")  # fmt: skip
            fig.tight_layout()
            name = f"{task}_{plant}.png"
            fig.savefig(out / name, dpi=80)
            plt.close(fig)
            names.append(name)
    if sweep:
        fig, ax = plt.subplots(figsize=(6, 4))
        e = [r["energy_integral"] for r in sweep]
        f = [r["f_cs_integral"] for r in sweep]
        ax.plot(e, f, "o-", label="null-space allocation (lambda sweep)")
        for r in sweep:
            ax.annotate(f"{r['lam']:g}", (r["energy_integral"], r["f_cs_integral"]), fontsize=7)
        for key, mk in (("pdplus", "s"), ("pdplus+ifc", "^"), ("pdplus+ifc-dec", "v")):
            if ("full", "regulation", key) in res:
                tr, _ = res[("full", "regulation", key)]
                k = round(sweep[0]["duration"] / (tr.t[1] - tr.t[0]))
                ax.plot(np.sum(tr.energy_index[:k]) * (tr.t[1] - tr.t[0]),
                        np.sum(tr.f_cs_norm[:k]) * (tr.t[1] - tr.t[0]), mk, label=key)  # fmt: skip
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(f"int tau^T tau dt (first {sweep[0]['duration']:g} s)")
        ax.set_ylabel("int ||f_cs|| dt [N s]")
        ax.set_title("regulation, full plant: internal force vs energy index")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / "pareto_regulation_full.png", dpi=80)
        plt.close(fig)
        names.append("pareto_regulation_full.png")
    return names


def step_check(res: dict, res_half: dict) -> dict[str, Any]:
    """Largest relative change of each reported number between dt and dt/2."""
    worst: dict[str, Any] = {"max_rel_change": 0.0, "where": None, "per_metric": {}, "per_row": {}}
    for key, (_, m) in res.items():
        if key not in res_half:
            continue
        mh = res_half[key][1]
        for k in REPORTED:
            a, b = m[k], mh[k]
            if a is None or b is None:
                rel = 0.0 if a is b else math.inf
            else:
                rel = abs(a - b) / max(abs(b), 1e-12)
            if rel > worst["per_metric"].get(k, (0.0,))[0]:
                worst["per_metric"][k] = (rel, "/".join(key))
            if rel > worst["per_row"].get("/".join(key), (0.0,))[0]:
                worst["per_row"]["/".join(key)] = (rel, k)
            if rel > worst["max_rel_change"]:
                worst["max_rel_change"], worst["where"] = rel, f"{'/'.join(key)}: {k}"
    return worst


def reproduce(
    out: Path, dt: float = 0.01, check_step: bool = False, extras: bool = False,
    plots: bool = True, workers: int = 1,
) -> dict[str, Any]:  # fmt: skip
    """Run everything, write ``reproduction.json``, ``reproduction.md`` and ``figures/``."""
    from . import _report

    t0 = time.perf_counter()
    res = run_all(dt, extras, workers=workers)
    sweep = lambda_sweep(dt=dt) if extras else None
    if sweep:
        for r in sweep:
            r["duration"] = 60.0
    wall = time.perf_counter() - t0
    data: dict[str, Any] = {
        "settings": {
            "dt": dt, "substeps": 1, "integrator": "RK4, zero-order hold",
            "disturbance": "deadzone", "plants": list(PLANTS),
            "durations": {k: v.duration for k, v in TASKS.items()},
            "settle_fraction": SETTLE_FRACTION, "f_cs_settle_N": F_CS_SETTLE,
            "nsa_lambda": NSA_LAMBDA, "wall_time_s": wall, "workers": workers,
        },
        "runs": [
            {"plant": k[0], "task": k[1], "controller": k[2], "description":
             VARIANTS["+" + k[2].partition("+")[2] if "+" in k[2] else ""], **v[1]}
            for k, v in res.items()
        ],
        "claims": claims(res, "full") + claims(res, "compact"),
        "lambda_sweep": sweep,
    }  # fmt: skip
    if check_step:
        # integration step halved, control period kept: the accuracy of the numbers
        sc = step_check(res, run_all(dt, extras, substeps=2, workers=workers))
        data["step_check"] = {"dt": dt, "h": dt, "h_half": dt / 2, **sc}
        # control period halved too: the sensitivity of the sampled-data closed loop itself
        pc = step_check(res, run_all(dt / 2, extras, workers=workers))
        data["period_check"] = {"dt": dt, "dt_half": dt / 2, **pc}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figs = figures(res, out / "figures", sweep) if plots else []
    (out / "reproduction.json").write_text(json.dumps(data, indent=1, default=float) + "\n")
    (out / "reproduction.md").write_text(_report.render(data, table_markdown(res), figs))
    data["wall_time_total_s"] = time.perf_counter() - t0
    return data


def main(args: argparse.Namespace) -> int:
    if args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if args.from_json:
        data = render_from_json(Path(args.out))
        print(f"owmr reproduce: re-rendered {args.out}/reproduction.md from reproduction.json")
        return 0
    data = reproduce(Path(args.out), args.dt, args.check_step, args.extras, True, args.workers)
    n_hold = sum(c["holds"] for c in data["claims"])
    print(f"owmr reproduce: {len(data['runs'])} runs, dt = {args.dt:g} s, "
          f"simulation wall time {data['settings']['wall_time_s']:.1f} s")  # fmt: skip
    for c in data["claims"]:
        print(f"  [{'holds' if c['holds'] else 'FAILS'}] {c['id']} ({c['plant']}): {c['claim']}")
    print(f"  {n_hold}/{len(data['claims'])} claims hold")
    if "step_check" in data:
        sc, pc = data["step_check"], data["period_check"]
        print(f"  step check, RK4 step h -> h/2 (same control period): max relative change "
              f"{sc['max_rel_change']:.2e} ({sc['where']})")  # fmt: skip
        print(f"  control period dt -> dt/2: max relative change {pc['max_rel_change']:.2e} "
              f"({pc['where']})")  # fmt: skip
    print(f"  wrote {args.out}/reproduction.md, reproduction.json, figures/")
    return 0


def add_parser(sub: Any) -> None:
    ap = sub.add_parser("reproduce", help="reproduce the paper's Section V simulations")
    ap.add_argument(
        "--out", default="reproduction", help="output directory (default ./reproduction)"
    )
    ap.add_argument("--dt", type=float, default=0.01, help="control period = RK4 step [s]")
    ap.add_argument("--check-step", action="store_true",
                    help="also run with the RK4 step halved (2 substeps) and with the control "
                    "period halved, and report the largest relative changes")  # fmt: skip
    ap.add_argument("--extras", action="store_true",
                    help="also the IFC variants, the null-space allocation and a lambda "
                    "sweep (full plant; slower)")  # fmt: skip
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                    help="processes (one per plant; default min(2, CPUs))")  # fmt: skip
    ap.add_argument("--from-json", action="store_true",
                    help="no simulation: rebuild OUT/reproduction.md from its JSON")  # fmt: skip
    ap.set_defaults(func=main)
