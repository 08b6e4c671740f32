"""agents.stats against the definitions it implements."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import trim_mean

from agents.stats import iqm, paired_difference, probability_of_improvement, stratified_bootstrap


def test_iqm_is_the_25_percent_trimmed_mean_and_ignores_outliers():
    x = np.array([-1e6, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 1e6])
    assert iqm(x) == pytest.approx(trim_mean(x, 0.25))
    assert iqm(x) == pytest.approx(3.5)  # middle half: 3, 4 (+ 2, 5 trimmed symmetrically)
    two = np.stack([x, x + 10.0], axis=1)  # (runs, tasks): pooled over every score
    assert iqm(two) == pytest.approx(trim_mean(two.ravel(), 0.25))


def test_bootstrap_interval_brackets_the_point_and_narrows_with_more_runs():
    rng = np.random.default_rng(1)
    small = rng.normal(-100.0, 10.0, size=5)
    big = rng.normal(-100.0, 10.0, size=200)
    p, lo, hi = stratified_bootstrap(np.mean, small, reps=2000)
    p2, lo2, hi2 = stratified_bootstrap(np.mean, big, reps=2000)
    assert lo <= p <= hi and lo2 <= p2 <= hi2
    assert hi2 - lo2 < (hi - lo) / 3
    assert lo2 < -100.0 < hi2  # covers the true mean here


def test_bootstrap_is_stratified_by_task():
    """Resampling within each task column: a task's values never move to another task."""
    x = np.array([[0.0, 100.0], [1.0, 101.0], [2.0, 102.0]])
    seen = []
    stratified_bootstrap(lambda a: seen.append(a.copy()) or 0.0, x, reps=200)
    for a in seen[1:]:
        assert set(a[:, 0]) <= {0.0, 1.0, 2.0} and set(a[:, 1]) <= {100.0, 101.0, 102.0}


def test_upper_clip_for_returns():
    p, lo, hi = stratified_bootstrap(np.mean, [-0.1, 0.2, 0.3, -0.05], reps=500, upper=0.0)
    assert p <= 0.0 and lo <= 0.0 and hi <= 0.0


def test_probability_of_improvement():
    a = np.arange(10.0)
    assert probability_of_improvement(a + 100.0, a, reps=200)[0] == 1.0
    assert probability_of_improvement(a, a + 100.0, reps=200)[0] == 0.0
    assert probability_of_improvement(a, a, reps=200)[0] == pytest.approx(0.5)  # ties count half
    # brute force on a small case: P(X > Y) + P(X = Y) / 2 over all pairs
    x, y = np.array([1.0, 3.0, 5.0]), np.array([2.0, 3.0])
    want = np.mean([(xi > yi) + 0.5 * (xi == yi) for xi in x for yi in y])
    assert probability_of_improvement(x, y, reps=200)[0] == pytest.approx(want)


def test_paired_difference_uses_the_pairing():
    """A constant +2 shift under a large common episode spread: unpaired, the spread would
    swamp it; paired, the interval is tight and excludes zero."""
    rng = np.random.default_rng(0)
    base = rng.normal(-130.0, 55.0, size=50)
    better = base + 2.0 + rng.normal(0.0, 0.5, size=50)
    r = paired_difference(better, base)
    assert r["excludes_zero"] and r["t_low"] > 1.5 and r["t_high"] < 2.5
    assert r["boot_low"] > 1.5 and r["n"] == 50 and r["wins"] >= 45
    same = paired_difference(base + rng.normal(0, 1, 50), base)
    assert same["t_low"] < 0.0 < same["t_high"] and not same["excludes_zero"]  # no true shift


def test_bad_input():
    with pytest.raises(ValueError, match="same length"):
        paired_difference([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="finite"):
        paired_difference([1.0, np.nan], [1.0, 2.0])
    with pytest.raises(ValueError, match="conf"):
        paired_difference([1.0, 2.0], [1.0, 2.0], conf=1.5)
    with pytest.raises(ValueError, match="reps"):
        stratified_bootstrap(np.mean, [1.0, 2.0], reps=10)
    with pytest.raises(ValueError, match="same number of tasks"):
        probability_of_improvement(np.zeros((3, 2)), np.zeros((3, 1)))
