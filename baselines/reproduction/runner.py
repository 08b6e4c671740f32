"""The scenarios of Section V and their batched closed-loop runs.

Section V-A: regulation from xi0 = (5, 4, pi), zeta0 = (0, 1, 0, 2, 0, 3) to xi_r = 0
with PD+ (eq. 13), with and without the IFC (eq. 19). Section V-B: tracking of eq.
(22) from (2, 2, 0) with inverse dynamics (eq. 17), with and without the IFC. Dead-zone
disturbance. Each on the full plant (eq. 5, the physical one) and on the compact one
(eq. 6-7, the paper's model), through :func:`owmr_gym.simulate.simulate`: the torque is
held over each control period dt and each period is integrated by the adaptive DOP853
of :mod:`owmr_gym.integrate` at rtol :data:`RTOL` (the period, not the integration,
sets the numbers: see :mod:`.convergence`).

Controller rows are named ``"<motion><variant>"`` (:data:`VARIANTS`), the motion
controller being ``"pdplus"`` or ``"invdyn"``. ``"+ifc"`` feeds the IFC the plant's
true interactive force before the new torque, f(s_k, tau_(k-1)), ``"+ifc-est"`` the
eq. (7) estimate (:mod:`baselines.ifc`), ``"+ifc-now"`` the plant's true force at the
torque being applied, f(s_k, tau_k) (:mod:`.current_force`; a construction of this
runner, not a controller of the grammar).
Several rows of one plant run in one batched :func:`simulate` call (:func:`run_batch`);
each row has its own controller (or its own row of a batched controller), so the numbers
are those of single runs (tested).
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from owmr_gym import controllers
from owmr_gym import tasks as task_registry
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

from ..base import Controller
from ..gains import IFCGains
from ..ifc import InternalForceFeedback
from ..nullspace import NullSpaceAllocation
from ..pdplus import PDPlus
from ..tasks import ifc_gains
from .metrics import metrics

__all__ = [
    "TASKS",
    "Task",
    "VARIANTS",
    "CONTROLLERS",
    "FORCE_SOURCE",
    "PAPER_ROWS",
    "NOW_ROWS",
    "RUNNER_VARIANTS",
    "EXTRA_ROWS",
    "NSA_LAMBDA",
    "RTOL",
    "make_controller",
    "run_batch",
    "run_scenario",
    "run_jobs",
    "lambda_sweep",
    "decimate",
]

NSA_LAMBDA = 1.0  #: [(N/(N m))^2] default weight of the null-space allocation rows
#: DOP853 tolerance within each control period, tighter than simulate's default 1e-7.
#: Measured on the paper's six rows (full plant, dt = 0.001 s, first 20 s): rtol 1e-7,
#: 1e-9 and 1e-12 give the same metrics to the last digit.
RTOL = 1e-9


@dataclass(frozen=True)
class Task:
    """A scenario of Section V: start state, reference, horizon, motion controller."""

    name: str
    start: Callable[[RobotParams], np.ndarray]  # RobotParams -> state (2n+6,)
    reference: Callable[[], Any]  # () -> reference callable t -> (xi_r, xi_r', xi_r'')
    duration: float  # [s]
    motion: str  # default motion controller ("pdplus" or "invdyn": baselines.tasks)
    disturbance: str = "deadzone"

    def ifc(self) -> IFCGains:
        """IFC gains with the section's Omega (:func:`baselines.tasks.ifc_gains`)."""
        return ifc_gains(self.name)


