"""numba set-up shared by every kernel module of owmr_gym: where the compiled kernels are
cached, the one line said when they compile, and the njit options (:data:`NJIT_OPTS`).

Importing this module imports numba; the kernels compile on first call and are cached
on disk (``cache=True``: later processes load them). Where the cache goes: numba's
own choice (``NUMBA_CACHE_DIR``, else ``__pycache__`` beside each kernel module, else
numba's user-wide cache directory); when none of those is writable (a read-only install
with a read-only home) this module points ``NUMBA_CACHE_DIR`` at a per-user directory
under the system's temporary directory, and when even that fails the kernels compile
without a cache. Either fallback is said once on stderr; caching never makes an import
fail. The first compilation in a process that finds no cache prints one line on stderr.
numba checks a cached kernel against its own file only; :func:`drop_stale` keeps a
kernel from loading as it was compiled from other sources of the package (a caller of an
edited kernel module).
It must be imported before any kernel is decorated (the kernel modules import it first).
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
import types

__all__ = ["CACHE", "NJIT_OPTS", "STAMP", "cache_dirs", "drop_stale", "sources_digest"]


def _say(msg: str) -> None:
    print(f"owmr_gym: {msg}", file=sys.stderr, flush=True)


def _can_cache_here() -> bool:
    """Whether numba finds a writable cache location for this file by itself (its
    locators in order: NUMBA_CACHE_DIR, __pycache__ beside the file, the user-wide
    cache directory), tried by decorating a probe with cache=True."""
    from numba import njit

    def _probe():  # pragma: no cover - never called
        return 0

    try:
        njit(cache=True)(_probe)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return False
    return True


def _setup_cache() -> bool:
    """Make caching work or switch it off (module docstring); True if kernels cache."""
    if _can_cache_here():
        return True
    if not os.environ.get("NUMBA_CACHE_DIR"):
        uid = os.getuid() if hasattr(os, "getuid") else os.getpid()
        d = os.path.join(tempfile.gettempdir(), f"owmr_gym-numba-cache-{uid}")
        try:
            os.makedirs(d, mode=0o700, exist_ok=True)
        except OSError:
            pass
        else:
            import numba.core.config as ncfg

            os.environ["NUMBA_CACHE_DIR"] = d
            ncfg.CACHE_DIR = d
            if _can_cache_here():
                _say(
                    "neither the package directory nor the user cache directory is "
                    f"writable; caching the compiled kernels in {d} (NUMBA_CACHE_DIR)"
                )
                return True
            del os.environ["NUMBA_CACHE_DIR"]
            ncfg.CACHE_DIR = ""
    _say(
        "no writable cache directory for the compiled kernels (set NUMBA_CACHE_DIR to a "
        "writable one); compiling them without a cache, in every process"
    )
    return False


#: whether the kernels are cached on disk (see the module docstring)
CACHE = _setup_cache()


def _announce_compilation() -> None:
    """Print one line when numba first compiles (not loads from cache) a kernel of
    owmr_gym in this process: a listener on numba's public ``numba:compile`` event."""
    from numba.core import event

    class _Once(event.Listener):
        done = False

        def on_start(self, ev):
            if self.done:
                return
            disp = ev.data.get("dispatcher") if isinstance(ev.data, dict) else None
            mod = getattr(getattr(disp, "py_func", None), "__module__", "") or ""
            if mod.startswith("owmr_gym"):
                self.done = True
                where = "cached for later runs" if CACHE else "not cached (see above)"
                _say(f"compiling the plant kernels, once, (10-30 s on 2 cores; {where}) ...")

        def on_end(self, ev):
            pass

    event.register("numba:compile", _Once())


_announce_compilation()

#: the file, in each directory numba caches this package's kernels in, that records
#: which sources the cached kernels were compiled from (:func:`drop_stale`)
STAMP = "owmr_gym-sources.stamp"


def sources_digest(root: str) -> str:
    """sha256 of every ``.py`` file under ``root`` (relative path and content, in a fixed
    order; ``__pycache__`` skipped)."""
    h = hashlib.sha256()
    for dirpath, dirnames, files in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if d != "__pycache__")
        for f in sorted(files):
            if f.endswith(".py"):
                path = os.path.join(dirpath, f)
                h.update(os.path.relpath(path, root).replace(os.sep, "/").encode() + b"\0")
                with open(path, "rb") as fh:
                    h.update(hashlib.sha256(fh.read()).digest())
    return h.hexdigest()


def cache_dirs(root: str) -> list[str]:
    """The directories numba caches the kernels of ``root``'s package directories in,
    found by numba's own locators (``NUMBA_CACHE_DIR``, ``__pycache__``, the user-wide
    directory) for a probe function backed by a file of each directory; [] if numba's
    locator API is not what this expects."""
    try:
        from numba.core.caching import FunctionCache

        impl = FunctionCache._impl_class  # what a cache=True dispatcher locates with
    except (ImportError, AttributeError):  # pragma: no cover - another numba layout
        return []

    def _probe():  # pragma: no cover - never called
        return 0

    out = []
    for dirpath, dirnames, files in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if d != "__pycache__")
        py = sorted(f for f in files if f.endswith(".py"))
        if not py:
            continue
        code = _probe.__code__.replace(co_filename=os.path.join(dirpath, py[0]))
        try:
            out.append(impl(types.FunctionType(code, {}))._locator.get_cache_path())
        except Exception:  # no locator for that directory, or another numba layout
            continue
    return out


def drop_stale(dirs: list[str], digest: str) -> int:
    """Drop the cache indexes (``*.nbi``) of every directory in ``dirs`` whose stamp
    (:data:`STAMP`) is not ``digest``, after writing the new stamp; the number dropped.

    numba checks a cached kernel against its own source file only, so a kernel that
    calls (or inlines) a kernel of another module, or reads a constant of one, would
    load from the cache as it was compiled before that module changed (the env's fused
    step running the previous plant). The stamp covers every source of the package: any
    change drops the indexes, and the kernels compile again on first use. Only indexes
    go (numba overwrites the numbered data files when it saves again), and the stamp
    is written first, so a process that starts meanwhile keeps what is compiled from
    the new sources. Never raises (a directory that cannot be read or written is left)."""
    dropped = 0
    for d in dirs:
        stamp = os.path.join(d, STAMP)
        try:
            with open(stamp, encoding="ascii") as fh:
                if fh.read().strip() == digest:
                    continue
        except (OSError, ValueError):
            pass
        try:
            os.makedirs(d, exist_ok=True)
            tmp = f"{stamp}.{os.getpid()}.tmp"
            with open(tmp, "w", encoding="ascii") as fh:
                fh.write(digest + "\n")
            os.replace(tmp, stamp)
            for f in os.listdir(d):
                if f.endswith(".nbi"):
                    try:
                        os.remove(os.path.join(d, f))
                        dropped += 1
                    except FileNotFoundError:
                        pass
        except OSError:
            continue
    return dropped


def _drop_stale_caches() -> None:
    """:func:`drop_stale` for this package (when the kernels cache), said once if any."""
    if not CACHE:
        return
    root = os.path.dirname(os.path.abspath(__file__))
    try:
        n = drop_stale(cache_dirs(root), sources_digest(root))
    except Exception:  # pragma: no cover - never fail an import over the cache's upkeep
        return
    if n:
        _say("the package's sources changed since its kernels were cached; they compile again")


_drop_stale_caches()

#: the options of every kernel (owmr_gym._jit_*, owmr_gym.envs._envjit, ...)
NJIT_OPTS = {"cache": CACHE, "nogil": True, "error_model": "numpy"}
