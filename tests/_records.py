"""The record of an env run that the residual-mode tests compare entry by entry."""

from __future__ import annotations

from typing import Any


def run_record(env: Any, actions: Any, seed: int) -> list:
    """Observations, rewards, ends, applied torques, saturation counts and full
    observations of a run, in order (the single env resets after an end; the vector env
    autoresets): every 7 entries after the first are one step's (obs, reward, terminated,
    truncated, tau, saturation_count, full_obs)."""
    o, _ = env.reset(seed=seed)
    out = [o]
    vec = hasattr(env, "num_envs")
    for a in actions:
        o, r, t, tr, info = env.step(a)
        out += [o, r, t, tr, info["tau"], info["saturation_count"], info["full_obs"]]
        if not vec and (t or tr):
            out.append(env.reset()[0])
    return out
