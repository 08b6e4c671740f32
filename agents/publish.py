"""Copy trained runs into ``agents/pretrained/`` and write its MANIFEST (maintainer tool).

    python -m agents.publish RUN_DIR TASK NAME [--which best|final] [--command "..."]

copies ``model.zip``, its own ``vecnormalize.json`` and ``config.json`` of the run's
best (periodic-evaluation), final or a checkpoint model to
``agents/pretrained/TASK/NAME/`` and regenerates ``agents/pretrained/MANIFEST.md`` and
``MANIFEST.json`` from every published ``config.json`` (command, seed, budget, wall
time, versions) with the SHA-256 of every shipped file (checked when an agent is
loaded, :mod:`agents.manifest`). Runs of earlier versions hold pickled statistics:
convert them first (``python -m agents.vecnorm --allow-pickle RUN``).
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from .manifest import MANIFEST_FILE, sha256
from .policies import CONFIG_FILE, MODEL_FILE, PRETRAINED_DIR, check_task, load_agent
from .runs import BEST_DIR, checkpoints
from .vecnorm import STATS_FILE

__all__ = ["publish", "write_manifest"]


VALIDATION_SEED = 2 * 10**6  #: model selection episodes: disjoint from training, EvalCallback
#: (10**6 + seed) and the benchmark (0..K-1)


def candidates(run: Path) -> list[tuple[str, Path, Path]]:
    """(label, model, its own statistics) for the final, best and checkpoint models of a run."""
    out = []
    for label, d in (("final", run), ("best", run / BEST_DIR)):
        if (d / MODEL_FILE).is_file() and (d / STATS_FILE).is_file():
            out.append((label, d / MODEL_FILE, d / STATS_FILE))
    for ck in checkpoints(run):
        if ck.stats.is_file():
            out.append((f"checkpoint_{ck.steps}", ck.model, ck.stats))
    return out


def _read_config(run: Path) -> dict:
    """The run's config.json, or a ValueError naming the file."""
    f = run / CONFIG_FILE
    try:
        return json.loads(f.read_text())
    except FileNotFoundError:
        raise ValueError(f"{f} does not exist: not a training run of `owmr train`") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{f} is not valid JSON ({exc})") from None


def select(run: str | Path, episodes: int = 10, log=print) -> tuple[str, Path, Path, float]:
    """The candidate with the best mean return on validation seeds 2*10**6 + i."""
    from .evaluate import evaluate

    run = Path(run)
    cfg = _read_config(run)
    best = None
    for label, model, vn in candidates(run):
        pol = load_agent(model, name=label, vecnormalize=vn)  # its own config
        r = evaluate(pol, cfg["task"], episodes, VALIDATION_SEED).summary["return"]
        if log:
            log(f"  {run.name} {label}: validation return {r:.1f}")
        if best is None or r > best[3]:
            best = (label, model, vn, r)
    if best is None:
        raise ValueError(f"{run} has no model with its VecNormalize statistics to select from")
    return best


def publish(
    run: str | Path, task: str, name: str, which: str = "best", command: str | None = None
) -> Path:
    """Copy a model of the run to ``pretrained/TASK/NAME``.

    which: ``select`` (the final, best or checkpoint model with the best mean
    return on the validation seeds), ``best`` or ``final``.
    """
    check_task(task)
    run = Path(run)
    if which not in ("select", "best", "final"):
        raise ValueError(f"which must be 'select', 'best' or 'final', got {which!r}")
    cfg = _read_config(run)
    if cfg.get("task") != task:
        raise ValueError(f"{run} was trained for {cfg.get('task')!r}, not {task!r}")
    val = None
    if which == "select":
        which, model, vn, val = select(run)
    else:
        found = next(((m, v) for lab, m, v in candidates(run) if lab == which), None)
        if found is None:
            raise ValueError(
                f"{run} has no {which!r} model with VecNormalize statistics; available: "
                f"{', '.join(lab for lab, _, _ in candidates(run)) or 'none'}"
            )
        model, vn = found
    dst = PRETRAINED_DIR / task / name
    dst.mkdir(parents=True, exist_ok=True)
    shutil.copy(model, dst / MODEL_FILE)
    shutil.copy(vn, dst / STATS_FILE)
    cfg["published_model"] = which
    cfg["validation_return"] = val
    if command:
        cfg["command"] = command
    (dst / CONFIG_FILE).write_text(json.dumps(cfg, indent=1) + "\n")
    write_manifest()
    return dst


