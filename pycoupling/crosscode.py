"""The cross-code studies of a sweep, ``[study.matched]`` and
``[study.hard_limit]``: expanded into ordinary runs of the same sweep (hashed
folders, dask, resume) and into plan.json points that name each run's part in
the report's section 'Why the engines differ' (pycoupling.report.crosscode_report).

    [study.matched]              # every flux-law pair: edmd once more, matched
    match = "liggghts"           # its edmd.match (pycoupling/matches/NAME.toml)
    [study.matched.snapshots]    # own, matched and LIGGGHTS runs with dense snapshots
    points = [{ profile = "log", u_star = 0.6 }]
    set = { "run.duration" = 30.0, "run.snapshot_interval" = 0.05 }
    window = 10.0                # grain statistics over the runs' last 10 t0

    [study.hard_limit]           # LIGGGHTS' hard-sphere limit, and the verdict's beds
    points = [{ profile = "log", u_star = 0.6 }]
    replicas = 3                 # beds: bed.seed = the scene's, +1, +2 (or a list)
    t_contact = [0.01, 0.005, 0.0025]   # t0; holds the scene's liggghts.t_contact
    timestep_fraction = 0.05     # of every replica (default: the scene's)
    check = { t_contact = [0.01], timestep_fraction = [0.025] }   # on every bed
                                 # (default: the longest t_contact, half the time step)
    set = { }                    # overrides of all its runs (optional)
    [study.hard_limit.edmd]      # the event-driven runs on the same beds
    own = {}                     # required: the scene's collision rule
    matched = { "edmd.match" = "liggghts" }   # required: the matched rule
    # any other name = settings: a variant judged against 'matched'

Runs: overrides apply in the order of the flux-law runs (common, profile,
engine), then the study's set, then the point's own settings, then fluid.u_star,
so that a study run with the scene of a flux-law run *is* that run (plan.json
names it by hash): the own and LIGGGHTS runs of [study.matched] are the
flux-law runs themselves, and the first bed of [study.hard_limit] at the
scene's t_contact is the flux-law pair at that u* when the study's set is
empty.  The time-step check runs on every bed (two single runs on one bed
differ by the run-to-run scatter, 10-50 % in this box, whatever their own
error bars say), by default at the longest t_contact only: at a fixed
dt / t_contact the contact is integrated alike at every stiffness (the
Hertz contact is self-similar under a change of stiffness), and every other
time scale is resolved better at the shorter contacts' smaller dt.  The
match is checked against the LIGGGHTS run it is compared with
(pycoupling.matching.check_source): a sweep whose LIGGGHTS settings differ
from those the match was fitted for is refused.

Points (plan.json, columns of pycoupling.sweepplan.POINT_COLUMNS): study,
engine, role ('pair': a flux-law pair of [study.matched]; 'snapshots';
'replica': a hard-limit run at the study's time step; 'timestep': a run of the
time-step check, on every bed), label (the variant: 'own', 'matched', 'liggghts' or an edmd
variant's name), settings (JSON: profile, u_star and the point's own
settings), hash, reference_hash (the LIGGGHTS run it is compared with: of the
same pair, or for 'timestep' the replica at the same t_contact and bed),
x_key/x ('liggghts.t_contact' for LIGGGHTS runs of [study.hard_limit], else
'fluid.u_star'), y_key/y ('bed.seed').
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

from .matching import check_source, load_match
from .scene import Scene, SceneError, load_scene
from .sweepfile import RunSpec, SweepError, SweepSpec, flatten_overrides, run_hash

MATCHED, HARD_LIMIT = "matched", "hard_limit"
CROSSCODE_STUDIES = (MATCHED, HARD_LIMIT)
OWN, MATCHED_VARIANT, LIGGGHTS = "own", "matched", "liggghts"
PAIR, SNAPSHOTS, REPLICA, TIMESTEP = "pair", "snapshots", "replica", "timestep"
DEFAULT_REPLICAS = 3


@dataclass(frozen=True)
class CrossPoint:
    """One run's part in a cross-code study (module notes); ``row`` is its
    plan.json record, ``run`` the RunSpec planned for it."""
    study: str
    engine: str
    role: str
    label: str
    profile: str
    u_star: float
    settings: dict
    x_key: str
    x: object
    seed: int
    run: RunSpec = field(compare=False, repr=False)
    reference_hash: str = ""

    def row(self) -> dict:
        return {"study": self.study, "engine": self.engine, "role": self.role,
                "label": self.label,
                "settings": json.dumps({"profile": self.profile, "u_star": self.u_star,
                                        **self.settings}, sort_keys=True),
                "hash": self.run.hash, "reference_hash": self.reference_hash,
                "x_key": self.x_key, "x": self.x, "y_key": "bed.seed", "y": self.seed}


def crosscode_points(spec: SweepSpec) -> list[CrossPoint]:
    """Every point of the sweep's [study.matched] and [study.hard_limit]."""
    studies = spec.studies or {}
    points: list[CrossPoint] = []
    if MATCHED in studies:
        points += _matched_points(spec, _table(studies, MATCHED))
    if HARD_LIMIT in studies:
        points += _hard_limit_points(spec, _table(studies, HARD_LIMIT),
                                     _match_name(studies.get(MATCHED)))
    return points


