"""``rigcal detect`` (images -> target points, written as CalLab .pts files) and ``rigcal refine``
(the points of .pts files refined against their images)."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from rigcal.cli import options as opt
from rigcal.cli._common import (
    camera_globs,
    check_outputs,
    check_project,
    check_workers,
    console,
    exit_on_error,
    fail,
    print_detection,
    say,
    warn,
)

__all__ = ["register", "MULTI_VALUE_OPTIONS"]

#: options that take every value up to the next option (``--images a b c``)
MULTI_VALUE_OPTIONS = {"refine": ("--images",)}


def detect(
    images: List[Path] = typer.Argument(..., help="Images or folders of images (every format OpenCV reads: "
                                                  "png, jpg, tif, bmp, ...)."),
    pattern: Optional[str] = typer.Option(None, "--pattern", help="The target, e.g. chessboard:9x6:30: "
                                                                  + opt.PATTERN_SIZES + "."),
    out: Optional[Path] = typer.Option(None, "--out", help="Folder for the .pts files (<project><i>.pts)."),
    camera: List[str] = typer.Option([], "--camera", help="NAME=GLOB: the images of one camera (repeatable; "
                                                          "stations paired by the number in the name)."),
    scheduler: Optional[str] = opt.SCHEDULER, workers: Optional[int] = opt.WORKERS, dashboard: bool = opt.DASHBOARD,
    overlays: Optional[Path] = typer.Option(None, "--overlays", help="Write each image with its points numbered "
                                                                     "into this folder."),
    no_refine: bool = typer.Option(False, "--no-refine", help="Skip the sub-pixel refinement."),
    project: str = typer.Option("shot", "--project", help="File name prefix: <project><i>.pts."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing output files."),
) -> None:
    """Detect a calibration pattern in images; write one CalLab .pts file per station.

    With --pattern ball[:DIAMETER] or spot: the measuring target's centre in every image, written to
    OUT/detections.csv (frame,camera,u,v), the input of `rigcal track --detections`."""
    from rigcal.pipeline.detection import NoUsableImagesError, detect_images

    if pattern is None or out is None:
        raise fail("rigcal detect needs --pattern SPEC and --out DIR")
    if pattern.strip().partition(":")[0].lower() in ("ball", "spot"):
        _detect_targets(images, pattern, out, camera, scheduler, workers, overlays, no_refine, overwrite)
        return
    check_project(project)
    # .pts files may go beside the images; overlays (<stem>.png) could replace a .png image
    check_outputs([], images, overwrite, folders=[("--out", out, True), ("--overlays", overlays, False)])
    check_workers(workers, scheduler)
    globs = camera_globs(camera)
    with exit_on_error():
        try:
            report = detect_images(images, pattern, out, globs, scheduler, workers, overlays, not no_refine,
                                   project, overwrite, dashboard=dashboard)
        except NoUsableImagesError as e:        # what each image gave, then the error
            print_detection(e.report)
            raise
    print_detection(report)


def _detect_targets(images, pattern, out, camera, scheduler, workers, overlays, no_refine, overwrite) -> None:
    """``rigcal detect`` for the measuring targets (ball, spot): one detections CSV."""
    from rigcal.pipeline.tracking import detect_targets

    if overlays is not None or no_refine:
        raise fail("--overlays and --no-refine apply to calibration patterns, not to ball or spot")
    check_outputs([], images, overwrite, folders=[("--out", out, True)])
    check_workers(workers, scheduler)
    globs = camera_globs(camera)
    with exit_on_error():
        report = detect_targets(images, pattern, out, globs, scheduler, workers, overwrite)
    for line in report.failures:
        warn(line)
    for name in report.camera_names:
        n, d = report.images.get(name, 0), report.detected.get(name, 0)
        say(f"camera {name}: target found in {d} of {n} images")
    total = sum(report.detected.values())
    if total == 0:
        raise fail("the target was found in no image; nothing written")
    say(f"wrote {report.written} ({total} detections, {report.seconds:.1f} s)")


def refine(
    pts_paths: List[Path] = typer.Argument(..., help="CalLab .pts files or folders of them."),
    images: List[Path] = typer.Option([], "--images", help="The images (files or folders); takes every "
                                                           "path up to the next option."),
    pattern: Optional[str] = typer.Option(None, "--pattern", help="The target, e.g. chessboard:9x6:30: "
                                                                  + opt.PATTERN_SIZES + "."),
    kind: Optional[str] = typer.Option(None, "--kind", help="corners or circles (instead of --pattern)."),
    out: Optional[Path] = typer.Option(None, "--out", help="Folder for the refined .pts files (same names)."),
    camera: List[str] = typer.Option([], "--camera", help="NAME=GLOB: the images of one camera (repeatable)."),
    window: Optional[int] = typer.Option(None, "--window", help="Refinement half-window in pixels "
                                                                "(default: chosen by the detector)."),
    scheduler: Optional[str] = opt.SCHEDULER, workers: Optional[int] = opt.WORKERS, dashboard: bool = opt.DASHBOARD,
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing output files."),
) -> None:
    """Refine the points of .pts files against their images; report the shift per camera."""
    from rigcal.pipeline.refinement import refine_pts
    from rigcal.report.detection import batch_line, refine_table

    if not images or out is None:
        raise fail("rigcal refine needs --images IMAGES... and --out DIR")
    if pattern is not None and kind is not None:
        raise fail("give --pattern or --kind, not both")
    if kind is not None and kind not in ("corners", "circles"):
        raise fail(f"--kind must be corners or circles, got {kind!r}")
    if window is not None and window < 1:
        raise fail(f"--window must be at least 1 pixel, got {window}")
    # the refined files keep their names: an input folder as --out would replace the inputs
    check_outputs([], list(pts_paths) + list(images), overwrite, folders=[("--out", out, False)])
    check_workers(workers, scheduler)
    globs = camera_globs(camera)
    with exit_on_error():
        report = refine_pts(pts_paths, images, out, pattern, kind, globs, window, scheduler, workers, overwrite,
                            dashboard=dashboard)
    for line in report.problems():
        warn(line)
    console.print(refine_table(report))
    say(f"wrote {len(report.written)} .pts files to {out}")
    console.print(batch_line(report.batch, "views"), highlight=False)


def register(app: typer.Typer) -> None:
    """Add ``rigcal detect`` and ``rigcal refine`` to the Typer app."""
    app.command("detect")(detect)
    app.command("refine")(refine)
