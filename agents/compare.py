"""The benchmark: every policy on the same episodes, a table and plots; ``owmr compare``.

:func:`compare` evaluates, with :func:`agents.evaluate.evaluate` on the same env
configuration and evaluation seeds 0..K-1:

- the reference controllers, with and without the IFC (eq. 19): ``pd-plus``,
  ``pd-plus-ifc``, ``inverse-dynamics``, ``inverse-dynamics-ifc``;
- the null-space allocation (notes, section 5) of the task's motion controller
  across ``lambdas`` (the internal-force / energy sweep);
- the trained agents: by default every pretrained model of the task
  (``agents/pretrained/TASK/*/model.zip``: one per algorithm and training seed),
  plus an aggregate row per algorithm over its training seeds (mean of the
  per-seed means, 95% Student-t interval across training seeds).

It writes, into ``out``: ``results.md`` and ``results.csv`` (mean and 95%
interval of every metric per policy), ``results.json``, and the plots
``energy_index.png`` (per policy), ``cumulative_energy.png`` (cumulative
integral of tau^T tau over time), ``internal_force.png`` (||f_cs|| over time),
``posture_error.png`` (over time) and ``pareto.png`` (policies on the
internal-force / energy plane with the Pareto front of the null-space sweep).
Time series are means over the evaluation episodes (episodes that ended early
drop out).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .evaluate import (
    METRICS,
    EvalResult,
    _interval,
    add_trust_arguments,
    check_env_id,
    evaluate,
    json_ready,
)
from .policies import MODEL_FILE, PRETRAINED_DIR, TASKS, AgentPolicy, check_task, load_agent
from .runs import check_writable

__all__ = [
    "REFERENCE_POLICIES",
    "DEFAULT_LAMBDAS",
    "Row",
    "CompareResult",
    "pareto_front",
    "pretrained_agents",
    "compare",
    "summary_table",
    "add_parser",
]

REFERENCE_POLICIES = ("pd-plus", "pd-plus-ifc", "inverse-dynamics", "inverse-dynamics-ifc")
#: lambda [(N / (N m))^2] of the null-space sweep: 0 = least ||f_cs||, large = min-norm torque
DEFAULT_LAMBDAS = (0.0, 1.0, 10.0, 100.0, 1e3, 1e4, 1e5)
HEADERS = {
    "return": "return",
    "posture_error_rms": "posture err. RMS",
    "posture_error_final": "posture err. final",
    "energy_index": "energy ∫τᵀτ dt [N²m²s]",
    "internal_force_integral": "∫‖f_cs‖ dt [N s]",
    "internal_force_peak": "peak ‖f_cs‖ [N]",
    "saturation": "saturation",
    "failures": "failures",
}


@dataclass
class Row:
    """One line of the table: ``name``, ``kind`` and mean / (low, high) per metric."""

    name: str
    kind: str  # "controller" | "null-space" | "agent" | "agent-aggregate"
    n: int  # episodes (or training seeds for an aggregate)
    mean: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    lam: float | None = None
    detail: str = ""


@dataclass
class CompareResult:
    """The rows, every evaluation result by row name, the env id, the files written."""

    task: str
    rows: list[Row]
    results: dict[str, EvalResult]
    files: list[Path] = field(default_factory=list)
    env_id: str = ""


def pareto_front(points: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated points of (k, 2) ``points`` (both minimised), sorted by x."""
    pts = np.asarray(points, dtype=float)
    keep = []
    for i, p in enumerate(pts):
        dominated = np.any(np.all(pts <= p, axis=1) & np.any(pts < p, axis=1))
        if not dominated:
            keep.append(i)
    return np.array(sorted(keep, key=lambda i: (pts[i, 0], pts[i, 1])), dtype=int)


def pretrained_agents(task: str) -> list[Path]:
    """Directories of the pretrained models of ``task`` (``agents/pretrained/TASK/*/``)."""
    d = PRETRAINED_DIR / check_task(task)
    return sorted(p.parent for p in d.glob(f"*/{MODEL_FILE}"))


