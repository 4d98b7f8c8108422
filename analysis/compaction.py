"""How a bed compacts under the flow: its solid fraction between 1 and 5 d
below the surface and its surface's sink, from a run's first grains (bed.csv)
and its last snapshot.

Why: a deposition bed shaken by the flow compacts, and how much depends on the
lasting contacts' model: a frictionless packing compacts towards random close
packing, a frictional one keeps its looser deposition packing (edmd.contacts,
docs/results.md, 'Static friction in the bed').  The band starts 1 d below the
surface so that the rough top, where grains come and go, stays out of it.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from pycoupling.bed import (bed_surface_height, read_bed, solid_fraction_profile,
                            sphere_fraction_profile)
from pycoupling.results import BED_FILE, SNAPSHOT_DIR
from pycoupling.snapshots import read_snapshot, read_times

BAND = (1.0, 5.0)  # d below the bed surface y_s
RESOLUTION = 0.01  # d between the heights averaged over the band


def band_fraction(y, diameter, width: float, depth: float | None, surface: float,
                  band: tuple[float, float] = BAND) -> float:
    """The solid fraction averaged over the heights [surface - band[1],
    surface - band[0]]: the covered fraction of the line (2D, depth None) or of
    the plane L D (3D) at each height."""
    y = np.asarray(y, float)
    a = 0.5 * np.asarray(diameter, float)
    heights = np.arange(surface - band[1], surface - band[0], RESOLUTION)
    if depth is None:
        phi = solid_fraction_profile(y, a, width, heights)
    else:
        phi = sphere_fraction_profile(y, a, width * depth, heights)
    return float(np.mean(phi))


def bed_compaction(folder: str | Path) -> dict:
    """The bed's surface and its band's solid fraction at the start (bed.csv)
    and at the last snapshot of the run in `folder`; ValueError if it has no
    snapshot."""
    folder = Path(folder)
    start = read_bed(folder / BED_FILE)
    times = read_times(folder / SNAPSHOT_DIR)
    if not times:
        raise ValueError(f"{folder}: no snapshots (run it with run.snapshot_interval > 0)")
    _, t, name = times[-1]
    end = read_snapshot(folder / SNAPSHOT_DIR / name, t)
    depth = start.depth
    out = {"t": float(t)}
    for label, y, d in (("start", start.y, start.diameter), ("end", end.y, end.diameter)):
        y_s = bed_surface_height(y, d, start.width, depth=depth)
        out[f"surface_{label}"] = y_s
        out[f"phi_{label}"] = band_fraction(y, d, start.width, depth, y_s)
    out["sink"] = out["surface_start"] - out["surface_end"]
    out["phi_change"] = out["phi_end"] - out["phi_start"]
    return out

