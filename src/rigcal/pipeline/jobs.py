"""Whole jobs as library calls: read input files, calibrate, run the hand-eye stage, write the outputs.

These are the functions the ``rigcal`` command calls (one each); they are equally usable from Python.
This module sits above ``io``, ``detect``, ``calib`` and ``handeye`` and joins them; no algorithm
imports it.  The image jobs are :func:`detect_images` (:mod:`rigcal.pipeline.detection`),
:func:`refine_pts` (:mod:`rigcal.pipeline.refinement`) and :func:`calibrate_images`, which hands the
detected :class:`~rigcal.dataset.Dataset` to Stage 1 in memory.  OpenCV and Dask are loaded only by
the tasks that need them, and the image pipeline only by :func:`calibrate_images` (start-up), so a
calibration from ``.pts`` files loads none of them.
"""

from __future__ import annotations

import dataclasses
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from rigcal import geometry as geo
from rigcal.analysis.fit_check import check_invertible
from rigcal.arguments import check_paths
from rigcal.analysis.model_check import check_model
from rigcal.calib.bundle import IntrinsicsOptions
from rigcal.calib.known_intrinsics import check_known_cameras, guess_from_cameras, hold_all, with_terms
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1, parse_model_spec
from rigcal.camera import lens_model
from rigcal.dataset import Dataset
from rigcal.errors import InputError, OutputExistsError
from rigcal.handeye.calibrate import HandEyeError, HandEyeOptions, calibrate_handeye
from rigcal.inverse_model import DEFAULT_TOL_PX
from rigcal.io.bouguet import calibration_stds, format_bouguet_m, station_observations
from rigcal.io.importers import load_models
from rigcal.io.par import format_par
from rigcal.io.poses import read_poses
from rigcal.io.pts import find_pts_files, read_pts_file, read_pts_folder
from rigcal.io.textfile import write_texts_atomic
from rigcal.result import Calibration, HandEyeResult, calibration_json_text

if TYPE_CHECKING:
    from rigcal.pipeline.detection import DetectReport

__all__ = ["read_dataset", "calibrate_pts", "calibrate_images", "run_handeye", "robot_poses_for", "OutputPaths",
           "write_outputs", "stage1_options", "parse_terms", "compare_with_truth", "check_model_fit",
           "KnownCameras", "known_camera_models", "stage1_with_known_cameras"]

Array = NDArray[np.float64]
PathArg = str | os.PathLike


def parse_terms(text: str | None, model: str = "callab") -> tuple[str, ...] | str | None:
    """``"radial3,radial5"`` -> ``("radial3", "radial5")``, validated as terms of the lens ``model``
    (``""``/``none``/``pinhole``: none; ``auto``: chosen from the data; None stays None, the model's
    default)."""
    if text is None:
        return None
    if text.strip().lower() == "auto":
        return "auto"
    if text.strip().lower() in ("none", "pinhole"):
        return lens_model(model).check_terms(())
    terms = [t for t in text.replace(" ", "").split(",") if t]
    return lens_model(model).check_terms(terms)


def read_dataset(paths: PathArg | Sequence[PathArg]) -> Dataset:
    """The stations of CalLab ``.pts`` files and/or folders of them, in natural order of the names.

    Each station is named by its key (a ``# rigcal station:`` header comment, else the file's own
    name) and keeps ``T_world_tcp = None`` where the file marks its pose a placeholder.  Raises
    :class:`rigcal.errors.FormatError` (file, line, reason) for anything malformed.
    """
    return read_pts_folder(find_pts_files(check_paths(paths, "read_dataset")))


@dataclass
class KnownCameras:
    """Cameras to start Stage 1 from or to hold (``rigcal calibrate --intrinsic-guess`` /
    ``--fix-intrinsics``): a model file any rigcal reader takes, and whether its intrinsics are held."""

    path: PathArg
    hold: bool = False


def known_camera_models(path: PathArg, dataset: Dataset) -> list:
    """The cameras of the model file ``path`` (:func:`rigcal.io.importers.load_models`) for ``dataset``'s
    cameras: by name when the file names them all, else in order; InputError naming what does not fit."""
    models = load_models(path)
    names = list(dataset.camera_names)
    if set(names) <= set(models.camera_names):
        cams = [models.cameras[models.camera_names.index(n)] for n in names]
    else:
        cams = list(models.cameras)
    return check_known_cameras(dataset, cams, str(path))