def _row(name: str, kind: str, res: EvalResult, lam: float | None = None) -> Row:
    return Row(name, kind, len(res.episodes), dict(res.summary), dict(res.ci95), lam)


def _aggregate(name: str, rows: list[Row]) -> Row:
    mean, ci = {}, {}
    for k in METRICS:
        m, lo, hi = _interval(np.array([r.mean[k] for r in rows]))
        mean[k], ci[k] = m, (lo, hi)
    detail = "mean over training seeds of " + ", ".join(r.name for r in rows)
    return Row(name, "agent-aggregate", len(rows), mean, ci, detail=detail)


def compare(
    task: str,
    seeds: int = 5,
    out: str | Path | None = None,
    *,
    lambdas: Sequence[float] = DEFAULT_LAMBDAS,
    agents: Sequence[str | Path] | None = None,
    env_kwargs: dict[str, Any] | None = None,
    scenario: str = "random",
    plots: bool = True,
    log: Callable[[str], None] | None = print,
    env_id: str | None = None,
    allow_pickle: bool = False,
    ray: dict[str, Any] | None = None,
) -> CompareResult:
    """Run the benchmark on ``task`` over evaluation seeds 0..seeds-1; write table and plots.

    agents: model directories / files, or names ``ppo`` / ``sac``; default: every
    pretrained model of the task. env_kwargs: the env configuration (the same for
    every policy; may hold ``max_episode_steps``). out: output directory (None:
    nothing written; checked for writability before any work). env_id: the one env
    every policy runs on; default: the env id the agents recorded when they all
    agree (the pretrained agents: v0), else the task's latest version. An agent
    trained on another version of the task is then scored on ``env_id`` and its
    label says what it was trained on. allow_pickle: legacy VecNormalize pickles.
    ray: None (serial) or ``{"address": ..., "num_cpus": ...}`` to run the evaluations
    as parallel Ray tasks (same results, tested). Returns the rows and the full
    evaluation results.
    """
    check_task(task)
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ValueError(f"seeds must be a positive integer, got {seeds!r}")
    lams = [float(x) for x in lambdas]
    if any(not math.isfinite(x) or x < 0 for x in lams):
        raise ValueError(f"lambdas must be finite and >= 0, got {list(lambdas)}")
    if out is not None:
        check_writable(out)
    if env_id is not None:
        check_env_id(task, env_id)
    agent_list = list(pretrained_agents(task) if agents is None else agents)
    say = log or (lambda s: None)
    rows: list[Row] = []
    results: dict[str, EvalResult] = {}

    # (name, policy, kind, lambda, what a Ray worker loads: a policy name or agent source)
    jobs: list[tuple[str, object, str, float | None, object]] = []

    # load the agents first: a bad model path fails before any evaluation runs
    sources = [
        (str(PRETRAINED_DIR / task / str(a) if str(a) in ("ppo", "sac") else a), Path(a).name)
        for a in agent_list
    ]
    loaded = [load_agent(src, name=nm, allow_pickle=allow_pickle) for src, nm in sources]
    recorded = sorted({pol.env_id for pol in loaded if pol.env_id})
    if env_id is None and len(recorded) > 1:
        raise ValueError(
            f"the agents were trained on different envs ({', '.join(recorded)}): "
            "choose the one to compare on with env_id= (--env-id)"
        )
    eid = check_env_id(task, env_id or (recorded[0] if recorded else None))
    say(f"{task} on {eid}: {seeds} evaluation episode(s) per policy")
    for name in REFERENCE_POLICIES:
        jobs.append((name, name, "controller", None, name))
    for lam in lams:
        jobs.append((f"null-space λ={lam:g}", "null-space", "null-space", lam, "null-space"))
    labels = [_agent_label(pol, task, eid) for pol in loaded]
    dup = sorted({lb for lb in labels if labels.count(lb) > 1})
    if dup:  # results are keyed by label: a duplicate would silently overwrite a run
        raise ValueError(
            f"two agents have the same label {dup[0]!r} (same algorithm, mode and seed); "
            "pass each trained model once"
        )
    for (src, nm), pol, label in zip(sources, loaded, labels, strict=True):
        jobs.append((label, pol, "agent", None, (src, nm, allow_pickle)))
    if ray is None:

        def one(job: tuple) -> tuple[EvalResult, float]:
            t0 = time.time()
            res = evaluate(
                job[1], task, seeds, 0, scenario, env_kwargs, lam=job[3], record=True, env_id=eid
            )
            return res, time.time() - t0

        evaluated = map(one, jobs)
    else:  # the same evaluate() calls as Ray tasks, results in the same order
        from ._ray import evaluate_parallel

        srcs = [(j[4], j[3]) for j in jobs]
        evaluated = iter(evaluate_parallel(srcs, task, seeds, scenario, env_kwargs, eid, **ray))
    by_algo: dict[str, list[Row]] = {}
    for (name, _, kind, lam, _), (res, dt) in zip(jobs, evaluated, strict=True):
        results[name] = res
        r = _row(name, kind, res, lam)
        rows.append(r)
        say(f"  {name:<28} return {r.mean['return']:10.2f}  ({dt:.1f} s)")
        if kind == "agent":
            by_algo.setdefault(name.split(" (")[0], []).append(r)
    for algo, rs in by_algo.items():
        if len(rs) > 1:
            rows.append(_aggregate(f"{algo}, {len(rs)} training seeds", rs))
    res = CompareResult(task, rows, results, env_id=eid)
    if out is not None:
        res.files = write_outputs(res, Path(out), seeds, env_kwargs, scenario, plots)
    return res


