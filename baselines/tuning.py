"""Tuned reference controllers: the paper's control laws with gains searched for the env's return.

The paper set its gains for 200-250 s runs without torque limits; under the env's
limits (1.0 / 0.5 N m) and 20 s episodes they are slow (PD+) or saturate
(inverse dynamics). :func:`tune` searches the gains of one control law (and the
IFC's Omega) with Optuna's TPE sampler for the mean return over the *tuning
seeds* :data:`TUNE_SEEDS`, disjoint from the benchmark's evaluation seeds
(``owmr compare`` uses 0..K-1) and from :data:`VALIDATION_SEEDS`. The result is
frozen in ``baselines/tuned.json`` together with the command, budget and scores
that made it; :func:`tuned_controller` builds the controller from it.

Three gain sets are searched (:data:`owmr_gym.controllers.SEARCHED_GAIN_SETS`): ``tuned``
on each task's latest ideal env (``results[TASK]`` in the file), ``field`` on its
field-conditions env (``owmr tune --field``; ``results[TASK-field]``), so a field-task
comparison can hold the references to gains made for the field, and ``fieldcap``
(``owmr tune --field --cap``; ``results[TASK-fieldcap]``): the field search with one more
parameter, a constant output cap k x the env's torque limit on every motor, k in
:data:`CAP_RANGE` (the controller clips its torque there, ``Controller.torque_cap``), its
first trials the ``field`` gains at each k of :data:`CAP_STARTS` (so it can only improve
on them on the tuning seeds). The records store the cap both as k
(``params["cap_fraction"]``) and in N m (``torque_cap``, (2n,)).

A trial is scored through the env itself: the native vector env in residual mode
with a zero residual, so the torque is exactly the controller's, clipped to the
torque limit as in torque mode, and the reward is the env's. An episode that
leaves the safe set (``terminated``) would otherwise score *better* the earlier it
fails (fewer penalised steps), so each such episode adds :data:`FAILURE_PENALTY`.

Search spaces (log-uniform, x and y tied as the paper does): PD+ (eq. 13) Kp, Kd
(translation, rotation) and a scalar G; inverse dynamics (eq. 17) Kp, Kd, Ki
(translation, rotation); the IFC (eq. 19) the translational entries of Omega
(its moment entries act on nothing, see ``docs/reproduction.md``), jointly with
the motion gains, the best motion-only gains being the first trial; a capped set also k
(uniform in :data:`CAP_RANGE`, one k for every motor).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from owmr_gym.controllers import CAPPED_GAIN_SETS, SEARCHED_GAIN_SETS
from owmr_gym.tasks import TASK_NAMES, TASKS, check_task

from .gains import IFCGains, InverseDynamicsGains, PDPlusGains
from .inverse_dynamics import InverseDynamics
from .pdplus import PDPlus

__all__ = [
    "BASES",
    "CAP_RANGE",
    "CAP_STARTS",
    "FAILURE_PENALTY",
    "results_key",
    "TUNE_SEEDS",
    "TUNED_FILE",
    "VALIDATION_SEEDS",
    "score",
    "torque_limit_of",
    "tune",
    "tuned_controller",
    "tuned_gains",
    "tuned_setting",
    "tuned_torque_cap",
]

#: episode seeds the search optimises on (32 episodes)
TUNE_SEEDS = tuple(range(10_000, 10_032))
#: held-out seeds to check a tuned controller on (never searched on)
VALIDATION_SEEDS = tuple(range(20_000, 20_016))
#: added to an episode's return when it ends by leaving the safe set
FAILURE_PENALTY = -1000.0
TUNED_FILE = Path(__file__).resolve().parent / "tuned.json"
#: the searched fraction k of the torque limit a capped gain set clips at (uniform)
CAP_RANGE = (0.3, 1.0)
#: the k a capped search first tries its base gain set's gains at (1.0: the base itself)
CAP_STARTS = (1.0, 0.9, 0.8, 0.7, 0.6, 0.5)
#: the control laws that can be tuned: name -> (controller class, gains class)
BASES: dict[str, tuple[type, type]] = {
    "pdplus": (PDPlus, PDPlusGains),
    "invdyn": (InverseDynamics, InverseDynamicsGains),
}


def _check(task: str, base: str) -> None:
    check_task(task)
    if base not in BASES:
        raise ValueError(f"unknown control law {base!r}; allowed: {', '.join(BASES)}")


def results_key(task: str, gain_set: str = "tuned") -> str:
    """The key of ``tuned.json``'s ``results`` that holds ``gain_set`` of ``task``."""
    check_task(task)
    if gain_set not in SEARCHED_GAIN_SETS:
        raise ValueError(
            f"unknown searched gain set {gain_set!r}; allowed: {', '.join(SEARCHED_GAIN_SETS)}"
        )
    return task if gain_set == "tuned" else f"{task}-{gain_set}"


