"""The initial grains of a scene, by bed.method: read from a bed file, a
random gas, deposited onto the rough bottom (2D: pycoupling.bed.deposit2d;
3D: pycoupling.bed.deposit3d), or a column on it (pycoupling.bed.column).

In 3D the bottom is a rough layer of fixed spheres and the grains fall at a
random (x, z) until three grains hold them; a 3D gas is placed at random in a
periodic cube.  The draws come in the same order as in 2D: the diameters
first, then the bottom heights and the drops.
"""
from __future__ import annotations

import numpy as np

from ..scene import Scene, SceneError
from . import deposit3d
from .column import column_bed
from .checks import check_bed
from .cost import check_deposition_time
from .deposit2d import bottom_row, deposit
from .files import read_bed
from .gas import random_placement, random_placement_3d
from .grains import Bed, sample_diameters


def build_bed(scene: Scene, progress: bool = False) -> Bed:
    """The initial grains of a scene, by bed.method, seeded by bed.seed.
    progress: show a progress bar while grains are deposited."""
    check_deposition_time(scene)
    rng = np.random.default_rng(scene.bed.seed)
    if scene.bed.method == "file":
        bed = read_bed(scene.bed.file)
        check_bed(bed, scene, scene.bed.file)
        return bed
    d = sample_diameters(scene, scene.bed.n_grains, rng)
    if scene.bed.method == "column":
        _require_bottom(scene)
        return column_bed(scene, d, rng)
    if scene.is_3d:
        return _build_bed_3d(scene, d, rng)
    if scene.bed.method == "random":
        L = scene.width
        x, y = random_placement(d, L, L, rng.integers(2 ** 31))
        return Bed(x, y, d, np.zeros(len(d), bool), L)
    _require_bottom(scene)
    bx, by, bd = bottom_row(scene, rng)
    drop_x = rng.uniform(0.0, scene.width, len(d))
    side = rng.choice(np.array([-1.0, 1.0]), len(d))
    x, y = deposit(bx, by, bd, d, drop_x, side, scene.width, progress)
    nb = len(bx)
    return Bed(np.concatenate([bx, x]), np.concatenate([by, y]), np.concatenate([bd, d]),
               np.concatenate([np.ones(nb, bool), np.zeros(len(d), bool)]), scene.width)


def _require_bottom(scene: Scene) -> None:
    if not scene.bottom.enabled:
        raise SceneError("bottom.enabled = false is not allowed with bed.method = "
                         f"{scene.bed.method!r}: the grains rest on the fixed bottom row")


def _build_bed_3d(scene: Scene, d: np.ndarray, rng: np.random.Generator) -> Bed:
    """A 3D bed from the diameters d: a gas placed at random in the periodic
    cube of side scene.width, or grains deposited onto the rough bottom layer
    (deposit3d.deposit_bed, which draws the bottom heights, then
    the drops from rng)."""
    L, D = scene.width, scene.depth
    if scene.bed.method == "random":
        x, y, z = random_placement_3d(d, L, rng.integers(2 ** 31))
        return Bed(x, y, d, np.zeros(len(d), bool), L, z, D)
    _require_bottom(scene)
    x, y, z, diameter, fixed = deposit3d.deposit_bed(d, L, D, scene.bottom.diameter,
                                                     scene.bottom.roughness, rng)
    return Bed(x, y, diameter, fixed, L, z, D)
