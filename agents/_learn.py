"""The stable-baselines3 training loop behind :func:`agents.train.train_run`.

Builds the envs (VecNormalize-wrapped; VecFrameStack outside it with ``frame_stack``), a
new model or one continued from a checkpoint (statistics and, off-policy (SAC, TQC), the
replay buffer restored), and the callbacks that write the run directory of
:mod:`agents.runs`: periodic checkpoints aligned to multiples of ``checkpoint_freq`` env
steps (also across resumes), the best model of the periodic evaluation with its own
statistics and config, and a stop at the next env step once SIGINT arrived
(:class:`Interrupt`).
"""

from __future__ import annotations

import json
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .policies import gym_make
from .runs import (
    BEST_DIR,
    CONFIG_FILE,
    EVAL_FILE,
    MODEL_FILE,
    TB_DIR,
    Checkpoint,
    checkpoint,
    checkpoints,
)
from .vecnorm import STATS_FILE, load_stats, save_stats

__all__ = [
    "EVAL_PROTOCOLS",
    "EVAL_SEED_OFFSET",
    "RESUME_SEED_STRIDE",
    "TrainResult",
    "Interrupt",
    "eval_seeds",
    "learn",
]

EVAL_SEED_OFFSET = 10**6
RESUME_SEED_STRIDE = 100_000  #: the k-th resume seeds its envs with seed + k * this
#: How the periodic evaluation picks its episodes (``config["eval_protocol"]``):
#: ``"fixed"`` (the default of new runs): every evaluation plays the same validation
#: episodes, episode i from ``reset(seed=EVAL_SEED_OFFSET + i)``, the same for every
#: training seed and resume (a paired learning curve; model selection on validation
#: seeds, disjoint from the benchmark's 0..49 and the tuning seeds 10000.. / 20000..);
#: one native vector env of ``eval_episodes`` robots plays them side by side.
#: ``"stream"`` (runs written before it; a config without the key): one env seeded
#: EVAL_SEED_OFFSET + seed (+ RESUME_SEED_STRIDE per resume) whose episodes run on,
#: so each evaluation sees new episodes (:func:`agents.evaluate.evaluate_stream`).
EVAL_PROTOCOLS = ("fixed", "stream")


def eval_seeds(config: dict[str, Any]) -> list[int]:
    """The reset seeds of the episodes every evaluation of a ``"fixed"`` run plays."""
    return [EVAL_SEED_OFFSET + i for i in range(int(config["eval_episodes"]))]


@dataclass(frozen=True)
class TrainResult:
    """Where the run went: ``out`` directory, final ``model`` path (the latest
    checkpoint if ``interrupted``), its ``config`` dict."""

    out: Path
    model: Path
    config: dict[str, Any]
    interrupted: bool = False


def write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(path)


class Interrupt:
    """SIGINT -> a flag the training loop polls; a second SIGINT raises KeyboardInterrupt."""

    def __init__(self, enabled: bool) -> None:
        self.requested = False
        self._old: Any = None
        self._on = enabled and threading.current_thread() is threading.main_thread()

    def _handler(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __enter__(self) -> Interrupt:
        if self._on:
            self._old = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._on:
            signal.signal(signal.SIGINT, self._old)


def save_replay(model: Any, path: Path) -> None:
    """The filled part of an off-policy model's replay buffer as .npz (no pickle)."""
    import numpy as np

    rb = model.replay_buffer
    n = rb.buffer_size if rb.full else rb.pos
    arrays = {
        k: getattr(rb, k)[:n]
        for k in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
        if getattr(rb, k, None) is not None
    }
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, pos=rb.pos, full=rb.full, **arrays)
    tmp.replace(path)


def load_replay(model: Any, path: Path) -> None:
    import numpy as np

    rb = model.replay_buffer
    with np.load(path, allow_pickle=False) as z:
        for k in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
            if k in z.files and getattr(rb, k, None) is not None:
                a = z[k]
                if a.shape[1:] != getattr(rb, k).shape[1:] or len(a) > rb.buffer_size:
                    raise ValueError(f"replay buffer {path}: {k} has shape {a.shape}")
                getattr(rb, k)[: len(a)] = a
        rb.pos, rb.full = int(z["pos"]), bool(z["full"])


