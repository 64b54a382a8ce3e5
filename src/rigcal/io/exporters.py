"""Export camera models to other tools' formats: OpenCV (YAML, JSON), mrcal, Kalibr, ROS camera_info.

:func:`export_model` is the one entry point (``rigcal export``); it picks the cameras, makes each one
expressible in the format (:func:`express`) and hands them to the format's writer
(:mod:`.opencv_yaml`, :mod:`.mrcal_model`, :mod:`.kalibr`, :mod:`.ros_camera_info`), then writes the
file atomically (never replacing a file unless ``overwrite``).

What each format holds (rigcal's model: DESIGN section 3, docs/conventions.md):

=============  ==========================  ======  =====================================
format         coefficients                skew    cameras per file
=============  ==========================  ======  =====================================
opencv(-json)  k1 k2 k3 p1 p2 s1 s2 s3 s4  no [1]  one, or the whole rig (R, T per camera)
mrcal          k1 k2 k3 p1 p2 s1 s2 s3 s4  no      one (rt_cam_ref w.r.t. cam0)
kalibr         k1 k2 p1 p2                 no      the rig (T_cn_cnm1 chain)
ros            k1 k2 k3 p1 p2              no      one
=============  ==========================  ======  =====================================

[1] ``cv2.projectPoints`` and ``cv2.undistortPoints`` ignore ``K[0,1]`` (checked), so a skew written
there would be silently lost by every OpenCV user.

The lens models beyond rigcal's callab model (:mod:`rigcal.camera.family`) go where the format has
them, exactly: ``rational`` to OpenCV (8 or 12 coefficients), mrcal (LENSMODEL_OPENCV8/12) and ROS
(rational_polynomial); ``kb4`` to OpenCV (``distortion_model: fisheye``, cv2.fisheye's k1..k4), Kalibr
(pinhole-equi) and ROS (equidistant); ``omni`` to Kalibr (omni-radtan); ``splined`` to mrcal
(LENSMODEL_SPLINED_STEREOGRAPHIC_order=3, the same parameterisation).  Elsewhere they are refused
with the reason; ``approximate`` refits only within the callab model.

A model that uses more than its format holds (p3 anywhere; skew anywhere; k3 or thin prism in
Kalibr; thin prism in ROS) is refused with a ValueError saying exactly what, unless
``approximate=True``.  Then the expressible parameters are refitted: fx, fy, cx, cy and the
coefficients of the camera's own terms (when only skew is lost), or fx, fy, cx, cy and every
coefficient the format holds (when a distortion term is lost), by least squares on the projection
over the image -- the rays of a grid of pixels covering the image (by the original model) must
project to the same pixels.  The warning names what was lost and the largest pixel error of the
approximation over a denser grid (and, for comparison, of simply dropping the terms).  A term whose
coefficients are all exactly zero is no loss and is dropped silently.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from rigcal._version import __version__
from rigcal.arguments import check_path
from rigcal.analysis.refit import projection_error, refit, restricted, splined_refit
from rigcal.camera import DISTORTION_TERMS, CameraModel
from rigcal.errors import InputError
from rigcal import geometry as geo
from rigcal.geometry import check_transform
from rigcal.io.kalibr import format_camchain
from rigcal.io.mrcal_inputs import optimization_inputs
from rigcal.io.mrcal_model import format_cameramodel
from rigcal.io.opencv_yaml import essential_fundamental, format_opencv
from rigcal.io.ros_camera_info import format_camera_info
from rigcal.io.textfile import write_text_atomic
from rigcal.result import ModelSet, check_models

PathArg = str | PathLike[str]
Array = NDArray[np.float64]


class ApproximationWarning(UserWarning):
    """An exported model is an approximation of the calibrated one (the message says how close)."""


@dataclass(frozen=True)
class FormatSpec:
    """What a format can hold."""

    name: str
    title: str                          # as used in messages: "OpenCV", "Kalibr (pinhole-radtan)", ...
    coeffs: tuple[str, ...]             # rigcal coefficients the format holds
    skew_reason: str                    # why skew is lost ("" if the format holds skew)
    rig: bool                           # holds several cameras in one file
    #: the non-callab lens models the format holds, each with the coefficients it holds of it
    lens_models: tuple[tuple[str, tuple[str, ...]], ...] = ()

    @property
    def terms(self) -> tuple[str, ...]:
        """rigcal's terms whose coefficients the format holds (all of them)."""
        return tuple(t for t, ps in DISTORTION_TERMS.items() if all(p in self.coeffs for p in ps))


