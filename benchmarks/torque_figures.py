"""Torque figures behind the README's ``torque_limit`` row ("Defaults and why").

    python benchmarks/torque_figures.py

1. Peak motor torque of the paper's controllers from the paper's starts, full plant,
   dead zone, DOP853 within each control period: inverse dynamics (eq. 17) from the
   tracking start (2, 2, 0) over the first 10 s, and PD+ (eq. 13) from the regulation
   start (5, 4, pi) over the first 20 s; at dt = 0.01 and 0.001 s.
2. Body acceleration from rest a torque limit allows: at random heading and steering
   angles (uniform, seed 0), the largest planar acceleration in a random direction
   (theta'' = 0) with |tau_k| <= limit for every motor, a linear program on
   (M_C + Jbar^T M_zeta Jbar) xi'' = Jbar^T tau (the full plant at rest); median and
   10 / 90 % quantiles over the configurations.
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np
from scipy.optimize import linprog

from baselines import InverseDynamics, PDPlus
from owmr_gym.kinematics import jbar
from owmr_gym.params import RobotParams
from owmr_gym.scenarios import regulation_goal, regulation_start, tracking_reference, tracking_start
from owmr_gym.simulate import simulate


def peak_torques(dt: float) -> dict[str, np.ndarray]:
    """max_t |tau_k| per motor (2n,) [N m] of inverse dynamics (first 10 s) and PD+ (first 20 s)."""
    p = RobotParams()
    out = {}
    for name, ctrl, ref, start, dur in (
        ("inverse dynamics, tracking start, 10 s", InverseDynamics, tracking_reference(),
         tracking_start, 10.0),
        ("PD+, regulation start, 20 s", PDPlus, regulation_goal(), regulation_start, 20.0),
    ):  # fmt: skip
        law = ctrl(params=p, dt=dt).as_law(ref)
        tr = simulate(law, start(p), dur, p, dt=dt, plant="full", disturbance="deadzone")
        out[name] = np.max(np.abs(tr.tau), axis=0)
    return out


def acceleration_from_rest(limits: np.ndarray, samples: int = 400, seed: int = 0) -> np.ndarray:
    """Largest |(x'', y'')| [m/s^2] in a random direction with |tau_k| <= limits (2n,), per
    random configuration at rest (samples,)."""
    p = RobotParams()
    rng = np.random.default_rng(seed)
    out = np.empty(samples)
    for i in range(samples):
        xi = np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)])
        zeta = np.zeros(2 * p.n)
        zeta[1::2] = rng.uniform(-np.pi, np.pi, p.n)
        ang = rng.uniform(-np.pi, np.pi)
        Jb = jbar(xi, zeta, p)
        M = p.M_C + Jb.T @ (p.M_zeta[:, None] * Jb)  # reduced mass matrix at rest
        u = M @ np.array([np.cos(ang), np.sin(ang), 0.0])
        # max s  s.t.  Jbar^T tau = s M u_dir,  -limits <= tau <= limits
        a_eq = np.hstack([Jb.T, -u[:, None]])
        c = np.zeros(2 * p.n + 1)
        c[-1] = -1.0
        bounds = [(-lim, lim) for lim in limits] + [(0.0, None)]
        res = linprog(c, A_eq=a_eq, b_eq=np.zeros(3), bounds=bounds, method="highs")
        out[i] = res.x[-1]
    return out


def main() -> None:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    print("| figure | dt = 0.01 s | dt = 0.001 s |")
    print("| --- | --- | --- |")
    pk = {dt: peak_torques(dt) for dt in (0.01, 0.001)}
    for name in pk[0.01]:
        a, b = pk[0.01][name], pk[0.001][name]
        for part, sl in (("rolling", slice(0, None, 2)), ("steering", slice(1, None, 2))):
            print(f"| peak abs(tau_k) of {name}, {part} motors (max / median over motors) [N m] | "
                  f"{a[sl].max():.3g} / {np.median(a[sl]):.3g} | "
                  f"{b[sl].max():.3g} / {np.median(b[sl]):.3g} |")  # fmt: skip
    print()
    print("| torque limit per motor | acceleration from rest, median (10 % / 90 %) [m/s^2] |")
    print("| --- | --- |")
    n = RobotParams().n
    for label, lim in (("1 N m on every motor", np.ones(2 * n)),
                       ("1 N m rolling, 0.5 N m steering (the envs' default)",
                        np.tile([1.0, 0.5], n))):  # fmt: skip
        a = acceleration_from_rest(lim)
        q10, q50, q90 = np.percentile(a, [10, 50, 90])
        print(f"| {label} | {q50:.3g} ({q10:.3g} / {q90:.3g}) |")


if __name__ == "__main__":
    main()