def env_id_of(task: str, gain_set: str = "tuned") -> str:
    """The env ``gain_set`` of ``task`` is searched on (the latest ideal or the field env)."""
    results_key(task, gain_set)
    return TASKS[task].env_id if gain_set == "tuned" else TASKS[task].field_env_id


def _flags(gain_set: str) -> str:
    """The ``owmr tune`` flags that search ``gain_set``."""
    capped = gain_set in CAPPED_GAIN_SETS
    base = CAPPED_GAIN_SETS[gain_set] if capped else gain_set
    return (" --field" if base == "field" else "") + (" --cap" if capped else "")


def torque_limit_of(env_id: str, env_kwargs: dict[str, Any] | None = None) -> np.ndarray:
    """The torque limit (2n,) [N m] of ``env_id`` made with ``env_kwargs`` (what a cap
    fraction k multiplies)."""
    import gymnasium as gym

    import owmr_gym  # noqa: F401  (registers the ids)

    env = gym.make(env_id, **(env_kwargs or {}))
    try:
        return np.array(env.unwrapped.cfg.torque_limit, dtype=float)
    finally:
        env.close()


def score(
    task: str,
    base: str,
    gains: PDPlusGains | InverseDynamicsGains,
    ifc: IFCGains | None,
    seeds: tuple[int, ...] = TUNE_SEEDS,
    env_id: str | None = None,
    env_kwargs: dict[str, Any] | None = None,
    torque_cap: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Per-episode ``return`` (E,) and ``failed`` (E,) bool of one controller on ``seeds``.

    One native vector env with a row per seed, residual mode, zero residual: the
    env's own reward, torque limits and safe set. The return is the sum of rewards
    up to each row's first ``terminated`` or ``truncated`` step (no penalty added here).
    ``torque_cap``: the controller's output cap (2n,) [N m] (``Controller.torque_cap``), or
    None.
    """
    import gymnasium as gym

    import owmr_gym  # noqa: F401  (registers the ids)

    _check(task, base)
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("seeds must not be empty")
    kw = dict(env_kwargs or {})
    kw.update(
        action_mode="residual",
        controller=base,
        controller_kwargs={"gains": gains, "torque_cap": torque_cap},
        ifc=ifc if ifc is not None else False,
    )
    env = gym.make_vec(
        env_id or TASKS[task].env_id,
        num_envs=len(seeds),
        vectorization_mode="vector_entry_point",
        **kw,
    )
    try:
        env.reset(seed=list(seeds))
        E = len(seeds)
        ret = np.zeros(E)
        live = np.ones(E, dtype=bool)
        failed = np.zeros(E, dtype=bool)
        zero = np.zeros((E, *env.single_action_space.shape))
        while live.any():
            _, r, term, trunc, _ = env.step(zero)
            ret += np.where(live, r, 0.0)
            failed |= live & term
            live &= ~(term | trunc)
    finally:
        env.close()
    return {"return": ret, "failed": failed}


def _objective(res: dict[str, np.ndarray]) -> float:
    return float(np.mean(res["return"] + FAILURE_PENALTY * res["failed"]))


def _suggest(
    trial: Any, base: str, with_ifc: bool, cap: bool = False
) -> tuple[Any, IFCGains | None]:
    f = trial.suggest_float
    if base == "pdplus":
        kp, kpt = f("Kp_xy", 0.1, 500.0, log=True), f("Kp_theta", 0.05, 200.0, log=True)
        kd, kdt = f("Kd_xy", 0.05, 300.0, log=True), f("Kd_theta", 0.02, 100.0, log=True)
        g = PDPlusGains(Kp=(kp, kp, kpt), Kd=(kd, kd, kdt), G=f("G", 0.005, 5.0, log=True))
    else:
        kp, kpt = f("Kp_xy", 0.1, 200.0, log=True), f("Kp_theta", 0.1, 200.0, log=True)
        kd, kdt = f("Kd_xy", 0.05, 60.0, log=True), f("Kd_theta", 0.05, 60.0, log=True)
        ki, kit = f("Ki_xy", 1e-3, 50.0, log=True), f("Ki_theta", 1e-3, 50.0, log=True)
        g = InverseDynamicsGains(Kp=(kp, kp, kpt), Kd=(kd, kd, kdt), Ki=(ki, ki, kit))
    ifc = None
    if with_ifc:
        om = f("Omega_xy", 0.01, 100.0, log=True)
        m = 2.0 if base == "pdplus" else 10.0  # the paper's moment entry (acts on nothing)
        ifc = IFCGains(Omega=(om, om, m) * 3)
    if cap:  # suggested last: the gains' parameters keep their places in the sampler
        f("cap_fraction", *CAP_RANGE)
    return g, ifc


def _paper_params(task: str, base: str, with_ifc: bool) -> dict[str, float]:
    """The paper's gains in the search's coordinates (the first trial)."""
    if base == "pdplus":
        g = PDPlusGains()
        p = {"Kp_xy": g.Kp[0], "Kp_theta": g.Kp[2], "Kd_xy": g.Kd[0], "Kd_theta": g.Kd[2]}
        p["G"] = g.G if isinstance(g.G, float) else g.G[0]
    else:
        g = InverseDynamicsGains()
        p = {
            "Kp_xy": g.Kp[0], "Kp_theta": g.Kp[2], "Kd_xy": g.Kd[0], "Kd_theta": g.Kd[2],
            "Ki_xy": g.Ki[0], "Ki_theta": g.Ki[2],
        }  # fmt: skip
    if with_ifc:
        om = IFCGains.regulation() if task == "regulation" else IFCGains.tracking()
        p["Omega_xy"] = om.Omega[0]
    return p


def tune(
    task: str,
    base: str,
    with_ifc: bool = False,
    trials: int = 100,
    seed: int = 0,
    start: dict[str, float] | Sequence[dict[str, float]] | None = None,
    seeds: tuple[int, ...] = TUNE_SEEDS,
    progress: bool = False,
    env_id: str | None = None,
    cap: bool = False,
) -> dict[str, Any]:
    """Search the gains of ``base`` (``"pdplus"`` / ``"invdyn"``, with the IFC if
    ``with_ifc``) on ``task`` for the mean return over ``seeds`` on ``env_id`` (default:
    the task's latest ideal env); with ``cap``, also the fraction k of the env's torque
    limit the controller caps its output at (``params["cap_fraction"]``, in
    :data:`CAP_RANGE`).

    The first trials are the paper's gains (uncapped, k = 1) and ``start``, one or a list
    of parameter dicts (e.g. the best motion-only gains for an IFC search); with ``cap`` a
    start without a ``cap_fraction`` is tried at each k of :data:`CAP_STARTS`. Returns a
    record with the best parameters, the gains as dataclass dicts, the tuning and
    validation scores and the paper's scores; with ``cap`` also the cap (``cap_fraction``,
    ``torque_limit`` and ``torque_cap`` (2n,) [N m]) and the first start's scores at k = 1
    (``start_*``: the gain set a capped search extends).
    """
    import optuna

    _check(task, base)
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise ValueError(f"trials must be a positive integer, got {trials!r}")
    eid = env_id or TASKS[task].env_id
    starts = [start] if isinstance(start, dict) else list(start or [])
    if cap and not starts:
        raise ValueError("a capped search needs the gains it extends as its start")
    lim = torque_limit_of(eid) if cap else None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=seed, multivariate=True)
    study = optuna.create_study(direction="maximize", sampler=sampler)
    paper = _paper_params(task, base, with_ifc)
    keys = set(paper) | ({"cap_fraction"} if cap else set())
    first = [{**paper, "cap_fraction": 1.0} if cap else paper]
    for st in starts:
        p = {**paper, **{k: v for k, v in st.items() if k in keys}}
        ks = CAP_STARTS if cap and "cap_fraction" not in p else (None,)
        first += [p if k is None else {**p, "cap_fraction": k} for k in ks]
    for p in first:
        study.enqueue_trial(p)
    t0 = time.perf_counter()

    def build(params: dict[str, Any]) -> tuple[Any, IFCGains | None, np.ndarray | None]:
        g, ifc = _suggest(optuna.trial.FixedTrial(params), base, with_ifc, cap)
        return g, ifc, None if lim is None else params["cap_fraction"] * lim

    def objective(trial: Any) -> float:
        g, ifc = _suggest(trial, base, with_ifc, cap)
        tc = None if lim is None else trial.params["cap_fraction"] * lim
        val = _objective(score(task, base, g, ifc, seeds, env_id=eid, torque_cap=tc))
        if progress and (trial.number + 1) % 10 == 0:
            print(f"  {task} {base}{'+ifc' if with_ifc else ''}: trial {trial.number + 1}/"
                  f"{trials}, best {study.best_value if study.best_trials else val:.2f}",
                  flush=True)  # fmt: skip
        return val

    study.optimize(objective, n_trials=trials)
    best = study.best_trial
    g, ifc, tc = build(best.params)
    val = score(task, base, g, ifc, VALIDATION_SEEDS, env_id=eid, torque_cap=tc)
    val0 = score(task, base, *build(first[0])[:2], VALIDATION_SEEDS, env_id=eid)
    rec = {
        "task": task,
        "env_id": eid,
        "base": base,
        "ifc": bool(with_ifc),
        "params": best.params,
        "gains": asdict(g),
        "ifc_gains": None if ifc is None else asdict(ifc),
        "tune_objective": best.value,
        "paper_tune_objective": study.trials[0].value,
        "validation_return": float(np.mean(val["return"])),
        "validation_failures": int(val["failed"].sum()),
        "paper_validation_return": float(np.mean(val0["return"])),
        "paper_validation_failures": int(val0["failed"].sum()),
        "trials": trials,
        "sampler": f"optuna {optuna.__version__} TPESampler(seed={seed}, multivariate=True)",
        "tune_seeds": [seeds[0], seeds[-1]],
        "validation_seeds": [VALIDATION_SEEDS[0], VALIDATION_SEEDS[-1]],
        "seconds": round(time.perf_counter() - t0, 1),
    }
    if cap:
        k = best.params["cap_fraction"]
        rec.update(cap_fraction=k, torque_limit=lim.tolist(), torque_cap=(k * lim).tolist())
        if len(study.trials) > 1:  # the first start (the extended gain set) at k = 1
            sv = score(task, base, *build(first[1])[:2], VALIDATION_SEEDS, env_id=eid)
            rec.update(
                start_params=first[1],
                start_tune_objective=study.trials[1].value,
                start_validation_return=float(np.mean(sv["return"])),
                start_validation_failures=int(sv["failed"].sum()),
            )
    return rec


def _key(base: str, with_ifc: bool) -> str:
    return base + ("+ifc" if with_ifc else "")


def tuned_setting(
    task: str,
    base: str,
    with_ifc: bool = False,
    path: Path | None = None,
    gain_set: str = "tuned",
):
    """(gains, IFCGains or None, output cap (2n,) [N m] or None) frozen in ``tuned.json``
    (or ``path``) for ``task``, the law and ``gain_set``; the cap only for a capped gain
    set (:data:`owmr_gym.controllers.CAPPED_GAIN_SETS`)."""
    _check(task, base)
    key = results_key(task, gain_set)
    path = Path(path) if path is not None else TUNED_FILE
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"no tuned gains file at {path} (run `owmr tune`)") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"tuned gains file {path} is not valid JSON: {exc}") from None
    try:
        rec = data["results"][key][_key(base, with_ifc)]
        g = BASES[base][1](**rec["gains"])
        ifc = None if rec["ifc_gains"] is None else IFCGains(**rec["ifc_gains"])
        cap = None
        if gain_set in CAPPED_GAIN_SETS:
            cap = np.array(rec["torque_cap"], dtype=float)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(
            f"tuned gains file {path} has no valid entry for {key} / {_key(base, with_ifc)}"
            f" ({exc!r}); rerun `owmr tune --task {task}{_flags(gain_set)}`"
        ) from None
    return g, ifc, cap


def tuned_gains(
    task: str,
    base: str,
    with_ifc: bool = False,
    path: Path | None = None,
    gain_set: str = "tuned",
):
    """(gains, IFCGains or None) frozen in ``tuned.json`` for ``task``, the control law and
    ``gain_set`` (``"tuned"``: searched on the ideal env; ``"field"``: on the field env;
    ``"fieldcap"``: on the field env with a cap, :func:`tuned_torque_cap`)."""
    return tuned_setting(task, base, with_ifc, path, gain_set)[:2]


def tuned_torque_cap(
    task: str,
    base: str,
    with_ifc: bool = False,
    path: Path | None = None,
    gain_set: str = "tuned",
) -> np.ndarray | None:
    """The output cap (2n,) [N m] frozen with ``gain_set``'s gains (a capped gain set,
    :data:`owmr_gym.controllers.CAPPED_GAIN_SETS`), or None (an uncapped one)."""
    return tuned_setting(task, base, with_ifc, path, gain_set)[2]


def tuned_controller(
    task: str, base: str, with_ifc: bool = False, gain_set: str = "tuned", **kwargs: Any
):
    """The controller of ``base`` with its tuned gains and, for a capped gain set, its cap
    (kwargs: params, dt, force_source, ...)."""
    g, ifc, cap = tuned_setting(task, base, with_ifc, None, gain_set)
    return BASES[base][0](gains=g, ifc=ifc, torque_cap=cap, **kwargs)


def _starts(data: dict, task: str, base: str, gain_set: str) -> tuple[Any, Any]:
    """The starts of the motion-only and the IFC search of ``base`` for ``gain_set`` from
    the file's other entries (the IFC search also starts from the best motion-only gains,
    added by :func:`run`). ``tuned``: none; ``field``: the ideal ``tuned`` gains (when the
    file has them); a capped set: the gains of the set it extends (required)."""
    if gain_set == "tuned":
        return None, None
    if gain_set not in CAPPED_GAIN_SETS:
        return data["results"].get(task, {}).get(_key(base, False), {}).get("params"), None
    src = CAPPED_GAIN_SETS[gain_set]
    have = data["results"].get(results_key(task, src), {})
    try:
        return have[_key(base, False)]["params"], have[_key(base, True)]["params"]
    except (KeyError, TypeError):
        raise ValueError(
            f"the @{gain_set} search starts from the @{src} gains of {_key(base, False)} and "
            f"{_key(base, True)}, which the file lacks: run `owmr tune --task {task}"
            f"{_flags(src)}` first"
        ) from None


def run(
    tasks: list[str],
    trials: int,
    seed: int,
    out: Path,
    command: str,
    gain_set: str = "tuned",
) -> dict[str, Any]:
    """Tune every control law with and without IFC on ``tasks`` for ``gain_set`` (its env:
    :func:`env_id_of`); write ``out`` (JSON; other gain sets' entries kept). Each record
    carries the command that made it. A ``field`` search also tries the ``tuned`` gains
    of the file (when it has them) as its second trial, so it can only improve on them on
    its tuning seeds; a capped search (``fieldcap``) tries the gains of the set it extends
    at each k of :data:`CAP_STARTS` first (:func:`tune` with ``cap``), so the same holds."""
    for task in tasks:
        results_key(task, gain_set)  # a bad task or gain set fails before any work
    out = Path(out)
    data: dict[str, Any] = {"results": {}}
    if out.exists():
        try:
            data = json.loads(out.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{out} exists but is not valid JSON ({exc}); remove it") from None
    cap = gain_set in CAPPED_GAIN_SETS
    starts = {(t, b): _starts(data, t, b, gain_set) for t in tasks for b in BASES}  # checked
    for task in tasks:
        res = data["results"].setdefault(results_key(task, gain_set), {})
        eid = env_id_of(task, gain_set)
        for base in BASES:
            prior, prior_ifc = starts[task, base]
            best = tune(task, base, False, trials, seed, prior, progress=True, env_id=eid,
                        cap=cap)  # fmt: skip
            res[_key(base, False)] = {**best, "command": command}
            # the IFC search starts from the best motion-only gains (with the prior's Omega)
            start = best["params"]
            if prior_ifc is not None:
                start = [prior_ifc, {**start, "Omega_xy": prior_ifc["Omega_xy"]}]
            ifc = tune(task, base, True, trials, seed, start, progress=True, env_id=eid, cap=cap)
            res[_key(base, True)] = {**ifc, "command": command}
            if gain_set == "tuned":
                data["command"] = command
            out.write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")  # after each law
    return data


def _run(args: argparse.Namespace) -> int:
    tasks = list(TASK_NAMES) if args.task == "both" else [args.task]
    gain_set = "field" if args.field else "tuned"
    if args.cap:  # the capped set that extends it
        gain_set = {v: k for k, v in CAPPED_GAIN_SETS.items()}.get(gain_set)
    if gain_set is None:
        raise ValueError("--cap searches a cap on the field gains: give it with --field")
    command = f"owmr tune --task {args.task} --trials {args.trials} --seed {args.seed}"
    command += _flags(gain_set)
    data = run(tasks, args.trials, args.seed, Path(args.out), command, gain_set)
    for task in tasks:
        for key, r in data["results"][results_key(task, gain_set)].items():
            line = (
                f"{task:10s} {key:12s} validation return {r['validation_return']:9.2f} "
                f"(paper gains {r['paper_validation_return']:9.2f}), failures "
                f"{r['validation_failures']}/{len(VALIDATION_SEEDS)}"
            )
            if "start_validation_return" in r:  # a capped search: its cap and its start
                line += (
                    f"; k = {r['cap_fraction']:.3f} (@{CAPPED_GAIN_SETS[gain_set]} gains "
                    f"uncapped {r['start_validation_return']:9.2f})"
                )
            print(line)
    return 0


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "tune",
        help="tune the reference controllers' gains for the env's return (Optuna TPE)",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--task", choices=(*TASK_NAMES, "both"), default="both")
    p.add_argument("--trials", type=int, default=100, help="TPE trials per control law")
    p.add_argument("--seed", type=int, default=0, help="sampler seed")
    p.add_argument("--out", default=str(TUNED_FILE), help="JSON file to write")
    p.add_argument(
        "--field",
        action="store_true",
        help="search on each task's field-conditions env (the '@field' gain set)",
    )
    p.add_argument(
        "--cap",
        action="store_true",
        help="with --field: also search a constant output torque cap k x the torque limit, "
        f"k in [{CAP_RANGE[0]}, {CAP_RANGE[1]}], from the '@field' gains (the '@fieldcap' set)",
    )
    p.set_defaults(func=_run)


if __name__ == "__main__":  # pragma: no cover
    import sys

    parser = argparse.ArgumentParser(prog="baselines.tuning")
    add_parser(parser.add_subparsers(dest="command", required=True))
    a = parser.parse_args(["tune", *sys.argv[1:]])
    sys.exit(_run(a) or 0)
