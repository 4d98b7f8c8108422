"""The error types of the package: bad input, and failed engine runs by kind.

Bad input (``InputError`` and its subclasses: ``PathError``,
``pycoupling.scene.SceneError``, ``pycoupling.sweepfile.SweepError``, and
``MissingEngineError`` for an engine's part this machine lacks) is found
before anything runs; the command line answers it with exit status 2 and one
line.

A failed engine run raises an ``EngineError`` subclass where the failure is
detected.  The runner records the class name in summary.json (``error_type``),
and the stability map (analysis.stability) classifies runs by that name, never
by the message text:

    RefusedError            the run cannot work and is refused before it starts
                            (LIGGGHTS' time-step check, a box too small for the
                            cell list or the ranks)
    InelasticCollapseError  infinitely many collisions in a finite time
      StallError            the clock stalls: a grain collides again and again
                            within edmd.collapse_interval
    OverlapError            hard grains overlap: a numerical failure
    LostGrainsError         grains left the box (LIGGGHTS 'Lost atoms', fewer
                            atoms in a thermo row, grains fallen through the
                            event-driven bottom)
    BlowUpError             the kinetic energy exceeds the watchdog's limit
    WallClockError          run.wall_time_limit reached

Any other failure of an engine (a crash, an ERROR line that none of the above
covers) is a plain EngineError.
"""
from __future__ import annotations


class InputError(ValueError):
    """A bad value or path given by the user; the message names it.  ``label``
    opens the command line's one-line answer."""
    label = "bad input"


class StateError(InputError):
    """A saved engine state (to continue a run from) that is missing, corrupted
    or another scene's; the message names the file and what is wrong."""
    label = "bad state"


class PathError(InputError):
    """A path that cannot be used: missing, a file where a folder is needed, not
    writable."""
    label = "bad path"


class MissingEngineError(InputError):
    """What an engine needs and this machine lacks (LIGGGHTS' shared library):
    the message says which file was tried and what to install."""
    label = "missing engine"


class EngineError(RuntimeError):
    """An engine run failed.  The message says why, names the run folder and
    quotes the first error line of the engine's output where there is one.
    Subclasses take the same arguments, so that ``type(exc)(exc.reason, folder)``
    re-raises a failure with the run folder added."""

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


class RefusedError(EngineError):
    """The run cannot work and was refused before it started."""


class InelasticCollapseError(EngineError):
    """Infinitely many collisions in a finite time; the TC model is the remedy."""


class StallError(InelasticCollapseError):
    """The simulated clock stalls: one grain collides again and again within
    edmd.collapse_interval (a collapse that the TC model did not catch)."""


class OverlapError(EngineError):
    """Two hard grains were found overlapping: a numerical failure."""


class LostGrainsError(EngineError):
    """Grains left the box: LIGGGHTS lost atoms, or grains fell through the bottom."""


class BlowUpError(EngineError):
    """The kinetic energy grew beyond the watchdog's limit: a numerical blow-up."""


class WallClockError(EngineError):
    """The run reached its wall-clock limit, run.wall_time_limit."""