_OCV = ("k1", "k2", "k3", "p1", "p2", "s1", "s2", "s3", "s4")
_RATIONAL = ("rational", ("k1", "k2", "k3", "k4", "k5", "k6", "p1", "p2", "s1", "s2", "s3", "s4"))
_KB4 = ("kb4", ("k1", "k2", "k3", "k4"))
FORMATS: dict[str, FormatSpec] = {
    "opencv": FormatSpec("opencv", "OpenCV", _OCV, "OpenCV's projectPoints and undistortPoints ignore K[0,1]",
                         True, (_RATIONAL, _KB4)),
    "opencv-json": FormatSpec("opencv-json", "OpenCV", _OCV,
                              "OpenCV's projectPoints and undistortPoints ignore K[0,1]", True, (_RATIONAL, _KB4)),
    "mrcal": FormatSpec("mrcal", "mrcal", _OCV, "mrcal's intrinsics are fx, fy, cx, cy (no skew)", False,
                        (_RATIONAL, ("splined", ()))),
    "kalibr": FormatSpec("kalibr", "Kalibr (pinhole-radtan)", ("k1", "k2", "p1", "p2"),
                         "Kalibr's pinhole intrinsics are fu, fv, pu, pv (no skew)", True,
                         (_KB4, ("omni", ("xi", "k1", "k2", "p1", "p2")))),
    "ros": FormatSpec("ros", "ROS camera_info (plumb_bob)", ("k1", "k2", "k3", "p1", "p2"),
                      "ROS's image_geometry and OpenCV ignore K[0,1]", False,
                      (("rational", ("k1", "k2", "k3", "k4", "k5", "k6", "p1", "p2")), _KB4)),
}


# ============================================================================================
# making a model expressible
# ============================================================================================

@dataclass
class Approximation:
    """How an exported camera differs from the calibrated one."""

    camera: str
    format: str
    lost: list[str]                     # what the format cannot hold, one phrase each
    refitted: tuple[str, ...]           # parameters refitted
    max_error: float                    # px, max over the image of |approx - original| projection
    rms_error: float                    # px
    max_error_dropped: float            # px, the same for simply dropping the lost terms
    values: dict[str, float] = field(default_factory=dict)   # the refitted parameters' values

    def message(self) -> str:
        head = f"{self.format}: camera {self.camera!r}: {'; '.join(self.lost)}."
        if not self.refitted:
            return (f"{head} The least-squares refit did not improve on dropping the terms, so they are dropped "
                    f"without a refit: max error {self.max_error:.3g} px, RMS {self.rms_error:.3g} px")
        if not self.values:         # another lens model refitted: nothing to drop instead
            return (f"{head} Approximated by refitting {' '.join(self.refitted)} by least squares over the image: "
                    f"max error {self.max_error:.3g} px, RMS {self.rms_error:.3g} px")
        fitted = ", ".join(f"{k} = {_fmt(v)}" for k, v in self.values.items())
        return (f"{head} Approximated by refitting {' '.join(self.refitted)} by least squares over the image "
                f"({fitted}): max error {self.max_error:.3g} px, RMS {self.rms_error:.3g} px (dropping the terms "
                f"without a refit: max {self.max_error_dropped:.3g} px)")


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def lost_parts(camera: CameraModel, spec: FormatSpec) -> list[str]:
    """What ``camera`` uses that ``spec`` cannot hold, one phrase each (empty: exact)."""
    lost = []
    for term in camera.terms:
        params = DISTORTION_TERMS[term]
        missing = [p for p in params if p not in spec.coeffs]
        if missing and any(camera.distortion.get(p, 0.0) != 0.0 for p in params):
            vals = ", ".join(f"{p} = {_fmt(camera.distortion[p])}" for p in params)
            lost.append(f"{term} ({vals}) has no {spec.title} equivalent")
    if camera.skew != 0.0 and spec.skew_reason:
        lost.append(f"skew {_fmt(camera.skew)} px: {spec.skew_reason}")
    return lost


