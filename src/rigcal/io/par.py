"""HH ``.par`` calibration files (Heiko Hirschmueller's format, as written by DLR CalLab).

Source: the DLR CalLab manual, "OPERATION: OUTPUT -- HH FORMAT".  A ``.par`` file is a list of
``key=value`` lines; ``#`` starts a comment; values are numbers or bracketed matrices with rows
separated by ``;``.  The manual's example::

    # Stereo camera calibration parameters -- DLR CalLab
    left.A=[582.967047 1.085273 351.518722; 0.000000 637.142179 270.907065; 0.000000 0.000000 1.000000]
    left.k2=0.144080
    left.k1=-0.380399
    R=[0.934101 -0.021456 0.356364; 0.021107 0.999765 0.004870; -0.356385 0.002973 0.934335]
    T=[112.851588 -1.714460 31.111203]
    right.A=[...]
    right.k2=...
    right.k1=...
    video.width=720
    video.height=576

    Rc=[...]
    Tc=[10.214825 -65.220227 -28.727763]

Meaning of the keys:

* ``left.A`` = ``[fx skew cx; 0 fy cy; 0 0 1]`` of the left/upper/0 camera (skew in pixels, as in
  rigcal's :class:`~rigcal.camera.CameraModel`); ``right.A`` the same for the right/lower/1 camera.
* ``<cam>.k1`` radial 3rd order, ``<cam>.k2`` radial 5th order, ``<cam>.k3`` radial 7th order; every
  other estimated term has its own key: ``p1``, ``p2`` (decentering 2nd order), ``p3`` (decentering
  4th order), ``s1``, ``s3`` (thin prism 2nd order), ``s2``, ``s4`` (thin prism 4th order), all with
  the meaning of DESIGN section 3 (Weng et al. 1992).
* ``R`` is the rotation of camright->camleft and ``T`` the translation of camleft->camright, so
  ``p_right = R (p_left - T)`` (``T`` is the right camera's centre in left-camera coordinates).
* ``Rc``, ``Tc`` are camleft->TCP: ``p_camleft = Rc p_tcp + Tc``.
  (The manual: "A->B moves the A reference frame to the B reference frame and, at the same time,
  transforms points in the B reference frame into themselves in the A reference frame".)
* ``video.width``, ``video.height``: the image size.  The format has one size for both cameras;
  when the right camera's differs, this module also writes (and reads) ``right.width`` and
  ``right.height``.

Relation to rigcal's poses (``T_a_b`` maps frame-b points into frame a):

* ``T_cam1_cam0`` with ``p1 = R10 p0 + t10``.  Comparing with ``p_right = R p_left - R T`` gives
  ``R = R10`` and ``R T = -t10``, i.e. ``T = -R10^T t10``; back: ``t10 = -R T``.
* ``T_cam0_tcp`` with ``p_cam0 = R p_tcp + t`` is exactly ``Rc``, ``Tc``.

Numbers are written with the shortest text that re-reads to the same double (the manual shows 6
decimals, which would lose precision).  Pixels: (0, 0) is the centre of the upper-left pixel.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rigcal.camera import DISTORTION_TERMS, CameraModel
from rigcal.errors import FormatError, InputError
from rigcal.geometry import check_transform
from rigcal.io.numbers import NumberError, format_float, format_floats, parse_floats
from rigcal.io.textfile import read_lines, write_texts_atomic

PathArg = str | PathLike[str]
Array = NDArray[np.float64]

CAMERA_PREFIXES: tuple[str, str] = ("left", "right")
#: distortion keys in the order they are written (the manual writes k2 before k1)
_COEFF_ORDER: tuple[str, ...] = ("k2", "k1", "k3", "p1", "p2", "p3", "s1", "s2", "s3", "s4")
_TERM_OF = {p: t for t, ps in DISTORTION_TERMS.items() for p in ps}
_KEY_LINE = re.compile(r"\s*([A-Za-z_][A-Za-z0-9_.]*)\s*=\s*(.*?)\s*")
_MONTHS = ("Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec")
#: how far a read rotation may be from orthonormal (the manual's 6 decimals give ~1e-6)
_ROTATION_TOL = 1e-4


@dataclass
class ParFile:
    """Contents of a ``.par`` file in rigcal's terms.

    ``cameras``: one or two :class:`CameraModel` (named ``left``, ``right``) with the distortion
    terms inferred from the keys present; ``T_cam1_cam0`` from ``R``, ``T`` and ``T_cam0_tcp`` from
    ``Rc``, ``Tc`` (None when absent); ``extra``: keys this module does not know, with their raw
    values; ``comments``: the comment lines' texts.
    """

    cameras: list[CameraModel]
    T_cam1_cam0: Array | None = None
    T_cam0_tcp: Array | None = None
    extra: dict[str, str] = field(default_factory=dict)
    comments: list[str] = field(default_factory=list)


# --------------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------------

def _matrix(M: ArrayLike) -> str:
    M = np.atleast_2d(np.asarray(M, dtype=float))
    return "[" + "; ".join(" ".join(format_floats(row)) for row in M) + "]"


def _created() -> str:
    t = time.localtime()
    return f"{t.tm_mday:02d}-{_MONTHS[t.tm_mon - 1]}-{t.tm_year} {t.tm_hour:02d}:{t.tm_min:02d}"


def _camera_lines(prefix: str, cam: CameraModel) -> list[str]:
    lines = [f"{prefix}.A={_matrix(cam.K)}"]
    lines += [f"{prefix}.{p}={format_float(cam.distortion[p])}" for p in _COEFF_ORDER if p in cam.distortion]
    return lines


def _check_finite(cam: CameraModel, index: int) -> None:
    values = list(cam.params) + [cam.width, cam.height]
    if not np.all(np.isfinite(values)):
        raise InputError(f"camera {index} ({cam.name}) has non-finite parameters")
    if cam.width <= 0 or cam.height <= 0:
        raise InputError(f"camera {index} ({cam.name}) has image size {cam.width}x{cam.height}")


def format_par(cameras: Sequence[CameraModel], T_cam1_cam0: ArrayLike | None = None,
               T_cam0_tcp: ArrayLike | None = None, comment: str = "") -> str:
    """The text of a ``.par`` file (layout and meaning: module docstring).

    ``cameras[0]`` is written as ``left``, ``cameras[1]`` as ``right``; with more than two cameras
    the rest is left out and a header comment says so.  Raises :class:`ValueError` for input the
    format cannot hold.
    """
    cameras = list(cameras)
    if not cameras:
        raise InputError("no camera to write")
    for i, cam in enumerate(cameras[:2]):
        _check_finite(cam, i)
    if T_cam1_cam0 is not None and len(cameras) < 2:
        raise InputError("T_cam1_cam0 given for a single camera")
    stereo = len(cameras) >= 2
    head = [f"# {'Stereo camera' if stereo else 'Camera'} calibration parameters -- rigcal",
            f"# Created: {_created()}."]
    head += [f"# {line}".rstrip() for line in comment.splitlines()]
    if len(cameras) > 2:
        head.append(f"# Note: the rig has {len(cameras)} cameras, but the HH format is stereo: only "
                    f"cameras 0 ({cameras[0].name}) and 1 ({cameras[1].name}) are written.")
    head.append("# Conventions: p_right = R (p_left - T); p_left = Rc p_tcp + Tc; "
                "pixel (0,0) = centre of the upper-left pixel.")
    body = _camera_lines("left", cameras[0])
    if stereo:
        if T_cam1_cam0 is not None:
            T10 = check_transform(T_cam1_cam0, name="T_cam1_cam0")
            R10, t10 = T10[:3, :3], T10[:3, 3]
            body += [f"R={_matrix(R10)}", f"T={_matrix(-R10.T @ t10)}"]
        else:
            head.append("# The relative pose of the cameras (R, T) is not known.")
        body += _camera_lines("right", cameras[1])
    body += [f"video.width={int(cameras[0].width)}", f"video.height={int(cameras[0].height)}"]
    if stereo and (cameras[1].width, cameras[1].height) != (cameras[0].width, cameras[0].height):
        head.append("# The right camera's image size differs: it is given by right.width, right.height.")
        body += [f"right.width={int(cameras[1].width)}", f"right.height={int(cameras[1].height)}"]
    if T_cam0_tcp is not None:
        Tc = check_transform(T_cam0_tcp, name="T_cam0_tcp")
        body += ["", f"Rc={_matrix(Tc[:3, :3])}", f"Tc={_matrix(Tc[:3, 3])}"]
    return "\n".join(head + body) + "\n"


def write_par(path: PathArg, cameras: Sequence[CameraModel], T_cam1_cam0: ArrayLike | None = None,
              T_cam0_tcp: ArrayLike | None = None, comment: str = "", overwrite: bool = False) -> Path:
    """Write an HH ``.par`` file (see :func:`format_par`) atomically.

    ``T_cam1_cam0`` maps cam0 points into cam1 (written as ``R``, ``T``); ``T_cam0_tcp`` maps TCP
    points into cam0 (written as ``Rc``, ``Tc``).  An existing file is replaced only with
    ``overwrite=True`` (else :class:`FileExistsError`); a failure leaves nothing behind.
    """
    return write_texts_atomic([(path, format_par(cameras, T_cam1_cam0, T_cam0_tcp, comment))], overwrite)[0]


# --------------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------------

def _parse_value(path: Path, line: int, key: str, text: str) -> Array:
    """A scalar or a bracketed matrix as a 2-D array (a scalar is 1x1)."""
    if text.startswith("["):
        if not text.endswith("]"):
            raise FormatError(path, line, f"{key}: a matrix must end with ']'")
        rows = [r.replace(",", " ").split() for r in text[1:-1].split(";")]
        rows = [r for r in rows if r]
        if not rows:
            raise FormatError(path, line, f"{key}: empty matrix")
        if len({len(r) for r in rows}) != 1:
            raise FormatError(path, line, f"{key}: rows of different lengths "
                                          f"({', '.join(str(len(r)) for r in rows)})")
        tokens = [t for r in rows for t in r]
        shape = (len(rows), len(rows[0]))
    else:
        tokens = text.split()
        if len(tokens) != 1:
            raise FormatError(path, line, f"{key}: expected one number or a [matrix], "
                                          f"found {len(tokens)} fields")
        shape = (1, 1)
    try:
        return parse_floats(tokens).reshape(shape)
    except NumberError as e:
        raise FormatError(path, line, f"{key}: {e.reason}") from None


def _shaped(path: Path, line: int, key: str, value: Array, shape: tuple[int, ...]) -> Array:
    if shape == (3,):
        if value.size != 3 or 1 not in value.shape:
            raise FormatError(path, line, f"{key}: expected a 3-vector, found a "
                                          f"{value.shape[0]}x{value.shape[1]} matrix")
        return value.reshape(3)
    if value.shape != shape:
        want = "a number" if shape == (1, 1) else f"a {shape[0]}x{shape[1]} matrix"
        got = "a number" if value.shape == (1, 1) else f"a {value.shape[0]}x{value.shape[1]} matrix"
        raise FormatError(path, line, f"{key}: expected {want}, found {got}")
    return value


def _rotation(path: Path, line: int, key: str, R: Array) -> Array:
    """The rotation nearest to ``R`` (the file's rounding removed); error when ``R`` is not one."""
    err = np.abs(R.T @ R - np.eye(3)).max()
    if err > _ROTATION_TOL or np.linalg.det(R) <= 0:
        raise FormatError(path, line, f"{key} is not a rotation matrix (orthonormality error {err:.1e}, "
                                      f"det {np.linalg.det(R):.4f})")
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt


def read_par(path: PathArg) -> ParFile:
    """Read an HH ``.par`` file (module docstring) into a :class:`ParFile`.

    Key order, blank lines, comments and spaces around ``=`` do not matter; unknown keys land in
    ``ParFile.extra``.  Read rotations are projected onto the nearest rotation matrix (removing the
    rounding of files with few decimals).  Malformed input raises :class:`FormatError` with the line:
    a line without ``=``, a repeated key, a value that is not a number, a matrix of the wrong shape,
    a non-rotation ``R``/``Rc``, ``R`` without ``T`` (or ``Rc`` without ``Tc``), a missing
    ``left.A`` or ``video.width``/``video.height``.
    """
    path = Path(path)
    lines = read_lines(path)
    values: dict[str, tuple[int, Array]] = {}
    extra: dict[str, str] = {}
    comments: list[str] = []
    seen: dict[str, int] = {}
    known_cam_keys = {"A", "width", "height", *_TERM_OF}
    for number, raw in enumerate(lines, start=1):
        content, hash_, comment = raw.partition("#")
        if hash_:
            comments.append(comment.strip())
        if not content.strip():
            continue
        m = _KEY_LINE.fullmatch(content)
        if m is None:
            raise FormatError(path, number, f"expected 'key=value', found {content.strip()[:40]!r}")
        key, text = m.groups()
        if key in seen:
            raise FormatError(path, number, f"{key} is given twice (first at line {seen[key]})")
        seen[key] = number
        prefix, _, name = key.partition(".")
        if key in ("R", "T", "Rc", "Tc", "video.width", "video.height") or (
                prefix in CAMERA_PREFIXES and name in known_cam_keys):
            if not text:
                raise FormatError(path, number, f"{key} has no value")
            values[key] = (number, _parse_value(path, number, key, text))
        else:
            extra[key] = text

    def get(key: str, shape: tuple[int, ...]) -> Array | None:
        if key not in values:
            return None
        line, v = values[key]
        return _shaped(path, line, key, v, shape)

    def get_int(key: str) -> int | None:
        if key not in values:
            return None
        line, v = values[key]
        v = _shaped(path, line, key, v, (1, 1))[0, 0]
        if v != int(v) or v <= 0:
            raise FormatError(path, line, f"{key} must be a positive integer, found {format_float(v)}")
        return int(v)

    width, height = get_int("video.width"), get_int("video.height")
    for key, v in (("video.width", width), ("video.height", height)):
        if v is None:
            raise FormatError(path, None, f"missing {key} (the image size)")

    cameras: list[CameraModel] = []
    for prefix in CAMERA_PREFIXES:
        keys = [k for k in values if k.startswith(prefix + ".")]
        if not keys:
            if prefix == "left":
                raise FormatError(path, None, "missing left.A (the left camera's matrix)")
            continue
        A = get(f"{prefix}.A", (3, 3))
        if A is None:
            raise FormatError(path, values[keys[0]][0], f"{keys[0]} given but {prefix}.A is missing")
        line_A = values[f"{prefix}.A"][0]
        scale = max(1.0, np.abs(A).max())
        if (np.abs(A[[1, 2, 2], [0, 0, 1]]).max() > 1e-9 * scale) or abs(A[2, 2] - 1.0) > 1e-9:
            raise FormatError(path, line_A, f"{prefix}.A is not a camera matrix [fx skew cx; 0 fy cy; 0 0 1]")
        coeffs = {p: get(f"{prefix}.{p}", (1, 1)) for p in _TERM_OF}
        coeffs = {p: float(v[0, 0]) for p, v in coeffs.items() if v is not None}
        terms = {_TERM_OF[p] for p in coeffs}
        if "decentering4" in terms:
            terms.add("decentering2")        # p3 scales the p1/p2 term: they are there (possibly 0)
        w = get_int(f"{prefix}.width") or width
        h = get_int(f"{prefix}.height") or height
        try:
            cam = CameraModel(width=w, height=h, fx=float(A[0, 0]), fy=float(A[1, 1]), cx=float(A[0, 2]),
                              cy=float(A[1, 2]), skew=float(A[0, 1]), terms=tuple(terms),
                              distortion=coeffs, name=prefix)
        except ValueError as e:
            raise FormatError(path, line_A, f"{prefix} camera: {e}") from None
        cameras.append(cam)

    def pose(rkey: str, tkey: str) -> Array | None:
        R, t = get(rkey, (3, 3)), get(tkey, (3,))
        if R is None and t is None:
            return None
        if R is None or t is None:
            have, miss = (rkey, tkey) if t is None else (tkey, rkey)
            raise FormatError(path, values[have][0], f"{have} given without {miss}")
        T = np.eye(4)
        T[:3, :3] = _rotation(path, values[rkey][0], rkey, R)
        T[:3, 3] = t
        return T

    T_rl = pose("R", "T")
    if T_rl is not None:
        if len(cameras) < 2:
            raise FormatError(path, values["R"][0], "R and T relate two cameras, but there is no right.A")
        R = T_rl[:3, :3]
        T_rl[:3, 3] = -R @ T_rl[:3, 3]       # t10 = -R T  (p_right = R (p_left - T))
    return ParFile(cameras=cameras, T_cam1_cam0=T_rl, T_cam0_tcp=pose("Rc", "Tc"), extra=extra,
                   comments=comments)
