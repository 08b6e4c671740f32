"""The paper's simulation scenarios (Section V), as data.

Regulation (V-A): xi0 = (5, 4, pi), zeta0 = (0, 1, 0, 2, 0, 3), at rest, goal xi_r = 0.
Tracking (V-B): xi0 = (2, 2, 0), same zeta0, at rest, reference eq. (22).
Coasting (notes, sections 1 and 6): the free-motion start of the energy-drift checks.
"""

from __future__ import annotations

import math

import numpy as np

from .dynamics import make_state
from .params import RobotParams
from .references import SinusoidalReference, constant_reference, paper_trajectory

__all__ = [
    "REGULATION_XI0",
    "TRACKING_XI0",
    "PAPER_ZETA0",
    "regulation_start",
    "tracking_start",
    "regulation_goal",
    "tracking_reference",
    "coasting_start",
]

REGULATION_XI0 = (5.0, 4.0, math.pi)  #: [m, m, rad] Section V-A
TRACKING_XI0 = (2.0, 2.0, 0.0)  #: [m, m, rad] Section V-B
PAPER_ZETA0 = (0.0, 1.0, 0.0, 2.0, 0.0, 3.0)  #: [rad] Section V-A and V-B
REGULATION_GOAL = (0.0, 0.0, 0.0)  #: [m, m, rad] Section V-A
#: notes, sections 1 and 6: misaligned castors (steering swings at about v/d), moving body
COASTING_XI0, COASTING_ZETA0, COASTING_XI_DOT0 = (
    (0.0, 0.0, 0.3),  # [m, m, rad]
    (0.0, 0.2, 0.0, -0.4, 0.0, 1.0),  # [rad] (phi_i, eta_i)
    (0.5, -0.2, 0.3),  # [m/s, m/s, rad/s]
)


def _zeta0(p: RobotParams) -> np.ndarray:
    if p.n != 3:
        raise ValueError(f"the paper's scenarios are defined for n = 3 wheels, got n = {p.n}")
    return np.array(PAPER_ZETA0)


def regulation_start(p: RobotParams | None = None) -> np.ndarray:
    """Initial state of Section V-A, shape (12,)."""
    p = p or RobotParams()
    return make_state(REGULATION_XI0, _zeta0(p), np.zeros(3), p)


def tracking_start(p: RobotParams | None = None) -> np.ndarray:
    """Initial state of Section V-B, shape (12,)."""
    p = p or RobotParams()
    return make_state(TRACKING_XI0, _zeta0(p), np.zeros(3), p)


def regulation_goal() -> SinusoidalReference:
    """The constant goal xi_r = (0, 0, 0) of Section V-A."""
    return constant_reference(REGULATION_GOAL)


def tracking_reference() -> SinusoidalReference:
    """The reference trajectory eq. (22) of Section V-B."""
    return paper_trajectory()


def coasting_start(p: RobotParams | None = None) -> np.ndarray:
    """The free-motion start of the zero-torque energy-drift checks (notes, sections 1
    and 6; the bench, the plant tests and the env tests), shape (12,), n = 3."""
    p = p or RobotParams()
    if p.n != 3:
        raise ValueError(f"coasting_start is defined for n = 3 wheels, got n = {p.n}")
    return make_state(COASTING_XI0, COASTING_ZETA0, COASTING_XI_DOT0, p)
