"""``owmr reproduce``: the paper's two simulations (Section V), reproduced and checked.

The work is done in :mod:`baselines.reproduction` (runner, metrics, claims, loose ends,
convergence, figures, report); this module runs it and is the CLI entry
(``add_parser(subparsers)``). The names other code used from here
(:func:`run_batch`, :func:`run_scenario`, :func:`posture_error`, :data:`TASKS`,
:func:`make_controller`, ...) are re-exported.

``owmr reproduce`` runs the paper's rows (the IFC fed the true f at the previous torque
and the eq. (7) estimate) on both plants at the control period dt = 0.01 s: quick, but
not converged in dt. ``--current-torque`` adds the rows whose IFC is fed the true f at
the torque being applied (:mod:`baselines.reproduction.current_force`; slower).
``--convergence`` runs every row, these included, at every period of
:data:`~baselines.reproduction.convergence.DTS` and the rows that had not settled at the
finer periods (:data:`~baselines.reproduction.convergence.STUDY`), and publishes each
row at its finest period as the main result, keeping dt = 0.01 s as a labelled variant
(that is how ``docs/reproduction.md`` is made). ``--extras`` adds the variants beyond the
paper and a lambda sweep, at dt = 0.01 s.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from owmr_gym.checks import check_writable
from owmr_gym.dynamics import PLANTS

from .gains import IFCGains, InverseDynamicsGains, PDPlusGains
from .reproduction import loose_ends, report
from .reproduction.claims import evaluate_all
from .reproduction.convergence import STUDY, main_claims, main_runs, study_dts
from .reproduction.figures import figures, pareto_figure
from .reproduction.metrics import (
    F_CS_SETTLE_FRACTION,
    REPORTED,
    SETTLE_FRACTION,
    metrics,
    posture_error,
)
from .reproduction.runner import (
    CONTROLLERS,
    EXTRA_ROWS,
    NOW_ROWS,
    NSA_LAMBDA,
    PAPER_ROWS,
    RTOL,
    TASKS,
    VARIANTS,
    Task,
    cache_path,
    lambda_sweep,
    make_controller,
    run_batch,
    run_jobs,
    run_scenario,
)

__all__ = [
    "TASKS",
    "Task",
    "VARIANTS",
    "CONTROLLERS",
    "PAPER_ROWS",
    "EXTRA_ROWS",
    "REPORTED",
    "VARIANT_DT",
    "make_controller",
    "metrics",
    "posture_error",
    "run_batch",
    "run_scenario",
    "reproduce",
    "render_from_json",
    "add_parser",
    "main",
]

VARIANT_DT = 0.01  #: [s] the quick default control period (the labelled variant)
SWEEP_DURATION = 60.0  #: [s] horizon of the lambda sweep
KEEP_BELOW = 0.001  #: [s] batches at this period or finer keep their trajectories


def _row_entry(key: tuple[float, str, str, str], m: dict[str, Any]) -> dict[str, Any]:
    dt, plant, task, ctrl = key
    suffix = "+" + ctrl.partition("+")[2] if "+" in ctrl else ""
    return {"dt": dt, "plant": plant, "task": task, "controller": ctrl,
            "description": VARIANTS[suffix], **m}  # fmt: skip


def _settings(
    dts: tuple[float, ...], workers: int, extras: bool, cells: list[Any], now: bool
) -> dict[str, Any]:
    return {
        "dts": list(dts), "main_dt": min(dts), "variant_dt": VARIANT_DT,
        "convergence": len(dts) > 1, "extras": extras, "cells": cells, "current_torque": now,
        "integrator": f"DOP853 within each control period (rtol {RTOL:g}), zero-order hold",
        "disturbance": "deadzone", "plants": list(PLANTS),
        "durations": {k: v.duration for k, v in TASKS.items()},
        "settle_fraction": SETTLE_FRACTION, "f_cs_settle_fraction": F_CS_SETTLE_FRACTION,
        "nsa_lambda": NSA_LAMBDA, "workers": workers, "cpus": os.cpu_count(),
        "gains": {
            "pdplus": asdict(PDPlusGains()), "invdyn": asdict(InverseDynamicsGains()),
            "ifc_regulation": asdict(IFCGains.regulation()),
            "ifc_tracking": asdict(IFCGains.tracking()),
        },
    }  # fmt: skip


def _claims(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The claims at every dt of ``runs`` (JSON run entries), each with its ``dt``."""
    out = []
    for dt in sorted({r["dt"] for r in runs}, reverse=True):
        at = {(r["plant"], r["task"], r["controller"]): r for r in runs if r["dt"] == dt}
        out += [{"dt": dt, **c} for c in evaluate_all(at)]
    return out


