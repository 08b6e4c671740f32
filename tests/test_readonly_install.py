"""A read-only install never crashes on numba's cache (issue 16, item 4).

The package is copied to a temporary directory whose ``__pycache__`` directories cannot
be created (a regular file stands in their place: that stops root too, where chmod
would not), and the user-wide cache directory (HOME, XDG_CACHE_HOME) points below a
regular file as well. numba then has no cache location of its own, which used to make
``import owmr_gym._jit`` die with ``RuntimeError: cannot cache function ...: no locator
available``. Now the kernels cache in a per-user directory under the temporary directory,
or, when that cannot be made either, compile without a cache; each fallback says so once
on stderr, and the plant computes the same numbers as the installed package.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from owmr_gym import RobotParams, plant_step
from owmr_gym import backend as bk

pytestmark = pytest.mark.skipif(not bk.numba_available(), reason="numba not installed")

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import json, numpy as np
from owmr_gym import RobotParams, plant_step
from owmr_gym import _jit
p = RobotParams()
s = np.linspace(-1.0, 1.0, p.state_dim)
tau = np.linspace(0.5, -0.5, 2 * p.n)
r = plant_step(s, tau, p, 0.01, 2, backend="numba")
print(json.dumps({"cache": _jit.CACHE, "file": _jit.__file__, "state": r.state.tolist()}))
"""


def _blocked(path: Path) -> Path:
    """A directory path that cannot be created: it lies below a regular file."""
    path.write_text("not a directory\n")
    return path / "sub"


def _read_only_copy(tmp: Path) -> Path:
    """owmr_gym copied to tmp/site/owmr_gym with every __pycache__ replaced by a file."""
    site = tmp / "site"
    dst = site / "owmr_gym"
    shutil.copytree(ROOT / "owmr_gym", dst, ignore=shutil.ignore_patterns("__pycache__"))
    for d in [dst, *(p for p in dst.rglob("*") if p.is_dir())]:
        (d / "__pycache__").write_text("read-only install\n")
    for f in dst.rglob("*"):
        f.chmod(0o444 if f.is_file() else 0o555)
    dst.chmod(0o555)
    return site


def _run(site: Path, tmp: Path, tmpdir: Path) -> subprocess.CompletedProcess:
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("NUMBA_CACHE_DIR", "OWMR_BACKEND", "PYTHONPATH", "XDG_CACHE_HOME")
    }
    env.update(
        HOME=str(_blocked(tmp / "home-file")),
        XDG_CACHE_HOME=str(_blocked(tmp / "xdg-file")),
        TMPDIR=str(tmpdir),
        PYTHONPATH=str(site),
        PYTHONDONTWRITEBYTECODE="1",
    )
    return subprocess.run(
        [sys.executable, "-c", CHILD], capture_output=True, text=True, env=env, cwd=tmp
    )


def _expected() -> list[float]:
    p = RobotParams()
    s = np.linspace(-1.0, 1.0, p.state_dim)
    tau = np.linspace(0.5, -0.5, 2 * p.n)
    return plant_step(s, tau, p, 0.01, 2, backend="numba").state.tolist()


def _restore(tmp: Path) -> None:
    for f in tmp.rglob("*"):
        if not f.is_symlink():
            f.chmod(0o755 if f.is_dir() else 0o644)


@pytest.mark.parametrize("temp_usable", [True, False], ids=["temp-cache", "uncached"])
def test_read_only_install_falls_back_and_computes(tmp_path, temp_usable):
    site = _read_only_copy(tmp_path)
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    uid = os.getuid() if hasattr(os, "getuid") else os.getpid()
    if not temp_usable:  # the per-user temporary cache directory cannot be made either
        (tmpdir / f"owmr_gym-numba-cache-{uid}").write_text("taken\n")
    try:
        r = _run(site, tmp_path, tmpdir)
    finally:
        _restore(tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert Path(out["file"]).is_relative_to(site)  # really the read-only copy
    assert out["state"] == _expected()  # same kernels, same numbers
    said = [ln for ln in r.stderr.splitlines() if ln.startswith("owmr_gym:")]
    if temp_usable:
        assert out["cache"] is True
        cache = tmpdir / f"owmr_gym-numba-cache-{uid}"
        assert any(cache.rglob("*.nbi")), "nothing was cached in the fallback directory"
        assert sum("caching the compiled kernels in" in ln for ln in said) == 1, said
    else:
        assert out["cache"] is False
        assert sum("compiling them without a cache" in ln for ln in said) == 1, said
    assert sum("compiling the plant kernels, once" in ln for ln in said) == 1, said
