"""Train PPO, SAC, TQC or ARS (:data:`agents.algos.ALGOS`) on an owmr_gym task with
stable-baselines3 / sb3-contrib, and the ``owmr train`` command.

Hyperparameters come from ``agents/hyperparams/ALGO.yml``, keyed by env id
in the rl-baselines3-zoo format (the same files work with ``python -m
rl_zoo3.train --conf-file ...``). Supported zoo keys: ``n_envs``,
``n_timesteps``, ``policy``, ``env_kwargs``, ``normalize`` (bool, dict or the
zoo's string), ``policy_kwargs`` (the zoo's ``dict(...)`` string, parsed by
:func:`agents.kwargs.parse_kwargs`, never evaluated), ``lin_<x>`` schedules for
``learning_rate`` / ``clip_range``, ``train_freq`` as a list, ``frame_stack`` (an int
K >= 1: the agent observes its last K observations side by side, SB3's
``VecFrameStack`` around ``VecNormalize`` as rl_zoo3 wraps them; 1: none); everything
else is passed to the algorithm's constructor.

Frame stacking is part of the model's interface: the run's ``config.json`` (and every
checkpoint's and best model's own config) records ``frame_stack``, a resume keeps it,
and :class:`agents.policies.AgentPolicy` rebuilds the same stack per episode when the
model is evaluated.

Two steps, so that other drivers (a sweep) write runs the same way:
:func:`make_config` resolves every option into one JSON-ready dict, and
:func:`train_run` trains from it into a run directory (layout:
:mod:`agents.runs`), writing ``config.json`` first. :func:`train` does both.

Interrupts: SIGINT (Ctrl-C) stops at the next env step, saves a checkpoint with
its statistics and config, and prints how to resume; a second Ctrl-C stops at once.
``train_run(config, out, resume=True)`` (``owmr train --resume RUN``) continues from
the run's latest checkpoint: same config, step count, VecNormalize statistics,
optimizer state and (SAC, TQC: off-policy) replay buffer. Not restored: the RNG
streams (the envs are re-seeded with ``seed + 100000 * k`` at the k-th resume) and, for
PPO, the partial rollout at the interrupt (its steps are counted, not learned from)
and, off-policy, the transition of the step a checkpoint is taken at (SB3 stores it after the step
callbacks); so a resumed run is reproducible from its checkpoint but not bit-identical
to an uninterrupted one.

Reproducibility: torch runs with one thread, the envs are seeded seed..seed+n_envs-1
and the evaluation env 10**6 + seed; the same seed gives the same model (tested).
"""

from __future__ import annotations

import json
import math
import platform
from pathlib import Path
from typing import Any

from owmr_gym.envs.config import RESIDUAL_ONLY
from owmr_gym.envs.core import ACTION_MODES

from ._learn import (
    Interrupt,
    TrainResult,
    learn,
    write_json,
)
from .algos import ALGOS as ALGO_TABLE
from .algos import algo as algo_spec
from .algos import algo_class
from .kwargs import parse_kwargs
from .modelfile import check_frame_stack, frame_stack_of
from .policies import check_task
from .runs import (
    CONFIG_FILE,
    check_out,
    checkpoints,
    prepare_out,
)

__all__ = [
    "ALGOS",
    "ACTION_MODES",
    "HYPERPARAMS_DIR",
    "TrainResult",
    "load_hyperparams",
    "make_config",
    "train_run",
    "train",
]

ALGOS = tuple(ALGO_TABLE)  # the names of the table agents.algos.ALGOS
HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"
CONFIG_FORMAT = "owmr-train-run/1"
#: config keys a resumed run must share with the run it continues
SAME_ON_RESUME = ("task", "env_id", "algo", "seed", "n_envs", "env_kwargs", "hyperparams")
_ZOO_ONLY = (
    "env_wrapper",
    "vec_env_wrapper",
    "callback",
    "noise_type",
    "noise_std",
    "monitor_kwargs",
    "replay_buffer_class",
    "replay_buffer_kwargs",
)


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


