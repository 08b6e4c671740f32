"""Learning curves of ``owmr train`` runs against the reference policies; ``owmr plot``.

A run directory of ``owmr train`` holds ``config.json`` and ``evaluations.npz``
(stable-baselines3's ``EvalCallback`` log: ``timesteps`` (T,) env steps and
``results`` (T, E) the return of each of the E evaluation episodes at each point).
:func:`learning_curve` takes the mean return of each evaluation point per run,
then the mean over the runs (training seeds) with a 95 % Student-t interval across
seeds (clipped at 0: a return is never positive; NaN with one run).

:func:`reference_lines` scores reference controllers on *the same evaluation
episodes* the runs' callbacks played (``agents._learn.EVAL_PROTOCOLS``): a ``"fixed"``
run (the default) replays episodes seeded 10**6 + i, i < eval_episodes, at every
evaluation, which :func:`agents.evaluate.evaluate` plays with ``seed=10**6``; an older
``"stream"`` run's evaluation env is ``make_vec_env(env_id, n_envs=1, seed=10**6 + seed)``
(after the k-th resume, seed + 100000 k), whose episodes
:func:`agents.evaluate.evaluate_stream` replays. A line is the mean return over
every evaluation episode of every run, with the run's env id and keywords (the
residual interface keywords dropped: a controller acts in torque mode). Each distinct
evaluation is played once (:mod:`agents.plot_cache`: in the process, and across ``owmr
plot`` commands into one output directory through ``OUT/.owmr-cache/``).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._learn import EVAL_SEED_OFFSET, RESUME_SEED_STRIDE, eval_seeds
from .policies import INTERFACE_KEYS, TASKS
from .runs import CONFIG_FILE, EVAL_FILE, checkpoints

__all__ = [
    "Run",
    "LearningCurve",
    "load_run",
    "load_runs",
    "learning_curve",
    "flatness",
    "FLAT_TOLERANCE",
    "VERDICTS",
    "reference_lines",
    "plot_learning_curve",
    "add_parser",
]


@dataclass
class Run:
    """One run: its directory, config, ``timesteps`` (T,) and ``results`` (T, E)."""

    path: Path
    config: dict[str, Any]
    timesteps: np.ndarray
    results: np.ndarray


@dataclass
class LearningCurve:
    """Mean evaluation return over runs: ``timesteps`` (T,), ``per_run`` (R, T) (each run's
    mean over its evaluation episodes), ``mean``, ``low``, ``high`` (T,) (95 % t interval
    across runs, clipped at 0; NaN for one run), and ``references`` (name -> mean return on
    the same evaluation episodes)."""

    task: str
    env_id: str
    runs: list[Path]
    timesteps: np.ndarray
    per_run: np.ndarray
    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray
    references: dict[str, float] = field(default_factory=dict)


def load_run(path: str | Path) -> Run:
    """Read a run directory's ``config.json`` and ``evaluations.npz``.

    ``FileNotFoundError`` for a missing directory or file; ``ValueError`` for a file that
    is not an EvalCallback log (keys, shapes, non-finite returns)."""
    d = Path(path)
    if not d.is_dir():
        raise FileNotFoundError(f"no such run directory: {d}")
    cfg_file, ev_file = d / CONFIG_FILE, d / EVAL_FILE
    if not cfg_file.is_file():  # a run still going (or interrupted): its newest checkpoint's
        cks = [c for c in checkpoints(d) if c.config.is_file()]
        if not cks:
            raise FileNotFoundError(
                f"{d} is not an owmr train run directory: no {CONFIG_FILE} (nor a checkpoint "
                "config)"
            )
        cfg_file = cks[-1].config
    if not ev_file.is_file():
        raise FileNotFoundError(
            f"no {EVAL_FILE} in {d}: the run has no evaluation log (EvalCallback writes it "
            "at every evaluation; was the run evaluated at least once?)"
        )
    try:
        config = json.loads(cfg_file.read_text())
    except (ValueError, OSError) as exc:
        raise ValueError(f"corrupt run config {cfg_file}: {exc}") from exc
    if not isinstance(config, dict) or not {"task", "env_id", "seed"} <= set(config):
        raise ValueError(f"run config {cfg_file} lacks task, env_id or seed")
    try:
        with np.load(ev_file, allow_pickle=False) as z:
            t, r = np.asarray(z["timesteps"]), np.asarray(z["results"], dtype=float)
    except (KeyError, ValueError, OSError) as exc:
        raise ValueError(
            f"{ev_file} is not an EvalCallback log (needs arrays timesteps and results): {exc}"
        ) from exc
    t = t.reshape(-1)
    if r.ndim != 2 or r.shape[0] != t.size or t.size < 1 or r.shape[1] < 1:
        raise ValueError(
            f"{ev_file}: results must be (evaluations, episodes) with one row per timestep, "
            f"got timesteps {t.shape} and results {r.shape}"
        )
    if not np.all(np.isfinite(r)) or np.any(np.diff(t) <= 0):
        raise ValueError(f"{ev_file}: returns must be finite and timesteps increasing")
    return Run(d, config, t.astype(np.int64), r)


def load_runs(paths: Sequence[str | Path], task: str | None = None) -> list[Run]:
    """Load runs that can be averaged: at least one, all of ``task`` (when given), the same
    env id, env keywords and evaluation episodes, and the same evaluation timesteps, or the
    same number of evaluations each less than half the first run's shortest evaluation
    interval from the first run's (e.g. a run resumed from a checkpoint taken mid-way
    through an ARS iteration, whose step count includes that iteration's partial steps);
    :func:`learning_curve` then plots each evaluation at the runs' mean step."""
    if not paths:
        raise ValueError("no runs given: pass one or more owmr train run directories")
    if task is not None and task not in TASKS:
        raise ValueError(f"unknown task {task!r}; allowed: {', '.join(TASKS)}")
    runs = [load_run(p) for p in paths]
    first = runs[0]
    for r in runs:
        if task is not None and r.config["task"] != task:
            raise ValueError(f"{r.path} is a {r.config['task']} run, not {task}")
        for key in ("task", "env_id", "env_kwargs"):
            if r.config.get(key) != first.config.get(key):
                raise ValueError(
                    f"runs differ in {key}: {first.path} has {first.config.get(key)!r}, "
                    f"{r.path} has {r.config.get(key)!r}; plot one configuration at a time"
                )
        if r.results.shape[1] != first.results.shape[1]:
            raise ValueError(
                f"runs differ in evaluation episodes: {first.path} has "
                f"{first.results.shape[1]}, {r.path} has {r.results.shape[1]}"
            )
        if not _same_evaluations(r.timesteps, first.timesteps):
            raise ValueError(
                f"runs have different evaluation timesteps: {first.path} "
                f"{first.timesteps.tolist()}, {r.path} {r.timesteps.tolist()}; "
                "average runs with the same eval_freq and budget"
            )
    seeds = [r.config["seed"] for r in runs]
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"two runs have the same training seed ({seeds}): pass each run once")
    return runs


