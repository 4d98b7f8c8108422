"""The report section 'Fluid feedback' of a sweep with flux-law runs whose
scene has fluid.feedback = 'momentum' (the shipped sweep `feedback`): tables
feedback.csv and feedback_laws.csv, figures figures/feedback_*.png, the text.
A sweep without such runs gets no section.

Order of ``feedback_section``:
1. the flux-law runs of the saturation table with what their folders say of
   the fluid (``run_table``): from params.json's scene, the feedback mode, s
   and rho_p (pycoupling.fluid_column.relations) and the Shields number
   (analysis.feedback_laws.shields_number); from summary.json, tau_f(bed)/tau
   (fluid_bed_stress_ratio, over the run's second half, with its blocking
   error) and the momentum balance residual (tau_f + tau_g - tau) / tau_bed at
   each height of fluid_balance, with its blocking error.  The keys are the
   engines' common ones: a LIGGGHTS run with feedback reads like an
   event-driven one;
2. per flux-law point (``point_table``; the sweep report's points, replica
   means with the pooled bed scatter): Theta, Q* = q / (rho_p d sqrt((s - 1)
   g d)) (analysis.feedback_laws.dimensionless_flux), the stress ratio's
   replica mean over the runs that count (analysis.replicas.combine_replicas;
   all finished runs, marked, where none counts), the balance residual's
   replica mean at each height, of which the largest in size with its error,
   and the published laws at the point's Theta -> feedback.csv;
3. the laws (``law_table``): for every (engine, profile) of the sweep, the
   power law Q_s = A (u* - u_t)^alpha of the sweep's flux-law fits
   (analysis.fits, as for the imposed fluid) and the same form in the
   dimensionless variables, Q* = A (Theta - Theta_t)^alpha, fitted with the
   same code to the same points; the relative half-width of alpha's 95 %
   interval; the imposed fluid's laws of the same sweep beside the feedback
   ones -> feedback_laws.csv; with and without feedback at a common u*
   (engine, fluid profile), the ratio of the fluxes;
4. the figures (analysis.feedback_charts): tau_f(bed)/tau against u* with
   Owen's tau_t/tau from each law's u_t; u(h) with and without grains at up
   to three u* per profile (profile_end, averaged over a point's finished
   runs); Q* against Theta per engine beside Meyer-Peter & Mueller and Wong &
   Parker (log) or the laminar Theta^3 slope (parabolic).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.feedback_charts import GUIDE_DECADES, bed_stress_chart, profile_chart, qstar_chart
from analysis.feedback_laws import (MPM, WONG_PARKER, dimensionless_flux, mpm,
                                    relative_half_width, shields_number, wong_parker)
from analysis.fits import fit_flux_law, fit_points
from analysis.replicas import combine_replicas

from ..fluid_column import BALANCE_HEIGHTS, relations
from ..results import read_params, read_summary, write_atomic
from ..scene import scene_from_dict
from .markdown import fmt, md_table, value_ci

POINT_KEYS = ("engine", "profile", "fluid_profile", "u_star")
#: the issue's test of a law: the exponent's 95 % interval within +-25 % of its value
ALPHA_TOLERANCE = 0.25
#: the profiles chart shows up to this many u* per profile label
PROFILE_CHART_POINTS = 3
#: a run's balance residual at each of BALANCE_HEIGHTS, and its error
BALANCE_RUN_COLUMNS = tuple(f"balance_{h:g}d{tail}" for h in BALANCE_HEIGHTS
                            for tail in ("", "_err"))
RUN_COLUMNS = ("feedback", "bed_relax", "density_ratio", "rho_p", "tau_drag", "Theta",
               "ratio", "ratio_err") + BALANCE_RUN_COLUMNS


def _scene(folder: Path):
    """The run's scene from its params.json (None without one)."""
    data = (read_params(folder) or {}).get("scene")
    return scene_from_dict(data) if data else None


