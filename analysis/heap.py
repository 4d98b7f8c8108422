"""The angle of repose of a heap, from its grains' final positions.

Units: lengths in d.  x is periodic with width L (the heap may straddle
x = 0); y is up; in 3D z is the periodic span of depth D.

Order of ``heap_angle``:

1. The free surface (``surface_profile``): the box is cut into bins of
   ``bin_width`` along x (3D: bin_width x bin_width cells of the x-z plane);
   a bin's height is the top, y + d/2, of the highest grain whose centre
   lies in it (3D: the mean over the span of the cells' tops), minus
   ``base``, the bottom's level (the caller's: the heap scenes use the mean
   top of the fixed bottom grains).  An empty bin has height 0.
2. The peak: the bin of the highest running mean of the profile over
   ``PEAK_BINS`` bins (one tall grain does not make the peak), whose height
   is the heap's height H.
3. The flanks: from the peak outwards on either side, over half the box, up
   to the foot (the first bin lower than band[0] H); the bins of a flank
   whose height lies in band[0] H ... band[1] H are its slope region (the
   default 0.2-0.8 leaves out the rounded top and the toe).
4. Each flank's slope: the least-squares line h = a + b s through its slope
   region, s the distance from the peak, and its angle atan(-b), in degrees.
   Its error is the line's standard error of b from the residuals, taken
   through the atan: it treats the bins as independent, which they are to
   about one grain (a bin of 1 d holds the top of about one grain).
5. The heap's angle: the mean of the two flanks; its error is the two fits'
   errors combined, sqrt(e_l^2 + e_r^2) / 2.  The flanks differ also by the
   heap's own shape (a collapse is not symmetric); that difference is
   reported (``flank_difference``), and the bed-to-bed scatter of replicas is
   the error to compare engines with (``replica_mean``).

Pure functions of arrays; nothing here knows about engines or run folders.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

BIN_WIDTH = 1.0
BAND = (0.2, 0.8)
PEAK_BINS = 3
MIN_FLANK_BINS = 3


@dataclass(frozen=True)
class Flank:
    """One flank's fit h = intercept + slope s: angle and error (degrees), the
    slope b and its error, the intercept (d), the number of bins fitted, and
    their distance range from the peak (d)."""
    angle: float
    error: float
    slope: float
    slope_error: float
    intercept: float
    n: int
    s_min: float
    s_max: float


@dataclass(frozen=True)
class HeapAngle:
    """The angle of repose (degrees) and its error (module notes, 5); the
    flanks' fits (left: towards -x); the heap's height H above base and the
    peak's x (d); the profile: bin centres and heights above base."""
    angle: float
    error: float
    left: Flank
    right: Flank
    height: float
    peak: float
    base: float
    centres: np.ndarray
    heights: np.ndarray

    @property
    def flank_difference(self) -> float:
        """Right minus left flank angle (degrees)."""
        return self.right.angle - self.left.angle

    def as_dict(self) -> dict:
        return {"angle_deg": self.angle, "angle_err_deg": self.error,
                "left_deg": self.left.angle, "left_err_deg": self.left.error,
                "right_deg": self.right.angle, "right_err_deg": self.right.error,
                "left_bins": self.left.n, "right_bins": self.right.n,
                "height": self.height, "peak_x": self.peak, "base": self.base}


def surface_profile(x, y, diameter, width: float, base: float = 0.0,
                    bin_width: float = BIN_WIDTH, z=None, depth: float | None = None):
    """The free surface's height above `base` in bins along x (module notes,
    1): (bin centres, heights).  3D when z and depth are given."""
    x, y, a = (np.asarray(v, float) for v in (x, y, 0.5 * np.asarray(diameter, float)))
    if not (math.isfinite(width) and width > 0 and bin_width > 0):
        raise ValueError(f"width = {width!r}, bin_width = {bin_width!r}: both must be > 0")
    nx = max(1, int(round(width / bin_width)))
    top = y + a - base
    ix = np.floor(np.mod(x, width) / width * nx).astype(int) % nx
    centres = (np.arange(nx) + 0.5) * width / nx
    if z is None:
        h = np.zeros(nx)
        np.maximum.at(h, ix, top)
        return centres, h
    if depth is None or not depth > 0:
        raise ValueError("a 3D profile needs the span's depth > 0")
    nz = max(1, int(round(depth / bin_width)))
    iz = np.floor(np.mod(np.asarray(z, float), depth) / depth * nz).astype(int) % nz
    cells = np.zeros((nx, nz))
    np.maximum.at(cells, (ix, iz), top)
    return centres, cells.mean(axis=1)


