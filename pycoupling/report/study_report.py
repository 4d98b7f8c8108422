"""The report sections of the accuracy, stability and finite-size studies
(pycoupling.studies): tables accuracy.csv, stability.csv and finitesize.csv,
figures figures/accuracy.png, figures/stability.png and
figures/finitesize.png, and the text.

Order of ``study_sections``: the study points from plan.json (each naming its
run and its reference run by hash), the saturation analysis of each finished
study run (its summary's, pycoupling.report.runs), then the accuracy section
(analysis.accuracy), the stability section (analysis.stability: each run's
outcome measured from its summary's error_type, its Q_s against its
reference's and, where it left snapshots, the largest overlap of its last
one; the error bars those of the flux-law points, the reference's replicas
giving the bed-to-bed scatter; the line where the project's own guard would
stop a run) and the finite-size section (Q_s per unit width against the box
width and the bed depth, each point the mean over its replicas).
"""
from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from analysis.accuracy import AGREE_Z, TOLERANCE, accuracy_table, engine_sentence
from analysis.replicas import combine_replicas, replica_points
from analysis.stability import (CATEGORY_TEXT, OVERLAP_LIMIT, WRONG_FLUX_FRACTION,
                                WRONG_FLUX_Z, classify_outcome, max_overlap)
from analysis.study_charts import accuracy_chart, finite_size_chart, stability_chart

from ..bed import read_bed
from ..liggghts.deck import MAX_TIMESTEP_RATIO, timestep_ratio
from ..results import BED_FILE, read_params, read_summary, run_snapshots, write_atomic
from ..scene import scene_from_dict
from ..sweepplan import SweepPlan
from .markdown import md_table
from .runs import saturation_table

#: the finite-size study's tolerance: the default sweep's box and bed are the
#: smallest whose Q_s lies within it of the largest's
SIZE_TOLERANCE = 0.05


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
                       reason=r.get("reason", ""), profile=r["profile"],
                       exclude=r.get("exclude", ""), duration=r.get("duration", math.nan))
        else:
            row.update(folder="", state="missing", wall_time_s=math.nan, Q_s=math.nan,
                       Q_s_err=math.nan, saturated=False, reason="", profile="",
                       exclude="not run", duration=math.nan)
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


GUARD_TEXT = {
    "liggghts": f"in the shaded cells the project's time-step check (dt above "
                f"{MAX_TIMESTEP_RATIO:.3g} of the shortest expected contact, "
                "liggghts.timestep_check, on by default) would refuse the run; here it is off",
    "edmd": "in the shaded cells edmd.tc <= edmd.collapse_interval: the TC model leaves "
            "quick repeat collisions dissipative, and the engine's collapse check (a "
            "dissipative collision within collapse_interval of the grain's last) may stop "
            "the run"}


GUARD_LABEL = {"liggghts": "the time-step check would refuse (off here)",
               "edmd": "tc <= collapse_interval: the collapse check is armed"}


def guard_of(engine: str, folder: Path) -> tuple[bool | None, float]:
    """Whether the project's own guard would stop (LIGGGHTS: refuse) the run in
    `folder`, or may stop it (edmd: its collapse check is armed), and the
    number it decides on: dt over the shortest expected contact, or tc over
    collapse_interval; (None, nan) when the run's scene or bed is missing."""
    try:
        scene = scene_from_dict((read_params(folder) or read_summary(folder) or {})["scene"])
        if engine == "liggghts":
            ratio = timestep_ratio(scene, read_bed(folder / BED_FILE))
            return bool(ratio > MAX_TIMESTEP_RATIO), float(ratio)
        if engine == "edmd":
            ratio = scene.edmd.tc / scene.edmd.collapse_interval
            return bool(ratio <= 1.0), float(ratio)
    except (KeyError, OSError, ValueError):
        pass
    return None, math.nan


def reference_estimates(frame: pd.DataFrame, runs: pd.DataFrame) -> dict:
    """{reference hash: ReplicaMean of the reference run and its finished
    replicas (role 'replica')} (analysis.replicas.combine_replicas)."""
    out = {}
    for ref_hash in frame["reference_hash"].unique():
        q, e = [], []
        if ref_hash in runs.index and runs.loc[ref_hash]["state"] == "done":
            q.append(float(runs.loc[ref_hash]["Q_s"]))
            e.append(float(runs.loc[ref_hash]["Q_s_err"]))
        reps = frame[(frame["reference_hash"] == ref_hash) & (frame["role"] == "replica")
                     & (frame["state"] == "done")].drop_duplicates("hash")
        q += [float(v) for v in reps["Q_s"]]
        e += [float(v) for v in reps["Q_s_err"]]
        keep = [k for k, v in enumerate(q) if math.isfinite(v)]
        if keep:
            out[ref_hash] = combine_replicas([q[k] for k in keep], [e[k] for k in keep])
    return out


