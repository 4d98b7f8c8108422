"""The sweep file: a TOML file read into a ``SweepSpec``, and ``RunSpec``, one
planned run (pycoupling.sweep plans them; this module runs nothing).

A sweep file (shipped ones in pycoupling/sweeps/, used by name):

    name = "default"
    engines = ["edmd", "liggghts"]

    [set]                        # overrides common to all runs (dotted keys)
    grains.mass_model = "sphere"
    run.duration = 60.0

    replicas = 3                 # beds per flux-law point: bed.seed = the scene's seed,
                                 # +1, +2 (or a list of bed seeds, e.g. [1, 5, 9])

    [continuation]               # runs that the saturation check finds too short are
    max_duration = 480.0         # continued (t0, a run's total length at most) by
    max_rounds = 3               # what it asks for, in at most max_rounds rounds
    min_samples = 20             # optional: independent samples a plateau needs to
                                 # count as saturated (at least 10)

    [profile.log]                # one table per profile: base scene and u* values
    scene = "saltation-log"      # a shipped scene name or a TOML path (relative
    u_star = [0.1, 0.2, 0.3]     # to the sweep file)
    set = { "bed.n_grains" = 300 }   # optional, this profile only

    [engine.liggghts]            # run settings of one engine only (optional)
    "liggghts.t_contact" = 0.01

    [study.grains]               # extra runs of a study (optional, any name):
    set = { "run.snapshot_interval" = 0.5 }         # overrides of all its runs
    runs = [{ profile = "log", u_star = 0.3 },      # each on every engine, from
            { profile = "log", u_star = 0.3,        # that profile's scene and set
              set = { "grains.size_distribution" = "bidisperse" } }]

Keys of a study table other than set and runs are left to that study's own
code (pycoupling.studies expands ``[study.accuracy]``, ``[study.stability]``
and ``[study.size]``).

Replicas: each flux-law point (engine, profile, u*) is run on ``replicas``
beds, the scene's own bed.seed first; the runs of a [study.NAME] runs list
use the scene's bed only.  Replicas of one point share its ``point_key``.

Run folder names: <engine>-<profile>-u<u*>-b<bed seed>-<hash>, prefixed by the
study's name for study runs, with hash the first 12 hex digits of
sha256(canonical scene JSON + newline + engine).  Runs of the two engines whose scenes agree in
everything the physics and the bed depend on (PHYSICS_TABLES) have the same
pair_key: a cross-code pair, within one study.
"""
from __future__ import annotations

import hashlib
import json
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from analysis.saturation import MIN_SAMPLES_FLOOR, N_EFF_MIN

from .errors import InputError
from .scene import Scene

ENGINES = ("edmd", "liggghts")
PHYSICS_TABLES = ("grains", "box", "bottom", "bed", "fluid")


class SweepError(InputError):
    """A sweep file is malformed; the message names the key."""


@dataclass(frozen=True)
class ProfileSpec:
    label: str
    scene: str
    u_star: tuple[float, ...]
    overrides: dict = field(default_factory=dict)


@dataclass(frozen=True)
class StudyRunSpec:
    """One entry of a study's runs list, run on every engine."""
    study: str
    profile: str
    u_star: float
    overrides: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Continuation:
    """[continuation]: the cap on a continued run's total length (t0) and on the
    rounds of continuations, and the fewest independent samples a run's plateau
    needs to count as saturated (analysis.saturation, criterion (b); the sweep's
    continuations and its report both judge by it); None when the sweep
    continues nothing."""
    max_duration: float
    max_rounds: int = 3
    min_samples: float = N_EFF_MIN


@dataclass(frozen=True)
class SweepSpec:
    name: str
    engines: tuple[str, ...]
    profiles: tuple[ProfileSpec, ...]
    common: dict
    per_engine: dict
    source_text: str
    base_dir: Path
    study_runs: tuple[StudyRunSpec, ...] = ()
    studies: dict = field(default_factory=dict)  # raw [study.NAME] tables
    replicas: int | tuple[int, ...] = 1  # a count, or the bed seeds themselves
    continuation: Continuation | None = None

    def bed_seeds(self, base_seed: int) -> tuple[int, ...]:
        """The bed seeds of a flux-law point whose scene has bed.seed = base_seed."""
        if isinstance(self.replicas, tuple):
            return self.replicas
        return tuple(base_seed + k for k in range(self.replicas))


