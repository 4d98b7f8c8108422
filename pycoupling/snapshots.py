"""Grain snapshots as VTK files (through meshio) and a ParaView time series.

One unstructured-grid file per output time, DIR/snapshots/grains_NNNNNN.vtu,
with the grains as vertex cells and point data: diameter, velocity (3-vector,
z = 0), spin (omega_z), fixed (0/1), asleep (0/1: a sleeping grain of the
event-driven engine; always 0 for LIGGGHTS).  Both engines write the same
frame and units: lengths in d, x along the flow, y up, the grains' centres at
z = 0; times in t0.

3D runs (box.dimensions = 3) write the same files with the grains' z (the
span) as the points' third coordinate, the velocity's z component, and the
spin as a 3-vector (omega_x, omega_y, omega_z); read_snapshot tells them from
2D files by the spin's three components.

The simulated times are in a small index, DIR/snapshots/times.csv (index, t,
file), and in DIR/snapshots/grains.pvd, the ParaView collection of the series
with each file's time (VTU keeps no field data through meshio); both are
rewritten as each file lands, and the snapshot of index 0 starts a new series.
In ParaView: open grains.pvd (the time in the toolbar is then t in t0), apply
the 'Glyph' filter with a sphere glyph, scale array 'diameter', scale factor 1.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import meshio
import numpy as np

SNAPSHOT_DIR = "snapshots"  # inside a run folder
TIMES_FILE = "times.csv"
PVD_FILE = "grains.pvd"


@dataclass(frozen=True)
class Snapshot:
    """Grains at time t (t0), in units of d and sqrt(g d).  2D: omega is the
    spin about z, shape (n,); z and vz are None.  3D: z and vz are set and
    omega is the spin vector, shape (n, 3)."""
    t: float
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    omega: np.ndarray
    diameter: np.ndarray
    fixed: np.ndarray  # bool
    asleep: np.ndarray | None = None  # bool; None: the engine has no sleeping grains
    z: np.ndarray | None = None
    vz: np.ndarray | None = None

    @property
    def dimensions(self) -> int:
        return 2 if self.z is None else 3


def write_snapshot(folder: Path, index: int, snap: Snapshot) -> Path:
    """Write snapshot `index` into `folder` and add it to times.csv and
    grains.pvd (index 0 starts them afresh)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    n = len(snap.x)
    three = snap.dimensions == 3
    points = np.column_stack([snap.x, snap.y, snap.z if three else np.zeros(n)])
    velocity = np.column_stack([snap.vx, snap.vy, snap.vz if three else np.zeros(n)])
    if three and np.shape(snap.omega) != (n, 3):
        raise ValueError(f"a 3D snapshot's spin is a 3-vector per grain: shape ({n}, 3), "
                         f"not {np.shape(snap.omega)}")
    mesh = meshio.Mesh(points, [("vertex", np.arange(n).reshape(-1, 1))],
                       point_data={"diameter": np.asarray(snap.diameter, float),
                                   "velocity": velocity,
                                   "spin": np.asarray(snap.omega, float),
                                   "fixed": np.asarray(snap.fixed, np.int32),
                                   "asleep": (np.zeros(n, np.int32) if snap.asleep is None
                                              else np.asarray(snap.asleep, np.int32))})
    path = folder / f"grains_{index:06d}.vtu"
    tmp = folder / f".grains_{index:06d}.tmp.vtu"
    meshio.write(tmp, mesh, binary=True)
    os.replace(tmp, path)
    times = [] if index == 0 else read_times(folder)
    times = [row for row in times if row[0] != index] + [(index, float(snap.t), path.name)]
    _write_text(folder / TIMES_FILE, "".join(f"{i},{t!r},{name}\n" for i, t, name in times))
    _write_text(folder / PVD_FILE, pvd_text(times, snap.dimensions))
    return path


def read_times(folder: Path) -> list[tuple[int, float, str]]:
    """(index, t, file name) of the snapshots in times.csv, in file order."""
    path = Path(folder) / TIMES_FILE
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        if line:
            i, t, name = line.split(",")
            rows.append((int(i), float(t), name))
    return rows


