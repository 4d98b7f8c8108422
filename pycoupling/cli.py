"""Command line: pycoupling run | bed | scenes | sweep | report | collide | heap | bench (also
``python -m pycoupling``), a layer over the Python interface, pycoupling.api.

Exit status: 0 when everything asked for finished; 1 when a run failed (for a
sweep: a run whose failure is not a measured outcome of its study); 2 for bad
input, a bad value or a bad path, found before anything runs and named in one
line on stderr.
"""
from __future__ import annotations

import argparse
import math
import os
import shlex
import sys
from pathlib import Path

from . import __version__
from .errors import EngineError, InputError, PathError


def _run(args: argparse.Namespace) -> int:
    from .api import continue_run, load_scene, run

    overrides = list(args.set or [])
    if args.np is not None:
        overrides.append(f"liggghts.ranks={args.np}")
    scene = load_scene(args.scene, overrides)
    progress = sys.stderr.isatty() and not args.quiet
    if args.continue_run is not None:
        given = [opt for opt, value in (("--out", args.out), ("--bed", args.bed)) if value]
        if given:
            raise InputError(f"--continue {args.continue_run} extends that run folder itself: "
                             f"{' and '.join(given)} cannot be given with it")
        done = continue_run(scene, args.engine, args.continue_run, progress=progress)
    else:
        done = run(scene, args.engine, args.out, bed=args.bed, progress=progress)
    summary, out = done.summary, done.folder
    line = f"{args.engine} {scene.name}: {summary['status']} in {summary['wall_time_s']:.1f} s"
    if args.continue_run is not None:
        line += f", continued to t = {summary['sim_time']:.6g} t0"
    if "mean_flux" in summary:  # summary.json: null for NaN, "inf" for infinity
        line += (f", mean flux {_number(summary['mean_flux']):.4g} "
                 f"+- {_number(summary['mean_flux_err']):.2g}")
    print(line + f" -> {out}")
    return 0


def _number(value) -> float:
    return math.nan if value is None else float(value)


def _bed(args: argparse.Namespace) -> int:
    from .bed import write_bed
    from .results import final_bed

    out = Path(args.out)
    if not out.parent.is_dir():
        raise PathError(f"--out {out}: no folder {out.parent}")
    bed, t = final_bed(Path(args.run_folder))
    write_bed(bed, out)
    print(f"{bed.n} grains of {args.run_folder} at t = {t:.6g} t0 -> {out}")
    return 0


def _scenes(args: argparse.Namespace) -> int:
    from .api import shipped_scenes

    for name in shipped_scenes():
        print(name)
    return 0


def _sweep(args: argparse.Namespace) -> int:
    """Run the sweep, then write its report from plan.json and the run folders."""
    from .api import run_sweep

    progress = sys.stderr.isatty() or bool(os.environ.get("PYCOUPLING_PROGRESS"))
    done = run_sweep(args.sweep_file, args.out, scheduler=args.scheduler, workers=args.workers,
                     retry_failed=args.retry_failed, progress=progress)
    print(f"sweep {done.name}: {len(done.runs)} runs, {len(done.skipped)} already done, "
          f"{len(done.ran)} run now, {len(done.continued)} continued, {len(done.failed)} "
          f"failed -> {done.report}"
          + (f" ({len(done.outcomes)} runs of the accuracy and stability studies failed as "
             "measured outcomes)" if done.outcomes else ""))
    for name in done.failed:
        print(f"  failed: {name}")
    return 1 if done.failed else 0


def _floats(option: str, text: str) -> list[float]:
    from .impacts import ImpactInputError
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ImpactInputError(f"{option} {text!r}: expected numbers separated by commas, "
                               "e.g. 0.1,1,10") from None


def _collide(args: argparse.Namespace) -> int:
    import pandas as pd

    from .impacts import DEFAULT_SPEEDS, DEFAULT_TAN_PSI, ImpactInputError, collide, impact_series
    from .scene import load_scene

    command = shlex.join(["pycoupling", *args.argv])
    speeds = _floats("--speeds", args.speeds) if args.speeds else DEFAULT_SPEEDS
    tan_psi = _floats("--tan-psi", args.tan_psi) if args.tan_psi else DEFAULT_TAN_PSI
    impacts = impact_series(speeds, tan_psi)
    try:
        compare = pd.read_csv(args.compare) if args.compare else None
    except (OSError, ValueError) as exc:
        raise ImpactInputError(f"--compare {args.compare}: {exc}") from None
    scene = load_scene(args.scene, list(args.set or []))
    summary = collide(scene, args.engine, args.out, impacts, compare, args.fit, command)
    print(f"collide {args.engine} {scene.name}: {summary['n_impacts']} impacts in "
          f"{summary['wall_time_s']:.1f} s, {summary['contacts_not_ended']} contacts not ended "
          f"-> {args.out}")
    return 0


