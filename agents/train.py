"""Train PPO or SAC on an owmr_gym task with stable-baselines3, and the ``owmr train`` command.

Hyperparameters come from ``agents/hyperparams/{ppo,sac}.yml``, keyed by env id
in the rl-baselines3-zoo format (the same files work with ``python -m
rl_zoo3.train --conf-file ...``). Supported zoo keys: ``n_envs``,
``n_timesteps``, ``policy``, ``env_kwargs``, ``normalize`` (bool, dict or the
zoo's string), ``policy_kwargs`` (the zoo's ``dict(...)`` string),
``lin_<x>`` schedules for ``learning_rate`` / ``clip_range``, ``train_freq`` as
a list; everything else is passed to the algorithm's constructor.

Output directory layout (what :func:`agents.policies.load_agent` reads)::

    OUT/model.zip            final model
    OUT/vecnormalize.pkl     its VecNormalize statistics (obs normalisation)
    OUT/config.json          task, env id, env_kwargs, algo, seed, budget, wall time, versions
    OUT/best/                best model of the periodic evaluation (+ its statistics, config)
    OUT/checkpoints/         periodic checkpoints (+ statistics)
    OUT/tb/                  TensorBoard logs
    OUT/evaluations.npz      the periodic evaluation results (EvalCallback)

Reproducibility: torch runs with one thread, the envs are seeded seed..seed+n_envs-1
and the evaluation env 10**6 + seed; the same seed gives the same model (tested).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from owmr_gym.envs.core import ACTION_MODES

from .policies import (
    AGENT_NAMES,
    CONFIG_FILE,
    ENV_IDS,
    MODEL_FILE,
    TASKS,
    VECNORM_FILE,
    check_task,
    gym_make,
)

__all__ = [
    "ALGOS",
    "ACTION_MODES",
    "HYPERPARAMS_DIR",
    "TrainResult",
    "load_hyperparams",
    "train",
    "add_parser",
]

ALGOS = AGENT_NAMES  # the algorithms with pretrained agents and loaders (policies.py)
HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"
EVAL_SEED_OFFSET = 10**6
_ZOO_ONLY = (
    "env_wrapper",
    "vec_env_wrapper",
    "frame_stack",
    "callback",
    "noise_type",
    "noise_std",
    "monitor_kwargs",
    "replay_buffer_class",
    "replay_buffer_kwargs",
)


@dataclass(frozen=True)
class TrainResult:
    """Where the run went: ``out`` directory, final ``model`` path, its ``config`` dict."""

    out: Path
    model: Path
    config: dict[str, Any]


def load_hyperparams(algo: str, env_id: str, path: str | Path | None = None) -> dict[str, Any]:
    """The zoo-format entry for ``env_id`` in ``path`` (default ``agents/hyperparams/ALGO.yml``)."""
    import yaml

    path = Path(path) if path is not None else HYPERPARAMS_DIR / f"{algo}.yml"
    if not path.is_file():
        raise FileNotFoundError(f"no hyperparameter file {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"cannot parse hyperparameter file {path}: {exc}") from exc
    if not isinstance(data, dict) or env_id not in data:
        keys = ", ".join(map(str, data)) if isinstance(data, dict) else "none"
        raise ValueError(f"{path} has no entry for {env_id} (entries: {keys})")
    return dict(data[env_id])


def _eval_kwargs(s: str, what: str) -> Any:
    """The zoo's ``dict(...)`` strings, evaluated with only dict and torch.nn in scope."""
    import torch.nn as nn

    try:
        return eval(s, {"__builtins__": {}}, {"dict": dict, "nn": nn})
    except Exception as exc:
        raise ValueError(f"cannot evaluate {what} {s!r}: {exc}") from exc


def _schedule(v: Any, key: str) -> Any:
    if isinstance(v, str):
        kind, _, x = v.partition("_")
        if kind != "lin":
            raise ValueError(f"{key}: only 'lin_<value>' schedules are supported, got {v!r}")
        try:
            x0 = float(x)
        except ValueError:
            raise ValueError(
                f"{key}: 'lin_<value>' needs a number after 'lin_', got {v!r}"
            ) from None
        return lambda progress_remaining: progress_remaining * x0  # linear to 0
    try:
        return float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{key} must be a number or 'lin_<value>', got {v!r}") from None


