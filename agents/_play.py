"""The episode players of :func:`agents.evaluate.evaluate`: serial and batched.

- :func:`play`: one episode on one env, one ``pol.act`` per step.
- :func:`play_batch`: the episodes of a list of seeds at once on the native vector env
  (:class:`owmr_gym.envs.vector.OWMRVectorEnv`, ``gym.make_vec(...,
  vectorization_mode="vector_entry_point")``), one ``pol.act_batch`` per step for all
  of them. Its sub-env i reset with seed s_i is the single env reset with s_i, so
  with a policy whose ``act_batch`` rows equal ``act`` (:class:`~agents.policies.Policy`)
  the episodes are the serial ones, and every metric is accumulated with the same
  float64 operations in the same order (:func:`episode_metrics`): the results are bit
  for bit the serial ones.

Episodes of one batch may end at different steps (a failure, or a time limit). The
vector env runs in ``SAME_STEP`` autoreset mode: an env whose episode ended is reset
within that step (its last step's info is ``info["final_info"]``), so the policy
never sees a terminal observation; from then on its steps are ignored (zero action,
nothing accumulated) until the whole batch has ended.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["MAX_BATCH", "batch_size", "episode_metrics", "play", "play_batch"]

#: envs per batch when ``batch=True`` (bounds the memory of recorded traces: about
#: 120 bytes per env-step with ``record=True``)
MAX_BATCH = 64
TRACE_KEYS = ("t", "energy_index", "f_cs_norm", "posture_error_norm", "tau", "xi")
#: info entries a batched step reads (from ``final_info`` for the envs that just ended)
_STEP_KEYS = ("reward_posture", "reward_force", "reward_energy", "posture_error",
              "energy_index", "f_cs_norm", "saturation_count", "termination_reason", "t",
              "tau", "xi")  # fmt: skip


def batch_size(batch: object, episodes: int) -> int:
    """Envs per batch for ``evaluate(batch=...)``: 0 (serial) for False, at most
    :data:`MAX_BATCH` for True, at most ``batch`` for an int >= 1; ``ValueError`` else."""
    if isinstance(batch, bool):
        return min(int(episodes), MAX_BATCH) if batch else 0
    if not isinstance(batch, int | np.integer):
        raise ValueError(
            f"batch must be True, False or an integer >= 1 (envs per batch), "
            f"got {type(batch).__name__} {batch!r}"
        )
    if batch < 1:
        raise ValueError(f"batch must be True, False or an integer >= 1, got {batch!r}")
    return min(int(episodes), int(batch))


def episode_metrics(
    rew: float, rp: float, rf: float, re: float, e2: float, pe: float, en: float,
    fi: float, fpk: float, sat: int, k: int, nmot: int, dt: float, terminated: bool,
    reason: str,
) -> dict[str, Any]:  # fmt: skip
    """One episode's metric dict (METRICS + EXTRA + termination_reason of
    :mod:`agents.evaluate`) from its sums over k steps: rewards (total, posture, force,
    energy), sum of ||e||^2, last ||e||, sums of tau^T tau, ||f_cs||, peak ||f_cs||,
    saturated motor-steps; ``nmot`` motors, control period ``dt``."""
    return {
        "return": rew,
        "posture_error_rms": math.sqrt(e2 / k),
        "posture_error_final": pe,
        "energy_index": en * dt,
        "internal_force_integral": fi * dt,
        "internal_force_peak": fpk,
        "saturation": sat / (k * nmot),
        "failures": int(bool(terminated)),
        "return_posture": rp,
        "return_force": rf,
        "return_energy": re,
        "length": k,
        "termination_reason": reason,
    }


def play(
    env: Any, pol: Any, obs: np.ndarray, info: dict[str, Any], dt: float, record: bool
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Play one episode of ``pol`` from the env state just reset (``obs``, ``info``);
    the episode's metrics (:func:`episode_metrics`) and, with ``record``, its traces
    (:class:`agents.evaluate.EvalResult`)."""
    pol.reset()
    nmot = 2 * env.unwrapped.params.n  # motors (v2 wrench actions have 3 + 2n entries)
    start = True
    rew, rp, rf, re, e2, en, fi, fpk, sat, k = (0.0,) * 9 + (0,)
    tr: dict[str, list] = {key: [] for key in TRACE_KEYS}
    terminated = False
    pe = 0.0
    while True:
        a = pol.act(obs, info, start)
        start = False
        obs, r, terminated, truncated, info = env.step(a)
        k += 1
        rew += r
        rp += info["reward_posture"]
        rf += info["reward_force"]
        re += info["reward_energy"]
        pe = float(np.linalg.norm(info["posture_error"]))
        e2 += pe * pe
        en += info["energy_index"]
        fi += info["f_cs_norm"]
        fpk = max(fpk, info["f_cs_norm"])
        sat += info["saturation_count"]
        if record:
            tr["t"].append(info["t"])
            tr["energy_index"].append(info["energy_index"])
            tr["f_cs_norm"].append(info["f_cs_norm"])
            tr["posture_error_norm"].append(pe)
            tr["tau"].append(info["tau"])
            tr["xi"].append(info["xi"])
        if terminated or truncated:
            break
    reason = info.get("termination_reason", "")
    ep = episode_metrics(rew, rp, rf, re, e2, pe, en, fi, fpk, sat, k, nmot, dt, terminated, reason)
    return ep, ({key: np.asarray(v) for key, v in tr.items()} if record else {})


