"""The direction of imports, read from the source with ast (imports inside
functions included): every module imports only from its own layer or the
layers below it, there are no cycles, and no module imports a private
(underscore) name from another.

Layers, from the bottom:

  analysis     a pure library on arrays, DataFrames and paths: it imports
               nothing from pycoupling.  Below the report, pycoupling uses
               only its estimators (PURE_ESTIMATORS: the error bars of a
               run's mean flux and of a gas's equation of state, a run's
               saturation and bed exhaustion, which the run folder records
               and the sweep's continuations follow); the charts and the
               study tables serve the report.
  base         the package (its version), errors, scenes
  physics      fluid, bed, snapshots, provenance, the matched collision
               parameters (matching, matches)
  engines      pycoupling.edmd, pycoupling.liggghts: neither imports the other
  run folder   pycoupling.results: summary, time series, state
  runner       one scene on one engine
  sweep        the sweep file, the studies, plan.json, the dask execution
  report       pycoupling.report: from plan.json and the run folders
  tools        the Python interface (api), the command line over it, python -m
               pycoupling, the benchmarks, the binary impacts of `pycoupling
               collide` (impacts), the heap study of `pycoupling heap` (heap)

The one reference up: the package's __init__ exports the names of
pycoupling.api (and of errors) by name, imported when first used, which the
ast reading does not see; test_the_package_exports_only_the_interface keeps
it to those two modules.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("pycoupling", "analysis")
LAYERS = [
    ("analysis", ("analysis",)),
    ("base", ("pycoupling", "pycoupling.errors", "pycoupling.scene")),
    ("physics", ("pycoupling.fluid", "pycoupling.fluid_column", "pycoupling.bed",
                 "pycoupling.snapshots", "pycoupling.provenance", "pycoupling.matching",
                 "pycoupling.matches")),
    ("engines", ("pycoupling.edmd", "pycoupling.liggghts")),
    ("run folder", ("pycoupling.results",)),
    ("runner", ("pycoupling.runner",)),
    ("sweep", ("pycoupling.sweepfile", "pycoupling.studies", "pycoupling.crosscode",
               "pycoupling.sweepplan", "pycoupling.sweep")),
    ("report", ("pycoupling.report",)),
    ("tools", ("pycoupling.api", "pycoupling.cli", "pycoupling.__main__", "pycoupling.bench",
               "pycoupling.liggghts.bench", "pycoupling.impacts", "pycoupling.bench3d",
               "pycoupling.heap")),
]
PURE_ESTIMATORS = ("analysis.stats", "analysis.saturation", "analysis.exhaustion")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


MODULES = modules()
MODULE_LEAVES = {m.rpartition(".")[2] for m in MODULES}  # names of `from . import core`


def resolve(name: str) -> str | None:
    """The project module that `name` (a module or a name inside one) is, or None."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def imports(module: str) -> list[tuple[str, list[str], int]]:
    """(imported project module, names taken from it, line) of every import."""
    path = MODULES[module]
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                target = resolve(alias.name)
                if target:
                    found.append((target, [], node.lineno))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                full = ".".join(base + ([node.module] if node.module else []))
            else:
                full = node.module or ""
            for alias in node.names:
                sub = resolve(f"{full}.{alias.name}")
                if sub and sub != resolve(full):  # `from . import core`: a module
                    found.append((sub, [], node.lineno))
                elif resolve(full):
                    found.append((resolve(full), [alias.name], node.lineno))
    return found


def layer_of(module: str) -> int:
    """Index in LAYERS of the longest prefix that names the module."""
    best, rank = -1, None
    for k, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, rank = len(prefix), k
    assert rank is not None, f"{module} is in no layer: add it to LAYERS"
    return rank


def test_every_module_has_a_layer():
    for module in MODULES:
        layer_of(module)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_point_down(module):
    here = layer_of(module)
    for target, _, line in imports(module):
        there = layer_of(target)
        assert there <= here, (f"{module}:{line} imports {target}, of the layer "
                               f"{LAYERS[there][0]!r} above its own {LAYERS[here][0]!r}")
        if module.startswith("analysis"):
            assert target.startswith("analysis"), f"{module}:{line} imports {target}"
        if (target.startswith("analysis") and not module.startswith("analysis")
                and here < layer_of("pycoupling.report")):
            assert target in PURE_ESTIMATORS, (
                f"{module}:{line} imports {target}: below the report only "
                f"{', '.join(PURE_ESTIMATORS)} may be used")
        for engine, other in (("pycoupling.edmd", "pycoupling.liggghts"),
                              ("pycoupling.liggghts", "pycoupling.edmd")):
            if module.startswith(engine) and layer_of(module) == layer_of(engine):
                assert not target.startswith(other), f"{module}:{line} imports {target}"


def test_no_import_cycles():
    graph = {m: {t for t, _, _ in imports(m) if t != m} for m in MODULES}
    # a package's __init__ that re-exports a submodule is the same node as it
    state: dict[str, int] = {}

    def visit(m, path):
        state[m] = 1
        for t in graph[m]:
            if m.startswith(t + "."):  # a submodule importing its package's __init__
                continue
            if t.startswith(m + "."):  # a package's __init__ importing its submodule
                continue
            if state.get(t) == 1:
                raise AssertionError("import cycle: " + " -> ".join(path + [m, t]))
            if state.get(t) is None:
                visit(t, path + [m])
        state[m] = 2

    for m in graph:
        if m not in state:
            visit(m, [])


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_private_names_from_other_modules(module):
    for target, names, line in imports(module):
        private = [n for n in names if n.startswith("_") and not n.startswith("__")]
        assert target == module or not private, f"{module}:{line} imports {private} from {target}"
    # nor through a module alias: `from . import core as c` then `c._name`
    aliases = set()
    tree = ast.parse(MODULES[module].read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            aliases |= {a.asname or a.name.split(".")[0] for a in node.names if resolve(a.name)}
        elif isinstance(node, ast.ImportFrom):
            aliases |= {a.asname or a.name for a in node.names if a.name in MODULE_LEAVES}
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                and node.value.id in aliases and node.attr.startswith("_")
                and not node.attr.startswith("__")):
            raise AssertionError(f"{module}:{node.lineno} uses {node.value.id}.{node.attr}")


def test_the_checks_catch_a_violation(tmp_path, monkeypatch):
    """The import parser sees relative and lazy imports (a broken rule would fail)."""
    found = {t for t, _, _ in imports("pycoupling.report.study_report")}
    assert {"pycoupling.results", "pycoupling.sweepplan", "analysis.stability"} <= found
    lazy = {t for t, _, _ in imports("pycoupling.runner")}
    assert "pycoupling.edmd.engine" in lazy and "pycoupling.liggghts.engine" in lazy
    assert layer_of("pycoupling.report.runs") > layer_of("pycoupling.sweep") > \
        layer_of("pycoupling.runner") > layer_of("pycoupling.liggghts.engine")
    names = dict((t, n) for t, n, _ in imports("pycoupling.report.sweep_report") if n)
    assert "write_atomic" in names["pycoupling.results"]


def test_the_package_exports_only_the_interface():
    """pycoupling.__init__ (base) names the public functions of pycoupling.api
    (tools) and the error bases lazily: nothing else, and each name is there."""
    import pycoupling

    assert set(pycoupling._LAZY.values()) == {"api", "errors"}
    assert layer_of("pycoupling.api") == layer_of("pycoupling.cli")
    for name, module in pycoupling._LAZY.items():
        assert getattr(pycoupling, name).__module__ == f"pycoupling.{module}"
