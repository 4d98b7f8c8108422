"""Means of correlated series with honest error bars.

The error of the mean of a correlated series is found by blocking
(Flyvbjerg & Petersen, J. Chem. Phys. 91, 461, 1989): the series is averaged
in pairs again and again; the naive error of the blocked series grows until
the blocks are longer than the correlation time, then stays on a plateau.
"""
from __future__ import annotations

import math

import numpy as np


def blocking_error(x: np.ndarray) -> tuple[float, float, int]:
    """(mean, error of the mean, number of blocks at the plateau).

    The plateau is the first blocking level whose error estimate lies within
    its own statistical uncertainty of the next level's, reading upwards; when
    no level qualifies the largest error over levels with at least 8 blocks is
    taken, which errs on the side of too large an error bar.
    """
    x = np.asarray(x, float)
    n = len(x)
    if n < 2:
        return (float(x[0]) if n else math.nan), math.inf, n
    mean = float(x.mean())
    levels = []
    y = x.copy()
    while len(y) >= 8:
        m = len(y)
        var = float(y.var(ddof=1))
        err = math.sqrt(var / m)
        levels.append((err, err / math.sqrt(2.0 * (m - 1)), m))
        y = 0.5 * (y[: m // 2 * 2 : 2] + y[1 : m // 2 * 2 : 2])
    if not levels:
        return mean, float(x.std(ddof=1) / math.sqrt(n)), n
    for k in range(len(levels) - 1):
        err, uncertainty, m = levels[k]
        if levels[k + 1][0] - err < uncertainty and k > 0:
            return mean, max(err, levels[k + 1][0]), m
    err, _, m = max(levels, key=lambda e: e[0])
    return mean, err, m
