"""make bench: speed figures, printed and written to a JSON file.

Event-driven engine:
  - collisions per second (pair and fixed-grain collisions only: no cell
    crossings, drag updates or stale events) for hard-disk-gas with 2,000
    and 20,000 disks at area fraction 0.3;
  - saltation-log at its default size: simulated t0 per wall second,
    collisions per second, and the wall time to a saturated flux (the wall
    clock at the end of the transient found by analysis.saturation).
LIGGGHTS (pycoupling.liggghts.bench): particle-steps per second on 1 and 2
ranks and our own overhead.  Figures only: nothing here asserts a time.

    python -m pycoupling.bench [--quick] [--out bench/bench.json]
"""
from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.saturation import detect_saturation

from .bed import build_bed
from .edmd.engine import Simulation
from .results import write_json
from .runner import run_scene
from .scene import load_scene


def gas_collisions_per_second(n: int, collisions: int) -> dict:
    scene = load_scene("hard-disk-gas", [f"bed.n_grains={n}"])
    sim = Simulation(scene, build_bed(scene))
    sim.run_until(0.05)  # compiled code loaded, caches warm
    start_events = sim.events
    rate_guess = 2.4 * n / 2  # Enskog at phi = 0.3, T = 1: about 2.4 collisions per disk per t0
    t_end = sim.time + collisions / rate_guess
    start = time.perf_counter()
    sim.run_until(t_end)
    wall = time.perf_counter() - start
    ev = sim.events
    coll = (ev["pair"] + ev["fixed"]) - (start_events["pair"] + start_events["fixed"])
    return {f"edmd_gas_N{n}_collisions_per_s": coll / wall,
            f"edmd_gas_N{n}_all_events_per_s": (sum(ev.values()) - sum(start_events.values())) / wall,
            f"edmd_gas_N{n}_collisions": coll}


def saltation(quick: bool) -> dict:
    sets = ["run.duration=30"] if quick else []
    scene = load_scene("saltation-log", sets)
    with tempfile.TemporaryDirectory() as folder:
        summary = run_scene(scene, "edmd", Path(folder))
        series = pd.read_csv(Path(folder) / "timeseries.csv")
    sat = detect_saturation(series["t"].to_numpy(), series["flux"].to_numpy())
    wall_at_sat = float(np.interp(sat.t_sat, series["t"], series["wall_s"]))
    ev = summary["events"]
    wall = summary["engine_wall_time_s"]
    return {"edmd_saltation_log_scene": f"saltation-log {' '.join(sets)}".strip(),
            "edmd_saltation_log_grains": summary["n_grains"],
            "edmd_saltation_log_sim_t0_per_wall_s": summary["sim_time"] / wall,
            "edmd_saltation_log_collisions_per_s": summary["events_per_second"],
            "edmd_saltation_log_tc_elastic_share": ev["tc_elastic"] / max(1, ev["pair"] + ev["fixed"]),
            "edmd_saltation_log_events": ev,
            "edmd_saltation_log_mean_flux": summary["mean_flux"],
            "edmd_saltation_log_t_sat_t0": sat.t_sat,
            "edmd_saltation_log_saturated": sat.saturated,
            "edmd_saltation_log_wall_s_to_saturated_flux": wall_at_sat}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="smaller runs (about a minute)")
    parser.add_argument("--out", default="bench/bench.json")
    parser.add_argument("--no-liggghts", action="store_true")
    args = parser.parse_args(argv)
    figures: dict = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "machine": platform.node(),
                     "processor": platform.processor() or platform.machine(),
                     "quick": args.quick}
    n_coll = 200_000 if args.quick else 2_000_000
    for n in (2000, 20000):
        figures.update(gas_collisions_per_second(n, n_coll))
        print(f"gas N={n}: {figures[f'edmd_gas_N{n}_collisions_per_s']:.3g} collisions/s", flush=True)
    figures.update(saltation(args.quick))
    print(f"saltation-log: {figures['edmd_saltation_log_sim_t0_per_wall_s']:.3g} t0 per wall s, "
          f"{figures['edmd_saltation_log_collisions_per_s']:.3g} collisions/s, saturated flux after "
          f"{figures['edmd_saltation_log_wall_s_to_saturated_flux']:.3g} s", flush=True)
    if not args.no_liggghts:
        from .liggghts.bench import measure
        figures.update(measure(quick=args.quick))
        for tag in ("1rank", "2ranks"):
            print(f"liggghts {tag}: {figures[f'liggghts_particle_steps_per_s_{tag}']:.3g} "
                  f"particle-steps/s, overhead {figures[f'liggghts_overhead_percent_{tag}']:.2g} %",
                  flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json(out, figures)
    print(f"written {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
