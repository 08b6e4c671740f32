"""``owmr_gym/Regulation-v2`` (and v1, v0): reach a goal posture with little internal force."""

from __future__ import annotations

from typing import Any

from . import _docs
from .base import OWMREnv
from .signature import args_table, env_signature

__all__ = ["RegulationEnv"]


class RegulationEnv(OWMREnv):
    _task = "regulation"

    @env_signature("regulation")
    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        super().__init__(render_mode, **kwargs)


RegulationEnv.__doc__ = (
    """Posture regulation of a redundantly actuated OWMR (three powered offset castors,
    six motors) to the goal xi_r = (0, 0, 0), paper Section V-A.

    ## Description

    The robot of "Motion and Internal Force Control for Omnidirectional Wheeled
    Mobile Robots" (Table I): a 60 kg body on n = 3 castor wheels, each with a
    rolling and a steering motor. Six motors drive three body degrees of freedom,
    so torques can squeeze the body against the wheels (the internal force f_cs)
    without moving it. The task: reach the goal posture, spending little internal
    force and energy. The plant is ``owmr_gym.integrate.plant_step`` (adaptive
    DOP853 by default, zero-order hold on the torque), the same code the controllers, notebooks and
    the vector env use.
"""
    + _docs.ACTIONS
    + """
    ## Observation Space

    ``observation_mode="default"``: ``Box(-high, high, (7 + 4n,), float32)``, 19 entries for n = 3
    (28 with ``observe_force=True``); all bounds finite:
"""
    + _docs.OBS_COMMON
    + _docs.OBS_FORCE
    + _docs.REWARD
    + """
    ## Starting State

    Drawn from ``self.np_random``: position uniform on the disc of radius
    ``start_radius`` (default 2 m) around the goal, theta ~ U(-pi, pi), every
    phi_i, eta_i ~ U(-pi, pi), at rest. ``options={"scenario": "paper"}`` gives the
    paper's start exactly: xi0 = (5, 4, pi), zeta0 = (0, 1, 0, 2, 0, 3), at rest
    (PD+ with the paper's gains needs about 200 s from there: use a larger
    ``max_episode_steps``). ``options={"xi": ..., "zeta": ..., "xi_dot": ...}`` sets
    any part of the initial state (missing parts are drawn as usual). Unknown
    options raise ``ValueError`` listing the valid ones.
"""
    + _docs.END
    + """    The registered time limit is 1000 steps (20 s at dt = 0.02 s).
"""
    + _docs.INFO
    + args_table("regulation")
    + """    The residual reference controller defaults to PD+ (eq. 13).

"""
    + _docs.VERSIONS
)