# -- reading the tables ------------------------------------------------------------
def _table(studies: dict, name: str) -> dict:
    table = studies[name]
    if not isinstance(table, dict):
        raise SweepError(f"study.{name} must be a table")
    return table


def _match_name(table) -> str:
    name = (table or {}).get("match", "liggghts")
    if not isinstance(name, str) or not name:
        raise SweepError(f"study.{MATCHED}.match = {name!r}: the name of a shipped match "
                         "(pycoupling/matches/NAME.toml), e.g. 'liggghts'")
    return name


def _keys(table: dict, key: str, allowed: set[str]) -> None:
    extra = set(table) - allowed
    if extra:
        raise SweepError(f"{key}: unknown keys {sorted(extra)} (allowed: "
                         f"{', '.join(sorted(allowed))})")


def _needs_both_engines(spec: SweepSpec, key: str) -> None:
    missing = [e for e in ("edmd", LIGGGHTS) if e not in spec.engines]
    if missing:
        raise SweepError(f"{key} compares the two engines: engines = {list(spec.engines)!r} "
                         f"lacks {', '.join(missing)}")


def _points_list(spec: SweepSpec, value, key: str) -> list[tuple]:
    """[(ProfileSpec, u*)] from a list of {profile, u_star} tables."""
    profiles = {p.label: p for p in spec.profiles}
    if not isinstance(value, list) or not value:
        raise SweepError(f"{key} = {value!r}: a non-empty list of {{ profile = ..., "
                         "u_star = ... }}")
    out = []
    for k, entry in enumerate(value):
        where = f"{key}[{k}]"
        if not isinstance(entry, dict) or set(entry) != {"profile", "u_star"}:
            raise SweepError(f"{where} = {entry!r}: a table of profile and u_star")
        if entry["profile"] not in profiles:
            raise SweepError(f"{where}.profile = {entry['profile']!r}: one of "
                             f"{', '.join(sorted(profiles))}")
        u = entry["u_star"]
        if not _is_number(u) or u < 0:
            raise SweepError(f"{where}.u_star = {u!r}: a number >= 0")
        out.append((profiles[entry["profile"]], float(u)))
    return out


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _seeds(value, base_seed: int, key: str) -> tuple[int, ...]:
    """A count of beds (bed.seed = base_seed, +1, ...) or the seeds themselves."""
    if isinstance(value, int) and not isinstance(value, bool):
        if value < 2:
            raise SweepError(f"{key} = {value!r}: at least 2 beds (the bed-to-bed scatter "
                             "needs two)")
        return tuple(base_seed + k for k in range(value))
    if (isinstance(value, list) and len(value) >= 2 and len(set(value)) == len(value)
            and all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in value)):
        return tuple(value)
    raise SweepError(f"{key} = {value!r}: a count >= 2 or a list of at least 2 distinct bed "
                     "seeds (integers >= 0)")


def _numbers(value, key: str, lo: float, hi: float) -> list[float]:
    if (not isinstance(value, list) or not value
            or any(not _is_number(v) or not lo < v <= hi for v in value)):
        raise SweepError(f"{key} = {value!r}: a non-empty list of numbers in ({lo:g}, {hi:g}]")
    if len(set(value)) != len(value):
        raise SweepError(f"{key} = {value!r} repeats a value")
    return [float(v) for v in value]


# -- runs ---------------------------------------------------------------------------
def _run(spec: SweepSpec, prof, u: float, engine: str, overrides: dict, key: str,
         study: str = "", role: str = "flux") -> RunSpec:
    """The run of this engine with the flux-law overrides, then `overrides`."""
    merged = {**spec.common, **prof.overrides, **spec.per_engine.get(engine, {}), **overrides,
              "fluid.u_star": u}
    try:
        scene = load_scene(prof.scene, merged)
    except SceneError as exc:
        raise SweepError(f"{key}: {exc}") from exc
    return RunSpec(engine, prof.label, u, scene, run_hash(scene, engine), study, role)


