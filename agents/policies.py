"""Policies that :func:`agents.evaluate.evaluate` scores: reference controllers and SB3 agents.

Every policy is a :class:`Policy`: it names the env keyword arguments it needs
(its *interface*: the action mode and, for residual agents, the reference
controller) and maps one step's observation and ``info`` to the env's
normalised action. The physics, reward and seeds come from the evaluation, so
all policies run on the same env configuration.

- :class:`ControllerPolicy` wraps a :mod:`baselines` controller. It reads
  ``info["full_obs"]`` through the controller's SB3-style ``predict`` and maps the
  raw torques [N m] to the ``"torque"`` action a = tau / torque_limit (not
  clipped here: the env clips to [-1, 1] and counts the saturated motors).
- :class:`AgentPolicy` wraps a stable-baselines3 model with its frozen
  ``VecNormalize`` statistics and acts on the observation (deterministic), or on the
  last K of them when it was trained with rl_zoo3's ``frame_stack: K``.

:func:`resolve_policy` turns a name (``pd-plus``, ``pd-plus-ifc``,
``inverse-dynamics``, ``inverse-dynamics-ifc``, ``null-space``, their tuned twins
``pd-plus-tuned`` ... ``inverse-dynamics-ifc-tuned``, any other name of the controller
grammar of :mod:`owmr_gym.controllers` such as ``invdyn+ifc-est@tuned``, or an
algorithm's name, :data:`agents.algos.NAMES`: its pretrained agent) or a path to a saved
model into a policy. Torch, stable-baselines3 and sb3-contrib are imported only when an
agent is loaded.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from owmr_gym.controllers import ALIASES
from owmr_gym.envs.config import RESIDUAL_ONLY
from owmr_gym.tasks import TASKS as TASK_SPECS

from .algos import ALGOS
from .manifest import PRETRAINED_DIR
from .modelfile import (  # noqa: F401  (re-exported)
    ALGORITHMS,
    check_frame_stack,
    frame_stack_of,
    load_agent,
    normalization,
)
from .runs import CONFIG_FILE, MODEL_FILE  # noqa: F401  (CONFIG_FILE re-exported)
from .vecnorm import STATS_FILE, NormStats

__all__ = [
    "CONTROLLER_NAMES",
    "AGENT_NAMES",
    "POLICY_NAMES",
    "TASKS",
    "ENV_IDS",
    "env_ids",
    "task_of",
    "gym_make",
    "INTERFACE_KEYS",
    "PRETRAINED_DIR",
    "Policy",
    "ControllerPolicy",
    "AgentPolicy",
    "make_controller",
    "load_agent",
    "resolve_policy",
]

TASKS = ("regulation", "tracking")
#: the default env id of each task: the latest registered version
#: (``owmr_gym.tasks.TASKS[task].env_id``). A trained agent records the id it was
#: trained on and is scored there unless told otherwise (the pretrained agents: v0).
ENV_IDS = {name: spec.env_id for name, spec in TASK_SPECS.items()}


def env_ids(task: str) -> tuple[str, ...]:
    """Every registered env id of ``task`` (``owmr_gym/Regulation-v0``, ``-v1``, ..., and
    its field-conditions env ``owmr_gym/RegulationField-v0``)."""
    spec = TASK_SPECS[check_task(task)]
    return spec.env_ids + ((spec.field_env_id,) if spec.field_env_id else ())


def task_of(env_id: object) -> str:
    """The task of a registered owmr_gym env id; ``ValueError`` listing the ids otherwise."""
    for task in TASKS:
        if env_id in env_ids(task):
            return task
    known = ", ".join(i for t in TASKS for i in env_ids(t))
    raise ValueError(f"unknown env id {env_id!r}; registered: {known}")


def gym_make(env_id: str, **kwargs: Any) -> Any:
    """``gym.make`` of an owmr_gym id, without Gymnasium's "out of date" notice for v0:
    agents trained on v0 are scored on v0 on purpose (every other warning is left alone)."""
    import warnings

    import gymnasium as gym

    import owmr_gym  # noqa: F401  (registers the ids)

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*is out of date", category=DeprecationWarning)
        return gym.make(env_id, **kwargs)


#: the CLI's controller spellings: the hyphenated aliases of the grammar of
#: owmr_gym.controllers (``ALIASES``; the underscore one is the env keyword's)
CONTROLLER_NAMES = tuple(k for k in ALIASES if "_" not in k)
#: the algorithms (:data:`agents.algos.ALGOS`): as a policy name, the pretrained agent
AGENT_NAMES = ALGORITHMS
POLICY_NAMES = CONTROLLER_NAMES + AGENT_NAMES
#: env keyword arguments that define how a policy talks to the env (kept from a
#: trained agent's config); everything else (physics, reward, safe set) is the
#: evaluation's and identical for every policy
INTERFACE_KEYS = (
    "action_mode",
    *RESIDUAL_ONLY,  # controller, ifc, controller_kwargs, residual_space, blend_controller, ...
    "residual_scale",
    "wrench_limit",
    "null_limit",
    "null_space",
    "observation_mode",
    "observe_force",
    "force_obs_limit",
)
VECNORM_FILE = STATS_FILE  # the statistics file beside a model (JSON, agents.vecnorm)


def is_controller_name(name: str) -> bool:
    """Whether ``name`` is a name of the controller grammar (or one of its aliases)."""
    import baselines  # noqa: F401  (registers the reference controllers)
    from owmr_gym import controllers

    if name in CONTROLLER_NAMES:
        return True
    try:
        controllers.parse(name, "regulation")  # the task only fills a left-out motion
    except ValueError:
        return False
    return True


def is_nsa(policy: object) -> bool:
    from owmr_gym import controllers

    if not isinstance(policy, str) or not is_controller_name(policy):
        return False
    return controllers.parse(policy, "regulation").modifier == "nsa"


def check_task(task: object) -> str:
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; allowed: {', '.join(TASKS)}")
    return str(task)


class Policy:
    """Interface: ``name``, ``env_kwargs`` (interface keywords), ``reset()``, ``act(obs, info)``;
    for the batched evaluation also ``batched`` and ``act_batch``."""

    name: str = "policy"
    kind: str = "policy"
    env_kwargs: dict[str, Any]
    #: whether :meth:`act_batch` is implemented; if not, :func:`agents.evaluate.evaluate`
    #: plays this policy's episodes one after another
    batched: bool = False

    def reset(self) -> None:
        """Called before every episode (before every batch of episodes in a batched run)."""

    def act(self, obs: np.ndarray, info: dict[str, Any], episode_start: bool) -> np.ndarray:
        """Normalised action (A,) for the env's action space."""
        raise NotImplementedError

    def act_batch(
        self, obs: np.ndarray, info: dict[str, Any], episode_start: np.ndarray
    ) -> np.ndarray:
        """Normalised actions (N, A) for the N envs of a vector env at once.

        obs (N, D); info: the vector env's info (every entry with a leading axis of N);
        episode_start (N,) bool: the rows whose episode starts at this step (their
        internal state starts afresh). Row i must get the action :meth:`act` would give
        on row i's observation and info in a run of that episode alone: the batched
        evaluation's results equal the serial ones exactly when it does.
        """
        raise NotImplementedError

    def check_env(self, env: Any) -> None:
        """Raise ``ValueError`` if this policy cannot act on ``env`` (spaces)."""


