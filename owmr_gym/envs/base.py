"""The single-robot Gymnasium environment shared by Regulation-v2 and Tracking-v2
(and their v1, v0).

The physics, observation, reward and safe set live in :class:`~owmr_gym.envs.core.EnvCore`
(batched; here with one robot), which the native vector env uses too.
"""

from __future__ import annotations

import copy
import operator
from itertools import islice as _islice
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..params import RobotParams
from .core import EnvCore, make_config
from .info import build_info, freeze, info_index
from .reset import check_seed

__all__ = ["OWMREnv", "StepInfo"]

_ROW0 = np.array([0])
_ATOMIC = frozenset((float, int, bool, str, type(None)))
_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))
_ND = np.ndarray
_ND_DEEPCOPY = np.ndarray.__deepcopy__
_DEEPCOPY = copy.deepcopy
_IS = operator.is_


def _read_only_owner(v: np.ndarray) -> bool:
    """True if the array owning v's memory (v itself or its base) is a read-only ndarray."""
    b = v.base
    return b is None or (type(b) is _ND and not b.flags.writeable)


class StepInfo(dict):
    """The single env's info: a plain ``dict`` whose :func:`copy.deepcopy` is cheap.

    Vector-env wrappers such as stable-baselines3's ``DummyVecEnv`` deep-copy the
    info of every step; the generic deepcopy of our 20 entries cost about 10 µs a
    step (more than the plant). This one skips :func:`copy.deepcopy`'s dispatch for
    the entries it can copy directly: each ``numpy.ndarray`` (exactly that type) is
    copied by numpy's own ``ndarray.__deepcopy__`` (memory order kept, the elements
    of an object array deep-copied), the immutable scalars and strings are shared (as
    deepcopy does), and everything else goes to :func:`copy.deepcopy` with the same
    memo (array subclasses, the ``"episode"`` dict a Monitor adds, nested
    containers). A read-only array whose memory's owner is read-only too (the env's own
    entries: views of its state, :func:`owmr_gym.envs.info.freeze`) is immutable and
    shared, as deepcopy shares a tuple. So the copy holds equal values of the same types,
    dtypes and shapes, shares no writeable memory with the original, and mutating either
    never changes the other.
    The one way it is shallower than the generic deepcopy is aliasing between arrays:
    where the original holds the same array object twice (the env never does: each
    of its entries is its own array), the copy holds two equal, independent arrays.
    The memo maps the info itself, so ``deepcopy([info, info])`` copies it once.
    The env records the values it put in (``_values``) and the read-only arrays owning
    their memory (``_owners``); while those values are all still in place, in order, and
    the owners still read-only, the copy shares them without looking at each (0.3 us
    for the 20 entries instead of 3-5 us: DummyVecEnv copies 8-64 infos a step) and
    treats only the entries added after them as above (e.g. DummyVecEnv's
    ``TimeLimit.truncated``).
    ``copy.copy`` gives a ``StepInfo`` sharing every value (``dict.copy`` gives a
    plain ``dict``).
    """

    #: the read-only arrays whose views the env put in this info (set by the env; a view
    #: of a read-only array cannot be made writeable), checked once per deepcopy; and the
    #: values the env put in it, in order (its arrays all views of those owners or owners
    #: themselves, the rest immutable scalars and strings)
    __slots__ = ("_owners", "_values")

    def __deepcopy__(self, memo: dict) -> StepInfo:
        new = StepInfo(self)  # shares every value: immutable ones stay shared
        memo[id(self)] = new
        owners = getattr(self, "_owners", ())
        items = self.items()
        vals = getattr(self, "_values", None)
        if vals is not None and all(map(_IS, self.values(), vals)):
            for o in owners:
                if o.flags.writeable:
                    break
            else:  # the env's entries as it made them, immutable: shared
                new._owners, new._values = owners, vals
                if len(self) == len(vals):
                    return new
                items = _islice(items, len(vals), None)  # only what a wrapper added
        frozen = None
        for k, v in items:
            t = type(v)
            if t is _ND:
                if frozen is None:
                    frozen = {id(o) for o in owners if not o.flags.writeable}
                if id(v.base) not in frozen and (v.flags.writeable or not _read_only_owner(v)):
                    new[k] = _ND_DEEPCOPY(v, memo)
            elif t not in _ATOMIC:
                new[k] = _DEEPCOPY(v, memo)
        return new

    def __reduce__(self) -> tuple:
        return StepInfo, (dict(self),)  # the items (unpickled arrays are writeable copies)

    def __copy__(self) -> StepInfo:
        return StepInfo(self)