def stage1_with_known_cameras(dataset: Dataset, options: Stage1Options | None, known: KnownCameras | None,
                              progress: Callable[[str], None] | None = None) -> Calibration:
    """:func:`calibrate_stage1`, started from ``known`` cameras when given: their lens models, every pose
    through them; with ``known.hold`` their intrinsics held (the rig and the stations solved only, no
    choice of terms).  As a guess (OpenCV's CALIB_USE_INTRINSIC_GUESS: the file gives values, the options
    the model): a camera whose file has the lens family ``options`` give it takes ``options``' terms
    (:func:`rigcal.calib.known_intrinsics.with_terms`); with ``terms="auto"``, or another family in the
    file, the file's terms (the automatic choice starts from them)."""
    options = options or Stage1Options()
    if known is None:
        return calibrate_stage1(dataset, options, progress=progress)
    cams = known_camera_models(known.path, dataset)
    guess = guess_from_cameras(dataset, cams)
    if not known.hold and not options.auto_terms:
        cams = [with_terms(c, options.terms_for(c.name)) if c.model == options.model_for(c.name) else c
                for c in cams]
        guess = dataclasses.replace(guess, cameras=cams)
    specs = {c.name: (c.lens.spec() if hasattr(c.lens, "spec") else c.model) for c in cams}
    terms = {c.name: tuple(c.terms) for c in cams}
    opts = dataclasses.replace(options, camera_models=specs, camera_terms=terms)
    if known.hold:
        iopt = options.intrinsics or IntrinsicsOptions()
        if iopt.fix_principal_point or iopt.fix_aspect_ratio or iopt.fixed or iopt.estimate_skew:
            raise InputError("held intrinsics are held whole: fix_principal_point, fix_aspect_ratio, fixed and "
                             "estimate_skew have nothing left to act on", option="fixed_intrinsics")
        opts = dataclasses.replace(opts, terms=None,
                                   intrinsics=dataclasses.replace(iopt, camera_fixed={**iopt.camera_fixed,
                                                                                       **hold_all(cams)}))
    cal = calibrate_stage1(dataset, opts, initial=guess, progress=progress)
    cal.provenance.update({"fixed_intrinsics" if known.hold else "intrinsic_guess": str(known.path)})
    return cal


def calibrate_pts(paths: Sequence[PathArg], options: Stage1Options | None = None,
                  progress: Callable[[str], None] | None = None, known: KnownCameras | None = None) -> Calibration:
    """Stage 1 calibration of the stations in CalLab ``.pts`` files (files and/or folders), started from
    (or holding) ``known`` cameras when given (:func:`stage1_with_known_cameras`).

    Raises :class:`rigcal.errors.FormatError` for malformed files,
    :class:`rigcal.errors.DegenerateDataError` for data that cannot be calibrated (too few views, a
    camera not linked to the rig), :class:`rigcal.calib.stage1.CalibrationError` (a
    :class:`rigcal.errors.ConvergenceError`) when the solve fails.
    """
    files = find_pts_files(list(paths))
    if progress is not None:
        progress(f"reading {len(files)} .pts files")
    dataset = read_pts_folder(files)
    cal = stage1_with_known_cameras(dataset, options, known, progress)
    cal.provenance.update(inputs=[str(f) for f in files])
    pattern = _pts_pattern(files[0]) if files else None
    if pattern is not None:
        cal.provenance["pattern"] = pattern
    return cal


def _pts_pattern(path: PathArg) -> str | None:
    """The target ``rigcal detect`` found, from a .pts file's ``# rigcal pattern: SPEC`` header comment."""
    for comment in read_pts_file(path).comments:
        m = re.fullmatch(r"\s*rigcal pattern:\s*(\S+)\s*", comment)
        if m:
            return m.group(1)
    return None


def T_cam_object_per_station(cal: Calibration) -> list[list[Array | None]]:
    """``[station][camera]`` pose of the target in each camera, None where that camera saw nothing."""
    seen = np.zeros((len(cal.station_names), len(cal.cameras)), bool)
    seen[cal.observations.station, cal.observations.camera] = True
    out = []
    for s, T0 in enumerate(cal.T_cam0_object):
        out.append([None if (T0 is None or not seen[s, c]) else cal.T_cam_cam0[c] @ T0
                    for c in range(len(cal.cameras))])
    return out


