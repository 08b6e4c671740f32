"""VecNormalize statistics in a file that cannot run code (JSON), and the legacy pickles.

stable-baselines3 saves ``VecNormalize`` with :mod:`pickle`; unpickling a file runs
whatever code it names. ``owmr train`` therefore writes the statistics as JSON
(``vecnormalize.json``: the running mean, variance and count of the observations
and of the discounted return, the clip bounds, epsilon, gamma and the two
normalisation flags) and reads them back into a :class:`NormStats`, whose
:meth:`NormStats.normalize_obs` is SB3's ``VecNormalize.normalize_obs`` (same
arithmetic, same float32 result; tested bit for bit). Floats are written with
Python's shortest round-trip repr, so a save/load cycle is exact.

Old runs hold ``vecnormalize.pkl`` (and ``rl_model_vecnormalize_N_steps.pkl``):
:func:`load_stats` reads them only with ``allow_pickle=True`` (``--allow-pickle`` on
the command line), for files from a trusted source, and otherwise raises a
``ValueError`` saying so. ``python -m agents.vecnorm [--allow-pickle] PATH...`` converts
every such pickle under PATH (files or run directories) to JSON beside it.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "STATS_FILE",
    "LEGACY_STATS_FILE",
    "FORMAT",
    "NormStats",
    "load_stats",
    "save_stats",
    "convert",
]

STATS_FILE = "vecnormalize.json"
LEGACY_STATS_FILE = "vecnormalize.pkl"
FORMAT = "owmr-vecnormalize/1"
PICKLE_HINT = (
    "it is a pickle, which can run code when loaded: pass --allow-pickle "
    "(allow_pickle=True) only for a file from a source you trust, or convert it once "
    "with `python -m agents.vecnorm --allow-pickle PATH`"
)


@dataclass(frozen=True, eq=False)
class RMS:
    """Running mean / variance / count of a stream (SB3's ``RunningMeanStd`` fields).

    mean, var: (D,) for observations, () for the return; count: number of samples
    (plus SB3's 1e-4 start value).
    """

    mean: np.ndarray
    var: np.ndarray
    count: float


@dataclass(frozen=True, eq=False)
class NormStats:
    """Frozen VecNormalize statistics and settings (never updated, no reward scaling).

    obs_rms: observation statistics, mean/var of shape (D,); ret_rms: of the
    discounted return, shape (); clip_obs, clip_reward: clip bounds of the
    normalised observation / reward; epsilon: added to var; gamma: the return's
    discount; norm_obs, norm_reward: the flags the statistics were trained with.
    ``training`` is always False: evaluation never updates them.
    """

    obs_rms: RMS
    ret_rms: RMS
    clip_obs: float
    clip_reward: float
    epsilon: float
    gamma: float
    norm_obs: bool
    norm_reward: bool
    training: bool = False

    def normalize_obs(self, obs: np.ndarray) -> np.ndarray:
        """SB3's ``VecNormalize.normalize_obs``: clip((obs - mean) / sqrt(var + eps)), float32."""
        if not self.norm_obs:
            return np.array(obs, copy=True)
        m, v = self.obs_rms.mean, self.obs_rms.var
        return np.clip((obs - m) / np.sqrt(v + self.epsilon), -self.clip_obs, self.clip_obs).astype(
            np.float32
        )

    @classmethod
    def from_vecnormalize(cls, vn: Any) -> NormStats:
        """The statistics of an SB3 ``VecNormalize`` (Box observations only)."""
        if isinstance(vn.obs_rms, dict):
            raise ValueError("VecNormalize with dict observations is not supported")
        return cls(
            RMS(
                np.array(vn.obs_rms.mean, float), np.array(vn.obs_rms.var, float), vn.obs_rms.count
            ),
            RMS(
                np.array(vn.ret_rms.mean, float), np.array(vn.ret_rms.var, float), vn.ret_rms.count
            ),
            float(vn.clip_obs),
            float(vn.clip_reward),
            float(vn.epsilon),
            float(vn.gamma),
            bool(vn.norm_obs),
            bool(vn.norm_reward),
        )

    def apply_to(self, vn: Any) -> None:
        """Copy these statistics and settings into an SB3 ``VecNormalize`` (to resume training)."""
        if np.shape(vn.obs_rms.mean) != self.obs_rms.mean.shape:
            raise ValueError(
                f"statistics of shape {self.obs_rms.mean.shape} do not fit observations of "
                f"shape {np.shape(vn.obs_rms.mean)}"
            )
        for dst, src in ((vn.obs_rms, self.obs_rms), (vn.ret_rms, self.ret_rms)):
            dst.mean, dst.var, dst.count = src.mean.copy(), src.var.copy(), float(src.count)
        vn.clip_obs, vn.clip_reward = self.clip_obs, self.clip_reward
        vn.epsilon, vn.gamma = self.epsilon, self.gamma
        vn.norm_obs, vn.norm_reward = self.norm_obs, self.norm_reward

    def to_json(self) -> dict[str, Any]:
        def rms(r: RMS) -> dict[str, Any]:
            return {"mean": r.mean.tolist(), "var": r.var.tolist(), "count": float(r.count)}

        return {
            "format": FORMAT,
            "obs_rms": rms(self.obs_rms),
            "ret_rms": rms(self.ret_rms),
            "clip_obs": self.clip_obs,
            "clip_reward": self.clip_reward,
            "epsilon": self.epsilon,
            "gamma": self.gamma,
            "norm_obs": self.norm_obs,
            "norm_reward": self.norm_reward,
        }

    @classmethod
    def from_json(cls, d: Any, where: str = "statistics") -> NormStats:
        """Parse and check :meth:`to_json`'s dict; ``ValueError`` naming ``where`` and the field."""

        def bad(msg: str) -> ValueError:
            return ValueError(f"corrupt VecNormalize statistics {where}: {msg}")

        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise bad(f"not a {FORMAT!r} JSON object")

        def num(key: str, positive: bool = False) -> float:
            v = d.get(key)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise bad(f"{key} must be a finite number, got {v!r}")
            if positive and v <= 0:
                raise bad(f"{key} must be > 0, got {v!r}")
            return float(v)

        def flag(key: str) -> bool:
            if not isinstance(d.get(key), bool):
                raise bad(f"{key} must be true or false, got {d.get(key)!r}")
            return d[key]

        def rms(key: str, ndim: int) -> RMS:
            r = d.get(key)
            if not isinstance(r, dict):
                raise bad(f"{key} missing")
            try:
                mean = np.array(r.get("mean"), dtype=float)
                var = np.array(r.get("var"), dtype=float)
            except (TypeError, ValueError):
                raise bad(f"{key}.mean / {key}.var must be numbers") from None
            if mean.ndim != ndim or mean.shape != var.shape:
                raise bad(
                    f"{key}.mean {mean.shape} and {key}.var {var.shape} must be {ndim}-d alike"
                )
            if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(var)) and np.all(var >= 0)):
                raise bad(f"{key} must be finite with var >= 0")
            c = r.get("count")
            if isinstance(c, bool) or not isinstance(c, int | float) or not c > 0:
                raise bad(f"{key}.count must be a number > 0, got {c!r}")
            return RMS(mean, var, float(c))

        return cls(
            rms("obs_rms", 1),
            rms("ret_rms", 0),
            num("clip_obs", True),
            num("clip_reward", True),
            num("epsilon", True),
            num("gamma"),
            flag("norm_obs"),
            flag("norm_reward"),
        )


