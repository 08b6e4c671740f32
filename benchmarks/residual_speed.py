"""Steps per second of the residual and wrench modes against gymnasium's Pendulum-v1.

Thin script around ``owmr bench --only modes,modes-ppo,sb3`` (agents/bench/modes.py,
issue 10): the single env in every residual mode (both tasks, PD+ / inverse dynamics,
with and without the IFC, full and null residual) and wrench mode, the native vector
env at N = ``--vec-envs`` (1024), PPO frames/s in these modes against PPO on
Pendulum-v1, and the env's share of PPO ``learn()`` through ``owmr_gym.sb3`` at
n_envs = 64. Same options as ``owmr bench``; not a test (the numbers depend on the
machine and its load)::

    python benchmarks/residual_speed.py                  # the three parts
    python benchmarks/residual_speed.py --only modes     # single and vector env only
    python benchmarks/residual_speed.py --quick          # smoke test
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import agents.bench as bench

if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="residual_speed.py", description=__doc__)
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    bench.build(parser)
    parser.set_defaults(only="modes,modes-ppo,sb3")
    args = parser.parse_args()
    sys.exit(args.func(args))
