"""Cost of ``randomize`` in the native vector env (issue 14): robot-steps per second with
per-robot parameters against the same env without them, in the same process.

    nice python benchmarks/randomize_speed.py                   # 64 robots, 3 x 200 steps
    nice python benchmarks/randomize_speed.py --num-envs 16 --steps 100 --repeat 5

Rows: the rigid plant (``owmr_gym/Regulation-v2``'s env, torque mode) and the friction
plant (the field task's defaults, ``owmr_gym.envs.field.FIELD_DEFAULTS``), each without
randomize, with a point range at the nominal values (the same physics: the overhead of
per-robot parameters alone) and with the field task's ranges (other physics: on the
friction plant a lower mu changes the integrator's step count, either way). Uniformly
random actions from a fixed seed, no autoreset in the timed window (the episode limit
is longer). The number is the best of ``--repeat`` windows (robot-steps / s); "ratio" is
randomised / not randomised, same plant. Without randomize the rigid env takes the fused
kernel step, with it the general path (one batched plant call with a parameter row per
robot), so the rigid ratio also prices the fused step. Machine and load dependent: quote
the load with the numbers.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np

from owmr_gym.envs import OWMRVectorEnv
from owmr_gym.envs.field import FIELD_DEFAULTS

FIELD = {k: v for k, v in FIELD_DEFAULTS.items() if k != "randomize"}
RAND = {"randomize": FIELD_DEFAULTS["randomize"]}
#: a point range at the nominal values: every robot its own RobotParams, the physics (and so
#: the integrator's step counts) of the un-randomised env, so the ratio is the overhead alone
POINT = {"randomize": {"m0": (60.0, 60.0), "mu": (0.8, 0.8)}}
ROWS = [
    ("rigid", {}),
    ("rigid + randomize, nominal point range", POINT),
    ("rigid + randomize, field ranges", RAND),
    ("friction (field, no randomize)", FIELD),
    ("friction + randomize, nominal point range", {**FIELD, **POINT}),
    ("friction + randomize, field ranges (the field task)", {**FIELD, **RAND}),
]


def rate(kw: dict, num_envs: int, steps: int, repeat: int) -> float:
    """Best robot-steps / s over ``repeat`` windows of ``steps`` vector steps."""
    env = OWMRVectorEnv("regulation", num_envs, **kw)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (steps, num_envs, env.single_action_space.shape[0]))
    for a in acts[:5]:  # compile / warm up
        env.step(a)
    best = 0.0
    for _ in range(repeat):
        env.reset(seed=1)
        t0 = time.perf_counter()
        for a in acts:
            env.step(a)
        best = max(best, steps * num_envs / (time.perf_counter() - t0))
    return best


def _positive(x: str) -> int:
    v = int(x)
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {x!r}")
    return v


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--num-envs", type=_positive, default=64)
    ap.add_argument("--steps", type=_positive, default=200)
    ap.add_argument("--repeat", type=_positive, default=3)
    a = ap.parse_args(argv)
    load = os.getloadavg()[0]
    print(f"{a.num_envs} robots, best of {a.repeat} x {a.steps} steps, load {load:.2f}")
    print("| plant | robot-steps/s | ratio |\n| --- | --- | --- |")
    base = None
    for name, kw in ROWS:
        r = rate(kw, a.num_envs, a.steps, a.repeat)
        ratio = "" if "randomize" not in kw else f"{r / base:.2f}"
        base = r if "randomize" not in kw else base
        print(f"| {name} | {r:,.0f} | {ratio} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
