"""The one error type of a failed engine run, and its kinds."""
from __future__ import annotations


class EngineError(RuntimeError):
    """An engine run failed.  The message says why, names the run folder and
    quotes the first error line of the engine's output where there is one."""

    def __init__(self, reason: str, run_dir=None, first_error_line: str | None = None):
        self.reason = reason
        self.run_dir = None if run_dir is None else str(run_dir)
        self.first_error_line = first_error_line
        text = reason
        if first_error_line:
            text += f": {first_error_line.strip()!r}"
        if run_dir is not None:
            text += f" (run folder {run_dir})"
        super().__init__(text)


class InelasticCollapseError(EngineError):
    """Infinitely many collisions in a finite time; the TC model is the remedy."""


class OverlapError(EngineError):
    """Two hard grains were found overlapping: a numerical failure."""
