"""Charts of a sweep (matplotlib, Agg backend, PNG).  Drawing only: every
number shown is computed elsewhere (analysis.saturation, fits, ...; pycoupling.report).

Each function takes plain tables (pandas DataFrames with the columns named
in its docstring) and writes one PNG atomically (a temporary file renamed
into place), returning its path.
"""
from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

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


def flux_law_chart(points: pd.DataFrame, fits: dict, path: Path, title: str) -> Path:
    """Q_s against u* for one profile, one series per engine, with the fitted
    power laws.  points: engine, u_star, Q_s, Q_s_err, saturated.  fits:
    {engine: FluxLawFit or None} (the free power law)."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for engine, group in points.groupby("engine"):
        style = ENGINE_STYLE.get(engine, dict(marker="^", label=engine))
        for ax in axes:
            sat = group[group["saturated"].astype(bool)]
            uns = group[~group["saturated"].astype(bool)]
            ax.errorbar(sat["u_star"], sat["Q_s"], yerr=sat["Q_s_err"], ls="none",
                        capsize=3, **style)
            if len(uns):
                ax.errorbar(uns["u_star"], uns["Q_s"], yerr=uns["Q_s_err"], ls="none",
                            capsize=3, mfc="none", color=style.get("color"),
                            marker=style.get("marker"), label=f"{engine}: not saturated")
        fit = fits.get(engine)
        if fit is not None and fit.ok and len(group):
            u = np.linspace(0.0, float(group["u_star"].max()) * 1.05, 300)
            label = (f"fit {engine}: u_t = {fit['u_t']:.3g}, alpha = {fit['alpha']:.2f} "
                     f"+- {fit.error('alpha'):.2f}")
            for ax in axes:
                ax.plot(u, fit.predict(u), color=style.get("color"), lw=1, label=label)
    axes[0].set_xlabel("u* / sqrt(g d)")
    axes[0].set_ylabel("Q_s / (m / t0 d)")
    axes[0].set_title(title)
    axes[1].set_xscale("log")
    axes[1].set_yscale("log")
    axes[1].set_xlabel("u* / sqrt(g d)")
    axes[1].set_title(title + " (log-log)")
    axes[0].legend(fontsize=7)
    return save_figure(fig, path)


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
