"""The paper's simulation scenarios (Section V), as data.

Regulation (V-A): xi0 = (5, 4, pi), zeta0 = (0, 1, 0, 2, 0, 3), at rest, goal xi_r = 0.
Tracking (V-B): xi0 = (2, 2, 0), same zeta0, at rest, reference eq. (22).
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
]

REGULATION_XI0 = (5.0, 4.0, math.pi)  #: [m, m, rad] Section V-A
TRACKING_XI0 = (2.0, 2.0, 0.0)  #: [m, m, rad] Section V-B
PAPER_ZETA0 = (0.0, 1.0, 0.0, 2.0, 0.0, 3.0)  #: [rad] Section V-A and V-B
REGULATION_GOAL = (0.0, 0.0, 0.0)  #: [m, m, rad] Section V-A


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