def _positive_int(v: Any, key: str) -> int:
    """v as an int >= 1 (YAML may give 2e5 as a float); ValueError naming ``key``."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{key} must be a positive integer, got {v!r}") from None
    if isinstance(v, bool) or not math.isfinite(f) or f < 1 or f != int(f):
        raise ValueError(f"{key} must be a positive integer, got {v!r}")
    return int(f)


def _translate(hp: dict[str, Any], algo: str) -> dict[str, Any]:
    """Split a zoo entry into n_envs, n_timesteps, normalize kwargs, env_kwargs, model kwargs."""
    hp = dict(hp)
    bad = [k for k in _ZOO_ONLY if k in hp]
    if bad:
        raise ValueError(f"hyperparameter keys {bad} are rl_zoo3-only; use rl_zoo3.train for them")
    out = {
        "n_envs": _positive_int(hp.pop("n_envs", 1), "n_envs"),
        "n_timesteps": _positive_int(hp.pop("n_timesteps", 1e5), "n_timesteps"),
        "env_kwargs": dict(hp.pop("env_kwargs", None) or {}),
        "policy": hp.pop("policy", "MlpPolicy"),
    }
    norm = hp.pop("normalize", False)
    if isinstance(norm, str):
        norm = _eval_kwargs(norm, "normalize")
    if norm is True:
        norm = {}
    if norm is not False and not isinstance(norm, dict):
        raise ValueError(f"normalize must be a bool, a dict or a dict string, got {norm!r}")
    if isinstance(norm, dict) and "gamma" in hp:
        norm = {**norm, "gamma": hp["gamma"]}  # as rl_zoo3 does
    out["normalize"] = norm
    if isinstance(hp.get("policy_kwargs"), str):
        hp["policy_kwargs"] = _eval_kwargs(hp["policy_kwargs"], "policy_kwargs")
    for key in ("learning_rate", "clip_range"):
        if key in hp:
            hp[key] = _schedule(hp[key], key)
    if isinstance(hp.get("train_freq"), list):
        hp["train_freq"] = tuple(hp["train_freq"])
    out["model_kwargs"] = hp
    return out


def _versions() -> dict[str, str]:
    import gymnasium
    import numpy
    import stable_baselines3
    import torch

    import owmr_gym

    return {
        "owmr_gym": owmr_gym.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": numpy.__version__,
        "python": platform.python_version(),
    }


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, bool | int | float | str) or v is None:
        return v
    return repr(v)


def train(
    task: str,
    algo: str = "ppo",
    action_mode: str | None = None,
    timesteps: int | None = None,
    seed: int = 0,
    out: str | Path | None = None,
    *,
    hyperparams: str | Path | None = None,
    env_kwargs: dict[str, Any] | None = None,
    n_envs: int | None = None,
    eval_freq: int | None = None,
    eval_episodes: int = 10,
    checkpoint_freq: int | None = None,
    progress_bar: bool = True,
    tensorboard: bool = True,
    verbose: int = 0,
) -> TrainResult:
    """Train ``algo`` on ``task``; save model, VecNormalize stats and config under ``out``.

    action_mode overrides the YAML's ``env_kwargs['action_mode']``; timesteps its
    ``n_timesteps``; env_kwargs (``gym.make`` arguments, plus ``max_episode_steps``)
    are merged over the YAML's. eval_freq / checkpoint_freq are in total env steps
    (default: a tenth / a quarter of the budget). Returns a :class:`TrainResult`.
    """
    check_task(task)
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}; allowed: {', '.join(ALGOS)}")
    if action_mode is not None and action_mode not in ACTION_MODES:
        raise ValueError(f"unknown action mode {action_mode!r}; allowed: {', '.join(ACTION_MODES)}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    env_id = ENV_IDS[task]
    cfg = _translate(load_hyperparams(algo, env_id, hyperparams), algo)
    ekw = {**cfg["env_kwargs"], **(env_kwargs or {})}
    if action_mode is not None:
        ekw["action_mode"] = action_mode
    ekw.setdefault("action_mode", "torque")
    if timesteps is not None:
        if isinstance(timesteps, bool) or not isinstance(timesteps, int) or timesteps < 1:
            raise ValueError(f"timesteps must be a positive integer, got {timesteps!r}")
        cfg["n_timesteps"] = timesteps
    if n_envs is not None:
        cfg["n_envs"] = _positive_int(n_envs, "n_envs")
    eval_episodes = _positive_int(eval_episodes, "eval_episodes")
    total = cfg["n_timesteps"]
    ne = cfg["n_envs"]
    out = (
        Path(out)
        if out is not None
        else Path("runs") / f"{task}_{algo}_{ekw['action_mode']}_s{seed}"
    )
    # check the env kwargs before any heavy import or file is written
    from .evaluate import make_env

    make_env(task, ekw).close()

    from ._torch import setup_torch

    setup_torch()
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import (
        BaseCallback,
        CallbackList,
        CheckpointCallback,
        EvalCallback,
    )
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    set_random_seed(seed)
    import gymnasium as gym

    import owmr_gym  # noqa: F401

    mk = dict(ekw)
    mes = mk.pop("max_episode_steps", None)

    def make_one(**_: Any) -> gym.Env:
        return gym_make(env_id, **({"max_episode_steps": mes} if mes else {}), **mk)

    out.mkdir(parents=True, exist_ok=True)
    venv = make_vec_env(make_one, n_envs=ne, seed=seed, vec_env_cls=DummyVecEnv)
    eval_env = make_vec_env(
        make_one, n_envs=1, seed=EVAL_SEED_OFFSET + seed, vec_env_cls=DummyVecEnv
    )
    norm = cfg["normalize"]
    if norm is not False:
        venv = VecNormalize(venv, **norm)
        eval_norm = {k: v for k, v in norm.items() if k != "norm_reward"}
        eval_env = VecNormalize(eval_env, training=False, norm_reward=False, **eval_norm)
    cls = {"ppo": PPO, "sac": SAC}[algo]
    model = cls(
        cfg["policy"],
        venv,
        seed=seed,
        device="cpu",
        verbose=verbose,
        tensorboard_log=str(out / "tb") if tensorboard else None,
        **cfg["model_kwargs"],
    )

    config = {
        "task": task,
        "env_id": env_id,
        "algo": algo,
        "seed": seed,
        "timesteps": total,
        "n_envs": ne,
        "env_kwargs": _jsonable(ekw),
        "hyperparams": _jsonable(load_hyperparams(algo, env_id, hyperparams)),
        "hyperparams_file": str(hyperparams) if hyperparams else f"agents/hyperparams/{algo}.yml",
        "versions": _versions(),
        "torch_threads": __import__("torch").get_num_threads(),
    }

    class SaveStatsOnBest(BaseCallback):
        """Save the VecNormalize statistics and config next to the best model."""

        def _on_step(self) -> bool:
            vn = self.model.get_vec_normalize_env()
            (out / "best").mkdir(exist_ok=True)
            if vn is not None:
                vn.save(str(out / "best" / VECNORM_FILE))
            best = {**config, "selected_at_timestep": int(self.model.num_timesteps)}
            (out / "best" / CONFIG_FILE).write_text(json.dumps(best, indent=1))
            return True

    ef = eval_freq if eval_freq is not None else max(total // 10, 1)
    cf = checkpoint_freq if checkpoint_freq is not None else max(total // 4, 1)
    callbacks = [
        EvalCallback(
            eval_env,
            n_eval_episodes=eval_episodes,
            eval_freq=max(ef // ne, 1),
            best_model_save_path=str(out / "best"),
            log_path=str(out),
            deterministic=True,
            callback_on_new_best=SaveStatsOnBest(),
            verbose=verbose,
        ),
        CheckpointCallback(
            save_freq=max(cf // ne, 1),
            save_path=str(out / "checkpoints"),
            save_vecnormalize=norm is not False,
        ),
    ]
    t0 = time.time()
    if progress_bar:  # SB3's bar is tqdm.rich, which warns that it is experimental
        import warnings

        from tqdm import TqdmExperimentalWarning

        warnings.filterwarnings("ignore", category=TqdmExperimentalWarning)
    model.learn(
        total_timesteps=total,
        callback=CallbackList(callbacks),
        progress_bar=progress_bar,
        tb_log_name=f"{algo}_{task}",
    )
    wall = time.time() - t0
    model.save(str(out / MODEL_FILE))
    vn = model.get_vec_normalize_env()
    if vn is not None:
        vn.save(str(out / VECNORM_FILE))
    config["wall_time_s"] = round(wall, 1)
    config["fps"] = round(model.num_timesteps / max(wall, 1e-9), 1)
    config["num_timesteps"] = int(model.num_timesteps)
    (out / CONFIG_FILE).write_text(json.dumps(config, indent=1))
    if (out / "best" / "best_model.zip").is_file():
        shutil.move(str(out / "best" / "best_model.zip"), str(out / "best" / MODEL_FILE))
        bc = out / "best" / CONFIG_FILE
        if bc.is_file():
            b = json.loads(bc.read_text())
            b.update(wall_time_s=config["wall_time_s"], num_timesteps=config["num_timesteps"])
            bc.write_text(json.dumps(b, indent=1))
    venv.close()
    eval_env.close()
    return TrainResult(out=out, model=out / MODEL_FILE, config=config)


def _run(args: argparse.Namespace) -> int:
    from owmr_gym.cli import UsageError

    if args.timesteps is not None and args.timesteps < 1:
        raise UsageError(f"--timesteps must be >= 1, got {args.timesteps}")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    extra = {}
    for item in args.env_kwargs or []:
        key, sep, val = item.partition(":")
        if not sep or not key:
            raise UsageError(f"--env-kwargs takes KEY:VALUE pairs (as rl_zoo3), got {item!r}")
        import yaml

        try:
            extra[key] = yaml.safe_load(val)
        except yaml.YAMLError as exc:
            raise UsageError(f"--env-kwargs {item!r}: cannot parse the value ({exc})") from exc
    res = train(
        args.task,
        args.algo,
        args.action_mode,
        args.timesteps,
        args.seed,
        args.out,
        hyperparams=args.hyperparams,
        env_kwargs=extra,
        eval_episodes=args.eval_episodes,
        progress_bar=not args.no_progress,
        verbose=args.verbose,
    )
    c = res.config
    print(
        f"trained {c['algo'].upper()} on {c['env_id']} ({c['env_kwargs']['action_mode']} mode), "
        f"{c['num_timesteps']} steps, seed {c['seed']}, {c['wall_time_s']} s ({c['fps']} steps/s)"
    )
    print(f"saved: {res.model} (+ {VECNORM_FILE}, {CONFIG_FILE}); best model: {res.out / 'best'}")
    print(f"evaluate: owmr evaluate --task {c['task']} --policy {res.out}")
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``owmr train``."""
    p = subparsers.add_parser(
        "train",
        help="train a PPO or SAC agent (stable-baselines3) on a task",
        description="Train PPO or SAC with VecNormalize, periodic evaluation, checkpoints and "
        "TensorBoard logs; hyperparameters from agents/hyperparams/ALGO.yml (rl_zoo3 format).",
    )
    p.add_argument("--task", required=True, choices=TASKS)
    p.add_argument("--algo", choices=ALGOS, default="ppo")
    p.add_argument(
        "--action-mode",
        choices=ACTION_MODES,
        default=None,
        help="env action mode (default: the YAML's env_kwargs, else torque)",
    )
    p.add_argument("--timesteps", type=int, default=None, help="budget (default: the YAML's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--out", default=None, help="output directory (default runs/TASK_ALGO_MODE_sSEED)"
    )
    p.add_argument(
        "--hyperparams", default=None, help="zoo-format YAML (default agents/hyperparams)"
    )
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=10,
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
