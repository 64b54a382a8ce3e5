"""Bouguet's Camera Calibration Toolbox for Matlab: a ``.m`` script with the calibration (write), and
the toolbox's ``.m`` / ``.mat`` results as camera models (read: :func:`read_bouguet_m`,
:func:`read_bouguet_mat`; docs/formats.md).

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

With ``stds`` / ``rig_std`` (:meth:`Calibration.camera_std`, :meth:`Calibration.rig_std`)::

    fc_error, cc_error, alpha_c_error, kc_error   about 3 x the standard deviation (the toolbox's
                                  convention; a comment line says so); stereo: fc_left_error ...
                                  kc_right_error, om_error, T_error
With ``observations``::

    x_i (2xN pixels), X_i (3xN target points)    per image (stereo x_left_i, X_left_i, x_right_i,
                                  X_right_i); [NaN; NaN] / [NaN; NaN; NaN] where the camera missed it

Numbers are written with the shortest text that re-reads to the same double.
"""

from __future__ import annotations

import re
import time
from os import PathLike
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rigcal.camera import MAX_IMAGE_SIDE, CameraModel
from rigcal.errors import FormatError, InputError, shown
from rigcal.geometry import check_transform, matrix_from_rotvec, rotvec_from_matrix
from rigcal.io.numbers import format_floats
from rigcal.io.textfile import read_text, write_texts_atomic
from rigcal.result import Calibration, ModelSet

PathArg = str | PathLike[str]
Array = NDArray[np.float64]

#: rigcal coefficients the toolbox has no place for
NOT_IN_KC: tuple[str, ...] = ("p3", "s1", "s2", "s3", "s4")
#: rigcal's names of the toolbox's ``kc`` entries, in its order
KC_ORDER: tuple[str, ...] = ("k1", "k2", "p1", "p2", "k3")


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
    kc = [d.get(k, 0.0) for k in KC_ORDER]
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


#: the comment line that states the toolbox's convention for the *_error fields
ERROR_CONVENTION = ("% Uncertainties (*_error): about 3 times the standard deviation (the toolbox's convention: "
                    "'the numerical errors are approximately three times the standard deviations').")


def _error_lines(cam: CameraModel, std: Mapping[str, float], suffix: str) -> list[str]:
    """``fc_error``, ``cc_error``, ``alpha_c_error``, ``kc_error`` (3 sigma) from per-parameter stds."""
    s = {k: float(std.get(k, 0.0)) for k in ("fx", "fy", "cx", "cy", "skew", *KC_ORDER)}
    bad = [k for k, v in s.items() if not (np.isfinite(v) and v >= 0)]
    if bad:
        raise InputError(f"camera {cam.name}: standard deviation of {', '.join(bad)} is not a finite number >= 0")
    # alpha_c = skew / fx; first-order propagation without the skew-fx correlation
    s_alpha = float(np.hypot(s["skew"] / cam.fx, cam.skew * s["fx"] / cam.fx ** 2))
    return ["%-- Focal length uncertainty:", f"fc{suffix}_error = {_column([3 * s['fx'], 3 * s['fy']])};",
            "%-- Principal point uncertainty:", f"cc{suffix}_error = {_column([3 * s['cx'], 3 * s['cy']])};",
            "%-- Skew coefficient uncertainty:", f"alpha_c{suffix}_error = {_num([3 * s_alpha])[0]};",
            "%-- Distortion coefficients uncertainty:",
            f"kc{suffix}_error = {_column([3 * s[k] for k in KC_ORDER])};"]


def _points_lines(obs, suffix: str, where: str) -> list[str]:
    """``x_i`` (2xN observed pixels) and ``X_i`` (3xN target points); NaN columns where nothing was seen."""
    if obs is None:
        return [f"x{suffix} = {_column([np.nan] * 2)};", f"X{suffix} = {_column([np.nan] * 3)};"]
    X, x = (np.asarray(a, dtype=float) for a in obs)
    if X.ndim != 2 or X.shape[1] != 3 or x.shape != (len(X), 2):
        raise InputError(f"{where}: observations must be (N, 3) target points and (N, 2) pixels, "
                         f"got {X.shape} and {x.shape}")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(x))):
        raise InputError(f"{where}: non-finite observation")
    return [f"x{suffix} = {_matrix_lines(x.T)};", f"X{suffix} = {_matrix_lines(X.T)};"]


