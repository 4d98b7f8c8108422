"""A granular column on the rough bottom (bed.method = 'column'): the initial
grains of the heap scenes, which collapse into a heap whose angle of repose
measures the grains' static friction (analysis.heap).

The bottom is the deposition beds' own (2D: deposit2d.bottom_row; 3D:
deposit3d.bottom_layer).  The column is a deposition bed of its own: the
bed.n_grains grains are deposited, by the beds' sequential deposition
(deposit2d.deposit; 3D: deposit3d.deposit_spheres), onto a flat row (3D:
layer) of bottom grains in a periodic box bed.column_width d wide (3D: over
the scene's whole span), so that it is as dense as a deposition bed
(solid fraction about 0.8 in 2D, 0.58 in 3D) and holds no overlap.  That
row is dropped, and the column's grains are put centred in x above the
scene's bottom, lifted so that the lowest grain's underside lies
COLUMN_CLEARANCE above the bottom's highest point: no grain of the column
touches the bottom, the column falls onto it by at most about half a grain
and, its sides being unsupported, collapses.  Two grains that touched
through the column box's periodic side are a column width apart in the
scene's box.

Order of the draws from rng (after the diameters): the scene's bottom
heights, then the column's drops (x, and in 2D the side a grain rolls off
to; in 3D z and the azimuth), as in a deposition bed.
"""
from __future__ import annotations

import math

import numpy as np

from ..scene import Scene
from .deposit2d import bottom_row, deposit
from .deposit3d import bottom_layer, deposit_spheres
from .grains import Bed

#: gap (d) between the bottom's highest point and the column's lowest underside
COLUMN_CLEARANCE = 0.05


def column_grains(scene: Scene, d: np.ndarray, rng: np.random.Generator):
    """The column alone: the grains of diameters d deposited onto a flat row
    (3D: square layer) of bottom grains in a periodic box bed.column_width
    wide (module notes); returns (x, y) (3D: (x, y, z)), x in [0, width),
    the row's centres at y = 0."""
    W, db = scene.bed.column_width, scene.bottom.diameter
    if scene.is_3d:
        D = scene.depth
        nx, nz = int(math.floor(W / db)), int(math.floor(D / db))
        ix, iz = np.meshgrid(np.arange(nx), np.arange(nz), indexing="ij")
        fx = (ix.ravel() + 0.5) * W / nx
        fz = (iz.ravel() + 0.5) * D / nz
        flat = np.zeros(nx * nz)
        drop_x = rng.uniform(0.0, W, len(d))
        drop_z = rng.uniform(0.0, D, len(d))
        azimuth = rng.uniform(0.0, 2.0 * math.pi, len(d))
        return deposit_spheres(fx, flat, fz, np.full(nx * nz, db), d, drop_x, drop_z, azimuth,
                               W, D)
    n = int(math.floor(W / db))
    fx = (np.arange(n) + 0.5) * W / n
    drop_x = rng.uniform(0.0, W, len(d))
    side = rng.choice(np.array([-1.0, 1.0]), len(d))
    return deposit(fx, np.zeros(n), np.full(n, db), d, drop_x, side, W)


def column_bed(scene: Scene, d: np.ndarray, rng: np.random.Generator) -> Bed:
    """The scene's bottom and a column of grains of diameters d above it,
    centred in x (module notes), drawn from rng."""
    L, W = scene.width, scene.bed.column_width
    if scene.is_3d:
        bx, by, bz, bd = bottom_layer(L, scene.depth, scene.bottom.diameter,
                                      scene.bottom.roughness, scene.grains.smallest_diameter, rng)
        x, y, z = column_grains(scene, d, rng)
    else:
        bx, by, bd = bottom_row(scene, rng)
        x, y = column_grains(scene, d, rng)
    top = float(np.max(by + 0.5 * bd))
    y = y + (top + COLUMN_CLEARANCE - float(np.min(y - 0.5 * d)))
    x = x + 0.5 * (L - W)
    nb = len(bx)
    fixed = np.concatenate([np.ones(nb, bool), np.zeros(len(d), bool)])
    diameter = np.concatenate([bd, d])
    if scene.is_3d:
        return Bed(np.concatenate([bx, x]), np.concatenate([by, y]), diameter, fixed, L,
                   np.concatenate([bz, z]), scene.depth)
    return Bed(np.concatenate([bx, x]), np.concatenate([by, y]), diameter, fixed, L)