def _same_evaluations(t: np.ndarray, ref: np.ndarray) -> bool:
    """The same evaluations: equal steps, or as many, each within half an interval."""
    if np.array_equal(t, ref):
        return True
    if t.shape != ref.shape or len(ref) < 2:
        return False
    gap = float(np.min(np.diff(ref)))
    return bool(np.max(np.abs(t.astype(float) - ref)) < gap / 2)


def learning_curve(runs: Sequence[Run]) -> LearningCurve:
    """Mean and 95 % Student-t interval across runs of the mean evaluation return."""
    from scipy import stats

    if not runs:
        raise ValueError("no runs given")
    per_run = np.array([r.results.mean(axis=1) for r in runs])  # (R, T)
    n = per_run.shape[0]
    mean = per_run.mean(axis=0)
    if n >= 2:
        half = stats.t.ppf(0.975, n - 1) * per_run.std(axis=0, ddof=1) / math.sqrt(n)
        low, high = mean - half, np.minimum(mean + half, 0.0)  # a return is never positive
    else:
        low = high = np.full_like(mean, np.nan)
    c = runs[0].config
    steps = np.stack([r.timesteps for r in runs])  # (R, T); equal, or within half an interval
    t = np.rint(steps.mean(axis=0)).astype(np.int64)  # (equal steps: those steps)
    paths = [r.path for r in runs]
    return LearningCurve(c["task"], c["env_id"], paths, t, per_run, mean, low, high)


