"""Renders docs/reproduction.md from the numbers of :func:`baselines.reproduce.reproduce`."""

from __future__ import annotations

from typing import Any


def render(data: dict[str, Any], table: str, figs: list[str]) -> str:
    lines = ["# Reproduction of Section V", "", table, ""]
    for c in data["claims"]:
        lines.append(
            f"- {c['id']} {c['plant']}: {'holds' if c['holds'] else 'FAILS'}: {c['evidence']}"
        )
    for f in figs:
        lines.append(f"![{f}](figures/{f})")
    return "\n".join(lines) + "\n"