def _check_match(name: str, edmd_scene: Scene, liggghts_scene: Scene, key: str) -> None:
    """The match must exist and fit both the event-driven grains and the
    LIGGGHTS run it stands in for."""
    try:
        match = load_match(name)
        check_source(edmd_scene, match, name)
        check_source(liggghts_scene, match, name)
    except SceneError as exc:
        raise SweepError(f"{key}: {exc}") from exc


def _matched_points(spec: SweepSpec, table: dict) -> list[CrossPoint]:
    key = f"study.{MATCHED}"
    _keys(table, key, {"match", "snapshots"})
    _needs_both_engines(spec, key)
    name = _match_name(table)
    points = []
    for prof in spec.profiles:  # every flux-law pair, as pycoupling.sweep.plan makes it
        for u in prof.u_star:
            where = f"{key}, profile {prof.label}, u* = {u:g}"
            own = _run(spec, prof, u, "edmd", {}, where)
            lig = _run(spec, prof, u, LIGGGHTS, {}, where)
            _check_match(name, own.scene, lig.scene, where)
            matched = _run(spec, prof, u, "edmd", {"edmd.match": name}, where, MATCHED,
                           MATCHED_VARIANT)
            for label, run, settings in ((OWN, own, {}), (MATCHED_VARIANT, matched,
                                                         {"edmd.match": name}),
                                         (LIGGGHTS, lig, {})):
                points.append(CrossPoint(MATCHED, run.engine, PAIR, label, prof.label, u,
                                         settings, "fluid.u_star", u, run.scene.bed.seed,
                                         run, lig.hash))
    snaps = table.get("snapshots")
    if snaps is not None:
        points += _snapshot_points(spec, snaps, name)
    return points


def _snapshot_points(spec: SweepSpec, table, name: str) -> list[CrossPoint]:
    key = f"study.{MATCHED}.snapshots"
    if not isinstance(table, dict):
        raise SweepError(f"{key} must be a table")
    _keys(table, key, {"points", "set", "window"})
    common = flatten_overrides(table.get("set", {}), f"{key}.set")
    window = table.get("window")
    points = []
    for prof, u in _points_list(spec, table.get("points"), f"{key}.points"):
        where = f"{key}, profile {prof.label}, u* = {u:g}"
        lig = _run(spec, prof, u, LIGGGHTS, common, where, MATCHED, SNAPSHOTS)
        own = _run(spec, prof, u, "edmd", common, where, MATCHED, SNAPSHOTS)
        matched = _run(spec, prof, u, "edmd", {**common, "edmd.match": name}, where, MATCHED,
                       SNAPSHOTS)
        _check_match(name, own.scene, lig.scene, where)
        run_ = lig.scene.run
        if run_.snapshot_interval <= 0:
            raise SweepError(f"{where}: run.snapshot_interval = {run_.snapshot_interval!r}: "
                             "these runs are for their snapshots (> 0; 0.05 t0 resolves hops)")
        if window is not None and (not _is_number(window) or not 0 < window <= run_.duration):
            raise SweepError(f"{key}.window = {window!r}: a number in (0, run.duration = "
                             f"{run_.duration:g}] t0")
        settings = {"window": float(window) if window is not None else run_.duration / 2}
        for label, run, extra in ((OWN, own, {}), (MATCHED_VARIANT, matched,
                                                   {"edmd.match": name}), (LIGGGHTS, lig, {})):
            points.append(CrossPoint(MATCHED, run.engine, SNAPSHOTS, label, prof.label, u,
                                     {**settings, **extra}, "fluid.u_star", u,
                                     run.scene.bed.seed, run, lig.hash))
    return points


def _edmd_variants(table, name: str, key: str) -> dict[str, dict]:
    if table is None:
        return {OWN: {}, MATCHED_VARIANT: {"edmd.match": name}}
    if not isinstance(table, dict) or any(not isinstance(v, dict) for v in table.values()):
        raise SweepError(f"{key} = {table!r}: a table of name = {{ settings }}")
    missing = {OWN, MATCHED_VARIANT} - set(table)
    if missing:
        raise SweepError(f"{key} lacks {sorted(missing)}: 'own' (the scene's collision rule) "
                         "and 'matched' (the matched one) are what the verdict compares")
    variants = {k: flatten_overrides(v, f"{key}.{k}") for k, v in table.items()}
    if variants[MATCHED_VARIANT].get("edmd.match", "none") == "none":
        raise SweepError(f"{key}.matched = {table[MATCHED_VARIANT]!r}: needs edmd.match = "
                         "the name of a shipped match")
    if variants[OWN].get("edmd.match", "none") != "none":
        raise SweepError(f"{key}.own = {table[OWN]!r}: the scene's own rule, without edmd.match")
    return variants


