"""OpenCV camera files: the YAML and JSON that ``cv2.FileStorage`` writes and reads (write and read).

Format (OpenCV, "XML/YAML/JSON file storages", https://docs.opencv.org/4.x/da/d56/classcv_1_1FileStorage.html,
and the files its samples write): a YAML file starts with the directive ``%YAML:1.0`` (OpenCV 5 writes
``%YAML 1.2``; both are read) and ``---``; a matrix is a mapping tagged ``!!opencv-matrix`` with
``rows``, ``cols``, ``dt`` (``d`` = double) and ``data`` (row-major).  In JSON the same matrix is an
object with ``"type_id": "opencv-matrix"``.  rigcal writes these files as text and they are read back
by ``cv2.FileStorage`` (tested).

Layouts written
---------------
One camera (a single-camera model, or one camera chosen from a rig), the keys of OpenCV's ``calibration`` sample
(``out_camera_data.yml``)::

    camera_name: "left"                 (rigcal's name; ignored by OpenCV's samples)
    image_width, image_height           integers
    camera_matrix                       3x3 [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]
    distortion_coefficients             1x5  (k1, k2, p1, p2, k3), or
                                        1x12 (k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4) with
                                        k4 = k5 = k6 = 0 when a thin prism term is used; 1x8 or
                                        1x12 for the rational model (k4..k6 nonzero)
    distortion_model: "fisheye"         only for a kb4 camera: then distortion_coefficients is
                                        1x4 (k1, k2, k3, k4), cv2.fisheye's vector

A rig (several cameras, none chosen): ``camera_count: N`` and, for every camera i = 0 .. N-1
(rig order, i = 0 is rigcal's rig frame ``cam0``), the same keys suffixed with ``_<i>``:
``camera_name_<i>``, ``image_width_<i>``, ``image_height_<i>``, ``camera_matrix_<i>``,
``distortion_coefficients_<i>``, and for i >= 1 ``R_<i>`` (3x3) and ``T_<i>`` (3x1): OpenCV's stereo
convention (``stereoCalibrate``: ``p_i = R p_0 + T``), i.e. rigcal's ``T_cam_cam0[i]``.

OpenCV's coefficients k1, k2, k3, p1, p2, s1..s4 are rigcal's of the same names (rigcal.camera).
rigcal's p3 (decentering4) has no OpenCV counterpart, and ``cv2.projectPoints`` /
``cv2.undistortPoints`` ignore ``K[0,1]`` (checked with OpenCV 5.1: a skew of 5 px moves no
projected point), so a model with skew or p3 is refused by :mod:`rigcal.io.exporters` unless
approximated; this module only formats models that OpenCV can hold.

Layouts read (:func:`read_opencv`)
----------------------------------
* the single-camera layout above, also with ``K`` / ``D`` or ``cameraMatrix`` / ``distCoeffs`` as
  the key names, and the image size as ``image_width`` / ``image_height``, ``width`` / ``height``
  or ``image_size`` / ``imageSize`` ([w, h]);
* the rig layout above;
* the ``stereo_calib`` sample's files: ``intrinsics.yml`` with ``M1``, ``D1``, ``M2``, ``D2`` (and
  ``R``, ``T`` when they are in the same file, or from ``extrinsics.yml`` passed as
  ``extrinsics``).  That sample writes no image size: pass ``image_size``.

Distortion vectors of 4, 5, 8, 12 or 14 coefficients are read; nonzero k4..k6 give rigcal's
``rational`` model; tauX, tauY (the tilted sensor) have no rigcal equivalent and are refused.  A
``distortion_model`` of ``fisheye`` or ``equidistant`` marks cv2.fisheye's 4 coefficients (rigcal's
``kb4``).  A distortion term is
switched on when one of its coefficients is nonzero.  A nonzero ``K[0,1]`` is read as rigcal's skew
(what the matrix means, although OpenCV's own functions ignore it).  Anything malformed raises
:class:`~rigcal.errors.FormatError` with the file and, where known, the line.

The YAML reader and the number formatting are shared with the Kalibr and ROS formats and live in the
private :mod:`rigcal.io._yaml`; the distortion vector (shared with mrcal, ROS and Kalibr) in
:mod:`rigcal.io._distortion`.
"""

