"""The bed surface y_s and the horizontally averaged solid fraction it is
read from (disks in 2D, spheres in 3D)."""
from __future__ import annotations

import math

import numba
import numpy as np


BED_MARGIN = 2.0  # grains whose bottom lies within 2 mean diameters above h_1 are the bed


def bed_surface_height(y: np.ndarray, diameter: np.ndarray, width: float,
                       resolution: float = 0.02, depth: float | None = None) -> float:
    """y_s: where the horizontally averaged solid fraction falls to half its
    bulk value (MODEL.md), in d.  In 2D (depth None) the solid fraction at a
    height is the fraction of the line covered by disks; in 3D (depth the
    span D) the fraction of the plane covered by spheres
    (``sphere_fraction_profile``); the rule below is the same.

    Order of the computation:

    1. Which grains are the bed.  The solid fraction, averaged over one mean
       diameter (which smooths out the layering), has a dense core: the heights
       where it reaches 3/4 of its maximum.  Going up from the lowest of them,
       the first height where it drops below half the core's median is a
       first estimate h_1 of the surface.  The bed is every grain whose bottom
       lies at most ``BED_MARGIN`` = 2 mean diameters above h_1; grains higher
       up are in transport (saltating or suspended).
    2. The original definition on the bed's grains: the bulk value is the
       median solid fraction over the second quarter of the bed's heights
       [bottom + H/4, bottom + H/2] (H from the lowest grain bottom to the
       highest grain top of the bed), and y_s is the highest height where
       the fraction is still at least half of it.

    Why two steps: the original rule alone took the bulk from the lower half of
    *all* occupied heights.  When grains saltate far above a bed, that band lies
    in the dilute cloud, the "bulk" fraction is nearly zero and y_s came out at
    the top of the highest grain (42 d above the moving grains' mean height in
    the default sweep's sheet flows).  Step 1 needs no such band: the core is
    found from the maximum.  On a bed at rest every grain lies within the
    margin (in deposited beds the highest resting centre is at most 1.73 d
    above y_s, analysis/grain_stats.py), so step 2 then sees all grains and
    gives exactly the original rule's value: the default fixed surface, taken
    from the initial bed, has not moved (tests/test_bed_surface.py).
    """
    y = np.asarray(y, float)
    a = 0.5 * np.asarray(diameter, float)
    if depth is None:
        def profile(yy, aa, hh):
            return solid_fraction_profile(yy, aa, width, hh)
    else:
        def profile(yy, aa, hh):
            return sphere_fraction_profile(yy, aa, width * depth, hh)
    d_mean = 2.0 * float(np.mean(a))
    bottom = float(np.min(y - a))
    top = float(np.max(y + a))
    heights = np.arange(bottom, top + resolution, resolution)
    phi = profile(y, a, heights)
    window = max(1, int(round(d_mean / resolution)))
    smooth = np.convolve(phi, np.ones(window) / window, mode="same")
    dense = smooth >= 0.75 * float(smooth.max())
    first = int(np.argmax(dense))
    core = float(np.median(smooth[dense]))
    thin = np.nonzero(smooth[first:] < 0.5 * core)[0]
    h1 = float(heights[first + thin[0]]) if len(thin) else top
    bed = (y - a) <= h1 + BED_MARGIN * d_mean
    top = float(np.max(y[bed] + a[bed]))
    heights = np.arange(bottom, top + resolution, resolution)
    phi = profile(y[bed], a[bed], heights)
    lower = (heights > bottom + 0.25 * (top - bottom)) & (heights < bottom + 0.5 * (top - bottom))
    bulk = float(np.median(phi[lower])) if np.any(lower) else float(np.max(phi))
    above = np.nonzero(phi >= 0.5 * bulk)[0]
    return float(heights[above[-1]]) if len(above) else bottom


@numba.njit(cache=True)
def solid_fraction_profile(y, a, width, heights):
    """Fraction of the line at each height covered by disks (chords / width)."""
    phi = np.zeros(len(heights))
    h0 = heights[0]
    dh = heights[1] - heights[0] if len(heights) > 1 else 1.0
    for i in range(len(y)):
        k0 = max(0, int(math.ceil((y[i] - a[i] - h0) / dh)))
        k1 = min(len(heights) - 1, int(math.floor((y[i] + a[i] - h0) / dh)))
        for k in range(k0, k1 + 1):
            u = heights[k] - y[i]
            c = a[i] * a[i] - u * u
            if c > 0:
                phi[k] += 2.0 * math.sqrt(c)
    return phi / width


@numba.njit(cache=True)
def sphere_fraction_profile(y, a, area, heights):
    """Fraction of the horizontal plane at each height covered by spheres: the
    cross-sections pi (a^2 - u^2) at a distance u from each centre, over the
    box's area L D."""
    phi = np.zeros(len(heights))
    h0 = heights[0]
    dh = heights[1] - heights[0] if len(heights) > 1 else 1.0
    for i in range(len(y)):
        k0 = max(0, int(math.ceil((y[i] - a[i] - h0) / dh)))
        k1 = min(len(heights) - 1, int(math.floor((y[i] + a[i] - h0) / dh)))
        for k in range(k0, k1 + 1):
            u = heights[k] - y[i]
            c = a[i] * a[i] - u * u
            if c > 0:
                phi[k] += math.pi * c
    return phi / area


#: the band below the bed surface y_s (d) whose solid fraction measures a bed's compaction
COMPACTION_BAND = (1.0, 5.0)


def band_fraction(y, diameter, width: float, depth: float | None, surface: float,
                  band: tuple[float, float] = COMPACTION_BAND, resolution: float = 0.01) -> float:
    """The solid fraction averaged over the heights [surface - band[1],
    surface - band[0]], resolution apart: the covered fraction of the line
    (2D, depth None) or of the plane L D (3D) at each height.  Why this band:
    a deposition bed shaken by the flow compacts, by how much depends on its
    lasting contacts (a frictionless packing towards random close packing),
    and 1 d below the surface leaves out the rough top, where grains come and go."""
    y = np.asarray(y, float)
    a = 0.5 * np.asarray(diameter, float)
    heights = np.arange(surface - band[1], surface - band[0], resolution)
    if depth is None:
        phi = solid_fraction_profile(y, a, width, heights)
    else:
        phi = sphere_fraction_profile(y, a, width * depth, heights)
    return float(np.mean(phi))
