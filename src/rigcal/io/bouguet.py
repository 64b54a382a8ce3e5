"""Bouguet's Camera Calibration Toolbox for Matlab: a ``.m`` script with the calibration (write only).

Source: J.-Y. Bouguet, "Description of the calibration parameters",
http://www.vision.caltech.edu/bouguetj/calib_doc/htmls/parameters.html, and the CalLab manual
("OPERATION: OUTPUT -- MATLAB FORMAT": CalLab writes "the same way as the Bouguet toolbox does";
its skew is divided by the x focal length and ``kc`` is reordered).  The script runs in Matlab and
in GNU Octave and leaves these variables in the workspace.

Single camera::

    fc = [fx; fy]                 focal lengths (pixels)
    cc = [cx; cy]                 principal point; [0;0] is the centre of the upper-left pixel,
                                  as in rigcal and CalLab (Matlab indices are cc + 1)
    alpha_c = skew / fx           the toolbox's skew is relative to fx
    kc = [k1; k2; p1; p2; k3]     the toolbox's order (k3, the r^6 term, comes last)
    KK = [fx skew cx; 0 fy cy; 0 0 1]
    nx, ny                        image size
    n_ima, active_images          number of stations; 0 where the camera did not see the target
    omc_i, Tc_i, Rc_i             pose of the target at station i: Xc = Rc_i * X + Tc_i, i.e.
                                  rigcal's T_cam_object; omc_i is the rotation vector of Rc_i.
                                  NaN where the camera missed station i (as the toolbox does).

The toolbox's model is rigcal's (DESIGN section 3) with p3 = s1 = s2 = s3 = s4 = 0.  Those terms
cannot be written; they are listed in a comment, and the header says that the model is an
approximation when any of them is nonzero.

Stereo (cameras 0 and 1 as left and right; further cameras are left out, which the header says)::

    fc_left, cc_left, alpha_c_left, kc_left, KK_left, and the same with _right
    om, T, R                      right camera w.r.t. the left: X_right = R * X_left + T, so with
                                  rigcal's T_cam1_cam0 (p1 = R10 p0 + t10): R = R10, T = t10,
                                  om = rotation vector of R10
    omc_left_i, Tc_left_i, Rc_left_i, omc_right_i, Tc_right_i, Rc_right_i   per station
    active_images_left, active_images_right, active_images (both)

Numbers are written with the shortest text that re-reads to the same double.
"""

from __future__ import annotations

import time
from os import PathLike
from pathlib import Path
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rigcal.camera import CameraModel
from rigcal.errors import InputError
from rigcal.geometry import check_transform, rotvec_from_matrix
from rigcal.io.numbers import format_floats
from rigcal.io.textfile import write_texts_atomic

PathArg = str | PathLike[str]
Array = NDArray[np.float64]

#: rigcal coefficients the toolbox has no place for
NOT_IN_KC: tuple[str, ...] = ("p3", "s1", "s2", "s3", "s4")


def _num(values: ArrayLike) -> list[str]:
    return [("NaN" if s == "nan" else s) for s in format_floats(values)]


def _column(values: ArrayLike) -> str:
    return "[ " + " ; ".join(_num(values)) + " ]"


def _matrix(M: ArrayLike) -> str:
    M = np.asarray(M, dtype=float)
    return "[ " + " ; ".join(" ".join(_num(row)) for row in M) + " ]"


def _row(values: Sequence[int]) -> str:
    return "[ " + " ".join(str(int(v)) for v in values) + " ]"


def _intrinsics(cam: CameraModel, suffix: str) -> list[str]:
    d = cam.distortion
    kc = [d.get("k1", 0.0), d.get("k2", 0.0), d.get("p1", 0.0), d.get("p2", 0.0), d.get("k3", 0.0)]
    lines = ["%-- Focal length:", f"fc{suffix} = {_column([cam.fx, cam.fy])};",
             "%-- Principal point ([0;0] = centre of the upper-left pixel):",
             f"cc{suffix} = {_column([cam.cx, cam.cy])};",
             "%-- Skew coefficient (skew / fx):", f"alpha_c{suffix} = {_num([cam.skew / cam.fx])[0]};",
             "%-- Distortion coefficients [k1; k2; p1; p2; k3]:", f"kc{suffix} = {_column(kc)};"]
    left_out = [p for p in NOT_IN_KC if p in d]
    if left_out:
        lines.append("%-- Not representable in kc, left out: "
                     + ", ".join(f"{p} = {_num([d[p]])[0]}" for p in left_out))
    lines += ["%-- Camera matrix:", f"KK{suffix} = {_matrix(cam.K)};"]
    return lines


