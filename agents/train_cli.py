"""``owmr train``: the command line over :mod:`agents.train` (arguments, Ctrl-C, report).

The run itself (config, resume, checkpoints) is :func:`agents.train.train_run`; this
module only turns arguments into its call and prints the outcome.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from owmr_gym.envs.core import ACTION_MODES

from ._learn import TrainResult
from .algos import ALGOS as ALGO_TABLE
from .policies import ENV_IDS, TASKS
from .runs import BEST_DIR, CONFIG_FILE, check_out
from .train import ALGOS, make_config, train_run
from .vecnorm import STATS_FILE

__all__ = ["add_parser", "parse_env_kwargs"]

_LABELS = ", ".join(a.label for a in ALGO_TABLE.values())
#: options that a resumed run takes from its config (rejected with --resume)
_RUN_OPTIONS = (
    "task",
    "algo",
    "action_mode",
    "seed",
    "hyperparams",
    "env_kwargs",
    "env_id",
    "eval_episodes",
)


def parse_env_kwargs(items: Sequence[str] | None) -> dict[str, Any]:
    """``--env-kwargs KEY:VALUE ...`` as ``owmr train`` and ``owmr sweep`` read them (values
    parsed as YAML); a malformed item is a ``UsageError``."""
    import yaml

    from owmr_gym.cli import UsageError

    extra = {}
    for item in items or []:
        key, sep, val = item.partition(":")
        if not sep or not key:
            raise UsageError(f"--env-kwargs takes KEY:VALUE pairs (as rl_zoo3), got {item!r}")
        try:
            extra[key] = yaml.safe_load(val)
        except yaml.YAMLError as exc:
            raise UsageError(f"--env-kwargs {item!r}: cannot parse the value ({exc})") from exc
    return extra


def _run(args: argparse.Namespace) -> int:
    try:
        return _train_cli(args)
    except KeyboardInterrupt:  # a second Ctrl-C, or one before training started
        run = args.resume or args.out or "RUN"
        print(
            "interrupted: stopped without a new checkpoint; if "
            f"{run}/checkpoints holds one, resume with: owmr train --resume {run}"
        )
        return 130


def _train_cli(args: argparse.Namespace) -> int:
    from owmr_gym.cli import UsageError

    if args.timesteps is not None and args.timesteps < 1:
        raise UsageError(f"--timesteps must be >= 1, got {args.timesteps}")
    if args.resume is not None:
        given = [o for o in _RUN_OPTIONS if getattr(args, o) is not None]
        if given or args.out is not None or args.overwrite:
            flags = ", ".join("--" + o.replace("_", "-") for o in given)
            flags = flags or ("--out" if args.out is not None else "--overwrite")
            raise UsageError(f"--resume RUN takes the run's own configuration; drop {flags}")
        res = train_run(
            None,
            args.resume,
            resume=True,
            timesteps=args.timesteps,
            progress_bar=not args.no_progress,
            verbose=args.verbose,
        )
        return _report(res)
    if args.task is None:
        raise UsageError("--task is required (or --resume RUN)")
    seed = 0 if args.seed is None else args.seed
    if seed < 0:
        raise UsageError(f"--seed must be >= 0, got {seed}")
    extra = parse_env_kwargs(args.env_kwargs)
    algo = args.algo or "ppo"
    if args.out is not None:
        check_out(args.out, overwrite=args.overwrite)  # before any work
    config = make_config(
        args.task,
        algo,
        args.action_mode,
        args.timesteps,
        seed,
        env_id=args.env_id,
        hyperparams=args.hyperparams,
        env_kwargs=extra,
        eval_episodes=10 if args.eval_episodes is None else args.eval_episodes,
    )
    mode = config["env_kwargs"]["action_mode"]
    out = args.out if args.out is not None else f"runs/{args.task}_{algo}_{mode}_s{seed}"
    res = train_run(
        config,
        out,
        overwrite=args.overwrite,
        progress_bar=not args.no_progress,
        verbose=args.verbose,
    )
    return _report(res)


def _report(res: TrainResult) -> int:
    if res.interrupted:
        return 130  # train_run printed where the checkpoint is and how to resume
    c = res.config
    print(
        f"trained {ALGO_TABLE[c['algo']].label} on {c['env_id']} "
        f"({c['env_kwargs']['action_mode']} mode), "
        f"{c['num_timesteps']} steps, seed {c['seed']}, {c['wall_time_s']} s ({c['fps']} steps/s)"
    )
    print(f"saved: {res.model} (+ {STATS_FILE}, {CONFIG_FILE}); best model: {res.out / BEST_DIR}")
    print(f"evaluate: owmr evaluate --task {c['task']} --policy {res.out}")
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``owmr train``."""
    from .evaluate import TRUST_NOTE

    p = subparsers.add_parser(
        "train",
        help=f"train a {_LABELS} agent (stable-baselines3, sb3-contrib) on a task",
        description=f"Train {_LABELS} with VecNormalize, periodic evaluation, checkpoints and "
        "TensorBoard logs; hyperparameters from agents/hyperparams/ALGO.yml (rl_zoo3 format). "
        "The run's config.json is written first; Ctrl-C saves a checkpoint and prints how to "
        "resume (--resume RUN).",
        epilog="The run directory holds only JSON, NPZ and stable-baselines3 zip files. "
        "--resume loads the run's checkpoint with stable-baselines3 (which unpickles it): "
        "resume only runs you trust. " + TRUST_NOTE,
    )
    p.add_argument("--task", default=None, choices=TASKS, help="required unless --resume")
    p.add_argument("--algo", choices=ALGOS, default=None, help="default ppo")
    p.add_argument(
        "--env-id",
        default=None,
        help=f"env to train on (default: the latest, {', '.join(ENV_IDS.values())})",
    )
    p.add_argument(
        "--action-mode",
        choices=ACTION_MODES,
        default=None,
        help="env action mode (default: the YAML's env_kwargs, else torque)",
    )
    p.add_argument(
        "--timesteps",
        type=int,
        default=None,
        help="budget (default: the YAML's); with --resume, a new total budget",
    )
    p.add_argument("--seed", type=int, default=None, help="default 0")
    p.add_argument(
        "--out", default=None, help="output directory (default runs/TASK_ALGO_MODE_sSEED)"
    )
    p.add_argument(
        "--resume",
        default=None,
        metavar="RUN",
        help="continue the run in RUN from its latest checkpoint (its own configuration)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing run in --out")
    p.add_argument(
        "--hyperparams", default=None, help="zoo-format YAML (default agents/hyperparams)"
    )
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=None,
        help="episodes per periodic evaluation (default 10)",
    )
    p.add_argument(
        "--env-kwargs",
        nargs="+",
        default=None,
        metavar="KEY:VALUE",
        help="extra gym.make arguments, e.g. observe_force:True (values parsed as YAML)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--verbose", type=int, default=0)
    p.set_defaults(func=_run)