def run_table(out: Path, sat: pd.DataFrame) -> pd.DataFrame:
    """The flux-law runs of `sat` (pycoupling.report.runs.saturation_table)
    with RUN_COLUMNS (module notes, step 1): feedback 'momentum' or 'none';
    for runs whose fluid has no column (profile 'none') the numbers are NaN."""
    rows = []
    for _, r in sat.iterrows():
        folder = Path(out) / "runs" / r["folder"]
        row = {**r.to_dict(), **{c: math.nan for c in RUN_COLUMNS}, "feedback": "none"}
        scene = _scene(folder)
        if scene is not None:
            fl = scene.fluid
            row["feedback"] = str(fl.feedback)
            row["bed_relax"] = float(scene.bed.relax)
            if fl.profile in ("log", "parabolic"):
                rel = relations(scene)
                row.update(density_ratio=float(rel["density_ratio"]), rho_p=float(rel["rho_p"]),
                           tau_drag=float(fl.tau),
                           Theta=float(shields_number(fl.profile, fl.u_star,
                                                      rel["density_ratio"], fl.tau)))
        if r["state"] == "done":
            summary = read_summary(folder) or {}
            ratio = summary.get("fluid_bed_stress_ratio")
            if ratio is not None:
                row["ratio"] = float(ratio)
                row["ratio_err"] = float(summary.get("fluid_bed_stress_ratio_err", math.nan))
            fb = summary.get("fluid_balance") or {}
            for h, v, e in zip(fb.get("heights") or [], fb.get("residual") or [],
                               fb.get("residual_err") or []):
                name = f"balance_{float(h):g}d"
                if name in row and v is not None:
                    row[name] = float(v)
                    row[f"{name}_err"] = math.inf if e is None else float(e)
        rows.append(row)
    return pd.DataFrame(rows, columns=list(sat.columns) + list(RUN_COLUMNS))


def own_fluids(out: Path, sat: pd.DataFrame) -> dict:
    """{profile: its runs' own fluid} for the flux-law profiles with fluid
    feedback (the secondary axes of their flux-law figures, analysis.charts.
    secondary_scales): fluid_profile, density_ratio, rho_p and tau_drag of the
    profile's first run (one scene per profile: they are the same in all)."""
    runs = run_table(out, sat)
    fb = runs[(runs["feedback"] != "none") & np.isfinite(runs["rho_p"].astype(float))]
    return {profile: {"fluid_profile": str(g["fluid_profile"].iloc[0]),
                      "density_ratio": float(g["density_ratio"].iloc[0]),
                      "rho_p": float(g["rho_p"].iloc[0]), "tau_drag": float(g["tau_drag"].iloc[0])}
            for profile, g in fb.groupby("profile")}


def _counting(runs: pd.DataFrame) -> tuple[pd.DataFrame, bool]:
    """Those of `runs` that count (none excluded) and True; if none counts,
    all of `runs` and False."""
    use = runs[runs["exclude"].fillna("") == ""]
    return (use, True) if len(use) else (runs, False)


def _ratio_of(runs: pd.DataFrame) -> tuple[float, float, int, bool]:
    """The replica mean of tau_f(bed)/tau and its error, over the runs that
    count, else over all finished runs with a ratio (counted False)."""
    use, counted = _counting(runs[(runs["state"] == "done")
                                  & np.isfinite(runs["ratio"].astype(float))])
    if not len(use):
        return math.nan, math.nan, 0, False
    est = combine_replicas(use["ratio"].to_numpy(float), use["ratio_err"].to_numpy(float))
    return est.mean, est.error, est.n, counted


def _balance_of(runs: pd.DataFrame) -> tuple[float, float]:
    """The momentum balance of a point: at each height, the replica mean of
    the runs' residuals (those that count, else all finished ones) with its
    error (analysis.replicas.combine_replicas); of the heights, the residual
    largest in size and its error.  The replica mean, not the largest run:
    a run's residual of a lagged closure is noise of 1 to 3 % of tau_bed (the
    fluid's profile follows the grains' stress by half a window; over the run
    its mean is an edge term, about window / (2 T) times the change of tau_g
    between the ends), so the largest of a point's runs is biased upwards."""
    use, _ = _counting(runs[runs["state"] == "done"])
    best = (math.nan, math.nan)
    for h in BALANCE_HEIGHTS:
        v = use[f"balance_{h:g}d"].to_numpy(float)
        e = use[f"balance_{h:g}d_err"].to_numpy(float)
        ok = np.isfinite(v)
        if not ok.any():
            continue
        est = combine_replicas(v[ok], e[ok])
        if not math.isfinite(best[0]) or abs(est.mean) > abs(best[0]):
            best = (est.mean, est.error)
    return best


