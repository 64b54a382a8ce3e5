"""Calibration target descriptions: the ``KIND:COLSxROWS:PITCH[...]`` spec strings and object points.

Spec strings (a contract shared with the CLI and the batch pipeline):

``chessboard:COLSxROWS:PITCH``
    COLS x ROWS *inner* corners, OpenCV ``patternSize=(COLS, ROWS)`` (COLS corners per row), square
    side PITCH. Point id ``r*COLS + c`` has object point ``(c*PITCH, r*PITCH, 0)``: the order of
    ``cv2.findChessboardCorners`` (row by row), so results compare with OpenCV's calibration.
``circles:COLSxROWS:PITCH``
    symmetric circle grid, COLS circles per row, ROWS rows, centre spacing PITCH; id ``r*COLS + c``
    at ``(c*PITCH, r*PITCH, 0)`` (``cv2.findCirclesGrid(..., CALIB_CB_SYMMETRIC_GRID)`` order).
``acircles:COLSxROWS:PITCH``
    asymmetric circle grid in OpenCV's layout (``CALIB_CB_ASYMMETRIC_GRID``, e.g. OpenCV's
    ``acircles_pattern.png`` is ``acircles:4x11:PITCH``): COLS circles per row, ROWS rows, odd rows
    shifted by half a row step. PITCH is OpenCV's ``squareSize``: the distance between adjacent
    rows, which is also *half* the centre distance of two neighbours in the same row (nearest
    neighbours, on the diagonal, are ``sqrt(2)*PITCH`` apart). Id ``r*COLS + c`` has object point
    ``((2*c + r % 2) * PITCH, r * PITCH, 0)`` — the formula of OpenCV's calibration sample
    (samples/cpp/calibration.cpp, ``calcChessboardCorners``, ASYMMETRIC_CIRCLES_GRID).
``charuco:COLSxROWS:SQUARE:MARKER:DICT``
    ChArUco board of COLS x ROWS *squares*, i.e. ``cv2.aruco.CharucoBoard((COLS, ROWS), SQUARE,
    MARKER, cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT))``; its ``(COLS-1)*(ROWS-1)`` inner
    corners carry OpenCV's ChArUco corner ids ``r*(COLS-1) + c`` with object point
    ``((c+1)*SQUARE, (r+1)*SQUARE, 0)`` (``CharucoBoard.getChessboardCorners()``: origin at the
    board's outer corner).

All targets lie in the z = 0 plane of the target frame; x grows along a row (with the id), y
along a column, and z = x cross y points *into* the target, away from a camera that sees its
printed side (OpenCV's chessboard convention: such a camera gets a positive-z translation and
the target's z axis points away from it). See :mod:`rigcal.detect.circles` for the frame of a
circle grid with a large origin dot.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

from rigcal.errors import InputError

KINDS = ("chessboard", "circles", "acircles", "charuco")
_SIZE = re.compile(r"^\s*(\d+)\s*[xX]\s*(\d+)\s*$")


def _num(x: float) -> str:
    """Shortest text that reads back as the same float (30.0 -> '30', 36.195 -> '36.195')."""
    s = repr(float(x))
    return s[:-2] if s.endswith(".0") else s


@lru_cache(maxsize=None)
def aruco_dictionary_names() -> dict[str, str]:
    """Upper-case name -> OpenCV attribute name of every predefined ArUco dictionary in cv2.aruco."""
    return {n.upper(): n for n in dir(cv2.aruco) if n.startswith("DICT_")}


def _dictionary_size(name: str) -> int:
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, aruco_dictionary_names()[name]))
    return int(d.bytesList.shape[0])



#: the largest number of corners / circles / squares a side of a target may have (real boards have tens;
#: a typo such as 100000x100000 would otherwise build 10^10 target points)
MAX_PATTERN_SIDE = 1000

@dataclass(frozen=True)
class PatternSpec:
    """A calibration target; see the module docstring for each kind's layout and ids."""

    kind: str            # "chessboard" | "circles" | "acircles" | "charuco"
    cols: int
    rows: int
    pitch: float         # square size / circle spacing / ChArUco square size (target units)
    marker: float | None = None     # ChArUco marker side
    dictionary: str | None = None   # ChArUco dictionary name, e.g. "DICT_6X6_250"

    def __post_init__(self) -> None:
        problem = self._problem()
        if problem:
            raise InputError(f"bad pattern '{self._text()}': {problem}")
        object.__setattr__(self, "cols", int(self.cols))
        object.__setattr__(self, "rows", int(self.rows))
        object.__setattr__(self, "pitch", float(self.pitch))
        if self.kind == "charuco":
            object.__setattr__(self, "marker", float(self.marker))
            object.__setattr__(self, "dictionary", str(self.dictionary).upper())

    # -- validation ---------------------------------------------------------------------------
    def _problem(self) -> str:
        """'' if the spec is valid, else what is wrong (one line)."""
        if self.kind not in KINDS:
            return f"unknown kind '{self.kind}' (expected one of {', '.join(KINDS)})"
        if isinstance(self.cols, bool) or isinstance(self.rows, bool) or \
                int(self.cols) != self.cols or int(self.rows) != self.rows:
            return f"size must be two integers COLSxROWS, got {self.cols}x{self.rows}"
        least = {"chessboard": 3, "circles": 2, "acircles": 2, "charuco": 3}[self.kind]
        what = "squares" if self.kind == "charuco" else ("inner corners" if self.kind == "chessboard"
                                                          else "circles")
        if self.cols < least or self.rows < least:
            return f"size {self.cols}x{self.rows}: need at least {least}x{least} {what}"
        if self.cols > MAX_PATTERN_SIDE or self.rows > MAX_PATTERN_SIDE:
            return f"size {self.cols}x{self.rows}: at most {MAX_PATTERN_SIDE} {what} a side"
        if not _positive(self.pitch):
            return f"pitch must be a positive number, got {self.pitch}"
        if self.kind != "charuco":
            if self.marker is not None or self.dictionary is not None:
                return f"marker and dictionary apply only to charuco, not to {self.kind}"
            return ""
        if self.marker is None or not _positive(self.marker):
            return f"marker side must be a positive number, got {self.marker}"
        if float(self.marker) >= float(self.pitch):
            return f"marker side {_num(self.marker)} must be smaller than the square side {_num(self.pitch)}"
        name = str(self.dictionary).upper() if self.dictionary is not None else ""
        if name not in aruco_dictionary_names():
            return f"unknown ArUco dictionary '{self.dictionary}' (e.g. DICT_6X6_250)"
        need = (self.cols * self.rows) // 2
        have = _dictionary_size(name)
        if need > have:
            return f"a {self.cols}x{self.rows} board needs {need} markers but {name} has only {have}"
        return ""

    def _text(self) -> str:
        parts = [str(self.kind), f"{self.cols}x{self.rows}", _maybe_num(self.pitch)]
        if self.kind == "charuco" or self.marker is not None or self.dictionary is not None:
            parts += [_maybe_num(self.marker), str(self.dictionary)]
        return ":".join(parts)

    def __str__(self) -> str:
        """The spec string back, e.g. ``chessboard:9x6:30``; ``parse_pattern(str(s)) == s``."""
        return self._text()

    # -- points -------------------------------------------------------------------------------
    @property
    def n_points(self) -> int:
        """Number of points of the whole target (inner corners for ChArUco)."""
        if self.kind == "charuco":
            return (self.cols - 1) * (self.rows - 1)
        return self.cols * self.rows

    @property
    def grid_shape(self) -> tuple[int, int]:
        """(columns, rows) of the point grid: ids run ``r*columns + c``."""
        if self.kind == "charuco":
            return self.cols - 1, self.rows - 1
        return self.cols, self.rows

    @property
    def point_spacing(self) -> float:
        """Distance of nearest neighbouring points on the target (target units)."""
        return self.pitch * (math.sqrt(2.0) if self.kind == "acircles" else 1.0)

    def object_points(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """(ids (n,), xyz (n, 3)) of the whole target, z = 0; see the module docstring."""
        return _object_points(self)


def _object_points(spec: PatternSpec) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    nc, nr = spec.grid_shape
    r, c = np.divmod(np.arange(nc * nr, dtype=np.int64), nc)
    xyz = np.zeros((nc * nr, 3))
    if spec.kind == "acircles":
        xyz[:, 0] = (2 * c + r % 2) * spec.pitch
        xyz[:, 1] = r * spec.pitch
    elif spec.kind == "charuco":
        xyz[:, 0] = (c + 1) * spec.pitch
        xyz[:, 1] = (r + 1) * spec.pitch
    else:
        xyz[:, 0] = c * spec.pitch
        xyz[:, 1] = r * spec.pitch
    return np.arange(nc * nr, dtype=np.int64), xyz


def _positive(x: object) -> bool:
    try:
        v = float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return False
    return math.isfinite(v) and v > 0


def _maybe_num(x: object) -> str:
    try:
        return _num(float(x))  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return str(x)


def _parse_number(text: str, what: str, spec_text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise InputError(f"bad pattern '{spec_text}': {what} '{text}' is not a number") from None
    return v


def parse_pattern(text: str) -> PatternSpec:
    """Parse a spec string (module docstring) into a :class:`PatternSpec`.

    Raises ``ValueError`` with a one-line message naming the spec and what is wrong.
    """
    spec_text = str(text).strip()
    shown = spec_text.replace("\n", " ").replace("\r", " ")
    fields = [f.strip() for f in spec_text.split(":")]
    kind = fields[0].lower()
    if kind not in KINDS:
        raise InputError(f"bad pattern '{shown}': unknown kind '{fields[0]}' "
                         f"(expected one of {', '.join(KINDS)})")
    n_fields = 5 if kind == "charuco" else 3
    form = ("charuco:COLSxROWS:SQUARE:MARKER:DICT" if kind == "charuco" else f"{kind}:COLSxROWS:PITCH")
    if len(fields) != n_fields:
        raise InputError(f"bad pattern '{shown}': expected {form} ({n_fields} fields separated by ':'), "
                         f"got {len(fields)}")
    m = _SIZE.match(fields[1])
    if not m:
        raise InputError(f"bad pattern '{shown}': size '{fields[1]}' is not COLSxROWS (e.g. 9x6)")
    cols, rows = int(m.group(1)), int(m.group(2))
    pitch = _parse_number(fields[2], "square size" if kind in ("chessboard", "charuco") else "spacing", shown)
    marker = dictionary = None
    if kind == "charuco":
        marker = _parse_number(fields[3], "marker side", shown)
        dictionary = fields[4]
    try:
        return PatternSpec(kind, cols, rows, pitch, marker, dictionary)
    except ValueError as e:
        # re-word with the text the user typed
        reason = str(e).split("': ", 1)[-1]
        raise InputError(f"bad pattern '{shown}': {reason}") from None
