"""``owmr_gym/RegulationField-v0`` and ``owmr_gym/TrackingField-v0`` (issue 14, item 5):
the paper's two tasks under field conditions.

The same tasks, observation, action and reward as the latest ideal envs
(``Regulation-v2`` / ``Tracking-v2``: the env classes' own defaults) with other
defaults (:data:`FIELD_DEFAULTS`): wheels that slip (the friction plant), a robot that
is not its model (floor, payload and inertia drawn per episode) and an imperfect force
sensor. Every default can be overridden as a ``gym.make`` keyword.

The classes' typed signatures and "Arguments" tables derive from ``EnvConfig`` (one
declaration per option, :mod:`.config`) with :data:`FIELD_DEFAULTS` as the defaults.
"""

from __future__ import annotations

from typing import Any

from .regulation import RegulationEnv
from .signature import args_table, env_signature, vector_signature
from .tracking import TrackingEnv
from .vector import OWMRVectorEnv

__all__ = [
    "FIELD_DEFAULTS",
    "RegulationFieldEnv",
    "TrackingFieldEnv",
    "make_regulation_field_vec",
    "make_tracking_field_vec",
]

#: the field tasks' defaults: floors from wet tiles (mu 0.15) to dry concrete (0.8), payload
#: and body inertia +-20 % around Table I, a force sensor with 5 N noise one period late
FIELD_DEFAULTS: dict[str, Any] = {
    "contact": "friction",
    "randomize": {"m0": (48.0, 72.0), "I0": (0.24, 0.36), "mu": (0.15, 0.8)},
    "force_noise": 5.0,
    "force_delay": 1,
}

_DIFF = """
    ## What differs from the ideal task

    Only the defaults (``owmr_gym.envs.field.FIELD_DEFAULTS``; each one a ``gym.make``
    keyword that can be overridden):

    - ``contact="friction"``: each wheel's ground force stays inside its friction
      cone |F_i| <= mu N_i (regularised Coulomb law, ``owmr_gym.contact``); the wheel
      rates are states and the wheels slip when the motors squeeze or accelerate
      harder than the floor allows. ``info["slip_speed"]`` (n,) [m/s] and
      ``info["friction_utilisation"]`` (n,) report it. The general (non-fused) step:
      about 5x the cost of the ideal env's step.
    - ``randomize={"m0": (48, 72), "I0": (0.24, 0.36), "mu": (0.15, 0.8)}``: drawn
      uniformly per episode (and per robot in the vector env) from ``env.np_random``
      after the start state; the residual mode's controller keeps the nominal
      ``RobotParams()`` (model mismatch). The paper's controllers ignore M_C, so the
      payload matters through the plant and the floor through slip.
    - ``force_noise=5.0`` [N] and ``force_delay=1``: the measured interactive force
      (``info["full_obs"]``'s f, the IFC's input, and f_cs under ``observe_force``) is
      last period's plus Gaussian noise; the state is measured exactly
      (``obs_noise=0``). Reward, termination and the other info keys are true values.

"""


class RegulationFieldEnv(RegulationEnv):
    @env_signature("regulation", FIELD_DEFAULTS)
    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        super().__init__(render_mode, **{**FIELD_DEFAULTS, **kwargs})


class TrackingFieldEnv(TrackingEnv):
    @env_signature("tracking", FIELD_DEFAULTS)
    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        super().__init__(render_mode, **{**FIELD_DEFAULTS, **kwargs})


RegulationFieldEnv.__doc__ = (
    "``owmr_gym/RegulationField-v0``: posture regulation (Section V-A) under field "
    "conditions.\n"
    + _DIFF
    + "    Everything else: see ``RegulationEnv``.\n"
    + args_table("regulation", FIELD_DEFAULTS)
)
TrackingFieldEnv.__doc__ = (
    "``owmr_gym/TrackingField-v0``: reference tracking (Section V-B) under field "
    "conditions.\n"
    + _DIFF
    + "    Everything else: see ``TrackingEnv``.\n"
    + args_table("tracking", FIELD_DEFAULTS)
)


@vector_signature("regulation", OWMRVectorEnv.__init__, FIELD_DEFAULTS)
def make_regulation_field_vec(num_envs: int = 1, **kwargs: Any) -> OWMRVectorEnv:
    """Vector entry point of ``owmr_gym/RegulationField-v0`` (:data:`FIELD_DEFAULTS`)."""
    return OWMRVectorEnv("regulation", num_envs, **{**FIELD_DEFAULTS, **kwargs})


@vector_signature("tracking", OWMRVectorEnv.__init__, FIELD_DEFAULTS)
def make_tracking_field_vec(num_envs: int = 1, **kwargs: Any) -> OWMRVectorEnv:
    """Vector entry point of ``owmr_gym/TrackingField-v0`` (:data:`FIELD_DEFAULTS`)."""
    return OWMRVectorEnv("tracking", num_envs, **{**FIELD_DEFAULTS, **kwargs})
