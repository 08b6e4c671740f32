"""The learned agents' action structures without learning: a constant action, chosen on the
tuning seeds (what an agent of a structured action space has to beat to have learned
anything)

    python docs/benchmark/structured.py [--sections regulation-field tracking-field regulation]

Two agent configurations act through a structure around a reference policy A, the
section's best reference without an output cap (``results.json``; a ``-field-capped``
reference is the cap structure itself):

- ``blend`` (``residual_space="blend"``): tau = tau_A + w (tau_B - tau_A) per motor, B the
  PD+ law (eq. 13) with A's gain set, w = (1 + a) / 2;
- ``cap`` (``residual_space="cap"``): tau = clip(tau_A, +-k torque_limit), the cap k =
  1 + residual_scale min(0, a).

For each, the same action on every motor and step, a = const, is a controller, not a
learned policy. This script picks the best constant of a grid (:data:`GRID`) on the
TUNING seeds (``baselines.tuning.TUNE_SEEDS``, disjoint from the page's evaluation seeds
0..E-1 and the agents' validation seeds), scores it on the page's episodes, and writes
the paired per-episode difference against the best reference and, for every learned
agent configuration of that structure on the page (the aggregate over its training
seeds: the per-episode mean return), the paired difference of the agent against the
constant. Self-check: the constant that is the reference itself (w = 0, k = 1)
reproduces the page's returns of A. Writes
``docs/benchmark/SECTION/structured.json``; ``make_page.py`` shows it.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from _sections import run_sections

import owmr_gym  # noqa: F401  (registers the envs)
from agents.compare import best_uncapped
from agents.evaluate import evaluate
from agents.policies import Policy
from agents.stats import paired_difference
from baselines.tuning import TUNE_SEEDS
from owmr_gym import controllers

ROOT = Path(__file__).resolve().parents[2]
#: the sections with structured agents (Tracking-v2 has none: its constant blends lose, -168.1
#: at w = 0.5 against inverse-dynamics-tuned's -107.4)
SECTIONS = {
    "regulation-field": "regulation",
    "tracking-field": "tracking",
    "regulation": "regulation",
}
#: structure -> (the constant weights w or caps k of the grid, the reference's own value)
GRID: dict[str, tuple[tuple[float, ...], float]] = {
    "blend": ((0.0, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1.0), 0.0),
    "cap": ((1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4), 1.0),
}
#: the cap structure's residual_scale (k = 1 + CAP_SCALE * min(0, a)); any scale >= 0.6
#: reaches the grid
CAP_SCALE = 0.7
#: the reference's returns must be reproduced to this (the same episodes, general path)
REPRODUCE_TOL = 1e-6


class ConstantPolicy(Policy):
    """The same action a (A,) on every step and robot (batched)."""

    kind = "constant"
    batched = True

    def __init__(self, name: str, action: np.ndarray, env_kwargs: dict[str, Any]) -> None:
        self.name = name
        self.action = np.asarray(action, dtype=np.float32)
        self.env_kwargs = dict(env_kwargs)

    def act(self, obs: np.ndarray, info: dict[str, Any], episode_start: bool) -> np.ndarray:
        return self.action.copy()

    def act_batch(
        self, obs: np.ndarray, info: dict[str, Any], episode_start: np.ndarray
    ) -> np.ndarray:
        return np.tile(self.action, (len(obs), 1))


def structure(kind: str, ref: str, task: str, value: float) -> ConstantPolicy:
    """The constant policy of structure ``kind`` around the reference policy ``ref`` (a
    controller name): weight w of PD+ (blend) or cap fraction k (cap)."""
    spec = controllers.parse(ref, task)
    kw: dict[str, Any] = {"action_mode": "residual", "controller": spec.name}
    if kind == "blend":
        other = _twin(spec.name, task)
        kw.update(residual_space="blend", blend_controller=other)
        a = 2.0 * value - 1.0  # w = (1 + a) / 2
        label = f"blend w={value:g} of {spec.name} -> {other}"
    else:
        kw.update(residual_space="cap", residual_scale=CAP_SCALE)
        a = -(1.0 - value) / CAP_SCALE  # k = 1 + scale * a for a <= 0
        label = f"cap k={value:g} on {spec.name}"
    return ConstantPolicy(label, np.full(6, a), kw)


def _returns(res: Any) -> np.ndarray:
    return np.array([e["return"] for e in res.episodes], dtype=float)


def _agent_returns(
    page: dict, kind: str, task: str | None = None, base: str | None = None
) -> dict[str, np.ndarray]:
    """{aggregate label: per-episode mean return over its training seeds} of the page's
    agent configurations acting through ``kind`` around the controller ``base`` (a
    canonical name; a blend's second controller the PD+ twin of its gain set; None: any)."""
    out = {}
    members = {r["policy"]: r for r in page["rows"] if r["kind"] == "agent"}
    for row in page["rows"]:
        itf = row.get("interface") or {}
        if row["kind"] != "agent-aggregate" or itf.get("residual_space") != kind:
            continue
        if base is not None and not all(
            _same_structure(members[m]["interface"], kind, task, base) for m in row["members"]
        ):
            continue
        eps = np.array([[e["return"] for e in page["episodes"][m]] for m in row["members"]])
        out[row["policy"]] = eps.mean(axis=0)
    return out


def _same_structure(itf: dict, kind: str, task: str | None, base: str) -> bool:
    """Whether an agent's interface acts around ``base`` (and, blending, its PD+ twin)."""
    if itf.get("controller") != base:
        return False
    if kind != "blend":
        return True
    other = itf.get("env_kwargs", {}).get("blend_controller")
    return other is not None and controllers.canonical(other, task) == _twin(base, task)


def _twin(ref: str, task: str | None) -> str:
    """The PD+ law with the gain set and modifier of ``ref``: a blend's second controller."""
    spec = controllers.parse(ref, task)
    return controllers.ControllerSpec("pdplus", spec.modifier, spec.gains).name


def _diff(a: np.ndarray, b: np.ndarray) -> dict[str, Any]:
    d = paired_difference(a, b)
    return {k: d[k] for k in ("mean", "t_low", "t_high", "wins", "n", "excludes_zero")}


def run_section(section: str) -> dict[str, Any]:
    task = SECTIONS[section]
    page = json.loads((ROOT / "docs" / "benchmark" / section / "results.json").read_text())
    env_id, best = page["env_id"], page["best_reference"]
    base = best_uncapped(page)
    episodes = len(page["episodes"][best])
    first = int(page["episodes"][best][0]["seed"])  # the page's episodes: first .. first+E-1
    ref_name = controllers.canonical(base, task)
    best_returns = np.array([e["return"] for e in page["episodes"][best]])
    page_returns = np.array([e["return"] for e in page["episodes"][base]])
    tune0, tune_n = TUNE_SEEDS[0], len(TUNE_SEEDS)
    assert TUNE_SEEDS == tuple(range(tune0, tune0 + tune_n))  # evaluate plays seed0 + i
    out: dict[str, Any] = {}
    for kind, (grid, own) in GRID.items():
        t0 = time.time()
        tune = {
            v: float(_returns(evaluate(structure(kind, ref_name, task, v), task, tune_n, tune0,
                                       env_id=env_id)).mean())
            for v in grid
        }  # fmt: skip
        pick = max(grid, key=lambda v: tune[v])
        score = {
            v: _returns(evaluate(structure(kind, ref_name, task, v), task, episodes, first,
                                 env_id=env_id))
            for v in sorted({pick, own})
        }  # fmt: skip
        gap = float(np.max(np.abs(score[own] - page_returns)))
        if gap > REPRODUCE_TOL * max(1.0, float(np.max(np.abs(page_returns)))):
            raise SystemExit(
                f"{section}: {kind} at the reference's own value does not reproduce the "
                f"page's {base} returns (max difference {gap:.3g}); re-run owmr compare first"
            )
        agents = _agent_returns(page, kind, task, ref_name)
        out[kind] = {
            "policy": structure(kind, ref_name, task, pick).name,
            "env_kwargs": structure(kind, ref_name, task, pick).env_kwargs,
            "grid": list(grid),
            "tune_returns": {f"{v:g}": r for v, r in tune.items()},
            "chosen": pick,
            "reproduces_page": {"max_abs_difference": gap},
            "mean_return": float(score[pick].mean()),
            "vs_best_reference": _diff(score[pick], best_returns),
            "vs_base": _diff(score[pick], page_returns),
            "agents_vs_constant": {
                label: {"mean_return": float(r.mean()), **_diff(r, score[pick])}
                for label, r in agents.items()
            },
            "returns": score[pick].tolist(),
            "seconds": round(time.time() - t0, 1),
        }
    return {
        "command": f"python docs/benchmark/structured.py --sections {section}",
        "env_id": env_id,
        "best_reference": best,
        "best_reference_return": float(best_returns.mean()),
        "base": base,
        "episodes": episodes,
        "seeds": list(range(first, first + episodes)),
        "tune_seeds": list(TUNE_SEEDS),
        "structures": out,
    }


def _report(section: str, res: dict[str, Any]) -> None:
    for kind, s in res["structures"].items():
        d = s["vs_best_reference"]
        print(f"{section} {kind}: {s['policy']}: {s['mean_return']:.1f} "
              f"({d['mean']:+.1f} [{d['t_low']:+.1f}, {d['t_high']:+.1f}] vs "
              f"{res['best_reference']}) in {s['seconds']} s")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    return run_sections(__doc__, SECTIONS, "structured.json", run_section, _report, argv)


if __name__ == "__main__":
    sys.exit(main())
