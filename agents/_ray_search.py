"""Hyperparameter search for ``owmr sweep --search``: Optuna's sampler on Ray Tune, ASHA
early stopping on the periodic evaluation, the best entry written in rl-zoo3 format.

Each search trial is one :func:`agents.train.train` run (as every sweep trial) whose
periodic evaluations (``evaluations.npz``, written by its EvalCallback) are reported to
Tune while it trains, so ASHA can stop a poor trial at its next evaluation.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

from .policies import ENV_IDS
from .train import load_hyperparams

__all__ = ["SEARCH_SPACES", "METRIC", "BEST_YAML", "search"]

BEST_YAML = "best_hyperparams.yml"

#: Optuna-sampled hyperparameters (Ray Tune search spaces); the rest come from the base YAML
SEARCH_SPACES: dict[str, dict[str, tuple]] = {
    "ppo": {
        "learning_rate": ("loguniform", 1e-5, 1e-3),
        "n_steps": ("choice", [128, 256, 512, 1024]),
        "batch_size": ("choice", [64, 128, 256]),
        "gamma": ("choice", [0.95, 0.98, 0.99, 0.995]),
        "gae_lambda": ("choice", [0.9, 0.95, 0.98]),
        "clip_range": ("choice", [0.1, 0.2, 0.3]),
        "ent_coef": ("loguniform", 1e-8, 1e-2),
        "n_epochs": ("choice", [5, 10, 20]),
    },
    "sac": {
        "learning_rate": ("loguniform", 1e-5, 1e-3),
        "batch_size": ("choice", [64, 128, 256]),
        "gamma": ("choice", [0.95, 0.98, 0.99, 0.995]),
        "tau": ("choice", [0.005, 0.01, 0.02]),
        "learning_starts": ("choice", [100, 1000, 2000]),
        "train_freq": ("choice", [1, 4, 8]),
    },
}
#: TQC: SAC's space and how many of the top quantiles each critic drops
SEARCH_SPACES["tqc"] = {
    **SEARCH_SPACES["sac"],
    "top_quantiles_to_drop_per_net": ("choice", [0, 1, 2, 3, 5]),
}
METRIC = "eval_mean_reward"


def _tune_space(algo: str) -> dict[str, Any]:
    from ray import tune

    out = {}
    for k, (kind, *a) in SEARCH_SPACES[algo].items():
        out[k] = tune.loguniform(*a) if kind == "loguniform" else tune.choice(a[0])
    return out


def _search_trainable(config: dict[str, Any]) -> None:
    """One search trial: train with the sampled hyperparameters in a thread; report every
    periodic evaluation (``evaluations.npz``) to Tune, which may stop the trial early."""
    import numpy as np
    import yaml
    from ray import tune

    from .sweep import _train_trial

    base, env_id = config["base"], config["env_id"]
    hp = {k: config[k] for k in SEARCH_SPACES[config["trial"]["algo"]]}
    if "train_freq" in hp:
        hp["gradient_steps"] = hp["train_freq"]
    runs = Path(config["out"]) / "runs"
    name = f"trial_{tune.get_context().get_trial_id()}"
    run = runs / name
    runs.mkdir(parents=True, exist_ok=True)
    yml = runs / f"{name}.hyperparams.yml"
    yml.write_text(yaml.safe_dump({env_id: {**base, **hp}}, sort_keys=False))
    spec = {**config["trial"], "hyperparams": str(yml)}
    box: dict[str, Any] = {}

    def work() -> None:
        try:
            box["res"] = _train_trial(spec, config["grid"], run, resume=False)
        except BaseException as exc:  # surfaced by the reporting loop
            box["exc"] = exc

    th = threading.Thread(target=work, daemon=True)
    th.start()
    seen = 0
    while True:
        alive = th.is_alive()
        f = run / "evaluations.npz"
        if f.is_file():
            try:
                with np.load(f) as z:
                    ts, rs = z["timesteps"], z["results"]
            except Exception:  # being written: next poll
                ts = rs = ()
            for k in range(seen, len(ts)):
                tune.report({"timesteps": int(ts[k]), METRIC: float(np.mean(rs[k]))})
            seen = max(seen, len(ts))
        if not alive:
            break
        time.sleep(0.5)
    if "exc" in box:
        raise box["exc"]
    if seen == 0:
        raise RuntimeError("the trial finished without a periodic evaluation; lower eval_freq")


def _best_of(r: Any) -> float | None:
    """The best periodic-evaluation mean return a Tune result reported (None: none)."""
    df = r.metrics_dataframe
    return None if df is None or METRIC not in df else float(df[METRIC].max())


def search(
    task: str,
    algo: str,
    samples: int,
    out: str | Path,
    *,
    timesteps: int,
    action_mode: str | None = None,
    seed: int = 0,
    hyperparams: str | Path | None = None,
    env_kwargs: dict[str, Any] | None = None,
    n_envs: int | None = None,
    eval_freq: int | None = None,
    eval_episodes: int = 5,
    address: str | None = None,
    num_cpus: int | None = None,
    optuna_seed: int = 0,
    log: Callable[[str], None] | None = print,
) -> dict[str, Any]:
    """Hyperparameter search for PPO / SAC / TQC on ``task``: ``samples`` trials of ``timesteps``
    steps, Optuna's TPE sampler, ASHA early stopping on the periodic evaluation.

    Writes ``out/best_hyperparams.yml`` (rl-zoo3 format: the base YAML entry with the
    best sampled values) and ``out/search.json``; returns the best entry."""
    import yaml

    from ._ray import ray_session
    from .sweep import MANIFEST, _progress_callback, make_grid

    say = log or (lambda s: None)
    if algo not in SEARCH_SPACES:
        raise ValueError(
            f"unknown algorithm {algo!r} for the search; allowed: {', '.join(SEARCH_SPACES)}"
        )
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise ValueError(f"samples must be a positive integer, got {samples!r}")
    grid = make_grid(task, algo, action_mode, [seed], hyperparams=hyperparams,
                     timesteps=timesteps, env_kwargs=env_kwargs, n_envs=n_envs,
                     eval_freq=eval_freq, eval_episodes=eval_episodes)  # fmt: skip
    (spec,) = grid.trials()
    env_id = ENV_IDS[task]
    base = load_hyperparams(algo, env_id, spec.hyperparams)
    out = Path(out).resolve()
    if (out / "search.json").exists() or (out / MANIFEST).exists():
        raise ValueError(f"{out} already holds a sweep or a search; use a new --out")
    out.mkdir(parents=True, exist_ok=True)
    ef = eval_freq or max(timesteps // 4, 1)
    with ray_session(address, num_cpus) as _:
        from ray import tune
        from ray.tune.schedulers import ASHAScheduler
        from ray.tune.search.optuna import OptunaSearch

        space = {
            **_tune_space(algo),
            "base": base,
            "env_id": env_id,
            "trial": asdict(spec),
            "grid": {**grid.to_json(), "eval_freq": ef},
            "out": str(out),
        }
        tuner = tune.Tuner(
            tune.with_resources(_search_trainable, {"cpu": 1}),
            param_space=space,
            tune_config=tune.TuneConfig(
                metric=METRIC,
                mode="max",
                search_alg=OptunaSearch(seed=optuna_seed),
                scheduler=ASHAScheduler(
                    time_attr="timesteps",
                    max_t=timesteps,
                    grace_period=min(ef, timesteps),
                    reduction_factor=2,
                ),
                num_samples=samples,
                trial_dirname_creator=lambda tr: f"trial_{tr.trial_id}",
            ),
            run_config=tune.RunConfig(
                name="search",
                storage_path=str(out / "ray"),
                verbose=0,
                callbacks=[_progress_callback(samples, 0, say, "search")],
            ),
        )
        res = tuner.fit()
        ok = [r for r in res if r.error is None and r.metrics and METRIC in r.metrics]
        if not ok:
            errs = "; ".join(str(r.error) for r in res if r.error is not None)
            raise ValueError(f"no search trial reported an evaluation ({errs or 'no errors'})")
        best = res.get_best_result(metric=METRIC, mode="max", scope="all")
        best_hp = {k: best.config[k] for k in SEARCH_SPACES[algo]}
        if "train_freq" in best_hp:
            best_hp["gradient_steps"] = best_hp["train_freq"]
        score = float(best.metrics_dataframe[METRIC].max())
        table = [
            {
                "hyperparams": {k: r.config[k] for k in SEARCH_SPACES[algo]},
                "best": _best_of(r),
                "last_timesteps": (r.metrics or {}).get("timesteps"),
                "error": None if r.error is None else str(r.error),
            }
            for r in res
        ]  # fmt: skip
    entry = {**base, **best_hp}
    head = (
        f"# best of {samples} Optuna trials ({algo}, {env_id}, {timesteps} steps each, "
        f"ASHA early stopping): periodic evaluation mean return {score:.4g}\n"
        f"# written by owmr sweep --search; read by owmr train --hyperparams and rl_zoo3\n"
    )
    (out / BEST_YAML).write_text(head + yaml.safe_dump({env_id: entry}, sort_keys=False))
    (out / "search.json").write_text(
        json.dumps({"best": best_hp, "score": score, "trials": table}, indent=1)
    )
    say(f"search: best {METRIC} {score:.4g} with {best_hp}; wrote {out / BEST_YAML}")
    return entry
