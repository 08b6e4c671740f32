"""Reference returns of simple policies on the envs (README, "Defaults and why").

    python benchmarks/reference_points.py            # v1 (the current envs)
    python benchmarks/reference_points.py --version v0

16 episodes per row, env seeds 100..115, the registered time limit (1000 steps).
Return = sum of rewards (mean over episodes) and its three terms; final |e| =
median over episodes of the final ||posture error||; saturations = mean number of
saturated motors per step. "residual 0" runs the reference controller through the
residual action mode with a zero residual.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import gymnasium as gym
import numpy as np

import owmr_gym  # noqa: F401  (registers the ids)

ROWS = [
    ("Regulation", "zero torque", {}),
    ("Regulation", "uniform random", {}),
    ("Regulation", "PD+ (residual 0)", {"action_mode": "residual", "controller": "pdplus"}),
    ("Regulation", "PD+ + IFC", {"action_mode": "residual", "controller": "pdplus", "ifc": True}),
    ("Tracking", "zero torque", {}),
    ("Tracking", "inverse dynamics", {"action_mode": "residual"}),
    ("Tracking", "inverse dynamics + IFC", {"action_mode": "residual", "ifc": True}),
]


def episode(env: gym.Env, seed: int, random: bool) -> tuple[np.ndarray, float, float]:
    """(return and its three terms (4,), final ||posture error||, saturations per step)."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    zero = np.zeros(env.action_space.shape, np.float32)
    ret, sat, steps = np.zeros(4), 0, 0
    while True:
        a = env.action_space.sample() if random else zero
        _, r, term, trunc, info = env.step(a)
        ret += (r, info["reward_posture"], info["reward_force"], info["reward_energy"])
        sat += info["saturation_count"]
        steps += 1
        if term or trunc:
            return ret, float(np.linalg.norm(info["posture_error"])), sat / steps


def _positive(x: str) -> int:
    try:
        v = int(x)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {x!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {x!r}")
    return v


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--version", default="v1", choices=["v0", "v1"])
    ap.add_argument("--episodes", type=_positive, default=16)
    args = ap.parse_args(argv)
    print(f"owmr_gym/<task>-{args.version}, {args.episodes} episodes, seeds 100..")
    head = ("env", "policy", "return", "posture / force / energy", "final abs(e)", "saturations")
    print("| " + " | ".join(head) + " |")
    print("| --- | --- | --- | --- | --- | --- |")
    for task, name, kw in ROWS:
        env = gym.make(f"owmr_gym/{task}-{args.version}", **kw)
        res = [episode(env, 100 + i, name == "uniform random") for i in range(args.episodes)]
        ret = np.mean([r[0] for r in res], axis=0)
        err = np.median([r[1] for r in res])
        sat = np.mean([r[2] for r in res])
        terms = " / ".join(f"{x:.4g}" for x in ret[1:])
        print(f"| {task} | {name} | {ret[0]:.4g} | {terms} | {err:.3g} | {sat:.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
