"""Gymnasium environments: ``owmr_gym/Regulation-v2`` and ``owmr_gym/Tracking-v2``
(and their v1, v0).

``import owmr_gym`` registers both ids (``gymnasium.register_envs(owmr_gym)`` for
linters), so ``gym.make("owmr_gym/Regulation-v1")`` and
``gym.make_vec(..., vectorization_mode="vector_entry_point")`` work. The classes
are imported lazily from here.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["RegulationEnv", "TrackingEnv", "OWMRVectorEnv"]

_LAZY = {
    "RegulationEnv": "owmr_gym.envs.regulation",
    "TrackingEnv": "owmr_gym.envs.tracking",
    "OWMRVectorEnv": "owmr_gym.envs.vector",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'owmr_gym.envs' has no attribute {name!r}")
