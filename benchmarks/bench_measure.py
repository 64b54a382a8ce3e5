"""Benchmark of measuring with a calibration (issue 14): triangulation and undistortion against OpenCV in
one process, and the tracking job's frames per second.

* Triangulation: M points seen by 2 cameras of a simulated, calibrated rig (radial k1, k2); rigcal's
  ``linear`` and ``ml`` (distortion handled: iterative undistortion, or the inverse model for the
  back-projection; every row with the covariance and reprojection RMS of each point) against
  ``cv2.triangulatePoints`` (which ignores distortion: its error is shown too). 4-view ML of M points.
* Undistortion: M pixels, rigcal's exact Newton undistortion (``CameraModel.unproject``) and its inverse
  model (``CameraModel.unproject_components``) against ``cv2.undistortPoints`` (its default
  iterations), and the largest reprojection error of each.
* Tracking: ``rigcal simulate --track`` (4 cameras, 640x480) then the tracking job in this process:
  frames per second with detection included, the position error against the true path and the
  reported std.

Median of 3 runs; writes its section to BENCHMARKS.md (``--out``).

Run: ``python benchmarks/bench_measure.py [--quick] [--out BENCHMARKS.md]``
"""

from __future__ import annotations

import argparse
import datetime as _dt
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sections import write_section  # noqa: E402

START, END = "<!-- bench_measure:start -->", "<!-- bench_measure:end -->"


def _median_time(fn, rounds: int) -> float:
    times = []
    for _ in range(rounds):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def triangulation_rows(M: int, rounds: int) -> list[str]:
    import cv2

    from rigcal import geometry as geo
    from rigcal.calib.stage1 import calibrate_stage1
    from rigcal.measure.triangulation import triangulate
    from rigcal.simulate import simulate_scene

    rows = []
    for n_cam in (2, 4):
        ds, _ = simulate_scene(n_stations=8, n_cameras=n_cam, terms=("radial3", "radial5"), pixel_sigma=0.3, seed=4)
        cal = calibrate_stage1(ds)
        X = np.random.default_rng(0).uniform([-250, -150, 700], [250, 150, 1300], (M, 3))
        uv = np.stack([c.project(geo.transform_points(T, X)) for c, T in zip(cal.cameras, cal.T_cam_cam0)])
        cal.cameras = [c.fit_inverse_model() for c in cal.cameras]     # what calibrate --inverse-model stores
        methods = ("linear", "ml") if n_cam == 2 else ("ml",)
        for m in methods:
            for inverse in (False, True):
                label = "inverse model, then " + ("ML on the exact model" if m == "ml" else "the linear solve") \
                    if inverse else "iterative undistortion, exact"
                t = _median_time(lambda: triangulate(cal, uv, method=m, inverse_model=inverse), rounds)
                err = np.nanmax(np.abs(triangulate(cal, uv, method=m, inverse_model=inverse).X - X))
                rows.append(f"| {n_cam} | {M} | rigcal {m} ({label}) | {t:.3g} | {err:.2g} |")
        if n_cam == 2:
            P = [c.K @ T[:3] for c, T in zip(cal.cameras, cal.T_cam_cam0)]
            t = _median_time(lambda: cv2.triangulatePoints(P[0], P[1], uv[0].T, uv[1].T), rounds)
            Xh = cv2.triangulatePoints(P[0], P[1], uv[0].T, uv[1].T)
            err = np.max(np.abs((Xh[:3] / Xh[3]).T - X))
            rows.append(f"| 2 | {M} | cv2.triangulatePoints (distortion ignored) | {t:.3g} | {err:.2g} |")
    return rows


def undistortion_rows(M: int, rounds: int) -> list[str]:
    import cv2

    from rigcal.camera import CameraModel

    cam = CameraModel(1280, 960, 1400, 1405, 640, 480, terms=("radial3", "radial5", "decentering2"),
                      distortion={"k1": -0.2, "k2": 0.1, "p1": 0.001, "p2": -0.0005})
    uv = np.random.default_rng(1).uniform([0, 0], [1279, 959], (M, 2))
    D = np.array([cam.distortion[k] if k in cam.distortion else 0.0 for k in ("k1", "k2", "p1", "p2")] + [0.0])
    t_fit = time.perf_counter()
    cam = cam.fit_inverse_model()
    t_fit = time.perf_counter() - t_fit
    t_r = _median_time(lambda: cam.unproject(uv), rounds)
    t_i = _median_time(lambda: cam.unproject_components(uv[:, 0], uv[:, 1]), rounds)
    t_c = _median_time(lambda: cv2.undistortPoints(uv.reshape(-1, 1, 2), cam.K, D), rounds)
    r = cam.unproject(uv)[:, :2]
    i = np.column_stack(cam.unproject_components(uv[:, 0], uv[:, 1]))
    c = cv2.undistortPoints(uv.reshape(-1, 1, 2), cam.K, D).reshape(-1, 2)
    back = [np.max(np.linalg.norm(cam.project(np.column_stack([xy, np.ones(M)])) - uv, axis=1)) for xy in (r, i, c)]
    return [f"| rigcal unproject (Newton, exact) | {M} | {t_r:.3g} | {back[0]:.2g} |",
            f"| rigcal inverse model (closed form; fitted in {t_fit:.2g} s, step {cam.inverse.step_px:g} px) "
            f"| {M} | {t_i:.3g} | {back[1]:.2g} |",
            f"| cv2.undistortPoints (default iterations) | {M} | {t_c:.3g} | {back[2]:.2g} |"]