def _fit_flank(s: np.ndarray, h: np.ndarray) -> Flank:
    n = len(s)
    if n < MIN_FLANK_BINS:
        raise ValueError(f"a flank has {n} bins in its slope region: at least "
                         f"{MIN_FLANK_BINS} are needed (a heap too small or too flat for the "
                         "bins and the band)")
    sm, hm = s.mean(), h.mean()
    sxx = float(np.sum((s - sm) ** 2))
    b = float(np.sum((s - sm) * (h - hm)) / sxx)
    resid = h - (hm + b * (s - sm))
    se_b = math.sqrt(float(resid @ resid) / (n - 2) / sxx) if n > 2 else math.inf
    angle = math.degrees(math.atan(-b))
    error = math.degrees(se_b / (1.0 + b * b))
    return Flank(angle, error, b, se_b, float(hm - b * sm), n, float(s.min()), float(s.max()))


def heap_angle(x, y, diameter, width: float, base: float = 0.0, *,
               bin_width: float = BIN_WIDTH, band: tuple[float, float] = BAND,
               z=None, depth: float | None = None) -> HeapAngle:
    """The angle of repose of the heap of grains (x, y, diameter) in a box
    periodic in x of this width, above `base` (module notes).  ValueError
    when a flank has fewer than MIN_FLANK_BINS bins in its slope region."""
    lo, hi = band
    if not 0.0 <= lo < hi <= 1.0:
        raise ValueError(f"band = {band!r}: 0 <= low < high <= 1")
    centres, h = surface_profile(x, y, diameter, width, base, bin_width, z, depth)
    n = len(h)
    kernel = np.ones(PEAK_BINS) / PEAK_BINS
    smooth = np.convolve(np.concatenate([h[-PEAK_BINS:], h, h[:PEAK_BINS]]), kernel,
                         "same")[PEAK_BINS:-PEAK_BINS]
    peak = int(np.argmax(smooth))
    H = float(smooth[peak])
    if not H > 0:
        raise ValueError("no heap: every bin is at or below the base")
    step = width / n
    flanks = []
    for direction in (-1, 1):
        s_list, h_list = [], []
        for k in range(1, n // 2 + 1):
            hk = h[(peak + direction * k) % n]
            if hk < lo * H:
                break  # the foot
            if hk <= hi * H:
                s_list.append(k * step)
                h_list.append(hk)
        flanks.append(_fit_flank(np.array(s_list), np.array(h_list)))
    left, right = flanks
    return HeapAngle(0.5 * (left.angle + right.angle),
                     0.5 * math.hypot(left.error, right.error), left, right, H,
                     float(centres[peak]), float(base), centres, h)


def replica_mean(values, errors=None) -> tuple[float, float]:
    """Mean of the replicas' angles and its error: the standard error from
    their scatter (sample standard deviation / sqrt(n)), or, with their own
    errors given, the larger of that and sqrt(sum err_i^2) / n (three
    replicas give a scatter that is itself uncertain by about half; a mean
    is not known better than its parts say).  NaN error for one replica
    without errors."""
    v = np.asarray(values, float)
    if len(v) == 0:
        return math.nan, math.nan
    scatter = float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else math.nan
    if errors is None:
        return float(v.mean()), scatter
    own = float(np.sqrt(np.sum(np.asarray(errors, float) ** 2)) / len(v))
    return float(v.mean()), own if math.isnan(scatter) else max(scatter, own)
