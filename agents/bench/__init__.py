"""``owmr bench``: throughput of the plant and the environments against Pendulum-v1.

Every rate is the median of ``--repeats`` timed runs, measured in the same
process and run as gymnasium's ``Pendulum-v1`` (the anchor: a plant with
nearly no arithmetic), and reported as a ratio to Pendulum-v1 single-env
steps per second, next to the goal of issue 6. A part that fails is reported in
its row (``failed: ...``) and the others still run.

Rows (units: calls or robot-steps per second):

- plant evaluation: ``forward_dynamics`` (full plant, xi'', zeta'', f, f_cs) per
  robot, one robot and batches, numpy reference and numba fast path
- control step: ``plant_step`` (zero-order hold, end-of-period forces) with the
  env's integration (control period, method, substeps), one robot and batches,
  and for one robot also v0's fixed RK4 x 4
- single env / native vector env / peak memory / PPO fps / ``owmr reproduce``
- issue 10 (:mod:`.modes`): single env and native vector env in the residual and
  wrench modes (``modes``), PPO fps in these modes (``modes-ppo``), the env's share of
  PPO ``learn()`` through ``owmr_gym.sb3`` (``sb3``)
- issue 11 (:mod:`.evaluate`): ``agents.evaluate.evaluate`` batched on the native vector
  env against serial, for a reference controller and a trained agent (``evaluate``)
- accuracy: the default integration against ``solve_ivp`` (DOP853, rtol 1e-10)
  over the paper's closed loops, and the zero-torque energy drift

``python benchmarks/bench_plant.py`` is the same command (``benchmarks/residual_speed.py``
runs issue 10's parts). ``--only`` runs the named parts. Modules: :mod:`.timing` (rows,
rates, table), :mod:`.plant`, :mod:`.envs`, :mod:`.apps` (PPO, ``owmr reproduce``),
:mod:`.modes`, :mod:`.evaluate`, :mod:`.accuracy`; they are imported when the benchmark
runs, so ``owmr --help`` stays fast.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .timing import Row

__all__ = ["PARTS", "add_parser", "build", "main", "run"]

#: the parts of the benchmark (``--skip`` / ``--only`` names)
PARTS = ("plant", "env", "memory", "ppo", "reproduce", "accuracy", "modes", "modes-ppo", "sb3",
         "evaluate")  # fmt: skip


def run(args: argparse.Namespace) -> tuple[float, list[Row]]:
    """Run the benchmark; returns (Pendulum-v1 steps/s, rows). A part that fails
    is reported in its row (``failed: ...``), the others still run."""
    from .accuracy import accuracy_rows
    from .apps import ppo_rows, reproduce_rows
    from .envs import env_defaults, memory_rows, single_env_rows, vector_env_rows
    from .evaluate import evaluate_rows
    from .modes import mode_ppo_rows, mode_single_rows, mode_vector_rows, sb3_share_rows
    from .plant import plant_rows
    from .timing import Row, pendulum_rate

    sizes = [int(x) for x in args.sizes.split(",")]
    backends = [b.strip() for b in args.backends.split(",")]
    skip = {x.strip() for x in args.skip.split(",") if x.strip()}
    only = {x.strip() for x in args.only.split(",") if x.strip()}
    if only:
        skip |= set(PARTS) - only
    dt, substeps, method = env_defaults()
    pend = pendulum_rate(args.repeats, args.min_time)
    rows = [Row("Pendulum-v1 (anchor)", "gym.make, actions drawn beforehand", pend, "steps/s", 1.0)]
    parts = [
        ("plant", lambda: plant_rows(pend, sizes, args.repeats, args.min_time, dt, substeps,
                                     backends, method)),
        ("env", lambda: single_env_rows(pend, args.repeats, args.min_time)
         + vector_env_rows(pend, args.vec_envs, args.repeats, args.min_time)),
        ("memory", lambda: memory_rows(args.mem_envs)),
        ("ppo", lambda: ppo_rows([1, 4], args.ppo_steps, args.ppo_frames, args.ppo_repeats)),
        ("reproduce", lambda: reproduce_rows()),
        ("accuracy", lambda: accuracy_rows(dt, substeps, args.accuracy_seconds, method)),
        ("modes", lambda: mode_single_rows(args.repeats, args.min_time)
         + mode_vector_rows(args.vec_envs, args.repeats, args.min_time)),
        ("modes-ppo", lambda: mode_ppo_rows(args.ppo_mode_envs, args.ppo_steps,
                                            args.ppo_mode_frames, args.ppo_mode_repeats)),
        ("sb3", lambda: sb3_share_rows(args.sb3_envs, args.sb3_steps, args.sb3_rollouts,
                                       args.sb3_repeats, args.sb3_threads)),
        ("evaluate", lambda: evaluate_rows(args.eval_episodes, args.eval_steps, args.eval_repeats)),
    ]  # fmt: skip
    for name, fn in parts:
        if name in skip:
            continue
        t0 = time.perf_counter()
        try:
            rows += fn()
        except Exception as exc:  # report, do not hide the other measurements
            rows.append(Row(name, "", note=f"failed: {type(exc).__name__}: {exc}"))
        print(f"[owmr bench] {name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return pend, rows


def main(args: argparse.Namespace) -> int:
    if args.quick:
        args.repeats, args.min_time = min(args.repeats, 3), min(args.min_time, 0.02)
        args.ppo_steps, args.ppo_frames, args.ppo_repeats = 64, 128, 1
        args.accuracy_seconds = min(args.accuracy_seconds, 0.1)
        args.ppo_mode_envs, args.ppo_mode_frames = min(args.ppo_mode_envs, 2), 128
        args.ppo_mode_repeats = args.sb3_repeats = 1
        args.sb3_envs, args.sb3_steps, args.sb3_rollouts = min(args.sb3_envs, 4), 16, 1
        args.eval_episodes, args.eval_steps, args.eval_repeats = 3, 10, 1
    import platform

    import numpy

    from owmr_gym import backend

    from .timing import table

    t0 = time.perf_counter()
    _, rows = run(args)
    print(
        f"owmr bench: median of {args.repeats} repeats (>= {args.min_time:g} s each); "
        f"python {platform.python_version()}, numpy {numpy.__version__}, "
        f"{os.cpu_count()} CPUs; backend setting {backend.get_backend()}"
    )
    print()
    print(table(rows))
    print()
    print(f"(benchmark wall time {time.perf_counter() - t0:.1f} s)")
    return 0


def build(p: argparse.ArgumentParser) -> None:
    """Add the ``owmr bench`` options to ``p`` (also used by benchmarks/bench_plant.py)."""
    p.add_argument("--quick", action="store_true", help="tiny sizes and budgets (smoke test)")
    p.add_argument("--repeats", type=_pos_int, default=5, help="timed repeats (median)")
    p.add_argument("--min-time", type=_pos_float, default=0.2, help="seconds per repeat")
    p.add_argument("--sizes", default="1,64,1024,4096", help="robot batch sizes, comma-separated")
    p.add_argument("--backends", default="numpy,numba", help="plant backends to time")
    p.add_argument("--vec-envs", type=_pos_int, default=1024, help="N of the vector env")
    p.add_argument("--mem-envs", type=_pos_int, default=4096, help="N of the memory probe")
    p.add_argument("--ppo-steps", type=_pos_int, default=512, help="PPO n_steps (ppo.yml)")
    p.add_argument("--ppo-frames", type=_pos_int, default=4096, help="PPO total timesteps")
    p.add_argument("--ppo-repeats", type=_pos_int, default=3, help="interleaved PPO repeats")
    p.add_argument("--accuracy-seconds", type=_pos_float, default=10.0, help="closed-loop horizon")
    p.add_argument(
        "--ppo-mode-envs",
        type=_pos_int,
        default=8,
        help="n_envs of the residual/wrench PPO fps rows (DummyVecEnv)",
    )
    p.add_argument(
        "--ppo-mode-frames",
        type=_pos_int,
        default=4096,
        help="frames each model trains per round in the residual/wrench PPO fps rows (one "
        "rollout of 8 x 512 by default)",
    )
    p.add_argument(
        "--ppo-mode-repeats",
        type=_pos_int,
        default=12,
        help="rounds of the residual/wrench PPO fps rows (the models take turns; median)",
    )
    p.add_argument("--sb3-envs", type=_pos_int, default=64, help="n_envs of the owmr_gym.sb3 rows")
    p.add_argument(
        "--sb3-repeats", type=_pos_int, default=5, help="interleaved repeats of the sb3 rows"
    )
    p.add_argument("--sb3-steps", type=_pos_int, default=64, help="PPO n_steps, owmr_gym.sb3 rows")
    p.add_argument(
        "--sb3-rollouts",
        type=_pos_int,
        default=None,
        help="PPO rollouts per learn(), owmr_gym.sb3 rows (default: enough for one whole "
        "episode of every env, its time-limit autoreset included: ceil(1001 / --sb3-steps))",
    )
    p.add_argument(
        "--sb3-threads",
        action="store_true",
        help="owmr_gym.sb3 rows again with the env on numba's threads (set_parallel(True, "
        "min_batch=--sb3-envs))",
    )
    p.add_argument(
        "--eval-episodes", type=_pos_int, default=32, help="episodes of the evaluate rows"
    )
    p.add_argument("--eval-steps", type=_pos_int, default=250, help="steps per evaluate episode")
    p.add_argument("--eval-repeats", type=_pos_int, default=3, help="timed evaluate repeats")
    p.add_argument("--skip", default="", help=f"comma-separated parts to skip: {','.join(PARTS)}")
    p.add_argument("--only", default="", help="comma-separated parts to run (the others skipped)")
    p.set_defaults(func=_checked_main)


def _checked_main(args: argparse.Namespace) -> int:
    for b in args.backends.split(","):
        if b.strip() not in ("numpy", "numba"):
            raise ValueError(f"--backends: unknown backend {b!r}; allowed: 'numpy', 'numba'")
    for x in args.sizes.split(","):
        if not x.strip().isdigit() or int(x) < 1:
            raise ValueError(f"--sizes must be positive integers, got {x!r}")
    for opt, val in (("--skip", args.skip), ("--only", args.only)):
        for x in val.split(","):
            if x.strip() and x.strip() not in PARTS:
                raise ValueError(f"{opt}: unknown part {x!r}; allowed: {', '.join(PARTS)}")
    return main(args)


def _pos_int(x: str) -> int:
    v = int(x)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {x}")
    return v


def _pos_float(x: str) -> float:
    v = float(x)
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {x}")
    return v


def add_parser(subparsers) -> None:
    """Register ``owmr bench``."""
    p = subparsers.add_parser(
        "bench", help="benchmark the plant and envs against Pendulum-v1", description=__doc__
    )
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    build(p)
