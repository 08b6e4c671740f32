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
import collections, json
from numba.core import event
compiled = collections.defaultdict(list)
class Count(event.Listener):
    def on_start(self, ev):
        pass
    def on_end(self, ev):
        f = ev.data["dispatcher"].py_func
        name = (f.__module__ or "") + "." + f.__qualname__
        if name.startswith("owmr_gym") and not ev.is_failed:
            compiled[name].append(str(ev.data["args"]))
event.register("numba:compile", Count())
tl = time.perf_counter()  # the listener (numba's import): left out of "import"
import gymnasium as gym
import owmr_gym
t1 = time.perf_counter()
kwargs = json.loads({kwargs!r})
if {vector}:
    env = gym.make_vec({env!r}, num_envs={vector}, vectorization_mode="vector_entry_point",
                       **kwargs)
else:
    env = gym.make({env!r}, **kwargs)
env.reset(seed=0)
env.step(env.action_space.sample())
t2 = time.perf_counter()
twice = {{k: v for k, v in sorted(compiled.items()) if len(v) > 1}}
print(json.dumps({{"import": t1 - tl, "first_step": t2 - t0, "cpu": time.process_time(),
                  "twice": twice}}))
"""


def run(env_id: str, cache_dir: str, vector: int = 0, kwargs: str = "{}") -> dict:
    """One fresh process; returns its timings [s] (``cpu``: its CPU time), the kernels
    compiled more than once (name -> the argument types of each compile) and what it
    printed on stderr. Raises RuntimeError with the child's error if it fails."""
    envvars = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, PYTHONPATH=str(ROOT))
    envvars.pop("OWMR_BACKEND", None)
    code = CHILD.format(env=env_id, vector=vector, kwargs=kwargs)
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=envvars, cwd=ROOT
    )
    if r.returncode != 0:
        tail = "\n".join(r.stderr.strip().splitlines()[-5:])
        raise RuntimeError(f"the timed process failed ({env_id}, {kwargs}):\n{tail}")
    out = json.loads(r.stdout.strip().splitlines()[-1])
    out["stderr"] = [ln for ln in r.stderr.splitlines() if ln.startswith("owmr_gym:")]
    return out


def _options(text: str) -> str:
    """--kwargs: a JSON object of the env's options (returned as its JSON text)."""
    try:
        value = json.loads(text, parse_constant=_no_constant)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"not JSON ({e}): {text!r}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"must be a JSON object, e.g. '{{}}': {text!r}")
    return json.dumps(value)


def _no_constant(name: str):
    raise ValueError(f"{name} is not allowed")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="owmr_gym/Regulation-v1")
    ap.add_argument("--vector", type=int, default=0, help="robots of a vector env (0: single)")
    ap.add_argument("--kwargs", type=_options, default="{}", help="the env's options (JSON)")
    ap.add_argument("--repeat", type=int, default=1, help="clean-cache runs (each a new dir)")
    args = ap.parse_args(argv)
    if args.vector < 0 or args.repeat < 1:
        ap.error("--vector must be >= 0 and --repeat >= 1")
    what = f"{args.env} {args.kwargs}" + (f", vector env N={args.vector}" if args.vector else "")
    print(what)
    for i in range(args.repeat):
        with tempfile.TemporaryDirectory(prefix="owmr-first-use-") as d:
            try:
                clean = run(args.env, d, args.vector, args.kwargs)
                warm = run(args.env, d, args.vector, args.kwargs)
            except RuntimeError as e:
                print(e, file=sys.stderr)
                return 1
        print(
            f"run {i + 1}: clean cache {clean['first_step']:.1f} s to the first step "
            f"(CPU {clean['cpu']:.1f} s; import {clean['import']:.2f} s); warm cache "
            f"{warm['first_step']:.2f} s (cpus {os.cpu_count()}, load {os.getloadavg()[0]:.1f})"
        )
        twice = clean["twice"]
        print("  compiled more than once (clean):", ", ".join(twice) or "none")
        for name, sigs in twice.items():
            for sig in sigs:
                print(f"    {name}{sig}")
        for line in clean["stderr"]:
            print("  stderr (clean):", line)
        for line in warm["stderr"]:
            print("  stderr (warm):", line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
