"""Native vector environment: N robots stepped by ONE batched call of the same plant code.

Made by ``gym.make_vec("owmr_gym/Regulation-v1", num_envs=N,
vectorization_mode="vector_entry_point")`` (or ``Tracking-v1``). It runs the
same :class:`~owmr_gym.envs.core.EnvCore` as the single env, with N rows, so
its trajectories equal those of N single envs seeded ``seed, seed + 1, ...``
(what :class:`gymnasium.vector.SyncVectorEnv` does with an int seed).

Autoreset: Gymnasium 1.x's default, ``AutoresetMode.NEXT_STEP`` (also the
default of ``SyncVectorEnv`` in gymnasium 1.4, and declared in
``metadata["autoreset_mode"]``). When robot i terminates or is truncated at
step t, step t returns its final observation and info as usual; at step t + 1
its action is ignored, it is reset (from its own RNG, no options), and that
step returns the reset observation and info with reward 0 and
terminated = truncated = False. Truncation is the time limit only
(``max_episode_steps``, as the ``TimeLimit`` wrapper of ``gym.make``).

Infos are batched like ``SyncVectorEnv``'s: every key holds an array with a
leading robot axis, plus a boolean mask ``"_key"`` (all True: every robot
reports every key on every step).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .base import build_infos
from .core import EnvCore, make_config

__all__ = ["OWMRVectorEnv", "make_regulation_vec", "make_tracking_vec"]


class OWMRVectorEnv(VectorEnv):
    """N OWMRs in one batched plant call; see the module docstring for the semantics.

    Args:
        task: ``"regulation"`` or ``"tracking"``
        num_envs: number of robots N
        max_episode_steps: time limit in control periods (None: no time limit)
        render_mode: ``"rgb_array"`` renders robot 0, or None
        **kwargs: the keyword arguments of the single env (same defaults, same checks)
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["rgb_array"],
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        task: str,
        num_envs: int = 1,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if max_episode_steps is not None and (
            isinstance(max_episode_steps, bool)
            or not isinstance(max_episode_steps, int | np.integer)
            or max_episode_steps < 1
        ):
            raise ValueError(
                f"max_episode_steps must be an integer >= 1 or None, got {max_episode_steps!r}"
            )
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unknown render_mode {render_mode!r}; allowed: None, 'rgb_array'")
        cfg = make_config(task, kwargs)
        self.cfg = cfg
        self.params = cfg.params
        self.dt = cfg.dt  #: control period [s]
        self.substeps = cfg.substeps  #: RK4 steps per period (dop853: first trial step dt/substeps)
        self.integrator = cfg.integrator  #: "dop853" (adaptive) or "rk4"
        self.num_envs = int(num_envs)
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": max(1, round(1.0 / cfg.dt))}
        self._core = EnvCore(cfg, self.num_envs)
        A = self._core.act_dim
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(A,), dtype=np.float32)
        self.single_observation_space = spaces.Box(
            self._core.obs_low, self._core.obs_high, dtype=self._core.obs_dtype
        )
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._rngs: list[np.random.Generator] = [seeding.np_random()[0] for _ in range(num_envs)]
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._masks: dict[str, np.ndarray] | None = None  # built on the first _infos call
        self._has_reset = False
        self._renderer = None
        self._path: list[tuple[float, float]] = []

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        N = self.num_envs
        core = self._core
        opts = core.check_options(options)  # before touching the RNGs or the state
        if seed is None:
            seeds: list[int | None] = [None] * N
        elif isinstance(seed, int | np.integer) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(N)]
        else:
            seeds = list(seed)
            if len(seeds) != N:
                raise ValueError(f"seed list must have num_envs = {N} entries, got {len(seeds)}")
        for i, sd in enumerate(seeds):
            if sd is not None or not self._has_reset:
                self._rngs[i] = seeding.np_random(sd)[0]
        rows = np.arange(N)
        core.reset_rows(rows, self._rngs, opts)
        self._autoreset[:] = False
        self._has_reset = True
        self._path = [(float(core.S[0, 0]), float(core.S[0, 1]))]
        out = core.reset_measure()
        return self._obs(out), self._infos(out)

    def step(
        self, actions: object
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self._has_reset:
            raise RuntimeError("call reset() before step()")
        core = self._core
        N = self.num_envs
        a = core.check_action(actions, (N, core.act_dim))  # before any state changes
        rs = self._autoreset
        if rs.any():  # NEXT_STEP autoreset of the robots whose episode ended last step
            reset_rows = np.flatnonzero(rs)
            live = np.flatnonzero(~rs)
            core.reset_rows(reset_rows, [self._rngs[i] for i in reset_rows], {})
            out_reset = core.reset_measure(reset_rows)  # rewards 0, not terminated
            if live.size:
                out = _merge(N, (reset_rows, out_reset), (live, core.step_rows(a[live], live)))
            else:
                out = out_reset
        else:
            out = core.step_rows(a)
        rew = out["res"][:, 10].copy()
        term = out["res"][:, 11] != 0.0
        if self.max_episode_steps is not None:
            trunc = core.steps >= self.max_episode_steps
        else:
            trunc = np.zeros(N, dtype=bool)
        trunc &= ~rs
        self._autoreset = term | trunc
        if self.render_mode is not None:
            if rs[0]:
                self._path = []
            self._path.append((float(core.S[0, 0]), float(core.S[0, 1])))
        return self._obs(out), rew, term, trunc, self._infos(out)

    def _obs(self, out: dict[str, np.ndarray]) -> np.ndarray:
        if out["obs"] is not None:
            return out["obs"]
        return out["full_obs"]

    def _infos(self, out: dict[str, np.ndarray]) -> dict[str, Any]:
        info = build_infos(self._core, out)
        if self._masks is None:  # every entry is set for every robot: one shared, read-only mask
            ones = np.ones(self.num_envs, dtype=bool)
            ones.flags.writeable = False
            self._masks = {f"_{k}": ones for k in info}
        return {**info, **self._masks}

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        from .rendering import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.params, self.dt, "rgb_array")
        core = self._core
        return self._renderer.draw(
            core.S[0], core.f_cs[0], core.refs[0], core.steps[0] * self.dt, self._path
        )

    def close_extras(self, **kwargs: Any) -> None:
        self._renderer = None


def make_regulation_vec(num_envs: int = 1, **kwargs: Any) -> OWMRVectorEnv:
    """Vector entry point of ``owmr_gym/Regulation-v1``."""
    return OWMRVectorEnv("regulation", num_envs, **kwargs)


def make_tracking_vec(num_envs: int = 1, **kwargs: Any) -> OWMRVectorEnv:
    """Vector entry point of ``owmr_gym/Tracking-v1``."""
    return OWMRVectorEnv("tracking", num_envs, **kwargs)


def _merge(N: int, *parts: tuple[np.ndarray, dict[str, Any]]) -> dict[str, Any]:
    """One step_rows-style dict for all N rows from dicts of disjoint row sets."""
    o0 = parts[0][1]
    out: dict[str, Any] = {"reason": None}
    for key in ("obs", "full_obs", "res", "action_clipped", "saturation_count"):
        if o0[key] is None:
            out[key] = None
            continue
        buf = np.empty((N, *o0[key].shape[1:]), dtype=o0[key].dtype)
        for rows, o in parts:
            buf[rows] = o[key]
        out[key] = buf
    if any(o["reason"] is not None for _, o in parts):
        out["reason"] = np.full(N, "", dtype=object)
        for rows, o in parts:
            if o["reason"] is not None:
                out["reason"][rows] = o["reason"]
    return out
