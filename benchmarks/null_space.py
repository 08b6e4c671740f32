"""The v2 null space, measured (CHANGELOG, v2): continuity of the parametrisations and how
much the null-space residual still moves the body.

    python benchmarks/null_space.py

1. Continuity: 5 random smooth paths of (theta, eta) (14,950 steps each), one constant
   command per path: the largest ||tau_{k+1} - tau_k|| / (||d(theta, eta)|| ||command||)
   of the projector N u (v2) and of the SVD basis B nu (v0/v1), and the SVD basis's
   sign flips.
2. Coupling: Tracking-v2, ``residual_space="null"`` on inverse dynamics, default limits,
   uniform random actions, 4 seeds x 500 steps. Per step at the same state: ||xi''(tau_ref
   + alpha N u) - xi''(tau_ref)|| without disturbance and with the dead zone, against a
   full residual of the same torque norm; alpha's distribution. Per episode: the largest
   change of the position error against zero action (null and full residual).
"""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import gymnasium as gym
import numpy as np

import owmr_gym  # noqa: F401
import owmr_gym.kinematics as K
from owmr_gym import RobotParams, forward_dynamics
from owmr_gym.envs.actions import null_alpha

P = RobotParams()
ID = "owmr_gym/Tracking-v2"


def continuity(paths: int = 5, T: int = 14950) -> None:
    rng = np.random.default_rng(0)
    t = np.linspace(0, 30, T)
    worst_p = worst_s = 0.0
    flips = 0
    for _ in range(paths):
        amp, fr, ph = rng.uniform(0.5, 3, 4), rng.uniform(0.1, 1, 4), rng.uniform(0, 6.3, 4)
        theta = amp[0] * np.sin(fr[0] * t + ph[0])
        eta = np.stack(
            [amp[i] * np.sin(fr[i] * t + ph[i]) + rng.uniform(-3, 3) for i in (1, 2, 3)], -1
        )
        xi = np.stack([np.sin(t), np.cos(t), theta], -1)
        zeta = np.zeros((T, 6))
        zeta[:, 1::2] = eta
        u, nu = rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 3)
        B = K.null_space_jbar_t(xi, zeta, P)
        tp, ts = K.null_projector(xi, zeta, P) @ u, B @ nu
        ds = np.linalg.norm(np.diff(np.concatenate([theta[:, None], eta], -1), axis=0), axis=-1)
        jump = lambda tau: np.linalg.norm(np.diff(tau, axis=0), axis=-1)  # noqa: E731
        worst_p = max(worst_p, (jump(tp) / ds).max() / np.linalg.norm(u))
        worst_s = max(worst_s, (jump(ts) / ds).max() / np.linalg.norm(nu))
        flips += int((np.einsum("kij,kij->kj", B[1:], B[:-1]) < 0).any(-1).sum())
    print(f"continuity: projector {worst_p:.2f}, SVD basis {worst_s:.3g} [per rad, per N m];")
    print(f"  SVD sign flips: {flips} of {paths * (T - 1)} steps")


def _episode(space: str, dist: str, random: bool, seed: int, steps: int = 500) -> np.ndarray:
    env = gym.make(ID, action_mode="residual", residual_space=space, disturbance=dist,
                   max_episode_steps=steps)  # fmt: skip
    rng = np.random.default_rng(seed + 1000)
    env.reset(seed=seed)
    pe = []
    for _ in range(steps):
        a = rng.uniform(-1, 1, 6) if random else np.zeros(6)
        _, _, term, trunc, info = env.step(a.astype(np.float32))
        pe.append(np.linalg.norm(info["posture_error"][:2]))
        if term or trunc:
            break
    return np.array(pe)


def coupling(seeds: int = 4, steps: int = 500) -> None:
    env = gym.make(ID, action_mode="residual", residual_space="null", max_episode_steps=steps)
    core = env.unwrapped._core
    lim = core.cfg.torque_limit
    rng = np.random.default_rng(0)
    rows = []
    for seed in range(seeds):
        env.reset(seed=seed)
        for _ in range(steps):
            s = core.S.copy()
            tau0 = np.asarray(
                core.ctrl.predict(core.full_obs(), episode_start=core.episode_start.copy())[0]
            )
            u = rng.uniform(-1, 1, (1, 6)) * lim
            v = np.einsum("nij,nj->ni", K.null_projector(s[:, :3], s[:, 3:9], P), u)
            al = null_alpha(tau0, v, lim)
            t0 = np.clip(tau0, -lim, lim)
            t1 = np.clip(tau0 + al[:, None] * v, -lim, lim)
            w = u / np.linalg.norm(u) * np.linalg.norm(al[:, None] * v)  # a full residual
            t2 = np.clip(t0 + w, -lim, lim)

            def acc(tau, dist, s=s):
                return forward_dynamics(s, tau, P, "full", dist).xi_ddot

            a0 = acc(t0, "deadzone")
            rows.append((
                np.linalg.norm(acc(t1, "none") - acc(t0, "none")),
                np.linalg.norm(acc(t1, "deadzone") - a0),
                np.linalg.norm(acc(t2, "deadzone") - a0),
                float(al[0]),
                np.linalg.norm(a0),
            ))  # fmt: skip
            _, _, term, trunc, _ = env.step(np.zeros(6, np.float32))
            core = env.unwrapped._core
            if term or trunc:
                break
    R = np.array(rows)
    nz = R[:, 2] > 0
    ratio = R[nz, 1] / R[nz, 2]
    print(
        f"coupling per step ({len(R)} steps): ||dxi''|| without disturbance max "
        f"{R[:, 0].max():.1e};"
    )
    print(
        f"  dead zone median {np.median(R[:, 1]):.2e}, p95 {np.percentile(R[:, 1], 95):.2e}, "
        f"max {R[:, 1].max():.2e} m/s^2 (||xi''|| median {np.median(R[:, 4]):.2e}); a full "
        f"residual of the same norm: median {np.median(R[:, 2]):.2e}; ratio median "
        f"{np.median(ratio):.3f}, p95 {np.percentile(ratio, 95):.3f}"
    )
    print(
        f"  alpha mean {R[:, 3].mean():.2f}, = 1 on {np.mean(R[:, 3] == 1):.0%}, "
        f"= 0 on {np.mean(R[:, 3] == 0):.0%} of the steps"
    )
    for dist in ("none", "deadzone"):
        for space in ("null", "full"):
            d = []
            for seed in range(seeds):
                p0, p1 = _episode(space, dist, False, seed), _episode(space, dist, True, seed)
                m = min(len(p0), len(p1))
                d.append(np.abs(p1[:m] - p0[:m]).max())
            print(f"  episode, {dist:8s} {space:4s}: max |d position error| mean {np.mean(d):.2e}"
                  f" (max {np.max(d):.2e}) m")  # fmt: skip


if __name__ == "__main__":
    continuity()
    coupling()
