"""Reset: the ``reset(options=...)`` checks, the initial-state and reference draws, and
the per-row cache of reference samples.

Everything here is checked before the caller touches an RNG or a state row
(:func:`check_options`), so a rejected reset changes nothing.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..checks import check_choice
from ..dynamics import split_state
from ..references import KERNEL_MAX_TERMS, SinusoidalReference
from ..scenarios import regulation_goal, regulation_start, tracking_reference, tracking_start
from ._refgen import draw_reference
from .config import EnvConfig, real_array

__all__ = [
    "MAX_FREQ_DT",
    "REF_CHUNK",
    "RESET_OPTIONS",
    "SCENARIOS",
    "ReferenceCache",
    "check_options",
    "check_reference",
    "check_seed",
    "check_seeds",
    "draw",
]

RESET_OPTIONS = ("scenario", "xi", "zeta", "xi_dot", "reference")
SCENARIOS = ("random", "paper")
#: [rad] largest |freq| * dt of a reference: above pi (Nyquist) the control period cannot
#: resolve the reference, and its derivatives amp * freq^2 head for overflow
MAX_FREQ_DT = math.pi
REF_CHUNK = 256  #: reference samples evaluated per call (one vectorised call per chunk)


def check_reference(ref: object, dt: float, what: str = "reset option 'reference'") -> None:
    """``ValueError`` unless ``ref`` is a SinusoidalReference with finite parameters,
    |freq| * dt <= :data:`MAX_FREQ_DT`, and finite values and derivatives at t = 0."""
    if not isinstance(ref, SinusoidalReference):
        raise ValueError(f"{what} must be an owmr_gym.references.SinusoidalReference")
    for name in ("offset", "amp", "freq", "phase"):
        a = np.asarray(getattr(ref, name), dtype=float)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{what}: {name} must be finite, got {a.tolist()}")
    fmax = float(np.max(np.abs(ref.freq), initial=0.0))
    if fmax * dt > MAX_FREQ_DT:
        raise ValueError(
            f"{what}: |freq| <= pi / dt = {MAX_FREQ_DT / dt:g} rad/s (the control period "
            f"dt = {dt} s cannot resolve a faster reference), got {fmax:g} rad/s"
        )
    try:
        vals = ref(0.0)
    except Exception as exc:  # a user subclass: say where it failed
        raise ValueError(f"{what}: evaluating it at t = 0 failed: {exc!r}") from exc
    if not all(np.all(np.isfinite(np.asarray(v, dtype=float))) for v in vals):
        raise ValueError(f"{what}: xi_r(0) and its derivatives must be finite")


def check_seed(seed: object, what: str = "seed") -> int | None:
    """``seed`` as an int >= 0 or None; ``ValueError`` otherwise (bools and floats too)."""
    if seed is None:
        return None
    if isinstance(seed, bool | np.bool_) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"{what} must be None or an integer >= 0, got {seed!r}")
    return int(seed)


def check_seeds(seed: object, N: int) -> list[int | None]:
    """The vector env's per-row seeds: None (keep every row's RNG), an int s (rows get
    s, s + 1, ..., as SyncVectorEnv) or a sequence of N ints/None; all checked first."""
    if seed is None:
        return [None] * N
    if isinstance(seed, int | np.integer) and not isinstance(seed, bool | np.bool_):
        s0 = check_seed(seed)
        return [s0 + i for i in range(N)]
    if not isinstance(seed, list | tuple | np.ndarray):
        raise ValueError(
            f"seed must be None, an integer >= 0 or a list of num_envs = {N} integers/None, "
            f"got {seed!r}"
        )
    seeds = list(seed)
    if len(seeds) != N:
        raise ValueError(f"seed list must have num_envs = {N} entries, got {len(seeds)}")
    return [check_seed(sd, f"seed[{i}]") for i, sd in enumerate(seeds)]


def check_options(options: object, cfg: EnvConfig) -> dict:
    """The reset options as a dict of checked values; ``ValueError`` naming the option."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ValueError(f"reset options must be a dict or None, got {type(options).__name__}")
    tracking = cfg.task == "tracking"
    allowed = RESET_OPTIONS if tracking else RESET_OPTIONS[:-1]
    unknown = sorted(set(options) - set(allowed), key=str)
    if unknown:
        raise ValueError(
            f"unknown reset option(s) {', '.join(map(repr, unknown))}; "
            f"valid ones: {', '.join(allowed)}"
        )
    o = dict(options)
    if "scenario" in o:
        check_choice(o["scenario"], "scenario", SCENARIOS)
    for key, size in (("xi", 3), ("zeta", 2 * cfg.params.n), ("xi_dot", 3)):
        if key in o:
            a = real_array(o[key], f"reset option {key!r}")
            if a.shape != (size,) or not np.all(np.isfinite(a)):
                raise ValueError(
                    f"reset option {key!r} must be {size} finite numbers, got {o[key]!r}"
                )
            o[key] = a
    if "reference" in o:
        check_reference(o["reference"], cfg.dt)
    return o


