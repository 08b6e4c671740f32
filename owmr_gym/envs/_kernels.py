"""Loader of the env's optional numba kernels (:mod:`owmr_gym.envs._envjit`).

The kernels are used when numba imports and the plant backend setting
(:mod:`owmr_gym.backend`) is not ``"numpy"``; the single env and the vector env
always use the same path, so they stay bit-for-bit equal. The numba and numpy
paths agree to rounding (tests/test_env_physics.py). Importing this module does
not import numba; :func:`get_kernel` does, on first use.
"""

from __future__ import annotations

__all__ = ["get_kernel"]


def get_kernel():
    """The module :mod:`owmr_gym.envs._envjit` (``measure``, ``clip_actions``,
    ``step_torque``), or None if numba is unavailable or the backend is ``"numpy"``."""
    from .. import backend

    if backend.get_backend() == "numpy" or not backend.numba_available():
        return None
    from . import _envjit

    return _envjit
