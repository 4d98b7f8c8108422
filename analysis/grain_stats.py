"""Grain statistics from a run's snapshots (MODEL.md, 'Measured quantities'
and 'Transport modes'): velocity PDFs of moving grains, transport modes
(rest, creep, saltation), waiting times between hops and size segregation.

Units: lengths in d, times in t0, velocities in sqrt(g d).  Only mobile
grains count (the fixed bottom row never does).  A grain keeps its index
from one snapshot to the next (both engines write them in the same order).

Definitions (the defaults are arguments of ``GrainStatistics``):

- *Moving*: speed sqrt(v_x^2 + v_y^2) > ``moving_speed`` = 0.1 sqrt(g d)
  (a grain at that speed covers one diameter in 10 t0; soft-sphere grains
  resting in a LIGGGHTS bed jiggle at a few 0.01 sqrt(g d), the event-driven
  ones sleep below 0.02).  A grain at rest is a mobile grain that is not
  moving.
- *Height* above the bed surface: h = y - y_s (grain centre).  y_s is
  re-measured on every snapshot (``bed_surface='snapshot'``: the caller's
  estimator ``surface_height(y, diameter, width)`` over all grains, fixed ones
  included; the report passes pycoupling.bed.bed_surface_height, the
  half-bulk solid-fraction height), or taken once from the run's summary
  (``'run'``: the y_s that the fluid used; from the initial bed).
- *Hop*: a maximal spell of consecutive snapshots in which a grain moves.
- *Saltation*: a hop during which the grain's centre rises above
  h > ``saltation_height`` = 2 d at some snapshot.  2 d clears the resting
  grains: in deposited beds of 300 grains on a 40 d box the highest resting
  centre lies at most 1.73 d above y_s (three seeds, polydisperse and
  bidisperse), so a grain above 2 d cannot be resting on the surface.
- *Creep*: a hop that stays at or below that height at every snapshot:
  motion in contact with the bed (rolling, sliding, short reptation hops
  that never clear the surface grains).
- Every moving grain at a snapshot takes the mode of its hop, so a
  saltating grain counts as saltating on its way up and down too.
  ``mode_rule='instant'`` classifies each snapshot by its own height instead.
- *Waiting time*: the rest between two hops of one grain, a rest spell
  bounded by moving snapshots on both sides: from the midpoint between the
  last moving snapshot and the first resting one to the midpoint between the
  last resting one and the next moving one (n resting snapshots at interval
  dt give n dt).  The snapshot interval is the resolution: a rest shorter than
  dt can be missed (two hops merge), and a hop shorter than dt between two
  rests can be missed too (two rests merge).  Hop durations are measured the
  same way, between two rests.
- *Size classes*: 'small' below the midpoint of the smallest and largest
  mobile diameters, 'large' at or above it (for a bidisperse bed exactly the
  two sizes; for a polydisperse bed the smaller and larger halves of the
  size range); the row 'all' holds every mobile grain (the only row when
  all have one size).
- *Segregation index*: S = 2 (<y>_large - <y>_small) / (<y>_large + <y>_small)
  with <y> the mean centre height above the base line y = 0 of the rough
  bottom (its centres lie in [0, roughness]), over the mobile grains of each
  class at a snapshot.  S > 0: large grains on top (the Brazil-nut
  ordering), S = 0: mixed.  The mean height above y_s per class is given too.

Statistics over time (PDFs, mean shares, waiting times, segregation) use the
snapshots with t >= t_min (the end of the transient, chosen by the caller);
hops are classified on the whole series first, so that a hop which began
before t_min keeps its mode.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

REST, CREEP, SALTATION = 0, 1, 2
MODE_NAMES = {REST: "rest", CREEP: "creep", SALTATION: "saltation"}


class NotComputedError(RuntimeError):
    """A result of an analysis object was read before compute()."""


# -- pure functions ------------------------------------------------------------
def moving_mask(vx: np.ndarray, vy: np.ndarray, moving_speed: float) -> np.ndarray:
    """True where the speed sqrt(vx^2 + vy^2) exceeds moving_speed (sqrt(g d))."""
    return np.hypot(np.asarray(vx, float), np.asarray(vy, float)) > moving_speed


def spells(flags: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs of True in a 1D boolean array as (start, stop), stop exclusive."""
    f = np.concatenate([[False], np.asarray(flags, bool), [False]])
    edges = np.flatnonzero(np.diff(f.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[0::2], edges[1::2])]


