"""The heap study (`pycoupling heap`): the angle of repose of the heap scene on
both engines, on replica beds, with LIGGGHTS extrapolated to its hard limit.

For each bed (bed.seed in `seeds`) it runs, in OUT/seed-S/:
  edmd/                  the scene on the event-driven engine, which builds the
                         bed (bed.csv: the column, bed.method = 'column');
  edmd-matched/          with `matched`: edmd from that bed with edmd.match =
                         'liggghts' (Walton's rule fitted to LIGGGHTS' binary
                         impacts, pycoupling/matches/liggghts.toml), the collision
                         rule that the reference is judged with (issue 22);
  edmd-NAME/             each edmd variant NAME of `variants` ({NAME: [--set
                         strings]}, e.g. {"frictional": ["edmd.contacts=frictional"]}):
                         edmd from that bed with those settings;
  liggghts-T/            the scene on LIGGGHTS from that bed.csv, at each
                         liggghts.t_contact = T of `t_contacts` (at the scene's
                         liggghts.timestep_fraction);
  liggghts-T-dtF/        with `check`: the longest T once more at half the time
                         step (timestep_fraction F), as the hard_limit study of a
                         sweep checks its time step on every bed
                         (pycoupling.crosscode);
then measures each run's heap at its last snapshot (``measure_heap``:
analysis.heap.heap_angle over the mobile grains, above the mean top of the
fixed bottom grains) and whether it had settled, and extrapolates each bed's
LIGGGHTS angles to t_contact -> 0 with the hard_limit study's own estimator
(analysis.hard_limit.extrapolate_hard_limit, the angle's fit error as the
weights' error).  Finished runs are kept and reused (a study stopped half-way
goes on where it was).  It writes OUT/heap.csv (one row per run), OUT/heap.json
(the rows, the per-bed hard limits and the replica means), OUT/heap.md (the
table of docs/results.md, 'Angle of repose: the heap scene') and OUT/heap.png
(the first bed's heaps, their surfaces and fitted flanks).

Settled: the run's kinetic energy per mobile grain stays below SETTLED_KE (m g d)
over its last SETTLE_WINDOW t0, and the angle ``drift`` between the last snapshot
and the one SETTLE_WINDOW t0 before it is reported beside it.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.hard_limit import extrapolate_hard_limit
from analysis.heap import heap_angle, replica_mean
from analysis.heap_charts import heap_chart

from .errors import InputError
from .results import read_timeseries, run_state, write_atomic
from .runner import run_scene
from .scene import Scene, load_scene, parse_override, scene_from_dict
from .snapshots import read_snapshots

#: kinetic energy per mobile grain (m g d) below which a heap counts as at rest:
#: an rms speed of 0.014 sqrt(g d), 0.014 d per t0
SETTLED_KE = 1e-4
#: t0 at the end of a run over which it must have stayed at rest
SETTLE_WINDOW = 10.0
DEFAULT_SEEDS = (1, 2, 3)
DEFAULT_T_CONTACTS = (0.01, 0.005, 0.0025)


def base_level(fixed_y, fixed_diameter) -> float:
    """The bottom's level: the mean top of the fixed grains (d)."""
    return float(np.mean(np.asarray(fixed_y) + 0.5 * np.asarray(fixed_diameter)))


def snapshot_angle(snap, width: float, depth: float | None = None):
    """analysis.heap.heap_angle of a snapshot's mobile grains above its bottom."""
    f = np.asarray(snap.fixed, bool)
    three = snap.dimensions == 3
    return heap_angle(snap.x[~f], snap.y[~f], snap.diameter[~f], width,
                      base_level(snap.y[f], snap.diameter[f]),
                      z=snap.z[~f] if three else None, depth=depth if three else None)


def measure_heap(folder: Path, scene: Scene) -> dict:
    """The heap of a finished run of a heap scene at its last snapshot: its
    angle (analysis.heap) and whether the run had settled (module notes)."""
    folder = Path(folder)
    snaps = read_snapshots(folder)
    if not snaps:
        raise ValueError(f"{folder}: no snapshots (a heap run needs run.snapshot_interval > 0)")
    depth = scene.depth if scene.is_3d else None
    last = snaps[-1]
    result = snapshot_angle(last, scene.width, depth)
    earlier = [s for s in snaps if s.t <= last.t - SETTLE_WINDOW + 1e-9]
    drift = (result.angle - snapshot_angle(earlier[-1], scene.width, depth).angle
             if earlier else math.nan)
    series = read_timeseries(folder)
    n_mobile = int(np.count_nonzero(~np.asarray(last.fixed, bool)))
    tail = series[series["t"] >= float(series["t"].iloc[-1]) - SETTLE_WINDOW]
    ke = float(tail["kinetic_energy"].max()) / n_mobile
    return {**result.as_dict(), "t": float(last.t), "drift_deg": drift,
            "ke_per_grain_max": ke, "ke_per_grain_end":
            float(series["kinetic_energy"].iloc[-1]) / n_mobile, "settled": ke < SETTLED_KE}


