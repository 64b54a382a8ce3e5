"""``rigcal demo``: the main job end to end.

On the bundled real images (OpenCV's stereo chessboard set, Bouguet's stereo example 5, 9x6 inner
corners of 30 mm): detect the board in all 26 images and write the CalLab ``.pts`` files; calibrate
the left camera alone with OpenCV's 5-coefficient model and compare with the reference results
shipped with the set (OpenCV's sample calibration and Bouguet's toolbox); calibrate the stereo rig and
compare its baseline with Bouguet's published stereo translation.  Everything goes into the demo's
own folder (``./demo-output`` by default), which each run refreshes.

``--simulated`` runs the synthetic demo instead: a simulated stereo rig with gross outliers,
calibrated and compared with its ground truth.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table
from rich.text import Text

from rigcal.calib.stage1 import calibrate_stage1
from rigcal.data import opencv_left_right_path
from rigcal.data.references import (
    BOUGUET_STEREO_T_MM,
    BOUGUET_STEREO_T_STD_MM,
    bouguet_camera_matrix,
    opencv_left_reference,
)
from rigcal.dataset import Dataset, Station
from rigcal.pipeline.detection import detect_images
from rigcal.pipeline.jobs import (
    check_model_fit,
    OutputPaths,
    calibrate_pts,
    compare_with_truth,
    stage1_options,
    write_outputs,
)
from rigcal.report.summary import calibration_summary
from rigcal.simulate import simulate_scene, write_scene

PATTERN = "chessboard:9x6:30"
OPENCV_MODEL = "radial3,radial5,radial7,decentering2"      # OpenCV's k1 k2 p1 p2 k3
CAMERA_GLOBS = {"left": "left*.jpg", "right": "right*.jpg"}


def single_camera(dataset: Dataset, camera: int) -> Dataset:
    """The views of one camera of a rig data set, as a one-camera data set."""
    return Dataset([Station([s.views[camera]], s.T_world_tcp, s.name) for s in dataset.stations
                    if s.views[camera].n_points], [dataset.camera_names[camera]])


def left_comparison_table(cal) -> Table:
    """The left camera against OpenCV's sample calibration and Bouguet's toolbox, in rigcal's std."""
    ref = opencv_left_reference()
    K_b = bouguet_camera_matrix("left")
    cam, std = cal.cameras[0], cal.camera_std(0)
    values = dict(zip(cam.param_names, cam.params.tolist()))
    t = Table(title="Left camera against the reference results shipped with the images", title_justify="left")
    for col in ("parameter", "rigcal", "± std", "OpenCV sample", "(rigcal - OpenCV) / std", "Bouguet toolbox",
                "(rigcal - Bouguet) / std"):
        t.add_column(col, justify="right")
    refs = {"fx": (ref.K[0, 0], K_b[0, 0]), "fy": (ref.K[1, 1], K_b[1, 1]), "cx": (ref.K[0, 2], K_b[0, 2]),
            "cy": (ref.K[1, 2], K_b[1, 2])}
    refs.update({k: (v, None) for k, v in zip(("k1", "k2", "p1", "p2", "k3"), ref.distortion)})
    for name, (r_cv, r_b) in refs.items():
        v, sd = values[name], std[name]
        digits = 3 if name in ("fx", "fy", "cx", "cy") else 5
        t.add_row(name, f"{v:.{digits}f}", f"{sd:.{digits}f}", f"{r_cv:.{digits}f}", f"{(v - r_cv) / sd:+.2f}",
                  "" if r_b is None else f"{r_b:.{digits}f}", "" if r_b is None else f"{(v - r_b) / sd:+.2f}")
    t.add_section()
    t.add_row("RMS residual [px]", f"{cal.rms:.4f}", "", f"{ref.rms:.4f}", "", "", "")
    t.caption = (f"OpenCV sample: OpenCV's calibration program on these images, aspect ratio fixed (flags={ref.flags}), "
                 "corners refined with cornerSubPix 11x11, whose window reaches past the board's edge and pulls "
                 "outer corners (up to 6 px in left02.jpg). rigcal's window (0.3 x the corner spacing) does not: "
                 "its RMS is half the sample's and it agrees with Bouguet's toolbox.")
    return t


def baseline_table(cal) -> Table:
    T = cal.T_cam_cam0[1][:3, 3]       # X_right = R X_left + T, as Bouguet's T
    std = cal.rig_std(1)[3:]
    t = Table(title="Stereo baseline against Bouguet's published stereo calibration", title_justify="left")
    for col in ("", "rigcal [mm]", "± std", "Bouguet [mm]", "Bouguet ± (≈ 3 std)"):
        t.add_column(col, justify="right")
    for k, axis in enumerate("xyz"):
        t.add_row(f"T{axis}", f"{T[k]:.3f}", f"{std[k]:.3f}", f"{BOUGUET_STEREO_T_MM[k]:.3f}",
                  f"{BOUGUET_STEREO_T_STD_MM[k]:.3f}")
    b, b_ref = np.linalg.norm(T), np.linalg.norm(BOUGUET_STEREO_T_MM)
    t.add_section()
    t.add_row("|T|", f"{b:.3f}", "", f"{b_ref:.3f}", f"{100 * (b - b_ref) / b_ref:+.2f} % (rigcal - Bouguet)")
    t.caption = ("Bouguet's toolbox prints its ± as about three times the standard deviation (its documentation: "
                 "\"the numerical errors are approximately three times the standard deviations\"); rigcal's ± is one "
                 "standard deviation.")
    return t


