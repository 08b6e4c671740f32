"""numba kernel of the sinusoidal references' samples (issue 10): the scalar twin of
:meth:`owmr_gym.references.SinusoidalReference.__call__`, for the envs' cache of
reference samples (:class:`owmr_gym.envs.reset.ReferenceCache`).

It performs the reference's arithmetic in the same order: t = k dt, arg = freq t +
phase, and per axis the three sums over the K sinusoids started from +0.0 and added in
order, which is what ``numpy.sum`` does over an axis of fewer than 8 elements (from 8 on
it sums pairwise: :data:`owmr_gym.references.KERNEL_MAX_TERMS`). With the same sin and
cos the samples are the same bits: numpy's float64 sin and cos gave libm's results on
this machine (30 million arguments from 1e-3 to 1e6), and
``tests/test_reference_kernel.py`` checks the kernel against the numpy reference bit for
bit on random references, signed zeros included (a platform whose numpy computes sin
differently would fail there, and differ by an ulp). Importing this module imports numba.
"""

from __future__ import annotations

import math

from numba import njit

from ._jit_cache import NJIT_OPTS

__all__ = ["sinusoid_samples"]


@njit(**NJIT_OPTS)
def sinusoid_samples(offset, amp, freq, phase, k0, dt, out):
    """out[c] = (xi_r, xi_r', xi_r'') (9,) at t = (k0 + c) dt for c < C = len(out).

    offset (3,), amp, freq, phase (3, K) with K <= KERNEL_MAX_TERMS, as SinusoidalReference;
    out (C, 9). Returns the first c whose sample is not finite, or C."""
    C = out.shape[0]
    K = amp.shape[1]
    first_bad = C
    for c in range(C):
        t = float(k0 + c) * dt
        finite = True
        for i in range(3):
            s0 = 0.0
            s1 = 0.0
            s2 = 0.0
            for j in range(K):
                f = freq[i, j]
                a = amp[i, j]
                arg = f * t + phase[i, j]
                s = math.sin(arg)
                s0 += a * s
                s1 += (a * f) * math.cos(arg)
                s2 += (a * (f * f)) * s
            x, xd, xdd = offset[i] + s0, s1, -s2
            out[c, i] = x
            out[c, 3 + i] = xd
            out[c, 6 + i] = xdd
            finite = finite and math.isfinite(x) and math.isfinite(xd) and math.isfinite(xdd)
        if not finite and first_bad == C:
            first_bad = c
    return first_bad
