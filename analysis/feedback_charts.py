"""Charts of the report's 'Fluid feedback' section (pycoupling/report/
feedback_report.py): the fluid's share of the bed stress against u* (Owen),
the fluid profiles with and without grains, and Q* against the Shields
number beside the published laws.  Drawing only: every number is computed in
analysis/feedback_laws.py and the report module.  PNG, written atomically
(analysis.charts.save_figure).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .charts import ENGINE_STYLE, plt, save_figure
from .feedback_laws import (LAMINAR_EXPONENT, MPM, WONG_PARKER, laminar_cubic_guide, mpm,
                            owen_ratio, wong_parker)

#: the laminar guide lines Q* = C Theta^3 are drawn at C = 10^k for these k
GUIDE_DECADES = range(-3, 3)


def _style(engine: str) -> dict:
    return dict(ENGINE_STYLE.get(engine, dict(color="tab:green", marker="^", label=engine)))


def _panels(n: int, width: float = 5.6, height: float = 4.6):
    fig, axes = plt.subplots(1, max(n, 1), figsize=(width * max(n, 1), height), squeeze=False)
    return fig, list(axes[0])


def bed_stress_chart(points: pd.DataFrame, owen: pd.DataFrame, path: Path) -> Path:
    """tau_f(bed) / tau against u*, one panel per fluid profile, one series per
    engine with its error bars.

    points: columns engine, profile (the sweep's label), fluid_profile,
    u_star, ratio, ratio_err and counted (False: no run of the point counts,
    all finished runs averaged; drawn open); one panel per profile label.
    owen: one row per (engine, profile) with u_t, u_t_lo, u_t_hi, the
    threshold of the fitted feedback law: the ratio tau_t / tau that
    Owen's hypothesis gives (analysis.feedback_laws.owen_ratio) is drawn as a
    dashed line, its band from the interval of u_t."""
    labels = sorted(points["profile"].unique())
    fig, axes = _panels(len(labels))
    for ax, label in zip(axes, labels):
        sub = points[points["profile"] == label]
        fluid = str(sub["fluid_profile"].iloc[0])
        for engine, g in sub.groupby("engine"):
            style = _style(engine)
            counted = g["counted"].astype(bool)
            if counted.any():
                ax.errorbar(g.loc[counted, "u_star"], g.loc[counted, "ratio"],
                            yerr=g.loc[counted, "ratio_err"], ls="none", capsize=3, **style)
            if (~counted).any():
                ax.errorbar(g.loc[~counted, "u_star"], g.loc[~counted, "ratio"],
                            yerr=g.loc[~counted, "ratio_err"], ls="none", capsize=3,
                            color=style["color"], marker=style["marker"], mfc="none",
                            label=f"{engine}: no run counts (all finished runs)")
            law = owen[(owen["engine"] == engine) & (owen["profile"] == label)]
            if len(law) and np.isfinite(float(law["u_t"].iloc[0])):
                r = law.iloc[0]
                u = np.linspace(max(float(r["u_t"]), 1e-3) * 1.001,
                                float(sub["u_star"].max()) * 1.05, 200)
                ax.plot(u, owen_ratio(fluid, u, float(r["u_t"])), color=style["color"], ls="--",
                        lw=1, label=f"{engine}: tau_t/tau, u_t = {r['u_t']:.3g} of the fitted law")
                if np.isfinite(float(r["u_t_lo"])) and np.isfinite(float(r["u_t_hi"])):
                    ax.fill_between(u, owen_ratio(fluid, u, float(r["u_t_lo"])),
                                    owen_ratio(fluid, u, float(r["u_t_hi"])),
                                    color=style["color"], alpha=0.12, lw=0)
        ax.axhline(1.0, color="0.5", lw=0.8, ls=":")
        ax.text(0.02, 0.97, "1: the imposed fluid (no grain takes momentum)", fontsize=7,
                transform=ax.transAxes, va="top", color="0.4")
        ax.set_ylim(0.0, 1.08)
        ax.set_xlabel("u* / sqrt(g d)")
        ax.set_ylabel("tau_f(bed) / tau")
        ax.set_title(f"fluid's share of the bed stress, {label} ({fluid} profile)", fontsize=10)
        ax.legend(fontsize=6.5, loc="lower left")
    fig.text(0.01, -0.02, "Points: the replica mean of each run's tau_f(bed)/tau over its second "
             "half (summary.json, fluid_bed_stress_ratio), error bars one sigma of the mean over "
             "beds. Dashed: the ratio if the fluid stress at the bed fell exactly to the "
             "threshold's (Owen 1964), tau_t/tau = (u_t/u*)^2 (log) or u_t/u* (laminar film), "
             "u_t from the fitted power law of the same points' fluxes (band: its 95 % interval); "
             "not fitted to the ratio.", fontsize=6.5, wrap=True, va="top")
    fig.tight_layout()
    return save_figure(fig, path)


def profile_chart(profiles: list[dict], fluid_profile: str, path: Path) -> Path:
    """u(h) with grains (solid) and without (dashed: the imposed profile), one
    panel per engine, one colour per u*.  profiles: dicts with engine, u_star,
    n_runs, h, u, u_imposed (arrays on one grid), as the report averages them
    over a point's finished runs."""
    engines = sorted({p["engine"] for p in profiles})
    fig, axes = _panels(len(engines), width=5.2, height=5.0)
    u_values = sorted({p["u_star"] for p in profiles})
    colour = {u: f"C{k % 10}" for k, u in enumerate(u_values)}
    for ax, engine in zip(axes, engines):
        for p in sorted((p for p in profiles if p["engine"] == engine), key=lambda p: p["u_star"]):
            h = np.asarray(p["h"], float)
            keep = h > 0 if fluid_profile == "log" else h >= 0
            c = colour[p["u_star"]]
            runs = f"{p['n_runs']} run" + ("s" if p["n_runs"] != 1 else "")
            ax.plot(np.asarray(p["u"], float)[keep], h[keep], color=c, lw=1.4,
                    label=f"u* = {p['u_star']:g}, with grains ({runs})")
            ax.plot(np.asarray(p["u_imposed"], float)[keep], h[keep], color=c, lw=1, ls="--",
                    label=f"u* = {p['u_star']:g}, without grains")
        if fluid_profile == "log":
            ax.set_yscale("log")
        ax.set_xlabel("u / sqrt(g d)")
        ax.set_ylabel("h = y - y_s (d)")
        ax.set_xlim(left=0.0)
        ax.set_title(f"{engine}, {fluid_profile} profile at the end of the runs", fontsize=10)
        ax.legend(fontsize=6.5, loc="upper left")
    fig.text(0.01, -0.02, "Solid: profile_end of summary.json (the profile the last fluid "
             "update solved, from the grains' stress of the last window), averaged over the "
             "point's finished runs; dashed: u_imposed, the same flow without grains (the "
             "imposed profile). h from the measured bed surface, where the fluid is "
             "anchored.", fontsize=6.5, wrap=True, va="top")
    fig.tight_layout()
    return save_figure(fig, path)


def qstar_chart(points: pd.DataFrame, fits: dict, fluid_profile: str, path: Path,
                imposed: pd.DataFrame | None = None) -> Path:
    """Q* against Theta, log-log, one panel per engine, with the published laws.

    points: the feedback points of one fluid profile, columns engine, Theta,
    Qstar, Qstar_err and excluded ('' when fitted; others are open symbols);
    imposed: the imposed fluid's points of the same sweep and fluid profile,
    the same columns (grey); fits: {engine: FluxLawFit of Q* = A (Theta -
    Theta_t)^alpha} on the feedback points, drawn over their range.  Log
    profile: Meyer-Peter & Mueller and Wong & Parker; parabolic: lines of
    slope 3 (Q* = C Theta^3, C = 10^k), the laminar law's growth, whose
    prefactor the project's sources do not give (analysis.feedback_laws)."""
    engines = sorted(points["engine"].unique())
    fig, axes = _panels(len(engines))
    for ax, engine in zip(axes, engines):
        style = _style(engine)
        g = points[points["engine"] == engine]
        g = g[np.isfinite(g["Qstar"].to_numpy(float)) & (g["Qstar"] > 0)]
        used = g["excluded"].fillna("") == ""
        if used.any():
            ax.errorbar(g.loc[used, "Theta"], g.loc[used, "Qstar"],
                        yerr=g.loc[used, "Qstar_err"], ls="none", capsize=3,
                        **{**style, "label": f"{engine}, with feedback"})
        if (~used).any():
            ax.errorbar(g.loc[~used, "Theta"], g.loc[~used, "Qstar"],
                        yerr=g.loc[~used, "Qstar_err"], ls="none", capsize=3,
                        color=style["color"], marker=style["marker"], mfc="none",
                        label=f"{engine}, with feedback, left out of the fit")
        theta_all = list(g["Theta"])
        if imposed is not None and len(imposed):
            im = imposed[(imposed["engine"] == engine) & (imposed["Qstar"] > 0)]
            if len(im):
                ax.errorbar(im["Theta"], im["Qstar"], yerr=im["Qstar_err"], ls="none",
                            capsize=2, color="0.45", marker="s", mfc="none",
                            label=f"{engine}, imposed fluid (no feedback)")
                theta_all += list(im["Theta"])
        if not theta_all:
            ax.text(0.5, 0.5, "no point with Q* > 0", transform=ax.transAxes, ha="center")
            continue
        lo, hi = min(theta_all) / 1.3, max(theta_all) * 1.3
        theta = np.geomspace(lo, hi, 300)
        if fluid_profile == "log":
            for law, values, ls in ((mpm, MPM, "-"), (wong_parker, WONG_PARKER, "-.")):
                q = law(theta)
                name = "Meyer-Peter & Mueller 1948" if law is mpm else "Wong & Parker 2006"
                ax.plot(theta, np.where(q > 0, q, np.nan), color="k", lw=1, ls=ls,
                        label=f"{name}: {values[0]:g} (Theta - {values[1]:g})^{values[2]:g}")
        else:
            for k in GUIDE_DECADES:
                ax.plot(theta, laminar_cubic_guide(theta, 10.0 ** k), color="0.6", lw=0.7,
                        ls=":", label=("Q* ~ Theta^3 (Kidanemariam & Uhlmann 2014): "
                                       "C Theta^3, C = 10^k" if k == GUIDE_DECADES[0] else None))
        fit = fits.get(engine)
        if fit is not None and fit.ok:
            t = np.linspace(max(fit["u_t"], lo), float(g["Theta"].max()), 200)
            q = fit.predict(t)
            a_lo, a_hi = fit.interval("alpha")
            ax.plot(t, np.where(q > 0, q, np.nan), color=style["color"], lw=1,
                    label=(f"fit: A (Theta - {fit['u_t']:.3g})^alpha, alpha = {fit['alpha']:.2f} "
                           f"[{a_lo:.2f}, {a_hi:.2f}]"))
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(lo, hi)
        q_all = np.concatenate([g["Qstar"].to_numpy(float)] + (
            [imposed.loc[imposed["engine"] == engine, "Qstar"].to_numpy(float)]
            if imposed is not None and len(imposed) else []))
        q_all = q_all[np.isfinite(q_all) & (q_all > 0)]
        if len(q_all):
            ax.set_ylim(q_all.min() / 3.0, q_all.max() * 3.0)
        ax.set_xlabel("Theta = tau / ((rho_p - rho_f) g d)")
        ax.set_ylabel("Q* = q / (rho_p d sqrt((s - 1) g d))")
        ax.set_title(f"{engine}, {fluid_profile} profile", fontsize=10)
        ax.legend(fontsize=6.3, loc="lower right")
    ref = ("Meyer-Peter & Mueller 1948 and Wong & Parker 2006 (turbulent bedload in water)"
           if fluid_profile == "log" else
           f"dotted: slope {LAMINAR_EXPONENT:g} lines C Theta^3 at C = 10^k, the growth "
           "Kidanemariam & Uhlmann 2014 (DNS) report for laminar bedload well above threshold "
           "(as Charru et al. 2004's model and Aussillous et al. 2013's experiments); the "
           "project's sources give no prefactor, so the lines are a slope, not a value")
    fig.text(0.01, -0.02, "Theta and Q* with the runs' own fluid (s = fluid.density_ratio, "
             "rho_p of their grains): Theta from the total stress the flow sets at the bed; "
             f"Q* from the flux per unit width of the slab one d thick. References, not fitted: "
             f"{ref}.", fontsize=6.5, wrap=True, va="top")
    fig.tight_layout()
    return save_figure(fig, path)
