"""Bed exhaustion: has the moving layer reached the fixed bottom?

A flux measured on a bed that the flow has dug through is the bed's depth, not
a flux law.  This is decided from a run's snapshots (both engines write them:
positions, velocities, diameters, fixed flags at output times; grains keep
their index from one snapshot to the next).  Units: lengths in d, times in t0.

Order of ``bed_exhaustion``:

1. For each pair of consecutive snapshots at t >= t_min, a mobile grain has
   *moved* when its displacement (x periodic, taken as the shorter way round)
   exceeds ``displacement`` = half a mean mobile diameter.  Displacement,
   not speed: a grain of a bed under strong saltation is knocked about in
   its place.  In event-driven runs at parabolic u* = 3, up to 80 % (20 d
   box, 60 grains) and up to 30 % (40 d box, 300 grains, the default sweep's
   bed) of the bottom layer's grains move faster than 0.1 sqrt(g d) at a
   snapshot, yet none of them is displaced by more than 0.35 d from one
   snapshot to the next (0.5 t0 and 1 t0 apart): counted by speed, a bed that
   keeps its shape looks dug out.
2. The bottom layer: mobile grains whose centre lies less than half a mean
   diameter above the top of the fixed bottom row (y_b = the highest fixed
   grain's top, unless given), i.e. grains sitting in the rough bottom's
   pockets.  ``bottom_moving``: the share of them that moved, over all pairs.
3. ``rest_layers``: the grains that did not move, counted in grain layers
   (N_rest dbar / L: a layer of touching grains holds L / dbar of them),
   averaged over the pairs.  It includes the bottom layer, which stays in
   the roughness' pockets even when everything above it moves.
4. Verdict: exhausted when rest_layers < ``min_rest_layers`` (default 2: the
   bottom layer and at least one free layer at rest beneath the transport
   layer) while grains move, or when bottom_moving > ``max_bottom_moving``
   (default 5 %).  Measured on event-driven runs (parabolic profile, 20 d
   box, snapshots every 0.5 t0, t >= 4 t0; fluxes: the runs' second-half
   means): 40 grains (2 layers) at u* = 3 and 4, 1.7 layers at rest, fluxes
   4.8 and 11, against 17 +- 2.5 for 300 grains in a 40 d box at u* = 3:
   exhausted; 60 grains at u* = 5: 1.7 layers, exhausted; 60 grains at
   u* = 3: 2.1 to 2.2 layers, fluxes 18.5 +- 2.5 and 21 +- 2 (two runs), as
   deep a bed's: not exhausted; 120 grains at u* = 2 and 100 grains at log
   u* = 0.5: 4.9 to 5.9 layers, no bottom grain moved.  The thresholds are arguments;
   the bed-depth study (issue 9, part 3) is what says how deep a bed must be
   for Q_s not to depend on it.

Snapshots are any objects with the attributes t, x, y, diameter, fixed
(pycoupling.snapshots.Snapshot has them); no file is read here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MIN_REST_LAYERS = 2.0
MAX_BOTTOM_MOVING = 0.05
DISPLACEMENT = 0.5  # in mean mobile diameters


@dataclass(frozen=True)
class BedExhaustion:
    """The verdict of ``bed_exhaustion`` (module notes).  reason: why the bed
    counts as exhausted ('' if it does not); summary: the measured figures in
    words, whatever the verdict.  rest_layers and moving_layers: grain layers
    that stayed and that moved, per snapshot pair; bottom_moving: the share
    of the bottom layer's grains that moved; n_pairs: snapshot pairs used;
    interval: their mean time step in t0."""
    exhausted: bool
    reason: str
    summary: str
    rest_layers: float
    moving_layers: float
    bottom_moving: float
    bottom_grains: float
    n_pairs: int
    interval: float
    min_rest_layers: float
    max_bottom_moving: float

    def as_row(self) -> dict:
        return {"bed_exhausted": self.exhausted, "exhaustion_reason": self.reason,
                "exhaustion_summary": self.summary, "rest_layers": self.rest_layers,
                "moving_layers": self.moving_layers, "bottom_moving": self.bottom_moving,
                "exhaustion_pairs": self.n_pairs}


def bed_exhaustion(snapshots, width: float, t_min: float = 0.0,
                   bottom_height: float | None = None,
                   min_rest_layers: float = MIN_REST_LAYERS,
                   max_bottom_moving: float = MAX_BOTTOM_MOVING,
                   displacement: float = DISPLACEMENT) -> BedExhaustion:
    """Decide whether the moving layer reached the fixed bottom (module notes).

    snapshots: time-ordered, at least two at t >= t_min, all with the same
    grains (count, diameters and fixed flags).  width: the box width L in d.
    bottom_height: the top of the fixed bottom y_b, by default the highest
    fixed grain's top in the first snapshot (a bed without fixed grains needs
    it given)."""
    snaps = [s for s in snapshots if s.t >= t_min]
    if len(snaps) < 2:
        raise ValueError(f"bed exhaustion needs two snapshots at t >= t_min = {t_min:g}, "
                         f"got {len(snaps)}: run with run.snapshot_interval > 0")
    if not width > 0:
        raise ValueError(f"width = {width} is not allowed: > 0")
    first = snaps[0]
    fixed = np.asarray(first.fixed, bool)
    diameter = np.asarray(first.diameter, float)
    mobile = ~fixed
    if not mobile.any():
        raise ValueError("no mobile grains in the snapshots")
    for s in snaps[1:]:
        if len(s.x) != len(first.x) or not np.array_equal(np.asarray(s.fixed, bool), fixed) \
                or not np.array_equal(np.asarray(s.diameter, float), diameter):
            raise ValueError(f"snapshot at t = {s.t:g}: its grains are not those of the one at "
                             f"t = {first.t:g} (count, diameters or fixed flags differ)")
    times = np.array([s.t for s in snaps], float)
    if np.any(np.diff(times) <= 0):
        raise ValueError("snapshot times must increase")
    if bottom_height is None:
        if not fixed.any():
            raise ValueError("no fixed grains: give bottom_height")
        bottom_height = float(np.max(np.asarray(first.y)[fixed] + 0.5 * diameter[fixed]))
    d_mean = float(diameter[mobile].mean())
    step = displacement * d_mean
    rest, moved_layers, bottom_moved, bottom_count = [], [], 0, 0
    for a, b in zip(snaps[:-1], snaps[1:]):
        dx = np.asarray(b.x, float) - np.asarray(a.x, float)
        dx -= width * np.round(dx / width)  # the shorter way round the periodic box
        dy = np.asarray(b.y, float) - np.asarray(a.y, float)
        moved = mobile & (np.hypot(dx, dy) > step)
        bottom = mobile & (np.asarray(a.y, float) < bottom_height + 0.5 * d_mean)
        rest.append(np.count_nonzero(mobile & ~moved) * d_mean / width)
        moved_layers.append(np.count_nonzero(moved) * d_mean / width)
        bottom_moved += np.count_nonzero(moved & bottom)
        bottom_count += np.count_nonzero(bottom)
    rest_layers = float(np.mean(rest))
    moving_layers = float(np.mean(moved_layers))
    bottom_moving = bottom_moved / bottom_count if bottom_count else math.nan
    n_pairs = len(snaps) - 1
    summary = (f"{rest_layers:.2f} grain layers at rest and {moving_layers:.2f} moving "
               f"(displaced > {displacement:g} d between snapshots {np.mean(np.diff(times)):.3g} "
               f"t0 apart, {n_pairs} pairs from t = {times[0]:.4g}); "
               f"{100 * bottom_moving:.1f} % of the bottom layer's grains moved"
               if bottom_count else
               f"{rest_layers:.2f} grain layers at rest and {moving_layers:.2f} moving; "
               "no grain in the bottom layer")
    reasons = []
    if moving_layers > 0 and rest_layers < min_rest_layers:
        reasons.append(f"only {rest_layers:.2f} grain layers at rest beneath the transport "
                       f"layer (fewer than {min_rest_layers:g})")
    if bottom_count and bottom_moving > max_bottom_moving:
        reasons.append(f"{100 * bottom_moving:.1f} % of the bottom layer's grains moved "
                       f"(more than {100 * max_bottom_moving:g} %)")
    reason = ("bed exhausted: " + "; ".join(reasons)) if reasons else ""
    return BedExhaustion(bool(reasons), reason, summary, rest_layers, moving_layers,
                         float(bottom_moving), bottom_count / n_pairs, n_pairs,
                         float(np.mean(np.diff(times))), float(min_rest_layers),
                         float(max_bottom_moving))