def _heap(args: argparse.Namespace) -> int:
    from .heap import DEFAULT_SEEDS, DEFAULT_T_CONTACTS, heap_study

    try:
        seeds = [int(v) for v in args.seeds.split(",")] if args.seeds else list(DEFAULT_SEEDS)
    except ValueError:
        raise InputError(f"--seeds {args.seeds!r}: expected whole numbers separated by "
                         "commas, e.g. 1,2,3") from None
    try:
        t_contacts = ([float(v) for v in args.t_contact.split(",")] if args.t_contact
                      else list(DEFAULT_T_CONTACTS))
    except ValueError:
        raise InputError(f"--t-contact {args.t_contact!r}: expected numbers separated by "
                         "commas, e.g. 0.01,0.005,0.0025") from None
    variants: dict[str, list[str]] = {}
    for text in args.edmd or []:
        name, sep, sets = text.partition(":")
        if not sep or not name or not sets or not name.replace("-", "").replace("_", "").isalnum():
            raise InputError(f"--edmd {text!r}: expected NAME:KEY=VALUE[,KEY=VALUE...], e.g. "
                             "frictional:edmd.contacts=frictional")
        variants[name] = sets.split(",")
    result = heap_study(args.out, args.scene, seeds, t_contacts, list(args.set or []),
                        check=not args.no_check, matched=not args.no_matched, variants=variants,
                        progress=sys.stderr.isatty())
    m = result["replica_means"]
    print(f"heap: edmd {m['edmd'][0]:.2f} +- {m['edmd'][1]:.2f} deg, LIGGGHTS hard limit "
          f"{m['hard_limit'][0]:.2f} +- {m['hard_limit'][1]:.2f} deg over {len(seeds)} beds "
          f"-> {Path(args.out) / 'heap.md'}")
    return 0


def _report(args: argparse.Namespace) -> int:
    from .api import publish_report, write_report

    if args.publish is not None and not Path(args.publish).is_dir():
        raise PathError(f"--publish {args.publish}: no such folder")
    print(write_report(Path(args.sweep_folder)))
    if args.publish is not None:
        print(publish_report(Path(args.sweep_folder), Path(args.publish)))
    return 0


