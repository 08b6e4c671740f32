"""stable-baselines3 on the native vector env: :class:`OWMRVecEnv` and :func:`make_vec_env`.

``make_vec_env("owmr_gym/Regulation-v1", n_envs=64, seed=0)`` is the drop-in for
SB3's own ``stable_baselines3.common.env_util.make_vec_env`` (same signature): it
builds ONE :class:`~owmr_gym.envs.OWMRVectorEnv` (``gym.make_vec(...,
vectorization_mode="vector_entry_point")``) instead of a ``DummyVecEnv`` of N single
envs, and gives what that ``DummyVecEnv`` of Monitor-wrapped single envs gives for
the same seeds (tested through autoresets, torque and residual mode):

- the same observations (reset on done: the step returns the reset observation,
  the final one is ``infos[i]["terminal_observation"]``), float32 rewards and dones;
- per-env info dicts with the single env's entries, ``"TimeLimit.truncated"``
  (truncated and not terminated) and, at the end of an episode, ``"episode"`` =
  ``{"r": return rounded to 1e-6, "l": length, "t": seconds since creation}`` exactly
  as SB3's ``Monitor`` writes it (``t`` is wall time, so it differs); with
  ``monitor_dir`` also Monitor's CSV files ``monitor_dir/RANK.monitor.csv``;
- ``reset_infos`` after every (auto)reset; seeds and options consumed by the next
  ``reset()`` as SB3's ``VecEnv.seed`` / ``set_options`` define it.

The built-in monitor counts as a ``Monitor`` wrapper for ``env_is_wrapped`` (so
``evaluate_policy`` reads its episode infos, as it does with Monitor-wrapped envs).
Autoreset: SB3's reset on done is Gymnasium's ``AutoresetMode.SAME_STEP``;
:func:`make_vec_env` makes the vector env in that mode and :class:`OWMRVecEnv` reads
its ``final_obs`` / ``final_info`` (a vector env in another mode is refused).

This module imports stable-baselines3; ``import owmr_gym`` does not import it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.monitor import Monitor, ResultsWriter
from stable_baselines3.common.vec_env import VecEnv

__all__ = ["OWMRVecEnv", "make_vec_env"]

_MONITOR_KEYS = ("allow_early_resets", "info_keywords", "override_existing")
_TL = "TimeLimit.truncated"


class OWMRVecEnv(VecEnv):
    """A stable-baselines3 ``VecEnv`` over one Gymnasium vector env of N robots.

    Args:
        vector_env: an :class:`~owmr_gym.envs.OWMRVectorEnv` made with
            ``autoreset_mode=AutoresetMode.SAME_STEP`` (or any Gymnasium ``VectorEnv`` of
            Box spaces in that mode, e.g. ``SyncVectorEnv``)
        monitor: keep Monitor's per-episode statistics (``info["episode"]``)
        monitor_dir: directory of Monitor's CSV files (one per env, ``RANK.monitor.csv``)
        start_index: rank of env 0 (names the CSV files, as SB3's make_vec_env)
        info_keywords: info entries copied into ``info["episode"]`` (Monitor's keyword)
        override_existing: Monitor's keyword for the CSV files
        info_keys: the env's info entries each per-env dict carries: ``None`` (default)
            every one, as the DummyVecEnv gives; a sequence (e.g. ``()`` for training,
            where nothing reads them) only those, which saves splitting the batched info
            into N dicts of every entry on each step (with ``()`` over an
            :class:`~owmr_gym.envs.OWMRVectorEnv` the vector env builds no info at all:
            ``step(actions, infos=False)``). SB3's own entries
            (``terminal_observation``, ``TimeLimit.truncated``, ``episode``) are always
            there; ``info_keywords`` must be among the kept ones.
    """

    def __init__(
        self,
        vector_env: gym.vector.VectorEnv,
        *,
        monitor: bool = True,
        monitor_dir: str | Path | None = None,
        start_index: int = 0,
        info_keywords: Sequence[str] = (),
        override_existing: bool = True,
        info_keys: Sequence[str] | None = None,
    ) -> None:
        if not isinstance(vector_env, gym.vector.VectorEnv):
            raise ValueError(
                f"OWMRVecEnv wraps a gymnasium VectorEnv (e.g. gym.make_vec(id, num_envs=N, "
                f"vectorization_mode='vector_entry_point')), got {type(vector_env).__name__}"
            )
        mode = getattr(vector_env, "autoreset_mode", None) or vector_env.metadata.get(
            "autoreset_mode", AutoresetMode.NEXT_STEP
        )
        if isinstance(mode, str):
            mode = AutoresetMode(mode)
        if mode != AutoresetMode.SAME_STEP:
            raise ValueError(
                f"OWMRVecEnv needs a vector env in AutoresetMode.SAME_STEP (SB3's reset on done), "
                f"got {mode}; make it with gym.make_vec(..., autoreset_mode="
                "AutoresetMode.SAME_STEP), or use owmr_gym.sb3.make_vec_env"
            )
        self.vector_env = vector_env
        self.autoreset_mode = mode
        self.monitor = bool(monitor)
        if isinstance(info_keywords, str):
            raise ValueError(
                f"info_keywords must be a sequence of info entry names, got {info_keywords!r}"
            )
        self.info_keywords = tuple(info_keywords)
        self.info_keys = _check_info_keys(info_keys, vector_env, self.info_keywords)
        from .envs.vector import OWMRVectorEnv

        #: no info entry kept and the vector env is ours, unwrapped: its step skips
        #: building the batched info (``step(..., infos=False)``), which nobody would read
        self._lean = self.info_keys == () and type(vector_env) is OWMRVectorEnv
        #: the vector env's observations are fresh arrays it never touches again (ours:
        #: the kernel's output, or in the full observation mode a copy of the state's),
        #: so step_wait hands them on without a copy
        self._fresh_obs = type(vector_env) is OWMRVectorEnv
        N = vector_env.num_envs
        self._envs = range(N)
        self._start = time.time()
        self._ep_return = np.zeros(N)  # float64 sums in step order, as Monitor's sum()
        self._ep_length = np.zeros(N, dtype=np.int64)
        self._writers: list[ResultsWriter] = []
        if monitor_dir is not None and self.monitor:
            d = Path(monitor_dir)
            d.mkdir(parents=True, exist_ok=True)
            spec = getattr(vector_env, "spec", None)
            header = {"t_start": self._start, "env_id": str(spec.id if spec else None)}
            self._writers = [
                ResultsWriter(
                    str(d / str(start_index + i)),
                    header=header,
                    extra_keys=self.info_keywords,
                    override_existing=override_existing,
                )
                for i in range(N)
            ]
        self._actions: np.ndarray | None = None
        self._set_by_user: set[str] = set()  # attributes set_attr added (may be set again)
        super().__init__(N, vector_env.single_observation_space, vector_env.single_action_space)

    # ------------------------------------------------------------------ stepping
    def reset(self) -> np.ndarray:
        seeds = self._seeds
        seed = None if all(s is None for s in seeds) else list(seeds)
        opts = self._options
        if any(o != opts[0] for o in opts):
            raise ValueError(
                "OWMRVecEnv.reset: the native vector env takes one options dict for all "
                f"robots, got different options per env: {opts}"
            )
        obs, info = self.vector_env.reset(seed=seed, options=opts[0] or None)
        self._reset_seeds()
        self._reset_options()
        self._ep_return[:] = 0.0
        self._ep_length[:] = 0
        self.reset_infos = _split(info, self.num_envs, keep=self.info_keys)
        return np.array(obs)

    def step_async(self, actions: np.ndarray) -> None:
        a = np.asarray(actions)
        if not self._fresh_obs:  # ours checks shape and finiteness before any row moves
            shape = (self.num_envs, *self.action_space.shape)
            if a.shape != shape or a.dtype.kind not in "fiu":
                raise ValueError(
                    f"OWMRVecEnv.step_async: actions must be real numbers of shape {shape}, "
                    f"got {a.dtype} {a.shape}"
                )
            bad = np.flatnonzero(~np.isfinite(a).reshape(self.num_envs, -1).all(axis=1))
            if bad.size:
                raise ValueError(
                    f"OWMRVecEnv.step_async: actions must be finite; env(s) {bad.tolist()} "
                    "have NaN or inf"
                )
        self._actions = a

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        actions, self._actions = self._actions, None
        lean = self._lean
        if lean:  # nothing kept from the env's info: it builds none
            obs, rew, term, trunc, info = self.vector_env.step(actions, infos=False)
        else:
            obs, rew, term, trunc, info = self.vector_env.step(actions)
        if not self._fresh_obs:  # an array the vector env may still hold or write
            obs = np.array(obs)
        term = np.asarray(term, dtype=bool)
        trunc = np.asarray(trunc, dtype=bool)
        dones = term | trunc
        if lean and not np.count_nonzero(dones):  # the usual training step: nobody ended
            rew64 = np.asarray(rew, dtype=np.float64)
            if self.monitor:
                self._ep_return += rew64
                self._ep_length += 1
            return obs, rew64.astype(np.float32), dones, [{_TL: False} for _ in self._envs]
        done_rows = np.flatnonzero(dones)
        tls = (trunc & ~term).tolist()  # SB3's "TimeLimit.truncated" of every env
        reset_part: dict[int, dict[str, Any]] = {}
        terminal: dict[int, np.ndarray] = {}
        if lean:
            infos = [{"TimeLimit.truncated": tl} for tl in tls]
        else:
            infos = _split(info, self.num_envs, keep=self.info_keys)
        if done_rows.size:  # SAME_STEP: obs and info are the reset ones, the final ones aside
            if "final_obs" not in info or not (lean or "final_info" in info):
                raise RuntimeError(
                    f"{type(self.vector_env).__name__} declares SAME_STEP autoreset but its "
                    "step infos lack 'final_obs' / 'final_info' for the ended envs"
                )
            final_obs = info["final_obs"]
            if lean:  # the reset and the final per-env dicts hold SB3's entries only
                for i in done_rows.tolist():
                    reset_part[i] = {}
                    terminal[i] = np.array(final_obs[i])
            else:
                fin = _split(info["final_info"], self.num_envs, done_rows, keep=self.info_keys)
                for i in done_rows.tolist():
                    reset_part[i], infos[i] = infos[i], fin[i]
                    terminal[i] = np.array(final_obs[i])
        rew64 = np.asarray(rew, dtype=np.float64)
        if self.monitor:
            self._ep_return += rew64
            self._ep_length += 1
        now = time.time()
        if not lean:
            for inf, tl in zip(infos, tls, strict=True):
                inf["TimeLimit.truncated"] = tl
        for i in done_rows.tolist():
            inf = infos[i]
            inf["terminal_observation"] = terminal[i]
            if self.monitor:
                ep = {
                    "r": round(float(self._ep_return[i]), 6),
                    "l": int(self._ep_length[i]),
                    "t": round(now - self._start, 6),
                }
                for key in self.info_keywords:
                    ep[key] = inf[key]
                if self._writers:
                    self._writers[i].write_row(ep)
                inf["episode"] = ep
                self._ep_return[i] = 0.0
                self._ep_length[i] = 0
            self.reset_infos[i] = reset_part[i]
        return obs, rew64.astype(np.float32), dones, infos

    def close(self) -> None:
        self.vector_env.close()
        for w in self._writers:
            w.close()

    # ------------------------------------------------------------------ attributes
    def _indices(self, indices: Any, what: str) -> list[int]:
        """The env indices (SB3's: None all, an int one, else an iterable), each checked:
        IndexError for one outside 0..N-1 or not an integer."""
        if isinstance(indices, str):
            raise IndexError(f"OWMRVecEnv.{what}: indices must be integers, got {indices!r}")
        if isinstance(indices, np.integer):
            indices = int(indices)
        idx = list(self._get_indices(indices))
        for i in idx:
            if isinstance(i, bool) or not isinstance(i, int | np.integer):
                raise IndexError(f"OWMRVecEnv.{what}: indices must be integers, got {i!r}")
            if not 0 <= i < self.num_envs:
                raise IndexError(
                    f"OWMRVecEnv.{what}: env index {i} out of range 0..{self.num_envs - 1}"
                )
        return [int(i) for i in idx]

    def _all(self, indices: Any, what: str) -> list[int]:
        idx = self._indices(indices, what)
        if sorted(idx) != list(range(self.num_envs)):
            raise ValueError(
                f"OWMRVecEnv.{what}: the N robots share one vector env, so it applies to all "
                f"envs at once; got indices {idx}"
            )
        return idx

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """SB3's seed (env i gets ``seed + i`` at the next reset), the seed checked first:
        None or an integer >= 0."""
        if seed is not None and (
            isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0
        ):
            raise ValueError(f"seed must be None or an integer >= 0, got {seed!r}")
        return super().seed(None if seed is None else int(seed))

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        """SB3's set_options (the options of the next reset), checked first: None, a dict
        or a list of N dicts (the native vector env takes one dict for all robots)."""
        if isinstance(options, list | tuple):
            if len(options) != self.num_envs or not all(isinstance(o, dict) for o in options):
                raise ValueError(
                    f"set_options takes None, a dict or a list of {self.num_envs} dicts, "
                    f"got {options!r}"
                )
            options = list(options)
        elif options is not None and not isinstance(options, dict):
            raise ValueError(f"set_options takes None, a dict or a list of dicts, got {options!r}")
        super().set_options(options)

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """The vector env's attribute, once per index (per-env spaces for the space names)."""
        name = {"observation_space": "single_observation_space"}.get(attr_name, attr_name)
        name = {"action_space": "single_action_space"}.get(name, name)
        idx = self._indices(indices, "get_attr")
        value = getattr(self.vector_env, name)
        return [value for _ in idx]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        """Set a new attribute on the vector env (all indices only). The vector env's own
        attributes (``dt``, ``num_envs``, ``max_episode_steps``, ``autoreset_mode``, the
        spaces, ...) are read at construction and shared by its N robots: setting one
        here would leave the env inconsistent, so it is an AttributeError (make a new env
        with the value instead)."""
        self._all(indices, "set_attr")
        if hasattr(self.vector_env, attr_name) and attr_name not in self._set_by_user:
            raise AttributeError(
                f"OWMRVecEnv.set_attr: {attr_name!r} is the vector env's own attribute; "
                f"make a new env with it instead (gym.make_vec(..., {attr_name}=...) or "
                "owmr_gym.sb3.make_vec_env(..., env_kwargs=...))"
            )
        setattr(self.vector_env, attr_name, value)
        self._set_by_user.add(attr_name)

    def env_method(
        self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any
    ) -> list[Any]:
        """Call a method of the vector env once (all indices only); its result per env."""
        idx = self._all(indices, "env_method")
        out = getattr(self.vector_env, method_name)(*method_args, **method_kwargs)
        return [out for _ in idx]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: Any = None) -> list[bool]:
        """True for ``Monitor`` when the built-in monitor is on (it writes the same infos)."""
        wrapped = self.monitor and issubclass(Monitor, wrapper_class)
        return [wrapped for _ in self._indices(indices, "env_is_wrapped")]

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.vector_env.render()
        if isinstance(frames, tuple | list):
            return list(frames)
        return [frames] + [None] * (self.num_envs - 1)  # a vector env that draws robot 0


def _check_info_keys(
    keys: Sequence[str] | None, venv: gym.vector.VectorEnv, keywords: tuple[str, ...]
) -> tuple[str, ...] | None:
    """``info_keys`` as a tuple (None: every entry); ValueError for a string, an entry the
    env does not have (the OWMR envs' entries: ``owmr_gym.envs.info.INFO_KEYS``; also for
    ``info_keywords``, which Monitor reads at each episode's end) or an ``info_keywords``
    entry that would be dropped."""
    from .envs.info import INFO_KEYS
    from .envs.vector import OWMRVectorEnv

    ours = isinstance(getattr(venv, "unwrapped", venv), OWMRVectorEnv)
    unknown = [k for k in keywords if k not in INFO_KEYS]
    if ours and unknown:  # checked here: at an episode's end it would be too late
        raise ValueError(
            f"unknown info_keywords {unknown}; the env's info entries: {', '.join(INFO_KEYS)}"
        )
    if keys is None:
        return None
    if isinstance(keys, str):
        raise ValueError(f"info_keys must be a sequence of info entry names, got {keys!r}")
    keys = tuple(keys)
    if ours:
        bad = [k for k in keys if k not in INFO_KEYS]
        if bad:
            raise ValueError(f"unknown info_keys {bad}; the env's entries: {', '.join(INFO_KEYS)}")
    lost = [k for k in keywords if k not in keys]
    if lost:
        raise ValueError(f"info_keywords {lost} must be among info_keys {list(keys)}")
    return keys


def _split(
    info: dict[str, Any],
    n: int,
    rows: Iterable[int] | None = None,
    keep: Sequence[str] | None = None,
) -> list[dict[str, Any]] | dict[int, dict[str, Any]]:
    """Per-env dicts from a batched Gymnasium info (masks ``_key`` say who has ``key``).

    rows None: a list of n dicts; else a dict row -> dict for those rows. keep: the
    entries to split (None: all). Scalars come out as Python numbers, arrays as per-row
    arrays."""
    keys = [k for k in info if not k.startswith("_") and k not in ("final_obs", "final_info")]
    if keep is not None:
        keys = [k for k in keys if k in keep]
        if not keys:  # nothing to split: empty dicts, which SB3 fills with its own entries
            return [{} for _ in range(n)] if rows is None else {int(i): {} for i in rows}
    cols = []
    for k in keys:
        v = info[k]
        if isinstance(v, dict):  # a nested info, batched recursively
            cols.append(_split(v, n))
            continue
        a = np.asarray(v)
        cols.append(a.tolist() if a.ndim == 1 and a.dtype != object else list(a))
    masks = [info.get(f"_{k}") for k in keys]
    sel = range(n) if rows is None else [int(i) for i in rows]
    distinct = {id(m): m for m in masks if m is not None}.values()  # often one shared mask
    if all(bool(np.all(m)) for m in distinct):  # every env has every key
        per = [dict(zip(keys, r, strict=False)) for r in zip(*cols, strict=False)]  # hot
        return per if rows is None else {i: per[i] for i in sel}
    out = {}
    for i in sel:
        out[i] = {k: c[i] for k, c, m in zip(keys, cols, masks, strict=True) if m is None or m[i]}
    return [out[i] for i in range(n)] if rows is None else out


def make_vec_env(
    env_id: str,
    n_envs: int = 1,
    seed: int | None = None,
    start_index: int = 0,
    monitor_dir: str | None = None,
    wrapper_class: Callable[[gym.Env], gym.Env] | None = None,
    env_kwargs: dict[str, Any] | None = None,
    vec_env_cls: type[OWMRVecEnv] | None = None,
    vec_env_kwargs: dict[str, Any] | None = None,
    monitor_kwargs: dict[str, Any] | None = None,
    wrapper_kwargs: dict[str, Any] | None = None,
) -> OWMRVecEnv:
    """SB3's ``make_vec_env`` (same arguments) on the native vector env of ``env_id``.

    Like SB3's: ``render_mode="rgb_array"`` unless env_kwargs sets it, the action space
    seeded ``seed + start_index``, the envs seeded ``seed, seed + 1, ...`` at the first
    ``reset()`` (a random seed if None), Monitor statistics in the infos (CSV files in
    ``monitor_dir``). env_kwargs go to ``gym.make_vec`` (``max_episode_steps`` included).
    Not applicable to one batched env, so a ValueError: a callable ``env_id``,
    ``wrapper_class`` / ``wrapper_kwargs`` (single-env wrappers), a ``vec_env_cls`` that
    is not an OWMRVecEnv, Monitor's ``reset_keywords``.
    """
    if not isinstance(env_id, str):
        raise ValueError(
            "owmr_gym.sb3.make_vec_env takes a registered env id with a vector entry point "
            f"(e.g. 'owmr_gym/Regulation-v1'), got {env_id!r}; for a callable use SB3's "
            "make_vec_env"
        )
    if isinstance(n_envs, bool) or not isinstance(n_envs, int | np.integer) or n_envs < 1:
        raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")
    n_envs = int(n_envs)
    if seed is not None and (
        isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0
    ):
        raise ValueError(f"seed must be None or an integer >= 0, got {seed!r}")
    if isinstance(start_index, bool) or not isinstance(start_index, int) or start_index < 0:
        raise ValueError(f"start_index must be an integer >= 0, got {start_index!r}")
    if wrapper_class is not None or wrapper_kwargs:
        raise ValueError(
            "wrapper_class / wrapper_kwargs wrap single envs; the native vector env has none "
            "(wrap the returned VecEnv with a VecEnvWrapper instead, or use SB3's make_vec_env)"
        )
    cls = OWMRVecEnv if vec_env_cls is None else vec_env_cls
    if not (isinstance(cls, type) and issubclass(cls, OWMRVecEnv)):
        raise ValueError(f"vec_env_cls must be OWMRVecEnv or a subclass, got {vec_env_cls!r}")
    mon = dict(monitor_kwargs or {})
    bad = sorted(set(mon) - set(_MONITOR_KEYS))
    if bad:
        raise ValueError(f"monitor_kwargs {bad} not supported; allowed: {', '.join(_MONITOR_KEYS)}")
    if mon.pop("allow_early_resets", True) is not True:
        raise ValueError("monitor_kwargs allow_early_resets=False is not supported")
    if env_id not in gym.registry:
        import owmr_gym  # noqa: F401  (registers the ids)
    kwargs = {"render_mode": "rgb_array", **(env_kwargs or {})}
    spec = gym.spec(env_id)
    entry = spec.vector_entry_point
    if entry is None or (isinstance(entry, str) and not entry.startswith("owmr_gym")):
        raise ValueError(
            f"owmr_gym.sb3.make_vec_env takes an owmr_gym env id (its native vector env); "
            f"{env_id!r} has {'no' if entry is None else 'another'} vector entry point "
            f"({entry!r}): use SB3's make_vec_env for it"
        )
    venv = gym.make_vec(  # SB3's reset on done is Gymnasium's SAME_STEP autoreset
        env_id,
        num_envs=n_envs,
        vectorization_mode="vector_entry_point",
        autoreset_mode=AutoresetMode.SAME_STEP,
        **kwargs,
    )
    env = cls(
        venv, monitor_dir=monitor_dir, start_index=start_index, **mon, **(vec_env_kwargs or {})
    )
    if seed is not None:
        env.action_space.seed(seed + start_index)
    env.seed(seed)
    return env
