"""Where one single-env step goes: the pieces of ``gym.make(...).step`` timed apart.

    python benchmarks/profile_env.py                     # Regulation-v1 (dop853)
    python benchmarks/profile_env.py --id owmr_gym/Regulation-v0   # v0 (rk4 x 4)

Each line is the minimum over 7 repeats of the mean time per call (timeit), next
to Pendulum-v1's step in the same run. The pieces are the env's own layers: the
Gymnasium wrappers, the env's step, the fused kernel call (clip + plant +
observation/reward), the allocation of the step's fresh output arrays and the
info dict (``_finish``). Times differ from run to run on a shared machine; the
ratios are what to compare.
"""

from __future__ import annotations

import argparse
import os
import sys
import timeit

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import gymnasium as gym
import numpy as np

import owmr_gym  # noqa: F401  (registers the ids)


def per_call(fn, number: int = 20000) -> float:
    """[us] min over 7 repeats of the mean per call."""
    fn()
    return min(timeit.repeat(fn, number=number, repeat=7)) / number * 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--id", default="owmr_gym/Regulation-v1")
    args = ap.parse_args(argv)
    env = gym.make(args.id)
    env.reset(seed=0)
    u = env.unwrapped
    core = u._core
    a = np.zeros(6, np.float32)
    a2 = a.reshape(1, 6)
    rows = [("gym.make(...).step (all wrappers)", per_call(lambda: env.step(a)))]
    rows.append(("env.unwrapped.step", per_call(lambda: u.step(a))))
    if core._fused and core._kernel is not None:
        rows.append(("  core.fused_step (kernel + outputs)", per_call(lambda: core.fused_step(a2))))
        shp = core._fused_shapes
        fo, fcs, res = np.empty(shp[0]), np.empty(shp[1]), np.empty(shp[2])
        obs, ncl = np.empty(shp[3], dtype=np.float32), np.empty(1, dtype=np.int64)
        steps, start = core.steps.copy(), core.episode_start.copy()
        args_ = (a2, core.S, *core._fused_args, fo, fcs, obs, res, ncl, steps, start)
        rows.append(
            ("    kernel call step_torque", per_call(lambda: core._kernel.step_torque(*args_)))
        )
        rows.append(
            (
                "    five output arrays (np.empty)",
                per_call(
                    lambda: (
                        np.empty(shp[0]), np.empty(shp[1]), np.empty(shp[2]),
                        np.empty(shp[3], dtype=np.float32), np.empty(1, dtype=np.int64),
                    )
                ),
            )
        )  # fmt: skip
        fo, fcs, obs, res, ncl, _ = core.fused_step(a2)
        rows.append(
            (
                "  _finish (info dict, obs)",
                per_call(lambda: u._finish(fo[0], fcs[0], res[0], obs[0], 0, 0, "")),
            )
        )
    pend = gym.make("Pendulum-v1")
    pend.reset(seed=0)
    pa = np.zeros(1, np.float32)
    rows.append(("Pendulum-v1 gym.make(...).step", per_call(lambda: pend.step(pa))))
    print(f"{args.id}: integrator {u.integrator}, substeps {u.substeps}, dt {u.dt} s")
    for name, t in rows:
        print(f"  {name:<40s} {t:7.2f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
