"""Steps per second of the residual and wrench modes against gymnasium's Pendulum-v1.

Single env (``gym.make``, random actions) in residual mode (PD+ / inverse dynamics, with
and without the IFC, full and null residual) and wrench mode (v2), each as a ratio to
Pendulum-v1 measured in the same run (medians of repeats); then the native vector env
(OWMRVectorEnv) at N = 1024, in env steps (robot steps) per second. Not a test: the
numbers depend on the machine and its load.

    python benchmarks/residual_speed.py [--steps 3000] [--repeats 5] [--vec-steps 50]
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np

import owmr_gym  # noqa: F401  (registers the ids)
from owmr_gym.envs.vector import OWMRVectorEnv

REG, TRK = "owmr_gym/Regulation-v2", "owmr_gym/Tracking-v2"
ROWS = [
    ("torque", REG, {}),
    ("residual pdplus", REG, {"action_mode": "residual", "controller": "pdplus"}),
    ("residual pdplus+ifc", REG, {"action_mode": "residual", "controller": "pdplus+ifc"}),
    ("residual pdplus null", REG, {"action_mode": "residual", "residual_space": "null"}),
    ("residual invdyn (tracking)", TRK, {"action_mode": "residual", "controller": "invdyn"}),
    ("residual invdyn+ifc (tracking)", TRK,
     {"action_mode": "residual", "controller": "invdyn+ifc"}),
    ("residual invdyn+ifc null (tracking)", TRK,
     {"action_mode": "residual", "controller": "invdyn+ifc", "residual_space": "null"}),
    ("residual invdyn+ifc-est (tracking)", TRK,
     {"action_mode": "residual", "controller": "invdyn+ifc-est"}),
    ("residual pdplus+ifc-dec", REG, {"action_mode": "residual", "controller": "pdplus+ifc-dec"}),
    ("wrench (regulation)", REG, {"action_mode": "wrench"}),
    ("wrench (tracking)", TRK, {"action_mode": "wrench"}),
]  # fmt: skip


def rate(env: gym.Env, steps: int) -> float:
    """Env steps per second over ``steps`` random-action steps (resets included)."""
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (steps, *env.action_space.shape)).astype(env.action_space.dtype)
    env.reset(seed=0)
    for a in acts[:50]:  # warm up (compilation, caches)
        if any(env.step(a)[2:4]):
            env.reset()
    t0 = time.perf_counter()
    for a in acts:
        if any(env.step(a)[2:4]):
            env.reset()
    return steps / (time.perf_counter() - t0)


def vec_rate(task: str, N: int, steps: int, **kw) -> float:
    v = OWMRVectorEnv(task, N, **kw)
    v.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (steps + 5, N, v._core.act_dim))
    for a in acts[:5]:
        v.step(a)
    t0 = time.perf_counter()
    for a in acts[5:]:
        v.step(a)
    return N * steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--vec-steps", type=int, default=50)
    ap.add_argument("--N", type=int, default=1024)
    args = ap.parse_args()
    envs = {name: gym.make(env_id, **kw) for name, env_id, kw in ROWS}
    pend = gym.make("Pendulum-v1")
    med = {name: [] for name in envs}
    pmed = []
    for _ in range(args.repeats):  # interleaved, so a load change hits every row alike
        pmed.append(rate(pend, args.steps))
        for name, env in envs.items():
            med[name].append(rate(env, args.steps))
    p = statistics.median(pmed)
    print(f"Pendulum-v1: {p:,.0f} steps/s (median of {args.repeats})")
    print(f"{'single env':40s} {'steps/s':>10s} {'x Pendulum':>11s}  fused")
    for name, env in envs.items():
        r = statistics.median(med[name])
        core = env.unwrapped._core
        fused = core._fused or core._fused_map is not None
        print(f"{name:40s} {r:10,.0f} {r / p:11.2f}  {fused}")
    print(f"OWMRVectorEnv N = {args.N} ({args.vec_steps} steps, robot steps/s):")
    vec = [
        ("torque (regulation)", "regulation", {}),
        ("residual pdplus+ifc", "regulation",
         {"action_mode": "residual", "controller": "pdplus+ifc"}),
        ("residual invdyn+ifc (tracking)", "tracking",
         {"action_mode": "residual", "controller": "invdyn+ifc"}),
        ("residual invdyn null (tracking)", "tracking",
         {"action_mode": "residual", "residual_space": "null"}),
        ("wrench (regulation)", "regulation", {"action_mode": "wrench"}),
    ]  # fmt: skip
    for name, task, kw in vec:
        r = statistics.median(vec_rate(task, args.N, args.vec_steps, **kw) for _ in range(3))
        print(f"{name:40s} {r:10,.0f} {r / p:11.2f}")


if __name__ == "__main__":
    main()