def _agent_label(pol: AgentPolicy, task: str, env_id: str | None = None) -> str:
    """Table label of an agent: algorithm, action mode (residual: its base controller), seed,
    and the env it was trained on when that is not the comparison's."""
    mode = pol.env_kwargs.get("action_mode", "torque")
    if mode == "residual":  # name the reference controller the residual is added to
        base = pol.env_kwargs.get("controller") or (
            "pdplus" if task == "regulation" else "inverse_dynamics"
        )
        ifc = "+ifc" if pol.env_kwargs.get("ifc") else ""
        mode = f"residual on {base.replace('_', '-')}{ifc}"
    seed = pol.config.get("seed", "?")
    other = ""
    if env_id and pol.env_id and pol.env_id != env_id:
        other = f", trained on {pol.env_id.split('/')[-1]}"
    return f"{pol.config.get('algo', 'agent').upper()} {mode} (seed {seed}{other})"


# ----------------------------------------------------------------------------- outputs
def _fmt(m: float, ci: tuple[float, float], k: str) -> str:
    def f(x: float) -> str:
        if k in ("saturation", "failures"):
            return f"{x:.3f}"
        return f"{x:.4g}" if abs(x) < 1e4 else f"{x:.0f}"

    lo, hi = ci
    if not math.isfinite(lo):
        return f(m)
    return f"{f(m)} ± {f((hi - lo) / 2)}"


#: the columns of the terminal summary (the full tables are in the written files)
SUMMARY_COLUMNS = (
    ("return", "return [95% CI]"),
    ("posture_error_final", "final posture err."),
    ("energy_index", "energy [N²m²s]"),
    ("internal_force_integral", "∫‖f_cs‖dt [N s]"),
)