def T_cam0_tcp_of(cal: Calibration) -> Array | None:
    """The hand-eye result ``T_cam0_tcp`` (4, 4; maps TCP points into cam0) when there is one: an
    eye-in-hand result (an eye-to-hand rig does not move with the TCP)."""
    return None if cal.handeye is None else cal.handeye.T_cam0_tcp


def _station_key(text: str) -> str:
    """Station names compare case-insensitively, numbers by value (``07`` is ``7``)."""
    t = str(text).strip().lower()
    return str(int(t)) if t.isdigit() else t


def _trailing_number(text: str) -> str | None:
    m = re.search(r"(\d+)$", str(text).strip())
    return str(int(m.group(1))) if m else None


def robot_poses_for(cal: Calibration, poses: Any) -> list[Array | None]:
    """The poses file's readings (``rigcal.io.poses.RobotPoses``) in the calibration's station order.

    Stations are matched by name (their keys: the user's own names, e.g. the image stems; a result
    written before station names were keys gives them in ``provenance["station_keys"]``); names
    compare case-insensitively and numbers by value.  When no name matches but both sides end in numbers (``shot3`` and ``3.yaml``)
    they are matched by that number.  What matched is recorded in ``provenance["poses_matched"]``.
    Raises :class:`rigcal.errors.InputError` when no station matches (listing both sides).
    """
    keys = list(cal.provenance.get("station_keys") or cal.station_names)
    by = "name"
    lookup = {_station_key(k): T for k, T in zip(poses.stations, poses.T_world_tcp)}
    out = [lookup.get(_station_key(k)) for k in keys]
    if not any(T is not None for T in out):
        nums = {_trailing_number(k): T for k, T in zip(poses.stations, poses.T_world_tcp)}
        if None not in nums and all(_trailing_number(k) is not None for k in keys):
            out = [nums.get(_trailing_number(k)) for k in keys]
            by = "number"
    if not any(T is not None for T in out):
        raise InputError(f"{poses.source}: none of the calibration's stations ({', '.join(keys[:6])}"
                         f"{', ...' if len(keys) > 6 else ''}) is in the poses file "
                         f"({', '.join(poses.stations[:6])}{', ...' if len(poses.stations) > 6 else ''})")
    used = {_station_key(k) if by == "name" else _trailing_number(k) for k, T in zip(keys, out) if T is not None}
    unused = [k for k in poses.stations
              if (_station_key(k) if by == "name" else _trailing_number(k)) not in used]
    cal.provenance["poses_matched"] = {
        "by": by, "matched": sum(T is not None for T in out), "stations": len(keys),
        "without_pose": [k for k, T in zip(keys, out) if T is None], "unused_in_file": unused}
    return out


def check_handeye_units(pose_units: str | None, length_unit: str, angle_units: str) -> None:
    """InputError naming the unit rigcal does not know (``option``: the parameter that gave it)."""
    if pose_units is not None and pose_units not in ("m", "mm"):
        raise InputError(f"the poses' length unit must be m or mm, got {pose_units!r}", option="pose_units")
    if length_unit not in ("m", "mm"):
        raise InputError(f"the target's length unit must be mm or m, got {length_unit!r}", option="length_unit")
    if angle_units not in ("deg", "rad"):
        raise InputError(f"the poses' angle unit must be deg or rad, got {angle_units!r}", option="angle_units")


def run_handeye(cal: Calibration, options: HandEyeOptions | None = None, poses_path: PathArg | None = None,
                pose_units: str | None = None, length_unit: str = "mm", angle_units: str = "deg"
                ) -> HandEyeResult:
    """Stage 2 and 3 on a calibration: robot readings from its .pts files or from ``poses_path``.

    ``pose_units`` is the length unit of the poses file (default: m for a folder of YAML files,
    mm for CSV), ``length_unit`` that of the target's object points.  Returns the
    :class:`rigcal.result.HandEyeResult` and attaches it to ``cal.handeye`` (this job is the one place
    that does: :func:`rigcal.handeye.calibrate.calibrate_handeye` leaves the calibration alone); the
    readings of a poses file replace ``cal.T_world_tcp``.
    """
    check_handeye_units(pose_units, length_unit, angle_units)
    readings = None
    if poses_path is not None:
        poses = read_poses(poses_path, length_unit=length_unit, file_unit=pose_units, angle_unit=angle_units)
        readings = robot_poses_for(cal, poses)
        usable = sum(T is not None and P is not None for T, P in zip(readings, cal.T_cam0_object))
        if usable < 3:
            raise HandEyeError(f"{poses_path}: robot readings for {usable} of the {len(readings)} stations; hand-eye "
                               "calibration needs at least 3 stations with a solved pose and a robot reading")
        cal.provenance["poses"] = str(poses_path)
    elif not any(T is not None for T in cal.T_world_tcp):
        raise HandEyeError("the stations have no robot poses (no #World to TCP readings in the .pts files and "
                           "no poses file)", option="poses")
    result = calibrate_handeye(cal, options, readings)
    if readings is not None:
        cal.T_world_tcp = list(readings)
    cal.handeye = result
    return result


