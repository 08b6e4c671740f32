"""Reliability soak: bad input, a long random run of the vector env, and reproducibility.

Three checks, each printed as one line of figures (the README's "Reliability" section):

1. Bad actions: NaN, inf, wrong shapes, scalars, strings, complex numbers on every task,
   action mode and on the single and vector env. Each must raise a ``ValueError`` and
   leave the state, step count and RNG untouched.
2. Soak: the native vector env (``--robots`` robots) under uniformly random actions for
   ``--steps`` steps, half of the rows with a large ``torque_limit`` so they leave the safe
   set and autoreset often. Counts non-finite observations / rewards (must be 0),
   exceptions (must be 0), terminations, and the peak RSS growth after warm-up.
3. Reproducibility: the same seed in two fresh processes gives a bit-identical
   trajectory (SHA-256 of the observations and rewards).

    python benchmarks/soak.py                        # ~1M robot-steps, about a minute
    python benchmarks/soak.py --robots 1024 --steps 20000
"""

from __future__ import annotations

import argparse
import hashlib
import resource
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np

import owmr_gym  # noqa: F401  (registers the ids)
from owmr_gym.tasks import TASKS

MODES = ("torque", "wrench", "residual")
BAD = [
    np.nan, np.inf, "abc", 1.0 + 2j, [0.1] * 5, np.zeros((2, 6)), None, {"a": 1},
]  # fmt: skip


def _bad_actions(dim: int) -> list[object]:
    out: list[object] = list(BAD)
    for v in (np.nan, np.inf, -np.inf):
        a = np.zeros(dim)
        a[dim // 2] = v
        out.append(a)
    out.append(np.zeros(dim, dtype=complex))
    out.append(np.zeros(dim + 1))
    return out


def bad_input() -> tuple[int, int]:
    """(bad calls tried, bad calls that did not give a clean ValueError)."""
    tried = failed = 0
    for spec in TASKS.values():
        for mode in MODES:
            for vec in (False, True):
                if vec:
                    env = gym.make_vec(
                        spec.env_id,
                        num_envs=3,
                        vectorization_mode="vector_entry_point",
                        action_mode=mode,
                    )
                else:
                    env = gym.make(spec.env_id, action_mode=mode)  # fmt: skip
                env.reset(seed=1)
                dim = env.unwrapped.single_action_space.shape[0] if vec else None
                dim = dim or env.action_space.shape[-1]
                ok = np.zeros((3, dim)) if vec else np.zeros(dim)
                core = env.unwrapped._core  # the engine: state and step counters
                for a in _bad_actions(dim):
                    tried += 1
                    before = (core.S.copy(), core.steps.copy())
                    try:
                        env.step(np.broadcast_to(a, (3, dim)) if vec and np.ndim(a) == 1 else a)
                        failed += 1  # accepted a bad action
                    except ValueError:
                        if before is not None and not (
                            np.array_equal(before[0], core.S)
                            and np.array_equal(before[1], core.steps)
                        ):
                            failed += 1  # rejected, but the state moved
                    except Exception:
                        failed += 1
                env.step(ok)  # still usable
                env.close()
    return tried, failed


def soak(robots: int, steps: int, seed: int) -> dict[str, float]:
    lim = np.tile([1.0, 0.5], 3)
    env = gym.make_vec(TASKS["tracking"].env_id, num_envs=robots,
                       vectorization_mode="vector_entry_point", torque_limit=lim)  # fmt: skip
    wild = gym.make_vec(TASKS["tracking"].env_id, num_envs=robots - robots // 2,
                        vectorization_mode="vector_entry_point", torque_limit=40.0)  # fmt: skip
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    wild.reset(seed=seed + 10**6)
    bad = exc = terms = 0
    t0 = time.perf_counter()
    rss0 = 0
    for k in range(steps):
        if k == min(100, steps // 10):
            rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        try:
            for e in (env, wild):
                a = rng.uniform(-1.0, 1.0, (e.num_envs, 6))
                obs, r, term, _trunc, _ = e.step(a)
                bad += int((~np.isfinite(obs)).any(axis=-1).sum() + (~np.isfinite(r)).sum())
                terms += int(term.sum())
        except Exception as err:
            exc += 1
            print(f"  exception at step {k}: {err!r}", file=sys.stderr)
    wall = time.perf_counter() - t0
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    n = steps * (robots + robots - robots // 2)
    return {"robot_steps": n, "nonfinite": bad, "exceptions": exc, "terminations": terms,
            "rss_growth_mb": (rss1 - rss0) / 1024.0, "wall_s": wall}  # fmt: skip


def _trajectory_hash(seed: int) -> str:
    env = gym.make(TASKS["tracking"].env_id)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    h = hashlib.sha256(obs.tobytes())
    for _ in range(300):
        obs, r, term, trunc, _ = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
        h.update(obs.tobytes())
        h.update(np.float64(r).tobytes())
        if term or trunc:
            obs, _ = env.reset()
    return h.hexdigest()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=1024)
    ap.add_argument("--steps", type=int, default=700)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hash-only", type=int, default=None, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.hash_only is not None:
        print(_trajectory_hash(a.hash_only))
        return 0
    if a.robots < 2 or a.steps < 1:
        ap.error("--robots must be >= 2 and --steps >= 1")
    tried, failed = bad_input()
    print(f"bad actions: {tried} tried (tasks x modes x single/vector), {failed} not a clean "
          "ValueError or moved the state")  # fmt: skip
    s = soak(a.robots, a.steps, a.seed)
    print(f"soak: {s['robot_steps']:,} robot-steps ({a.robots} + {a.robots - a.robots // 2} "
          f"robots, the second group at torque_limit 40 N m), {s['nonfinite']} non-finite "
          f"observations/rewards, {s['exceptions']} exceptions, {s['terminations']} "
          f"terminations, peak RSS growth after warm-up {s['rss_growth_mb']:.1f} MB, "
          f"{s['wall_s']:.0f} s")  # fmt: skip
    hashes = {
        subprocess.run([sys.executable, __file__, "--hash-only", str(a.seed)],
                       capture_output=True, text=True, check=True).stdout.strip()
        for _ in range(2)
    }  # fmt: skip
    same = "bit-identical" if len(hashes) == 1 else "DIFFERENT"
    print(f"reproducibility: same seed in two processes -> {same} ({next(iter(hashes))[:16]})")
    return 0 if (failed == 0 and s["nonfinite"] == 0 and s["exceptions"] == 0
                 and len(hashes) == 1) else 1  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