def summary_table(rows: list[Row]) -> str:
    """A compact plain-text table, best return first: policy, return with its 95%
    interval, final posture error, energy index, internal-force integral (means)."""

    def g(x: float) -> str:
        return f"{x:.4g}" if abs(x) < 1e5 else f"{x:.3e}"

    def ret(r: Row) -> str:
        m, (lo, hi) = r.mean["return"], r.ci95["return"]
        if not math.isfinite(lo):
            return f"{m:.1f}"
        return f"{m:.1f} [{lo:.1f}, {min(hi, 0.0):.1f}]"  # a return is never positive

    ranked = sorted(rows, key=lambda r: -r.mean["return"])
    table = [("#", "policy", *(h for _, h in SUMMARY_COLUMNS))]
    for i, r in enumerate(ranked, 1):
        table.append((str(i), r.name, ret(r), *(g(r.mean[k]) for k, _ in SUMMARY_COLUMNS[1:])))
    w = [max(len(row[j]) for row in table) for j in range(len(table[0]))]
    lines = []
    for n, row in enumerate(table):
        cells = [row[0].rjust(w[0]), row[1].ljust(w[1])] + [
            c.rjust(w[j + 2]) for j, c in enumerate(row[2:])
        ]
        lines.append("  ".join(cells).rstrip())
        if n == 0:
            lines.append("  ".join("-" * x for x in w))
    return "\n".join(lines)


def markdown_table(rows: list[Row]) -> str:
    """Markdown table, mean ± half-width of the 95% interval."""
    head = "| policy | n | " + " | ".join(HEADERS[k] for k in METRICS) + " |"
    sep = "|---|---|" + "---|" * len(METRICS)
    lines = [head, sep]
    for r in rows:
        name = f"**{r.name}**" if r.kind == "agent-aggregate" else r.name
        cells = " | ".join(_fmt(r.mean[k], r.ci95[k], k) for k in METRICS)
        lines.append(f"| {name} | {r.n} | {cells} |")
    return "\n".join(lines)


def write_outputs(
    res: CompareResult,
    out: Path,
    seeds: int,
    env_kwargs: dict[str, Any] | None,
    scenario: str,
    plots: bool = True,
) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    files = []
    md = out / "results.md"
    cfg = (
        f"{res.env_id}, env_kwargs={env_kwargs or {}}, scenario={scenario}, "
        f"evaluation seeds 0..{seeds - 1}"
    )
    md.write_text(
        f"# Benchmark: {res.task}\n\n{cfg}. Mean ± half-width of the 95% interval "
        "(Student t over episodes; over training seeds for the bold aggregate rows).\n\n"
        + markdown_table(res.rows)
        + "\n"
    )
    files.append(md)
    cs = out / "results.csv"
    with cs.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            ["policy", "kind", "n", "lambda"]
            + [f"{k}_{s}" for k in METRICS for s in ("mean", "ci95_low", "ci95_high")]
        )
        for r in res.rows:
            vals = []
            for k in METRICS:
                vals += [r.mean[k], r.ci95[k][0], r.ci95[k][1]]
            w.writerow([r.name, r.kind, r.n, "" if r.lam is None else r.lam, *vals])
    files.append(cs)
    js = out / "results.json"
    js.write_text(
        json.dumps(
            json_ready(
                {
                    "task": res.task,
                    "env_id": res.env_id,
                    "seeds": seeds,
                    "scenario": scenario,
                    "rows": [
                        {
                            "policy": r.name,
                            "kind": r.kind,
                            "n": r.n,
                            "lambda": r.lam,
                            "detail": r.detail,
                            "mean": r.mean,
                            "ci95": r.ci95,
                        }
                        for r in res.rows
                    ],
                    "episodes": {k: v.to_json()["episodes"] for k, v in res.results.items()},
                }
            ),
            indent=1,
            allow_nan=False,
        )
    )
    files.append(js)
    if plots:
        files += make_plots(res, out)
    return files


def _mean_series(traces: list[dict[str, np.ndarray]], key: str, cumulative: bool, dt: float):
    T = max(len(t["t"]) for t in traces)
    a = np.full((len(traces), T), np.nan)
    for i, tr in enumerate(traces):
        v = np.asarray(tr[key], dtype=float)
        a[i, : len(v)] = np.cumsum(v) * dt if cumulative else v
    with np.errstate(all="ignore"):
        return (np.arange(1, T + 1)) * dt, np.nanmean(a, axis=0)