def _check_stacking(frame_stack: int, normalize: Any, algo: str) -> None:
    """Frame stacking with VecNormalize breaks SB3's off-policy algorithms: refused."""
    if frame_stack > 1 and normalize is not False and ALGO_TABLE[algo].off_policy:
        raise ValueError(
            f"frame_stack {frame_stack} with normalize is not supported for "
            f"{ALGO_TABLE[algo].label}: stable-baselines3's off-policy algorithms store the "
            "VecNormalize's un-normalised (unstacked) observations in the replay buffer, "
            "which VecFrameStack outside VecNormalize (rl_zoo3's order) breaks "
            "(stable-baselines3 issue #693; rl_zoo3 fails the same way); drop normalize "
            "or frame_stack, or use PPO"
        )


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
        "frame_stack": check_frame_stack(hp.pop("frame_stack", 1)),
    }
    norm = hp.pop("normalize", False)
    if isinstance(norm, str):
        norm = parse_kwargs(norm, "normalize")
    if norm is True:
        norm = {}
    if norm is not False and not isinstance(norm, dict):
        raise ValueError(f"normalize must be a bool, a dict or a dict string, got {norm!r}")
    if isinstance(norm, dict) and "gamma" in hp:
        norm = {**norm, "gamma": hp["gamma"]}  # as rl_zoo3 does
    out["normalize"] = norm
    _check_stacking(out["frame_stack"], norm, algo)
    if isinstance(hp.get("policy_kwargs"), str):
        hp["policy_kwargs"] = parse_kwargs(hp["policy_kwargs"], "policy_kwargs")
    for key in ("learning_rate", "clip_range"):
        if key in hp:
            hp[key] = _schedule(hp[key], key)
    if isinstance(hp.get("train_freq"), list):
        hp["train_freq"] = tuple(hp["train_freq"])
    out["model_kwargs"] = hp
    return out


def _versions(algo_name: str = "ppo") -> dict[str, str]:
    from importlib.metadata import version

    import gymnasium
    import numpy
    import stable_baselines3
    import torch

    import owmr_gym

    out = {
        "owmr_gym": owmr_gym.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": numpy.__version__,
        "python": platform.python_version(),
    }
    package = ALGO_TABLE[algo_name].package
    if package != "stable-baselines3":  # e.g. sb3-contrib for TQC
        out[package.replace("-", "_")] = version(package)
    return out


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, bool | int | float | str) or v is None:
        return v
    return repr(v)


