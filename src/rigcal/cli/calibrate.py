"""``rigcal calibrate`` (Stage 1, from .pts files or images; with ``--handeye`` Stages 2 and 3) and
``rigcal handeye`` (Stages 2 and 3 on a saved calibration).

Each parses its options, calls the pipeline's job (:mod:`rigcal.pipeline.jobs`), prints the summary
(:mod:`rigcal.report`) and writes the requested files; library errors become one line and an exit
code in :func:`rigcal.cli._common.exit_on_error`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional

import typer

from rigcal.cli import options as opt
from rigcal.cli._common import (
    EXIT_FAILED,
    camera_globs,
    check_outputs,
    check_workers,
    console,
    err_console,
    exit_on_error,
    fail,
    print_detection,
    say,
    warn,
)
from rigcal.errors import RigcalError

__all__ = ["register"]


# --- hand-eye options, shared by `calibrate --handeye` and `handeye` ---
HE_METHOD = typer.Option("optimal", "--method", help="optimal | tsai | park | horaud | andreff | daniilidis | "
                                                     "shah | li | reprojection")
HE_EYE_TO_HAND = typer.Option(False, "--eye-to-hand", help="Camera fixed in the world, target on the TCP "
                                                           "(default: eye-in-hand, camera on the TCP).")
HE_POSES = typer.Option(None, "--poses", help="Robot world->TCP poses: CSV (station,x,y,z,qw,qx,qy,qz or "
                                              "station,rx,ry,rz,tx,ty,tz) or a folder of N.yaml files.")
HE_POSE_UNITS = typer.Option(None, "--pose-units", help="Length unit of the poses file: m or mm "
                                                        "(default: m for YAML folders, mm for CSV).")
HE_LENGTH_UNIT = typer.Option("mm", "--length-unit", help="Length unit of the target's points (mm, cm, m, in; "
                                                            "hand-eye: mm or m), recorded in the result: exports "
                                                            "to a format with a fixed unit (Kalibr: m) convert from it.")
HE_ANGLE_UNITS = typer.Option("deg", "--angle-units", help="Angles of the Euler CSV layout: deg or rad.")
HE_SOLVER = typer.Option("nelder-mead", "--solver", help="Optimal method's minimiser: nelder-mead or lm.")
HE_SCALE = typer.Option(False, "--estimate-pattern-scale",
                        help="Estimate the pattern's scale (optimal) or its x/y pitch (reprojection).")
HE_JOINT = typer.Option(False, "--joint", help="Reprojection method: intrinsics and rig in the same fit.")
HE_NO_CAMCOV = typer.Option(False, "--no-camera-covariance",
                            help="Optimal method: treat the camera poses as exact (the IROS 2006 model).")


def _handeye(cal, method, eye_to_hand, poses, pose_units, length_unit, angle_units, solver, scale, joint,
             no_camera_covariance) -> None:
    """Run Stage 2/3 on ``cal`` and print the summary; bad input exits 2, non-convergence is a warning."""
    from rigcal.handeye.calibrate import HandEyeOptions
    from rigcal.pipeline.jobs import run_handeye
    from rigcal.report.handeye import handeye_summary
    opts = HandEyeOptions(method=method, eye_to_hand=eye_to_hand, solver=solver, estimate_pattern_scale=scale,
                          joint=joint, camera_covariance=not no_camera_covariance)
    with exit_on_error(), console.status("hand-eye calibration..."):
        result = run_handeye(cal, opts, poses, pose_units, length_unit, angle_units)
    console.print(handeye_summary(result))
    matched = cal.provenance.get("poses_matched")
    if poses is not None and matched:
        if matched["matched"] < matched["stations"]:
            warn(f"{matched['matched']} of {matched['stations']} stations have a robot pose in {poses}; without: "
                 + ", ".join(map(str, matched["without_pose"][:10])))
        if matched["unused_in_file"]:
            warn(f"{len(matched['unused_in_file'])} pose(s) in {poses} match no station: "
                 + ", ".join(map(str, matched["unused_in_file"][:10])))
        if matched["by"] == "number":
            warn("station names and pose names differ: matched by their trailing numbers")
    for w in result.warnings:
        warn(w)
    if result.implausible:
        warn("the set-up and the units are set by --eye-to-hand, --pose-units, --angle-units and --length-unit")


def _check_handeye_options(method, eye_to_hand, solver, scale, joint, pose_units, length_unit, angle_units,
                           poses) -> None:
    """Refuse bad hand-eye options before Stage 1 runs (exit 2, the flag named)."""
    from rigcal.handeye.calibrate import HandEyeOptions
    with exit_on_error():
        HandEyeOptions(method=method, eye_to_hand=eye_to_hand, solver=solver, estimate_pattern_scale=scale,
                       joint=joint).check()
    for flag, value, allowed in (("--pose-units", pose_units, ("m", "mm")), ("--length-unit", length_unit, ("mm", "m")),
                                 ("--angle-units", angle_units, ("deg", "rad"))):
        if value is not None and value not in allowed:
            raise fail(f"{flag} must be {' or '.join(allowed)}, got {value!r}")
    if poses is not None and not poses.exists():
        raise fail(f"{poses}: no such file or folder")


def calibrate(
    paths: List[Path] = typer.Argument(..., help="CalLab .pts files or folders of them; with --pattern: "
                                                 "images or folders of images."),
    distortion: Optional[str] = opt.CALIBRATE_DISTORTION, model: str = opt.MODEL, board_warp: str = opt.BOARD_WARP,
    skew: bool = opt.SKEW,
    no_reject: bool = opt.NO_REJECT,
    reject_k: float = opt.REJECT_K, fix_principal_point: bool = opt.FIX_PRINCIPAL_POINT,
    principal_point: List[str] = opt.PRINCIPAL_POINT,
    fix_aspect_ratio: bool = opt.FIX_ASPECT_RATIO, aspect_ratio: List[str] = opt.ASPECT_RATIO,
    fix: List[str] = opt.FIX,
    intrinsic_guess: Optional[Path] = opt.INTRINSIC_GUESS, fix_intrinsics: Optional[Path] = opt.FIX_INTRINSICS,
    max_iterations: int = opt.MAX_ITERATIONS,
    out: Optional[Path] = typer.Option(None, "--out", help="Write the rigcal JSON result here."),
    par: Optional[Path] = typer.Option(None, "--par", help="Write an HH .par file here."),
    matlab: Optional[Path] = typer.Option(None, "--matlab", help="Write a Bouguet-toolbox .m file here."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing output files."),
    pattern: Optional[str] = typer.Option(None, "--pattern",
                                          help="PATHS are images: detect this pattern first, e.g. chessboard:9x6:30: "
                                               + opt.PATTERN_SIZES + "."),
    camera: List[str] = typer.Option([], "--camera", help="With --pattern: NAME=GLOB, the images of one camera "
                                                          "(repeatable; stations paired by the number in the name)."),
    detections: Optional[Path] = typer.Option(None, "--detections",
                                              help="With --pattern: keep the detected .pts files in this folder."),
    overlays: Optional[Path] = typer.Option(None, "--overlays", help="With --pattern: also draw the detected points "
                                                                     "on each image, one PNG per image in this "
                                                                     "folder (as rigcal detect)."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="With --pattern: Dask scheduler address."),
    workers: Optional[int] = typer.Option(None, "--workers", help="With --pattern: local worker processes "
                                                                  "(default: this process for a small batch, else "
                                                                  "one per CPU; 1 = in this process)."),
    dashboard: bool = typer.Option(False, "--dashboard", help="With --pattern: detect on a local Dask cluster "
                                                              "with its dashboard and print its address."),
    report: Optional[Path] = typer.Option(None, "--report", help="Also write the HTML report here "
                                                                 "(as `rigcal report`)."),
    handeye: bool = typer.Option(False, "--handeye", help="Then Stage 2/3: hand-eye calibration and the "
                                                          "positioning system's accuracy."),
    method: str = HE_METHOD, eye_to_hand: bool = HE_EYE_TO_HAND, poses: Optional[Path] = HE_POSES,
    pose_units: Optional[str] = HE_POSE_UNITS, length_unit: str = HE_LENGTH_UNIT,
    angle_units: str = HE_ANGLE_UNITS, solver: str = HE_SOLVER, estimate_pattern_scale: bool = HE_SCALE,
    joint: bool = HE_JOINT, no_camera_covariance: bool = HE_NO_CAMCOV,
    inverse_model: bool = typer.Option(False, "--inverse-model",
                                       help="Also fit each camera's inverse (undistortion) model and store it in "
                                            "the result: closed-form back-projection (triangulate --inverse-model)."),
) -> None:
    """Stage 1: calibrate the intrinsics of every camera and the rig extrinsics (with --handeye: Stages 2, 3)."""
    from rigcal.pipeline.jobs import OutputPaths, calibrate_images, calibrate_pts, stage1_options
    from rigcal.report.summary import calibration_summary
    from rigcal.pipeline.jobs import KnownCameras
    outputs = OutputPaths(out, par, matlab)
    check_outputs([("--out", out), ("--par", par), ("--matlab", matlab), ("--report", report)],
                  list(paths) + [poses, intrinsic_guess, fix_intrinsics], overwrite,
                  folders=[("--detections", detections, True), ("--overlays", overlays, False)])
    with exit_on_error():
        options = stage1_options(distortion, skew, not no_reject, reject_k, fix_principal_point,
                                 fix_aspect_ratio, fix, max_iterations, model, board_warp, principal_point,
                                 aspect_ratio)
    from rigcal.io.exporters import METRES_PER_UNIT
    if length_unit not in METRES_PER_UNIT:
        raise fail(f"--length-unit must be one of {', '.join(METRES_PER_UNIT)}, got {length_unit!r}")
    if intrinsic_guess is not None and fix_intrinsics is not None:
        raise fail("--intrinsic-guess starts from a model file and --fix-intrinsics holds one: give one of them")
    known = None
    for flag, path, hold in (("--intrinsic-guess", intrinsic_guess, False), ("--fix-intrinsics", fix_intrinsics, True)):
        if path is not None:
            if not path.is_file():
                raise fail(f"{flag} {path}: no such file")
            known = KnownCameras(path, hold)
    if handeye or poses is not None:
        _check_handeye_options(method, eye_to_hand, solver, estimate_pattern_scale, joint, pose_units, length_unit,
                               angle_units, poses)
    if pattern is None and (camera or detections is not None or overlays is not None or scheduler is not None
                            or workers is not None or dashboard):
        raise fail("--camera, --detections, --overlays, --scheduler, --workers and --dashboard need --pattern "
                   "(PATHS are then images)")
    check_workers(workers, scheduler)
    globs = camera_globs(camera)
    with exit_on_error():
        if pattern is None:
            # the progress line: what the solver does, step by step (a terminal only; nothing when piped)
            with console.status("calibrating...") as status:
                cal = calibrate_pts(paths, options, progress=lambda text: status.update(f"calibrating: {text}"),
                                    known=known)
        else:
            cal, _ = calibrate_images(paths, pattern, options, globs, detections, scheduler, workers,
                                      overwrite=overwrite, on_detection=print_detection, dashboard=dashboard,
                                      known=known, overlays_dir=overlays)
    cal.settings["length_unit"] = length_unit        # the target's unit: exports with a fixed unit convert from it
    from rigcal.pipeline.jobs import check_fits, check_model_fit
    for line in check_fits(cal):
        warn(line)
    if cal.settings.get("terms_chosen_by") == "auto":
        say("distortion terms chosen from the data (--distortion auto): " + "; ".join(
            f"{name} {','.join(cam.terms) or 'none'}" for name, cam in zip(cal.camera_names, cal.cameras)))
    with exit_on_error(), console.status("checking the lens model..."):
        model_warnings = check_model_fit(cal)
    if inverse_model:
        from rigcal.pipeline.jobs import fit_inverse_models
        with exit_on_error():
            for line in fit_inverse_models(cal):
                warn(line)
    console.print(calibration_summary(cal))
    for line in model_warnings:
        warn(line)
    if inverse_model:
        reached = cal.settings["inverse_model"]["max_error_px"]
        say("inverse model: " + ", ".join(f"{name} {err:.2g} px" for name, err in reached.items())
            + " (largest forward error over the image)")
    if handeye or poses is not None:
        try:
            _handeye(cal, method, eye_to_hand, poses, pose_units, length_unit, angle_units, solver,
                     estimate_pattern_scale, joint, no_camera_covariance)
        except typer.Exit:
            # Stage 1 succeeded: keep its results, then report the hand-eye failure
            cal.handeye = None
            if _write_outputs(cal, outputs, overwrite):      # else no output was asked for: one line
                err_console.print("Stage 1 results written; the hand-eye stage failed (above).", highlight=False)
            raise
    _write_outputs(cal, outputs, overwrite)
    if report is not None:
        from rigcal.report.html import write_report  # matplotlib: only when a report is asked for
        with exit_on_error():
            say(f"wrote {write_report(cal, report, overwrite=overwrite)}")
    if not cal.solver.converged or not _handeye_converged(cal):
        raise typer.Exit(EXIT_FAILED)


def _write_outputs(cal, outputs, overwrite: bool) -> list:
    """Write the requested outputs; the paths written (none when none was asked for)."""
    from rigcal.pipeline.jobs import write_outputs
    with exit_on_error():
        written = list(write_outputs(cal, outputs, overwrite))
        for p in written:
            say(f"wrote {p}")
    return written


def _handeye_converged(cal) -> bool:
    """Stage 2 ended well (or was not run): converged, the ratio self-consistent, the result plausible."""
    return cal.handeye is None or cal.handeye.converged


def handeye_command(
    result: Path = typer.Argument(..., help="A rigcal JSON calibration (from `rigcal calibrate --out`)."),
    method: str = HE_METHOD, eye_to_hand: bool = HE_EYE_TO_HAND, poses: Optional[Path] = HE_POSES,
    pose_units: Optional[str] = HE_POSE_UNITS, length_unit: str = HE_LENGTH_UNIT,
    angle_units: str = HE_ANGLE_UNITS, solver: str = HE_SOLVER, estimate_pattern_scale: bool = HE_SCALE,
    joint: bool = HE_JOINT, no_camera_covariance: bool = HE_NO_CAMCOV,
    out: Optional[Path] = typer.Option(None, "--out", help="Write the calibration with the hand-eye result "
                                                           "here (JSON)."),
    par: Optional[Path] = typer.Option(None, "--par", help="Write an HH .par file (with Rc, Tc) here."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing output files."),
) -> None:
    """Stages 2 and 3 on an existing calibration: hand-eye transforms and positioning accuracy."""
    from rigcal.pipeline.jobs import OutputPaths
    from rigcal.result import Calibration
    outputs = OutputPaths(out, par, None)
    check_outputs([("--out", out), ("--par", par)], [result, poses], overwrite)
    if result.is_dir():
        raise fail(f"{result}: is a folder, not a rigcal JSON calibration")
    _check_handeye_options(method, eye_to_hand, solver, estimate_pattern_scale, joint, pose_units, length_unit,
                           angle_units, poses)
    try:
        cal = Calibration.load_json(result)
    except RigcalError as e:                      # names the file and the entry already
        raise fail(str(e)) from None
    except FileNotFoundError:
        raise fail(f"{result}: no such file") from None
    except (ValueError, KeyError, TypeError, AttributeError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise fail(f"{result}: not a readable rigcal calibration ({e})") from None
    except OSError as e:
        raise fail(f"{result}: {e.strerror or e}") from None
    _handeye(cal, method, eye_to_hand, poses, pose_units, length_unit, angle_units, solver,
             estimate_pattern_scale, joint, no_camera_covariance)
    _write_outputs(cal, outputs, overwrite)
    if not _handeye_converged(cal):
        raise typer.Exit(EXIT_FAILED)


def register(app: typer.Typer) -> None:
    """Add ``rigcal calibrate`` and ``rigcal handeye`` to the Typer app."""
    app.command("calibrate")(calibrate)
    app.command("handeye")(handeye_command)
