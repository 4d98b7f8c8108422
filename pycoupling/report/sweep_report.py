"""The report of a sweep: OUT/report.md with tables (CSV) and figures (PNG),
built from OUT/plan.json (pycoupling.sweepplan) and the run folders
(pycoupling.results) alone: it never plans the sweep again.

Order of ``write_report``:
1. collect the plan's runs and their states (done, failed, missing);
2. each flux-law run's saturation and bed-exhaustion analysis (its
   summary's, pycoupling.results.run_analysis), why it is left out of its
   point if it is (``runs.exclusion``: bed exhausted, not saturated, not
   finished), and what the continuation rule says of it -> saturation.csv;
3. the flux-law points: the mean over each (engine, profile, u*)'s replicas
   (beds of other seeds) with an error that holds the bed-to-bed scatter,
   pooled over each law for the fit (analysis.replicas) -> points.csv, and
   their Shields numbers and dimensionless fluxes for sand in air and in water
   (analysis.dimensionless) -> dimensionless.csv;
4. flux-law fits per engine and profile on the points that every replica
   left in (analysis.fits: weighted least squares, profile-likelihood
   intervals) -> fluxlaws.csv, and the comparisons with the original study's
   alpha (2 logarithmic; 3 parabolic, quadratic near the threshold),
   Bagnold's u*^3 and Ho et al.'s u*^2 - u_t^2 -> comparisons.csv;
5. cross-code pairs (same physics and bed, both engines) per point
   -> crosscode.csv: the ratio of the replica means, and the difference
   paired bed by bed;
6. with flux-law runs whose fluid the grains slow (fluid.feedback), the
   section 'Fluid feedback' (pycoupling.report.feedback_report): Theta, Q*,
   tau_f(bed)/tau and the laws beside the published ones -> feedback.csv,
   feedback_laws.csv;
7. the studies (accuracy, stability, finite size, grain statistics), the
   figures (analysis.charts), then report.md, written atomically last.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.charts import cross_code_chart, flux_law_chart, timeseries_chart
from analysis.dimensionless import FLUIDS, assumptions_text, dimensionless_table
from analysis.fits import FORM_TEXT, ORIGINAL_STUDY_ALPHA, compare_with_references, fit_points
from analysis.replicas import combine_replicas, pool_bed_scatter, replica_points
from analysis.saturation import N_EFF_MIN

from ..bed import bed_surface_height, read_bed
from ..results import (BED_FILE, final_bed, read_params, read_summary, read_timeseries,
                       run_state, write_atomic)
from ..runner import SETTLE_TIME
from ..sweep import BEDS_DIR
from ..sweepplan import read_plan
from .dimensions_report import dimension_section
from .feedback_report import feedback_section, own_fluids
from .crosscode_report import crosscode_section
from .grain_report import grain_section
from .markdown import fmt, md_table, value_ci
from .runs import collect, saturation_table
from .study_report import study_sections

AGREEMENT_Z = 2.0  # the codes agree at a u* when |Q_e - Q_l| < 2 sigma of the difference
POINT_KEYS = ("engine", "profile", "fluid_profile", "u_star")
#: the chart draws the free power law and the original study's fixed exponent
CHART_FORMS = {"log": ("power", "alpha2"), "parabolic": ("power", "alpha3")}


def flux_points(sat: pd.DataFrame) -> pd.DataFrame:
    """The flux-law points of the runs' table (step 3 of the module notes)."""
    runs = sat[sat["state"] != "missing"]
    if not len(runs):
        return pd.DataFrame(columns=list(POINT_KEYS) + ["Q_s", "Q_s_err", "n_replicas",
                                                        "n_runs", "excluded"])
    return pool_bed_scatter(replica_points(runs, keys=POINT_KEYS)).sort_values(
        ["profile", "engine", "u_star"]).reset_index(drop=True)


