"""make bench: speed figures, printed and written to a JSON file.

1. edmd on a hard-disk gas (area fraction 0.3): collisions per second (pair
   collisions only) at 2,000 and 20,000 disks.
2. Both engines side by side, each scene on the very same bed (edmd builds
   it, LIGGGHTS reads it), LIGGGHTS on one rank with its default settings:
   the seed sweep's scene (imposed fluid) at log u* = 0.45 and 0.6 and parabolic u* = 2.0
   and 2.5, and saltation-log at its default size.  For each: the simulated
   t0 per wall second of each engine (its own wall time, the run's set-up
   excluded), the ratio edmd / LIGGGHTS, Q_s, and the wall time each engine
   needs until its Q_s has a 5 % error bar (one run's error bar,
   analysis.saturation.time_to_relative_error; NaN when the run ends first);
   and the same for edmd with frictional lasting contacts (edmd.contacts =
   'frictional') on that bed, updated at the drag updates and, keys
   *_frictional_steps_*, every 0.001 t0 (edmd.contact_steps = 10), and, keys
   *_frictional_release_*, with that step and the grains on a woken one
   released at the contact update (edmd.release = 'contact_update').
3. edmd's cost against the bed's depth: wall time per t0 on the seed
   sweep's scene with bed.n_grains and twice as many grains (same width), at
   every u* of the seed sweep, the mean over beds of three seeds; smooth
   and frictional lasting contacts (the variants of 2).
4. edmd on a hard-sphere gas (hard-sphere-gas, volume fraction 0.3):
   collisions per second at 10,000 and 100,000 spheres; and saltation-log-3d
   side by side as in 2.
5. LIGGGHTS alone (pycoupling.liggghts.bench): particle-steps per second on
   1 and 2 ranks, and our own overhead.
6. Where edmd's cost goes over a bed: on the seed sweep's log bed at
   u* = 0.45, with bed.n_grains and twice as many grains, per band of height
   below the bed surface: the grains in it, the share of them awake, and their
   changes of motion (collisions, drag kicks, falling asleep, waking) per grain
   per t0, sampled every 0.25 t0; and the share of grains faster than
   edmd.sleep_velocity there, on both engines (LIGGGHTS on the deeper bed,
   snapshots every 0.5 t0); printed, in the JSON file, and drawn in
   cost_by_depth.png beside it.
7. The cost of fluid feedback (``feedback_cost``), each engine on the feedback
   scenes (saltation-log-feedback, saltation-parabolic-feedback) from one bed:
   wall time per t0 with feedback over that with the imposed fluid (the
   issue's ratio; it also holds the change of the transport that the
   feedback makes), and the share of the feedback run's wall time spent in
   the fluid code itself (edmd: its fluid updates, not the binning inside
   the drag kernel; LIGGGHTS: the drag and fluid updates between the chunks).
   The imposed runs keep the surface fixed, as the seed's model does (with
   the imposed fluid a re-measured surface erodes without bound), LIGGGHTS'
   on the binary.  For LIGGGHTS the ratio is also given at its steady rate
   (LIGGGHTS' loop time, plus the fluid code's with feedback, per t0), without
   the start-up of a run, which the coupled one's Python process lengthens
   by about 1 s.  No variant has the machinery
   without its physics: a large fluid.density_ratio is the strongest
   feedback, not none (rho_f u*^2 -> 0), and the laminar one does not
   depend on it.
Figures only: nothing here asserts a time.

    python -m pycoupling.bench [--quick] [--out bench/bench.json] [--no-liggghts]
"""
from __future__ import annotations

import argparse
import math
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.charts import cost_by_depth_chart
from analysis.saturation import detect_saturation, time_to_relative_error

from .bed import bed_surface_height, build_bed, read_bed
from .edmd.engine import Simulation
from .results import write_json
from .runner import run_scene
from .scene import load_scene
from .snapshots import read_snapshots
from .sweepfile import load_sweep

#: the side-by-side points: (profile of the seed sweep, u*)
SIDE_BY_SIDE = (("log", 0.45), ("log", 0.6), ("parabolic", 2.0), ("parabolic", 2.5))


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


def sphere_gas_collisions_per_second(n: int, collisions: int) -> dict:
    """The 3D gas (hard-sphere-gas at volume fraction 0.3): pair collisions per second."""
    scene = load_scene("hard-sphere-gas", [f"bed.n_grains={n}"])
    sim = Simulation(scene, build_bed(scene))
    sim.run_until(0.02)  # compiled code loaded, caches warm
    start_events = sim.events
    # Enskog at phi = 0.3 and T = 1: about 10 collisions per sphere per t0, two spheres each
    t_end = sim.time + collisions / (10.0 * n / 2)
    start = time.perf_counter()
    sim.run_until(t_end)
    wall = time.perf_counter() - start
    ev = sim.events
    coll = ev["pair"] - start_events["pair"]
    return {f"edmd_sphere_gas_N{n}_collisions_per_s": coll / wall,
            f"edmd_sphere_gas_N{n}_collisions": coll}


