"""Shared fixtures and hypothesis strategies for the plant tests.

Hypothesis profiles: ``owmr`` (default, modest, keeps the suite fast) and
``owmr-thorough`` (many examples, for a manual deep run):
``HYPOTHESIS_PROFILE=owmr-thorough python -m pytest tests``.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from owmr_gym import RobotParams

settings.register_profile(
    "owmr",
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("owmr-thorough", max_examples=500, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "owmr"))

#: wheel counts that must go through the same code (paper n = 3; Section VI: 4 and 6)
WHEEL_COUNTS = (3, 4, 6)

_angle = st.floats(-2 * math.pi, 2 * math.pi, allow_nan=False, allow_infinity=False)


def _bounded(lim: float):
    return st.floats(-lim, lim, allow_nan=False, allow_infinity=False)


@st.composite
def states(draw, n: int = 3, pos: float = 10.0, speed: float = 1.0, turn: float = 1.0):
    """A plant state (2n + 6,): position in [-pos, pos], any angles, |x'|,|y'| <= speed,
    |theta'| <= turn. The wheel rates are derived (zeta' = Jbar xi'), so any state is valid."""
    xi = [draw(_bounded(pos)), draw(_bounded(pos)), draw(_angle)]
    zeta = [draw(_angle) for _ in range(2 * n)]
    xi_dot = [draw(_bounded(speed)), draw(_bounded(speed)), draw(_bounded(turn))]
    return np.array(xi + zeta + xi_dot)


@st.composite
def torques(draw, n: int = 3, lim: float = 5.0):
    """A torque vector (2n,) with entries in [-lim, lim] [N m]."""
    return np.array([draw(_bounded(lim)) for _ in range(2 * n)])


@st.composite
def valid_params(draw, n: int | None = None):
    """RobotParams with random lengths/inertias and d/D anywhere in (0, 1/2] (Property 1)."""
    if n is None:
        n = draw(st.sampled_from((2, *WHEEL_COUNTS)))
    D = draw(st.floats(0.05, 1.0))
    ratio = draw(st.floats(0.01, 0.5))
    return RobotParams(
        r=draw(st.floats(0.02, 0.5)),
        d=ratio * D,
        D=D,
        m0=draw(st.floats(1.0, 200.0)),
        I0=draw(st.floats(0.01, 10.0)),
        I_wb=draw(st.floats(0.001, 1.0)),
        I_bw=draw(st.floats(0.001, 1.0)),
        n=n,
    )


def random_states(rng: np.random.Generator, p: RobotParams, batch, speed: float = 0.5):
    """A batch of random states, shape (*batch, 2n + 6), velocities up to ``speed``."""
    batch = tuple(np.atleast_1d(batch))
    xi = np.concatenate(
        [rng.uniform(-5, 5, (*batch, 2)), rng.uniform(-math.pi, math.pi, (*batch, 1))], -1
    )
    zeta = rng.uniform(-math.pi, math.pi, (*batch, 2 * p.n))
    xi_dot = rng.uniform(-speed, speed, (*batch, 3))
    return np.concatenate([xi, zeta, xi_dot], -1)


def rel_err(a, b, axis=-1) -> np.ndarray:
    """||a - b|| / max(||b||, tiny) along ``axis``."""
    a, b = np.asarray(a), np.asarray(b)
    return np.linalg.norm(a - b, axis=axis) / np.maximum(np.linalg.norm(b, axis=axis), 1e-300)


@pytest.fixture
def rng() -> np.random.Generator:
    """A fixed-seed generator: every run of the suite sees the same samples."""
    return np.random.default_rng(20240611)


@pytest.fixture(scope="session")
def params() -> RobotParams:
    """The paper's robot (Table I, n = 3)."""
    return RobotParams()


@pytest.fixture(params=WHEEL_COUNTS, ids=lambda n: f"n{n}", scope="session")
def params_n(request) -> RobotParams:
    """The paper's robot with n = 3, 4, 6 evenly spaced wheels."""
    return RobotParams(n=request.param)


#: parameter sets both backends must agree on: the paper's n = 3, n = 4 and 6, and a
#: custom n = 4 robot (other geometry, wheel placement and inertia)
PARAM_VARIANTS = [
    pytest.param(RobotParams(), id="n3"),
    pytest.param(RobotParams(n=4), id="n4"),
    pytest.param(RobotParams(n=6), id="n6"),
    pytest.param(
        RobotParams(n=4, r=0.08, d=0.02, D=0.25, alpha=(0.1, -1.4, 3.0, 1.7), I_bw=0.07),
        id="n4-custom",
    ),
]


def pd_law(p, ref, kp=2.5, kd=0.5, g=0.5):
    """Smooth test law law(state, t): PD+ (eq. 13, ``baselines.PDPlus``, scalar gains, no
    angle wrapping) toward the reference posture ref(t)[0]:
    tau = -J^T (kp (xi - xi_r) + kd xi') - g zeta'."""
    from baselines import PDPlus, PDPlusGains
    from owmr_gym.dynamics import split_state
    from owmr_gym.fullobs import FullObs
    from owmr_gym.kinematics import zeta_dot

    ctrl = PDPlus(gains=PDPlusGains(Kp=kp, Kd=kd, G=g), params=p, wrap_angle=False)
    n = p.n

    def law(state, t):
        xi, zeta, xi_dot = split_state(state, p)
        xr, xrd, xrdd = ref(t)
        b = xi.shape[:-1]
        fo = FullObs(
            xi=xi, zeta=zeta, xi_dot=xi_dot, zeta_dot=zeta_dot(xi, zeta, xi_dot, p),
            f=np.zeros((*b, 3 * n)), tau_prev=np.zeros((*b, 2 * n)),
            xi_r=np.broadcast_to(xr, (*b, 3)), xi_r_dot=np.broadcast_to(xrd, (*b, 3)),
            xi_r_ddot=np.broadcast_to(xrdd, (*b, 3)),
        )  # fmt: skip
        return ctrl(fo, 0.01)

    return law