def _fixed_episodes(venv: Any, seed: int) -> Any:
    """``venv`` re-seeded (seed + i for env i) at every reset: each evaluation replays the
    same episodes (EvalCallback's ``evaluate_policy`` resets once per evaluation and
    plays the first episode of each env when n_envs = n_eval_episodes)."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class FixedEpisodes(VecEnvWrapper):
        def reset(self) -> Any:
            self.venv.seed(seed)
            return self.venv.reset()

        def step_wait(self) -> Any:
            return self.venv.step_wait()

    return FixedEpisodes(venv)


def make_vec_envs(config: dict[str, Any], env_seed: int) -> tuple[Any, Any]:
    """The training VecEnv (``n_envs`` copies of ``config["env_id"]``, seeded env_seed + i)
    and the evaluation VecEnv, each wrapped in VecNormalize when the config normalises
    (evaluation: frozen, no reward scaling). The one place that builds the envs of a run.

    Evaluation env by ``config["eval_protocol"]`` (:data:`EVAL_PROTOCOLS`): ``"fixed"``,
    ``eval_episodes`` envs replaying the episodes of :func:`eval_seeds` at every
    evaluation; ``"stream"`` (older runs), one env seeded EVAL_SEED_OFFSET + env_seed.

    ``config["vec_env"]``: ``"native"`` (default: one native vector env per VecEnv,
    :mod:`owmr_gym.sb3`) or ``"dummy"`` (SB3's DummyVecEnv of single envs); both give the
    same trajectories, rewards and infos for the same seeds, hence the same model.

    ``config["frame_stack"]`` K > 1 (:func:`agents.modelfile.frame_stack_of`; 1, the
    default, wraps nothing): both VecEnvs in SB3's ``VecFrameStack(venv, K)`` outside
    VecNormalize, as rl_zoo3's ``ExperimentManager.create_envs`` does (normalise each
    observation, then stack the normalised ones); the policy sees the last K normalised
    observations concatenated, the oldest first, zeros before an episode's first."""
    import warnings

    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack, VecNormalize

    from .modelfile import frame_stack_of

    n_stack = frame_stack_of(config)

    kind = config.get("vec_env", "native")
    if kind not in ("native", "dummy"):
        raise ValueError(f"vec_env must be 'native' or 'dummy', got {kind!r}")
    protocol = config.get("eval_protocol", "stream")
    if protocol not in EVAL_PROTOCOLS:
        raise ValueError(f"eval_protocol must be one of {EVAL_PROTOCOLS}, got {protocol!r}")
    fixed = protocol == "fixed"
    n_eval = int(config["eval_episodes"]) if fixed else 1
    eval_seed = EVAL_SEED_OFFSET if fixed else EVAL_SEED_OFFSET + env_seed
    mk = dict(config["env_kwargs"])
    mes = mk.pop("max_episode_steps", None)
    kw = {**({"max_episode_steps": mes} if mes else {}), **mk}
    if kind == "native":
        from owmr_gym.sb3 import make_vec_env as native

        with warnings.catch_warnings():  # v0 on purpose, as gym_make
            warnings.filterwarnings("ignore", ".*is out of date", DeprecationWarning)
            ekw = {"render_mode": None, **kw}
            lean = {"info_keys": ()}  # nothing in training reads the env's info entries
            venv = native(config["env_id"], config["n_envs"], env_seed, env_kwargs=ekw,
                          vec_env_kwargs=lean)  # fmt: skip
            eval_env = native(config["env_id"], n_eval, eval_seed, env_kwargs=ekw,
                              vec_env_kwargs=lean)  # fmt: skip
    else:

        def make_one(**_: Any):
            return gym_make(config["env_id"], **kw)

        venv = make_vec_env(
            make_one, n_envs=config["n_envs"], seed=env_seed, vec_env_cls=DummyVecEnv
        )
        eval_env = make_vec_env(make_one, n_envs=n_eval, seed=eval_seed, vec_env_cls=DummyVecEnv)
    if fixed:
        eval_env = _fixed_episodes(eval_env, eval_seed)
    norm = config["normalize"]
    if norm is not False:
        venv = VecNormalize(venv, **norm)
        eval_norm = {k: v for k, v in norm.items() if k != "norm_reward"}
        eval_env = VecNormalize(eval_env, training=False, norm_reward=False, **eval_norm)
    if n_stack > 1:
        venv = VecFrameStack(venv, n_stack)
        eval_env = VecFrameStack(eval_env, n_stack)
    return venv, eval_env


