"""Write docs/benchmark.md from the runs' outputs in docs/benchmark/SECTION/ (results.md,
results.json, figures, and the learning curves in curves/) and the explanatory text below.

    python docs/benchmark/make_page.py

Every number on the page is read from a results.json / results.md that ``owmr compare``
wrote, or from ``baselines/tuned.json`` (``owmr tune``), and says which; the prose
sections are explanations and are marked as such.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
#: page sections: (directory under docs/benchmark, task); a section is on the page when its
#: directory holds an ``owmr compare`` results.json
SECTIONS = (
    ("regulation", "regulation"),
    ("tracking", "tracking"),
    ("regulation-field", "regulation"),
    ("tracking-field", "tracking"),
)
FIGURES = (
    ("pareto.png", "internal force / energy plane (numbered markers, names in the legend)"),
    ("energy_index.png", "energy index per policy"),
    ("cumulative_energy.png", "cumulative energy"),
    ("internal_force.png", "internal force over time"),
    ("posture_error.png", "posture error over time"),
)
AGENT_KINDS = ("agent", "agent-aggregate")


def check_interface(js: dict, path: object = "results.json") -> None:
    """``ValueError`` (naming ``path`` and the command that rewrites it) unless ``js``
    records each agent row's interface and each aggregate row's members
    (``agents.compare.INTERFACE_SCHEMA``): the page reads the base controller and the
    training seeds of a configuration from there, never from the labels."""
    from agents.compare import INTERFACE_SCHEMA

    rows = js.get("rows", [])
    bad = [r["policy"] for r in rows if r["kind"] in AGENT_KINDS and not isinstance(
        r.get("interface"), dict)]  # fmt: skip
    bad += [r["policy"] for r in rows if r["kind"] == "agent-aggregate"
            and not isinstance(r.get("members"), list)]  # fmt: skip
    schema = js.get("interface_schema")
    if schema == INTERFACE_SCHEMA and not bad:
        return
    what = (f"interface_schema {schema!r}, not {INTERFACE_SCHEMA}" if schema is not None
            else "no interface_schema")  # fmt: skip
    if bad:
        what += f"; agent rows without their interface / members: {bad[0]!r}"
        what += f" and {len(bad) - 1} more" if len(bad) > 1 else ""
    out = Path(str(path)).parent if str(path).endswith("results.json") else Path("DIR")
    raise ValueError(
        f"{path} was written by an owmr compare that did not record each agent row's "
        f"interface ({what}); regenerate it with `owmr compare --task {js.get('task', 'TASK')} "
        f"--env-id {js.get('env_id', 'ENV_ID')} --seeds {js.get('seeds', 'N')} --agents MODEL "
        f"... --out {out}` (the same agents as before)"
    )


def load_results(path: Path) -> dict:
    """A results.json of ``owmr compare`` with the agent interface (:func:`check_interface`)."""
    js = json.loads(Path(path).read_text())
    check_interface(js, path)
    return js


def _rows(section: str) -> dict:
    return load_results(DOCS / "benchmark" / section / "results.json")


def _iv(d: dict, lo: str, hi: str) -> str:
    return f"[{d[lo]:+.1f}, {d[hi]:+.1f}]"


def headline(task: str, js: dict, path: object = "results.json") -> str:
    from agents.compare import PAPER_POLICIES, POLICIES_BY_GAINS

    check_interface(js, path)
    rows = {r["policy"]: r for r in js["rows"]}
    best = js["best_reference"]
    out = [
        f"Best reference policy (highest mean return among the reference controllers and the "
        f"null-space sweep): **{best}**, return {rows[best]['mean']['return']:.1f}.",
        "",
    ]
    # a column per gain set the section scores (paper, tuned; on a field env also the
    # field-searched ones), the last minus the one before it
    cols = {g: ns for g, ns in POLICIES_BY_GAINS.items() if any(n in rows for n in ns)}
    labels = list(cols)
    if len(labels) > 1:
        out += [
            "| control law | " + " | ".join(f"{g}: return" for g in labels)
            + f" | {labels[-1]} minus {labels[-2].removesuffix(' gains')} (means) |",
            "|---|" + "---|" * (len(labels) + 1),
        ]  # fmt: skip
    for i, law in enumerate(PAPER_POLICIES if len(labels) > 1 else ()):
        names = [ns[i] for ns in cols.values()]
        if not all(n in rows for n in names):
            continue
        ret = [rows[n]["mean"]["return"] for n in names]
        out.append(f"| {law} | " + " | ".join(f"{v:.1f}" for v in ret)
                   + f" | {ret[-1] - ret[-2]:+.1f} |")  # fmt: skip
    out += [
        "",
        f"| agent | return | paired difference vs {best} [95% t] [95% bootstrap] | episodes "
        "won | IQM across seeds [95%] | P(agent > best ref) [95%] |",
        "|---|---|---|---|---|---|",
    ]
    for r in js["rows"]:
        if r["kind"] not in ("agent", "agent-aggregate") or r["vs_best_reference"] is None:
            continue
        d, a = r["vs_best_reference"], r.get("across_seeds")
        if r["kind"] == "agent" and a is None and r["interface"]["aggregate"] is not None:
            seeds = "(see the aggregate row)"
            poi = ""
        elif a is None:
            seeds = poi = ""
        elif a["iqm_low"] is None:
            seeds = f"{a['iqm']:.1f} (1 seed: no interval)"
            poi = f"{a['poi']:.2f} (1 seed)"
        else:
            seeds = f"{a['iqm']:.1f} [{a['iqm_low']:.1f}, {a['iqm_high']:.1f}]"
            poi = f"{a['poi']:.2f} [{a['poi_low']:.2f}, {a['poi_high']:.2f}]"
        name = f"**{r['policy']}**" if r["kind"] == "agent-aggregate" else r["policy"]
        out.append(
            f"| {name} | {r['mean']['return']:.1f} | {d['mean']:+.1f} "
            f"{_iv(d, 't_low', 't_high')} {_iv(d, 'boot_low', 'boot_high')} | "
            f"{d['wins']}/{d['n']} | {seeds} | {poi} |"
        )
    return "\n".join(out)


def tuned_table() -> str:
    tj = json.loads((ROOT / "baselines" / "tuned.json").read_text())
    out = [
        f"From `baselines/tuned.json` (`{tj['command']}`; {tj['note']}):",
        "",
        "| task | control law | validation return, paper gains | validation return, tuned |",
        "|---|---|---|---|",
    ]
    other: dict[str, str] = {}  # searches made by another command (the field gain set)
    for task, laws in tj["results"].items():
        for law, r in laws.items():
            cmd = r.get("command", tj["command"])
            if cmd != tj["command"]:
                other[cmd] = r.get("env_id", "?")
            where = f"{task} (`{r['env_id']}`)" if "env_id" in r else task
            out.append(
                f"| {where} | {law} | {r['paper_validation_return']:.1f} "
                f"| {r['validation_return']:.1f} |"
            )
    out += [""] + [f"Rows on `{e}` made by `{c}`." for c, e in sorted(other.items())]
    return "\n".join(out).rstrip()


def _num(v: object, fmt: str = "+.1f") -> str:
    return "n/a" if v is None else format(v, fmt)


def curves(section: str) -> str | None:
    """The learning-curve table and figures of ``section`` (``owmr plot`` outputs in
    docs/benchmark/SECTION/curves/NAME.{json,png}), or None when there are none."""
    d = DOCS / "benchmark" / section / "curves"
    files = sorted(d.glob("*.json")) if d.is_dir() else []
    if not files:
        return None
    out = [
        "| configuration | runs | env steps per run | best mean eval return | final mean eval "
        "return | gain over the last third [95% t across runs] | verdict (margin) |",
        "|---|---|---|---|---|---|---|",
    ]
    refs: dict[str, float] = {}
    for f in files:
        c = json.loads(f.read_text())
        fl = c.get("flatness") or {}
        iv = "" if fl.get("low") is None else f" [{_num(fl['low'])}, {_num(fl['high'])}]"
        flat = fl.get("verdict", "n/a")
        if fl.get("margin") is not None:
            flat += f" (+-{fl['margin']:.1f})"
        out.append(
            f"| {f.stem} | {len(c['runs'])} | {c['timesteps'][-1]} | {max(c['mean']):.1f} "
            f"| {c['mean'][-1]:.1f} | {_num(fl.get('gain'))}{iv} "
            f"(steps {fl.get('from_step', '?')}..{fl.get('to_step', '?')}) | {flat} |"
        )
        refs = c.get("references") or refs
    if refs:
        out += ["", "Reference policies on the same evaluation episodes (`owmr plot`): "
                + ", ".join(f"{k} {v:.1f}" for k, v in sorted(refs.items(), key=lambda kv: -kv[1]))
                + "."]  # fmt: skip
    out += [""] + [f"![learning curve: {f.stem}](benchmark/{section}/curves/{f.stem}.png)"
                   for f in files if f.with_suffix(".png").is_file()]  # fmt: skip
    return "\n".join(out)


def _returns(js: dict, name: str) -> np.ndarray:
    return np.array([e["return"] for e in js["episodes"][name]])


def base_table(js: dict, path: object = "results.json") -> str | None:
    """Each agent configuration (aggregate over its training seeds) against the reference
    controller its residual is added to and against the best reference: mean paired
    difference with its 95 % t interval, median, episodes won, and how much of the mean
    the three worst episodes carry (from the per-episode returns in ``results.json``).
    The configuration's seeds are the aggregate row's ``members`` and its base controller
    their ``interface["controller"]`` (canonical name), matched to the reference row of
    that controller; none ("n/a") for a torque agent, or when the residual's controller
    has gains of its own (``controller_kwargs``) or no reference row is that controller."""
    from agents.stats import paired_difference
    from owmr_gym import controllers

    check_interface(js, path)
    rows = js["rows"]
    by_name = {r["policy"]: r for r in rows}
    refs = {}
    for r in rows:
        if r["kind"] == "controller":
            refs.setdefault(controllers.parse(r["policy"], js["task"]).name, r["policy"])
    best = js["best_reference"]
    b = _returns(js, best)
    out = []
    for agg in (r for r in rows if r["kind"] == "agent-aggregate"):
        members = agg["members"]
        ifaces = []
        for n in members:
            i = by_name[n]["interface"] if n in by_name else None
            if i is None or i.get("aggregate") != agg["policy"]:
                raise ValueError(f"{path}: {n!r} is listed as a member of {agg['policy']!r} "
                                 "but its row does not say it belongs there")  # fmt: skip
            ifaces.append(i)
        ctrls = {i["controller"] for i in ifaces}
        if len(ctrls) != 1:
            raise ValueError(f"{path}: the members of {agg['policy']!r} have different base "
                             f"controllers {sorted(map(str, ctrls))}")  # fmt: skip
        ctrl = ctrls.pop()
        own_gains = any((i.get("env_kwargs") or {}).get("controller_kwargs") for i in ifaces)
        base = refs.get(ctrl) if ctrl is not None and not own_gains else None
        prefix = agg["interface"]["configuration"]
        a = np.mean([_returns(js, n) for n in members], axis=0)
        cells = []
        for ref in (base, best):
            if ref is None:
                cells.append("n/a | | ")
                continue
            d = paired_difference(a, _returns(js, ref))
            med = float(np.median(a - _returns(js, ref)))
            cells.append(f"{d['mean']:+.1f} [{d['t_low']:+.1f}, {d['t_high']:+.1f}] | "
                         f"{med:+.2f} | {d['wins']}/{d['n']}")  # fmt: skip
        worst = np.sort(a - b)[:3]
        out.append(f"| {prefix} | {len(members)} | {base or 'n/a'} | {cells[0]} | {cells[1]} | "
                   f"{worst.sum() / len(a):+.1f} |")  # fmt: skip
    if not out:
        return None
    head = [
        f"Per-episode returns of each configuration (mean over its training seeds) minus "
        f"those of its base controller and of the best reference ({best}); mean [95% t], "
        "median, episodes won; last column: the three worst episodes' share of the mean "
        "difference against the best reference (their sum / episodes).",
        "",
        "| configuration | seeds | base controller | vs base: mean [95% t] | median | won "
        "| vs best ref: mean [95% t] | median | won | 3 worst episodes' share |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    return "\n".join(head + out)


def _best_uncapped(js: dict) -> str:
    """``agents.compare.best_uncapped`` (the best reference without an output cap), here
    without importing the agents package."""
    refs = [r for r in js["rows"] if r["kind"] == "controller" and r.get("gains") != "field-capped"]
    return max(refs, key=lambda r: r["mean"]["return"])["policy"]


def headroom_table(section: str, js: dict) -> str | None:
    """What the field conditions cost the best reference (``docs/benchmark/headroom.py``'s
    ``headroom.json``), or None without one. A file made for another best reference or
    other episodes than this ``results.json``'s is refused (re-run the script)."""
    f = DOCS / "benchmark" / section / "headroom.json"
    if not f.is_file():
        return None
    hr = json.loads(f.read_text())
    base = _best_uncapped(js)
    page = [e["return"] for e in js["episodes"][base]]
    field = hr["returns"]["field"]
    same = (
        hr["policy"] == base
        and hr["env_id"] == js["env_id"]
        and len(field) == len(page)
        and np.allclose(field, page, rtol=1e-9, atol=1e-9)
    )
    if not same:
        raise ValueError(
            f"{f} was computed for {hr['policy']} on other episodes than {section}'s "
            f"results.json (best uncapped reference {base}); re-run "
            "python docs/benchmark/headroom.py"
        )
    out = [
        f"The best reference, **{hr['policy']}**, on the same {hr['episodes']} episodes with "
        f"one field condition removed at a time, and with its torques capped "
        f"(`{hr['command']}`; paired differences against the field env, 95 % t intervals):",
        "",
        "| env | overrides | mean return | minus field | episodes better | median |",
        "|---|---|---|---|---|---|",
        f"| field (as above) | none | {hr['mean_return']['field']:.1f} | | | |",
    ]
    for arm, d in hr["vs_field"].items():
        kw = ", ".join(f"{k}={v}" for k, v in hr["arms"][arm].items())
        out.append(
            f"| {arm} | `{kw}` | {hr['mean_return'][arm]:.1f} | {d['mean']:+.1f} "
            f"[{d['t_low']:+.1f}, {d['t_high']:+.1f}] | {d['wins']} of {d['n']} "
            f"| {d['median']:+.1f} |"
        )
    if "mu" in hr:  # where the slip cost sits: the most slippery floors
        mu = np.asarray(hr["mu"])
        gain = np.asarray(hr["returns"]["rigid wheels"]) - np.asarray(field)
        low = np.argsort(mu)[:10]
        out += [
            "",
            f"The 10 episodes with the most slippery floors (mu {mu[low].min():.2f} to "
            f"{mu[low].max():.2f}) carry {gain[low].sum() / max(gain.sum(), 1e-12):.0%} of the "
            f"rigid wheels' total gain ({gain[low].sum():+.1f} of {gain.sum():+.1f} over "
            f"{len(gain)} episodes).",
        ]
        capped = "capped torque (hindsight)"
        if "caps" in hr and capped in hr["returns"]:
            cg = np.asarray(hr["returns"][capped]) - np.asarray(field)
            rest = np.setdiff1d(np.arange(len(cg)), low)
            out += [
                "",
                f"*Capped torque*: the controller's torques saturated at k x the limit, k in "
                f"{tuple(hr['caps'])}, the best k of each episode chosen with hindsight (an upper "
                "bound for a controller that knows the floor and only lowers its saturation; "
                "k = 1 is the field env, so it never loses). It gains "
                f"{cg[low].mean():+.1f} per episode on those 10 floors and "
                f"{cg[rest].mean():+.1f} on the other {len(rest)}.",
            ]
    sat = hr.get("saturation")
    if sat:
        reach = ", ".join(
            f"{100 * v:.1f} % beyond the reach of a residual of +-{k} x the limit"
            for k, v in sat["beyond_residual_reach"].items()
        )
        out += [
            "",
            f"*Saturation*: the controller's raw torque is beyond the limit on "
            f"{100 * sat['beyond_limit']:.1f} % of its {sat['motor_steps']} motor-steps, {reach} "
            "(the residual mode adds the action before the clip, so there no action changes "
            "the applied torque).",
        ]
    return "\n".join(out)


