"""Where one single-env step goes: the pieces of ``gym.make(...).step`` timed apart.

    python benchmarks/profile_env.py                     # Regulation-v1 (dop853)
    python benchmarks/profile_env.py --id owmr_gym/Regulation-v0   # v0 (rk4 x 4)
    python benchmarks/profile_env.py --id owmr_gym/Tracking-v2 --action-mode residual \
        --controller invdyn@tuned                        # the fused residual step

Each line is the minimum over 7 repeats of the mean time per call (timeit), next
to Pendulum-v1's step in the same run. The pieces are the env's own layers: the
Gymnasium wrappers, the env's step, the fused kernel call (action map + plant +
observation/reward), the allocation of the step's fresh output arrays and the
info dict (``_finish``), and the deep copy of the info SB3's DummyVecEnv makes every
step. Times differ from run to run on a shared machine; the
ratios are what to compare.
"""

from __future__ import annotations

import argparse
import os
import sys
import timeit
from copy import deepcopy

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import gymnasium as gym
import numpy as np

import owmr_gym  # noqa: F401  (registers the ids)


def per_call(fn, number: int = 20000) -> float:
    """[us] min over 7 repeats of the mean per call."""
    fn()
    return min(timeit.repeat(fn, number=number, repeat=7)) / number * 1e6


def within_episode(env, step, a, length: int = 1000):
    """A call of ``step(a)`` that resets ``env`` (the unwrapped env's ``reset``) every
    ``length`` calls: timed for 140k calls, the steps must stay inside an episode (the
    unwrapped env has no time limit, and the tracking reference ends; past it a state can
    run far away and the integrator slow down, which no episode would see). The reset is
    timed with the calls: 1/length of one reset per call (about 0.06-0.08 us at 1000).
    For a gym.make env this resets the unwrapped env under the wrappers, so TimeLimit
    reports truncation on every step after the first ``length``; it costs the same."""
    u = env.unwrapped
    count = [0]

    def call():
        count[0] += 1
        if count[0] == length:
            count[0] = 0
            u.reset(seed=0)
        return step(a)

    return call


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--id", default="owmr_gym/Regulation-v1")
    ap.add_argument("--action-mode", default="torque", help="torque, residual or wrench")
    ap.add_argument("--controller", default=None, help="residual mode: the reference controller")
    args = ap.parse_args(argv)
    kw = {} if args.action_mode == "torque" else {"action_mode": args.action_mode}
    if args.controller:
        kw["controller"] = args.controller
    env = gym.make(args.id, **kw)
    env.reset(seed=0)
    u = env.unwrapped
    core = u._core
    A = core.act_dim
    a = np.zeros(A, np.float32)
    a2 = a.reshape(1, A).astype(np.float64)
    rows = [("gym.make(...).step (all wrappers)", per_call(within_episode(env, env.step, a)))]
    rows.append(("env.unwrapped.step", per_call(within_episode(u, u.step, a))))
    fm = core._fused_map
    if (core._fused or fm is not None) and core._kernel is not None:
        if fm is None:
            step = core.fused_step
            kernel, fp, ip = core._kernel.step_torque, *core._fused_args
            shp = core._fused_shapes
        else:
            step = lambda a: fm.step(core, a)  # noqa: E731
            kernel, fp, ip, shp = fm._jit.step_mapped, fm.fp, fm.ip, fm.shapes
        rows.append(("  the fused step (kernel + outputs)", per_call(within_episode(u, step, a2))))
        u.reset(seed=0)  # the kernel call below: from a start state, as in an episode
        fo, fcs, res = np.empty(shp[0]), np.empty(shp[1]), np.empty(shp[2])
        obs, cnt = np.empty(shp[3], dtype=np.float32), np.empty((1, 2), dtype=np.int64)
        steps, start = core.steps.copy(), core.episode_start.copy()
        x0 = core._true_full_obs()
        if fm is None:
            args_ = (a2, x0, fp, ip, core.ref, fo, fcs, obs, res, cnt, steps, start)
        else:
            ints, new = fm._ints(core)
            args_ = (a2, x0, ints, fp, ip, core.ref, fo, fcs, obs, res, cnt, new, steps, start)
        rows.append(("    kernel call", per_call(lambda: kernel(*args_))))
        rows.append(
            (
                "    five output arrays (np.empty)",
                per_call(
                    lambda: (
                        np.empty(shp[0]), np.empty(shp[1]), np.empty(shp[2]),
                        np.empty(shp[3], dtype=np.float32), np.empty((1, 2), dtype=np.int64),
                    )
                ),
            )
        )  # fmt: skip
        fo, fcs, obs, res, cnt, _ = step(a2)
        o0 = obs[0] if core._default_obs else None
        rows.append(
            (
                "  _finish (info dict, obs)",
                per_call(lambda: u._finish(fo[0], fcs[0], res[0], o0, 0, 0, "", fo[0])),
            )
        )
    info = env.step(a)[4]
    copy_row = "deepcopy(info) (SB3's DummyVecEnv, every step)"
    rows.append((copy_row, per_call(lambda: deepcopy(info))))
    pend = gym.make("Pendulum-v1")
    pend.reset(seed=0)
    pa = np.zeros(1, np.float32)
    rows.append(
        ("Pendulum-v1 gym.make(...).step", per_call(within_episode(pend, pend.step, pa, 200)))
    )
    print(f"{args.id}: integrator {u.integrator}, substeps {u.substeps}, dt {u.dt} s")
    for name, t in rows:
        print(f"  {name:<48s} {t:7.2f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
