"""Charts of the cross-code verdict (analysis.crosscode), in the manner of
analysis.charts: drawing only, plain inputs, one PNG written atomically per
function, its path returned."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .charts import ENGINE_STYLE, plt, save_figure

VARIANT_STYLE = {"own": dict(color="tab:blue", ls="-"), "matched": dict(color="tab:green", ls="--")}


def hard_limit_chart(panels: list, path: Path) -> Path:
    """Q_s of LIGGGHTS against t_contact with its extrapolation to 0, and
    edmd's fluxes as bands, one panel per profile.  panels: dicts with
    title; points (t_contact, Q_s, Q_s_err: means over beds); beds (seed,
    t_contact, Q_s: one run each, each bed's drawn as a faint line); limit (coefficients, or
    None: the line of the means); hard (value, error: the mean of the beds'
    limits, drawn at t = 0); edmd ({variant: (mean, error)}); t_scene."""
    fig, axes = plt.subplots(1, max(1, len(panels)), figsize=(5.5 * max(1, len(panels)), 4.2),
                             squeeze=False)
    for ax, p in zip(axes[0], panels):
        pts = p["points"]
        beds = p.get("beds")
        if beds is not None and len(beds):
            for k, (_, b) in enumerate(beds.sort_values("t_contact").groupby("seed")):
                ax.plot(b["t_contact"], b["Q_s"], ls="-", lw=0.6, marker=".", color="tab:red",
                        alpha=0.35, label="LIGGGHTS, each bed" if k == 0 else None)
        st = ENGINE_STYLE["liggghts"]
        ax.errorbar(pts["t_contact"], pts["Q_s"], yerr=pts["Q_s_err"], ls="none", capsize=3,
                    color=st["color"], marker=st["marker"], label="LIGGGHTS, mean over beds")
        t_max = float(np.max(pts["t_contact"])) if len(pts) else 1.0
        if p.get("limit") is not None:
            t = np.linspace(0.0, t_max * 1.05, 50)
            q = sum(c * t ** k for k, c in enumerate(p["limit"]))
            ax.plot(t, q, color=st["color"], lw=0.8, ls=":", label="fit to the means")
        hard = p.get("hard")
        if hard is not None and np.isfinite(hard[0]):
            ax.errorbar([0.0], [hard[0]], yerr=[hard[1]], color="k", marker="D", capsize=4,
                        ls="none", label="hard limit (mean of the beds' limits)")
        for k, (variant, (mean, err)) in enumerate(p.get("edmd", {}).items()):
            style = VARIANT_STYLE.get(variant, dict(color=f"C{k + 4}", ls="-."))
            ax.axhline(mean, lw=1, label=f"edmd {variant}", **style)
            ax.axhspan(mean - err, mean + err, color=style["color"], alpha=0.12, lw=0)
        if p.get("t_scene") is not None:
            ax.axvline(p["t_scene"], color="0.6", lw=0.6, ls=":")
        ax.set_xlim(left=-0.04 * t_max)
        ax.set_xlabel("t_contact / t0")
        ax.set_ylabel("Q_s")
        ax.set_title(p["title"])
        ax.legend(fontsize=7)
    return save_figure(fig, path)


def matched_ratio_chart(frame, path: Path) -> Path:
    """The ratio edmd / LIGGGHTS against u*, with the scene's and the matched
    collision rule, one panel per profile.  frame: profile, u_star, and for
    NAME in (scene, matched) NAME and NAME_err."""
    profiles = list(dict.fromkeys(frame["profile"]))
    fig, axes = plt.subplots(1, max(1, len(profiles)), figsize=(5.5 * max(1, len(profiles)), 4),
                             squeeze=False)
    for ax, profile in zip(axes[0], profiles):
        g = frame[frame["profile"] == profile].sort_values("u_star")
        for name, label, dx in (("scene", "edmd own / LIGGGHTS", -0.004),
                                ("matched", "edmd matched / LIGGGHTS", 0.004)):
            style = VARIANT_STYLE["own" if name == "scene" else "matched"]
            ax.errorbar(g["u_star"] + dx * g["u_star"].max(), g[name], yerr=g[f"{name}_err"],
                        marker="o" if name == "scene" else "s", capsize=3, lw=0.8,
                        color=style["color"], ls=style["ls"], label=label)
        ax.axhline(1.0, color="k", lw=0.6)
        ax.set_xlabel("u* / sqrt(g d)")
        ax.set_ylabel("Q_s ratio")
        ax.set_title(profile)
        ax.legend(fontsize=7)
    return save_figure(fig, path)
