"""``owmr bench`` rows of the applications: PPO training frames per second (on our env,
on Pendulum-v1 and on a null env with our spaces) and the wall time of ``owmr reproduce``."""

from __future__ import annotations

import functools
import statistics
import subprocess
import sys
import tempfile
import time
from typing import NamedTuple

import numpy as np

from .envs import ENV_ID, subprocess_env
from .timing import Row, paired_median

__all__ = ["ppo_fps", "ppo_rows", "reproduce_rows"]


class _TimedStep:
    """gym.Wrapper factory: the wrapped envs add their wall time in env.step to ``total``
    (one counter per vector env)."""

    def __init__(self) -> None:
        self.total = 0.0

    def wrap(self, env):
        import gymnasium as gym

        counter = self

        class Timed(gym.Wrapper):
            def step(self, action):
                t0 = time.perf_counter()
                out = self.env.step(action)
                counter.total += time.perf_counter() - t0
                return out

        return Timed(env)


NULL_ENV_ID = "owmr_bench/NullEnv-v0"


def register_null_env() -> str:
    """A do-nothing env with our env's spaces (19-d float32 observation, 6-d action,
    empty info): the PPO fps an env with these spaces could reach at best."""
    import gymnasium as gym

    if NULL_ENV_ID not in gym.registry:
        gym.register(NULL_ENV_ID, entry_point=_NullEnv, max_episode_steps=1000)
    return NULL_ENV_ID


@functools.cache
def _null_env_class():
    import gymnasium as gym
    from gymnasium import spaces

    class NullEnv(gym.Env):
        def __init__(self, obs_dim: int = 19, act_dim: int = 6) -> None:
            self.observation_space = spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
            self.action_space = spaces.Box(-1.0, 1.0, (act_dim,), np.float32)
            self._obs = np.zeros(obs_dim, np.float32)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return self._obs.copy(), {}

        def step(self, action):
            return self._obs.copy(), 0.0, False, False, {}

    return NullEnv


def _NullEnv(**kw):  # entry point: builds the class lazily (gymnasium imported)
    return _null_env_class()(**kw)


class PPORun(NamedTuple):
    """One timed PPO ``learn()``: frames per second of wall time, the fraction of the wall
    time spent in the env, and frames per second of the process's CPU time (torch and
    the env on one thread each, in turn: on a shared machine this leaves out the time
    the process was not running at all)."""

    fps: float
    env_share: float
    cpu_fps: float


class PPOTimer:
    """One PPO model on one vector env, trained in timed pieces: :meth:`run` continues
    ``learn()`` for some frames (``reset_num_timesteps=False``: the env is reset once, on
    the first piece) and adds up the wall time, the CPU time and the time in the env.
    So several timers can take turns, rollout by rollout, on a machine whose speed
    drifts (:func:`agents.bench.modes.mode_ppo_rows`).

    The project's PPO configuration (agents/hyperparams/ppo.yml: batch 256,
    10 epochs, 64x64 MLP; torch on one thread as agents/_torch.py) with
    ``n_steps`` per env and ``env_kwargs`` (the env's defaults if None).
    ``vec="dummy"``: SB3's make_vec_env (DummyVecEnv of ``n_envs`` single envs), the env
    time is the time in the single envs' ``env.step``; ``vec="owmr"``:
    ``owmr_gym.sb3.make_vec_env`` (one native vector env, ``info_keys=()`` as ``owmr
    train`` makes it), the env time is the time in the VecEnv's ``step_wait`` and
    ``reset`` (a timing VecEnvWrapper)."""

    def __init__(self, env_id: str, n_envs: int, n_steps: int,
                 env_kwargs: dict | None = None, vec: str = "dummy") -> None:  # fmt: skip
        import gymnasium as gym
        from stable_baselines3 import PPO
        from stable_baselines3.common.env_util import make_vec_env

        kw = dict(env_kwargs or {})
        if vec == "owmr":
            from owmr_gym import sb3

            self.venv = _TimedVecEnv.wrap(  # as owmr train builds it: no per-env info entries
                sb3.make_vec_env(env_id, n_envs=n_envs, seed=0, env_kwargs=kw,
                                 vec_env_kwargs={"info_keys": ()})
            )  # fmt: skip
            self._clock = self.venv  # its .total: the time in step_wait and reset
        elif vec == "dummy":
            self._clock = _TimedStep()  # .total: the time in the single envs' env.step
            self.venv = make_vec_env(
                lambda: self._clock.wrap(gym.make(env_id, **kw)), n_envs=n_envs, seed=0
            )
        else:
            raise ValueError(f"vec must be 'dummy' or 'owmr', got {vec!r}")
        self.model = PPO(
            "MlpPolicy", self.venv, n_steps=n_steps, batch_size=min(256, n_steps * n_envs),
            n_epochs=10, seed=0, device="cpu", verbose=0,
            policy_kwargs={"net_arch": {"pi": [64, 64], "vf": [64, 64]}},
        )  # fmt: skip
        self.frames = 0
        self.wall = self.cpu = 0.0
        self._first = True

    def run(self, frames: int) -> PPORun:
        """Train on for ``frames`` more env steps (whole rollouts); this piece's PPORun."""
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            e0, n0 = self._clock.total, self.model.num_timesteps
            t0, c0 = time.perf_counter(), time.process_time()
            self.model.learn(total_timesteps=frames, reset_num_timesteps=self._first)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        finally:
            torch.set_num_threads(threads)
        self._first = False
        n = self.model.num_timesteps - n0
        self.frames += n
        self.wall += wall
        self.cpu += cpu
        return PPORun(n / wall, (self._clock.total - e0) / wall, n / cpu)

    def close(self) -> None:
        self.venv.close()


