"""The run directory of ``owmr train``: file names, checkpoints, and output-directory checks.

Layout (every file the project writes itself is JSON, NPZ or a stable-baselines3 zip)::

    RUN/config.json            the run's configuration, written at the START of the run
                               (status "running"), updated when it stops ("interrupted",
                               "finished"; num_timesteps, wall time, resumes)
    RUN/model.zip              final model
    RUN/vecnormalize.json      its VecNormalize statistics (agents.vecnorm)
    RUN/best/{model.zip, vecnormalize.json, config.json}
                               the best model of the periodic evaluation, its own
                               statistics and config (selected_at_timestep)
    RUN/checkpoints/rl_model_N_steps.zip              checkpoint after N env steps
    RUN/checkpoints/rl_model_vecnormalize_N_steps.json    its own statistics
    RUN/checkpoints/rl_model_config_N_steps.json          its own config (num_timesteps N)
    RUN/checkpoints/rl_model_replay_buffer_N_steps.npz    SAC only, latest checkpoint only
    RUN/evaluations.npz        the periodic evaluation results (EvalCallback)
    RUN/tb/                    TensorBoard logs

A model is always scored with the statistics and config saved with it
(:func:`model_files`); a checkpoint never borrows the run's final statistics.
"""

from __future__ import annotations

import re
import shutil
from dataclasses import dataclass
from pathlib import Path

from owmr_gym.checks import check_writable

from .vecnorm import LEGACY_STATS_FILE, STATS_FILE

__all__ = [
    "MODEL_FILE",
    "STATS_FILE",
    "CONFIG_FILE",
    "EVAL_FILE",
    "BEST_DIR",
    "CHECKPOINT_DIR",
    "Checkpoint",
    "checkpoint",
    "checkpoints",
    "model_files",
    "check_writable",  # from owmr_gym.checks (re-exported)
    "check_out",
    "prepare_out",
]

MODEL_FILE = "model.zip"
CONFIG_FILE = "config.json"
EVAL_FILE = "evaluations.npz"
BEST_DIR = "best"
CHECKPOINT_DIR = "checkpoints"
TB_DIR = "tb"
#: what ``--overwrite`` removes from an existing run (nothing else in the directory)
RUN_ENTRIES = (
    MODEL_FILE,
    STATS_FILE,
    LEGACY_STATS_FILE,
    CONFIG_FILE,
    EVAL_FILE,
    BEST_DIR,
    CHECKPOINT_DIR,
    TB_DIR,
)
_CKPT = re.compile(r"rl_model_(\d+)_steps\.zip")


@dataclass(frozen=True)
class Checkpoint:
    """The files of checkpoint ``steps`` of a run (they need not exist)."""

    steps: int
    model: Path
    stats: Path
    config: Path
    replay: Path

    @property
    def legacy_stats(self) -> Path:
        """SB3's CheckpointCallback statistics pickle (runs of earlier versions)."""
        return self.stats.with_suffix(".pkl")


def checkpoint(run: str | Path, steps: int) -> Checkpoint:
    d = Path(run) / CHECKPOINT_DIR
    return Checkpoint(
        int(steps),
        d / f"rl_model_{steps}_steps.zip",
        d / f"rl_model_vecnormalize_{steps}_steps.json",
        d / f"rl_model_config_{steps}_steps.json",
        d / f"rl_model_replay_buffer_{steps}_steps.npz",
    )


def checkpoints(run: str | Path) -> list[Checkpoint]:
    """The run's checkpoints that have a model file, by increasing step count."""
    d = Path(run) / CHECKPOINT_DIR
    steps = sorted(int(m.group(1)) for f in d.glob("*.zip") if (m := _CKPT.fullmatch(f.name)))
    return [checkpoint(run, n) for n in steps]