def point_table(runs: pd.DataFrame, points: pd.DataFrame) -> pd.DataFrame:
    """One row per flux-law point of `points` (sweep_report.flux_points) that
    has a fluid column, with feedback, s, rho_p, Theta, Qstar, Qstar_err,
    Qstar_err_fit, ratio, ratio_err, n_ratio, counted, Theta_f_bed (Theta
    times the ratio: the fluid's own stress at the bed), balance and
    balance_err (``_balance_of``), and the published laws at Theta (module
    notes, step 2)."""
    rows = []
    for _, p in points.iterrows():
        sel = np.ones(len(runs), bool)
        for k in POINT_KEYS:
            sel &= (runs[k] == p[k]).to_numpy()
        g = runs[sel]
        if not len(g) or not np.isfinite(g["rho_p"].astype(float)).any():
            continue
        first = g.iloc[0]
        s, rho_p = float(first["density_ratio"]), float(first["rho_p"])
        theta = float(first["Theta"])
        ratio, ratio_err, n_ratio, counted = _ratio_of(g)
        balance, balance_err = _balance_of(g)
        err_fit = p.get("Q_s_err_fit", p["Q_s_err"])
        row = {**p.to_dict(), "feedback": str(first["feedback"]),
               "bed_relax": float(first["bed_relax"]), "density_ratio": s,
               "rho_p": rho_p, "Theta": theta,
               "Qstar": float(dimensionless_flux(p["Q_s"], rho_p, s)),
               "Qstar_err": float(dimensionless_flux(p["Q_s_err"], rho_p, s)),
               "Qstar_err_fit": float(dimensionless_flux(err_fit, rho_p, s)),
               "ratio": ratio, "ratio_err": ratio_err, "n_ratio": n_ratio, "counted": counted,
               "Theta_f_bed": theta * ratio if math.isfinite(ratio) else math.nan,
               "balance": balance, "balance_err": balance_err,
               "Qstar_mpm": math.nan, "Qstar_wong_parker": math.nan, "C_cubic": math.nan}
        if p["fluid_profile"] == "log":
            row["Qstar_mpm"] = float(mpm(theta))
            row["Qstar_wong_parker"] = float(wong_parker(theta))
        else:  # the prefactor a cubic law through this point would have
            row["C_cubic"] = row["Qstar"] / theta ** 3 if theta > 0 else math.nan
        rows.append(row)
    extra = ["feedback", "bed_relax", "density_ratio", "rho_p", "Theta", "Qstar", "Qstar_err",
             "Qstar_err_fit", "ratio", "ratio_err", "n_ratio", "counted", "Theta_f_bed",
             "balance", "balance_err", "Qstar_mpm", "Qstar_wong_parker", "C_cubic"]
    return pd.DataFrame(rows, columns=list(points.columns) + [c for c in extra
                                                              if c not in points.columns])


LAW_COLUMNS = ["engine", "profile", "fluid_profile", "feedback", "n_fitted", "n_points",
               "u_t", "u_t_lo", "u_t_hi", "alpha", "alpha_lo", "alpha_hi", "alpha_rel",
               "within_tolerance", "Theta_t", "Theta_t_lo", "Theta_t_hi", "alpha_Theta",
               "alpha_Theta_lo", "alpha_Theta_hi", "alpha_Theta_rel", "reduced_chi2", "message"]


