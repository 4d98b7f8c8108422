"""Parsers of LIGGGHTS output: pure functions from text or a path to data.

- ``first_error_line``: the first line of screen or log text that reports a
  failure (``ERROR``, ``Lost atoms``, an MPI abort), or None;
- ``parse_thermo``: thermo rows (header ``Step ...``, numeric rows, WARNING
  lines in between skipped) as a DataFrame;
- ``parse_loop_time``: ``Loop time of T on P procs for N steps with A atoms``;
- ``parse_version``: the version line the binary prints first,
  ``LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0, compiled ...)``;
- ``read_series``: the ``fix ave/time`` file (``# TimeStep`` header, one row
  per output step; values are written with %g, six significant digits);
- ``read_dump``: one ``dump custom`` file.
"""
from __future__ import annotations

import io
import re
from pathlib import Path

import pandas as pd

_ERROR = re.compile(r"^\s*(ERROR\b.*|.*Lost atoms.*|.*MPI_ABORT.*|.*Segmentation fault.*"
                    r"|.*Signal: Segmentation.*|.*std::bad_alloc.*)$")
_VERSION = re.compile(r"^\s*LIGGGHTS\s*\(Version\s+(.*)\)\s*$")
_LOOP = re.compile(r"^Loop time of\s+(\S+)\s+on\s+(\d+)\s+procs?\s+for\s+(\d+)\s+steps"
                   r"\s+with\s+(\d+)\s+atoms")


def first_error_line(text: str) -> str | None:
    for line in text.splitlines():
        if _ERROR.match(line):
            return line.strip()
    return None


def is_error_line(line: str) -> bool:
    return bool(_ERROR.match(line))


def parse_version(text: str) -> str | None:
    """The version the binary printed, e.g. 'LIGGGHTS-PUBLIC 3.8.0, compiled
    2022-01-26-19:42:32 by buildd, git commit unknown', or None without one."""
    for line in text.splitlines():
        m = _VERSION.match(line)
        if m:
            return m.group(1).strip()
    return None


def parse_loop_time(text: str) -> dict | None:
    """The last 'Loop time' line: loop_time_s, procs, steps, atoms."""
    found = None
    for line in text.splitlines():
        m = _LOOP.match(line.strip())
        if m:
            found = {"loop_time_s": float(m.group(1)), "procs": int(m.group(2)),
                     "steps": int(m.group(3)), "atoms": int(m.group(4))}
    return found


def parse_thermo_row(header: list[str], line: str) -> dict | None:
    """One thermo row as a dict, or None if the line is not a row of `header`."""
    parts = line.split()
    if len(parts) != len(header):
        return None
    try:
        values = [float(p) for p in parts]
    except ValueError:
        return None
    return dict(zip(header, values))


def parse_thermo(text: str) -> pd.DataFrame:
    """All thermo rows of the text (every run), in order; columns from the
    'Step' header."""
    header: list[str] | None = None
    rows = []
    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("Step ") or stripped == "Step":
            header = stripped.split()
            continue
        if header is None:
            continue
        if stripped.startswith("Loop time"):
            header = None
            continue
        row = parse_thermo_row(header, stripped)
        if row is not None:
            rows.append(row)
    frame = pd.DataFrame(rows)
    if "Step" in frame:
        frame["Step"] = frame["Step"].astype(int)
    return frame


def read_series(path: str | Path) -> pd.DataFrame:
    """A fix ave/time file: its second comment line names the columns."""
    text = Path(path).read_text()
    names = None
    body = []
    for line in text.splitlines():
        if line.startswith("#"):
            if line.startswith("# TimeStep"):
                names = line[1:].split()
            continue
        if line.strip():
            body.append(line)
    if names is None:
        raise ValueError(f"{path}: no '# TimeStep' header: not a fix ave/time file")
    names = [n[2:] if n.startswith(("v_", "c_")) else n for n in names]
    frame = pd.read_csv(io.StringIO("\n".join(body)), sep=r"\s+", header=None, names=names)
    frame = frame.rename(columns={"TimeStep": "step"})
    return frame.drop_duplicates("step", keep="last").reset_index(drop=True)


def read_dump(path: str | Path) -> tuple[int, pd.DataFrame]:
    """(step, atoms) of a dump custom file with one snapshot."""
    lines = Path(path).read_text().splitlines()
    step = int(lines[lines.index("ITEM: TIMESTEP") + 1].split()[0])
    k = next(i for i, line in enumerate(lines) if line.startswith("ITEM: ATOMS"))
    names = lines[k].split()[2:]
    frame = pd.read_csv(io.StringIO("\n".join(lines[k + 1:])), sep=r"\s+", header=None,
                        names=names)
    return step, frame