def ppo_fps(
    env_id: str,
    n_envs: int,
    n_steps: int,
    total: int,
    env_kwargs: dict | None = None,
    vec: str = "dummy",
) -> PPORun:
    """One fresh PPO ``learn()`` of ``total`` frames (:class:`PPOTimer`): (frames per
    second, fraction of learn() in the env, frames per CPU second)."""
    timer = PPOTimer(env_id, n_envs, n_steps, env_kwargs, vec)
    try:
        return timer.run(total)
    finally:
        timer.close()


class _TimedVecEnv:
    """SB3 VecEnvWrapper factory that accumulates wall time in ``step_wait`` and ``reset``
    of the wrapped VecEnv (in ``.total``)."""

    @staticmethod
    def wrap(venv):
        from stable_baselines3.common.vec_env import VecEnvWrapper

        class TimedVecEnv(VecEnvWrapper):
            total = 0.0

            def reset(self):
                t0 = time.perf_counter()
                out = self.venv.reset()
                self.total += time.perf_counter() - t0
                return out

            def step_wait(self):
                t0 = time.perf_counter()
                out = self.venv.step_wait()
                self.total += time.perf_counter() - t0
                return out

        return TimedVecEnv(venv)


def ppo_rows(n_envs_list, n_steps: int, total: int, repeats: int = 2) -> list[Row]:
    """PPO fps on our env, on Pendulum-v1 and on a null env with our spaces, runs
    interleaved, medians of ``repeats``, after one short warm-up run of each (so that
    one-time costs, such as loading the numba kernels, count for none of them); the ratio
    is the median over repeats of a run's fps over the Pendulum-v1 run's of its repeat."""
    rows = []
    goal = ">= 0.9x Pendulum PPO fps; env.step < 10%"
    for ne in n_envs_list:
        cfg = f"n_envs={ne}, n_steps={n_steps}, {total} frames, median of {repeats}"
        try:
            import stable_baselines3  # noqa: F401
        except ImportError:
            rows.append(Row("PPO fps", cfg, goal=goal, note="n/a (stable-baselines3 missing)"))
            continue
        pend, ours, shares, null = [], [], [], []
        null_id = register_null_env()
        for env_id in ("Pendulum-v1", ENV_ID, null_id):  # warm-up: imports, torch, kernels
            ppo_fps(env_id, ne, 64, 64 * ne)
        for _ in range(repeats):  # interleaved, so load changes hit all alike
            pend.append(ppo_fps("Pendulum-v1", ne, n_steps, total)[0])
            run = ppo_fps(ENV_ID, ne, n_steps, total)
            ours.append(run.fps)
            shares.append(run.env_share)
            null.append(ppo_fps(null_id, ne, n_steps, total)[0])
        fp, fo = statistics.median(pend), statistics.median(ours)
        fn = statistics.median(null)
        share = statistics.median(shares)
        q, lo, hi = paired_median(ours, pend)  # each repeat against its own Pendulum-v1 run
        rows.append(
            Row(
                "PPO fps", cfg, fo, "frames/s", q, goal,
                note=f"Pendulum-v1 {fp:.0f} frames/s; env.step {100 * share:.1f}% of learn(); "
                f"ratio: median over repeats of ours / Pendulum-v1's in the same repeat "
                f"({lo:.3g}x-{hi:.3g}x)",
            )
        )  # fmt: skip
        rows.append(
            Row(
                "PPO fps, null env (same spaces)", cfg, fn, "frames/s",
                paired_median(null, pend)[0], "reference",
                note="a do-nothing env with a 19-d observation, 6-d action, empty info",
            )
        )  # fmt: skip
    return rows


def reproduce_rows(timeout: float = 900.0) -> list[Row]:
    """Wall time of one ``owmr reproduce`` (output to a temporary directory), with the
    default backend and with ``OWMR_BACKEND=numba`` (the compact plant's kernel too)."""
    goal = "< 30 s"
    rows = []
    for label, extra in [
        ("default backend", {}),
        ("OWMR_BACKEND=numba", {"OWMR_BACKEND": "numba"}),
    ]:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            proc = subprocess.run(
                [sys.executable, "-m", "agents.cli", "reproduce", "--out", tmp],
                capture_output=True, text=True, timeout=timeout,
                env={**subprocess_env(), **extra},
            )  # fmt: skip
            wall = time.perf_counter() - t0
        note = "" if proc.returncode == 0 else f"exit code {proc.returncode}"
        rows.append(Row("owmr reproduce", f"wall time, {label}", wall, "s", None, goal, note=note))
    return rows
