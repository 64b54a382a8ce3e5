"""Files of the pan-tilt calibration (``rigcal pantilt``; docs/pantilt.md): the design TOML, the
observation CSV and the calibration JSON.  Formats only: values are read and checked, in the files'
units (mm, degrees, pixels, pixels/mm), and converted to the model's (radians) by the caller.

design.toml::

    [point]                 # the initial guess of the unknown point (robot base frame, mm)
    X = 500.0
    Y = -3200.0
    Z = 1370.0

    [robot]                 # optional: the nominal robot reading and how far planning may move it
    x = 0.0 ...             # x, y, z (mm), yaw, pitch, roll (degrees), range_mm, range_deg

    [cameras.left]          # one table per camera: the 19 parameters "as designed" (mm, degrees,
    tx = 111.0 ...          # pixels, pixels/mm), width, height; optional pan_limits, tilt_limits
    width = 640             # (degrees, two numbers) and k1, k2 (radial distortion, then estimated)
    height = 480

OBS.csv: ``config,camera,x,y,z,yaw,pitch,roll,pan,tilt,u,v`` (optional ``point``), one row per camera
per configuration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from rigcal.errors import FormatError, InputError
from rigcal.io.measurements import csv_rows
from rigcal.io.numbers import NumberError, parse_floats
from rigcal.textread import read_toml

Array = NDArray[np.float64]

#: the 19 parameters of one camera, in the seed's order (docs/pantilt.md; rigcal.pantilt.model uses them)
PARAMS: tuple[str, ...] = ("tx", "ty", "tz", "theta_x", "theta_y", "theta_z", "theta_1", "alpha_1", "a_1", "d_1",
                           "theta_2", "alpha_2", "a_2", "d_2", "f", "u0", "v0", "px", "py")
DISTORTION: tuple[str, ...] = ("k1", "k2")
#: the robot reading's components (mm, degrees in files)
ROBOT = ("x", "y", "z", "yaw", "pitch", "roll")

OBS_COLUMNS = ("config", "camera", "x", "y", "z", "yaw", "pitch", "roll", "pan", "tilt", "u", "v")
PLAN_COLUMNS = ("config", "camera", "x", "y", "z", "yaw", "pitch", "roll", "pan", "tilt", "u_expected", "v_expected")
POINTS_COLUMNS = ("config", "X", "Y", "Z", "std_X", "std_Y", "std_Z")
DEFAULT_PAN_LIMITS = (-90.0, 90.0)
DEFAULT_TILT_LIMITS = (-45.0, 45.0)


@dataclass
class CameraDesign:
    """One PTU camera of a design: its parameters (file units), image size, joint limits (degrees)."""

    name: str
    params: dict[str, float]
    width: int
    height: int
    pan_limits: tuple[float, float] = DEFAULT_PAN_LIMITS
    tilt_limits: tuple[float, float] = DEFAULT_TILT_LIMITS
    distortion: bool = False                      # k1, k2 given: estimated


@dataclass
class Design:
    cameras: dict[str, CameraDesign]
    point: Array                                  # (3,) mm
    robot: dict[str, float] = field(default_factory=dict)


def _number(table: Mapping, key: str, where: str) -> float:
    v = table.get(key)
    if v is None:
        raise InputError(f"{where}: {key} is missing")
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise InputError(f"{where}: {key} must be a finite number, got {v!r}")
    return float(v)


def _limits(table: Mapping, key: str, default: tuple[float, float], where: str) -> tuple[float, float]:
    v = table.get(key)
    if v is None:
        return default
    if not (isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                        for x in v) and v[0] < v[1]):
        raise InputError(f"{where}: {key} must be two increasing numbers (degrees), got {v!r}")
    return float(v[0]), float(v[1])


def read_design(path: str | Path) -> Design:
    """The design TOML (module docstring); a missing table or key, or a value that is no number, raises
    :class:`FormatError` naming the file."""
    path = Path(path)
    doc = read_toml(path)
    try:
        point = doc.get("point")
        if not isinstance(point, Mapping):
            raise InputError("[point] (X, Y, Z: the initial guess of the point) is missing")
        X = np.array([_number(point, k, "[point]") for k in ("X", "Y", "Z")])
        cams = doc.get("cameras")
        if not isinstance(cams, Mapping) or not cams:
            raise InputError("no [cameras.NAME] table")
        cameras = {}
        for name, t in cams.items():
            where = f"[cameras.{name}]"
            if not isinstance(t, Mapping):
                raise InputError(f"{where} must be a table")
            unknown = sorted(set(t) - set(PARAMS) - set(DISTORTION) - {"width", "height", "pan_limits", "tilt_limits"})
            if unknown:
                raise InputError(f"{where}: unknown key {unknown[0]!r} (the keys are {' '.join(PARAMS)}, width, "
                                 "height, pan_limits, tilt_limits, k1, k2)")
            params = {k: _number(t, k, where) for k in PARAMS}
            for k in ("f", "px", "py"):
                if not params[k] > 0:
                    raise InputError(f"{where}: {k} must be > 0, got {params[k]!r}")
            size = []
            for k in ("width", "height"):
                v = t.get(k)
                if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
                    raise InputError(f"{where}: {k} must be a whole number of pixels, got {v!r}")
                size.append(v)
            dist = any(k in t for k in DISTORTION)
            if dist:
                params.update({k: float(t.get(k, 0.0)) for k in DISTORTION})
            cameras[str(name)] = CameraDesign(str(name), params, size[0], size[1],
                                              _limits(t, "pan_limits", DEFAULT_PAN_LIMITS, where),
                                              _limits(t, "tilt_limits", DEFAULT_TILT_LIMITS, where), dist)
        robot = doc.get("robot", {})
        if not isinstance(robot, Mapping):
            raise InputError("[robot] must be a table")
        robot = {k: _number(robot, k, "[robot]") for k in robot}
    except InputError as e:
        raise FormatError(path, None, str(e)) from None
    return Design(cameras, X, robot)


def format_design(design: Design) -> str:
    """The TOML text of a design (read back by :func:`read_design`)."""
    def num(x: float) -> str:
        return repr(float(x))

    lines = ["# rigcal pan-tilt design: the 'as designed' parameters (mm, degrees, pixels, pixels/mm)", "",
             "[point]"] + [f"{k} = {num(v)}" for k, v in zip("XYZ", design.point)]
    if design.robot:
        lines += ["", "[robot]"] + [f"{k} = {num(v)}" for k, v in design.robot.items()]
    for name, cam in design.cameras.items():
        lines += ["", f"[cameras.{name}]"] + [f"{k} = {num(cam.params[k])}" for k in PARAMS]
        if cam.distortion:
            lines += [f"{k} = {num(cam.params.get(k, 0.0))}" for k in DISTORTION]
        lines += [f"width = {cam.width}", f"height = {cam.height}",
                  f"pan_limits = [{num(cam.pan_limits[0])}, {num(cam.pan_limits[1])}]",
                  f"tilt_limits = [{num(cam.tilt_limits[0])}, {num(cam.tilt_limits[1])}]"]
    return "\n".join(lines) + "\n"


@dataclass
class PanTiltObservations:
    """The rows of an OBS.csv: ``config`` labels (N,), ``camera`` names (N,), ``robot`` (N, 6: x, y, z mm,
    yaw, pitch, roll degrees), ``pan``, ``tilt`` (N,) degrees, ``uv`` (N, 2) (NaN: not given), ``point``
    labels (N,) (all "" without a point column)."""

    config: list[str]
    camera: list[str]
    robot: Array
    pan: Array
    tilt: Array
    uv: Array
    point: list[str]
    source: str = ""


def read_observations(path: str | Path, camera_names: Sequence[str], pixels: bool = True) -> PanTiltObservations:
    """OBS.csv (``pixels=False``: a plan, without ``u, v``); a bad row raises :class:`FormatError` with its
    line.  Angles in radians where degrees are expected (pan and tilt all within +-pi rad while they move)
    are refused."""
    path = Path(path)
    cols = OBS_COLUMNS if pixels else OBS_COLUMNS[:10]
    rows = list(csv_rows(path, cols, optional=("point",) if pixels else ("point", "u_expected", "v_expected")))
    if not rows:
        raise FormatError(path, None, "no observations")
    known = set(camera_names)
    config, camera, point, nums, lines = [], [], [], [], []
    for i, vals in rows:
        vals = list(vals)
        cfg, cam = vals[0], vals[1]
        if cam not in known:
            raise FormatError(path, i, f"unknown camera {cam!r}; the design's cameras are {', '.join(camera_names)}")
        try:
            nums.append(parse_floats(vals[2:len(cols)]))
        except NumberError as e:
            raise FormatError(path, i, f"{cols[2 + e.index]}: {e.reason}") from None
        config.append(cfg)
        camera.append(cam)
        point.append(vals[len(cols)])
        lines.append(i)
    a = np.array(nums, dtype=float)
    seen: dict[tuple[str, str, str], int] = {}
    for cfg, cam, pt, line in zip(config, camera, point, lines):
        if (cfg, cam, pt) in seen:
            raise FormatError(path, line, f"config {cfg}, camera {cam} again (first at line {seen[(cfg, cam, pt)]})")
        seen[(cfg, cam, pt)] = line
    pan, tilt = a[:, 6], a[:, 7]
    moves = max(np.ptp(pan), np.ptp(tilt)) > 0.2
    if moves and np.all(np.abs(pan) <= math.pi + 1e-9) and np.all(np.abs(tilt) <= math.pi + 1e-9):
        raise FormatError(path, None, "pan and tilt all lie within +-3.1416 while they move: they look like "
                                      "radians; the file takes degrees")
    rot = a[:, 3:6]
    if np.ptp(rot, axis=0).max() > 0.05 and np.all(np.abs(rot) <= math.pi + 1e-9):
        raise FormatError(path, None, "the robot's yaw, pitch and roll all lie within +-3.1416 while they move: "
                                      "they look like radians; the file takes degrees")
    uv = a[:, 8:10] if pixels else np.full((len(a), 2), np.nan)
    return PanTiltObservations(config, camera, a[:, :6], pan, tilt, uv, point, str(path))


def format_observations(obs: PanTiltObservations, columns: Sequence[str] = OBS_COLUMNS) -> str:
    """CSV text of observations (``columns``: OBS_COLUMNS, or PLAN_COLUMNS with the expected pixels)."""
    with_point = any(obs.point)
    head = list(columns) + (["point"] if with_point else [])
    out = [",".join(head)]
    for k in range(len(obs.config)):
        vals = [obs.config[k], obs.camera[k]] + [repr(float(x)) for x in obs.robot[k]] + \
               [repr(float(obs.pan[k])), repr(float(obs.tilt[k]))] + [repr(float(x)) for x in obs.uv[k]]
        if with_point:
            vals.append(obs.point[k])
        out.append(",".join(vals))
    return "\n".join(out) + "\n"


def check_ptu_json(d: Any, where: str) -> None:
    """Refuse a ptu.json object without the entries :mod:`rigcal.pantilt` writes."""
    if not isinstance(d, Mapping):
        raise InputError(f"{where}: not a JSON object")
    for key in ("cameras", "point", "rms_px", "identifiable", "covariance"):
        if key not in d:
            raise InputError(f"{where}: {key} is missing (not a rigcal pan-tilt calibration?)")
    if not isinstance(d["cameras"], Mapping) or not d["cameras"]:
        raise InputError(f"{where}: cameras must be an object of cameras")
    for name, c in d["cameras"].items():
        if not isinstance(c, Mapping) or not isinstance(c.get("params"), Mapping):
            raise InputError(f"{where}: cameras.{name}.params is missing")
        missing = [k for k in PARAMS if not isinstance(c["params"].get(k), (int, float))]
        if missing:
            raise InputError(f"{where}: cameras.{name}.params.{missing[0]} is missing or not a number")
