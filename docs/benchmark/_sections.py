"""The command line the per-section scripts of this directory share (structured.py,
sharpness.py): ``--sections``, one JSON file per section, a summary line per section."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]


def run_sections(doc: str, sections: Sequence[str], name: str,
                 run: Callable[[str], dict[str, Any]],
                 report: Callable[[str, dict[str, Any]], None],
                 argv: list[str] | None = None) -> int:  # fmt: skip
    """Parse ``--sections`` (default: all of ``sections``), then per section write
    ``run(section)`` to ``docs/benchmark/SECTION/name`` and ``report`` it."""
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("--sections", nargs="+", default=list(sections), choices=list(sections))
    args = ap.parse_args(argv)
    for section in args.sections:
        res = run(section)
        path = ROOT / "docs" / "benchmark" / section / name
        path.write_text(json.dumps(res, indent=1) + "\n")
        report(section, res)
        print(f"wrote {path}")
    return 0