from __future__ import annotations

import re
from os import PathLike
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from rigcal.camera import CameraModel
from rigcal.errors import FormatError, InputError
from rigcal.geometry import check_rotation_matrix
from rigcal.io._distortion import camera_from_fisheye, camera_from_opencv, opencv_vector
from rigcal.io._yaml import as_floats, as_int, flow_list, load_yaml, quoted, where
from rigcal.io.textfile import read_text
from rigcal.jsontext import parse_json
from rigcal.result import ModelSet

PathArg = str | PathLike[str]
Array = NDArray[np.float64]


# ============================================================================================
# writing
# ============================================================================================

def opencv_distortion(camera: CameraModel) -> list[float]:
    """OpenCV's distortion vector of ``camera``: 5 coefficients, 8 for the rational model, 12 when thin
    prism is used; cv2.fisheye's 4 for a kb4 camera (:func:`rigcal.io._distortion.opencv_vector`).

    Raises ValueError when the model holds something OpenCV cannot (p3 or skew nonzero, a model
    OpenCV has not).
    """
    if camera.skew != 0.0:
        raise InputError(f"camera {camera.name!r}: skew {camera.skew} cannot be written to OpenCV")
    try:
        return opencv_vector(camera, "opencv")[1]
    except InputError as e:
        raise InputError(f"{e} (OpenCV)") from None


def _yaml_matrix(key: str, M: Array) -> str:
    M = np.atleast_2d(np.asarray(M, dtype=float))
    return (f"{key}: !!opencv-matrix\n   rows: {M.shape[0]}\n   cols: {M.shape[1]}\n   dt: d\n"
            f"   data: {flow_list(M.ravel().tolist())}\n")


def _json_matrix(M: Array) -> dict:
    M = np.atleast_2d(np.asarray(M, dtype=float))
    return {"type_id": "opencv-matrix", "rows": int(M.shape[0]), "cols": int(M.shape[1]), "dt": "d",
            "data": M.ravel().tolist()}


def _entries(cameras: Sequence[CameraModel], names: Sequence[str],
             T_cam_cam0: Sequence[Array] | None) -> list[tuple[str, Any]]:
    """Ordered (key, value) pairs; a value is a str (string), int, or ndarray (matrix)."""
    out: list[tuple[str, Any]] = []
    rig = T_cam_cam0 is not None
    if not rig and len(cameras) != 1:
        raise InputError("the single-camera layout holds one camera")
    if rig:
        out.append(("camera_count", len(cameras)))
    for i, cam in enumerate(cameras):
        sfx = f"_{i}" if rig else ""
        D = np.array([opencv_distortion(cam)])
        out += [(f"camera_name{sfx}", str(names[i])), (f"image_width{sfx}", int(cam.width)),
                (f"image_height{sfx}", int(cam.height)), (f"camera_matrix{sfx}", cam.K)]
        if cam.model == "kb4":
            out.append((f"distortion_model{sfx}", "fisheye"))
        out.append((f"distortion_coefficients{sfx}", D))
        if rig and i > 0:
            T = np.asarray(T_cam_cam0[i], dtype=float)
            out += [(f"R{sfx}", T[:3, :3]), (f"T{sfx}", T[:3, 3:4])]
    return out


def _real(x: float) -> str:
    """A float as cv2.FileStorage reads it back as a real (``1.`` rather than ``1``, an int)."""
    t = repr(float(x))
    return t if any(c in t for c in ".en") else t + "."


