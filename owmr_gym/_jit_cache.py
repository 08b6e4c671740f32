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
It must be imported before any kernel is decorated (the kernel modules import it first).
"""

from __future__ import annotations

import os
import sys
import tempfile

__all__ = ["CACHE", "NJIT_OPTS"]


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

#: the options of every kernel (owmr_gym._jit_*, owmr_gym.envs._envjit, ...)
NJIT_OPTS = {"cache": CACHE, "nogil": True, "error_model": "numpy"}
