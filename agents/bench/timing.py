"""Timing and the result table of ``owmr bench``: :class:`Row`, :func:`median_rate`,
the Pendulum-v1 anchor rate and the markdown table."""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = [
    "Row", "median_rate", "paired_median", "paired_rates", "pendulum_chunk", "pendulum_rate",
    "run_env", "table",
]  # fmt: skip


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


def _calls_for(chunk: Callable[[], object], min_time: float) -> tuple[int, float]:
    """How many calls of ``chunk`` last ``min_time`` s, and the time they took (after
    one warm-up call: JIT, caches)."""
    chunk()
    calls = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(calls):
            chunk()
        t = time.perf_counter() - t0
        if t >= min_time or calls >= 1 << 20:
            return calls, t
        calls = max(calls * 2, int(calls * min_time / max(t, 1e-9)))


def _rate(chunk: Callable[[], object], calls: int, units: float) -> float:
    t0 = time.perf_counter()
    for _ in range(calls):
        chunk()
    return calls * units / (time.perf_counter() - t0)


def median_rate(chunk: Callable[[], object], units: float, repeats: int, min_time: float) -> float:
    """Median of ``repeats`` rates (units per second) of ``chunk`` (which does ``units``
    of work per call), each repeat calling it enough times to last ``min_time`` s."""
    calls, t = _calls_for(chunk, min_time)
    rates = [calls * units / t]
    rates += [_rate(chunk, calls, units) for _ in range(repeats - 1)]
    return statistics.median(rates)


def paired_rates(
    chunks: list[Callable[[], object]], units: list[float], repeats: int, min_time: float
) -> list[list[float]]:
    """Per chunk its ``repeats`` rates (units per second), measured in rounds: in each
    round every chunk runs once (enough calls to last ``min_time`` s, counted before the
    rounds), the chunks in turn, in an order reversed every other round; so the rates of
    one round shared the machine's speed and a ratio of two chunks' rates in the same
    round is not hit by its drift (:func:`paired_median`)."""
    calls = [_calls_for(c, min_time)[0] for c in chunks]
    out: list[list[float]] = [[] for _ in chunks]
    order = list(range(len(chunks)))
    for r in range(repeats):
        for i in order if r % 2 == 0 else order[::-1]:
            out[i].append(_rate(chunks[i], calls[i], units[i]))
    return out


def paired_median(ours: list[float], anchor: list[float]) -> tuple[float, float, float]:
    """(median, min, max) over rounds r of ours[r] / anchor[r]."""
    q = [a / b for a, b in zip(ours, anchor, strict=True)]
    return statistics.median(q), min(q), max(q)


def pendulum_rate(repeats: int, min_time: float, steps: int = 1000) -> float:
    """Pendulum-v1 steps/s through gym.make, actions drawn beforehand."""
    return median_rate(pendulum_chunk(steps), steps, repeats, min_time)


def pendulum_chunk(steps: int = 1000) -> Callable[[], None]:
    """``steps`` Pendulum-v1 steps through gym.make, actions drawn beforehand."""
    import gymnasium as gym

    env = gym.make("Pendulum-v1")
    env.reset(seed=0)
    acts = np.random.default_rng(0).uniform(-2.0, 2.0, size=(steps, 1)).astype(np.float32)
    return lambda: run_env(env, acts)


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
