"""``rigcal projector calibrate``: a projector calibrated through a calibrated camera (seed 001;
docs/montecarlo.md, "Camera-projector systems")."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rigcal.cli._common import check_outputs, exit_on_error, fail, parse_pair, say

projector_app = typer.Typer(no_args_is_help=True, add_completion=False,
                            help="Camera-projector systems: the projector as an inverse camera.")


@projector_app.command("calibrate")
def calibrate_command(
    camera: Path = typer.Argument(..., help="The camera's rigcal JSON calibration of the plane at its poses "
                                            "(stations: the target printed on the plane)."),
    correspondences: Path = typer.Argument(..., help="CSV pose,cam_u,cam_v,proj_u,proj_v (pose: a station name)."),
    out: Path = typer.Option(..., "--out", help="ml: a rigcal calibration of the rig camera + projector; dlt: the "
                                                "projector's model and pose (JSON)."),
    method: str = typer.Option("ml", "--method", help="ml (jointly with the camera, Stage 1) or dlt (the seed's)."),
    distortion: str = typer.Option("none", "--distortion", help="With ml: the projector's distortion terms."),
    projector_size: Optional[str] = typer.Option(None, "--projector-size", help="The projector's pixels, WxH "
                                                                                "(default: from the pixels)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing output file."),
) -> None:
    """Calibrate the projector from camera-projector correspondences on the plane."""
    from rigcal.io.measurements import read_correspondences
    from rigcal.pipeline.jobs import parse_terms
    from rigcal.projector.calibrate import calibrate_projector_dlt, calibrate_projector_ml
    from rigcal.result import Calibration, write_json_atomic

    if method not in ("ml", "dlt"):
        raise fail(f"--method must be ml or dlt, got {method!r}")
    size = parse_pair(projector_size, "--projector-size") if projector_size else None
    check_outputs([("--out", out)], [camera, correspondences], overwrite)
    with exit_on_error():
        terms = parse_terms(distortion)
        cal = Calibration.load_json(camera)
        corr = read_correspondences(correspondences)
        if method == "dlt":
            r = calibrate_projector_dlt(cal, corr, size)
            write_json_atomic(out, {"format": "rigcal-projector", "method": "dlt", "projector": r.camera.to_dict(),
                                    "T_proj_cam0": r.T_proj_cam0.tolist(), "rms_px": r.rms_px}, overwrite)
            say(f"projector by DLT: fx {r.camera.fx:.6g}, fy {r.camera.fy:.6g}, cx {r.camera.cx:.6g}, "
                f"cy {r.camera.cy:.6g}; reprojection RMS {r.rms_px:.3g} px")
        else:
            rig = calibrate_projector_ml(cal, corr, terms, size)
            rig.save_json(out, overwrite=overwrite)
            p = rig.cameras[1]
            std = rig.camera_std(1)
            say(f"projector (ML with the camera): fx {p.fx:.6g} ± {std['fx']:.2g}, fy {p.fy:.6g} ± {std['fy']:.2g}, "
                f"cx {p.cx:.6g}, cy {p.cy:.6g}; baseline {float(sum(x * x for x in rig.T_cam_cam0[1][:3, 3])) ** 0.5:.5g}; "
                f"{rig.solver.termination}, RMS {rig.rms:.3g} px")
    say(f"wrote {out}")


def register(app: typer.Typer) -> None:
    app.add_typer(projector_app, name="projector")
