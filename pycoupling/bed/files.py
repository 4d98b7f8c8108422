"""Bed files: the CSV that a run writes as its bed.csv and that ``--bed`` or
bed.file = 'file' reads back (columns BED_HEADER, or BED_HEADER_3D in 3D, and
the box's width (and depth) in the first line)."""
from __future__ import annotations

import itertools
import math
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..scene import SceneError
from .grains import Bed, first_bad_value, value_rules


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
    or 3D (columns BED_HEADER_3D, '# width=L depth=D').

    Every value is checked (SceneError, one line naming the file, the line
    and the column, the value and what is allowed): the width and depth
    finite and positive, each grain's numbers by grains.value_rules in the
    file's box, and `fixed` 0 or 1 (what write_bed writes).  x = width
    exactly (z = depth) is read as 0: the same point of the periodic span,
    which np.mod gives back for a grain a round-off below 0 (a bed taken from
    a run's last snapshot, pycoupling.results.final_bed)."""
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
    names = header.split(",")
    try:
        sizes = dict(item.split("=", 1) for item in first[1:].split())
        width = float(sizes.pop("width"))
        depth = float(sizes.pop("depth")) if three else None
        if sizes:
            raise ValueError(f"unknown entries {', '.join(sizes)} in its first line")
    except (KeyError, ValueError) as exc:
        what = f"no {exc} in its first line" if isinstance(exc, KeyError) else exc
        raise SceneError(f"{not_bed}: {what}") from None
    for name, size in (("width", width), ("depth", depth)):
        if size is not None and not (math.isfinite(size) and size > 0):
            raise SceneError(f"bed file {str(path)!r} line 1: {name} = {size!r} is not "
                             "allowed: a finite number > 0")
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=2, ndmin=2)
    except UnicodeDecodeError as exc:
        raise SceneError(f"bed.file = {str(path)!r} cannot be read: {exc}") from None
    except ValueError as exc:
        raise SceneError(_unreadable_row(path, names) or f"{not_bed}: {exc}") from None
    if data.shape[1] != len(names) or len(data) == 0:
        raise SceneError(_unreadable_row(path, names) or
                         f"bed.file = {str(path)!r} is not a bed file: expected rows of "
                         f"{header}")
    columns = {name: data[:, k].copy() for k, name in enumerate(names)}
    for name, span in (("x", width), ("z", depth)):
        if span is not None:
            columns[name][columns[name] == span] = 0.0  # the periodic image of 0
    rules = {**value_rules(width, depth),
             "fixed": (lambda v: (v == 0.0) | (v == 1.0), "0 (a mobile grain) or 1 (a fixed one)")}
    bad = first_bad_value(columns, {name: rules[name] for name in names})
    if bad is not None:
        row, name, count = bad
        line, fields = next(itertools.islice(data_rows(path), row, None))
        more = f"; {count} lines in all have values not allowed" if count > 1 else ""
        raise SceneError(f"bed file {str(path)!r} line {line}, column {name}: "
                         f"{fields[names.index(name)]} is not allowed: {rules[name][1]}{more}")
    fixed = columns["fixed"] > 0.5
    if three:
        return Bed(columns["x"], columns["y"], columns["diameter"], fixed, width, columns["z"],
                   depth)
    return Bed(columns["x"], columns["y"], columns["diameter"], fixed, width)


def data_rows(path: str | Path) -> Iterator[tuple[int, list[str]]]:
    """(line number, fields) of each grain's line of a bed file, in the
    order of its grains: the lines after the two of the header that hold
    something besides a '#' comment, as np.loadtxt reads them."""
    with open(path) as f:
        for number, line in enumerate(f, 1):
            text = line.split("#", 1)[0].strip()
            if number > 2 and text:
                yield number, [field.strip() for field in text.split(",")]


def grain_line(path: str | Path, grain: int) -> int | None:
    """The line of a bed file that holds grain `grain` (counted from 0), or
    None if the file cannot be read or has fewer grains."""
    try:
        return next(itertools.islice(data_rows(path), grain, None))[0]
    except (OSError, UnicodeDecodeError, StopIteration):
        return None


def _unreadable_row(path: Path, names: list[str]) -> str | None:
    """The message for the first grain line of a bed file that is not a row
    of numbers under `names`: too few or too many values, or one that is not
    a number; None if every line is one."""
    for line, fields in data_rows(path):
        where = f"bed file {str(path)!r} line {line}"
        if len(fields) != len(names):
            return (f"{where}: {len(fields)} values are not allowed: {len(names)}, the "
                    f"columns {','.join(names)}")
        for name, field in zip(names, fields):
            try:
                float(field)
            except ValueError:
                return f"{where}, column {name}: {field!r} is not allowed: a number"
    return None
