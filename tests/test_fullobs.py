"""The full-state observation layout shared by envs and controllers."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from owmr_gym import RobotParams
from owmr_gym.fullobs import FullObs, full_obs_dim, pack, unpack

SIZES = {
    "xi": lambda n: 3,
    "zeta": lambda n: 2 * n,
    "xi_dot": lambda n: 3,
    "zeta_dot": lambda n: 2 * n,
    "f": lambda n: 3 * n,
    "tau_prev": lambda n: 2 * n,
    "xi_r": lambda n: 3,
    "xi_r_dot": lambda n: 3,
    "xi_r_ddot": lambda n: 3,
}


def _random_fullobs(rng, n, batch=()):
    return FullObs(**{k: rng.normal(size=(*batch, size(n))) for k, size in SIZES.items()})


@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_dimension(n):
    assert full_obs_dim(RobotParams(n=n)) == 15 + 9 * n
    assert [f.name for f in dataclasses.fields(FullObs)] == list(SIZES)


@pytest.mark.parametrize("n", [3, 4, 6])
@pytest.mark.parametrize("batch", [(), (5,), (2, 3)])
def test_round_trip_and_layout(rng, n, batch):
    p = RobotParams(n=n)
    fo = _random_fullobs(rng, n, batch)
    obs = pack(fo)
    assert obs.shape == (*batch, 15 + 9 * n)
    back = unpack(obs, p)
    start = 0
    for name, size in SIZES.items():
        np.testing.assert_array_equal(getattr(back, name), getattr(fo, name))
        # the documented order: xi | zeta | xi_dot | zeta_dot | f | tau_prev | xi_r | ...
        np.testing.assert_array_equal(obs[..., start : start + size(n)], getattr(fo, name))
        start += size(n)
    assert start == obs.shape[-1]
    np.testing.assert_array_equal(pack(back), obs)


def test_pack_broadcasts_shared_fields(rng):
    """A reference shared by a batch of robots (shape (3,)) broadcasts on pack."""
    fo = _random_fullobs(rng, 3, (4,))
    fo = dataclasses.replace(fo, xi_r=np.array([1.0, 2.0, 3.0]))
    obs = pack(fo)
    assert obs.shape == (4, 42)
    np.testing.assert_array_equal(unpack(obs, RobotParams()).xi_r, np.tile([1.0, 2.0, 3.0], (4, 1)))


@pytest.mark.parametrize("size", [41, 43, 0, 51])
def test_wrong_size_rejected(size):
    with pytest.raises(ValueError, match=r"full observation must have shape \(\.\.\., 42\)"):
        unpack(np.zeros(size), RobotParams())
    with pytest.raises(ValueError, match=r"\(\.\.\., 51\)"):
        unpack(np.zeros(42), RobotParams(n=4))


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_rejected(bad):
    obs = np.zeros(42)
    obs[17] = bad
    with pytest.raises(ValueError, match="full observation must be finite"):
        unpack(obs, RobotParams())