def _motion(task: str) -> str:
    """The task's default motion controller (:data:`owmr_gym.tasks.TASKS`)."""
    return task_registry.TASKS[task].controller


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
    "+ifc": "with the IFC of eq. (19), fed the plant's true interactive force f",
    "+ifc-est": "with the IFC of eq. (19), fed the eq. (7) estimate (compact model, "
    "controller's parameters, measured state, previous torque)",
    "+ifc-now": "with the IFC of eq. (19), fed the plant's true f at the torque being "
    "applied, f(s_k, tau_k) (the algebraic loop solved exactly each period: "
    "baselines/reproduction/current_force.py)",
    "+ifc-dec": "with the IFC (true f), integral on the controllable subspace and tau_s "
    "in Ker(Jbar^T)",
    "+nsa": f"null-space allocation of the motion command (lambda = {NSA_LAMBDA:g})",
}
#: variants that are closed-loop constructions of the runner, not controllers of the
#: grammar (:func:`make_controller` rejects them; :func:`run_batch` runs them)
RUNNER_VARIANTS = ("+ifc-now",)
#: every row name :func:`run_batch` accepts
CONTROLLERS = tuple(m + v for m in ("pdplus", "invdyn") for v in VARIANTS)
#: the IFC's force reading per variant that has the paper's IFC: "measured" (true f at
#: the previous torque), "estimated" (eq. 7), "current" (true f at the current torque)
FORCE_SOURCE = {"+ifc": "measured", "+ifc-est": "estimated", "+ifc-now": "current"}

#: the paper's rows, with both readings of the IFC's force
PAPER_ROWS = [
    ("regulation", "pdplus"),
    ("regulation", "pdplus+ifc"),
    ("regulation", "pdplus+ifc-est"),
    ("tracking", "invdyn"),
    ("tracking", "invdyn+ifc"),
    ("tracking", "invdyn+ifc-est"),
]
#: the current-torque reading of the IFC's true force (:mod:`.current_force`)
NOW_ROWS = [("regulation", "pdplus+ifc-now"), ("tracking", "invdyn+ifc-now")]
#: beyond the paper's choices (full plant only)
EXTRA_ROWS = [
    ("regulation", "pdplus+ifc-dec"),
    ("regulation", "pdplus+nsa"),
    ("tracking", "invdyn+ifc-dec"),
    ("tracking", "invdyn+nsa"),
]


def _split(name: str) -> tuple[str, str]:
    motion, _, suffix = name.partition("+")
    return motion, ("+" + suffix if suffix else "")


def make_controller(
    name: str,
    task: str,
    params: RobotParams | None = None,
    dt: float = 0.01,
    row_scale: tuple[float, ...] | None = None,
) -> Controller:
    """The controller ``name`` (one of :data:`CONTROLLERS`) with the gains of ``task``'s section,
    built through the one controller grammar (:func:`owmr_gym.controllers.make`).

    ``row_scale``: per-row factors on the IFC's Omega (``IFCGains.row_scale``) for a
    batched controller; only with an IFC variant.
    """
    check_choice(name, "controller", CONTROLLERS)
    tk = TASKS[check_choice(task, "task", tuple(TASKS))]
    _, suffix = _split(name)
    if suffix in RUNNER_VARIANTS:
        raise ValueError(
            f"{name!r} is not a controller: the IFC fed the force at the current torque "
            "needs the plant inside the loop; run it with run_batch or run_scenario"
        )
    opts: dict[str, Any] = {}
    if suffix.startswith("+ifc"):
        opts["ifc"] = replace(tk.ifc(), row_scale=row_scale)
    elif row_scale is not None:
        raise ValueError(f"row_scale needs an IFC variant, got controller {name!r}")
    if suffix == "+nsa":
        opts["lam"] = NSA_LAMBDA
    return controllers.make(name, task=task, params=params, dt=dt, **opts)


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


def _estimated_force(law: Any, ifc: InternalForceFeedback, est: np.ndarray) -> Any:
    """``law`` with the rows ``est`` of its measurement's f replaced by ``ifc.force`` (an
    IFC with ``force_source="estimated"``: the eq. (7) estimate from the compact model,
    the controller's parameters, the measured state and the previous torque), i.e. what a
    controller with that force source feeds its IFC."""

    def wrapped(m: Measurement) -> np.ndarray:
        f = m.f.copy()
        f[est] = ifc.force(m.xi[est], m.zeta[est], m.xi_dot[est], m.f[est], m.tau_prev[est],
                           state=m.state[est])  # fmt: skip
        return law(replace(m, f=f))

    return wrapped


