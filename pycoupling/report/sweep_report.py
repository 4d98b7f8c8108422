"""The report of a sweep: OUT/report.md with tables (CSV) and figures (PNG),
built from OUT/plan.json (pycoupling.sweepplan) and the run folders
(pycoupling.results) alone: it never plans the sweep again.

Order of ``write_report``:
1. collect the plan's runs and their states (done, failed, missing);
2. saturation analysis of each finished run's Q(t) (analysis.saturation)
   -> saturation.csv;
3. flux-law fits per engine and profile on the saturated runs
   (analysis.fits) -> fluxlaws.csv, compared with the original study's
   alpha (2 logarithmic, 3 parabolic), Bagnold's u*^3 and Ho et al.'s
   u*^2 - u_t^2;
4. cross-code pairs (same physics and bed, both engines finished)
   -> crosscode.csv, with the ratio Q_s(edmd)/Q_s(LIGGGHTS), the difference
   and their error bars;
5. figures (analysis.charts), then report.md, written atomically last.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.charts import cross_code_chart, flux_law_chart, timeseries_chart
from analysis.fits import FORM_TEXT, FORMS, fit_flux_law

from ..results import read_params, read_timeseries, write_atomic
from ..sweepplan import read_plan
from .crosscode_report import crosscode_section
from .grain_report import grain_section
from .markdown import fmt, md_table, value_ci
from .runs import collect, saturation_table
from .study_report import study_sections

REFERENCE_ALPHA = {"log": 2.0, "parabolic": 3.0}
AGREEMENT_Z = 2.0
MIN_SATURATED_MOVING = 4  # saturated runs with transport needed to fit on them alone  # the codes agree at a u* when |Q_e - Q_l| < 2 sigma of the difference


def flux_laws(sat: pd.DataFrame) -> pd.DataFrame:
    """All forms for each (engine, profile), on saturated runs only."""
    rows = []
    for (engine, profile), g in sat[sat["state"] == "done"].groupby(["engine", "profile"]):
        use = g[g["saturated"]]
        basis = "saturated runs"
        if np.count_nonzero(use["Q_s"] > 0) < MIN_SATURATED_MOVING:
            # too few saturated runs with transport: fit all finished runs' plateaus,
            # marked as indicative (their error bars understate the unfinished transient)
            use, basis = g, "all finished runs (indicative: not all saturated)"
        fluid_profile = g["fluid_profile"].iloc[0]
        for form in FORMS:
            fit = fit_flux_law(use["u_star"], use["Q_s"], use["Q_s_err"], form)
            row = {"engine": engine, "profile": profile, "fluid_profile": fluid_profile,
                   "n_done": len(g), "n_saturated": int(g["saturated"].sum()), "basis": basis,
                   **fit.as_row()}
            ref = REFERENCE_ALPHA.get(fluid_profile)
            if form == "power" and ref is not None and fit.ok:
                row["alpha_ref"] = ref
                row["alpha_z"] = (fit["alpha"] - ref) / fit.error("alpha") \
                    if fit.error("alpha") > 0 else math.nan
                lo, hi = fit.interval("alpha")
                row["alpha_ref_in_ci"] = bool(lo <= ref <= hi)
                row["u_t_alpha_correlation"] = fit.correlation("u_t", "alpha")
            rows.append(row)
    frame = pd.DataFrame(rows)
    if len(frame):
        best = frame.groupby(["engine", "profile"])["aic"].transform("min")
        frame["delta_aic"] = frame["aic"] - best
    return frame


def cross_code(sat: pd.DataFrame) -> pd.DataFrame:
    """Pairs of edmd and LIGGGHTS runs with equal pair_key, both finished."""
    rows = []
    done = sat[sat["state"] == "done"]
    for key, g in done.groupby("pair_key"):
        e = g[g["engine"] == "edmd"]
        lg = g[g["engine"] == "liggghts"]
        if len(e) != 1 or len(lg) != 1:
            continue
        e, lg = e.iloc[0], lg.iloc[0]
        qe, se, ql, sl = e["Q_s"], e["Q_s_err"], lg["Q_s"], lg["Q_s_err"]
        diff, diff_err = qe - ql, math.hypot(se, sl)
        if ql != 0 and qe != 0:
            ratio = qe / ql
            ratio_err = abs(ratio) * math.hypot(se / qe, sl / ql)
        else:
            ratio, ratio_err = math.nan, math.nan
        if not math.isfinite(diff_err):
            agree = None  # an error bar is missing: undecided
        elif diff_err > 0:
            agree = bool(abs(diff) <= AGREEMENT_Z * diff_err)
        else:
            agree = bool(diff == 0)
        rows.append({"profile": e["profile"], "u_star": e["u_star"], "pair_key": key,
                     "Q_edmd": qe, "Q_edmd_err": se, "Q_liggghts": ql, "Q_liggghts_err": sl,
                     "ratio": ratio, "ratio_err": ratio_err, "difference": diff,
                     "difference_err": diff_err, "agree": agree,
                     "both_saturated": bool(e["saturated"] and lg["saturated"]),
                     "same_bed": bool(e["bed_sha"] and e["bed_sha"] == lg["bed_sha"]),
                     "same_duration": bool(e["duration"] == lg["duration"])})
    frame = pd.DataFrame(rows, columns=["profile", "u_star", "pair_key", "Q_edmd", "Q_edmd_err",
                                        "Q_liggghts", "Q_liggghts_err", "ratio", "ratio_err",
                                        "difference", "difference_err", "agree",
                                        "both_saturated", "same_bed", "same_duration"])
    return frame.sort_values(["profile", "u_star"]).reset_index(drop=True)


def _cross_code_text(pairs: pd.DataFrame, sat: pd.DataFrame, scene: dict | None) -> str:
    if not len(pairs):
        return ("No cross-code pair has both runs finished: nothing to compare yet.\n")
    lines = []
    for profile, p in pairs.groupby("profile"):
        agree = p[p["agree"] == True]["u_star"].tolist()  # noqa: E712 - None is undecided
        differ = p[p["agree"] == False]  # noqa: E712
        undecided = p[p["agree"].isna()]["u_star"].tolist()
        text = f"- **{profile}**: the engines agree within {AGREEMENT_Z:g} sigma at u* = " \
               f"{', '.join(f'{u:g}' for u in agree) or 'none'}"
        if len(differ):
            parts = []
            for _, r in differ.iterrows():
                rel = f"ratio {r['ratio']:.3g} +- {r['ratio_err']:.2g}" \
                    if math.isfinite(r["ratio"]) else \
                    f"difference {r['difference']:.3g} +- {r['difference_err']:.2g}"
                parts.append(f"{r['u_star']:g} ({rel})")
            text += "; they differ at u* = " + ", ".join(parts)
        if undecided:
            text += "; undecided (a run without an error bar) at u* = " + \
                ", ".join(f"{u:g}" for u in undecided)
        text += "."
        if not p["same_bed"].all():
            text += " Warning: some pairs did not start from identical bed files."
        if not p["both_saturated"].all():
            text += " Some pairs contain a run that has not saturated (see the saturation table)."
        lines.append(text)
    s = scene or {}
    lig, grains, edmd = s.get("liggghts", {}), s.get("grains", {}), s.get("edmd", {})
    lines.append("")
    lines.append(
        "Where they differ, these model differences are the candidate causes (the "
        "sweep measures the ratios; it does not by itself single out a cause):\n"
        f"- *Softness*: LIGGGHTS contacts last t_contact = {lig.get('t_contact', '?')} t0 "
        f"({lig.get('contact_model', '?')} contacts), the event-driven collisions are "
        "instantaneous. In the bed, enduring multi-grain contacts of soft spheres transmit "
        "forces that a sequence of binary hard collisions only approximates (the TC model, "
        f"t_c = {edmd.get('tc', '?')} t0, makes quick repeat collisions elastic); expect the "
        "largest differences near threshold, where transport depends on grains resting "
        "in and being dislodged from the bed.\n"
        f"- *Rotation*: both solve sphere dynamics only if grains.mass_model = 'sphere' "
        f"(here '{grains.get('mass_model', '?')}'): m ~ d^3, I = 2/5 m a^2. With 'disk' the "
        "event-driven grains have other masses and inertia, and a ratio away from 1 is expected.\n"
        f"- *Friction*: the event-driven rule is Walton's (Coulomb friction mu = "
        f"{grains.get('friction', '?')}, tangential restitution up to beta0 = "
        f"{grains.get('beta0', '?')}), LIGGGHTS uses a tangential spring capped by "
        "Coulomb's mu; sliding contacts agree, sticking ones return different spin, which "
        "changes the launch of saltating grains.\n"
        f"- *Restitution*: e = {grains.get('restitution', '?')} is exact for each hard "
        "collision; in LIGGGHTS it is set through the damping of a binary contact and is not "
        "the same for grains in lasting contact.\n")
    return "\n".join(lines) + "\n"


def write_report(out: str | Path) -> Path:
    """Write OUT/report.md and its tables and figures from OUT/plan.json and
    the run folders; returns the report's path."""
    out = Path(out)
    plan = read_plan(out)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    table = collect(out, plan)
    # study runs ([study.NAME] of the sweep) have their own sections, not the flux laws
    sat = saturation_table(out, table[table["study"] == ""])
    write_atomic(out / "saturation.csv", sat.to_csv(index=False, float_format="%.6g"))
    laws = flux_laws(sat)
    write_atomic(out / "fluxlaws.csv", laws.to_csv(index=False, float_format="%.6g"))
    pairs = cross_code(sat)
    write_atomic(out / "crosscode.csv", pairs.to_csv(index=False, float_format="%.6g"))

    figures = []
    done = sat[sat["state"] == "done"]
    for profile, g in done.groupby("profile"):
        fits = {}
        for engine in g["engine"].unique():
            sel = g[(g["engine"] == engine) & g["saturated"]]
            fits[engine] = fit_flux_law(sel["u_star"], sel["Q_s"], sel["Q_s_err"], "power")
        figures.append(("Q_s against u*, " + profile,
                        flux_law_chart(g, fits, fig_dir / f"flux_{profile}.png",
                                       f"saturated flux, {profile}")))
        examples = []
        for engine, ge in g.groupby("engine"):
            ge = ge.sort_values("u_star")
            for idx in sorted({0, len(ge) // 2, len(ge) - 1}):
                r = ge.iloc[idx]
                try:
                    ts = read_timeseries(out / "runs" / r["folder"])
                except (OSError, ValueError):
                    continue
                examples.append((f"{engine} u*={r['u_star']:g}", ts, r["t_sat"], r["Q_s"],
                                 bool(r["saturated"])))
        figures.append((f"Q(t) examples, {profile}",
                        timeseries_chart(examples, fig_dir / f"timeseries_{profile}.png",
                                         f"Q(t), {profile}")))
    if len(pairs):
        figures.append(("Cross-code ratio", cross_code_chart(pairs, fig_dir / "crosscode.png")))

    name = plan.name or out.name
    counts = table["state"].value_counts().to_dict()
    scene0 = None
    if len(table):  # the LIGGGHTS settings are those of a LIGGGHTS run
        first = table.sort_values("engine", key=lambda e: e != "liggghts").iloc[0]
        scene0 = (read_params(out / "runs" / first["folder"]) or {}).get("scene")
    lines = [f"# Sweep {name}", "",
             f"Written {time.strftime('%Y-%m-%d %H:%M:%S')}. Units: u* in sqrt(g d), Q in "
             "mean-grain masses per t0 per d of width, t in t0 (MODEL.md).", "",
             "## Commands", "", "```"]
    lines.append(plan.command or f"pycoupling sweep <sweep file> --out {out}")
    lines += ["```", "",
              "Running the same command again skips finished runs, redoes missing or "
              "broken ones (add `--retry-failed` to redo failed ones too) and rewrites "
              "this report (`pycoupling report FOLDER` rewrites it alone). The sweep file "
              "used is copied to `sweep.toml`, the plan of runs to `plan.json`.", "",
              "## Runs", "",
              f"{len(table)} planned: {counts.get('done', 0)} finished, "
              f"{counts.get('failed', 0)} failed, {counts.get('missing', 0)} missing.", ""]
    # failures of the stability map and of accuracy points are measured outcomes,
    # listed in their own sections (plan.json's expected_failure)
    failed = table[(table["state"] == "failed") & ~table["expected_failure"].astype(bool)]
    n_outcomes = int((table["state"] == "failed").sum()) - len(failed)
    if n_outcomes:
        lines += [f"{n_outcomes} of the failed runs belong to the accuracy and stability "
                  "studies: measured outcomes, listed in their sections.", ""]
    if len(failed):
        lines += ["Failed runs (reason; the run folder holds summary.json with the traceback, "
                  "sweep.log and the engine's own log):", ""]
        for _, r in failed.iterrows():
            lines.append(f"- `runs/{r['folder']}`: {r['reason'].splitlines()[0][:300] if r['reason'] else '?'}")
        lines.append("")
    lines += ["## Saturation", "",
              "End of the transient t_sat (start that maximises the independent samples, "
              "Chodera 2016, moved later while a fitted exponential transient exceeds the "
              "error bar), Q_s over [t_sat, end] with its error sqrt(s^2 g / n) (g from the "
              "integrated autocorrelation time, Sokal's window), n_eff = n / g. A run is not "
              "saturated when n_eff < 20, when its plateau drifts (halves differ by > 3 "
              "sigma) or when a fitted transient outlasts 3/4 of the run; `extra_time` is "
              "then how much longer it should run (table: `saturation.csv`).", ""]
    lines.append(md_table(sat[sat["state"] == "done"].sort_values(["profile", "engine", "u_star"]),
                          ["engine", "profile", "u_star", "Q_s", "Q_s_err", "t_sat", "tau_int",
                           "n_eff", "saturated", "extra_time", "reasons"],
                          ["engine", "profile", "u*", "Q_s", "err", "t_sat", "tau_int", "n_eff",
                           "saturated", "extra time", "why not"]))
    lines += ["## Flux laws", "",
              "Weighted least squares on the saturated runs of each engine and profile, "
              f"or, where fewer than {MIN_SATURATED_MOVING} of them move, on all finished "
              "runs (column `basis` of the table: such fits are indicative only); "
              "95 % confidence intervals in brackets (Wald, widened by the reduced chi^2 "
              "when above 1). The original study reports alpha = 2 (logarithmic) and "
              "alpha = 3 (parabolic). Table: `fluxlaws.csv`; delta AIC compares forms "
              "(0 = best).", ""]
    if len(laws):
        power = laws[laws["form"] == "power"]
        lines += ["### Free exponent: Q_s = A (u* - u_t)^alpha", "",
                  "| engine | profile | basis | points | u_t | alpha | study's alpha | in CI | "
                  "corr(u_t, alpha) | chi2/dof |", "|---|---|---|---|---|---|---|---|---|---|"]
        for _, r in power.iterrows():
            lines.append(f"| {r['engine']} | {r['profile']} | {r['basis']} | {r['n_points']} | "
                         f"{value_ci(r, 'u_t')} | {value_ci(r, 'alpha')} | "
                         f"{fmt(r.get('alpha_ref'))} | {fmt(r.get('alpha_ref_in_ci'))} | "
                         f"{fmt(r.get('u_t_alpha_correlation'))} | {fmt(r['reduced_chi2'])} |"
                         + ("" if r["ok"] else f" {r['message']}"))
        lines += ["", "### All forms", "",
                  "| engine | profile | law | A | u_t | chi2/dof | delta AIC |",
                  "|---|---|---|---|---|---|---|"]
        for _, r in laws.iterrows():
            lines.append(f"| {r['engine']} | {r['profile']} | {FORM_TEXT[r['form']]} | "
                         f"{value_ci(r, 'A')} | {value_ci(r, 'u_t')} | "
                         f"{fmt(r['reduced_chi2'])} | {fmt(r.get('delta_aic'))} |")
        lines.append("")
    else:
        lines += ["(no finished runs to fit)", ""]
    lines += ["## Cross-code validation", "",
              "Pairs of runs with the same grains, box, bottom, bed and fluid tables, hence "
              "the same initial bed (checked: `same bed` compares the bed files' hashes). "
              f"They agree at a u* when |Q_edmd - Q_LIGGGHTS| < {AGREEMENT_Z:g} sigma of the "
              "difference. Table: `crosscode.csv`.", ""]
    lines.append(md_table(pairs, ["profile", "u_star", "Q_edmd", "Q_edmd_err", "Q_liggghts",
                                  "Q_liggghts_err", "ratio", "ratio_err", "agree", "same_bed",
                                  "both_saturated"],
                          ["profile", "u*", "Q edmd", "err", "Q LIGGGHTS", "err", "ratio",
                           "err", "agree", "same bed", "both saturated"]))
    lines.append(_cross_code_text(pairs, sat, scene0))
    lines += crosscode_section(out, table, plan, fig_dir)  # '## Why the engines differ'
    lines += study_sections(out, table, plan, fig_dir)  # speed against accuracy; failures
    lines += grain_section(out, table, fig_dir)  # '## Grain statistics', runs with snapshots
    lines += ["## Figures", ""]
    for caption, path in figures:
        lines.append(f"![{caption}]({path.relative_to(out)})")
        lines.append("")
    report = out / "report.md"
    write_atomic(report, "\n".join(lines) + "\n")
    return report
