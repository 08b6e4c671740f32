"""DOP853's stage arithmetic written out from the tableau (owmr_gym._jit_dop853) against a
plain transcription of the weighted sums over scipy's tableau: the same bits (the same
terms added in the same order), the error estimate's NaN on a non-finite step, and the
written-out sums holding every nonzero coefficient of the tableau once, by its exact value.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

pytest.importorskip("numba")

from numba import njit

from owmr_gym import _jit_dop853 as J
from owmr_gym._spec import dop853_tableau

A, B, C, E3, E5 = dop853_tableau()


def _sum(coefs, rows):
    """0.0 + c_q x_q over the nonzero c_q in stage order (integrate._dop853's order)."""
    acc = np.zeros(rows.shape[1])
    for q, c in enumerate(coefs):
        if c != 0.0:
            acc = acc + c * rows[q]
    return acc


def _error(y, yn, sc, h, rtol, atol):
    e5 = _sum(E5, sc[:13])
    e3 = _sum(E3, sc[:13])
    scale = atol + rtol * np.maximum(np.abs(y), np.abs(yn))
    n5 = n3 = 0.0
    for j in range(y.shape[0]):  # the RMS sums in index order, as the kernel adds them
        a5, a3 = e5[j] / scale[j], e3[j] / scale[j]
        n5, n3 = n5 + a5 * a5, n3 + a3 * a3
    if not (np.isfinite(yn).all() and np.isfinite(sc[12]).all()):
        return math.nan
    den = n5 + 0.01 * n3
    return 0.0 if den == 0.0 else h * n5 / math.sqrt(den * y.shape[0])


@njit
def _stages(y, h, sc, out):
    for st in range(1, 12):
        J.dop853_stage_input(y, h, sc, st, out[st])


@njit
def _solution(y, h, sc, tmp, yn):
    J.dop853_solution(y, h, sc, tmp, yn)


@njit
def _err(y, yn, sc, h, rtol, atol):
    return J.dop853_error(y, yn, sc, h, rtol, atol)


def _inputs(seed, S=12):
    rng = np.random.default_rng(seed)
    y = rng.normal(size=S) * 10.0 ** rng.integers(-3, 3, S)
    y[0] = -0.0  # a signed zero passes through as the loop gives it
    sc = rng.normal(size=(16, S)) * 10.0 ** rng.integers(-6, 2, (16, S))
    sc[3, 2] = 0.0
    return y, sc, float(rng.uniform(1e-4, 0.05))


@pytest.mark.parametrize("seed", range(6))
def test_stage_inputs_solution_and_error_are_the_bits_of_the_loops(seed):
    y, sc, h = _inputs(seed)
    out = np.full((12, y.shape[0]), np.nan)
    _stages(y, h, sc, out)
    for st in range(1, 12):
        want = y + h * _sum(A[st, :st], sc[:st])
        np.testing.assert_array_equal(out[st], want, err_msg=f"stage {st + 1}")
        assert np.array_equal(np.signbit(out[st]), np.signbit(want))
    tmp, yn = np.empty_like(y), np.empty_like(y)
    _solution(y, h, sc, tmp, yn)
    b = _sum(B, sc[:12])
    np.testing.assert_array_equal(tmp, b)
    np.testing.assert_array_equal(yn, y + h * b)
    for rtol, atol in [(1e-7, 1e-10), (1e-3, 1e-6)]:
        e = _err(y, yn, sc, h, rtol, atol)
        assert e == _error(y, yn, sc, h, rtol, atol) and e > 0.0


@pytest.mark.parametrize("where", ["yn", "fsal"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_the_error_is_nan_when_the_step_or_the_fsal_slope_is_not_finite(where, bad):
    """A non-finite new state or slope at the new point makes the step's error NaN (the
    step control then rejects it at the floor factor), however small the other terms."""
    y, sc, h = _inputs(11)
    yn = y + 1e-9
    if where == "yn":
        yn[5] = bad
    else:
        sc[12, 7] = bad
    assert math.isnan(_err(y, yn, sc, h, 1e-7, 1e-10))
    assert J.dop853_factor(math.nan, False) == J.dop853_factor(1e9, False)


def test_zero_error_grows_the_step_by_the_cap():
    y = np.ones(12)
    sc = np.zeros((16, 12))
    assert _err(y, y, sc, 0.01, 1e-7, 1e-10) == 0.0
    assert J.dop853_factor(0.0, False) == 10.0  # MAX_FACTOR
    assert J.dop853_factor(0.0, True) == 1.0  # no growth right after a rejection


def test_the_written_out_sums_hold_each_nonzero_coefficient_once_by_its_exact_value():
    """The generated source: one branch per stage 2..12 whose sum names exactly the
    nonzero a[st, q] (q < st) with float(repr) == the tableau's value, and the B, E5, E3
    sums likewise; no zero coefficient is written out."""
    src = J._source()
    num = r"\((-?[0-9.e+-]+)\) \* sc\[(\d+), j\]"
    branches = re.split(r"\n    (?:el)?if st == \d+:\n", src.split("def dop853_solution")[0])[1:]
    assert len(branches) == 11
    for st, body in zip(range(1, 12), branches, strict=True):
        terms = [(int(q), float(c)) for c, q in re.findall(num, body)]
        want = [(q, float(A[st, q])) for q in range(st) if A[st, q] != 0.0]
        assert terms == want, f"stage {st + 1}"
    tail = src.split("def dop853_solution")[1]
    sol, err = tail.split("def dop853_error")
    assert [(int(q), float(c)) for c, q in re.findall(num, sol)] == [
        (q, float(b)) for q, b in enumerate(B) if b != 0.0
    ]
    e5_line = next(ln for ln in err.splitlines() if ln.strip().startswith("e5 ="))
    e3_line = next(ln for ln in err.splitlines() if ln.strip().startswith("e3 ="))
    for line, coefs in ((e5_line, E5), (e3_line, E3)):
        assert [(int(q), float(c)) for c, q in re.findall(num, line)] == [
            (q, float(c)) for q, c in enumerate(coefs) if c != 0.0
        ]