def plan(
    cells: tuple[tuple[float, str, str], ...],
    extras: bool = False,
    now: bool = False,
) -> list[tuple[float, str, list[tuple[str, str]], float | None]]:
    """The batches of a study: (dt, plant, rows, keep_dt) for every (dt, plant, task) of
    ``cells``; rows: the paper's, with ``now`` the current-torque rows, with ``extras``
    (full plant, :data:`VARIANT_DT`) the variants.
    Trajectories are kept (decimated to 0.01 s) at each (plant, task)'s finest period, at
    :data:`VARIANT_DT` and at every period <= :data:`KEEP_BELOW` (so that a batch's cache
    key does not depend on which finer periods are planned). With ``now`` each cell is two
    batches (the motion controller alone and with the IFC at the previous torque; the
    other readings). Longest batches first."""
    cells = list(dict.fromkeys(cells))
    finest = {}
    for dt, plant, task in cells:
        finest[(plant, task)] = min(dt, finest.get((plant, task), dt))
    jobs = []
    for dt, plant, task in cells:
        rows = [r for r in PAPER_ROWS if r[0] == task]
        if now:
            rows += [r for r in NOW_ROWS if r[0] == task]
        if extras and plant == "full" and dt == VARIANT_DT:
            rows += [r for r in EXTRA_ROWS if r[0] == task]
        keep = 0.01 if dt in (finest[(plant, task)], VARIANT_DT) or dt <= KEEP_BELOW else None
        if now:  # two batches per cell, for the two processes: (alone, +ifc), the others
            first = [r for r in rows if r[1].partition("+")[2] in ("", "ifc")]
            jobs.append((dt, plant, first, keep))
            rows = [r for r in rows if r not in first]
        jobs.append((dt, plant, rows, keep))
    jobs.sort(key=lambda j: -len(j[2]) * TASKS[j[2][0][0]].duration / j[0])
    return jobs


def reproduce(
    out: Path,
    convergence: bool = False,
    extras: bool = False,
    plots: bool = True,
    workers: int = 1,
    dts: tuple[float, ...] | None = None,
    command: str = "owmr reproduce",
    cache: Path | None = None,
    current_torque: bool | None = None,
    fine: tuple[tuple[float, str, str], ...] | None = None,
) -> dict[str, Any]:
    """Run, then write ``reproduction.json``, ``reproduction.md`` and ``figures/`` to ``out``.

    ``dts``: the control periods of every row (default: the cells of :data:`STUDY` with
    ``convergence``, else (:data:`VARIANT_DT`,)); ``fine``: more (dt, plant, task) cells
    (default: none). Each row's main result is its finest run. ``current_torque``: add
    the rows whose IFC is fed the true f at the current torque (default: with
    ``convergence``). ``extras``: the variants beyond the paper and the lambda sweep,
    full plant, at :data:`VARIANT_DT`. ``cache``: keep each batch's result there and reuse it
    (``runner.run_jobs``), so an interrupted study resumes where it stopped.
    """
    now = convergence if current_torque is None else current_torque
    if dts is None and convergence:
        cells = list(STUDY)
    else:
        cells = [(d, p, t) for d in (dts or (VARIANT_DT,)) for p in PLANTS for t in TASKS]
    cells += list(fine or ())
    if extras:
        cells += [(VARIANT_DT, p, t) for p in PLANTS for t in TASKS]
    cells = sorted(dict.fromkeys(cells), key=lambda c: -c[0])
    all_dts = tuple(sorted({c[0] for c in cells}, reverse=True))
    load0 = os.getloadavg() if hasattr(os, "getloadavg") else None
    t0 = time.perf_counter()
    jobs = plan(tuple(cells), extras, now)
    cached = (
        0
        if cache is None
        else sum(cache_path(cache, j, loose_ends.row_checks).exists() for j in jobs)
    )
    res = run_jobs(jobs, workers=workers, post=loose_ends.row_checks, cache=cache)
    sweep = lambda_sweep(duration=SWEEP_DURATION, dt=VARIANT_DT) if extras else None
    wall = time.perf_counter() - t0
    load1 = os.getloadavg() if hasattr(os, "getloadavg") else None
    data: dict[str, Any] = {
        "command": command,
        "settings": {**_settings(all_dts, workers, extras, [list(c) for c in cells], now),
                     "wall_time_s": wall, "batches": len(jobs), "batches_cached": cached,
                     "load_average_start": load0, "load_average_end": load1},
        "runs": [_row_entry(k, v[1]) for k, v in res.items()],
        "lambda_sweep": sweep,
        "jbar_min_singular": loose_ends.jbar_min_singular(),
    }  # fmt: skip
    data["claims"] = _claims(data["runs"])
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figs: list[str] = []
    if plots:
        by: dict[float, dict[tuple[str, str, str], Any]] = {}
        for k, v in res.items():
            by.setdefault(k[0], {})[k[1:]] = v
        mains = main_runs({d: {k: v[1] for k, v in r.items()} for d, r in by.items()})
        at = {k: by[m["dt"]][k] for k, m in mains.items()}
        figs = figures(at, out / "figures", {k[:2]: m["dt"] for k, m in mains.items()})
        if sweep:
            h = VARIANT_DT
            k = round(SWEEP_DURATION / h)
            pts = {}
            for ctrl in ("pdplus", "pdplus+ifc", "pdplus+ifc-est", "pdplus+ifc-dec"):
                tr = res.get((VARIANT_DT, "full", "regulation", ctrl), (None,))[0]
                if tr is not None:
                    pts[ctrl] = (float(tr.energy_index[:k].sum() * h),
                                 float(tr.f_cs_norm[:k].sum() * h))  # fmt: skip
            figs.append(pareto_figure(sweep, pts, out / "figures"))
    (out / "reproduction.json").write_text(json.dumps(data, indent=1, default=float) + "\n")
    (out / "reproduction.md").write_text(report.render(data, figs))
    return data


