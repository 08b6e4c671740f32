"""Row access and cell formatting shared by the reproduction report's sections: the
runs of one ``owmr reproduce`` JSON by control period, each paper row at its finest
period, and the number formats of the tables."""

from __future__ import annotations

from typing import Any

from .convergence import main_runs
from .metrics import REPORTED

_COLS = [
    ("full", "measured"),
    ("full", "current"),
    ("full", "estimated"),
    ("compact", "measured"),
    ("compact", "current"),
    ("compact", "estimated"),
]
_SRC = {
    "measured": "true f (prev. tau)",
    "current": "true f (current tau)",
    "estimated": "eq. (7) f",
}
#: the convergence table's metrics: the reported ones and the above-cone share
CONV_KEYS = (*REPORTED, "above_cone_share")


def _esc(s: str) -> str:
    """Escape the pipes of norms (||x||) inside a Markdown table cell."""
    return s.replace("|", "\\|")


def _f(v: Any, nd: int = 4) -> str:
    if v is None:
        return "never"
    if isinstance(v, float):
        return f"{v:.{nd}g}"
    return str(v)


def _diag(g: Any) -> str:
    if isinstance(g, int | float):
        return f"{g:g} (scalar)"
    vals = list(g)
    if len(set(vals)) == 1:
        return f"diag({vals[0]:g}) of size {len(vals)}"
    if len(vals) % 3 == 0 and vals == vals[:3] * (len(vals) // 3):
        return f"diag({', '.join(f'{v:g}' for v in vals[:3])}) per wheel"
    return f"diag({', '.join(f'{v:g}' for v in vals)})"


def _flat(r: dict) -> dict:
    fu = r.get("friction_use")
    return {**r, "above_cone_share": None if fu is None else fu["share_periods"]}


def _runs(data: dict, dt: float) -> dict[tuple[str, str, str], dict]:
    return {
        (r["plant"], r["task"], r["controller"]): _flat(r) for r in data["runs"] if r["dt"] == dt
    }


def _by_dt(data: dict) -> dict[float, dict[tuple[str, str, str], dict]]:
    return {dt: _runs(data, dt) for dt in sorted({r["dt"] for r in data["runs"]}, reverse=True)}


def _paper(by: dict) -> dict:
    """``by`` without the rows beyond the paper (run at one dt only)."""
    return {d: {k: r for k, r in v.items() if "-dec" not in k[2] and "nsa" not in k[2]}
            for d, v in by.items()}  # fmt: skip


def _main(data: dict) -> dict[tuple[str, str, str], dict]:
    """Each paper row at its finest period (with its ``dt``)."""
    return main_runs(_paper(_by_dt(data)))


def _main_dts(data: dict) -> dict[tuple[str, str], float]:
    """{(plant, task): the finest period of its rows}."""
    out: dict[tuple[str, str], float] = {}
    for k, r in _main(data).items():
        out[k[:2]] = min(r["dt"], out.get(k[:2], r["dt"]))
    return out
