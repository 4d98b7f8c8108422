"""Charts of the grain statistics (analysis.grain_stats), in the manner of
analysis.charts: drawing only, plain inputs, one PNG written atomically per
function, its path returned."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .charts import plt, save_figure


def _style(k: int, label: str) -> dict:
    if label.startswith("edmd"):
        return dict(color=f"C{(2 * k) % 10}", marker="o")
    return dict(color=f"C{(2 * k + 1) % 10}", marker="s")


def velocity_pdf_chart(pdfs: list, path: Path, title: str) -> Path:
    """PDFs of v_x and v_y of moving grains on a log axis (empty bins left out).
    pdfs: (label, {'vx': frame, 'vy': frame}) with frames of center, density,
    density_err (analysis.grain_stats.velocity_pdf)."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for k, (label, pdf) in enumerate(pdfs):
        st = _style(k, label)
        for ax, c in zip(axes, ("vx", "vy")):
            f = pdf[c]
            f = f[f["density"] > 0]
            ax.errorbar(f["center"], f["density"], yerr=f["density_err"], ls="-", lw=0.8,
                        ms=3, capsize=0, label=label, **st)
    for ax, c in zip(axes, ("v_x", "v_y")):
        ax.set_yscale("log")
        ax.set_xlabel(f"{c} / sqrt(g d)")
        ax.set_ylabel("PDF")
        ax.set_title(f"{title}: {c} of moving grains")
    axes[0].legend(fontsize=7)
    return save_figure(fig, path)


def mode_share_chart(series: list, path: Path, title: str) -> Path:
    """Shares of the mobile grains in saltation (solid) and creep (dashed)
    against t.  series: (label, frame with t, saltation, creep, t_min); the
    start of the statistics window is a dotted line."""
    fig, ax = plt.subplots(figsize=(8, 4.2))
    for k, (label, frame, t_min) in enumerate(series):
        color = f"C{k % 10}"
        ax.plot(frame["t"], frame["saltation"], color=color, lw=1, label=f"{label}: saltation")
        ax.plot(frame["t"], frame["creep"], color=color, lw=1, ls="--", label=f"{label}: creep")
        ax.axvline(t_min, color=color, ls=":", lw=0.8)
    ax.set_xlabel("t / t0")
    ax.set_ylabel("share of the mobile grains")
    ax.set_title(title)
    ax.legend(fontsize=6, ncol=2)
    return save_figure(fig, path)


def waiting_time_chart(samples: list, path: Path, title: str) -> Path:
    """Survival function P(W > w) of the waiting times between hops, log axes.
    samples: (label, waiting times array, snapshot interval); the interval,
    the resolution, is a dotted line."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for k, (label, w, dt) in enumerate(samples):
        w = np.sort(np.asarray(w, float))
        if not len(w):
            continue
        surv = 1.0 - np.arange(len(w)) / len(w)
        color = f"C{k % 10}"
        ax.step(w, surv, where="post", color=color, label=f"{label} ({len(w)} rests)")
        ax.axvline(dt, color=color, ls=":", lw=0.8)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("waiting time w / t0")
    ax.set_ylabel("P(W >= w)")
    ax.set_title(title + " (dotted: snapshot interval)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    return save_figure(fig, path)


def segregation_chart(series: list, path: Path, title: str) -> Path:
    """Segregation index S(t) (left) and mean heights per size class (right).
    series: (label, frame with t, index, mean_y_small, mean_y_large)."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for k, (label, frame) in enumerate(series):
        color = f"C{k % 10}"
        axes[0].plot(frame["t"], frame["index"], color=color, lw=1, label=label)
        if "mean_y_small" in frame and "mean_y_large" in frame:
            axes[1].plot(frame["t"], frame["mean_y_large"], color=color, lw=1,
                         label=f"{label}: large")
            axes[1].plot(frame["t"], frame["mean_y_small"], color=color, lw=1, ls="--",
                         label=f"{label}: small")
    axes[0].axhline(0.0, color="k", lw=0.6)
    axes[0].set_xlabel("t / t0")
    axes[0].set_ylabel("S = 2 (<y>_L - <y>_S) / (<y>_L + <y>_S)")
    axes[0].set_title(title)
    axes[1].set_xlabel("t / t0")
    axes[1].set_ylabel("mean centre height <y> / d")
    axes[1].set_title("mean height by size class")
    axes[0].legend(fontsize=7)
    axes[1].legend(fontsize=6)
    return save_figure(fig, path)
