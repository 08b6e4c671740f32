"""The benchmark scripts' bad input: a clear argparse error (exit 2) naming what was
wrong, before anything is compiled or timed."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--base", "no-such-rev"], "--base 'no-such-rev': git archive failed"),
        (["--base", "HEAD", "--repeats", "0"], "--repeats must be >= 1, got 0"),
        ([], "the following arguments are required: --base"),
    ],
)
def test_ab_kernels_refuses_bad_arguments(args, message):
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    r = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "ab_kernels.py"), *args],
        capture_output=True, text=True, cwd=ROOT, timeout=120,
    )  # fmt: skip
    assert r.returncode == 2 and message in r.stderr, r.stderr