class OWMREnv(gym.Env):
    """Base class; see :class:`~owmr_gym.envs.RegulationEnv` and
    :class:`~owmr_gym.envs.TrackingEnv` for the documentation."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 50}
    _task = "regulation"

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"unknown render_mode {render_mode!r}; allowed: None, "
                + ", ".join(map(repr, self.metadata["render_modes"]))
            )
        self._kwargs = dict(kwargs)
        cfg = make_config(self._task, kwargs)
        self.cfg = cfg
        self.params = cfg.params
        self.dt = cfg.dt  #: control period [s] (as env.unwrapped.dt in Gymnasium's MuJoCo envs)
        self.substeps = cfg.substeps  #: RK4 steps per period (dop853: first trial step dt/substeps)
        self.integrator = cfg.integrator  #: "dop853" (adaptive) or "rk4"
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": max(1, round(1.0 / cfg.dt))}
        self._core = EnvCore(cfg, 1)
        self._ix = info_index(self._core.lay.fo, batch=False)
        A = self._core.act_dim
        self.action_space = spaces.Box(-1.0, 1.0, shape=(A,), dtype=np.float32)
        self.observation_space = spaces.Box(
            self._core.obs_low, self._core.obs_high, dtype=self._core.obs_dtype
        )
        self._act_shape = (A,)
        self._a64 = np.empty((1, A))  # the float64 action of the residual / wrench kernel
        self._has_reset = False
        self._renderer = None
        self._path: list[tuple[float, float]] = []

    # --------------------------------------------------------------- API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        try:  # every check before the RNG or the state changes
            opts = self._core.check_options(options)
            seed = check_seed(seed)
        except ValueError:
            # rejected: the env needs a reset (gym.make's TimeLimit has already zeroed its
            # counter, so carrying on would run the old episode past its time limit)
            self._has_reset = False
            raise
        super().reset(seed=seed)
        core = self._core
        self._has_reset = False  # until the rows are reset (a start state may not evaluate)
        core.reset_rows(_ROW0, [self.np_random], opts)
        out = core.reset_measure()
        self._has_reset = True
        self._path = [(float(core.S[0, 0]), float(core.S[0, 1]))]
        obs, info = self._finish_out(out)
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action: object) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self._has_reset:
            raise gym.error.ResetNeeded("call reset() before step()")
        core = self._core
        r = None
        if (
            type(action) is np.ndarray
            and action.shape == self._act_shape
            and action.dtype in _FLOATS
        ):  # the fused kernels check finiteness themselves
            if core._fused:  # torque mode: the array as it is, a (1, 2n) view
                r = core.fused_step(action[None])
            elif core._fused_map is not None:  # residual / wrench mode: float64
                a64 = self._a64  # the kernel's input only (read, never handed out)
                a64[0] = action
                r = core._fused_map.step(core, a64)
        if r is not None:
            fo, fcs, obs, res, cnt, ended = r
            res.setflags(write=False)  # fo, fcs are read-only already (EnvCore._fused_end)
            fo0 = fo[0]
            obs, info = self._finish(
                fo0, fcs[0], res[0], obs[0] if core._default_obs else None, cnt.item(1),
                cnt.item(0), core.reasons(res)[0] if ended else "", fo0, (fo, fcs, res),
            )  # fmt: skip
        else:  # any other input, or the fused step failed (state untouched)
            a = core.check_action(action, self._act_shape, not core.checks_finite_in_torques)
            core._rngs[0] = self.np_random  # the sensor noise source (if the user replaced it)
            obs, info = self._finish_out(core.step_rows(a[None]))
        if self.render_mode is not None:
            self._path.append((float(core.S[0, 0]), float(core.S[0, 1])))
            if self.render_mode == "human":
                self.render()
        reward, terminated = self._last
        return obs, reward, terminated, False, info

    def _finish_out(self, out: dict[str, Any]) -> tuple[np.ndarray, dict[str, Any]]:
        """:meth:`_finish` from a step_rows / reset_measure dict (robot 0)."""
        obs, reason = out["obs"], out["reason"]
        return self._finish(
            out["full_obs"][0], self._core.f_cs[0], out["res"][0],
            None if obs is None else obs[0], out["saturation_count"].item(0),
            out["action_clipped"].item(0), "" if reason is None else str(reason[0]),
            out["measured"][0],
        )  # fmt: skip

    def _finish(self, fo, f_cs, res, obs, saturated, clipped, reason, measured, owners=None):
        """(observation, info) of robot 0 from its full observation fo (15+9n,), f_cs
        (3n,), measurement row res (12 + n,) (EnvCore.RES), observation (D,) or None (full
        mode: the measured fo), counts, termination reason and the measured full
        observation (fo itself unless a sensor option is on); sets the step's (reward,
        terminated). The info arrays are read-only views of the step's fresh arrays:
        ``owners``, the read-only arrays fo, f_cs and res are views of (the fused step),
        or None (they are frozen here)."""
        core = self._core
        slip = core.slip[0].copy()  # fresh: the rigid plant's slip stays the same array
        slip.setflags(write=False)
        sealed = True  # every array of the info is slip or a view of an owner
        if owners is None:
            freeze(fo, f_cs, res, measured)  # the info's arrays: read-only views of the state
            arrays = (fo, f_cs, res, measured)
            owners = tuple(a if a.base is None else a.base for a in arrays)
            sealed = all(type(o) is _ND for o in owners)
        r = res.tolist()
        info = build_info(
            StepInfo, self._ix, fo, f_cs, res, r, saturated, clipped, reason,
            core.steps.item(0) * self.dt, slip, measured,
        )  # fmt: skip
        info._owners = (*owners, slip)
        if sealed:  # StepInfo.__deepcopy__ shares these while they are in place
            info._values = [*info.values()]  # (a list: built at half the cost of a tuple)
        self._last = (r[10], r[11] != 0.0)
        return (obs if obs is not None else measured.copy()), info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to make")
            return None
        from .rendering import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.params, self.cfg.dt, self.render_mode)
        core = self._core
        frame = self._renderer.draw(
            core.S[0], core.f_cs[0], core.refs[0], core.steps[0] * core.cfg.dt, self._path
        )
        if self.render_mode == "human":
            self._renderer.show(frame)
            return None
        return frame

    @property
    def episode_params(self) -> RobotParams:
        """The robot's physical parameters in the current episode: the ``RobotParams``
        drawn at the last reset under ``randomize`` (e.g. the floor's ``mu`` on the field
        tasks), else ``params`` (:meth:`~owmr_gym.envs.core.EnvCore.episode_params`)."""
        return self._core.episode_params(0)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # --------------------------------------------------------------- pickling
    def __getstate__(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["_renderer"] = None  # a window or figure does not pickle
        return d
