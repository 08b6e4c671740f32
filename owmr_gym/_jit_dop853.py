"""numba kernels of DOP853's stage arithmetic, generated from the tableau (issue 10).

The building blocks of the adaptive DOP853 periods (:mod:`owmr_gym._jit_integrate` for
the rigid plant, :mod:`owmr_gym._contact_jit` for the friction plant):
:func:`dop853_stage_input`, :func:`dop853_solution`, :func:`dop853_error` and the
step-size rule :func:`dop853_factor`.

The tableau has ONE definition (:func:`owmr_gym._spec.dop853_tableau`, scipy's public
attributes); the three weighted sums are written out from it when this module is
imported: every nonzero coefficient becomes a literal in a sum that the compiler sees
whole (a loop over the tableau with a test per coefficient was about a third of a
control period's time). The sums add the same terms in the same order as
``integrate._dop853`` does (0.0 first, then the nonzero coefficients by stage index), so
the results are the same bits as the loops they replace.

The generated functions are inlined into their (cached) callers and are not cached
themselves (their source is this module's text, not a file numba can stamp).

For robots side by side (:mod:`owmr_gym._jit_lockstep`), :func:`stage_input_block`,
:func:`solution_block` and :func:`error_block` are the same sums over a block
(:data:`LANES` robots), as vectorised loops over the tableau's nonzero coefficients:
per robot the same terms in the same order, so the same bits (tests/test_lockstep.py).
"""

from __future__ import annotations

import math

from numba import njit

from ._jit_cache import NJIT_OPTS
from ._spec import ERR_EXP, MAX_FACTOR, MIN_FACTOR, SAFETY, dop853_tableau

__all__ = [
    "dop853_stage_input", "dop853_solution", "dop853_error", "dop853_factor", "LANES", "SLOPES",
    "stage_input_block", "solution_block", "error_block",
]  # fmt: skip

_A, _B, _C, _E3, _E5 = dop853_tableau()

#: the rows-side-by-side layout (:mod:`owmr_gym._jit_lockstep`): up to LANES robots per
#: block, component k of robot l at [k * LANES + l]; the SLOPES slopes of a step (12
#: stages and the FSAL one) at [(k * SLOPES + q) * LANES + l]. Literals in the generated
#: loops, so every access is a constant offset from one base and the loops vectorise.
LANES = 64
SLOPES = 13
_INLINE = {**NJIT_OPTS, "cache": False, "inline": "always"}


def _weighted(coefs, term: str) -> str:
    """``(((0.0 + c_0 * X_0) + c_q * X_q) ...)`` over the nonzero coefficients, in order;
    ``term`` names X_q with ``{q}`` for the stage index. Literals by ``repr`` (exact)."""
    expr = "0.0"
    for q, c in enumerate(coefs):
        if c != 0.0:
            expr = f"({expr} + ({float(c)!r}) * {term.format(q=q)})"
    return expr


def _source() -> str:
    """Python source of the three weighted sums of the tableau (see the module docstring)."""
    lines = [
        "def dop853_stage_input(y, h, sc, st, tmp):",
        "    S = y.shape[0]",
    ]
    for st in range(1, 12):
        kw = "if" if st == 1 else "elif"
        lines += [
            f"    {kw} st == {st}:",
            "        for j in range(S):",
            f"            tmp[j] = y[j] + h * {_weighted(_A[st, :st], 'sc[{q}, j]')}",
        ]
    lines += [
        "",
        "def dop853_solution(y, h, sc, tmp, yn):",
        "    for j in range(y.shape[0]):",
        f"        b = {_weighted(_B, 'sc[{q}, j]')}",
        "        tmp[j] = b",
        "        yn[j] = y[j] + h * b",
        "",
        "def dop853_error(y, yn, sc, h, rtol, atol):",
        "    S = y.shape[0]",
        "    n5 = 0.0",
        "    n3 = 0.0",
        "    bad = 0.0",
        "    for j in range(S):",
        f"        e5 = {_weighted(_E5, 'sc[{q}, j]')}",
        f"        e3 = {_weighted(_E3, 'sc[{q}, j]')}",
        "        ay = abs(y[j])",
        "        ayn = abs(yn[j])",
        "        scale = atol + rtol * (ay if ay >= ayn else ayn)",
        "        a5 = e5 / scale",
        "        a3 = e3 / scale",
        "        n5 = n5 + a5 * a5",
        "        n3 = n3 + a3 * a3",
        "        bad = bad + (yn[j] * 0.0 + sc[12, j] * 0.0)",  # NaN iff one is not finite
        "    den = n5 + 0.01 * n3",
        "    err = 0.0 if den == 0.0 else h * n5 / math.sqrt(den * S)",
        "    return err if bad == 0.0 else math.nan",
    ]
    return "\n".join(lines) + "\n"


_NAMES = ("dop853_stage_input", "dop853_solution", "dop853_error")