def law_table(table: pd.DataFrame, laws: pd.DataFrame | None = None
              ) -> tuple[pd.DataFrame, dict]:
    """The power laws of every (engine, profile) of `table` (``point_table``'s
    rows), feedback and imposed: in u* (the sweep's fit from `laws`,
    sweep_report.flux_laws' table, or fitted here when it has none) and in
    Theta (fitted here, analysis.fits.fit_flux_law on Theta, Q* and
    Qstar_err_fit of the fitted points).  Returns (LAW_COLUMNS,
    {(engine, profile): FluxLawFit in Theta})."""
    rows, theta_fits = [], {}
    for (engine, profile), g in table.groupby(["engine", "profile"], sort=True):
        used = g[g["excluded"].fillna("") == ""]
        row = {"engine": engine, "profile": profile, "fluid_profile": g["fluid_profile"].iloc[0],
               "feedback": g["feedback"].iloc[0], "n_fitted": len(used), "n_points": len(g)}
        power = None
        if laws is not None and len(laws):
            sel = laws[(laws["engine"] == engine) & (laws["profile"] == profile)
                       & (laws["form"] == "power")]
            if len(sel):
                power = sel.iloc[0].to_dict()
        if power is None:
            power = fit_points(g, forms=("power",))["power"].as_row()
        for name in ("u_t", "alpha"):
            for suffix in ("", "_lo", "_hi"):
                row[name + suffix] = float(power.get(name + suffix, math.nan))
        row["alpha_rel"] = relative_half_width(row["alpha"], row["alpha_lo"], row["alpha_hi"])
        row["within_tolerance"] = (bool(row["alpha_rel"] <= ALPHA_TOLERANCE)
                                   if math.isfinite(row["alpha_rel"]) else None)
        row["reduced_chi2"] = float(power.get("reduced_chi2", math.nan))
        fit = fit_flux_law(used["Theta"], used["Qstar"], used["Qstar_err_fit"], "power")
        theta_fits[(engine, profile)] = fit
        if fit.ok:
            lo, hi = fit.interval("u_t")
            a_lo, a_hi = fit.interval("alpha")
            row.update(Theta_t=fit["u_t"], Theta_t_lo=lo, Theta_t_hi=hi, alpha_Theta=fit["alpha"],
                       alpha_Theta_lo=a_lo, alpha_Theta_hi=a_hi,
                       alpha_Theta_rel=relative_half_width(fit["alpha"], a_lo, a_hi))
        messages = []  # the u* and the Theta fits, each message once
        for m in (str(power.get("message") or ""), fit.message):
            if m and m != "nan" and m not in messages:
                messages.append(m)
        row["message"] = "; ".join(messages)
        rows.append(row)
    return pd.DataFrame(rows, columns=LAW_COLUMNS), theta_fits


def with_and_without(table: pd.DataFrame) -> pd.DataFrame:
    """Feedback against imposed fluid at each (engine, fluid profile, u*)
    that the sweep has both of: Q_s of each (replica means), their ratio with
    its error (first order), and each one's bed.relax (how its beds were
    prepared: 0, as deposited)."""
    fb, im = table[table["feedback"] != "none"], table[table["feedback"] == "none"]
    pairs = fb.merge(im, on=["engine", "fluid_profile", "u_star"], suffixes=("_fb", "_im"))
    rows = []
    for _, r in pairs.iterrows():
        q1, e1, q0, e0 = r["Q_s_fb"], r["Q_s_err_fb"], r["Q_s_im"], r["Q_s_err_im"]
        ratio = q1 / q0 if q0 else math.nan
        err = abs(ratio) * math.hypot(e1 / q1, e0 / q0) if q0 and q1 else math.nan
        rows.append({"engine": r["engine"], "fluid_profile": r["fluid_profile"],
                     "u_star": r["u_star"], "Q_feedback": q1, "Q_feedback_err": e1,
                     "Q_imposed": q0, "Q_imposed_err": e0, "ratio": ratio, "ratio_err": err,
                     "ratio_fluid_bed": r["ratio_fb"], "relax_feedback": r["bed_relax_fb"],
                     "relax_imposed": r["bed_relax_im"]})
    return pd.DataFrame(rows, columns=["engine", "fluid_profile", "u_star", "Q_feedback",
                                       "Q_feedback_err", "Q_imposed", "Q_imposed_err", "ratio",
                                       "ratio_err", "ratio_fluid_bed", "relax_feedback",
                                       "relax_imposed"])