def _structured_agents(agents: dict, kind: str, s: dict) -> set[str]:
    """The page's aggregates acting through structure ``kind`` around ``s``'s controller."""
    out = set()
    for a, r in agents.items():
        itf = r.get("interface") or {}
        base = s["env_kwargs"]["controller"]
        if itf.get("residual_space") == kind and itf.get("controller") == base:
            out.add(a)
    return out


def structured_table(section: str, js: dict) -> str | None:
    """The agents' structures with a constant action (``docs/benchmark/structured.py``'s
    ``structured.json``), or None without one. A file for another best reference, other
    episodes or other agents than this ``results.json``'s is refused (re-run the script)."""
    f = DOCS / "benchmark" / section / "structured.json"
    if not f.is_file():
        return None
    st = json.loads(f.read_text())
    page = np.array([e["return"] for e in js["episodes"][js["best_reference"]]])
    agents = {r["policy"]: r for r in js["rows"] if r["kind"] == "agent-aggregate"}
    rows = {r["policy"]: r for r in js["rows"]}
    base = rows.get(st.get("base"))
    fresh = (
        st["best_reference"] == js["best_reference"]
        and st["env_id"] == js["env_id"]
        and st["episodes"] == len(page)
        and abs(st["best_reference_return"] - float(page.mean())) <= 1e-9 * max(1, abs(page.mean()))
        and base is not None
        and st["base"] == _best_uncapped(js)
        and all(
            a in agents and abs(v["mean_return"] - agents[a]["mean"]["return"]) <= 1e-6
            for s in st["structures"].values()
            for a, v in s["agents_vs_constant"].items()
        )
        # every aggregate of a structure's space is in the file (none left out silently)
        and all(set(s["agents_vs_constant"]) >= _structured_agents(agents, k, s)
                for k, s in st["structures"].items())
    )  # fmt: skip
    if not fresh:
        raise ValueError(
            f"{f} was computed for another best reference, other episodes or other agents "
            f"than {section}'s results.json; re-run python docs/benchmark/structured.py"
        )
    out = [
        f"The agents' action structures around {st['base']} (the best "
        "reference without an output cap) with the same action on "
        "every motor and step, the constant chosen on the tuning seeds "
        f"{st['tune_seeds'][0]}..{st['tune_seeds'][-1]} (not on these episodes; "
        f"`{st['command']}`). A learned agent of a structure has learned something only "
        "where it beats that structure's constant:",
        "",
        "| structure | constant (chosen) | mean return | vs A (the base): mean [95% t] "
        "| vs best reference: mean [95% t] | won "
        "| agent (its training seeds' mean per episode) | agent vs constant: mean [95% t] | won |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for kind, s in st["structures"].items():
        d = s["vs_best_reference"]
        b = s.get("vs_base", d)
        head = (f"| {kind} | `{s['policy']}` | {s['mean_return']:.1f} | {b['mean']:+.1f} "
                f"[{b['t_low']:+.1f}, {b['t_high']:+.1f}] | {d['mean']:+.1f} "
                f"[{d['t_low']:+.1f}, {d['t_high']:+.1f}] | {d['wins']} of {d['n']} ")  # fmt: skip
        if not s["agents_vs_constant"]:
            out.append(head + "| (none on the page) | | |")
        for label, a in s["agents_vs_constant"].items():
            ci = f"[{a['t_low']:+.1f}, {a['t_high']:+.1f}]"
            out.append(head + f"| {label}: {a['mean_return']:.1f} | {a['mean']:+.1f} {ci} "
                       f"| {a['wins']} of {a['n']} |")  # fmt: skip
    return "\n".join(out)


def sharpness_table(section: str, js: dict) -> str | None:
    """What a residual policy search sees around the best reference
    (``docs/benchmark/sharpness.py``'s ``sharpness.json``), or None without one; a file
    for another best reference or env is refused (re-run the script)."""
    f = DOCS / "benchmark" / section / "sharpness.json"
    if not f.is_file():
        return None
    sh = json.loads(f.read_text())
    if sh["best_reference"] != js["best_reference"] or sh["env_id"] != js["env_id"]:
        raise ValueError(
            f"{f} was measured around {sh['best_reference']} on {sh['env_id']}, not "
            f"{section}'s best reference {js['best_reference']}; re-run "
            "python docs/benchmark/sharpness.py"
        )
    K, M = sh["directions"], sh["episodes"]
    out = [
        f"A linear residual policy a = clip(W o~ + b), o~ the observation normalised as "
        f"VecNormalize does (the zero policy's statistics, clipped at +-10), on top of "
        f"**{sh['best_reference']}** (`{sh['env_kwargs']['controller']}`, the ARS agents' "
        f"interface, `{sh['hyperparams']}`), at W = 0, b = 0 (the reference itself, "
        f"{sh['zero_policy_return']:.1f} on these {M} episodes): {K} random directions "
        f"played with both signs at step nu on the same {M} episodes (`{sh['command']}`). "
        "*cost*: (R+ + R-) / 2 - R0, what exploring at nu costs (negative at a maximum); "
        "*slope*: per direction (R+ - R-) / 2 and its t over the episodes, what a search "
        "step can follow:",
        "",
        "| nu | cost: mean [95% t] | cost per direction: min .. max "
        "| slope: median abs(mean) | slope: median abs(t) | directions with abs(t) > 2 |",
        "|---|---|---|---|---|---|",
    ]
    from scipy.stats import t as student

    q = float(student.ppf(0.975, M - 1))
    for s in sh["steps"].values():
        c, by = s["cost"], s["cost_by_direction"]
        half = q * c["se"]
        slopes = s["slopes"]
        ts = [abs(x["t"]) for x in slopes]
        out.append(
            f"| {s['nu']:g} | {c['mean']:+.2f} [{c['mean'] - half:+.2f}, {c['mean'] + half:+.2f}] "
            f"| {min(by):+.2f} .. {max(by):+.2f} "
            f"| {np.median([abs(x['mean']) for x in slopes]):.2f} | {np.median(ts):.1f} "
            f"| {sum(v > 2 for v in ts)} of {K} |"
        )
    return "\n".join(out)


def main() -> None:
    parts = [(DOCS / "benchmark" / "intro.md").read_text().rstrip()]
    for section, task in SECTIONS:
        if not (DOCS / "benchmark" / section / "results.json").is_file():
            continue
        js = _rows(section)  # ValueError for a results.json without the agent interface
        md = (DOCS / "benchmark" / section / "results.md").read_text()
        body = md.split("\n", 2)[2].strip()  # drop the results.md title line
        body = body.replace("\n## ", "\n#### ")  # its sections sit under this page's ###
        title = js["env_id"].split("/")[-1].rsplit("-", 1)[0]
        parts.append(f"## {title} (`{js['env_id']}`, {js['seeds']} episodes)")
        path = DOCS / "benchmark" / section / "results.json"
        parts.append("### Headline (read from `results.json`)\n\n" + headline(task, js, path))
        bt = base_table(js, path)
        if bt:
            parts.append("### Agents against their base controller (read from `results.json`)"
                         f"\n\n{bt}")  # fmt: skip
        hr = headroom_table(section, js)
        if hr:
            parts.append("### What the field conditions cost the best reference "
                         f"(`docs/benchmark/{section}/headroom.json`)\n\n{hr}")  # fmt: skip
        sb = structured_table(section, js)
        if sb:
            parts.append("### The agents' structures without learning "
                         f"(`docs/benchmark/{section}/structured.json`)\n\n{sb}")  # fmt: skip
        sp = sharpness_table(section, js)
        if sp:
            parts.append("### What a search around the best reference sees "
                         f"(`docs/benchmark/{section}/sharpness.json`)\n\n{sp}")  # fmt: skip
        lc = curves(section)
        if lc:
            parts.append(f"### Learning curves (`docs/benchmark/{section}/curves/`)\n\n{lc}")
        parts.append(f"### Full tables (`docs/benchmark/{section}/results.md`)\n\n" + body)
        figs = "\n".join(f"![{cap}](benchmark/{section}/{f})" for f, cap in FIGURES)
        parts.append("### Figures\n\n" + figs)
    parts.append("## Tuned gains: the search's own validation\n\n" + tuned_table())
    parts.append((DOCS / "benchmark" / "discussion.md").read_text().rstrip())
    (DOCS / "benchmark.md").write_text("\n\n".join(parts) + "\n")
    print(f"wrote {DOCS / 'benchmark.md'}")


if __name__ == "__main__":
    main()
