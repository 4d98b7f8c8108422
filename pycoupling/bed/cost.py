"""What a bed costs to lay: the estimated wall time of the sequential
deposition, 2D and 3D, and the refusal of a scene whose deposition alone would
outlast the run's wall-clock budget."""
from __future__ import annotations

from ..scene import ResourceError, Scene, grain_count


#: cost of the sequential deposition on one core, measured on this project's
#: 2-core machine (2026) from 20,000 to 100,000 grains in boxes 20 d to 20,000 d
#: wide: about 2.5 us per grain, plus 26-36 ns per pair of grains that share a
#: column (each falling grain scans the grains of its columns); rounded up
DEPOSITION_S_PER_GRAIN = 3e-6
DEPOSITION_S_PER_COLUMN_PAIR = 4e-8
#: the same for 3D deposition (pycoupling.bed.deposit3d), measured on the same machine
#: (2026-12) from 2,000 to 60,000 grains in boxes 5 x 5 d to 60 x 60 d: about
#: 20 us per grain plus 0.55 us per pair of grains that share a column of the
#: x-z grid (each fall scans the grains of the columns it crosses); rounded up
DEPOSITION_3D_S_PER_GRAIN = 3e-5
DEPOSITION_3D_S_PER_COLUMN_PAIR = 7e-7


def deposition_seconds(scene: Scene) -> float:
    """Estimated wall time of the scene's sequential deposition (a column's
    in its own box, bed.column_width wide; 0 for other bed methods): DEPOSITION_S_PER_GRAIN n + DEPOSITION_S_PER_COLUMN_PAIR
    n^2 / columns, with n the grains (bottom row included) and as many columns
    as the box holds grains side by side; in 3D the DEPOSITION_3D_ constants
    and the columns of the x-z grid, (L / d_max) (D / d_max)."""
    if scene.bed.method not in ("deposition", "column"):
        return 0.0
    n = grain_count(scene)
    d_max = max(scene.grains.largest_diameter, scene.bottom.diameter)
    # a column (pycoupling.bed.column) is deposited in a box of its own width
    width = scene.bed.column_width if scene.bed.method == "column" else scene.width
    columns = max(1, int(width / d_max))
    if scene.is_3d:
        columns *= max(1, int(scene.depth / d_max))
        return DEPOSITION_3D_S_PER_GRAIN * n + DEPOSITION_3D_S_PER_COLUMN_PAIR * n * n / columns
    return DEPOSITION_S_PER_GRAIN * n + DEPOSITION_S_PER_COLUMN_PAIR * n * n / columns


def check_deposition_time(scene: Scene) -> None:
    """Refuse a scene whose bed deposition alone would outlast the run's
    wall-clock budget, run.wall_time_limit, with the estimate."""
    estimate = deposition_seconds(scene)
    if estimate > scene.run.wall_time_limit:
        box = f"box.width = {scene.width:g} d"
        if scene.is_3d:
            box += f" and box.depth = {scene.depth:g} d"
        raise ResourceError(
            f"bed.n_grains = {scene.bed.n_grains} in {box}: depositing "
            f"the bed would take about {_duration(estimate)} (estimated), longer than "
            f"run.wall_time_limit = {scene.run.wall_time_limit:g} s: use a wider box or fewer "
            "grains")


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.3g} s"
    if seconds < 7200:
        return f"{seconds / 60:.3g} min"
    if seconds < 48 * 3600:
        return f"{seconds / 3600:.3g} h"
    return f"{seconds / 86400:.3g} days"
