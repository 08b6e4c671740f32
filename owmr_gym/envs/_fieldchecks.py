"""Checks of the field-condition env options (issue 14): contact, sensors, randomisation.

Each check is ``check(value, name, cfg) -> normalised value`` as the other options of
:mod:`owmr_gym.envs.config` (``cfg``: the fields above it, already checked); every bad
input raises ``ValueError`` naming the option, what was given and what is allowed.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from ..checks import check_choice
from ..contact import CONTACTS
from ..params import RobotParams
from .sensors import OBS_NOISE_FIELDS

__all__ = [
    "MAX_DELAY",
    "RANDOMIZABLE",
    "check_contact",
    "check_delay",
    "check_obs_noise",
    "check_randomize",
    "check_std",
    "draw_params",
]

#: [control periods] longest force delay (the delay line is (N, k+1, 3n))
MAX_DELAY = 1000


_REAL = (int, float, np.integer, np.floating)


def _real(x: object) -> bool:
    return isinstance(x, _REAL) and not isinstance(x, bool | np.bool_)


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


#: RobotParams fields that ``randomize`` may draw, with their unit (Table I; mu and the
#: dead-zone bounds of eq. 20)
RANDOMIZABLE = {
    "m0": "kg", "I0": "kg m^2", "I_wb": "kg m^2", "I_bw": "kg m^2", "r": "m", "d": "m",
    "mu": "-", "tau_Lr": "N m", "tau_Ls": "N m",
}  # fmt: skip


def check_randomize(v: object, name: str, cfg: Any) -> dict[str, tuple[float, float]] | None:
    """None (off) or {parameter: (low, high)}, returned in RANDOMIZABLE order with float
    bounds. Each range must be finite with low <= high, and both ends must make a valid
    RobotParams with the other fields nominal (so m0 > 0, tau_L >= 0, mu > 0, ...); d
    must stay below D (the wheel centre inside the castor circle)."""
    if v is None:
        return None
    if not isinstance(v, dict):
        raise ValueError(
            f"{name} must be None or a dict {{parameter: (low, high)}} over "
            f"{tuple(RANDOMIZABLE)}, got {type(v).__name__}"
        )
    unknown = sorted(repr(k) for k in v if k not in RANDOMIZABLE)
    if unknown:
        raise ValueError(
            f"{name}: unknown parameter(s) {', '.join(unknown)}; allowed: {tuple(RANDOMIZABLE)}"
        )
    p = cfg.params
    out: dict[str, tuple[float, float]] = {}
    for k in RANDOMIZABLE:
        if k not in v:
            continue
        rng = v[k]
        what = f"{name}[{k!r}] must be a pair (low, high) of real numbers [{RANDOMIZABLE[k]}]"
        if not isinstance(rng, list | tuple | np.ndarray) or len(rng) != 2:
            raise ValueError(f"{what}, got {rng!r}")
        if not all(_real(x) for x in rng):
            raise ValueError(f"{what}, got {rng!r}")
        lo, hi = float(rng[0]), float(rng[1])
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ValueError(f"{name}[{k!r}] must be finite, got {rng!r}")
        if lo > hi:
            raise ValueError(f"{name}[{k!r}]: low must be <= high, got {rng!r}")
        if k == "d" and hi >= p.D:
            raise ValueError(f"{name}['d'] must stay below D = {p.D} m, got {rng!r}")
        for x in (lo, hi):
            try:
                replace(p, **{k: x})
            except ValueError as exc:
                msg = f"{name}[{k!r}] = {rng!r} leaves the physical range: {exc}"
                raise ValueError(msg) from None
        out[k] = (lo, hi)
    return out or None


def draw_params(
    p: RobotParams, ranges: dict[str, tuple[float, float]], rng: np.random.Generator
) -> RobotParams:
    """One robot's parameters: each range drawn uniformly from ``rng`` in RANDOMIZABLE
    order, the other fields of ``p`` kept."""
    return replace(p, **{k: float(rng.uniform(lo, hi)) for k, (lo, hi) in ranges.items()})
