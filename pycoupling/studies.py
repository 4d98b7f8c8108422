"""The accuracy and stability studies of a sweep: ``[study.accuracy]`` and
``[study.stability]`` tables, expanded into ordinary runs of the same sweep
(same hashed folders, same dask execution, same resume).

    [study.accuracy]             # speed against accuracy, one setting at a time
    profile = "log"              # base scene: that profile's scene and set
    u_star = 0.3
    set = { "run.duration" = 40.0 }          # overrides of all its runs
    [study.accuracy.edmd]
    reference = { "edmd.dt_drag" = 0.005, "edmd.sleep" = false }   # converged
    vary = { "edmd.dt_drag" = [0.02, 0.05], "edmd.sleep" = [true] }
    variants = [{ "edmd.sleep" = true, "edmd.sleep_margin" = 0.25 }]  # several at once

    [study.stability]            # a 2D grid per engine: where methods fail
    profile = "log"
    u_star = 0.3
    set = { "run.duration" = 10.0 }
    [study.stability.liggghts]
    x = { "liggghts.timestep_fraction" = [0.02, 0.1, 0.5] }
    y = { "liggghts.t_contact" = [0.01, 0.1] }
    reference = { "liggghts.timestep_fraction" = 0.02 }   # see below
    set = { "run.snapshot_interval" = 10.0, "liggghts.timestep_check" = false }
    replicas = [2, 3]            # every reference run also on these bed seeds

    [study.size]                 # finite size: box width and bed depth, by replicas
    u_star = { log = 0.45, parabolic = 2.5 }   # one u* per profile
    widths = [40.0, 100.0, 200.0]  # d, at the bed depth of the profile's scene
    layers = [4.0, 7.5, 15.0]      # bed depth at the smallest width: bed.n_grains =
                                   # layers * width (a layer: one grain per d), rounded
    replicas = 3                   # beds per point (a count or the bed seeds)
    set = { "run.duration" = 120.0 }

Overrides apply in the order common, profile, engine ([engine.NAME]), study
set, study engine set, reference, then the point's own settings, then
fluid.u_star.  An accuracy point is the reference with one `vary` setting (or
one `variants` table) changed; `replicas = [2, 3]` adds the reference on the
beds of those bed.seed values, whose spread shows the noise floor.  A
stability point is the grid's (x, y); its reference run is the same point
with the `reference` settings on top (for a grid of numerical settings only,
one run; for a grid with a physical axis such as grains.restitution, one per
value of that axis), against which its flux is judged; `replicas` runs every
reference on beds of those seeds as well (role 'replica'), so that the
judgement uses the error bars of the flux-law points (the bed-to-bed scatter
included).  liggghts.timestep_check = false lets LIGGGHTS run the points that
the project's own time-step check would refuse, so that their outcome is
LIGGGHTS' own.  A finite-size point is one (profile, box width, bed depth) on
every engine and on `replicas` beds (role 'width' or 'depth'; the point at
the smallest width and the profile's depth is in both series): the width
series keeps the profile scene's grains per unit width, the depth series the
smallest width.  Points with the same scene within a study are one run.
Engines not in the sweep's `engines` list are skipped.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

from .crosscode import crosscode_points
from .scene import SceneError, load_scene
from .sweepfile import (RunSpec, SweepError, SweepSpec, flatten_overrides, replica_seeds,
                        run_hash)

ACCURACY, STABILITY, SIZE = "accuracy", "stability", "size"
STUDIES = (ACCURACY, STABILITY, SIZE)


def is_continuable(study: str, role: str) -> bool:
    """Whether the sweep continues a run of this study and role that its
    saturation check finds too short: the flux-law runs and the finite-size
    study's, whose answer is the saturated flux (the other studies compare
    runs of one fixed length)."""
    return (study == "" and role == "flux") or study == SIZE


def failure_is_outcome(study: str, role: str) -> bool:
    """Whether a failed run of this study and role is a measured outcome, not a
    failure of the sweep: every run of the stability study, and every accuracy
    run but the reference (the point of both studies is where settings fail)."""
    return study == STABILITY or (study == ACCURACY and role != "reference")


@dataclass(frozen=True)
class StudyPoint:
    """One point of a study: its run and the run it is judged against.

    role: 'reference', 'point' or 'replica' (the accuracy reference on another
    bed, bed.seed; the spread of replicas is what one run's error bar misses:
    slow bursts of transport in a small box); settings: the settings that differ from the
    reference (accuracy) or the grid's (x, y) values (stability); label: those
    settings as text; folder, reference_folder: run folder names as this study
    names them; run: the RunSpec; reference_hash: the hash of the reference's run
    (plan.json refers to runs by hash: a study run whose scene the sweep has
    planned already is that run, under its first folder name).
    """
    study: str
    engine: str
    role: str
    settings: dict
    label: str
    folder: str
    reference_folder: str
    x_key: str = ""
    y_key: str = ""
    x: object = None
    y: object = None
    run: RunSpec | None = field(default=None, compare=False, repr=False)
    reference_hash: str = ""

    def row(self) -> dict:
        """The point as plan.json records it: runs by hash, settings as JSON text."""
        return {"study": self.study, "engine": self.engine, "role": self.role,
                "label": self.label, "settings": json.dumps(self.settings, sort_keys=True),
                "hash": self.run.hash if self.run is not None else "",
                "reference_hash": self.reference_hash,
                "x_key": self.x_key, "x": self.x, "y_key": self.y_key, "y": self.y}


def _label(settings: dict) -> str:
    return ", ".join(f"{k}={_text(v)}" for k, v in settings.items()) or "reference"


def _text(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    return f"{v:g}" if isinstance(v, float) else str(v)


def _flat(table, key: str) -> dict:
    return flatten_overrides(table or {}, key)


def _values(table, key: str) -> dict:
    """{"edmd.tc": [0, 1e-4]} from a (possibly nested) table of lists."""
    if not isinstance(table, dict):
        raise SweepError(f"{key} must be a table of setting = [values], got {table!r}")
    flat = {}

    def walk(t, prefix):
        for k, v in t.items():
            if isinstance(v, dict):
                walk(v, f"{prefix}{k}.")
            else:
                flat[f"{prefix}{k}"] = v
    walk(table, "")
    for k, v in flat.items():
        if not isinstance(v, list) or not v:
            raise SweepError(f"{key}.{k} = {v!r}: a non-empty list of values")
    return flat


def _base(spec, name: str, table: dict):
    profiles = {p.label: p for p in spec.profiles}
    prof = table.get("profile")
    if prof not in profiles:
        raise SweepError(f"study.{name}.profile = {prof!r}: one of {', '.join(sorted(profiles))}")
    u = table.get("u_star")
    if not isinstance(u, (int, float)) or isinstance(u, bool) or u < 0:
        raise SweepError(f"study.{name}.u_star = {u!r}: a number >= 0")
    return profiles[prof], float(u), _flat(table.get("set"), f"study.{name}.set")


def _make_run(spec, study, prof, u, engine, overrides, key, role):
    try:
        scene = load_scene(prof.scene, {**overrides, "fluid.u_star": u})
    except SceneError as exc:
        raise SweepError(f"{key}: {exc}") from exc
    return RunSpec(engine, prof.label, u, scene, run_hash(scene, engine), study, role)


def study_points(spec: SweepSpec) -> list[StudyPoint]:
    """Every point of the sweep's accuracy and stability studies (module notes),
    then those of the cross-code studies (pycoupling.crosscode.CrossPoint)."""
    studies = getattr(spec, "studies", {}) or {}
    points: list[StudyPoint] = []
    if ACCURACY in studies:
        points += _accuracy_points(spec, studies[ACCURACY])
    if STABILITY in studies:
        points += _stability_points(spec, studies[STABILITY])
    if SIZE in studies:
        points += _size_points(spec, studies[SIZE])
    return points + crosscode_points(spec)  # [study.matched], [study.hard_limit]


def study_runs(spec: SweepSpec) -> list[RunSpec]:
    """The distinct runs of the study points, in order."""
    seen, runs = set(), []
    for p in study_points(spec):
        if p.run.hash not in seen:
            seen.add(p.run.hash)
            runs.append(p.run)
    return runs


def _engine_tables(spec, name: str, table: dict) -> dict:
    out = {}
    for eng in ("edmd", "liggghts"):
        t = table.get(eng)
        if t is None:
            continue
        if not isinstance(t, dict):
            raise SweepError(f"study.{name}.{eng} must be a table")
        if eng in spec.engines:
            out[eng] = t
    return out


def _accuracy_points(spec, table: dict) -> list[StudyPoint]:
    prof, u, common = _base(spec, ACCURACY, table)
    points = []
    for engine, t in _engine_tables(spec, ACCURACY, table).items():
        key = f"study.{ACCURACY}.{engine}"
        extra = set(t) - {"reference", "vary", "variants", "set", "replicas"}
        if extra:
            raise SweepError(f"{key}: unknown keys {sorted(extra)} (allowed: reference, vary, "
                         "variants, set, replicas)")
        reference = _flat(t.get("reference"), key + ".reference")
        base = {**spec.common, **prof.overrides, **spec.per_engine.get(engine, {}), **common,
                **_flat(t.get("set"), key + ".set"), **reference}
        ref_run = _make_run(spec, ACCURACY, prof, u, engine, base, key + ".reference",
                            "reference")
        ref_folder, ref_hash = ref_run.folder_name, ref_run.hash
        points.append(StudyPoint(ACCURACY, engine, "reference", {}, "reference", ref_folder,
                                 ref_folder, run=ref_run, reference_hash=ref_hash))
        changes = [{k: v} for k, vals in _values(t.get("vary", {}), key + ".vary").items()
                   for v in vals]
        variants = t.get("variants", [])
        if not isinstance(variants, list) or any(not isinstance(v, dict) for v in variants):
            raise SweepError(f"{key}.variants = {variants!r}: a list of tables of settings")
        changes += [_flat(v, f"{key}.variants") for v in variants]
        seen = {ref_run.hash}  # a change to the reference's own value is the reference
        replicas = t.get("replicas", [])
        if not isinstance(replicas, list) or any(
                not isinstance(v, int) or isinstance(v, bool) or v < 0 for v in replicas):
            raise SweepError(f"{key}.replicas = {replicas!r}: a list of bed seeds (integers >= 0)")
        for seed in replicas:  # the reference on other beds: the spread between runs
            change = {"bed.seed": seed}
            run = _make_run(spec, ACCURACY, prof, u, engine, {**base, **change},
                            f"{key}, replica {seed}", "replica")
            if run.hash in seen:
                continue
            seen.add(run.hash)
            points.append(StudyPoint(ACCURACY, engine, "replica", change, _label(change),
                                     run.folder_name, ref_folder, run=run,
                                     reference_hash=ref_hash))
        for change in changes:
            run = _make_run(spec, ACCURACY, prof, u, engine, {**base, **change},
                            f"{key}, {_label(change)}", "point")
            if run.hash in seen:
                continue
            seen.add(run.hash)
            points.append(StudyPoint(ACCURACY, engine, "point", change, _label(change),
                                     run.folder_name, ref_folder, run=run,
                                     reference_hash=ref_hash))
    return points


def _seeds(value, key: str) -> list[int]:
    if not isinstance(value, list) or any(not isinstance(v, int) or isinstance(v, bool) or v < 0
                                          for v in value):
        raise SweepError(f"{key} = {value!r}: a list of bed seeds (integers >= 0)")
    return list(value)


def _stability_points(spec, table: dict) -> list[StudyPoint]:
    prof, u, common = _base(spec, STABILITY, table)
    points = []
    for engine, t in _engine_tables(spec, STABILITY, table).items():
        key = f"study.{STABILITY}.{engine}"
        extra = set(t) - {"x", "y", "reference", "set", "replicas"}
        if extra:
            raise SweepError(f"{key}: unknown keys {sorted(extra)} (allowed: x, y, reference, "
                             "set, replicas)")
        seeds = _seeds(t.get("replicas", []), f"{key}.replicas")
        axes = []
        for ax in ("x", "y"):
            vals = _values(t.get(ax, {}), f"{key}.{ax}")
            if len(vals) != 1:
                raise SweepError(f"{key}.{ax} = {t.get(ax)!r}: one setting = [values]")
            axes.append(next(iter(vals.items())))
        (xk, xs), (yk, ys) = axes
        reference = _flat(t.get("reference"), key + ".reference")
        base = {**spec.common, **prof.overrides, **spec.per_engine.get(engine, {}), **common,
                **_flat(t.get("set"), key + ".set")}
        for yv in ys:
            for xv in xs:
                here = {xk: xv, yk: yv}
                run = _make_run(spec, STABILITY, prof, u, engine, {**base, **here},
                                f"{key}, {_label(here)}", "point")
                ref = _make_run(spec, STABILITY, prof, u, engine, {**base, **here, **reference},
                                f"{key}.reference at {_label(here)}", "reference")
                if ref.hash != run.hash:
                    ref_settings = {xk: {**here, **reference}[xk], yk: {**here, **reference}[yk]}
                    points.append(StudyPoint(STABILITY, engine, "reference", ref_settings,
                                             _label(ref_settings), ref.folder_name,
                                             ref.folder_name, xk, yk, ref_settings[xk],
                                             ref_settings[yk], run=ref, reference_hash=ref.hash))
                points.append(StudyPoint(STABILITY, engine, "point", here, _label(here),
                                         run.folder_name, ref.folder_name, xk, yk, xv, yv,
                                         run=run, reference_hash=ref.hash))
                ref_xy = {xk: {**here, **reference}[xk], yk: {**here, **reference}[yk]}
                for seed in seeds:  # the reference on other beds: its error bar
                    change = {**ref_xy, "bed.seed": seed}
                    rep = _make_run(spec, STABILITY, prof, u, engine,
                                    {**base, **here, **reference, "bed.seed": seed},
                                    f"{key}.replicas at {_label(here)}", "replica")
                    if rep.hash != ref.hash:
                        points.append(StudyPoint(STABILITY, engine, "replica", change,
                                                 _label(change), rep.folder_name,
                                                 ref.folder_name, xk, yk, ref_xy[xk],
                                                 ref_xy[yk], run=rep, reference_hash=ref.hash))
    # a reference that is also a grid point is listed once, as the point
    grid = {(p.engine, p.folder) for p in points if p.role == "point"}
    kept, seen = [], set()
    for p in points:
        k = (p.engine, p.folder, p.role)
        if (p.role == "reference" and (p.engine, p.folder) in grid) or k in seen:
            continue
        seen.add(k)
        kept.append(p)
    return kept


def _numbers(value, key: str) -> list[float]:
    if not isinstance(value, list) or not value or any(
            not isinstance(v, (int, float)) or isinstance(v, bool) or not v > 0 for v in value):
        raise SweepError(f"{key} = {value!r}: a non-empty list of numbers > 0")
    return sorted(float(v) for v in value)


def _size_points(spec, table: dict) -> list[StudyPoint]:
    """The finite-size study (module notes): per profile and engine, a width
    series at the profile scene's grains per unit width and a depth series at
    the smallest width, each point on the replica beds; a point's reference is
    the largest of its series on the same bed."""
    key = f"study.{SIZE}"
    if not isinstance(table, dict):
        raise SweepError(f"{key} must be a table")
    extra = set(table) - {"u_star", "widths", "layers", "replicas", "set"}
    if extra:
        raise SweepError(f"{key}: unknown keys {sorted(extra)} (allowed: u_star, widths, "
                         "layers, replicas, set)")
    profiles = {p.label: p for p in spec.profiles}
    u_table = table.get("u_star")
    if not isinstance(u_table, dict) or not u_table:
        raise SweepError(f"{key}.u_star = {u_table!r}: a table of profile = u*")
    widths = _numbers(table.get("widths"), f"{key}.widths")
    layers = _numbers(table.get("layers"), f"{key}.layers")
    replicas = replica_seeds(table.get("replicas", 1), f"{key}.replicas")
    common = _flat(table.get("set"), f"{key}.set")
    points = []
    for label, u in u_table.items():
        if label not in profiles:
            raise SweepError(f"{key}.u_star.{label}: not a profile ({', '.join(sorted(profiles))})")
        if not isinstance(u, (int, float)) or isinstance(u, bool) or u < 0:
            raise SweepError(f"{key}.u_star.{label} = {u!r}: a number >= 0")
        prof, u = profiles[label], float(u)
        for engine in spec.engines:
            base = {**spec.common, **prof.overrides, **spec.per_engine.get(engine, {}), **common}
            scene0 = _make_run(spec, SIZE, prof, u, engine, base, key, "width").scene
            per_width = scene0.bed.n_grains / scene0.width  # grains (mean diameters) per d
            seeds = replicas if isinstance(replicas, tuple) else \
                tuple(scene0.bed.seed + k for k in range(replicas))
            series = [("width", "box.width", w, w, max(1, round(per_width * w))) for w in widths]
            series += [("depth", "bed.layers", h, widths[0], max(1, round(h * widths[0])))
                       for h in layers]
            for role in ("width", "depth"):
                members = [m for m in series if m[0] == role]
                for seed in seeds:
                    runs = []
                    for _, x_key, x, width, n in members:
                        here = {"box.width": width, "bed.n_grains": n, "bed.seed": seed}
                        runs.append((x_key, x, here, _make_run(
                            spec, SIZE, prof, u, engine, {**base, **here},
                            f"{key}, {label}, {_label(here)}", role)))
                    largest = runs[-1][3]
                    for x_key, x, here, run in runs:
                        points.append(StudyPoint(SIZE, engine, role, {**here, "profile": label},
                                                 f"{label} {_label(here)}", run.folder_name,
                                                 largest.folder_name, x_key, "bed.seed", x, seed,
                                                 run=run, reference_hash=largest.hash))
    return points
