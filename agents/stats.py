"""Statistics for the benchmark: paired episode differences and the rliable aggregates.

Two questions, two tools:

- *Does policy A beat policy B on this task?* Every policy is scored on the same
  evaluation episodes (same seeds), so the per-episode differences d_e = R_A,e - R_B,e
  are paired: :func:`paired_difference` gives their mean with a Student-t and a
  bootstrap 95 % interval. Pairing removes the episode-to-episode spread (about ±55
  on Tracking-v1), which dwarfs the few-percent margins at stake.
- *Does an algorithm beat a reference across training seeds?* Following Agarwal et
  al., "Deep RL at the Edge of the Statistical Precipice" (NeurIPS 2021; the
  ``rliable`` methodology): the interquartile mean (IQM) over runs with a stratified
  bootstrap interval (:func:`iqm`, :func:`stratified_bootstrap`), and the
  probability of improvement P(X > Y) (:func:`probability_of_improvement`).

The ``rliable`` package itself (1.2.0, the registry's newest) does not import
against current pandas/arch (``deprecate_kwarg() missing ... 'new_arg_name'``), so
the few formulas are implemented here, in numpy, and tested against their
definitions. ``upper`` clips an interval to what is possible (a return is never
positive). Arrays: ``scores`` (runs, tasks); a 1-D input is one task.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = [
    "iqm",
    "paired_difference",
    "probability_of_improvement",
    "stratified_bootstrap",
]


def _scores(x: object, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"{name} must be (runs,) or (runs, tasks) with runs >= 1, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    return a


def _conf(conf: float) -> float:
    if not 0.0 < conf < 1.0:
        raise ValueError(f"conf must be in (0, 1), got {conf!r}")
    return float(conf)


def iqm(scores: object) -> float:
    """Interquartile mean of all scores: the mean of the middle 50 % (25 % trimmed each side,
    as ``scipy.stats.trim_mean(x, 0.25, axis=None)``, which rliable's aggregate_iqm calls)."""
    from scipy.stats import trim_mean

    return float(trim_mean(_scores(scores, "scores"), 0.25, axis=None))


def stratified_bootstrap(
    stat: Callable[..., float],
    *samples: object,
    reps: int = 5000,
    conf: float = 0.95,
    seed: int = 0,
    upper: float | None = None,
) -> tuple[float, float, float]:
    """(point, low, high): ``stat(*samples)`` with a percentile interval from resampling
    the runs of each sample *within each task* (stratified by task), ``reps`` times.

    samples: arrays (runs, tasks) (or (runs,)); every sample must have the same tasks.
    ``upper`` clips the point and the interval from above (e.g. 0 for returns).
    """
    conf = _conf(conf)
    if isinstance(reps, bool) or not isinstance(reps, int) or reps < 100:
        raise ValueError(f"reps must be an integer >= 100, got {reps!r}")
    arrs = [_scores(s, f"sample {i}") for i, s in enumerate(samples)]
    if not arrs:
        raise ValueError("stratified_bootstrap needs at least one sample")
    if len({a.shape[1] for a in arrs}) != 1:
        raise ValueError(
            f"samples must have the same number of tasks, got {[a.shape for a in arrs]}"
        )
    rng = np.random.default_rng(seed)
    point = float(stat(*arrs))
    boot = np.empty(reps)
    for k in range(reps):
        res = []
        for a in arrs:
            idx = rng.integers(0, a.shape[0], size=a.shape)  # per task column, with replacement
            res.append(np.take_along_axis(a, idx, axis=0))
        boot[k] = stat(*res)
    alpha = (1.0 - conf) / 2.0
    lo, hi = (float(v) for v in np.quantile(boot, [alpha, 1.0 - alpha]))
    if upper is not None:
        point, lo, hi = min(point, upper), min(lo, upper), min(hi, upper)
    return point, lo, hi


def _poi(x: np.ndarray, y: np.ndarray) -> float:
    # per task: P(X > Y) + 0.5 P(X = Y) over all run pairs (Mann-Whitney U / (m n)), then mean
    gt = (x[:, None, :] > y[None, :, :]).mean(axis=(0, 1))
    eq = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
    return float(np.mean(gt + 0.5 * eq))


def probability_of_improvement(
    x: object, y: object, reps: int = 5000, conf: float = 0.95, seed: int = 0
) -> tuple[float, float, float]:
    """(point, low, high) of P(X > Y): the chance that a run of X scores above a run of Y
    on a task, averaged over tasks, with a stratified-bootstrap interval.

    x: (runs_x, tasks), y: (runs_y, tasks) (or 1-D: one task). 0.5 means no difference.
    """
    return stratified_bootstrap(_poi, x, y, reps=reps, conf=conf, seed=seed)


def paired_difference(
    a: object,
    b: object,
    conf: float = 0.95,
    reps: int = 5000,
    seed: int = 0,
) -> dict[str, Any]:
    """Mean per-episode difference ``a - b`` over paired episodes, with intervals.

    a, b: (E,) per-episode returns of two policies on the same E episodes (same seeds).
    Returns ``mean``, ``t_low``/``t_high`` (Student t), ``boot_low``/``boot_high``
    (percentile bootstrap), ``sd`` of the differences, ``n``, ``wins`` (episodes with
    d > 0) and ``excludes_zero`` (both intervals on one side of 0).
    """
    from scipy.stats import t as student_t

    conf = _conf(conf)
    x = np.asarray(a, dtype=float)
    y = np.asarray(b, dtype=float)
    if x.ndim != 1 or x.shape != y.shape or x.size < 2:
        raise ValueError(
            f"a and b must be 1-D per-episode returns of the same length >= 2 (paired), "
            f"got shapes {x.shape} and {y.shape}"
        )
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError("a and b must be finite")
    d = x - y
    n = d.size
    mean, sd = float(d.mean()), float(d.std(ddof=1))
    half = float(student_t.ppf(0.5 + conf / 2.0, n - 1)) * sd / np.sqrt(n)
    _, blo, bhi = stratified_bootstrap(np.mean, d, reps=reps, conf=conf, seed=seed)
    lo, hi = mean - half, mean + half
    return {
        "mean": mean,
        "t_low": lo,
        "t_high": hi,
        "boot_low": blo,
        "boot_high": bhi,
        "sd": sd,
        "n": n,
        "wins": int((d > 0).sum()),
        "excludes_zero": bool((lo > 0 and blo > 0) or (hi < 0 and bhi < 0)),
    }
