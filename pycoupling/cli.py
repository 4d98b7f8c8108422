"""Command line: pycoupling run | scenes | sweep | collide | bench."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import EngineError
from .scene import SceneError, load_scene, shipped_scenes


def _run(args: argparse.Namespace) -> int:
    from .runner import run_scene
    overrides = list(args.set or [])
    if args.np is not None:
        overrides.append(f"liggghts.ranks={args.np}")
    scene = load_scene(args.scene, overrides)
    out = Path(args.out) if args.out else Path("runs") / f"{scene.name}-{args.engine}-{scene.digest()}"
    summary = run_scene(scene, args.engine, out, progress=sys.stderr.isatty() and not args.quiet,
                        bed_file=args.bed)
    line = f"{args.engine} {scene.name}: {summary['status']} in {summary['wall_time_s']:.1f} s"
    if "mean_flux" in summary:
        line += f", mean flux {summary['mean_flux']:.4g} +- {summary['mean_flux_err']:.2g}"
    print(line + f" -> {out}")
    return 0


def _scenes(args: argparse.Namespace) -> int:
    for name in shipped_scenes():
        print(name)
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from .sweep import main as sweep_main
    return sweep_main(args)


def _floats(option: str, text: str) -> list[float]:
    from .impacts import ImpactInputError
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ImpactInputError(f"{option} {text!r}: expected numbers separated by commas, "
                               "e.g. 0.1,1,10") from None


def _collide(args: argparse.Namespace) -> int:
    import shlex

    import pandas as pd

    from .impacts import (DEFAULT_SPEEDS, DEFAULT_TAN_PSI, ImpactInputError, collide,
                          impact_series)
    command = shlex.join(["pycoupling"] + args.argv)
    try:
        speeds = _floats("--speeds", args.speeds) if args.speeds else DEFAULT_SPEEDS
        tan_psi = _floats("--tan-psi", args.tan_psi) if args.tan_psi else DEFAULT_TAN_PSI
        impacts = impact_series(speeds, tan_psi)
        try:
            compare = pd.read_csv(args.compare) if args.compare else None
        except (OSError, ValueError) as exc:
            raise ImpactInputError(f"--compare {args.compare}: {exc}") from None
        scene = load_scene(args.scene, list(args.set or []))
        summary = collide(scene, args.engine, args.out, impacts, compare, args.fit, command)
    except ImpactInputError as exc:
        print(f"pycoupling collide: bad input: {exc}", file=sys.stderr)
        return 2
    print(f"collide {args.engine} {scene.name}: {summary['n_impacts']} impacts in "
          f"{summary['wall_time_s']:.1f} s, {summary['contacts_not_ended']} contacts not ended "
          f"-> {args.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="pycoupling", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run one scene on one engine")
    run.add_argument("scene", help="a scene TOML file or a shipped scene name")
    run.add_argument("--engine", choices=("edmd", "liggghts"), default="edmd")
    run.add_argument("--out", help="run folder (default runs/NAME-ENGINE-HASH)")
    run.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="override a scene value by its dotted key, e.g. fluid.u_star=0.3")
    run.add_argument("--np", type=int, help="LIGGGHTS MPI ranks (liggghts.ranks)")
    run.add_argument("--bed", help="start from this bed CSV instead of building one")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=_run)
    scenes = sub.add_parser("scenes", help="list the shipped scenes")
    scenes.set_defaults(func=_scenes)
    sweep = sub.add_parser("sweep", help="run a sweep file and write its report")
    sweep.add_argument("sweep_file", help="a sweep TOML file or a shipped sweep name")
    sweep.add_argument("--out", help="sweep output folder")
    sweep.add_argument("--scheduler", help="address of an existing dask scheduler")
    sweep.add_argument("--workers", type=int, help="local dask workers (default: cores)")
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
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    try:
        return args.func(args)
    except SceneError as exc:
        print(f"pycoupling: bad scene: {exc}", file=sys.stderr)
        return 2
    except EngineError as exc:
        print(f"pycoupling: run failed: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