def mean_profiles(out: Path, runs: pd.DataFrame, table: pd.DataFrame, label: str) -> list[dict]:
    """For up to PROFILE_CHART_POINTS u* of the feedback profile `label` (its
    lowest, middle and highest), per engine, profile_end averaged over the
    point's finished runs (interpolated onto the first run's heights if a
    grid differs)."""
    sub = table[(table["profile"] == label)]
    u_all = sorted(sub["u_star"].unique())
    picks = sorted({u_all[i] for i in {0, len(u_all) // 2, len(u_all) - 1}}) if u_all else []
    out_rows = []
    for engine in sorted(sub["engine"].unique()):
        for u in picks[:PROFILE_CHART_POINTS]:
            g = runs[(runs["engine"] == engine) & (runs["profile"] == label)
                     & (runs["u_star"] == u) & (runs["state"] == "done")]
            h0, us, imposed = None, [], []
            for folder in g["folder"]:
                end = ((read_summary(Path(out) / "runs" / folder) or {}).get("fluid_feedback")
                       or {}).get("profile_end")
                if not end or "h" not in end:
                    continue
                h = np.asarray(end["h"], float)
                if h0 is None:
                    h0 = h
                us.append(np.interp(h0, h, np.asarray(end["u"], float)))
                imposed.append(np.interp(h0, h, np.asarray(end["u_imposed"], float)))
            if us:
                out_rows.append({"engine": engine, "u_star": float(u), "n_runs": len(us),
                                 "h": h0, "u": np.mean(us, axis=0),
                                 "u_imposed": np.mean(imposed, axis=0)})
    return out_rows


def _law_line(r) -> str:
    def ci(name):
        return value_ci(r, name)
    rel = f"+-{100 * r['alpha_rel']:.0f} %" if math.isfinite(r["alpha_rel"]) else "-"
    rel_t = f"+-{100 * r['alpha_Theta_rel']:.0f} %" if math.isfinite(r["alpha_Theta_rel"]) else "-"
    kind = "feedback" if r["feedback"] != "none" else "imposed"
    return (f"| {r['engine']} | {r['profile']} | {kind} | {r['n_fitted']} of {r['n_points']} | "
            f"{ci('u_t')} | {ci('alpha')} | {rel} | {fmt(r['within_tolerance'])} | "
            f"{ci('Theta_t')} | {ci('alpha_Theta')} | {rel_t} | {fmt(r['reduced_chi2'])} | "
            f"{r['message'] or ''} |")


def feedback_section(out: Path, sat: pd.DataFrame, points: pd.DataFrame,
                     laws: pd.DataFrame | None, fig_dir: Path) -> list[str]:
    """'## Fluid feedback' (module notes), or nothing when no flux-law run of
    the sweep has feedback.  sat: the flux-law runs' saturation table; points:
    the sweep report's flux-law points; laws: its fluxlaws table.  Writes
    feedback.csv, feedback_laws.csv and figures/feedback_*.png."""
    out = Path(out)
    if not len(sat):
        return []
    runs = run_table(out, sat)
    if not (runs["feedback"] != "none").any():
        return []
    table = point_table(runs, points)
    write_atomic(out / "feedback.csv", table.to_csv(index=False, float_format="%.6g"))
    law, theta_fits = law_table(table, laws)
    write_atomic(out / "feedback_laws.csv", law.to_csv(index=False, float_format="%.6g"))
    both = with_and_without(table)
    fb = table[table["feedback"] != "none"]
    imposed = table[table["feedback"] == "none"]
    fb_laws = law[law["feedback"] != "none"]

    figures = []
    if len(fb):
        owen = fb_laws[["engine", "profile", "fluid_profile", "u_t", "u_t_lo", "u_t_hi"]]
        figures.append(("tau_f at the bed over tau against u*",
                        bed_stress_chart(fb, owen, fig_dir / "feedback_bed_stress.png")))
    for label, g in fb.groupby("profile", sort=True):
        fluid = str(g["fluid_profile"].iloc[0])
        profiles = mean_profiles(out, runs, table, label)
        if profiles:
            figures.append((f"fluid profiles with and without grains, {label}",
                            profile_chart(profiles, fluid,
                                          fig_dir / f"feedback_profiles_{label}.png")))
        fits = {engine: theta_fits.get((engine, label)) for engine in g["engine"].unique()}
        figures.append((f"Q* against Theta, {label}",
                        qstar_chart(g, fits, fluid, fig_dir / f"feedback_qstar_{label}.png",
                                    imposed=imposed[imposed["fluid_profile"] == fluid])))

    s_values = ", ".join(f"{v:g}" for v in sorted(set(fb["density_ratio"].round(6))))
    lines = ["## Fluid feedback", "",
             "The flux-law points whose fluid the grains slow (`fluid.feedback = \"momentum\"`: "
             "a 1D momentum balance, tau_f = tau - tau_g, solved anew every `fluid.dt_fluid` "
             "from the grains' stress over `fluid.window`; the project's docs/model.md, 'Fluid "
             "feedback'), with those of the imposed fluid of the same sweep beside them where "
             "it has any. Tables: `feedback.csv` (points), `feedback_laws.csv`.", "",
             "**What is computed.**",
             "- **tau_f(bed)/tau**: each run's `fluid_bed_stress_ratio` (summary.json: the "
             "fluid's stress at the bed surface over the flow's total stress there, from the "
             "window each profile was solved from, over the run's second half, with a blocking "
             "error), averaged over the point's replicas that count, as Q_s is "
             "(analysis/replicas.py); where none counts, over all its finished runs "
             "(`ratio counted` no). Owen (1964): at saturation the fluid's stress at the bed "
             "falls towards the threshold's, tau_f(bed) -> tau_t, so the ratio should fall as "
             "tau_t / tau, (u_t/u*)^2 for the log profile and u_t/u* for the film (tau ~ u*); "
             "the chart draws that with the u_t of each engine's fitted law (not fitted to "
             "the ratio). `Theta_f(bed)` is Theta times the ratio. `balance`: the momentum "
             "balance (tau_f + tau_g - tau) / tau_bed over each run's second half at the "
             "heights of `fluid_balance` (0.5, 2, 5 d; tau_f of the profile the grains felt, "
             "tau_g what they took), averaged over the runs that count at each height; the "
             "largest in size of the three, with its error (`err`: the replicas' scatter, or "
             "the runs' own blocking errors if larger). One run's residual is noise of 1 to 3 "
             "% of tau_bed, since the profile follows the grains' stress over `fluid.window`.",
             f"- **Theta and Q\\*** with the runs' own fluid, s = rho_p/rho_f = {s_values} "
             "(`fluid.density_ratio`) and rho_p of their grains (6/pi mean-grain masses per "
             "d^3 for sphere masses, 4/pi for disk masses; pycoupling/fluid_column.py): "
             "Theta = tau / ((rho_p - rho_f) g d) with tau the flow's total stress at the bed, "
             "u*^2/(s - 1) for the log profile and s u*/(9 (s - 1) tau_drag) for the film "
             "(tau = 2 mu u*/d, mu = rho_p d^2/(18 tau_drag), the Stokes viscosity of the drag "
             "time). Q\\* = q / (rho_p d sqrt((s - 1) g d)) with q the mass flux per unit "
             "width: the project's Q_s (m / t0 per slab one d thick, or divided by the span "
             "in 3D) is q in units of m/(t0 d), so Q\\* = Q_s / (rho_p sqrt(s - 1)) "
             "(analysis/feedback_laws.py: dimensionless_flux). The imposed fluid's points are "
             "converted alike, with their scenes' `fluid.density_ratio` (which that fluid "
             "uses for nothing else). These are not the sand-in-air "
             "and sand-in-water numbers of the flux-law charts and `dimensionless.csv`, "
             "which read Q_s as quartz sand in those fluids.",
             "- **The laws**, the power form of the flux laws above (analysis/fits.py: "
             "weighted least squares on the fitted points, errors pooled over the law, 95 % "
             "profile-likelihood intervals), in u* and, fitted alike to the same points, in "
             "the dimensionless variables: Q\\* = A (Theta - Theta_t)^alpha_Theta. For the film "
             "Theta is proportional to u*, so alpha_Theta = alpha; for the log profile "
             "Theta ~ u*^2 and the two differ. `+-`: the larger distance from alpha to its "
             f"interval's ends over alpha; `within {100 * ALPHA_TOLERANCE:.0f} %`: the "
             "issue's test of a converged law.",
             "- **Published laws, for comparison, not fitted**: Meyer-Peter & Mueller 1948, "
             f"Q\\* = {MPM[0]:g} (Theta - {MPM[1]:g})^{MPM[2]:g}, and Wong & Parker 2006 "
             f"(J. Hydraul. Eng. 132, 1159), Q\\* = {WONG_PARKER[0]:g} (Theta - "
             f"{WONG_PARKER[1]:g})^{WONG_PARKER[2]:g}, turbulent bedload in water, beside the "
             "log profile (`Q* MPM`, `Q* WP`: their values at the point's Theta). For the "
             "laminar film: Q\\* grows about as Theta^3 well above threshold (Kidanemariam & "
             "Uhlmann 2014, IJMF 67, 174, DNS: the particle flow rate varies with the third "
             "power of the Shields number once the threshold is exceeded; Charru, Mouilleron "
             "& Eiff 2004, JFM 519, 55, the erosion-deposition model; Aussillous et al. 2013, "
             "JFM 736, 594, the experiments). The project's sources (its FEEDBACK.md) give the "
             "exponent and no prefactor, so the chart draws lines of slope 3, Q\\* = C Theta^3 "
             f"at C = 10^k (k = {GUIDE_DECADES[0]} to {GUIDE_DECADES[-1]}), and the table "
             "gives `C` = Q\\*/Theta^3 of each point: constant where the points follow the "
             "cubic law. Compare alpha_Theta with 3 (film) and 1.5 (log).", ""]
    if not len(fb):
        return lines + ["No flux-law point with feedback has finished runs yet.", ""]
    lines += ["### The points", ""]
    lines.append(md_table(table.sort_values(["feedback", "profile", "engine", "u_star"]),
                          ["engine", "profile", "feedback", "u_star", "Q_s", "Q_s_err",
                           "n_replicas", "Theta", "Qstar", "Qstar_err", "ratio", "ratio_err",
                           "counted", "Theta_f_bed", "balance", "balance_err", "Qstar_mpm",
                           "Qstar_wong_parker", "C_cubic", "excluded"],
                          ["engine", "profile", "feedback", "u*", "Q_s", "err", "replicas",
                           "Theta", "Q*", "err", "tau_f(bed)/tau", "err", "ratio counted",
                           "Theta_f(bed)", "balance", "err", "Q* MPM", "Q* WP", "C", "left out"]))
    lines += ["### The laws, with feedback and with the imposed fluid", "",
              "| engine | profile | fluid | points fitted | u_t | alpha | +- | "
              f"within {100 * ALPHA_TOLERANCE:.0f} % | Theta_t | alpha_Theta | +- | chi2/dof | "
              "note |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for _, r in law.sort_values(["feedback", "profile", "engine"]).iterrows():
        lines.append(_law_line(r))
    lines.append("")
    for _, r in fb_laws.iterrows():
        if not math.isfinite(r["alpha"]):
            continue
        ref = 1.5 if r["fluid_profile"] == "log" else 3.0
        a, lo, hi = r["alpha_Theta"], r["alpha_Theta_lo"], r["alpha_Theta_hi"]
        if math.isfinite(a):
            inside = "inside" if lo <= ref <= hi else "outside"
            lines.append(f"- {r['engine']}, {r['profile']}: alpha_Theta = {a:.3g} [{lo:.3g}, "
                         f"{hi:.3g}]; the published exponent {ref:g} is {inside} the interval.")
    lines.append("")
    if len(both):
        lines += ["### With and without feedback at the same u*", "",
                  "The same u* and bed seeds, the fluid slowed by the grains or imposed: "
                  "Q_feedback / Q_imposed (replica means). `relax`: each one's `bed.relax` "
                  "(t0 of the flow on edmd before the run; 0: the bed as deposited).", ""]
        lines.append(md_table(both, ["engine", "fluid_profile", "u_star", "Q_feedback",
                                     "Q_feedback_err", "Q_imposed", "Q_imposed_err", "ratio",
                                     "ratio_err", "ratio_fluid_bed", "relax_feedback",
                                     "relax_imposed"],
                              ["engine", "profile", "u*", "Q feedback", "err", "Q imposed",
                               "err", "ratio", "err", "tau_f(bed)/tau", "relax feedback",
                               "relax imposed"]))
    lines += ["### Figures", ""]
    for caption, path in figures:
        lines += [f"![{caption}]({path.relative_to(out)})", ""]
    return lines
