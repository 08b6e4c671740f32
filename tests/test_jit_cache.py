"""The plant kernels load from numba's on-disk cache in a later process (``cache=True`` in
every room of owmr_gym._jit): a second process that steps the plant compiles nothing,
so it never says the line owmr_gym._jit_cache prints when a kernel compiles. And the
entry points with one parameter row per robot are the shared-parameter ones (one
template), giving each robot the numbers of a call with its own row."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from owmr_gym import RobotParams
from owmr_gym import backend as bk

pytestmark = pytest.mark.skipif(not bk.numba_available(), reason="numba not installed")

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import numpy as np
from owmr_gym import RobotParams, backend
from owmr_gym.dynamics import forward_dynamics
from owmr_gym.integrate import PlantStepper
from owmr_gym.params import RowParams
p = RobotParams()
s = np.linspace(-1.0, 1.0, p.state_dim)
tau = np.linspace(0.5, -0.5, 2 * p.n)
for method in ("rk4", "dop853"):
    st = PlantStepper(p, 0.02, 2, "full", "deadzone", backend="numba", method=method)
    st(s, tau)
    st(np.stack([s, s]), np.stack([tau, tau]))
    st(np.stack([s, s]), np.stack([tau, tau]), RowParams([p, p]))
forward_dynamics(s, tau, p, backend="numba")
from owmr_gym import _jit
print("cache", _jit.CACHE)
"""


def _child() -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "OWMR_BACKEND"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    return subprocess.run(
        [sys.executable, "-c", CHILD], capture_output=True, text=True, env=env, cwd=ROOT
    )


def test_a_second_process_loads_the_kernels_instead_of_compiling():
    first = _child()
    assert first.returncode == 0, first.stderr
    if "cache True" not in first.stdout:
        pytest.skip("no writable cache location here: the kernels compile in every process")
    second = _child()
    assert second.returncode == 0, second.stderr
    assert "compiling the plant kernels" not in second.stderr, second.stderr


def test_per_robot_rows_go_through_the_shared_parameter_entry_point():
    from owmr_gym import _jit
    from owmr_gym._spec import Disturbance, Method, step_row_offsets

    assert _jit.STEP_BATCH_ROWS is _jit.STEP_BATCH
    assert _jit.STEP_BATCH_ROWS_PARALLEL is _jit.STEP_BATCH_PARALLEL
    p, q = RobotParams(), RobotParams(m0=12.0, I_wb=0.02)
    rng = np.random.default_rng(3)
    B = 5
    s = rng.uniform(-1, 1, (B, p.state_dim))
    tau = rng.uniform(-2, 2, (B, 2 * p.n))
    width = step_row_offsets(p.n)[-1]
    rows = np.stack([_jit.pack_params(x) for x in (p, q, q, p, q)])
    dz, rk4 = int(Disturbance.DEADZONE), int(Method.RK4)
    args = (0.01, 2, dz, True, rk4, 0.02, 1e-8, 1e-10, 1000)  # h, substeps, ..., max_steps
    out, cnt = np.empty((B, width)), np.zeros((B, 2), np.int64)
    for plant in (0, 1):
        assert _jit.STEP_BATCH[plant](s, tau, rows, *args, out, cnt) == (0, -1)
        for b in range(B):  # robot b: a one-robot call with its own (shared) row
            o1, c1 = np.empty((1, width)), np.zeros((1, 2), np.int64)
            st = _jit.STEP_BATCH[plant](s[b : b + 1], tau[b : b + 1], rows[b], *args, o1, c1)
            assert st == (0, -1)
            np.testing.assert_array_equal(out[b], o1[0])
        status = np.zeros(B, np.int64)
        o2 = np.empty((B, width))
        _jit.STEP_BATCH_PARALLEL[plant](s, tau, rows, *args, o2, np.zeros((B, 2), np.int64), status)
        np.testing.assert_array_equal(status, 0)
        np.testing.assert_array_equal(o2, out)


# --------------------------------------------------------------------------- #
# Stale caches: numba checks a cached kernel against its own file only
# --------------------------------------------------------------------------- #
EVAL_CHILD = """
import numpy as np
from owmr_gym import RobotParams
from owmr_gym.dynamics import forward_dynamics
p = RobotParams()
s = np.linspace(-1.0, 1.0, p.state_dim)
tau = np.linspace(0.5, -0.5, 2 * p.n)
xdd = forward_dynamics(s, tau, p, backend="numba").xi_ddot
print(repr(float(xdd[0])))
"""


