"""``reproduction.md`` from the JSON of one ``owmr reproduce`` run.

Every number, verdict and sentence about results is computed here from that JSON; the
fixed text explains only the setup and the readings of the paper (with the gains quoted
from the run's settings, which the run took from :mod:`baselines.gains`). The
convergence and friction sections are in :mod:`.report_convergence`, the row access and
cell formatting they share with this module in :mod:`.report_rows`.
"""

from __future__ import annotations

import itertools
from typing import Any

from .claims import BORDERLINE, CLAIMS, pair_names
from .convergence import CONVERGED, main_claims, table, verdicts
from .metrics import REPORTED
from .report_convergence import _convergence, _friction
from .report_rows import (
    _COLS,
    _SRC,
    CONV_KEYS,
    _by_dt,
    _diag,
    _esc,
    _f,
    _main,
    _main_dts,
    _paper,
    _runs,
)

__all__ = ["render"]


def _cached_note(st: dict) -> str:
    """What the wall time covers when batches came from ``--cache``."""
    n, c = st.get("batches"), st.get("batches_cached")
    if not c:
        return "."
    if c == n:
        return (f"; all {n} batches were read from the cache of earlier runs of the same "
                "command, so that time is the reading and the report only.")  # fmt: skip
    return (f"; {c} of {n} batches were read from the cache of an earlier run of the same "
            f"command, so that time covers the other {n - c}.")  # fmt: skip


SETUP = """\
## What was run

*(Explanatory text, fixed: the setup, with the run's settings filled in.)*

- **Plants.** `full`: eq. (5) with all three rows per wheel, the physical plant (unique
  interactive force, energy conserved). `compact`: eq. (6)-(7) as printed, with the
  minimum-norm force of (7); it is the model the paper's controllers assume but it is not
  a physical plant (its kinetic energy grows under zero torque).
- **Disturbance.** `deadzone`: tau_d = sign(tau) min(|tau|, tau_L), the motor dead zone
  the text of Section V-A describes (eq. (20) printed literally would *add* sign(tau)
  tau_L).
- **Scenarios.** V-A: xi0 = (5, 4, pi), zeta0 = (0, 1, 0, 2, 0, 3), at rest, goal 0,
  {reg} s. V-B: xi0 = (2, 2, 0), same zeta0, reference eq. (22), {trk} s (one period of
  (22) is 2 pi 40 s = 251.3 s).
- **Time.** The controller runs at the control period dt with a zero-order hold; {integ}.
  Control periods of this run: {dts} s; {mains}.
- **Controllers** (`baselines`, gains as the run read them from `baselines/gains.py`):
  PD+ eq. (13) with K_p = {pkp}, K_d = {pkd}, G = {pg} (the paper lists three entries
  for G, which multiplies the 2n-vector zeta'); inverse dynamics eq. (17) with K_p =
  {ikp}, K_d = {ikd}, K_i = {iki}; IFC eq. (19) with Omega = {omr} (V-A) and {omt}
  (V-B), f_cs_des = 0, P_C^T read as P^T, Qhat^-T as (Qhat^T)^-1. The orientation error
  is wrapped to (-pi, pi].
- **Metrics** (per run, `baselines/reproduction/metrics.py`): `energy_integral` = int
  tau^T tau dt (index (21)); `f_cs_peak`, `f_cs_integral` = max and int of ||f_cs||
  (eq. 11, all 9 components); `settling_time` = earliest t after which ||xi - xi_r|| stays
  within {sf:g} % of its initial value; `f_cs_settling_time` = earliest t after which
  ||f_cs|| stays below {fs:g} % of the run's own peak; `final_error`, `rms_error`,
  `max_error_second_half` of ||xi - xi_r||; `f_cs_rms_second_half` and
  `f_cs_bias_second_half` (max over components of |mean| / RMS over the 2nd half);
  `peak_speed`, `peak_turn_rate`, `peak_torque` = max |tau_k|.

## Which force the IFC is fed

*(Explanatory text, fixed: not computed by the run.)* The IFC of eq. (19) needs f_cs,
i.e. the interactive force f between the body and each wheel's bracket. Three readings:

- **true f (prev. tau)** (`+ifc`, `force_source="measured"`): the plant's own f before
  the new torque, f(s_k, tau_(k-1)), as a force sensor at every F_i reads it at the
  start of the period.
- **true f (current tau)** (`+ifc-now`; `baselines/reproduction/current_force.py`): the
  plant's own f at the torque the controller is about to apply, f(s_k, tau_k) with
  tau_k = tau_m + tau_s(f(s_k, tau_k)). f is affine in the net torque at a given state
  and tau_s is affine in f, so with the dead zone's piecewise-linear net torque the loop
  is solved exactly each period (an active-set solve of (I - H S) tau_s = c + H S
  (tau_m - sigma tau_L)); the force fed back equals the plant's force at the applied
  torque to round-off (tested).{now_note}
- **eq. (7) f** (`+ifc-est`, `force_source="estimated"`): f computed from the compact
  model by eq. (7), with the controller's parameters, the measured state and the
  previous torque.

On a real robot the paper's controller can have the second one. The paper describes no
force sensor; it derives f from the model ("By eliminating the acceleration forms, the
interactive force f can be derived by (7)", Section III-A; the abstract: "both kinematic
and dynamic models of the forces are proposed"), and the scheme of Fig. 2 feeds the
corrected forces computed from it ("f_cm and f_cs ... which are used for calculation and
controller design", Section III-B). The true f is what a simulation can give for free.
"""


