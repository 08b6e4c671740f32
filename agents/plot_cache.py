"""The reference lines' cache of ``owmr plot``: each reference policy scored once.

A reference line (:func:`agents.plot.reference_lines`) is the mean return of a reference
controller over the evaluation episodes the runs' callbacks played. The runs of one
configuration (training seeds of a ``"fixed"`` protocol) replay the same episodes, and
so do the curves of one section (the same env id, physics keywords and validation
seeds): scoring each line again for every run and every curve repeated the same episodes
(the TrackingField-v0 curves spent most of their time there). :func:`cached_returns`
plays each distinct evaluation once:

- in the process, a memo keyed by the hash of the inputs (:func:`inputs`);
- on disk (optional, ``owmr plot`` by default), a small JSON file next to the outputs,
  ``OUT/.owmr-cache/reference_lines.json`` (a directory of its own, so that globs of the
  outputs' ``*.json`` never see it; safe to delete): one entry per hash, holding its
  inputs in clear and the per-episode returns.

The inputs are the policy name, the task, the env id and physics keywords, the episodes
(``"fixed"``: the reset seeds; ``"stream"``: the first seed, the evaluations and the
episodes per evaluation) and the code identity (:func:`code_identity`: a hash of the
source of ``owmr_gym``, ``baselines`` and ``agents``, the tuned gains and the other data
files of ``baselines``, the versions of Python, numpy, scipy, gymnasium and numba, and
the plant backend). Any change of any of them is another key, so an entry is never used
for other inputs; entries of another code identity are dropped when the file is written.
A cached entry is used only if its stored inputs equal the current ones and its returns
are as many finite numbers as the episodes; a corrupt file or entry is not trusted: a
warning names it and the returns are computed again (and the file rewritten).

The returns are stored as JSON numbers (``repr`` of a float: exact), so a line from the
cache equals the freshly computed one bit for bit. The source is hashed once per process
(the code a process runs is the code it imported); the data files at every look-up.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import warnings
from collections.abc import Callable, Sequence
from functools import cache
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = [
    "CACHE_DIR",
    "CACHE_FILE",
    "CACHE_SCHEMA",
    "cache_path",
    "code_identity",
    "inputs",
    "cached_returns",
    "clear_memo",
]

#: the cache's directory inside ``owmr plot``'s output directory, and its file
CACHE_DIR = ".owmr-cache"
CACHE_FILE = "reference_lines.json"
#: version of the file's layout (another version: the file is recomputed, with a warning)
CACHE_SCHEMA = 1

_MEMO: dict[str, list[float]] = {}


def cache_path(out: str | Path) -> Path:
    """The cache file of an output directory ``out``."""
    return Path(out) / CACHE_DIR / CACHE_FILE


def clear_memo() -> None:
    """Forget the in-process memo (the disk cache is untouched)."""
    _MEMO.clear()


def _digest(files: Sequence[tuple[str, Path]]) -> str:
    h = hashlib.sha256()
    for rel, f in files:
        h.update(rel.encode() + b"\0")
        h.update(f.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def _package_dirs() -> dict[str, Path]:
    import agents
    import baselines
    import owmr_gym

    return {
        "owmr_gym": Path(owmr_gym.__file__).resolve().parent,
        "baselines": Path(baselines.__file__).resolve().parent,
        "agents": Path(agents.__file__).resolve().parent,
    }


def _files(pattern: str, recursive: dict[str, bool]) -> list[tuple[str, Path]]:
    out = []
    for name, d in _package_dirs().items():
        if name not in recursive:
            continue
        found = d.rglob(pattern) if recursive[name] else d.glob(pattern)
        out += [(f"{name}/{f.relative_to(d).as_posix()}", f) for f in found if f.is_file()]
    return sorted(out)


@cache
def _source_digest() -> str:
    """sha256 of the Python source of owmr_gym and baselines (all of it) and of agents'
    top-level modules (evaluate, policies, plot, ...; not the pretrained models): once
    per process."""
    return _digest(_files("*.py", {"owmr_gym": True, "baselines": True, "agents": False}))


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def code_identity() -> dict[str, Any]:
    """What, besides the episodes, decides a reference controller's returns: the source
    (:func:`_source_digest`), the data files of ``baselines`` (``tuned.json``: the tuned
    gains; read at every call), the interpreter and library versions and the backend."""
    from owmr_gym import backend as bk

    return {
        "source": _source_digest(),
        "data": _digest(_files("*.json", {"baselines": True})),
        "python": platform.python_version(),
        "machine": platform.machine(),
        **{d: _version(d) for d in ("numpy", "scipy", "gymnasium", "numba")},
        "backend": bk.get_backend(),
        "numba_available": bool(bk.numba_available()),
        "parallel": [bool(bk.get_parallel()), int(bk.get_parallel_min_batch())],
    }


def inputs(
    policy: str, task: str, env_id: str | None, env_kwargs: dict[str, Any], episodes: dict
) -> dict[str, Any]:
    """The inputs of one evaluation of a reference policy, as stored in the cache.
    ``episodes``: ``{"protocol": "fixed", "seeds": [...]}`` or ``{"protocol": "stream",
    "first_seed": s, "evaluations": k, "episodes": e}``."""
    return {
        "policy": policy,
        "task": task,
        "env_id": env_id,
        "env_kwargs": env_kwargs,
        "episodes": episodes,
        "code": code_identity(),
    }


def _key(inp: dict[str, Any]) -> tuple[str, dict[str, Any]] | None:
    """(sha256 of the inputs' canonical JSON, the inputs as JSON reads them back: tuples
    as lists), or None if they are not JSON (then nothing is cached)."""
    try:
        text = json.dumps(inp, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError):
        return None
    return hashlib.sha256(text.encode()).hexdigest(), json.loads(text)


def _expected(episodes: dict) -> int:
    if episodes["protocol"] == "fixed":
        return len(episodes["seeds"])
    return int(episodes["evaluations"]) * int(episodes["episodes"])


def _load(path: Path) -> dict[str, Any]:
    """The file's entries ({} when absent); a corrupt file: a warning and {}."""
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
        if not isinstance(data, dict) or data.get("schema") != CACHE_SCHEMA:
            raise ValueError(f"not a schema-{CACHE_SCHEMA} reference-line cache")
        entries = data["entries"]
        if not isinstance(entries, dict):
            raise ValueError("'entries' is not an object")
    except (OSError, ValueError, KeyError) as exc:
        warnings.warn(
            f"ignoring the corrupt reference-line cache {path} ({exc}); the reference lines "
            "are computed again and the file rewritten",
            stacklevel=3,
        )
        return {}
    return entries