def express(camera: CameraModel, fmt: str, approximate: bool = False
            ) -> tuple[CameraModel, Approximation | None]:
    """``camera`` as the format ``fmt`` can hold it, and how it was approximated (None: exact).

    Raises ValueError naming what cannot be expressed unless ``approximate``.
    """
    spec = _spec(fmt)
    if camera.model != "callab":
        held = dict(spec.lens_models)
        if camera.model not in held and "splined" in held and approximate:
            return _splined_approximation(camera, fmt, spec)
        return _express_lens(camera, fmt, spec), None
    own = tuple(t for t in camera.terms if t in spec.terms)
    lost = lost_parts(camera, spec)
    keep_skew = not spec.skew_reason
    if not lost:
        return restricted(camera, own, keep_skew), None
    if not approximate:
        raise InputError(f"{fmt}: camera {camera.name!r} cannot be written exactly: {'; '.join(lost)} "
                         f"(approximate=True refits the parameters {spec.title} holds and reports the error)",
                         option="approximate")
    distortion_lost = any(not m.startswith("skew") for m in lost)
    terms = spec.terms if distortion_lost else own
    dropped = restricted(camera, own, keep_skew)
    fitted, names = refit(camera, terms, keep_skew)
    err = projection_error(camera, fitted)
    err_dropped = projection_error(camera, dropped)
    if not err[0] <= err_dropped[0]:        # the refit can only help; guard against a failed fit
        fitted, err, names = dropped, err_dropped, ()
    # coefficients the fit left at exactly zero (terms newly switched on but unused) are fine as they are
    values = {n: float(fitted.params[fitted.param_names.index(n)]) for n in names}
    return fitted, Approximation(camera.name, fmt, lost, names, err[0], err[1], err_dropped[0], values)


def _splined_approximation(camera: CameraModel, fmt: str, spec: FormatSpec) -> tuple[CameraModel, Approximation]:
    """A lens model the format lacks, refitted as its splined stereographic model
    (:func:`rigcal.analysis.refit.splined_refit`)."""
    fitted = splined_refit(camera)
    err = projection_error(camera, fitted)
    label = spec.title.split(" (")[0]
    lost = [f"the {camera.model} lens model has no {label} equivalent"]
    return fitted, Approximation(camera.name, fmt, lost, (f"the control points of {fitted.lens.mrcal_name()}",),
                                 err[0], err[1], float("inf"))


def _express_lens(camera: CameraModel, fmt: str, spec: FormatSpec) -> CameraModel:
    """A camera of a lens model other than callab, exactly as the format holds it, or InputError."""
    held = dict(spec.lens_models)
    label = spec.title.split(" (")[0]
    if camera.model not in held:
        kinds = ", ".join(["callab"] + list(held))
        refit_note = (" (approximate=True refits it as the splined stereographic model and reports the error)"
                      if "splined" in held else "")
        raise InputError(f"{fmt}: camera {camera.name!r}: the {camera.model} lens model has no {label} "
                         f"equivalent ({label} holds the models {kinds}){refit_note}",
                         option="approximate" if refit_note else None)
    coeffs = held[camera.model] or tuple(camera.distortion)        # () holds every coefficient of the model
    lost = [f"{p} = {_fmt(v)}" for p, v in camera.distortion.items() if p not in coeffs and v != 0.0]
    if camera.skew != 0.0:
        lost.append(f"skew {_fmt(camera.skew)} px")
    if lost:
        raise InputError(f"{fmt}: camera {camera.name!r}: {', '.join(lost)} of its {camera.model} model cannot be "
                         f"written to {label} (approximations are made within the callab model only)")
    return camera


