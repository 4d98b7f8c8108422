"""Charts of the accuracy, stability and finite-size studies (matplotlib, Agg,
PNG).  Drawing only: the numbers come from analysis.accuracy,
analysis.stability, analysis.replicas and the report."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .charts import ENGINE_STYLE, plt, save_figure
from .stability import CATEGORIES, CATEGORY_TEXT

CATEGORY_STYLE = {
    "ok": ("tab:green", "o"), "wrong_flux": ("tab:orange", "D"), "overlap": ("tab:purple", "P"),
    "collapse": ("tab:red", "X"), "stall": ("darkred", "x"), "lost": ("tab:brown", "v"),
    "refused": ("tab:gray", "s"),
    "blowup": ("black", "*"), "timeout": ("tab:pink", "^"), "failed": ("tab:olive", "h"),
    "missing": ("lightgray", "."),
}


def accuracy_chart(table: pd.DataFrame, path: Path, tol: float = 0.05) -> Path:
    """Wall time against |relative error of Q_s| for every engine, one chart.
    table: engine, label, role, wall_time_s, rel_error, rel_error_err, pareto.
    The Pareto front of each engine is joined by a line; the band |e| <= tol
    is shaded; the reference sits at its own relative error bar."""
    fig, ax = plt.subplots(figsize=(8.5, 5))
    done = table[np.isfinite(table["rel_error"]) & np.isfinite(table["wall_time_s"])]
    for engine, g in done.groupby("engine"):
        style = ENGINE_STYLE.get(engine, dict(marker="^", label=engine))
        color = style.get("color")
        ax.errorbar(g["wall_time_s"], g["rel_error"].abs(), yerr=g["rel_error_err"], ls="none",
                    capsize=3, marker=style["marker"], color=color, mfc="none",
                    label=style["label"])
        front = g[g["pareto"].astype(bool)].sort_values("wall_time_s")
        ax.plot(front["wall_time_s"], front["rel_error"].abs(), color=color, lw=1.2,
                marker=style["marker"], ls="-", label=f"{engine}: Pareto front")
        for _, r in g.iterrows():
            ax.annotate(r["label"] if r["role"] != "reference" else "reference",
                        (r["wall_time_s"], abs(r["rel_error"])), fontsize=6,
                        xytext=(4, 3), textcoords="offset points", color=color)
    ax.axhspan(0, tol, color="tab:green", alpha=0.08, label=f"within {tol:.0%}")
    ax.set_xscale("log")
    ax.set_xlabel("wall time / s (summary.json wall_time_s)")
    ax.set_ylabel("|Q_s / Q_s,ref - 1|")
    ax.set_title("speed against accuracy (one setting changed from the reference)")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=7)
    return save_figure(fig, path)


def _axis_positions(values) -> tuple[dict, list]:
    """Evenly spaced positions for the sorted distinct values of one axis."""
    distinct = sorted(set(values), key=lambda v: (isinstance(v, str), v))
    return {v: k for k, v in enumerate(distinct)}, distinct


def guard_segments(cells: dict) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """The edges between grid cells whose flag differs: cells maps (i, j) grid
    positions to True (the guard acts), False or None (unknown, no edge);
    returns line segments ((x0, x1), (y0, y1)) on the cell boundaries."""
    segments = []
    for (i, j), flag in cells.items():
        if flag is None:
            continue
        right, up = cells.get((i + 1, j)), cells.get((i, j + 1))
        if right is not None and right != flag:
            segments.append(((i + 0.5, i + 0.5), (j - 0.5, j + 0.5)))
        if up is not None and up != flag:
            segments.append(((i - 0.5, i + 0.5), (j + 0.5, j + 0.5)))
    return segments


def stability_chart(table: pd.DataFrame, path: Path, guards: dict | None = None) -> Path:
    """One panel per engine: the grid's two settings as axes (evenly spaced,
    labelled with their values), each point's outcome by colour and marker.
    table: engine, x_key, y_key, x, y, category, and optionally guard (True
    where the project's own guard acts, False where not, None unknown): the
    cells where it acts are shaded and the boundary is drawn dashed, labelled
    with guards[engine] (a short text)."""
    engines = sorted(table["engine"].unique()) if len(table) else []
    fig, axes = plt.subplots(1, max(1, len(engines)), figsize=(6.5 * max(1, len(engines)), 4.8),
                             squeeze=False)
    used = set()
    for ax, engine in zip(axes[0], engines):
        g = table[table["engine"] == engine]
        xpos, xs = _axis_positions(g["x"])
        ypos, ys = _axis_positions(g["y"])
        for cat in CATEGORIES:
            sel = g[g["category"] == cat]
            if not len(sel):
                continue
            used.add(cat)
            color, marker = CATEGORY_STYLE[cat]
            ax.scatter([xpos[v] for v in sel["x"]], [ypos[v] for v in sel["y"]], s=160,
                       c=color, marker=marker, edgecolors="k", linewidths=0.5)
        ax.set_xticks(range(len(xs)), [f"{v:g}" if isinstance(v, float) else str(v)
                                       for v in xs])
        ax.set_yticks(range(len(ys)), [f"{v:g}" if isinstance(v, float) else str(v)
                                       for v in ys])
        if "guard" in g.columns:
            cells = {(xpos[x], ypos[y]): (None if flag is None or flag != flag else bool(flag))
                     for x, y, flag in zip(g["x"], g["y"], g["guard"])}
            for (i, j), flag in cells.items():
                if flag:
                    ax.add_patch(plt.Rectangle((i - 0.5, j - 0.5), 1, 1, color="0.9", zorder=0))
            for (sx, sy) in guard_segments(cells):
                ax.plot(sx, sy, color="k", ls="--", lw=1.5)
            if any(v for v in cells.values()):
                ax.plot([], [], color="k", ls="--", lw=1.5, label="shaded, beyond the dashed "
                        "line: " + (guards or {}).get(engine, "the project's guard acts"))
                ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), fontsize=7,
                          frameon=False)
        ax.set_xlim(-0.5, len(xs) - 0.5)
        ax.set_ylim(-0.5, len(ys) - 0.5)
        ax.set_xlabel(g["x_key"].iloc[0])
        ax.set_ylabel(g["y_key"].iloc[0])
        ax.set_title(f"stability map, {engine}")
        ax.grid(alpha=0.3)
    if not engines:
        axes[0][0].text(0.5, 0.5, "no stability runs", ha="center", va="center")
    handles = [plt.Line2D([], [], ls="none", marker=CATEGORY_STYLE[c][1], color=CATEGORY_STYLE[c][0],
                          markeredgecolor="k", markersize=9, label=CATEGORY_TEXT[c])
               for c in CATEGORIES if c in used]
    if handles:
        fig.legend(handles=handles, loc="lower center", ncol=min(5, len(handles)), fontsize=8,
                   bbox_to_anchor=(0.5, -0.16))
    return save_figure(fig, path)


def finite_size_chart(points: pd.DataFrame, path: Path) -> Path:
    """Q_s per unit width against the box width (left) and the bed depth in
    grain layers (right), a row per profile (their fluxes differ by orders of
    magnitude), one series per engine, with the replica counts beside the
    points and rings around points left out.
    points: engine, profile, series ('width' or 'depth'), x, Q_s, Q_s_err,
    n_replicas, excluded."""
    profiles = sorted(points["profile"].unique()) or [""]
    fig, axes = plt.subplots(len(profiles), 2, figsize=(12, 4.2 * len(profiles)),
                             squeeze=False, layout="constrained")
    for row, profile in zip(axes, profiles):
        for ax, series, xlabel in ((row[0], "width", "box width L / d"),
                                   (row[1], "depth", "bed depth / grain layers (N / L)")):
            g = points[(points["series"] == series) & (points["profile"] == profile)]
            for engine, s in g.groupby("engine"):
                s = s.sort_values("x")
                style = ENGINE_STYLE.get(engine, dict(marker="^", label=engine))
                used = s["excluded"].fillna("") == ""
                ax.errorbar(s["x"], s["Q_s"], yerr=np.where(np.isfinite(s["Q_s_err"]),
                                                             s["Q_s_err"], 0.0),
                            color=style.get("color"), marker=style["marker"], capsize=3,
                            label=engine)
                ax.plot(s["x"][~used], s["Q_s"][~used], ls="none", marker="o", ms=12,
                        mfc="none", color="0.4")
                for _, r in s.iterrows():
                    ax.annotate(f"{int(r['n_replicas'])}", (r["x"], r["Q_s"]), fontsize=6,
                                xytext=(4, 4), textcoords="offset points",
                                color=style.get("color"))
            if series == "width" and len(g):
                ax.set_xscale("log")
                ax.set_xticks(sorted(g["x"].unique()), [f"{v:g}" for v in sorted(g["x"].unique())])
                ax.set_xticks([], minor=True)
            ax.set_ylim(bottom=0)
            ax.set_xlabel(xlabel)
            ax.set_ylabel("Q_s / (m / t0 d)")
            what = "box width" if series == "width" else "bed depth"
            ax.set_title(f"{profile}: saturated flux against {what}")
            ax.legend(fontsize=7)
    fig.text(0.01, -0.02, "Numbers beside the points: replicas (beds) averaged; grey rings: "
             "points left out (not saturated or bed exhausted).", fontsize=7)
    return save_figure(fig, path)