def run_demo(out_dir: Path, console: Console | None = None, workers: int | None = None) -> int:
    """Detect and calibrate the bundled real images (see the module docstring); returns the exit code."""
    console = console or Console(markup=False)
    out_dir = Path(out_dir)
    images = opencv_left_right_path()
    console.print(Text.assemble(("rigcal demo", "bold"),
                                f": OpenCV's stereo chessboard images ({images}), pattern {PATTERN}"))
    report = detect_images([images], PATTERN, out_dir / "detections", camera_globs=CAMERA_GLOBS, workers=workers,
                           overwrite=True)
    for line in report.problems():
        console.print(f"  {line}")
    for s in report.camera_summary():
        console.print(f"detected the board in {s.detected} of {s.images} {s.name} images ({s.points} points)")
    options = stage1_options(OPENCV_MODEL)
    left_data = single_camera(report.dataset, 0)
    left = calibrate_stage1(left_data, options)
    left_warnings = check_model_fit(left)
    console.rule("Left camera (OpenCV's 5-coefficient model: radial3, radial5, radial7, decentering2)")
    console.print(calibration_summary(left))
    for line in left_warnings:
        console.print(f"warning: {line}")
    console.print(left_comparison_table(left))
    stereo = calibrate_pts(report.pts_files, options)
    stereo_warnings = check_model_fit(stereo)
    console.rule("Stereo rig")
    console.print(calibration_summary(stereo))
    for line in stereo_warnings:
        console.print(f"warning: {line}")
    console.print(baseline_table(stereo))
    written = write_outputs(left, OutputPaths(out_dir / "left.json"), overwrite=True)
    written += write_outputs(stereo, OutputPaths(out_dir / "stereo.json", out_dir / "stereo.par", out_dir / "stereo.m"),
                             overwrite=True)
    from rigcal.report.html import write_report  # matplotlib only when the report is made
    written.append(write_report(stereo, out_dir / "stereo-report.html", overwrite=True))
    for p in written:
        console.print(f"wrote {p}")
    return 0 if (left.solver.converged and stereo.solver.converged) else 1


# --------------------------------------------------------------------------------------------
# the simulated demo
# --------------------------------------------------------------------------------------------

def truth_table(cal, truth) -> Table:
    cmp = compare_with_truth(cal, truth)
    t = Table(title="Error against the simulated truth", title_justify="left")
    for col in ("camera", "parameter", "estimate", "truth", "error", "error / std"):
        t.add_column(col, justify="right")
    for c, rows in enumerate(cmp["cameras"]):
        for name, r in rows.items():
            if name == "skew":
                continue
            t.add_row(cal.camera_names[c], name, f"{r['estimate']:.6g}", f"{r['truth']:.6g}", f"{r['error']:+.3g}",
                      f"{r['sigmas']:+.2f}")
    for r in cmp["rig"]:
        t.add_row(r["camera"], "rig rotation", "", "", f"{r['rotation_deg']:.4f} deg", "")
        t.add_row(r["camera"], "rig translation", "", "", f"{r['translation']:.4f} mm", "")
    return t


def run_simulated_demo(out_dir: Path, seed: int = 1, console: Console | None = None) -> int:
    """Simulate a stereo rig with 2 % gross outliers, calibrate it from its .pts files, compare with the truth."""
    console = console or Console(markup=False)
    out_dir = Path(out_dir)
    dataset, truth = simulate_scene(n_stations=20, n_cameras=2, terms=("radial3", "radial5"), pixel_sigma=0.3,
                                    outlier_fraction=0.02, seed=seed)
    files = write_scene(out_dir / "pts", dataset, truth, project="shot", overwrite=True)
    console.print(Text.assemble(("rigcal demo --simulated", "bold"),
                                f": a stereo rig, {dataset.n_stations} stations, {len(truth.outliers)} gross "
                                f"outliers; wrote {len(files) - 1} .pts files to {out_dir / 'pts'}"))
    cal = calibrate_pts([out_dir / "pts"], stage1_options("radial3,radial5"))
    console.print(calibration_summary(cal))
    console.print(truth_table(cal, truth))
    # the .pts files carry the ids written by simulate; compare by (station, camera, id)
    injected = {(s, c, int(pid)) for s, c, pid in truth.outliers}
    found = {(d.station, d.camera, d.point_id) for d in cal.dropped}
    console.print(f"outlier rejection: {len(found & injected)} of {len(injected)} injected outliers dropped, "
                  f"{len(found - injected)} good point(s) dropped")
    written = write_outputs(cal, OutputPaths(out_dir / "result.json", out_dir / "demo.par", out_dir / "demo.m"),
                            overwrite=True)
    for p in written:
        console.print(f"wrote {p}")
    return 0 if cal.solver.converged else 1