def _setup(data: dict) -> str:
    st = data["settings"]
    g = st["gains"]
    md = _main_dts(data)
    return SETUP.format(
        reg=_f(st["durations"]["regulation"]),
        trk=_f(st["durations"]["tracking"]),
        integ=st["integrator"],
        dts=", ".join(f"{d:g}" for d in st["dts"]),
        mains="each row's main result is its run at the finest period it was run at ("
        + ", ".join(f"{p} {t}: {d:g} s" for (p, t), d in md.items())
        + ")",
        now_note=""
        if st.get("current_torque")
        else " *Not run in this run* (`owmr reproduce --current-torque` or `--convergence`).",
        pkp=_diag(g["pdplus"]["Kp"]),
        pkd=_diag(g["pdplus"]["Kd"]),
        pg=_diag(g["pdplus"]["G"]),
        ikp=_diag(g["invdyn"]["Kp"]),
        ikd=_diag(g["invdyn"]["Kd"]),
        iki=_diag(g["invdyn"]["Ki"]),
        omr=_diag(g["ifc_regulation"]["Omega"]),
        omt=_diag(g["ifc_tracking"]["Omega"]),
        sf=100 * st["settle_fraction"],
        fs=100 * st["f_cs_settle_fraction"],
    )


def _cell(c: dict | None, flips: bool) -> str:
    if c is None:
        return "-"
    s = ("holds" if c["holds"] else "**fails**") + f", {100 * c['margin']:+.0f} %"
    if c["borderline"]:
        s += ", borderline"
    if flips:
        s += ", changes with dt"
    return s


def _claims_table(claims: list[dict], flips: dict) -> list[str]:
    by = {(c["id"], c["plant"], c["force_source"]): c for c in claims}
    cols = [(p, s) for p, s in _COLS if any(k[1:] == (p, s) for k in by)]
    head = ["claim", "statement", "quantity", "test", *(f"{p}, {_SRC[s]}" for p, s in cols)]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for cl in CLAIMS:
        cells = [by.get((cl.id, p, s)) for p, s in cols]
        if not any(cells):
            continue
        test = f"{cl.inequality} {cl.threshold:g}"
        row = [
            cl.id,
            cl.statement,
            cl.quantity,
            test,
            *(
                _cell(c, flips.get((cl.id, p, s), False))
                for c, (p, s) in zip(cells, cols, strict=True)
            ),
        ]
        out.append("| " + " | ".join(_esc(x) for x in row) + " |")
    n = {
        (p, s): [c for c in by.values() if (c["plant"], c["force_source"]) == (p, s)]
        for p, s in cols
    }
    out += [
        "",
        "Claims holding: "
        + "; ".join(
            f"{p} plant, {_SRC[s]}: {sum(c['holds'] for c in v)} of {len(v)}"
            + (
                f" ({sum(c['borderline'] for c in v)} borderline)"
                if any(c["borderline"] for c in v)
                else ""
            )
            for (p, s), v in n.items()
        )
        + ".",
    ]
    return out