#: the equivalence margin of the flatness test: a gain within this fraction of the final
#: mean return counts as no change
FLAT_TOLERANCE = 0.02
#: the verdicts of :func:`flatness`
VERDICTS = ("flat", "rising", "falling", "undecided")


def flatness(curve: LearningCurve, fraction: float = 1 / 3) -> dict[str, Any]:
    """Has the learning curve stopped changing by the end of its budget?

    Each run's mean evaluation return is fitted by a straight line over the last
    ``fraction`` of the evaluation points (at least 3); ``gain`` is the slope times
    the span of those points [return units], averaged over runs, with a 95 % Student-t
    interval across runs (NaN for one run). The verdict is an equivalence test with the
    margin m = FLAT_TOLERANCE x |final mean return|: ``"flat"`` when the whole interval
    lies within +-m (one run: |gain| <= m), ``"rising"`` / ``"falling"`` when it excludes
    0 and is not within the margin, else ``"undecided"`` (too few seeds or too noisy to
    tell: not evidence of a flat curve). Returns {"from_step", "to_step", "points",
    "gain", "low", "high", "final", "margin", "verdict", "flat"} (flat: verdict ==
    "flat").
    """
    from scipy import stats

    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], got {fraction!r}")
    t = np.asarray(curve.timesteps, dtype=float)
    k = max(3, math.ceil(len(t) * fraction))
    if len(t) < 3:
        raise ValueError(f"a flatness test needs 3 or more evaluation points, got {len(t)}")
    k = min(k, len(t))
    tt = t[-k:]
    gains = np.array([np.polyfit(tt, y[-k:], 1)[0] * (tt[-1] - tt[0]) for y in curve.per_run])
    g = float(gains.mean())
    n = len(gains)
    if n >= 2:
        half = float(stats.t.ppf(0.975, n - 1) * gains.std(ddof=1) / math.sqrt(n))
        low, high = g - half, g + half
    else:
        low = high = math.nan
    final = float(curve.mean[-1])
    margin = FLAT_TOLERANCE * abs(final)
    lo, hi = (low, high) if n >= 2 else (g, g)
    if -margin <= lo and hi <= margin:
        verdict = "flat"
    elif n >= 2 and lo > 0.0:
        verdict = "rising"
    elif n >= 2 and hi < 0.0:
        verdict = "falling"
    else:
        verdict = "undecided"
    return {"from_step": int(tt[0]), "to_step": int(tt[-1]), "points": int(k), "gain": g,
            "low": low, "high": high, "final": final, "margin": margin, "verdict": verdict,
            "flat": verdict == "flat"}  # fmt: skip


def _segments(run: Run) -> list[tuple[int, int]]:
    """(first seed of the evaluation env, number of evaluation points) per training segment
    (a resumed run rebuilds its evaluation env with seed + 100000 k at the k-th resume)."""
    bounds = [int(b) for b in run.config.get("resumed_at", [])]
    seed = int(run.config["seed"])
    out, lo = [], -1
    for k, hi in enumerate([*bounds, int(run.timesteps[-1])]):
        n = int(np.sum((run.timesteps > lo) & (run.timesteps <= hi)))
        if n:
            out.append((EVAL_SEED_OFFSET + seed + RESUME_SEED_STRIDE * k, n))
        lo = hi
    return out