def draw(
    rng: np.random.Generator,
    o: dict,
    cfg: EnvConfig,
    start: Callable[[SinusoidalReference], np.ndarray],
) -> tuple[np.ndarray, SinusoidalReference]:
    """Initial state (2n+6,) and reference; every random draw happens, then options override.
    ``start(ref)``: xi_r(0) (3,) of a drawn reference (:meth:`ReferenceCache.start`)."""
    p, n = cfg.params, cfg.params.n
    tracking = cfg.task == "tracking"
    if tracking:
        ref = draw_reference(rng, cfg.reference_kinds)
        xr0 = start(ref)
        rad = cfg.start_offset * math.sqrt(rng.random())
        ang = rng.uniform(-math.pi, math.pi)
        xi = xr0 + np.array([rad * math.cos(ang), rad * math.sin(ang), 0.0])
        xi[2] += rng.uniform(-cfg.start_offset, cfg.start_offset)
    else:
        ref = regulation_goal()
        rad = cfg.start_radius * math.sqrt(rng.random())
        ang = rng.uniform(-math.pi, math.pi)
        th = rng.uniform(-math.pi, math.pi)
        xi = np.array([rad * math.cos(ang), rad * math.sin(ang), th])
    zeta = rng.uniform(-math.pi, math.pi, 2 * n)
    xi_dot = np.zeros(3)
    if o.get("scenario") == "paper":
        s = regulation_start(p) if not tracking else tracking_start(p)
        xi, zeta, xi_dot = split_state(s, p)
        ref = tracking_reference() if tracking else regulation_goal()
    if "reference" in o:
        ref = o["reference"]
    xi = o.get("xi", xi)
    zeta = o.get("zeta", zeta)
    xi_dot = o.get("xi_dot", xi_dot)
    # make_state without its checks: every part is a float vector of its size (drawn
    # here, split from a state, or checked by check_options)
    return np.concatenate([xi, zeta, xi_dot]), ref


def _sinusoid_kernel() -> Callable:
    from .._jit_reference import sinusoid_samples  # imports numba

    return sinusoid_samples


def _kernel_takes(r: object) -> bool:
    """True if :func:`owmr_gym._jit_reference.sinusoid_samples` computes what ``r(ts)``
    does: a SinusoidalReference itself (a subclass may override ``__call__``) with at
    most KERNEL_MAX_TERMS sinusoids per axis."""
    return type(r) is SinusoidalReference and r.amp.shape[1] <= KERNEL_MAX_TERMS


