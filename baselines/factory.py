"""The reference controllers behind the controller grammar of :mod:`owmr_gym.controllers`.

:func:`build` turns a parsed name (``pdplus+ifc``, ``invdyn+nsa``, ...) into a
controller with the gains of the task's section; :func:`register_controllers`
registers it for both motions. It runs when :mod:`baselines` is imported and, through
the ``owmr_gym.controllers`` entry point of the installed project, when the env's
residual mode asks for a controller before anything imported :mod:`baselines`.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from owmr_gym import controllers
from owmr_gym.controllers import ControllerSpec
from owmr_gym.params import RobotParams

from .base import Controller
from .gains import IFCGains
from .nullspace import DEFAULT_LAMBDA, NullSpaceAllocation
from .tasks import MOTION_CLASSES, ifc_gains

__all__ = ["build", "register_controllers"]


def build(
    spec: ControllerSpec | str,
    *,
    task: str,
    params: RobotParams | None = None,
    dt: float = 0.01,
    ifc: IFCGains | None = None,
    lam: Any = None,
    **kwargs: Any,
) -> Controller:
    """The controller ``spec`` for ``task``.

    Modifiers: ``+ifc`` adds the IFC (eq. 19) with ``ifc`` or, by default, the task's
    Omega (:func:`baselines.tasks.ifc_gains`); ``+ifc-est`` the same fed the eq. (7)
    estimate; ``+ifc-dec`` the same with ``integral_subspace="controllable"`` and
    ``torque_subspace="null"``; ``+nsa`` wraps the motion controller in
    :class:`NullSpaceAllocation` with weight ``lam`` (default :data:`DEFAULT_LAMBDA`).
    ``kwargs`` go to the motion controller's constructor (e.g. ``gains=``,
    ``torque_cap=``). The searched gain sets (``@tuned``, ``@field``, ``@fieldcap``) take the
    gains and Omega from :func:`baselines.tuning.tuned_gains`, and a capped one
    (``@fieldcap``) its output cap from :func:`baselines.tuning.tuned_torque_cap`.
    """
    if not isinstance(spec, ControllerSpec):
        spec = controllers.parse(spec, task)
    if spec.motion not in MOTION_CLASSES:
        raise ValueError(
            f"baselines builds the motions {', '.join(map(repr, MOTION_CLASSES))}, "
            f"not {spec.motion!r}"
        )
    if ifc is not None and not spec.ifc:
        raise ValueError(
            f"ifc= (IFC gains) applies only to a controller with an IFC modifier "
            f"('+ifc', '+ifc-est', '+ifc-dec'), not to {spec.name!r}"
        )
    if ifc is not None and not isinstance(ifc, IFCGains):
        raise ValueError(f"ifc must be a baselines.IFCGains, got {type(ifc).__name__}")
    if lam is not None and spec.modifier != "nsa":
        raise ValueError(
            f"lam (the null-space weight) applies only to '+nsa', not to {spec.name!r}"
        )
    if spec.gains in controllers.SEARCHED_GAIN_SETS:
        if spec.modifier not in ("", "ifc"):
            raise ValueError(
                f"@{spec.gains} gains exist for each motion alone and with '+ifc', "
                f"not {spec.name!r}"
            )
        if ifc is not None or "gains" in kwargs or "torque_cap" in kwargs:
            raise ValueError(
                f"{spec.name!r} has its gains (and cap) from tuned.json; give no gains/ifc/"
                "torque_cap"
            )
        from .tuning import tuned_setting

        kwargs["gains"], ifc, cap = tuned_setting(task, spec.motion, spec.ifc, gain_set=spec.gains)
        if cap is not None:
            kwargs["torque_cap"] = cap
    cls = MOTION_CLASSES[spec.motion]
    est = spec.modifier == "ifc-est"
    force_source = kwargs.pop("force_source", "estimated" if est else "measured")
    if est and force_source != "estimated":
        raise ValueError(f"{spec.name!r} feeds the IFC the estimate; force_source={force_source!r}")
    gains = None
    if spec.ifc:
        gains = ifc_gains(task) if ifc is None else ifc
        if spec.modifier == "ifc-dec":
            gains = replace(gains, integral_subspace="controllable", torque_subspace="null")
    ctrl = cls(params=params, ifc=gains, force_source=force_source, dt=dt, **kwargs)
    if spec.modifier == "nsa":
        return NullSpaceAllocation(ctrl, lam=DEFAULT_LAMBDA if lam is None else lam)
    return ctrl


def register_controllers() -> None:
    """Register :func:`build` for ``pdplus`` and ``invdyn`` (idempotent)."""
    for motion in MOTION_CLASSES:
        controllers.register(motion, build)
