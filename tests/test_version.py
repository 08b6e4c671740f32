"""The version is declared once (owmr_gym.__version__; pyproject reads it)."""

from __future__ import annotations

import importlib.metadata
import re
import tomllib
from pathlib import Path

import owmr_gym

ROOT = Path(__file__).resolve().parents[1]


def test_version_is_declared_once():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert "version" not in project and "version" in project["dynamic"]
    assert re.fullmatch(r"\d+\.\d+\.\d+", owmr_gym.__version__)
    # the installed distribution carries it (an install older than the source fails here)
    assert importlib.metadata.version("owmr-gym") == owmr_gym.__version__
