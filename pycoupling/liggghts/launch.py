"""Launching the LIGGGHTS binary and watching it.

``Command`` is the launch profile: the binary, an optional MPI launcher and
the number of ranks, all from the scene's [liggghts] table (binary,
mpi_launcher, ranks), never guessed.  ``watch_run`` starts it in the run
folder, copies its screen output line by line into screen.txt, and scans every
line.  It stops the run (SIGTERM, then SIGKILL, to the whole process group) and
raises an EngineError naming the run folder and quoting the first error line,
of the kind of the failure (pycoupling.errors): LostGrainsError on 'Lost atoms'
or fewer atoms in a thermo row than were read, BlowUpError on a kinetic energy
per mobile grain above ``ke_limit_j``, WallClockError at the wall-clock limit,
and a plain EngineError on any other ERROR line (an MPI abort, a segfault), a
non-zero exit code or a binary that cannot start.
"""
from __future__ import annotations

import os
import queue
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..errors import BlowUpError, EngineError, LostGrainsError, WallClockError
from ..scene import Scene
from .parse import is_error_line, parse_thermo_row

SCREEN_FILE = "screen.txt"
LOG_FILE = "log.liggghts"


@dataclass(frozen=True)
class Command:
    """binary: command name or path; launcher: e.g. 'mpirun' or
    'mpirun --oversubscribe' (split like a shell), used only when ranks > 1."""
    binary: str = "liggghts"
    launcher: str = "mpirun"
    ranks: int = 1

    @classmethod
    def from_scene(cls, scene: Scene) -> "Command":
        lg = scene.liggghts
        return cls(lg.binary, lg.mpi_launcher, lg.ranks)

    def argv(self, deck: str, log: str = LOG_FILE) -> list[str]:
        binary = shutil.which(self.binary) or self.binary
        # stdbuf makes the binary's stdout line-buffered through the pipe
        line_buffered = [shutil.which("stdbuf"), "-oL"] if shutil.which("stdbuf") else []
        engine = line_buffered + [binary, "-in", deck, "-log", log]
        if self.ranks > 1:
            return shlex.split(self.launcher) + ["-np", str(self.ranks)] + engine
        return engine

    def environment(self) -> dict:
        env = dict(os.environ)
        if self.ranks > 1 and hasattr(os, "geteuid") and os.geteuid() == 0:
            # Open MPI refuses root without these; harmless for other launchers
            env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
            env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        return env


@dataclass(frozen=True)
class LibraryCommand:
    """A run through LIGGGHTS' shared library: this Python running
    pycoupling.liggghts.coupled in the run folder (one rank), line-buffered
    like the binary so that its last lines reach the watchdog."""

    def argv(self, deck: str, log: str = LOG_FILE) -> list[str]:
        line_buffered = [shutil.which("stdbuf"), "-oL"] if shutil.which("stdbuf") else []
        return line_buffered + [sys.executable, "-u", "-m", "pycoupling.liggghts.coupled", "."]

    def environment(self) -> dict:
        env = dict(os.environ)
        # the child imports this very package, installed or not
        package_root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = os.pathsep.join(p for p in (package_root, env.get("PYTHONPATH"))
                                            if p)
        return env


def chunk_filter(thermo_steps: int) -> Callable[[str], bool]:
    """Which screen lines of a library run go into screen.txt: each chunk's
    'run N pre no post no', its repeated thermo header, its thermo rows off
    the thermo interval, its one-line 'Loop time' and the blank lines between
    are left out (hundreds per t0); every line is still scanned."""
    seen = {"header": False}

    def keep(text: str) -> bool:
        if text.startswith("run ") and text.endswith("pre no post no"):
            return False
        if text.startswith("Loop time of") or (text == "" and seen["header"]):
            return False
        if text.startswith("Step "):
            first = not seen["header"]
            seen["header"] = True
            return first
        words = text.split()
        if words and words[0].isdigit() and seen["header"]:
            step = int(words[0])
            if step % thermo_steps or step == seen.get("row"):
                return False
            seen["row"] = step
        return True
    return keep


@dataclass
class Outcome:
    screen: str
    wall_time_s: float
    returncode: int