def essential_fundamental(K0: Array, K1: Array, T_1_0: Array) -> tuple[Array, Array]:
    """``(E, F)`` of a camera pair in cv2.stereoCalibrate's convention: ``T_1_0`` maps camera 0's points
    into camera 1's (``p1 = R p0 + t``), ``E = [t]_x R`` and ``F = K1^-T E K0^-1``, so that
    ``x1^T F x0 = 0`` for the undistorted pixels ``x0``, ``x1`` of one point."""
    R, t = T_1_0[:3, :3], T_1_0[:3, 3]
    tx = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    E = tx @ R
    F = np.linalg.inv(K1).T @ E @ np.linalg.inv(K0)
    return E, F


def format_opencv(cameras: Sequence[CameraModel], names: Sequence[str],
                  T_cam_cam0: Sequence[Array] | None = None, style: str = "yaml",
                  extra: Sequence[tuple[str, Any]] = ()) -> str:
    """The text of an OpenCV file (module docstring): one camera, or a rig when ``T_cam_cam0`` is given.

    ``style`` is ``"yaml"`` (``%YAML:1.0``) or ``"json"``.  Numbers are written with the shortest
    text that re-reads to the same double.  ``extra``: more ``(key, value)`` entries after the cameras'
    (a value a str, int, float or matrix), e.g. what OpenCV's calibration sample writes beside the camera
    (:func:`opencv_sample_entries`).
    """
    entries = _entries(cameras, names, T_cam_cam0) + list(extra)
    for k, v in entries:
        if isinstance(v, np.ndarray) and not np.all(np.isfinite(v)):
            raise InputError(f"{k} has non-finite values")
    if style == "yaml":
        parts = ["%YAML:1.0\n---\n"]
        for k, v in entries:
            if isinstance(v, np.ndarray):
                parts.append(_yaml_matrix(k, v))
            elif isinstance(v, str):
                parts.append(f"{k}: {quoted(v)}\n")
            elif isinstance(v, float):
                parts.append(f"{k}: {_real(v)}\n")
            else:
                parts.append(f"{k}: {int(v)}\n")
        return "".join(parts)
    if style == "json":
        body = []
        for k, v in entries:
            if isinstance(v, np.ndarray):
                m = _json_matrix(v)
                data = flow_list(m["data"], indent=13)
                body.append(f'    {quoted(k)}: {{\n        "type_id": "opencv-matrix",\n'
                            f'        "rows": {m["rows"]},\n        "cols": {m["cols"]},\n'
                            f'        "dt": "d",\n        "data": {data}\n    }}')
            elif isinstance(v, str):
                body.append(f"    {quoted(k)}: {quoted(v)}")
            elif isinstance(v, float):
                body.append(f"    {quoted(k)}: {_real(v)}")
            else:
                body.append(f"    {quoted(k)}: {int(v)}")
        return "{\n" + ",\n".join(body) + "\n}\n"
    raise InputError(f"unknown OpenCV style {style!r} (yaml or json)")


# ============================================================================================
# reading
# ============================================================================================

#: ``distortion_model`` values that mark cv2.fisheye's (k1, k2, k3, k4)
FISHEYE_NAMES = ("fisheye", "equidistant")

_CAMERA_KEYS = (("camera_matrix", "distortion_coefficients"), ("K", "D"), ("cameraMatrix", "distCoeffs"))


def parse_opencv_text(path: PathArg, text: str) -> Any:
    """The tree of an OpenCV YAML or JSON file (JSON when the first character is ``{``)."""
    body = text.lstrip("\ufeff")
    if body.lstrip().startswith("{"):
        return parse_json(path, body, "camera file")
    return load_yaml(path, body, opencv_directive=True)


