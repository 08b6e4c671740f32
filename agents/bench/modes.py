"""``owmr bench`` rows of the residual and wrench action modes (issue 10, "What it must
show"): the single env and the native vector env in every mode, PPO frames/s in these
modes against PPO on Pendulum-v1, and the env's share of PPO ``learn()`` through
:mod:`owmr_gym.sb3`.

Parts (``--skip`` / ``--only`` names): ``modes`` (single env, native vector env),
``modes-ppo`` (PPO fps over a DummyVecEnv of single envs, as for Pendulum-v1, and
over ``owmr_gym.sb3`` with the same n_envs, n_steps, batch and epochs) and ``sb3``
(PPO through ``owmr_gym.sb3.make_vec_env``, the env's share of ``learn()``).
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

import owmr_gym  # noqa: F401  (registers the ids)
from owmr_gym.tasks import TASKS

from .apps import PPOTimer, ppo_fps, register_null_env
from .envs import make_vector_env, vector_chunk
from .timing import Row, paired_median, paired_rates, pendulum_chunk, run_env

__all__ = [
    "MODES",
    "Mode",
    "mode_ppo_rows",
    "mode_single_rows",
    "mode_vector_rows",
    "sb3_share_rows",
    "warm_up_autoreset",
]


@dataclass(frozen=True)
class Mode:
    """One action mode of one task: ``gym.make(env_id, **kwargs)``; ``vector`` / ``ppo``
    say whether the native vector env and PPO rows time it too."""

    label: str
    env_id: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    vector: bool = False
    ppo: bool = False

    @property
    def config(self) -> str:
        return f"{self.env_id}, {self.label}"


def _modes() -> tuple[Mode, ...]:
    out = []
    for task in ("regulation", "tracking"):
        spec = TASKS[task]
        for ctrl in ("pdplus", "invdyn"):
            for ifc in ("", "+ifc"):
                for space in ("full", "null"):
                    name = ctrl + ifc
                    kw = {"action_mode": "residual", "controller": name, "residual_space": space}
                    # the vector env and PPO time the task's own controller with the IFC
                    # (the benchmark's agents), full and null residual; invdyn+ifc full on
                    # regulation as well for the vector env (the heaviest control law)
                    own = ctrl == spec.controller and ifc == "+ifc"
                    vec = own or (name == "invdyn+ifc" and space == "full")
                    out.append(Mode(f"residual {name} {space}", spec.env_id, kw, vec, own))
        own = spec.controller + "+ifc"  # the spaces of issue 11 on the task's own law
        cap = {"action_mode": "residual", "controller": own, "residual_space": "cap",
               "residual_scale": 0.7}  # fmt: skip
        other = "pdplus+ifc" if spec.controller == "invdyn" else "invdyn+ifc"
        blend = {"action_mode": "residual", "controller": own, "residual_space": "blend",
                 "blend_controller": other}  # fmt: skip
        out.append(Mode(f"residual {own} cap", spec.env_id, cap, True))
        out.append(Mode(f"residual {own} blend {other}", spec.env_id, blend, True))
        out.append(Mode("wrench", spec.env_id, {"action_mode": "wrench"}, True, True))
    return tuple(out)


#: the modes timed: residual (both tasks, PD+ and inverse dynamics, with and without
#: the IFC, full and null residual; the cap and blend spaces on the task's own law with
#: the IFC) and wrench (v2)
MODES: tuple[Mode, ...] = _modes()

_TORQUE = Mode("torque", TASKS["regulation"].env_id, {}, True, True)


def mode_single_rows(repeats: int, min_time: float, steps: int = 1000) -> list[Row]:
    """Single env steps/s (gym.make, actions drawn beforehand) in every mode of MODES, each
    as a ratio to Pendulum-v1 timed in the same rounds (:func:`.timing.paired_rates`:
    the mode and Pendulum-v1 back to back, ``repeats`` rounds; the ratio is the median of
    the rounds' ratios, so a slow moment of the machine hits both sides of a ratio)."""
    rows = []
    pend = pendulum_chunk(steps)
    for m in MODES:
        env = gym.make(m.env_id, **m.kwargs)
        env.reset(seed=0)
        env.action_space.seed(0)
        acts = np.stack([env.action_space.sample() for _ in range(steps)])
        ours, p = paired_rates(
            [lambda env=env, acts=acts: run_env(env, acts), pend], [steps, steps],
            repeats, min_time,
        )  # fmt: skip
        env.close()
        rows.append(
            Row("single env, residual/wrench", m.config, statistics.median(ours), "steps/s",
                paired_median(ours, p)[0], ">= 0.5x (aim 0.8x)", note=_anchor_note(ours, p))
        )  # fmt: skip
    return rows


def mode_vector_rows(n_envs: int, repeats: int, min_time: float) -> list[Row]:
    """Native vector env (gym.make_vec, vector entry point) robot-steps/s at N = n_envs in
    the modes of MODES marked ``vector``, as a ratio to Pendulum-v1 single-env steps/s
    timed in the same rounds (as :func:`mode_single_rows`)."""
    rows = []
    steps = 20
    pend = pendulum_chunk()
    for m in MODES:
        if not m.vector:
            continue
        warm_up_autoreset(m)
        venv = make_vector_env(n_envs, m.env_id, m.kwargs)
        ours, p = paired_rates(
            [vector_chunk(venv, steps), pend], [steps * n_envs, 1000], repeats, min_time
        )
        venv.close()
        rows.append(
            Row("native vector env, residual/wrench", f"N={n_envs}, {m.config}",
                statistics.median(ours), "robot-steps/s", paired_median(ours, p)[0],
                ">= 1x (aim 2x)", note=_anchor_note(ours, p))
        )  # fmt: skip
    return rows


def warm_up_autoreset(m: Mode, n_envs: int = 4) -> int:
    """Step a small native vector env of mode m (the side-by-side kernels from 4 robots
    on, as the timed one) past its first time-limit autoreset, so every kernel the timed
    rounds reach (the autoreset's too) is compiled or loaded before them: the rounds'
    warm-up call covers 20 steps only, and after a cache drop a compile inside a timed
    round made one round 130x slower. Returns the steps taken."""
    venv = make_vector_env(n_envs, m.env_id, m.kwargs)
    try:
        venv.reset(seed=0)
        venv.action_space.seed(0)
        steps = gym.spec(m.env_id).max_episode_steps + 2  # the autoreset step included
        a = venv.action_space.sample()
        for _ in range(steps):
            venv.step(a)
        return steps
    finally:
        venv.close()


def _anchor_note(ours: list[float], pend: list[float]) -> str:
    _, lo, hi = paired_median(ours, pend)
    return (f"ratio: median over {len(ours)} rounds of this row's rate / Pendulum-v1's in "
            f"the same round (single rounds {lo:.3g}x-{hi:.3g}x); Pendulum-v1 "
            f"{statistics.median(pend):,.0f} steps/s")  # fmt: skip


def _ppo_modes() -> list[Mode]:
    return [m for m in MODES if m.ppo]


def mode_ppo_rows(n_envs: int, n_steps: int, total: int, repeats: int) -> list[Row]:
    """PPO frames/s (batch 256, 10 epochs) in the residual and wrench modes marked
    ``ppo``, against PPO on Pendulum-v1 (SB3's DummyVecEnv of ``n_envs`` single envs) with
    the same n_envs, n_steps, batch and epochs; each mode twice: over a DummyVecEnv of
    ``n_envs`` single envs, as for Pendulum-v1, and over ``owmr_gym.sb3.make_vec_env``
    (one native vector env of ``n_envs`` robots, as ``owmr train`` builds it).
    One model per env (:class:`.apps.PPOTimer`), trained in turns:
    ``repeats`` rounds, in each every model trains ``total`` more frames (whole rollouts),
    in a shuffled order; a round's models ran seconds apart, so a drift of the machine's
    speed hits them alike. The ratio is the median over rounds of a model's fps over
    Pendulum-v1's in the same round; the fps, all its frames over all its time. Before the
    rounds, each model's first rollout (the env's reset, the first call's setup) is run
    and left out."""
    goal = ">= 0.9x Pendulum PPO fps"
    turns = f"{repeats} rounds of {total} frames, taking turns"
    cfgs = {
        "dummy": f"DummyVecEnv n_envs={n_envs}, n_steps={n_steps}, {turns}",
        "owmr": f"owmr_gym.sb3 n_envs={n_envs}, n_steps={n_steps}, {turns}",
    }
    names = {"dummy": "PPO fps, residual/wrench", "owmr": "PPO fps, residual/wrench, owmr_gym.sb3"}
    modes = _ppo_modes()
    dims = [_space_dims(m) for m in modes]
    null_id = register_null_env()
    nulls = sorted(set(dims))  # a do-nothing env with each mode's spaces
    runs = [(vec, m, d) for vec in cfgs for m, d in zip(modes, dims, strict=True)]
    timers = [PPOTimer("Pendulum-v1", n_envs, n_steps)]
    timers += [PPOTimer(m.env_id, n_envs, n_steps, m.kwargs, vec) for vec, m, _ in runs]
    timers += [PPOTimer(null_id, n_envs, n_steps, {"obs_dim": o, "act_dim": a}) for o, a in nulls]
    try:
        for t in timers:  # the first rollout: reset, setup, warm caches (not timed)
            t.run(n_steps * n_envs)
        for t in timers:
            t.frames, t.wall, t.cpu = 0, 0.0, 0.0
        results = interleaved([lambda t=t: t.run(total) for t in timers], repeats)
    finally:
        for t in timers:
            t.close()
    pend, ours, null = results[0], results[1 : 1 + len(runs)], results[1 + len(runs) :]
    fp = timers[0].frames / timers[0].wall
    pw = [r.fps for r in pend]
    rows = []
    for (vec, m, d), t, got in zip(runs, timers[1 : 1 + len(runs)], ours, strict=True):
        share = statistics.median(r.env_share for r in got)
        wall = [r.fps for r in got], pw
        cpu = [r.cpu_fps for r in got], [r.cpu_fps for r in pend]
        ceiling = paired_ratio([r.fps for r in null[nulls.index(d)]], pw)
        where = "env.step" if vec == "dummy" else "the VecEnv's step_wait + reset"
        rows.append(
            Row(names[vec], f"{m.config}; {cfgs[vec]}", t.frames / t.wall,
                "frames/s", paired_ratio(*wall), goal,
                note=f"Pendulum-v1 (DummyVecEnv, same n_envs, n_steps, batch, epochs) "
                f"{fp:.0f} frames/s; {where} {100 * share:.1f}% of learn(); "
                f"{_RATIO_NOTE} (single rounds {_spread(*wall)}); per CPU second "
                f"{paired_ratio(*cpu):.3g}x ({_spread(*cpu)}); a do-nothing env with these "
                f"spaces ({d[0]} observations, {d[1]} actions, DummyVecEnv) {ceiling:.3g}x")
        )  # fmt: skip
    return rows


def _space_dims(m: Mode) -> tuple[int, int]:
    """(observation size, action size) of mode m's env."""
    env = gym.make(m.env_id, **m.kwargs)
    try:
        return env.observation_space.shape[0], env.action_space.shape[0]
    finally:
        env.close()


_RATIO_NOTE = "ratio: median over rounds of this model's fps / Pendulum-v1's in the same round"


def interleaved(jobs: list, repeats: int) -> list[list]:
    """Each of ``jobs`` (callables) run ``repeats`` times, one round per repeat with the
    jobs in a shuffled order (seeded by the round), so neither a load change nor the
    position in a round favours one job; per job its results in round order."""
    out: list[list] = [[] for _ in jobs]
    for r in range(repeats):
        for j in np.random.default_rng(r).permutation(len(jobs)).tolist():
            out[j].append(jobs[j]())
    return out


def _spread(ours: list[float], pend: list[float]) -> str:
    """'min-max' of the paired ratios."""
    _, lo, hi = paired_median(ours, pend)
    return f"{lo:.3g}x-{hi:.3g}x"


def paired_ratio(ours: list[float], pend: list[float]) -> float:
    """The median over repeats r of ours[r] / pend[r]: each run's fps against the
    Pendulum-v1 run's of its own repeat (interleaved, so they shared the machine's load)."""
    return paired_median(ours, pend)[0]


def episode_rollouts(n_steps: int, env_ids: list[str]) -> int:
    """PPO rollouts of ``n_steps`` that hold one whole episode of every env and the step
    after it (the time-limit autoreset): ceil((T + 1) / n_steps), T the longest
    registered time limit of ``env_ids``."""
    T = max(gym.spec(e).max_episode_steps for e in env_ids)
    return -(-(T + 1) // n_steps)


def sb3_share_rows(
    n_envs: int, n_steps: int, rollouts: int | None, repeats: int, threads: bool = False
) -> list[Row]:
    """The env's share of PPO ``learn()`` through ``owmr_gym.sb3.make_vec_env`` (SB3
    VecEnv over the native vector env) at ``n_envs``, ``rollouts`` rollouts of
    ``n_steps`` (None: :func:`episode_rollouts`, one whole episode of every env), in
    torque mode and the modes marked ``ppo``; medians of ``repeats``
    interleaved runs. The PPO fps is given against Pendulum-v1 (SB3's DummyVecEnv) with
    the same n_envs, n_steps, batch and epochs. ``threads``: the same rows again with
    the env's rows on numba's threads (``set_parallel(True, min_batch=n_envs)``)."""
    if rollouts is None:
        rollouts = episode_rollouts(n_steps, [m.env_id for m in [_TORQUE, *_ppo_modes()]])
    rows = _sb3_share(n_envs, n_steps, rollouts, repeats, False)
    if threads:
        from owmr_gym import backend as bk

        old, old_min = bk.get_parallel(), bk.get_parallel_min_batch()
        try:
            bk.set_parallel(True, min_batch=n_envs)
            rows += _sb3_share(n_envs, n_steps, rollouts, repeats, True)
        finally:
            bk.set_parallel(old, min_batch=old_min)
    return rows


def _sb3_share(n_envs: int, n_steps: int, rollouts: int, repeats: int, threads: bool) -> list[Row]:
    goal = "< 5 % of learn()"
    total = n_envs * n_steps * rollouts
    cfg = f"owmr_gym.sb3 n_envs={n_envs}, n_steps={n_steps}, {rollouts} rollouts"
    what = "PPO env share, owmr_gym.sb3"
    if threads:
        what += f", numba threads (set_parallel(True, min_batch={n_envs}))"
    modes = [_TORQUE, *_ppo_modes()]
    for m in modes:  # warm-up
        ppo_fps(m.env_id, n_envs, 8, 8 * n_envs, m.kwargs, vec="owmr")
    ppo_fps("Pendulum-v1", n_envs, 8, 8 * n_envs)
    jobs = [lambda: ppo_fps("Pendulum-v1", n_envs, n_steps, total)]
    jobs += [
        lambda m=m: ppo_fps(m.env_id, n_envs, n_steps, total, m.kwargs, vec="owmr") for m in modes
    ]
    pend, *ours = interleaved(jobs, repeats)
    rows = []
    for m, runs in zip(modes, ours, strict=True):
        fo = statistics.median(r.fps for r in runs)
        shares = [100 * r.env_share for r in runs]
        ratio = paired_ratio([r.fps for r in runs], [r.fps for r in pend])
        rows.append(
            Row(what, f"{m.config}; {cfg}, median of {repeats}",
                statistics.median(shares), "% of learn()", None, goal,
                note=f"OWMRVecEnv step_wait + reset, timed by a VecEnvWrapper, / learn() wall "
                f"time (single repeats {min(shares):.3g}-{max(shares):.3g} %); PPO {fo:.0f} "
                f"frames/s = {ratio:.3g}x Pendulum-v1 PPO (DummyVecEnv, same n_envs, "
                "n_steps, batch, epochs; median of the paired ratios)")
        )  # fmt: skip
    return rows
