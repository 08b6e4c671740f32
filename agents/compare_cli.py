"""``owmr compare``: the command line of :func:`agents.compare.compare`."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from .compare import DEFAULT_LAMBDAS, compare
from .compare_tables import summary_table
from .evaluate import add_trust_arguments
from .policies import TASKS
from .runs import check_writable

__all__ = ["add_parser"]


def _run(args: argparse.Namespace) -> int:
    from owmr_gym.cli import UsageError

    if args.seeds < 1:
        raise UsageError(f"--seeds must be >= 1, got {args.seeds}")
    tasks = TASKS if args.task == "both" else (args.task,)
    if args.env_id is not None and len(tasks) > 1:
        raise UsageError("--env-id names one task's env: use it with --task regulation|tracking")
    out = check_writable(Path(args.out))  # before any work
    for task in tasks:
        o = out / task if len(tasks) > 1 else out
        res = compare(
            task,
            args.seeds,
            o,
            lambdas=args.lambdas if args.lambdas is not None else DEFAULT_LAMBDAS,
            agents=args.agents,
            plots=not args.no_plots,
            env_id=args.env_id,
            allow_pickle=args.allow_pickle,
            ray=({"address": args.address, "num_cpus": args.num_cpus} if args.ray else None),
        )
        print(f"\n{task} on {res.env_id}, {args.seeds} episode(s) per policy, best return first")
        print(summary_table(res.rows))
        md = next((f for f in res.files if f.name == "results.md"), None)
        print(f"full tables (every metric): {md}; all files in {o}")
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``owmr compare``."""
    p = subparsers.add_parser(
        "compare",
        help="benchmark reference controllers, the null-space sweep and trained agents",
        description="Evaluate the reference controllers (with/without IFC), the null-space "
        "allocation across lambda and the trained agents on the same episodes; write a "
        "Markdown + CSV table and plots.",
    )
    p.add_argument("--task", required=True, choices=(*TASKS, "both"))
    p.add_argument(
        "--seeds",
        type=int,
        default=5,
        help="evaluation episodes (seeds 0..K-1) per policy (default 5)",
    )
    p.add_argument("--out", default="benchmark", help="output directory (default ./benchmark)")
    p.add_argument(
        "--lambdas",
        type=float,
        nargs="+",
        default=None,
        help=f"null-space sweep (default {' '.join(f'{x:g}' for x in DEFAULT_LAMBDAS)})",
    )
    p.add_argument(
        "--agents",
        nargs="*",
        default=None,
        metavar="MODEL",
        help="model directories/files (default: every pretrained agent of the task; "
        "--agents alone: none)",
    )
    p.add_argument(
        "--env-id",
        default=None,
        help="the env every policy runs on (one --task); default: the task's latest version "
        "(agents trained elsewhere are labelled with their env)",
    )
    add_trust_arguments(p)
    p.add_argument("--no-plots", action="store_true", help="table only")
    p.add_argument(
        "--ray", action="store_true", help="evaluate the policies in parallel on Ray (same results)"
    )
    p.add_argument("--num-cpus", type=int, default=None, help="--ray: CPUs of the local Ray")
    p.add_argument("--address", default=None, help="--ray: join the Ray cluster at HOST:PORT")
    p.set_defaults(func=_run)