def render_from_json(out: Path) -> dict[str, Any]:
    """Re-evaluate the claims and rebuild ``reproduction.md`` from ``out/reproduction.json``
    (no runs). The figures already in ``out/figures`` are linked, not redrawn."""
    out = Path(out)
    path = out / "reproduction.json"
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot read {path}: {exc}") from exc
    try:
        data["claims"] = _claims(data["runs"])
        md = report.render(data, sorted(p.name for p in (out / "figures").glob("*.png")))
    except (KeyError, TypeError) as exc:
        raise ValueError(
            f"{path} is not a complete `owmr reproduce` result (missing {exc}); rerun "
            "`owmr reproduce` without --from-json"
        ) from None
    path.write_text(json.dumps(data, indent=1, default=float) + "\n")
    (out / "reproduction.md").write_text(md)
    return data


def main(args: argparse.Namespace) -> int:
    if args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if args.from_json:
        render_from_json(Path(args.out))
        print(f"owmr reproduce: re-rendered {args.out}/reproduction.md from reproduction.json")
        return 0
    check_writable(args.out)  # before any work
    flags = (" --convergence" if args.convergence else "") + (" --extras" if args.extras else "")
    flags += " --current-torque" if args.current_torque else ""
    flags += " --cache DIR" if args.cache else ""
    data = reproduce(Path(args.out), args.convergence, args.extras, True, args.workers,
                     command=f"owmr reproduce --out {args.out}{flags}",
                     cache=None if args.cache is None else Path(args.cache),
                     current_torque=args.current_torque or None)  # fmt: skip
    st = data["settings"]
    main_dt = st["main_dt"]
    cl = main_claims(data["claims"])
    print(f"owmr reproduce: {len(data['runs'])} runs at dt = "
          f"{', '.join(f'{d:g}' for d in st['dts'])} s, wall time {st['wall_time_s']:.1f} s "
          f"({st['workers']} processes)")  # fmt: skip
    for c in cl:
        tag = "holds" if c["holds"] else "FAILS"
        bl = ", borderline" if c["borderline"] else ""
        print(f"  [{tag}{bl}] {c['id']} ({c['plant']}, {c['force_source']} f): {c['claim']} "
              f"(margin {100 * c['margin']:+.0f} %)")  # fmt: skip
    print(
        f"  {sum(c['holds'] for c in cl)}/{len(cl)} hold at each row's finest dt "
        f"(finest {main_dt:g} s)"
        + ("" if st["convergence"] else " (not converged in dt: see --convergence)")
    )
    print(f"  wrote {args.out}/reproduction.md, reproduction.json, figures/")
    return 0


def add_parser(sub: Any) -> None:
    ap = sub.add_parser("reproduce", help="reproduce the paper's Section V simulations")
    ap.add_argument(
        "--out", default="reproduction", help="output directory (default ./reproduction)"
    )
    ap.add_argument("--convergence", action="store_true",
                    help="run the convergence study (dt = "
                    f"{', '.join(f'{d:g}' for d in study_dts())} s; which rows at which "
                    "periods: baselines/reproduction/convergence.py), with the "
                    "current-torque rows, and publish each row at its finest (slow: about "
                    "an hour; the default runs dt = 0.01 s only)")  # fmt: skip
    ap.add_argument("--current-torque", action="store_true",
                    help="also the rows whose IFC is fed the true f at the torque being "
                    "applied (the algebraic loop solved exactly; on by --convergence)")  # fmt: skip
    ap.add_argument("--extras", action="store_true",
                    help="also the IFC variants, the null-space allocation and a lambda "
                    "sweep (full plant, dt = 0.01 s; slower)")  # fmt: skip
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                    help="processes (default min(2, CPUs))")  # fmt: skip
    ap.add_argument("--cache", default=None, metavar="DIR",
                    help="keep each batch's result in DIR and reuse it: a rerun resumes an "
                    "interrupted --convergence study")  # fmt: skip
    ap.add_argument("--from-json", action="store_true",
                    help="no simulation: rebuild OUT/reproduction.md from its JSON")  # fmt: skip
    ap.set_defaults(func=main)
