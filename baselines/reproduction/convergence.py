"""Each metric across control periods: is the sampled-data closed loop converged in dt?

The controller and the zero-order hold run at the control period dt; within each period
the plant is integrated by the adaptive DOP853 (``runner.RTOL``), so what changes with dt
is the closed loop itself, not integration error.

The study (:data:`STUDY`): the tracking rows at :data:`DTS` and the full plant's
tracking rows also at the finer periods of :data:`FINE` (in the session-3 study they
changed by up to 109 % between dt = 0.0025 and 0.001 s); the regulation rows at
:data:`REGULATION_DTS` (they had settled). Each row's main result is its run at the
finest period it was run at.

**Criterion.** A metric has *settled* from dt_j on when its relative change between
every two successive periods of the study from dt_j down to the row's finest is below
:data:`CONVERGED` (|v(dt_i) - v(dt_(i+1))| / |v(dt_(i+1))|); it is *converged* when the
change between the row's two finest periods is below it (it has settled from the
second finest on, at least). :func:`table` reports both, per metric.
"""

from __future__ import annotations

import itertools
from typing import Any

from .claims import evaluate_all
from .metrics import REPORTED, relative_change

__all__ = [
    "DTS", "REGULATION_DTS", "FINE", "STUDY", "CONVERGED", "study_dts", "finest",
    "main_runs", "main_claims", "table", "verdicts", "worst",
]  # fmt: skip

DTS = (0.01, 0.005, 0.0025, 0.001)  #: [s] control periods of every tracking row
#: [s] control periods of the regulation rows: in the session-3 study every regulation
#: metric changed by less than 0.9 % between dt = 0.0025 and 0.001 s, so the study
#: stops there (its criterion still decides, from this run's numbers alone)
REGULATION_DTS = (0.01, 0.005, 0.0025)
#: (dt [s], plant, task): the finer periods, for the rows that had not settled at DTS
#: (the full plant's tracking rows, the physical plant's headline: its true-f rows still
#: moved by 1.3 % and 10 % between 0.001 and 0.0005 s in the 0.4.0 study, hence 0.00025 s;
#: the compact plant's tracking rows stop at 0.001 s for lack of machine time and are
#: reported as such)
FINE: tuple[tuple[float, str, str], ...] = (
    (0.0005, "full", "tracking"),
    (0.00025, "full", "tracking"),
)
#: every (dt, plant, task) cell of ``owmr reproduce --convergence``
STUDY: tuple[tuple[float, str, str], ...] = (
    *((d, p, "regulation") for d in REGULATION_DTS for p in ("full", "compact")),
    *((d, p, "tracking") for d in DTS for p in ("full", "compact")),
    *FINE,
)
#: a metric's change between successive periods below this counts as settled
CONVERGED = 0.01

Runs = dict[float, dict[tuple[str, str, str], dict[str, Any]]]


def study_dts() -> tuple[float, ...]:
    """Every period of the study, coarse to fine."""
    return tuple(sorted({d for d, _, _ in STUDY}, reverse=True))


def finest(runs: Runs) -> dict[tuple[str, str, str], float]:
    """{(plant, task, controller): the finest dt it was run at}."""
    out: dict[tuple[str, str, str], float] = {}
    for d in sorted(runs, reverse=True):
        for k in runs[d]:
            out[k] = d
    return out


def main_runs(runs: Runs) -> dict[tuple[str, str, str], dict[str, Any]]:
    """Each row's metrics at its finest dt (the main results), each with its ``dt``."""
    return {k: {**runs[d][k], "dt": d} for k, d in finest(runs).items()}


def main_claims(claims: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Of claims evaluated at several dt (each with a ``dt``), the one at the finest dt
    per (claim, plant, force source): the claims on the main results."""
    best: dict[tuple[str, str, str], dict[str, Any]] = {}
    for c in claims:
        k = (c["id"], c["plant"], c["force_source"])
        if k not in best or c["dt"] < best[k]["dt"]:
            best[k] = c
    return list(best.values())


def _settled(dts: list[float], vals: list[Any]) -> tuple[float | None, list[float]]:
    """(coarsest dt from which every successive change is below CONVERGED, or None;
    the successive changes) over the periods a row was run at."""
    ch = [relative_change(a, b) for a, b in itertools.pairwise(vals)]
    since = None
    for j in range(len(ch) - 1, -1, -1):
        if ch[j] >= CONVERGED:
            break
        since = dts[j]
    return since, ch


def table(
    runs: Runs, keys: tuple[str, ...] = REPORTED, dts: list[float] | None = None
) -> list[dict[str, Any]]:
    """One row per (plant, task, controller, metric) run at two or more periods:
    {plant, task, controller, metric, values: [one per dt of ``dts`` (default: every dt
    of ``runs``), coarse to fine, None where not run], dts: the periods run, change: the
    relative change between the two finest of them, settled_from: the coarsest dt from
    which every successive change is below :data:`CONVERGED` (None: not settled, i.e.
    the change between the two finest is not), converged: settled_from is not None}."""
    dts = sorted(runs, reverse=True) if dts is None else list(dts)
    keys_all = list(dict.fromkeys(k for d in dts for k in runs.get(d, {})))
    out = []
    for key in keys_all:
        ran = [d for d in dts if key in runs.get(d, {})]
        if len(ran) < 2:
            continue
        for k in keys:
            vals = [runs[d][key].get(k) for d in ran]
            since, ch = _settled(ran, vals)
            out.append({
                "plant": key[0], "task": key[1], "controller": key[2], "metric": k,
                "values": [runs[d][key].get(k) if key in runs.get(d, {}) else None
                           for d in dts],
                "dts": ran, "change": ch[-1], "settled_from": since,
                "converged": since is not None,
            })  # fmt: skip
    return out


def verdicts(runs: Runs) -> dict[tuple[str, str, str], list[bool | None]]:
    """{(claim id, plant, force source): [holds at each dt of ``runs``, coarse to fine;
    None where the claim's rows were not run]}."""
    dts = sorted(runs, reverse=True)
    per = [{(c["id"], c["plant"], c["force_source"]): c["holds"]
            for c in evaluate_all(runs[d])} for d in dts]  # fmt: skip
    keys = list(dict.fromkeys(k for v in per for k in v))
    return {k: [v.get(k) for v in per] for k in keys}


def worst(rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The row of :func:`table` with the largest change (None for an empty table)."""
    return max(rows, key=lambda r: r["change"]) if rows else None
