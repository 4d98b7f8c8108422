"""Checks of a bed: overlapping grains, and whether a bed given to a scene
fits it."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..scene import Scene, SceneError
from . import deposit3d
from .files import BED_HEADER, BED_HEADER_3D, grain_line
from .grains import Bed, first_bad_value, value_rules


def overlaps(bed: Bed, tolerance: float = 1e-9, height: float = math.inf) -> list[tuple[int, int, float]]:
    """Pairs (i, j, overlap) that overlap by more than tolerance d; y is
    periodic with period `height` when it is finite.  A 3D bed is measured in
    3D (deposit3d.overlaps, z periodic with the bed's depth)."""
    if bed.dimensions == 3:
        return deposit3d.overlaps(bed.x, bed.y, bed.z, bed.diameter, bed.width, bed.depth,
                                  tolerance, height)
    out = []
    L = bed.width
    order = np.argsort(bed.x)
    xs = bed.x[order]
    dmax = float(np.max(bed.diameter))
    for a_idx in range(bed.n):
        i = order[a_idx]
        # neighbours in x within dmax, with periodic wrap
        lo = np.searchsorted(xs, xs[a_idx] - dmax - 1e-12)
        hi = np.searchsorted(xs, xs[a_idx] + dmax + 1e-12)
        cand = list(order[lo:hi])
        if xs[a_idx] - dmax < 0:
            cand += list(order[np.searchsorted(xs, xs[a_idx] - dmax + L):])
        if xs[a_idx] + dmax > L:
            cand += list(order[:np.searchsorted(xs, xs[a_idx] + dmax - L)])
        for j in cand:
            if j <= i:
                continue
            dx = bed.x[i] - bed.x[j]
            dx -= L * round(dx / L)
            dy = bed.y[i] - bed.y[j]
            if math.isfinite(height):
                dy -= height * round(dy / height)
            s = 0.5 * (bed.diameter[i] + bed.diameter[j])
            ov = s - math.hypot(dx, dy)
            if ov > tolerance:
                out.append((int(i), int(j), float(ov)))
    return out


def check_bed(bed: Bed, scene: Scene, source: str | Path | None = None) -> None:
    """A bed given to a scene must fit it: its dimensions (a z column exactly
    in 3D), every grain's numbers (grains.value_rules: finite, x and z in the
    span, y >= 0, diameter > 0), its box, the box's height (below the lid, in
    [0, H) when y is periodic) and no overlaps.  source: the bed file, named
    in the messages with the line of the grain at fault."""
    where = "bed" if source is None else f"bed file {str(source)!r}"
    if bed.dimensions != scene.dimensions:
        if scene.is_3d:
            raise SceneError(f"{where} is a 2D bed (no z column) and box.dimensions = 3 is not "
                             f"allowed with it: a 3D scene needs a 3D bed file (columns "
                             f"{BED_HEADER_3D}, the depth in its first line)")
        raise SceneError(f"{where} is a 3D bed (a z column, depth = {bed.depth:g} d) and "
                         f"box.dimensions = 2 is not allowed with it: a 2D scene needs a 2D bed "
                         f"file (columns {BED_HEADER}); set box.dimensions = 3 and box.depth")
    _check_values(bed, value_rules(bed.width, bed.depth), source, where)
    if abs(bed.width - scene.width) > 1e-9:
        raise SceneError(f"{where} width = {bed.width} does not match box.width = {scene.width}")
    if bed.dimensions == 3:
        if abs(bed.depth - scene.depth) > 1e-9:
            raise SceneError(f"{where} depth = {bed.depth} does not match box.depth = "
                             f"{scene.depth}")
        largest = float(np.max(bed.diameter))
        if bed.depth < 4 * largest:
            raise SceneError(f"box.depth = {bed.depth:g} is not allowed with {where}: at least "
                             f"four times its largest grain ({4 * largest:g} d)")
    if scene.box.periodic_y:
        H = scene.height
        _check_values(bed, {"y": (lambda v: v < H, f"a finite number in [0, {H!r}) (the box's "
                                                   "height: box.periodic_y = true)")},
                      source, where)
    elif scene.box.lid is not None:
        lid = float(scene.box.lid)
        _check_values(bed, {"y": (lambda v: v + 0.5 * bed.diameter <= lid + 1e-9,
                                  f"at most box.lid - diameter/2 (box.lid = {lid!r}: the grain "
                                  "below the lid)")}, source, where)
    ov = overlaps(bed, 1e-9, scene.height if scene.box.periodic_y else math.inf)
    if ov:
        i, j, o = ov[0]
        lines = [grain_line(source, k) for k in (i, j)] if source is not None else [None]
        named = f" (lines {lines[0]} and {lines[1]})" if None not in lines else ""
        raise SceneError(f"{where} grains {i} and {j}{named} overlap by {o:.3g} d "
                         f"({len(ov)} overlapping pairs): allowed is at most 1e-9 d")


def _check_values(bed: Bed, rules: dict, source, where: str) -> None:
    """Raise SceneError for the first grain whose value a rule refuses
    (grains.value_rules), naming its line of the file `source` or its index."""
    columns = {"x": bed.x, "y": bed.y, "diameter": bed.diameter}
    if bed.z is not None:
        columns["z"] = bed.z
    bad = first_bad_value(columns, rules)
    if bad is None:
        return
    k, name, count = bad
    line = None if source is None else grain_line(source, k)
    place = f"{where} grain {k}" if line is None else f"{where} line {line}"
    more = f"; {count} grains in all have values not allowed" if count > 1 else ""
    raise SceneError(f"{place}, column {name}: {float(columns[name][k])!r} is not allowed: "
                     f"{rules[name][1]}{more}")