def _groups(
    rows: list[tuple[str, str]], cp: RobotParams, dt: float, refs: list[Any],
    p: RobotParams | None = None, plant: str = "full", disturbance: str = "deadzone",
) -> list[tuple[np.ndarray, Any]]:  # fmt: skip
    """Torque laws for sub-batches of rows: [(row indices, law)].

    The paper's rows of one task and motion controller (``""``, ``"+ifc"``,
    ``"+ifc-est"``) share one batched controller with one Omega per row
    (``IFCGains.row_scale``): 0 for the row without IFC (then F_cs = 0 and tau_s = 0
    exactly, so its torque is the motion torque alone), and the ``"+ifc-est"`` rows
    are fed the eq. (7) estimate by :func:`_estimated_force`. The ``"+ifc-now"`` rows
    get Omega 0 there too (the motion torque) and the IFC fed the force at the current
    torque on top (:func:`.current_force.current_force_law`, with the plant ``p``,
    ``plant``, ``disturbance``). Each row's torques equal those of its own single run
    (tested). Every other row gets its own controller.
    """
    from .current_force import current_force_law

    out: list[tuple[np.ndarray, Any]] = []
    shared: dict[tuple[str, str], list[int]] = {}
    for i, (task, name) in enumerate(rows):
        motion, suffix = _split(name)
        if suffix == "" or suffix in FORCE_SOURCE:
            shared.setdefault((task, motion), []).append(i)
        else:
            out.append((np.array([i]), make_controller(name, task, cp, dt).as_law(refs[i])))
    for (task, motion), idx in shared.items():
        suffixes = [_split(rows[i][1])[1] for i in idx]
        if all(s == "" for s in suffixes):
            out.append((np.array(idx), make_controller(motion, task, cp, dt).as_law(refs[idx[0]])))
            continue
        scale = tuple(0.0 if s in ("", "+ifc-now") else 1.0 for s in suffixes)
        if all(v == 0.0 for v in scale):
            law = make_controller(motion, task, cp, dt).as_law(refs[idx[0]])
        else:
            ctrl = make_controller(motion + "+ifc", task, cp, dt, row_scale=scale)
            law = ctrl.as_law(refs[idx[0]])
        est = np.array([s == "+ifc-est" for s in suffixes])
        if est.any():
            ifc = InternalForceFeedback(TASKS[task].ifc(), cp, force_source="estimated")
            law = _estimated_force(law, ifc, est)
        now = np.array([i for i, s in enumerate(suffixes) if s == "+ifc-now"], dtype=int)
        if now.size:
            ifc = InternalForceFeedback(TASKS[task].ifc(), cp)
            law = current_force_law(law, now, ifc, p or cp, plant, disturbance)
        out.append((np.array(idx), law))
    return out


class _compiled:
    """Within the block, the module backend is ``"numba"`` when it is ``"auto"`` and numba
    imports: the compact plant and the IFC's eq. (7) estimate then run on the kernels too
    (``"auto"`` keeps the compact model on numpy because the kernel's Cholesky solve agrees
    with LAPACK only to eps * cond(A A^T), about 1e-10; measured on the paper's rows, the
    metrics agree to about 1e-12 relative). ``OWMR_BACKEND=numpy`` keeps the reference."""

    def __enter__(self) -> None:
        from owmr_gym import backend as _backend

        self._prev = _backend.get_backend()
        if self._prev == "auto" and _backend.numba_available():
            _backend.set_backend("numba")

    def __exit__(self, *exc: object) -> None:
        from owmr_gym import backend as _backend

        _backend.set_backend(self._prev)


