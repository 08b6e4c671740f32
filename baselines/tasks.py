"""Per-task defaults of Section V, defined once.

Every place that needs "the paper's controller / IFC gains for this task" (the
reproduction, the residual env mode, the agents' reference policies) asks here.
"""

from __future__ import annotations

from owmr_gym.checks import check_choice

from .base import Controller
from .gains import IFCGains
from .inverse_dynamics import InverseDynamics
from .pdplus import PDPlus

__all__ = ["TASK_NAMES", "ifc_gains", "motion_controller"]

TASK_NAMES = ("regulation", "tracking")


def ifc_gains(task: str) -> IFCGains:
    """The IFC gains of ``task``'s section: Omega of Section V-A (regulation) or V-B (tracking)."""
    check_choice(task, "task", TASK_NAMES)
    return IFCGains.regulation() if task == "regulation" else IFCGains.tracking()


def motion_controller(task: str) -> type[Controller]:
    """The paper's motion controller of ``task``: PD+ (eq. 13, Section V-A) for
    regulation, inverse dynamics (eq. 17, Section V-B) for tracking."""
    check_choice(task, "task", TASK_NAMES)
    return PDPlus if task == "regulation" else InverseDynamics
