"""Checks of the field-condition env options (issue 14): contact, sensors, randomisation.

Each check is ``check(value, name, cfg) -> normalised value`` as the other options of
:mod:`owmr_gym.envs.config` (``cfg``: the fields above it, already checked); every bad
input raises ``ValueError`` naming the option, what was given and what is allowed.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..checks import check_choice
from ..contact import CONTACTS
from .sensors import OBS_NOISE_FIELDS

__all__ = ["MAX_DELAY", "check_contact", "check_delay", "check_obs_noise", "check_std"]

#: [control periods] longest force delay (the delay line is (N, k+1, 3n))
MAX_DELAY = 1000


def _std(v: object, name: str, unit: str) -> float:
    if isinstance(v, bool | np.bool_) or not isinstance(v, int | float | np.integer | np.floating):
        raise ValueError(f"{name} must be a real number >= 0 [{unit}] (a std), got {v!r}")
    x = float(v)
    if not math.isfinite(x) or x < 0.0:
        raise ValueError(f"{name} must be finite and >= 0 [{unit}] (a std), got {v!r}")
    return x


def check_contact(v: object, name: str, cfg: Any) -> str:
    c = check_choice(v, name, CONTACTS)
    if c == "friction" and cfg.plant != "full":
        raise ValueError(
            f'contact="friction" needs plant="full" (the friction plant is eq. 5 with friction '
            f"cones), got plant={cfg.plant!r}"
        )
    return c


def check_obs_noise(v: object, name: str, cfg: Any) -> float | dict[str, float]:
    """A std >= 0 for every state entry, or a dict {field: std} over OBS_NOISE_FIELDS."""
    if isinstance(v, dict):
        bad = sorted(set(map(str, v)) - set(OBS_NOISE_FIELDS))
        if bad or not all(isinstance(k, str) for k in v):
            raise ValueError(
                f"{name} keys must be among {OBS_NOISE_FIELDS}, got {sorted(map(repr, v))}"
            )
        units = {"xi": "m, m, rad", "zeta": "rad", "xi_dot": "m/s, m/s, rad/s", "zeta_dot": "rad/s"}
        return {k: _std(x, f"{name}[{k!r}]", units[k]) for k, x in v.items()}
    return _std(v, name, "state units")


def check_std(unit: str) -> Any:
    def check(v: object, name: str, cfg: Any) -> float:
        return _std(v, name, unit)

    return check


def check_delay(v: object, name: str, cfg: Any) -> int:
    if isinstance(v, bool | np.bool_) or not isinstance(v, int | np.integer):
        raise ValueError(
            f"{name} must be an integer number of control periods in [0, {MAX_DELAY}], got {v!r}"
        )
    if not 0 <= v <= MAX_DELAY:
        raise ValueError(f"{name} must be in [0, {MAX_DELAY}] control periods, got {v!r}")
    return int(v)
