"""``owmr_gym/Tracking-v2`` (and v1, v0): follow a moving posture with little internal force."""

from __future__ import annotations

from typing import Any

from . import _docs
from .base import OWMREnv
from .signature import args_table, env_signature

__all__ = ["TrackingEnv"]


class TrackingEnv(OWMREnv):
    _task = "tracking"

    @env_signature("tracking")
    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        super().__init__(render_mode, **kwargs)


TrackingEnv.__doc__ = (
    """Posture tracking of a redundantly actuated OWMR (three powered offset castors,
    six motors) along a reference xi_r(t), paper Section V-B.

    ## Description

    Same robot and plant as ``owmr_gym/Regulation-v2``; the goal moves. Each
    episode draws a reference: a random sum of sinusoids, a circle or a
    figure-eight (``owmr_gym.references.SinusoidalReference``, derivatives in
    closed form; linear speed <= 0.5 m/s, yaw rate <= 0.5 rad/s), or the paper's
    trajectory (22) with ``options={"scenario": "paper"}``.
"""
    + _docs.ACTIONS
    + """
    ## Observation Space

    ``observation_mode="default"``: ``Box(-high, high, (13 + 4n,), float32)``, 25 entries for n = 3
    (34 with ``observe_force=True``); all bounds finite:
"""
    + _docs.OBS_COMMON
    + """    | 7+4n, 8+4n | reference velocity (x_r', y_r') | body | m/s | +-1 |
    | 9+4n | reference yaw rate theta_r' | - | rad/s | +-1 |
    | 10+4n, 11+4n | reference acceleration (x_r'', y_r'') | body | m/s^2 | +-1 |
    | 12+4n | reference yaw acceleration theta_r'' | - | rad/s^2 | +-1 |
"""
    + _docs.OBS_FORCE
    + _docs.REWARD
    + """
    ## Starting State

    Drawn from ``self.np_random``: the reference (kind uniform over
    ``reference_kinds``), then the robot at xi_r(0) plus a position offset uniform
    on the disc of radius ``start_offset`` (default 0.5 m) and a heading offset
    U(-0.5, 0.5) rad, every phi_i, eta_i ~ U(-pi, pi), at rest.
    ``options={"scenario": "paper"}`` gives the paper's Section V-B exactly:
    xi0 = (2, 2, 0), zeta0 = (0, 1, 0, 2, 0, 3), at rest, reference eq. (22).
    ``options={"xi": ..., "zeta": ..., "xi_dot": ...}`` sets any part of the
    initial state and ``options={"reference": SinusoidalReference(...)}`` the
    reference (missing parts are drawn as usual). Unknown options raise
    ``ValueError`` listing the valid ones.
"""
    + _docs.END
    + """    The registered time limit is 1000 steps (20 s at dt = 0.02 s).
"""
    + _docs.INFO
    + args_table("tracking")
    + """    The residual reference controller defaults to inverse dynamics (eq. 17).

"""
    + _docs.VERSIONS
)
