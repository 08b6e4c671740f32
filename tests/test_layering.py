"""The package layers (docs/architecture.md): owmr_gym < baselines < agents.

``lint-imports`` (the contract in pyproject.toml) checks every import statement,
function-local ones included; this test adds what it cannot see: owmr_gym names no
higher package in a string either (importlib, entry-point strings, subprocess
``-m`` arguments), and runs the contract itself so that ``pytest`` alone enforces it.
"""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
HIGHER = ("baselines", "agents")
#: a module path ("agents.cli", "baselines.reproduce:main", "baselines") as a whole string
MODULE_STRING = re.compile(rf"^({'|'.join(HIGHER)})([.:][A-Za-z_][\w.:]*)?$")


def _strings(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    return [
        (node.lineno, node.value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant) and isinstance(node.value, str)
    ]


def test_owmr_gym_names_no_higher_package_by_string():
    found = [
        f"{path.relative_to(REPO)}:{line}: {value!r}"
        for path in sorted((REPO / "owmr_gym").rglob("*.py"))
        for line, value in _strings(path)
        if MODULE_STRING.match(value.strip())
    ]
    assert not found, "owmr_gym must not import baselines/agents, not by string either:\n" + (
        "\n".join(found)
    )


def test_the_string_check_catches_what_it_should():
    for s in ("baselines", "agents.cli", "baselines.reproduce:main", "agents.evaluate"):
        assert MODULE_STRING.match(s)
    for s in ("the baselines package", "baselines_x", "my_agents.cli", "agents/ (the app)"):
        assert not MODULE_STRING.match(s)


@pytest.mark.skipif(shutil.which("lint-imports") is None, reason="import-linter not installed")
def test_import_linter_contract_is_kept():
    proc = subprocess.run(
        ["lint-imports", "--no-cache"], cwd=REPO, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert "0 broken" in proc.stdout
