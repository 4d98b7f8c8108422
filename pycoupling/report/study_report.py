"""The report sections of the accuracy and stability studies
(pycoupling.studies): tables accuracy.csv and stability.csv, figures
figures/accuracy.png and figures/stability.png, and the text.

Order of ``study_sections``: the study points from plan.json (each naming its
run and its reference run by hash), the saturation analysis of each finished
study run (analysis.saturation), then the accuracy section (analysis.accuracy)
and the stability section (analysis.stability: each run's outcome measured
from its summary's error_type, its Q_s against its reference's and, where it
left snapshots, the largest overlap of its last one).
"""
from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from analysis.accuracy import AGREE_Z, TOLERANCE, accuracy_table, engine_sentence
from analysis.stability import (CATEGORY_TEXT, OVERLAP_LIMIT, WRONG_FLUX_FRACTION,
                                WRONG_FLUX_Z, classify_outcome, max_overlap)
from analysis.study_charts import accuracy_chart, stability_chart

from ..results import read_summary, run_snapshots, write_atomic
from ..sweepplan import SweepPlan
from .markdown import md_table
from .runs import saturation_table


def _runs_frame(out: Path, table: pd.DataFrame, points: pd.DataFrame) -> pd.DataFrame:
    """The saturation analysis of the runs the points name, indexed by hash."""
    hashes = set(points["hash"]) | set(points["reference_hash"])
    sub = table[table["hash"].isin(hashes)]
    if not len(sub):
        return pd.DataFrame(columns=["hash", "folder", "state", "wall_time_s", "Q_s", "Q_s_err",
                                     "saturated"]).set_index("hash")
    return saturation_table(out, sub).drop_duplicates("hash").set_index("hash")


def _frame(points: pd.DataFrame, runs: pd.DataFrame, study: str) -> pd.DataFrame:
    rows = []
    for _, p in points[points["study"] == study].iterrows():
        row = p.to_dict()
        row["reference_folder"] = runs.loc[p["reference_hash"]]["folder"] \
            if p["reference_hash"] in runs.index else ""
        if p["hash"] in runs.index:
            r = runs.loc[p["hash"]]
            row.update(folder=r["folder"], state=r["state"], wall_time_s=r["wall_time_s"],
                       Q_s=r["Q_s"], Q_s_err=r["Q_s_err"], saturated=bool(r["saturated"]),
                       reason=r.get("reason", ""))
        else:
            row.update(folder="", state="missing", wall_time_s=math.nan, Q_s=math.nan,
                       Q_s_err=math.nan, saturated=False, reason="")
        rows.append(row)
    return pd.DataFrame(rows)


def snapshot_overlap(folder: Path, width: float) -> float:
    """Largest overlap of the last snapshot of a run folder (nan without one)."""
    try:
        snaps = run_snapshots(folder)
    except Exception:  # noqa: BLE001 - no or unreadable snapshots: not measured
        return math.nan
    if not snaps:
        return math.nan
    s = snaps[-1]
    return max_overlap(s.x, s.y, s.diameter, width, s.fixed)


def _accuracy_section(out: Path, frame: pd.DataFrame, fig_dir: Path) -> list[str]:
    table = accuracy_table(frame)
    write_atomic(out / "accuracy.csv", table.to_csv(index=False, float_format="%.6g"))
    chart = accuracy_chart(table, fig_dir / "accuracy.png")
    lines = ["## Speed against accuracy", "",
             "One setting (or one listed group) changed at a time from a converged reference "
             "run of each engine, same scene, bed and u*. Relative error e = Q_s / Q_s,ref - 1 "
             "with both error bars propagated; wall time from each run's summary.json. A "
             f"setting does not change the answer when |e| <= {AGREE_Z:g} sigma_e; it is "
             f"within {TOLERANCE:.0%} when |e| <= {TOLERANCE:.0%} (and *shown* so when "
             f"|e| + {AGREE_Z:g} sigma_e <= {TOLERANCE:.0%}). The Pareto front (no other "
             "setting is both cheaper and more accurate) is joined by a line. Replicas are the "
             "reference settings on beds of other seeds: Q_ref is then the mean of the reference "
             "and its replicas, and their scatter (one run's standard deviation) is added to "
             "every run's error bar, since one run's autocorrelation error misses the slow "
             "bursts of transport of a small box. Table: "
             "`accuracy.csv`.", ""]
    for engine in sorted(table["engine"].unique()):
        lines += ["- " + engine_sentence(table, engine)]
    lines += ["", md_table(table.sort_values(["engine", "wall_time_s"]),
                           ["engine", "label", "role", "state", "wall_time_s", "Q_s",
                            "Q_s_err", "saturated", "Q_ref", "rel_error", "rel_error_err",
                            "agrees", "accurate", "pareto"],
                           ["engine", "settings", "role", "state", "wall s", "Q_s", "err",
                            "saturated", "Q_ref", "rel. error", "err", "same answer",
                            "within 5%", "Pareto"]),
              f"![speed against accuracy]({chart.relative_to(out)})", ""]
    return lines


