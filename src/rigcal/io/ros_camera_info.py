"""ROS ``camera_info`` YAML, as ``camera_calibration_parsers`` writes and reads it (write and read).

Format (ROS ``sensor_msgs/CameraInfo``, http://docs.ros.org/en/api/sensor_msgs/html/msg/CameraInfo.html,
and the YAML layout of the ``camera_calibration_parsers`` package, which ``camera_calibration`` and the
camera drivers' ``camera_info_url`` use)::

    image_width: 1280
    image_height: 960
    camera_name: "left"
    camera_matrix: {rows: 3, cols: 3, data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]}
    distortion_model: plumb_bob                (5 coefficients k1 k2 t1 t2 k3), or
                      rational_polynomial      (8: k1 k2 t1 t2 k3 k4 k5 k6), or
                      equidistant              (4: k1 k2 k3 k4, the fisheye model)
    distortion_coefficients: {rows: 1, cols: 5, data: [...]}
    rectification_matrix: {rows: 3, cols: 3, data: identity}
    projection_matrix: {rows: 3, cols: 4, data: [fx, 0, cx, 0, 0, fy, cy, 0, 0, 0, 1, 0]}

(written in block style, as the package does).  The coefficients are OpenCV's (t1, t2 = p1, p2),
i.e. rigcal's k1, k2, p1, p2, k3.  One camera per file.  ``rectification_matrix`` is the identity
and ``projection_matrix`` is ``[K | 0]``: a monocular camera, no rectification (stereo rectification
is a choice the user makes with ``stereoRectify``, not part of the calibration).  rigcal writes
``plumb_bob`` for its callab model, ``rational_polynomial`` for its rational model and ``equidistant``
(image_geometry's fisheye, OpenCV's cv2.fisheye coefficients) for kb4.  ROS's consumers (``image_geometry``, OpenCV) ignore ``K[0,1]``, so
skew, p3 and thin prism are refused by :mod:`rigcal.io.exporters` unless approximated.

Reading takes this layout and also the message as ``rostopic echo`` prints it (``width``, ``height``,
``distortion_model``, ``D``, ``K``, ``R``, ``P``; lower-case ``d``, ``k`` in ROS 2).  Distortion
models other than ``plumb_bob``, ``rational_polynomial`` and ``equidistant`` are refused by name.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from rigcal.camera import CameraModel
from rigcal.errors import FormatError, InputError, shown
from rigcal.geometry import check_rotation_matrix
from rigcal.io._distortion import camera_from_fisheye, camera_from_opencv
from rigcal.io._yaml import YamlMap, as_floats, as_int, flow_list, load_yaml, quoted
from rigcal.io.textfile import read_text
from rigcal.result import ModelSet

PathArg = str | PathLike[str]
Array = NDArray[np.float64]

#: rigcal coefficients a plumb_bob camera_info holds
ROS_COEFFS: tuple[str, ...] = ("k1", "k2", "k3", "p1", "p2")
ROS_MODELS: dict[str, int] = {"plumb_bob": 5, "rational_polynomial": 8, "equidistant": 4}


def ros_distortion(camera: CameraModel) -> tuple[str, list[float]]:
    """``(distortion_model, D)``: plumb_bob's ``[k1, k2, p1, p2, k3]`` for the callab model,
    rational_polynomial's 8 for the rational one, equidistant's ``[k1, k2, k3, k4]`` for kb4;
    ValueError when the model holds more."""
    d = camera.distortion
    if camera.model == "kb4":
        allowed: tuple[str, ...] = ("k1", "k2", "k3", "k4")
    elif camera.model == "rational":
        allowed = ("k1", "k2", "k3", "k4", "k5", "k6", "p1", "p2")
    elif camera.model == "callab":
        allowed = ROS_COEFFS
    else:
        raise InputError(f"camera {camera.name!r}: the {camera.model} model has no ROS camera_info equivalent")
    bad = [p for p in d if p not in allowed and d[p] != 0.0] + (["skew"] if camera.skew else [])
    if bad:
        raise InputError(f"camera {camera.name!r}: {', '.join(bad)} cannot be written to ROS camera_info")
    g = lambda k: float(d.get(k, 0.0))  # noqa: E731
    if camera.model == "kb4":
        return "equidistant", [g("k1"), g("k2"), g("k3"), g("k4")]
    if camera.model == "rational":
        return "rational_polynomial", [g("k1"), g("k2"), g("p1"), g("p2"), g("k3"), g("k4"), g("k5"), g("k6")]
    return "plumb_bob", [g("k1"), g("k2"), g("p1"), g("p2"), g("k3")]


def ros_coefficients(camera: CameraModel) -> list[float]:
    """The distortion vector of :func:`ros_distortion` (plumb_bob's ``[k1, k2, p1, p2, k3]``)."""
    return ros_distortion(camera)[1]


def _block(key: str, rows: int, cols: int, data: list[float]) -> str:
    return f"{key}:\n  rows: {rows}\n  cols: {cols}\n  data: {flow_list(data, width=0)}\n"


def format_camera_info(camera: CameraModel, name: str, comments: tuple[str, ...] | list[str] = ()) -> str:
    """The text of a camera_info YAML file for ``camera`` (module docstring)."""
    kind, D = ros_distortion(camera)
    fx, fy, cx, cy = camera.fx, camera.fy, camera.cx, camera.cy
    return ("".join(f"# {c}\n" for c in comments)
            + f"image_width: {int(camera.width)}\nimage_height: {int(camera.height)}\n"
            + f"camera_name: {quoted(name)}\n"
            + _block("camera_matrix", 3, 3, [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0])
            + f"distortion_model: {kind}\n"
            + _block("distortion_coefficients", 1, len(D), D)
            + _block("rectification_matrix", 3, 3, [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
            + _block("projection_matrix", 3, 4, [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]))


def _matrix(tree: YamlMap, key: str, path: Path, n: int | None) -> tuple[Array, int | None]:
    line = tree.line_of(key)
    v = tree[key]
    if isinstance(v, dict):
        if "data" not in v:
            raise FormatError(path, line, f"{key} has no data")
        data = as_floats(v["data"], path, line, f"{key}.data")
        if "rows" in v and "cols" in v:
            r = as_int(v["rows"], path, line, f"{key}.rows", 0)
            c = as_int(v["cols"], path, line, f"{key}.cols", 0)
            if r * c != data.size:
                raise FormatError(path, line, f"{key}: {data.size} data values for {r}x{c}")
    else:
        data = as_floats(v, path, line, key)
    if n is not None and data.size != n:
        raise FormatError(path, line, f"{key}: expected {n} values, found {data.size}")
    return data, line


def read_camera_info(path: PathArg, text: str | None = None):
    """A one-camera :class:`~rigcal.result.ModelSet` from a camera_info YAML file."""
    p = Path(path)
    if text is None:
        text = read_text(p)
    tree = load_yaml(p, text)
    if not isinstance(tree, YamlMap):
        raise FormatError(p, None, "a camera_info file is a mapping")
    if "camera_matrix" in tree:
        keys = {"K": "camera_matrix", "D": "distortion_coefficients", "w": "image_width", "h": "image_height"}
    else:
        up = "K" in tree or "D" in tree
        keys = {"K": "K" if up else "k", "D": "D" if up else "d", "w": "width", "h": "height"}
    for k in keys.values():
        if k not in tree:
            raise FormatError(p, None, f"no {k}: not a ROS camera_info file")
    K, line_K = _matrix(tree, keys["K"], p, 9)
    D, line_D = _matrix(tree, keys["D"], p, None)
    model = str(tree.get("distortion_model", "plumb_bob"))
    if model not in ROS_MODELS:
        raise FormatError(p, tree.line_of("distortion_model"),
                          f"distortion model {model!r} has no rigcal equivalent (rigcal reads "
                          f"{', '.join(ROS_MODELS)})")
    if D.size not in (0, ROS_MODELS[model]) and not (model == "plumb_bob" and D.size == 4):
        raise FormatError(p, line_D, f"{model} has {ROS_MODELS[model]} coefficients, found {D.size}")
    w = as_int(tree[keys["w"]], p, tree.line_of(keys["w"]), keys["w"])
    h = as_int(tree[keys["h"]], p, tree.line_of(keys["h"]), keys["h"])
    # the rectification and projection are not used (a monocular calibration), but a file whose R is
    # no rotation or whose P holds no finite numbers is damaged: say so rather than read around it
    up = "camera_matrix" not in tree
    for key, n in ((("R" if "R" in tree else "r") if up else "rectification_matrix", 9),
                   (("P" if "P" in tree else "p") if up else "projection_matrix", 12)):
        if key in tree:
            values, line = _matrix(tree, key, p, n)
            if not np.all(np.isfinite(values)):
                raise FormatError(p, line, f"{key}: holds a value that is not a finite number")
            if n == 9:
                try:
                    check_rotation_matrix(values.reshape(3, 3), 1e-5, key)
                except InputError as e:
                    raise FormatError(p, line, str(e)) from None
    name = tree.get("camera_name")
    if isinstance(name, (dict, list)):
        raise FormatError(p, tree.line_of("camera_name"), f"camera_name must be a name, found {shown(name)}")
    name = "cam0" if name in (None, "") else str(name)
    make = camera_from_fisheye if model == "equidistant" else camera_from_opencv
    cam = make(K.reshape(3, 3), D, w, h, name, p, line_K, line_D, keys["D"])
    return ModelSet(cameras=[cam], camera_names=[name], T_cam_cam0=[np.eye(4)], source=str(p), format="ros")


__all__ = ["ROS_COEFFS", "ROS_MODELS", "ros_distortion", "ros_coefficients", "format_camera_info", "read_camera_info"]
