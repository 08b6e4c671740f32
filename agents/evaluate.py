"""One evaluation for every policy, and the ``owmr evaluate`` command.

:func:`evaluate` runs a policy (reference controller, trained agent, or any
:class:`~agents.policies.Policy`) for ``episodes`` episodes of the task's env,
episode i starting from ``env.reset(seed=seed + i)`` (so every policy sees the
same initial states and references; the stable-baselines3 ``evaluate_policy``
protocol: deterministic actions, one fresh reset per episode, undiscounted
return of the env's own reward). The env configuration (plant, disturbance,
dt, reward weights, time limit) comes from ``env_kwargs`` and is the same for
every policy; only a policy's interface keywords (its action mode, a residual
agent's reference controller) are added.

e = (x - x_r, y - y_r, wrap(theta - theta_r)) is the posture error at the end of
a step. Per-episode metrics (time integrals are sums over control steps times dt, all
quantities as the env reports them in ``info``):

| key | meaning | unit |
|---|---|---|
| ``return`` | sum of rewards | - |
| ``posture_error_rms`` | sqrt(mean_k ||e_k||^2), e_k = info["posture_error"] | m, rad |
| ``posture_error_final`` | ||e|| at the last step | m, rad |
| ``energy_index`` | sum_k tau_k^T tau_k dt, the time integral of eq. (21) | N^2 m^2 s |
| ``internal_force_integral`` | sum_k ||f_cs,k|| dt | N s |
| ``internal_force_peak`` | max_k ||f_cs,k|| | N |
| ``saturation`` | fraction of motor-steps whose commanded torque hit the limit | - |
| ``failures`` | 1 if the episode terminated (left the safe set / blew up), else 0 | - |

The summary holds the mean of each over episodes (so ``failures`` is the failure
rate) with a 95% Student-t interval for the mean.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._play import MAX_BATCH, batch_size, play, play_batch
from .policies import (
    ENV_IDS,
    INTERFACE_KEYS,
    POLICY_NAMES,
    TASKS,
    AgentPolicy,
    Policy,
    check_task,
    env_ids,
    gym_make,
    is_nsa,
    resolve_policy,
    task_of,
)

__all__ = [
    "MAX_BATCH",
    "METRICS",
    "SCENARIOS",
    "EvalResult",
    "make_env",
    "evaluate",
    "evaluate_stream",
    "summarize",
    "add_parser",
]

METRICS = (
    "return",
    "posture_error_rms",
    "posture_error_final",
    "energy_index",
    "internal_force_integral",
    "internal_force_peak",
    "saturation",
    "failures",
)
#: extra per-episode keys: the reward terms summed over the episode, and the length
EXTRA = ("return_posture", "return_force", "return_energy", "length")
#: what each metric can be: its 95 % interval is clipped to this (a return is never
#: positive, an error or an energy never negative, a fraction within [0, 1])
BOUNDS: dict[str, tuple[float, float]] = {
    **dict.fromkeys(("return", "return_posture", "return_force", "return_energy"),
                    (-math.inf, 0.0)),
    **dict.fromkeys(("posture_error_rms", "posture_error_final", "energy_index",
                     "internal_force_integral", "internal_force_peak"), (0.0, math.inf)),
    **dict.fromkeys(("saturation", "failures"), (0.0, 1.0)),
    "length": (1.0, math.inf),
}  # fmt: skip
SCENARIOS = ("random", "paper")


def json_ready(v: Any) -> Any:
    """``v`` with numpy scalars as Python numbers and non-finite floats as None (JSON null),
    recursively through dicts, lists and tuples."""
    if isinstance(v, float | np.floating):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, dict):
        return {k: json_ready(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [json_ready(x) for x in v]
    return v


@dataclass
class EvalResult:
    """Output of :func:`evaluate`.

    Attributes:
        policy, task, env_id, seed, scenario: what was run.
        env_kwargs: the full env keyword arguments used (base + the policy's interface).
        episodes: one dict per episode: METRICS + EXTRA + seed, termination_reason.
        summary: mean over episodes of each metric; ci95: (low, high) of the mean.
        traces: with ``record=True``, per episode a dict of arrays over steps:
            t (T,), energy_index (T,), f_cs_norm (T,), posture_error_norm (T,),
            tau (T, 2n), xi (T, 3) (world frame, end of each step).
    """

    policy: str
    task: str
    env_id: str
    seed: int
    scenario: str
    env_kwargs: dict[str, Any]
    episodes: list[dict[str, Any]]
    summary: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    traces: list[dict[str, np.ndarray]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (NaN -> null)."""
        kw = {
            k: (v if isinstance(v, bool | int | float | str) else repr(v))
            for k, v in self.env_kwargs.items()
        }
        return json_ready(
            {
                "policy": self.policy,
                "task": self.task,
                "env_id": self.env_id,
                "seed": self.seed,
                "scenario": self.scenario,
                "n_episodes": len(self.episodes),
                "env_kwargs": kw,
                "summary": self.summary,
                "ci95": {k: list(v) for k, v in self.ci95.items()},
                "episodes": self.episodes,
            }
        )


def check_env_id(task: str, env_id: str | None) -> str:
    """``env_id`` if it is a registered id of ``task`` (None: the latest, :data:`ENV_IDS`)."""
    check_task(task)
    if env_id is None:
        return ENV_IDS[task]
    if task_of(env_id) != task:
        raise ValueError(
            f"env id {env_id} is not a {task} env; {task} ids: {', '.join(env_ids(task))}"
        )
    return str(env_id)


def make_env(task: str, env_kwargs: dict[str, Any] | None = None, env_id: str | None = None):
    """``gym.make`` the task's env (``env_id``, default the latest version); ``env_kwargs``
    may hold ``max_episode_steps``."""
    eid = check_env_id(task, env_id)
    kw = dict(env_kwargs or {})
    mes = kw.pop("max_episode_steps", None)
    if mes is not None:
        if not isinstance(mes, int | np.integer) or isinstance(mes, bool) or mes < 1:
            raise ValueError(f"max_episode_steps must be a positive integer, got {mes!r}")
        return gym_make(eid, max_episode_steps=int(mes), **kw)
    return gym_make(eid, **kw)


def _interval(x: np.ndarray) -> tuple[float, float, float]:
    """(mean, low, high): 95% Student-t interval for the mean (NaN bounds for one sample)."""
    from scipy import stats

    m = float(np.mean(x))
    if len(x) < 2:
        return m, math.nan, math.nan
    se = float(np.std(x, ddof=1)) / math.sqrt(len(x))
    h = float(stats.t.ppf(0.975, len(x) - 1)) * se
    return m, m - h, m + h


def summarize(episodes: list[dict[str, Any]]) -> tuple[dict[str, float], dict[str, tuple]]:
    """Mean and 95% interval of every metric (and the EXTRA keys) over ``episodes``."""
    summary, ci = {}, {}
    for k in METRICS + EXTRA:
        x = np.array([float(e[k]) for e in episodes])
        m, lo, hi = _interval(x)
        a, b = BOUNDS.get(k, (-math.inf, math.inf))
        if not math.isnan(lo):  # clipped to what the metric can be
            lo, hi = min(max(lo, a), b), min(max(hi, a), b)
        summary[k], ci[k] = m, (lo, hi)
    return summary, ci


def _merge_kwargs(base: dict[str, Any], policy: Policy) -> dict[str, Any]:
    kw = dict(base)
    for k, v in getattr(policy, "env_kwargs", {}).items():
        if k in kw and kw[k] != v and k in INTERFACE_KEYS:
            raise ValueError(
                f"env_kwargs sets {k}={kw[k]!r} but policy {policy.name!r} needs {k}={v!r}"
            )
        kw[k] = v
    return kw


_play = play  # the serial player (agents._play.play)


def evaluate(
    policy: object,
    task: str,
    episodes: int = 10,
    seed: int = 0,
    scenario: str = "random",
    env_kwargs: dict[str, Any] | None = None,
    *,
    lam: float | None = None,
    record: bool = False,
    env_id: str | None = None,
    allow_pickle: bool = False,
    batch: bool | int = True,
) -> EvalResult:
    """Run ``policy`` on ``task`` for ``episodes`` episodes; per-episode and summary metrics.

    policy: a name (``pd-plus``, ``pd-plus-ifc``, ``inverse-dynamics``,
        ``inverse-dynamics-ifc``, ``null-space``, the ``-tuned`` twins, any name of the
        controller grammar, ``ppo``, ``sac``), a path to a saved
        model, a :class:`~agents.policies.Policy`, a :mod:`baselines` controller
        (built with ``dt=`` the env's control period) or an SB3 model.
    task: ``"regulation"`` or ``"tracking"``. seed: episode i resets with seed + i.
    scenario: ``"random"`` (drawn from the seed) or ``"paper"`` (Section V start,
        trajectory 22; every episode identical).
    env_kwargs: ``gym.make`` keyword arguments (plus ``max_episode_steps``), the same
        for every policy. lam: the null-space allocation's lambda.
    record: keep the per-step traces (for plots).
    env_id: the env to score on; default: the id a trained agent recorded (the one
        it was trained on), else the task's latest version (:data:`ENV_IDS`).
    allow_pickle: accept legacy pickled VecNormalize statistics (trusted files only).
    batch: play the episodes at once on the native vector env (``gym.make_vec(...,
        vectorization_mode="vector_entry_point")``, :func:`agents._play.play_batch`), the
        policy acting on the whole batch: True (default) at most :data:`MAX_BATCH` envs
        per batch, an int >= 1 at most that many (it bounds the memory), False one
        episode after another on one env. The episodes, metrics and traces are the
        serial ones bit for bit (tested; an agent with ``exact_batch=False``: up to
        torch's float32 rounding, see :class:`~agents.policies.AgentPolicy`). A policy
        without a batched act
        (``Policy.batched`` False: a custom :class:`~agents.policies.Policy`, a
        controller that is not a :mod:`baselines` one) and a ``render_mode`` in
        ``env_kwargs`` are always played serially.
    """
    check_task(task)
    if isinstance(episodes, bool) or not isinstance(episodes, int | np.integer) or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; allowed: {', '.join(SCENARIOS)}")
    if env_id is not None:
        check_env_id(task, env_id)
    size = batch_size(batch, int(episodes))
    base = dict(env_kwargs or {})
    probe = make_env(task, {k: v for k, v in base.items() if k not in INTERFACE_KEYS}, env_id)
    dt, params = probe.unwrapped.dt, probe.unwrapped.params
    probe.close()
    pol = resolve_policy(policy, task, dt, params, lam, allow_pickle=allow_pickle)
    eid = env_id
    if eid is None and isinstance(pol, AgentPolicy) and pol.env_id:
        if pol.env_id not in env_ids(task):
            raise ValueError(f"policy {pol.name!r} was trained for {pol.env_id}, not for {task}")
        eid = pol.env_id  # scored where it was trained
    eid = check_env_id(task, eid)
    kw = _merge_kwargs(base, pol)
    env = make_env(task, kw, eid)
    seeds = [int(seed) + i for i in range(int(episodes))]
    options = {"scenario": "paper"} if scenario == "paper" else None
    try:
        pol.check_env(env)
        if size and pol.batched and kw.get("render_mode") is None:
            env.close()
            played = play_batch(eid, kw, pol, seeds, options, dt, record, size)
        else:
            played = []
            for s in seeds:
                obs, info = env.reset(seed=s, options=options)
                played.append(play(env, pol, obs, info, dt, record))
    finally:
        env.close()
    eps = [{"seed": s, **ep} for s, (ep, _) in zip(seeds, played, strict=True)]
    traces = [tr for _, tr in played] if record else []
    summary, ci = summarize(eps)
    return EvalResult(
        policy=pol.name,
        task=task,
        env_id=eid,
        seed=int(seed),
        scenario=scenario,
        env_kwargs=kw,
        episodes=eps,
        summary=summary,
        ci95=ci,
        traces=traces,
    )


def evaluate_stream(
    policy: object,
    task: str,
    first_seed: int,
    evaluations: int,
    episodes: int,
    env_kwargs: dict[str, Any] | None = None,
    *,
    env_id: str | None = None,
) -> list[list[dict[str, Any]]]:
    """The episodes a stable-baselines3 ``EvalCallback`` plays, for another policy.

    The callback's env (``make_vec_env(..., n_envs=1, seed=first_seed)``, a DummyVecEnv)
    resets with ``seed=first_seed`` once, then continues its generator: each evaluation
    (``evaluate_policy``) resets the env, plays ``episodes`` episodes (the next starts from
    the DummyVecEnv's automatic reset) and leaves one automatic reset unused. This plays
    ``policy`` (a controller name or a :class:`~agents.policies.Policy`) on the same
    episode starts. Returns ``evaluations`` lists of ``episodes`` episode metric dicts
    (as :func:`evaluate`'s ``episodes``, ``seed`` None but for the first episode).
    Serial: each episode starts where the previous one left the env's random generator
    (which the steps may draw on too: sensor noise), so the starts cannot be drawn
    ahead for a batch.
    """
    check_task(task)
    for v, n, low in (
        (first_seed, "first_seed", 0),
        (evaluations, "evaluations", 1),
        (episodes, "episodes", 1),
    ):
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < low:
            raise ValueError(f"{n} must be an integer >= {low}, got {v!r}")
    base = dict(env_kwargs or {})
    probe = make_env(task, {k: v for k, v in base.items() if k not in INTERFACE_KEYS}, env_id)
    dt, params = probe.unwrapped.dt, probe.unwrapped.params
    probe.close()
    pol = resolve_policy(policy, task, dt, params)
    env = make_env(task, _merge_kwargs(base, pol), check_env_id(task, env_id))
    out: list[list[dict[str, Any]]] = []
    try:
        pol.check_env(env)
        seed: int | None = int(first_seed)
        for _ in range(int(evaluations)):
            block = []
            for _ in range(int(episodes)):
                obs, info = env.reset(seed=seed)
                ep, _ = play(env, pol, obs, info, dt, False)
                block.append({"seed": seed, **ep})
                seed = None  # only the first reset is seeded
            env.reset()  # the automatic reset after the last episode, unused
            out.append(block)
    finally:
        env.close()
    return out


# ----------------------------------------------------------------------------- CLI
def format_table(res: EvalResult) -> str:
    """Human-readable summary: one metric per line, mean [95% interval]."""
    lines = [
        f"policy {res.policy} on {res.env_id}, {len(res.episodes)} episode(s), seeds "
        f"{res.seed}..{res.seed + len(res.episodes) - 1}, scenario {res.scenario}",
        f"{'metric':<26}{'mean':>14}   95% interval",
    ]
    for k in METRICS:
        m, (lo, hi) = res.summary[k], res.ci95[k]
        iv = "n/a (1 episode)" if not math.isfinite(lo) else f"[{lo:.5g}, {hi:.5g}]"
        lines.append(f"{k:<26}{m:>14.6g}   {iv}")
    reasons = [e["termination_reason"] for e in res.episodes if e["failures"]]
    if reasons:
        lines.append(f"failures: {', '.join(reasons)}")
    return "\n".join(lines)


def _run(args: argparse.Namespace) -> int:
    from owmr_gym.cli import UsageError

    if args.episodes < 1:
        raise UsageError(f"--episodes must be >= 1, got {args.episodes}")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    if args.lam is not None and not is_nsa(args.policy):
        raise UsageError("--lambda applies only to --policy null-space (a +nsa controller)")
    res = evaluate(
        args.policy,
        args.task,
        args.episodes,
        args.seed,
        args.scenario,
        lam=args.lam,
        env_id=args.env_id,
        allow_pickle=args.allow_pickle,
    )
    if args.json:
        json.dump(res.to_json(), sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        print(format_table(res))
    return 0


def add_parser(subparsers: Any) -> None:
    """Register ``owmr evaluate``."""
    p = subparsers.add_parser(
        "evaluate",
        help="score a policy (reference controller or agent) on a task",
        description="Evaluate a policy on the task's env: per-episode and mean metrics with "
        "95% intervals (return, posture error, energy index, internal force, saturation, "
        "failures). Episode i starts from reset(seed=SEED+i), the same for every policy.",
    )
    p.add_argument("--task", required=True, choices=TASKS)
    p.add_argument(
        "--policy",
        required=True,
        metavar="NAME",
        help=f"one of {', '.join(POLICY_NAMES)}, or a path to a saved model (.zip or directory)",
    )
    p.add_argument("--episodes", type=int, default=10, help="number of episodes (default 10)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode (default 0)")
    p.add_argument(
        "--scenario",
        choices=SCENARIOS,
        default="random",
        help="random initial states (default) or the paper's Section V scenario",
    )
    p.add_argument(
        "--lambda",
        dest="lam",
        type=float,
        default=None,
        help="null-space allocation weight lambda >= 0 (default 1)",
    )
    p.add_argument(
        "--env-id",
        default=None,
        help="env to score on (e.g. owmr_gym/Regulation-v0); default: the id a trained agent "
        "recorded, else the task's latest version",
    )
    add_trust_arguments(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_run)


TRUST_NOTE = (
    "Security: a model .zip is a pickle-bearing format (stable-baselines3 unpickles parts "
    "of it, which can run code). evaluate and compare rebuild those parts from the file's "
    "readable data and refuse what they cannot rebuild; --allow-pickle lets SB3 unpickle "
    "them (and legacy VecNormalize pickles): only for files from sources you trust. "
    "Shipped agents are checked against agents/pretrained/MANIFEST.json; see "
    "docs/security.md."
)


def add_trust_arguments(p: argparse.ArgumentParser) -> None:
    """The ``--allow-pickle`` flag and the trust note, for every command that loads models."""
    p.add_argument(
        "--allow-pickle",
        action="store_true",
        help="let stable-baselines3 unpickle the model's pickled fields and read legacy "
        "VecNormalize pickles (vecnormalize*.pkl); a pickle runs code when loaded: only for "
        "files from a trusted source",
    )
    p.epilog = ((p.epilog or "") + " " + TRUST_NOTE).strip()
