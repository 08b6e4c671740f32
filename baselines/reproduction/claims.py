"""The claims of Section V as data, evaluated by one loop and reported with their margins.

Each :class:`Claim` compares the run with the IFC against the motion controller alone
on the same task, plant, force source and control period. Its ``quantity`` is a number
on the runs' own scale (a ratio with/without IFC, or a fraction of the run's own initial
error or force level), tested against ``threshold`` by ``inequality``. The thresholds
are readings of the paper's words, named below; the margin says how far the verdict is
from flipping, and a verdict within :data:`BORDERLINE` of its threshold is labelled so.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = [
    "Claim",
    "CLAIMS",
    "BORDERLINE",
    "REDUCES",
    "MUCH",
    "SIMILAR",
    "STABLE",
    "TRACKED",
    "NOT_ZEROED",
    "AROUND_ZERO",
    "evaluate",
    "evaluate_all",
    "pair_names",
]

Metrics = dict[str, Any]

#: "reduces": the ratio with/without IFC is below 0.95 (a 5 % change, not noise)
REDUCES = 0.95
#: "much larger without", "reduced significantly": by at least a factor 2
MUCH = 0.5
#: "similar": the ratio with/without IFC is within 10 % of 1
SIMILAR = 0.10
#: "does not affect the stability": the final error is below 10 % of the start error
STABLE = 0.10
#: "successfully tracked, errors limited": the error over the 2nd half stays within 2 %
#: of the start error (the posture settling band, ``metrics.SETTLE_FRACTION``)
TRACKED = 0.02
#: "could not be reduced to zero": the late force level keeps at least 10 % of the
#: no-IFC run's late level
NOT_ZEROED = 0.10
#: "fluctuate around zero": every component's late mean is below half its late RMS
AROUND_ZERO = 0.5
#: a verdict whose relative margin is below this is labelled borderline
BORDERLINE = 0.10


def _ratio(a: float | None, b: float | None) -> float:
    """b / a; inf when b is missing (never settled) or a is 0 or missing."""
    if b is None or a is None or a == 0.0:
        return math.inf
    return b / a


def _t(v: float | None) -> str:
    return "never" if v is None else f"{v:.4g} s"


@dataclass(frozen=True)
class Claim:
    """One claim of Section V: ``value(a, b) inequality threshold`` must hold.

    ``a``, ``b``: the metrics without and with the IFC (:mod:`.metrics`).
    ``quantity`` says in words what ``value`` computes; ``evidence(a, b)`` quotes the
    underlying numbers.
    """

    id: str
    task: str
    statement: str
    quantity: str
    value: Callable[[Metrics, Metrics], float]
    inequality: str  # "<" or ">"
    threshold: float
    evidence: Callable[[Metrics, Metrics], str]

    def __post_init__(self) -> None:
        if self.inequality not in ("<", ">"):
            raise ValueError(f"Claim.inequality must be '<' or '>', got {self.inequality!r}")

    def check(self, a: Metrics, b: Metrics) -> dict[str, Any]:
        """{value, holds, margin, borderline}: margin = (threshold - value) / threshold for
        "<" and (value - threshold) / threshold for ">"; positive when the claim holds."""
        q = float(self.value(a, b))
        if self.inequality == "<":
            holds, margin = q < self.threshold, (self.threshold - q) / abs(self.threshold)
        else:
            holds, margin = q > self.threshold, (q - self.threshold) / abs(self.threshold)
        if math.isnan(q):
            holds, margin = False, -math.inf
        return {
            "value": q,
            "holds": bool(holds),
            "margin": float(margin),
            "borderline": bool(abs(margin) < BORDERLINE),
        }


def _r(key: str) -> Callable[[Metrics, Metrics], float]:
    return lambda a, b: _ratio(a[key], b[key])


def _ev(key: str, unit: str = "") -> Callable[[Metrics, Metrics], str]:
    u = f" {unit}" if unit else ""
    return lambda a, b: f"{key} {a[key]:.4g} -> {b[key]:.4g}{u}"


CLAIMS: tuple[Claim, ...] = (
    Claim(
        "V-A.1", "regulation",
        "the IFC does not affect the stability of the motion controller",
        "final ||e|| with IFC / ||e(0)||",
        lambda a, b: b["final_error"] / b["initial_error"], "<", STABLE,
        lambda a, b: f"final ||e|| {a['final_error']:.3g} without, {b['final_error']:.3g} with "
        f"(start {b['initial_error']:.3g})",
    ),
    Claim(
        "V-A.2", "regulation",
        "the IFC reduces the overshoot of the speed response",
        "max(peak speed ratio, peak |theta'| ratio), with / without",
        lambda a, b: max(_ratio(a["peak_speed"], b["peak_speed"]),
                         _ratio(a["peak_turn_rate"], b["peak_turn_rate"])), "<", REDUCES,
        lambda a, b: f"peak speed {a['peak_speed']:.4g} -> {b['peak_speed']:.4g} m/s, peak "
        f"|theta'| {a['peak_turn_rate']:.4g} -> {b['peak_turn_rate']:.4g} rad/s",
    ),
    Claim(
        "V-A.3", "regulation",
        "the IFC reduces the energy index int tau^T tau",
        "int tau^T tau dt, with / without",
        _r("energy_integral"), "<", REDUCES, _ev("energy_integral"),
    ),
    Claim(
        "V-A.4", "regulation",
        "the internal forces are much larger without the IFC (over the run)",
        "int ||f_cs|| dt, with / without",
        _r("f_cs_integral"), "<", MUCH, _ev("f_cs_integral", "N s"),
    ),
    Claim(
        "V-A.4b", "regulation",
        "the amplitudes of the internal forces are much larger without the IFC (peak)",
        "max ||f_cs||, with / without",
        _r("f_cs_peak"), "<", MUCH, _ev("f_cs_peak", "N"),
    ),
    Claim(
        "V-A.5", "regulation",
        "the internal force converges in both cases, and zeros in a shorter time with the IFC",
        "time until ||f_cs|| stays below 1 % of the run's own peak, with / without",
        _r("f_cs_settling_time"), "<", REDUCES,
        lambda a, b: f"{_t(a['f_cs_settling_time'])} without, {_t(b['f_cs_settling_time'])} with",
    ),
    Claim(
        "V-B.1", "tracking",
        "the trajectory is tracked and the errors are limited, with and without the IFC",
        "max ||e|| over the 2nd half (worse of the two) / ||e(0)||",
        lambda a, b: max(a["max_error_second_half"], b["max_error_second_half"])
        / a["initial_error"], "<", TRACKED,
        lambda a, b: f"max ||e|| over the 2nd half {a['max_error_second_half']:.3g} without, "
        f"{b['max_error_second_half']:.3g} with (start {a['initial_error']:.3g})",
    ),
    Claim(
        "V-B.2", "tracking",
        "the tracking errors are similar with and without the IFC",
        "|RMS ||e|| with / without - 1|",
        lambda a, b: abs(_ratio(a["rms_error"], b["rms_error"]) - 1.0), "<", SIMILAR,
        _ev("rms_error"),
    ),
    Claim(
        "V-B.2b", "tracking",
        "the transient response is better with the IFC",
        "posture settling time (2 % of ||e(0)||), with / without",
        _r("settling_time"), "<", REDUCES,
        lambda a, b: f"settling {_t(a['settling_time'])} without, {_t(b['settling_time'])} with",
    ),
    Claim(
        "V-B.3", "tracking",
        "the IFC effectively reduces the energy index integral",
        "int tau^T tau dt, with / without",
        _r("energy_integral"), "<", REDUCES, _ev("energy_integral"),
    ),
    Claim(
        "V-B.4", "tracking",
        "the IFC reduces the internal forces significantly",
        "int ||f_cs|| dt, with / without",
        _r("f_cs_integral"), "<", MUCH,
        lambda a, b: f"f_cs_integral {a['f_cs_integral']:.4g} -> {b['f_cs_integral']:.4g} N s; "
        f"peak {a['f_cs_peak']:.4g} -> {b['f_cs_peak']:.4g} N",
    ),
    Claim(
        "V-B.5", "tracking",
        "with the IFC the internal force is not reduced to zero",
        "RMS ||f_cs|| over the 2nd half, with / without",
        _r("f_cs_rms_second_half"), ">", NOT_ZEROED, _ev("f_cs_rms_second_half", "N"),
    ),
    Claim(
        "V-B.5b", "tracking",
        "with the IFC the internal force fluctuates around zero",
        "max_j |mean f_cs,j| / RMS f_cs,j over the 2nd half, with IFC",
        lambda a, b: b["f_cs_bias_second_half"], "<", AROUND_ZERO,
        lambda a, b: f"late bias {a['f_cs_bias_second_half']:.3g} without, "
        f"{b['f_cs_bias_second_half']:.3g} with",
    ),
)  # fmt: skip

_BASE = {"regulation": "pdplus", "tracking": "invdyn"}
#: force source -> the IFC row's suffix: the true f at the previous torque, the eq. (7)
#: estimate, the true f at the current torque (``runner.FORCE_SOURCE``)
_SUFFIX = {"measured": "+ifc", "estimated": "+ifc-est", "current": "+ifc-now"}


def pair_names(task: str, force_source: str) -> tuple[str, str]:
    """The (without IFC, with IFC) controller rows of ``task`` for ``force_source``."""
    base = _BASE[task]
    return base, base + _SUFFIX[force_source]


def evaluate(
    runs: dict[tuple[str, str, str], Metrics],
    plant: str,
    force_source: str,
    claims: tuple[Claim, ...] = CLAIMS,
) -> list[dict[str, Any]]:
    """Every claim on ``plant`` with the IFC fed ``force_source``; ``runs`` maps
    (plant, task, controller) to metrics. A claim whose rows are missing is skipped."""
    out = []
    for c in claims:
        a_name, b_name = pair_names(c.task, force_source)
        a, b = runs.get((plant, c.task, a_name)), runs.get((plant, c.task, b_name))
        if a is None or b is None:
            continue
        out.append({
            "id": c.id, "plant": plant, "force_source": force_source, "claim": c.statement,
            "quantity": c.quantity, "inequality": c.inequality, "threshold": c.threshold,
            **c.check(a, b), "evidence": c.evidence(a, b),
        })  # fmt: skip
    return out


def evaluate_all(runs: dict[tuple[str, str, str], Metrics]) -> list[dict[str, Any]]:
    """:func:`evaluate` for every (plant, force source) present in ``runs``."""
    plants = list(dict.fromkeys(k[0] for k in runs))
    return [c for p in plants for s in _SUFFIX for c in evaluate(runs, p, s)]