def write_manifest() -> Path:
    """Regenerate MANIFEST.md / MANIFEST.json (with every file's SHA-256) from every
    published config."""
    entries = []
    for cfg_file in sorted(PRETRAINED_DIR.glob(f"*/*/{CONFIG_FILE}")):
        c = json.loads(cfg_file.read_text())
        rel = cfg_file.parent.relative_to(PRETRAINED_DIR).as_posix()
        entries.append(
            {
                "path": rel,
                "files": {
                    f.name: sha256(f) for f in sorted(cfg_file.parent.iterdir()) if f.is_file()
                },
                "env_id": c["env_id"],
                "algo": c["algo"],
                "action_mode": c["env_kwargs"].get("action_mode"),
                "controller": c["env_kwargs"].get("controller"),
                "residual_space": c["env_kwargs"].get("residual_space", "full"),
                "seed": c["seed"],
                "budget_timesteps": c.get("num_timesteps", c["timesteps"]),
                "published_model": c.get("published_model", "final"),
                "validation_return": c.get("validation_return"),
                "wall_time_s": c.get("wall_time_s"),
                "command": c.get("command"),
                "hyperparams_file": c.get("hyperparams_file"),
                "stable_baselines3": c["versions"]["stable_baselines3"],
                "torch": c["versions"]["torch"],
                "gymnasium": c["versions"]["gymnasium"],
                "torch_threads": c.get("torch_threads"),
            }
        )
    MANIFEST_FILE.write_text(json.dumps(entries, indent=1) + "\n")
    lines = [
        "# Pretrained agents",
        "",
        "Each directory holds `model.zip` (stable-baselines3), `vecnormalize.json` (frozen",
        "observation statistics, JSON) and `config.json` (the full training configuration);",
        "`MANIFEST.json` records the SHA-256 of each, checked whenever a shipped agent is",
        "loaded. Each agent records the env it was trained on (`env` below): `owmr evaluate`",
        "scores it there unless `--env-id` says otherwise; `owmr compare` scores every policy",
        "on the task's latest version and labels agents trained elsewhere.",
        "`owmr evaluate --task TASK --policy ppo` loads `TASK/ppo`; any directory here is",
        "also a valid `--policy PATH`. The published model of each run is the one (final,",
        "EvalCallback best, or a checkpoint) with the best mean return over 10 validation",
        "episodes, seeds 2*10**6 + i: disjoint from the benchmark's seeds 0..K-1. The",
        "budget is the run's total number of env steps.",
        "Generated by `python -m agents.publish`.",
        "",
        "| path | env | algo | action mode | seed | budget [steps] | model | validation return | "
        "wall time [s] | SB3 | torch | command |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for e in entries:
        mode = e["action_mode"]
        if mode == "residual":
            base = e["controller"] or (
                "pdplus" if "Regulation" in e["env_id"] else "inverse_dynamics"
            )
            space = e.get("residual_space", "full")
            mode = {"blend": f"blend on {base}", "cap": f"torque cap on {base}"}.get(
                space, f"{'null-space ' if space == 'null' else ''}residual on {base}"
            )
        v = e["validation_return"]
        val = "" if v is None else f"{v:.1f}"
        lines.append(
            f"| {e['path']} | {e['env_id']} | {e['algo']} | {mode} | {e['seed']} "
            f"| {e['budget_timesteps']} | {e['published_model']} | {val} "
            f"| {e['wall_time_s']} | {e['stable_baselines3']} | {e['torch']} "
            f"| `{e['command']}` |"
        )
    md = PRETRAINED_DIR / "MANIFEST.md"
    md.write_text("\n".join(lines) + "\n")
    return md


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m agents.publish", description=__doc__)
    ap.add_argument("run")
    ap.add_argument("task")
    ap.add_argument("name")
    ap.add_argument("--which", default="select", choices=("select", "best", "final"))
    ap.add_argument("--command", default=None)
    a = ap.parse_args()
    print(publish(a.run, a.task, a.name, a.which, a.command))


if __name__ == "__main__":
    main()