def transport_modes(moving: np.ndarray, h: np.ndarray, saltation_height: float,
                    rule: str = "hop") -> np.ndarray:
    """Mode codes (REST, CREEP, SALTATION) of shape (snapshots, grains).

    moving, h: (snapshots, grains) arrays.  rule 'hop': a moving grain takes
    the mode of its hop (saltation if h > saltation_height at any snapshot of
    the hop); 'instant': saltation where moving and h > saltation_height."""
    moving = np.asarray(moving, bool)
    high = np.asarray(h, float) > saltation_height
    modes = np.full(moving.shape, REST, np.int8)
    if rule == "instant":
        modes[moving] = CREEP
        modes[moving & high] = SALTATION
        return modes
    if rule != "hop":
        raise ValueError(f"rule = {rule!r} is not allowed: 'hop' or 'instant'")
    for i in range(moving.shape[1]):
        for a, b in spells(moving[:, i]):
            modes[a:b, i] = SALTATION if high[a:b, i].any() else CREEP
    return modes


def _midpoints(t: np.ndarray) -> np.ndarray:
    return 0.5 * (t[1:] + t[:-1])


def bounded_spells(t: np.ndarray, flags: np.ndarray, t_min: float = -math.inf) -> np.ndarray:
    """Durations of the True spells of each column of `flags` (snapshots,
    grains) that have a False snapshot before and after them, measured
    between the midpoints to the neighbouring snapshots, for spells whose
    first snapshot lies at t >= t_min."""
    t = np.asarray(t, float)
    flags = np.asarray(flags, bool)
    if flags.ndim == 1:
        flags = flags[:, None]
    mid = _midpoints(t)
    out = []
    n = len(t)
    for i in range(flags.shape[1]):
        for a, b in spells(flags[:, i]):
            if a == 0 or b == n or t[a] < t_min:
                continue
            out.append(mid[b - 1] - mid[a - 1])
    return np.asarray(out, float)


def waiting_times(t: np.ndarray, moving: np.ndarray, t_min: float = -math.inf) -> np.ndarray:
    """Rests between two hops (see the module notes), in t0."""
    return bounded_spells(t, ~np.asarray(moving, bool), t_min)


def hop_durations(t: np.ndarray, moving: np.ndarray, t_min: float = -math.inf) -> np.ndarray:
    """Hops between two rests, in t0 (same resolution as the waiting times)."""
    return bounded_spells(t, moving, t_min)


def moments(values: np.ndarray) -> dict:
    """n, mean, std (with n - 1), skewness and excess kurtosis of a sample."""
    v = np.asarray(values, float)
    n = len(v)
    if n < 2:
        return {"n": n, "mean": float(v.mean()) if n else math.nan, "std": math.nan,
                "skewness": math.nan, "kurtosis": math.nan}
    mean = float(v.mean())
    c = v - mean
    m2 = float(np.mean(c ** 2))
    skew = float(np.mean(c ** 3) / m2 ** 1.5) if m2 > 0 else math.nan
    kurt = float(np.mean(c ** 4) / m2 ** 2 - 3.0) if m2 > 0 else math.nan
    return {"n": n, "mean": mean, "std": float(np.std(v, ddof=1)), "skewness": skew,
            "kurtosis": kurt}


