"""Benchmark of the plant and the envs against Pendulum-v1 (issue 6).

Thin script around ``owmr bench`` (agents/bench/); same options, e.g.::

    python benchmarks/bench_plant.py              # full run (a few minutes)
    python benchmarks/bench_plant.py --quick      # smoke test
    python benchmarks/bench_plant.py --skip ppo,reproduce,accuracy
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import agents.bench as bench

if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="bench_plant.py", description=bench.__doc__)
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    bench.build(parser)
    args = parser.parse_args()
    sys.exit(args.func(args))