class ControllerPolicy(Policy):
    """A :mod:`baselines` controller acting through ``predict`` on ``info["full_obs"]``.

    The env must be in ``"torque"`` action mode; the action is tau / torque_limit
    (unclipped, so the env's saturation count is the controller's). Batched
    (:meth:`act_batch`) when the controller is a :class:`baselines.base.Controller`: its
    ``predict`` takes a batch, with one row of integrators per env; any other object with
    ``predict`` and ``reset`` is played one episode at a time.
    """

    kind = "controller"

    def __init__(self, controller: Any, name: str | None = None) -> None:
        if not hasattr(controller, "predict") or not hasattr(controller, "reset"):
            raise ValueError(
                f"a controller policy needs predict() and reset(), got {type(controller).__name__}"
            )
        self.controller = controller
        self.name = name or type(controller).__name__
        self.env_kwargs = {"action_mode": "torque"}
        self._lim: np.ndarray | None = None

    def check_env(self, env: Any) -> None:
        cfg = env.unwrapped.cfg
        if cfg.action_mode != "torque":
            raise ValueError(
                f"controller policy {self.name!r} needs action_mode='torque', "
                f"the env has {cfg.action_mode!r}"
            )
        dt = getattr(self.controller, "dt", cfg.dt)
        if abs(dt - cfg.dt) > 1e-12:
            raise ValueError(
                f"controller {self.name!r} has dt = {dt} s but the env's control period is "
                f"{cfg.dt} s; build it with dt=env.unwrapped.dt"
            )
        self._lim = np.asarray(cfg.torque_limit, dtype=float)

    def reset(self) -> None:
        self.controller.reset()

    def act(self, obs: np.ndarray, info: dict[str, Any], episode_start: bool) -> np.ndarray:
        fo = np.asarray(info["full_obs"], dtype=float)[None]
        tau, _ = self.controller.predict(fo, episode_start=np.array([episode_start]))
        return np.asarray(tau, dtype=float)[0] / self._lim  # raw torque -> normalised action

    @property
    def batched(self) -> bool:  # type: ignore[override]
        from baselines.base import Controller

        return isinstance(self.controller, Controller)

    def act_batch(
        self, obs: np.ndarray, info: dict[str, Any], episode_start: np.ndarray
    ) -> np.ndarray:
        """tau / torque_limit (N, 2n) from ``info["full_obs"]`` (N, 15+9n): one ``predict``
        on the batch (the same numpy operations per row as :meth:`act`)."""
        fo = np.asarray(info["full_obs"], dtype=float)
        es = np.asarray(episode_start, dtype=bool)
        tau, _ = self.controller.predict(fo, episode_start=es)
        return np.asarray(tau, dtype=float) / self._lim