def _compile() -> dict:
    ns: dict = {"math": math}
    exec(compile(_source(), f"{__name__} (generated from the tableau)", "exec"), ns)
    return {k: njit(**_INLINE)(ns[k]) for k in _NAMES}


_gen = _compile()

#: tmp = y + h sum_q a[st, q] sc[q] (q < st): the input of DOP853 stage st + 1 (st 1-11);
#: y, tmp (S,), sc (>= 12, S) the stages' slopes.
dop853_stage_input = _gen["dop853_stage_input"]
#: tmp = sum_q b_q sc[q] (the B-weighted slope), yn = y + h tmp: the 8th-order step.
dop853_solution = _gen["dop853_solution"]
#: Hairer's combined 5th/3rd-order error estimate of the step y -> yn (RMS norm scaled by
#: atol + rtol max(|y|, |yn|)); NaN if yn or the FSAL slope sc[12] is not finite.
dop853_error = _gen["dop853_error"]


# --- the same sums for a block of robots side by side (LANES, SLOPES layout) -----------
# Loops over the tableau's nonzero coefficients (the module's arrays, constants to the
# compiler), each a vectorised pass over the robots that adds one term: per robot the
# same terms in the same order as the written-out sums above, so the same bits; loops,
# not written out, since every pass runs 64 robots and written-out block sums cost
# seconds of compile time.
_P, _PQ = LANES, LANES * SLOPES


@njit(inline="always", **NJIT_OPTS)
def _sum_block(coefs, K, o, out, r, nb):
    """out[r + l] = sum_q coefs[q] K[o + q LANES + l] for robots l < nb: 0.0 first, then
    one vectorised pass per nonzero coefficient in q's order (the scalar sums' order)."""
    for l in range(nb):
        out[r + l] = 0.0
    for q in range(coefs.shape[0]):
        c = coefs[q]
        if c != 0.0:
            for l in range(nb):
                out[r + l] = out[r + l] + c * K[o + q * _P + l]


@njit(**NJIT_OPTS)
def stage_input_block(y, h, K, st, x, S, nb):
    """:func:`dop853_stage_input` for robots 0..nb-1 side by side: x[k LANES + l] from the
    start states y (S LANES,) and the slopes K (module layout); S the state size."""
    for k in range(S):
        r = k * _P
        _sum_block(_A[st, :st], K, k * _PQ, x, r, nb)
        for l in range(nb):
            x[r + l] = y[r + l] + h * x[r + l]


@njit(**NJIT_OPTS)
def solution_block(y, h, K, bs, yn, S, nb):
    """:func:`dop853_solution` side by side: bs the B-weighted slopes, yn the 8th-order
    step (S LANES,) each."""
    for k in range(S):
        r = k * _P
        _sum_block(_B, K, k * _PQ, bs, r, nb)
        for l in range(nb):
            yn[r + l] = y[r + l] + h * bs[r + l]


@njit(**NJIT_OPTS)
def error_block(y, yn, K, h, rtol, atol, S, nb, err, acc):
    """:func:`dop853_error` side by side: err[l] per robot (NaN where yn or the FSAL slope
    is not finite); acc (5 LANES,) scratch."""
    for l in range(nb):
        acc[l] = 0.0  # n5
        acc[_P + l] = 0.0  # n3
        acc[2 * _P + l] = 0.0  # the finiteness test
    for k in range(S):
        o, r = k * _PQ, k * _P
        _sum_block(_E5, K, o, acc, 3 * _P, nb)  # e5
        _sum_block(_E3, K, o, acc, 4 * _P, nb)  # e3
        for l in range(nb):
            ay = abs(y[r + l])
            ayn = abs(yn[r + l])
            scale = atol + rtol * (ay if ay >= ayn else ayn)
            a5 = acc[3 * _P + l] / scale
            a3 = acc[4 * _P + l] / scale
            acc[l] = acc[l] + a5 * a5
            acc[_P + l] = acc[_P + l] + a3 * a3
            acc[2 * _P + l] = acc[2 * _P + l] + (yn[r + l] * 0.0 + K[o + 12 * _P + l] * 0.0)
    for l in range(nb):
        n5 = acc[l]
        den = n5 + 0.01 * acc[_P + l]
        e = 0.0 if den == 0.0 else h * n5 / math.sqrt(den * S)
        err[l] = e if acc[2 * _P + l] == 0.0 else math.nan


@njit(inline="always", **NJIT_OPTS)
def dop853_factor(err, rejected):
    """Step-size factor after a step with error ``err``: growth capped (none right after a
    rejection) when accepted (err < 1), shrink floored otherwise (NaN -> the floor)."""
    if err < 1.0:
        g = math.inf if err == 0.0 else SAFETY * err**ERR_EXP
        fac = g if g < MAX_FACTOR else MAX_FACTOR
        if rejected and fac > 1.0:
            fac = 1.0
        return fac
    g = SAFETY * err**ERR_EXP
    return g if g > MIN_FACTOR else MIN_FACTOR
