"""Each metric across control periods: is the sampled-data closed loop converged in dt?

The controller and the zero-order hold run at the control period dt; within each period
the plant is integrated by the adaptive DOP853 (``runner.RTOL``), so what changes with dt
is the closed loop itself, not integration error. :data:`DTS` are the periods of the
study; the finest is published as the main result.
"""

from __future__ import annotations

from typing import Any

from .claims import evaluate_all
from .metrics import REPORTED, relative_change

__all__ = ["DTS", "CONVERGED", "table", "verdicts", "worst"]

DTS = (0.01, 0.005, 0.0025, 0.001)  #: [s] control periods of the study
#: a metric counts as converged when its relative change between the two finest
#: periods is below this
CONVERGED = 0.01

Runs = dict[float, dict[tuple[str, str, str], dict[str, Any]]]


def table(runs: Runs, keys: tuple[str, ...] = REPORTED) -> list[dict[str, Any]]:
    """One row per (plant, task, controller, metric) present at every dt:
    {plant, task, controller, metric, values: [one per dt, coarse to fine], change}
    where ``change`` is the relative change between the two finest periods."""
    dts = sorted(runs, reverse=True)
    common = set.intersection(*(set(runs[d]) for d in dts))
    out = []
    for key in runs[dts[-1]]:
        if key not in common:
            continue
        for k in keys:
            vals = [runs[d][key].get(k) for d in dts]
            ch = relative_change(vals[-2], vals[-1]) if len(vals) > 1 else 0.0
            out.append({"plant": key[0], "task": key[1], "controller": key[2], "metric": k,
                        "values": vals, "change": ch})  # fmt: skip
    return out


def verdicts(runs: Runs) -> dict[tuple[str, str, str], list[bool]]:
    """{(claim id, plant, force source): [holds at each dt, coarse to fine]}."""
    dts = sorted(runs, reverse=True)
    out: dict[tuple[str, str, str], list[bool]] = {}
    for d in dts:
        for c in evaluate_all(runs[d]):
            out.setdefault((c["id"], c["plant"], c["force_source"]), []).append(c["holds"])
    return out


def worst(rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The row of :func:`table` with the largest change (None for an empty table)."""
    return max(rows, key=lambda r: r["change"]) if rows else None