class ReferenceCache:
    """Per row: :data:`REF_CHUNK` samples of (xi_r, xi_r', xi_r'') (C, 9) from the control
    period k0 on, evaluated in one call (``ref(t)`` with t of shape (C, 1, 1): the same
    elementwise arithmetic as a scalar call, so the values are identical; or its compiled
    twin, ``kernel``, which gives the same bits), and
    the first sample that is not finite (a reference can turn NaN or overflow later in
    time). The samples of all rows are one (N, C, 9) array (made on the first fill), so
    a step of many rows gathers them in one indexing (:meth:`write`); each row's chunk
    bounds are kept twice, as Python ints for a step of few rows and as (N,) arrays for
    many (with ``span``, which lets the usual step of many rows check every row in one
    comparison), both written only by :meth:`_fill` and :meth:`clear`."""

    #: from this many rows on, :meth:`write` gathers all rows at once
    GATHER_MIN_ROWS = 16

    def __init__(self, N: int, dt: float, compiled: bool = False) -> None:
        self.dt = dt
        self.N = N
        #: ``compiled`` (the numba backend): :func:`owmr_gym._jit_reference.sinusoid_samples`,
        #: which evaluates a chunk of a SinusoidalReference (exactly that type) with at most
        #: ``KERNEL_MAX_TERMS`` sinusoids per axis; every other chunk is ``ref(ts)``
        self.kernel = _sinusoid_kernel() if compiled else None
        #: per row (k0, k0 + C, first non-finite k) of its chunk in vals[i], or None
        self.entries: list[tuple | None] = [None] * N
        self.vals: np.ndarray | None = None  # (N, C, 9)
        self.k0 = np.zeros(N, dtype=np.int64)  # chunk start; with k1 = k0, no chunk yet
        self.k1 = np.zeros(N, dtype=np.int64)
        self.kbad = np.zeros(N, dtype=np.int64)
        #: per row min(k1, kbad) - k0 (0 without a chunk), as uint64: a row's sample k is
        #: in its chunk and finite iff (k - k0) viewed as uint64 is below it
        self.span = np.zeros(N, dtype=np.uint64)
        self._all = np.arange(N)
        self._range = range(N)
        self._offset = self._all * REF_CHUNK  # row i's first sample in vals as (N * C, 9)

    def __getstate__(self) -> dict:
        d = dict(self.__dict__)
        d["kernel"] = self.kernel is not None  # a compiled function: imported again
        return d

    def __setstate__(self, d: dict) -> None:
        self.__dict__.update(d)
        self.kernel = _sinusoid_kernel() if d["kernel"] else None

    def start(self, r: SinusoidalReference) -> np.ndarray:
        """xi_r(0) (3,) of reference r (``r(0.0)[0]``, the same bits)."""
        out = np.empty((1, 9))
        self._samples(r, 0, out)
        return out[0, :3]

    def _samples(self, r, k: int, out: np.ndarray) -> int:
        """out (C, 9) = (xi_r, xi_r', xi_r'') at t = (k + c) dt, c < C, by the kernel where it
        takes r (the same bits, ~3.5x faster), else by ``r(ts)``; the first c whose sample
        is not finite, or C."""
        if self.kernel is not None and _kernel_takes(r):
            return self.kernel(r.offset, r.amp, r.freq, r.phase, k, self.dt, out)
        C = len(out)
        ts = (np.arange(k, k + C) * self.dt)[:, None, None]
        for q, v in enumerate(r(ts)):
            out[:, 3 * q : 3 * q + 3] = np.reshape(v, (C, 3))
        ok = np.isfinite(out).all(axis=1)
        return int(np.argmin(ok)) if not ok.all() else C

    def clear(self, i: int) -> None:
        self.entries[i] = None
        self.k1[i] = self.k0[i]
        self.span[i] = 0

    def write(self, refs, steps, rows, ahead, ref) -> list[int] | None:
        """ref[i] = (xi_r, xi_r', xi_r'') (9,) of row i at t = (steps[i] + ahead) * dt for
        i in ``rows``. A row whose sample is not finite keeps its last values and is
        returned (None: every row was finite)."""
        if self.N >= self.GATHER_MIN_ROWS and type(rows) is range and rows == self._range:
            return self._write_all(refs, steps, ahead, ref)  # every row: one gather
        bad = None
        for i in rows:
            k = steps.item(i) + ahead
            c = self.entries[i]
            if c is None or not c[0] <= k < c[1]:
                c = self._fill(i, refs[i], k)
            if k >= c[2]:
                bad = [i] if bad is None else [*bad, i]
                continue
            ref[i] = self.vals[i, k - c[0]]
        return bad

    def _write_all(self, refs, steps, ahead, ref) -> list[int] | None:
        """:meth:`write` of every row (rows 0..N-1 in order), by one gather."""
        j = steps - self.k0  # each row's sample in its chunk
        if ahead:
            j += ahead
        if np.count_nonzero(j.view(np.uint64) < self.span) == self.N:  # the usual step
            # every row's sample is in its chunk and finite: one take, into ref itself
            # (a view made here, not kept: a pickled or deep-copied cache stays whole)
            flat = self.vals.reshape(self.N * REF_CHUNK, 9)
            np.take(flat, j + self._offset, axis=0, out=ref, mode="clip")
            return None
        k = steps + ahead
        stale = (k < self.k0) | (k >= self.k1)
        if stale.any():
            for i in np.flatnonzero(stale).tolist():
                self._fill(i, refs[i], int(k[i]))
        j = k - self.k0
        badm = k >= self.kbad
        if not badm.any():
            ref[:] = self.vals[self._all, j]
            return None
        good = np.flatnonzero(~badm)
        ref[good] = self.vals[good, j[good]]
        return np.flatnonzero(badm).tolist()

    def _fill(self, i: int, r, k: int) -> tuple:
        """Row i's chunk of reference r from the control period k on; its entry."""
        C = REF_CHUNK
        if self.vals is None:
            self.vals = np.empty((self.N, C, 9))
        first_bad = k + self._samples(r, k, self.vals[i])
        c = self.entries[i] = (k, k + C, first_bad)
        self.k0[i], self.k1[i], self.kbad[i] = k, k + C, first_bad
        self.span[i] = min(C, first_bad - k)
        return c
