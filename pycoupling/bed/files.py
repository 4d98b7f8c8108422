"""Bed files: the CSV that a run writes as its bed.csv and that ``--bed`` or
bed.file = 'file' reads back (columns BED_HEADER, or BED_HEADER_3D in 3D, and
the box's width (and depth) in the first line)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..scene import SceneError
from .grains import Bed


BED_HEADER = "x,y,diameter,fixed"
BED_HEADER_3D = "x,y,z,diameter,fixed"


def write_bed(bed: Bed, path: str | Path) -> Path:
    """Write a bed CSV atomically; the width (and in 3D the depth) go in a
    comment line.  Numbers are written with repr: reading gives them back
    exactly."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        if bed.dimensions == 3:
            f.write(f"# width={float(bed.width)!r} depth={float(bed.depth)!r}\n{BED_HEADER_3D}\n")
            for x, y, z, d, fx in zip(bed.x, bed.y, bed.z, bed.diameter, bed.fixed):
                f.write(f"{float(x)!r},{float(y)!r},{float(z)!r},{float(d)!r},{int(fx)}\n")
        else:
            f.write(f"# width={bed.width!r}\n{BED_HEADER}\n")
            for x, y, d, fx in zip(bed.x, bed.y, bed.diameter, bed.fixed):
                f.write(f"{float(x)!r},{float(y)!r},{float(d)!r},{int(fx)}\n")
    os.replace(tmp, path)
    return path


def read_bed(path: str | Path) -> Bed:
    """A bed file written by write_bed: 2D (columns BED_HEADER, '# width=L')
    or 3D (columns BED_HEADER_3D, '# width=L depth=D')."""
    path = Path(path)
    try:
        with open(path) as f:
            first = f.readline().strip()
            header = f.readline().strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(f"bed.file = {str(path)!r} cannot be read: "
                         f"{getattr(exc, 'strerror', None) or exc}") from None
    not_bed = (f"bed.file = {str(path)!r} is not a bed file (expected '# width=...' and the "
               f"header {BED_HEADER!r}, or '# width=... depth=...' and {BED_HEADER_3D!r})")
    if not first.startswith("# width=") or header not in (BED_HEADER, BED_HEADER_3D):
        raise SceneError(not_bed)
    three = header == BED_HEADER_3D
    try:
        sizes = dict(item.split("=", 1) for item in first[1:].split())
        width = float(sizes.pop("width"))
        depth = float(sizes.pop("depth")) if three else None
        if sizes:
            raise ValueError(f"unknown entries {', '.join(sizes)} in its first line")
        data = np.loadtxt(path, delimiter=",", skiprows=2, ndmin=2)
    except (KeyError, ValueError) as exc:
        what = f"no {exc} in its first line" if isinstance(exc, KeyError) else exc
        raise SceneError(f"{not_bed}: {what}") from None
    columns = len((BED_HEADER_3D if three else BED_HEADER).split(","))
    if data.shape[1] != columns or len(data) == 0:
        raise SceneError(f"bed.file = {str(path)!r} is not a bed file: expected rows of "
                         f"{BED_HEADER_3D if three else BED_HEADER}")
    if three:
        return Bed(data[:, 0].copy(), data[:, 1].copy(), data[:, 3].copy(), data[:, 4] > 0.5,
                   width, data[:, 2].copy(), depth)
    return Bed(data[:, 0].copy(), data[:, 1].copy(), data[:, 2].copy(), data[:, 3] > 0.5, width)