def run_batch(
    rows: list[tuple[str, str]],
    plant: str = "full",
    dt: float = 0.01,
    durations: list[float] | None = None,
    disturbance: str | None = None,
    params: RobotParams | None = None,
    controller_params: RobotParams | None = None,
    substeps: int = 1,
    method: str = "dop853",
    rtol: float = RTOL,
) -> list[tuple[Trajectory, dict[str, Any]]]:
    """Run several (task, controller) rows on one plant in one batched ``simulate``.

    Each row keeps its own controller and reference, so its numbers are those of
    a single run. ``durations`` default to the tasks' horizons; the batch runs
    for the longest and each row is cut to its own. ``disturbance`` defaults
    to the tasks' ("deadzone"; all rows share one). ``params`` is the plant's
    model, ``controller_params`` the controllers' (default: the same).
    ``method``/``substeps``/``rtol``: the integration of each control period
    (``simulate``'s). Returns [(trajectory, metrics)] in the order of ``rows``.
    """
    check_choice(plant, "plant", PLANTS)
    dt = check_positive(dt, "dt")
    if not rows:
        raise ValueError("run_batch needs at least one (task, controller) row")
    p = params or RobotParams()
    cp = controller_params or p
    tasks = [TASKS[check_choice(t, "task", tuple(TASKS))] for t, _ in rows]
    for _, name in rows:
        check_choice(name, "controller", CONTROLLERS)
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
    groups = _groups(rows, cp, dt, refs, p, plant, dist)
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

    with _compiled():
        tr = simulate(
            law, s0, max(steps) * dt, p, dt=dt, substeps=substeps, plant=plant,
            disturbance=dist, method=method, rtol=rtol,
        )  # fmt: skip
    res = []
    for i, k in enumerate(steps):
        tri = _row(tr, i, k)
        res.append((tri, metrics(tri, refs[i])))
    return res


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
    method: str = "dop853",
    rtol: float = RTOL,
) -> tuple[Trajectory, dict[str, Any]]:
    """One scenario of Section V: (trajectory, metrics). See :func:`run_batch`.

    task: "regulation" or "tracking"; controller_name: one of :data:`CONTROLLERS`
    (e.g. "pdplus", "pdplus+ifc", "invdyn", "invdyn+ifc-est"); duration defaults to
    the task's horizon (200 s, 252 s); disturbance to "deadzone".
    """
    return run_batch(
        [(task, controller_name)], plant, dt, None if duration is None else [duration],
        disturbance, params, controller_params, substeps, method, rtol,
    )[0]  # fmt: skip


