"""Command line: pycoupling run | scenes | sweep | bench."""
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
    args = parser.parse_args(argv)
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
