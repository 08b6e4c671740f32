"""How sharp the best reference is as the start of a residual policy search (issue 11)

    python docs/benchmark/sharpness.py [--sections tracking-field regulation-field]

The ARS agents (``agents/ars.py``, ``agents/hyperparams/ars_residual_field.yml``) start
from a zero linear policy on top of the section's best reference, in the residual mode of
that YAML, and move along the paired differences R(theta + nu delta) - R(theta - nu delta)
of random directions delta. This script measures, at theta = 0 and for each step nu of
:data:`NUS`, what such a search sees: :data:`DIRECTIONS` random directions (W, b) ~ N(0, I)
of the policy a = clip(W o~ + b, -1, 1), o~ = clip((o - mu) / sqrt(var + 1e-8), +-10)
as VecNormalize normalises (mu, var: the zero policy's own rollouts), each played with
both signs on the same :data:`EPISODES` episodes (seeds :data:`SEED0` + i, disjoint from
every other seed set, the ARS training seeds included), side by side on one vector env
with the zero policy:

- ``cost``: (R+ + R-) / 2 - R0 per episode, the mean over directions: what exploring at
  step nu costs (second order; a negative number at every nu is a maximum); also per
  direction (``cost_by_direction``: the mean over the episodes);
- ``slope``: per direction the paired difference (R+ - R-) / 2 over the episodes, its mean,
  standard error and t = mean / se: what a search step can follow (first order).

Writes ``docs/benchmark/SECTION/sharpness.json``; ``make_page.py`` shows it.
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
from agents.train import load_hyperparams
from owmr_gym import controllers

ROOT = Path(__file__).resolve().parents[2]
HYPERPARAMS = ROOT / "agents" / "hyperparams" / "ars_residual_field.yml"
SECTIONS = {"tracking-field": "tracking", "regulation-field": "regulation"}
NUS = (0.02, 0.005, 0.00125)  #: the search steps (per weight, normalised observations)
DIRECTIONS = 16
EPISODES = 32
SEED0 = 2 * 10**6  #: below agents.ars.TRAIN_SEED_MIN, above the validation seeds 10**6 + j
CLIP = 10.0  #: VecNormalize's clip_obs
EPS = 1e-8  #: VecNormalize's epsilon


Norm = tuple[np.ndarray, np.ndarray] | None


def _rollout(venv: Any, seeds: list[int], W: np.ndarray, b: np.ndarray,
             norm: Norm) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Per robot the return of one episode (robot r plays seeds[r]) under a = clip(W_r o~ +
    b_r); o~ the observation normalised by ``norm`` (None: W must be zero). Also the
    observations of every step of every robot (N x T, D)."""
    obs, _ = venv.reset(seed=seeds)
    N = len(seeds)
    ret, done, seen = np.zeros(N), np.zeros(N, bool), []
    while not done.all():
        seen.append(obs[~done].copy())
        o = obs if norm is None else np.clip((obs - norm[0]) / norm[1], -CLIP, CLIP)
        a = np.clip(np.einsum("rad,rd->ra", W, o) + b, -1.0, 1.0)
        obs, r, term, trunc, _ = venv.step(a.astype(np.float32))
        ret[~done] += r[~done]
        done |= term | trunc
    return ret, np.concatenate(seen)


def _t(d: np.ndarray) -> dict[str, float]:
    m, se = float(d.mean()), float(d.std(ddof=1) / np.sqrt(len(d)))
    return {"mean": m, "se": se, "t": m / se if se > 0 else 0.0}


def run_section(section: str) -> dict[str, Any]:
    import gymnasium as gym

    task = SECTIONS[section]
    page = json.loads((ROOT / "docs" / "benchmark" / section / "results.json").read_text())
    env_id, best = page["env_id"], page["best_reference"]
    hp = load_hyperparams("ars", env_id, HYPERPARAMS)
    kw = {**hp["env_kwargs"], "controller": controllers.canonical(best, task)}
    K, M = DIRECTIONS, EPISODES
    seeds = [SEED0 + i for i in range(M)]
    venv = gym.make_vec(env_id, (2 * K + 1) * M, vectorization_mode="vector_entry_point", **kw)
    A, D = venv.single_action_space.shape[0], venv.single_observation_space.shape[0]
    zeros = lambda n: (np.zeros((n, A, D)), np.zeros((n, A)))  # noqa: E731
    t0 = time.time()
    z = gym.make_vec(env_id, M, vectorization_mode="vector_entry_point", **kw)
    r0, seen = _rollout(z, seeds, *zeros(M), None)
    z.close()
    norm = (seen.mean(axis=0), np.sqrt(seen.var(axis=0) + EPS))
    rng = np.random.default_rng(0)
    out: dict[str, Any] = {}
    for nu in NUS:
        dW, db = rng.normal(size=(K, A, D)), rng.normal(size=(K, A))
        W = np.concatenate([nu * dW, -nu * dW, np.zeros((1, A, D))])  # +, -, zero policy
        b = np.concatenate([nu * db, -nu * db, np.zeros((1, A))])
        ret, _ = _rollout(venv, seeds * (2 * K + 1), np.repeat(W, M, axis=0),
                          np.repeat(b, M, axis=0), norm)  # fmt: skip
        R = ret.reshape(2 * K + 1, M)
        plus, minus, zero = R[:K], R[K : 2 * K], R[2 * K]
        if not np.array_equal(zero, r0):  # the same episodes, side by side: the same returns
            raise SystemExit(f"{section}: the zero policy's returns differ between two runs")
        cost = ((plus + minus) / 2 - zero).mean(axis=0)  # per episode, over directions
        slopes = [_t((p - m) / 2) for p, m in zip(plus, minus, strict=True)]
        out[f"{nu:g}"] = {
            "nu": nu,
            "zero_return": float(zero.mean()),
            "cost": _t(cost),
            "cost_by_direction": ((plus + minus) / 2 - zero).mean(axis=1).tolist(),
            "slopes": slopes,
            "abs_t_median": float(np.median([abs(s["t"]) for s in slopes])),
            "abs_t_over_2": int(sum(abs(s["t"]) > 2 for s in slopes)),
        }
    venv.close()
    return {
        "command": f"python docs/benchmark/sharpness.py --sections {section}",
        "env_id": env_id,
        "best_reference": best,
        "env_kwargs": kw,
        "hyperparams": str(HYPERPARAMS.relative_to(ROOT)),
        "directions": K,
        "episodes": M,
        "seeds": seeds,
        "zero_policy_return": float(r0.mean()),
        "steps": out,
        "seconds": round(time.time() - t0, 1),
    }


def _report(section: str, res: dict[str, Any]) -> None:
    for nu, s in res["steps"].items():
        c = s["cost"]
        print(f"{section} nu={nu}: cost {c['mean']:+.2f} (se {c['se']:.2f}); |t| median "
              f"{s['abs_t_median']:.1f}, {s['abs_t_over_2']} of {res['directions']} over 2 "
              f"({res['seconds']} s)")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    return run_sections(__doc__, SECTIONS, "sharpness.json", run_section, _report, argv)


if __name__ == "__main__":
    sys.exit(main())
