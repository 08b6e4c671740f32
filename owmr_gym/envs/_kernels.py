"""Loader of the env's optional numba kernels (:mod:`owmr_gym.envs._envjit`).

The kernels are used when numba imports and the plant backend setting
(:mod:`owmr_gym.backend`) is not ``"numpy"``; the single env and the vector env
always use the same path, so they stay bit-for-bit equal. The numba and numpy
paths agree to rounding (tests/test_env_physics.py). Importing this module does
not import numba; :func:`get_kernel` does, on first use.
"""

from __future__ import annotations

__all__ = [
    "get_kernel",
    "RES_WIDTH",
    "RES_FRICTION",
    "res_width",
    "RES_EX",
    "RES_EY",
    "RES_ETHETA",
    "RES_POSTURE_ERROR",
    "RES_POSTURE_ERROR_NORM",
    "RES_F_CS_NORM",
    "RES_ENERGY_INDEX",
    "RES_KINETIC_ENERGY",
    "RES_REWARD_POSTURE",
    "RES_REWARD_FORCE",
    "RES_REWARD_ENERGY",
    "RES_REWARD",
    "RES_REWARDS",
    "RES_TERMINATION",
]

# The env's per-robot result record ``res`` (N, RES_WIDTH), written by
# owmr_gym.envs._envjit.measure and by its numpy reference EnvCore._measure_numpy: the
# ONE definition of its columns (plain ints, so numba freezes them as constants and the
# per-step Python pays no enum lookup).
#: posture error: x - x_r, y - y_r [m], theta - theta_r wrapped to (-pi, pi] [rad]
RES_EX, RES_EY, RES_ETHETA = 0, 1, 2
RES_POSTURE_ERROR = slice(RES_EX, RES_ETHETA + 1)  #: the three above
RES_POSTURE_ERROR_NORM = 3  #: ||posture error|| (mixed units, as the reward)
RES_F_CS_NORM = 4  #: ||f_cs|| [N, N m]
RES_ENERGY_INDEX = 5  #: tau^T tau [N^2 m^2] (eq. 21)
RES_KINETIC_ENERGY = 6  #: kinetic energy [J]
RES_REWARD_POSTURE = 7  #: -posture_weight * ||posture error||
RES_REWARD_FORCE = 8  #: -force_weight * ||f_cs||
RES_REWARD_ENERGY = 9  #: -energy_weight * tau^T tau
RES_REWARD = 10  #: the sum of the three terms
RES_REWARDS = slice(RES_REWARD_POSTURE, RES_REWARD + 1)  #: the terms and their sum
RES_TERMINATION = 11  #: 0 inside the safe set, else the index in TERMINATION_REASONS
RES_WIDTH = 12  #: the scalar columns above; the record is res_width(n) wide
#: first of n columns: friction_utilisation |(f_ix, f_iy)| / (mu N_i) per wheel [-]
#: (owmr_gym.contact.friction_utilisation of the full observation's f)
RES_FRICTION = RES_WIDTH


def res_width(n: int) -> int:
    """Columns of the record ``res`` for n wheels: the RES_WIDTH scalars, then n
    friction utilisations (from RES_FRICTION on)."""
    return RES_WIDTH + n


def get_kernel():
    """The module :mod:`owmr_gym.envs._envjit` (``measure``, ``clip_actions``,
    ``step_torque``), or None if numba is unavailable or the backend is ``"numpy"``."""
    from .. import backend

    if backend.get_backend() == "numpy" or not backend.numba_available():
        return None
    from . import _envjit

    return _envjit
