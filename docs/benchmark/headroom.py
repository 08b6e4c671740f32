"""What do the field conditions cost the best reference controller? (the headroom of the
field tasks, measured)

    python docs/benchmark/headroom.py [--episodes 50]

On the field tasks (``owmr_gym.envs.field.FIELD_DEFAULTS``) the wheels slip (friction
plant, mu drawn per episode) and the payload m0 and body inertia I0 are drawn per episode
while the controller keeps the nominal model. The paper's laws (eqs. 13, 17) do not use
the body's mass matrix M_C at all (only M_zeta, Jbar and its derivative), so an oracle that
handed them the episode's m0 and I0 would change nothing (checked: identical returns); what
a better controller could win is what slip and the payload cost this one.

This script scores each field section's best reference policy without an output cap
(``agents.compare.best_uncapped`` of its ``results.json``; the capped arm below would cap a
capped reference twice) on the page's episodes (seeds 0..E-1) with one field condition removed at
a time, paired episode by episode with the field env itself:

- ``field``: as on the page (checked to reproduce the page's per-episode returns);
- ``rigid wheels``: ``contact="rigid"`` (no slip; mu is still drawn and unused);
- ``nominal robot``: only mu drawn (m0, I0 at Table I);
- ``rigid wheels, nominal robot``: both;
- ``capped torque (hindsight)``: the field env with the controller's torques saturated at
  a fraction k of the limit, k in CAPS, the best k chosen per episode with hindsight: an
  upper bound for a controller that knows the floor and only lowers its saturation to
  stay inside the friction cone (k = 1 is the field arm, so it never loses).

The force sensor's noise and delay do not enter these rows (inverse dynamics and PD+
without the IFC do not read the force; the reward uses the true f_cs). Writes
``docs/benchmark/SECTION/headroom.json`` (per-episode returns of every arm and the paired
differences against ``field`` with 95 % intervals); ``make_page.py`` shows it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import owmr_gym  # noqa: F401  (registers the envs)
from agents.compare import best_uncapped
from agents.evaluate import evaluate
from agents.stats import paired_difference
from baselines.factory import build
from owmr_gym.envs.field import FIELD_DEFAULTS
from owmr_gym.params import RobotParams

ROOT = Path(__file__).resolve().parents[2]
SECTIONS = {"regulation-field": "regulation", "tracking-field": "tracking"}
#: arm -> the env keywords it overrides on the field env (derived from FIELD_DEFAULTS)
ARMS: dict[str, dict[str, Any]] = {
    "field": {},
    "rigid wheels": {"contact": "rigid"},
    "nominal robot": {"randomize": {"mu": FIELD_DEFAULTS["randomize"]["mu"]}},
    "rigid wheels, nominal robot": {
        "contact": "rigid",
        "randomize": {"mu": FIELD_DEFAULTS["randomize"]["mu"]},
    },
}
#: fractions of the torque limit of the capped arm (1.0 first: the field arm itself)
CAPS = (1.0, 0.8, 0.6, 0.4)
CAPPED = "capped torque (hindsight)"
#: residual scales whose reach is reported (the benchmark's residual configurations)
RESIDUAL_SCALES = (0.2, 1.0)
#: the page's returns must be reproduced to this (the same env path, so to round-off)
REPRODUCE_TOL = 1e-6


def drawn_mu(env_id: str, episodes: int) -> list[float]:
    """The floor's mu the field env draws for the episodes reset with seeds 0..E-1."""
    env = gym.make(env_id)
    try:
        out = []
        for s in range(episodes):
            env.reset(seed=s)
            out.append(float(env.unwrapped.episode_params.mu))
        return out
    finally:
        env.close()


def saturation(ctrl: Any, env_id: str, episodes: int, scales: tuple[float, ...]) -> dict:
    """How often the controller's raw torque is beyond the limit on the field env, and
    beyond the reach of a residual of each scale s (|tau_ref| >= (1 + s) x the limit: no
    residual u in +-s x limit changes the applied torque clip(tau_ref + u)). Returns the
    fractions of motor-steps and the returns (the field arm's, played step by step here)."""
    env = gym.make(env_id)
    lim = np.asarray(env.unwrapped.cfg.torque_limit, dtype=float)
    over, beyond, steps, rets = 0, dict.fromkeys(scales, 0), 0, []
    try:
        for s in range(episodes):
            _, info = env.reset(seed=s)
            ctrl.reset()
            ret, done = 0.0, False
            while not done:
                tau = np.asarray(ctrl.predict(info["full_obs"])[0], dtype=float)
                r = np.abs(tau) / lim
                over += int(np.sum(r > 1.0))
                for k in scales:
                    beyond[k] += int(np.sum(r >= 1.0 + k))
                steps += r.size
                _, rew, term, trunc, info = env.step(np.clip(tau / lim, -1.0, 1.0))
                ret, done = ret + float(rew), term or trunc
            rets.append(ret)
    finally:
        env.close()
    return {
        "motor_steps": steps,
        "beyond_limit": over / steps,
        "beyond_residual_reach": {str(k): beyond[k] / steps for k in scales},
        "returns": rets,
    }


