"""Reference returns and slip frequencies on the field tasks (README, "Field tasks").

    nice python benchmarks/field_reference_points.py               # 5 episodes per row
    nice python benchmarks/field_reference_points.py --episodes 16

owmr_gym/RegulationField-v0 and owmr_gym/TrackingField-v0 at their defaults
(owmr_gym.envs.field.FIELD_DEFAULTS), env seeds 100.., the registered time limit
(1000 steps). Return = sum of rewards (mean over episodes) and its three terms;
final |e| = median of the final ||posture error||. A step *slips* when some wheel's
slip speed |v_i| exceeds v_slip (0.02 m/s: the contact then carries more than
1/sqrt(2) of its friction cone and is past its creep regime); "slip episodes" = the
share of episodes with at least one such step, "slip steps" = the share of all
steps, "max |v|" = the largest slip speed seen [m/s]. The reference controllers act
through the residual action mode with a zero residual (they see the measured force,
and keep the nominal RobotParams).
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import gymnasium as gym
import numpy as np

import owmr_gym  # noqa: F401  (registers the ids)

RES = {"action_mode": "residual"}
ROWS = [
    ("RegulationField", "zero torque", {}),
    ("RegulationField", "uniform random", {}),
    ("RegulationField", "PD+", {**RES, "controller": "pdplus"}),
    ("RegulationField", "PD+ + IFC", {**RES, "controller": "pdplus", "ifc": True}),
    ("RegulationField", "inverse dynamics", {**RES, "controller": "invdyn"}),
    ("RegulationField", "inverse dynamics + IFC", {**RES, "controller": "invdyn", "ifc": True}),
    ("TrackingField", "zero torque", {}),
    ("TrackingField", "uniform random", {}),
    ("TrackingField", "PD+", {**RES, "controller": "pdplus"}),
    ("TrackingField", "PD+ + IFC", {**RES, "controller": "pdplus", "ifc": True}),
    ("TrackingField", "inverse dynamics", {**RES, "controller": "invdyn"}),
    ("TrackingField", "inverse dynamics + IFC", {**RES, "controller": "invdyn", "ifc": True}),
]


def episode(env: gym.Env, seed: int, random: bool) -> tuple[np.ndarray, float, int, int, float]:
    """(return and its three terms (4,), final ||posture error||, steps, slip steps,
    max slip speed)."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    v_slip = env.unwrapped.params.v_slip
    zero = np.zeros(env.action_space.shape, np.float32)
    ret, steps, slips, vmax = np.zeros(4), 0, 0, 0.0
    while True:
        a = env.action_space.sample() if random else zero
        _, r, term, trunc, info = env.step(a)
        ret += (r, info["reward_posture"], info["reward_force"], info["reward_energy"])
        v = float(info["slip_speed"].max())
        slips += v > v_slip
        vmax = max(vmax, v)
        steps += 1
        if term or trunc:
            e = float(np.linalg.norm(info["posture_error"]))
            return ret, e, steps, slips, vmax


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
    ap.add_argument("--episodes", type=_positive, default=5)
    args = ap.parse_args(argv)
    print(f"owmr_gym/<task>Field-v0, {args.episodes} episodes, seeds 100..")
    head = ("env", "policy", "return", "posture / force / energy", "final abs(e)",
            "slip episodes", "slip steps", "max abs(v) [m/s]")  # fmt: skip
    print("| " + " | ".join(head) + " |")
    print("|" + " --- |" * len(head))
    for task, name, kw in ROWS:
        env = gym.make(f"owmr_gym/{task}-v0", **kw)
        res = [episode(env, 100 + i, name == "uniform random") for i in range(args.episodes)]
        ret = np.mean([r[0] for r in res], axis=0)
        err = np.median([r[1] for r in res])
        ep_slip = np.mean([r[3] > 0 for r in res])
        st_slip = sum(r[3] for r in res) / sum(r[2] for r in res)
        vmax = max(r[4] for r in res)
        terms = " / ".join(f"{x:.4g}" for x in ret[1:])
        print(
            f"| {task} | {name} | {ret[0]:.4g} | {terms} | {err:.3g} | {ep_slip:.0%} | "
            f"{st_slip:.2%} | {vmax:.3g} |",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