def _spec(fmt: str) -> FormatSpec:
    if fmt not in FORMATS:
        raise InputError(f"unknown format {fmt!r}; the formats are {', '.join(FORMATS)}", option="fmt")
    return FORMATS[fmt]


# ============================================================================================
# export
# ============================================================================================

@dataclass
class Export:
    """The text of an export and what the user should be told about it."""

    format: str
    text: str
    cameras: list[str]                  # names of the cameras written
    approximations: list[Approximation]
    notes: list[str]


def _overlaps(models, idx: Sequence[int]) -> list[list[int]] | None:
    """Per written camera, the written cameras that saw the target at a common station (or None)."""
    cal = models.calibration
    if cal is None:
        return None
    obs = cal.observations
    stations = [set(np.unique(obs.station[obs.camera == c]).tolist()) for c in idx]
    return [[j for j in range(len(idx)) if j != i and stations[i] & stations[j]] for i in range(len(idx))]


#: metres per length unit (the units a calibration's translations can be in)
METRES_PER_UNIT = {"mm": 1e-3, "cm": 1e-2, "m": 1.0, "in": 0.0254}
#: formats whose translations are in a fixed unit: Kalibr's camchain holds metres
FORMAT_UNITS = {"kalibr": "m"}


def translation_scale_for(models, fmt: str, translation_scale: float | None = None,
                          length_unit: str | None = None) -> float:
    """The factor the translations of ``models`` are written with in ``fmt``: ``translation_scale`` when given;
    else, for a format with a fixed unit (:data:`FORMAT_UNITS`), from the calibration's length unit
    (``length_unit``, else the one the file records: ``ModelSet.length_unit``) to that unit, an InputError
    when neither is known; else 1 (the file keeps the calibration's unit)."""
    if translation_scale is not None:
        if not (np.isfinite(translation_scale) and translation_scale > 0):
            raise InputError(f"the translation scale must be a positive number, got {translation_scale}",
                             option="translation_scale")
        return float(translation_scale)
    target = FORMAT_UNITS.get(fmt)
    if target is None:
        return 1.0
    unit = length_unit or getattr(ModelSet.of(models), "length_unit", None)
    if unit is None:
        raise InputError(f"{fmt} holds translations in {target}; the length unit of these models is not known "
                         f"(the file does not say it): give the unit (length_unit: mm, cm, m, in) or the factor "
                         f"(translation_scale)", option="export_unit")
    if unit not in METRES_PER_UNIT:
        raise InputError(f"unknown length unit {unit!r}: one of {', '.join(METRES_PER_UNIT)}", option="length_unit")
    return METRES_PER_UNIT[unit] / METRES_PER_UNIT[target]


def _board(provenance: dict) -> tuple[int, int, float] | None:
    """``(board_width, board_height, square_size)`` of a detected chessboard or circle grid (the pattern
    of the calibration's provenance), or None."""
    text = provenance.get("pattern")
    if not isinstance(text, str):
        return None
    parts = text.split(":")
    if len(parts) < 3 or parts[0] not in ("chessboard", "circles", "acircles", "charuco"):
        return None
    try:
        cols, rows = (int(x) for x in parts[1].lower().split("x"))
        return cols, rows, float(parts[2])
    except ValueError:
        return None