def make_plots(res: CompareResult, out: Path) -> list[Path]:
    """The five benchmark figures (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    rows = [r for r in res.rows]
    task = res.task
    colors = {
        "controller": "tab:blue",
        "null-space": "tab:gray",
        "agent": "tab:red",
        "agent-aggregate": "darkred",
    }

    # 1. energy index per policy
    fig, ax = plt.subplots(figsize=(8, 0.35 * len(rows) + 1.5))
    y = np.arange(len(rows))
    m = np.array([r.mean["energy_index"] for r in rows])
    lo = np.array([r.ci95["energy_index"][0] for r in rows])
    hi = np.array([r.ci95["energy_index"][1] for r in rows])
    lo = np.where(np.isfinite(lo), np.maximum(lo, 0.05 * m), m)  # energy >= 0: log axis
    hi = np.where(np.isfinite(hi), hi, m)
    ax.barh(
        y,
        m,
        xerr=np.vstack([m - lo, hi - m]),
        color=[colors[r.kind] for r in rows],
        alpha=0.8,
        capsize=3,
    )
    ax.set_yticks(y, [r.name for r in rows], fontsize=8)
    ax.invert_yaxis()
    ax.set_xscale("log")
    ax.set_xlabel("energy index ∫ τᵀτ dt [N² m² s] (mean, 95% CI)")
    ax.set_title(f"{task}: energy index per policy")
    fig.tight_layout()
    files.append(out / "energy_index.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    # time series: every non-sweep policy, plus the sweep's two ends
    sweep = [r for r in rows if r.kind == "null-space"]
    shown = [r for r in rows if r.kind in ("controller", "agent")]
    if sweep:
        shown += [sweep[0]] + ([sweep[-1]] if len(sweep) > 1 else [])
    dt = None
    for key, cum, fname, ylabel in (
        ("energy_index", True, "cumulative_energy.png", "∫₀ᵗ τᵀτ dt [N² m² s]"),
        ("f_cs_norm", False, "internal_force.png", "‖f_cs‖ [N]"),
        ("posture_error_norm", False, "posture_error.png", "‖posture error‖ [m, rad]"),
    ):
        fig, ax = plt.subplots(figsize=(8, 4.5))
        for r in shown:
            tr = res.results[r.name].traces
            if dt is None:
                dt = float(tr[0]["t"][0])  # first recorded time = one control period
            t, v = _mean_series(tr, key, cum, dt)
            ls = "--" if r.kind == "null-space" else ("-" if r.kind == "controller" else "-.")
            ax.plot(t, v, ls, label=r.name, lw=1.3)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(ylabel)
        if key != "energy_index":
            ax.set_yscale("log")
        ax.set_title(f"{task}: {ylabel.split(' [')[0]} (mean over episodes)")
        ax.legend(fontsize=7, ncol=2)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        files.append(out / fname)
        fig.savefig(files[-1], dpi=110)
        plt.close(fig)

    # 5. internal-force / energy plane with the Pareto front of the sweep
    fig, ax = plt.subplots(figsize=(7, 5.5))
    if sweep:
        P = np.array([[r.mean["internal_force_integral"], r.mean["energy_index"]] for r in sweep])
        ax.plot(
            P[:, 0], P[:, 1], "o-", color="tab:gray", ms=4, lw=0.8, label="null-space sweep (λ)"
        )
        front = pareto_front(P)
        ax.plot(P[front, 0], P[front, 1], "-", color="k", lw=2, label="Pareto front of the sweep")
        for r, (x, yv) in zip(sweep, P, strict=True):
            ax.annotate(
                f"λ={r.lam:g}", (x, yv), fontsize=6, xytext=(3, 3), textcoords="offset points"
            )
    marks = {"controller": "s", "agent": "^", "agent-aggregate": "*"}
    k_agent = 0
    for r in rows:
        if r.kind == "null-space":
            continue
        x, yv = r.mean["internal_force_integral"], r.mean["energy_index"]
        ax.plot(x, yv, marks[r.kind], color=colors[r.kind], ms=8 if r.kind != "agent" else 6)
        label, off = r.name, (4, -8)
        if r.kind != "controller":  # short labels, staggered: agents sit close together
            label = label.replace("residual on ", "res/").replace("training seeds", "seeds")
            off = (6, -12 - 9 * k_agent)
            k_agent += 1
        ax.annotate(label, (x, yv), fontsize=6.5, xytext=off, textcoords="offset points")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("internal force ∫ ‖f_cs‖ dt [N s]")
    ax.set_ylabel("energy index ∫ τᵀτ dt [N² m² s]")
    ax.set_title(f"{task}: internal force vs energy (means over episodes)")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    files.append(out / "pareto.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)
    return files


# ----------------------------------------------------------------------------- CLI
def _run(args: argparse.Namespace) -> int:
    from owmr_gym.cli import UsageError

    if args.seeds < 1:
        raise UsageError(f"--seeds must be >= 1, got {args.seeds}")
    tasks = TASKS if args.task == "both" else (args.task,)
    if args.env_id is not None and len(tasks) > 1:
        raise UsageError("--env-id names one task's env: use it with --task regulation|tracking")
    out = check_writable(Path(args.out))  # before any work
    for task in tasks:
        o = out / task if len(tasks) > 1 else out
        res = compare(
            task,
            args.seeds,
            o,
            lambdas=args.lambdas if args.lambdas is not None else DEFAULT_LAMBDAS,
            agents=args.agents,
            plots=not args.no_plots,
            env_id=args.env_id,
            allow_pickle=args.allow_pickle,
            ray=({"address": args.address, "num_cpus": args.num_cpus} if args.ray else None),
        )
        print(f"\n{task} on {res.env_id}, {args.seeds} episode(s) per policy, best return first")
        print(summary_table(res.rows))
        md = next((f for f in res.files if f.name == "results.md"), None)
        print(f"full tables (every metric): {md}; all files in {o}")
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``owmr compare``."""
    p = subparsers.add_parser(
        "compare",
        help="benchmark reference controllers, the null-space sweep and trained agents",
        description="Evaluate the reference controllers (with/without IFC), the null-space "
        "allocation across lambda and the trained agents on the same episodes; write a "
        "Markdown + CSV table and plots.",
    )
    p.add_argument("--task", required=True, choices=(*TASKS, "both"))
    p.add_argument(
        "--seeds",
        type=int,
        default=5,
        help="evaluation episodes (seeds 0..K-1) per policy (default 5)",
    )
    p.add_argument("--out", default="benchmark", help="output directory (default ./benchmark)")
    p.add_argument(
        "--lambdas",
        type=float,
        nargs="+",
        default=None,
        help=f"null-space sweep (default {' '.join(f'{x:g}' for x in DEFAULT_LAMBDAS)})",
    )
    p.add_argument(
        "--agents",
        nargs="*",
        default=None,
        metavar="MODEL",
        help="model directories/files (default: every pretrained agent of the task; "
        "--agents alone: none)",
    )
    p.add_argument(
        "--env-id",
        default=None,
        help="the env every policy runs on (one --task); default: the id the agents were "
        "trained on when they agree, else the task's latest version",
    )
    add_trust_arguments(p)
    p.add_argument("--no-plots", action="store_true", help="table only")
    p.add_argument(
        "--ray", action="store_true", help="evaluate the policies in parallel on Ray (same results)"
    )
    p.add_argument("--num-cpus", type=int, default=None, help="--ray: CPUs of the local Ray")
    p.add_argument("--address", default=None, help="--ray: join the Ray cluster at HOST:PORT")
    p.set_defaults(func=_run)