@dataclass(frozen=True)
class RunSpec:
    """One run of the plan: its scene, engine and folder name.

    study: "" for the flux-law runs, else the study that planned it; role:
    "flux" (a flux-law run), "run" (an entry of a [study.NAME] runs list), or
    the role of its study point (pycoupling.studies: "reference", "point",
    "replica").
    """
    engine: str
    profile: str
    u_star: float
    scene: Scene
    hash: str
    study: str = ""
    role: str = "flux"

    @property
    def bed_seed(self) -> int:
        return self.scene.bed.seed

    @property
    def folder_name(self) -> str:
        prefix = f"{self.study}-" if self.study else ""
        return (f"{prefix}{self.engine}-{self.profile}-u{self.u_star:.4g}-b{self.bed_seed}-"
                f"{self.hash}")

    @property
    def point_key(self) -> str:
        """Equal for the replicas of one point: the engine and the scene but its
        bed.seed, within one study."""
        data = self.scene.identity_dict()
        data["bed"] = {k: v for k, v in data["bed"].items() if k != "seed"}
        text = json.dumps([self.study, self.engine, data], sort_keys=True,
                          separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    @property
    def pair_key(self) -> str:
        """Equal for runs whose physics and bed agree (a cross-code pair),
        within one study."""
        digest = physics_digest(self.scene)
        return f"{self.study}-{digest}" if self.study else digest

    def params(self) -> dict:
        return {"engine": self.engine, "profile": self.profile, "u_star": self.u_star,
                "hash": self.hash, "pair_key": self.pair_key, "point_key": self.point_key,
                "bed_seed": self.bed_seed, "study": self.study, "role": self.role,
                "scene": self.scene.to_dict()}


def run_hash(scene: Scene, engine: str, length: int = 12) -> str:
    return hashlib.sha256((scene.canonical_json() + "\n" + engine).encode()).hexdigest()[:length]


def physics_digest(scene: Scene, length: int = 12) -> str:
    data = scene.identity_dict()
    part = {k: data[k] for k in PHYSICS_TABLES}
    text = json.dumps(part, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:length]


# -- the sweep file ------------------------------------------------------------
def flatten_overrides(table: Any, key: str, prefix: str = "") -> dict:
    """{"grains": {"mass_model": "sphere"}} and {"grains.mass_model": ...} alike."""
    if not isinstance(table, dict):
        raise SweepError(f"{key} must be a table of scene overrides, got {table!r}")
    flat = {}
    for k, v in table.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            flat.update(flatten_overrides(v, key, name + "."))
        else:
            flat[name] = v
    return flat


def shipped_sweeps() -> list[str]:
    return sorted(p.name[:-5] for p in resources.files("pycoupling.sweeps").iterdir()
                  if p.name.endswith(".toml"))


def load_sweep(source: str | Path) -> SweepSpec:
    """A sweep from a TOML path or a shipped sweep name (see the module notes)."""
    path = Path(source)
    if path.suffix == ".toml" and path.exists():
        try:
            text, base = path.read_text(), path.resolve().parent
        except (OSError, UnicodeDecodeError) as exc:
            raise SweepError(f"sweep file {str(source)!r} cannot be read: "
                             f"{exc.strerror or exc}") from exc
    elif str(source) in shipped_sweeps():
        text = resources.files("pycoupling.sweeps").joinpath(f"{source}.toml").read_text()
        base = Path.cwd()
    else:
        raise SweepError(f"sweep {str(source)!r} is neither a TOML file nor a shipped sweep "
                         f"({', '.join(shipped_sweeps())})")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"sweep {source}: {exc}") from exc
    known = {"name", "engines", "set", "profile", "engine", "study", "replicas", "continuation"}
    unknown = set(data) - known
    if unknown:
        raise SweepError(f"unknown sweep keys {sorted(unknown)}: allowed are {sorted(known)}")
    engines = data.get("engines", list(ENGINES))
    if not isinstance(engines, list) or not engines or any(e not in ENGINES for e in engines):
        raise SweepError(f"engines = {engines!r}: a non-empty list of {', '.join(ENGINES)}")
    profiles = []
    for label, table in (data.get("profile") or {}).items():
        if not isinstance(table, dict) or "scene" not in table or "u_star" not in table:
            raise SweepError(f"profile.{label} needs scene = ... and u_star = [...]")
        extra = set(table) - {"scene", "u_star", "set"}
        if extra:
            raise SweepError(f"profile.{label}: unknown keys {sorted(extra)} "
                             "(allowed: scene, u_star, set)")
        u = table["u_star"]
        if (not isinstance(u, list) or not u
                or any(not isinstance(v, (int, float)) or isinstance(v, bool) or v < 0
                       for v in u)):
            raise SweepError(f"profile.{label}.u_star = {u!r}: a non-empty list of numbers >= 0")
        if len(set(u)) != len(u):
            raise SweepError(f"profile.{label}.u_star = {u!r} repeats a value")
        scene = str(table["scene"])
        if scene.endswith(".toml") and not Path(scene).is_absolute():
            scene = str(base / scene)
        profiles.append(ProfileSpec(label, scene, tuple(float(v) for v in u),
                                    flatten_overrides(table.get("set", {}), f"profile.{label}.set")))
    if not profiles:
        raise SweepError("a sweep needs at least one [profile.NAME] table")
    per_engine = {}
    for eng, table in (data.get("engine") or {}).items():
        if eng not in ENGINES:
            raise SweepError(f"engine.{eng}: not an engine ({', '.join(ENGINES)})")
        per_engine[eng] = flatten_overrides(table, f"engine.{eng}")
    studies = data.get("study") or {}
    if not isinstance(studies, dict):
        raise SweepError(f"study must be tables [study.NAME], got {studies!r}")
    study_runs = _study_runs(studies, {p.label for p in profiles})
    name = data.get("name", path.stem)
    return SweepSpec(str(name), tuple(engines), tuple(profiles),
                     flatten_overrides(data.get("set", {}), "set"), per_engine, text, base,
                     study_runs, studies, replica_seeds(data.get("replicas", 1), "replicas"),
                     _continuation(data.get("continuation")))


