"""``owmr bench`` rows of the envs: the single env, the native vector env and the
vector env's peak memory (in a subprocess)."""

from __future__ import annotations

import os
import subprocess
import sys

import gymnasium as gym
import numpy as np

import owmr_gym  # noqa: F401  (registers the ids)
from owmr_gym import backend as bk
from owmr_gym.tasks import TASKS

from .timing import Row, median_rate, run_env

__all__ = [
    "ENV_ID",
    "env_defaults",
    "make_vector_env",
    "memory_rows",
    "single_env_rows",
    "subprocess_env",
    "vector_chunk",
    "vector_env_rows",
]

#: the env the rows time: the latest regulation env with its defaults
ENV_ID = TASKS["regulation"].env_id


def env_defaults() -> tuple[float, int, str]:
    """(dt, substeps, integration method) of the default env."""
    env = gym.make(ENV_ID)
    u = env.unwrapped
    out = float(u.dt), int(u.substeps), str(u.integrator)
    env.close()
    return out


def single_env_rows(pend: float, repeats: int, min_time: float, steps: int = 1000) -> list[Row]:
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    env.action_space.seed(0)
    acts = np.stack([env.action_space.sample() for _ in range(steps)])
    r = median_rate(lambda: run_env(env, acts), steps, repeats, min_time)
    dt = float(env.unwrapped.dt)
    env.close()
    return [
        Row("single env (gym.make)", ENV_ID, r, "steps/s", r / pend, ">= 0.3x (aim 1x)"),
        Row("real-time factor", f"dt={dt:g} s", r * dt, "sim s / wall s", None, "report"),
    ]


def make_vector_env(num_envs: int, env_id: str = ENV_ID, env_kwargs: dict | None = None):
    """The native vector env of ``env_id`` (gym.make_vec, vector entry point)."""
    return gym.make_vec(
        env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **(env_kwargs or {})
    )


def vector_chunk(venv, steps: int = 20):
    """A callable doing ``steps`` steps of ``venv`` (reset and seeded here) with actions
    drawn beforehand (autoresets included)."""
    venv.reset(seed=0)
    venv.action_space.seed(0)
    acts = [venv.action_space.sample() for _ in range(steps)]

    def chunk():
        for a in acts:
            venv.step(a)

    return chunk


def vector_env_rows(pend: float, n_envs: int, repeats: int, min_time: float) -> list[Row]:
    goal = ">= 2x (aim 10x)"
    venv = make_vector_env(n_envs)
    chunk = vector_chunk(venv)
    r = median_rate(chunk, 20 * n_envs, repeats, min_time)
    rows = [Row("native vector env", f"N={n_envs}", r, "robot-steps/s", r / pend, goal)]

    if bk.numba_available() and n_envs >= bk.get_parallel_min_batch():
        old = bk.get_parallel()
        try:
            bk.set_parallel(True)
            chunk()  # compile / load the threaded kernel outside the timing
            r = median_rate(chunk, 20 * n_envs, repeats, min_time)
        finally:
            bk.set_parallel(old)
        rows.append(
            Row(
                "native vector env", f"N={n_envs}, OWMR_PARALLEL=1 ({os.cpu_count()} CPUs)", r,
                "robot-steps/s", r / pend, goal, note="opt-in",
            )
        )  # fmt: skip
    venv.close()
    return rows


_MEMPROBE = """
import sys, tracemalloc
import numpy as np
from agents.bench import envs as bench
import gymnasium as gym
import owmr_gym.envs  # noqa


def status(key):  # [MB] from /proc/self/status (Linux)
    for line in open("/proc/self/status"):
        if line.startswith(key + ":"):
            return int(line.split()[1]) / 1024.0
    raise KeyError(key)


base = status("VmRSS")  # the interpreter with numpy, gymnasium and owmr_gym imported
warm = bench.make_vector_env(1)  # imports numba, loads (or compiles) the kernels
warm.reset(seed=0)
warm.step(warm.action_space.sample())
loaded = status("VmRSS")
with open("/proc/self/clear_refs", "w") as fh:
    fh.write("5")  # reset the peak RSS (VmHWM) to the current RSS
tracemalloc.start()
venv = bench.make_vector_env({n})
venv.reset(seed=0)
venv.action_space.seed(0)
a = venv.action_space.sample()
for _ in range({steps}):
    venv.step(a)
_, peak = tracemalloc.get_traced_memory()
print(status("VmHWM") - loaded, loaded - base, peak / 2**20)
"""


def memory_rows(n_envs: int, steps: int = 50) -> list[Row]:
    goal = "< 300 MB"
    cfg = f"N={n_envs}, {steps} steps"
    code = _MEMPROBE.format(n=n_envs, steps=steps)
    try:
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=600,
            env=subprocess_env(), check=True,
        ).stdout.split()  # fmt: skip
        rss, runtime, traced = float(out[-3]), float(out[-2]), float(out[-1])
    except (subprocess.SubprocessError, ValueError, IndexError) as exc:
        return [Row("vector env peak memory", cfg, goal=goal, note=f"n/a ({type(exc).__name__})")]
    return [
        Row(
            "vector env peak memory",
            cfg,
            rss,
            "MB",
            None,
            goal,
            note=f"peak RSS of the vector env beyond the interpreter with its kernels loaded; "
            f"loading numba and the kernels adds {runtime:.0f} MB once; tracemalloc peak "
            f"{traced:.1f} MB",
        )
    ]


def subprocess_env() -> dict:
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(x for x in (root, env.get("PYTHONPATH")) if x)
    return env
