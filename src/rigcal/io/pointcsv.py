"""3-D/2-D point tables: one CSV per camera, ``X,Y,Z,u,v`` (volumetric calibration, seed 002).

A robot (or a tracked marker) carries a point through the workspace; at each position the world
coordinates come from the robot and the pixels from the image.  One file per camera, one row per point
position, the same positions in the same order in every camera's file (the rows *are* the
correspondence)::

    # units: mm
    # image size: 1280 1024
    X,Y,Z,u,v
    412.5,-120.0,300.0,640.12,511.87
    412.5,-120.0,350.0,,                    <- this camera did not see the point: u and v empty

* The header line names the columns ``X, Y, Z, u, v`` (case-insensitive, any order, whitespace
  around fields ignored); no other column.
* Comment lines start with ``#``; two carry meaning: ``# units: mm`` (the unit of X, Y, Z: mm, m,
  cm or in) and ``# image size: W H`` (or ``WxH``).
* A row has 5 fields; X, Y, Z finite numbers; u and v both finite numbers or both empty (or ``nan``):
  the point was not seen.

Every malformed input raises :class:`~rigcal.errors.FormatError` with the file and 1-based line.
:func:`write_point_csv` writes the same layout atomically.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rigcal.camera import MAX_IMAGE_SIDE
from rigcal.errors import FormatError, InputError
from rigcal.io.numbers import NumberError, parse_floats
from rigcal.io.textfile import write_text_atomic
from rigcal.textread import read_lines

PathArg = str | PathLike[str]
COLUMNS = ("X", "Y", "Z", "u", "v")
#: length units and their size in mm
UNITS = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}
_SIZE = re.compile(r"^\s*(\d+)\s*(?:x|X|\s)\s*(\d+)\s*$")


@dataclass
class PointTable:
    """One camera's rows: world points ``X`` (n, 3), pixels ``uv`` (n, 2) with NaN where the point was
    not seen, the length unit and image size of the header (None when absent), the source path."""

    X: NDArray[np.float64]
    uv: NDArray[np.float64]
    units: str | None
    image_size: tuple[int, int] | None
    path: Path | None = None

    @property
    def seen(self) -> NDArray[np.bool_]:
        return np.isfinite(self.uv[:, 0])


def check_units(units: str, where: str = "units") -> str:
    """A length unit of :data:`UNITS` (case-insensitive), else :class:`InputError`."""
    u = units.strip().lower()
    if u not in UNITS:
        raise InputError(f"{where}: unknown length unit {units!r}; the units are {', '.join(UNITS)}")
    return u


def read_point_csv(path: PathArg) -> PointTable:
    """Read a point table (module docstring); :class:`FormatError` (file, line) for anything malformed."""
    p = Path(path)
    lines = read_lines(p)
    units, size, header, rows, row_lines = None, None, None, [], []
    for i, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            key, _, value = line[1:].partition(":")
            key = key.strip().lower()
            if key == "units":
                try:
                    units = check_units(value, "units")
                except InputError as e:
                    raise FormatError(p, i, str(e)) from None
            elif key in ("image size", "image_size"):
                m = _SIZE.match(value)
                if not m:
                    raise FormatError(p, i, f"image size must be 'W H' or 'WxH', found {value.strip()[:40]!r}")
                size = (int(m.group(1)), int(m.group(2)))
                if not all(0 < s <= MAX_IMAGE_SIDE for s in size):
                    raise FormatError(p, i, f"image size {size[0]}x{size[1]}: both must be in 1..{MAX_IMAGE_SIDE}")
            continue
        fields = [f.strip() for f in line.split(",")]
        if header is None:
            names = [f.lower() for f in fields]
            want = [c.lower() for c in COLUMNS]
            if sorted(names) != sorted(want):
                extra = sorted(set(names) - set(want))
                missing = [c for c, w in zip(COLUMNS, want) if w not in names]
                what = (f"unknown column(s) {', '.join(map(repr, extra))}" if extra else "") + \
                       ("; " if extra and missing else "") + (f"missing {', '.join(missing)}" if missing else "")
                raise FormatError(p, i, f"the header must name the columns X,Y,Z,u,v ({what or 'a repeated column'})")
            header = [names.index(w) for w in want]
            continue
        if len(fields) != 5:
            raise FormatError(p, i, f"a row needs 5 fields X,Y,Z,u,v, found {len(fields)}")
        rows.append([fields[k] for k in header])
        row_lines.append(i)
    if header is None:
        raise FormatError(p, None, "no header line X,Y,Z,u,v")
    if not rows:
        raise FormatError(p, None, "no point rows after the header")
    X = np.empty((len(rows), 3))
    uv = np.full((len(rows), 2), np.nan)
    for r, (fields, ln) in enumerate(zip(rows, row_lines)):
        try:
            X[r] = parse_floats(fields[:3])
        except NumberError as e:
            raise FormatError(p, ln, f"{COLUMNS[e.index]}: {e.reason}") from None
        u, v = fields[3], fields[4]
        if u.lower() in ("", "nan") and v.lower() in ("", "nan"):
            continue
        if u.lower() in ("", "nan") or v.lower() in ("", "nan"):
            raise FormatError(p, ln, "u and v must both be given or both be empty (a point not seen)")
        try:
            uv[r] = parse_floats([u, v])
        except NumberError as e:
            raise FormatError(p, ln, f"{COLUMNS[3 + e.index]}: {e.reason}") from None
    return PointTable(X, uv, units, size, p)


def format_point_csv(X: ArrayLike, uv: ArrayLike, units: str | None = "mm",
                     image_size: tuple[int, int] | None = None) -> str:
    """The text of a point table; rows of ``uv`` with NaN are written with u and v empty."""
    X = np.asarray(X, dtype=float)
    uv = np.asarray(uv, dtype=float)
    out = []
    if units is not None:
        out.append(f"# units: {check_units(units)}")
    if image_size is not None:
        out.append(f"# image size: {int(image_size[0])} {int(image_size[1])}")
    out.append("X,Y,Z,u,v")
    for x, p in zip(X.tolist(), uv.tolist()):
        tail = "," if not all(math.isfinite(c) for c in p) else f"{p[0]!r},{p[1]!r}"
        out.append(f"{x[0]!r},{x[1]!r},{x[2]!r},{tail}")
    return "\n".join(out) + "\n"


def write_point_csv(path: PathArg, X: ArrayLike, uv: ArrayLike, units: str | None = "mm",
                    image_size: tuple[int, int] | None = None, overwrite: bool = False) -> Path:
    """Write a point table atomically (an existing file only with ``overwrite``)."""
    return write_text_atomic(path, format_point_csv(X, uv, units, image_size), overwrite=overwrite)
