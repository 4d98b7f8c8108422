"""The grains of a bed: the ``Bed`` arrays, and the diameters drawn for a scene."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..scene import Scene, bidisperse_diameters


@dataclass(frozen=True)
class Bed:
    """Grains in units of d; a 3D bed has z (in [0, depth), periodic) too."""
    x: np.ndarray
    y: np.ndarray
    diameter: np.ndarray
    fixed: np.ndarray  # bool
    width: float
    z: np.ndarray | None = None
    depth: float | None = None

    @property
    def dimensions(self) -> int:
        return 2 if self.z is None else 3

    @property
    def n(self) -> int:
        return len(self.x)

    @property
    def n_mobile(self) -> int:
        return int(np.count_nonzero(~self.fixed))


def sample_diameters(scene: Scene, n: int, rng: np.random.Generator) -> np.ndarray:
    g = scene.grains
    if g.size_distribution == "monodisperse":
        return np.ones(n)
    if g.size_distribution == "polydisperse":
        return rng.uniform(1.0 - g.width, 1.0 + g.width, n)
    small, large = bidisperse_diameters(g.size_ratio, g.large_fraction)
    n_large = int(round(g.large_fraction * n))
    d = np.full(n, small)
    d[rng.choice(n, n_large, replace=False)] = large
    return d


def value_rules(width: float, depth: float | None = None) -> dict:
    """What a grain's numbers may be in a box of this width (and depth, 3D):
    {column: (test of an array of that column, the allowed values in words)},
    in the columns' order in a bed file.  x and z lie in the periodic span,
    y at or above the box's floor, the diameter is positive; every value is
    finite."""
    def within(span, name):
        return (lambda v: np.isfinite(v) & (v >= 0.0) & (v < span),
                f"a finite number in [0, {float(span)!r}) (the box's {name})")
    rules = {"x": within(width, "width"),
             "y": (lambda v: np.isfinite(v) & (v >= 0.0), "a finite number >= 0")}
    if depth is not None:
        rules["z"] = within(depth, "depth")
    rules["diameter"] = (lambda v: np.isfinite(v) & (v > 0.0), "a finite number > 0")
    return rules


def first_bad_value(columns: dict, rules: dict) -> tuple[int, str, int] | None:
    """The first value, row by row and in the rules' column order, that its
    rule refuses: (row, column name, number of rows with a refused value), or
    None when every value is allowed."""
    names = [name for name in rules if name in columns]
    bad = np.column_stack([~np.asarray(rules[name][0](np.asarray(columns[name], float)), bool)
                           for name in names])
    rows = np.nonzero(bad.any(axis=1))[0]
    if len(rows) == 0:
        return None
    row = int(rows[0])
    return row, names[int(np.argmax(bad[row]))], len(rows)
