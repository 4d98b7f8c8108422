"""LIGGGHTS' shared library through ctypes: the C interface of the Debian
package libliggghts3 (``libliggghts.so.3``, the library the ``liggghts`` binary
itself runs on).

Only the library's C functions are called, never C++ names:
``lammps_open_no_mpi`` (one process, no MPI: one rank), ``lammps_command``,
``lammps_get_natoms``, ``lammps_gather_atoms`` and ``lammps_scatter_atoms``
(per-atom arrays ordered by atom ID, which ``atom_modify map array`` in every
deck allows) and ``lammps_close``.

A LIGGGHTS error ends the whole process (its error handler calls exit or
MPI_Abort), so a library run lives in a child process of its own
(pycoupling.liggghts.coupled), watched as the binary is.
"""
from __future__ import annotations

import ctypes
import ctypes.util
from pathlib import Path

import numpy as np

from ..errors import MissingEngineError

#: what to install when the library cannot be loaded
INSTALL_HINT = ("install the Debian package libliggghts3 (it comes with "
                "'apt-get install --no-install-recommends liggghts')")


def library_path(name: str) -> str:
    """The file that ``load`` tries for liggghts.library = `name`: a path as
    given, a bare file name as the dynamic loader finds it."""
    if "/" in name:
        return str(Path(name).expanduser())
    return name


def load(name: str) -> ctypes.CDLL:
    """The shared library `name` with the C interface declared, or a
    MissingEngineError (bad input: exit 2 before anything runs) in one line: which
    file was tried and what to install."""
    tried = library_path(name)
    try:
        lib = ctypes.CDLL(tried)
    except OSError as exc:
        found = ctypes.util.find_library("liggghts")
        where = f" (the loader knows {found})" if found and found != tried else ""
        raise MissingEngineError(f"cannot load LIGGGHTS' shared library {tried!r}: "
                          f"{str(exc).split(':')[-1].strip()}{where}; {INSTALL_HINT}, or set "
                          "liggghts.library to its path") from None
    try:
        lib.lammps_open_no_mpi.argtypes = [ctypes.c_int, ctypes.POINTER(ctypes.c_char_p),
                                           ctypes.POINTER(ctypes.c_void_p)]
        lib.lammps_open_no_mpi.restype = None
        lib.lammps_command.argtypes = [ctypes.c_void_p, ctypes.c_char_p]
        lib.lammps_command.restype = ctypes.c_char_p
        lib.lammps_get_natoms.argtypes = [ctypes.c_void_p]
        lib.lammps_get_natoms.restype = ctypes.c_int
        for f in (lib.lammps_gather_atoms, lib.lammps_scatter_atoms):
            f.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_int,
                          ctypes.c_void_p]
            f.restype = None
        lib.lammps_close.argtypes = [ctypes.c_void_p]
        lib.lammps_close.restype = None
    except AttributeError as exc:
        raise MissingEngineError(f"{tried!r} is not LIGGGHTS' library (it lacks {exc}); "
                          f"{INSTALL_HINT}") from None
    return lib


class Liggghts:
    """One LIGGGHTS instance of the library: commands, and per-atom arrays by
    atom ID.  args: its command-line arguments (e.g. -log FILE)."""

    def __init__(self, lib: ctypes.CDLL, args: list[str]):
        self.lib = lib
        argv = [b"liggghts"] + [a.encode() for a in args]
        self._argv = (ctypes.c_char_p * len(argv))(*argv)  # kept alive with the instance
        self.handle = ctypes.c_void_p()
        lib.lammps_open_no_mpi(len(argv), self._argv, ctypes.byref(self.handle))

    def command(self, line: str) -> None:
        self.lib.lammps_command(self.handle, line.encode())

    @property
    def natoms(self) -> int:
        return int(self.lib.lammps_get_natoms(self.handle))

    def gather(self, name: str, count: int) -> np.ndarray:
        """The per-atom double array `name` (x, v, radius, rmass, ...) of
        `count` values per atom, ordered by atom ID: shape (natoms, count)."""
        n = self.natoms
        out = np.zeros((n, count))
        self.lib.lammps_gather_atoms(self.handle, name.encode(), 1, count,
                                     out.ctypes.data_as(ctypes.c_void_p))
        return out

    def gather_int(self, name: str) -> np.ndarray:
        """The per-atom integer array `name` (type, id, ...), by atom ID."""
        out = np.zeros(self.natoms, np.intc)
        self.lib.lammps_gather_atoms(self.handle, name.encode(), 0, 1,
                                     out.ctypes.data_as(ctypes.c_void_p))
        return out.astype(np.int64)

    def scatter(self, name: str, values: np.ndarray) -> None:
        """Set the per-atom double array `name` from (natoms, count) values."""
        values = np.ascontiguousarray(values, dtype=np.float64)
        count = values.shape[1] if values.ndim == 2 else 1
        self.lib.lammps_scatter_atoms(self.handle, name.encode(), 1, count,
                                      values.ctypes.data_as(ctypes.c_void_p))

    def close(self) -> None:
        if self.handle:
            self.lib.lammps_close(self.handle)
            self.handle = ctypes.c_void_p()
