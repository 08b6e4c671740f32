"""The agent rows of ``owmr compare``: their labels and the interface ``results.json``
records for each (what was trained, on what, with which base controller), and the fields
that make training seeds one configuration."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from owmr_gym.controllers import canonical

from .policies import AgentPolicy

__all__ = [
    "INTERFACE_SCHEMA",
    "CONFIGURATION_FIELDS",
    "agent_interface",
    "residual_controller",
    "agent_label",
    "agent_configuration",
    "default_base_label",
]

#: version of the agent interface that ``results.json`` records per agent row (bumped when
#: its fields change; ``docs/benchmark/make_page.py`` refuses files without it)
INTERFACE_SCHEMA = 1
#: the interface fields that define an agent configuration: agents equal in all of them are
#: training seeds of one configuration and form one aggregate row
CONFIGURATION_FIELDS = (
    "algo",
    "action_mode",
    "controller",
    "residual_space",
    "residual_scale",
    "residual_base",
    "blend_controller",
    "hyperparams",
    "frame_stack",
    "trained_env_id",
)


def residual_controller(env_kwargs: dict[str, Any], task: str) -> str:
    """The canonical name of the controller a residual agent's env adds its action to,
    from the agent's env keywords ``controller`` (None: the task's default motion) and
    ``ifc``, as :func:`owmr_gym.envs.controller.make_controller` builds it."""
    from owmr_gym.envs.controller import controller_spec

    return controller_spec(env_kwargs.get("controller"), env_kwargs.get("ifc", False), task).name


def agent_interface(pol: AgentPolicy, task: str, source: object = None) -> dict[str, Any]:
    """What an agent row of ``results.json`` records about the agent (``interface``):

    ``algo``; ``action_mode``; residual mode: ``controller`` (canonical name of the base
    controller, :func:`residual_controller`), ``residual_space`` (``"full"``,
    ``"null"``, ``"cap"`` or ``"blend"``), ``residual_scale``, ``residual_base`` (``"raw"``
    or ``"clipped"``) and ``blend_controller`` (a blend's second controller, canonical; None
    in the other spaces) (all None in the other modes); ``hyperparams`` (the
    stem of the hyperparameter file, the ``[...]`` of the label) and ``hyperparams_file``;
    ``frame_stack`` (observations the policy sees side by side, 1: none);
    ``trained_env_id``; the training ``seed``; ``timesteps`` (the run's budget) and
    ``model_timesteps`` (the steps the scored model had trained, from the model);
    ``env_kwargs`` (the agent's interface keywords as trained); ``configuration`` (the
    label up to the seed); ``source`` (the model given to compare). Unknown: None."""
    kw = dict(pol.env_kwargs)
    mode = kw.get("action_mode", "torque")
    hp = pol.config.get("hyperparams_file")
    steps = getattr(getattr(pol, "model", None), "num_timesteps", None)
    residual = mode == "residual"
    return {
        "algo": str(pol.config.get("algo") or "agent").lower(),
        "action_mode": mode,
        "controller": residual_controller(kw, task) if residual else None,
        "residual_space": kw.get("residual_space", "full") if residual else None,
        "residual_scale": float(kw.get("residual_scale", 1.0)) if residual else None,
        "residual_base": kw.get("residual_base", "raw") if residual else None,
        "blend_controller": (
            canonical(kw["blend_controller"], task)
            if residual and kw.get("blend_controller")
            else None
        ),
        "hyperparams": Path(hp).stem if hp else None,
        "hyperparams_file": str(hp) if hp else None,
        "frame_stack": int(getattr(pol, "frame_stack", 1)),
        "trained_env_id": pol.env_id,
        "seed": pol.config.get("seed"),
        "timesteps": pol.config.get("timesteps"),
        "model_timesteps": None if steps is None else int(steps),
        "env_kwargs": kw,
        "configuration": agent_configuration(pol, task),
        "source": None if source is None else str(source),
        "aggregate": None,
    }


def agent_label(pol: AgentPolicy, task: str, env_id: str | None = None) -> str:
    """Table label of an agent: its configuration (:func:`agent_configuration`), seed,
    and the env it was trained on when that is not the comparison's."""
    seed = pol.config.get("seed", "?")
    other = ""
    if env_id and pol.env_id and pol.env_id != env_id:
        other = f", trained on {pol.env_id.split('/')[-1]}"
    return f"{agent_configuration(pol, task)} (seed {seed}{other})"


def default_base_label(task: str) -> str:
    """How a label names the residual base of an agent whose env was given no
    ``controller=``: the task's default motion (:attr:`owmr_gym.tasks.TaskSpec.controller`)
    as the env keyword of v0 / v1 spelled it, its underscore alias in
    :data:`owmr_gym.controllers.ALIASES` (``inverse_dynamics`` for ``invdyn``), else its
    canonical name (``pdplus``); :func:`agent_configuration` writes "_" as "-". Derived, so
    the labels of agents trained with the default (the shipped SAC agents) stay as they
    were without a second list of names here."""
    from owmr_gym.controllers import ALIASES
    from owmr_gym.tasks import check_task

    motion = check_task(task).controller
    legacy = [old for old, canon in ALIASES.items() if canon == motion and "_" in old]
    return legacy[0] if legacy else motion


def agent_configuration(pol: AgentPolicy, task: str) -> str:
    """An agent configuration's label: algorithm, action mode (residual: its base
    controller, as the agent's env keyword ``controller`` spells it, or
    :func:`default_base_label`), the stem of the hyperparameter file it was trained with,
    in brackets."""
    mode = pol.env_kwargs.get("action_mode", "torque")
    if mode == "residual":  # name the reference controller the residual is added to
        base = pol.env_kwargs.get("controller") or default_base_label(task)
        ifc = "+ifc" if pol.env_kwargs.get("ifc") else ""
        space = pol.env_kwargs.get("residual_space", "full")
        scale = pol.env_kwargs.get("residual_scale", 1.0)
        scale = "" if scale == 1.0 else f" x{scale:g}"
        base = f"{base.replace('_', '-')}{ifc}"
        if space == "blend":  # residual_scale does not enter a blend
            mode = f"blend of {base} and {pol.env_kwargs.get('blend_controller')}"
        elif space == "cap":
            mode = f"torque cap{scale} on {base}"
        else:
            mode = f"{'null-space ' if space == 'null' else ''}residual{scale} on {base}"
    hp = pol.config.get("hyperparams_file")
    conf = f" [{Path(hp).stem}]" if hp else ""
    return f"{pol.config.get('algo', 'agent').upper()} {mode}{conf}"
