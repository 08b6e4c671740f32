"""Where a PPO frame goes: SB3's rollout collection (the VecEnv's ``step_wait`` and the
rest of the loop) and the update, per frame, for Pendulum-v1, a do-nothing env with our
spaces and our env in the given modes, over a DummyVecEnv of single envs and over
``owmr_gym.sb3``.

    python benchmarks/ppo_frame.py [--n-envs 8] [--rounds 10]
        [--mode 'owmr_gym/Tracking-v2 {"action_mode": "wrench"}' ...]

The models are the bench's (:class:`agents.bench.apps.PPOTimer`: the project's PPO
configuration, n_steps 512, batch 256, 10 epochs; torch on one thread, as
``agents._torch.setup_torch`` sets it for training). Each round runs
one rollout and one update of every model, in a shuffled order; the figures are the
medians over rounds. ``step_wait`` is timed around the VecEnv's own method (for the
DummyVecEnv: the single envs' steps, their wrappers, DummyVecEnv's copy of the infos);
"rest of collect" is the policy, the rollout buffer and SB3's per-step bookkeeping.
Times depend on the machine and its load; compare the rows of one run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np

DEFAULT_MODES = [
    'owmr_gym/Regulation-v2 {"action_mode": "residual", "controller": "pdplus+ifc", '
    '"residual_space": "null"}',
    'owmr_gym/Tracking-v2 {"action_mode": "residual", "controller": "invdyn+ifc", '
    '"residual_space": "null"}',
    'owmr_gym/Tracking-v2 {"action_mode": "wrench"}',
]


def _mode(text: str) -> tuple[str, dict]:
    """--mode: an env id, then optionally its options as a JSON object."""
    env_id, _, kw = text.partition(" ")
    try:
        kwargs = json.loads(kw, parse_constant=_no_constant) if kw.strip() else {}
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"the options are not JSON ({e}): {text!r}") from None
    if not isinstance(kwargs, dict):
        raise argparse.ArgumentTypeError(f"the options must be a JSON object: {text!r}")
    return env_id, kwargs


def _no_constant(name: str):
    raise ValueError(f"{name} is not allowed")


def _timed_step_wait(venv) -> list[float]:
    """Wrap ``venv.step_wait`` so the time in it adds up in the returned one-item list."""
    total = [0.0]
    inner = venv.step_wait

    def step_wait():
        t0 = time.perf_counter()
        try:
            return inner()
        finally:
            total[0] += time.perf_counter() - t0

    venv.step_wait = step_wait
    return total


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-envs", type=int, default=8)
    ap.add_argument("--n-steps", type=int, default=512)
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--mode", type=_mode, action="append", help="env id and JSON options")
    args = ap.parse_args(argv)
    if args.n_envs < 1 or args.n_steps < 2 or args.rounds < 1:
        ap.error("--n-envs >= 1, --n-steps >= 2 and --rounds >= 1 are needed")
    modes = args.mode or [_mode(m) for m in DEFAULT_MODES]

    import gymnasium as gym
    from stable_baselines3.common.callbacks import BaseCallback

    from agents._torch import setup_torch
    from agents.bench.apps import PPOTimer, register_null_env

    setup_torch()  # torch on one thread, as PPOTimer.run and training set it

    class _Go(BaseCallback):
        def _on_step(self) -> bool:
            return True

    null_id = register_null_env()
    cases = [("Pendulum-v1", {}, "dummy")]
    for env_id, kw in modes:
        env = gym.make(env_id, **kw)
        dims = {"obs_dim": env.observation_space.shape[0], "act_dim": env.action_space.shape[0]}
        env.close()
        if (null_id, dims, "dummy") not in cases:
            cases.append((null_id, dims, "dummy"))
        cases += [(env_id, kw, "dummy"), (env_id, kw, "owmr")]
    timers, clocks = [], []
    for env_id, kw, vec in cases:
        t = PPOTimer(env_id, args.n_envs, args.n_steps, kw, vec)
        t.run(args.n_steps * args.n_envs)  # the first rollout: reset, setup (not timed)
        timers.append(t)
        clocks.append(_timed_step_wait(t.model.env))
    go = _Go()
    got: list[list[tuple[float, float, float]]] = [[] for _ in cases]
    frames = args.n_steps * args.n_envs
    for r in range(args.rounds):
        for i in np.random.default_rng(r).permutation(len(cases)).tolist():
            m = timers[i].model
            go.init_callback(m)
            clocks[i][0] = 0.0
            t0 = time.perf_counter()
            m.collect_rollouts(m.env, go, m.rollout_buffer, n_rollout_steps=m.n_steps)
            t1 = time.perf_counter()
            m.train()
            got[i].append((t1 - t0, time.perf_counter() - t1, clocks[i][0]))
    for t in timers:
        t.close()
    print(f"n_envs {args.n_envs}, n_steps {args.n_steps}, {args.rounds} rounds; us per frame")
    print(f"{'env':<58} {'vec':<6} {'frame':>7} {'step_wait':>9} {'rest':>7} {'update':>7}")
    for (env_id, kw, vec), rows in zip(cases, got, strict=True):
        per = [  # per round: frame, step_wait, rest of collect, update [us per frame]
            [(c + u) * 1e6 / frames, w * 1e6 / frames, (c - w) * 1e6 / frames, u * 1e6 / frames]
            for c, u, w in rows
        ]
        frame, sw, rest, upd = (statistics.median(r[k] for r in per) for k in range(4))
        name = f"{env_id} {json.dumps(kw)}" if kw else env_id
        print(f"{name[:58]:<58} {vec:<6} {frame:7.1f} {sw:9.1f} {rest:7.1f} {upd:7.1f}")
    print("(each column the median over rounds of that quantity: the columns need not add up)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
