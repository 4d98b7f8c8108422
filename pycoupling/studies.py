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
    set = { "run.snapshot_interval" = 10.0 }              # this engine only

Overrides apply in the order common, profile, engine ([engine.NAME]), study
set, study engine set, reference, then the point's own settings, then
fluid.u_star.  An accuracy point is the reference with one `vary` setting (or
one `variants` table) changed; `replicas = [2, 3]` adds the reference on the
beds of those bed.seed values, whose spread shows the noise floor.  A stability point is the grid's (x, y); its
reference run is the same point with the `reference` settings on top (for a
grid of numerical settings only, one run; for a grid with a physical axis such
as grains.restitution, one per value of that axis), against which its flux is
judged.  Points with the same scene within a study are one run.  Engines not
in the sweep's `engines` list are skipped.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

from .crosscode import crosscode_points
from .scene import SceneError, load_scene
from .sweepfile import RunSpec, SweepError, SweepSpec, flatten_overrides, run_hash

ACCURACY, STABILITY = "accuracy", "stability"
STUDIES = (ACCURACY, STABILITY)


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


def _stability_points(spec, table: dict) -> list[StudyPoint]:
    prof, u, common = _base(spec, STABILITY, table)
    points = []
    for engine, t in _engine_tables(spec, STABILITY, table).items():
        key = f"study.{STABILITY}.{engine}"
        extra = set(t) - {"x", "y", "reference", "set"}
        if extra:
            raise SweepError(f"{key}: unknown keys {sorted(extra)} (allowed: x, y, reference, set)")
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