def _stability_section(out: Path, frame: pd.DataFrame, runs: pd.DataFrame,
                       fig_dir: Path) -> list[str]:
    refs = reference_estimates(frame, runs)
    rows = []
    for _, p in frame.iterrows():
        folder = out / "runs" / p["folder"]
        summary = read_summary(folder) if p["folder"] else None
        ref_hash = p["reference_hash"]
        est = refs.get(ref_hash)
        width = math.nan
        overlap = math.nan
        if summary and summary.get("status") == "ok":
            width = float((summary.get("scene") or {}).get("box", {}).get("width") or math.nan)
            overlap = snapshot_overlap(folder, width) if math.isfinite(width) else math.nan
        is_ref = p["hash"] == ref_hash
        bed = est.bed_scatter if est is not None and est.n >= 2 else 0.0
        bed = bed if math.isfinite(bed) else 0.0
        q_err = math.hypot(float(p["Q_s_err"]), bed) if math.isfinite(p["Q_s_err"]) \
            else math.nan
        judged = est is not None and not is_ref and p["role"] != "replica"
        outcome = classify_outcome(summary, p["Q_s"], q_err,
                                   est.mean if judged else math.nan,
                                   est.error if judged else math.nan, overlap)
        if is_ref and outcome["category"] == "ok":
            outcome["detail"] = "the reference of its row"
        elif p["role"] == "replica" and outcome["category"] == "ok":
            outcome["detail"] = "the reference settings on another bed"
        guard, guard_ratio = guard_of(p["engine"], folder) if p["folder"] else (None, math.nan)
        rows.append({**p.to_dict(), "max_overlap": overlap, "is_reference": is_ref,
                     "Q_s_err_with_beds": q_err, "bed_scatter": bed,
                     "ref_Q_s": est.mean if est is not None else math.nan,
                     "ref_Q_s_err": est.error if est is not None else math.nan,
                     "ref_replicas": est.n if est is not None else 0,
                     "guard": guard, "guard_ratio": guard_ratio, **outcome})
    table = pd.DataFrame(rows)
    write_atomic(out / "stability.csv", table.to_csv(index=False, float_format="%.6g"))
    pts = table[table["role"] == "point"]
    chart = stability_chart(pts, fig_dir / "stability.png", guards=GUARD_LABEL)
    lines = ["## Where methods fail", "",
             "A grid of two settings per engine; each point's outcome is measured: a failed "
             "run by the type of the error its engine raised (inelastic collapse, a stalled "
             "clock, overlap, lost grains, blow-up, wall-clock timeout; 'refused' is "
             "the project's own time-step check before LIGGGHTS starts, dt above 1/8 of the "
             "shortest expected contact, which this study switches off where its sweep "
             "file says liggghts.timestep_check = false, so that LIGGGHTS' own outcome is "
             "measured), a finished one by its largest "
             f"overlap in its last snapshot (above {OVERLAP_LIMIT:g} d: 'large overlap') and "
             "by its Q_s against the reference settings at the same point ('wrong flux': "
             f"more than {WRONG_FLUX_Z:g} error bars of the difference and "
             f"{WRONG_FLUX_FRACTION:.0%} apart). The error bars are those of the flux-law "
             "points: the reference is the mean over its runs on several beds (`ref "
             "replicas`), and the bed-to-bed scatter they show is added to each point's "
             "own error (`bed scatter`). The dashed line on the map bounds where the "
             "project's own guard acts: " + "; ".join(f"{e}: {GUARD_TEXT[e]}" for e in
                                            sorted(pts["engine"].unique()) if e in GUARD_TEXT)
             + ". Table: `stability.csv`.", ""]
    for engine, g in pts.groupby("engine"):
        counts = g["category"].value_counts()
        text = ", ".join(f"{CATEGORY_TEXT[c]} {n}" for c, n in counts.items())
        guarded = g[g["guard"] == True]  # noqa: E712 - None is unknown
        lines.append(f"- **{engine}** ({g['x_key'].iloc[0]} against {g['y_key'].iloc[0]}, "
                     f"{len(g)} points): {text}. The guard would act at {len(guarded)} "
                     "points" + (": " + ", ".join(f"{CATEGORY_TEXT[c]} {n}" for c, n in
                                                  guarded["category"].value_counts().items())
                                 if len(guarded) else "") + ".")
        for cat in ("collapse", "stall", "refused", "lost", "overlap", "blowup", "wrong_flux",
                    "timeout", "failed"):
            sel = g[g["category"] == cat]
            if len(sel):
                lines.append(f"  {CATEGORY_TEXT[cat]}: " + "; ".join(
                    f"`{r['label']}`" for _, r in sel.iterrows()))
    lines += ["", md_table(table.sort_values(["engine", "y", "x"]),
                           ["engine", "label", "role", "category", "wall_time_s", "Q_s",
                            "Q_s_err_with_beds", "ref_Q_s", "ref_Q_s_err", "ref_replicas",
                            "guard", "max_overlap", "detail"],
                           ["engine", "settings", "role", "outcome", "wall s", "Q_s",
                            "err (with beds)", "Q_s ref", "err", "ref replicas", "guard acts",
                            "max overlap / d", "detail"]),
              f"![stability map]({chart.relative_to(out)})", ""]
    return lines