def _bench(args: argparse.Namespace) -> int:
    from .bench import main as bench_main
    from .results import make_folder

    make_folder(Path(args.out).parent, "folder of --out")  # before minutes of measuring
    return bench_main((["--quick"] if args.quick else []) + ["--out", args.out]
                      + (["--no-liggghts"] if args.no_liggghts else []))


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pycoupling", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"pycoupling {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run one scene on one engine")
    run.add_argument("scene", help="a scene TOML file or a shipped scene name")
    run.add_argument("--engine", choices=("edmd", "liggghts"), default="edmd")
    run.add_argument("--out", help="run folder (default runs/NAME-ENGINE-HASH)")
    run.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="override a scene value by its dotted key, e.g. fluid.u_star=0.3")
    run.add_argument("--np", type=int, help="LIGGGHTS MPI ranks (liggghts.ranks)")
    run.add_argument("--bed", help="start from this bed CSV instead of building one")
    run.add_argument("--continue", dest="continue_run", metavar="DIR",
                     help="extend the finished run in DIR by run.duration more t0 from its "
                     "saved state (the same scene but for run.duration and "
                     "run.wall_time_limit, the same engine)")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=_run)
    bed = sub.add_parser("bed", help="write a finished run's grains at its last snapshot as a "
                         "bed file (for --bed)")
    bed.add_argument("run_folder", help="a finished run folder with snapshots")
    bed.add_argument("--out", required=True, help="the bed CSV to write")
    bed.set_defaults(func=_bed)
    scenes = sub.add_parser("scenes", help="list the shipped scenes")
    scenes.set_defaults(func=_scenes)
    sweep = sub.add_parser("sweep", help="run a sweep file and write its report")
    sweep.add_argument("sweep_file", help="a sweep TOML file or a shipped sweep name")
    sweep.add_argument("--out", help="sweep output folder (default sweeps/NAME)")
    sweep.add_argument("--scheduler", help="address of an existing dask scheduler (its "
                       "workers declare their cores: --resources cores=N)")
    sweep.add_argument("--workers", type=int,
                       help="cores of the local dask cluster (default: all of this machine's)")
    sweep.add_argument("--retry-failed", action="store_true",
                       help="redo failed runs too (default: keep them, listed in the report)")
    sweep.set_defaults(func=_sweep)
    collide = sub.add_parser("collide", help="binary impacts of two mean grains (no fluid, no "
                             "gravity): e_n and beta against angle and speed")
    collide.add_argument("scene", help="a scene TOML file or a shipped scene name")
    collide.add_argument("--engine", choices=("edmd", "liggghts"), required=True)
    collide.add_argument("--out", required=True, help="output folder")
    collide.add_argument("--set", action="append", metavar="KEY=VALUE",
                         help="override a scene value by its dotted key")
    collide.add_argument("--speeds", help="impact speeds |g| in sqrt(g d), comma-separated "
                         "(default 0.1,1,10)")
    collide.add_argument("--tan-psi", help="tan psi = |g_t|/|g_n| values, comma-separated "
                         "(psi in [0, 90) degrees; default 0 to 20)")
    collide.add_argument("--fit", choices=("walton", "liggghts", "both"),
                         help="with --engine liggghts: fit Walton's rule to the impacts "
                         "(walton), LIGGGHTS' settings to Walton's rule (liggghts), or both; "
                         "writes DIR/match.toml")
    collide.add_argument("--compare", help="another collide run's collisions.csv to draw too")
    collide.set_defaults(func=_collide)
    report = sub.add_parser("report", help="write a sweep folder's report again from its "
                            "plan.json and run folders")
    report.add_argument("sweep_folder", help="the --out folder of a sweep")
    report.add_argument("--publish", metavar="DOCS",
                        help="also copy the report to DOCS/results/NAME.md and its figures to "
                        "DOCS/figures/NAME/ (the project's docs: DOCS = docs)")
    report.set_defaults(func=_report)
    heap = sub.add_parser("heap", help="the angle of repose of a heap scene on both engines, "
                          "on replica beds, with LIGGGHTS' hard limit")
    heap.add_argument("scene", nargs="?", default="heap",
                      help="a heap scene (default: the shipped 'heap')")
    heap.add_argument("--out", required=True, help="output folder (runs and heap.md)")
    heap.add_argument("--seeds", help="bed seeds, comma-separated (default 1,2,3)")
    heap.add_argument("--t-contact", help="LIGGGHTS contact durations in t0, comma-separated "
                      "(default 0.01,0.005,0.0025)")
    heap.add_argument("--set", action="append", metavar="KEY=VALUE",
                      help="override a scene value of every run by its dotted key")
    heap.add_argument("--no-check", action="store_true",
                      help="no time-step check (the longest t_contact at half the step)")
    heap.add_argument("--no-matched", action="store_true",
                      help="no edmd run with edmd.match = 'liggghts'")
    heap.add_argument("--edmd", action="append", metavar="NAME:KEY=VALUE[,KEY=VALUE]",
                      help="an edmd variant on the same beds, in OUT/seed-S/edmd-NAME, e.g. "
                      "frictional:edmd.contacts=frictional")
    heap.set_defaults(func=_heap)
    bench = sub.add_parser("bench", help="speed figures (what make bench runs)")
    bench.add_argument("--quick", action="store_true", help="smaller runs (about a minute)")
    bench.add_argument("--out", default="bench/bench.json", help="JSON file of the figures")
    bench.add_argument("--no-liggghts", action="store_true", help="the event-driven engine only")
    bench.set_defaults(func=_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser().parse_args(argv)
    args.argv = argv  # the command as given, recorded by collide
    try:
        return args.func(args)
    except InputError as exc:
        print(f"pycoupling: {exc.label}: {_one_line(exc)}", file=sys.stderr)
        return 2
    except EngineError as exc:
        print(f"pycoupling: run failed: {_one_line(exc)}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