def seed_sweep_scene(profile: str, u_star: float, engine: str, extra: dict | None = None):
    """The seed sweep's scene (seed.toml, the imposed fluid: the speed figures'
    scenes since before fluid feedback) of one profile at u*, with its engine's
    settings, on the deposition bed (bed.relax = 0): the relaxation prepares a bed and is not
    the engines' speed, and both engines of a side-by-side run start from one bed
    file, which a relaxing run would relax again."""
    spec = load_sweep("seed")
    prof = next(p for p in spec.profiles if p.label == profile)
    sets = {**spec.common, **prof.overrides, **spec.per_engine.get(engine, {}),
            **(extra or {}), "fluid.u_star": u_star, "bed.relax": 0.0}
    return load_scene(prof.scene, sets)


def _engine_figures(summary: dict, series: pd.DataFrame) -> dict:
    wall = summary["engine_wall_time_s"]
    t, q = series["t"].to_numpy(), series["flux"].to_numpy()
    t_sat = detect_saturation(t, q).t_sat
    t5 = time_to_relative_error(t, q, 0.05, t_sat)
    # both engines' clocks run at a steady rate over a run: wall time in proportion
    wall5 = wall * t5 / summary["sim_time"] if math.isfinite(t5) else math.nan
    return {"sim_t0_per_wall_s": summary["sim_time"] / wall, "engine_wall_s": wall,
            "mean_flux": summary["mean_flux"], "mean_flux_err": summary["mean_flux_err"],
            "t_sat_t0": t_sat, "t0_to_5pc_error": t5, "wall_s_to_5pc_error": wall5}


#: the frictional edmd variants that side_by_side times beside smooth edmd
FRICTIONAL_VARIANTS = (("frictional", {"edmd.contacts": "frictional"}),
                       ("frictional_steps", {"edmd.contacts": "frictional",
                                             "edmd.contact_steps": 10}),
                       ("frictional_release", {"edmd.contacts": "frictional",
                                               "edmd.contact_steps": 10,
                                               "edmd.release": "contact_update"}))


def side_by_side(label: str, edmd_scene, liggghts_scene, folder: Path) -> dict:
    """Both engines on one bed; figures keyed by label."""
    out = {}
    e = run_scene(edmd_scene, "edmd", folder / f"{label}-edmd")
    out.update({f"{label}_edmd_{k}": v for k, v in _engine_figures(
        e, pd.read_csv(folder / f"{label}-edmd" / "timeseries.csv")).items()})
    lg = run_scene(liggghts_scene, "liggghts", folder / f"{label}-liggghts",
                   bed_file=folder / f"{label}-edmd" / "bed.csv")
    out.update({f"{label}_liggghts_{k}": v for k, v in _engine_figures(
        lg, pd.read_csv(folder / f"{label}-liggghts" / "timeseries.csv")).items()})
    out[f"{label}_speed_ratio_edmd_over_liggghts"] = (out[f"{label}_edmd_sim_t0_per_wall_s"]
                                                      / out[f"{label}_liggghts_sim_t0_per_wall_s"])
    # edmd with frictional lasting contacts (edmd.contacts), on the same bed
    for name, sets in FRICTIONAL_VARIANTS:
        f = run_scene(edmd_scene.replace(**sets), "edmd", folder / f"{label}-edmd-{name}",
                      bed_file=folder / f"{label}-edmd" / "bed.csv")
        out.update({f"{label}_edmd_{name}_{k}": v for k, v in _engine_figures(
            f, pd.read_csv(folder / f"{label}-edmd-{name}" / "timeseries.csv")).items()})
        out[f"{label}_speed_ratio_edmd_{name}_over_liggghts"] = (
            out[f"{label}_edmd_{name}_sim_t0_per_wall_s"]
            / out[f"{label}_liggghts_sim_t0_per_wall_s"])
    out[f"{label}_grains"] = e["n_grains"]
    out[f"{label}_edmd_events"] = e["events"]
    return out


#: the feedback scenes that ``feedback_cost`` times, by label
FEEDBACK_SCENES = (("log", "saltation-log-feedback"), ("parabolic", "saltation-parabolic-feedback"))


