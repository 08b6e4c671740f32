"""numba threads for small batches: ``set_parallel(True, min_batch=...)`` /
``OWMR_PARALLEL_MIN_BATCH``.

The robots are independent, so a batch on numba's threads must give what the serial
kernels give, bit for bit: checked through ``owmr_gym.sb3`` at n_envs = 64 (the size an
SB3 user trains at) through autoresets (terminations and truncations, so
``terminal_observation`` and the episode statistics too), in the torque, residual and
wrench modes (the fused kernels), with per-robot parameters (the plant batch of
``backend.step_rows``) and on a field env. Bad thresholds are a ValueError naming what
is allowed.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from owmr_gym import backend as bk

pytest.importorskip("stable_baselines3")

from owmr_gym.envs._registration import FIELD_IDS
from owmr_gym.sb3 import make_vec_env

N = 64
#: short episodes, and a speed bound that random torques break: both kinds of episode end
SHORT = {"max_episode_steps": 9, "max_speed": 0.01}
CASES = {
    "torque": ("owmr_gym/Regulation-v2", {}),
    "residual": ("owmr_gym/Tracking-v2", {"action_mode": "residual"}),
    "residual-null": (
        "owmr_gym/Regulation-v2",
        {"action_mode": "residual", "controller": "pdplus+ifc", "residual_space": "null"},
    ),
    "wrench": ("owmr_gym/Tracking-v2", {"action_mode": "wrench"}),
    "randomize": ("owmr_gym/Regulation-v2", {"randomize": {"m0": (48.0, 72.0)}}),
    "field": (FIELD_IDS["tracking"], {"max_speed": 0.005}),  # slipping wheels: slower
}


@pytest.fixture
def restore_parallel():
    old, old_min = bk.get_parallel(), bk.get_parallel_min_batch()
    yield
    bk.set_parallel(old, min_batch=old_min)


def _run(env_id: str, kw: dict, steps: int = 14) -> list:
    """Everything an SB3 learner sees from ``steps`` random steps of N envs."""
    env = make_vec_env(env_id, n_envs=N, seed=5, env_kwargs={**SHORT, **kw})
    rng = np.random.default_rng(3)
    out = [env.reset(), [dict(i) for i in env.reset_infos]]
    for _ in range(steps):
        a = rng.uniform(-1.2, 1.2, (N, *env.action_space.shape)).astype(np.float32)
        obs, rew, done, infos = env.step(a)
        out.append((obs, rew, done, infos, [dict(i) for i in env.reset_infos]))
    env.close()
    return out


def _equal(a, b, where: str) -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            if k == "episode":  # its "t" is wall time
                assert (a[k]["r"], a[k]["l"]) == (b[k]["r"], b[k]["l"]), where
            else:
                _equal(a[k], b[k], f"{where} {k}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _equal(x, y, f"{where}[{i}]")
    else:
        assert type(a) is type(b), where
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=where)


def _count_parallel_calls(monkeypatch) -> dict:
    """Count the calls of the threaded kernels (so the test knows the threads ran)."""
    from owmr_gym.envs import _envjit, _mapjit

    bk.numba_available()  # loads owmr_gym._jit
    calls = {"n": 0}

    def counted(f):
        def g(*args):
            calls["n"] += 1
            return f(*args)

        return g

    monkeypatch.setattr(_envjit, "step_torque_parallel", counted(_envjit.step_torque_parallel))
    monkeypatch.setattr(_mapjit, "step_mapped_parallel", counted(_mapjit.step_mapped_parallel))
    par = bk._jit.STEP_BATCH_PARALLEL
    monkeypatch.setattr(bk._jit, "STEP_BATCH_PARALLEL", tuple(counted(f) for f in par))
    return calls


@pytest.mark.parametrize("case", sorted(CASES))
def test_threads_at_64_envs_equal_serial_bit_for_bit(case, monkeypatch, restore_parallel):
    if not bk.numba_available() or bk.get_backend() == "numpy":
        pytest.skip("the numba path is off")
    env_id, kw = CASES[case]
    bk.set_parallel(False)
    serial = _run(env_id, kw)
    calls = _count_parallel_calls(monkeypatch)
    bk.set_parallel(True, min_batch=N)
    assert bk.use_threads(N) and not bk.use_threads(N - 1)
    threaded = _run(env_id, kw)
    if case != "field":  # the friction plant has no threaded kernel: it stays serial
        assert calls["n"] > 0, "the threaded kernels did not run"
    dones = sum(int(s[2].sum()) for s in serial[2:])
    assert dones > N // 2, dones  # autoresets happened, many of them
    assert any(
        "terminal_observation" in i and not i["TimeLimit.truncated"]
        for s in serial[2:]
        for i in s[3]
    )  # terminations as well as truncations
    _equal(serial, threaded, case)


def test_threshold_setting_and_its_errors(restore_parallel):
    bk.set_parallel(True, min_batch=64)
    assert bk.get_parallel() and bk.get_parallel_min_batch() == 64
    assert bk.use_threads(64) and not bk.use_threads(63)
    bk.set_parallel(False)  # min_batch None keeps the threshold
    assert bk.get_parallel_min_batch() == 64 and not bk.use_threads(10_000)
    bk.set_parallel(True, min_batch=np.int64(8))
    assert bk.get_parallel_min_batch() == 8
    for bad in (0, -3, 1.5, True, "64"):
        with pytest.raises(ValueError, match=r"min_batch must be an integer >= 1 .*default 256"):
            bk.set_parallel(True, min_batch=bad)
    assert bk.get_parallel_min_batch() == 8  # a rejected call changes nothing
    with pytest.raises(ValueError, match="set_parallel expects True or False"):
        bk.set_parallel(1, min_batch=4)
    assert bk.get_parallel_min_batch() == 8


@pytest.mark.parametrize(("value", "ok"), [("64", True), (" 12 ", True), ("0", False),
                                           ("abc", False), ("2.5", False)])  # fmt: skip
def test_threshold_environment_variable(value, ok):
    code = "from owmr_gym import backend as b; print(b.get_parallel_min_batch())"
    env = {**os.environ, "OWMR_PARALLEL_MIN_BATCH": value}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    if ok:
        assert r.returncode == 0, r.stderr
        assert int(r.stdout) == int(value)
    else:
        assert r.returncode != 0
        assert "ValueError: OWMR_PARALLEL_MIN_BATCH must be an integer >= 1" in r.stderr
        assert repr(value) in r.stderr


def test_bench_sb3_rows_with_threads_restore_the_setting(restore_parallel):
    """``owmr bench --only sb3 --sb3-threads``: the rows twice, serial then on threads,
    and the parallel setting as it was afterwards."""
    from agents.bench import modes

    bk.set_parallel(False, min_batch=300)
    rows = modes.sb3_share_rows(n_envs=3, n_steps=8, rollouts=1, repeats=1, threads=True)
    half = len(rows) // 2
    assert len(rows) == 2 * half and half >= 2
    assert all(r.name == "PPO env share, owmr_gym.sb3" for r in rows[:half])
    assert all("numba threads (set_parallel(True, min_batch=3))" in r.name for r in rows[half:])
    assert not bk.get_parallel() and bk.get_parallel_min_batch() == 300
