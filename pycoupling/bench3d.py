"""Speed figures for the 3D pieces, printed (nothing here asserts a time).

  - deposition: wall seconds to build 3D beds by sequential deposition
    (pycoupling.bed.deposit3d), polydisperse grains, for 20,000 grains in a
    40 x 40 d box (about 11 layers) and 200,000 grains in 100 x 100 d;
  - kernels2d / kernels3d: nanoseconds per call of the 2D kernels of
    pycoupling.edmd.kernels and of their 3D forms fed the same planar input
    (z parts 0), the cost of one code path for both dimensions.  For a ratio,
    time the two parts in turn, several times each (e.g. /usr/bin/time -v):
        .venv/bin/python -m pycoupling.bench3d --part kernels2d
        .venv/bin/python -m pycoupling.bench3d --part kernels3d

    python -m pycoupling.bench3d [--part deposition|kernels2d|kernels3d] [--repeat R]
"""
from __future__ import annotations

import argparse
import math
import time

import numba
import numpy as np

from .bed import sample_diameters
from .bed.deposit3d import deposit_bed
from .edmd.kernels import collide, free_pair_time, static_pair_time
from .edmd.kernels3d import collide3d, free_pair_time_3d, static_pair_time_3d
from .scene import load_scene


def deposition_seconds(n: int, width: float, depth: float, seed: int = 1) -> float:
    """Wall seconds of deposit_bed for n grains of the default size
    distribution (compiled code loaded beforehand)."""
    scene = load_scene("saltation-log")
    deposit_bed(np.ones(10), 6.0, 6.0, 1.0, 0.5, np.random.default_rng(0))  # load the compiled code
    rng = np.random.default_rng(seed)
    d = sample_diameters(scene, n, rng)
    start = time.perf_counter()
    deposit_bed(d, width, depth, scene.bottom.diameter, scene.bottom.roughness, rng)
    return time.perf_counter() - start


def _planar_inputs(n: int, seed: int = 0):
    """Approaching planar pairs: relative positions and velocities, normals,
    spins; the contact-time inputs drawn as in tests/test_edmd_dynamics.py."""
    rng = np.random.default_rng(seed)
    phi = rng.uniform(0, 2 * math.pi, n)
    nx, ny = np.cos(phi), np.sin(phi)
    v = rng.normal(size=(n, 4))
    w = rng.normal(size=(n, 2))
    r = rng.uniform(-3, 3, (n, 2))
    u = rng.uniform(-2, 2, (n, 2))
    return nx, ny, v, w, r, u


@numba.njit(cache=True)
def _loop2d(nx, ny, v, w, r, u, repeat):
    acc = 0.0
    for _ in range(repeat):
        for k in range(len(nx)):
            out = collide(v[k, 0], v[k, 1], w[k, 0], 0.5, 1.0, v[k, 2], v[k, 3], w[k, 1], 0.5,
                          1.0, nx[k], ny[k], 0.4, 0.8, 0.5, 0.35)
            acc += out[0] + out[2] + out[6]
            t = free_pair_time(r[k, 0], r[k, 1], u[k, 0], u[k, 1], 1.0)
            acc += t if t < 1e300 else 0.0
            t = static_pair_time(r[k, 0], r[k, 1], u[k, 0], u[k, 1], 1.0, 1.0, 4.0)
            acc += t if t < 1e300 else 0.0
    return acc


@numba.njit(cache=True)
def _loop3d(nx, ny, v, w, r, u, repeat):
    acc = 0.0
    for _ in range(repeat):
        for k in range(len(nx)):
            out = collide3d(v[k, 0], v[k, 1], 0.0, 0.0, 0.0, w[k, 0], 0.5, 1.0,
                            v[k, 2], v[k, 3], 0.0, 0.0, 0.0, w[k, 1], 0.5, 1.0,
                            nx[k], ny[k], 0.0, 0.4, 0.8, 0.5, 0.35)
            acc += out[0] + out[5] + out[12]
            t = free_pair_time_3d(r[k, 0], r[k, 1], 0.0, u[k, 0], u[k, 1], 0.0, 1.0)
            acc += t if t < 1e300 else 0.0
            t = static_pair_time_3d(r[k, 0], r[k, 1], 0.0, u[k, 0], u[k, 1], 0.0, 1.0, 1.0, 4.0)
            acc += t if t < 1e300 else 0.0
    return acc


