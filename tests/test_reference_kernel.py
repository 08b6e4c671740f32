"""The compiled twin of SinusoidalReference.__call__ (owmr_gym._jit_reference) against the
numpy reference, bit for bit, and the env's reference cache on either path."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

from owmr_gym.envs._refgen import REFERENCE_KINDS, draw_reference
from owmr_gym.envs.reset import REF_CHUNK, ReferenceCache
from owmr_gym.references import KERNEL_MAX_TERMS, SinusoidalReference, paper_trajectory

pytest.importorskip("numba")
from owmr_gym._jit_reference import sinusoid_samples


def _numpy_chunk(r, k0, C, dt):
    ts = (np.arange(k0, k0 + C) * dt)[:, None, None]
    return np.concatenate([np.reshape(v, (C, 3)) for v in r(ts)], axis=1)


def _same_bits(a, b):
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def _random_reference(rng, K):
    """K sinusoids per axis with zeros, negative frequencies and -0.0 sprinkled in."""
    amp = rng.normal(size=(3, K)) * 10.0 ** rng.uniform(-3, 1, (3, K))
    freq = rng.normal(size=(3, K)) * 10.0 ** rng.uniform(-3, 1, (3, K))
    phase = rng.uniform(-7, 7, (3, K))
    for a in (amp, freq, phase):
        a[rng.random(a.shape) < 0.15] = 0.0
        a[rng.random(a.shape) < 0.15] = -0.0
    return SinusoidalReference(rng.normal(size=3) * 5, amp, freq, phase)


@pytest.mark.parametrize("K", range(1, KERNEL_MAX_TERMS + 1))
def test_kernel_gives_the_numpy_references_bits(K):
    rng = np.random.default_rng(K)
    for _ in range(20):
        r = _random_reference(rng, K)
        for k0, dt in ((0, 0.02), (int(rng.integers(1, 10**6)), 0.02), (7, 0.013)):
            out = np.empty((REF_CHUNK, 9))
            bad = sinusoid_samples(r.offset, r.amp, r.freq, r.phase, k0, dt, out)
            assert bad == REF_CHUNK
            assert _same_bits(out, _numpy_chunk(r, k0, REF_CHUNK, dt)), (K, k0)


def test_kernel_on_the_drawn_references_and_the_paper_trajectory():
    rng = np.random.default_rng(5)
    refs = [draw_reference(rng, REFERENCE_KINDS) for _ in range(60)] + [paper_trajectory()]
    for r in refs:
        out = np.empty((REF_CHUNK, 9))
        sinusoid_samples(r.offset, r.amp, r.freq, r.phase, 3 * REF_CHUNK, 0.02, out)
        assert _same_bits(out, _numpy_chunk(r, 3 * REF_CHUNK, REF_CHUNK, 0.02))


def test_kernel_reports_the_first_sample_that_is_not_finite():
    """xi_r = max float + 1e300 sin(t - 1) overflows once the sine turns positive (t > 1 s,
    k = 51 at dt = 0.02 s); the kernel names that sample, as the numpy path of the cache
    does, and its values (inf in the same places) are numpy's."""
    big = np.finfo(float).max
    r = SinusoidalReference([big, 0.0, 0.0], [[1e300], [0.0], [0.0]], [[1.0], [0.0], [0.0]],
                            [[-1.0], [0.0], [0.0]])  # fmt: skip
    out = np.empty((REF_CHUNK, 9))
    bad = sinusoid_samples(r.offset, r.amp, r.freq, r.phase, 0, 0.02, out)
    with np.errstate(all="ignore"):
        ref = _numpy_chunk(r, 0, REF_CHUNK, 0.02)
    first = int(np.argmin(np.isfinite(ref).all(axis=1)))
    assert bad == first == 51
    assert _same_bits(out, ref)


@pytest.mark.parametrize("compiled", [False, True])
def test_cache_samples_equal_the_reference_on_both_paths(compiled):
    """The cache's samples are ref(t) bit for bit on the numpy and the compiled path,
    for a reference the kernel takes, one with too many terms (numpy sums 8 pairwise)
    and a subclass that overrides __call__ (never the kernel)."""

    class Shifted(SinusoidalReference):
        def __call__(self, t):
            x, xd, xdd = super().__call__(t)
            return x + 1.0, xd, xdd

    rng = np.random.default_rng(2)
    big = _random_reference(rng, KERNEL_MAX_TERMS + 1)
    sub = Shifted(*(getattr(paper_trajectory(), a) for a in ("offset", "amp", "freq", "phase")))
    refs = [_random_reference(rng, 2), big, sub]
    cache = ReferenceCache(len(refs), 0.02, compiled=compiled)
    assert (cache.kernel is not None) == compiled
    out = np.zeros((len(refs), 9))
    for k in (0, 5, REF_CHUNK + 3):
        steps = np.full(len(refs), k)
        assert cache.write(refs, steps, range(len(refs)), 0, out) is None
        for i, r in enumerate(refs):
            assert _same_bits(out[i], np.concatenate(r(k * 0.02))), (i, k)


def test_cache_keeps_its_path_through_pickle_and_deepcopy():
    cache = ReferenceCache(2, 0.02, compiled=True)
    for c in (pickle.loads(pickle.dumps(cache)), copy.deepcopy(cache)):
        assert c.kernel is sinusoid_samples
    assert pickle.loads(pickle.dumps(ReferenceCache(2, 0.02))).kernel is None


def test_start_sample_is_the_reference_at_zero_on_both_paths():
    """ReferenceCache.start (the reset's xi_r(0)) is r(0.0)[0] bit for bit, on both paths."""
    rng = np.random.default_rng(8)
    refs = [draw_reference(rng, REFERENCE_KINDS) for _ in range(30)]
    refs += [_random_reference(rng, K) for K in (1, 4, KERNEL_MAX_TERMS + 2)]
    for compiled in (False, True):
        cache = ReferenceCache(1, 0.02, compiled=compiled)
        for r in refs:
            assert _same_bits(cache.start(r), r(0.0)[0])


def test_drawn_references_are_what_the_checked_constructor_makes():
    """The env's draws skip SinusoidalReference's checks (SinusoidalReference._unchecked):
    the same arrays (values, dtype, shape, C order) as the checked constructor gives."""
    rng = np.random.default_rng(9)
    for _ in range(30):
        r = draw_reference(rng, REFERENCE_KINDS)
        c = SinusoidalReference(r.offset.tolist(), r.amp.tolist(), r.freq.tolist(),
                                r.phase.tolist())  # fmt: skip
        for name in ("offset", "amp", "freq", "phase"):
            a, b = getattr(r, name), getattr(c, name)
            assert _same_bits(a, b) and a.flags.c_contiguous, name
