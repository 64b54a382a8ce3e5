"""``rigcal triangulate``, ``rigcal accuracy`` and ``rigcal track``: measuring with a calibration
(:mod:`rigcal.measure`, :mod:`rigcal.pipeline.tracking`)."""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Optional

import numpy as np
import typer
from rich import box
from rich.table import Table

from rigcal.cli._common import check_outputs, check_workers, console, exit_on_error, fail, say, warn

METHOD_HELP = "ml | linear | iterative | midpoint"


def _load(calib: Path, obs: Path):
    """The rig (a rigcal calibration, or a :class:`ModelSet` of any model file rigcal reads) and the
    observations."""
    from rigcal.io.importers import load_models
    from rigcal.io.measurements import read_observations

    with exit_on_error():
        models = load_models(calib)
        cal = models.calibration if models.calibration is not None else models
        labels, uv = read_observations(obs, models.camera_names)
    return cal, labels, uv


def triangulate_command(
    calib: Path = typer.Argument(..., help="The rig: a rigcal JSON calibration or any model file rigcal reads "
                                           "(OpenCV, mrcal, Kalibr, ROS, .par, Bouguet; then give --pixel-sigma)."),
    obs: Path = typer.Argument(..., help="Observations CSV: point,camera,u,v (one row per observation)."),
    method: str = typer.Option("ml", "--method", help=METHOD_HELP),
    out: Optional[Path] = typer.Option(None, "--out", help="points.csv: point,X,Y,Z,std_X,std_Y,std_Z,rms_px,n_cameras."),
    ply: Optional[Path] = typer.Option(None, "--ply", help="Also write the measured points as a PLY file."),
    mesh: bool = typer.Option(False, "--mesh", help="With --ply: also a triangle mesh of the points as a surface "
                                                    "patch (Delaunay in their fitted plane)."),
    with_calibration_covariance: bool = typer.Option(False, "--with-calibration-covariance",
                                                     help="Add the calibration's own uncertainty to the std."),
    pixel_sigma: Optional[float] = typer.Option(None, "--pixel-sigma",
                                                help="Pixel noise of the observations (default: the calibration's)."),
    inverse_model: bool = typer.Option(False, "--inverse-model",
                                       help="Back-project with the inverse models stored by calibrate "
                                            "--inverse-model (closed form) instead of iterative undistortion."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing output files."),
) -> None:
    """Triangulate points seen by 2+ cameras (rig frame cam0), with their std and reprojection RMS."""
    from rigcal.io.measurements import format_ply, format_points, write_points
    from rigcal.measure.triangulation import METHODS, OK, triangulate

    if method not in METHODS:
        raise fail(f"--method must be one of {', '.join(METHODS)}, got {method!r}")
    if pixel_sigma is not None and not (pixel_sigma > 0 and math.isfinite(pixel_sigma)):
        raise fail(f"--pixel-sigma must be > 0, got {pixel_sigma!r}")
    if mesh and ply is None:
        raise fail("--mesh needs --ply FILE (the mesh is written there)")
    check_outputs([("--out", out), ("--ply", ply)], [calib, obs], overwrite)
    cal, labels, uv = _load(calib, obs)
    with exit_on_error():
        tri = triangulate(cal, uv, method=method, pixel_sigma=pixel_sigma,
                          with_calibration_covariance=with_calibration_covariance, inverse_model=inverse_model)
    bad = [(lab, s) for lab, s in zip(labels, tri.status) if s != OK]
    for lab, s in bad[:20]:
        warn(f"point {lab}: {s}: not measured")
    if len(bad) > 20:
        warn(f"... and {len(bad) - 20} more points not measured")
    ok = tri.status == OK
    std = tri.std
    say(f"{int(ok.sum())} of {len(labels)} points measured ({method}); median std "
        f"{np.nanmedian(np.linalg.norm(std, axis=1)) if ok.any() else float('nan'):.4g}, median reprojection RMS "
        f"{np.nanmedian(tri.rms_px) if ok.any() else float('nan'):.3g} px")
    with exit_on_error():
        if out is not None:
            write_points(out, format_points(labels, tri.X, std, tri.rms_px, tri.n_cameras), overwrite)
            say(f"wrote {out}")
        if ply is not None:
            faces = None
            if mesh:
                from rigcal.measure.surface import mesh_surface
                faces = np.searchsorted(np.flatnonzero(ok), mesh_surface(tri.X))   # indices among the written points
            write_points(ply, format_ply(tri.X[ok], faces, comment=f"rigcal triangulate {method}"), overwrite)
            say(f"wrote {ply}" + (f" ({len(faces)} triangles)" if faces is not None else ""))
    if out is None and ply is None:
        table = Table(box=box.SIMPLE_HEAVY)
        for col in ("point", "X", "Y", "Z", "std", "rms [px]", "cameras"):
            table.add_column(col, justify="right")
        for i in range(min(len(labels), 30)):
            x = tri.X[i]
            table.add_row(labels[i], *[f"{v:.5g}" for v in x], f"{np.linalg.norm(std[i]):.3g}",
                          f"{tri.rms_px[i]:.3g}", str(tri.n_cameras[i]))
        console.print(table)


def accuracy_command(
    calib: Path = typer.Argument(..., help="A rigcal JSON calibration of the rig."),
    obs: Path = typer.Argument(..., help="Observations CSV: point,camera,u,v."),
    truth: Path = typer.Option(..., "--truth", help="TRUTH.csv: point,X,Y,Z (rig frame cam0)."),
    method: str = typer.Option("ml", "--method", help=METHOD_HELP),
) -> None:
    """Error statistics of triangulated points against the truth for every camera subset (all, N-1, pairs)."""
    from rigcal.io.measurements import read_truth
    from rigcal.measure.triangulation import METHODS, OK, triangulate

    if method not in METHODS:
        raise fail(f"--method must be one of {', '.join(METHODS)}, got {method!r}")
    cal, labels, uv = _load(calib, obs)
    with exit_on_error():
        ref = read_truth(truth)
    known = [i for i, lab in enumerate(labels) if lab in ref]
    if not known:
        raise fail(f"{truth}: none of the observed points has a true position")
    X_true = np.array([ref[labels[i]] for i in known])
    C = len(cal.cameras)
    subsets = [tuple(range(C))]
    if C > 2:
        subsets += list(itertools.combinations(range(C), C - 1))
    if C > 3:
        subsets += list(itertools.combinations(range(C), 2))
    table = Table(title=f"3-D error against {truth.name} ({len(known)} points, {method})", box=box.SIMPLE_HEAVY)
    for col in ("cameras", "points", "mean", "std", "max", "RMS"):
        table.add_column(col, justify="right" if col != "cameras" else "left")
    for sub in subsets:
        part = np.full_like(uv[:, known], np.nan)
        part[list(sub)] = uv[list(sub)][:, known]
        with exit_on_error():
            tri = triangulate(cal, part, method=method)
        ok = tri.status == OK
        e = np.linalg.norm(tri.X[ok] - X_true[ok], axis=1)
        name = "+".join(cal.camera_names[c] for c in sub)
        if not len(e):
            table.add_row(name, "0", "-", "-", "-", "-")
            continue
        table.add_row(name, str(len(e)), f"{e.mean():.4g}", f"{e.std():.4g}", f"{e.max():.4g}",
                      f"{np.sqrt(np.mean(e ** 2)):.4g}")
    console.print(table)


measure_app = typer.Typer(no_args_is_help=True, add_completion=False,
                          help="Measured shapes: spheres and sphere bars fitted to measured points.")


@measure_app.command("spheres")
def spheres_command(
    points: Path = typer.Argument(..., help="POINTS.csv with columns X,Y,Z (and optionally sphere: the label of "
                                            "each point's sphere); rigcal triangulate's points.csv works."),
    bar: bool = typer.Option(False, "--bar", help="Two spheres of a sphere bar (by their labels, else split in "
                                                  "two clusters): also the distance of their centres."),
) -> None:
    """Fit a sphere to each labelled set of points (algebraic, then geometric): centre, diameter, form error."""
    from rigcal.io.measurements import read_sphere_points
    from rigcal.measure.spheres import fit_sphere, fit_sphere_bar, split_two_clusters

    with exit_on_error():
        labels, X = read_sphere_points(points)
        names = list(dict.fromkeys(labels))
        if bar:
            if len(names) == 2:
                groups = [(n, X[np.array(labels) == n]) for n in names]
            elif len(names) == 1:
                a, b = split_two_clusters(X)
                groups = [("sphere 1", a), ("sphere 2", b)]
            else:
                raise fail(f"--bar needs two spheres, the file labels {len(names)}: {', '.join(names[:5])}")
            result = fit_sphere_bar(groups[0][1], groups[1][1])
            fits = list(zip([g[0] for g in groups], result.spheres))
        else:
            fits = [(n or "sphere", fit_sphere(X[np.array(labels) == n])) for n in names]
    table = Table(box=box.SIMPLE_HEAVY)
    for col in ("sphere", "points", "centre X", "Y", "Z", "diameter", "std", "form error", "RMS"):
        table.add_column(col, justify="right")
    for name, f in fits:
        table.add_row(name, str(f.n_points), *[f"{v:.6g}" for v in f.centre], f"{f.diameter:.6f}",
                      f"{f.diameter_std:.2g}", f"{f.form_error:.4g}", f"{f.rms:.3g}")
    console.print(table)
    if bar:
        say(f"sphere-bar length (distance of the centres): {result.length:.6f} ± {result.length_std:.2g}")


def register(app: typer.Typer) -> None:
    """Add ``rigcal triangulate``, ``accuracy``, ``track`` and ``measure spheres`` to the Typer app."""
    app.command("triangulate")(triangulate_command)
    app.command("accuracy")(accuracy_command)
    app.command("track")(track_command)
    app.add_typer(measure_app, name="measure")


def track_command(
    calib: Path = typer.Argument(..., help="A rigcal JSON calibration of the rig."),
    frames: Optional[Path] = typer.Option(None, "--frames", help="Folder with one subfolder per camera name, images "
                                                                 "named by frame number (000123.png)."),
    detections: Optional[Path] = typer.Option(None, "--detections", help="Detections CSV: frame,camera,u,v."),
    pattern: str = typer.Option("ball", "--pattern", help="The target: ball:DIAMETER or spot."),
    out: Optional[Path] = typer.Option(None, "--out", help="track.csv: frame,t,X,Y,Z,vX,vY,vZ,std_X,std_Y,std_Z,"
                                                           "rms_px,cameras."),
    fps: float = typer.Option(30.0, "--fps", help="Frames per second of the frame numbers."),
    pixel_sigma: Optional[float] = typer.Option(None, "--pixel-sigma", help="Detection noise [px] (default: "
                                                                           "the calibration's)."),
    workers: Optional[int] = typer.Option(None, "--workers", help="Local detection worker processes."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Address of a running Dask scheduler."),
    process_noise: Optional[float] = typer.Option(None, "--process-noise",
                                                  help="The filter's white acceleration noise q [units^2/s^3] "
                                                       "(default: estimated from the track by maximum likelihood)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing output file."),
) -> None:
    """Track a ball or bright spot in 3-D from N cameras: detection on Dask, triangulation, a Kalman filter."""
    from rigcal.io.measurements import write_points
    from rigcal.measure.tracking import TrackerOptions
    from rigcal.pipeline.tracking import format_track, parse_target, track_job
    from rigcal.result import Calibration

    if (frames is None) == (detections is None):
        raise fail("give --frames DIR or --detections DET.csv (one of them)")
    if not (fps > 0 and math.isfinite(fps)):
        raise fail(f"--fps must be > 0, got {fps!r}")
    check_workers(workers, scheduler)
    if process_noise is not None and not (process_noise > 0 and math.isfinite(process_noise)):
        raise fail(f"--process-noise must be > 0, got {process_noise!r}")
    check_outputs([("--out", out)], [calib, frames, detections], overwrite)
    with exit_on_error():
        parse_target(pattern)
        cal = Calibration.load_json(calib)
        points, report = track_job(cal, frames, detections, pattern,
                                   TrackerOptions(fps=fps, pixel_sigma=pixel_sigma, q=process_noise), workers, scheduler)
    for name, lost in report.missing.items():
        warn(f"camera {name}: {len(lost)} frame(s) missing (e.g. {lost[0]}): not detected there")
    for line in report.failures[:10]:
        warn(line)
    measured = sum(p.status == "measured" for p in points)
    lost = sum(p.status == "lost" for p in points)
    say(f"{len(points)} frames in {report.seconds:.2f} s ({report.fps:.1f} frames/s): {measured} measured, "
        f"{len(points) - measured - lost} predicted, {lost} lost; process noise q = {report.q:.3g} units^2/s^3"
        + (" (estimated)" if report.q_estimated else ""))
    if out is not None:
        with exit_on_error():
            write_points(out, format_track(points), overwrite)
        say(f"wrote {out}")