def _pose_lines(T: Array | None, suffix: str) -> list[str]:
    if T is None:
        nan3 = _column([np.nan] * 3)
        return [f"omc{suffix} = {nan3};", f"Tc{suffix} = {nan3};", f"Rc{suffix} = {_matrix(np.full((3, 3), np.nan))};"]
    return [f"omc{suffix} = {_column(rotvec_from_matrix(T[:3, :3]))};", f"Tc{suffix} = {_column(T[:3, 3])};",
            f"Rc{suffix} = {_matrix(T[:3, :3])};"]


def _station_poses(T_cam_object_per_station: Sequence, n_cams: int) -> list[list[Array | None]]:
    """Normalise to ``poses[i][c]`` (4x4 or None); a single camera may give one 4x4 per station."""
    out: list[list[Array | None]] = []
    for i, entry in enumerate(T_cam_object_per_station):
        if entry is None:
            out.append([None] * n_cams)
            continue
        try:
            single = np.asarray(entry, dtype=float).shape == (4, 4)
        except (TypeError, ValueError):      # a list holding None or ragged entries
            single = False
        if single:
            if n_cams != 1:
                raise InputError(f"station {i}: one pose given for {n_cams} cameras")
            entry = [entry]
        if len(entry) != n_cams:
            raise InputError(f"station {i}: {len(entry)} poses for {n_cams} cameras")
        out.append([None if T is None else check_transform(T, name=f"station {i}, camera {c}")
                    for c, T in enumerate(entry)])
    return out


def _station_lines(names: Sequence[str] | None, n_ima: int) -> list[str]:
    """``station_names = {'01', '02', ...};``: the stations' own names, a cell array of strings."""
    if names is None:
        return []
    if len(names) != n_ima:
        raise InputError(f"{len(names)} station names for {n_ima} stations")
    quoted = ", ".join("'" + " ".join(str(n).split()).replace("'", "''") + "'" for n in names)
    return ["%-- The stations' names (image #i is station_names{i}):", f"station_names = {{{quoted}}};"]


def _image_comment(i: int, names: Sequence[str] | None) -> str:
    return f"%-- Image #{i}:" if names is None else f"%-- Image #{i} (station {' '.join(str(names[i - 1]).split())}):"


