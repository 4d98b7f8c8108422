"""Charts of a sweep (matplotlib, Agg backend, PNG).  Drawing only: every
number shown is computed elsewhere (analysis.saturation, fits, replicas,
dimensionless; pycoupling.report).

Each function takes plain tables (pandas DataFrames with the columns named
in its docstring) and writes one PNG atomically (a temporary file renamed
into place), returning its path; flux_law_figure returns the figure itself.
"""
from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib import ticker  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from .dimensionless import (FLUIDS, assumptions_text, flux_factor, shields_number,  # noqa: E402
                            u_star_from_shields)
from . import feedback_laws  # noqa: E402

ENGINE_STYLE = {"edmd": dict(color="tab:blue", marker="o", label="event-driven (edmd)"),
                "liggghts": dict(color="tab:red", marker="s", label="soft spheres (LIGGGHTS)")}


def save_figure(fig, path: Path) -> Path:
    """Write `fig` as a PNG atomically and close it; returns the path."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.png")
    fig.savefig(tmp, dpi=120, bbox_inches="tight")
    plt.close(fig)
    os.replace(tmp, path)
    return path


FORM_STYLE = {"power": "-", "alpha2": "--", "alpha3": "--", "crossover": "-.",
              "bagnold": ":", "ho": ":"}
EXCLUDED_MARKERS = ("X", "D", "P", "*", "h", "<")  # one per reason, open symbols


def reason_category(text: str) -> str:
    """The reason's head: 'not saturated (2 of 3); ...' -> 'not saturated',
    'bed exhausted: only 1.6 layers ...' -> 'bed exhausted'."""
    head = str(text).split(";")[0].split(":")[0].split(" (")[0].strip()
    return head or "excluded"


def _law_fits(entry) -> dict:
    """{form: fit} from a FluxLawFit, a {form: FluxLawFit} dict or None."""
    if entry is None:
        return {}
    if isinstance(entry, dict):
        return {f: fit for f, fit in entry.items() if fit is not None}
    return {entry.form: entry}


def _fit_label(engine: str, fit) -> str:
    if fit.form != "power":
        return f"{engine}: {fit.form} fit"
    lo, hi = fit.interval("u_t")
    alo, ahi = fit.interval("alpha")
    return (f"{engine}: u_t = {fit['u_t']:.3g} [{lo:.3g}, {hi:.3g}], "
            f"alpha = {fit['alpha']:.2f} [{alo:.2f}, {ahi:.2f}]")


def secondary_scales(mass_model: str = "sphere", own_fluid: dict | None = None) -> list[tuple]:
    """The secondary axes of the two panels of ``flux_law_figure``: per panel
    (Theta label, u* -> Theta, its inverse, Q* label, Q -> Q*, its inverse).
    Without own_fluid: quartz sand in water (linear panel) and in air (log
    panel), a unit conversion (analysis.dimensionless).  With own_fluid, the
    runs' own fluid on both panels (runs with fluid feedback, which have one):
    a dict of fluid_profile, density_ratio, rho_p, tau_drag, with Theta and Q*
    of analysis.feedback_laws (for the film Theta ~ u*, not u*^2)."""
    if own_fluid is None:
        out = []
        for fluid in ([f for f in FLUIDS if f.name == "water"] +
                      [f for f in FLUIDS if f.name == "air"]):
            k = flux_factor(fluid, mass_model)
            out.append((f"Shields number, quartz sand in {fluid.name}",
                        lambda u, f=fluid: shields_number(np.clip(u, 0.0, None), f),
                        lambda th, f=fluid: u_star_from_shields(th, f),
                        f"Q*, quartz sand in {fluid.name}",
                        lambda q, k=k: q * k, lambda qs, k=k: qs / k))
        return out
    prof, s = own_fluid["fluid_profile"], float(own_fluid["density_ratio"])
    rho_p, tau = float(own_fluid["rho_p"]), float(own_fluid["tau_drag"])
    k = float(feedback_laws.dimensionless_flux(1.0, rho_p, s))
    scale = (f"Shields number, the runs' own fluid (s = {s:g})",
             lambda u: feedback_laws.shields_number(prof, np.clip(u, 0.0, None), s, tau),
             lambda th: feedback_laws.u_star_from_shields(prof, th, s, tau),
             f"Q*, the runs' own fluid (s = {s:g})", lambda q: q * k, lambda qs: qs / k)
    return [scale, scale]


def flux_law_chart(points: pd.DataFrame, fits: dict, path: Path, title: str,
                   forms=("power",), mass_model: str = "sphere",
                   own_fluid: dict | None = None) -> Path:
    """The figure of ``flux_law_figure``, written to path (PNG)."""
    return save_figure(flux_law_figure(points, fits, title, forms, mass_model, own_fluid),
                       path)


def flux_law_figure(points: pd.DataFrame, fits: dict, title: str, forms=("power",),
                    mass_model: str = "sphere", own_fluid: dict | None = None):
    """Q_s against u* for one profile, one series per engine: a linear panel and
    a log-log one, the fitted laws drawn over the fitted range.

    points: one row per flux-law point (analysis.replicas.replica_points) or
    per run, with the columns engine, u_star, Q_s, Q_s_err, and optionally
    n_replicas (written beside each point) and excluded (why a point is left
    out of the fit, '' if fitted); without ``excluded``, a row with saturated
    False counts as excluded, 'not saturated'.  Excluded points are open
    symbols, one symbol per reason (the reason's head, e.g. 'bed exhausted').
    fits: {engine: FluxLawFit, {form: FluxLawFit} or None}; ``forms`` says
    which forms to draw (95 % profile intervals of u_t and alpha in the
    legend).  The log-log panel spans the measured points only; points with
    Q_s <= 0 are marked on its lower edge.  Secondary axes give the Shields
    number and the dimensionless flux Q* of MODEL.md for quartz sand in water
    (linear panel) and in air (log panel); analysis.dimensionless states the
    values assumed and their sources, repeated in the caption; with own_fluid
    (``secondary_scales``) those of the runs' own fluid on both.
    """
    points = points.copy()
    if "excluded" not in points.columns:
        sat = points["saturated"].astype(bool) if "saturated" in points.columns \
            else pd.Series(True, index=points.index)
        points["excluded"] = np.where(sat, "", "not saturated")
    points["excluded"] = points["excluded"].fillna("").astype(str)
    points = points[np.isfinite(points["Q_s"].to_numpy(float))]
    categories = sorted({reason_category(r) for r in points["excluded"] if r})
    marker_of = {c: EXCLUDED_MARKERS[i % len(EXCLUDED_MARKERS)] for i, c in enumerate(categories)}
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.4))
    positive = points[points["Q_s"] > 0]
    for engine, group in points.groupby("engine"):
        style = ENGINE_STYLE.get(engine, dict(color="tab:green", marker="^", label=engine))
        color = style.get("color")
        used = group[group["excluded"] == ""]
        for ax in axes:
            ax.errorbar(used["u_star"], used["Q_s"], yerr=used["Q_s_err"], ls="none",
                        capsize=3, **style)
            for cat in categories:
                ex = group[group["excluded"].map(reason_category) == cat]
                if len(ex):
                    ax.errorbar(ex["u_star"], ex["Q_s"], yerr=ex["Q_s_err"], ls="none",
                                capsize=3, mfc="none", color=color, marker=marker_of[cat],
                                ms=8, label=f"{engine}, left out: {cat}")
            if "n_replicas" in group.columns:
                for _, r in group.iterrows():
                    if ax is axes[1] and r["Q_s"] <= 0:
                        continue
                    ax.annotate(f"{int(r['n_replicas'])}", (r["u_star"], r["Q_s"]),
                                textcoords="offset points", xytext=(5, 4), fontsize=6,
                                color=color)
        for form, fit in _law_fits(fits.get(engine)).items():
            if form not in forms or not fit.ok or not len(group):
                continue
            start = fit["u_t"] if "u_t" in fit.names else float(group["u_star"].min())
            u = np.linspace(max(start, 0.0), float(group["u_star"].max()), 300)
            q = fit.predict(u)
            axes[0].plot(u, q, color=color, lw=1, ls=FORM_STYLE.get(form, "-"),
                         label=_fit_label(engine, fit))
            axes[1].plot(u, np.where(q > 0, q, np.nan), color=color, lw=1,
                         ls=FORM_STYLE.get(form, "-"))
    # the log-log panel spans what was measured, not the fitted curves' tails
    ax = axes[1]
    ax.set_xscale("log")
    ax.set_yscale("log")
    # u* spans less than a decade: label it plainly
    ax.xaxis.set_major_formatter(ticker.FormatStrFormatter("%g"))
    ax.xaxis.set_minor_formatter(ticker.FormatStrFormatter("%g"))
    if len(positive):
        # an unknown error bar (a single replica: infinite) does not set the limits
        err = positive["Q_s_err"].where(np.isfinite(positive["Q_s_err"]), 0.0).fillna(0)
        lo = (positive["Q_s"] - err).where(lambda v: v > 0, positive["Q_s"])
        hi = positive["Q_s"] + err
        y0, y1 = float(lo.min()) / 1.5, float(hi.max()) * 1.5
        u_all = points["u_star"].to_numpy(float)
        u_all = u_all[u_all > 0]
        ax.set_xlim(float(u_all.min()) / 1.05, float(u_all.max()) * 1.05)
        ax.set_ylim(y0, y1)
        rest = points[points["Q_s"] <= 0]
        if len(rest):
            ax.plot(rest["u_star"], np.full(len(rest), y0), ls="none", marker="v",
                    color="0.4", clip_on=False, label="Q_s = 0 (on the lower edge)")
    else:
        ax.text(0.5, 0.5, "no point with Q_s > 0", transform=ax.transAxes, ha="center")
    for ax, (x_label, fx, fx_inv, y_label, fq, fq_inv) in zip(
            axes, secondary_scales(mass_model, own_fluid)):
        top = ax.secondary_xaxis("top", functions=(fx, fx_inv))
        top.set_xlabel(x_label, fontsize=8)
        right = ax.secondary_yaxis("right", functions=(fq, fq_inv))
        right.set_ylabel(y_label, fontsize=8)
        ax.set_xlabel("u* / sqrt(g d)")
        ax.set_ylabel("Q_s / (m / t0 d)")
    axes[0].set_title(title, fontsize=10)
    axes[1].set_title(title + " (log-log, measured range)", fontsize=10)
    axes[0].set_xlim(left=0.0)
    axes[0].set_ylim(bottom=min(0.0, float(points["Q_s"].min()) if len(points) else 0.0))
    axes[0].legend(fontsize=6, loc="upper left")
    handles, labels = axes[1].get_legend_handles_labels()
    if handles:
        axes[1].legend(fontsize=6, loc="upper left")
    if own_fluid is None:
        axes_text = assumptions_text(mass_model)
    else:
        theta = ("u*^2/(s - 1)" if own_fluid["fluid_profile"] == "log"
                 else "s u*/(9 (s - 1) tau_drag)")
        axes_text = (f"the runs' own fluid, s = rho_p/rho_f = {own_fluid['density_ratio']:g}, "
                     f"Theta = {theta}, Q* = q/(rho_p d sqrt((s - 1) g d))")
    note = ("Numbers beside the points: replicas (beds) averaged. " if "n_replicas" in
            points.columns else "") + "Secondary axes: " + axes_text + "."
    fig.text(0.01, -0.02, note, fontsize=6.5, wrap=True, va="top")
    fig.tight_layout()
    return fig


def timeseries_chart(series: list[tuple[str, pd.DataFrame, float, float, bool]],
                     path: Path, title: str) -> Path:
    """Q(t) examples.  series: (label, frame with t and flux, t_sat, Q_s,
    saturated); the transient's end is marked by a dashed line, Q_s by a
    dotted one."""
    fig, ax = plt.subplots(figsize=(8, 4.2))
    for k, (label, frame, t_sat, q_s, saturated) in enumerate(series):
        color = f"C{k % 10}"
        ax.plot(frame["t"], frame["flux"], color=color, lw=0.8,
                label=label + ("" if saturated else " (not saturated)"))
        ax.axvline(t_sat, color=color, ls="--", lw=0.8)
        ax.axhline(q_s, color=color, ls=":", lw=0.8)
    ax.set_xlabel("t / t0")
    ax.set_ylabel("Q / (m / t0 d)")
    ax.set_title(title + ": dashed, end of the transient; dotted, Q_s")
    ax.legend(fontsize=7)
    return save_figure(fig, path)


def cross_code_chart(pairs: pd.DataFrame, path: Path) -> Path:
    """The ratio Q_s(edmd) / Q_s(liggghts) against u*, one panel per profile.
    pairs: profile, u_star, ratio, ratio_err."""
    profiles = sorted(pairs["profile"].unique()) if len(pairs) else []
    fig, axes = plt.subplots(1, max(1, len(profiles)), figsize=(5 * max(1, len(profiles)), 4),
                             squeeze=False)
    for ax, profile in zip(axes[0], profiles):
        p = pairs[pairs["profile"] == profile]
        finite = np.isfinite(p["ratio"])
        ax.errorbar(p["u_star"][finite], p["ratio"][finite], yerr=p["ratio_err"][finite],
                    marker="o", ls="none", capsize=3)
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_xlabel("u* / sqrt(g d)")
        ax.set_ylabel("Q_s(edmd) / Q_s(LIGGGHTS)")
        ax.set_title(f"cross-code ratio, {profile}")
    if not profiles:
        axes[0][0].text(0.5, 0.5, "no cross-code pairs", ha="center", va="center")
    return save_figure(fig, path)


def dimensions_chart(table: pd.DataFrame, path: Path) -> Path:
    """Q_s per d of span in quasi-2D (open symbols, dashed) and in 3D (filled,
    solid) against u*, each engine in its colour, one panel per fluid profile.
    table: engine, fluid_profile, u_star, Q_2d, Q_2d_err, Q_3d, Q_3d_err
    (pycoupling.report.dimensions_report.compare_dimensions)."""
    profiles = sorted(table["fluid_profile"].unique()) if len(table) else []
    fig, axes = plt.subplots(1, max(1, len(profiles)), figsize=(5.5 * max(1, len(profiles)), 4),
                             squeeze=False)
    for ax, profile in zip(axes[0], profiles):
        for engine, g in table[table["fluid_profile"] == profile].groupby("engine"):
            style = ENGINE_STYLE.get(engine, dict(color="k", marker="o"))
            g = g.sort_values("u_star")
            ax.errorbar(g["u_star"], g["Q_3d"], yerr=g["Q_3d_err"], color=style["color"],
                        marker=style["marker"], ls="-", capsize=3, label=f"{engine}, 3D")
            ax.errorbar(g["u_star"], g["Q_2d"], yerr=g["Q_2d_err"], color=style["color"],
                        marker=style["marker"], mfc="white", ls="--", capsize=3,
                        label=f"{engine}, quasi-2D")
        ax.set_xlabel("u* / sqrt(g d)")
        ax.set_ylabel("Q_s per d of span / (m / t0 d)")
        ax.set_title(f"2D against 3D, {profile} profile", fontsize=10)
        ax.set_ylim(bottom=0.0)
        ax.legend(fontsize=7, loc="upper left")
    if not profiles:
        axes[0][0].text(0.5, 0.5, "no point in both dimensions", ha="center", va="center")
    fig.tight_layout()
    return save_figure(fig, path)


def cost_by_depth_chart(tables: dict, path: Path, title: str,
                        soft_faster: np.ndarray | None = None) -> Path:
    """Where an event-driven run's work goes over a bed (pycoupling.bench,
    section 6).  tables: {number of grains: frame with band_lo, band_hi (height
    above the bed surface, d), grains, awake_share, faster_share,
    changes_per_grain_per_t0, share}, all with the same bands; soft_faster:
    the soft-sphere run's faster share per band, on the largest bed.  One bar
    per band and bed, four panels."""
    fig, axes = plt.subplots(1, 4, figsize=(14, 4.2), sharey=True)
    panels = (("awake_share", "grains awake (%)", 100.0),
              ("faster_share", "grains faster than sleep_velocity (%)", 100.0),
              ("changes_per_grain_per_t0", "changes of motion per grain per t0", 1.0),
              ("share", "share of all changes of motion (%)", 100.0))
    first = next(iter(tables.values()))
    used = np.any([t["grains"].to_numpy() > 0 for t in tables.values()], axis=0)
    labels = [f"{lo:g} to {hi:g}" for lo, hi, u in
              zip(first["band_lo"], first["band_hi"], used) if u]
    bars = [(f"edmd, {n} grains", t, f"C{j}")
            for j, (n, t) in enumerate(sorted(tables.items()))]
    k = len(bars) + (soft_faster is not None)
    height = 0.8 / k
    for j, (label, t, color) in enumerate(bars):
        t = t[used].reset_index(drop=True)  # the same bands in every table
        pos = np.arange(len(t)) + (j - (k - 1) / 2) * height
        for ax, (col, xlabel, scale) in zip(axes, panels):
            ax.barh(pos, t[col].fillna(0.0) * scale, height=height, color=color, label=label)
            ax.set_xlabel(xlabel)
    if soft_faster is not None:
        pos = np.arange(int(used.sum())) + (k - 1 - (k - 1) / 2) * height
        n_soft = max(tables)
        axes[1].barh(pos, np.nan_to_num(np.asarray(soft_faster)[used]) * 100.0, height=height,
                     color=ENGINE_STYLE["liggghts"]["color"], label=f"LIGGGHTS, {n_soft} grains")
    axes[0].set_yticks(np.arange(len(labels)))
    axes[0].set_yticklabels(labels)
    axes[0].set_ylabel("height above the bed surface (d)")
    axes[0].legend(fontsize=8)
    axes[1].legend(fontsize=8)
    fig.suptitle(title)
    return save_figure(fig, path)
