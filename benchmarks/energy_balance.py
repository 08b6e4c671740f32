"""Integration error of the env's integration under full-scale driving (README, env defaults).

    python benchmarks/energy_balance.py

16 robots from the Regulation env's random starts (seeds 100..115), full-scale
random torques (the env's torque limits) held 2 s at a time for 10 s at the env
period dt = 0.02 s, no disturbance, full plant. For each integration: the
relative energy-balance error |K(T) - K(0) - W| / max_t K (W the motor work the
integrator reports; zero for an exact integration), the final speed, and the
final position's distance from a reference run (dop853 at rtol 1e-11).
"""

from __future__ import annotations

import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np

from owmr_gym import RobotParams
from owmr_gym.dynamics import kinetic_energy
from owmr_gym.envs.core import EnvCore, make_config
from owmr_gym.integrate import plant_step

N, DT, STEPS, HOLD = 16, 0.02, 500, 100


def starts(p: RobotParams) -> np.ndarray:
    core = EnvCore(make_config("regulation", {"params": p}), N)
    core.reset_rows(np.arange(N), [np.random.default_rng(100 + i) for i in range(N)], {})
    return core.S.copy()


def run(s0, taus, p, method, substeps, rtol=1e-7):
    s, work = s0.copy(), np.zeros(N)
    k0 = kinetic_energy(s, p)
    kmax = k0.copy()
    t0 = time.perf_counter()
    for k in range(STEPS):
        r = plant_step(
            s, taus[k // HOLD], p, DT, substeps, "full", "none", method=method, rtol=rtol
        )
        s, work = r.state, work + r.work
        kmax = np.maximum(kmax, kinetic_energy(s, p))
    err = np.abs(kinetic_energy(s, p) - k0 - work) / kmax
    return s, err, time.perf_counter() - t0


def main() -> int:
    p = RobotParams()
    s0 = starts(p)
    lim = make_config("regulation", {}).torque_limit
    taus = np.random.default_rng(100).uniform(-1, 1, (STEPS // HOLD, N, 2 * p.n)) * lim
    ref = run(s0, taus, p, "dop853", 1, rtol=1e-11)[0]
    print(f"{N} robots, full-scale torques held {HOLD * DT:g} s, {STEPS * DT:g} s, dt = {DT} s")
    for method, sub in (("rk4", 1), ("rk4", 2), ("rk4", 4), ("rk4", 8), ("dop853", 1)):
        s, err, wall = run(s0, taus, p, method, sub)
        pos = np.median(np.linalg.norm(s[:, :2] - ref[:, :2], axis=-1))
        vmax = np.max(np.linalg.norm(s[:, -3:-1], axis=-1))
        print(
            f"  {method:6s} substeps={sub}: energy balance median {np.median(err):.1e}, "
            f"max {np.max(err):.1e}; final position off by {pos:.1e} m (median); "
            f"final speed <= {vmax:.2f} m/s; {wall:.2f} s"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