def _copy_package(dst: Path) -> Path:
    import shutil

    shutil.copytree(
        ROOT / "owmr_gym", dst / "owmr_gym", ignore=shutil.ignore_patterns("__pycache__")
    )
    return dst / "owmr_gym"


def _run_copy(where: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("OWMR_BACKEND", "NUMBA_CACHE_DIR")}
    env["PYTHONPATH"] = str(where)
    return subprocess.run(
        [sys.executable, "-c", EVAL_CHILD], capture_output=True, text=True, env=env, cwd=where
    )


def test_a_change_in_a_called_kernels_module_is_compiled_not_loaded_stale(tmp_path):
    """forward_dynamics' kernel (in _jit_batch.py) inlines the plant's eq. (5) (in
    _jit_plant.py). After an edit of _jit_plant.py alone, the next process must run the
    edited equation (numba's own check would load _jit_batch's cached kernel as it was),
    and the process after it loads from the cache again."""
    pkg = _copy_package(tmp_path)
    first = _run_copy(tmp_path)
    assert first.returncode == 0, first.stderr
    if not (pkg / "__pycache__").is_dir() or not list((pkg / "__pycache__").glob("*.nbi")):
        pytest.skip("the copy's kernels did not cache here")
    plant = pkg / "_jit_plant.py"
    src = plant.read_text()
    assert src.count("    M00 += m0\n") == 1  # _xi_ddot: the body's mass in M_red
    plant.write_text(src.replace("    M00 += m0\n", "    M00 += 2.0 * m0\n"))
    second = _run_copy(tmp_path)
    assert second.returncode == 0, second.stderr
    assert float(second.stdout) != float(first.stdout)  # the doubled mass m0 in x
    assert "sources changed" in second.stderr and "compiling" in second.stderr
    third = _run_copy(tmp_path)
    assert third.returncode == 0, third.stderr
    assert third.stdout == second.stdout
    assert "compiling" not in third.stderr and "sources changed" not in third.stderr


def test_drop_stale_drops_the_indexes_once_per_digest(tmp_path):
    from owmr_gym._jit_cache import STAMP, drop_stale

    d = tmp_path / "cache"
    d.mkdir()
    for f in ("a.k-1.py311.nbi", "a.k-1.py311.1.nbc", "b.cpython-311.pyc"):
        (d / f).write_bytes(b"x")
    assert drop_stale([str(d), str(tmp_path / "absent")], "abc") == 1
    assert sorted(p.name for p in d.iterdir()) == sorted(
        ["a.k-1.py311.1.nbc", "b.cpython-311.pyc", STAMP]
    )
    assert (d / STAMP).read_text().strip() == "abc"
    (d / "c.k-2.py311.nbi").write_bytes(b"x")  # saved from the current sources
    assert drop_stale([str(d)], "abc") == 0 and (d / "c.k-2.py311.nbi").exists()
    assert drop_stale([str(d)], "def") == 1 and not (d / "c.k-2.py311.nbi").exists()
    assert not list(d.glob("*.tmp"))


def test_the_digest_follows_the_sources_content_not_their_times(tmp_path):
    from owmr_gym._jit_cache import sources_digest

    (tmp_path / "sub").mkdir()
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "sub" / "b.py").write_text("y = 2\n")
    (tmp_path / "notes.txt").write_text("ignored")
    d0 = sources_digest(str(tmp_path))
    os.utime(tmp_path / "a.py", (0, 0))
    (tmp_path / "notes.txt").write_text("still ignored")
    assert sources_digest(str(tmp_path)) == d0
    (tmp_path / "sub" / "b.py").write_text("y = 3\n")
    assert sources_digest(str(tmp_path)) != d0
    (tmp_path / "sub" / "b.py").write_text("y = 2\n")
    assert sources_digest(str(tmp_path)) == d0
    (tmp_path / "sub" / "b.py").rename(tmp_path / "sub" / "c.py")
    assert sources_digest(str(tmp_path)) != d0


def test_the_cache_dirs_are_where_numba_caches_the_kernels():
    from owmr_gym import _jit_cache, _jit_plant
    from owmr_gym.envs import _envjit

    if not _jit_cache.CACHE:
        pytest.skip("no writable cache location here")
    dirs = _jit_cache.cache_dirs(str(ROOT / "owmr_gym"))
    for kernel in (_jit_plant._finite, _envjit.measure):
        assert kernel._cache._cache_path in dirs
