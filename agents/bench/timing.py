"""Timing and the result table of ``owmr bench``: :class:`Row`, :func:`median_rate`,
the Pendulum-v1 anchor rate and the markdown table."""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["Row", "median_rate", "pendulum_rate", "run_env", "table"]


@dataclass
class Row:
    """One line of the table: ``value`` in ``unit``; ``ratio`` to Pendulum-v1 steps/s."""

    name: str
    config: str
    value: float | None = None
    unit: str = ""
    ratio: float | None = None
    goal: str = ""
    note: str = ""

    def cells(self) -> list[str]:
        if self.value is None:
            return [self.name, self.config, self.note, "", self.goal]
        v = _fmt(self.value) + (f" {self.unit}" if self.unit else "")
        r = "" if self.ratio is None else f"{self.ratio:.3g}x"
        if self.note:
            v = f"{v} ({self.note})"
        return [self.name, self.config, v, r, self.goal]


def _fmt(x: float) -> str:
    if x == 0 or not math.isfinite(x):
        return f"{x:g}"
    if abs(x) >= 1e4:
        return f"{x:,.0f}"
    return f"{x:.3g}"


def median_rate(chunk: Callable[[], object], units: float, repeats: int, min_time: float) -> float:
    """Median of ``repeats`` rates (units per second) of ``chunk`` (which does ``units``
    of work per call), each repeat calling it enough times to last ``min_time`` s."""
    chunk()  # warm-up (JIT, caches)
    calls, t = 1, 0.0
    while True:
        t0 = time.perf_counter()
        for _ in range(calls):
            chunk()
        t = time.perf_counter() - t0
        if t >= min_time or calls >= 1 << 20:
            break
        calls = max(calls * 2, int(calls * min_time / max(t, 1e-9)))
    rates = [calls * units / t]
    for _ in range(repeats - 1):
        t0 = time.perf_counter()
        for _ in range(calls):
            chunk()
        rates.append(calls * units / (time.perf_counter() - t0))
    return statistics.median(rates)


def pendulum_rate(repeats: int, min_time: float, steps: int = 1000) -> float:
    """Pendulum-v1 steps/s through gym.make, actions drawn beforehand."""
    import gymnasium as gym

    env = gym.make("Pendulum-v1")
    env.reset(seed=0)
    acts = np.random.default_rng(0).uniform(-2.0, 2.0, size=(steps, 1)).astype(np.float32)
    return median_rate(lambda: run_env(env, acts), steps, repeats, min_time)


def run_env(env, acts) -> None:
    for a in acts:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()


def table(rows: list[Row]) -> str:
    """The rows as a markdown table."""
    head = ["measurement", "configuration", "value", "ratio to Pendulum-v1", "goal (issues 6, 10)"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    lines += ["| " + " | ".join(c.replace("|", "/") for c in r.cells()) + " |" for r in rows]
    return "\n".join(lines)
