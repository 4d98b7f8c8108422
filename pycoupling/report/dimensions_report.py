"""The report section '2D against 3D' of a sweep with both quasi-2D and 3D runs
(the shipped sweep `3d`): table dimensions.csv, the text and the chart
figures/dimensions.png.

Order of ``dimension_section``: read each finished run's dimensions and bed
surface y_s from its folder (params.json's scene, summary.json); pair, for
each engine, fluid profile and u*, its 2D and 3D runs (``compare_dimensions``);
then the table, the cost of each dimension and the text.  A sweep whose runs
are all of one dimension gets no section.

The comparison is of Q_s per unit width, per d of span in both: the quasi-2D
flux is per slab of one d, the 3D flux is divided by the span D.  Several runs
of one point (beds of other seeds) are pooled by their mean, with the larger
of the propagated error bar and the standard error of their scatter, so that
a bed-to-bed scatter that one run's error bar misses is not hidden.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.charts import dimensions_chart

from ..results import read_params, read_summary, write_atomic
from .markdown import fmt, md_table

#: the dimensions differ at a point when |Q_3D - Q_2D| exceeds this many sigma
DIFFERENCE_Z = 2.0
COLUMNS = ["engine", "fluid_profile", "u_star", "n_2d", "Q_2d", "Q_2d_err", "y_s_2d", "n_3d",
           "Q_3d", "Q_3d_err", "y_s_3d", "ratio", "ratio_err", "z", "differ",
           "all_saturated", "wall_time_2d_s", "wall_time_3d_s"]


def pooled(q: np.ndarray, err: np.ndarray) -> tuple[float, float]:
    """Mean of the runs' Q_s and its error: the larger of sqrt(sum err^2)/n
    and std(q)/sqrt(n) (module notes)."""
    q, err = np.asarray(q, float), np.asarray(err, float)
    n = len(q)
    propagated = math.sqrt(float(np.sum(err ** 2))) / n
    scatter = float(np.std(q, ddof=1)) / math.sqrt(n) if n > 1 else 0.0
    return float(np.mean(q)), max(propagated, scatter)


def compare_dimensions(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per (engine, fluid_profile, u_star) that has finished runs in
    both dimensions.  `runs`: finished runs with columns engine,
    fluid_profile, u_star, dimensions, Q_s, Q_s_err, saturated, y_s,
    wall_time_s.  Returns COLUMNS: the pooled Q_s of each dimension, their
    bed surfaces (mean y_s), the ratio Q_3D / Q_2D with its error, z the
    difference in sigma, differ (|z| > DIFFERENCE_Z) and the wall times."""
    rows = []
    for (engine, fluid, u), g in runs.groupby(["engine", "fluid_profile", "u_star"]):
        two, three = g[g["dimensions"] == 2], g[g["dimensions"] == 3]
        if not len(two) or not len(three):
            continue
        q2, e2 = pooled(two["Q_s"], two["Q_s_err"])
        q3, e3 = pooled(three["Q_s"], three["Q_s_err"])
        sigma = math.hypot(e2, e3)
        z = (q3 - q2) / sigma if sigma > 0 else math.nan
        if q2 != 0 and q3 != 0:
            ratio = q3 / q2
            ratio_err = abs(ratio) * math.hypot(e2 / q2, e3 / q3)
        else:
            ratio, ratio_err = math.nan, math.nan
        rows.append({"engine": engine, "fluid_profile": fluid, "u_star": float(u),
                     "n_2d": len(two), "Q_2d": q2, "Q_2d_err": e2,
                     "y_s_2d": float(two["y_s"].mean()), "n_3d": len(three), "Q_3d": q3,
                     "Q_3d_err": e3, "y_s_3d": float(three["y_s"].mean()), "ratio": ratio,
                     "ratio_err": ratio_err, "z": z,
                     "differ": bool(abs(z) > DIFFERENCE_Z) if math.isfinite(z) else None,
                     "all_saturated": bool(g["saturated"].astype(bool).all()),
                     "wall_time_2d_s": float(two["wall_time_s"].sum()),
                     "wall_time_3d_s": float(three["wall_time_s"].sum())})
    frame = pd.DataFrame(rows, columns=COLUMNS)
    return frame.sort_values(["fluid_profile", "engine", "u_star"]).reset_index(drop=True)


