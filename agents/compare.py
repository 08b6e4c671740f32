"""The benchmark: every policy on the same episodes, a table and plots; ``owmr compare``.

:func:`compare` evaluates, with :func:`agents.evaluate.evaluate` on the same env
configuration and evaluation seeds 0..K-1:

- the reference controllers, with and without the IFC (eq. 19): ``pd-plus``,
  ``pd-plus-ifc``, ``inverse-dynamics``, ``inverse-dynamics-ifc``, each with the paper's
  gains and the ``-tuned`` ones, and on a field env also the ``-field-tuned`` ones and the
  ``-field-capped`` ones (the field search with a constant output torque cap searched
  too) (:func:`reference_policies`);
- the null-space allocation (notes, section 5) of the task's motion controller
  across ``lambdas`` (the internal-force / energy sweep);
- the trained agents: by default every pretrained model of the task
  (``agents/pretrained/TASK/*/model.zip``: one per algorithm and training seed),
  plus an aggregate row per configuration over its training seeds (mean of the
  per-seed means, 95% Student-t interval across training seeds); agents are seeds of
  one configuration when their :data:`CONFIGURATION_FIELDS` agree.

``results.json`` records each agent row's ``interface`` (:func:`agent_interface`: the
algorithm, action mode, base controller, residual space and scale, hyperparameter file,
training env, seed and steps, and the aggregate row it belongs to) and each aggregate
row's ``members``, so that readers such as ``docs/benchmark/make_page.py`` never parse
the labels (top-level ``interface_schema``: :data:`INTERFACE_SCHEMA`).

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

import csv
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from owmr_gym.controllers import GAIN_SET_SUFFIXES, SEARCHED_GAIN_SETS, SEARCHED_LAWS

from .compare_agents import (
    CONFIGURATION_FIELDS,
    INTERFACE_SCHEMA,
    agent_interface,
    agent_label,
    residual_controller,
)
from .compare_tables import (
    REFERENCE_KINDS,
    markdown_table,
    paired_table,
    seeds_table,
    summary_table,
)
from .evaluate import (
    METRICS,
    EvalResult,
    _interval,
    check_env_id,
    evaluate,
    json_ready,
)
from .policies import (
    AGENT_NAMES,
    MODEL_FILE,
    PRETRAINED_DIR,
    check_task,
    load_agent,
)
from .runs import check_writable

__all__ = [
    "PAPER_POLICIES",
    "TUNED_POLICIES",
    "FIELD_TUNED_POLICIES",
    "FIELD_CAPPED_POLICIES",
    "FIELD_POLICIES",
    "GAIN_LABELS",
    "POLICIES_BY_GAINS",
    "REFERENCE_POLICIES",
    "reference_policies",
    "best_reference",
    "best_uncapped",
    "paired_statistics",
    "seed_statistics",
    "DEFAULT_LAMBDAS",
    "Row",
    "CompareResult",
    "INTERFACE_SCHEMA",
    "CONFIGURATION_FIELDS",
    "agent_interface",
    "residual_controller",
    "pareto_front",
    "load_rows",
    "pretrained_agents",
    "compare",
    "summary_table",
]

#: the control laws with the paper's gains (the CLI spellings of the laws every searched
#: gain set holds, ``owmr_gym.controllers.SEARCHED_LAWS``)
PAPER_POLICIES = tuple(SEARCHED_LAWS)


def _gain_set(gain_set: str) -> tuple[str, ...]:
    """The CLI spellings of :data:`PAPER_POLICIES` with the searched ``gain_set``."""
    return tuple(n + GAIN_SET_SUFFIXES[gain_set] for n in PAPER_POLICIES)


#: the same control laws with the gains of ``baselines/tuned.json`` (``owmr tune``)
TUNED_POLICIES = _gain_set("tuned")
#: ... with the gains searched on the task's field env (``owmr tune --field``)
FIELD_TUNED_POLICIES = _gain_set("field")
#: ... and with the gains and a constant output torque cap searched there (``owmr tune
#: --field --cap``)
FIELD_CAPPED_POLICIES = _gain_set("fieldcap")
#: the reference controllers of an ideal env
REFERENCE_POLICIES = PAPER_POLICIES + TUNED_POLICIES
#: those a field-conditions env adds (gain sets searched on the field env)
FIELD_POLICIES = FIELD_TUNED_POLICIES + FIELD_CAPPED_POLICIES
#: gain label ("paper gains", or the suffix of a searched set: "tuned", "field-tuned",
#: "field-capped") -> its reference policies, in the order of :data:`PAPER_POLICIES`
POLICIES_BY_GAINS: dict[str, tuple[str, ...]] = {
    "paper gains": PAPER_POLICIES,
    **{GAIN_SET_SUFFIXES[g][1:]: _gain_set(g) for g in SEARCHED_GAIN_SETS},
}
#: the gain label each reference policy name has (a row's ``gains``)
GAIN_LABELS = {n: label for label, names in POLICIES_BY_GAINS.items() for n in names}


def reference_policies(env_id: str | None) -> tuple[str, ...]:
    """The reference controllers scored on ``env_id``: paper gains and tuned, plus the
    field-tuned and field-capped ones on a field-conditions env
    (``owmr_gym.tasks.FIELD_IDS``)."""
    from owmr_gym.tasks import FIELD_IDS

    field = env_id is not None and env_id in FIELD_IDS.values()
    return REFERENCE_POLICIES + (FIELD_POLICIES if field else ())


#: lambda [(N / (N m))^2] of the null-space sweep: 0 = least ||f_cs||, large = min-norm torque
DEFAULT_LAMBDAS = (0.0, 1.0, 10.0, 100.0, 1e3, 1e4, 1e5)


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
    gains: str = ""  # reference controllers: a value of GAIN_LABELS ("tuned", ...)
    #: paired per-episode difference of the return against the best reference
    #: (:func:`agents.stats.paired_difference`; None for the best reference itself)
    vs_best: dict[str, Any] | None = None
    #: agent-aggregate rows: IQM and probability of improvement across training seeds
    across_seeds: dict[str, Any] | None = None
    #: agent rows: what was trained (:func:`agent_interface`, plus ``aggregate``: the
    #: aggregate row it belongs to or None); agent-aggregate rows: the
    #: :data:`CONFIGURATION_FIELDS` its members share, plus ``configuration``
    interface: dict[str, Any] | None = None
    #: agent-aggregate rows: the names of its per-seed agent rows
    members: list[str] | None = None

    @property
    def label(self) -> str:
        """The name with the gain set of a reference controller."""
        return f"{self.name} ({self.gains})" if self.gains else self.name


@dataclass
class CompareResult:
    """The rows, every evaluation result by row name, the env id, the files written."""

    task: str
    rows: list[Row]
    results: dict[str, EvalResult]
    files: list[Path] = field(default_factory=list)
    env_id: str = ""
    best_reference: str = ""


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


def _aggregate(name: str, rows: list[Row], configuration: str | None = None) -> Row:
    mean, ci = {}, {}
    for k in METRICS:
        m, lo, hi = _interval(np.array([r.mean[k] for r in rows]))
        mean[k], ci[k] = m, (lo, hi)
    detail = "mean over training seeds of " + ", ".join(r.name for r in rows)
    agg = Row(name, "agent-aggregate", len(rows), mean, ci, detail=detail)
    agg.members = [r.name for r in rows]
    if all(r.interface is not None for r in rows):  # the configuration they share
        first = rows[0].interface or {}
        agg.interface = {k: first.get(k) for k in CONFIGURATION_FIELDS}
        agg.interface["configuration"] = configuration
        for r in rows:
            r.interface["aggregate"] = name  # type: ignore[index]
    return agg


def _returns(res: EvalResult) -> np.ndarray:
    """(E,) per-episode returns, in seed order."""
    return np.array([float(e["return"]) for e in res.episodes])


def best_reference(rows: Sequence[Row]) -> Row:
    """The reference policy (a row of kind :data:`REFERENCE_KINDS`) with the best mean return."""
    refs = [r for r in rows if r.kind in REFERENCE_KINDS]
    if not refs:
        raise ValueError("no reference policy among the rows: cannot pick the best reference")
    return max(refs, key=lambda r: r.mean["return"])


def best_uncapped(page: dict) -> str:
    """The best reference controller of a ``results.json`` (``page``) among those without
    an output cap (gain label other than the ``-field-capped`` one's): the base of the
    structured constants (``docs/benchmark/structured.py``; a capped reference is the cap
    structure itself) and of the headroom arms (``docs/benchmark/headroom.py``)."""
    capped = GAIN_LABELS[FIELD_CAPPED_POLICIES[0]]
    refs = [r for r in page["rows"] if r["kind"] == "controller" and r.get("gains") != capped]
    if not refs:
        raise ValueError("no uncapped reference controller among the rows")
    return max(refs, key=lambda r: r["mean"]["return"])["policy"]


def paired_statistics(
    rows: Sequence[Row],
    results: dict[str, EvalResult],
    members: dict[str, list[str]] | None = None,
    reps: int = 5000,
) -> str:
    """Set ``vs_best`` of every row: the paired per-episode return difference (row minus
    the best reference, :func:`best_reference`) with 95 % Student-t and bootstrap
    intervals (:func:`agents.stats.paired_difference`). An agent-aggregate row is paired
    through its per-episode return averaged over its training seeds (``members``: the
    aggregate's name -> its per-seed row names). The upper bounds are clipped to what is
    possible: a return is never positive, so the difference is at most -mean(best).
    Every row must have been scored on the same episodes (same seeds). Returns the best
    reference's name."""
    from .stats import paired_difference

    best = best_reference(rows)
    b = _returns(results[best.name])
    seeds_b = [e["seed"] for e in results[best.name].episodes]
    cap = -float(b.mean())  # mean(a - b) <= 0 - mean(b)
    members = members or {}
    for r in rows:
        if r.name == best.name:
            r.vs_best = None
            continue
        names = members.get(r.name, [r.name])
        for n in names:
            if [e["seed"] for e in results[n].episodes] != seeds_b:
                raise ValueError(
                    f"{n!r} was not scored on the episodes of {best.name!r}: cannot pair them"
                )
        if len(b) < 2:
            r.vs_best = None
            continue
        a = np.mean([_returns(results[n]) for n in names], axis=0)
        d = paired_difference(a, b, reps=reps)
        for k in ("t_high", "boot_high"):
            d[k] = min(d[k], cap)
        d["mean"] = min(d["mean"], cap)
        d["against"] = best.name
        r.vs_best = d
    return best.name


def seed_statistics(
    agent_runs: Sequence[EvalResult], best: EvalResult, reps: int = 5000
) -> dict[str, Any]:
    """Across training seeds (the rliable methodology, :mod:`agents.stats`): the IQM of the
    returns, scores (seeds, episodes), with its stratified-bootstrap 95 % interval
    (training seeds resampled within each episode; clipped at 0, a return is never
    positive), and the probability of improvement P(agent > best reference) per episode,
    averaged over episodes, with its interval. With one training seed the intervals are
    NaN (there is no spread across seeds to resample)."""
    from .stats import iqm, probability_of_improvement, stratified_bootstrap

    x = np.array([_returns(r) for r in agent_runs])  # (seeds, episodes)
    y = _returns(best)[None, :]  # (1, episodes): a deterministic controller, one run
    n = x.shape[0]
    if n >= 2:
        point, lo, hi = stratified_bootstrap(iqm, x, reps=reps, upper=0.0)
        p, plo, phi = probability_of_improvement(x, y, reps=reps)
    else:
        point, lo, hi = min(iqm(x), 0.0), math.nan, math.nan
        p, plo, phi = probability_of_improvement(x, y, reps=100)[0], math.nan, math.nan
    return {
        "seeds": n,
        "episodes": x.shape[1],
        "iqm": point,
        "iqm_low": lo,
        "iqm_high": hi,
        "poi": p,
        "poi_low": plo,
        "poi_high": phi,
        "against": best.policy,
    }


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
    every policy runs on; default: the task's latest version (:data:`ENV_IDS`), whatever
    the agents were trained on. An agent trained on another env of the task (an older
    version, the field task) is scored on ``env_id`` and its label says what it was
    trained on. allow_pickle: legacy VecNormalize pickles.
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
        (str(PRETRAINED_DIR / task / str(a) if str(a) in AGENT_NAMES else a), Path(a).name)
        for a in agent_list
    ]
    loaded = [load_agent(src, name=nm, allow_pickle=allow_pickle) for src, nm in sources]
    eid = check_env_id(task, env_id)  # None: the task's latest version
    say(f"{task} on {eid}: {seeds} evaluation episode(s) per policy")
    for name in reference_policies(eid):
        jobs.append((name, name, "controller", None, name))
    for lam in lams:
        jobs.append((f"null-space λ={lam:g}", "null-space", "null-space", lam, "null-space"))
    labels = [agent_label(pol, task, eid) for pol in loaded]
    dup = sorted({lb for lb in labels if labels.count(lb) > 1})
    if dup:  # results are keyed by label: a duplicate would silently overwrite a run
        raise ValueError(
            f"two agents have the same label {dup[0]!r} (same algorithm, mode and seed); "
            "pass each trained model once"
        )
    interfaces: dict[str, dict[str, Any]] = {}
    for (src, nm), pol, label in zip(sources, loaded, labels, strict=True):
        jobs.append((label, pol, "agent", None, (src, nm, allow_pickle)))
        interfaces[label] = agent_interface(pol, task, src)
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
    # training seeds of one configuration (equal CONFIGURATION_FIELDS) form one aggregate
    by_algo: dict[tuple, list[Row]] = {}
    for (name, _, kind, lam, _), (res, dt) in zip(jobs, evaluated, strict=True):
        results[name] = res
        r = _row(name, kind, res, lam)
        if kind == "controller":
            r.gains = GAIN_LABELS[name]
        rows.append(r)
        say(f"  {r.label:<34} return {r.mean['return']:10.2f}  ({dt:.1f} s)")
        if kind == "agent":
            r.interface = interfaces[name]
            key = tuple(json.dumps(r.interface[k]) for k in CONFIGURATION_FIELDS)
            by_algo.setdefault(key, []).append(r)
    members: dict[str, list[str]] = {}
    shown = [rs[0].interface["configuration"] for rs in by_algo.values() if len(rs) > 1]
    for rs in by_algo.values():
        if len(rs) > 1:
            conf = rs[0].interface["configuration"]
            if shown.count(conf) > 1:  # same label, trained on different envs
                conf += f", trained on {str(rs[0].interface['trained_env_id']).split('/')[-1]}"
            agg = _aggregate(f"{conf}, {len(rs)} training seeds", rs, conf)
            rows.append(agg)
            members[agg.name] = list(agg.members or [])
    best = paired_statistics(rows, results, members) if seeds >= 2 else best_reference(rows).name
    for rs in by_algo.values():  # across training seeds, on the aggregate (or only) row
        agg_name = next((a for a, m in members.items() if m[0] == rs[0].name), None)
        target = next((r for r in rows if r.name == agg_name), rs[0])
        target.across_seeds = seed_statistics([results[r.name] for r in rs], results[best])
    res = CompareResult(task, rows, results, env_id=eid, best_reference=best)
    if out is not None:
        res.files = write_outputs(res, Path(out), seeds, env_kwargs, scenario, plots)
    return res


# ----------------------------------------------------------------------------- outputs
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
    text = (
        f"# Benchmark: {res.task}\n\n{cfg}. Mean ± half-width of the 95% interval "
        "(Student t over episodes; over training seeds for the bold aggregate rows).\n\n"
        + markdown_table(res.rows)
        + "\n"
    )
    if any(r.vs_best is not None for r in res.rows):
        text += (
            f"\n## Paired differences against the best reference ({res.best_reference})\n\n"
            "Per-episode return of the policy minus that of the best reference policy (best "
            "mean return among the reference controllers and the null-space sweep) on the "
            "same episodes; an aggregate row pairs the per-episode return averaged over its "
            "training seeds. Upper bounds clipped to what is possible (a return is never "
            "positive).\n\n" + paired_table(res.rows, res.best_reference) + "\n"
        )
    if any(r.across_seeds is not None for r in res.rows):
        text += (
            "\n## Across training seeds\n\n"
            "Scores (training seeds, episodes); IQM = mean of the middle 50 % of all "
            "scores, interval from resampling the training seeds within each episode "
            "(stratified bootstrap, 5000 resamples, clipped at 0); P(agent > best "
            "reference) = the chance that a training seed's agent scores above the best "
            "reference on an episode, averaged over episodes.\n\n" + seeds_table(res.rows) + "\n"
        )
    md.write_text(text)
    files.append(md)
    cs = out / "results.csv"
    with cs.open("w", newline="") as fh:
        w = csv.writer(fh)
        paired = ("mean", "t_low", "t_high", "boot_low", "boot_high")
        w.writerow(
            ["policy", "kind", "gains", "n", "lambda"]
            + [f"{k}_{s}" for k in METRICS for s in ("mean", "ci95_low", "ci95_high")]
            + [f"vs_best_{k}" for k in paired]
        )
        for r in res.rows:
            vals = []
            for k in METRICS:
                vals += [r.mean[k], r.ci95[k][0], r.ci95[k][1]]
            vals += [r.vs_best[k] if r.vs_best else "" for k in paired]
            w.writerow([r.name, r.kind, r.gains, r.n, "" if r.lam is None else r.lam, *vals])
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
                    "best_reference": res.best_reference,
                    "interface_schema": INTERFACE_SCHEMA,
                    "rows": [
                        {
                            "policy": r.name,
                            "kind": r.kind,
                            "gains": r.gains,
                            "n": r.n,
                            "lambda": r.lam,
                            "detail": r.detail,
                            "mean": r.mean,
                            "ci95": r.ci95,
                            "vs_best_reference": r.vs_best,
                            "across_seeds": r.across_seeds,
                            "interface": r.interface,
                            "members": r.members,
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
        from .compare_plots import make_plots

        files += make_plots(res, out)
    return files


def load_rows(path: str | Path) -> list[Row]:
    """The rows of a ``results.json`` written by :func:`compare` (means, intervals, gains,
    paired and across-seed statistics, agent interfaces and aggregate members), e.g. to
    redraw :func:`pareto_plot`."""
    js = json.loads(Path(path).read_text())
    nan = float("nan")
    return [
        Row(
            r["policy"],
            r["kind"],
            r["n"],
            {k: nan if v is None else v for k, v in r["mean"].items()},
            {k: tuple(nan if x is None else x for x in v) for k, v in r["ci95"].items()},
            r["lambda"],
            r.get("detail", ""),
            r.get("gains", ""),
            r.get("vs_best_reference"),
            r.get("across_seeds"),
            r.get("interface"),
            r.get("members"),
        )
        for r in js["rows"]
    ]
