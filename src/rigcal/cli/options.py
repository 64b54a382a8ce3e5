"""Command-line options shared by several commands (one declaration, the same flags everywhere)."""

from __future__ import annotations

import typer

#: what every --pattern that takes a calibration target says of the sizes (a wrong count is the usual mistake)
PATTERN_SIZES = ("chessboard:COLSxROWS:SQUARE counts inner corners (a board of 10x7 squares is 9x6), "
                 "circles:/acircles:COLSxROWS:PITCH circles, charuco:COLSxROWS:SQUARE:MARKER:DICT squares "
                 "(e.g. charuco:7x5:30:22:DICT_4X4_50); docs/cli.md lists the kinds")

# --- Stage 1 (calibrate, crossvalidate) ---
DISTORTION = typer.Option("radial3,radial5", "--distortion",
                          help="Comma list of terms: radial3, radial5, radial7, decentering2, "
                               "decentering4, thinprism2, thinprism4; none for a pinhole.")
#: calibrate and crossvalidate: the terms default to the lens model's
STAGE1_DISTORTION = typer.Option(None, "--distortion",
                                 help="Comma list of the model's terms (callab: radial3, radial5, radial7, "
                                      "decentering2, decentering4, thinprism2, thinprism4; rational adds "
                                      "rational2, rational4, rational6; kb4: theta3..theta9; omni: mirror, "
                                      "radial3, radial5, decentering2); none for a pinhole; auto: chosen from "
                                      "the data.  Default: the model's (callab: radial3,radial5).")
#: calibrate: the terms are chosen from the data unless given
CALIBRATE_DISTORTION = typer.Option("auto", "--distortion",
                                    help="auto (the default): each camera's terms chosen from the data (score "
                                         "test, BIC penalty, cross-validation of the finer terms; "
                                         "docs/model-check.md); or a comma list of the model's terms (callab: "
                                         "radial3, radial5, radial7, decentering2, decentering4, thinprism2, "
                                         "thinprism4; rational adds rational2, rational4, rational6; kb4: "
                                         "theta3..theta9; omni: mirror, radial3, radial5, decentering2); none "
                                         "for a pinhole.")
MODEL = typer.Option("callab", "--model", help="Lens model of every camera: callab (pinhole + CalLab distortion), "
                                               "rational (OpenCV's), kb4 (fisheye), omni (unified), splined:NXxNY:FOV; "
                                               "or per camera, e.g. left=kb4,right=callab (--distortion: the "
                                               "terms of the cameras of the default model).")
BOARD_WARP = typer.Option("none", "--board-warp", help="Estimate the target's flatness jointly: none, paraboloid "
                                                      "(2 coefficients, mrcal's) or cubic5 (5).")
SKEW = typer.Option(False, "--skew", help="Estimate the skew (default: held at 0).")
NO_REJECT = typer.Option(False, "--no-reject", help="Keep all points (no outlier rejection).")
REJECT_K = typer.Option(3.0, "--reject-k", help="Drop points beyond k times the robust RMS.")
FIX_PRINCIPAL_POINT = typer.Option(False, "--fix-principal-point",
                                   help="Hold the principal point at the image centre ((W - 1)/2, (H - 1)/2; "
                                        "OpenCV's CALIB_FIX_PRINCIPAL_POINT), or at --principal-point.")
PRINCIPAL_POINT = typer.Option([], "--principal-point",
                               help="With --fix-principal-point: the held point, CX,CY for every camera or "
                                    "NAME=CX,CY per camera (repeatable).")
FIX_ASPECT_RATIO = typer.Option(False, "--fix-aspect-ratio",
                                help="Hold fx / fy at 1 (OpenCV's CALIB_FIX_ASPECT_RATIO), or at --aspect-ratio.")
ASPECT_RATIO = typer.Option([], "--aspect-ratio",
                            help="With --fix-aspect-ratio: the held fx / fy, R for every camera or NAME=R per "
                                 "camera (repeatable).")
INTRINSIC_GUESS = typer.Option(None, "--intrinsic-guess",
                               help="Start from the cameras of this model file (any file rigcal reads: rigcal "
                                    "JSON, OpenCV, mrcal, Kalibr, ROS, .par, Bouguet; OpenCV's "
                                    "CALIB_USE_INTRINSIC_GUESS): their lens models and terms, every pose through "
                                    "them; everything is then estimated.")
FIX_INTRINSICS = typer.Option(None, "--fix-intrinsics",
                              help="Hold the intrinsics of the cameras of this model file and solve the rig and "
                                   "the station poses only (stereoCalibrate's CALIB_FIX_INTRINSIC).")
FIX = typer.Option([], "--fix", help="Hold a parameter at its initial value (repeatable).")
MAX_ITERATIONS = typer.Option(100, "--max-iterations", help="The Levenberg-Marquardt iteration limit of a solve.")

# --- the Dask fan-out of image work (detect, refine) ---
SCHEDULER = typer.Option(None, "--scheduler", help="Address of a running Dask scheduler.")
WORKERS = typer.Option(None, "--workers", help="Local worker processes (default: this process for a small batch, "
                                               "else one per CPU; 1 = in this process).")
DASHBOARD = typer.Option(False, "--dashboard", help="Run on a local Dask cluster with its dashboard and print its "
                                                    "address.")