def _stability_section(out: Path, frame: pd.DataFrame, runs: pd.DataFrame,
                       fig_dir: Path) -> list[str]:
    rows = []
    for _, p in frame.iterrows():
        folder = out / "runs" / p["folder"]
        summary = read_summary(folder) if p["folder"] else None
        ref_hash = p["reference_hash"]
        ref = runs.loc[ref_hash] if ref_hash in runs.index else None
        ref_ok = ref is not None and ref["state"] == "done"
        width = math.nan
        overlap = math.nan
        if summary and summary.get("status") == "ok":
            width = float((summary.get("scene") or {}).get("box", {}).get("width") or math.nan)
            overlap = snapshot_overlap(folder, width) if math.isfinite(width) else math.nan
        is_ref = p["hash"] == ref_hash
        outcome = classify_outcome(
            summary, p["Q_s"], p["Q_s_err"],
            ref["Q_s"] if ref_ok and not is_ref else math.nan,
            ref["Q_s_err"] if ref_ok and not is_ref else math.nan, overlap)
        if is_ref and outcome["category"] == "ok":
            outcome["detail"] = "the reference of its row"
        rows.append({**p.to_dict(), "max_overlap": overlap, "is_reference": is_ref,
                     "ref_Q_s": ref["Q_s"] if ref_ok else math.nan, **outcome})
    table = pd.DataFrame(rows)
    write_atomic(out / "stability.csv", table.to_csv(index=False, float_format="%.6g"))
    chart = stability_chart(table[table["role"] == "point"], fig_dir / "stability.png")
    lines = ["## Where methods fail", "",
             "A grid of two settings per engine; each point's outcome is measured: a failed "
             "run by the type of the error its engine raised (inelastic collapse, a stalled "
             "clock, overlap, lost grains, blow-up, wall-clock timeout; 'refused' is "
             "LIGGGHTS' check before it starts, dt above 1/8 of the shortest expected "
             "contact), a finished one by its largest "
             f"overlap in its last snapshot (above {OVERLAP_LIMIT:g} d: 'large overlap') and "
             "by its Q_s against the reference settings at the same point ('wrong flux': "
             f"more than {WRONG_FLUX_Z:g} error bars of the difference and "
             f"{WRONG_FLUX_FRACTION:.0%} apart). The flux criterion uses each run's own "
             "error bar, which misses the scatter between runs on different beds (see the "
             "replicas of the accuracy study): a 'wrong flux' close to the reference settings "
             "may be that scatter; far from them (soft grains) it is not. Table: "
             "`stability.csv`.", ""]
    pts = table[table["role"] == "point"]
    for engine, g in pts.groupby("engine"):
        counts = g["category"].value_counts()
        text = ", ".join(f"{CATEGORY_TEXT[c]} {n}" for c, n in counts.items())
        lines.append(f"- **{engine}** ({g['x_key'].iloc[0]} against {g['y_key'].iloc[0]}, "
                     f"{len(g)} points): {text}.")
        for cat in ("collapse", "stall", "refused", "lost", "overlap", "blowup", "wrong_flux",
                    "timeout", "failed"):
            sel = g[g["category"] == cat]
            if len(sel):
                lines.append(f"  {CATEGORY_TEXT[cat]}: " + "; ".join(
                    f"`{r['label']}`" for _, r in sel.iterrows()))
    lines += ["", md_table(table.sort_values(["engine", "y", "x"]),
                           ["engine", "label", "role", "category", "wall_time_s", "Q_s",
                            "Q_s_err", "ref_Q_s", "max_overlap", "detail"],
                           ["engine", "settings", "role", "outcome", "wall s", "Q_s", "err",
                            "Q_s ref", "max overlap / d", "detail"]),
              f"![stability map]({chart.relative_to(out)})", ""]
    return lines


def study_sections(out: str | Path, table: pd.DataFrame, plan: SweepPlan,
                   fig_dir: str | Path | None = None) -> list[str]:
    """Markdown lines of the accuracy and stability sections (empty without
    those studies); writes their tables and figures (module notes).  table:
    the report's collected runs (pycoupling.report.sweep_report.collect)."""
    out = Path(out)
    fig_dir = Path(fig_dir) if fig_dir is not None else out / "figures"
    points = plan.points
    if not len(points):
        return []
    runs = _runs_frame(out, table, points)
    lines = []
    acc = _frame(points, runs, "accuracy")
    if len(acc):
        lines += _accuracy_section(out, acc, fig_dir)
    stab = _frame(points, runs, "stability")
    if len(stab):
        lines += _stability_section(out, stab, runs, fig_dir)
    return lines