def _rows_predict(model: Any, o: np.ndarray) -> np.ndarray:
    """``model.predict(o, deterministic=True)`` (N, A) float64 with every ``nn.Linear`` of
    the policy applied to one row at a time, as in a prediction for that row alone (the
    other layers of an SB3 MLP, activations and the action post-processing, are
    elementwise: the same per row whatever the batch)."""
    import torch as th
    from torch import nn

    def rowwise(mod: nn.Linear, inp: tuple, out: th.Tensor) -> th.Tensor | None:
        x = inp[0]
        if x.dim() != 2 or len(x) == 1:
            return None
        return th.cat(
            [nn.functional.linear(x[i : i + 1], mod.weight, mod.bias) for i in range(len(x))]
        )

    hooks = [
        m.register_forward_hook(rowwise) for m in model.policy.modules() if type(m) is nn.Linear
    ]
    try:
        a, _ = model.predict(o, deterministic=True)
    finally:
        for h in hooks:
            h.remove()
    return np.asarray(a, dtype=np.float64)


def make_controller(name: str, task: str, dt: float, params: Any = None, lam: float = 1.0) -> Any:
    """The reference controller ``name`` for ``task`` (the name's gain set: paper gains
    unless it ends in ``-tuned`` / ``@tuned``; the IFC Omega of the task or the tuned one).

    ``name``: one of :data:`CONTROLLER_NAMES` (the CLI's spellings, aliases in
    :data:`owmr_gym.controllers.ALIASES`) or any name of the controller grammar
    (``pdplus+ifc``, ``invdyn+ifc-est``, ``+nsa``, ...). ``null-space`` (``+nsa``) wraps
    the task's motion controller (PD+ for regulation, inverse dynamics for tracking, no
    IFC) in :class:`baselines.NullSpaceAllocation` with ``lam``.
    """
    import baselines  # noqa: F401  (registers the reference controllers)
    from owmr_gym import controllers

    check_task(task)
    spec = controllers.parse(name, task)
    nsa = {"lam": lam} if spec.modifier == "nsa" else {}
    return controllers.make(spec.name, task=task, params=params, dt=dt, **nsa)