@dataclass
class OutputPaths:
    json: PathArg | None = None
    par: PathArg | None = None
    matlab: PathArg | None = None

    def existing(self) -> list[Path]:
        return [Path(p) for p in (self.json, self.par, self.matlab) if p is not None and Path(p).exists()]

    def clashes(self, inputs: Sequence[PathArg] = ()) -> str | None:
        """Why these outputs cannot be written as asked: two outputs on one file, or an output on an
        input (which it would replace); None when they are distinct. Compared after resolving links."""
        seen: dict[Path, str] = {}
        for flag, p in (("--out", self.json), ("--par", self.par), ("--matlab", self.matlab)):
            if p is None:
                continue
            try:
                key = Path(p).resolve()
            except (OSError, RuntimeError):             # a symlink loop
                return f"{p}: the path cannot be resolved (a symbolic link loop?)"
            if key in seen:
                return f"{seen[key]} and {flag} name the same file {p}: each output needs its own"
            seen[key] = flag
        for q in inputs:
            try:
                ins = [Path(q).resolve()] if not Path(q).is_dir() else [x.resolve() for x in Path(q).iterdir()]
            except (OSError, RuntimeError):
                continue
            for key in ins:
                if key in seen:
                    return f"{seen[key]} {key} is one of the inputs: writing it would replace the data"
        return None

    def missing_folders(self) -> list[Path]:
        """Folders of the requested outputs that do not exist (nothing is created silently)."""
        return [Path(p).parent for p in (self.json, self.par, self.matlab)
                if p is not None and not Path(p).resolve().parent.is_dir()]


def write_outputs(cal: Calibration, outputs: OutputPaths, overwrite: bool = False) -> list[Path]:
    """Write the requested files: rigcal JSON, HH ``.par``, Bouguet ``.m``.

    Nothing is replaced unless ``overwrite``: all targets are checked before the first is written, and
    the files are written all or nothing (temporary files, then moved into place together).
    """
    why = outputs.clashes()
    if why:
        raise InputError(why)
    if not overwrite:
        clash = outputs.existing()
        if clash:
            raise OutputExistsError(clash[0])
    missing = outputs.missing_folders()
    if missing:
        raise InputError(f"{missing[0]}: no such folder")
    files: list[tuple[PathArg, str]] = []
    if outputs.json is not None:
        files.append((outputs.json, calibration_json_text(cal)))
    if outputs.par is not None:
        T_cam1_cam0 = cal.T_cam_cam0[1] if len(cal.cameras) > 1 else None
        comment = f"rms {cal.rms:.4f} px, {len(cal.station_names)} stations"
        he = cal.handeye
        if he is not None and he.eye_to_hand:
            # CalLab's Rc, Tc are camleft->TCP, which a fixed camera does not have: say what was found
            comment += (f"; eye-to-hand: T_world_cam0 = {he.Z.round(9).tolist()}, "
                        f"T_tcp_object = {he.X.round(9).tolist()}")
        files.append((outputs.par, format_par(cal.cameras, T_cam1_cam0, T_cam0_tcp_of(cal), comment)))
    if outputs.matlab is not None:
        T_cam1_cam0 = cal.T_cam_cam0[1] if len(cal.cameras) > 1 else None
        stds, rig_std = calibration_stds(cal)
        files.append((outputs.matlab, format_bouguet_m(cal.cameras, T_cam_object_per_station(cal), T_cam1_cam0,
                                                       cal.station_names, stds=stds,
                                                       rig_std=rig_std if T_cam1_cam0 is not None else None,
                                                       observations=station_observations(cal))))
    # all or nothing: every file goes to a temporary first, then all are moved into place
    return write_texts_atomic(files, overwrite)