def read_matrix(tree: Any, key: str, path: PathArg, text: str, shape: tuple[int, ...] | None = None
                ) -> Array | None:
    """Matrix ``key`` of an OpenCV tree (None when absent): ``!!opencv-matrix`` / ``type_id``, or a
    plain list of numbers (then shaped to ``shape`` when given)."""
    if key not in tree:
        return None
    v = tree[key]
    line = where(tree, key, text)
    if isinstance(v, dict):
        tagged = (getattr(v, "tag", "").endswith("opencv-matrix") or v.get("type_id") == "opencv-matrix")
        if not tagged and not {"rows", "cols", "data"} <= set(v):
            raise FormatError(path, line, f"{key}: not a matrix (expected !!opencv-matrix with rows, cols, "
                                          f"dt, data)")
        for need in ("rows", "cols", "data"):
            if need not in v:
                raise FormatError(path, line, f"{key}: the matrix has no {need!r}")
        rows = as_int(v["rows"], path, line, f"{key}.rows", 0)
        cols = as_int(v["cols"], path, line, f"{key}.cols", 0)
        dt = str(v.get("dt", "d"))
        ch = re.match(r"\s*(\d*)", dt).group(1)
        channels = int(ch) if ch else 1
        data = as_floats(v["data"], path, line, f"{key}.data")
        if data.size != rows * cols * channels:
            raise FormatError(path, line, f"{key}: {data.size} data values for a {rows}x{cols} matrix"
                                          + (f" of {channels} channels" if channels > 1 else ""))
        if channels != 1:
            raise FormatError(path, line, f"{key}: a {channels}-channel matrix (dt {dt!r}) is not a camera "
                                          f"parameter")
        M = data.reshape(rows, cols)
    else:
        data = as_floats(v, path, line, key)
        M = data.reshape(1, -1)
    if shape is not None:
        if M.size != int(np.prod(shape)):
            raise FormatError(path, line, f"{key}: expected {'x'.join(map(str, shape))} values, found "
                                          f"{'x'.join(map(str, M.shape))}")
        M = M.reshape(shape)
    return M


def _size(tree: Any, sfx: str, path: PathArg, text: str, image_size: tuple[int, int] | None,
          ) -> tuple[int, int]:
    for wk, hk in ((f"image_width{sfx}", f"image_height{sfx}"), (f"width{sfx}", f"height{sfx}")):
        if wk in tree or hk in tree:
            if wk not in tree or hk not in tree:
                raise FormatError(path, where(tree, wk if wk in tree else hk, text),
                                  f"{wk} and {hk} must both be given")
            return (as_int(tree[wk], path, where(tree, wk, text), wk),
                    as_int(tree[hk], path, where(tree, hk, text), hk))
    for key in (f"image_size{sfx}", f"imageSize{sfx}"):
        if key in tree:
            line = where(tree, key, text)
            v = tree[key]
            vals = read_matrix(tree, key, path, text) if isinstance(v, dict) else as_floats(v, path, line, key)
            vals = np.asarray(vals).ravel()
            if vals.size != 2 or not all(float(x).is_integer() and x >= 1 for x in vals):
                raise FormatError(path, line, f"{key}: expected [width, height], found {vals.tolist()}")
            return int(vals[0]), int(vals[1])
    if image_size is not None:
        return int(image_size[0]), int(image_size[1])
    raise FormatError(path, None, "the file has no image size (image_width / image_height): OpenCV's "
                                  "stereo_calib sample writes none, and no image_size was given",
                      option="image_size")


def _string(tree: Any, key: str, default: str) -> str:
    v = tree.get(key, default) if isinstance(tree, dict) else default
    return default if v is None else str(v)