class AgentPolicy(Policy):
    """A stable-baselines3 model with frozen VecNormalize statistics (or none).

    Acts on the env observation, deterministic. ``vecnorm`` is a
    :class:`agents.vecnorm.NormStats` (or None); ``config`` is the training metadata
    (``config.json``; may be empty for a bare SB3/zoo model). ``env_id`` is the id
    the agent was trained on (None if unknown).

    Batched (:meth:`act_batch`). ``exact_batch`` (default): the network's linear layers
    run on one row at a time, as in :meth:`act`: torch's float32 matrix products round
    differently for different batch sizes, and a closed loop amplifies a last-bit change
    of the action (measured: up to 2e-3 on a regulation return over 1000 steps), so only
    row-by-row products give the serial results bit for bit (exact for networks of
    ``nn.Linear`` layers and elementwise activations: every SB3 MLP policy).
    ``exact_batch=False``: one forward for the whole batch (several times cheaper per
    row), results equal to the serial ones up to that rounding.

    Frame stacking: ``frame_stack`` (default: the one the config records,
    :func:`agents.modelfile.frame_stack_of`; 1 for a bare model) K > 1 makes the policy
    keep, per episode, the stack SB3's ``VecFrameStack`` fed the model in training
    (outside VecNormalize, as rl_zoo3): the last K normalised observations side by side
    on the last axis, oldest first, in the dtype of the model's observation space. At an
    episode's start (``reset()``, or ``episode_start`` true for that row) the stack is
    zeros with the first observation placed last (SB3's ``StackedObservations.reset``);
    each step shifts it by one observation and places the new one last
    (``StackedObservations.update``). :meth:`act_batch` keeps one stack per row, each
    restarting at its own episode start.
    """

    kind = "agent"
    batched = True

    def __init__(
        self,
        model: Any,
        vecnorm: Any = None,
        config: dict | None = None,
        name: str = "agent",
        *,
        exact_batch: bool = True,
        frame_stack: int | None = None,
    ) -> None:
        if not isinstance(exact_batch, bool):
            raise ValueError(f"exact_batch must be True or False, got {exact_batch!r}")
        self.exact_batch = exact_batch
        self.model = model
        if vecnorm is not None and not isinstance(vecnorm, NormStats):
            vecnorm = NormStats.from_vecnormalize(vecnorm)  # an SB3 VecNormalize
        self.vecnorm = vecnorm
        self.config = dict(config or {})
        if frame_stack is None:
            self.frame_stack = frame_stack_of(self.config)
        else:
            self.frame_stack = check_frame_stack(frame_stack)
        self.config["frame_stack"] = self.frame_stack
        self._stack: np.ndarray | None = None  # (N, ..., K*D): the episodes' histories
        self.name = name
        self.env_id = self.config.get("env_id") or None
        kw = self.config.get("env_kwargs", {}) or {}
        self.env_kwargs = {k: v for k, v in kw.items() if k in INTERFACE_KEYS}
        self.env_kwargs.setdefault("action_mode", "torque")

    def check_env(self, env: Any) -> None:
        from gymnasium import spaces

        ms, es = self.model.observation_space, env.observation_space
        trained_for = self.env_id or "another env"
        env_id = env.spec.id if env.spec is not None else None
        if self.env_id and env_id and self.env_id != env_id:
            same_task = any(self.env_id in env_ids(t) and env_id in env_ids(t) for t in TASKS)
            if not same_task:  # another version of the same task is a choice (env_id=...)
                raise ValueError(
                    f"policy {self.name!r} was trained for {self.env_id}, not {env_id}"
                )
        k = self.frame_stack
        want = (*es.shape[:-1], es.shape[-1] * k) if es.shape else es.shape
        if not isinstance(ms, spaces.Box) or ms.shape != want:
            stacked = f" ({k} stacked: {want})" if k > 1 else ""
            hint = ""
            shape = getattr(ms, "shape", None)
            if isinstance(ms, spaces.Box) and shape and es.shape and shape[:-1] == es.shape[:-1]:
                ratio, rem = divmod(shape[-1], es.shape[-1])
                if rem == 0 and ratio != k:  # it looks frame-stacked another way
                    hint = (
                        f"; the model's input is {ratio} of this env's observations side by "
                        f"side, but it records frame_stack {k}"
                    )
            raise ValueError(
                f"policy {self.name!r} was trained for {trained_for} with observations of shape "
                f"{getattr(ms, 'shape', ms)}; this env ({env_id or '?'}) has {es.shape}"
                f"{stacked}{hint}"
            )
        ma, ea = self.model.action_space, env.action_space
        if getattr(ma, "shape", None) != ea.shape:
            raise ValueError(
                f"policy {self.name!r} has actions of shape {getattr(ma, 'shape', ma)}; "
                f"this env has {ea.shape}"
            )
        if self.vecnorm is not None and self.vecnorm.norm_obs:
            if np.shape(self.vecnorm.obs_rms.mean) != es.shape:
                raise ValueError(
                    f"the VecNormalize statistics of {self.name!r} have shape "
                    f"{np.shape(self.vecnorm.obs_rms.mean)}; the env's observations {es.shape}"
                )

    def reset(self) -> None:
        """Forget the observation history: the next step starts every stack afresh."""
        self._stack = None

    def _stacked(self, o: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        """The stacks (N, ..., K*D) after adding the normalised observations ``o`` (N, ..., D)
        (VecFrameStack's arithmetic: zeros at an episode start, shift, new one last)."""
        k, d = self.frame_stack, o.shape[-1]
        shape = (*o.shape[:-1], d * k)
        if self._stack is None or self._stack.shape != shape:
            dtype = getattr(self.model.observation_space, "dtype", None)
            dtype = o.dtype if dtype is None else dtype  # VecFrameStack's: the space's
            self._stack = np.zeros(shape, dtype=dtype)
        stack = np.roll(self._stack, -d, axis=-1)  # a new array: the one returned stays as is
        stack[np.asarray(episode_start, dtype=bool)] = 0
        stack[..., -d:] = o
        self._stack = stack
        return stack

    def act(self, obs: np.ndarray, info: dict[str, Any], episode_start: bool) -> np.ndarray:
        o = np.asarray(obs)[None]
        if self.vecnorm is not None:
            o = self.vecnorm.normalize_obs(o)
        if self.frame_stack > 1:
            o = self._stacked(o, np.array([episode_start]))
        a, _ = self.model.predict(o, deterministic=True)
        return np.asarray(a, dtype=np.float64)[0]

    def act_batch(
        self, obs: np.ndarray, info: dict[str, Any], episode_start: np.ndarray
    ) -> np.ndarray:
        """Deterministic actions (N, A) for observations (N, D) (see the class docstring
        for ``exact_batch``)."""
        o = np.asarray(obs)
        if self.vecnorm is not None:
            o = self.vecnorm.normalize_obs(o)  # elementwise: the same per row
        if self.frame_stack > 1:
            o = self._stacked(o, episode_start)  # one stack per row
        if not self.exact_batch:
            a, _ = self.model.predict(o, deterministic=True)
            return np.asarray(a, dtype=np.float64)
        from torch import nn

        if isinstance(getattr(self.model, "policy", None), nn.Module):
            return _rows_predict(self.model, o)
        rows = [self.model.predict(o[i : i + 1], deterministic=True)[0] for i in range(len(o))]
        return np.concatenate([np.asarray(r, dtype=np.float64) for r in rows])  # any other model


def resolve_policy(
    policy: object,
    task: str,
    dt: float,
    params: Any = None,
    lam: float | None = None,
    *,
    allow_pickle: bool = False,
) -> Policy:
    """A :class:`Policy` from a name, a path, a Policy, a controller or an SB3 model.

    Names: see :data:`POLICY_NAMES`; an algorithm's name (``ppo``, ``sac``, ...) loads
    its pretrained agent of ``task`` from :data:`PRETRAINED_DIR` (checksums verified).
    ``lam`` is only for ``null-space``; ``allow_pickle``: see :func:`load_agent`.
    """
    check_task(task)
    if isinstance(policy, Policy):
        return policy
    if lam is not None and not is_nsa(policy):
        raise ValueError("--lambda (lam) applies only to the null-space policy (+nsa)")
    if isinstance(policy, str | Path):
        s = str(policy)
        if s in AGENT_NAMES or Path(s).exists():
            pass
        elif is_controller_name(s):
            ctrl = make_controller(s, task, dt, params, 1.0 if lam is None else lam)
            label = s if not is_nsa(s) else f"{s}(lambda={1.0 if lam is None else lam:g})"
            return ControllerPolicy(ctrl, label)
        if s in AGENT_NAMES:
            d = PRETRAINED_DIR / task / s
            if not (d / MODEL_FILE).is_file():
                raise FileNotFoundError(
                    f"no pretrained {ALGOS[s].label} agent for {task} (looked in {d}); "
                    f"train one with: owmr train --task {task} --algo {s}"
                )
            return load_agent(d, name=s, allow_pickle=allow_pickle)
        looks_like_path = any(c in s for c in "/\\.") or Path(s).exists()
        if not looks_like_path:
            raise ValueError(
                f"unknown policy {s!r}; allowed: {', '.join(POLICY_NAMES)}, any name of "
                "the controller grammar (<motion>[+<modifier>][@tuned], e.g. invdyn+ifc@tuned) "
                "or a path to a saved model"
            )
        return load_agent(s, allow_pickle=allow_pickle)
    if hasattr(policy, "predict") and hasattr(policy, "integrator_sizes"):
        return ControllerPolicy(policy)  # a baselines controller
    if hasattr(policy, "predict") and hasattr(policy, "policy"):
        return AgentPolicy(policy, None, {}, name=type(policy).__name__)  # a bare SB3 model
    raise ValueError(
        f"cannot use {type(policy).__name__} as a policy: give a name "
        f"({', '.join(POLICY_NAMES)}), a model path, a baselines controller or an SB3 model"
    )