def _hard_limit_points(spec: SweepSpec, table: dict, name: str) -> list[CrossPoint]:
    key = f"study.{HARD_LIMIT}"
    _keys(table, key, {"points", "replicas", "t_contact", "timestep_fraction", "check", "set",
                       "edmd"})
    _needs_both_engines(spec, key)
    common = flatten_overrides(table.get("set", {}), f"{key}.set")
    variants = _edmd_variants(table.get("edmd"), name, f"{key}.edmd")
    t_contacts = _numbers(table.get("t_contact"), f"{key}.t_contact", 0.0, 0.5)
    if len(t_contacts) < 3:
        raise SweepError(f"{key}.t_contact = {t_contacts!r}: at least 3 contact durations "
                         "(a straight line to t_contact -> 0 with a chi^2 test)")
    check = table.get("check", {})
    if not isinstance(check, dict):
        raise SweepError(f"{key}.check must be a table of t_contact and timestep_fraction")
    _keys(check, f"{key}.check", {"t_contact", "timestep_fraction"})
    points = []
    for prof, u in _points_list(spec, table.get("points"), f"{key}.points"):
        where = f"{key}, profile {prof.label}, u* = {u:g}"
        base = _run(spec, prof, u, LIGGGHTS, common, where).scene
        fraction = table.get("timestep_fraction", base.liggghts.timestep_fraction)
        if base.liggghts.t_contact not in t_contacts:
            raise SweepError(f"{key}.t_contact = {t_contacts!r} must hold the scene's "
                             f"liggghts.t_contact = {base.liggghts.t_contact:g} (the ratio as "
                             "the scene sets it)")
        checked = _numbers(check.get("t_contact", [max(t_contacts)]), f"{key}.check.t_contact",
                           0.0, 0.5)
        if set(checked) - set(t_contacts):
            raise SweepError(f"{key}.check.t_contact = {checked!r}: values of t_contact")
        fractions = _numbers(check.get("timestep_fraction", [0.5 * fraction]),
                             f"{key}.check.timestep_fraction", 0.0, 0.5)
        seeds = _seeds(table.get("replicas", DEFAULT_REPLICAS), base.bed.seed,
                       f"{key}.replicas")
        replicas = {}
        for seed in seeds:
            for t in t_contacts:
                settings = {"bed.seed": seed, "liggghts.t_contact": t,
                            "liggghts.timestep_fraction": fraction}
                run = _run(spec, prof, u, LIGGGHTS, {**common, **settings},
                           f"{where}, {settings}", HARD_LIMIT, REPLICA)
                replicas[(seed, t)] = run
                points.append(CrossPoint(HARD_LIMIT, LIGGGHTS, REPLICA, LIGGGHTS, prof.label, u,
                                         settings, "liggghts.t_contact", t, seed, run,
                                         run.hash))
        for t in checked:  # on every bed: one run's error bar misses the run-to-run scatter
            for f in fractions:
                for seed in seeds:
                    settings = {"bed.seed": seed, "liggghts.t_contact": t,
                                "liggghts.timestep_fraction": f}
                    run = _run(spec, prof, u, LIGGGHTS, {**common, **settings},
                               f"{where}, {settings}", HARD_LIMIT, TIMESTEP)
                    ref = replicas[(seed, t)]
                    if run.hash != ref.hash:
                        points.append(CrossPoint(HARD_LIMIT, LIGGGHTS, TIMESTEP, LIGGGHTS,
                                                 prof.label, u, settings, "liggghts.t_contact",
                                                 t, seed, run, ref.hash))
        for label, extra in variants.items():
            for seed in seeds:
                settings = {**extra, "bed.seed": seed}
                run = _run(spec, prof, u, "edmd", {**common, **settings},
                           f"{where}, edmd {label}, bed.seed = {seed}", HARD_LIMIT, label)
                lig = replicas[(seed, base.liggghts.t_contact)]
                if run.scene.edmd.match != "none":
                    _check_match(run.scene.edmd.match, run.scene, lig.scene,
                                 f"{key}.edmd.{label}")
                points.append(CrossPoint(HARD_LIMIT, "edmd", REPLICA, label, prof.label, u,
                                         settings, "fluid.u_star", u, seed, run, lig.hash))
    return points
