"""Per-task defaults of Section V that belong to the reference controllers.

The tasks themselves (names, env ids, default motion controller, section) are
:data:`owmr_gym.tasks.TASKS`; here are the IFC gains Omega of each section, the
one place they are defined, and the default motion controller as a class.
"""

from __future__ import annotations

from owmr_gym.tasks import TASK_NAMES, check_task

from .base import Controller
from .gains import IFCGains
from .inverse_dynamics import InverseDynamics
from .pdplus import PDPlus

__all__ = ["MOTION_CLASSES", "TASK_NAMES", "ifc_gains", "motion_controller"]

_IFC = {"regulation": IFCGains.regulation, "tracking": IFCGains.tracking}
#: canonical motion name (owmr_gym.controllers.MOTIONS) -> its controller class
MOTION_CLASSES: dict[str, type[Controller]] = {"pdplus": PDPlus, "invdyn": InverseDynamics}


def ifc_gains(task: str) -> IFCGains:
    """The IFC gains of ``task``'s section: Omega of Section V-A (regulation) or V-B (tracking)."""
    return _IFC[check_task(task).name]()


def motion_controller(task: str) -> type[Controller]:
    """The paper's motion controller of ``task`` (:attr:`owmr_gym.tasks.TaskSpec.controller`):
    PD+ (eq. 13, Section V-A) for regulation, inverse dynamics (eq. 17, Section V-B) for
    tracking."""
    return MOTION_CLASSES[check_task(task).controller]