def read_opencv(path: PathArg, image_size: tuple[int, int] | None = None,
                extrinsics: PathArg | None = None, text: str | None = None):
    """A :class:`~rigcal.result.ModelSet` from an OpenCV YAML/JSON file (module docstring).

    ``image_size`` (w, h) is used when the file has none; ``extrinsics`` names a second file with
    ``R`` and ``T`` (the stereo_calib sample's ``extrinsics.yml``) for a two-camera file.
    """
    p = Path(path)
    if text is None:
        text = read_text(p)
    tree = parse_opencv_text(p, text)
    if not isinstance(tree, dict):
        raise FormatError(p, None, "an OpenCV file is a mapping of named nodes")
    cams: list[CameraModel] = []
    Ts: list[Array] = []
    names: list[str] = []

    def one(kk: str, dk: str, sfx_size: str, name: str) -> CameraModel:
        K = read_matrix(tree, kk, p, text, (3, 3))
        D = read_matrix(tree, dk, p, text)
        size = _size(tree, sfx_size, p, text, image_size)
        kind = _string(tree, f"distortion_model{sfx_size}", "")
        make = camera_from_fisheye if kind in FISHEYE_NAMES else camera_from_opencv
        return make(K, D, size[0], size[1], name, p, where(tree, kk, text), where(tree, dk, text), dk)

    if "camera_count" in tree:
        n = as_int(tree["camera_count"], p, where(tree, "camera_count", text), "camera_count")
        for i in range(n):
            kk, dk = f"camera_matrix_{i}", f"distortion_coefficients_{i}"
            if kk not in tree:
                raise FormatError(p, where(tree, "camera_count", text),
                                  f"camera_count is {n} but there is no {kk}")
            cams.append(one(kk, dk, f"_{i}", _string(tree, f"camera_name_{i}", f"cam{i}")))
            names.append(cams[-1].name)
            if i == 0:
                Ts.append(np.eye(4))
            else:
                Ts.append(_rt(tree, f"R_{i}", f"T_{i}", p, text))
    elif "M1" in tree:
        for i, name in ((1, "left"), (2, "right")):
            if f"M{i}" not in tree:
                break
            K = read_matrix(tree, f"M{i}", p, text, (3, 3))
            D = read_matrix(tree, f"D{i}", p, text)
            size = _size(tree, "", p, text, image_size)
            cams.append(camera_from_opencv(K, D, size[0], size[1], name, p, where(tree, f"M{i}", text),
                                           where(tree, f"D{i}", text), f"D{i}"))
            names.append(name)
        Ts.append(np.eye(4))
        if len(cams) == 2:
            if extrinsics is not None:
                ep = Path(extrinsics)
                etext = read_text(ep)
                etree = parse_opencv_text(ep, etext)
                if not isinstance(etree, dict):
                    raise FormatError(ep, None, "an OpenCV file is a mapping of named nodes")
                Ts.append(_rt(etree, "R", "T", ep, etext))
            elif "R" in tree and "T" in tree:
                Ts.append(_rt(tree, "R", "T", p, text))
            else:
                raise FormatError(p, None, "M1, D1, M2, D2 without R and T: pass the stereo_calib sample's "
                                           "extrinsics.yml too", option="extrinsics")
    else:
        for kk, dk in _CAMERA_KEYS:
            if kk in tree:
                cams.append(one(kk, dk, "", _string(tree, "camera_name", "cam0")))
                names.append(cams[-1].name)
                Ts.append(np.eye(4))
                break
        else:
            known = ", ".join(f"{a}/{b}" for a, b in _CAMERA_KEYS)
            raise FormatError(p, None, f"no camera matrix found (looked for {known}, M1/D1/M2/D2, camera_count)")
    return ModelSet(cameras=cams, camera_names=names, T_cam_cam0=Ts, source=str(p), format="opencv")


def _rt(tree: Any, rk: str, tk: str, path: Path, text: str) -> Array:
    for k in (rk, tk):
        if k not in tree:
            raise FormatError(path, None, f"no {k} (rotation and translation of the camera w.r.t. camera 0)")
    R = read_matrix(tree, rk, path, text, (3, 3))
    t = read_matrix(tree, tk, path, text, (3,))
    try:
        check_rotation_matrix(R)
    except ValueError as e:
        raise FormatError(path, where(tree, rk, text), f"{rk}: {e}") from None
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T