def _returns(res: Any) -> np.ndarray:
    return np.array([e["return"] for e in res.episodes], dtype=float)


def run_section(section: str, episodes: int) -> dict[str, Any]:
    task = SECTIONS[section]
    page = json.loads((ROOT / "docs" / "benchmark" / section / "results.json").read_text())
    env_id, best = page["env_id"], best_uncapped(page)  # a capped one would cap twice
    page_returns = np.array([e["return"] for e in page["episodes"][best][:episodes]])
    dt = gym.spec(env_id).kwargs.get("dt", 0.02)
    ctrl = build(best, task=task, params=RobotParams(), dt=dt)
    out = {
        arm: _returns(evaluate(ctrl, task, episodes, 0, env_kwargs=kw, env_id=env_id))
        for arm, kw in ARMS.items()
    }
    env = gym.make(env_id)
    limit = np.asarray(env.unwrapped.cfg.torque_limit, dtype=float)  # (2n,) [N m]
    env.close()
    capped = np.stack(
        [out["field"]]
        + [
            _returns(evaluate(ctrl, task, episodes, 0, env_kwargs={"torque_limit": k * limit},
                              env_id=env_id))
            for k in CAPS[1:]
        ]
    )  # fmt: skip
    out[CAPPED] = capped.max(axis=0)
    best_cap = [CAPS[i] for i in capped.argmax(axis=0)]
    sat = saturation(ctrl, env_id, episodes, RESIDUAL_SCALES)
    if not np.allclose(sat.pop("returns"), out["field"], rtol=1e-9, atol=1e-9):
        raise SystemExit(f"{section}: the step-by-step replay does not reproduce the field arm")
    gap = float(np.max(np.abs(out["field"] - page_returns)))
    if gap > REPRODUCE_TOL * max(1.0, float(np.max(np.abs(page_returns)))):
        raise SystemExit(
            f"{section}: the field arm does not reproduce the page's {best} returns "
            f"(max difference {gap:.3g}); re-run owmr compare for this section first"
        )
    diffs = {}
    for arm in [*list(ARMS)[1:], CAPPED]:
        d = paired_difference(out[arm], out["field"])
        diffs[arm] = {k: d[k] for k in ("mean", "t_low", "t_high", "wins", "n")}
        diffs[arm]["median"] = float(np.median(out[arm] - out["field"]))
    return {
        "command": "python docs/benchmark/headroom.py" + f" --episodes {episodes}",
        "env_id": env_id,
        "policy": best,
        "episodes": episodes,
        "seeds": list(range(episodes)),
        "reproduces_page": {"max_abs_difference": gap},
        "arms": {
            **{a: kw for a, kw in ARMS.items()},
            CAPPED: {"torque_limit": f"k x {limit.tolist()}"},
        },
        "caps": list(CAPS),
        "saturation": sat,
        "best_cap": best_cap,
        "mean_return": {a: float(out[a].mean()) for a in out},
        "vs_field": diffs,
        "returns": {a: out[a].tolist() for a in out},
        "mu": drawn_mu(env_id, episodes),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=50, help="episodes (seeds 0..E-1)")
    ap.add_argument("--sections", nargs="+", default=list(SECTIONS), choices=list(SECTIONS))
    a = ap.parse_args(argv)
    if a.episodes < 2:
        ap.error("--episodes must be >= 2 (paired intervals)")
    for section in a.sections:
        t0 = time.time()
        res = run_section(section, a.episodes)
        f = ROOT / "docs" / "benchmark" / section / "headroom.json"
        f.write_text(json.dumps(res, indent=1) + "\n")
        print(f"{section}: {res['policy']} on {res['env_id']}, {time.time() - t0:.0f} s -> {f}")
        for arm, d in res["vs_field"].items():
            print(
                f"  {arm:28s} {res['mean_return'][arm]:9.1f}  vs field {d['mean']:+7.1f} "
                f"[{d['t_low']:+.1f}, {d['t_high']:+.1f}]  won {d['wins']}/{d['n']}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
