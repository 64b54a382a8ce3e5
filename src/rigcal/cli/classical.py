"""``rigcal compare-methods``, ``volumetric``, ``design``, ``undistort`` and ``fit-undistortion``: the
classical methods of :mod:`rigcal.classical` (docs/classical.md)."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import List, Optional

import numpy as np
import typer
from rich import box
from rich.table import Table

from rigcal.cli._common import EXIT_FAILED, check_outputs, console, exit_on_error, fail, parse_pair, say, warn

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".pgm", ".ppm")


def _f(x: float, digits: int = 5) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}g}"


def parse_point_counts(text: str) -> list[int]:
    """``"7..21"`` (every n from 7 to 21), ``"7..21:2"`` (step 2) or ``"7,9,15"``; each >= 6."""
    t = text.strip()
    m = re.fullmatch(r"(\d+)\s*\.\.\s*(\d+)(?:\s*:\s*(\d+))?", t)
    try:
        if m:
            a, b, step = int(m.group(1)), int(m.group(2)), int(m.group(3) or 1)
            if b < a or step < 1:
                raise ValueError
            values = list(range(a, b + 1, step))
        else:
            values = [int(v) for v in t.split(",") if v.strip()]
    except ValueError:
        raise fail(f"--points must be A..B, A..B:STEP or a comma list of counts, got {text!r}") from None
    if not values or min(values) < 6 or max(values) > 10_000:
        raise fail(f"--points: every count must be in 6..10000 (a projection matrix needs 6 points), got {text!r}")
    return values


def compare_methods_command(
    paths: List[Path] = typer.Argument(..., help=".pts files or folders (camera 0 is compared)."),
    sensor: Optional[Path] = typer.Option(None, "--sensor", help="TOML with Tsai's sensor data dx, dy, Ncx, Nfx, "
                                                                 "Cx, Cy (sx optional); without it Tsai is skipped."),
    holdout: float = typer.Option(0.2, "--holdout", help="Fraction of each view's points held out for the errors."),
    distortion: str = typer.Option("radial3", "--distortion", help="Zhang's (Stage 1) distortion terms."),
    seed: int = typer.Option(0, "--seed", help="Seed of the hold-out split."),
    out: Optional[Path] = typer.Option(None, "--out", help="Write the comparison as JSON."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing output file."),
) -> None:
    """DLT, Tsai and Zhang on the same data: intrinsics with std, pose, reprojection and held-out errors."""
    from rigcal.classical.compare import HOLDOUT_REJECT_K, compare_methods
    from rigcal.classical.tsai import SensorData
    from rigcal.io.pts import read_pts_folder
    from rigcal.pipeline.jobs import parse_terms
    from rigcal.result import write_json_atomic

    if not (0.0 <= holdout < 1.0):
        raise fail(f"--holdout must be a fraction in [0, 1), got {holdout!r}")
    check_outputs([("--out", out)], list(paths) + [sensor], overwrite)
    with exit_on_error():
        terms = parse_terms(distortion)
        sens = None if sensor is None else SensorData.from_toml(sensor)
        data = read_pts_folder(list(paths))
        rows = compare_methods(data, sens, holdout, terms, seed)
    table = Table(title="Calibration methods on the same data", box=box.SIMPLE_HEAVY)
    for col in ("method", "view", "fx", "fy", "cx", "cy", "skew", "k1", "train RMS [px]", "held-out RMS [px]",
                "held-out 3-D"):
        table.add_column(col, justify="right" if col not in ("method", "view") else "left")
    for r in rows:
        if r.note:
            table.add_row(r.method, r.view, r.note, *[""] * 8)
            continue
        cells = [f"{_f(r.values.get(k))} ± {_f(r.std.get(k), 2)}" if k in r.std else _f(r.values.get(k))
                 for k in ("fx", "fy", "cx", "cy", "skew", "k1")]
        table.add_row(r.method, r.view, *cells, _f(r.train_rms_px, 4), _f(r.holdout_rms_px, 4), _f(r.holdout_3d, 4))
    console.print(table)
    excluded = [f"{r.method} {r.holdout_excluded}" for r in rows if r.holdout_excluded]
    if excluded:
        say("held-out figures on the inliers: gross held-out points left out (beyond "
            f"{HOLDOUT_REJECT_K:g} robust RMS of Zhang's held-out errors): " + ", ".join(excluded))
    poses = Table(title="Pose of the reference view (rotation vector [rad], translation)", box=box.SIMPLE_HEAVY)
    for col in ("method", "rx", "ry", "rz", "tx", "ty", "tz"):
        poses.add_column(col, justify="right" if col != "method" else "left")
    for r in rows:
        if r.pose:
            poses.add_row(r.method, *[_f(r.pose[k], 6) for k in ("rx", "ry", "rz", "tx", "ty", "tz")])
    console.print(poses)
    for r in rows:
        if r.method == "tsai" and "f_mm" in r.values:
            say(f"tsai: f = {_f(r.values['f_mm'], 6)} mm, k1 = {_f(r.values['k1'], 5)} 1/mm^2 (Tsai's model: "
                f"undistorted = distorted (1 + k1 r^2)), sx = {_f(r.values['sx'], 6)}")
    if out is not None:
        with exit_on_error():
            write_json_atomic(out, {"methods": [r.to_dict() for r in rows], "holdout": holdout, "seed": seed},
                              overwrite=overwrite)
        say(f"wrote {out}")


def volumetric_command(
    csvs: List[Path] = typer.Argument(..., help="One X,Y,Z,u,v CSV per camera (same rows, same world frame)."),
    out: Path = typer.Option(..., "--out", help="The rigcal JSON calibration to write."),
    distortion: str = typer.Option("radial3,radial5", "--distortion",
                                   help="Comma list of terms (as for calibrate); none for a pinhole."),
    units: Optional[str] = typer.Option(None, "--units", help="Length unit of X, Y, Z (mm, cm, m, in) when the "
                                                               "CSV headers do not say."),
    image_size: Optional[str] = typer.Option(None, "--image-size", help="WxH of every camera, when the CSVs do "
                                                                        "not say."),
    names: Optional[str] = typer.Option(None, "--names", help="Comma list of camera names (default cam0, cam1...)."),
    skew: bool = typer.Option(False, "--skew", help="Estimate the skew (default: fixed at 0)."),
    no_reject: bool = typer.Option(False, "--no-reject", help="Keep all points (no outlier rejection)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing output file."),
) -> None:
    """Calibrate a rig from robot-carried 3-D points: DLT per camera, then Stage 1 with distortion."""
    from rigcal.classical.volumetric import calibrate_volumetric
    from rigcal.io.pointcsv import check_units, read_point_csv
    from rigcal.pipeline.jobs import parse_terms
    from rigcal.report.summary import calibration_summary

    check_outputs([("--out", out)], list(csvs), overwrite)
    size = None if image_size is None else parse_pair(image_size, "--image-size")
    cam_names = None
    if names is not None:
        cam_names = [n.strip() for n in names.split(",")]
        if len(cam_names) != len(csvs) or any(not n for n in cam_names) or len(set(cam_names)) != len(cam_names):
            raise fail(f"--names: give {len(csvs)} distinct non-empty names, one per CSV")
    with exit_on_error():
        terms = parse_terms(distortion)
        u = None if units is None else check_units(units, "--units")
        tables = [read_point_csv(p) for p in csvs]
    with exit_on_error(code=None), console.status("calibrating..."):
        cal = calibrate_volumetric(tables, terms, cam_names, [size] * len(csvs) if size else None, u,
                                   estimate_skew=skew, reject=not no_reject)
    console.print(calibration_summary(cal))
    with exit_on_error():
        cal.save_json(out, overwrite=overwrite)
    say(f"wrote {out}")
    if not cal.solver.converged:
        warn(f"the solver did not converge ({cal.solver.termination})")
        raise typer.Exit(EXIT_FAILED)


def design_command(
    volume: str = typer.Option(..., "--volume", help="X0,X1,Y0,Y1,Z0,Z1: the workspace (calibration frame)."),
    cameras: Path = typer.Option(..., "--cameras", help="A rigcal JSON calibration of the rig (2+ cameras)."),
    points: str = typer.Option("7..21", "--points", help="Numbers of calibration points: A..B, A..B:STEP or a list."),
    strategy: str = typer.Option("grid", "--strategy", help="The designed sets: grid | random | optimal."),
    pixel_sigma: float = typer.Option(0.5, "--pixel-sigma", help="Pixel noise of the measurements [px]."),
    trials: int = typer.Option(200, "--trials", help="Simulated noise draws per row."),
    seed: int = typer.Option(0, "--seed"),
    out: Optional[Path] = typer.Option(None, "--out", help="Write the study (and the designed sets) as JSON."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing output file."),
) -> None:
    """Predict and simulate the 3-D error of a DLT rig calibration vs the number and layout of its points."""
    from rigcal.classical.design import STRATEGIES, design_study
    from rigcal.result import Calibration, write_json_atomic

    if strategy not in STRATEGIES:
        raise fail(f"--strategy must be one of {', '.join(STRATEGIES)}, got {strategy!r}")
    try:
        vol = [float(v) for v in volume.split(",")]
    except ValueError:
        raise fail(f"--volume must be six numbers X0,X1,Y0,Y1,Z0,Z1, got {volume!r}") from None
    if len(vol) != 6 or not all(math.isfinite(v) for v in vol) or any(vol[2 * i + 1] <= vol[2 * i] for i in range(3)):
        raise fail(f"--volume must be six finite numbers X0,X1,Y0,Y1,Z0,Z1 with X0 < X1, Y0 < Y1, Z0 < Z1, got {volume!r}")
    if not (pixel_sigma > 0 and math.isfinite(pixel_sigma)):
        raise fail(f"--pixel-sigma must be > 0, got {pixel_sigma!r}")
    if not 2 <= trials <= 100_000:
        raise fail(f"--trials must be in 2..100000, got {trials}")
    counts = parse_point_counts(points)
    check_outputs([("--out", out)], [cameras], overwrite)
    with exit_on_error():
        cal = Calibration.load_json(cameras)
    with exit_on_error(), console.status("predicting and simulating..."):
        study = design_study(cal, vol, counts, strategy, pixel_sigma, trials, seed=seed)
    table = Table(title=f"RMS 3-D error of new points [target units], pixel sigma {pixel_sigma:g}, {trials} trials",
                  box=box.SIMPLE_HEAVY)
    for col in ("n", "random: predicted", "random: simulated", f"{strategy}: predicted", f"{strategy}: simulated"):
        table.add_column(col, justify="right")
    by_n: dict[int, dict[str, tuple[float, float]]] = {}
    for r in study.rows:
        by_n.setdefault(r.n, {})[r.strategy] = (r.predicted, r.simulated)
    for n, d in by_n.items():
        rnd = d["random"]
        des = d.get(strategy, rnd)
        table.add_row(str(n), _f(rnd[0], 4), _f(rnd[1], 4), _f(des[0], 4), _f(des[1], 4))
    console.print(table)
    say(f"recommended: n = {study.recommended_n} ({strategy} set; more points improve the predicted error by "
        f"less than 10 %)")
    if out is not None:
        with exit_on_error():
            write_json_atomic(out, study.to_dict(), overwrite=overwrite)
        say(f"wrote {out}")


def undistort_command(
    calibration: Path = typer.Argument(..., help="A calibration or camera model file rigcal reads (rigcal JSON, "
                                                 "OpenCV, mrcal, Kalibr, ROS, .par, Bouguet)."),
    images: List[Path] = typer.Argument(..., help="Images (or folders of images); each is undistorted with its own "
                                                  "camera (CalLab names, or --camera NAME=GLOB)."),
    out: Path = typer.Option(..., "--out", help="Folder for the undistorted images (same names) and "
                                                "undistorted.yml (the new camera matrices, OpenCV keys)."),
    alpha: float = typer.Option(0.0, "--alpha", help="0: only valid pixels (cropped); 1: every source pixel."),
    camera: List[str] = typer.Option([], "--camera", help="NAME=GLOB: the images of one camera of the model "
                                                          "(repeatable; as rigcal detect groups images); or NAME "
                                                          "(or an index): that camera for every image."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing output images."),
) -> None:
    """Undistort images with a calibrated model (exact inverse remap) into ideal pinhole cameras, each image
    with its own camera."""
    from rigcal.io.importers import load_models
    from rigcal.pipeline.images import collect_images, parse_camera_option
    from rigcal.pipeline.undistortion import UNDISTORTED_FILE, undistort_images

    if not (0.0 <= alpha <= 1.0):
        raise fail(f"--alpha must be in [0, 1], got {alpha!r}")
    for p in images:
        if not p.exists():
            raise fail(f"{p}: no such file or folder")
    if out.exists() and not out.is_dir():
        raise fail(f"--out {out} is a file; give a folder")
    globs = [c for c in camera if "=" in c]
    single = [c for c in camera if "=" not in c]
    if len(single) > 1 or (single and globs):
        raise fail("--camera takes NAME=GLOB per camera, or one NAME for every image")
    with exit_on_error():
        files = collect_images(images)
        camera_globs = parse_camera_option(globs) if globs else None
    targets = [out / f.name for f in files] + [out / UNDISTORTED_FILE]
    if out.is_dir():        # every target is checked: none may be an input, none replaced without --overwrite
        check_outputs([(f"--out ({t.name})", t) for t in targets], [calibration] + files, overwrite,
                      folders=[("--out", out, False)])
    elif not out.parent.is_dir():
        raise fail(f"{out.parent}: no such folder (for --out {out})")
    with exit_on_error():
        models = load_models(calibration)
        job = undistort_images(models, files, out, alpha, camera_globs, single[0] if single else None)
    for c, K in sorted(job.K_new.items()):
        n = sum(1 for _, i in job.images if i == c)
        say(f"{models.camera_names[c]}: {n} image(s) (K_new fx {K[0, 0]:.6g}, fy {K[1, 1]:.6g}, cx {K[0, 2]:.6g}, "
            f"cy {K[1, 2]:.6g})")
    say(f"wrote {len(job.images)} undistorted image(s) and {UNDISTORTED_FILE} to {out}")


def fit_undistortion_command(
    points: List[Path] = typer.Argument(..., help=".pts files or folders: detected dot-grid (or chessboard) views."),
    out: Path = typer.Option(..., "--out", help="The camera model to write (OpenCV YAML, e.g. model.yml)."),
    distortion: str = typer.Option("radial3,radial5", "--distortion", help="Terms of the fitted distortion."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing output file."),
) -> None:
    """Fit a distortion model to planar grid views (straight grid up to a homography, after Ojanen)."""
    from rigcal.classical.undistortion import fit_grid_distortion
    from rigcal.io.exporters import export_model
    from rigcal.io.pts import read_pts_folder
    from rigcal.pipeline.jobs import parse_terms
    from rigcal.result import ModelSet

    check_outputs([("--out", out)], list(points), overwrite)
    with exit_on_error():
        terms = parse_terms(distortion)
        data = read_pts_folder(list(points))
        fit = fit_grid_distortion(data, terms)
    cam = fit.camera
    say(f"fitted {', '.join(terms) or 'no distortion'} to {len(fit.homographies)} view(s): RMS {fit.rms_px:.4g} px; "
        f"centre ({cam.cx:.6g}, {cam.cy:.6g}), nominal focal length {cam.fx:g} px, "
        + ", ".join(f"{k} {v:.6g}" for k, v in cam.distortion.items()))
    with exit_on_error():
        path = export_model(ModelSet([cam], [cam.name], [np.eye(4)], source="fit-undistortion"), "opencv", out,
                            overwrite=overwrite, warn=warn)
    say(f"wrote {path}")


def register(app: typer.Typer) -> None:
    """Add the classical-method commands to the Typer app."""
    app.command("compare-methods")(compare_methods_command)
    app.command("volumetric")(volumetric_command)
    app.command("design")(design_command)
    app.command("undistort")(undistort_command)
    app.command("fit-undistortion")(fit_undistortion_command)
