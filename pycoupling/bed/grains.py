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
