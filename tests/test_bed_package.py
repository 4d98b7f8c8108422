"""The beds of pycoupling.bed are pinned bit for bit: the sha256 of the bed
file that write_bed writes for a few shipped scenes.

How the digests were obtained: with the code before it became a package
(pycoupling/bed.py and pycoupling/deposit3d.py at commit 5cb08a3), on this
project's 2-core x86-64 machine with the .venv of `make setup` (numpy 2.4.6,
numba 0.68.1, from constraints.txt), a script built each bed below with
pycoupling.bed.build_bed, wrote it with write_bed and printed the
hashlib.sha256 of the file's bytes.  Moving the code into the package left
every digest unchanged.  A change of any of them means the beds changed: the
beds of earlier runs and sweeps would no longer be those of their seeds.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from pycoupling.bed import build_bed, check_bed, read_bed, write_bed
from pycoupling.scene import Scene, load_scene

DATA = Path(__file__).parent / "data"

BED_DIGESTS = {
    # the default 2D deposition bed: 100 bottom grains and 1,000 polydisperse grains
    ("saltation-log", ()):
        "a1aac5ade7c53952eb561ab94c52e9ea4e6895c00a140d98d39b4d464687e647",
    # a 3D deposition bed: 200 bottom spheres and 300 grains in 20 x 10 d
    ("saltation-log-3d", ("bed.n_grains=300",)):
        "ba9fc552c1df3b84ff2a9382848a7a19d679c4e5465d1a00f6ea6cd124c3d8f5",
    # random gases, 2D and 3D
    ("hard-disk-gas", ("bed.n_grains=300",)):
        "d1e035c20199ae499ebd0ef95f189edc3e71ab3dc34595fd252c86dbf4acde04",
    ("hard-sphere-gas", ("bed.n_grains=300",)):
        "02c3240f674267d1dc337ba00c997f15f8c4ba7432651becf4c9f2d4fd46d014",
}


def bed_digest(scene: Scene, path: Path) -> str:
    return hashlib.sha256(write_bed(build_bed(scene), path).read_bytes()).hexdigest()


@pytest.mark.parametrize("name, overrides", list(BED_DIGESTS), ids=lambda v: str(v))
def test_beds_are_the_same_bits(name, overrides, tmp_path):
    scene = load_scene(name, list(overrides))
    path = tmp_path / "bed.csv"
    assert bed_digest(scene, path) == BED_DIGESTS[name, overrides]
    # what write_bed writes passes every check of a bed file, and reads back exactly
    back, bed = read_bed(path), build_bed(scene)
    check_bed(back, scene, path)
    for a, b in ((back.x, bed.x), (back.y, bed.y), (back.z, bed.z),
                 (back.diameter, bed.diameter), (back.fixed, bed.fixed)):
        assert (a is None and b is None) or np.array_equal(a, b)


def test_the_committed_default_bed_is_the_default_scenes_bed(tmp_path):
    """tests/data/default_bed.csv (the LIGGGHTS deck tests' bed) is the bed of
    Scene() and of saltation-log, byte for byte."""
    committed = hashlib.sha256((DATA / "default_bed.csv").read_bytes()).hexdigest()
    assert committed == BED_DIGESTS["saltation-log", ()]
    assert bed_digest(Scene(), tmp_path / "bed.csv") == committed
    for name in ("default_bed.csv", "bed3d.csv"):  # the committed beds are allowed
        read_bed(DATA / name)


def test_the_package_holds_the_bed_code():
    import importlib.util

    import pycoupling.bed as bed

    assert Path(bed.__file__).parent.name == "bed"  # a package, not pycoupling/bed.py
    for old in ("pycoupling.deposit3d",):
        assert importlib.util.find_spec(old) is None
    for name in bed.__all__:
        assert hasattr(bed, name)
