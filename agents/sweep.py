"""Training sweeps as Ray Tune trials, and the ``owmr sweep`` command.

A sweep is a grid: tasks x algorithms x action modes x training seeds x
hyperparameter files (rl-zoo3 YAML). Each trial is one :func:`agents.train.train`
run (what ``owmr train`` runs) executed as a Ray Tune trial, on a local Ray
started in-process (``num_cpus`` caps it) or on the cluster at ``address``.

Sweep directory::

    OUT/sweep.json              manifest: the grid, its hash, the trial ids
    OUT/runs/TRIAL/             the trial's ``owmr train`` run directory (config.json,
                                model.zip, vecnormalize.pkl, best/, checkpoints/, ...)
    OUT/runs/TRIAL/trial.json   the trial's status: done (with its result) or failed (error)
    OUT/summary.json            every trial's status after the last (resumed) run
    OUT/ray/                    Ray Tune's experiment state and logs (storage_path)

TRIAL is ``TASK_ALGO_MODE_sSEED`` (plus ``_HPFILE`` when the grid has several
hyperparameter files). ``owmr evaluate --policy OUT/runs/TRIAL``, ``owmr compare
--agents OUT/runs/*`` and :mod:`agents.publish` read the runs unchanged.

Resume: ``owmr sweep --resume OUT`` reruns only the trials without a ``done``
status; a trial interrupted mid-run continues from its run's latest checkpoint
(``owmr train --resume``), or starts again if it has none yet; the grid comes from
the manifest, and grid options that give another grid hash are refused, so runs of
different configurations never mix. A failing trial is recorded with its error and
the other trials go on.

Hyperparameter search (:func:`search`, ``owmr sweep --search``): Optuna's TPE
sampler through Ray Tune's ``OptunaSearch``, early stopping by ASHA on the periodic
evaluation's mean return; the best configuration is written as an rl-zoo3 YAML
entry (``OUT/best_hyperparams.yml``) that ``owmr train --hyperparams`` and
``python -m rl_zoo3.train --conf-file`` read.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from owmr_gym.envs.core import ACTION_MODES
from owmr_gym.tasks import TASKS as TASK_SPECS

from .policies import ENV_IDS, MODEL_FILE, TASKS
from .train import ALGOS, load_hyperparams

__all__ = [
    "MANIFEST",
    "TRIAL_FILE",
    "Grid",
    "TrialSpec",
    "SweepResult",
    "make_grid",
    "sweep",
    "search",
    "SEARCH_SPACES",
]

MANIFEST = "sweep.json"
TRIAL_FILE = "trial.json"
SUMMARY = "summary.json"
MANIFEST_VERSION = 1


@dataclass(frozen=True)
class TrialSpec:
    """One trial: the arguments of one :func:`agents.train.train` call."""

    id: str
    task: str
    algo: str
    action_mode: str
    seed: int
    hyperparams: str | None  # zoo YAML path (None: agents/hyperparams/ALGO.yml)


@dataclass(frozen=True)
class Grid:
    """A sweep's grid and the train options shared by its trials (see :func:`make_grid`)."""

    tasks: tuple[str, ...]
    algos: tuple[str, ...]
    action_modes: tuple[str | None, ...]  # None: the YAML's env_kwargs, else torque
    seeds: tuple[int, ...]
    hyperparams: tuple[str | None, ...]
    timesteps: int | None = None
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    n_envs: int | None = None
    eval_freq: int | None = None
    eval_episodes: int = 10
    #: train on each task's field-conditions env (``TaskSpec.field_env_id``) instead of
    #: its latest ideal version; trial ids then read ``TASK-field_...``
    field: bool = False

    def env_id(self, task: str) -> str:
        """The env id the grid's trials of ``task`` train on."""
        return TASK_SPECS[task].field_env_id if self.field else ENV_IDS[task]

    def trials(self) -> list[TrialSpec]:
        out = []
        several = len(self.hyperparams) > 1
        for task, algo, mode, hp, seed in itertools.product(
            self.tasks, self.algos, self.action_modes, self.hyperparams, self.seeds
        ):
            m = mode if mode is not None else _yaml_mode(algo, self.env_id(task), hp)
            tid = f"{task}{'-field' if self.field else ''}_{algo}_{m}_s{seed}"
            if several:
                tid += f"_{Path(hp).stem if hp else 'default'}"
            out.append(TrialSpec(tid, task, algo, m, seed, hp))
        ids = [t.id for t in out]
        if len(set(ids)) != len(ids):
            dup = sorted({i for i in ids if ids.count(i) > 1})
            raise ValueError(f"two trials have the same id {dup[0]!r}; use distinct file names")
        return out

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        if not self.field:  # grids written before the field option keep their hash
            del d["field"]
        d["hyperparams_sha256"] = [_file_hash(h) for h in self.hyperparams]
        return json.loads(json.dumps(d))

    @property
    def hash(self) -> str:
        return hashlib.sha256(json.dumps(self.to_json(), sort_keys=True).encode()).hexdigest()[:16]

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Grid:
        d = {k: v for k, v in d.items() if k != "hyperparams_sha256"}
        for k in ("tasks", "algos", "action_modes", "seeds", "hyperparams"):
            d[k] = tuple(d[k])
        return cls(**d)