def save_stats(stats: NormStats | Any, path: str | Path) -> Path:
    """Write ``stats`` (a :class:`NormStats` or an SB3 ``VecNormalize``) as JSON to ``path``."""
    if not isinstance(stats, NormStats):
        stats = NormStats.from_vecnormalize(stats)
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(stats.to_json(), indent=1) + "\n")
    tmp.replace(path)  # never a half-written file, even when interrupted
    return path


def load_stats(path: str | Path, allow_pickle: bool = False) -> NormStats:
    """Statistics from a ``.json`` file (or, with ``allow_pickle``, a legacy SB3 ``.pkl``).

    Raises ``FileNotFoundError`` for a missing file and ``ValueError`` for a corrupt
    one, or for a pickle without ``allow_pickle``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such VecNormalize file: {path}")
    if path.suffix == ".json":
        try:
            d = json.loads(path.read_text())
        except (ValueError, UnicodeDecodeError) as exc:
            raise ValueError(f"corrupt VecNormalize statistics {path}: {exc}") from None
        return NormStats.from_json(d, str(path))
    if not allow_pickle:
        raise ValueError(f"refusing to load VecNormalize statistics {path}: {PICKLE_HINT}")
    import pickle

    from stable_baselines3.common.vec_env import VecNormalize

    try:
        with open(path, "rb") as fh:
            vn = pickle.load(fh)
    except Exception as exc:
        raise ValueError(f"cannot load VecNormalize statistics {path}: {exc}") from exc
    if not isinstance(vn, VecNormalize):
        raise ValueError(f"{path} does not hold VecNormalize statistics")
    return NormStats.from_vecnormalize(vn)


def json_name(pkl: Path) -> Path:
    """Where the JSON twin of a legacy statistics pickle goes (same name, ``.json``)."""
    return pkl.with_suffix(".json")


def convert(
    paths: list[str | Path], allow_pickle: bool = False, remove: bool = False
) -> list[Path]:
    """Convert every ``vecnormalize*.pkl`` in ``paths`` (files or directories, recursively).

    Returns the JSON files written; ``remove`` deletes each pickle after its JSON
    twin has been written and read back equal.
    """
    files: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            files += sorted(p.rglob("*vecnormalize*.pkl"))
        elif p.is_file():
            files.append(p)
        else:
            raise FileNotFoundError(f"no such file or directory: {p}")
    out = []
    for f in files:
        stats = load_stats(f, allow_pickle=allow_pickle)
        dst = save_stats(stats, json_name(f))
        back = load_stats(dst)
        if back.to_json() != stats.to_json():
            raise ValueError(f"{dst} does not read back equal to {f}")
        if remove:
            f.unlink()
        out.append(dst)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m agents.vecnorm",
        description="Convert VecNormalize pickles (vecnormalize*.pkl) to JSON beside them. "
        "Unpickling runs code: use --allow-pickle only on files from a trusted source.",
    )
    ap.add_argument("paths", nargs="+", help="files or run directories")
    ap.add_argument("--allow-pickle", action="store_true", help="required: the inputs are pickles")
    ap.add_argument("--remove", action="store_true", help="delete each pickle once converted")
    a = ap.parse_args(argv)
    try:
        for f in convert(a.paths, a.allow_pickle, a.remove):
            print(f)
    except (ValueError, FileNotFoundError) as exc:
        print(f"python -m agents.vecnorm: error: {exc}")
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
