"""Native vector environment: N robots stepped by ONE batched call of the same plant code.

Made by ``gym.make_vec("owmr_gym/Regulation-v1", num_envs=N,
vectorization_mode="vector_entry_point")`` (or ``Tracking-v1``). It runs the
same :class:`~owmr_gym.envs.core.EnvCore` as the single env, with N rows, so
its trajectories equal those of N single envs seeded ``seed, seed + 1, ...``
(what :class:`gymnasium.vector.SyncVectorEnv` does with an int seed).

Autoreset (``autoreset_mode=``, declared in ``metadata["autoreset_mode"]``), the
two common modes of Gymnasium 1.x's ``SyncVectorEnv``, with the same results:

- ``AutoresetMode.NEXT_STEP`` (the default, as ``SyncVectorEnv``'s): when robot i
  terminates or is truncated at step t, step t returns its final observation and
  info as usual; at step t + 1 its action is ignored, it is reset (from its own RNG,
  no options), and that step returns the reset observation and info with reward 0
  and terminated = truncated = False.
- ``AutoresetMode.SAME_STEP``: robot i is reset within step t, which returns the
  step's reward, terminated and truncated, the reset observation and info, and the
  final observation and info in ``info["final_obs"]`` (an object array, None for
  the other robots) and ``info["final_info"]`` (batched, masked to the ended robots).

Truncation is the time limit only (``max_episode_steps``, as the ``TimeLimit``
wrapper of ``gym.make``). Infos are batched like ``SyncVectorEnv``'s: every key
holds an array with a leading robot axis, plus a boolean mask ``"_key"`` (all True:
every robot reports every key on every step). ``render()`` returns a tuple of N
frames. Stepping before ``reset`` (or after a rejected ``reset``) raises
``gymnasium.error.ResetNeeded``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .core import EnvCore, make_config
from .info import build_info, freeze, info_index
from .reset import check_seeds
from .signature import vector_signature

__all__ = ["OWMRVectorEnv", "make_regulation_vec", "make_tracking_vec"]

_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))


class OWMRVectorEnv(VectorEnv):
    """N OWMRs in one batched plant call; see the module docstring for the semantics.

    Args:
        task: ``"regulation"`` or ``"tracking"``
        num_envs: number of robots N
        max_episode_steps: time limit in control periods (None: no time limit)
        render_mode: ``"rgb_array"`` (``render()`` gives N frames) or None
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` (default) or ``SAME_STEP`` (or their
            string values); see the module docstring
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
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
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
        mode = _check_autoreset_mode(autoreset_mode)
        cfg = make_config(task, kwargs)
        self.cfg = cfg
        self.params = cfg.params
        self.dt = cfg.dt  #: control period [s]
        self.substeps = cfg.substeps  #: RK4 steps per period (dop853: first trial step dt/substeps)
        self.integrator = cfg.integrator  #: "dop853" (adaptive) or "rk4"
        self.num_envs = int(num_envs)
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.render_mode = render_mode
        self.autoreset_mode = mode
        self.metadata = {
            **type(self).metadata,
            "render_fps": max(1, round(1.0 / cfg.dt)),
            "autoreset_mode": mode,
        }
        self._core = EnvCore(cfg, self.num_envs)
        self._ix = info_index(self._core.lay.fo, batch=True)
        A = self._core.act_dim
        self._act_shape = (self.num_envs, A)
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
        self._renderers: list | None = None
        #: the rendered paths (render_mode set), kept cheap per step: the robots' (x, y)
        #: (N, 2) after each step since ``_base`` (the step index of ``_xy[0]``), and the
        #: index where each robot's path starts (:meth:`_track`, :meth:`_path`)
        self._xy: list[np.ndarray] = []
        self._base = 0
        self._start = np.zeros(self.num_envs, dtype=np.int64)

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        N = self.num_envs
        core = self._core
        try:  # every argument checked before any RNG or row changes
            opts = core.check_options(options)
            seeds = check_seeds(seed, N)
        except ValueError:
            self._has_reset = False  # a rejected reset leaves the env needing one
            raise
        for i, sd in enumerate(seeds):
            if sd is not None:
                self._rngs[i] = seeding.np_random(sd)[0]
        rows = np.arange(N)
        self._has_reset = False  # until the rows are reset (a start state may not evaluate)
        core.reset_rows(rows, self._rngs, opts)
        self._autoreset[:] = False
        self._has_reset = True
        out = core.reset_measure()
        self._track(np.ones(N, dtype=bool))
        return self._obs(out), self._infos(out)

    def step(
        self, actions: object, *, infos: bool = True
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Gymnasium's ``VectorEnv.step``. ``infos=False`` (not part of Gymnasium's API:
        for a caller that reads no info entry, such as :class:`owmr_gym.sb3.OWMRVecEnv`
        with ``info_keys=()``) skips building the info dict: it is empty, except in
        SAME_STEP mode when a robot's episode ended, where it holds ``final_obs`` and
        ``_final_obs`` as with ``infos=True``; everything else is the same."""
        if not self._has_reset:
            raise gym.error.ResetNeeded("call reset() before step()")
        if self.autoreset_mode is AutoresetMode.SAME_STEP:
            return self._step_same(actions, infos)
        core = self._core
        N = self.num_envs
        a = core.check_action(actions, (N, core.act_dim))  # before any state changes
        a = np.ascontiguousarray(a)  # the kernels' one layout (no copy if it is already)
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
        term = out["res"][:, 11].astype(bool)  # the termination code != 0
        trunc = self._truncated()
        trunc &= ~rs
        self._autoreset = term | trunc
        self._track(rs)
        return self._obs(out), rew, term, trunc, (self._infos(out) if infos else {})

    def _step_same(
        self, actions: object, infos: bool = True
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """SAME_STEP: step every robot, then reset the ended ones within this step
        (``infos``: as :meth:`step`'s)."""
        core, N = self._core, self.num_envs
        out = None
        a = self._kernel_actions(actions)
        if a is not None:  # the fused kernel checks finiteness itself (None: a bad row)
            out = core._step_fused(a)
        if out is None:  # any other input, or the fused step failed (state untouched)
            a = core.check_action(actions, (N, core.act_dim))  # raises for a bad action
            out = core.step_rows(np.ascontiguousarray(a))  # (the kernels' one layout)
        rew = out["res"][:, 10].copy()
        term = out["res"][:, 11].astype(bool)  # the termination code != 0
        trunc = self._truncated()
        ended = term | trunc
        if not np.count_nonzero(ended):  # the usual step: nobody to reset
            self._track(ended, False)
            return self._obs(out), rew, term, trunc, (self._infos(out) if infos else {})
        rows = np.flatnonzero(ended)
        final_obs = np.full(N, None, dtype=object)
        obs = self._obs(out)
        for i in rows:
            final_obs[i] = obs[i].copy()
        final_info = _masked(self._infos(out, masks=False), rows, N) if infos else None
        core.reset_rows(rows, [self._rngs[i] for i in rows], {})
        live = np.flatnonzero(~ended)
        parts = [(rows, core.reset_measure(rows))]
        if live.size:
            parts.append((live, {k: (None if v is None else v[live]) for k, v in out.items()}))
        out = _merge(N, *parts)
        self._track(ended, True)
        mask = ended.copy()
        mask.flags.writeable = False
        if not infos:
            return self._obs(out), rew, term, trunc, {"final_obs": final_obs, "_final_obs": mask}
        info = self._infos(out)
        info.update(final_obs=final_obs, _final_obs=mask, final_info=final_info, _final_info=mask)
        return self._obs(out), rew, term, trunc, info

    def _kernel_actions(self, actions: object) -> np.ndarray | None:
        """``actions`` as the fused kernel takes them (C-contiguous; float64, or float32
        too in torque mode), unchecked for finiteness, when the core steps by one kernel
        call and they are a float32 / float64 array of the action shape; else None."""
        core = self._core
        if (
            type(actions) is not np.ndarray
            or actions.shape != self._act_shape
            or actions.dtype not in _FLOATS
        ):
            return None
        if core._fused:  # torque mode: float32 and float64 both go straight in
            return np.ascontiguousarray(actions)
        if core._fused_map is not None:  # residual / wrench mode: float64
            return np.ascontiguousarray(actions, dtype=np.float64)
        return None

    def _truncated(self) -> np.ndarray:
        if self.max_episode_steps is not None:
            return self._core.steps >= self.max_episode_steps
        return np.zeros(self.num_envs, dtype=bool)

    def _track(self, restarted: np.ndarray, any_restarted: bool | None = None) -> None:
        """The rendered paths: restart those of the ``restarted`` rows, extend the others
        (one (N, 2) copy per step; the history before every path's start is dropped).
        ``any_restarted``: whether any row is (None: look)."""
        if self.render_mode is None:
            return
        hist = self._xy
        hist.append(self._core.S[:, :2].copy())
        if any_restarted is None:
            any_restarted = bool(np.count_nonzero(restarted))
        if any_restarted:
            self._start[restarted] = self._base + len(hist) - 1
            drop = int(self._start.min()) - self._base
            if drop > 0:
                del hist[:drop]
                self._base += drop

    def _path(self, i: int) -> list[tuple[float, float]]:
        """Robot i's rendered path: its (x, y) after every step since its last (auto)reset."""
        return [tuple(xy[i].tolist()) for xy in self._xy[self._start[i] - self._base :]]

    def _obs(self, out: dict[str, np.ndarray]) -> np.ndarray:
        """The observations (N, D): the kernel's fresh output, or in full mode a copy of
        the measured full observation (the state's own array: never handed out to write)."""
        if out["obs"] is not None:
            return out["obs"]
        return out["measured"].copy()

    def _infos(self, out: dict[str, Any], masks: bool = True) -> dict[str, Any]:
        core = self._core
        res, reason = out["res"], out["reason"]
        freeze(out["full_obs"], out["f_cs"], res, out["measured"], out["slip"])  # the state
        info = build_info(
            dict, self._ix, out["full_obs"], out["f_cs"], res, res.T,
            out["saturation_count"], out["action_clipped"],
            np.full(len(res), "", dtype=object) if reason is None else reason,
            core.steps * self.dt, out["slip"], out["measured"],
        )  # fmt: skip
        if not masks:
            return info
        if self._masks is None:  # every entry is set for every robot: one shared, read-only mask
            ones = np.ones(self.num_envs, dtype=bool)
            ones.flags.writeable = False
            self._masks = {f"_{k}": ones for k in info}
        return {**info, **self._masks}

    def render(self) -> tuple[np.ndarray, ...] | None:
        """A tuple of N frames (H, W, 3) uint8, one per robot (as ``SyncVectorEnv``)."""
        if self.render_mode is None:
            return None
        from .rendering import Renderer

        if self._renderers is None:
            self._renderers = [
                Renderer(self.params, self.dt, "rgb_array") for _ in range(self.num_envs)
            ]
        core = self._core
        return tuple(
            r.draw(core.S[i], core.f_cs[i], core.refs[i], core.steps[i] * self.dt, self._path(i))
            for i, r in enumerate(self._renderers)
        )

    def close_extras(self, **kwargs: Any) -> None:
        self._renderers = None


def _check_autoreset_mode(mode: object) -> AutoresetMode:
    allowed = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)
    try:
        m = mode if isinstance(mode, AutoresetMode) else AutoresetMode(mode)
    except ValueError:
        m = None
    if m not in allowed:
        raise ValueError(
            f"autoreset_mode must be AutoresetMode.NEXT_STEP or AutoresetMode.SAME_STEP "
            f"(or {allowed[0].value!r}, {allowed[1].value!r}), got {mode!r}"
        )
    return m


def _masked(info: dict[str, Any], rows: np.ndarray, N: int) -> dict[str, Any]:
    """``info`` restricted to ``rows`` the way SyncVectorEnv batches a sub-env's info:
    every key an array over all N robots (zeros, or None for objects, elsewhere) and a
    mask ``_key`` True on ``rows``."""
    mask = np.zeros(N, dtype=bool)
    mask[rows] = True
    out: dict[str, Any] = {}
    for k, v in info.items():
        if v.dtype == object:
            a = np.full(N, None, dtype=object)
        else:
            a = np.zeros(v.shape, dtype=v.dtype)
        a[rows] = v[rows]
        out[k], out[f"_{k}"] = a, mask.copy()
    return out


@vector_signature("regulation", OWMRVectorEnv.__init__)
def make_regulation_vec(num_envs: int = 1, **kwargs: Any) -> OWMRVectorEnv:
    """Vector entry point of ``owmr_gym/Regulation-v1`` (see :class:`OWMRVectorEnv`)."""
    return OWMRVectorEnv("regulation", num_envs, **kwargs)


@vector_signature("tracking", OWMRVectorEnv.__init__)
def make_tracking_vec(num_envs: int = 1, **kwargs: Any) -> OWMRVectorEnv:
    """Vector entry point of ``owmr_gym/Tracking-v1`` (see :class:`OWMRVectorEnv`)."""
    return OWMRVectorEnv("tracking", num_envs, **kwargs)


def _merge(N: int, *parts: tuple[np.ndarray, dict[str, Any]]) -> dict[str, Any]:
    """One step_rows-style dict for all N rows from dicts of disjoint row sets."""
    o0 = parts[0][1]
    out: dict[str, Any] = {"reason": None}
    keys = ("obs", "full_obs", "f_cs", "res", "action_clipped", "saturation_count", "slip",
            "measured")  # fmt: skip
    for key in keys:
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