def velocity_pdf(values: np.ndarray, bin_width: float = 0.1) -> pd.DataFrame:
    """Histogram normalised to unit area on bins of bin_width aligned to
    multiples of it (so PDFs of different runs share bins).  Columns: lo, hi,
    center, count, density, density_err (Poisson, sqrt(count) / (n width)).
    Empty bins have density 0; plot them on a log axis by leaving them out."""
    v = np.asarray(values, float)
    cols = ["lo", "hi", "center", "count", "density", "density_err"]
    if not len(v):
        return pd.DataFrame(columns=cols)
    lo = math.floor(v.min() / bin_width)
    hi = math.floor(v.max() / bin_width) + 1
    edges = np.arange(lo, hi + 1) * bin_width
    count, edges = np.histogram(v, edges)
    width = np.diff(edges)
    n = count.sum()
    return pd.DataFrame({"lo": edges[:-1], "hi": edges[1:], "center": 0.5 * (edges[1:] + edges[:-1]),
                         "count": count, "density": count / (n * width),
                         "density_err": np.sqrt(count) / (n * width)}, columns=cols)


def size_classes(diameter: np.ndarray, rtol: float = 1e-6) -> np.ndarray:
    """'small' / 'large' about the midpoint of the size range, or 'all' (see
    the module notes)."""
    d = np.asarray(diameter, float)
    dmin, dmax = float(d.min()), float(d.max())
    if dmax - dmin <= rtol * dmax:
        return np.full(len(d), "all", dtype=object)
    return np.where(d < 0.5 * (dmin + dmax), "small", "large").astype(object)


def segregation_index(y: np.ndarray, classes: np.ndarray) -> float:
    """S = 2 (<y>_large - <y>_small) / (<y>_large + <y>_small); nan without
    both classes."""
    y = np.asarray(y, float)
    small, large = classes == "small", classes == "large"
    if not small.any() or not large.any():
        return math.nan
    ys, yl = y[small].mean(), y[large].mean()
    return float(2.0 * (yl - ys) / (yl + ys))


