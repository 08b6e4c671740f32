"""Reference controllers of the paper (Section IV) as policies, and the Section V reproduction.

Controller contract (shared with the environments and the RL helpers)::

    ctrl = PDPlus(gains=PDPlusGains(), params=RobotParams(), ifc=None or IFCGains(),
                  force_source="measured" | "estimated", goal=(0, 0, 0), dt=0.01)
    ctrl.reset()                       # clears the integrators
    tau = ctrl(fo, dt)                 # FullObs (or packed array) -> (..., 2n) torques [N m]
    actions, _ = ctrl.predict(obs, state=None, episode_start=None, deterministic=True)
    law = ctrl.as_law(reference)       # for owmr_gym.simulate.simulate

By name, in the one controller grammar (``pdplus``, ``invdyn+ifc``, ``+nsa``, ...;
:mod:`owmr_gym.controllers`)::

    ctrl = owmr_gym.controllers.make("pdplus+ifc", task="regulation", dt=0.01)

Importing this package registers its factory (:func:`baselines.factory.build`) for
the motions ``pdplus`` and ``invdyn``; the installed project also declares it as the
``owmr_gym.controllers`` entry point, so the env's residual mode finds it unimported.
"""

from .base import Controller, check_fullobs, wrap_angle
from .factory import build, register_controllers
from .gains import INTEGRAL_SUBSPACES, TORQUE_SUBSPACES, IFCGains, InverseDynamicsGains, PDPlusGains
from .ifc import FORCE_SOURCES, InternalForceFeedback, controllable_projector
from .inverse_dynamics import InverseDynamics
from .nullspace import DEFAULT_LAMBDA, NullSpaceAllocation, allocate
from .pdplus import PDPlus
from .tasks import MOTION_CLASSES, TASK_NAMES, ifc_gains, motion_controller

register_controllers()

__all__ = [
    "Controller",
    "PDPlus",
    "InverseDynamics",
    "NullSpaceAllocation",
    "PDPlusGains",
    "InverseDynamicsGains",
    "IFCGains",
    "InternalForceFeedback",
    "FORCE_SOURCES",
    "INTEGRAL_SUBSPACES",
    "TORQUE_SUBSPACES",
    "allocate",
    "check_fullobs",
    "controllable_projector",
    "wrap_angle",
    "DEFAULT_LAMBDA",
    "MOTION_CLASSES",
    "TASK_NAMES",
    "build",
    "ifc_gains",
    "motion_controller",
    "register_controllers",
]