def model_files(path: Path) -> tuple[Path, Path | None, Path | None]:
    """(model zip, statistics file or None, config file or None) for a model file or directory.

    - ``RUN/checkpoints/rl_model_N_steps.zip``: its own ``rl_model_vecnormalize_N_steps``
      (``.json``, else the legacy ``.pkl``) and ``rl_model_config_N_steps.json``; runs of
      earlier versions have no per-checkpoint config, then the run's ``config.json``
      (the same interface throughout a run). Never the run's final statistics.
    - any other model: ``vecnormalize.json`` (else ``.pkl``) and ``config.json`` beside
      it, or rl_zoo3's ``<run>/<env>/vecnormalize.pkl``.
    """
    if path.is_dir():
        if (path / MODEL_FILE).is_file():
            zips = [path / MODEL_FILE]
        else:
            zips = sorted(path.glob("*.zip"))
        if not zips:
            cks = checkpoints(path)
            if cks:  # a run without its final model: interrupted (or still running)
                raise FileNotFoundError(
                    f"run {path} has no final {MODEL_FILE} (interrupted or still running): "
                    f"score a checkpoint, e.g. the latest {cks[-1].model}, or continue it "
                    f"with: owmr train --resume {path}"
                )
            raise FileNotFoundError(f"no model (.zip) in directory {path}")
        if len(zips) > 1:
            raise ValueError(
                f"directory {path} holds several models ({', '.join(z.name for z in zips)}); "
                "pass the .zip file"
            )
        model = zips[0]
    else:
        if not path.exists():
            raise FileNotFoundError(f"no such model file: {path}")
        model = path
    d = model.parent
    m = _CKPT.fullmatch(model.name)
    if m and d.name == CHECKPOINT_DIR:
        ck = checkpoint(d.parent, int(m.group(1)))
        stats = next((f for f in (ck.stats, ck.legacy_stats) if f.is_file()), None)
        cfg = next((f for f in (ck.config, d.parent / CONFIG_FILE) if f.is_file()), None)
        return model, stats, cfg
    cands = [d / STATS_FILE, d / LEGACY_STATS_FILE]
    cands += sorted(d.glob(f"*/{STATS_FILE}")) + sorted(d.glob(f"*/{LEGACY_STATS_FILE}"))
    stats = next((f for f in cands if f.is_file()), None)
    cfg = d / CONFIG_FILE if (d / CONFIG_FILE).is_file() else None
    return model, stats, cfg


def is_run(path: Path) -> bool:
    """Whether ``path`` holds anything of a training run."""
    return path.is_dir() and any((path / e).exists() for e in RUN_ENTRIES)


def check_out(out: str | Path, *, resume: bool = False, overwrite: bool = False) -> Path:
    """Check the output directory of a run before any work (changes nothing); ``ValueError``.

    A new run needs a missing or empty directory, or ``overwrite``; ``resume`` needs
    an existing run with its ``config.json``. Either way it must be writable.
    """
    out = Path(out)
    if resume and overwrite:
        raise ValueError("--resume and --overwrite exclude each other")
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a directory")
    check_writable(out)
    if resume:
        if not (out / CONFIG_FILE).is_file():
            raise ValueError(f"cannot resume {out}: no {CONFIG_FILE} (not a run of `owmr train`)")
    elif out.is_dir() and any(out.iterdir()) and not overwrite:
        what = "a training run" if is_run(out) else "files"
        raise ValueError(
            f"--out {out} already holds {what}: pass --resume to continue it, "
            "--overwrite to replace it, or choose another directory"
        )
    return out


def prepare_out(out: str | Path, *, resume: bool = False, overwrite: bool = False) -> Path:
    """:func:`check_out`, then for ``overwrite`` remove the previous run's entries
    (:data:`RUN_ENTRIES`, nothing else in the directory)."""
    out = check_out(out, resume=resume, overwrite=overwrite)
    if overwrite and out.is_dir():
        for e in RUN_ENTRIES:
            p = out / e
            if p.is_dir():
                shutil.rmtree(p)
            elif p.exists():
                p.unlink()
    return out