def _evidence(claims: list[dict]) -> list[str]:
    out = [
        "| claim | plant | IFC force | dt | quantity value | margin | evidence (without -> with) |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in claims:
        out.append(
            f"| {c['id']} | {c['plant']} | {_SRC[c['force_source']]} | {c['dt']:g} | "
            f"{_f(c['value'])} | {100 * c['margin']:+.1f} % | {_esc(c['evidence'])} |"
        )
    return out


def _ratios(runs: dict[tuple[str, str, str], dict]) -> list[str]:
    keys = [
        ("energy_integral", "int tau^T tau"),
        ("f_cs_integral", "int ‖f_cs‖"),
        ("f_cs_peak", "peak ‖f_cs‖"),
        ("peak_speed", "peak speed"),
        ("rms_error", "RMS error"),
        ("final_error", "final error"),
    ]
    out = [
        "| plant | task | IFC force | dt | " + " | ".join(k[1] for k in keys) + " |",
        "|---|---|---|---|" + "---|" * len(keys),
    ]
    for plant, src in _COLS:
        for task in ("regulation", "tracking"):
            a_n, b_n = pair_names(task, src)
            a, b = runs.get((plant, task, a_n)), runs.get((plant, task, b_n))
            if a is None or b is None:
                continue
            cells = [f"x{b[k] / a[k]:.3g}" if a[k] else "n/a" for k, _ in keys]
            dt = f"{a['dt']:g}" if "dt" in a else "-"
            out.append(f"| {plant} | {task} | {_SRC[src]} | {dt} | " + " | ".join(cells) + " |")
    return out


def _loose_ends(data: dict) -> list[str]:
    runs = [r for r in _main(data).values() if "eq8_vs_eq11" in r]
    out = ["## The paper's loose ends, measured in this run", ""]
    if runs:
        out += [
            "**f_cs by eq. (8) or eq. (11).** Eq. (8) splits f = f_m + f_s orthogonally "
            "with respect to Q^T and calls Qhat^T f_s the corrected internal force; the same "
            "section then computes f_cs = Pr_s Qhat^T f with the constant projector of Q_c^T "
            "(eq. 10-11). The code uses eq. (11) everywhere. The difference d = ||f_cs(8) - "
            "f_cs(11)|| over each run at its main period (samples with ||f_cs|| > 1e-6 N):",
            "",
            "| plant | task | controller | dt | median d / ‖f_cs(11)‖ | max | median d / ‖f_c‖ "
            "| max |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in runs:
            e = r["eq8_vs_eq11"]
            out.append(
                f"| {r['plant']} | {r['task']} | {r['controller']} | {r['dt']:g} | "
                f"{_f(e['median'], 3)} | "
                f"{_f(e['max'], 3)} | {_f(e['median_fc'], 3)} | {_f(e['max_fc'], 3)} |"
            )
        for plant in ("full", "compact"):
            v = [r["steering_reaction"] for r in runs if r["plant"] == plant]
            if v:
                out += [
                    "",
                    f"**Third component of f_i, {plant} plant.** max over runs of "
                    "max |f_i3 + (tau_is - tau_dis)| / max |f_i3| = "
                    f"{max(v):.3g}"
                    + (
                        " : the third component is minus the net steering "
                        "torque, not tau_is as the paper labels it."
                        if max(v) < 1e-9
                        else " : here f_i3 is not minus the net steering torque (the compact "
                        "model's minimum-norm force does not resolve it)."
                    ),
                ]
        om = [r["omega_moment_effect"] for r in runs if "omega_moment_effect" in r]
        if om:
            out += [
                "",
                "**Omega's moment entries.** tau_s = P^T Qhat^-T F_cs uses only the x, y "
                "parts of each F_cs,i (the third column of P_i^T(1:2, :) is zero, Q_i^-T keeps "
                "x, y), so the moment entries of Omega cannot act. Measured on 64 states of "
                "each IFC run, moment entries set to 0 or multiplied by 100: max relative "
                f"change of tau_s {max(om):.3g}.",
            ]
    js = data.get("jbar_min_singular")
    if js:
        out += [
            "",
            "**Property 1.** The paper requires d/D <= 1/2; the smallest singular value "
            "of Jbar over 20000 random configurations is "
            + ", ".join(f"{v:.3g} at d/D = {k}" for k, v in js.items())
            + ". `RobotParams` accepts every d except the singular geometry d = D (with "
            "three or more distinct mount points; the reason is in the error).",
        ]
    return [*out, ""]


def _beyond(data: dict) -> list[str]:
    dt = data["settings"]["variant_dt"]
    extra = [
        r
        for r in data["runs"]
        if r["dt"] == dt and r["controller"].split("+", 1)[-1] in ("ifc-dec", "nsa")
    ]
    if not extra:
        return []
    runs = _runs(data, dt)
    out = [
        f"## Beyond the paper (full plant, dt = {dt:g} s)",
        "",
        "- `+ifc-dec`: the IFC (true f) with the integral only on the f_cs directions "
        "that torques in Ker(Jbar^T) can change and tau_s projected onto Ker(Jbar^T), "
        "so it cannot move the body.",
        "- `+nsa`: null-space allocation of the motion command: keep Jbar^T tau_m, choose "
        "n in Ker(Jbar^T) minimising ||f_cs||^2 + lambda tau^T tau in closed form, lambda = "
        f"{data['settings']['nsa_lambda']:g}.",
        "",
        "| task | controller | int tau^T tau | ratio | int ‖f_cs‖ | ratio | final error "
        "| max error, 2nd half |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for task in ("regulation", "tracking"):
        base = runs.get(("full", task, pair_names(task, "measured")[0]))
        for r in [r for r in runs.values() if r["plant"] == "full" and r["task"] == task]:
            re_ = r["energy_integral"] / base["energy_integral"]
            rf = r["f_cs_integral"] / base["f_cs_integral"]
            out.append(
                f"| {task} | {r['controller']} | {_f(r['energy_integral'])} | x{re_:.3g} | "
                f"{_f(r['f_cs_integral'])} | x{rf:.3g} | {_f(r['final_error'])} | "
                f"{_f(r['max_error_second_half'])} |"
            )
    sw = data.get("lambda_sweep")
    if sw:
        f_up = all(b["f_cs_integral"] >= a["f_cs_integral"] for a, b in itertools.pairwise(sw))
        e_dn = all(b["energy_integral"] <= a["energy_integral"] for a, b in itertools.pairwise(sw))
        out += [
            "",
            f"Lambda sweep, PD+ regulation, full plant, first {_f(sw[0]['duration'])} s: "
            "as lambda grows the internal-force integral "
            + ("rises monotonically" if f_up else "is not monotone")
            + " and the energy-index "
            "integral " + ("falls monotonically." if e_dn else "is not monotone."),
            "",
            "| lambda | int tau^T tau | int ‖f_cs‖ |",
            "|---|---|---|",
        ]
        out += [
            f"| {_f(s['lam'])} | {_f(s['energy_integral'])} | {_f(s['f_cs_integral'])} |"
            for s in sw
        ]
    return [*out, ""]


def _all_numbers(data: dict) -> list[str]:
    cols = ["plant", "task", "controller", "dt", *REPORTED]
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in _main(data).values():
        out.append(
            "| "
            + " | ".join(
                [r["plant"], r["task"], r["controller"], f"{r['dt']:g}",
                 *(_f(r[k]) for k in REPORTED)]
            )
            + " |"
        )  # fmt: skip
    return out


def render(data: dict[str, Any], figs: list[str]) -> str:
    """The Markdown page of one run (``data``: the run's JSON, claims evaluated)."""
    st = data["settings"]
    var = st["variant_dt"]
    la0, la1 = st.get("load_average_start"), st.get("load_average_end")
    load = (
        f"; 1-minute load average {la0[0]:.1f} at the start and {la1[0]:.1f} at the end on "
        f"{st['cpus']} CPUs (a shared machine)"
        if la0 and la1
        else ""
    )
    paper = _paper(_by_dt(data))
    vd = verdicts(paper) if len(paper) > 1 else {}
    flips = {k: len({h for h in v if h is not None}) > 1 for k, v in vd.items()}
    md = _main_dts(data)
    mains = ", ".join(f"{p} {t} at dt = {d:g} s" for (p, t), d in md.items())
    conv = {(r["plant"], r["task"]): r for r in table(paper, CONV_KEYS) if not r["converged"]}
    cl_main = main_claims(data["claims"])
    out = [
        "# Reproduction of Section V (regulation and tracking, with and without the IFC)",
        "",
        f"Generated by `{data.get('command', 'owmr reproduce')}` (`baselines/reproduce.py`, "
        "`baselines/reproduction/`). Every number, verdict and figure below comes from that "
        "run, except the paragraphs marked *explanatory text*; rerun the command rather "
        "than editing this file. Wall time of the simulations: "
        f"{st['wall_time_s']:.0f} s with {st['workers']} process(es){load}" + _cached_note(st),
        "",
        (
            f"Main results: each row at the finest control period it was run at ({mains}). "
            + (
                "Rows with metrics that are not converged (change >= "
                f"{100 * CONVERGED:g} % between their two finest periods): "
                + ", ".join(f"{p} {t}" for p, t in conv)
                + "; the convergence section says which metrics."
                if conv
                else f"Every metric of every paper row is converged (< {100 * CONVERGED:g} % "
                "between its two finest periods)."
            )
            if st["convergence"]
            else f"Main results: control period dt = {st['main_dt']:g} s only. **Not converged "
            "in dt**: run `owmr reproduce --convergence` for the converged numbers "
            "(docs/reproduction.md)."
        ),
        "",
        _setup(data),
        "## The claims of Section V (main results)",
        "",
        "Each claim is a quantity on the runs' own scale tested against a threshold "
        "(`baselines/reproduction/claims.py`); the margin is (threshold - value) / threshold "
        "for `<` and (value - threshold) / threshold for `>`, positive when the claim holds. "
        f"*borderline*: |margin| < {100 * BORDERLINE:g} %; *changes with dt*: the verdict is not "
        "the same at every control period of the study.",
        "",
    ]
    out += _claims_table(cl_main, flips)
    out += [
        "",
        "Ratios with / without the IFC, main results (regulation: PD+, tracking: inverse "
        "dynamics):",
        "",
    ]
    out += _ratios(_main(data))
    out += ["", "### Evidence (main results)", "", *_evidence(cl_main), ""]
    out += _friction(data)
    out += _convergence(data)
    if st["convergence"] and var in st["dts"] and var != st["main_dt"]:
        out += [
            f"## Variant: dt = {var:g} s (not converged)",
            "",
            "The same claims at the quick default control period of `owmr reproduce`:",
            "",
        ]
        vr = {k: {**r, "dt": var} for k, r in _runs(data, var).items()}
        cv = [c for c in data["claims"] if c["dt"] == var]
        out += [*_claims_table(cv, {}), "", *_ratios(vr), ""]
    out += _loose_ends(data)
    out += _beyond(data)
    out += ["## All numbers (main results)", "", *_all_numbers(data), ""]
    if figs:
        out += ["## Figures", ""]
        for f in figs:
            stem = f.removesuffix(".png")
            if stem.startswith("pareto"):
                at = f"dt = {var:g} s"
            else:
                task, _, plant = stem.partition("_")
                d = md.get((plant, task))
                at = f"dt = {d:g} s" if d is not None else ""
            cap = f"{stem.replace('_', ', ')}, {at}"
            out += [f"![{cap}](figures/{f})", ""]
    return "\n".join(out) + "\n"