# -- the analysis object ---------------------------------------------------------
class GrainStatistics:
    """Grain statistics of one run.  Order of ``compute``: stack the
    snapshots (mobile grains only), bed surface per snapshot, moving mask,
    transport modes over the whole series, then the windowed statistics
    (t >= t_min): mode shares, velocity PDFs and moments, waiting times and
    hop durations, segregation.  Results are read-only properties; reading
    one before compute() raises NotComputedError.  Definitions: module notes.
    """

    def __init__(self, moving_speed: float = 0.1, saltation_height: float = 2.0,
                 bed_surface: str = "snapshot", mode_rule: str = "hop",
                 bin_width: float = 0.1):
        if bed_surface not in ("snapshot", "run"):
            raise ValueError(f"bed_surface = {bed_surface!r}: 'snapshot' or 'run'")
        if mode_rule not in ("hop", "instant"):
            raise ValueError(f"mode_rule = {mode_rule!r}: 'hop' or 'instant'")
        self.moving_speed = float(moving_speed)
        self.saltation_height = float(saltation_height)
        self.bed_surface = bed_surface
        self.mode_rule = mode_rule
        self.bin_width = float(bin_width)
        self._results: dict | None = None

    # -- computing -------------------------------------------------------------
    def compute(self, snapshots, width: float, run_bed_surface: float | None = None,
                t_min: float = 0.0, surface_height=None) -> "GrainStatistics":
        """Compute from a time-ordered list of snapshots (objects with the
        fields of pycoupling.snapshots.Snapshot: t, x, y, vx, vy, diameter,
        fixed) of a box `width` d wide.  run_bed_surface: the run's y_s, for
        bed_surface='run'; surface_height(y, diameter, width) -> y_s: the
        estimator applied to every snapshot for bed_surface='snapshot'."""
        if len(snapshots) < 1:
            raise ValueError("no snapshots: run with run.snapshot_interval > 0")
        first = snapshots[0]
        mobile = ~np.asarray(first.fixed, bool)
        for s in snapshots:
            if len(s.x) != len(first.x) or not np.array_equal(s.diameter, first.diameter):
                raise ValueError(f"snapshot at t = {s.t}: its grains are not those of the first "
                                 "snapshot (count or diameters differ)")
        t = np.array([s.t for s in snapshots], float)
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ValueError("snapshot times must be finite and increasing (snapshots/times.csv)")
        if self.bed_surface == "run":
            if run_bed_surface is None:
                raise ValueError("bed_surface = 'run' needs the run's bed surface height")
            y_s = np.full(len(t), float(run_bed_surface))
        else:
            if surface_height is None:
                raise ValueError("bed_surface = 'snapshot' needs surface_height, the estimator "
                                 "of y_s (e.g. pycoupling.bed.bed_surface_height)")
            y_s = np.array([surface_height(s.y, s.diameter, width) for s in snapshots])
        y = np.stack([s.y[mobile] for s in snapshots])
        vx = np.stack([s.vx[mobile] for s in snapshots])
        vy = np.stack([s.vy[mobile] for s in snapshots])
        d = first.diameter[mobile]
        h = y - y_s[:, None]
        moving = moving_mask(vx, vy, self.moving_speed)
        modes = transport_modes(moving, h, self.saltation_height, self.mode_rule)
        win = t >= t_min
        if not win.any():
            raise ValueError(f"t_min = {t_min}: no snapshot at or after it (last t = {t[-1]})")
        n_mobile = y.shape[1]

        shares = pd.DataFrame({"t": t, "y_s": y_s, "n_mobile": n_mobile,
                               "n_moving": moving.sum(axis=1),
                               **{MODE_NAMES[m]: (modes == m).sum(axis=1) / n_mobile
                                  for m in (REST, CREEP, SALTATION)}})
        with np.errstate(invalid="ignore", divide="ignore"):
            shares["saltation_of_moving"] = (modes == SALTATION).sum(axis=1) / shares["n_moving"]
        ws = shares[win]
        n_moving_total = int(moving[win].sum())
        mean_shares = {"rest": float(ws["rest"].mean()), "creep": float(ws["creep"].mean()),
                       "saltation": float(ws["saltation"].mean()),
                       "saltation_of_moving": (float((modes[win] == SALTATION).sum() / n_moving_total)
                                               if n_moving_total else math.nan),
                       "n_moving_samples": n_moving_total}

        sample = {"vx": vx[win][moving[win]], "vy": vy[win][moving[win]]}
        pdfs = {k: velocity_pdf(v, self.bin_width) for k, v in sample.items()}
        mom = pd.DataFrame([{"component": k, **moments(v)} for k, v in sample.items()])

        waits = waiting_times(t, moving, t_min)
        hops = hop_durations(t, moving, t_min)
        dt = np.diff(t)

        classes = size_classes(d)
        seg_rows = []
        for c in ("small", "large", "all"):
            sel = np.ones(len(d), bool) if c == "all" else classes == c
            if not sel.any():
                continue
            yc, hc = y[win][:, sel], h[win][:, sel]
            seg_rows.append({"size_class": c, "diameter": float(d[sel].mean()),
                             "n_grains": int(sel.sum()), "mean_y": float(yc.mean()),
                             "mean_h": float(hc.mean()),
                             "mean_y_first": float(y[0, sel].mean())})
        seg_series = pd.DataFrame({"t": t, "index": [segregation_index(y[k], classes)
                                                     for k in range(len(t))]})
        for c in ("small", "large"):
            if (classes == c).any():
                seg_series[f"mean_y_{c}"] = y[:, classes == c].mean(axis=1)
        self._results = {
            "t": t, "t_min": float(t_min), "n_snapshots": int(win.sum()),
            "snapshot_interval": float(np.median(dt)) if len(dt) else math.nan,
            "mode_series": shares, "mode_shares": mean_shares,
            "modes": modes, "moving": moving, "heights": h,
            "velocity_pdf": pdfs, "velocity_moments": mom, "velocity_sample": sample,
            "waiting_times": waits, "hop_durations": hops,
            "segregation": pd.DataFrame(seg_rows), "segregation_series": seg_series,
            "segregation_index": float(np.nanmean(seg_series["index"][win]))
            if seg_series["index"][win].notna().any() else math.nan,
            "initial_segregation_index": float(seg_series["index"].iloc[0]),
        }
        return self

    # -- results -----------------------------------------------------------------
    def _get(self, key: str):
        if self._results is None:
            raise NotComputedError(f"GrainStatistics.{key} read before compute()")
        return self._results[key]

    times = property(lambda self: self._get("t"), doc="Snapshot times (t0), all of them.")
    t_min = property(lambda self: self._get("t_min"), doc="Start of the statistics window.")
    snapshot_interval = property(lambda self: self._get("snapshot_interval"),
                                 doc="Median interval between snapshots: the time resolution.")
    mode_series = property(lambda self: self._get("mode_series"),
                           doc="Per snapshot: t, y_s, n_mobile, n_moving, shares of the mobile "
                               "grains at rest, in creep, in saltation, saltation_of_moving.")
    mode_shares = property(lambda self: self._get("mode_shares"),
                           doc="Window means of the shares rest, creep, saltation (of the mobile "
                               "grains) and saltation_of_moving (pooled over the window).")
    modes = property(lambda self: self._get("modes"),
                     doc="Mode codes (snapshots, mobile grains): REST, CREEP, SALTATION.")
    velocity_pdf = property(lambda self: self._get("velocity_pdf"),
                            doc="{'vx', 'vy'}: PDFs of the moving grains (see velocity_pdf()).")
    velocity_moments = property(lambda self: self._get("velocity_moments"),
                                doc="n, mean, std, skewness, kurtosis of vx and vy of moving grains.")
    velocity_sample = property(lambda self: self._get("velocity_sample"),
                               doc="{'vx', 'vy'}: the pooled velocities of moving grains.")
    waiting_times = property(lambda self: self._get("waiting_times"),
                             doc="Rests between two hops in the window (t0).")
    hop_durations = property(lambda self: self._get("hop_durations"),
                             doc="Hops between two rests in the window (t0).")
    segregation = property(lambda self: self._get("segregation"),
                           doc="Per size class: diameter, n_grains, mean_y (above y = 0), mean_h "
                               "(above y_s) over the window, mean_y_first (first snapshot).")
    segregation_series = property(lambda self: self._get("segregation_series"),
                                  doc="Per snapshot: t, segregation index, mean_y per class.")
    segregation_index = property(lambda self: self._get("segregation_index"),
                                 doc="Window mean of the segregation index S (nan: one class).")
    initial_segregation_index = property(lambda self: self._get("initial_segregation_index"),
                                         doc="S at the first snapshot (the initial bed at t = 0).")

    def summary_row(self) -> dict:
        """One flat row for a table of runs."""
        shares = self.mode_shares
        mom = self.velocity_moments.set_index("component")
        w = self.waiting_times
        hop = self.hop_durations
        row = {"t_min": self.t_min, "n_snapshots": self._get("n_snapshots"),
               "snapshot_interval": self.snapshot_interval,
               "moving_speed": self.moving_speed, "saltation_height": self.saltation_height,
               "share_rest": shares["rest"], "share_creep": shares["creep"],
               "share_saltation": shares["saltation"],
               "saltation_of_moving": shares["saltation_of_moving"],
               "n_moving_samples": shares["n_moving_samples"]}
        for c in ("vx", "vy"):
            for k in ("mean", "std", "skewness", "kurtosis"):
                row[f"{c}_{k}"] = float(mom.loc[c, k])
        row.update({"n_waits": len(w), "wait_mean": float(w.mean()) if len(w) else math.nan,
                    "wait_median": float(np.median(w)) if len(w) else math.nan,
                    "n_hops": len(hop), "hop_mean": float(hop.mean()) if len(hop) else math.nan,
                    "segregation_index": self.segregation_index,
                    "initial_segregation_index": self.initial_segregation_index})
        seg = self.segregation.set_index("size_class")
        for c in ("small", "large"):
            row[f"mean_y_{c}"] = float(seg.loc[c, "mean_y"]) if c in seg.index else math.nan
            row[f"mean_h_{c}"] = float(seg.loc[c, "mean_h"]) if c in seg.index else math.nan
        return row
