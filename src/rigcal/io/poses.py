"""Robot pose files: one world->TCP reading per station, for hand-eye calibration from images.

A robot pose is ``T_world_tcp`` (DESIGN section 2): it maps points expressed in the TCP (flange)
frame into the robot base / world frame, ``p_world = T_world_tcp @ p_tcp``.  :func:`read_poses`
reads two kinds of input, chosen by what the path is:

* **a CSV file** with a header line.  Fields are comma-separated (whitespace around them is
  ignored); blank lines and lines whose first non-blank character is ``#`` are skipped; a UTF-8
  byte-order mark is ignored.  The header names the columns, matched case-insensitively, in any
  order, in one of two layouts::

      station, x, y, z, qw, qx, qy, qz        <- translation, then a quaternion (normalised)
      station, rx, ry, rz, tx, ty, tz         <- CalLab's Euler ZYX six (as in a .pts file)

  The Euler angles are CalLab's movable-frame ZYX, ``R = Rz(rz) @ Ry(ry) @ Rx(rx)``, in
  ``angle_unit``.  A quaternion must have norm 1 within 1e-3 (it is then normalised); farther from
  1 it is refused, as it is more likely a wrong column than rounding.  Any other column is an error.
  Station names are the ``station`` fields (non-empty, unique).

* **a folder of ROS-industrial style YAML files** ``0.yaml, 1.yaml, ...`` (as in the
  industrial_calibration examples), each a flat mapping with exactly the keys ``x, y, z`` (the
  translation, metres by default) and ``qx, qy, qz, qw`` (the rotation quaternion)::

      x: 0.7169496300523684
      y: 0.00330346692205527
      ...
      qw: -0.002133951223335981

  Station names are the file stems, in natural order (``2`` before ``10``).  The files are read by
  a tiny parser of ``key: value`` lines (``#`` comments, blank lines, a leading ``---`` and a
  closing ``...`` are allowed); anything else — nesting, lists, quoted values — is refused, so no
  YAML library is needed.

Units: the translations in the file are in ``file_unit`` (``"m"`` or ``"mm"``; default ``"m"`` for
a YAML folder, ``"mm"`` for CSV) and are returned in ``length_unit`` (the unit of the calibration
target's object points, ``"mm"`` by default).

Every malformed input raises :class:`~rigcal.errors.FormatError` naming the file and, where it
applies, the 1-based line.  :func:`write_poses_csv` writes the quaternion layout (translations in
mm), atomically and without replacing an existing file unless asked.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from rigcal.errors import FormatError, InputError
from rigcal.geometry import (
    check_transform,
    matrix_from_euler_zyx,
    matrix_from_quaternion,
    quaternion_from_matrix,
    transform_from_Rt,
)
from rigcal.io.numbers import NumberError, format_floats, parse_floats
from rigcal.io.textfile import read_lines, write_text_atomic

PathArg = str | PathLike[str]
Array = NDArray[np.float64]

__all__ = ["RobotPoses", "read_poses", "write_poses_csv", "format_poses_csv", "QUATERNION_COLUMNS",
           "EULER_COLUMNS"]

#: the columns of the quaternion CSV layout, in the order :func:`write_poses_csv` writes them
QUATERNION_COLUMNS = ("station", "x", "y", "z", "qw", "qx", "qy", "qz")
#: the columns of the CalLab Euler CSV layout (CalLab's order: angles, then translation)
EULER_COLUMNS = ("station", "rx", "ry", "rz", "tx", "ty", "tz")
#: the keys of a ROS-industrial pose YAML file
YAML_KEYS = ("x", "y", "z", "qx", "qy", "qz", "qw")
#: largest accepted |norm - 1| of a quaternion read from a file
QUATERNION_NORM_TOL = 1e-3

_MM_PER_UNIT = {"mm": 1.0, "m": 1000.0}
_ANGLE_UNITS = ("deg", "rad")


@dataclass(eq=False)
class RobotPoses:
    """Robot readings ``T_world_tcp`` per station.

    Attributes
    ----------
    stations:
        Station names as in the file (CSV ``station`` column, or YAML file stems).
    T_world_tcp:
        One 4x4 rigid transform per station (maps TCP points into the world), its translation in
        ``length_unit``.
    source:
        The path read (``""`` for poses built in memory).
    length_unit:
        ``"mm"`` or ``"m"``: the unit of the translations (the one :func:`read_poses` was asked for).
    """

    stations: list[str]
    T_world_tcp: list[Array]
    source: str
    length_unit: str = "mm"

    def __len__(self) -> int:
        return len(self.stations)


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------

def _check_unit(value: str | None, name: str, allowed: tuple[str, ...]) -> None:
    if value is not None and value not in allowed:
        raise InputError(f"{name} must be one of {', '.join(map(repr, allowed))}, got {value!r}")


def _convert_lengths(t: Array, file_unit: str, length_unit: str) -> Array:
    """Translations from ``file_unit`` into ``length_unit`` (exact when the units agree)."""
    a, b = _MM_PER_UNIT[file_unit], _MM_PER_UNIT[length_unit]
    if a == b:
        return t
    return t * (a / b) if a > b else t / (b / a)


def _check_quaternion(path: Path, line: int | None, q_wxyz: Array) -> float:
    """The norm of a quaternion read from a file; :class:`FormatError` when it is far from 1."""
    n = float(np.linalg.norm(q_wxyz))
    if not abs(n - 1.0) <= QUATERNION_NORM_TOL:
        q = ", ".join(format_floats(q_wxyz))
        raise FormatError(path, line, f"the quaternion (w, x, y, z) = ({q}) has norm {n:.6g}; a rotation "
                                      f"needs norm 1 (within {QUATERNION_NORM_TOL:g})")
    return n


def _pose_from_quaternion(path: Path, line: int | None, q_wxyz: Array, t: Array) -> Array:
    n = _check_quaternion(path, line, q_wxyz)
    return transform_from_Rt(matrix_from_quaternion(q_wxyz / n), t)


def _natural_key(name: str) -> tuple:
    parts = re.split(r"([0-9]+)", name)
    return tuple((1, int(p), "") if p.isdigit() else (0, 0, p.lower()) for p in parts if p) + (name,)


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


# --------------------------------------------------------------------------------------------
# CSV
# --------------------------------------------------------------------------------------------

def _split_csv(line: str) -> list[str]:
    return [f.strip() for f in line.split(",")]


def _read_csv(path: Path, length_unit: str, file_unit: str, angle_unit: str) -> RobotPoses:
    lines = read_lines(path)
    if lines and lines[0].startswith("\ufeff"):
        lines[0] = lines[0][1:]
    records = [(i + 1, s) for i, s in enumerate(lines) if s.strip() and not s.lstrip().startswith("#")]
    if not records:
        raise FormatError(path, None, "no header line and no poses (only comments and blank lines)")

    # --- header ---
    header_line, header_text = records[0]
    names = [f.lower() for f in _split_csv(header_text)]
    example = f"'{', '.join(QUATERNION_COLUMNS)}' or '{', '.join(EULER_COLUMNS)}'"
    try:
        parse_floats(names[1:] if len(names) > 1 else names)
    except NumberError:
        pass
    else:
        raise FormatError(path, header_line, f"missing header line: the first line holds numbers, but it must "
                                             f"name the columns, e.g. {example}")
    if any(not n for n in names):
        raise FormatError(path, header_line, f"the header has an empty column name (columns: {header_text.strip()!r})")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise FormatError(path, header_line, f"the header names column(s) {', '.join(map(repr, dup))} twice")
    quat_only = set(QUATERNION_COLUMNS) - {"station"}
    euler_only = set(EULER_COLUMNS) - {"station"}
    has_q, has_e = bool(quat_only & set(names)), bool(euler_only & set(names))
    if has_q and has_e:
        raise FormatError(path, header_line, f"the header mixes the quaternion and the Euler layout; use {example}")
    if not has_q and not has_e:
        raise FormatError(path, header_line, f"the header names no pose column; expected {example}")
    layout = QUATERNION_COLUMNS if has_q else EULER_COLUMNS
    kind = "quaternion" if has_q else "Euler"
    unknown = [n for n in names if n not in layout]
    if unknown:
        raise FormatError(path, header_line, f"unknown column(s) {', '.join(map(repr, unknown))} (the {kind} "
                                             f"layout has the columns {', '.join(layout)})")
    missing = [n for n in layout if n not in names]
    if missing:
        raise FormatError(path, header_line, f"missing column(s) {', '.join(map(repr, missing))} (the {kind} "
                                             f"layout needs {', '.join(layout)})")
    col = {n: names.index(n) for n in layout}
    numeric = [n for n in layout if n != "station"]

    # --- data ---
    if len(records) == 1:
        raise FormatError(path, header_line, "no poses after the header line")
    stations: list[str] = []
    seen: dict[str, int] = {}
    values = np.empty((len(records) - 1, len(numeric)))
    data_lines: list[int] = []
    for k, (line, text) in enumerate(records[1:]):
        fields = _split_csv(text)
        if len(fields) != len(names):
            raise FormatError(path, line, f"expected {_plural(len(names), 'field')} ({', '.join(names)}), "
                                          f"found {len(fields)}")
        name = fields[col["station"]]
        if not name:
            raise FormatError(path, line, "the station name is empty")
        if name in seen:
            raise FormatError(path, line, f"duplicate station {name!r} (already on line {seen[name]})")
        seen[name] = line
        tokens = [fields[col[n]] for n in numeric]
        try:
            values[k] = parse_floats(tokens)
        except NumberError as e:
            raise FormatError(path, line, f"column {numeric[e.index]!r}: {e.reason}") from None
        if kind == "quaternion":        # refuse a bad quaternion here, so errors come in line order
            _check_quaternion(path, line, values[k, [numeric.index(n) for n in ("qw", "qx", "qy", "qz")]])
        stations.append(name)
        data_lines.append(line)

    v = {n: values[:, i] for i, n in enumerate(numeric)}
    if kind == "quaternion":
        t = _convert_lengths(np.stack([v["x"], v["y"], v["z"]], axis=1), file_unit, length_unit)
        q = np.stack([v["qw"], v["qx"], v["qy"], v["qz"]], axis=1)
        T = [_pose_from_quaternion(path, ln, qi, ti) for ln, qi, ti in zip(data_lines, q, t)]
    else:
        t = _convert_lengths(np.stack([v["tx"], v["ty"], v["tz"]], axis=1), file_unit, length_unit)
        ang = np.stack([v["rx"], v["ry"], v["rz"]], axis=1)
        if angle_unit == "deg":
            ang = np.deg2rad(ang)
        R = matrix_from_euler_zyx(ang[:, 0], ang[:, 1], ang[:, 2])
        T = list(transform_from_Rt(R, t))
    return RobotPoses(stations=stations, T_world_tcp=T, source=str(path), length_unit=length_unit)


# --------------------------------------------------------------------------------------------
# ROS-industrial YAML folder
# --------------------------------------------------------------------------------------------

_YAML_LINE = re.compile(r"([A-Za-z_][\w.\- ]*?)\s*:(?:[ \t]+(.*))?")
_YAML_COMMENT = re.compile(r"(?:^|[ \t])#.*$")
_YAML_SPECIAL = {".nan": "NaN values are not allowed", ".inf": "infinite values are not allowed",
                 "+.inf": "infinite values are not allowed", "-.inf": "infinite values are not allowed"}


def _read_yaml_pose(path: Path) -> tuple[Array, Array, int]:
    """``(t, q_wxyz, first quaternion line)`` of one flat ROS-industrial pose file (file units)."""
    lines = read_lines(path)
    if lines and lines[0].startswith("\ufeff"):
        lines[0] = lines[0][1:]
    found: dict[str, tuple[float, int]] = {}
    content_seen = ended = False
    for i, raw in enumerate(lines, start=1):
        text = _YAML_COMMENT.sub("", raw).rstrip()
        if not text.strip():
            continue
        if ended:
            raise FormatError(path, i, "content after the end of the document ('...')")
        if text.strip() == "---":
            if content_seen:
                raise FormatError(path, i, "a second YAML document ('---'); one pose per file")
            content_seen = True
            continue
        if text.strip() == "...":
            ended = True
            continue
        content_seen = True
        if text[0] in " \t":
            raise FormatError(path, i, "indented line: only a flat mapping of 'key: value' lines is supported")
        m = _YAML_LINE.fullmatch(text)
        if m is None:
            raise FormatError(path, i, f"expected a 'key: value' line, found {text.strip()!r}")
        key, value = m.group(1), (m.group(2) or "").strip()
        if key not in YAML_KEYS:
            raise FormatError(path, i, f"unknown key {key!r} (a pose file has exactly {', '.join(YAML_KEYS)})")
        if key in found:
            raise FormatError(path, i, f"key {key!r} appears twice (first on line {found[key][1]})")
        if not value:
            raise FormatError(path, i, f"key {key!r} has no value (nested mappings are not supported)")
        if value.lower() in _YAML_SPECIAL:
            raise FormatError(path, i, f"key {key!r}: {value!r}: {_YAML_SPECIAL[value.lower()]}")
        try:
            number = float(parse_floats([value])[0])
        except NumberError as e:
            raise FormatError(path, i, f"key {key!r}: {e.reason}") from None
        found[key] = (number, i)
    missing = [k for k in YAML_KEYS if k not in found]
    if missing:
        raise FormatError(path, None, f"missing key(s) {', '.join(missing)} (a pose file has exactly "
                                      f"{', '.join(YAML_KEYS)})")
    t = np.array([found[k][0] for k in ("x", "y", "z")])
    q = np.array([found[k][0] for k in ("qw", "qx", "qy", "qz")])
    return t, q, min(found[k][1] for k in ("qx", "qy", "qz", "qw"))


def _read_yaml_folder(folder: Path, length_unit: str, file_unit: str) -> RobotPoses:
    files = [p for p in folder.iterdir() if p.suffix.lower() in (".yaml", ".yml") and p.is_file()]
    if not files:
        raise FormatError(folder, None, "no .yaml pose files in the folder")
    files.sort(key=lambda p: _natural_key(p.name))
    by_name: dict[str, Path] = {}
    for f in files:
        if f.stem in by_name:
            raise FormatError(f, None, f"duplicate station {f.stem!r}: {by_name[f.stem].name} names it too")
        by_name[f.stem] = f
    stations: list[str] = []
    T: list[Array] = []
    for f in sorted(files, key=lambda p: _natural_key(p.stem)):
        t, q, q_line = _read_yaml_pose(f)
        T.append(_pose_from_quaternion(f, q_line, q, _convert_lengths(t, file_unit, length_unit)))
        stations.append(f.stem)
    return RobotPoses(stations=stations, T_world_tcp=T, source=str(folder), length_unit=length_unit)


# --------------------------------------------------------------------------------------------
# the API
# --------------------------------------------------------------------------------------------

def read_poses(path: PathArg, length_unit: str = "mm", file_unit: str | None = None,
               angle_unit: str = "deg") -> RobotPoses:
    """Read robot poses ``T_world_tcp`` from a CSV file or a folder of ROS-industrial YAML files.

    ``path``: a folder is read as ``*.yaml`` pose files (one station each, named by the file stem);
    a file is read as CSV (see the module docstring for both formats).  ``file_unit`` is the length
    unit of the file (``"m"`` / ``"mm"``; default ``"m"`` for a YAML folder, ``"mm"`` for CSV),
    ``length_unit`` the unit returned (the unit of the target's object points).  ``angle_unit``
    (``"deg"`` / ``"rad"``) applies to the Euler CSV layout.

    Raises :class:`FormatError` for a missing path and for every malformed input, naming the file
    and line; :class:`ValueError` for an unknown unit argument.
    """
    _check_unit(length_unit, "length_unit", tuple(_MM_PER_UNIT))
    _check_unit(file_unit, "file_unit", tuple(_MM_PER_UNIT))
    _check_unit(angle_unit, "angle_unit", _ANGLE_UNITS)
    p = Path(path)
    if p.is_dir():
        return _read_yaml_folder(p, length_unit, file_unit or "m")
    if not p.exists():
        raise FormatError(p, None, "no such file or folder")
    if p.suffix.lower() in (".yaml", ".yml"):
        raise FormatError(p, None, "a single YAML pose file: pass the folder of the pose files "
                                   "(one station per file), or a CSV file")
    return _read_csv(p, length_unit, file_unit or "mm", angle_unit)


def format_poses_csv(poses: RobotPoses) -> str:
    """The CSV text (quaternion layout, translations in mm) that :func:`write_poses_csv` writes.

    Numbers are written with the shortest text that reads back as the same double; the quaternion
    is the unit quaternion with w >= 0.  Raises :class:`ValueError` for data the format cannot hold:
    a station count that differs from the pose count, an empty or repeated station name, one with a
    comma, a line break or leading '#', or surrounding spaces, a pose that is not a finite rigid
    transform, an unknown ``length_unit``.
    """
    _check_unit(poses.length_unit, "length_unit", tuple(_MM_PER_UNIT))
    if len(poses.stations) != len(poses.T_world_tcp):
        raise InputError(f"{len(poses.stations)} station names for {len(poses.T_world_tcp)} poses")
    seen: set[str] = set()
    out = ["# rigcal robot poses: T_world_tcp (maps TCP points into the world), translation in mm, "
           "unit quaternion w-first\n", ", ".join(QUATERNION_COLUMNS) + "\n"]
    for name, T in zip(poses.stations, poses.T_world_tcp):
        name = str(name)
        if not name or name != name.strip() or "," in name or "\n" in name or "\r" in name or name.startswith("#"):
            raise InputError(f"station name {name!r} cannot be written to a CSV pose file (it must be non-empty, "
                             "without commas, line breaks, a leading '#' or surrounding spaces)")
        if name in seen:
            raise InputError(f"station {name!r} appears twice")
        seen.add(name)
        T = check_transform(T, name=f"station {name!r}: T_world_tcp")
        t = _convert_lengths(T[:3, 3], poses.length_unit, "mm")
        q = quaternion_from_matrix(T[:3, :3]) + 0.0      # + 0.0 turns -0.0 into 0.0
        out.append(", ".join([name, *format_floats(np.concatenate([t, q]) + 0.0)]) + "\n")
    return "".join(out)


def write_poses_csv(path: PathArg, poses: RobotPoses, overwrite: bool = False) -> Path:
    """Write ``poses`` as a CSV file in the quaternion layout, translations in mm (see
    :func:`format_poses_csv`), so that ``read_poses(path, length_unit=poses.length_unit)`` gives
    them back.

    The file is written atomically; an existing file is replaced only with ``overwrite=True``
    (else :class:`FileExistsError`).  Returns the path.
    """
    return write_text_atomic(path, format_poses_csv(poses), overwrite)