def learn(
    config: dict[str, Any],
    out: Path,
    ck: Checkpoint | None,
    hp: dict[str, Any] | None,
    stop: Interrupt,
    progress_bar: bool,
    tensorboard: bool,
    verbose: int,
    say: Callable[[str], None],
    extra: list[Any],
) -> TrainResult:
    """Train (``ck`` None: a new model from the translated hyperparameters ``hp``) or
    continue from checkpoint ``ck``, writing checkpoints, the best model and, at the
    end, the final model into ``out``; ``stop`` is polled every env step."""
    from ._torch import setup_torch
    from .algos import ALGOS, algo_class

    setup_torch()
    import numpy as np
    import torch
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback
    from stable_baselines3.common.utils import set_random_seed

    config["torch_threads"] = torch.get_num_threads()
    algo, task, seed, ne = config["algo"], config["task"], config["seed"], config["n_envs"]
    k = len(config.get("resumed_at", []))
    env_seed = seed + RESUME_SEED_STRIDE * k
    set_random_seed(env_seed)
    venv, eval_env = make_vec_envs(config, env_seed)
    norm = config["normalize"]
    cls = algo_class(algo)
    off_policy = ALGOS[algo].off_policy
    tb = str(out / TB_DIR) if tensorboard else None
    if ck is None:
        model = cls(
            hp["policy"],
            venv,
            seed=seed,
            device="cpu",
            verbose=verbose,
            tensorboard_log=tb,
            **hp["model_kwargs"],
        )
    else:
        model = cls.load(ck.model, env=venv, device="cpu", tensorboard_log=tb, verbose=verbose)
        model.set_random_seed(env_seed)
        if norm is not False:  # the VecNormalize inside a VecFrameStack
            load_stats(ck.stats).apply_to(model.get_vec_normalize_env())
        if off_policy:
            load_replay(model, ck.replay)

    def save_checkpoint(n: int) -> Any:
        c = checkpoint(out, n)
        c.model.parent.mkdir(parents=True, exist_ok=True)
        vn = model.get_vec_normalize_env()
        if vn is not None:
            save_stats(vn, c.stats)
        write_json(c.config, {**config, "num_timesteps": n})
        if off_policy:
            save_replay(model, c.replay)
            for old in checkpoints(out):  # keep only the newest replay buffer
                if old.steps != n and old.replay.is_file():
                    old.replay.unlink()
        tmp = c.model.with_name(c.model.name + ".tmp")
        model.save(tmp)
        tmp.replace(c.model)  # the model appears last: its presence marks a complete checkpoint
        return c

    class Checkpoints(BaseCallback):
        """A checkpoint every ``checkpoint_freq`` env steps (aligned across resumes);
        stops training on a pending SIGINT."""

        def _on_training_start(self) -> None:
            cf = config["checkpoint_freq"]
            self.next = (self.model.num_timesteps // cf + 1) * cf

        def _on_step(self) -> bool:
            if self.model.num_timesteps >= self.next:
                save_checkpoint(self.model.num_timesteps)
                cf = config["checkpoint_freq"]
                self.next = (self.model.num_timesteps // cf + 1) * cf
            return not stop.requested

    class SaveBest(BaseCallback):
        """The new best model as best/model.zip with its own statistics and config."""

        def _on_step(self) -> bool:
            d = out / BEST_DIR
            (d / "best_model.zip").replace(d / MODEL_FILE)
            vn = self.model.get_vec_normalize_env()
            if vn is not None:
                save_stats(vn, d / STATS_FILE)
            n = int(self.model.num_timesteps)
            write_json(d / CONFIG_FILE, {**config, "num_timesteps": n, "selected_at_timestep": n})
            return True

    ev = EvalCallback(
        eval_env,
        n_eval_episodes=config["eval_episodes"],
        eval_freq=max(config["eval_freq"] // ne, 1),
        best_model_save_path=str(out / BEST_DIR),
        log_path=str(out),
        deterministic=True,
        callback_on_new_best=SaveBest(),
        verbose=verbose,
    )
    if ck is not None and (out / EVAL_FILE).is_file():  # continue the evaluation history
        with np.load(out / EVAL_FILE, allow_pickle=False) as z:
            keep = z["timesteps"] <= ck.steps
            ev.evaluations_timesteps = [int(t) for t in z["timesteps"][keep]]
            ev.evaluations_results = [list(r) for r in z["results"][keep]]
            ev.evaluations_length = [list(r) for r in z["ep_lengths"][keep]]
        if ev.evaluations_results:
            ev.best_mean_reward = float(max(np.mean(r) for r in ev.evaluations_results))
    if progress_bar:  # SB3's bar is tqdm.rich, which warns that it is experimental
        import warnings

        from tqdm import TqdmExperimentalWarning

        warnings.filterwarnings("ignore", category=TqdmExperimentalWarning)
    t0 = time.time()
    done0 = int(model.num_timesteps)
    try:
        model.learn(
            total_timesteps=config["timesteps"] - done0,
            callback=CallbackList([ev, Checkpoints(), *extra]),
            progress_bar=progress_bar,
            tb_log_name=f"{algo}_{task}",
            reset_num_timesteps=ck is None,
        )
        n = int(model.num_timesteps)
        interrupted = stop.requested and n < config["timesteps"]
        last = checkpoints(out)
        c = last[-1] if last and last[-1].steps == n else save_checkpoint(n)
    finally:
        venv.close()
        eval_env.close()
    wall = time.time() - t0
    config["wall_time_s"] = round(config.get("wall_time_s", 0.0) + wall, 1)
    config["fps"] = round((n - done0) / max(wall, 1e-9), 1)
    config["num_timesteps"] = n
    if interrupted:
        config["status"] = "interrupted"
        write_json(out / CONFIG_FILE, config)
        say(
            f"interrupted at {n} of {config['timesteps']} steps: checkpoint {c.model}; "
            f"resume with: owmr train --resume {out}"
        )
        return TrainResult(out=out, model=c.model, config=config, interrupted=True)
    model.save(str(out / MODEL_FILE))
    vn = model.get_vec_normalize_env()
    if vn is not None:
        save_stats(vn, out / STATS_FILE)
    config["status"] = "finished"
    write_json(out / CONFIG_FILE, config)
    return TrainResult(out=out, model=out / MODEL_FILE, config=config)
