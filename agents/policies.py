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
  ``VecNormalize`` statistics and acts on the observation (deterministic).

:func:`resolve_policy` turns a name (``pd-plus``, ``pd-plus-ifc``,
``inverse-dynamics``, ``inverse-dynamics-ifc``, ``null-space``, ``ppo``, ``sac``)
or a path to a saved model into a policy. Torch and stable-baselines3 are
imported only when an agent is loaded.
"""

from __future__ import annotations

import json
import pickle
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "CONTROLLER_NAMES",
    "AGENT_NAMES",
    "POLICY_NAMES",
    "TASKS",
    "ENV_IDS",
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
#: the agents' env ids: v0 (RK4 x 4), the version the pretrained agents were trained and
#: benchmarked on; v1 differs only in its adaptive integration (README, "Versions")
ENV_IDS = {"regulation": "owmr_gym/Regulation-v0", "tracking": "owmr_gym/Tracking-v0"}


def gym_make(env_id: str, **kwargs: Any) -> Any:
    """``gym.make`` for :data:`ENV_IDS`, without Gymnasium's "out of date" notice for
    v0: the agents use v0 on purpose (every other warning is left alone)."""
    import warnings

    import gymnasium as gym

    import owmr_gym  # noqa: F401  (registers the ids)

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*is out of date", category=DeprecationWarning)
        return gym.make(env_id, **kwargs)


#: the CLI's controller spellings (aliases of the grammar of owmr_gym.controllers)
CONTROLLER_NAMES = (
    "pd-plus",
    "pd-plus-ifc",
    "inverse-dynamics",
    "inverse-dynamics-ifc",
    "null-space",
)
AGENT_NAMES = ("ppo", "sac")
POLICY_NAMES = CONTROLLER_NAMES + AGENT_NAMES
#: env keyword arguments that define how a policy talks to the env (kept from a
#: trained agent's config); everything else (physics, reward, safe set) is the
#: evaluation's and identical for every policy
INTERFACE_KEYS = (
    "action_mode",
    "controller",
    "ifc",
    "controller_kwargs",
    "residual_scale",
    "wrench_limit",
    "null_limit",
    "observation_mode",
    "observe_force",
    "force_obs_limit",
)
PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"
MODEL_FILE = "model.zip"
VECNORM_FILE = "vecnormalize.pkl"
CONFIG_FILE = "config.json"


def check_task(task: object) -> str:
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; allowed: {', '.join(TASKS)}")
    return str(task)


class Policy:
    """Interface: ``name``, ``env_kwargs`` (interface keywords), ``reset()``, ``act(obs, info)``."""

    name: str = "policy"
    kind: str = "policy"
    env_kwargs: dict[str, Any]

    def reset(self) -> None:
        """Called before every episode."""

    def act(self, obs: np.ndarray, info: dict[str, Any], episode_start: bool) -> np.ndarray:
        """Normalised action (A,) for the env's action space."""
        raise NotImplementedError

    def check_env(self, env: Any) -> None:
        """Raise ``ValueError`` if this policy cannot act on ``env`` (spaces)."""