def reference_lines(
    runs: Sequence[Run],
    policies: Sequence[str] | None = None,
    cache: str | Path | None = None,
) -> dict[str, float]:
    """Mean return of each reference policy over every evaluation episode the runs'
    callbacks played (:func:`agents.evaluate.evaluate_stream`), on the runs' env id and
    physics keywords. ``policies``: default :func:`agents.compare.reference_policies` of
    the runs' env (paper gains and tuned, plus field-tuned on a field env).

    Each distinct evaluation (policy, task, env id and keywords, episodes, code) is played
    once per process and remembered (:mod:`agents.plot_cache`: the runs of a ``"fixed"``
    configuration, and the curves of one section, replay the same episodes); ``cache``:
    a cache file (:func:`agents.plot_cache.cache_path`) that keeps them across processes
    (None: the in-process memo only). The lines equal the uncached ones bit for bit."""
    from .compare import reference_policies
    from .evaluate import evaluate, evaluate_stream
    from .plot_cache import cached_returns

    if policies is None:
        policies = reference_policies(runs[0].config.get("env_id"))

    out = {}
    for name in policies:
        returns = []
        for r in runs:
            kw = {k: v for k, v in (r.config.get("env_kwargs") or {}).items()}
            kw = {k: v for k, v in kw.items() if k not in INTERFACE_KEYS}
            task, env_id = r.config["task"], r.config["env_id"]
            if r.config.get("eval_protocol", "stream") == "fixed":  # the same episodes each time
                seeds = eval_seeds(r.config)

                def fixed(name=name, task=task, seeds=seeds, kw=kw, env_id=env_id):
                    res = evaluate(name, task, len(seeds), seeds[0], env_kwargs=kw,
                                   env_id=env_id)  # fmt: skip
                    return [e["return"] for e in res.episodes]

                episodes = {"protocol": "fixed", "seeds": seeds}
                returns += cached_returns(fixed, name, task, env_id, kw, episodes, cache)
                continue
            for first, n in _segments(r):
                per = int(r.results.shape[1])

                def stream(name=name, task=task, first=first, n=n, per=per, kw=kw, env_id=env_id):
                    blocks = evaluate_stream(name, task, first, n, per, kw, env_id=env_id)
                    return [e["return"] for b in blocks for e in b]

                episodes = {"protocol": "stream", "first_seed": first, "evaluations": n,
                            "episodes": per}  # fmt: skip
                returns += cached_returns(stream, name, task, env_id, kw, episodes, cache)
        out[name] = float(np.mean(returns))
    return out