def pvd_text(times: list[tuple[int, float, str]], dimensions: int = 2) -> str:
    """A ParaView collection (.pvd) of the files, each at its time in t0."""
    entries = "".join(f'    <DataSet timestep="{t!r}" group="" part="0" file={quoteattr(name)}/>\n'
                      for _, t, name in sorted(times, key=lambda row: row[1]))
    frame = "x along the flow, y up" + (", z the span" if dimensions == 3 else "")
    return ('<?xml version="1.0"?>\n'
            f'<!-- grain snapshots: lengths in d, {frame}; times in t0 -->\n'
            '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
            "  <Collection>\n" + entries + "  </Collection>\n</VTKFile>\n")


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def drop_after(folder: Path, limit: float) -> list[tuple[int, float, str]]:
    """Delete the snapshots of `folder` taken after time `limit` (times.csv and
    grains.pvd rewritten atomically); returns the rows kept."""
    folder = Path(folder)
    rows = read_times(folder)
    kept = [row for row in rows if row[1] <= limit]
    if len(kept) < len(rows):
        _write_text(folder / TIMES_FILE, "".join(f"{i},{t!r},{name}\n" for i, t, name in kept))
        _write_text(folder / PVD_FILE, pvd_text(kept))
        for row in rows:
            if row[1] > limit:
                (folder / row[2]).unlink(missing_ok=True)
    return kept


def append_series(source: Path, target: Path, after: float, tolerance: float) -> int:
    """Move the snapshots of the folder `source` taken after time `after` to the
    end of the series in the folder `target` (a continued run's snapshots
    joining its first part's), renumbered after the target's last index;
    times.csv and grains.pvd of the target are rewritten once, atomically.
    "After" means later by more than `tolerance`: the continuation's first
    snapshot repeats the saved time, up to the round-off of an engine's clock
    (LIGGGHTS' step count times dt).  Snapshots of the target later than
    `after` (left by a merge that failed half-way) are dropped first, so that
    merging again gives the same series.  Returns the number of snapshots moved."""
    source, target = Path(source), Path(target)
    limit = after + tolerance
    new = sorted((row for row in read_times(source) if row[1] > limit), key=lambda row: row[1])
    times = drop_after(target, limit)
    if not new:  # a run without snapshots gets no empty series
        return 0
    target.mkdir(parents=True, exist_ok=True)
    index = max((i for i, _, _ in times), default=-1)
    for _, t, name in new:
        index += 1
        path = target / f"grains_{index:06d}.vtu"
        os.replace(source / name, path)
        times.append((index, t, path.name))
    _write_text(target / TIMES_FILE, "".join(f"{i},{t!r},{name}\n" for i, t, name in times))
    _write_text(target / PVD_FILE, pvd_text(times))
    return len(new)


def read_snapshot(path: Path, t: float = float("nan")) -> Snapshot:
    """One snapshot file; a spin of three components makes it a 3D snapshot."""
    mesh = meshio.read(path)
    pd_ = mesh.point_data
    spin = np.asarray(pd_["spin"])
    three = spin.ndim == 2 and spin.shape[1] == 3
    return Snapshot(t, mesh.points[:, 0].copy(), mesh.points[:, 1].copy(),
                    pd_["velocity"][:, 0].copy(), pd_["velocity"][:, 1].copy(),
                    spin.copy() if three else np.ravel(spin).copy(),
                    np.ravel(pd_["diameter"]).copy(),
                    np.ravel(pd_["fixed"]).astype(bool),
                    np.ravel(pd_["asleep"]).astype(bool) if "asleep" in pd_ else None,
                    mesh.points[:, 2].copy() if three else None,
                    pd_["velocity"][:, 2].copy() if three else None)


def read_snapshots(run_dir: Path, t_min: float | None = None) -> list[Snapshot]:
    """All snapshots of a run folder in time order, or those at t >= t_min."""
    folder = Path(run_dir) / SNAPSHOT_DIR
    times = {name: t for _, t, name in read_times(folder)}
    files = sorted(folder.glob("grains_*.vtu"))
    if t_min is not None:
        files = [f for f in files if times.get(f.name, float("nan")) >= t_min]
    return [read_snapshot(f, times.get(f.name, float("nan"))) for f in files]
