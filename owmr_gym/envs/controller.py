"""The residual action mode's reference controller: which one, its checks, and how it is made.

This is the env's one seam to the reference controllers; everything about the
``controller=``, ``ifc=`` and ``controller_kwargs=`` keywords lives here.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..checks import check_choice

__all__ = [
    "CONTROLLERS",
    "check_controller",
    "check_controller_kwargs",
    "check_ifc",
    "make_controller",
]

CONTROLLERS = ("pdplus", "inverse_dynamics")
#: residual mode's default reference controller per task (equal to baselines.motion_controller:
#: tests/test_baselines_tasks.py); kept here so the env config needs no baselines import
DEFAULT_CONTROLLER = {"regulation": "pdplus", "tracking": "inverse_dynamics"}


def check_controller(v: object, task: str) -> str:
    """The controller name (the task's default for None), checked."""
    ctrl = DEFAULT_CONTROLLER[task] if v is None else v
    check_choice(ctrl, "controller", CONTROLLERS)
    return ctrl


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
    if isinstance(v, bool | np.bool_):
        return bool(v)
    if type(v).__name__ != "IFCGains":  # baselines is imported only in residual mode
        raise ValueError(f"ifc must be True, False or a baselines.IFCGains, got {v!r}")
    return v


def make_controller(cfg: Any):
    """The residual mode's reference controller (baselines imported lazily)."""
    try:
        import baselines
    except ImportError as exc:  # pragma: no cover - baselines ship with the package
        raise ValueError(
            "action_mode='residual' needs the reference controllers (package 'baselines')"
        ) from exc
    ifc = cfg.ifc
    if ifc is True:  # the paper's Omega for the task (Section V-A or V-B)
        ifc = baselines.ifc_gains(cfg.task)
    elif ifc is False:
        ifc = None
    elif not isinstance(ifc, baselines.IFCGains):
        raise ValueError(f"ifc must be True, False or a baselines.IFCGains, got {ifc!r}")
    cls = baselines.PDPlus if cfg.controller == "pdplus" else baselines.InverseDynamics
    return cls(params=cfg.params, ifc=ifc, dt=cfg.dt, **cfg.controller_kwargs)