def run_dimensions(out: Path, sat: pd.DataFrame) -> pd.DataFrame:
    """The finished runs of the saturation table with their dimensions (from
    params.json, 2 when the scene has none) and bed surface y_s (summary)."""
    rows = []
    for _, r in sat[sat["state"] == "done"].iterrows():
        folder = Path(out) / "runs" / r["folder"]
        scene = (read_params(folder) or {}).get("scene") or {}
        summary = read_summary(folder) or {}
        y_s = summary.get("bed_surface_height", summary.get("bed_surface"))
        rows.append({**r.to_dict(), "dimensions": int(scene.get("box", {}).get("dimensions", 2)),
                     "y_s": math.nan if y_s is None else float(y_s)})
    return pd.DataFrame(rows, columns=list(sat.columns) + ["dimensions", "y_s"])


def dimension_section(out: Path, sat: pd.DataFrame) -> list[str]:
    """'## 2D against 3D' (module notes), or nothing for a sweep of one dimension.
    Writes dimensions.csv."""
    runs = run_dimensions(out, sat)
    if runs["dimensions"].nunique() < 2:
        return []
    table = compare_dimensions(runs)
    write_atomic(Path(out) / "dimensions.csv", table.to_csv(index=False))
    lines = ["## 2D against 3D", "",
             "Q_s per unit width (per d of span: per slab of one d in quasi-2D, the 3D flux "
             "divided by its span D) at the same u*, engine and fluid, on beds of the same "
             "depth (y_s: the mean bed surface of each dimension's runs). Several runs of a "
             "point are pooled (mean; error the larger of the propagated one and the "
             f"scatter's). `differ`: |Q_3D - Q_2D| > {DIFFERENCE_Z:g} sigma. Table: "
             "`dimensions.csv`.", "",
             "On a 3D deposition bed the event-driven grains compact the bed and lower its "
             "surface under the fixed fluid more than LIGGGHTS' do (hard grains have no static "
             "friction), which lowers edmd's 3D flux against LIGGGHTS'. On beds that edmd "
             "relaxed first (`bed.relax`) the engines' 3D fluxes agreed over 40 t0; over "
             "longer runs edmd's relaxed beds give way too, more slowly (the project's "
             "docs/results.md, '3D runs', has the measurements).", ""]
    lines.append(md_table(table, ["engine", "fluid_profile", "u_star", "Q_2d", "Q_2d_err",
                                  "y_s_2d", "Q_3d", "Q_3d_err", "y_s_3d", "ratio", "ratio_err",
                                  "differ", "all_saturated"],
                          ["engine", "profile", "u*", "Q 2D", "err", "y_s 2D", "Q 3D", "err",
                           "y_s 3D", "3D / 2D", "err", "differ", "all saturated"]))
    cost = runs.groupby(["engine", "dimensions"])["wall_time_s"].agg(["sum", "count"])
    lines += ["Cost (wall time of the finished runs, as the sweep ran them):", ""]
    for (engine, dim), c in cost.iterrows():
        lines.append(f"- {engine}, {dim}D: {fmt(c['sum'])} s for {int(c['count'])} runs "
                     f"({fmt(c['sum'] / c['count'])} s a run)")
    lines.append("")
    if not len(table):
        lines += ["No point has finished runs in both dimensions yet.", ""]
        return lines
    figures = Path(out) / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    dimensions_chart(table, figures / "dimensions.png")
    lines += ["![Q_s per d of span, quasi-2D and 3D](figures/dimensions.png)", ""]
    return lines
