"""Speed of the LIGGGHTS engine on saltation-log (called by pycoupling.bench).

``measure(quick)`` runs saltation-log on 1 and 2 ranks through the normal
runner (deck, watched binary, parsing) and returns, per rank count:
particle-steps per second of LIGGGHTS' own 'Loop time' (all atoms, frozen
bottom grains included), the loop and wall times, and our overhead: the
engine call's wall time minus the loop time (deck writing, start-up of the
binary, parsing), in seconds and in percent of the engine call.  The full
variant sizes the 1-rank run at about one minute (the overhead target is 5 %
of a one-minute run); the quick one stays under a minute in total.
Benchmarks never assert a time.
"""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from ..runner import run_scene
from ..scene import load_scene

SCENE = "saltation-log"
QUICK = {"box.width": 40, "bed.n_grains": 300, "run.duration": 20.0}
FULL = {"run.duration": 150.0}  # 1100 grains, 3e5 steps: about a minute on one rank


def _one(overrides: dict, ranks: int, folder: Path) -> dict:
    scene = load_scene(SCENE, {**overrides, "liggghts.ranks": ranks})
    summary = run_scene(scene, "liggghts", folder / f"ranks{ranks}")
    engine_wall = summary["engine_wall_time_s"]
    return {"particle_steps_per_s": summary["particle_steps_per_second"],
            "steps_per_s": summary["events_per_second"],
            "loop_time_s": summary["loop_time_s"], "engine_wall_time_s": engine_wall,
            "run_wall_time_s": summary["wall_time_s"], "overhead_s": summary["overhead_s"],
            "overhead_percent": 100.0 * summary["overhead_s"] / engine_wall,
            "atoms": summary["events"]["atoms"], "steps": summary["events"]["steps"]}


def measure(quick: bool = False, ranks: tuple[int, ...] = (1, 2)) -> dict:
    """Speed figures of LIGGGHTS on saltation-log; keys name their units."""
    overrides = QUICK if quick else FULL
    folder = Path(tempfile.mkdtemp(prefix="pycoupling-liggghts-bench-"))
    out: dict = {"liggghts_bench_scene": SCENE,
                 "liggghts_bench_overrides": ", ".join(f"{k}={v}" for k, v in overrides.items()),
                 "liggghts_bench_quick": quick}
    try:
        for n in ranks:
            tag = f"{n}rank" if n == 1 else f"{n}ranks"
            result = _one(overrides, n, folder)
            out[f"liggghts_particle_steps_per_s_{tag}"] = result["particle_steps_per_s"]
            out[f"liggghts_steps_per_s_{tag}"] = result["steps_per_s"]
            out[f"liggghts_loop_time_s_{tag}"] = result["loop_time_s"]
            out[f"liggghts_engine_wall_time_s_{tag}"] = result["engine_wall_time_s"]
            out[f"liggghts_overhead_s_{tag}"] = result["overhead_s"]
            out[f"liggghts_overhead_percent_{tag}"] = result["overhead_percent"]
            out["liggghts_bench_atoms"] = result["atoms"]
            out["liggghts_bench_steps"] = result["steps"]
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return out


if __name__ == "__main__":
    import json
    import sys
    print(json.dumps(measure(quick="--quick" in sys.argv), indent=2))