def decimate(traj: Trajectory, k: int) -> Trajectory:
    """Every ``k``-th sample of ``traj`` (for figures): states at t_0, t_k, ...; per-step
    series as the value at the end of each block of k steps, except ``energy_index`` and
    ``work`` (block means and sums), so that sum(energy_index) * (t[1] - t[0]) is the
    integral of the full-rate run."""
    if k <= 1:
        return traj
    T = (traj.tau.shape[0] // k) * k

    def blocks(a: np.ndarray) -> np.ndarray:
        return a[:T].reshape(T // k, k, *a.shape[1:])

    return Trajectory(
        t=traj.t[: T + 1 : k],
        state=traj.state[: T + 1 : k],
        tau=traj.tau[k - 1 : T : k],
        f=traj.f[k - 1 : T : k],
        f_cs=traj.f_cs[k - 1 : T : k],
        energy_index=blocks(traj.energy_index).mean(axis=1),
        kinetic_energy=traj.kinetic_energy[: T + 1 : k],
        work=blocks(traj.work).sum(axis=1),
        params=traj.params,
    )


def _job(
    dt: float, plant: str, rows: list[tuple[str, str]], keep_dt: float | None,
    post: Callable[[str, str, str, Trajectory], dict[str, Any]] | None,
) -> list[tuple[Trajectory | None, dict[str, Any]]]:  # fmt: skip
    """One (dt, plant) batch in a worker: metrics, ``post``'s extra numbers (computed on
    the full-rate trajectory) and the trajectory decimated to about ``keep_dt`` (None:
    not kept)."""
    out = []
    for (task, ctrl), (tr, m) in zip(rows, run_batch(rows, plant, dt), strict=True):
        if post is not None:
            m = {**m, **post(plant, task, ctrl, tr)}
        keep = None if keep_dt is None else decimate(tr, max(1, round(keep_dt / dt)))
        out.append((keep, m))
    return out


def cache_path(
    cache: Path,
    job: tuple[float, str, list[tuple[str, str]], float | None],
    post: Callable[..., Any] | None = None,
) -> Path:
    """The file in ``cache`` that holds the result of batch ``job`` (dt, plant, rows,
    keep_dt) with ``post``: a hash of what the batch computes."""
    dt, plant, rows, keep_dt = job
    key = json.dumps([dt, plant, rows, keep_dt, RTOL, getattr(post, "__qualname__", None)])
    return Path(cache) / f"job-{hashlib.sha256(key.encode()).hexdigest()[:16]}.pkl"


def _cached_job(
    cache: Path | None, dt: float, plant: str, rows: list[tuple[str, str]],
    keep_dt: float | None, post: Callable[[str, str, str, Trajectory], dict[str, Any]] | None,
) -> list[tuple[Trajectory | None, dict[str, Any]]]:  # fmt: skip
    """:func:`_job`, its result kept in (and reused from) a pickle in ``cache``."""
    if cache is None:
        return _job(dt, plant, rows, keep_dt, post)
    path = cache_path(cache, (dt, plant, rows, keep_dt), post)
    if path.exists():
        try:
            with path.open("rb") as fh:
                return pickle.load(fh)  # our own cache
        except (pickle.UnpicklingError, EOFError, AttributeError, ValueError) as exc:
            raise ValueError(
                f"reproduction cache file {path} is corrupt or from another version ({exc!r}); "
                "remove it (or the whole --cache directory) and rerun"
            ) from None
    res = _job(dt, plant, rows, keep_dt, post)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    with tmp.open("wb") as fh:
        pickle.dump(res, fh)
    tmp.replace(path)
    return res


def run_jobs(
    jobs: list[tuple[float, str, list[tuple[str, str]], float | None]],
    workers: int = 1,
    post: Callable[[str, str, str, Trajectory], dict[str, Any]] | None = None,
    cache: Path | None = None,
) -> dict[tuple[float, str, str, str], tuple[Trajectory | None, dict[str, Any]]]:
    """Run (dt, plant, rows, keep_dt) batches;
    {(dt, plant, task, controller): (trajectory or None, metrics)}.

    ``workers`` > 1 runs the batches in that many processes (the numbers do not change:
    each batch is the same computation); the longest batches are submitted first, or, with
    a ``cache``, in the given order. Trajectories come back decimated to about ``keep_dt``
    (``None``: not kept, to save memory). ``post(plant, task, controller, trajectory)``
    adds numbers to a row's metrics. ``cache``: a directory where each batch's result is
    kept and reused by a later call with the same batch (to resume a long study).
    """
    if workers > 1 and len(jobs) > 1:
        import concurrent.futures as cf
        import multiprocessing as mp

        ctx = mp.get_context("spawn" if os.name == "nt" else "fork")
        order = list(range(len(jobs)))
        if cache is None:
            order.sort(key=lambda j: -len(jobs[j][2]) / jobs[j][0])
        with cf.ProcessPoolExecutor(min(workers, len(jobs)), mp_context=ctx) as ex:
            futs = {j: ex.submit(_cached_job, cache, *jobs[j], post) for j in order}
            results = [futs[j].result() for j in range(len(jobs))]
    else:
        results = [_cached_job(cache, *job, post) for job in jobs]
    out: dict[tuple[float, str, str, str], Any] = {}
    for (dt, plant, rows, _), runs in zip(jobs, results, strict=True):
        for (task, ctrl), r in zip(rows, runs, strict=True):
            out[(dt, plant, task, ctrl)] = r
    return out


def lambda_sweep(
    lams: tuple[float, ...] = (0.0, 0.1, 1.0, 10.0, 100.0, 1e4),
    duration: float = 60.0,
    dt: float = 0.01,
) -> list[dict[str, float]]:
    """Null-space allocation of PD+ on the regulation scenario (full plant), one row per lambda.

    Returns [{lam, duration, energy_integral, f_cs_integral}] for the first ``duration`` s.
    """
    p = RobotParams()
    lam = np.asarray(lams, dtype=float)
    ctrl = NullSpaceAllocation(PDPlus(params=p, dt=dt), lam=lam)
    ref = regulation_goal()
    s0 = np.tile(regulation_start(p), (lam.size, 1))
    with _compiled():
        tr = simulate(
            ctrl.as_law(ref), s0, duration, p, dt=dt, plant="full", disturbance="deadzone",
            method="dop853", rtol=RTOL,
        )  # fmt: skip
    res = []
    for i, li in enumerate(lam):
        m = metrics(_row(tr, i, tr.tau.shape[0]), ref)
        res.append({"lam": float(li), "duration": duration,
                    **{k: m[k] for k in ("energy_integral", "f_cs_integral")}})  # fmt: skip
    return res
