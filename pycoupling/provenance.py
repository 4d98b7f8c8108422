"""Where a result came from: the versions of this package, of its Python
dependencies and of Python, and the git commit of the source tree when the
package runs from a git checkout.  Every summary.json carries this under
``provenance`` (pycoupling.runner adds the engine's version: LIGGGHTS' as its
screen output printed it).

The git commit is that of the checkout holding this package's own source
files, and only when the checkout's top folder is the folder above the
package (an installed copy in a virtual environment that happens to lie
inside some repository has no commit); ``git_dirty`` says whether tracked
files differed from that commit.
"""
from __future__ import annotations

import functools
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path

from . import __version__

#: distributions whose versions are recorded (those that compute or write results)
DEPENDENCIES = ("numpy", "numba", "scipy", "pandas", "meshio")


@functools.lru_cache(maxsize=1)
def provenance() -> dict:
    """Versions and commit of this process's code, computed once per process:
    the code a process runs is the code it imported, whatever is committed later."""
    versions = {}
    for name in DEPENDENCIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    commit, dirty = git_commit(Path(__file__).resolve().parent)
    return {"pycoupling": __version__, "git_commit": commit, "git_dirty": dirty,
            "python": platform.python_version(), "python_implementation":
            sys.implementation.name, "platform": platform.platform(), **versions}


def git_commit(package_dir: Path) -> tuple[str | None, bool | None]:
    """(commit, dirty) of the checkout whose top folder holds package_dir, or
    (None, None) when there is none (an installed copy, no git)."""
    def git(*args: str) -> str | None:
        try:
            proc = subprocess.run(["git", "-C", str(package_dir), *args], capture_output=True,
                                  text=True, timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            return None
        return proc.stdout.strip() if proc.returncode == 0 else None

    top = git("rev-parse", "--show-toplevel")
    if top is None or Path(top).resolve() != package_dir.parent:
        return None, None
    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no")
    return commit, (None if status is None else bool(status))
