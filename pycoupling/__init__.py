"""pycoupling: sediment transport by a fluid with an event-driven hard-disk
engine and the LIGGGHTS soft-sphere engine, from the same scenes.

From Python: load_scene, run, continue_run, read_run (-> Run), run_sweep
(-> Sweep), write_report, shipped_scenes, shipped_sweeps (pycoupling.api);
from the shell: the command ``pycoupling`` (pycoupling.cli)."""
import hashlib
import os
import sys
from pathlib import Path

__version__ = "0.1.0"


def _numba_cache_dir() -> str:
    """A numba cache folder per version of this package's source.

    numba's on-disk cache checks only the source file of the function it
    compiled, not the functions it calls (often inlined from other modules):
    after an edit of pycoupling/edmd/kernels.py, the cached code of core.py
    would still run the old kernels.  Keying the folder by a hash of all the
    package's modules that use numba makes a stale cache impossible.  This is the one
    import-time side effect of the package, and it must precede any jit.
    """
    texts = [p.read_bytes() for p in sorted(Path(__file__).parent.rglob("*.py"))]
    digest = hashlib.sha256(b"".join(t for t in texts if b"numba" in t)).hexdigest()[:16]
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return str(base / "pycoupling-numba" / digest)


if "NUMBA_CACHE_DIR" not in os.environ:
    os.environ["NUMBA_CACHE_DIR"] = _numba_cache_dir()
    if "numba" in sys.modules:  # imported before us: its config has been read already
        sys.modules["numba"].config.CACHE_DIR = os.environ["NUMBA_CACHE_DIR"]


# The public interface (pycoupling.api, and the two error bases), imported when
# first used: ``import pycoupling`` stays cheap (no numpy, numba or engines).
_LAZY = {**dict.fromkeys(["load_scene", "run", "continue_run", "read_run", "Run", "run_sweep",
                          "Sweep", "write_report", "publish_report", "shipped_scenes",
                          "shipped_sweeps"], "api"),
         "InputError": "errors", "EngineError": "errors"}
__all__ = ["__version__", *_LAZY]


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from importlib import import_module
    value = getattr(import_module(f".{_LAZY[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