def _valid(entry: object, inp: dict[str, Any]) -> list[float] | None:
    """The entry's returns if it is for exactly these inputs and well formed, else None."""
    if not isinstance(entry, dict) or entry.get("inputs") != inp:
        return None
    r = entry.get("returns")
    n = _expected(inp["episodes"])
    if not isinstance(r, list) or len(r) != n:
        return None
    if not all(isinstance(x, float | int) and not isinstance(x, bool) for x in r):
        return None
    if not all(math.isfinite(x) for x in r):
        return None
    return [float(x) for x in r]


def _store(path: Path, key: str, inp: dict[str, Any], returns: list[float]) -> None:
    """Add one entry (and drop those of another code identity); atomic replace."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a corrupt file was reported when it was read
        entries = _load(path)
    entries = {
        k: e
        for k, e in entries.items()
        if isinstance(e, dict) and isinstance(e.get("inputs"), dict)
        and e["inputs"].get("code") == inp["code"]
    }  # fmt: skip
    entries[key] = {"inputs": inp, "returns": returns}
    data = {
        "schema": CACHE_SCHEMA,
        "about": "owmr plot's reference-line cache (agents/plot_cache.py): per-episode "
        "returns of reference policies by the hash of their inputs; safe to delete",
        "entries": entries,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
    tmp.replace(path)


def cached_returns(
    compute: Callable[[], list[float]],
    policy: object,
    task: str,
    env_id: str | None,
    env_kwargs: dict[str, Any],
    episodes: dict,
    path: str | Path | None = None,
) -> list[float]:
    """The per-episode returns of ``policy`` on these episodes: from the memo, else from
    the cache file ``path`` (None: memo only), else ``compute()`` (then remembered and,
    with ``path``, written; a memo hit is written to a ``path`` that lacks it). A policy
    that is not a name, or inputs that are not JSON, are computed every time (no key to
    trust)."""
    if not isinstance(policy, str):
        return [float(x) for x in compute()]
    keyed = _key(inputs(policy, task, env_id, env_kwargs, episodes))
    if keyed is None:
        return [float(x) for x in compute()]
    key, inp = keyed
    p = None if path is None else Path(path)
    if key in _MEMO:  # played in this process; another output directory gets it too
        if p is not None and _valid(_load(p).get(key), inp) is None:
            _store(p, key, inp, _MEMO[key])
        return list(_MEMO[key])
    if p is not None:
        entries = _load(p)
        if key in entries:
            got = _valid(entries[key], inp)
            if got is not None:
                _MEMO[key] = got
                return list(got)
            warnings.warn(
                f"ignoring the corrupt entry {key[:12]} ({policy}) of the reference-line "
                f"cache {p}; computing it again",
                stacklevel=2,
            )
    returns = [float(x) for x in compute()]
    _MEMO[key] = returns
    if p is not None and all(math.isfinite(x) for x in returns):
        _store(p, key, inp, returns)
    return list(returns)