def format_bouguet_m(cameras: Sequence[CameraModel], T_cam_object_per_station: Sequence,
                     T_cam1_cam0: ArrayLike | None = None, station_names: Sequence[str] | None = None) -> str:
    """The text of a Bouguet-toolbox ``.m`` script (variables and meaning: module docstring).

    ``T_cam_object_per_station[i][c]`` is ``T_cam<c>_object`` at station i (maps target points into
    camera c) or None where camera c did not see the target; for a single camera an entry may be
    the 4x4 itself.  ``station_names`` (one per station) are written as the cell array
    ``station_names`` and in each image's comment.  Raises :class:`ValueError` for input the script
    cannot hold.
    """
    cameras = list(cameras)
    if not cameras:
        raise InputError("no camera to write")
    for c, cam in enumerate(cameras):
        if not np.all(np.isfinite(list(cam.params) + [cam.width, cam.height])) or cam.fx == 0:
            raise InputError(f"camera {c} ({cam.name}) has non-finite parameters or fx = 0")
    if T_cam1_cam0 is not None and len(cameras) < 2:
        raise InputError("T_cam1_cam0 given for a single camera")
    poses = _station_poses(T_cam_object_per_station, len(cameras))
    stereo = len(cameras) >= 2
    used = cameras[:2]
    t = time.localtime()
    head = ["% Intrinsic and extrinsic camera parameters in the variables of J.-Y. Bouguet's",
            "% Camera Calibration Toolbox for Matlab (see its page 'Description of the calibration",
            "% parameters'). Written by rigcal on "
            f"{t.tm_year:04d}-{t.tm_mon:02d}-{t.tm_mday:02d} {t.tm_hour:02d}:{t.tm_min:02d}; "
            "runs in Matlab and GNU Octave.",
            "% Pixel coordinates: [0;0] is the centre of the upper-left pixel.",
            "% Extrinsics: Xc = Rc_i * X + Tc_i maps target points X into the camera frame;",
            "% omc_i is the rotation vector of Rc_i; NaN where the camera did not see the target."]
    for cam in used:
        nonzero = [p for p in NOT_IN_KC if cam.distortion.get(p, 0.0) != 0.0]
        if nonzero:
            head.append(f"% WARNING: camera {cam.name} uses {', '.join(nonzero)}, which the toolbox's model "
                        "lacks: these parameters only approximate it.")
    if len(cameras) > 2:
        head.append(f"% Note: the rig has {len(cameras)} cameras; this stereo file holds cameras 0 "
                    f"({cameras[0].name}) and 1 ({cameras[1].name}) only.")
    body: list[str] = [""]
    n_ima = len(poses)
    if not stereo:
        body += _intrinsics(cameras[0], "")
        body += ["%-- Image size:", f"nx = {int(cameras[0].width)};", f"ny = {int(cameras[0].height)};",
                 "%-- Number of images (stations):", f"n_ima = {n_ima};",
                 f"active_images = {_row([p[0] is not None for p in poses])};",
                 *_station_lines(station_names, n_ima),
                 "%-- Extrinsic parameters (Xc = Rc_i * X + Tc_i):"]
        for i, p in enumerate(poses, start=1):
            body += [_image_comment(i, station_names)] + _pose_lines(p[0], f"_{i}")
        return "\n".join(head + body) + "\n"

    body += ["%-- Intrinsic parameters of the left camera:"] + _intrinsics(used[0], "_left")
    body += ["", "%-- Intrinsic parameters of the right camera:"] + _intrinsics(used[1], "_right")
    body += ["", "%-- Image size (left camera):", f"nx = {int(used[0].width)};", f"ny = {int(used[0].height)};"]
    if (used[1].width, used[1].height) != (used[0].width, used[0].height):
        body += ["%-- Image size of the right camera:", f"nx_right = {int(used[1].width)};",
                 f"ny_right = {int(used[1].height)};"]
    if T_cam1_cam0 is not None:
        T10 = check_transform(T_cam1_cam0, name="T_cam1_cam0")
        body += ["", "%-- Extrinsic parameters (position of the right camera w.r.t. the left camera):",
                 "%-- X_right = R * X_left + T; om is the rotation vector of R.",
                 f"om = {_column(rotvec_from_matrix(T10[:3, :3]))};", f"T = {_column(T10[:3, 3])};",
                 f"R = {_matrix(T10[:3, :3])};"]
    else:
        body += ["", "%-- The pose of the right camera w.r.t. the left camera is not known (no om, T, R)."]
    left = [p[0] is not None for p in poses]
    right = [p[1] is not None for p in poses]
    body += ["", "%-- Number of images (stations):", f"n_ima = {n_ima};",
             f"active_images_left = {_row(left)};", f"active_images_right = {_row(right)};",
             f"active_images = {_row([a and b for a, b in zip(left, right)])};",
             *_station_lines(station_names, n_ima),
             "%-- Extrinsic parameters of each camera (Xc = Rc_i * X + Tc_i):"]
    for i, p in enumerate(poses, start=1):
        body += [_image_comment(i, station_names)] + _pose_lines(p[0], f"_left_{i}") + \
            _pose_lines(p[1], f"_right_{i}")
    return "\n".join(head + body) + "\n"


def write_bouguet_m(path: PathArg, cameras: Sequence[CameraModel], T_cam_object_per_station: Sequence,
                    T_cam1_cam0: ArrayLike | None = None, overwrite: bool = False,
                    station_names: Sequence[str] | None = None) -> Path:
    """Write a Bouguet-toolbox ``.m`` script (see :func:`format_bouguet_m`) atomically.

    An existing file is replaced only with ``overwrite=True`` (else :class:`FileExistsError`);
    a failure leaves nothing behind.
    """
    text = format_bouguet_m(cameras, T_cam_object_per_station, T_cam1_cam0, station_names)
    return write_texts_atomic([(path, text)], overwrite)[0]
