"""The report section 'Grain statistics' (analysis.grain_stats) of a sweep:
table grainstats.csv, figures figures/grains_*.png and the text.

Order of ``grain_section``: pick the finished runs of the grains study
([study.grains]) whose folders hold snapshots (the flux-law runs' snapshots
serve their bed-exhaustion check, other studies' snapshots those studies);
for each, the end of the transient t_sat of its
Q(t) (analysis.saturation) starts the statistics window, then
GrainStatistics.compute on its snapshots (``grain_statistics``); then the
tables, the figures (one velocity-PDF
chart per cross-code pair, the mode shares, the waiting times, the
segregation of beds with two size classes) and the text.
"""
from __future__ import annotations

import math
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.grain_charts import (mode_share_chart, segregation_chart, velocity_pdf_chart,
                                   waiting_time_chart)
from analysis.grain_stats import GrainStatistics
from analysis.saturation import detect_saturation

from ..bed import bed_surface_height
from ..results import has_snapshots, read_params, read_summary, read_timeseries, \
    run_snapshots, write_atomic
from ..scene import scene_from_dict
from .markdown import md_table

GRAIN_STUDIES = ("grains",)


def grain_statistics(folder: Path, stats: GrainStatistics | None = None,
                     t_min: float = 0.0, snapshots: list | None = None) -> GrainStatistics:
    """GrainStatistics computed on a run folder: its snapshots, the box width
    of its scene and the bed surface its fluid used (summary.json); y_s of
    each snapshot from pycoupling.bed.bed_surface_height."""
    stats = GrainStatistics() if stats is None else stats
    summary = read_summary(folder) or {}
    if "scene" not in summary:
        raise ValueError(f"{folder}: no summary.json with the run's scene")
    scene = scene_from_dict(summary["scene"])
    y_s = summary.get("bed_surface_height", summary.get("bed_surface"))
    snaps = run_snapshots(folder) if snapshots is None else snapshots
    # in 3D, y_s from the plane's solid fraction over the span (bed_surface_height)
    surface = partial(bed_surface_height, depth=scene.depth) if scene.is_3d else bed_surface_height
    return stats.compute(snaps, scene.width, None if y_s is None else float(y_s), t_min,
                         surface_height=surface)


def _t_min(folder: Path, t_last: float) -> tuple[float, str]:
    """The transient's end from Q(t), or half the run when it is not found."""
    try:
        ts = read_timeseries(folder)
        t_sat = detect_saturation(ts["t"].to_numpy(), ts["flux"].to_numpy()).t_sat
    except Exception:  # noqa: BLE001 - a broken series: fall back below
        t_sat = math.nan
    if math.isfinite(t_sat) and t_sat < t_last:
        return float(t_sat), "t_sat"
    return 0.5 * t_last, "half"


def grain_table(out: Path, table: pd.DataFrame):
    """(rows frame, {folder: computed GrainStatistics}) of the runs described
    in the module notes."""
    out = Path(out)
    rows, computed = [], {}
    study = table["study"] if "study" in table else pd.Series("", index=table.index)
    pick = table[(table["state"] == "done") & study.fillna("").isin(GRAIN_STUDIES)]
    for _, r in pick.iterrows():
        folder = out / "runs" / r["folder"]
        if not has_snapshots(folder):
            continue
        row = {"folder": r["folder"], "engine": r["engine"], "profile": r["profile"],
               "u_star": r["u_star"], "study": r.get("study", ""), "pair_key": r["pair_key"]}
        try:
            scene = (read_params(folder) or read_summary(folder) or {})["scene"]
            row["size_distribution"] = scene["grains"]["size_distribution"]
            snaps = run_snapshots(folder)
            t_min, how = _t_min(folder, max(s.t for s in snaps))
            g = grain_statistics(folder, t_min=t_min, snapshots=snaps)
            row.update(g.summary_row())
            row["t_min_from"] = how
            computed[r["folder"]] = g
        except Exception as exc:  # noqa: BLE001 - one broken run must not stop the report
            row["error"] = f"{type(exc).__name__}: {exc}"
        rows.append(row)
    return pd.DataFrame(rows), computed


def _label(r) -> str:
    bed = "" if r.get("size_distribution") in ("polydisperse", None) else f" {r['size_distribution']}"
    return f"{r['engine']} {r['profile']} u*={r['u_star']:g}{bed}"