def _row_norms(e: np.ndarray) -> np.ndarray:
    """||e_i|| of each row of e (N, 3), bit-equal to ``np.linalg.norm(e_i)`` (which is
    sqrt(e_i . e_i) through numpy's dot routine; ``np.vecdot`` uses the same routine,
    ``norm(axis=-1)`` a different summation that can differ in the last bit)."""
    if hasattr(np, "vecdot"):  # numpy >= 2
        return np.sqrt(np.vecdot(e, e))
    return np.sqrt(np.array([r.dot(r) for r in e]))


def _step_values(info: dict[str, Any], ended: np.ndarray) -> dict[str, Any]:
    """The step's own info entries: SAME_STEP put those of the ``ended`` envs into
    ``info["final_info"]`` (``info`` holds their reset)."""
    if not ended.any():
        return info
    fin = info["final_info"]
    out = {}
    for key in _STEP_KEYS:
        v = np.array(info[key])  # a copy: the env's arrays are left alone
        v[ended] = fin[key][ended]
        out[key] = v
    return out


def make_vec(env_id: str, env_kwargs: dict[str, Any], num_envs: int) -> Any:
    """``gym.make_vec`` of the native vector env (SAME_STEP autoreset) with the single
    env's keyword arguments (``max_episode_steps`` included), already checked by
    :func:`agents.evaluate.make_env`."""
    import warnings

    import gymnasium as gym
    from gymnasium.vector import AutoresetMode

    import owmr_gym  # noqa: F401  (registers the ids)

    with warnings.catch_warnings():  # v0 on purpose, as agents.policies.gym_make
        warnings.filterwarnings("ignore", message=".*is out of date", category=DeprecationWarning)
        return gym.make_vec(
            env_id,
            num_envs=num_envs,
            vectorization_mode="vector_entry_point",
            autoreset_mode=AutoresetMode.SAME_STEP,
            **env_kwargs,
        )


def play_batch(
    env_id: str,
    env_kwargs: dict[str, Any],
    pol: Any,
    seeds: list[int],
    options: dict[str, Any] | None,
    dt: float,
    record: bool,
    size: int,
) -> list[tuple[dict[str, Any], dict[str, np.ndarray]]]:
    """Play the episodes ``reset(seed=s)`` for every s in ``seeds`` (with ``options``),
    at most ``size`` at a time on one vector env; (metrics, traces) per seed, in order,
    as :func:`play` gives them. The batches are near-equal in size."""
    n_parts = math.ceil(len(seeds) / size)
    q, r = divmod(len(seeds), n_parts)
    sizes = [q + 1] * r + [q] * (n_parts - r)  # near-equal, as np.array_split
    envs: dict[int, Any] = {}  # one vector env per batch size (at most two sizes)
    out: list[tuple[dict[str, Any], dict[str, np.ndarray]]] = []
    try:
        i = 0
        for n in sizes:
            if n not in envs:
                envs[n] = make_vec(env_id, env_kwargs, n)
            out += _play_chunk(envs[n], pol, list(seeds[i : i + n]), options, dt, record)
            i += n
    finally:
        for venv in envs.values():
            venv.close()
    return out


