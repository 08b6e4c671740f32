"""Reference returns and slip frequencies on the field tasks (README, "Field tasks").

    nice python benchmarks/field_reference_points.py               # 5 episodes per row
    nice python benchmarks/field_reference_points.py --episodes 16
    nice python benchmarks/field_reference_points.py --tasks RegulationField \
        --env-kwargs '{"start_radius": 8.0}' --start-speed 0.5     # harder starts (issue 14)

owmr_gym/RegulationField-v0 and owmr_gym/TrackingField-v0 at their defaults
(owmr_gym.envs.field.FIELD_DEFAULTS), env seeds 100.., the registered time limit
(1000 steps). Return = sum of rewards (mean over episodes) and its three terms;
final |e| = median of the final ||posture error||. A step *slips* when some wheel's
slip speed |v_i| exceeds v_slip (0.02 m/s: the contact then carries more than
1/sqrt(2) of its friction cone and is past its creep regime); "slip episodes" = the
share of episodes with at least one such step, "slip steps" = the share of all
steps, "max |v|" = the largest slip speed seen [m/s]. The reference controllers act
through the residual action mode with a zero residual (they see the measured force,
and keep the nominal RobotParams); "(tuned)" rows use the gains of ``baselines/tuned.json``
(``<law>@tuned``, tuned on the ideal tasks).

Variations (for the question whether harder starts or lower floors make slip matter
for PD+; issue 14): ``--env-kwargs`` JSON keywords for every env (e.g. a lower mu range
``'{"randomize": {"m0": [48, 72], "I0": [0.24, 0.36], "mu": [0.05, 0.15]}}'`` or a larger
``start_radius``), ``--start-speed V`` a moving start (reset option ``xi_dot``: speed
V sqrt(U) [m/s] in a uniform direction and yaw rate U(-V, V) [rad/s], drawn from a
generator seeded by the episode's seed), ``--tasks`` / ``--policies`` a subset of rows.
"""

from __future__ import annotations

import argparse
import json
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
    ("RegulationField", "PD+ (tuned)", {**RES, "controller": "pdplus@tuned"}),
    ("RegulationField", "inverse dynamics (tuned)", {**RES, "controller": "invdyn@tuned"}),
    ("TrackingField", "zero torque", {}),
    ("TrackingField", "uniform random", {}),
    ("TrackingField", "PD+", {**RES, "controller": "pdplus"}),
    ("TrackingField", "PD+ + IFC", {**RES, "controller": "pdplus", "ifc": True}),
    ("TrackingField", "inverse dynamics", {**RES, "controller": "invdyn"}),
    ("TrackingField", "inverse dynamics + IFC", {**RES, "controller": "invdyn", "ifc": True}),
    ("TrackingField", "PD+ (tuned)", {**RES, "controller": "pdplus@tuned"}),
    ("TrackingField", "inverse dynamics (tuned)", {**RES, "controller": "invdyn@tuned"}),
]


def episode(
    env: gym.Env, seed: int, random: bool, start_speed: float = 0.0
) -> tuple[np.ndarray, float, int, int, float]:
    """(return and its three terms (4,), final ||posture error||, steps, slip steps,
    max slip speed)."""
    opts = None
    if start_speed > 0.0:  # a moving start (module docstring)
        g = np.random.default_rng(seed)
        ang, v = g.uniform(-np.pi, np.pi), start_speed * np.sqrt(g.random())
        opts = {"xi_dot": [v * np.cos(ang), v * np.sin(ang), g.uniform(-1, 1) * start_speed]}
    env.reset(seed=seed, options=opts)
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
    ap.add_argument("--env-kwargs", type=json.loads, default={}, help="JSON, for every env")
    ap.add_argument("--start-speed", type=float, default=0.0, help="[m/s] moving starts")
    ap.add_argument("--tasks", nargs="*", default=None, help="e.g. RegulationField")
    ap.add_argument("--policies", nargs="*", default=None, help='e.g. "PD+" "zero torque"')
    args = ap.parse_args(argv)
    extra = ""
    if args.env_kwargs or args.start_speed:
        extra = f", env kwargs {json.dumps(args.env_kwargs)}, start speed {args.start_speed}"
    print(f"owmr_gym/<task>Field-v0, {args.episodes} episodes, seeds 100..{extra}")
    head = ("env", "policy", "return", "posture / force / energy", "final abs(e)",
            "slip episodes", "slip steps", "max abs(v) [m/s]")  # fmt: skip
    print("| " + " | ".join(head) + " |")
    print("|" + " --- |" * len(head))
    for task, name, kw in ROWS:
        if (args.tasks and task not in args.tasks) or (args.policies and name not in args.policies):
            continue
        env = gym.make(f"owmr_gym/{task}-v0", **kw, **args.env_kwargs)
        res = [
            episode(env, 100 + i, name == "uniform random", args.start_speed)
            for i in range(args.episodes)
        ]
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