def _matrix_lines(M: Array) -> str:
    """A matrix with one row per line (a new line inside brackets starts a row in Matlab/Octave)."""
    if M.size == 0:
        return f"zeros({M.shape[0]}, 0)"
    return "[ " + " ;\n    ".join(" ".join(_num(row)) for row in M) + " ]"


def _station_obs(observations: Sequence | None, n_ima: int, n_cams: int) -> list[list] | None:
    if observations is None:
        return None
    if len(observations) != n_ima:
        raise InputError(f"observations for {len(observations)} stations, poses for {n_ima}")
    out = []
    for i, entry in enumerate(observations):
        entry = [None] * n_cams if entry is None else list(entry)
        if len(entry) != n_cams:
            raise InputError(f"station {i}: observations of {len(entry)} cameras for {n_cams} cameras")
        out.append(entry)
    return out


def station_observations(cal: Calibration) -> list[list[tuple[Array, Array] | None]]:
    """``[station][camera]`` = (target points (N, 3), observed pixels (N, 2)) of the calibration's inliers,
    None where the camera saw nothing at that station (the ``observations`` of :func:`format_bouguet_m`)."""
    o = cal.observations
    out: list[list[tuple[Array, Array] | None]] = []
    for s in range(len(cal.station_names)):
        row: list[tuple[Array, Array] | None] = []
        for c in range(len(cal.cameras)):
            sel = (o.station == s) & (o.camera == c) & cal.inlier
            row.append((o.object_points[sel], o.image_points[sel]) if sel.any() else None)
        out.append(row)
    return out