def _run(scene: Scene, engine: str, folder: Path, bed: Path | None, progress: bool) -> dict:
    """Run `scene` into `folder` unless a finished run of the same scene is
    there; InputError for a finished run of another scene (another --out, or
    a variant of its own name, is the way to measure other settings)."""
    if run_state(folder) == "done":
        summary = json.loads((folder / "summary.json").read_text())
        if scene_from_dict(summary["scene"]).digest() != scene.digest():
            raise InputError(f"{folder} holds a finished run of another scene than this "
                             "study's: give the study another --out, or the edmd settings "
                             "as a variant (--edmd NAME:KEY=VALUE)")
    else:
        run_scene(scene, engine, folder, progress, bed_file=bed)
        summary = json.loads((folder / "summary.json").read_text())
    return {"wall_time_s": summary.get("wall_time_s")}


def heap_study(out: str | Path, scene_source: str | Path = "heap",
               seeds=DEFAULT_SEEDS, t_contacts=DEFAULT_T_CONTACTS,
               overrides: list[str] | None = None, check: bool = True,
               matched: bool = True, variants: dict | None = None,
               progress: bool = False) -> dict:
    """Run and measure the heap study into `out` (module notes); returns what
    heap.json holds.  overrides: --set strings applied to every run."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base = load_scene(scene_source, list(overrides or []))
    t_contacts = sorted((float(t) for t in t_contacts), reverse=True)
    rows = []
    for seed in seeds:
        scene = base.replace(**{"bed.seed": int(seed)})
        folder = out / f"seed-{seed}"
        edmd = folder / "edmd"
        info = _run(scene, "edmd", edmd, None, progress)
        rows.append({"seed": seed, "engine": "edmd", "label": "edmd smooth",
                     "t_contact": math.nan, "timestep_fraction": math.nan, "folder": str(edmd),
                     **info, **measure_heap(edmd, scene)})
        twins = ([("edmd smooth, matched", "edmd-matched", {"edmd.match": "liggghts"})]
                 if matched else [])
        twins += [(f"edmd {name}", f"edmd-{name}", dict(parse_override(o) for o in sets))
                  for name, sets in (variants or {}).items()]
        for label, name, settings in twins:
            twin = scene.replace(**settings)
            info = _run(twin, "edmd", folder / name, edmd / "bed.csv", progress)
            rows.append({"seed": seed, "engine": "edmd", "label": label,
                         "t_contact": math.nan, "timestep_fraction": math.nan,
                         "folder": str(folder / name), **info,
                         **measure_heap(folder / name, twin)})
        fraction = scene.liggghts.timestep_fraction
        runs = [(t, fraction, f"liggghts-{t:g}") for t in t_contacts]
        if check:
            runs.append((t_contacts[0], fraction / 2, f"liggghts-{t_contacts[0]:g}-dt"
                                                      f"{fraction / 2:g}"))
        for t, frac, name in runs:
            lig = scene.replace(**{"liggghts.t_contact": t,
                                   "liggghts.timestep_fraction": frac})
            info = _run(lig, "liggghts", folder / name, edmd / "bed.csv", progress)
            rows.append({"seed": seed, "engine": "liggghts", "label": name, "t_contact": t,
                         "timestep_fraction": frac, "folder": str(folder / name), **info,
                         **measure_heap(folder / name, lig)})
    table = pd.DataFrame(rows)
    write_atomic(out / "heap.csv", table.to_csv(index=False, float_format="%.6g"))
    result = summarise(table, fraction=base.liggghts.timestep_fraction)
    result["scene"] = base.to_dict()
    write_atomic(out / "heap.json", json.dumps(result, indent=1, default=_json))
    write_atomic(out / "heap.md", markdown(result))
    # the first bed's heaps: edmd's (not the matched twins) and LIGGGHTS' at each t_contact
    edmd_own = (table["engine"] == "edmd") & ~table["label"].str.contains("matched")
    first = table[(table["seed"] == seeds[0]) & (edmd_own | np.isclose(
        table["timestep_fraction"], base.liggghts.timestep_fraction))]
    heap_chart([_panel(Path(f), base, label) for f, label in zip(first["folder"], first["label"])],
               out / "heap.png", f"{base.name}, bed seed {seeds[0]}: the heaps at rest")
    return result


def _panel(folder: Path, scene: Scene, label: str) -> dict:
    snap = read_snapshots(folder)[-1]
    f = np.asarray(snap.fixed, bool)
    return {"label": label, "width": scene.width,
            "result": snapshot_angle(snap, scene.width, scene.depth if scene.is_3d else None),
            "grains": (snap.x[~f], snap.y[~f], snap.diameter[~f])}


def _json(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.bool_):
        return bool(value)
    raise TypeError(type(value))


def summarise(table: pd.DataFrame, fraction: float) -> dict:
    """Per bed: edmd's angle, LIGGGHTS' at each t_contact (the study's time
    step) and their hard limit; over the beds: the replica means."""
    beds = []
    for seed, g in table.groupby("seed", sort=True):
        e = g[g["label"] == "edmd smooth"].iloc[0]
        em = g[g["label"] == "edmd smooth, matched"]
        lig = g[(g["engine"] == "liggghts") & np.isclose(g["timestep_fraction"], fraction)]
        limit = extrapolate_hard_limit(lig["t_contact"], lig["angle_deg"], lig["angle_err_deg"])
        check = g[(g["engine"] == "liggghts") & ~np.isclose(g["timestep_fraction"], fraction)]
        beds.append({"seed": int(seed), "edmd": float(e["angle_deg"]),
                     "edmd_err": float(e["angle_err_deg"]),
                     "edmd_matched": [float(em["angle_deg"].iloc[0]),
                                      float(em["angle_err_deg"].iloc[0])] if len(em) else None,
                     "liggghts": {f"{t:g}": [float(a), float(s)] for t, a, s in
                                  zip(lig["t_contact"], lig["angle_deg"], lig["angle_err_deg"])},
                     "check": {f"{t:g}, dt = {f:g} t_contact": [float(a), float(s)] for t, f, a, s
                               in zip(check["t_contact"], check["timestep_fraction"],
                                      check["angle_deg"], check["angle_err_deg"])},
                     "variants": {str(r["label"]): [float(r["angle_deg"]), float(r["angle_err_deg"])]
                                  for _, r in g.iterrows() if r["engine"] == "edmd" and
                                  r["label"] not in ("edmd smooth", "edmd smooth, matched")},
                     "hard_limit": limit.as_dict(), "all_settled": bool(g["settled"].all())})
        b = beds[-1]
        b["edmd_pm"] = [b["edmd"], b["edmd_err"]]
        b["hard_limit_pm"] = [limit.value, limit.error]
        # the paired difference on this bed: the hard limit above smooth edmd
        b["difference"] = [limit.value - b["edmd"], math.hypot(limit.error, b["edmd_err"])]
    def mean(key, sub=None):
        got = [b[key] if sub is None else b[key].get(sub) for b in beds]
        got = [g for g in got if g is not None]
        return replica_mean([g[0] for g in got], [g[1] for g in got])
    means = {"edmd": mean("edmd_pm"), "edmd matched": mean("edmd_matched"),
             "hard_limit": mean("hard_limit_pm"),
             "hard_limit - edmd": mean("difference")}
    for t in beds[0]["liggghts"] if beds else []:
        means[f"liggghts {t}"] = mean("liggghts", t)
    for label in beds[0]["variants"] if beds else []:
        means[label] = mean("variants", label)
    return {"beds": beds, "replica_means": means, "rows": table.to_dict("records"),
            "settled_ke": SETTLED_KE, "settle_window": SETTLE_WINDOW}


def markdown(result: dict) -> str:
    """The table of the study: degrees, each run's fit error, the replica means
    with their standard error from the bed-to-bed scatter."""
    beds = result["beds"]
    ts = list(beds[0]["liggghts"]) if beds else []
    matched = bool(beds) and all(b["edmd_matched"] is not None for b in beds)
    variants = list(beds[0]["variants"]) if beds else []
    head = (["bed seed", "edmd smooth"] + (["edmd smooth, matched"] if matched else [])
            + variants + [f"LIGGGHTS t_c = {t}" for t in ts]
            + ["LIGGGHTS hard limit", "time-step check", "settled"])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def pm(v, e):
        return f"{v:.1f} ± {e:.1f}"
    for b in beds:
        hl = b["hard_limit"]
        cells = ([str(b["seed"]), pm(b["edmd"], b["edmd_err"])]
                 + ([pm(*b["edmd_matched"])] if matched else [])
                 + [pm(*b["variants"][v]) for v in variants]
                 + [pm(*b["liggghts"][t]) for t in ts]
                 + [pm(hl["Q_s_hard"], hl["Q_s_hard_err"]),
                    "; ".join(f"{pm(*v)} ({k})" for k, v in b["check"].items()) or "-",
                    "yes" if b["all_settled"] else "no"])
        lines.append("| " + " | ".join(cells) + " |")
    m = result["replica_means"]
    cells = (["mean ± s.e. over beds", pm(*m["edmd"])]
             + ([pm(*m["edmd matched"])] if matched else [])
             + [pm(*m[v]) for v in variants]
             + [pm(*m[f"liggghts {t}"]) for t in ts]
             + [pm(*m["hard_limit"]), "", ""])
    lines.append("| " + " | ".join(cells) + " |")
    d = m["hard_limit - edmd"]
    lines += ["", f"LIGGGHTS' hard limit minus smooth edmd, bed by bed: "
              + ", ".join(f"{b['difference'][0]:.1f} ± {b['difference'][1]:.1f}" for b in beds)
              + f"; mean {d[0]:.1f} ± {d[1]:.1f} degrees."]
    return ("Angle of repose (degrees) of the heap scene, each run's fit error "
            "(analysis.heap); LIGGGHTS' hard limit per bed by analysis.hard_limit; the means' "
            "errors: the larger of the bed-to-bed standard error and the runs' own errors "
            "combined (analysis.heap.replica_mean).\n\n"
            + "\n".join(lines) + "\n")
