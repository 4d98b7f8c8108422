"""The report section 'Why the engines differ' of a sweep, from the points of
its [study.matched] and [study.hard_limit] (pycoupling.crosscode) in
plan.json and their run folders: tables verdict.csv, verdict_beds.csv,
hard_limit.csv, timestep_check.csv, matched.csv, grains_matched.csv, compaction.csv; figures
figures/hard_limit.png, figures/matched_ratio.png, figures/grains_matched_*.png.

Order of ``crosscode_section``:
1. the points of both studies, each with its run's saturation analysis
   (analysis.saturation: Q_s and its error over [t_sat, end]) by hash, over
   the run's planned length (pycoupling.report.runs.at_planned_length: the
   flux-law runs that the studies share may have been continued, the
   studies' own runs are not; a ratio of runs of 480 and 120 t0 would mix
   transients with plateaus);
2. per point of [study.hard_limit] (a profile at one u*): the verdict
   (analysis.crosscode.why_they_differ: the three ratios and the factors,
   bed by bed, then over beds) and the time-step checks;
3. [study.matched]: the flux-law pairs with the matched edmd run beside,
   their error bars widened by the bed-to-bed scatter that the verdict of
   the same profile measured;
4. the grain statistics of the snapshot runs (analysis.grain_stats, over
   each run's last `window` t0);
5. the beds' compaction over the hard-limit runs with a final snapshot
   (pycoupling.results.bed_compaction);
6. tables, figures and text.  Every finished run counts, saturated or not
   (120 t0 runs of this box rarely reach n_eff = 20); the scatter between
   beds is what makes the error bars honest, and the tables say how many
   runs were saturated.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.crosscode import (bed_scatter_fraction, ratio, timestep_check, why_they_differ,
                                widened)
from analysis.hard_limit import extrapolate_hard_limit
from analysis.crosscode_charts import hard_limit_chart, matched_ratio_chart
from analysis.grain_charts import mode_share_chart, velocity_pdf_chart
from analysis.replicas import CONFIDENCE, combine_replicas

from ..crosscode import (CROSSCODE_STUDIES, HARD_LIMIT, LIGGGHTS, MATCHED, MATCHED_VARIANT,
                         OWN, PAIR, REPLICA, SNAPSHOTS, TIMESTEP)
from ..results import bed_compaction, has_snapshots, read_summary, write_atomic
from ..sweepplan import SweepPlan
from .grain_report import grain_statistics
from .markdown import fmt, md_table
from .runs import at_planned_length, saturation_table

#: causes of a difference that this section does not measure (named when one is left)
NOT_MEASURED = (
    "the part of LIGGGHTS' binary impacts that no Walton rule reproduces (its tangential "
    "spring reverses the contact point at small angles: RMS residual 0.22 in beta for the "
    "matched rule, pycoupling/matches/liggghts.toml)",
    "lasting contacts in the bed: soft spheres carry static force networks and roll on "
    "each other, hard grains only approximate them by TC-elastic chatter and sleeping",
    "the event-driven shortcuts (sleeping grains, the drag updates every edmd.dt_drag, the "
    "TC model's t_c), unless an edmd variant of the study measured them",
    "the time step of the shortest LIGGGHTS contacts, unless its check passed")


def _runs(out: Path, table: pd.DataFrame, hashes: set) -> pd.DataFrame:
    sub = table[table["hash"].isin(hashes)]
    if not len(sub):
        return pd.DataFrame(columns=["folder", "state", "Q_s", "Q_s_err", "saturated",
                                     "wall_time_s", "duration"]).rename_axis("hash")
    # one length for every run: the flux-law runs that the studies share are
    # continued by the sweep, the studies' own runs are not
    return at_planned_length(out, saturation_table(out, sub)).drop_duplicates("hash") \
        .set_index("hash")


def point_frame(out: Path, table: pd.DataFrame, plan: SweepPlan) -> pd.DataFrame:
    """One row per cross-code point: its plan.json fields, its settings
    (profile, u_star and the rest) and its run's state, Q_s, Q_s_err,
    saturated, wall time and folder."""
    points = plan.points[plan.points["study"].isin(CROSSCODE_STUDIES)]
    runs = _runs(out, table, set(points["hash"]) | set(points["reference_hash"]))
    rows = []
    for _, p in points.iterrows():
        settings = json.loads(p["settings"])
        row = {**p.to_dict(), "profile": settings.pop("profile"),
               "u_star": float(settings.pop("u_star")), "extra": settings}
        r = runs.loc[p["hash"]] if p["hash"] in runs.index else None
        row.update(folder=r["folder"] if r is not None else "",
                   state=r["state"] if r is not None else "missing",
                   Q_s=float(r["Q_s"]) if r is not None and r["state"] == "done" else math.nan,
                   Q_s_err=float(r["Q_s_err"]) if r is not None and r["state"] == "done"
                   else math.nan,
                   saturated=bool(r["saturated"]) if r is not None else False,
                   wall_time_s=float(r["wall_time_s"]) if r is not None else math.nan)
        rows.append(row)
    return pd.DataFrame(rows)


def _interval(r) -> str:
    if not math.isfinite(r["value"]):
        return "-"
    text = f"{r['value']:.3g} ± {r['error']:.2g}"
    if math.isfinite(r["lo"]):
        text += f" [{r['lo']:.3g}, {r['hi']:.3g}]"
    return text


def verdicts(frame: pd.DataFrame) -> dict:
    """{(profile, u_star): (Verdict, t_scene, timestep checks frame, counts)}
    of the points of [study.hard_limit]; counts: (runs planned, finished,
    saturated), each run once."""
    out = {}
    hl = frame[frame["study"] == HARD_LIMIT]
    for (profile, u), g in hl.groupby(["profile", "u_star"], sort=False):
        lig = g[(g["engine"] == LIGGGHTS) & (g["role"] == REPLICA)]
        edmd = g[g["engine"] == "edmd"]
        scene_hashes = set(edmd["reference_hash"])
        t_scene = lig[lig["hash"].isin(scene_hashes)]["x"]
        t_scene = float(t_scene.iloc[0]) if len(t_scene) else float(lig["x"].iloc[0])
        lig_runs = pd.DataFrame({"seed": lig["y"].astype(int), "t_contact": lig["x"].astype(float),
                                 "Q_s": lig["Q_s"], "Q_s_err": lig["Q_s_err"]})
        edmd_runs = pd.DataFrame({"seed": edmd["y"].astype(int), "variant": edmd["label"],
                                  "Q_s": edmd["Q_s"], "Q_s_err": edmd["Q_s_err"]})
        verdict = why_they_differ(edmd_runs, lig_runs, t_scene)
        checks = []
        by_hash = lig.set_index("hash")
        timestep = g[g["role"] == TIMESTEP].assign(
            fraction=lambda f: [e.get("liggghts.timestep_fraction") for e in f["extra"]])
        for (t, fraction), c in timestep.groupby(["x", "fraction"], sort=True):
            ref = by_hash.reindex(c["reference_hash"])
            pairs = pd.DataFrame({"Q_ref": ref["Q_s"].to_numpy(float),
                                  "Q_ref_err": ref["Q_s_err"].to_numpy(float),
                                  "Q_s": c["Q_s"].to_numpy(float),
                                  "Q_s_err": c["Q_s_err"].to_numpy(float)})
            reference = ref["extra"].dropna()
            checks.append({"profile": profile, "u_star": u, "t_contact": float(t),
                           "reference_fraction": reference.iloc[0].get(
                               "liggghts.timestep_fraction") if len(reference) else None,
                           "timestep_fraction": fraction,
                           "Q_ref_mean": float(np.nanmean(pairs["Q_ref"])) if
                           pairs["Q_ref"].notna().any() else math.nan,
                           "Q_s_mean": float(np.nanmean(pairs["Q_s"])) if
                           pairs["Q_s"].notna().any() else math.nan,
                           **timestep_check(pairs)})
        once = g.drop_duplicates("hash")
        counts = (len(once), int((once["state"] == "done").sum()), int(once["saturated"].sum()))
        out[(profile, u)] = (verdict, t_scene, pd.DataFrame(checks), counts)
    return out


def _verdict_text(profile: str, u: float, verdict, t_scene: float, checks: pd.DataFrame,
                  counts: tuple) -> list:
    rows = verdict.rows.set_index("name")
    n = int(rows["n_beds"].max()) if len(rows) else 0
    dof = max(n - 1, 0)
    planned, finished, saturated = counts
    lines = [f"**{profile}, u* = {u:g}** ({n} beds; ± one sigma with the bed-to-bed scatter, "
             f"then the {CONFIDENCE:.0%} interval, Student t with {dof} degree"
             f"{'' if dof == 1 else 's'} of freedom; {finished} of {planned} runs finished, "
             f"{saturated} of them saturated by the saturation table's test):", ""]
    forms = (("scene", "as the scene sets them"), ("matched", "with matched collision parameters"),
             ("hard", "against LIGGGHTS' extrapolated hard limit"))
    for name, text in forms:
        if name in rows.index:
            r = rows.loc[name]
            lines.append(f"- edmd / LIGGGHTS {text}: {_interval(r)} ({r['verdict']})")
    lines += ["", "Where the difference comes from (R_scene = F_rule x F_soft x R_hard, bed by "
              "bed):", ""]
    for name in ["rule", "softness"] + [k for k in rows.index if k.startswith("variant_")]:
        if name not in rows.index:
            continue
        r = rows.loc[name]
        variant = name[len("variant_"):]
        what = {"rule": "**Collision rule**, F_rule = Q_own / Q_m (edmd alone: Walton's rule "
                        "with the scene's r, mu, beta0 against the rule fitted to LIGGGHTS' "
                        "binary impacts)",
                "softness": f"**Softness**, F_soft = Q_L(0) / Q_L({t_scene:g}) (LIGGGHTS alone: "
                            "its hard limit against its grains at the scene's t_contact)"}.get(
            name, f"**edmd variant '{variant}'**, Q_{variant} / Q_m (the matched rule with the "
                  "variant's settings against the matched rule)")
        if r["verdict"] == "measured":
            effect = f"a measured cause, {r['value'] - 1:+.0%}"
        elif r["verdict"] == "not resolved":
            bound = max(abs(r["lo"] - 1), abs(r["hi"] - 1))
            effect = f"not resolved: within ±{bound:.0%}"
        else:
            effect = "undecided (fewer than two beds)"
        lines.append(f"- {what} = {_interval(r)}: {effect}.")
    if "hard" in rows.index:
        r = rows.loc["hard"]
        if r["verdict"] == "unexplained":
            lines.append(f"- Left over, R_hard = {_interval(r)}: **unexplained** by the causes "
                         "measured here. Not measured: " + "; ".join(NOT_MEASURED) + ".")
        elif r["verdict"] == "none left":
            lines.append(f"- Left over, R_hard = {_interval(r)}: consistent with 1; nothing is "
                         "left unexplained at this precision.")
        else:
            lines.append(f"- Left over, R_hard = {_interval(r)}: undecided.")
    for _, c in checks.iterrows():
        what = (f"dt = {c['timestep_fraction']:g} t_contact against {c['reference_fraction']:g} "
                f"at t_contact = {c['t_contact']:g} t0, {c['n_beds']} beds")
        if c["converged"] is None or (isinstance(c["converged"], float)
                                      and math.isnan(c["converged"])):
            lines.append(f"- Time step ({what}): undecided (fewer than two beds with both runs).")
        elif c["converged"]:
            lines.append(f"- Time step ({what}): Q_s changes by {c['change']:+.0%} ± "
                         f"{c['change_err']:.0%}, not resolved (within ±{c['bound']:.0%}); the "
                         "shorter contacts are integrated as well at the same dt / t_contact "
                         "(a self-similar Hertz contact) and the rest better.")
        else:
            lines.append(f"- Time step ({what}): **not converged**, Q_s changes by "
                         f"{c['change']:+.0%} ± {c['change_err']:.0%}: the hard limit leans on "
                         "runs whose time step changes Q_s.")
    if verdict.limits["note"].astype(bool).any():
        for _, b in verdict.limits[verdict.limits["note"].astype(bool)].iterrows():
            lines.append(f"- bed {b['seed']}: {b['note']}")
    return lines + [""]


def _over_beds(beds: pd.DataFrame, column: str):
    """combine_replicas of one column of Verdict.beds (its finite beds)."""
    v = beds[column].to_numpy(float)
    e = beds[f"{column}_err"].to_numpy(float)
    ok = np.isfinite(v) & np.isfinite(e)
    return combine_replicas(v[ok], e[ok])


def _verdict_part(out: Path, frame: pd.DataFrame, fig_dir: Path, found: dict) -> tuple:
    lines = ["### The verdict at one u* per profile", ""]
    if not found:
        return lines + ["(no [study.hard_limit] in this sweep)", ""], []
    lines += [
        "Every quantity is formed on each bed (the same bed.seed in both engines), then "
        "averaged over the beds (analysis.crosscode): a ratio per bed cancels what a bed does to "
        "both engines alike, and the scatter of the per-bed values between beds enters the error "
        "bar (analysis.replicas.combine_replicas). Every run is read over its planned length "
        "(its scene's run.duration): the sweep continues the flux-law runs that this study "
        "shares, not its own runs, and a ratio of a continued run to one that was not would "
        "mix a plateau with a transient. LIGGGHTS' hard limit of each bed is its Q_s "
        "at three or more t_contact values extrapolated to t_contact -> 0 (analysis.hard_limit: "
        "weighted least squares, linear unless chi^2 rejects it); its softness factor shares "
        "the measurements with that fit and carries their correlation. A factor is a measured "
        f"cause when its {CONFIDENCE:.0%} interval excludes 1. Tables: `verdict.csv` (every ratio "
        "and factor; `of_means` is the ratio of the means over beds, for comparison), "
        "`verdict_beds.csv` (each bed), `hard_limit.csv`, `timestep_check.csv`.", ""]
    rows, beds, limits, checks_all, panels = [], [], [], [], []
    for (profile, u), (verdict, t_scene, checks, counts) in found.items():
        lines += _verdict_text(profile, u, verdict, t_scene, checks, counts)
        rows.append(verdict.rows.assign(profile=profile, u_star=u))
        beds.append(verdict.beds.assign(profile=profile, u_star=u))
        pts = verdict.points.assign(profile=profile, u_star=u, route="mean over beds per t")
        lim = verdict.limit
        limits.append(pd.concat([pts, pd.DataFrame([{
            "profile": profile, "u_star": u, "t_contact": 0.0, "route": "mean over beds per t",
            "Q_s": lim.value if lim else math.nan, "Q_s_err": lim.error if lim else math.nan,
            "note": "extrapolated" if lim else "too few durations"}])], ignore_index=True))
        if len(checks):
            checks_all.append(checks)
        hm = _over_beds(verdict.beds, "Q_hard")
        edmd_bands = {}
        for col in [c for c in verdict.beds.columns if c.startswith("Q_") and not
                    c.endswith("_err") and c not in ("Q_scene", "Q_hard")]:
            m = _over_beds(verdict.beds, col)
            edmd_bands[col[2:]] = (m.mean, m.error)
        hl = frame[(frame["study"] == HARD_LIMIT) & (frame["profile"] == profile)
                   & (frame["u_star"] == u) & (frame["engine"] == LIGGGHTS)
                   & (frame["role"] == REPLICA)]
        panels.append({"title": f"{profile}, u* = {u:g}", "points": verdict.points,
                       "beds": pd.DataFrame({"seed": hl["y"].astype(int),
                                             "t_contact": hl["x"].astype(float),
                                             "Q_s": hl["Q_s"]}),
                       "limit": None if lim is None else lim.coefficients,
                       "hard": (hm.mean, hm.error),
                       "edmd": edmd_bands, "t_scene": t_scene})
        table = verdict.rows
        lines.append(md_table(table, ["text", "value", "error", "lo", "hi", "n_beds", "verdict",
                                      "of_means", "of_means_err"],
                              ["ratio or factor", "value", "err", "95 % lo", "95 % hi", "beds",
                               "verdict", "ratio of means", "err"]))
        lines.append(md_table(verdict.limits, ["seed", "Q_scene", "Q_scene_err", "Q_hard",
                                               "Q_hard_err", "degree", "chi2", "p_value"],
                              ["bed", f"Q_L(t_s = {t_scene:g})", "err", "Q_L(0)", "err",
                               "degree", "chi2", "p"]))
    write_atomic(out / "verdict.csv", pd.concat(rows).to_csv(index=False, float_format="%.6g"))
    write_atomic(out / "verdict_beds.csv", pd.concat(beds).to_csv(index=False,
                                                                 float_format="%.6g"))
    write_atomic(out / "hard_limit.csv", pd.concat(limits).to_csv(index=False,
                                                                 float_format="%.6g"))
    checks_frame = pd.concat(checks_all) if checks_all else pd.DataFrame()
    write_atomic(out / "timestep_check.csv", checks_frame.to_csv(index=False,
                                                                float_format="%.6g"))
    if len(checks_frame):
        lines += ["Time-step checks (LIGGGHTS): Q_s at a smaller liggghts.timestep_fraction "
                  "against the study's, bed by bed, combined over the beds; converged when the "
                  f"{CONFIDENCE:.0%} interval of the change holds 0.", ""]
        lines.append(md_table(checks_frame, ["profile", "u_star", "t_contact",
                                             "reference_fraction", "timestep_fraction",
                                             "n_beds", "Q_ref_mean", "Q_s_mean", "change",
                                             "change_err", "lo", "hi", "converged"],
                              ["profile", "u*", "t_contact", "dt / t_c", "checked dt / t_c",
                               "beds", "mean Q_s", "mean Q_s checked", "change", "err",
                               "95 % lo", "95 % hi", "converged"]))
    figures = [("LIGGGHTS' hard limit and edmd", hard_limit_chart(panels,
                                                                  fig_dir / "hard_limit.png"))]
    return lines, figures


def _matched_part(out: Path, frame: pd.DataFrame, found: dict, fig_dir: Path) -> tuple:
    pairs = frame[(frame["study"] == MATCHED) & (frame["role"] == PAIR)]
    lines = ["### Every flux-law pair with the matched collision rule", ""]
    if not len(pairs):
        return lines + ["(no [study.matched] in this sweep)", ""], []
    scatter = {}
    for (profile, _u), (verdict, *_rest) in found.items():
        for name in ("scene", "matched", "rule"):
            scatter[(profile, name)] = bed_scatter_fraction(verdict, name)
    rows = []
    for key, g in pairs.groupby("reference_hash", sort=False):
        by = {r["label"]: r for _, r in g.iterrows()}
        if not {OWN, MATCHED_VARIANT, LIGGGHTS} <= set(by):
            continue
        own, mat, lig = by[OWN], by[MATCHED_VARIANT], by[LIGGGHTS]
        row = {"profile": own["profile"], "u_star": own["u_star"],
               "Q_own": own["Q_s"], "Q_own_err": own["Q_s_err"], "Q_matched": mat["Q_s"],
               "Q_matched_err": mat["Q_s_err"], "Q_liggghts": lig["Q_s"],
               "Q_liggghts_err": lig["Q_s_err"],
               "saturated": int(own["saturated"]) + int(mat["saturated"]) + int(lig["saturated"])}
        for name, a, b in (("scene", "Q_own", "Q_liggghts"), ("matched", "Q_matched",
                                                               "Q_liggghts"),
                           ("rule", "Q_own", "Q_matched")):
            r, e = ratio(row[a], row[f"{a}_err"], row[b], row[f"{b}_err"])
            c = scatter.get((row["profile"], name), math.nan)
            row.update({name: r, f"{name}_run_err": e, f"{name}_err": widened(r, e, c),
                        f"{name}_bed_scatter": c})
        rows.append(row)
    table = pd.DataFrame(rows).sort_values(["profile", "u_star"]) if rows else pd.DataFrame()
    write_atomic(out / "matched.csv", table.to_csv(index=False, float_format="%.6g"))
    lines += [
        "The flux-law runs of both engines (one bed each) and, beside them, edmd on the same bed "
        "with edmd.match (the forward mapping: Walton's rule fitted to LIGGGHTS' impacts), "
        "each over its planned length as in the verdict (a continued flux-law run over its "
        "first run.duration). "
        "Error bars: each run's own, widened by the relative bed-to-bed scatter of the same "
        "ratio that the verdict measured for the profile (`bed scatter`; assumed alike at all "
        "u*: near the threshold, where transport comes and goes, it is likely larger). Table: "
        "`matched.csv` (the runs' own errors in `*_run_err`).", ""]
    lines.append(md_table(table, ["profile", "u_star", "Q_own", "Q_matched", "Q_liggghts",
                                  "scene", "scene_err", "matched", "matched_err", "rule",
                                      "rule_err", "scene_bed_scatter", "saturated"],
                          ["profile", "u*", "Q edmd own", "Q edmd matched", "Q LIGGGHTS",
                           "own / L", "err", "matched / L", "err", "own / matched", "err",
                           "bed scatter", "saturated (of 3)"]))
    figures = []
    if len(table):
        figures.append(("edmd / LIGGGHTS against u*, scene's and matched collision rule",
                        matched_ratio_chart(table, fig_dir / "matched_ratio.png")))
    return lines, figures


def _grains_part(out: Path, frame: pd.DataFrame, fig_dir: Path) -> tuple:
    snaps = frame[(frame["study"] == MATCHED) & (frame["role"] == SNAPSHOTS)]
    lines = ["### Grains of the matched pair", ""]
    if not len(snaps):
        return lines + ["(no [study.matched.snapshots] in this sweep)", ""], []
    rows, figures = [], []
    for (profile, u), g in snaps.groupby(["profile", "u_star"], sort=False):
        pdfs, series = [], []
        for _, r in g.iterrows():
            row = {"profile": profile, "u_star": u, "variant": r["label"], "engine": r["engine"],
                   "folder": r["folder"], "state": r["state"]}
            if r["state"] != "done":
                rows.append(row)
                continue
            folder = out / "runs" / r["folder"]
            try:
                summary = read_summary(folder) or {}
                t_end = float(summary.get("sim_time") or summary["scene"]["run"]["duration"])
                t_min = t_end - float(r["extra"].get("window", 0.5 * t_end))
                stats = grain_statistics(folder, t_min=t_min)
                row.update(stats.summary_row())
                label = f"{r['engine']} {r['label']}" if r["engine"] == "edmd" else "liggghts"
                pdfs.append((label, stats.velocity_pdf))
                series.append((label, stats.mode_series, t_min))
            except Exception as exc:  # noqa: BLE001 - one broken run must not stop the report
                row["error"] = f"{type(exc).__name__}: {exc}"
            rows.append(row)
        name = f"{profile}_u{u:g}"
        if pdfs:
            figures.append((f"velocity PDFs of the matched pair, {profile} u*={u:g}",
                            velocity_pdf_chart(pdfs, fig_dir / f"grains_matched_pdf_{name}.png",
                                               f"{profile} u*={u:g}")))
            figures.append((f"transport modes of the matched pair, {profile} u*={u:g}",
                            mode_share_chart(series, fig_dir / f"grains_matched_modes_{name}.png",
                                             f"{profile} u*={u:g}: saltation and creep")))
    table = pd.DataFrame(rows)
    write_atomic(out / "grains_matched.csv", table.to_csv(index=False, float_format="%.6g"))
    interval = table["snapshot_interval"].dropna() if "snapshot_interval" in table else []
    lines += [
        "edmd with the scene's and with the matched collision rule, and LIGGGHTS, on the same "
        "bed, with snapshots every "
        f"{fmt(float(np.max(interval))) if len(interval) else '?'} t0 (short enough to resolve "
        "hops), over the last part of each run (`t_min` on); definitions as in 'Grain "
        "statistics' (analysis/grain_stats.py). Table: `grains_matched.csv`.", ""]
    if "share_rest" in table:
        lines.append(md_table(table, ["profile", "u_star", "engine", "variant", "t_min",
                                      "n_snapshots", "share_rest", "share_creep",
                                      "share_saltation", "saltation_of_moving", "vx_mean",
                                      "vx_std", "vy_std", "hop_mean", "wait_mean"],
                              ["profile", "u*", "engine", "rule", "t_min", "snapshots", "rest",
                               "creep", "saltation", "saltation / moving", "<v_x>", "sd v_x",
                               "sd v_y", "mean hop", "mean wait"]))
    if "error" in table:
        for _, r in table[table["error"].notna()].iterrows():
            lines.append(f"- `runs/{r['folder']}`: statistics failed: {r['error'][:300]}")
        lines.append("")
    return lines, figures


def _compaction_part(out: Path, frame: pd.DataFrame) -> tuple:
    """The beds' compaction over the runs of [study.hard_limit] that have a
    snapshot at their end (analysis.compaction): per profile and variant (edmd)
    or t_contact (LIGGGHTS), the solid fraction 1-5 d below the surface at the
    start and the end and the surface's sink, over the beds; LIGGGHTS' hard
    limit of both, extrapolated from the means over beds per t_contact as its
    Q_s is (analysis.hard_limit, the beds' standard errors as weights).
    Table compaction.csv."""
    hl = frame[(frame["study"] == HARD_LIMIT) & (frame["role"] == REPLICA)
               & (frame["state"] == "done")]
    rows = []
    for _, p in hl.drop_duplicates("hash").iterrows():
        folder = out / "runs" / p["folder"]
        if not has_snapshots(folder):
            continue
        c = bed_compaction(folder)
        rows.append({"profile": p["profile"], "u_star": p["u_star"], "engine": p["engine"],
                     "variant": p["label"], "t_contact": p["x"] if p["engine"] == LIGGGHTS
                     else math.nan, "seed": int(p["y"]), **c})
    if not rows:
        return [], []
    runs = pd.DataFrame(rows)
    table = []
    for (profile, u, engine, variant, t), g in runs.groupby(
            ["profile", "u_star", "engine", "variant", "t_contact"], dropna=False, sort=False):
        row = {"profile": profile, "u_star": u, "engine": engine,
               "variant": variant if engine != LIGGGHTS else f"t_contact = {t:g}",
               "t_contact": t, "beds": len(g), "t_end": float(g["t"].mean())}
        for col in ("phi_start", "phi_end", "sink"):
            v = g[col].to_numpy(float)
            row[col] = float(v.mean())
            row[f"{col}_err"] = float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 \
                else math.nan
        table.append(row)
    table = pd.DataFrame(table)
    for (profile, u), g in table[table["engine"] == LIGGGHTS].groupby(["profile", "u_star"]):
        row = {"profile": profile, "u_star": u, "engine": LIGGGHTS,
               "variant": "hard limit", "t_contact": 0.0, "beds": int(g["beds"].min()),
               "t_end": float(g["t_end"].mean())}
        for col in ("phi_end", "sink"):
            try:
                lim = extrapolate_hard_limit(g["t_contact"], g[col], g[f"{col}_err"])
                row[col], row[f"{col}_err"] = lim.value, lim.error
            except ValueError:  # fewer than 3 durations, or an error bar of 0 or NaN
                row[col], row[f"{col}_err"] = math.nan, math.nan
        table = pd.concat([table, pd.DataFrame([row])], ignore_index=True)
    write_atomic(out / "compaction.csv", table.to_csv(index=False, float_format="%.6g"))
    lines = ["### The bed's compaction under the flow", "",
             "The solid fraction between 1 and 5 d below the bed surface y_s at the start and "
             "at the end of each run of [study.hard_limit] that has a snapshot there, and how "
             "far y_s sank (pycoupling.results.bed_compaction; means over beds, standard "
             "errors between them). A frictionless packing shaken by the flow compacts, a "
             "frictional one keeps its looser packing: edmd.contacts = 'frictional' is judged by LIGGGHTS' "
             "hard limit, extrapolated as its Q_s is. Table `compaction.csv`.", ""]
    lines.append(md_table(table, ["profile", "u_star", "engine", "variant", "beds", "t_end",
                                  "phi_start", "phi_end", "phi_end_err", "sink", "sink_err"],
                          ["profile", "u*", "engine", "variant", "beds", "t (t0)",
                           "phi at start", "phi at end", "err", "sink (d)", "err"]))
    return lines, []


def _cost(frame: pd.DataFrame, table: pd.DataFrame) -> list[str]:
    """The run time spent on each study's own runs (shared flux-law runs not counted)."""
    parts = []
    for study in CROSSCODE_STUDIES:
        own = table[table["study"] == study]
        if len(own):
            wall = float(own["wall_time_s"].sum(skipna=True))
            parts.append(f"[study.{study}]: {len(own)} runs of its own, {wall:.0f} s of run time "
                         f"({int((own['state'] == 'done').sum())} finished)")
    return [f"Cost: {'; '.join(parts)}.", ""] if parts else []


def crosscode_section(out: str | Path, table: pd.DataFrame, plan: SweepPlan,
                      fig_dir: Path) -> list[str]:
    """Markdown lines of the section (heading included; none when the sweep has
    no cross-code study); writes its tables and figures."""
    out = Path(out)
    if not len(plan.points) or not plan.points["study"].isin(CROSSCODE_STUDIES).any():
        return []
    frame = point_frame(out, table, plan)
    found = verdicts(frame)
    lines = ["## Why the engines differ", "",
             "The cross-code ratio edmd / LIGGGHTS in three forms: as the scene sets both "
             "engines; with edmd's collision rule matched to LIGGGHTS' binary impacts "
             "(edmd.match, `pycoupling collide`); and against LIGGGHTS' hard-sphere limit "
             "(t_contact -> 0), the number that hard grains should reproduce where softness is "
             "the only difference left. Each remaining difference is attributed to a measured "
             "cause or stated as unexplained.", ""]
    lines += _cost(frame, table)
    figures = []
    for part in (_verdict_part(out, frame, fig_dir, found),
                 _matched_part(out, frame, found, fig_dir), _grains_part(out, frame, fig_dir),
                 _compaction_part(out, frame)):
        lines += part[0]
        figures += part[1]
    for caption, path in figures:
        lines += [f"![{caption}]({path.relative_to(out)})", ""]
    return lines
