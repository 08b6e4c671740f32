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
``inverse-dynamics``, ``inverse-dynamics-ifc``, ``null-space``, their tuned twins
``pd-plus-tuned`` ... ``inverse-dynamics-ifc-tuned``, any other name of the controller
grammar of :mod:`owmr_gym.controllers` such as ``invdyn+ifc-est@tuned``, ``ppo``,
``sac``) or a path to a saved model into a policy. Torch and stable-baselines3 are
imported only when an agent is loaded.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from owmr_gym.envs.config import RESIDUAL_ONLY
from owmr_gym.tasks import TASKS as TASK_SPECS

from .manifest import PRETRAINED_DIR, is_shipped, verify_shipped
from .runs import CONFIG_FILE, MODEL_FILE, model_files
from .vecnorm import STATS_FILE, NormStats, load_stats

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


#: the CLI's controller spellings (aliases of the grammar of owmr_gym.controllers)
CONTROLLER_NAMES = (
    "pd-plus",
    "pd-plus-ifc",
    "inverse-dynamics",
    "inverse-dynamics-ifc",
    "null-space",
    "pd-plus-tuned",
    "pd-plus-ifc-tuned",
    "inverse-dynamics-tuned",
    "inverse-dynamics-ifc-tuned",
)
AGENT_NAMES = ("ppo", "sac")
POLICY_NAMES = CONTROLLER_NAMES + AGENT_NAMES
#: env keyword arguments that define how a policy talks to the env (kept from a
#: trained agent's config); everything else (physics, reward, safe set) is the
#: evaluation's and identical for every policy
INTERFACE_KEYS = (
    "action_mode",
    *RESIDUAL_ONLY,  # controller, ifc, controller_kwargs, residual_space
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
    """

    kind = "agent"

    def __init__(
        self, model: Any, vecnorm: Any = None, config: dict | None = None, name: str = "agent"
    ) -> None:
        self.model = model
        if vecnorm is not None and not isinstance(vecnorm, NormStats):
            vecnorm = NormStats.from_vecnormalize(vecnorm)  # an SB3 VecNormalize
        self.vecnorm = vecnorm
        self.config = dict(config or {})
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
        if not isinstance(ms, spaces.Box) or ms.shape != es.shape:
            raise ValueError(
                f"policy {self.name!r} was trained for {trained_for} with observations of shape "
                f"{getattr(ms, 'shape', ms)}; this env ({env_id or '?'}) has {es.shape}"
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
        "hyperparams": {"normalize": hp.get("normalize", False)},
    }


def _zip_data(model_path: Path) -> dict:
    """The JSON ``data`` of an SB3 model file (read as text: nothing unpickled)."""
    try:
        with zipfile.ZipFile(model_path) as z:
            data = json.loads(z.read("data").decode())
    except (zipfile.BadZipFile, KeyError, ValueError, OSError) as exc:
        raise ValueError(
            f"cannot read model file {model_path}: not a stable-baselines3 model ({exc})"
        ) from exc
    if not isinstance(data, dict):
        raise ValueError(f"cannot read model file {model_path}: not a stable-baselines3 model")
    return data


def _policy_kwargs(config: dict) -> dict | None:
    """The training's policy keywords from a config (the zoo string parsed), or None."""
    pk = (config.get("hyperparams") or {}).get("policy_kwargs")
    if isinstance(pk, str):
        from .kwargs import parse_kwargs

        pk = parse_kwargs(pk, "policy_kwargs")
    return pk if isinstance(pk, dict) else None


def _zip_algo(model_path: Path) -> str:
    """The algorithm of an SB3 model file, read from its JSON ``data`` (nothing unpickled)."""
    data = _zip_data(model_path)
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


def _algo_of(model_path: Path, config: dict, cfg_path: Path | None = None) -> str:
    """The model file's algorithm; ``ValueError`` if its config names another one."""
    algo = _zip_algo(model_path)
    said = str(config.get("algo") or "").lower()
    if said and said != algo:
        raise ValueError(
            f"{cfg_path or 'the config'} is for {said.upper()} but {model_path} is a "
            f"{algo.upper()} model: they belong to different runs"
        )
    return algo


def normalization(config: dict) -> bool | None:
    """Whether the run behind ``config`` normalised observations (None if it does not say)."""
    norm = config.get("normalize")
    if norm is None:  # runs of earlier versions and rl_zoo3: the hyperparameter entry
        hp = config.get("hyperparams")
        if not isinstance(hp, dict) or "normalize" not in hp:
            return None
        norm = hp["normalize"]
        if isinstance(norm, str):
            from .kwargs import parse_kwargs

            norm = parse_kwargs(norm, "normalize")
    if isinstance(norm, dict):
        return bool(norm.get("norm_obs", True))
    return bool(norm)


def load_agent(
    path: str | Path,
    name: str | None = None,
    vecnormalize: str | Path | None = None,
    config_file: str | Path | None = None,
    *,
    allow_pickle: bool = False,
) -> AgentPolicy:
    """Load a saved agent (directory or .zip) with its own VecNormalize stats and config.

    The statistics and config are the ones saved with the model
    (:func:`agents.runs.model_files`: a checkpoint's own, never the run's final ones)
    unless given explicitly. A model whose config says it was trained with
    normalised observations but whose statistics are missing is refused.
    A ``model.zip`` is a pickle-bearing format (stable-baselines3 unpickles some of
    its fields): without ``allow_pickle`` those fields are rebuilt from the file's
    readable data instead (:mod:`agents.sb3load`; models with custom policy classes
    or spaces are refused), and legacy ``vecnormalize*.pkl`` statistics are refused.
    ``allow_pickle`` lets SB3 unpickle both: trusted files only. Shipped agents
    (inside ``agents/pretrained``) are checked against the SHA-256 sums of its
    ``MANIFEST.json`` first.

    Raises ``FileNotFoundError`` for a missing path and ``ValueError`` for a file
    that is not a loadable stable-baselines3 model, a corrupt or missing companion
    file, or a checksum mismatch.
    """
    path = Path(path)
    model_path, vn_path, cfg_path = model_files(path)
    if vecnormalize is not None:
        vn_path = Path(vecnormalize)
        if not vn_path.is_file():
            raise FileNotFoundError(f"no such VecNormalize file: {vn_path}")
    if config_file is not None:
        cfg_path = Path(config_file)
        if not cfg_path.is_file():
            raise FileNotFoundError(f"no such config file: {cfg_path}")
    if is_shipped(model_path):
        verify_shipped([f for f in (model_path, vn_path, cfg_path) if f is not None])
    if model_path.parent.name == "checkpoints" and cfg_path is None:
        raise ValueError(
            f"checkpoint {model_path} has no config (neither its own nor the run's "
            f"{CONFIG_FILE}): cannot tell which env interface it was trained with; pass "
            "config_file= explicitly"
        )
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
    algo = _algo_of(model_path, config, cfg_path)
    if vn_path is None and normalization(config):
        raise ValueError(
            f"{model_path} was trained with normalised observations ({cfg_path or 'config'}) "
            "but its own VecNormalize statistics are missing: refusing to score it without "
            "them"
        )
    vecnorm = load_stats(vn_path, allow_pickle=allow_pickle) if vn_path is not None else None
    from ._torch import setup_torch

    setup_torch()
    from stable_baselines3 import PPO, SAC

    cls = {"ppo": PPO, "sac": SAC}[algo]
    custom = None
    if not allow_pickle:  # rebuild every pickled field from readable data (agents.sb3load)
        from .sb3load import safe_objects

        custom = safe_objects(_zip_data(model_path), algo, model_path, _policy_kwargs(config))
    try:
        model = cls.load(model_path, device="cpu", custom_objects=custom)
    except Exception as exc:  # SB3 raises many types for a bad file; report it in one line
        raise ValueError(
            f"cannot load {algo.upper()} model {model_path}: {type(exc).__name__}: {exc}"
        ) from exc
    config.setdefault("algo", algo)
    return AgentPolicy(model, vecnorm, config, name=name or str(path))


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

    Names: see :data:`POLICY_NAMES`; ``ppo`` / ``sac`` load the pretrained agent
    of ``task`` from :data:`PRETRAINED_DIR` (checksums verified). ``lam`` is only for
    ``null-space``; ``allow_pickle``: see :func:`load_agent`.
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
                    f"no pretrained {s.upper()} agent for {task} (looked in {d}); "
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
