"""The reproduction report's convergence section (each metric and verdict at each control
period, which rows are converged) and its above-the-friction-cone section."""

from __future__ import annotations

from .claims import CLAIMS
from .convergence import CONVERGED, table, verdicts
from .report_rows import _COLS, _SRC, CONV_KEYS, _by_dt, _f, _main, _paper


def _change(r: dict) -> str:
    what = f"{r['plant']}/{r['task']}/{r['controller']} {r['metric']}"
    if r["change"] == float("inf"):
        return f"{what} (settles at only one of the two finest periods)"
    return f"{what} ({100 * r['change']:.3g} %)"


def _pct(v: float) -> str:
    if v == float("inf"):
        return "inf"
    return "-" if v == 0.0 else f"{100 * v:.3g} %"


def _convergence(data: dict) -> list[str]:
    by = _by_dt(data)
    dts = list(by)
    if len(dts) < 2:
        return [
            "## Convergence in the control period",
            "",
            f"Not studied in this run (one control period, dt = {dts[0]:g} s): the numbers "
            "above are those of a sampled-data loop at that period, not converged values. "
            "`owmr reproduce --convergence` runs the study.",
            "",
        ]
    paper = _paper(by)
    rows = table(paper, CONV_KEYS, dts)
    vd = verdicts(paper)
    ok = [r for r in rows if r["converged"]]
    out = [
        "## Convergence in the control period",
        "",
        f"Control periods: {', '.join(f'{d:g}' for d in dts)} s; each period integrated by "
        "the adaptive DOP853, so the changes below are the sampled-data loop's, not "
        "integration error. Periods run per row: "
        + "; ".join(
            f"{p} {t}: {', '.join(f'{d:g}' for d in sorted(ds, reverse=True))} s"
            for (p, t), ds in _cells(paper).items()
        )
        + ".",
        "",
        f"**Criterion** (`baselines/reproduction/convergence.py`): a metric is *converged* "
        f"when its relative change between the row's two finest periods is below "
        f"{100 * CONVERGED:g} %; it has *settled from* dt_j on when every change between "
        f"successive periods from dt_j down to the finest is below {100 * CONVERGED:g} %. "
        "The main results above are each row at its finest period.",
        "",
        f"Of {len(rows)} (run, metric) pairs, {len(ok)} are converged and "
        f"{len(rows) - len(ok)} are not.",
        "",
        "### Which rows are converged",
        "",
        "| plant | task | controller | finest dt | metrics converged | not converged "
        "(change between the two finest) |",
        "|---|---|---|---|---|---|",
    ]
    per: dict[tuple[str, str, str], list[dict]] = {}
    for r in rows:
        per.setdefault((r["plant"], r["task"], r["controller"]), []).append(r)
    for (p, t, c), rs in per.items():
        bad = sorted((r for r in rs if not r["converged"]), key=lambda r: -r["change"])
        cell = "; ".join(f"{r['metric']} ({_pct(r['change'])})" for r in bad) or "none"
        out.append(
            f"| {p} | {t} | {c} | {rs[0]['dts'][-1]:g} | "
            f"{sum(r['converged'] for r in rs)} of {len(rs)} | {cell} |"
        )
    out += [
        "",
        "### Verdicts at each control period",
        "",
        "h = holds, f = fails, . = not run, in the order dt = "
        + ", ".join(f"{d:g}" for d in dts)
        + " s.",
        "",
        "| claim | " + " | ".join(f"{p}, {_SRC[s]}" for p, s in _COLS) + " |",
        "|---|" + "---|" * len(_COLS),
    ]
    for cl in CLAIMS:
        cells = []
        for p, s_ in _COLS:
            v = vd.get((cl.id, p, s_))
            cells.append(" ".join("." if h is None else "h" if h else "f" for h in v) if v else "-")
        out.append(f"| {cl.id} | " + " | ".join(cells) + " |")
    head = " | ".join(f"dt = {d:g}" for d in dts)
    out += [
        "",
        "### Every metric at each control period",
        "",
        "`-`: not run at that period. *settled from*: the coarsest period from which every "
        "successive change is below the threshold.",
        "",
        f"| plant | task | controller | metric | {head} | change between the two finest "
        "| settled from | converged |",
        "|---|---|---|---|" + "---|" * len(dts) + "---|---|---|",
    ]
    for r in rows:
        vals = [
            ("-" if d not in r["dts"] else _f(v)) for d, v in zip(dts, r["values"], strict=True)
        ]
        since = "-" if r["settled_from"] is None else f"{r['settled_from']:g}"
        out.append(
            f"| {r['plant']} | {r['task']} | {r['controller']} | {r['metric']} | "
            + " | ".join(vals)
            + f" | {_pct(r['change'])} | {since} | {'yes' if r['converged'] else '**no**'} |"
        )
    return [*out, ""]


def _cells(by: dict) -> dict[tuple[str, str], list[float]]:
    out: dict[tuple[str, str], list[float]] = {}
    for d, v in by.items():
        for k in v:
            ds = out.setdefault(k[:2], [])
            if d not in ds:
                ds.append(d)
    return out


def _friction(data: dict) -> list[str]:
    runs = {k: r for k, r in _main(data).items() if "friction_use" in r}
    if not runs:
        return []
    mu = next(iter(runs.values()))["friction_use"]["mu"]
    out = [
        f"## Above the friction cone (rigid plants, mu = {mu:g})",
        "",
        "Both plants of this study roll without slip whatever the force. How much of each "
        f"run would need more than a floor with mu = {mu:g} can give: u_i = |F_i| / (mu N_i) "
        "with F_i the horizontal interactive force on wheel i at the end of each control "
        "period and N_i its static normal load (`owmr_gym.contact.friction_utilisation`, "
        "`normal_loads`); computed on the same trajectories as every number above, at each "
        "row's main period. The full plant is the physical one; the compact plant's f is "
        "the minimum-norm force of eq. (7).",
        "",
        "| plant | task | controller | dt | periods above the cone | time above [s] | "
        "wheel-periods above | peak u | first / last period above [s] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (p, t, c), r in runs.items():
        fu = r["friction_use"]
        span = (
            "never"
            if fu["first_above"] is None
            else f"{fu['first_above']:.4g} / {fu['last_above']:.4g}"
        )
        out.append(
            f"| {p} | {t} | {c} | {r['dt']:g} | {100 * fu['share_periods']:.3g} % | "
            f"{fu['time_above']:.3g} | {100 * fu['share_wheel_periods']:.3g} % | "
            f"{fu['peak']:.3g} | {span} |"
        )
    return [*out, ""]
