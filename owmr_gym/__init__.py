"""owmr-gym: simulator and benchmark for redundantly actuated omnidirectional
wheeled mobile robots with powered offset castor wheels.

The plant (:mod:`owmr_gym.kinematics`, :mod:`owmr_gym.dynamics`,
:mod:`owmr_gym.integrate`) is a set of pure, batch-first functions; the
Gymnasium environments and the reference controllers all call it.
"""

from .checks import NumericalError
from .dynamics import (
    DISTURBANCES,
    PLANTS,
    PlantOutput,
    forward_dynamics,
    internal_force,
    kinetic_energy,
    make_state,
    motor_power,
    split_state,
    state_derivative,
)
from .integrate import StepResult, control_step, plant_step, rk4_step, substeps_for
from .params import RobotParams
from .simulate import Measurement, Trajectory, simulate

__version__ = "0.4.0"

__all__ = [
    "DISTURBANCES",
    "PLANTS",
    "Measurement",
    "NumericalError",
    "PlantOutput",
    "RobotParams",
    "StepResult",
    "Trajectory",
    "control_step",
    "forward_dynamics",
    "internal_force",
    "kinetic_energy",
    "make_state",
    "motor_power",
    "plant_step",
    "rk4_step",
    "simulate",
    "split_state",
    "state_derivative",
    "substeps_for",
]

# Register the Gymnasium ids owmr_gym/Regulation-v2 and owmr_gym/Tracking-v2 (and their v1, v0)
# (string entry points: no env module is imported here).
from .envs import _registration as _env_registration  # noqa: F401
