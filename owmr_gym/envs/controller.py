"""The residual action mode's reference controller: which one, its checks, and how it is made.

This is the env's one seam to the reference controllers; everything about the
``controller=``, ``ifc=`` and ``controller_kwargs=`` keywords lives here. Names
follow the one controller grammar of :mod:`owmr_gym.controllers` (``pdplus``,
``invdyn``, with a modifier such as ``+ifc``; the old ``inverse_dynamics`` is an
alias); the controller is built by the factory registered for its motion, so
this package never imports the package that implements the controllers.
``controller=`` may also be a controller object (``reset()`` and ``predict()``),
used as given.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import controllers
from ..control_law import LawSpec
from ..tasks import check_task

__all__ = [
    "CONTROLLERS",
    "check_controller",
    "check_controller_kwargs",
    "check_ifc",
    "controller_law",
    "controller_spec",
    "make_blend_controller",
    "make_controller",
]

#: the canonical controller names (more with a registered motion: controllers.names())
CONTROLLERS = controllers.names()


def _is_object(v: object) -> bool:
    return callable(getattr(v, "predict", None)) and callable(getattr(v, "reset", None))


def check_controller(v: object, task: str) -> Any:
    """The canonical controller name (the task's default motion controller for None),
    or ``v`` itself if it is a controller object (``predict`` and ``reset``)."""
    if v is None:
        return check_task(task).controller
    if _is_object(v):
        return v
    if not isinstance(v, str):
        raise ValueError(
            "controller must be a controller name (e.g. 'pdplus', 'invdyn+ifc'), None or an "
            f"object with predict() and reset(), got {type(v).__name__}"
        )
    return controllers.canonical(v, task)


def check_controller_kwargs(v: object) -> dict:
    """``controller_kwargs`` as a dict, without the keys the env sets itself."""
    ckw = v or {}
    if not isinstance(ckw, dict):
        raise ValueError(f"controller_kwargs must be a dict or None, got {type(ckw).__name__}")
    for bad in ("params", "ifc", "dt"):
        if bad in ckw:
            raise ValueError(
                f"controller_kwargs must not contain {bad!r}; the env sets it "
                "(use the env's params=, ifc= and dt= keywords)"
            )
    return dict(ckw)


def check_ifc(v: object) -> object:
    """``ifc``: True (the task's Omega), False, or an IFC gains object (its class is the
    controller package's; checked by the factory when the controller is made)."""
    if isinstance(v, bool | np.bool_):
        return bool(v)
    if not hasattr(v, "Omega"):
        raise ValueError(f"ifc must be True, False or an IFC gains object (IFCGains), got {v!r}")
    return v


def make_controller(cfg: Any) -> Any:
    """The residual mode's reference controller for ``cfg`` (an ``EnvConfig``).

    ``ifc=True`` or gains add ``+ifc`` to a name without an IFC modifier (gains replace
    the task's Omega); ``ifc=False`` leaves the name as it is. A controller object is
    used as given (then ``ifc`` and ``controller_kwargs`` must be left at their defaults
    and its ``dt``, if it has one, must be the env's).
    """
    if not isinstance(cfg.controller, str):
        ctrl = cfg.controller
        if cfg.ifc is not False or cfg.controller_kwargs:
            raise ValueError(
                "with a controller object, leave ifc= and controller_kwargs= at their "
                "defaults (configure the object itself)"
            )
        dt = getattr(ctrl, "dt", cfg.dt)
        if abs(dt - cfg.dt) > 1e-12:
            raise ValueError(
                f"the controller object has dt = {dt} s but the env's control period is {cfg.dt} s"
            )
        return ctrl
    spec = controller_spec(cfg.controller, cfg.ifc, cfg.task)
    options = dict(cfg.controller_kwargs)
    if cfg.ifc is not False and cfg.ifc is not True:
        options["ifc"] = cfg.ifc
    return controllers.make(spec.name, task=cfg.task, params=cfg.params, dt=cfg.dt, **options)


def make_blend_controller(cfg: Any) -> Any:
    """The second reference controller of ``residual_space="blend"`` (``cfg.blend_controller``,
    a canonical name), or None without a blend; ``ifc=`` and ``controller_kwargs`` are the
    first controller's."""
    if cfg.action_mode != "residual" or cfg.blend_controller is None:
        return None
    return controllers.make(cfg.blend_controller, task=cfg.task, params=cfg.params, dt=cfg.dt)


def controller_spec(name: str | None, ifc: object, task: str) -> controllers.ControllerSpec:
    """The parsed controller the residual mode builds from ``controller=name`` (None: the
    task's default motion) and ``ifc=`` (True or gains add ``+ifc`` to a name without an
    IFC modifier). A searched gain set (``@tuned``, ``@field``) has its own IFC variant,
    whose Omega was searched with its gains: ``ifc=`` with such a name is an error that
    names that variant (it used to run the paper's gains, silently)."""
    spec = controllers.parse(name or check_task(task).controller, task)
    if ifc is False or ifc is None or spec.ifc:
        return spec
    if spec.modifier:
        raise ValueError(f"ifc= cannot be combined with the controller {spec.name!r}")
    if spec.gains != "paper":
        alt = controllers.ControllerSpec(spec.motion, "ifc", spec.gains).name
        raise ValueError(
            f"ifc= cannot be combined with the {spec.gains!r} gain set of {spec.name!r}: "
            f"name its IFC variant, controller={alt!r} (gains and Omega searched together), "
            "and leave ifc= at False"
        )
    return controllers.ControllerSpec(spec.motion, "ifc")


def controller_law(ctrl: Any) -> LawSpec | None:
    """The law of the residual controller ``ctrl`` as data, or None (no compiled twin).

    An object whose ``law()`` returns an :class:`~owmr_gym.control_law.LawSpec` keeps its
    integrators in the env (``predict(obs, state=packed, episode_start=...)`` returns the
    new packed state; ``baselines.Controller`` does) and, where the plant allows, runs
    compiled inside the fused step (``envs/_fusedmap.py``). Any other object is called as
    ``predict(obs, episode_start=...)`` and keeps its own state.
    """
    law = getattr(ctrl, "law", None)
    spec = law() if callable(law) else None
    return spec if isinstance(spec, LawSpec) else None
