"""Initial grains: the rough bottom, the deposited bed, a random gas, bed files.

A bed is a ``Bed`` of arrays (x, y, diameter, fixed) in units of d, and z in
3D (box.dimensions = 3: the span, periodic, of depth D).  Both engines start
from the same bed: the event-driven engine directly, LIGGGHTS through
``read_data`` of the same positions (pycoupling.liggghts).

The modules:

    grains     the ``Bed`` arrays, the diameters drawn for a scene
    build      ``build_bed``: a scene's bed by bed.method (file, random, deposition, column)
    deposit2d  the 2D bottom row and sequential deposition of disks
    deposit3d  the 3D bottom layer and sequential deposition of spheres
    column     a column of grains on the bottom, to collapse into a heap
    gas        random placement without overlap (a gas), 2D and 3D
    cost       the deposition's estimated wall time, and its refusal
    checks     overlapping grains; whether a bed fits a scene (check_bed)
    files      bed files: write_bed, read_bed (which checks every value)
    surface    the bed surface y_s and the solid-fraction profiles
"""
from .build import build_bed
from .checks import check_bed, overlaps
from .cost import check_deposition_time, deposition_seconds
from .files import BED_HEADER, BED_HEADER_3D, read_bed, write_bed
from .grains import Bed, sample_diameters
from .surface import (COMPACTION_BAND, band_fraction, bed_surface_height,
                      solid_fraction_profile, sphere_fraction_profile)

__all__ = ["BED_HEADER", "BED_HEADER_3D", "COMPACTION_BAND", "Bed", "band_fraction",
           "bed_surface_height", "build_bed",
           "check_bed", "check_deposition_time", "deposition_seconds", "overlaps", "read_bed",
           "sample_diameters", "solid_fraction_profile", "sphere_fraction_profile", "write_bed"]