def tracking_row(frames: int) -> str:
    from typer.testing import CliRunner

    from rigcal.cli.app import app
    from rigcal.measure.tracking import TrackerOptions
    from rigcal.pipeline.tracking import track_job
    from rigcal.result import Calibration

    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "scene"
        r = CliRunner().invoke(app, ["simulate", str(out), "--track", "--cameras", "4", "--frames", str(frames)])
        assert r.exit_code == 0, r.output
        cal = Calibration.load_json(out / "calibration.json")
        points, report = track_job(cal, out / "frames", None, "ball", TrackerOptions(fps=30.0), workers=1,
                                   progress=False)
        path = np.genfromtxt(out / "path.csv", delimiter=",", names=True)
        P = np.stack([path["X"], path["Y"], path["Z"]], 1)
        X = np.array([p.X for p in points])
        S = np.array([p.std_X for p in points])
        err = np.sqrt(np.mean((X - P) ** 2))
        std = np.sqrt(np.mean(S ** 2))
        # velocity after the filter's first second (it starts with the velocity unknown)
        V = np.array([p.V for p in points])[30:]
        PV = np.stack([path["vX"], path["vY"], path["vZ"]], 1)[30:]
        v_err = np.sqrt(np.mean((V - PV) ** 2))
        v_std = np.sqrt(np.mean(np.array([p.std_V for p in points])[30:] ** 2))
        speed = np.sqrt(np.mean(np.sum(PV ** 2, axis=1)))
    return (f"| 4 | {frames} | {report.fps:.1f} | {err:.3g} | {std:.3g} | {v_err:.3g} | {v_std:.3g} "
            f"| {speed:.3g} |")


def run(quick: bool, out: Path | None) -> str:
    M = 100_000 if quick else 1_000_000
    rounds = 1 if quick else 3
    tri = triangulation_rows(M, rounds)
    und = undistortion_rows(M, rounds)
    trk = tracking_row(60 if quick else 1000)
    section = "\n".join([
        "## Measuring: triangulation, undistortion, tracking",
        "",
        f"Generated {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC by `benchmarks/bench_measure.py`"
        f"{' --quick (not acceptance figures)' if quick else ''}. Median of {rounds} runs of each row; one process, "
        "2 cores. The inverse model is fitted as `calibrate --inverse-model` does (tolerance 1e-4 px).",
        "Issue 14 b): 2-view linear of 1e6 points faster than cv2.triangulatePoints, 4-view ML of 1e6 under 5 s;",
        "c): back-projection faster than cv2.undistortPoints below 1e-3 px; d): >= 30 frames/s with detection.",
        "",
        "| cameras | points | method | time (s) | max error vs truth |",
        "| --- | --- | --- | --- | --- |",
        *tri,
        "",
        "| undistortion | pixels | time (s) | max reprojection error (px) |",
        "| --- | --- | --- | --- |",
        *und,
        "",
        "| cameras | frames | frames/s (detection included, 1 process) | position RMS error | reported std RMS "
        "| velocity RMS error (per axis, after 1 s) | reported velocity std RMS | RMS speed |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
        trk,
        "",
    ])
    if out is not None:
        write_section(out, section, START, END)
    return section


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1e5 points, 60 frames, one round (smoke run)")
    ap.add_argument("--out", type=Path, default=None, help="Markdown file to update (default BENCHMARKS.md; "
                                                           "--quick only prints unless --out is given)")
    args = ap.parse_args(argv)
    out = args.out if args.out is not None else (None if args.quick else Path(__file__).resolve().parent.parent
                                                  / "BENCHMARKS.md")
    print(run(args.quick, out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
