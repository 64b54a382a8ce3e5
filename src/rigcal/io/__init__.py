"""File formats in and out of rigcal.

* :mod:`.pts` — CalLab ``.pts`` point files, one per station (read and write).
* :mod:`.par` — HH ``.par`` calibration files as written by CalLab (read and write).
* :mod:`.bouguet` — Bouguet's Camera Calibration Toolbox ``.m`` script (write; ``.m`` and ``.mat`` read).

Readers raise :class:`FormatError` (file, line, reason) for anything malformed; writers never
replace an existing file unless asked (``overwrite=True``) and write atomically.
"""

from rigcal.errors import FormatError
from rigcal.io.bouguet import format_bouguet_m, read_bouguet_m, read_bouguet_mat, write_bouguet_m
from rigcal.io.par import ParFile, format_par, read_par, write_par
from rigcal.io.pts import (
                  PtsFile,
                  camera_names_from_labels,
                  find_pts_files,
                  format_pts,
                  read_pts,
                  read_pts_file,
                  read_pts_folder,
                  read_pts_with_labels,
                  write_pts,
                  write_pts_folder,
)

__all__ = [
    "FormatError",
    "ParFile", "format_par", "read_par", "write_par",
    "PtsFile", "camera_names_from_labels", "find_pts_files", "format_pts", "read_pts", "read_pts_file",
    "read_pts_folder", "read_pts_with_labels", "write_pts", "write_pts_folder",
    "format_bouguet_m", "write_bouguet_m", "read_bouguet_m", "read_bouguet_mat",
]
