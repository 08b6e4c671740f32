"""``owmr sweep``: the command line of :func:`agents.sweep.sweep` and the hyperparameter
search (:func:`agents.sweep.search`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from .sweep import ALGOS, TASKS, make_grid, search, sweep
from .train_cli import parse_env_kwargs

__all__ = ["add_parser"]


def _run(args: argparse.Namespace) -> int:
    from owmr_gym.cli import UsageError

    extra = parse_env_kwargs(args.env_kwargs)
    grid_given = args.task is not None
    if args.search:
        if args.resume:
            raise UsageError("--search cannot be resumed; start a new search with a new --out")
        if not grid_given or len(args.task) != 1 or len(args.algo) != 1:
            raise UsageError("--search takes one --task and one --algo")
        if args.timesteps is None:
            raise UsageError("--search needs --timesteps (the budget of each trial)")
        search(
            args.task[0], args.algo[0], args.samples, args.out or "sweeps/search",
            timesteps=args.timesteps, action_mode=(args.action_mode or [None])[0],
            seed=args.first_seed, hyperparams=(args.hyperparams or [None])[0],
            env_kwargs=extra, n_envs=args.n_envs, eval_freq=args.eval_freq,
            eval_episodes=args.eval_episodes, address=args.address, num_cpus=args.num_cpus,
        )  # fmt: skip
        return 0
    if args.resume and args.out and Path(args.out) != Path(args.resume):
        raise UsageError("give the sweep directory once: --resume DIR (without --out)")
    if not args.resume and not grid_given:
        raise UsageError("give --task (and --algo, --seeds, ...) for a new sweep, or --resume DIR")
    grid = None
    if grid_given:
        grid = make_grid(
            args.task, args.algo, args.action_mode, list(range(args.first_seed,
            args.first_seed + args.seeds)), hyperparams=args.hyperparams,
            timesteps=args.timesteps, env_kwargs=extra, n_envs=args.n_envs,
            eval_freq=args.eval_freq, eval_episodes=args.eval_episodes, field=args.field,
        )  # fmt: skip
    out = args.resume or args.out or "sweeps/sweep"
    res = sweep(
        grid,
        out,
        resume=bool(args.resume),
        address=args.address,
        num_cpus=args.num_cpus,
        cpus_per_trial=args.cpus_per_trial,
        timesteps=args.timesteps if args.resume else None,
    )
    print(f"runs: {res.out / 'runs'}; evaluate: owmr compare --task TASK --agents {res.out}/runs/*")
    if res.pending:
        print(f"not run: {len(res.pending)}; continue with: owmr sweep --resume {res.out}")
        return 130
    return 1 if res.failed else 0


def add_parser(subparsers: Any) -> None:
    """Register ``owmr sweep``."""
    p = subparsers.add_parser(
        "sweep",
        help="train a grid of agents (tasks x algos x modes x seeds) as Ray Tune trials",
        description="Run every combination as one `owmr train` run (a Ray Tune trial) on a "
        "local Ray or a Ray cluster; resumable; --search tunes PPO/SAC hyperparameters "
        "with Optuna and early stopping. Needs the `distributed` extra (ray).",
    )
    p.add_argument("--task", nargs="+", default=None, help=f"tasks ({', '.join(TASKS)})")
    p.add_argument("--algo", nargs="+", default=["ppo"], help=f"algorithms ({', '.join(ALGOS)})")
    p.add_argument(
        "--action-mode", nargs="+", default=None, help="action modes (default: the YAML's)"
    )
    p.add_argument("--seeds", type=int, default=1, help="training seeds per cell (default 1)")
    p.add_argument("--first-seed", type=int, default=0, help="seeds first..first+N-1")
    p.add_argument("--hyperparams", nargs="+", default=None, help="zoo YAML file(s), a grid axis")
    p.add_argument(
        "--timesteps", type=int, default=None,
        help="budget per trial (default YAML); with --resume DIR, a larger budget: every "
        "trial continues from its newest checkpoint",
    )  # fmt: skip
    p.add_argument("--n-envs", type=int, default=None, help="envs per trial (default YAML)")
    p.add_argument("--eval-freq", type=int, default=None, help="env steps between evaluations")
    p.add_argument("--eval-episodes", type=int, default=10, help="episodes per evaluation")
    p.add_argument("--env-kwargs", nargs="+", default=None, metavar="KEY:VALUE")
    p.add_argument(
        "--field", action="store_true", help="train on each task's field env (TrackingField-v0, ..)"
    )
    p.add_argument("--out", default=None, help="sweep directory (default sweeps/sweep)")
    p.add_argument("--resume", default=None, metavar="DIR", help="continue the sweep in DIR")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray")
    p.add_argument("--cpus-per-trial", type=float, default=1.0)
    p.add_argument("--address", default=None, help="join the Ray cluster at HOST:PORT")
    p.add_argument("--search", action="store_true", help="hyperparameter search (Optuna+ASHA)")
    p.add_argument("--samples", type=int, default=8, help="--search: number of trials")
    p.set_defaults(func=_run)