def plot_learning_curve(curve: LearningCurve, out: str | Path, label: str | None = None) -> Path:
    """Write the curve (mean and interval over runs, each run thin) with a horizontal line
    per reference policy as PNG ``out``; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    fig, ax = plt.subplots(figsize=(9, 5))
    t = curve.timesteps
    for pr in curve.per_run:
        ax.plot(t, pr, "-", color="tab:red", lw=0.6, alpha=0.35)
    n = len(curve.runs)
    name = label or "agent"
    ax.plot(t, curve.mean, "o-", color="tab:red", lw=2, ms=4, label=f"{name} (mean of {n} run(s))")
    if n >= 2:
        ax.fill_between(
            t, curve.low, curve.high, color="tab:red", alpha=0.2, label="95% t interval"
        )
    styles = ["-", "--", "-.", ":"]
    refs = sorted(curve.references.items(), key=lambda kv: -kv[1])
    # the axis spans the runs and the best reference (weaker references would squash the
    # curve into a line): those below it are listed in the legend as off the axis
    span = [*curve.per_run.ravel(), *([refs[0][1]] if refs else [])]
    lo, hi = float(np.min(span)), float(np.max(span))
    pad = max(0.25 * (hi - lo), 0.02 * max(abs(lo), abs(hi)), 1e-6)
    ax.set_ylim(lo - pad, hi + pad)
    for i, (ref, v) in enumerate(refs):
        off = " (below the axis)" if v < lo - pad else ""
        ax.axhline(v, ls=styles[i % 4], lw=1.2, color=f"C{(i % 9) + 1}",
                   label=f"{ref}: {v:.1f}{off}")  # fmt: skip
    ax.set_xlabel("env steps")
    ax.set_ylabel("evaluation return (mean over episodes)")
    ax.set_title(f"{curve.task} ({curve.env_id}): learning curve vs reference policies")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


# ----------------------------------------------------------------------------- CLI
def _run(args: argparse.Namespace) -> int:
    from owmr_gym.cli import UsageError

    from .plot_cache import cache_path
    from .runs import check_writable

    if not args.runs:
        raise UsageError("--runs needs at least one run directory")
    out = check_writable(Path(args.out))  # before any work
    runs = load_runs(args.runs, args.task)
    curve = learning_curve(runs)
    refs = [] if args.references == ["none"] else args.references  # None: the default set
    cache = None if args.no_cache else cache_path(out)
    curve.references = reference_lines(runs, refs, cache) if refs != [] else {}
    label = args.label or f"{runs[0].config.get('algo', 'agent')}".upper()
    stem = args.name or f"learning_curve_{curve.task}"
    png = plot_learning_curve(curve, out / f"{stem}.png", label)
    data = {
        "task": curve.task,
        "env_id": curve.env_id,
        "runs": [str(p) for p in curve.runs],
        "timesteps": curve.timesteps.tolist(),
        "per_run": curve.per_run.tolist(),
        "mean": curve.mean.tolist(),
        "low": [None if not math.isfinite(x) else x for x in curve.low.tolist()],
        "high": [None if not math.isfinite(x) else x for x in curve.high.tolist()],
        "references": curve.references,
    }
    if len(curve.timesteps) >= 3:
        fl = data["flatness"] = {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in flatness(curve).items()
        }
    (out / f"{stem}.json").write_text(json.dumps(data, indent=1))
    best = float(np.max(curve.mean))
    print(f"{curve.task} on {curve.env_id}: {len(runs)} run(s), {len(curve.timesteps)} points")
    print(f"  best mean evaluation return {best:.1f}")
    if "flatness" in data:
        iv = "" if fl["low"] is None else f" [{fl['low']:+.1f}, {fl['high']:+.1f}]"
        print(f"  gain over steps {fl['from_step']}..{fl['to_step']}: {fl['gain']:+.1f}{iv}"
              f" (margin +-{fl['margin']:.1f}) -> {fl['verdict']}")  # fmt: skip
    for k, v in sorted(curve.references.items(), key=lambda kv: -kv[1]):
        print(f"  {k:<28} {v:10.1f}")
    print(f"wrote {png} and {out / f'{stem}.json'}")
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``owmr plot``."""
    p = subparsers.add_parser(
        "plot",
        help="learning curves of owmr train runs against the reference policies",
        description="Plot evaluation return vs env steps of one configuration's runs (mean "
        "and 95% interval over training seeds, from each run's evaluations.npz) with each "
        "reference policy's mean return on the same evaluation episodes as a horizontal "
        "line; PNG and JSON.",
    )
    p.add_argument("--runs", nargs="+", required=True, metavar="DIR", help="run directories")
    p.add_argument("--task", choices=TASKS, default=None, help="check the runs are this task's")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument(
        "--references",
        nargs="+",
        default=None,
        metavar="NAME",
        help="reference controllers to draw (default: paper-gain and tuned PD+ and inverse "
        "dynamics, with and without IFC, and field-tuned on a field env; 'none': no lines)",
    )
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="score the reference lines afresh, without reading or writing the cache "
        "OUT/.owmr-cache/reference_lines.json (each evaluation is still played once per "
        "process); the cache is keyed by the inputs and the code, so it is never stale",
    )
    p.add_argument("--label", default=None, help="legend label of the runs (default: the algo)")
    p.add_argument("--name", default=None, help="file stem (default learning_curve_TASK)")
    p.set_defaults(func=_run)