def feedback_cost(duration: float, folder: Path, engines=("edmd", "liggghts")) -> dict:
    """Section 7 of the module notes: per scene and engine, t0 per wall second
    imposed and with feedback, their ratio of wall time per t0, and the fluid
    code's share of the feedback run's wall time."""
    out = {}
    for label, name in FEEDBACK_SCENES:
        base = {"run.duration": duration, "run.snapshot_interval": 0.0}
        bed = None
        for engine in engines:
            imposed = {**base, "fluid.feedback": "none", "fluid.bed_surface": "fixed"}
            rate, steady = {}, {}
            for tag, sets in (("imposed", imposed), ("feedback", base)):
                run_dir = folder / f"fb-{label}-{engine}-{tag}"
                summary = run_scene(load_scene(name, sets), engine, run_dir, bed_file=bed)
                bed = bed or run_dir / "bed.csv"
                rate[tag] = summary["sim_time"] / summary["engine_wall_time_s"]
                if engine == "liggghts":
                    steady[tag] = summary["sim_time"] / (summary["loop_time_s"]
                                                         + summary.get("fluid_code_wall_s", 0.0))
                key = f"feedback_{label}_{engine}_{tag}"
                out[f"{key}_sim_t0_per_wall_s"] = rate[tag]
                out[f"{key}_mean_flux"] = summary["mean_flux"]
            out[f"feedback_{label}_{engine}_fluid_code_share"] = \
                summary["fluid_code_wall_s"] / summary["engine_wall_time_s"]
            out[f"feedback_{label}_{engine}_wall_per_t0_over_imposed"] = \
                rate["imposed"] / rate["feedback"]
            if steady:
                out[f"feedback_{label}_{engine}_steady_per_t0_over_imposed"] = \
                    steady["imposed"] / steady["feedback"]
    return out


def depth_scaling(duration: float, seeds: tuple[int, ...]) -> dict:
    """edmd's wall time per t0 at bed.n_grains and twice as many (section 3),
    with smooth lasting contacts (keys depth_*) and the FRICTIONAL_VARIANTS
    (keys depth_frictional_*, depth_frictional_steps_*, depth_frictional_release_*)."""
    spec = load_sweep("seed")
    out = {}
    for name, sets in (("smooth", {}),) + FRICTIONAL_VARIANTS:
        prefix = "depth" if name == "smooth" else f"depth_{name}"
        for prof in spec.profiles:
            for u in prof.u_star:
                walls = {}
                for factor in (1, 2):
                    per = []
                    for seed in seeds:
                        base = seed_sweep_scene(prof.label, u, "edmd")
                        n = base.bed.n_grains * factor
                        scene = base.replace(**{"bed.n_grains": n, "bed.seed": seed,
                                                "run.duration": duration, **sets})
                        with tempfile.TemporaryDirectory() as d:
                            s = run_scene(scene, "edmd", Path(d))
                        per.append(s["engine_wall_time_s"] / s["sim_time"])
                    walls[factor] = float(np.mean(per))
                key = f"{prefix}_{prof.label}_u{u:g}"
                out[f"{key}_wall_s_per_t0_N"] = walls[1]
                out[f"{key}_wall_s_per_t0_2N"] = walls[2]
                out[f"{key}_ratio"] = walls[2] / walls[1]
                print(f"  depth {name} {prof.label} u*={u:g}: {1000 * walls[1]:.1f} ms/t0 "
                      f"at N, {1000 * walls[2]:.1f} at 2N (x{walls[2] / walls[1]:.2f})",
                      flush=True)
    return out


#: bands of height above the bed surface (d) for section 6, from the bottom
DEPTH_BANDS = (-math.inf, -12.0, -9.0, -6.0, -4.0, -2.0, 0.0, 2.0, math.inf)


def depth_band(height: np.ndarray) -> np.ndarray:
    """The DEPTH_BANDS index of each height above the bed surface."""
    return np.digitize(height, DEPTH_BANDS) - 1


def faster_by_depth(snapshots: list, y_surface: float, speed: float) -> np.ndarray:
    """Per DEPTH_BANDS band, the share of the mobile grains of `snapshots`
    faster than `speed` (NaN for an empty band): how much of the bed moves,
    measured alike on both engines."""
    nb = len(DEPTH_BANDS) - 1
    grains, fast = np.zeros(nb), np.zeros(nb)
    for snap in snapshots:
        mobile = ~snap.fixed
        v2 = snap.vx ** 2 + snap.vy ** 2 + (0.0 if snap.vz is None else snap.vz ** 2)
        band = depth_band(snap.y[mobile] - y_surface)
        grains += np.bincount(band, minlength=nb)
        fast += np.bincount(band, weights=v2[mobile] > speed ** 2, minlength=nb)
    return np.where(grains > 0, fast / np.maximum(grains, 1), np.nan)


