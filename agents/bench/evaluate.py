"""``owmr bench`` rows of the batched evaluation (issue 11): :func:`agents.evaluate.evaluate`
with its episodes played one after another (``batch=False``) against all at once on the
native vector env (``batch=True``, the default), for one reference controller and one
trained agent (row by row through the network, the exact mode, and with one batched
forward), as a speed-up: serial wall time / batched wall time, the same episodes."""

from __future__ import annotations

import statistics
import time
from typing import Any

from .timing import Row

__all__ = ["EVAL_CASES", "evaluate_rows"]

#: (label, policy, task): what the rows time (the agent: the shipped PPO of the task)
EVAL_CASES = (
    ("controller", "inverse-dynamics-ifc", "tracking"),
    ("agent", "ppo", "tracking"),
    ("agent, exact_batch=False", "ppo", "tracking"),
)


def _policy(name: str, task: str, exact: bool) -> Any:
    from agents.policies import AGENT_NAMES, PRETRAINED_DIR, load_agent

    if name not in AGENT_NAMES:
        return name
    pol = load_agent(PRETRAINED_DIR / task / name, name=name)
    pol.exact_batch = exact
    return pol


def _seconds(fns: tuple[Any, ...], repeats: int) -> list[float]:
    """Median wall time of each of ``fns``, called in turn ``repeats`` times (interleaved,
    so a slower moment of a shared machine hits both alike)."""
    out: list[list[float]] = [[] for _ in fns]
    for _ in range(repeats):
        for f, times in zip(fns, out, strict=True):
            t0 = time.perf_counter()
            f()
            times.append(time.perf_counter() - t0)
    return [statistics.median(t) for t in out]


def evaluate_rows(episodes: int, steps: int, repeats: int) -> list[Row]:
    """One row per :data:`EVAL_CASES`: ``episodes`` episodes of ``steps`` steps, recorded
    (as ``owmr compare`` runs them), median of ``repeats`` interleaved timings."""
    from agents.evaluate import evaluate

    rows = []
    kw = {"max_episode_steps": int(steps)}
    for label, name, task in EVAL_CASES:
        pol = _policy(name, task, exact="exact_batch=False" not in label)

        def run(batch: bool, n: int = episodes, pol: Any = pol, task: str = task) -> None:
            evaluate(pol, task, n, 0, env_kwargs=kw, record=True, batch=batch)

        run(False, 1)  # warm-up: kernels, the vector env's first build
        run(True, 2)
        serial, batched = _seconds((lambda run=run: run(False), lambda run=run: run(True)), repeats)
        work = episodes * steps
        rows.append(
            Row(
                "evaluate, batched vs serial",
                f"{label} {name} on {task}, {episodes} episodes x {steps} steps, record=True",
                serial / batched,
                "x faster",
                None,
                "report",
                f"serial {work / serial:,.0f}, batched {work / batched:,.0f} env-steps/s",
            )
        )
    return rows
