"""Charts of the heap study (analysis.heap), in the manner of analysis.charts:
drawing only, plain inputs, one PNG written atomically, its path returned."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .charts import plt, save_figure


def heap_chart(panels: list, path: Path, title: str = "") -> Path:
    """The free surfaces of heaps and their fitted flanks, one panel each.
    panels: dicts with label, result (an analysis.heap.HeapAngle) and
    optional grains (x, y, diameter, drawn as disks, x in the box's frame)
    and width (the box's, to centre the heap)."""
    reach = max((max(p["result"].left.s_max, p["result"].right.s_max) for p in panels),
                default=10.0) + 12.0
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 1.9 * max(1, len(panels)) + 0.4),
                             squeeze=False, sharex=True)
    for ax, p in zip(axes[:, 0], panels):
        r = p["result"]
        width = p.get("width", float(r.centres[-1] + r.centres[0]))
        shift = 0.5 * width - r.peak  # the peak in the middle

        def centred(x):
            return (np.asarray(x) + shift) % width
        if p.get("grains") is not None:
            x, y, d = p["grains"]
            for xi, yi, di in zip(centred(x), y, d):
                ax.add_patch(plt.Circle((xi, yi - r.base), 0.5 * di, color="0.75", lw=0))
        order = np.argsort(centred(r.centres))
        ax.plot(centred(r.centres)[order], r.heights[order], color="k", lw=0.8,
                drawstyle="steps-mid", label="free surface")
        for flank, sign, colour in ((r.left, -1, "tab:blue"), (r.right, 1, "tab:red")):
            s = np.array([flank.s_min, flank.s_max])  # the fitted line over its bins
            ax.plot(0.5 * width + sign * s, flank.intercept + flank.slope * s, color=colour,
                    lw=2, label=f"{'left' if sign < 0 else 'right'} {flank.angle:.1f} ± "
                                f"{flank.error:.1f}°")
        ax.set_aspect("equal")
        ax.set_xlim(max(0.0, 0.5 * width - reach), min(width, 0.5 * width + reach))
        ax.set_ylim(-1.0, r.height * 1.5 + 1.0)
        ax.set_ylabel("height / d")
        ax.set_title(f"{p['label']}: {r.angle:.1f} ± {r.error:.1f}°", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("x / d (peak centred)")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)