def cost_by_depth(scene, warm: float, duration: float, sample: float = 0.25) -> pd.DataFrame:
    """edmd on `scene`'s bed (section 6): after `warm` t0, every `sample` t0 for
    `duration` t0, each mobile grain's height above the bed surface (the
    fluid's anchor), whether it is awake, whether it is faster than
    edmd.sleep_velocity, and its changes of motion since the last sample (they
    go to the band it is in now), tallied by DEPTH_BANDS.  Columns: band_lo,
    band_hi, grains (mean count in the band), awake_share, faster_share,
    changes_per_grain_per_t0, share (of all the changes), wall_s_per_t0 (the
    window's)."""
    sim = Simulation(scene, build_bed(scene))
    sim.advance(warm)
    nb = len(DEPTH_BANDS) - 1
    grains, awake, changes = np.zeros(nb), np.zeros(nb), np.zeros(nb)
    mobile = sim.mobile
    last = sim.arr.count.copy()
    steps = int(round(duration / sample))
    snapshots = []
    start = time.perf_counter()
    for k in range(1, steps + 1):
        sim.advance(warm + k * sample)
        snap = sim.snapshot()
        snapshots.append(snap)
        count = sim.arr.count.copy()
        new = (count - last)[mobile]
        last = count
        band = depth_band(snap.y[mobile] - sim.y_surface)
        grains += np.bincount(band, minlength=nb)
        awake += np.bincount(band, weights=~snap.asleep[mobile], minlength=nb)
        changes += np.bincount(band, weights=new, minlength=nb)
    wall = time.perf_counter() - start
    seen = grains > 0
    return pd.DataFrame({
        "band_lo": DEPTH_BANDS[:-1], "band_hi": DEPTH_BANDS[1:], "grains": grains / steps,
        "awake_share": np.where(seen, awake / np.maximum(grains, 1), np.nan),
        "faster_share": faster_by_depth(snapshots, sim.y_surface, scene.edmd.sleep_velocity),
        "changes_per_grain_per_t0": np.where(seen, changes / np.maximum(grains, 1) / sample,
                                             np.nan),
        "share": changes / max(changes.sum(), 1.0),
        "wall_s_per_t0": wall / duration})


