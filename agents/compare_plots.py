"""``owmr compare``'s figures: energy index per policy, the traces over time, and the
internal-force / energy plane with the Pareto front and readable labels.

matplotlib is imported only here, when a figure is drawn.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .compare import CompareResult, Row, pareto_front

__all__ = ["make_plots", "pareto_plot"]

#: a row's colour: by kind, and a reference controller's by its gain set
KIND_COLORS = {
    "controller": "tab:blue",
    "null-space": "tab:gray",
    "agent": "tab:red",
    "agent-aggregate": "darkred",
}
GAIN_COLORS = {"tuned": "tab:green", "field-tuned": "tab:olive", "field-capped": "tab:cyan"}


def _color(r: Row) -> str:
    return GAIN_COLORS.get(r.gains, KIND_COLORS[r.kind])


def _mean_series(traces: list[dict[str, np.ndarray]], key: str, cumulative: bool, dt: float):
    T = max(len(t["t"]) for t in traces)
    a = np.full((len(traces), T), np.nan)
    for i, tr in enumerate(traces):
        v = np.asarray(tr[key], dtype=float)
        a[i, : len(v)] = np.cumsum(v) * dt if cumulative else v
    with np.errstate(all="ignore"):
        return (np.arange(1, T + 1)) * dt, np.nanmean(a, axis=0)


def make_plots(res: CompareResult, out: Path) -> list[Path]:
    """The five benchmark figures (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    rows = [r for r in res.rows]
    task = res.task
    # 1. energy index per policy
    fig, ax = plt.subplots(figsize=(8, 0.35 * len(rows) + 1.5))
    y = np.arange(len(rows))
    m = np.array([r.mean["energy_index"] for r in rows])
    lo = np.array([r.ci95["energy_index"][0] for r in rows])
    hi = np.array([r.ci95["energy_index"][1] for r in rows])
    lo = np.where(np.isfinite(lo), np.maximum(lo, 0.05 * m), m)  # energy >= 0: log axis
    hi = np.where(np.isfinite(hi), hi, m)
    ax.barh(
        y,
        m,
        xerr=np.vstack([m - lo, hi - m]),
        color=[_color(r) for r in rows],
        alpha=0.8,
        capsize=3,
    )
    ax.set_yticks(y, [r.label for r in rows], fontsize=8)
    ax.invert_yaxis()
    ax.set_xscale("log")
    ax.set_xlabel("energy index ∫ τᵀτ dt [N² m² s] (mean, 95% CI)")
    ax.set_title(f"{task}: energy index per policy")
    fig.tight_layout()
    files.append(out / "energy_index.png")
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    # time series: every non-sweep policy, plus the sweep's two ends
    sweep = [r for r in rows if r.kind == "null-space"]
    shown = [r for r in rows if r.kind in ("controller", "agent")]
    if sweep:
        shown += [sweep[0]] + ([sweep[-1]] if len(sweep) > 1 else [])
    dt = None
    for key, cum, fname, ylabel in (
        ("energy_index", True, "cumulative_energy.png", "∫₀ᵗ τᵀτ dt [N² m² s]"),
        ("f_cs_norm", False, "internal_force.png", "‖f_cs‖ [N]"),
        ("posture_error_norm", False, "posture_error.png", "‖posture error‖ [m, rad]"),
    ):
        fig, ax = plt.subplots(figsize=(8, 4.5))
        for r in shown:
            tr = res.results[r.name].traces
            if dt is None:
                dt = float(tr[0]["t"][0])  # first recorded time = one control period
            t, v = _mean_series(tr, key, cum, dt)
            ls = "--" if r.kind == "null-space" else ("-" if r.kind == "controller" else "-.")
            ax.plot(t, v, ls, label=r.label, lw=1.3)
        ax.set_xlabel("t [s]")
        ax.set_ylabel(ylabel)
        if key != "energy_index":
            ax.set_yscale("log")
        ax.set_title(f"{task}: {ylabel.split(' [')[0]} (mean over episodes)")
        ax.legend(fontsize=7, ncol=2)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        files.append(out / fname)
        fig.savefig(files[-1], dpi=110)
        plt.close(fig)

    # 5. internal-force / energy plane with the Pareto front of the sweep
    files.append(pareto_plot(rows, task, out / "pareto.png"))
    return files


def _spread(
    pts: np.ndarray, sizes: np.ndarray, box: tuple[float, float, float, float], h: float
) -> np.ndarray:
    """Label positions (k, 2) (lower-left corners, display pixels) for markers at ``pts``
    (k, 2), label sizes ``sizes`` (k, 2) [px]: for each label the nearest free spot on rings
    of growing radius around its marker (8 directions), inside ``box`` (x0, y0, x1, y1) and
    overlapping no label placed before it; labels of crowded markers are placed first."""
    m = 0.45 * h  # every marker is an obstacle too
    placed: list[tuple[float, float, float, float]] = [(x - m, y - m, x + m, y + m) for x, y in pts]
    out = np.empty_like(pts)
    crowd = np.array([np.sum(np.hypot(*(pts - p).T) < 4 * h) for p in pts])
    angles = np.deg2rad([45, 0, 90, 135, 315, 180, 270, 225])
    for i in np.argsort(-crowd, kind="stable"):
        w, hh = sizes[i]
        best = pts[i] + np.array([0.5 * h, 0.5 * h])
        done = False
        for rad in h * np.arange(0.6, 12.0, 0.8):
            for ang in angles:
                cx, cy = pts[i] + rad * np.array([np.cos(ang), np.sin(ang)])
                x0 = cx if np.cos(ang) >= -1e-9 else cx - w  # the label extends away
                y0 = cy if np.sin(ang) >= -1e-9 else cy - hh
                if x0 < box[0] or y0 < box[1] or x0 + w > box[2] or y0 + hh > box[3]:
                    continue
                if any(
                    x0 < q[2] and q[0] < x0 + w and y0 < q[3] and q[1] < y0 + hh for q in placed
                ):
                    continue
                best, done = np.array([x0, y0]), True
                break
            if done:
                break
        placed.append((best[0], best[1], best[0] + w, best[1] + hh))
        out[i] = best
    return out


def pareto_plot(rows: Sequence[Row], task: str, path: Path) -> Path:
    """The internal-force / energy plane: every policy a small marker with its number, the
    numbers spread so that no two overlap (a leader line to the marker when moved), the
    names in the legend; the null-space sweep with its Pareto front."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    marks = {"controller": "s", "agent": "^", "agent-aggregate": "*"}
    sweep = [r for r in rows if r.kind == "null-space"]
    others = [r for r in rows if r.kind != "null-space"]
    fig, ax = plt.subplots(figsize=(11, 6))
    if sweep:
        P = np.array([[r.mean["internal_force_integral"], r.mean["energy_index"]] for r in sweep])
        ax.plot(
            P[:, 0], P[:, 1], "o-", color="tab:gray", ms=3, lw=0.8, label="null-space sweep (λ)"
        )
        front = pareto_front(P)
        ax.plot(P[front, 0], P[front, 1], "-", color="k", lw=2, label="Pareto front of the sweep")
    texts: list[tuple[str, float, float, str]] = []
    for i, r in enumerate(others, 1):
        x, yv = r.mean["internal_force_integral"], r.mean["energy_index"]
        color = _color(r)
        ax.plot(x, yv, marks[r.kind], color=color, ms=6, label=f"{i}: {r.label}")
        texts.append((str(i), x, yv, color))
    texts += [
        (f"λ={r.lam:g}", *p, "dimgray") for r, p in zip(sweep, P if sweep else [], strict=True)
    ]
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("internal force ∫ ‖f_cs‖ dt [N s]")
    ax.set_ylabel("energy index ∫ τᵀτ dt [N² m² s]")
    ax.set_title(f"{task}: internal force vs energy (means over episodes)")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    if texts:
        xy = np.array([[t[1], t[2]] for t in texts])
        ax.set_xlim(xy[:, 0].min() / 3, xy[:, 0].max() * 3)  # room for the labels
        ax.set_ylim(xy[:, 1].min() / 3, xy[:, 1].max() * 3)
        fig.canvas.draw()
        px = ax.transData.transform(xy)
        fs = 7.0
        fpx = fs * fig.dpi / 72
        sizes = np.array([[0.62 * fpx * len(t[0]) + 2, 1.25 * fpx] for t in texts])
        bb = ax.get_window_extent()
        anchors = _spread(px, sizes, (bb.x0, bb.y0, bb.x1, bb.y1), 1.4 * fpx)
        inv = ax.transData.inverted()
        for (label, x, yv, color), p0, p1 in zip(texts, px, anchors, strict=True):
            far = np.hypot(*(p1 - p0)) > 1.6 * fpx
            ax.annotate(
                label,
                (x, yv),
                xytext=tuple(inv.transform(p1)),
                textcoords="data",
                ha="left",
                va="bottom",
                fontsize=fs,
                color=color,
                arrowprops={"arrowstyle": "-", "lw": 0.5, "color": color} if far else None,
            )
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ----------------------------------------------------------------------------- CLI