def _stop(proc: subprocess.Popen, grace: float = 2.0) -> None:
    """Let a dying run exit by itself for `grace` s (so its log is flushed),
    then terminate, then kill its process group."""
    try:
        proc.wait(timeout=grace)
        return
    except subprocess.TimeoutExpired:
        pass
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=3.0)
            return
        except subprocess.TimeoutExpired:
            continue


def watch_run(command: Command, deck: str, run_dir: Path, wall_time_limit: float,
              n_atoms: int | None = None, n_mobile: int = 0, ke_limit_j: float | None = None,
              on_row: Callable[[dict], None] | None = None,
              keep: Callable[[str], bool] | None = None) -> Outcome:
    """Run `deck` (a file name inside run_dir) and watch it; see the module
    docstring.  on_row is called with every thermo row (a dict keyed by the
    thermo header, e.g. Step, Atoms, ke); keep(line) says whether a line
    goes into screen.txt and the outcome's screen (default: all)."""
    run_dir = Path(run_dir)
    argv = command.argv(deck)
    start = time.perf_counter()
    screen_path = run_dir / SCREEN_FILE
    try:
        proc = subprocess.Popen(argv, cwd=run_dir, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                env=command.environment(), start_new_session=True,
                                text=True, bufsize=1, errors="replace")
    except OSError as exc:
        raise EngineError(f"cannot start LIGGGHTS ({shlex.join(argv)}): {exc}", run_dir) from exc
    lines: queue.Queue = queue.Queue()

    def reader() -> None:
        for line in proc.stdout:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=reader, daemon=True).start()
    header: list[str] | None = None
    failure: tuple[type[EngineError], str, str | None] | None = None
    screen = []
    with open(screen_path, "w", buffering=1) as out:
        out.write(f"# {shlex.join(argv)}\n")
        done = False
        while not done:
            elapsed = time.perf_counter() - start
            if elapsed > wall_time_limit:
                failure = (WallClockError, f"wall-clock limit of {wall_time_limit:g} s reached",
                           None)
                break
            try:
                line = lines.get(timeout=min(0.2, max(0.01, wall_time_limit - elapsed)))
            except queue.Empty:
                continue
            if line is None:
                done = True
                break
            text = line.strip()
            if keep is None or keep(text) or is_error_line(text):
                out.write(line)
                screen.append(line)
            if is_error_line(text):
                failure = ((LostGrainsError, "grains were lost", text) if "Lost atoms" in text
                           else (EngineError, "LIGGGHTS reported an error", text))
                break
            if text.startswith("Step "):
                header = text.split()
                continue
            if header is None:
                continue
            row = parse_thermo_row(header, text)
            if row is None:
                continue
            if n_atoms is not None and "Atoms" in row and row["Atoms"] < n_atoms:
                failure = (LostGrainsError, f"grains were lost: {int(row['Atoms'])} of "
                           f"{n_atoms} left at step {int(row['Step'])}", text)
                break
            if ke_limit_j is not None and "ke" in row and n_mobile > 0 and \
                    not row["ke"] / n_mobile <= ke_limit_j:
                failure = (BlowUpError, f"kinetic energy blew up: {row['ke'] / n_mobile:.3g} J per "
                           f"mobile grain > {ke_limit_j:.3g} J at step {int(row['Step'])}", text)
                break
            if on_row is not None:
                on_row(row)
        if failure is not None:
            _stop(proc, grace=2.0 if failure[2] else 0.0)
            # keep what the dying run still printed, for the record
            while True:
                try:
                    line = lines.get(timeout=0.5)
                except queue.Empty:
                    break
                if line is None:
                    break
                out.write(line)
                screen.append(line)
        else:
            proc.wait()
    wall = time.perf_counter() - start
    if failure is not None:
        kind, reason, line = failure
        raise kind(reason, run_dir, line)
    if proc.returncode != 0:
        first = next((ln.strip() for ln in screen if ln.strip()), None)
        last = screen[-1].strip() if screen else None
        raise EngineError(f"LIGGGHTS exited with code {proc.returncode}", run_dir, last or first)
    return Outcome("".join(screen), wall, proc.returncode)
