"""``rigcal export``: write a calibration's camera models for OpenCV, mrcal, Kalibr or ROS.

A thin call of :func:`rigcal.io.exporters.export_model` on the models of
:func:`rigcal.io.importers.load_models` (a rigcal JSON calibration, or any model file rigcal reads,
so the command also converts between the formats).  Bad input exits 2 with one line.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rigcal.cli._common import check_outputs, console, exit_on_error, fail, parse_pair, warn

FORMAT_HELP = "opencv (YAML) | opencv-json | mrcal | kalibr | ros"


def register(app) -> None:
    """Add ``rigcal export`` to the Typer app."""

    @app.command("export")
    def export_command(
        result: Path = typer.Argument(..., help="A rigcal JSON calibration (or any camera model file rigcal "
                                                "reads: OpenCV, mrcal, Kalibr, ROS, Bouguet .m/.mat)."),
        fmt: str = typer.Option(..., "--format", help=FORMAT_HELP),
        out: Path = typer.Option(..., "--out", help="The file to write."),
        camera: Optional[str] = typer.Option(None, "--camera", help="Write this camera only (name or index); "
                                                                    "mrcal and ros hold one camera per file "
                                                                    "(default: the first)."),
        approximate: bool = typer.Option(False, "--approximate",
                                         help="Refit what the format cannot hold (skew, p3, ...) instead of "
                                              "refusing; prints the max pixel error."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing output file."),
        translation_scale: Optional[float] = typer.Option(None, "--translation-scale",
                                                          help="Multiply translations by this instead of converting "
                                                               "units (e.g. 0.001: a target in mm to metres)."),
        length_unit: Optional[str] = typer.Option(None, "--length-unit",
                                                  help="The calibration's length unit (mm, cm, m, in) when the file "
                                                       "does not record it; a format with a fixed unit (Kalibr: "
                                                       "metres) gets its translations converted from it."),
        image_size: Optional[str] = typer.Option(None, "--image-size",
                                                 help="WxH for an OpenCV input file without an image size."),
        extrinsics: Optional[Path] = typer.Option(None, "--extrinsics",
                                                  help="With OpenCV's stereo_calib intrinsics.yml as input: its "
                                                       "extrinsics.yml (R, T)."),
    ) -> None:
        """Export camera models: OpenCV YAML/JSON, mrcal .cameramodel, Kalibr camchain, ROS camera_info."""
        from rigcal.io.exporters import FORMATS, export_model
        from rigcal.io.importers import load_models

        fmt = fmt.strip().lower()
        if fmt not in FORMATS:
            raise fail(f"unknown format {fmt!r}; the formats are {', '.join(FORMATS)}")
        check_outputs([("--out", out)], [result, extrinsics], overwrite)
        size = None if image_size is None else parse_pair(image_size, "--image-size")
        with exit_on_error():
            models = load_models(result, image_size=size, extrinsics=extrinsics)
        notes: list[str] = []
        with exit_on_error():
            path = export_model(models, fmt, out, camera, approximate, overwrite,
                                translation_scale=translation_scale, length_unit=length_unit, warn=warn,
                                note=notes.append)
        for n in notes:
            if "one camera per file" in n:
                n += " (--camera NAME)"
            console.print(f"note: {n}", highlight=False, soft_wrap=True, markup=False)
        console.print(f"wrote {path}", highlight=False, soft_wrap=True)


__all__ = ["register"]