def where_the_cost_goes(out_dir: Path, quick: bool, liggghts: bool = True) -> dict:
    """Section 6: cost_by_depth at bed.n_grains and twice as many; LIGGGHTS on
    the deeper bed for the share of grains faster than edmd.sleep_velocity;
    figures and the chart."""
    warm, duration = 10.0, (5.0 if quick else 20.0)
    tables, out = {}, {}
    base = seed_sweep_scene("log", 0.45, "edmd")
    for factor in (1, 2):
        scene = base.replace(**{"bed.n_grains": base.bed.n_grains * factor})
        t = cost_by_depth(scene, warm, duration)
        n = scene.bed.n_grains
        tables[n] = t
        key = f"cost_by_depth_log_u0.45_N{n}"
        out[f"{key}_wall_s_per_t0"] = float(t["wall_s_per_t0"].iloc[0])
        out[f"{key}_bands"] = t.drop(columns="wall_s_per_t0").to_dict("records")
        deep = t[t["band_hi"] <= -4.0]
        print(f"  N = {n}: {1000 * out[f'{key}_wall_s_per_t0']:.1f} ms/t0; grains more than 4 d "
              f"below the surface: {deep['grains'].sum():.0f}, awake "
              f"{(deep['grains'] * deep['awake_share']).sum():.0f}, "
              f"{deep['share'].sum():.0%} of the changes", flush=True)
    soft = None
    if liggghts:
        base = seed_sweep_scene("log", 0.45, "liggghts")
        scene = base.replace(**{"bed.n_grains": base.bed.n_grains * 2,
                                "run.duration": warm + duration, "run.snapshot_interval": 0.5})
        with tempfile.TemporaryDirectory() as d:
            run_scene(scene, "liggghts", Path(d))
            snaps = read_snapshots(Path(d), t_min=warm + 0.25)
            bed = read_bed(Path(d) / "bed.csv")  # the bed that run started from
        y_s = bed_surface_height(bed.y, bed.diameter, bed.width)
        soft = faster_by_depth(snaps, y_s, scene.edmd.sleep_velocity)
        key = f"cost_by_depth_log_u0.45_N{scene.bed.n_grains}_liggghts_faster_share"
        out[key] = soft.tolist()
    cost_by_depth_chart(tables, out_dir / "cost_by_depth.png",
                        "the seed sweep's log bed at u* = 0.45 (deposition beds)",
                        soft_faster=soft)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="smaller runs (a few minutes)")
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
    for n in (10_000, 100_000):
        figures.update(sphere_gas_collisions_per_second(n, n_coll))
        print(f"sphere gas N={n}: {figures[f'edmd_sphere_gas_N{n}_collisions_per_s']:.3g} "
              "collisions/s", flush=True)
    if not args.no_liggghts:
        duration = 30.0 if args.quick else 120.0
        points = [(f"{p}_u{u:g}", seed_sweep_scene(p, u, "edmd", {"run.duration": duration}),
                   seed_sweep_scene(p, u, "liggghts", {"run.duration": duration}))
                  for p, u in SIDE_BY_SIDE]
        # saltation-log at its default size, at the u* (0.3, its default, is near threshold)
        salt = {"run.duration": 30.0 if args.quick else 100.0, "grains.mass_model": "sphere",
                "fluid.u_star": 0.4}
        points.append(("saltation_log", load_scene("saltation-log", salt),
                       load_scene("saltation-log", salt)))
        # the 3D bed at its shipped size (1,600 spheres, 20 x 10 d)
        s3 = {"run.duration": 5.0 if args.quick else 20.0}
        points.append(("saltation_log_3d", load_scene("saltation-log-3d", s3),
                       load_scene("saltation-log-3d", s3)))
        with tempfile.TemporaryDirectory() as d:
            for label, es, ls in points:
                figures.update(side_by_side(label, es, ls, Path(d)))
                print(f"{label}: edmd {figures[f'{label}_edmd_sim_t0_per_wall_s']:.3g} t0/s, "
                      f"LIGGGHTS {figures[f'{label}_liggghts_sim_t0_per_wall_s']:.3g} t0/s "
                      f"(x{figures[f'{label}_speed_ratio_edmd_over_liggghts']:.2f}); "
                      f"to a 5 % error bar: edmd {figures[f'{label}_edmd_wall_s_to_5pc_error']:.3g} s, "
                      f"LIGGGHTS {figures[f'{label}_liggghts_wall_s_to_5pc_error']:.3g} s; "
                      f"Q_s {figures[f'{label}_edmd_mean_flux']:.3g} smooth; " + "; ".join(
                          f"edmd {name} {figures[f'{label}_edmd_{name}_sim_t0_per_wall_s']:.3g}"
                          f" t0/s (x{figures[f'{label}_speed_ratio_edmd_{name}_over_liggghts']:.2f}"
                          f", Q_s {figures[f'{label}_edmd_{name}_mean_flux']:.3g})"
                          for name, _ in FRICTIONAL_VARIANTS), flush=True)
    print("the cost of fluid feedback (wall time per t0 over the imposed fluid's):", flush=True)
    engines = ("edmd",) if args.no_liggghts else ("edmd", "liggghts")
    with tempfile.TemporaryDirectory() as d:
        figures.update(feedback_cost(10.0 if args.quick else 60.0, Path(d), engines))
    for label, _ in FEEDBACK_SCENES:
        for engine in engines:
            key = f"feedback_{label}_{engine}"
            steady = figures.get(key + "_steady_per_t0_over_imposed")
            print(f"  {label} {engine}: x{figures[key + '_wall_per_t0_over_imposed']:.3f} "
                  + (f"(steady rate x{steady:.3f}) " if steady else "") +
                  f"(Q_s {figures[key + '_imposed_mean_flux']:.3g} imposed, "
                  f"{figures[key + '_feedback_mean_flux']:.3g} with feedback); the fluid code "
                  f"{100 * figures[key + '_fluid_code_share']:.1f} % of the feedback run",
                  flush=True)
    print("edmd cost against bed depth:", flush=True)
    figures.update(depth_scaling(10.0 if args.quick else 20.0, (1,) if args.quick else (1, 2, 3)))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    print("where edmd's cost goes over a bed:", flush=True)
    figures.update(where_the_cost_goes(out.parent, args.quick, not args.no_liggghts))
    if not args.no_liggghts:
        from .liggghts.bench import measure
        figures.update(measure(quick=args.quick))
        for tag in ("1rank", "2ranks"):
            print(f"liggghts {tag}: {figures[f'liggghts_particle_steps_per_s_{tag}']:.3g} "
                  f"particle-steps/s, overhead {figures[f'liggghts_overhead_percent_{tag}']:.2g} %",
                  flush=True)
    write_json(out, figures)
    print(f"written {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
