"""``owmr demo``: the paper's regulation start under PD+ (eq. 13) on the full plant.

Prints a short summary, including the energy check K(T) - K(0) = integral of
the net motor power (which holds on the full plant to integration accuracy).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from owmr_gym.integrate import METHODS, default_substeps
from owmr_gym.kinematics import wrap_angle
from owmr_gym.params import RobotParams
from owmr_gym.scenarios import regulation_start
from owmr_gym.simulate import simulate

from .gains import PDPlusGains
from .pdplus import PDPlus


def pd_law(p: RobotParams, kp: float = 2.5, kd: float = 0.5, g: float = 0.5, dt: float = 0.01):
    """PD+ (eq. 13) toward xi_r = 0 with scalar gains, as a law for ``simulate``:
    tau = -J^T (kp xi + kd xi') - g zeta' (no angle wrapping, no IFC)."""
    gains = PDPlusGains(Kp=kp, Kd=kd, G=g)
    return PDPlus(gains=gains, params=p, dt=dt, wrap_angle=False).as_law((0.0, 0.0, 0.0))


def run(
    duration: float = 60.0,
    dt: float = 0.01,
    disturbance: str = "deadzone",
    substeps: int | None = None,
    method: str = "dop853",
) -> dict:
    p = RobotParams()
    t0 = time.perf_counter()
    tr = simulate(
        pd_law(p, dt=dt), regulation_start(p), duration, p, dt=dt, substeps=substeps, plant="full",
        disturbance=disturbance, method=method,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    err = tr.xi[-1].copy()
    err[2] = wrap_angle(err[2])
    return {
        "duration_s": duration,
        "dt_s": dt,
        "method": method,
        "substeps": substeps
        if substeps is not None
        else (1 if method == "dop853" else default_substeps(dt)),
        "disturbance": disturbance,
        "final_posture": tr.xi[-1].tolist(),
        "final_posture_error": float(np.linalg.norm(err)),
        "peak_linear_speed": float(np.max(np.linalg.norm(tr.xi_dot[:, :2], axis=-1))),
        "energy_index_integral": float(np.sum(tr.energy_index) * dt),
        "internal_force_integral": float(np.sum(tr.f_cs_norm) * dt),
        "internal_force_peak": float(np.max(tr.f_cs_norm)),
        "kinetic_energy_final": float(tr.kinetic_energy[-1]),
        "work_total": float(np.sum(tr.work)),
        "energy_balance_rel": tr.energy_balance(),
        "wall_s": wall,
        "real_time_factor": duration / wall,
    }


def main(args: argparse.Namespace) -> int:
    r = run(args.duration, args.dt, args.disturbance, args.substeps, args.method)
    print("owmr demo: PD+ (eq. 13, no IFC) from the paper's regulation start")
    print(
        f"  plant=full  disturbance={r['disturbance']}  dt={r['dt_s']} s  "
        f"{r['method']}  substeps={r['substeps']}  T={r['duration_s']} s"
    )
    x, y, th = r["final_posture"]
    print(
        f"  final posture           ({x:.4f}, {y:.4f}, {th:.4f})  |error| = "
        f"{r['final_posture_error']:.4f}"
    )
    print(f"  peak linear speed       {r['peak_linear_speed']:.4f} m/s")
    print(f"  integral tau^T tau dt   {r['energy_index_integral']:.4f}")
    print(
        f"  integral ||f_cs|| dt    {r['internal_force_integral']:.4f}   "
        f"peak {r['internal_force_peak']:.4f}"
    )
    print(
        f"  energy check            K(T) - K(0) - W = {r['energy_balance_rel']:.2e} "
        "(relative to max K)"
    )
    print(
        f"  wall time               {r['wall_s']:.2f} s  (real-time factor "
        f"{r['real_time_factor']:.1f})"
    )
    return 0


def add_parser(sub) -> None:
    ap = sub.add_parser("demo", help="simulate the paper's regulation start under PD+")
    ap.add_argument("--duration", type=float, default=60.0, help="simulated time [s]")
    ap.add_argument("--dt", type=float, default=0.01, help="control period [s]")
    ap.add_argument(
        "--method", default="dop853", choices=list(METHODS),
        help="integration of each control period (default: adaptive dop853, simulate's default)",
    )  # fmt: skip
    ap.add_argument(
        "--substeps", type=int, default=None,
        help="rk4: steps per control period (default: h <= 2.5 ms); dop853: first trial "
        "step dt/substeps (default 1)",
    )  # fmt: skip
    ap.add_argument(
        "--disturbance", default="deadzone", choices=["none", "deadzone", "eq20-literal"]
    )
    ap.set_defaults(func=main)