def replica_seeds(value: Any, key: str) -> int | tuple[int, ...]:
    """A count of replicas (an integer >= 1) or their bed seeds (distinct
    integers >= 0), checked."""
    if isinstance(value, int) and not isinstance(value, bool):
        if value < 1:
            raise SweepError(f"{key} = {value!r}: a count >= 1 or a list of bed seeds")
        return value
    if (isinstance(value, list) and value and all(isinstance(v, int) and not isinstance(v, bool)
                                                  and v >= 0 for v in value)):
        if len(set(value)) != len(value):
            raise SweepError(f"{key} = {value!r} repeats a bed seed")
        return tuple(value)
    raise SweepError(f"{key} = {value!r}: a count >= 1 or a non-empty list of bed seeds "
                     "(integers >= 0)")


def _continuation(table: Any) -> Continuation | None:
    if table is None:
        return None
    if not isinstance(table, dict) or set(table) - {"max_duration", "max_rounds", "min_samples"}:
        raise SweepError(f"continuation = {table!r}: a table of max_duration (t0), "
                         "max_rounds and min_samples")
    cap = table.get("max_duration")
    if not isinstance(cap, (int, float)) or isinstance(cap, bool) or not cap > 0:
        raise SweepError(f"continuation.max_duration = {cap!r}: a number > 0 (t0)")
    rounds = table.get("max_rounds", 3)
    if not isinstance(rounds, int) or isinstance(rounds, bool) or not 0 <= rounds <= 100:
        raise SweepError(f"continuation.max_rounds = {rounds!r}: an integer in [0, 100]")
    least = table.get("min_samples", N_EFF_MIN)
    if not isinstance(least, (int, float)) or isinstance(least, bool) or \
            not MIN_SAMPLES_FLOOR <= least <= 1000:
        raise SweepError(f"continuation.min_samples = {least!r}: a number in "
                         f"[{MIN_SAMPLES_FLOOR:g}, 1000] (independent samples in a plateau)")
    return Continuation(float(cap), rounds, float(least))


def _study_runs(studies: dict, labels: set[str]) -> tuple[StudyRunSpec, ...]:
    """The runs lists of the [study.NAME] tables (see the module notes)."""
    out = []
    for name, table in studies.items():
        if not isinstance(table, dict):
            raise SweepError(f"study.{name} must be a table")
        common = flatten_overrides(table.get("set", {}), f"study.{name}.set")
        entries = table.get("runs", [])
        if not isinstance(entries, list):
            raise SweepError(f"study.{name}.runs must be a list of tables")
        for k, entry in enumerate(entries):
            key = f"study.{name}.runs[{k}]"
            if not isinstance(entry, dict) or set(entry) - {"profile", "u_star", "set"}:
                raise SweepError(f"{key} = {entry!r}: a table of profile, u_star and set")
            if entry.get("profile") not in labels:
                raise SweepError(f"{key}.profile = {entry.get('profile')!r}: one of "
                                 f"{', '.join(sorted(labels))}")
            u = entry.get("u_star")
            if not isinstance(u, (int, float)) or isinstance(u, bool) or u < 0:
                raise SweepError(f"{key}.u_star = {u!r}: a number >= 0")
            own = flatten_overrides(entry.get("set", {}), key + ".set")
            out.append(StudyRunSpec(name, entry["profile"], float(u), {**common, **own}))
    return tuple(out)
