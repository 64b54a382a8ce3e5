"""``rigcal report``: the self-contained HTML report of a calibration or of an imported camera model."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Optional

import typer

from rigcal.cli._common import check_outputs, exit_on_error, fail, parse_pair, say
from rigcal.errors import RigcalError

if TYPE_CHECKING:
    from rigcal.result import ModelSet


def load_source(path: Path, image_size: tuple[int, int] | None = None, extrinsics: Path | None = None) -> ModelSet:
    """A :class:`~rigcal.result.ModelSet` from any supported file (rigcal JSON, OpenCV, mrcal, ROS, ...);
    ``image_size`` and ``extrinsics`` serve an OpenCV stereo_calib sample (:func:`rigcal.io.importers.load_models`)."""
    from rigcal.io.importers import load_models
    return load_models(path, image_size=image_size, extrinsics=extrinsics)


def report(
    result: Path = typer.Argument(..., help="A rigcal JSON calibration, or another tool's camera model "
                                            "(OpenCV YAML/JSON, mrcal .cameramodel, ROS camera_info, Kalibr)."),
    out: Optional[Path] = typer.Option(None, "-o", "--out", help="The HTML file to write "
                                                                 "(default: RESULT with the suffix .html)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing report."),
    distance: Optional[float] = typer.Option(None, "--distance",
                                             help="Depth (target length units) of the projection-uncertainty map "
                                                  "(default: the median target depth; 1000 without stations)."),
    image_size: Optional[str] = typer.Option(None, "--image-size", help="WxH, for a model file that has none "
                                                                        "(OpenCV's stereo_calib sample writes none)."),
    extrinsics: Optional[Path] = typer.Option(None, "--extrinsics", help="The R, T file of an OpenCV stereo_calib "
                                                                         "sample whose intrinsics file has M1..D2."),
) -> None:
    """Write one self-contained HTML file: summary, residual plots, coverage, distortion, uncertainty, rig, hand-eye."""
    from rigcal.report.html import write_report  # matplotlib: loaded only by the commands that plot


    out = out if out is not None else result.with_suffix(".html")
    check_outputs([("--out", out)], [result], overwrite)
    if distance is not None and not distance > 0:
        raise fail(f"--distance must be positive, got {distance}")
    if not result.exists():
        raise fail(f"{result}: no such file")
    size = None if image_size is None else parse_pair(image_size, "--image-size")
    try:
        source = load_source(result, size, extrinsics)
    except RigcalError as e:                      # names the file and the entry already
        raise fail(str(e)) from None
    except (ValueError, KeyError, TypeError, json.JSONDecodeError, OSError) as e:
        raise fail(f"{result}: not a readable calibration or camera model ({e})") from None
    with exit_on_error():
        path = write_report(source, out, overwrite=overwrite, distance=distance)
    say(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)")


def register(app) -> None:
    """Add ``rigcal report`` to the Typer app."""
    app.command("report")(report)