def calibration_stds(cal: Calibration) -> tuple[list[dict[str, float]], Array | None]:
    """The ``stds`` (per camera) and ``rig_std`` (camera 1 w.r.t. camera 0) of :func:`format_bouguet_m`."""
    stds = [cal.camera_std(c) for c in range(len(cal.cameras))]
    return stds, (np.asarray(cal.rig_std(1), float) if len(cal.cameras) > 1 else None)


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
                     T_cam1_cam0: ArrayLike | None = None, station_names: Sequence[str] | None = None, *,
                     stds: Sequence[Mapping[str, float] | None] | None = None, rig_std: ArrayLike | None = None,
                     observations: Sequence | None = None) -> str:
    """The text of a Bouguet-toolbox ``.m`` script (variables and meaning: module docstring).

    ``T_cam_object_per_station[i][c]`` is ``T_cam<c>_object`` at station i (maps target points into
    camera c) or None where camera c did not see the target; for a single camera an entry may be
    the 4x4 itself.  ``station_names`` (one per station) are written as the cell array
    ``station_names`` and in each image's comment.

    ``stds`` (per camera: parameter name -> standard deviation, as :meth:`Calibration.camera_std`
    gives; None or a missing name counts as 0) adds ``fc_error``, ``cc_error``, ``alpha_c_error``,
    ``kc_error`` (3 sigma, the toolbox's convention); ``rig_std`` (rx, ry, rz, tx, ty, tz of camera 1
    w.r.t. camera 0, :meth:`Calibration.rig_std`) adds ``om_error`` and ``T_error``.
    ``observations[i][c]`` = (target points (N, 3), pixels (N, 2)) or None adds ``X_i`` (3xN) and
    ``x_i`` (2xN).  Raises :class:`ValueError` for input the script cannot hold.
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
    obs = _station_obs(observations, len(poses), len(cameras))
    if stds is not None and len(stds) != len(cameras):
        raise InputError(f"{len(stds)} standard-deviation sets for {len(cameras)} cameras")
    err = None if stds is None else list(stds)
    rstd = None
    if rig_std is not None:
        if len(cameras) < 2:
            raise InputError("rig_std given for a single camera")
        rstd = np.asarray(rig_std, dtype=float)
        if rstd.shape != (6,) or not np.all(np.isfinite(rstd)) or np.any(rstd < 0):
            raise InputError(f"rig_std must be 6 finite numbers >= 0, got {rstd.tolist()}")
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
    if err is not None or rstd is not None:
        head.append(ERROR_CONVENTION)
    if obs is not None:
        head.append("% x_i (2xN): the observed pixels of image i (the points the calibration used); X_i (3xN): "
                    "their target points.")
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
        if err is not None:
            body += _error_lines(cameras[0], err[0] or {}, "")
        body += ["%-- Image size:", f"nx = {int(cameras[0].width)};", f"ny = {int(cameras[0].height)};",
                 "%-- Number of images (stations):", f"n_ima = {n_ima};",
                 f"active_images = {_row([p[0] is not None for p in poses])};",
                 *_station_lines(station_names, n_ima),
                 "%-- Extrinsic parameters (Xc = Rc_i * X + Tc_i):"]
        for i, p in enumerate(poses, start=1):
            body += [_image_comment(i, station_names)] + _pose_lines(p[0], f"_{i}")
            if obs is not None:
                body += _points_lines(obs[i - 1][0], f"_{i}", f"station {i - 1}, camera 0")
        return "\n".join(head + body) + "\n"

    body += ["%-- Intrinsic parameters of the left camera:"] + _intrinsics(used[0], "_left")
    if err is not None:
        body += _error_lines(used[0], err[0] or {}, "_left")
    body += ["", "%-- Intrinsic parameters of the right camera:"] + _intrinsics(used[1], "_right")
    if err is not None:
        body += _error_lines(used[1], err[1] or {}, "_right")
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
        if rstd is not None:
            body += ["%-- Rotation vector uncertainty (3 x the std of the rotation about the axes, to first order):",
                     f"om_error = {_column(3 * rstd[:3])};", "%-- Translation vector uncertainty:",
                     f"T_error = {_column(3 * rstd[3:])};"]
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
        if obs is not None:
            body += _points_lines(obs[i - 1][0], f"_left_{i}", f"station {i - 1}, camera 0")
            body += _points_lines(obs[i - 1][1], f"_right_{i}", f"station {i - 1}, camera 1")
    return "\n".join(head + body) + "\n"


def write_bouguet_m(path: PathArg, cameras: Sequence[CameraModel], T_cam_object_per_station: Sequence,
                    T_cam1_cam0: ArrayLike | None = None, overwrite: bool = False,
                    station_names: Sequence[str] | None = None, *,
                    stds: Sequence[Mapping[str, float] | None] | None = None, rig_std: ArrayLike | None = None,
                    observations: Sequence | None = None) -> Path:
    """Write a Bouguet-toolbox ``.m`` script (see :func:`format_bouguet_m`) atomically.

    An existing file is replaced only with ``overwrite=True`` (else :class:`FileExistsError`);
    a failure leaves nothing behind.
    """
    text = format_bouguet_m(cameras, T_cam_object_per_station, T_cam1_cam0, station_names, stds=stds,
                            rig_std=rig_std, observations=observations)
    return write_texts_atomic([(path, text)], overwrite)[0]


# ------------------------------------------------------------------------------------------
# reading: a .m script (rigcal's or the toolbox's Calib_Results.m) or the toolbox's .mat
# ------------------------------------------------------------------------------------------

_NUMBER = re.compile(r"[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|nan|NaN|NAN|inf|Inf|INF)")


def _strip_m(text: str) -> list[tuple[int, str]]:
    """The script's lines without comments (``%`` outside strings) and with ``...`` continuations joined
    to the next line, each with its 1-based line number."""
    out: list[tuple[int, str]] = []
    for n, line in enumerate(text.lstrip("\ufeff").splitlines(), start=1):
        kept, quote, prev = [], False, ""
        for ch in line:
            if quote:
                kept.append(ch)
                if ch == "'":
                    quote = False
                continue
            if ch == "%" or ch == "#":
                break
            if ch == "'" and (not prev.strip() or prev.rstrip()[-1:] in "=,;([{" or prev.endswith(" ")):
                quote = True
            kept.append(ch)
            prev += ch
        out.append((n, "".join(kept)))
    return out


def _statements(text: str) -> list[tuple[int, str, str]]:
    """``(line, name, expression)`` of every top-level ``name = expression`` of the script."""
    stmts: list[tuple[int, str, str]] = []
    buf, start, depth, quote = "", 0, 0, False
    lines = _strip_m(text)
    for n, line in lines:
        if line.rstrip().endswith("..."):
            line, cont = line.rstrip()[:-3], True
        else:
            cont = False
        for ch in line + ("" if cont else "\n"):
            if not buf.strip():
                start = n
            if quote:
                buf += ch
                quote = ch != "'"
                continue
            if ch == "'" and (depth or buf.rstrip().endswith("=")):
                quote = True
            elif ch in "[{(":
                depth += 1
            elif ch in "]})":
                depth -= 1
            if depth <= 0 and ch in ";,\n":
                if buf.strip():
                    stmts.append((start, buf))
                buf, depth = "", 0
                continue
            buf += ch if not (depth > 0 and ch == "\n") else ";"
    if buf.strip():
        stmts.append((start, buf))
    out = []
    for n, st in stmts:
        m = re.fullmatch(r"\s*([A-Za-z]\w*)\s*=(?!=)\s*(.*?)\s*", st, re.DOTALL)
        if m:
            out.append((n, m.group(1), m.group(2)))
    return out


def _value(expr: str) -> Array | None:
    """A numeric literal (scalar or ``[ ... ]`` matrix, rows by ``;``) as a 2-D array; None for anything else
    (strings, cell arrays, function calls: variables rigcal does not need)."""
    e = expr.strip()
    if e.startswith("[") and e.endswith("]"):
        rows = [r.replace(",", " ").split() for r in e[1:-1].split(";")]
        rows = [r for r in rows if r]
        if not rows:
            return np.zeros((0, 0))
        if not all(_NUMBER.fullmatch(t) for r in rows for t in r) or len({len(r) for r in rows}) != 1:
            return None
        return np.array([[float(t) for t in r] for r in rows])
    if _NUMBER.fullmatch(e):
        return np.array([[float(e)]])
    return None


def parse_bouguet_m(path: PathArg, text: str | None = None) -> dict[str, tuple[Array, int]]:
    """The numeric variables of a toolbox ``.m`` script: name -> (2-D array, line of its assignment).

    Reads ``name = [ a b ; c d ];`` (rows by ``;`` or a new line, ``...`` continuations, ``%`` comments),
    scalars, ``NaN``/``Inf``; other assignments (strings, cell arrays, expressions) are skipped.  No code
    runs.
    """
    p = Path(path)
    if text is None:
        text = read_text(p)
    out: dict[str, tuple[Array, int]] = {}
    for n, name, expr in _statements(text):
        v = _value(expr)
        if v is not None:
            out[name] = (v, n)
        elif _CALIBRATION_VARIABLE.fullmatch(name):
            # a calibration variable rigcal would read but cannot: never read around it as if absent
            raise FormatError(p, n, f"{name} = {shown(expr.strip())}: not a numeric matrix")
    return out


#: the toolbox variables that hold the calibration (others, e.g. strings and cell arrays, are skipped)
_CALIBRATION_VARIABLE = re.compile(r"(?:fc|cc|alpha_c|kc|KK|nx|ny|om|T|R|omc_\d+|Tc_\d+|Rc_\d+)"
                                   r"(?:_left|_right)?(?:_error)?")


def _vector(vars_: Mapping[str, tuple[Array, int | None]], name: str, sizes: tuple[int, ...], path: Path,
            required: bool = True) -> Array | None:
    if name not in vars_:
        if required:
            raise FormatError(path, None, f"no variable {name}: not a Bouguet calibration")
        return None
    v, line = vars_[name]
    flat = np.asarray(v, dtype=float).ravel()
    if flat.size not in sizes or (np.ndim(v) == 2 and min(np.shape(v)) > 1):
        raise FormatError(path, line, f"{name} must hold {' or '.join(map(str, sizes))} numbers, got shape {np.shape(v)}")
    if not np.all(np.isfinite(flat)):
        raise FormatError(path, line, f"{name} has a non-finite value")
    return flat


def _camera_from_vars(vars_, suffix: str, size_suffix: str, name: str, path: Path
                      ) -> tuple[CameraModel, Array | None]:
    fc = _vector(vars_, f"fc{suffix}", (2,), path)
    cc = _vector(vars_, f"cc{suffix}", (2,), path)
    alpha = _vector(vars_, f"alpha_c{suffix}", (1,), path, required=False)
    kc = _vector(vars_, f"kc{suffix}", (1, 2, 4, 5), path, required=False)
    nx = _vector(vars_, f"nx{size_suffix}", (1,), path, required=size_suffix == "")
    ny = _vector(vars_, f"ny{size_suffix}", (1,), path, required=size_suffix == "")
    if nx is None or ny is None:
        nx = _vector(vars_, "nx", (1,), path)
        ny = _vector(vars_, "ny", (1,), path)
        size_suffix = ""
    for key, v in ((f"nx{size_suffix}", nx), (f"ny{size_suffix}", ny)):
        if not (float(v[0]).is_integer() and 1 <= v[0] <= MAX_IMAGE_SIDE):
            raise FormatError(path, vars_[key][1], f"{key} must be a whole number of pixels in 1..{MAX_IMAGE_SIDE}, "
                                                   f"got {v[0]:g}")
    if not (fc[0] > 0 and fc[1] > 0):
        raise FormatError(path, vars_[f"fc{suffix}"][1], f"fc{suffix}: focal lengths must be positive, got "
                                                         f"{fc[0]:g}, {fc[1]:g}")
    a = 0.0 if alpha is None else float(alpha[0])
    k = np.zeros(5)
    if kc is not None:
        k[:kc.size] = kc
    dist = dict(zip(KC_ORDER, k.tolist()))
    terms = [t for t, on in (("radial3", dist["k1"]), ("radial5", dist["k2"]), ("radial7", dist["k3"]),
                             ("decentering2", dist["p1"] or dist["p2"])) if on != 0.0]
    cam = CameraModel(width=round(float(nx[0])), height=round(float(ny[0])), fx=float(fc[0]),
                      fy=float(fc[1]), cx=float(cc[0]), cy=float(cc[1]), skew=a * float(fc[0]), terms=tuple(terms),
                      distortion={p: v for p, v in dist.items() if v != 0.0}, name=name)
    return cam, _covariance_from_errors(vars_, suffix, cam, path)


def _covariance_from_errors(vars_, suffix: str, cam: CameraModel, path: Path) -> Array | None:
    """Diagonal covariance (std = error / 3) of the camera's parameters from the ``*_error`` fields, when
    all of them are present; else None (module docs: the toolbox keeps no correlations)."""
    names = (f"fc{suffix}_error", f"cc{suffix}_error", f"alpha_c{suffix}_error", f"kc{suffix}_error")
    if not all(n in vars_ for n in names):
        return None
    fe = _vector(vars_, names[0], (2,), path)
    ce = _vector(vars_, names[1], (2,), path)
    ae = _vector(vars_, names[2], (1,), path)
    ke = np.zeros(5)
    kv = _vector(vars_, names[3], (1, 2, 4, 5), path)
    ke[:kv.size] = kv
    for name, v in zip(names, (fe, ce, ae, kv)):
        if np.any(v < 0):
            raise FormatError(path, vars_[name][1], f"{name}: an uncertainty cannot be negative")
    std = {"fx": fe[0], "fy": fe[1], "cx": ce[0], "cy": ce[1], "skew": ae[0] * cam.fx,
           **dict(zip(KC_ORDER, ke.tolist()))}
    return np.diag([(std[n] / 3.0) ** 2 for n in cam.param_names])


def _pose_from_vars(vars_, path: Path) -> Array:
    T = _vector(vars_, "T", (3,), path)
    R = vars_.get("R")
    if R is not None and np.shape(R[0]) == (3, 3):
        Rm = np.asarray(R[0], float)
        if not (np.all(np.isfinite(Rm)) and np.allclose(Rm @ Rm.T, np.eye(3), atol=1e-6)
                and np.linalg.det(Rm) > 0):
            raise FormatError(path, R[1], "R is not a rotation matrix")
    else:
        Rm = matrix_from_rotvec(_vector(vars_, "om", (3,), path))
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = Rm, T
    return out


def _check_station_poses(vars_: Mapping[str, tuple[Array, int | None]], path: Path) -> None:
    """The per-image extrinsics ``omc_i``, ``Tc_i`` (3 numbers) and ``Rc_i`` (a rotation), when present:
    not used for the models, but a damaged one means a damaged file.  NaN marks an image not seen."""
    for name, (v, line) in vars_.items():
        m = re.fullmatch(r"(omc|Tc|Rc)_\d+(?:_left|_right)?", name)
        if m is None:
            continue
        a = np.asarray(v, dtype=float)
        if m.group(1) == "Rc":
            if a.shape != (3, 3):
                raise FormatError(path, line, f"{name} must be a 3x3 rotation matrix, got shape {a.shape}")
            if not np.all(np.isnan(a)) and not (np.all(np.isfinite(a)) and np.allclose(a @ a.T, np.eye(3), atol=1e-5)
                                                and np.linalg.det(a) > 0):
                raise FormatError(path, line, f"{name} is not a rotation matrix")
        elif a.size != 3:
            raise FormatError(path, line, f"{name} must hold 3 numbers, got shape {a.shape}")


def models_from_bouguet_vars(vars_: Mapping[str, tuple[Array, int | None]], path: PathArg,
                             format_name: str = "bouguet") -> ModelSet:
    """The :class:`~rigcal.result.ModelSet` of the toolbox's variables (``fc``... or ``fc_left``/``fc_right``)."""
    p = Path(path)
    _check_station_poses(vars_, p)
    if "fc_left" in vars_ or "fc_right" in vars_:
        left, cov_l = _camera_from_vars(vars_, "_left", "", "left", p)
        right, cov_r = _camera_from_vars(vars_, "_right", "_right", "right", p)
        if "T" not in vars_:
            raise FormatError(p, None, "stereo file without T (and om or R): the right camera's pose is unknown")
        return ModelSet(cameras=[left, right], camera_names=["left", "right"],
                        T_cam_cam0=[np.eye(4), _pose_from_vars(vars_, p)], covariances=[cov_l, cov_r],
                        source=str(p), format=format_name)
    cam, cov = _camera_from_vars(vars_, "", "", "cam0", p)
    return ModelSet(cameras=[cam], camera_names=["cam0"], T_cam_cam0=[np.eye(4)], covariances=[cov],
                    source=str(p), format=format_name)