#: the accuracy issue 14 asks of the inverse model over the image (px); a fit that misses it is warned of
INVERSE_MODEL_LIMIT_PX = 1e-3


def fit_inverse_models(cal: Calibration, tol_px: float | None = None) -> list[str]:
    """Fit every camera's inverse model (``CameraModel.fit_inverse_model``) in place and record it in
    ``cal.settings["inverse_model"]``; returns one line per camera that misses
    :data:`INVERSE_MODEL_LIMIT_PX` (the model is kept: back-projection with it stays optional)."""
    tol = DEFAULT_TOL_PX if tol_px is None else float(tol_px)
    cal.cameras = [cam.fit_inverse_model(tol) for cam in cal.cameras]
    reached = {name: cam.inverse.max_error_px for name, cam in zip(cal.camera_names, cal.cameras)}
    cal.settings["inverse_model"] = {"tol_px": tol, "max_error_px": reached}
    return [f"camera {name}: the inverse model reaches {err:.2g} px over the image, not "
            f"{INVERSE_MODEL_LIMIT_PX:g} px (back-projection by it is approximate)"
            for name, err in reached.items() if not err <= INVERSE_MODEL_LIMIT_PX]


def check_model_fit(cal: Calibration, crossvalidation: bool = True) -> list[str]:
    """Run the model check (:func:`rigcal.analysis.model_check.check_model`) on ``cal``, store it in
    ``cal.model_check`` and return its warnings (one line per camera whose model is not adequate)."""
    check = check_model(cal, crossvalidation=crossvalidation)
    cal.model_check = check.to_dict()
    return check.warnings()


def check_fits(cal: Calibration) -> list[str]:
    """Check every camera's fitted model for folds and invertibility over its image
    (:func:`rigcal.analysis.fit_check.check_invertible`, its observed region apart), record the findings in
    ``cal.settings["fit_check"]`` and return the warnings worth printing."""
    found, lines = {}, []
    obs = cal.observations
    for c, (name, cam) in enumerate(zip(cal.camera_names, cal.cameras)):
        check = check_invertible(cam, obs.image_points[(obs.camera == c) & cal.inlier])
        found[name] = check.to_dict()
        lines += check.warnings(name)
    cal.settings["fit_check"] = found
    return lines


def _per_camera_values(items: Sequence[str], what: str, flag: str, count: int):
    """``--principal-point`` / ``--aspect-ratio`` values: one for every camera (``1.5`` or ``320,240``) or
    ``NAME=...`` per camera (repeatable); None when none is given."""
    def numbers(text: str) -> tuple[float, ...]:
        try:
            vals = tuple(float(x) for x in text.split(","))
        except ValueError:
            raise InputError(f"{flag} {text!r}: {what} must be {count} number(s)"
                             + (" separated by a comma" if count > 1 else ""), option=flag) from None
        if len(vals) != count:
            raise InputError(f"{flag} {text!r}: {what} must be {count} number(s)", option=flag)
        return vals

    items = [str(x).strip() for x in items if str(x).strip()]
    if not items:
        return None
    named = {}
    for it in items:
        if "=" in it:
            name, _, val = (x.strip() for x in it.partition("="))
            if name in named:
                raise InputError(f"{flag}: camera {name!r} is given twice", option=flag)
            named[name] = numbers(val)
        else:
            if len(items) > 1:
                raise InputError(f"{flag}: one value for every camera, or NAME=VALUE per camera, not both",
                                 option=flag)
            v = numbers(it)
            return v if count > 1 else v[0]
    return {n: (v if count > 1 else v[0]) for n, v in named.items()}