def flux_laws(points: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    """(all forms of every law, the comparisons, {(engine, profile): {form: fit}})."""
    rows, comparisons, fitted = [], [], {}
    for (engine, profile), g in points.groupby(["engine", "profile"], sort=True):
        fluid_profile = g["fluid_profile"].iloc[0]
        fits = fit_points(g)
        fitted[(engine, profile)] = fits
        used = g[g["excluded"].fillna("") == ""]
        meta = {"engine": engine, "profile": profile, "fluid_profile": fluid_profile,
                "n_fitted": len(used), "n_law_points": len(g),
                "replicas": ", ".join(str(int(n)) for n in sorted(set(used["n_replicas"])))}
        for form, fit in fits.items():
            rows.append({**meta, **fit.as_row()})
        comp = compare_with_references(fits, fluid_profile)
        comparisons.append(comp.assign(engine=engine, profile=profile))
    laws = pd.DataFrame(rows)
    if len(laws):
        best = laws[laws["ok"]].groupby(["engine", "profile"])["aic"].min()
        laws["delta_aic"] = [r["aic"] - best.get((r["engine"], r["profile"]), math.nan)
                             for _, r in laws.iterrows()]
        ref = laws["fluid_profile"].map(ORIGINAL_STUDY_ALPHA)
        laws["alpha_ref"] = np.where(laws["form"] == "power", ref, np.nan)
        laws["alpha_ref_in_ci"] = [bool(r["alpha_lo"] <= r["alpha_ref"] <= r["alpha_hi"])
                                   if r["form"] == "power" and r["ok"]
                                   and math.isfinite(r["alpha_ref"]) else None
                                   for _, r in laws.iterrows()]
    comp = pd.concat(comparisons, ignore_index=True) if comparisons else pd.DataFrame()
    return laws, comp, fitted


def cross_code(sat: pd.DataFrame) -> pd.DataFrame:
    """edmd against LIGGGHTS at each (profile, u*): the replica means of the
    runs that count (``exclude`` empty), their ratio, and the difference paired
    bed by bed (pairs of equal pair_key: one bed, two engines), combined over
    beds as replicas are (analysis.replicas.combine_replicas).  Where an
    engine has no run that counts, all its finished runs are compared instead
    and ``counted`` is False (not saturated, or the bed exhausted)."""
    rows = []
    done = sat[(sat["state"] == "done") & np.isfinite(sat["Q_s"].astype(float))]
    for (profile, u), g in done.groupby(["profile", "u_star"]):
        e, lg = g[g["engine"] == "edmd"], g[g["engine"] == "liggghts"]
        if not len(e) or not len(lg):
            continue
        counted = bool((e["exclude"] == "").any() and (lg["exclude"] == "").any())
        if counted:
            e, lg = e[e["exclude"] == ""], lg[lg["exclude"] == ""]
        me = combine_replicas(e["Q_s"], e["Q_s_err"])
        ml = combine_replicas(lg["Q_s"], lg["Q_s_err"])
        pairs = e.merge(lg, on="pair_key", suffixes=("_e", "_l"))
        diff = combine_replicas(pairs["Q_s_e"] - pairs["Q_s_l"],
                                np.hypot(pairs["Q_s_err_e"], pairs["Q_s_err_l"]))
        if me.mean != 0 and ml.mean != 0:
            ratio = me.mean / ml.mean
            ratio_err = abs(ratio) * math.hypot(me.error / me.mean, ml.error / ml.mean)
        else:
            ratio, ratio_err = math.nan, math.nan
        if diff.n == 0 or not math.isfinite(diff.error):
            agree = None  # no pair, or an error bar missing: undecided
        elif diff.error > 0:
            agree = bool(abs(diff.mean) <= AGREEMENT_Z * diff.error)
        else:
            agree = bool(diff.mean == 0)
        rows.append({"profile": profile, "u_star": u, "Q_edmd": me.mean, "Q_edmd_err": me.error,
                     "n_edmd": me.n, "Q_liggghts": ml.mean, "Q_liggghts_err": ml.error,
                     "n_liggghts": ml.n, "ratio": ratio, "ratio_err": ratio_err,
                     "difference": diff.mean, "difference_err": diff.error, "n_pairs": diff.n,
                     "agree": agree, "counted": counted,
                     # None without a pair: nothing to compare
                     "same_bed": bool((pairs["bed_sha_e"] != "").all()
                                      and (pairs["bed_sha_e"] == pairs["bed_sha_l"]).all())
                     if len(pairs) else None,
                     "same_duration": bool(len(pairs) and (pairs["duration_e"]
                                                           == pairs["duration_l"]).all())})
    frame = pd.DataFrame(rows, columns=["profile", "u_star", "Q_edmd", "Q_edmd_err", "n_edmd",
                                        "Q_liggghts", "Q_liggghts_err", "n_liggghts", "ratio",
                                        "ratio_err", "difference", "difference_err", "n_pairs",
                                        "agree", "counted", "same_bed", "same_duration"])
    return frame.sort_values(["profile", "u_star"]).reset_index(drop=True)


def _cross_code_text(pairs: pd.DataFrame, scene: dict | None,
                     mass_models: dict[str, str]) -> str:
    if not len(pairs):
        return ("No point has finished runs on both engines: nothing to compare yet.\n")
    lines = []
    for profile, p in pairs.groupby("profile"):
        agree = p[p["agree"] == True]["u_star"].tolist()  # noqa: E712 - None is undecided
        differ = p[p["agree"] == False]  # noqa: E712
        undecided = p[p["agree"].isna()]["u_star"].tolist()
        text = f"- **{profile}**: the engines agree within {AGREEMENT_Z:g} sigma " + \
            (f"at u* = {', '.join(f'{u:g}' for u in agree)}" if agree else "at no u*")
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
        if (p["same_bed"] == False).any():  # noqa: E712 - None: no pair to compare
            text += " Warning: some pairs did not start from identical bed files."
        if not p["counted"].all():
            text += (" At u* = " + ", ".join(f"{u:g}" for u in p[~p["counted"]]["u_star"])
                     + " an engine has no saturated run on an intact bed: all finished runs "
                     "are compared there.")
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
        "or in 3D (here, as run: " + ", ".join(f"{p} '{m}'" for p, m in mass_models.items())
        + "): m ~ d^3, I = 2/5 m a^2. With 'disk' the "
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


def _mass_models(sat: pd.DataFrame) -> dict[str, str]:
    """Each profile's grain mass model, for the dimensionless numbers: 'disk'
    if any of its runs used disks, else 'sphere' (3D runs are spheres whatever
    the scene says; runs.collect)."""
    models = sat["mass_model"] if "mass_model" in sat else pd.Series("", index=sat.index)
    return {profile: "disk" if (models[sat["profile"] == profile] == "disk").any() else "sphere"
            for profile in sat["profile"].unique()}


def _assumptions(mass_models: dict[str, str]) -> str:
    """analysis.dimensionless.assumptions_text, by profile where they differ."""
    kinds = sorted(set(mass_models.values())) or ["sphere"]
    if len(kinds) == 1:
        return assumptions_text(kinds[0])
    return "; ".join(", ".join(p for p, m in mass_models.items() if m == kind) + ": "
                     + assumptions_text(kind) for kind in kinds)


def _point_table(points: pd.DataFrame, sat: pd.DataFrame) -> pd.DataFrame:
    """The points with their saturated replicas counted and the dimensionless
    numbers (Theta, Q*) for sand in air and in water, each profile's with its
    own grains' mass."""
    models = _mass_models(sat)
    frame = pd.concat([dimensionless_table(g, mass_model=models.get(profile, "sphere"))
                       for profile, g in points.groupby("profile", sort=False)]).loc[points.index]
    n_sat = sat[sat["state"] == "done"].groupby(list(POINT_KEYS))["saturated"].sum()
    frame["n_saturated"] = [int(n_sat.get(tuple(r[k] for k in POINT_KEYS), 0))
                            for _, r in frame.iterrows()]
    frame["replicas"] = [f"{int(r['n_replicas'])} of {int(r['n_runs'])}"
                         for _, r in frame.iterrows()]
    return frame


def _law_lines(laws: pd.DataFrame, comparisons: pd.DataFrame) -> list[str]:
    lines = []
    power = laws[laws["form"] == "power"]
    lines += ["### Free exponent: Q_s = A (u* - u_t)^alpha", "",
              "| engine | profile | points fitted | replicas | u_t | alpha | study's alpha | "
              "in interval | corr(u_t, alpha) | chi2/dof | note |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for _, r in power.iterrows():
        lines.append(f"| {r['engine']} | {r['profile']} | {r['n_fitted']} of {r['n_law_points']} | "
                     f"{r['replicas'] or '-'} | {value_ci(r, 'u_t')} | {value_ci(r, 'alpha')} | "
                     f"{fmt(r.get('alpha_ref'))} | {fmt(r.get('alpha_ref_in_ci'))} | "
                     f"{fmt(r.get('u_t_alpha_correlation'))} | {fmt(r['reduced_chi2'])} | "
                     f"{r['message'] or ''} |")
    lines += ["", "### All forms", "",
              "| engine | profile | law | A | u_t | alpha or u_c | chi2/dof | delta AIC |",
              "|---|---|---|---|---|---|---|---|"]
    for _, r in laws.iterrows():
        third = value_ci(r, "u_c") if r["form"] == "crossover" else value_ci(r, "alpha")
        lines.append(f"| {r['engine']} | {r['profile']} | {FORM_TEXT[r['form']]} | "
                     f"{value_ci(r, 'A')} | {value_ci(r, 'u_t')} | {third} | "
                     f"{fmt(r['reduced_chi2'])} | {fmt(r.get('delta_aic'))} |")
    lines += ["", "### Against the published forms", "",
              "`consistent`: the form is not rejected at 95 % (likelihood-ratio test against "
              "the free power law where it is nested in it; delta AIC <= 2 where not); for "
              "the quadratic rise near the threshold (crossover form), yes when the data "
              "resolve a quadratic range and '-' when they neither show nor exclude one. "
              "Table: `comparisons.csv`.", ""]
    if len(comparisons):
        lines.append(md_table(comparisons, ["engine", "profile", "reference", "law",
                                            "exponent", "exponent_lo", "exponent_hi",
                                            "p_value", "consistent", "delta_aic", "note"],
                              ["engine", "profile", "reference", "law", "exponent", "lo", "hi",
                               "p", "consistent", "delta AIC", "note"]))
    return lines


def _relaxation_lines(out: Path) -> list[str]:
    """What the sweep's relaxed beds (bed.relax, OUT/beds/) took and did."""
    folders = sorted(f for f in (out / BEDS_DIR).glob("relax-*") if f.is_dir())
    if not folders:
        return []
    done = [f for f in folders if run_state(f / "settle") == "done"]
    wall, times, moved = 0.0, set(), []
    for f in done:
        parts = [read_summary(f / p) or {} for p in ("flow", "settle")]
        wall += sum(float(p.get("wall_time_s") or 0.0) for p in parts)
        times.add(float(parts[0]["scene"]["run"]["duration"]))
        start = read_bed(f / "flow" / BED_FILE)
        end, _ = final_bed(f / "settle")
        moved.append(bed_surface_height(end.y, end.diameter, end.width, depth=end.depth)
                     - bed_surface_height(start.y, start.diameter, start.width,
                                          depth=start.depth))
    relax = ", ".join(f"{t:g}" for t in sorted(times))
    text = (f"Beds relaxed before the runs (`bed.relax`: {relax} t0 of the scene's flow on "
            f"edmd, then {SETTLE_TIME:g} t0 of settling; the project's "
            f"docs/results.md, 'Bed preparation'): {len(done)} of {len(folders)} in `beds/`, {wall:.0f} s of "
            "run time, not counted above")
    if moved:
        text += (f"; their surface, where the fluid is anchored, moved by {min(moved):+.2f} to "
                 f"{max(moved):+.2f} d (mean {np.mean(moved):+.2f} d)")
    return [text + ".", ""]


def write_report(out: str | Path) -> Path:
    """Write OUT/report.md and its tables and figures from OUT/plan.json and
    the run folders; returns the report's path."""
    out = Path(out)
    plan = read_plan(out)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    table = collect(out, plan)
    cap = plan.continuation.get("max_duration")
    # study runs ([study.NAME] of the sweep) have their own sections, not the flux laws
    sat = saturation_table(out, table[table["study"] == ""], cap)
    write_atomic(out / "saturation.csv", sat.to_csv(index=False, float_format="%.6g"))
    points = flux_points(sat)
    ptable = _point_table(points, sat) if len(points) else points
    write_atomic(out / "points.csv", points.to_csv(index=False, float_format="%.6g"))
    write_atomic(out / "dimensionless.csv", ptable.to_csv(index=False, float_format="%.6g"))
    laws, comparisons, fitted = flux_laws(points)
    write_atomic(out / "fluxlaws.csv", laws.to_csv(index=False, float_format="%.6g"))
    write_atomic(out / "comparisons.csv", comparisons.to_csv(index=False, float_format="%.6g"))
    pairs = cross_code(sat)
    write_atomic(out / "crosscode.csv", pairs.to_csv(index=False, float_format="%.6g"))

    figures = []
    mass_models = _mass_models(sat)
    own = own_fluids(out, sat)
    for profile, g in points.groupby("profile"):
        fluid_profile = g["fluid_profile"].iloc[0]
        fits = {engine: fitted.get((engine, profile)) for engine in g["engine"].unique()}
        figures.append(("Q_s against u*, " + profile,
                        flux_law_chart(g, fits, fig_dir / f"flux_{profile}.png",
                                       f"saturated flux, {profile}",
                                       forms=CHART_FORMS.get(fluid_profile, ("power",)),
                                       mass_model=mass_models.get(profile, "sphere"),
                                       own_fluid=own.get(profile))))
        examples = []
        done = sat[(sat["state"] == "done") & (sat["profile"] == profile)]
        for engine, ge in done.groupby("engine"):
            ge = ge[ge["bed_seed"] == ge["bed_seed"].min()].sort_values("u_star")
            for idx in sorted({0, len(ge) // 2, len(ge) - 1}):
                r = ge.iloc[idx]
                try:
                    ts = read_timeseries(out / "runs" / r["folder"])
                except (OSError, ValueError):
                    continue
                examples.append((f"{engine} u*={r['u_star']:g} bed {r['bed_seed']}", ts,
                                 r["t_sat"], r["Q_s"], bool(r["saturated"])))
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
              "broken ones (add `--retry-failed` to redo failed ones too), continues the runs "
              "that are still too short (up to the sweep file's cap) and rewrites "
              "this report (`pycoupling report FOLDER` rewrites it alone). The sweep file "
              "used is copied to `sweep.toml`, the plan of runs to `plan.json`.", "",
              "## Runs", "",
              f"{len(table)} planned: {counts.get('done', 0)} finished, "
              f"{counts.get('failed', 0)} failed, {counts.get('missing', 0)} missing. "
              f"Wall time of the finished runs: {np.nansum(table['wall_time_s']):.0f} s "
              "(all their parts, summed over cores).", ""]
    lines += _relaxation_lines(out)
    continued = sat[sat["segments"] > 1]
    if len(continued):
        lines += [f"{len(continued)} flux-law runs were continued from their saved state "
                  f"(each up to {int(continued['segments'].max()) - 1} times) because their "
                  "saturation check found them too short"
                  + (f"; the cap on a run's length is {cap:g} t0" if cap else "") + ".", ""]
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
            reason = r["reason"].splitlines()[0][:300] if r["reason"] else "?"
            lines.append(f"- `runs/{r['folder']}`: {reason}")
        lines.append("")
    least = float(plan.continuation.get("min_samples", N_EFF_MIN))
    least_note = "" if least == N_EFF_MIN else (
        f" (the sweep's [continuation] min_samples; the check's default is {N_EFF_MIN:g})")
    lines += ["## Saturation", "",
              "End of the transient t_sat (start that maximises the independent samples, "
              "Chodera 2016, moved later while a fitted exponential transient exceeds the "
              "error bar), Q_s over [t_sat, end] with its error sqrt(s^2 g / n) (g from the "
              "integrated autocorrelation time, Sokal's window), n_eff = n / g. A run is not "
              f"saturated when n_eff < {least:g}{least_note}, when its plateau drifts "
              "(halves differ by > 3 "
              "sigma) or when a fitted transient outlasts 3/4 of the run. Such a run is "
              "continued from its saved state by what the check asks for (all replicas of a "
              "point to the same length), up to the cap; `continuation` says what is left. "
              "Bed exhaustion (analysis/exhaustion.py), from the snapshots after t_sat: the "
              "grain layers that stayed at rest (displaced by less than half a diameter "
              "between snapshots) and the share of the bottom layer's grains that moved; a "
              "bed with fewer than 2 layers at rest, or more than 5 % of its bottom layer "
              "moving, is exhausted: its flux measures the bed's depth, and it is left out "
              "of the flux laws (`left out`). Table: `saturation.csv`.", ""]
    lines.append(md_table(sat[sat["state"] == "done"].sort_values(
        ["profile", "engine", "u_star", "bed_seed"]),
        ["engine", "profile", "u_star", "bed_seed", "duration", "Q_s", "Q_s_err", "t_sat",
         "n_eff", "saturated", "rest_layers", "bottom_moving", "exclude", "continuation"],
        ["engine", "profile", "u*", "bed", "length", "Q_s", "err", "t_sat", "n_eff",
         "saturated", "layers at rest", "bottom moving", "left out", "continuation"]))
    lines += ["## Flux-law points", "",
              "Each point (engine, profile, u*) is the mean over its replicas, the same "
              "scene on beds of other seeds (`bed` above), with an error that holds the "
              "scatter between beds and each run's own autocorrelation error "
              "(analysis/replicas.py: the error is sqrt(max(s^2, <e^2>) / n), s the replicas' "
              "standard deviation, <e^2> their mean squared own error). Runs that are not "
              "saturated or whose bed is exhausted do not count; a point with fewer than 2 "
              "replicas that count is left out of the fits (`left out`), and shown open on "
              "the chart. `replicas`: those that count, of all run. The fit uses the "
              "relative bed scatter pooled over each law's well-measured points "
              "(`Q_s_err_fit` in `points.csv`); a point where transport stopped on some "
              "of its beds and ran on others (`n_stopped`) takes no part in the pool "
              "and keeps its own error, or the pooled one if larger. Shields numbers "
              "Theta and dimensionless fluxes Q* for " + _assumptions(mass_models)
              + ". Tables: `points.csv`, `dimensionless.csv`.", ""]
    if len(ptable):
        n_points = len(ptable)
        n_ok = int((ptable["n_saturated"] >= 2).sum())
        n_fit = int((ptable["excluded"].fillna("") == "").sum())
        lines += [f"{n_ok} of {n_points} points ({100 * n_ok / n_points:.0f} %) have at "
                  f"least 2 saturated replicas; {n_fit} are fitted.", ""]
        air, water = (f.name for f in FLUIDS)
        lines.append(md_table(ptable, ["engine", "profile", "u_star", "Q_s", "Q_s_err",
                                       "replicas", "n_saturated", "bed_scatter",
                                       f"Theta_{air}", f"Theta_{water}", f"Qstar_{air}",
                                       f"Qstar_{water}", "excluded"],
                              ["engine", "profile", "u*", "Q_s", "err", "replicas",
                               "saturated", "bed scatter", f"Theta {air}", f"Theta {water}",
                               f"Q* {air}", f"Q* {water}", "left out"]))
    lines += ["## Flux laws", "",
              "Weighted least squares of each form on the fitted points of each engine and "
              "profile, with 95 % profile-likelihood intervals in brackets (the set of "
              "values a likelihood-ratio test does not reject; where chi^2/dof > 1 the "
              "errors are scaled by it, as the Particle Data Group does, and the threshold "
              "is F(1, dof)), not Wald's symmetric ones: u_t and alpha are strongly "
              "correlated and chi^2 is far from quadratic near the threshold "
              "(analysis/fits.py). The original study (Osanloo 2008) reports "
              + " and ".join(f"alpha = {a:g} ({p})" for p, a in ORIGINAL_STUDY_ALPHA.items())
              + ", with a quadratic rise near the threshold for the parabolic one. "
              "Table: `fluxlaws.csv`; delta AIC compares forms (0 = best).", ""]
    if len(laws):
        lines += _law_lines(laws, comparisons)
        lines.append("")
    else:
        lines += ["(no finished runs to fit)", ""]
    # '## Fluid feedback' (pycoupling.report.feedback_report, feedback.csv,
    # feedback_laws.csv, figures/feedback_*.png) when flux-law runs have feedback
    lines += feedback_section(out, sat, points, laws, fig_dir)
    lines += ["## Cross-code validation", "",
              "Both engines at each point, from the very same beds (checked: `same bed` "
              "compares the bed files' hashes). Q edmd and Q LIGGGHTS are the replica means "
              "of the runs that count (`n`: their replicas); the difference is paired bed by "
              "bed (each bed on both engines, `pairs`) and combined over beds as replicas "
              f"are; the engines agree at a u* when |difference| < {AGREEMENT_Z:g} of its "
              "error bars. Where an engine has no run that counts, all finished runs are "
              "compared (`runs that count`: no). Table: `crosscode.csv`.", ""]
    lines.append(md_table(pairs, ["profile", "u_star", "Q_edmd", "Q_edmd_err", "n_edmd",
                                  "Q_liggghts", "Q_liggghts_err", "n_liggghts", "ratio",
                                  "ratio_err", "difference", "difference_err", "n_pairs",
                                  "agree", "counted", "same_bed"],
                          ["profile", "u*", "Q edmd", "err", "n", "Q LIGGGHTS", "err", "n",
                           "ratio", "err", "difference", "err", "pairs", "agree",
                           "runs that count", "same bed"]))
    lines.append(_cross_code_text(pairs, scene0, mass_models))
    lines += crosscode_section(out, table, plan, fig_dir)  # '## Why the engines differ'
    lines += study_sections(out, table, plan, fig_dir)  # accuracy; failures; finite size
    lines += grain_section(out, table, fig_dir)  # '## Grain statistics', runs with snapshots
    # '## 2D against 3D' (pycoupling.report.dimensions_report, dimensions.csv) when
    # the sweep has both quasi-2D and 3D runs
    lines += dimension_section(out, sat)
    lines += ["## Figures", ""]
    for caption, path in figures:
        lines.append(f"![{caption}]({path.relative_to(out)})")
        lines.append("")
    report = out / "report.md"
    write_atomic(report, "\n".join(lines) + "\n")
    return report
