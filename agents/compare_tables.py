"""``owmr compare``'s tables: the compact terminal summary and the markdown tables of
the written results (all metrics, paired differences, across-seed statistics)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from .evaluate import METRICS

if TYPE_CHECKING:
    from .compare import Row

__all__ = ["HEADERS", "REFERENCE_KINDS", "SUMMARY_COLUMNS", "markdown_table", "paired_table",
           "seeds_table", "summary_table"]  # fmt: skip

#: the row kinds that are reference policies (the best of them is the paired baseline)
REFERENCE_KINDS = ("controller", "null-space")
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


def _vs(r: Row) -> str:
    """The paired difference against the best reference: mean [t low, t high]."""
    d = r.vs_best
    if d is None:
        return "best ref" if r.kind in REFERENCE_KINDS else "-"
    return f"{d['mean']:+.1f} [{d['t_low']:+.1f}, {d['t_high']:+.1f}]"


def _ret(r: Row) -> str:
    m, (lo, hi) = r.mean["return"], r.ci95["return"]
    if not math.isfinite(lo):
        return f"{m:.1f}"
    return f"{m:.1f} [{lo:.1f}, {min(hi, 0.0):.1f}]"  # a return is never positive


def summary_table(rows: list[Row]) -> str:
    """A compact plain-text table, best return first: policy (with its gain set),
    return with its 95% interval, the paired difference against the best reference with
    its 95% t interval ("vs best ref"), final posture error, energy index,
    internal-force integral (means)."""

    def g(x: float) -> str:
        return f"{x:.4g}" if abs(x) < 1e5 else f"{x:.3e}"

    ranked = sorted(rows, key=lambda r: -r.mean["return"])
    heads = [h for _, h in SUMMARY_COLUMNS]
    table = [("#", "policy", heads[0], "vs best ref [95% CI]", *heads[1:])]
    for i, r in enumerate(ranked, 1):
        table.append(
            (str(i), r.label, _ret(r), _vs(r), *(g(r.mean[k]) for k, _ in SUMMARY_COLUMNS[1:]))
        )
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
        name = f"**{r.label}**" if r.kind == "agent-aggregate" else r.label
        cells = " | ".join(_fmt(r.mean[k], r.ci95[k], k) for k in METRICS)
        lines.append(f"| {name} | {r.n} | {cells} |")
    return "\n".join(lines)


def paired_table(rows: list[Row], best: str) -> str:
    """Markdown: every policy's paired return difference against the best reference."""
    lines = [
        f"| policy | mean difference vs {best} | 95% t interval | 95% bootstrap interval "
        "| episodes won | interval excludes 0 |",
        "|---|---|---|---|---|---|",
    ]
    for r in sorted(rows, key=lambda r: -r.mean["return"]):
        d = r.vs_best
        if d is None:
            lines.append(f"| {r.label} | (the best reference) | | | | |")
            continue
        lines.append(
            f"| {r.label} | {d['mean']:+.2f} | [{d['t_low']:+.2f}, {d['t_high']:+.2f}] "
            f"| [{d['boot_low']:+.2f}, {d['boot_high']:+.2f}] | {d['wins']}/{d['n']} "
            f"| {'yes' if d['excludes_zero'] else 'no'} |"
        )
    return "\n".join(lines)


def seeds_table(rows: list[Row]) -> str:
    """Markdown: IQM and probability of improvement across training seeds per algorithm."""
    lines = [
        "| agent | training seeds | episodes | IQM of the return [95% stratified bootstrap] "
        "| P(agent > best reference) [95%] |",
        "|---|---|---|---|---|",
    ]

    def iv(lo: float, hi: float, f: str) -> str:
        return "n/a (one training seed)" if not math.isfinite(lo) else f"[{lo:{f}}, {hi:{f}}]"

    for r in rows:
        a = r.across_seeds
        if a is None:
            continue
        lines.append(
            f"| {r.label} | {a['seeds']} | {a['episodes']} | {a['iqm']:.1f} "
            f"{iv(a['iqm_low'], a['iqm_high'], '.1f')} | {a['poi']:.3f} "
            f"{iv(a['poi_low'], a['poi_high'], '.3f')} |"
        )
    return "\n".join(lines)