def read_bouguet_m(path: PathArg, text: str | None = None) -> ModelSet:
    """The camera model(s) of a toolbox ``.m`` script, rigcal's or the toolbox's ``Calib_Results.m`` /
    ``Calib_Results_stereo.m`` (variables: module docstring).  :class:`FormatError` for what it cannot use."""
    p = Path(path)
    try:
        vars_ = parse_bouguet_m(p, text)
        return models_from_bouguet_vars(vars_, p)
    except FormatError:
        raise
    except (ValueError, TypeError) as e:
        raise FormatError(p, None, f"not a usable Bouguet calibration: {e}") from None


def read_bouguet_mat(path: PathArg) -> ModelSet:
    """The camera model(s) of the toolbox's ``Calib_Results.mat`` / ``Calib_Results_stereo.mat``
    (``scipy.io.loadmat``; the same variables as the ``.m``)."""
    p = Path(path)
    import scipy.io  # 0.15 s at start-up: only for a .mat file

    try:
        raw = scipy.io.loadmat(str(p), squeeze_me=False, struct_as_record=True)
    except FileNotFoundError:
        raise FormatError(p, None, "no such file") from None
    except (ValueError, TypeError, OSError, NotImplementedError, scipy.io.matlab.MatReadError) as e:
        raise FormatError(p, None, f"not a readable Matlab .mat file: {e}") from None
    vars_ = {}
    for k, v in raw.items():
        if k.startswith("__") or not isinstance(v, np.ndarray) or v.dtype.kind not in "biuf":
            continue
        vars_[k] = (np.atleast_2d(np.asarray(v, dtype=float)), None)
    try:
        return models_from_bouguet_vars(vars_, p, "bouguet")
    except FormatError:
        raise
    except (ValueError, TypeError) as e:
        raise FormatError(p, None, f"not a usable Bouguet calibration: {e}") from None