def size_table(frame: pd.DataFrame, tol: float = SIZE_TOLERANCE) -> pd.DataFrame:
    """The finite-size points: per (engine, profile, series, x) the mean Q_s over
    the replicas that count (analysis.replicas.replica_points), and its ratio to
    the largest x of the series with both errors propagated (the boxes' beds are
    independent); within: |ratio - 1| <= tol; shown: |ratio - 1| + 2 err <= tol."""
    runs = frame.drop_duplicates(["hash", "role"]).rename(columns={"role": "series"})
    if not len(runs):
        return pd.DataFrame()
    pts = replica_points(runs, keys=("engine", "profile", "series", "x"))
    pts["ratio"] = math.nan
    pts["ratio_err"] = math.nan
    for _, g in pts.groupby(["engine", "profile", "series"]):
        big = g.loc[g["x"].idxmax()]
        for i, r in g.iterrows():
            if big["Q_s"] and math.isfinite(big["Q_s"]):
                ratio = r["Q_s"] / big["Q_s"]
                pts.loc[i, "ratio"] = ratio
                pts.loc[i, "ratio_err"] = abs(ratio) * math.hypot(
                    r["Q_s_err"] / r["Q_s"] if r["Q_s"] else math.inf, big["Q_s_err"] / big["Q_s"])
    pts["within"] = [bool(abs(r - 1) <= tol) if math.isfinite(r) else None for r in pts["ratio"]]
    pts["shown"] = [bool(abs(r - 1) + 2 * e <= tol) if math.isfinite(r) and math.isfinite(e)
                    else None for r, e in zip(pts["ratio"], pts["ratio_err"])]
    return pts


def _size_sentence(pts: pd.DataFrame, tol: float = SIZE_TOLERANCE) -> list[str]:
    """Per engine and profile: the smallest box width and bed depth whose Q_s lies
    within tol of the largest's, from the points that count."""
    lines = []
    for (engine, profile), g in pts.groupby(["engine", "profile"]):
        parts = []
        for series, what, unit in (("width", "box width", " d"), ("depth", "bed depth",
                                                                  " layers")):
            s = g[g["series"] == series].sort_values("x")
            if len(s) < 2:
                continue
            big = s.iloc[-1]
            if big["excluded"]:
                parts.append(f"the largest {what} ({big['x']:g}{unit}) does not count "
                             f"({big['excluded']}): no comparison")
                continue
            smaller = s.iloc[:-1]
            ok = smaller[(smaller["excluded"] == "") & (smaller["within"] == True)]  # noqa: E712
            if not len(ok):
                parts.append(f"no smaller {what} is within {tol:.0%} of the largest "
                             f"({big['x']:g}{unit}) among those that count")
                continue
            r = ok.iloc[0]
            parts.append(f"the smallest {what} within {tol:.0%} of the largest "
                         f"({big['x']:g}{unit}) is {r['x']:g}{unit}: ratio {r['ratio']:.3f} "
                         f"+- {r['ratio_err']:.2g}"
                         + (" (shown: its error bar fits inside)" if r["shown"] else
                            " (at its central value; its error bar is wider than the margin)"))
        if parts:
            lines.append(f"- **{engine}, {profile}**: " + "; ".join(parts) + ".")
    return lines


def _size_section(out: Path, frame: pd.DataFrame, fig_dir: Path) -> list[str]:
    pts = size_table(frame)
    write_atomic(out / "finitesize.csv", pts.to_csv(index=False, float_format="%.6g"))
    lines = ["## Finite size: box width and bed depth", "",
             "Q_s per unit width at one u* per profile, against the box width L (at the "
             "bed depth of the flux-law runs) and against the bed depth in grain layers "
             "(N / L, at the smallest width), each point the mean over its replicas "
             "(beds of other seeds) with the flux-law points' error bars; runs that are not "
             "saturated or whose bed is exhausted do not count. `ratio`: Q_s over the "
             "largest of its series. Table: `finitesize.csv`.", ""]
    if not len(pts):
        return lines + ["(no finite-size runs)", ""]
    lines += _size_sentence(pts) + [""]
    lines.append(md_table(pts.sort_values(["profile", "engine", "series", "x"]),
                          ["engine", "profile", "series", "x", "Q_s", "Q_s_err", "n_replicas",
                           "n_runs", "ratio", "ratio_err", "within", "excluded"],
                          ["engine", "profile", "series", "L / d or layers", "Q_s", "err",
                           "replicas", "runs", "ratio", "err", f"within {SIZE_TOLERANCE:.0%}",
                           "left out"]))
    chart = finite_size_chart(pts, fig_dir / "finitesize.png")
    lines += [f"![finite size]({chart.relative_to(out)})", ""]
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
    size = _frame(points, runs, "size")
    if len(size):
        lines += _size_section(out, size, fig_dir)
    return lines
