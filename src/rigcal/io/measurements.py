"""Files of measuring with a calibration: observations in, points out (``rigcal triangulate``, ``accuracy``).

* **Observations** ``OBS.csv``: header ``point,camera,u,v``, one row per observation; ``point`` is the
  point's label (any text without a comma), ``camera`` a camera name of the calibration, ``u, v``
  pixels.  A point may be seen by any subset of the cameras; a (point, camera) pair appears once.
* **Points** ``points.csv``: header ``point,X,Y,Z,std_X,std_Y,std_Z,rms_px,n_cameras``, one row per
  point in the order of first appearance; coordinates in the rig frame (cam0), in the calibration's
  length unit.  A point that could not be measured (seen by fewer than 2 cameras, rays nearly parallel)
  has empty coordinates, std and rms, and its ``n_cameras``.
* **Truth** ``TRUTH.csv``: header ``point,X,Y,Z``.
* **PLY**: ASCII ``ply`` with one ``x y z`` vertex per measured point, and optionally triangles.

Comment lines start with ``#``; fields are comma-separated, whitespace around them ignored.  Every
malformed input raises :class:`~rigcal.errors.FormatError` with the file and 1-based line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rigcal.errors import FormatError
from rigcal.io.numbers import NumberError, parse_floats
from rigcal.io.textfile import write_text_atomic
from rigcal.textread import read_lines

PathArg = str | PathLike[str]
POINTS_HEADER = ("point", "X", "Y", "Z", "std_X", "std_Y", "std_Z", "rms_px", "n_cameras")


def csv_rows(path: Path, columns: Sequence[str], optional: Sequence[str] = (),
             others_ok: bool = False) -> list[tuple[int, list[str]]]:
    """(line, fields in ``columns`` order) of a CSV whose header names exactly ``columns`` (any order), and
    any of the ``optional`` ones, whose fields follow (``""`` when the header lacks the column);
    ``others_ok``: further columns are allowed, and ignored."""
    header, out = None, []
    n_fields = len(columns)
    for i, raw in enumerate(read_lines(path), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f.strip() for f in line.split(",")]
        if header is None:
            names = [f.lower() for f in fields]
            want = [c.lower() for c in columns]
            extra = [n for n in names if n not in want]
            if sorted(n for n in names if n in want) != sorted(want) or len(set(names)) != len(names) or \
                    (not others_ok and any(n not in [o.lower() for o in optional] for n in extra)):
                raise FormatError(path, i, f"the header must name the columns {','.join(columns)}"
                                           f"{' (and optionally ' + ','.join(optional) + ')' if optional else ''}, "
                                           f"found {','.join(fields)[:80]!r}")
            header = [names.index(w) for w in want] + [names.index(o.lower()) if o.lower() in names else -1
                                                        for o in optional]
            n_fields = len(names)
            continue
        if len(fields) != n_fields:
            raise FormatError(path, i, f"a row needs {n_fields} fields, found {len(fields)}")
        out.append((i, [fields[k] if k >= 0 else "" for k in header]))
    if header is None:
        raise FormatError(path, None, f"no header line {','.join(columns)}")
    if not out:
        raise FormatError(path, None, "no rows after the header")
    return out


def read_observations(path: PathArg, camera_names: Sequence[str]) -> tuple[list[str], NDArray[np.float64]]:
    """``(point labels (M,), uv (C, M, 2))`` of an observations CSV, NaN where a camera did not see a point.

    Cameras are those of ``camera_names`` (the calibration's); an unknown name, a repeated
    (point, camera) pair, a non-numeric pixel or an empty label is a :class:`FormatError`.
    """
    p = Path(path)
    index = {n: c for c, n in enumerate(camera_names)}
    labels: dict[str, int] = {}
    entries = []
    for line, (point, camera, u, v) in csv_rows(p, ("point", "camera", "u", "v")):
        if not point:
            raise FormatError(p, line, "empty point label")
        if camera not in index:
            raise FormatError(p, line, f"unknown camera {camera!r}; the calibration's cameras are "
                                       f"{', '.join(camera_names)}")
        try:
            uv = parse_floats([u, v])
        except NumberError as e:
            raise FormatError(p, line, f"{'uv'[e.index]}: {e.reason}") from None
        m = labels.setdefault(point, len(labels))
        entries.append((line, m, index[camera], uv))
    out = np.full((len(camera_names), len(labels), 2), np.nan)
    seen: dict[tuple[int, int], int] = {}
    for line, m, c, uv in entries:
        if (m, c) in seen:
            raise FormatError(p, line, f"point {list(labels)[m]!r} in camera {camera_names[c]!r} again (first at line "
                                       f"{seen[(m, c)]})")
        seen[(m, c)] = line
        out[c, m] = uv
    return list(labels), out


def read_truth(path: PathArg) -> dict[str, NDArray[np.float64]]:
    """``label -> (3,)`` of a truth CSV ``point,X,Y,Z``."""
    p = Path(path)
    out: dict[str, NDArray[np.float64]] = {}
    for line, (point, *xyz) in csv_rows(p, ("point", "X", "Y", "Z")):
        if point in out:
            raise FormatError(p, line, f"point {point!r} again")
        try:
            out[point] = parse_floats(xyz)
        except NumberError as e:
            raise FormatError(p, line, f"{'XYZ'[e.index]}: {e.reason}") from None
    return out


def read_sphere_points(path: PathArg) -> tuple[list[str], NDArray[np.float64]]:
    """``(sphere labels, X (n, 3))`` of a CSV with columns ``X, Y, Z`` and an optional ``sphere`` (any other
    columns, e.g. the std of ``rigcal triangulate``'s points.csv, are ignored; a row with empty
    coordinates, a point not measured, is skipped)."""
    p = Path(path)
    labels, rows = [], []
    for line, (*xyz, sphere) in csv_rows(p, ("X", "Y", "Z"), optional=("sphere",), others_ok=True):
        if all(v == "" for v in xyz):
            continue
        try:
            rows.append(parse_floats(xyz))
        except NumberError as e:
            raise FormatError(p, line, f"{'XYZ'[e.index]}: {e.reason}") from None
        labels.append(sphere)
    if not rows:
        raise FormatError(p, None, "no points")
    return labels, np.array(rows, dtype=float)


@dataclass
class Correspondences:
    """Rows of a correspondences CSV: ``pose`` (station names), camera and projector pixels (n, 2)."""

    pose: list[str]
    cam_uv: NDArray[np.float64]
    proj_uv: NDArray[np.float64]
    proj_size: tuple[int, int] | None = None


def read_correspondences(path: PathArg) -> Correspondences:
    """Camera-projector correspondences ``pose,cam_u,cam_v,proj_u,proj_v`` (rigcal.projector)."""
    p = Path(path)
    poses, rows = [], []
    for line, (pose, *vals) in csv_rows(p, ("pose", "cam_u", "cam_v", "proj_u", "proj_v")):
        try:
            rows.append(parse_floats(vals))
        except NumberError as e:
            raise FormatError(p, line, f"{('cam_u', 'cam_v', 'proj_u', 'proj_v')[e.index]}: {e.reason}") from None
        if not pose:
            raise FormatError(p, line, "pose is empty")
        poses.append(pose)
    a = np.array(rows, dtype=float)
    return Correspondences(poses, a[:, :2], a[:, 2:])


def _num(x: float) -> str:
    return repr(float(x)) if math.isfinite(x) else ""


def format_points(labels: Sequence[str], X: ArrayLike, std: ArrayLike, rms: ArrayLike, n_cameras: ArrayLike) -> str:
    """The text of a points CSV (module docstring)."""
    X, std, rms = np.asarray(X, float), np.asarray(std, float), np.asarray(rms, float)
    lines = [",".join(POINTS_HEADER)]
    for lab, x, s, r, n in zip(labels, X.tolist(), std.tolist(), rms.tolist(), np.asarray(n_cameras).tolist()):
        lines.append(",".join([lab, *map(_num, x), *map(_num, s), _num(r), str(int(n))]))
    return "\n".join(lines) + "\n"


def format_ply(X: ArrayLike, faces: ArrayLike | None = None, comment: str = "rigcal") -> str:
    """ASCII PLY of the finite points ``X`` (n, 3) (and triangles ``faces`` (k, 3) indexing them)."""
    X = np.asarray(X, float)
    F = np.zeros((0, 3), int) if faces is None else np.asarray(faces, int)
    head = ["ply", "format ascii 1.0", f"comment {comment}", f"element vertex {len(X)}",
            "property double x", "property double y", "property double z"]
    if len(F):
        head += [f"element face {len(F)}", "property list uchar int vertex_indices"]
    head.append("end_header")
    body = [f"{x!r} {y!r} {z!r}" for x, y, z in X.tolist()] + [f"3 {a} {b} {c}" for a, b, c in F.tolist()]
    return "\n".join(head + body) + "\n"


def write_points(path: PathArg, text: str, overwrite: bool = False) -> Path:
    """Write a points or track CSV, or a PLY text, atomically (an existing file only with ``overwrite``)."""
    return write_text_atomic(path, text, overwrite=overwrite)
