"""Grain snapshots as VTK files (through meshio) that ParaView opens.

One unstructured-grid file per output time, DIR/snapshots/grains_NNNNNN.vtu,
with the grains as vertex cells at z = 0 and point data: diameter, velocity
(3-vector, z = 0), spin (omega_z), fixed (0/1), asleep (0/1: a sleeping grain
of the event-driven engine; always 0 for LIGGGHTS).  The simulated times are in
a small index, DIR/snapshots/times.csv (index, t, file), appended as each
file lands (VTU keeps no field data through meshio).  In ParaView: open the .vtu series, apply the 'Glyph'
filter with a sphere glyph scaled by 'diameter'.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import meshio
import numpy as np


@dataclass(frozen=True)
class Snapshot:
    t: float
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    omega: np.ndarray
    diameter: np.ndarray
    fixed: np.ndarray  # bool
    asleep: np.ndarray | None = None  # bool; None: the engine has no sleeping grains


def write_snapshot(folder: Path, index: int, snap: Snapshot) -> Path:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    n = len(snap.x)
    points = np.column_stack([snap.x, snap.y, np.zeros(n)])
    velocity = np.column_stack([snap.vx, snap.vy, np.zeros(n)])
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
    with open(folder / "times.csv", "a") as f:
        f.write(f"{index},{snap.t!r},{path.name}\n")
    return path


def read_snapshot(path: Path, t: float = float("nan")) -> Snapshot:
    mesh = meshio.read(path)
    pd_ = mesh.point_data
    return Snapshot(t, mesh.points[:, 0].copy(), mesh.points[:, 1].copy(),
                    pd_["velocity"][:, 0].copy(), pd_["velocity"][:, 1].copy(),
                    np.ravel(pd_["spin"]).copy(), np.ravel(pd_["diameter"]).copy(),
                    np.ravel(pd_["fixed"]).astype(bool),
                    np.ravel(pd_["asleep"]).astype(bool) if "asleep" in pd_ else None)


def read_snapshots(run_dir: Path) -> list[Snapshot]:
    """All snapshots of a run folder, in time order."""
    folder = Path(run_dir) / "snapshots"
    times = {}
    if (folder / "times.csv").exists():
        for line in (folder / "times.csv").read_text().splitlines():
            _, t, name = line.split(",")
            times[name] = float(t)
    files = sorted(folder.glob("grains_*.vtu"))
    return [read_snapshot(f, times.get(f.name, float("nan"))) for f in files]