def stage1_options(distortion: str | None = "radial3,radial5", skew: bool = False, reject: bool = True,
                   reject_k: float = 3.0, fix_principal_point: bool = False, fix_aspect_ratio: bool = False,
                   fixed: Sequence[str] = (), max_iterations: int = 100, model: str = "callab",
                   board_warp: str = "none", principal_point: Sequence[str] = (),
                   aspect_ratio: Sequence[str] = ()) -> Stage1Options:
    """Stage 1 options from the command line's vocabulary (``distortion=None``: the model's default terms;
    ``model`` one for every camera or per camera, ``left=kb4,right=callab``: the terms are those of the
    cameras of the default model; ``principal_point`` / ``aspect_ratio``: the values the fix flags hold,
    ``CX,CY`` or ``R`` for every camera, or ``NAME=...`` per camera)."""
    default, _ = parse_model_spec(model)       # an unknown model named before its terms are read
    pp = _per_camera_values(principal_point, "a principal point", "--principal-point", 2)
    ar = _per_camera_values(aspect_ratio, "an aspect ratio fx / fy", "--aspect-ratio", 1)
    return Stage1Options(model=model, board_warp=board_warp, terms=parse_terms(distortion, default),
                         intrinsics=IntrinsicsOptions(estimate_skew=skew, fix_principal_point=fix_principal_point,
                                                      fix_aspect_ratio=fix_aspect_ratio, fixed=tuple(fixed),
                                                      principal_point=pp, aspect_ratio=ar),
                         reject=reject, reject_k=reject_k, max_iterations=max_iterations)


def compare_with_truth(cal: Calibration, truth) -> dict:
    """Errors of a calibration against a simulated truth (:class:`rigcal.simulate.SceneTruth`).

    Per camera: estimate - truth of every intrinsic, and that error in reported standard deviations;
    per rig camera: rotation error (deg) and translation error.
    """
    out = {"cameras": [], "rig": []}
    for c, cam in enumerate(cal.cameras):
        tcam = truth.cameras[c]
        std = cal.camera_std(c)
        rows = {}
        for i, name in enumerate(cam.param_names):
            if name in tcam.param_names:
                err = float(cam.params[i] - tcam.params[tcam.param_names.index(name)])
                rows[name] = {"estimate": float(cam.params[i]), "truth": float(tcam.params[tcam.param_names.index(name)]),
                              "error": err, "sigmas": err / std[name] if std[name] > 0 else float("nan")}
        out["cameras"].append(rows)
    for c in range(1, len(cal.cameras)):
        ang, dist = geo.pose_error(cal.T_cam_cam0[c], truth.T_cam_cam0[c])
        out["rig"].append({"camera": cal.camera_names[c], "rotation_deg": float(np.rad2deg(ang)),
                           "translation": float(dist)})
    return out


# --------------------------------------------------------------------------------------------
# from images
# --------------------------------------------------------------------------------------------

def calibrate_images(paths: Sequence[PathArg], spec: Any, options: Stage1Options | None = None,
                     camera_globs: Mapping[str, str] | None = None, detections_dir: PathArg | None = None,
                     scheduler: str | None = None, workers: int | None = None, refine: bool = True,
                     overwrite: bool = False, progress: bool = True,
                     on_detection: Callable[[DetectReport], None] | None = None, dashboard: bool = False,
                     known: KnownCameras | None = None, overlays_dir: PathArg | None = None
                     ) -> tuple[Calibration, DetectReport]:
    """Stage 1 calibration straight from images: :func:`detect_images`, then Stage 1 on its Dataset.

    The detections are handed over in memory; with ``detections_dir`` they are also written as
    ``.pts`` files there, with ``overlays_dir`` one overlay PNG per image.  ``on_detection(report)`` is called
    between the two steps (e.g. to print the
    detection summary even when the calibration then fails).  The stations keep the images' keys as
    their names.  Raises what :func:`detect_images` raises (:class:`rigcal.pipeline.detection.NoUsableImagesError`
    when no station is usable, after ``on_detection`` is told its report) and what
    :func:`rigcal.calib.stage1.calibrate_stage1` raises.
    """
    from rigcal.pipeline.detection import NoUsableImagesError, detect_images  # start-up: only for images

    try:
        report = detect_images(paths, spec, detections_dir, camera_globs, scheduler, workers, refine=refine,
                               overwrite=overwrite, progress=progress, dashboard=dashboard, overlays_dir=overlays_dir)
    except NoUsableImagesError as e:
        if on_detection is not None:
            on_detection(e.report)
        raise
    if on_detection is not None:
        on_detection(report)
    cal = stage1_with_known_cameras(report.dataset, options, known)
    cal.provenance.update(inputs=[str(r.path) for r in report.images], pattern=report.pattern,
                          detections=None if detections_dir is None else [str(p) for p in report.pts_files])
    return cal, report