def make_config(
    task: str,
    algo: str = "ppo",
    action_mode: str | None = None,
    timesteps: int | None = None,
    seed: int = 0,
    *,
    env_id: str | None = None,
    hyperparams: str | Path | None = None,
    env_kwargs: dict[str, Any] | None = None,
    n_envs: int | None = None,
    eval_freq: int | None = None,
    eval_episodes: int = 10,
    checkpoint_freq: int | None = None,
    frame_stack: int | None = None,
) -> dict[str, Any]:
    """Every option of a run resolved into one JSON-ready dict (what ``config.json`` holds).

    env_id: default the task's latest version (:data:`agents.policies.ENV_IDS`); the
    hyperparameter file must have an entry for it. action_mode overrides the YAML's
    ``env_kwargs['action_mode']``; timesteps its ``n_timesteps``; env_kwargs
    (``gym.make`` arguments, plus ``max_episode_steps``) are merged over the YAML's;
    frame_stack (int >= 1) overrides the YAML's ``frame_stack`` (default 1: none).
    eval_freq / checkpoint_freq are in total env steps (default: a tenth / a quarter of
    the budget, for PPO at least one rollout of n_steps x n_envs). Checks everything,
    including the env keywords (by making the env once), and writes nothing.
    """
    from .evaluate import check_env_id, make_env

    check_task(task)
    spec = algo_spec(algo)  # ValueError listing the algorithms
    algo_class(algo)  # its package is installed (MissingAlgorithm names the rl extra)
    if action_mode is not None and action_mode not in ACTION_MODES:
        raise ValueError(f"unknown action mode {action_mode!r}; allowed: {', '.join(ACTION_MODES)}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    eid = check_env_id(task, env_id)
    raw = load_hyperparams(algo, eid, hyperparams)
    cfg = _translate(raw, algo)
    ekw = {**cfg["env_kwargs"], **(env_kwargs or {})}
    if action_mode is not None:
        ekw["action_mode"] = action_mode
    ekw.setdefault("action_mode", "torque")
    if ekw["action_mode"] != "residual":  # the YAML's residual settings do not apply
        for k in RESIDUAL_ONLY:
            if k not in (env_kwargs or {}):
                ekw.pop(k, None)
    if timesteps is not None:
        if isinstance(timesteps, bool) or not isinstance(timesteps, int) or timesteps < 1:
            raise ValueError(f"timesteps must be a positive integer, got {timesteps!r}")
        cfg["n_timesteps"] = timesteps
    if n_envs is not None:
        cfg["n_envs"] = _positive_int(n_envs, "n_envs")
    if frame_stack is not None:
        cfg["frame_stack"] = check_frame_stack(frame_stack)
        _check_stacking(cfg["frame_stack"], cfg["normalize"], algo)
    total = cfg["n_timesteps"]
    # PPO learns once per rollout (n_steps x n_envs env steps): by default, evaluate and
    # checkpoint no more often than that (earlier ones would all score the initial policy)
    # (ARS: one iteration, an episode on every env)
    probe = make_env(task, ekw, eid)  # the env keywords, checked before anything is written
    episode = probe.spec.max_episode_steps if probe.spec is not None else None
    probe.close()
    if spec.search:
        hp_steps = episode or 1
    else:
        hp_steps = 1 if spec.off_policy else raw.get("n_steps", 2048)
    rollout = _positive_int(hp_steps, "n_steps") * cfg["n_envs"]
    if total < rollout and not spec.off_policy and not spec.search:  # whole rollouts first
        import warnings

        warnings.warn(
            f"timesteps {total} is less than one PPO rollout (n_steps x n_envs = "
            f"{rollout}): stable-baselines3 trains {rollout} steps",
            UserWarning,
            stacklevel=2,
        )

    def default(x: int) -> int:  # a search's default periods: whole iterations (agents.ars)
        return -(-x // rollout) * rollout if spec.search else x

    ef = (
        _positive_int(eval_freq, "eval_freq")
        if eval_freq is not None
        else default(max(total // 10, rollout))
    )
    cf = (
        _positive_int(checkpoint_freq, "checkpoint_freq")
        if checkpoint_freq is not None
        else default(max(total // 4, rollout))
    )
    return {
        "format": CONFIG_FORMAT,
        "task": task,
        "env_id": eid,
        "algo": algo,
        "seed": seed,
        "timesteps": total,
        "n_envs": cfg["n_envs"],
        "env_kwargs": _jsonable(ekw),
        "normalize": _jsonable(cfg["normalize"]),
        "frame_stack": cfg["frame_stack"],
        "eval_freq": ef,
        "eval_episodes": _positive_int(eval_episodes, "eval_episodes"),
        "eval_protocol": "fixed",  # the same validation episodes at every evaluation
        "checkpoint_freq": cf,
        "hyperparams": _jsonable(raw),
        "hyperparams_file": str(hyperparams) if hyperparams else f"agents/hyperparams/{algo}.yml",
    }


def _check_config(config: Any) -> dict[str, Any]:
    if not isinstance(config, dict) or config.get("format") != CONFIG_FORMAT:
        raise ValueError(
            f"not a run configuration of this version (format {CONFIG_FORMAT!r}); "
            "build one with agents.train.make_config"
        )
    missing = [k for k in (*SAME_ON_RESUME, "timesteps", "normalize") if k not in config]
    if missing:
        raise ValueError(f"run configuration lacks {', '.join(missing)}")
    algo_spec(config["algo"])
    _check_stacking(frame_stack_of(config), config["normalize"], config["algo"])  # valid too
    return config


def _latest_checkpoint(out: Path, config: dict[str, Any]):
    """The newest checkpoint with everything a resume needs, or a ValueError."""
    for ck in reversed(checkpoints(out)):
        need = [ck.model, ck.config]
        if config["normalize"] is not False:
            need.append(ck.stats)
        off_policy = ALGO_TABLE[config["algo"]].off_policy
        if off_policy:
            need.append(ck.replay)
        if all(f.is_file() for f in need):
            return ck
    raise ValueError(
        f"cannot resume {out}: no complete checkpoint (model, statistics and config"
        f"{', replay buffer' if ALGO_TABLE[config['algo']].off_policy else ''}) in "
        f"{out / 'checkpoints'}"
    )


def train_run(
    config: dict[str, Any] | None,
    out: str | Path,
    *,
    resume: bool = False,
    overwrite: bool = False,
    timesteps: int | None = None,
    progress_bar: bool = True,
    tensorboard: bool = True,
    verbose: int = 0,
    handle_sigint: bool = True,
    log: Any = print,
    callbacks: list[Any] | None = None,
) -> TrainResult:
    """Train from ``config`` (:func:`make_config`) into the run directory ``out``.

    ``config.json`` is written before training starts, so an interrupted run can
    always be scored and resumed. resume: continue the run in ``out`` from its
    latest checkpoint (``config`` None, or equal to the stored one in
    :data:`SAME_ON_RESUME`); timesteps: a new total budget (resume only, >= the steps
    done). overwrite: replace an existing run (else an existing, non-empty ``out``
    is refused). handle_sigint: catch Ctrl-C (main thread only) and checkpoint.
    log: where the one-line interrupt notice goes (default print). callbacks: extra
    SB3 callbacks (e.g. a sweep's reporter), run after the run's own.
    ``out`` is checked for writability before any work. Returns a :class:`TrainResult`.
    """
    out = prepare_out(out, resume=resume, overwrite=overwrite)
    say = log or (lambda s: None)
    if resume:
        try:
            stored = _check_config(json.loads((out / CONFIG_FILE).read_text()))
        except (ValueError, UnicodeDecodeError) as exc:
            raise ValueError(f"cannot resume {out}: {out / CONFIG_FILE}: {exc}") from None
        if config is not None:
            diff = [k for k in SAME_ON_RESUME if config.get(k) != stored.get(k)]
            if frame_stack_of(config) != frame_stack_of(stored):
                diff.append("frame_stack")
            if diff:
                raise ValueError(
                    f"cannot resume {out} with another configuration ({', '.join(diff)} differ)"
                )
        config = dict(stored)
        ck = _latest_checkpoint(out, config)
        if timesteps is not None:
            timesteps = _positive_int(timesteps, "timesteps")
            if timesteps < ck.steps:
                raise ValueError(f"--timesteps {timesteps} is below the {ck.steps} steps done")
            config["timesteps"] = timesteps
        if ck.steps >= config["timesteps"]:
            raise ValueError(
                f"run {out} has done its {config['timesteps']} steps (checkpoint at {ck.steps}); "
                "pass a larger --timesteps to continue it"
            )
        config["resumed_at"] = [*config.get("resumed_at", []), ck.steps]
    else:
        if timesteps is not None:
            raise ValueError("timesteps= is for resume; set the budget in make_config")
        config = dict(_check_config(config))
        ck = None
    algo_class(config["algo"])  # its package is installed, before anything is written
    config["status"] = "running"
    config["frame_stack"] = frame_stack_of(config)  # recorded in every config it writes
    if resume:
        config["versions_at_resume"] = _versions(config["algo"])
    else:
        config["versions"] = _versions(config["algo"])
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / CONFIG_FILE, config)
    with Interrupt(handle_sigint) as stop:
        hp = _translate(config["hyperparams"], config["algo"]) if ck is None else None
        return learn(
            config, out, ck, hp, stop, progress_bar, tensorboard, verbose, say, callbacks or []
        )


def train(
    task: str,
    algo: str = "ppo",
    action_mode: str | None = None,
    timesteps: int | None = None,
    seed: int = 0,
    out: str | Path | None = None,
    *,
    env_id: str | None = None,
    hyperparams: str | Path | None = None,
    env_kwargs: dict[str, Any] | None = None,
    n_envs: int | None = None,
    eval_freq: int | None = None,
    eval_episodes: int = 10,
    checkpoint_freq: int | None = None,
    frame_stack: int | None = None,
    overwrite: bool = False,
    progress_bar: bool = True,
    tensorboard: bool = True,
    verbose: int = 0,
    handle_sigint: bool = True,
) -> TrainResult:
    """:func:`make_config` then :func:`train_run` (out default ``runs/TASK_ALGO_MODE_sSEED``)."""
    if out is not None:
        check_out(out, overwrite=overwrite)  # before any work
    config = make_config(
        task,
        algo,
        action_mode,
        timesteps,
        seed,
        env_id=env_id,
        hyperparams=hyperparams,
        env_kwargs=env_kwargs,
        n_envs=n_envs,
        eval_freq=eval_freq,
        eval_episodes=eval_episodes,
        checkpoint_freq=checkpoint_freq,
        frame_stack=frame_stack,
    )
    mode = config["env_kwargs"]["action_mode"]
    out = Path(out) if out is not None else Path("runs") / f"{task}_{algo}_{mode}_s{seed}"
    return train_run(
        config,
        out,
        overwrite=overwrite,
        progress_bar=progress_bar,
        tensorboard=tensorboard,
        verbose=verbose,
        handle_sigint=handle_sigint,
    )