@dataclass
class SweepResult:
    """After :func:`sweep`: trial ids done (this run or before), failed (id -> error),
    not run (interrupted), and where everything is."""

    out: Path
    done: list[str]
    failed: dict[str, str]
    pending: list[str]
    skipped: list[str]  # finished before this run, not retrained

    @property
    def runs(self) -> list[Path]:
        return [self.out / "runs" / t for t in self.done]


def _file_hash(path: str | None) -> str | None:
    """sha256 of a hyperparameter file (None: the packaged defaults, which a version pins)."""
    return None if path is None else hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _yaml_mode(algo: str, env_id: str, hp: str | None) -> str:
    """The action mode ``owmr train`` uses when none is given: the YAML's, else torque."""
    entry = load_hyperparams(algo, env_id, hp)
    return (entry.get("env_kwargs") or {}).get("action_mode", "torque")


def _as_tuple(v: Any, what: str) -> tuple:
    if v is None:
        raise ValueError(f"{what}: give at least one")
    t = (v,) if isinstance(v, str | int) else tuple(v)
    return t


def make_grid(
    tasks: str | Sequence[str],
    algos: str | Sequence[str] = "ppo",
    action_modes: str | Sequence[str | None] | None = None,
    seeds: int | Sequence[int] = 1,
    *,
    hyperparams: str | Path | Sequence[str | Path | None] | None = None,
    timesteps: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    n_envs: int | None = None,
    eval_freq: int | None = None,
    eval_episodes: int = 10,
    field: bool = False,
) -> Grid:
    """A validated :class:`Grid`. seeds: a count N (seeds 0..N-1) or the list of seeds.

    ValueError for an unknown task, algorithm or action mode, a missing hyperparameter
    file or entry, bad budgets, or a grid of zero trials."""
    ts = _as_tuple(tasks, "tasks")
    bad = [t for t in ts if t not in TASKS]
    if bad:
        raise ValueError(f"unknown task {bad[0]!r} in the grid; allowed: {', '.join(TASKS)}")
    al = _as_tuple(algos, "algos")
    bad = [a for a in al if a not in ALGOS]
    if bad:
        raise ValueError(f"unknown algorithm {bad[0]!r} in the grid; allowed: {', '.join(ALGOS)}")
    modes = (None,) if action_modes is None else _as_tuple(action_modes, "action modes")
    bad = [m for m in modes if m is not None and m not in ACTION_MODES]
    if bad:
        raise ValueError(
            f"unknown action mode {bad[0]!r} in the grid; allowed: {', '.join(ACTION_MODES)}"
        )
    if isinstance(seeds, bool):
        raise ValueError(f"seeds must be a count or a list of seeds, got {seeds!r}")
    sd = tuple(range(seeds)) if isinstance(seeds, int) else tuple(seeds)
    if any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in sd):
        raise ValueError(f"seeds must be non-negative integers, got {list(sd)}")
    hps: tuple[str | None, ...]
    if hyperparams is None:
        hps = (None,)
    elif isinstance(hyperparams, str | Path):
        hps = (str(Path(hyperparams).resolve()),)
    else:
        hps = tuple(None if h is None else str(Path(h).resolve()) for h in hyperparams)
    for name, v in (("timesteps", timesteps), ("n_envs", n_envs), ("eval_freq", eval_freq)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
            raise ValueError(f"{name} must be a positive integer, got {v!r}")
    if isinstance(eval_episodes, bool) or not isinstance(eval_episodes, int) or eval_episodes < 1:
        raise ValueError(f"eval_episodes must be a positive integer, got {eval_episodes!r}")
    try:  # the manifest and the trials carry the grid as JSON
        json.dumps(env_kwargs or {})
    except TypeError as exc:
        raise ValueError(f"env_kwargs of a sweep must be JSON values (numbers, strings, "
                         f"lists, dicts), got {env_kwargs!r}: {exc}") from None  # fmt: skip
    if not isinstance(field, bool):
        raise ValueError(f"field must be True or False, got {field!r}")
    grid = Grid(ts, al, modes, sd, hps, timesteps, dict(env_kwargs or {}), n_envs, eval_freq,
                eval_episodes, field)  # fmt: skip
    n = len(ts) * len(al) * len(modes) * len(sd) * len(hps)
    if n == 0:
        raise ValueError(
            f"the grid has zero trials ({len(ts)} tasks x {len(al)} algorithms x {len(modes)} "
            f"action modes x {len(sd)} seeds x {len(hps)} hyperparameter files)"
        )
    for algo, task, hp in itertools.product(al, ts, hps):  # a missing file / entry fails now
        load_hyperparams(algo, grid.env_id(task), hp)
    grid.trials()
    return grid


# ----------------------------------------------------------------------------- trials
def _status(run: Path, grid_hash: str) -> dict[str, Any] | None:
    f = run / TRIAL_FILE
    if not f.is_file():
        return None
    try:
        st = json.loads(f.read_text())
    except json.JSONDecodeError:
        return None
    return st if st.get("grid_hash") == grid_hash else None


def _is_done(run: Path, grid_hash: str) -> bool:
    st = _status(run, grid_hash)
    return bool(st and st.get("status") == "done" and (run / MODEL_FILE).is_file())


def _train_trial(
    spec: dict[str, Any], grid: dict[str, Any], run: Path, *, resume: bool = True
) -> tuple[Any, str]:
    """One ``owmr train`` run of ``spec`` into ``run`` through agents' make_config and
    train_run; returns (TrainResult, how): how is "trained", "resumed" (an interrupted run
    of the same configuration continued from its latest checkpoint) or "finished" (the
    run had completed; nothing trained)."""
    from .runs import CONFIG_FILE
    from .train import SAME_ON_RESUME, TrainResult, make_config, train_run

    config = make_config(
        spec["task"],
        spec["algo"],
        spec["action_mode"],
        grid["timesteps"],
        spec["seed"],
        env_id=Grid.from_json(grid).env_id(spec["task"]),
        hyperparams=spec["hyperparams"],
        env_kwargs=grid["env_kwargs"],
        n_envs=grid["n_envs"],
        eval_freq=grid["eval_freq"],
        eval_episodes=grid["eval_episodes"],
    )
    kw: dict[str, Any] = {"progress_bar": False, "handle_sigint": False, "log": None}
    try:
        stored = json.loads((run / CONFIG_FILE).read_text())
    except (OSError, ValueError):
        stored = None
    same_run = isinstance(stored, dict) and all(stored.get(k) == config[k] for k in SAME_ON_RESUME)
    same = same_run and stored.get("timesteps") == config["timesteps"]
    if resume and same_run and _below(stored.get("timesteps"), config["timesteps"]):
        # the sweep's budget grew (sweep(..., timesteps=)): continue from the newest
        # checkpoint to the new total; no complete checkpoint is an error, not a retrain
        try:
            return train_run(
                None, run, resume=True, timesteps=config["timesteps"], **kw
            ), "extended"
        except ValueError as exc:
            raise ValueError(
                f"cannot extend {run.name} to {config['timesteps']} steps: {exc}"
            ) from None
    if resume and same:
        if stored.get("status") == "finished" and (run / MODEL_FILE).is_file():
            return TrainResult(out=run, model=run / MODEL_FILE, config=stored), "finished"
        try:
            return train_run(None, run, resume=True, **kw), "resumed"
        except ValueError:  # no complete checkpoint yet: train it afresh
            pass
    return train_run(config, run, overwrite=True, **kw), "trained"


def _below(done: Any, budget: Any) -> bool:
    return isinstance(done, int) and isinstance(budget, int) and done < budget


def _grid_trainable(config: dict[str, Any]) -> None:
    """Ray Tune function trainable: one ``owmr train`` run into OUT/runs/TRIAL."""
    from ray import tune

    spec, grid, h = config["trial"], config["grid"], config["grid_hash"]
    run = Path(config["out"]) / "runs" / spec["id"]
    (run / TRIAL_FILE).unlink(missing_ok=True)  # a failed attempt's status
    t0 = time.time()
    try:
        res, how = _train_trial(spec, grid, run)
    except BaseException as exc:
        run.mkdir(parents=True, exist_ok=True)
        err = f"{type(exc).__name__}: {exc}"
        st = {"status": "failed", "error": err, "trial": spec, "grid_hash": h}
        (run / TRIAL_FILE).write_text(json.dumps(st, indent=1))
        raise
    n = int(res.config.get("num_timesteps", 0))
    result = {"num_timesteps": n, "wall_time_s": round(time.time() - t0, 1), "how": how}
    st = {"status": "done", "trial": spec, "grid_hash": h, "result": result}
    (run / TRIAL_FILE).write_text(json.dumps(st, indent=1))
    tune.report({"num_timesteps": n, "trial_done": 1})


def _progress_callback(
    total: int, skipped: int, log: Callable[[str], None], what: str = "sweep"
) -> Any:
    from ray.tune import Callback

    class Progress(Callback):
        """One line per change: trials done / running / failed / pending."""

        def __init__(self) -> None:
            self.done, self.running, self.failed = skipped, set(), set()

        def _say(self) -> None:
            pending = total - self.done - len(self.running) - len(self.failed)
            log(
                f"{what}: {self.done} done, {len(self.running)} running, {len(self.failed)} "
                f"failed, {pending} pending (of {total})"
            )

        def on_trial_start(self, iteration, trials, trial, **info):
            self.running.add(trial.trial_id)
            self._say()

        def on_trial_complete(self, iteration, trials, trial, **info):
            self.running.discard(trial.trial_id)
            self.done += 1
            self._say()

        def on_trial_error(self, iteration, trials, trial, **info):
            self.running.discard(trial.trial_id)
            self.failed.add(trial.trial_id)
            self._say()

    return Progress()


def _manifest(out: Path, grid: Grid | None, resume: bool, timesteps: int | None = None) -> Grid:
    """The sweep's grid; writes the manifest of a new sweep (or of a resumed sweep whose
    budget grows to ``timesteps``); refuses to mix sweeps."""
    f = out / MANIFEST
    if timesteps is not None and not resume:
        raise ValueError("timesteps= extends a sweep's budget: it needs resume=True")
    if resume:
        if not f.is_file():
            raise ValueError(f"--resume {out}: not a sweep directory (no {MANIFEST})")
        m = json.loads(f.read_text())
        stored = Grid.from_json(m["grid"])
        if stored.hash != m.get("grid_hash"):
            raise ValueError(
                f"{f}: its hyperparameter files changed since the sweep started (grid hash "
                f"{stored.hash}, manifest {m.get('grid_hash')}); start a new sweep"
            )
        if grid is not None and grid.hash != stored.hash:
            raise ValueError(
                f"--resume {out}: that directory holds another sweep (grid hash "
                f"{stored.hash}, the options given make {grid.hash}); drop the grid options "
                "to resume it, or use a new --out"
            )
        if timesteps is not None and timesteps != stored.timesteps:
            return _extend(f, m, stored, timesteps)
        return stored
    if grid is None:
        raise ValueError("a new sweep needs a grid (tasks, algorithms, ...)")
    if f.is_file():
        m = json.loads(f.read_text())
        same = m.get("grid_hash") == grid.hash
        raise ValueError(
            f"{out} already holds "
            + ("this sweep: resume it with --resume" if same else "another sweep")
            + f" (grid hash {m.get('grid_hash')}); use --resume {out} or a new --out"
        )
    out.mkdir(parents=True, exist_ok=True)
    m = {
        "version": MANIFEST_VERSION,
        "grid": grid.to_json(),
        "grid_hash": grid.hash,
        "trials": [t.id for t in grid.trials()],
        "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    f.write_text(json.dumps(m, indent=1))
    return grid


def _extend(f: Path, m: dict[str, Any], stored: Grid, timesteps: Any) -> Grid:
    """The manifest of a sweep whose per-trial budget grows to ``timesteps`` (recorded in
    its ``budgets`` history); every trial then continues from its newest checkpoint."""
    if isinstance(timesteps, bool) or not isinstance(timesteps, int) or timesteps < 1:
        raise ValueError(f"timesteps must be a positive integer, got {timesteps!r}")
    runs = f.parent / "runs"
    done = [_run_budget(runs / t.id) for t in stored.trials()]
    have = max([stored.timesteps or 0, *(d for d in done if d is not None)])
    if timesteps <= have:
        raise ValueError(
            f"--timesteps {timesteps} does not extend {f.parent}: its trials' budget is "
            f"{have} steps (a sweep's budget only grows; give more than {have})"
        )
    grid = replace(stored, timesteps=timesteps)
    budgets = m.get("budgets") or [
        {"timesteps": stored.timesteps, "grid_hash": m.get("grid_hash"), "from": m.get("created")}
    ]
    budgets.append(
        {"timesteps": timesteps, "grid_hash": grid.hash, "from": time.strftime("%Y-%m-%dT%H:%M:%S")}
    )
    m = {**m, "grid": grid.to_json(), "grid_hash": grid.hash, "budgets": budgets}
    f.write_text(json.dumps(m, indent=1))
    return grid


def _run_budget(run: Path) -> int | None:
    """The budget recorded in a trial's run configuration (None: no run yet)."""
    from .runs import CONFIG_FILE

    try:
        v = json.loads((run / CONFIG_FILE).read_text()).get("timesteps")
    except (OSError, ValueError, AttributeError):
        return None
    return v if isinstance(v, int) else None


def sweep(
    grid: Grid | None,
    out: str | Path,
    *,
    resume: bool = False,
    address: str | None = None,
    num_cpus: int | None = None,
    cpus_per_trial: float = 1.0,
    timesteps: int | None = None,
    log: Callable[[str], None] | None = print,
) -> SweepResult:
    """Run (or with ``resume=True`` continue) the sweep of ``grid`` in ``out``.

    grid may be None with resume (the manifest's). timesteps (resume only): a new, larger
    budget per trial; the finished trials continue from their newest checkpoint to it (their
    learning curves and best models go on), and the manifest records the budget history.
    Returns a :class:`SweepResult`; trials that fail are in ``failed`` with their error, the
    others still run."""
    from ._ray import ray_session

    say = log or (lambda s: None)
    out = Path(out).resolve()
    if not isinstance(cpus_per_trial, int | float) or cpus_per_trial <= 0:
        raise ValueError(f"cpus_per_trial must be > 0, got {cpus_per_trial!r}")
    before = _manifest(out, None, True).timesteps if resume and timesteps is not None else None
    g = _manifest(out, grid, resume, timesteps)
    h = g.hash
    if before is not None and g.timesteps != before:
        say(f"sweep: budget extended from {before} to {g.timesteps} steps per trial")
    trials = g.trials()
    skipped = [t.id for t in trials if _is_done(out / "runs" / t.id, h)]
    todo = [t for t in trials if t.id not in skipped]
    if skipped:
        say(f"sweep: {len(skipped)} trial(s) already done, not retrained: {', '.join(skipped)}")
    if todo:
        with ray_session(address, num_cpus) as _:
            from ray import tune

            cfg = {"grid": g.to_json(), "grid_hash": h, "out": str(out)}
            space = {**cfg, "trial": tune.grid_search([asdict(t) for t in todo])}
            attempt = len(list((out / "ray").glob("run*"))) if (out / "ray").is_dir() else 0
            tuner = tune.Tuner(
                tune.with_resources(_grid_trainable, {"cpu": cpus_per_trial}),
                param_space=space,
                tune_config=tune.TuneConfig(
                    reuse_actors=True,  # a worker's imports and kernels serve its next trial
                    trial_name_creator=lambda tr: tr.config["trial"]["id"],
                    trial_dirname_creator=lambda tr: tr.config["trial"]["id"],
                ),
                run_config=tune.RunConfig(
                    name=f"run{attempt}",
                    storage_path=str(out / "ray"),
                    verbose=0,
                    failure_config=tune.FailureConfig(max_failures=0, fail_fast=False),
                    callbacks=[_progress_callback(len(trials), len(skipped), say)],
                ),
            )
            errors = {
                r.config["trial"]["id"]: f"{type(r.error).__name__}: {r.error}"
                for r in tuner.fit()
                if r.error is not None
            }
    else:
        errors = {}
    return _collect(out, trials, h, skipped, errors, say)


def _collect(
    out: Path,
    trials: list[TrialSpec],
    h: str,
    skipped: list[str],
    errors: dict[str, str],
    say: Callable[[str], None],
) -> SweepResult:
    """Every trial's status from its trial.json (Tune's error for a trial that died before
    writing one, e.g. a lost node); writes OUT/summary.json."""
    done, failed, pending = [], {}, []
    for t in trials:
        st = _status(out / "runs" / t.id, h)
        if st and st["status"] == "done" and (out / "runs" / t.id / MODEL_FILE).is_file():
            done.append(t.id)
        elif st and st["status"] == "failed":
            failed[t.id] = st["error"]
        elif t.id in errors:
            failed[t.id] = errors[t.id]
        else:
            pending.append(t.id)
    summary = {
        "grid_hash": h,
        "done": done,
        "failed": failed,
        "pending": pending,
        "updated": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    (out / SUMMARY).write_text(json.dumps(summary, indent=1))
    say(f"sweep: {len(done)} done, {len(failed)} failed, {len(pending)} not run (of {len(trials)})")
    for tid, err in failed.items():
        say(f"  failed {tid}: {err}")
    return SweepResult(out, done, failed, pending, skipped)


from ._ray_search import SEARCH_SPACES, search  # noqa: E402  (uses this module's names)
