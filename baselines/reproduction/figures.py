"""PNG figures laid out like Fig. 3 (a)-(e) and Fig. 4 (a)-(e), plus the other IFC readings.

(a)-(c) overlay the motion controller alone, with the IFC fed the true f (at the
previous torque), with the IFC fed the eq. (7) estimate and, when run, with the IFC fed
the true f at the current torque; the panels below are f_cs without the IFC and with
each reading, per wheel (F1, F2, F3 dash-dotted, dashed, solid as in the paper).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .claims import pair_names
from .metrics import posture_error
from .runner import TASKS

__all__ = ["figures", "pareto_figure"]

_LABEL = {
    "": "without IFC",
    "+ifc": "with IFC, true f (previous tau)",
    "+ifc-est": "with IFC, eq. (7) f",
    "+ifc-now": "with IFC, true f (current tau)",
}
_LINE = {"": "-.", "+ifc": "-", "+ifc-est": "--", "+ifc-now": ":"}


def figures(
    res: dict[tuple[str, str, str], Any],
    out: Path,
    dt: float | dict[tuple[str, str], float] | None = None,
) -> list[str]:
    """One figure per (task, plant) present in ``res`` ((plant, task, controller) ->
    (trajectory, metrics)); returns the file names written to ``out``. ``dt``: the
    control period of the runs, for the title (a float, or per (plant, task); default:
    the metrics' ``dt``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    names = []
    styles = ["-.", "--", "-"]
    plants = list(dict.fromkeys(k[0] for k in res))
    for plant in plants:
        for task, axis in (("regulation", 0), ("tracking", 1)):
            base, _ = pair_names(task, "measured")
            runs = {s: res.get((plant, task, base + s)) for s in _LABEL}
            runs = {s: r[0] for s, r in runs.items() if r is not None and r[0] is not None}
            if "" not in runs or len(runs) < 2:
                continue
            ref = TASKS[task].reference()
            fig, axs = plt.subplots(3 + len(runs), 1, figsize=(7, 2.3 * (3 + len(runs))),
                                    sharex=True)  # fmt: skip
            for s, tr in runs.items():
                kw = {"label": _LABEL[s]}
                h = tr.t[1] - tr.t[0]
                if task == "regulation":
                    axs[0].plot(tr.t, np.linalg.norm(tr.xi_dot[:, :2], axis=-1), _LINE[s], **kw)
                    axs[1].plot(tr.t, tr.xi_dot[:, 2], _LINE[s], **kw)
                    axs[2].plot(tr.t[1:], tr.energy_index, _LINE[s], **kw)
                else:
                    e = posture_error(tr, ref)
                    axs[0].plot(tr.t, e[:, 0], _LINE[s], **kw)
                    axs[1].plot(tr.t, e[:, 2], _LINE[s], **kw)
                    axs[2].plot(tr.t[1:], np.cumsum(tr.energy_index) * h, _LINE[s], **kw)
            if task == "regulation":
                labels = ("(a) v [m/s]", "(b) theta' [rad/s]", "(c) tau^T tau")
                comp = "X"
            else:
                labels = ("(a) x - x_r [m]", "(b) theta - theta_r [rad]", "(c) int tau^T tau dt")
                comp = "Y"
            for ax, lb in zip(axs[:3], labels, strict=True):
                ax.set_ylabel(lb)
            axs[0].legend(loc="upper right", fontsize=7)
            # the tracking transient's first steps reach hundreds of N: clip (d)-(f) to the
            # range after 10 s (the peaks are in the tables) so that they stay readable
            tr0 = runs[""]
            k10 = int(np.searchsorted(tr0.t[1:], 10.0))
            k10 = k10 if k10 < len(tr0.tau) else 0
            lim = max(np.max(np.abs(tr.f_cs[k10:, axis::3])) for tr in runs.values())
            for ax, (s, tr), tag in zip(axs[3:], runs.items(), "defg", strict=False):
                for i in range(tr.f_cs.shape[1] // 3):
                    ax.plot(tr.t[1:], tr.f_cs[:, 3 * i + axis], styles[i % 3], label=f"F{i + 1}")
                ax.set_ylabel(f"({tag}) {_LABEL[s]}\nf_cs {comp} [N]", fontsize=8)
                if task == "tracking":
                    ax.set_ylim(-1.2 * lim - 1e-9, 1.2 * lim + 1e-9)
                    ax.set_title("axis clipped to the range after t = 10 s", fontsize=7)
                ax.legend(loc="upper right", fontsize=7)
            axs[-1].set_xlabel("t [s]")
            h = dt.get((plant, task)) if isinstance(dt, dict) else dt
            if h is None:
                h = res[(plant, task, base)][1].get("dt")
            per = f", control period {h:g} s" if h is not None else ""
            fig.suptitle(f"{task} ({'Fig. 3' if task == 'regulation' else 'Fig. 4'} layout), "
                         f"{plant} plant, dead zone{per}")  # fmt: skip
            fig.tight_layout()
            name = f"{task}_{plant}.png"
            fig.savefig(out / name, dpi=80)
            plt.close(fig)
            names.append(name)
    return names


def pareto_figure(
    sweep: list[dict[str, float]], points: dict[str, tuple[float, float]], out: Path
) -> str:
    """Internal force against energy index: the lambda sweep and ``points``
    (label -> (energy integral, f_cs integral) over the sweep's horizon)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot([r["energy_integral"] for r in sweep], [r["f_cs_integral"] for r in sweep], "o-",
            label="null-space allocation (lambda sweep)")  # fmt: skip
    for r in sweep:
        ax.annotate(f"{r['lam']:g}", (r["energy_integral"], r["f_cs_integral"]), fontsize=7)
    for (label, (e, f)), mk in zip(points.items(), "s^vD<>", strict=False):
        ax.plot(e, f, mk, label=label)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(f"int tau^T tau dt (first {sweep[0]['duration']:g} s)")
    ax.set_ylabel("int ||f_cs|| dt [N s]")
    ax.set_title("regulation, full plant: internal force vs energy index")
    ax.legend(fontsize=7)
    fig.tight_layout()
    name = "pareto_regulation_full.png"
    fig.savefig(out / name, dpi=80)
    plt.close(fig)
    return name