class ControllerPolicy(Policy):
    """A :mod:`baselines` controller acting through ``predict`` on ``info["full_obs"]``.

    The env must be in ``"torque"`` action mode; the action is tau / torque_limit
    (unclipped, so the env's saturation count is the controller's).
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


def make_controller(name: str, task: str, dt: float, params: Any = None, lam: float = 1.0) -> Any:
    """The reference controller ``name`` for ``task`` (paper gains; IFC Omega of the task).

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
    """A stable-baselines3 model with frozen ``VecNormalize`` statistics (or none).

    Acts on the env observation, deterministic. ``config`` is the training
    metadata (``config.json``; may be empty for a bare SB3/zoo model).
    """

    kind = "agent"

    def __init__(
        self, model: Any, vecnorm: Any = None, config: dict | None = None, name: str = "agent"
    ) -> None:
        self.model = model
        self.vecnorm = vecnorm
        if vecnorm is not None:
            vecnorm.training = False  # frozen statistics
            vecnorm.norm_reward = False
        self.config = dict(config or {})
        self.name = name
        kw = self.config.get("env_kwargs", {}) or {}
        self.env_kwargs = {k: v for k, v in kw.items() if k in INTERFACE_KEYS}
        self.env_kwargs.setdefault("action_mode", "torque")

    def check_env(self, env: Any) -> None:
        from gymnasium import spaces

        ms, es = self.model.observation_space, env.observation_space
        trained_for = self.config.get("env_id") or "another env"
        env_id = env.spec.id if env.spec is not None else None
        if self.config.get("env_id") and env_id and self.config["env_id"] != env_id:
            raise ValueError(
                f"policy {self.name!r} was trained for {self.config['env_id']}, not {env_id}"
            )
        if not isinstance(ms, spaces.Box) or ms.shape != es.shape:
            raise ValueError(
                f"policy {self.name!r} was trained for {trained_for} with observations of shape "
                f"{getattr(ms, 'shape', ms)}; this env ({env.spec.id if env.spec else '?'}) "
                f"has {es.shape}"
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

    def act(self, obs: np.ndarray, info: dict[str, Any], episode_start: bool) -> np.ndarray:
        o = np.asarray(obs)[None]
        if self.vecnorm is not None:
            o = self.vecnorm.normalize_obs(o)
        a, _ = self.model.predict(o, deterministic=True)
        return np.asarray(a, dtype=np.float64)[0]


def _find_model(path: Path) -> tuple[Path, Path | None, Path | None]:
    """(model zip, vecnormalize.pkl or None, config.json or None) for a file or directory."""
    if path.is_dir():
        zips = [path / MODEL_FILE] if (path / MODEL_FILE).is_file() else sorted(path.glob("*.zip"))
        if not zips:
            raise FileNotFoundError(f"no model (.zip) in directory {path}")
        if len(zips) > 1:
            raise ValueError(
                f"directory {path} holds several models ({', '.join(z.name for z in zips)}); "
                "pass the .zip file"
            )
        model = zips[0]
    else:
        if not path.exists():
            raise FileNotFoundError(f"no such model file: {path}")
        model = path
    d = model.parent
    vn = None
    # owmr train layout (model.zip + vecnormalize.pkl) or rl_zoo3 (<run>/<env>/vecnormalize.pkl)
    for cand in [d / VECNORM_FILE, *sorted(d.glob(f"*/{VECNORM_FILE}"))]:
        if cand.is_file():
            vn = cand
            break
    if vn is None and d.name in ("best", "checkpoints") and (d.parent / VECNORM_FILE).is_file():
        vn = d.parent / VECNORM_FILE
    cfg = d / CONFIG_FILE if (d / CONFIG_FILE).is_file() else None
    if cfg is None and d.name in ("best", "checkpoints") and (d.parent / CONFIG_FILE).is_file():
        cfg = d.parent / CONFIG_FILE
    return model, vn, cfg


def _zoo_config(model: Path) -> dict | None:
    """Training metadata of an rl_zoo3 run (``<run>/<env>/config.yml`` and ``args.yml``)."""
    import yaml

    d = model.parent
    cands = sorted(d.glob("*/config.yml"))
    if not cands:
        return None

    class _Loader(yaml.SafeLoader):
        pass

    def _odict(loader: yaml.SafeLoader, node: yaml.Node) -> dict:
        seq = loader.construct_sequence(node.value[0] if node.value else node, deep=True)
        return {k: v for k, v in seq}

    _Loader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict", _odict)
    try:
        hp = yaml.load(cands[0].read_text(), Loader=_Loader) or {}
        args_file = cands[0].parent / "args.yml"
        args = yaml.load(args_file.read_text(), Loader=_Loader) if args_file.is_file() else {}
    except (yaml.YAMLError, OSError, ValueError, TypeError) as exc:
        raise ValueError(f"corrupt rl_zoo3 config {cands[0]}: {exc}") from exc
    args = args or {}
    return {
        "source": "rl_zoo3",
        "env_id": args.get("env"),
        "algo": args.get("algo"),
        "seed": args.get("seed"),
        "env_kwargs": args.get("env_kwargs") or hp.get("env_kwargs") or {},
    }


def _algo_of(model_path: Path, config: dict) -> str:
    algo = str(config.get("algo", "")).lower()
    if algo in AGENT_NAMES:
        return algo
    try:
        with zipfile.ZipFile(model_path) as z:
            data = json.loads(z.read("data").decode())
    except (zipfile.BadZipFile, KeyError, ValueError, OSError) as exc:
        raise ValueError(
            f"cannot read model file {model_path}: not a stable-baselines3 model ({exc})"
        ) from exc
    pc = data.get("policy_class", {})
    module = str(pc.get("__module__", "")) if isinstance(pc, dict) else ""
    if module.startswith("stable_baselines3.sac"):
        return "sac"
    if "clip_range" in data and "n_epochs" in data:  # PPO's own hyperparameters
        return "ppo"
    raise ValueError(
        f"{model_path} is not a PPO or SAC model (policy from {module or 'unknown module'}); "
        f"supported algorithms: {', '.join(AGENT_NAMES)}"
    )


def load_agent(
    path: str | Path,
    name: str | None = None,
    vecnormalize: str | Path | None = None,
    config_file: str | Path | None = None,
) -> AgentPolicy:
    """Load a saved agent (directory or .zip) with its VecNormalize stats and config.

    The statistics and config are found next to the model (``owmr train`` and
    rl_zoo3 layouts) unless given explicitly (e.g. for a checkpoint).
    Raises ``FileNotFoundError`` for a missing path and ``ValueError`` for a file
    that is not a loadable stable-baselines3 model (or corrupt statistics).
    """
    path = Path(path)
    model_path, vn_path, cfg_path = _find_model(path)
    if vecnormalize is not None:
        vn_path = Path(vecnormalize)
        if not vn_path.is_file():
            raise FileNotFoundError(f"no such VecNormalize file: {vn_path}")
    if config_file is not None:
        cfg_path = Path(config_file)
        if not cfg_path.is_file():
            raise FileNotFoundError(f"no such config file: {cfg_path}")
    config: dict = {}
    if cfg_path is not None:
        try:
            config = json.loads(cfg_path.read_text())
        except (ValueError, OSError) as exc:
            raise ValueError(f"corrupt agent config {cfg_path}: {exc}") from exc
        if not isinstance(config, dict):
            raise ValueError(f"corrupt agent config {cfg_path}: not a JSON object")
    if cfg_path is None:
        config = _zoo_config(model_path) or {}
    algo = _algo_of(model_path, config)
    from ._torch import setup_torch

    setup_torch()
    from stable_baselines3 import PPO, SAC

    cls = {"ppo": PPO, "sac": SAC}[algo]
    try:
        model = cls.load(model_path, device="cpu")
    except Exception as exc:  # SB3 raises many types for a bad file; report it in one line
        raise ValueError(
            f"cannot load {algo.upper()} model {model_path}: {type(exc).__name__}: {exc}"
        ) from exc
    vecnorm = None
    if vn_path is not None:
        from stable_baselines3.common.vec_env import VecNormalize

        try:
            with open(vn_path, "rb") as fh:
                vecnorm = pickle.load(fh)
        except Exception as exc:
            raise ValueError(f"cannot load VecNormalize statistics {vn_path}: {exc}") from exc
        if not isinstance(vecnorm, VecNormalize):
            raise ValueError(f"{vn_path} does not hold VecNormalize statistics")
    config.setdefault("algo", algo)
    return AgentPolicy(model, vecnorm, config, name=name or str(path))


def resolve_policy(
    policy: object, task: str, dt: float, params: Any = None, lam: float | None = None
) -> Policy:
    """A :class:`Policy` from a name, a path, a Policy, a controller or an SB3 model.

    Names: see :data:`POLICY_NAMES`; ``ppo`` / ``sac`` load the pretrained agent
    of ``task`` from :data:`PRETRAINED_DIR`. ``lam`` is only for ``null-space``.
    """
    check_task(task)
    if isinstance(policy, Policy):
        return policy
    if lam is not None and policy != "null-space":
        raise ValueError("--lambda (lam) applies only to the null-space policy")
    if isinstance(policy, str | Path):
        s = str(policy)
        if s in CONTROLLER_NAMES:
            ctrl = make_controller(s, task, dt, params, 1.0 if lam is None else lam)
            label = (
                s if s != "null-space" else f"null-space(lambda={1.0 if lam is None else lam:g})"
            )
            return ControllerPolicy(ctrl, label)
        if s in AGENT_NAMES:
            d = PRETRAINED_DIR / task / s
            if not (d / MODEL_FILE).is_file():
                raise FileNotFoundError(
                    f"no pretrained {s.upper()} agent for {task} (looked in {d}); "
                    f"train one with: owmr train --task {task} --algo {s}"
                )
            return load_agent(d, name=s)
        looks_like_path = any(c in s for c in "/\\.") or Path(s).exists()
        if not looks_like_path:
            raise ValueError(
                f"unknown policy {s!r}; allowed: {', '.join(POLICY_NAMES)} "
                "or a path to a saved model"
            )
        return load_agent(s)
    if hasattr(policy, "predict") and hasattr(policy, "integrator_sizes"):
        return ControllerPolicy(policy)  # a baselines controller
    if hasattr(policy, "predict") and hasattr(policy, "policy"):
        return AgentPolicy(policy, None, {}, name=type(policy).__name__)  # a bare SB3 model
    raise ValueError(
        f"cannot use {type(policy).__name__} as a policy: give a name "
        f"({', '.join(POLICY_NAMES)}), a model path, a baselines controller or an SB3 model"
    )
