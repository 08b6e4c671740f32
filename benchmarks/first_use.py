"""Time to the first env step on a clean numba cache, then on the warm cache.

Each measurement runs in a fresh Python process with ``NUMBA_CACHE_DIR`` pointed at a new
temporary directory (clean) or at the directory the clean run filled (warm), and times
``import owmr_gym`` + ``gym.make`` + ``reset`` + one ``step`` of the default env (the
fused numba step), from before the first import to after the step; with ``--vector N``,
of a native vector env of N robots (``gym.make_vec``, the vector entry point: from 4
robots on it compiles the side-by-side kernels too); ``--kwargs`` the env's options as
JSON (e.g. ``'{"action_mode": "wrench"}'``). It also names every owmr_gym kernel numba
compiled more than once in the clean run (numba's compile events): a kernel typed first
with a literal argument and again without compiles twice.

    python benchmarks/first_use.py [--env owmr_gym/Regulation-v1] [--vector 0]
        [--kwargs '{}'] [--repeat 1]

Numbers depend on the machine and its load; say which when you quote them.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import time
t0 = time.perf_counter()
import collections
from numba.core import event
compiled = collections.Counter()
class Count(event.Listener):
    def on_start(self, ev):
        pass
    def on_end(self, ev):
        f = ev.data["dispatcher"].py_func
        if f.__module__.startswith("owmr_gym"):
            compiled[f.__module__ + "." + f.__qualname__] += 1
event.register("numba:compile", Count())
import gymnasium as gym
import owmr_gym
t1 = time.perf_counter()
if {vector}:
    env = gym.make_vec({env!r}, num_envs={vector}, vectorization_mode="vector_entry_point",
                       **{kwargs!r})
else:
    env = gym.make({env!r}, **{kwargs!r})
env.reset(seed=0)
env.step(env.action_space.sample())
t2 = time.perf_counter()
import json
twice = sorted(k for k, v in compiled.items() if v > 1)
print(json.dumps({{"import": t1 - t0, "first_step": t2 - t0, "twice": twice}}))
"""


def run(env_id: str, cache_dir: str, vector: int = 0, kwargs: dict | None = None) -> dict:
    """One fresh process; returns its timings [s], the kernels compiled more than once and
    what it printed on stderr."""
    envvars = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, PYTHONPATH=str(ROOT))
    envvars.pop("OWMR_BACKEND", None)
    code = CHILD.format(env=env_id, vector=vector, kwargs=kwargs or {})
    r = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True, text=True, env=envvars, check=True, cwd=ROOT,
    )  # fmt: skip
    out = json.loads(r.stdout.strip().splitlines()[-1])
    out["stderr"] = [ln for ln in r.stderr.splitlines() if ln.startswith("owmr_gym:")]
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="owmr_gym/Regulation-v1")
    ap.add_argument(
        "--vector", type=int, default=0, help="robots of a native vector env (0: single env)"
    )
    ap.add_argument("--kwargs", type=json.loads, default={}, help="the env's options, JSON")
    ap.add_argument("--repeat", type=int, default=1, help="clean-cache runs (each a new dir)")
    args = ap.parse_args(argv)
    if args.vector < 0 or not isinstance(args.kwargs, dict):
        ap.error("--vector must be >= 0 and --kwargs a JSON object")
    what = f"{args.env} {args.kwargs}" + (f", vector env N={args.vector}" if args.vector else "")
    print(what)
    for i in range(args.repeat):
        with tempfile.TemporaryDirectory(prefix="owmr-first-use-") as d:
            clean = run(args.env, d, args.vector, args.kwargs)
            warm = run(args.env, d, args.vector, args.kwargs)
        print(
            f"run {i + 1}: clean cache {clean['first_step']:.1f} s to the first step "
            f"(import {clean['import']:.2f} s); warm cache {warm['first_step']:.2f} s "
            f"(cpus {os.cpu_count()}, load {os.getloadavg()[0]:.1f})"
        )
        print("  compiled more than once (clean):", ", ".join(clean["twice"]) or "none")
        for line in clean["stderr"]:
            print("  stderr (clean):", line)
        for line in warm["stderr"]:
            print("  stderr (warm):", line)


if __name__ == "__main__":
    main()