def opencv_sample_entries(models, idx: list[int], cams: list, Ts: list | None) -> list[tuple[str, object]]:
    """What OpenCV's calibration sample writes beside a camera, for a rigcal calibration's cameras ``idx``:
    ``nframes``, ``board_width``, ``board_height``, ``square_size`` (when the target is known),
    ``avg_reprojection_error`` (RMS of the inliers' residual norms, as the sample computes it),
    ``per_view_reprojection_errors`` (the same per view) and ``extrinsic_parameters`` (a view per row: the
    rotation vector and translation of ``T_cam_object``, the target in the camera); keys suffixed ``_<i>``
    in a rig file, which also gets ``E_<i>`` and ``F_<i>`` of each camera with the first
    (:func:`rigcal.io.opencv_yaml.essential_fundamental`, cv2.stereoCalibrate's convention).  Only the pair
    matrices for a model set without its calibration."""
    cal = models.calibration
    out: list[tuple[str, object]] = []
    rig = Ts is not None
    if cal is not None:
        board = _board(cal.provenance)
        if board is not None:
            out += [("board_width", board[0]), ("board_height", board[1]), ("square_size", float(board[2]))]
        obs = cal.observations
        ok = cal.inlier & np.all(np.isfinite(cal.residuals), axis=1)
        norms2 = np.sum(cal.residuals ** 2, axis=1)
        for k, c in enumerate(idx):
            sfx = f"_{k}" if rig else ""
            mine = ok & (obs.camera == c)
            views = [s for s in range(len(cal.T_cam0_object))
                     if cal.T_cam0_object[s] is not None and np.any(mine & (obs.station == s))]
            if not views:
                continue
            per = np.array([[np.sqrt(np.mean(norms2[mine & (obs.station == s)]))] for s in views])
            ext = np.array([np.r_[geo.rotvec_from_matrix((T := cal.T_cam_cam0[c] @ cal.T_cam0_object[s])[:3, :3]),
                                  T[:3, 3]] for s in views])
            out += [(f"nframes{sfx}", len(views)),
                    (f"avg_reprojection_error{sfx}", float(np.sqrt(np.mean(norms2[mine])))),
                    (f"per_view_reprojection_errors{sfx}", per), (f"extrinsic_parameters{sfx}", ext)]
    if rig:
        for k in range(1, len(idx)):
            E, F = essential_fundamental(cams[0].K, cams[k].K, np.asarray(Ts[k], float))
            out += [(f"E_{k}", E), (f"F_{k}", F)]
    return out


def render_export(models, fmt: str, camera: str | int | None = None, approximate: bool = False,
                  translation_scale: float | None = None, length_unit: str | None = None) -> Export:
    """The file text of ``models`` in format ``fmt`` (no file is written); see :func:`export_model`."""
    spec = _spec(fmt)
    n = len(models.cameras)
    notes: list[str] = []
    if camera is not None:
        idx = [models.camera_index(camera)]
    elif spec.rig:
        idx = list(range(n))
    else:
        idx = [0]
        if n > 1:
            label = spec.title.split(" (")[0]
            notes.append(f"{label} holds one camera per file: wrote camera {models.camera_names[0]!r}, the "
                         f"first (choose another by name or index; the others are "
                         f"{', '.join(models.camera_names[1:])})")
    cams, approx = [], []
    for i in idx:
        c, a = express(models.cameras[i], fmt, approximate)
        cams.append(c)
        if a is not None:
            approx.append(a)
    names = [models.camera_names[i] for i in idx]
    # the unit after the models: a camera the format cannot hold is said first; one camera alone writes no
    # translation (Kalibr's first camera has no T_cn_cnm1), so its unit does not matter
    if len(idx) > 1 or fmt not in FORMAT_UNITS or translation_scale is not None:
        translation_scale = translation_scale_for(models, fmt, translation_scale, length_unit)
    else:
        translation_scale = 1.0
    T0 = np.linalg.inv(check_transform(models.T_cam_cam0[idx[0]], name=f"T_cam_cam0 of {names[0]}"))
    Ts = []
    for i in idx:
        T = check_transform(models.T_cam_cam0[i], name=f"T_cam_cam0 of {models.camera_names[i]}") @ T0
        T = T.copy()
        T[:3, 3] *= translation_scale
        Ts.append(T)
    Ts[0] = np.eye(4)
    origin = f"rigcal {__version__} from {models.source or 'a calibration'}"
    unit = "" if translation_scale == 1.0 else f" times {translation_scale!r}"
    known = length_unit or models.length_unit
    if fmt in ("opencv", "opencv-json"):
        rig = len(idx) > 1
        extra = opencv_sample_entries(models, idx, cams, Ts if rig else None)
        text = format_opencv(cams, names, Ts if rig else None, "json" if fmt == "opencv-json" else "yaml", extra)
    elif fmt == "mrcal":
        i = idx[0]
        T = check_transform(models.T_cam_cam0[i]).copy()
        T[:3, 3] *= translation_scale
        solve = _mrcal_solve(models, i, bool(approx), translation_scale, notes)
        text = format_cameramodel(cams[0], T, solve=solve, comments=[
            f"written by {origin}: camera {names[0]!r}",
            f"reference frame: rigcal's rig frame cam0 (camera {models.camera_names[0]!r}); translations in the "
            f"calibration's length unit{'' if known is None else f' ({known})'}{unit}"])
    elif fmt == "kalibr":
        text = format_camchain(cams, names, Ts, _overlaps(models, idx), [
            f"Kalibr camera chain written by {origin}",
            f"translations in metres (the calibration's {known or 'length unit'}{unit})"])
    else:
        text = format_camera_info(cams[0], names[0], [f"written by {origin}: camera {names[0]!r}"])
    return Export(fmt, text, names, approx, notes)


