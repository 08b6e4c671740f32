"""Measurements of the friction plant (issue 14): steps per period, rigid limit, energy
balance and the cost per control period against the rigid plant.

    python benchmarks/bench_contact.py            # a few minutes on a loaded 2-core box
    python benchmarks/bench_contact.py --quick    # smoke run

Everything printed is computed by this run (numba kernels for the friction plant and the
rigid plant, both by adaptive DOP853 at the env's period dt = 0.02 s with 4 substeps as
the first trial step, rtol = integrate.DEFAULT_RTOL). Timings are medians of repeated
batches of single-robot calls; on a shared machine read the ratio, not the microseconds.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from dataclasses import replace

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from owmr_gym import NumericalError, RobotParams
from owmr_gym.contact import (
    friction_kinetic_energy,
    friction_utilisation,
    to_friction_state,
)
from owmr_gym.contact_step import friction_step
from owmr_gym.integrate import PlantStepper
from owmr_gym.kinematics import allocation, null_space_jbar_t
from owmr_gym.scenarios import coasting_start, tracking_start

DT, SUB = 0.02, 4
LIMIT = np.tile([1.0, 0.5], 3)  # the envs' default torque_limit [N m]


def rest_state(p):
    s = np.zeros(p.state_dim)
    s[4 : 3 + 2 * p.n : 2] = np.linspace(-0.5, 1.0, p.n)
    return s


def scenarios(p, periods, seed=0):
    """name -> (rigid start state, torques (periods, 2n))."""
    rng = np.random.default_rng(seed)
    s_rest = rest_state(p)
    N = null_space_jbar_t(s_rest[:3], s_rest[3:9], p)
    sq = N @ np.ones(N.shape[-1])
    sq /= np.linalg.norm(sq)
    JT, _ = allocation(s_rest[:3], s_rest[3:9], p)
    return {
        "random env torques (tracking start)": (
            tracking_start(p),
            rng.uniform(-LIMIT, LIMIT, size=(periods, 6)),
        ),
        "coasting, zero torque": (coasting_start(p), np.zeros((periods, 6))),
        "body wrench (30, -15, 2) from rest": (
            s_rest,
            np.tile(JT @ np.array([30.0, -15.0, 2.0]), (periods, 1)),
        ),
        "squeeze 60 N m in Ker(Jbar^T)": (s_rest, np.tile(60.0 * sq, (periods, 1))),
    }


def run_friction(p, s0, taus, disturbance="deadzone"):
    s = to_friction_state(s0, p)
    K0 = friction_kinetic_energy(s, p)
    m = 3 + 2 * p.n
    steps, states, slip_frac = [], [], []
    motor = slip = dead = flow = 0.0
    for tau in taus:
        r = friction_step(s, tau, p, DT, SUB, disturbance, backend="numba")
        dz = r.state[3:m] - s[3:m]
        motor += tau @ dz
        dead += r.tau_d @ dz
        flow += abs(tau @ dz) + abs(float(r.tau_d @ dz))
        slip += float(r.slip_work)
        steps.append(int(r.steps.sum()))
        slip_frac.append(float(np.max(r.slip_speed)) > p.v_slip)
        s = r.state
        states.append(s[:3].copy())
    dK = float(friction_kinetic_energy(s, p) - K0)
    # relative to the energy that flowed: |motor work| + |dead-zone loss| + slip + |delta K|
    bal = abs(motor - (dK + slip + dead)) / (flow + slip + abs(dK))
    return np.array(steps), np.array(states), bal, slip, float(np.mean(slip_frac))


def run_rigid(p, s0, taus, disturbance="deadzone"):
    stepper = PlantStepper(p, DT, SUB, "full", disturbance, method="dop853")
    s, states, util = s0.copy(), [], []
    for tau in taus:
        r = stepper(s, tau)
        s = r.state
        states.append(s[:3].copy())
        util.append(float(np.max(friction_utilisation(r.f, p))))
    return np.array(states), np.array(util)


def table_steps(p, periods):
    print(f"\n### Steps per period (accepted + rejected), mu = {p.mu}, dt = {DT} s\n")
    vss = (0.005, 0.01, 0.02, 0.05)
    print("| scenario | rigid: max utilisation | " + " | ".join(
        f"v_slip {v}: median / max steps, energy err" for v in vss) + " |")  # fmt: skip
    print("|---|---|" + "---|" * len(vss))
    for name, (s0, taus) in scenarios(p, periods).items():
        _, util = run_rigid(p, s0, taus)
        cells = []
        for vs in vss:
            st, _, bal, _, frac = run_friction(replace(p, v_slip=vs), s0, taus)
            cells.append(f"{np.median(st):.0f} / {st.max()}, {bal:.1e} (slip {frac:.0%})")
        print(f"| {name} | {util.max():.2f} | " + " | ".join(cells) + " |")


def table_limit(p, periods):
    print(f"\n### Rigid limit: max |xi_friction - xi_rigid| over {periods} periods [m, rad]\n")
    s0, taus = scenarios(p, periods)["body wrench (30, -15, 2) from rest"]
    rig, util = run_rigid(p, s0, taus, "none")
    print(f"(body wrench from rest; rigid plant's max utilisation at mu = {p.mu}: "
          f"{util.max():.2f})\n")  # fmt: skip
    print("| mu | v_slip | max diff | median steps/period |")
    print("|---|---|---|---|")
    for mu, vs in ((0.8, 0.02), (1.6, 0.02), (3.2, 0.02), (6.4, 0.02), (0.8, 0.01),
                   (0.8, 0.005)):  # fmt: skip
        st, fr, _, _, _ = run_friction(replace(p, mu=mu, v_slip=vs), s0, taus, "none")
        print(f"| {mu} | {vs} | {np.max(np.abs(fr - rig)):.2e} | {np.median(st):.0f} |")


def _times_us(fns, calls, repeats):
    """Per-call times [us] of each callable, one list per callable (``repeats`` entries),
    the callables interleaved in every repeat (a change of the machine's load hits all
    of them alike)."""
    out = [[] for _ in fns]
    for _ in range(repeats):
        for k, fn in enumerate(fns):
            t0 = time.perf_counter()
            for _ in range(calls):
                fn()
            out[k].append((time.perf_counter() - t0) / calls * 1e6)
    return out


def table_cost(p, calls, repeats):
    print(f"\n### Cost per control period, one robot ({repeats} repeats of {calls} calls)\n")
    from owmr_gym import _contact_jit as cj

    s0, taus = scenarios(p, 1)["random env torques (tracking start)"]
    tau = taus[0]
    stepper = PlantStepper(p, DT, SUB, "full", "deadzone", method="dop853")
    sf = to_friction_state(s0, p)
    prm = cj.pack(p)
    s2, t2 = sf[None].copy(), tau[None].copy()
    out = np.empty((1, 18 + 11 * 3 + 2))
    cnt = np.zeros((1, 2), dtype=np.int64)
    stepper(s0, tau)
    friction_step(sf, tau, p, DT, SUB, "deadzone", backend="numba")
    rig, fr, ker = _times_us(
        [
            lambda: stepper(s0, tau),
            lambda: friction_step(sf, tau, p, DT, SUB, "deadzone", backend="numba"),
            lambda: cj.step_batch(s2, t2, prm, DT / SUB, SUB, 1, 1, DT, 1e-7, 1e-10, 10_000,
                                  out, cnt),
        ],
        calls,
        repeats,
    )  # fmt: skip
    from owmr_gym import _jit

    rc = _jit.step_one_dop853(
        s0, tau, _jit.pack_params(p), DT, DT / SUB, 1e-7, 1e-10, 10_000, 1, True
    )[2]
    print(f"(tracking start, one random torque; DOP853 steps (accepted + rejected): friction "
          f"{cnt.sum()}, rigid {rc.sum()}; rigid PlantStepper is the envs' path)\n")  # fmt: skip
    print("| path | median us / period | best of | median ratio to rigid (per repeat) |")
    print("|---|---|---|---|")
    for name, t in (("rigid, PlantStepper (dop853, numba)", rig),
                    ("friction, friction_step (numba, validated)", fr),
                    ("friction, kernel step_batch (B = 1)", ker)):  # fmt: skip
        ratio = statistics.median(a / b for a, b in zip(t, rig, strict=True))
        print(f"| {name} | {statistics.median(t):.1f} | {min(t):.1f} | {ratio:.1f} |")


def table_paper(p, quick):
    """Share of the paper's runs (Section V, rigid full plant, dead zone, dt = 0.01 s, one
    RK4 step per period as ``owmr reproduce``) in which the no-slip constraint needs more
    than the floor gives: friction utilisation > 1 on some wheel."""
    from baselines.reproduce import run_batch

    rows = [("regulation", "pdplus"), ("regulation", "pdplus+ifc")]
    rows += [("tracking", "invdyn"), ("tracking", "invdyn+ifc")]
    durations = [5.0] * len(rows) if quick else None
    print("\n### The paper's runs on the rigid plant: time above the friction cone\n")
    print(f"({'first 5 s only (--quick)' if quick else 'full horizons'}; share of control "
          "periods with max_i |f_i(1:2)| / (mu N_i) > 1, and its peak)\n")  # fmt: skip
    print("| task | controller | peak utilisation at mu = 0.8 | time above 1, mu = 0.8 | "
          "mu = 0.5 | mu = 0.3 |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for (task, ctrl), (traj, _m) in zip(rows, run_batch(rows, durations=durations), strict=True):
        cells = []
        for mu in (0.8, 0.5, 0.3):
            rho = np.max(friction_utilisation(traj.f, replace(p, mu=mu)), axis=-1)
            cells.append(f"{np.mean(rho > 1.0):.2%}")
        peak = np.max(friction_utilisation(traj.f, p))
        print(f"| {task} | {ctrl} | {peak:.2f} | " + " | ".join(cells) + " |")


def _closed_loop(law, s0, steps, p, dt, disturbance):
    """The simulate() loop (zero-order hold, law sees f(s_k, tau_{k-1})) on the friction
    plant: the law's Measurement holds the rigid part (xi, zeta, xi') of the state, the true
    wheel rates and the friction plant's f = (F_x, F_y, -u_s). Returns the postures (T+1, 3),
    max slip speed per period (T,), slip work (T,) and steps per period (T,), and None; or
    None and the time [s] at which the loop diverged (NumericalError)."""
    from owmr_gym.contact import friction_forces
    from owmr_gym.simulate import Measurement

    n = p.n
    m = 3 + 2 * n
    s = to_friction_state(s0, p)
    tau_prev = np.zeros(2 * n)
    f, f_cs = friction_forces(s, tau_prev, p, disturbance)
    xi, slipv, slipw, nst = [s[:3].copy()], [], [], []
    for k in range(steps):
        meas = Measurement(
            t=k * dt, dt=dt, state=s[:m + 3], xi=s[:3], zeta=s[3:m], xi_dot=s[m : m + 3],
            zeta_dot=s[m + 3 :], f=f, f_cs=f_cs, tau_prev=tau_prev,
        )  # fmt: skip
        tau = np.asarray(law(meas), dtype=float)
        try:
            r = friction_step(s, tau, p, dt, SUB, disturbance, backend="numba")
        except NumericalError:
            return None, k * dt  # the closed loop diverged at t_k
        s, f, f_cs, tau_prev = r.state, r.f, r.f_cs, tau
        xi.append(s[:3].copy())
        slipv.append(float(np.max(r.slip_speed)))
        slipw.append(float(r.slip_work))
        nst.append(int(r.steps.sum()))
    return (np.array(xi), np.array(slipv), np.array(slipw), np.array(nst)), None


def table_closed_loop(p, quick, env_limits):
    """The paper's controllers on the friction plant: the paper's setting (dt = 0.01 s, no
    torque limit) or the envs' (dt = 0.02 s, torques clipped to the default torque_limit)."""
    from baselines.reproduce import TASKS, make_controller
    from owmr_gym.kinematics import wrap_angle
    from owmr_gym.simulate import simulate

    runs = [("regulation", "pdplus"), ("regulation", "pdplus+ifc"), ("tracking", "invdyn"),
            ("tracking", "invdyn+ifc")]  # fmt: skip
    dur = {"regulation": 10.0, "tracking": 10.0} if quick else {"regulation": 200.0,
                                                                "tracking": 252.0}  # fmt: skip
    dt = 0.02 if env_limits else 0.01
    setting = "envs' setting: dt = 0.02 s, torques clipped to +-(1, 0.5) N m" if env_limits \
        else "paper's setting: dt = 0.01 s, no torque limit"  # fmt: skip
    print(f"\n### The paper's controllers on the friction plant ({setting}, dead zone)\n")
    print(f"({'first 10 s (--quick)' if quick else 'full horizons'}; controllers keep their "
          "rigid model; slip: share of periods with max |v_i| > v_slip = "
          f"{p.v_slip} m/s)\n")  # fmt: skip
    print("| run | plant | final error | RMS error | slip periods | peak slip [m/s] | "
          "slip energy [J] | steps / period |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for task, name in runs:
        tk = TASKS[task]
        ref = tk.reference()
        steps = round(dur[task] / dt)
        t = np.arange(steps + 1) * dt
        xr = np.asarray(ref(t[:, None, None])[0], dtype=float).reshape(steps + 1, 3)

        def err(xi, xr=xr):
            e = xi - xr
            e[:, 2] = wrap_angle(e[:, 2])
            en = np.linalg.norm(e, axis=-1)
            return en[-1], float(np.sqrt(np.mean(en**2)))

        def make_law(name=name, task=task, ref=ref):
            law = make_controller(name, task, p, dt).as_law(ref)  # nominal model, fresh state
            if not env_limits:
                return law
            return lambda m: np.clip(law(m), -LIMIT, LIMIT)

        law = make_law()
        try:
            tr = simulate(law, tk.start(p), steps * dt, p, dt=dt, substeps=SUB,
                          disturbance="deadzone", method="dop853")  # fmt: skip
        except NumericalError:
            print(f"| {task}, {name} | rigid | diverged | | | | | |")
        else:
            fe, rms = err(tr.xi)
            util = np.max(friction_utilisation(tr.f, p), axis=-1)
            print(f"| {task}, {name} | rigid (above cone {np.mean(util > 1):.2%}) | {fe:.3g} | "
                  f"{rms:.3g} | - | - | - | - |")  # fmt: skip
        for mu in (0.8, 0.5, 0.3):
            pm = replace(p, mu=mu)
            law = make_law()
            res, t_div = _closed_loop(law, tk.start(p), steps, pm, dt, "deadzone")
            if res is None:
                print(f"| {task}, {name} | friction, mu = {mu} | diverged at t = {t_div:.2f} s "
                      "| | | | | |")  # fmt: skip
                continue
            xi, sv, sw, ns = res
            fe, rms = err(xi)
            print(f"| {task}, {name} | friction, mu = {mu} | {fe:.3g} | {rms:.3g} | "
                  f"{np.mean(sv > p.v_slip):.2%} | {sv.max():.3g} | {sw.sum():.3g} | "
                  f"{np.mean(ns):.1f} |")  # fmt: skip


def table_divergence(p):
    """Is the inverse-dynamics divergence the friction limit or the regularisation? 3 s of
    the tracking transient (paper's setting) at a cone wide enough for the rigid plant's
    forces (mu = 5) and at mu = 0.8 with three v_slip."""
    from baselines.reproduce import TASKS, make_controller

    tk = TASKS["tracking"]
    dt = 0.01
    print("\n### Inverse-dynamics tracking, first 3 s, paper's setting\n")
    print("| mu | v_slip | outcome |")
    print("|---|---|---|")
    for mu, vs in ((5.0, 0.02), (0.8, 0.005), (0.8, 0.02), (0.8, 0.05)):
        law = make_controller("invdyn", "tracking", p, dt).as_law(tk.reference())
        pm = replace(p, mu=mu, v_slip=vs)
        res, t_div = _closed_loop(law, tk.start(p), 300, pm, dt, "deadzone")
        out = f"diverged at t = {t_div:.2f} s" if res is None else (
            f"bounded, peak slip {res[1].max():.3g} m/s")  # fmt: skip
        print(f"| {mu} | {vs} | {out} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--paper", action="store_true", help="only the paper's runs (rigid plant)")
    ap.add_argument("--closed-loop", action="store_true",
                    help="only the paper's controllers on the friction plant")  # fmt: skip
    ap.add_argument("--env-limits", action="store_true",
                    help="--closed-loop at the envs' dt = 0.02 s and torque limits")  # fmt: skip
    a = ap.parse_args(argv)
    p = RobotParams()
    periods = 10 if a.quick else 100
    print(f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    if a.paper:
        table_paper(p, a.quick)
        return 0
    if a.closed_loop:
        table_closed_loop(p, a.quick, a.env_limits)
        if not a.env_limits:
            table_divergence(p)
        return 0
    table_steps(p, periods)
    table_limit(p, 10 if a.quick else 25)
    table_cost(p, 50 if a.quick else 300, 3 if a.quick else 7)
    print(f"\nload average at end: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
