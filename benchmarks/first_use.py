"""Time to the first env step on a clean numba cache, then on the warm cache.

Each measurement runs in a fresh Python process with ``NUMBA_CACHE_DIR`` pointed at a new
temporary directory (clean) or at the directory the clean run filled (warm), and times
``import owmr_gym`` + ``gym.make`` + ``reset`` + one ``step`` of the default env (the
fused numba step), from before the first import to after the step.

    python benchmarks/first_use.py [--env owmr_gym/Regulation-v1] [--repeat 1]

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
import gymnasium as gym
import owmr_gym
t1 = time.perf_counter()
env = gym.make({env!r})
env.reset(seed=0)
env.step(env.action_space.sample())
t2 = time.perf_counter()
import json
print(json.dumps({{"import": t1 - t0, "first_step": t2 - t0}}))
"""


def run(env_id: str, cache_dir: str) -> dict:
    """One fresh process; returns its timings [s] and what it printed on stderr."""
    envvars = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, PYTHONPATH=str(ROOT))
    envvars.pop("OWMR_BACKEND", None)
    r = subprocess.run(
        [sys.executable, "-c", CHILD.format(env=env_id)],
        capture_output=True, text=True, env=envvars, check=True, cwd=ROOT,
    )  # fmt: skip
    out = json.loads(r.stdout.strip().splitlines()[-1])
    out["stderr"] = [ln for ln in r.stderr.splitlines() if ln.startswith("owmr_gym:")]
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="owmr_gym/Regulation-v1")
    ap.add_argument("--repeat", type=int, default=1, help="clean-cache runs (each a new dir)")
    args = ap.parse_args(argv)
    for i in range(args.repeat):
        with tempfile.TemporaryDirectory(prefix="owmr-first-use-") as d:
            clean = run(args.env, d)
            warm = run(args.env, d)
        print(
            f"run {i + 1}: clean cache {clean['first_step']:.1f} s to the first step "
            f"(import {clean['import']:.2f} s); warm cache {warm['first_step']:.2f} s "
            f"(cpus {os.cpu_count()}, load {os.getloadavg()[0]:.1f})"
        )
        for line in clean["stderr"]:
            print("  stderr (clean):", line)
        for line in warm["stderr"]:
            print("  stderr (warm):", line)


if __name__ == "__main__":
    main()