@numba.njit(cache=True)
def _loop_one(kind, nx, ny, v, w, r, u, repeat):
    """One kernel at a time: kind 0/1 collide 2D/3D, 2/3 free pair time,
    4/5 static pair time."""
    acc = 0.0
    for _ in range(repeat):
        for k in range(len(nx)):
            if kind == 0:
                acc += collide(v[k, 0], v[k, 1], w[k, 0], 0.5, 1.0, v[k, 2], v[k, 3], w[k, 1],
                               0.5, 1.0, nx[k], ny[k], 0.4, 0.8, 0.5, 0.35)[0]
            elif kind == 1:
                acc += collide3d(v[k, 0], v[k, 1], 0.0, 0.0, 0.0, w[k, 0], 0.5, 1.0,
                                 v[k, 2], v[k, 3], 0.0, 0.0, 0.0, w[k, 1], 0.5, 1.0,
                                 nx[k], ny[k], 0.0, 0.4, 0.8, 0.5, 0.35)[0]
            elif kind == 2:
                t = free_pair_time(r[k, 0], r[k, 1], u[k, 0], u[k, 1], 1.0)
                acc += t if t < 1e300 else 0.0
            elif kind == 3:
                t = free_pair_time_3d(r[k, 0], r[k, 1], 0.0, u[k, 0], u[k, 1], 0.0, 1.0)
                acc += t if t < 1e300 else 0.0
            elif kind == 4:
                t = static_pair_time(r[k, 0], r[k, 1], u[k, 0], u[k, 1], 1.0, 1.0, 4.0)
                acc += t if t < 1e300 else 0.0
            else:
                t = static_pair_time_3d(r[k, 0], r[k, 1], 0.0, u[k, 0], u[k, 1], 0.0, 1.0,
                                        1.0, 4.0)
                acc += t if t < 1e300 else 0.0
    return acc


def kernel_ns_per_call(dimension: int, repeat: int, n: int = 100_000) -> float:
    """ns per pass of collide + free pair time + static pair time, 2D kernels
    or 3D kernels on the same planar input."""
    args = _planar_inputs(n)
    loop = _loop2d if dimension == 2 else _loop3d
    loop(*args, 1)  # compiled code loaded
    start = time.perf_counter()
    loop(*args, repeat)
    return (time.perf_counter() - start) / (n * repeat) * 1e9


def kernel_breakdown(repeat: int, n: int = 100_000) -> dict:
    """ns per call of each kernel, 2D and its 3D form, timed in turn."""
    args = _planar_inputs(n)
    out = {}
    for kind, name in enumerate(["collide", "collide3d", "free_pair_time", "free_pair_time_3d",
                                 "static_pair_time", "static_pair_time_3d"]):
        _loop_one(kind, *args, 1)
        start = time.perf_counter()
        _loop_one(kind, *args, repeat)
        out[name] = (time.perf_counter() - start) / (n * repeat) * 1e9
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="python -m pycoupling.bench3d")
    p.add_argument("--part", choices=["deposition", "kernels", "kernels2d", "kernels3d"],
                   default="deposition")
    p.add_argument("--repeat", type=int, default=20)
    a = p.parse_args(argv)
    if a.part == "deposition":
        for n, w, dpt in ((20_000, 40.0, 40.0), (200_000, 100.0, 100.0)):
            print(f"3D deposition, {n} grains in {w:g} x {dpt:g} d: "
                  f"{deposition_seconds(n, w, dpt):.2f} s")
    elif a.part == "kernels":
        for name, ns in kernel_breakdown(a.repeat).items():
            print(f"{name}: {ns:.1f} ns per call")
    else:
        dim = 2 if a.part == "kernels2d" else 3
        print(f"{dim}D kernels on planar input: {kernel_ns_per_call(dim, a.repeat):.1f} ns per "
              "collide + free pair time + static pair time")


if __name__ == "__main__":
    main()
