"""Random tracking references drawn from a Generator: sums of sinusoids, circles, figure-eights.

Every reference is an :class:`owmr_gym.references.SinusoidalReference` (all three
kinds are sums of sinusoids), so xi_r' and xi_r'' are exact. Speeds are bounded by
construction: ||(x_r', y_r')|| <= ``V_MAX`` [m/s] and |theta_r'| <= ``W_MAX``
[rad/s], so the reference part of the observation stays inside its bounds.
"""

from __future__ import annotations

import math

import numpy as np

from ..references import SinusoidalReference

__all__ = ["REFERENCE_KINDS", "V_MAX", "W_MAX", "draw_reference"]

REFERENCE_KINDS = ("sines", "circle", "figure8")
V_MAX = 0.5  #: [m/s] largest reference linear speed drawn
W_MAX = 0.5  #: [rad/s] largest reference yaw rate drawn


def _heading(rng: np.random.Generator) -> tuple[float, float, float, float]:
    """theta_r = th0 + a sin(w t + ph): offset, amplitude, frequency, phase, |a w| <= W_MAX."""
    th0 = rng.uniform(-math.pi, math.pi)
    a = rng.uniform(0.0, math.pi / 2)
    w = rng.uniform(0.05, 0.3)
    ph = rng.uniform(0.0, 2 * math.pi)
    return th0, a, min(w, W_MAX / max(a, 1e-9)), ph


def draw_reference(rng: np.random.Generator, kinds: tuple[str, ...]) -> SinusoidalReference:
    """Draw one reference of a kind chosen uniformly from ``kinds``.

    - ``circle``: centre in [-1, 1]^2 m, radius U(0.5, 2) m, speed U(0.1, 0.5) m/s, either sense;
    - ``figure8``: x = c + A sin(w t + p), y = c + B sin(2 w t + 2 p), A U(0.5, 2), B U(0.3, 1) m,
      peak speed <= U(0.1, 0.5) m/s;
    - ``sines``: two sinusoids per axis, amplitudes U(0.2, 1.5) m, frequencies U(0.05, 0.5)
      rad/s, rescaled so that sum |a w| <= v / sqrt(2) per axis, v ~ U(0.1, 0.5) m/s.

    The heading is th0 + a sin(w t + p) with a ~ U(0, pi/2), |a w| <= 0.5 rad/s.
    """
    kind = kinds[int(rng.integers(len(kinds)))]
    cx, cy = rng.uniform(-1.0, 1.0, 2)
    v = rng.uniform(0.1, V_MAX)
    th0, tha, thw, thp = _heading(rng)
    if kind == "circle":
        R = rng.uniform(0.5, 2.0)
        w = v / R * (1.0 if rng.random() < 0.5 else -1.0)
        p0 = rng.uniform(0.0, 2 * math.pi)
        amp = [[R], [R], [tha]]
        freq = [[w], [w], [thw]]
        phase = [[p0 + math.pi / 2], [p0], [thp]]
    elif kind == "figure8":
        A = rng.uniform(0.5, 2.0)
        B = rng.uniform(0.3, 1.0)
        w = v / (A + 2 * B)
        p0 = rng.uniform(0.0, 2 * math.pi)
        amp = [[A], [B], [tha]]
        freq = [[w], [2 * w], [thw]]
        phase = [[p0], [2 * p0], [thp]]
    else:  # sines
        a = rng.uniform(0.2, 1.5, (2, 2))
        f = rng.uniform(0.05, 0.5, (2, 2))
        ph = rng.uniform(0.0, 2 * math.pi, (2, 2))
        scale = np.minimum(1.0, (v / math.sqrt(2)) / np.sum(a * f, axis=1, keepdims=True))
        a = a * scale
        amp = [list(a[0]), list(a[1]), [tha, 0.0]]
        freq = [list(f[0]), list(f[1]), [thw, 0.0]]
        phase = [list(ph[0]), list(ph[1]), [thp, 0.0]]
    return SinusoidalReference._unchecked(  # well formed by construction
        np.array([cx, cy, th0]),
        np.array(amp, dtype=float),
        np.array(freq, dtype=float),
        np.array(phase, dtype=float),
    )
