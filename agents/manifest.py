"""Checksums of the shipped agents (``agents/pretrained/MANIFEST.json``) and their check.

Every shipped agent directory ``agents/pretrained/TASK/NAME/`` has an entry in
``MANIFEST.json`` whose ``files`` maps each file name (``model.zip``,
``vecnormalize.json``, ``config.json``) to its SHA-256. Loading a shipped agent
(:func:`agents.policies.load_agent` on a path inside ``agents/pretrained``, or the
names ``ppo`` / ``sac``) calls :func:`verify_shipped` first: a file that is missing
from the manifest, or whose checksum differs, is a ``ValueError`` before anything is
unpickled. ``python -m agents.publish`` writes the manifest.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

__all__ = ["PRETRAINED_DIR", "MANIFEST_FILE", "sha256", "manifest_entry", "verify_shipped"]

PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"
MANIFEST_FILE = PRETRAINED_DIR / "MANIFEST.json"


def sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def is_shipped(path: str | Path) -> bool:
    """Whether ``path`` lies inside :data:`PRETRAINED_DIR`."""
    return Path(path).resolve().is_relative_to(PRETRAINED_DIR)


def manifest_entry(agent_dir: str | Path, manifest: Path | None = None) -> dict:
    """The manifest entry of a shipped agent directory (``ValueError`` if it has none)."""
    manifest = MANIFEST_FILE if manifest is None else manifest
    d = Path(agent_dir).resolve()
    rel = d.relative_to(PRETRAINED_DIR).as_posix()
    try:
        entries = json.loads(manifest.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"cannot read the agents' manifest {manifest}: {exc}") from None
    for e in entries if isinstance(entries, list) else []:
        if isinstance(e, dict) and e.get("path") == rel:
            return e
    raise ValueError(f"shipped agent {rel} is not listed in {manifest}")


def verify_shipped(files: list[Path], manifest: Path | None = None) -> None:
    """Check every file of one shipped agent against its recorded SHA-256.

    ``files``: the files about to be loaded (all in one agent directory). Raises
    ``ValueError`` naming the file for a file the manifest does not list or whose
    checksum differs.
    """
    if not files:
        return
    manifest = MANIFEST_FILE if manifest is None else manifest
    d = files[0].resolve().parent
    entry = manifest_entry(d, manifest)
    sums = entry.get("files") or {}
    rel = entry["path"]
    for f in files:
        if f.resolve().parent != d:
            raise ValueError(f"{f} is not part of the shipped agent {rel}")
        want = sums.get(f.name)
        if want is None:
            raise ValueError(
                f"{rel}/{f.name} has no checksum in {manifest.name}: not a shipped file; "
                "remove it or reinstall the package"
            )
        got = sha256(f)
        if got != want:
            raise ValueError(
                f"checksum mismatch for shipped file {rel}/{f.name}: sha256 {got}, "
                f"{manifest.name} records {want}; the file was modified or corrupted: "
                "reinstall the package (or restore it with git)"
            )