def _mrcal_solve(models, i: int, approximated: bool, translation_scale: float, notes: list[str]
                 ) -> tuple[dict, int] | None:
    """mrcal's optimization_inputs of the calibration camera ``i`` came from, with its translations times
    ``translation_scale`` (:mod:`rigcal.io.mrcal_inputs`), or None with a note saying why there is none."""
    cal = models.calibration
    if cal is None:
        return None         # a model file of another tool: no observations to give
    if approximated:
        notes.append("mrcal: no optimization_inputs: the written model is an approximation, not the solve's "
                     "optimum (mrcal's uncertainty tools need the optimum)")
        return None
    try:
        inputs, more = optimization_inputs(cal)
    except InputError as e:
        notes.append(f"mrcal: no optimization_inputs: {e}")
        return None
    notes.extend(f"mrcal: {m}" for m in more)
    if translation_scale != 1.0:
        for key in ("extrinsics_rt_fromref", "frames_rt_toref"):
            inputs[key][:, 3:] *= translation_scale
        inputs["calibration_object_spacing"] *= translation_scale
    return inputs, i


def export_model(models, fmt: str, path: PathArg, camera: str | int | None = None, approximate: bool = False,
                 overwrite: bool = False, *, translation_scale: float | None = None, length_unit: str | None = None,
                 warn: Callable[[str], None] | None = None, note: Callable[[str], None] | None = None) -> Path:
    """Write ``models`` (a :class:`~rigcal.result.Calibration` or :class:`~rigcal.result.ModelSet`) to
    ``path`` in format ``fmt``.

    ``fmt``: ``opencv`` (YAML), ``opencv-json``, ``mrcal``, ``kalibr`` or ``ros``.  ``camera`` (name or
    index) writes that camera alone; without it the rig formats (OpenCV, Kalibr) get every camera and
    the one-camera formats (mrcal, ROS) the first (a note says so).  ``approximate``: refit what the
    format cannot hold instead of refusing (module docstring); each approximation is reported through
    ``warn`` (default: :class:`ApproximationWarning`), notes through ``note`` (default: dropped).
    A format with a fixed unit (Kalibr: metres) gets the translations converted from the calibration's
    length unit (``length_unit``, else the one the calibration records, ``settings["length_unit"]``);
    ``translation_scale`` multiplies them instead (e.g. 0.001: mm to metres); one of them is needed when
    the unit is not known.  Raises ValueError (unknown format or camera, inexpressible model, unknown
    unit), FileExistsError.
    """
    check_models(models, "export")
    check_path(path, "export")
    ex = render_export(ModelSet.of(models), fmt, camera, approximate, translation_scale, length_unit)
    out = write_text_atomic(path, ex.text, overwrite)
    for a in ex.approximations:
        if warn is None:
            warnings.warn(a.message(), ApproximationWarning, stacklevel=2)
        else:
            warn(a.message())
    for m in ex.notes:
        if note is not None:
            note(m)
    return out


__all__ = ["FORMATS", "FORMAT_UNITS", "METRES_PER_UNIT", "FormatSpec", "Approximation", "ApproximationWarning", "Export",
           "express", "lost_parts", "refit", "projection_error", "render_export", "export_model",
           "translation_scale_for", "opencv_sample_entries"]