def grain_section(out: str | Path, table: pd.DataFrame, fig_dir: Path) -> list[str]:
    """Markdown lines of the section (heading included); writes grainstats.csv
    and the figures."""

    out = Path(out)
    frame, computed = grain_table(out, table)
    lines = ["## Grain statistics", ""]
    if not len(frame):
        return lines + ["No finished run left snapshots (set run.snapshot_interval > 0, as "
                        "the [study.grains] table of the default sweep does).", ""]
    write_atomic(out / "grainstats.csv", frame.to_csv(index=False, float_format="%.6g"))
    g0 = next(iter(computed.values()), GrainStatistics())
    lines += [
        "From the grain snapshots of the runs that wrote them (table `grainstats.csv`; "
        "definitions in `analysis/grain_stats.py`). A grain is *moving* when its speed "
        f"exceeds {g0.moving_speed:g} sqrt(g d). A *hop* is a spell of consecutive "
        "snapshots in which it moves; the hop is *saltation* when the grain's centre rises "
        f"more than {g0.saltation_height:g} d above the bed surface y_s (re-measured on "
        "each snapshot) at some snapshot of the hop, else *creep* (motion in contact "
        "with the bed: rolling, sliding, hops that never clear the surface grains). The "
        "shares are of all mobile grains (rest + creep + saltation = 1), averaged over the "
        "snapshots from t_min, the end of the Q(t) transient (or half the run when none "
        "is found). A *waiting time* is a rest between two hops of one grain, from "
        "consecutive snapshots: the snapshot interval is its resolution (shorter rests and "
        "hops are missed). Velocity PDFs pool v_x and v_y of the moving grains over the "
        "window, normalised to unit area.", ""]
    ok = frame
    if "error" in frame:
        ok = frame[frame["error"].isna()]
        for _, r in frame[frame["error"].notna()].iterrows():
            lines.append(f"- `runs/{r['folder']}`: statistics failed: {r['error'][:300]}")
        lines.append("")
    if not len(ok):
        return lines
    ok = ok.assign(study=ok["study"].fillna(""))
    ok = ok.assign(label=[_label(r) for _, r in ok.iterrows()]).sort_values(
        ["study", "profile", "u_star", "size_distribution", "engine"])
    lines += ["### Transport modes and waiting times", ""]
    lines.append(md_table(ok, ["label", "t_min", "n_snapshots", "share_rest", "share_creep",
                               "share_saltation", "saltation_of_moving", "n_waits",
                               "wait_mean", "wait_median", "hop_mean", "snapshot_interval"],
                          ["run", "t_min", "snapshots", "rest", "creep", "saltation",
                           "saltation / moving", "rests", "mean wait", "median wait",
                           "mean hop", "resolution"]))
    lines += ["### Velocities of moving grains", ""]
    lines.append(md_table(ok, ["label", "n_moving_samples", "vx_mean", "vx_std", "vx_skewness",
                               "vx_kurtosis", "vy_mean", "vy_std", "vy_skewness",
                               "vy_kurtosis"],
                          ["run", "samples", "<v_x>", "sd v_x", "skew v_x", "kurt v_x",
                           "<v_y>", "sd v_y", "skew v_y", "kurt v_y"]))
    seg = ok[ok["segregation_index"].notna()]
    lines += ["### Size segregation", "",
              "Mean centre height <y> above the base of the rough bottom (y = 0) and mean "
              "height above y_s per size class ('small' and 'large' about the middle of the "
              "size range: the two sizes of a bidisperse bed, the two halves of a "
              "polydisperse one). Segregation index S = 2 (<y>_large - <y>_small) / "
              "(<y>_large + <y>_small): S > 0 large grains on top, 0 mixed; S at t = 0 is the "
              "deposited bed's, S over the window is its mean from t_min.", ""]
    lines.append(md_table(seg, ["label", "mean_y_small", "mean_y_large", "mean_h_small",
                                "mean_h_large", "initial_segregation_index",
                                "segregation_index"],
                          ["run", "<y> small", "<y> large", "<h> small", "<h> large",
                           "S at t = 0", "S over the window"]))
    figures = []
    for key, group in ok.groupby("pair_key", sort=False):
        first = group.iloc[0]
        name = f"grains_pdf_{first['profile']}_u{first['u_star']:g}_{first['size_distribution']}" \
               f"{'_' + first['study'] if first['study'] else ''}_{key[-6:]}"
        pdfs = [(r["label"], computed[r["folder"]].velocity_pdf) for _, r in group.iterrows()]
        figures.append((f"velocity PDFs, {first['profile']} u*={first['u_star']:g} "
                        f"{first['size_distribution']}",
                        velocity_pdf_chart(pdfs, fig_dir / f"{name}.png",
                                           f"{first['profile']} u*={first['u_star']:g}")))
    series = [(r["label"], computed[r["folder"]].mode_series, r["t_min"])
              for _, r in ok.iterrows()]
    figures.append(("transport modes", mode_share_chart(series, fig_dir / "grains_modes.png",
                                                        "shares in saltation and creep")))
    waits = [(r["label"], computed[r["folder"]].waiting_times, r["snapshot_interval"])
             for _, r in ok.iterrows()]
    figures.append(("waiting times", waiting_time_chart(waits, fig_dir / "grains_waits.png",
                                                        "waiting times between hops")))
    if len(seg):
        segs = [(r["label"], computed[r["folder"]].segregation_series) for _, r in seg.iterrows()
                if r["size_distribution"] == "bidisperse"] or \
               [(r["label"], computed[r["folder"]].segregation_series) for _, r in seg.iterrows()]
        figures.append(("size segregation", segregation_chart(
            segs, fig_dir / "grains_segregation.png", "segregation index")))
    for caption, path in figures:
        lines += [f"![{caption}]({path.relative_to(out)})", ""]
    return lines