def _play_chunk(
    venv: Any, pol: Any, seeds: list[int], options: dict[str, Any] | None, dt: float, record: bool
) -> list[tuple[dict[str, Any], dict[str, np.ndarray]]]:
    """One batch: N = len(seeds) episodes played to their ends on ``venv`` (N envs)."""
    N = len(seeds)
    nmot = 2 * venv.unwrapped.params.n
    A = venv.single_action_space.shape[0]
    obs, info = venv.reset(seed=seeds, options=options)
    pol.reset()
    # per-env sums over its steps, as play()'s scalars
    rew, rp, rf, re, e2, en, fi, fpk, pe = (np.zeros(N) for _ in range(9))
    sat, k = np.zeros(N, dtype=np.int64), np.zeros(N, dtype=np.int64)
    term_at = np.zeros(N, dtype=bool)
    reason = [""] * N
    alive = np.ones(N, dtype=bool)
    start = np.ones(N, dtype=bool)
    tr: dict[str, list[np.ndarray]] = {key: [] for key in TRACE_KEYS}
    while alive.any():
        a = np.array(pol.act_batch(obs, info, start), dtype=np.float64)
        if a.shape != (N, A):
            raise ValueError(
                f"policy {getattr(pol, 'name', pol)!r}: act_batch returned actions of shape "
                f"{a.shape}, expected {(N, A)}"
            )
        start = np.zeros(N, dtype=bool)
        a[~alive] = 0.0  # ended envs: ignored steps
        obs, r, term, trunc, info = venv.step(a)
        ended = alive & (term | trunc)
        v = _step_values(info, ended)
        m = slice(None) if alive.all() else alive  # the envs whose steps count
        p = _row_norms(v["posture_error"])
        k[m] += 1
        rew[m] += r[m]
        rp[m] += v["reward_posture"][m]
        rf[m] += v["reward_force"][m]
        re[m] += v["reward_energy"][m]
        pe[m] = p[m]
        e2[m] += p[m] * p[m]
        en[m] += v["energy_index"][m]
        fi[m] += v["f_cs_norm"][m]
        f = v["f_cs_norm"][m]
        fpk[m] = np.where(f > fpk[m], f, fpk[m])  # Python's max(fpk, f), NaN included
        sat[m] += v["saturation_count"][m]
        if record:
            for key, x in (("t", v["t"]), ("energy_index", v["energy_index"]),
                           ("f_cs_norm", v["f_cs_norm"]), ("posture_error_norm", p),
                           ("tau", v["tau"]), ("xi", v["xi"])):  # fmt: skip
                tr[key].append(np.array(x, dtype=np.float64))
        for i in np.flatnonzero(ended):
            term_at[i] = bool(term[i])
            reason[i] = str(v["termination_reason"][i])
        alive &= ~ended
    stacked = {key: np.stack(x) for key, x in tr.items()} if record else {}  # (T, N, ...)
    out = []
    for i in range(N):
        ep = episode_metrics(
            float(rew[i]), float(rp[i]), float(rf[i]), float(re[i]), float(e2[i]),
            float(pe[i]), float(en[i]), float(fi[i]), float(fpk[i]), int(sat[i]), int(k[i]),
            nmot, dt, bool(term_at[i]), reason[i],
        )  # fmt: skip
        L = int(k[i])
        out.append((ep, {key: x[:L, i].copy() for key, x in stacked.items()}))
    return out
