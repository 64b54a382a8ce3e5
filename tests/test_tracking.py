"""Issue 14 (part): ball and spot detectors, the Kalman tracker, `rigcal simulate --track` and `rigcal track`."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from rigcal.camera import CameraModel
from rigcal.cli.app import app
from rigcal.detect.blobs import detect_ball, detect_spot
from rigcal.pipeline.tracking import TRACK_HEADER
from rigcal.simulate.track import render_ball

CAM = CameraModel(640, 480, 700, 700, 320, 240, terms=("radial3", "radial5"), distortion={"k1": -0.2, "k2": 0.1})


def test_ball_detector_is_sub_pixel():
    rng = np.random.default_rng(0)
    errs = []
    for _ in range(30):
        C = np.array([rng.uniform(-120, 120), rng.uniform(-90, 90), rng.uniform(350, 600)])
        uv = detect_ball(render_ball(CAM, C, 5.0, rng=rng))
        errs.append(np.array(uv) - CAM.project(C))
    assert np.sqrt(np.mean(np.array(errs) ** 2)) < 0.05
    assert detect_ball(np.full((480, 640), 30, np.uint8)) is None


def test_spot_detector_finds_the_centroid():
    vv, uu = np.mgrid[0:200, 0:300].astype(float)
    img = 20 + 200 * np.exp(-((uu - 141.3) ** 2 + (vv - 77.8) ** 2) / (2 * 2.0 ** 2))
    u, v = detect_spot(img + np.random.default_rng(1).normal(0, 1.0, img.shape))
    assert abs(u - 141.3) < 0.05 and abs(v - 77.8) < 0.05
    assert detect_spot(np.full((50, 50), 10.0)) is None


def _read(path):
    return np.genfromtxt(path, delimiter=",", names=True, dtype=None, encoding=None)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    out = tmp_path_factory.mktemp("track") / "scene"
    r = CliRunner().invoke(app, ["simulate", str(out), "--track", "--cameras", "4", "--frames", "90", "--fps", "60"])
    assert r.exit_code == 0, r.output
    return out


def test_track_follows_the_ball_within_its_std(scene, tmp_path):
    r = CliRunner().invoke(app, ["track", str(scene / "calibration.json"), "--frames", str(scene / "frames"),
                                 "--pattern", "ball:10", "--fps", "60", "--out", str(tmp_path / "t.csv")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "t.csv").read_text().splitlines()[0] == ",".join(TRACK_HEADER)
    t, p = _read(tmp_path / "t.csv"), _read(scene / "path.csv")
    X = np.stack([t["X"], t["Y"], t["Z"]], 1)
    P = np.stack([p["X"], p["Y"], p["Z"]], 1)
    S = np.stack([t["std_X"], t["std_Y"], t["std_Z"]], 1)
    assert np.all(np.isfinite(X)) and len(X) == 90
    assert np.all(np.sqrt(np.mean((X - P) ** 2, axis=0)) <= 1.5 * np.sqrt(np.mean(S ** 2, axis=0)))
    V = np.stack([t["vX"], t["vY"], t["vZ"]], 1)[20:]
    PV = np.stack([p["vX"], p["vY"], p["vZ"]], 1)[20:]
    assert np.sqrt(np.mean((V - PV) ** 2)) < 0.2 * np.sqrt(np.mean(PV ** 2))   # velocity: reported and close
    assert set(t["cameras"]) == {"cam0+cam1+cam2+cam3"}


def test_track_continues_on_three_cameras_when_one_is_blanked(scene, tmp_path):
    frames = tmp_path / "frames"
    shutil.copytree(scene / "frames", frames)
    for f in range(30, 60):
        (frames / "cam2" / f"{f:06d}.png").unlink()
    r = CliRunner().invoke(app, ["track", str(scene / "calibration.json"), "--frames", str(frames), "--fps", "60",
                                 "--out", str(tmp_path / "t.csv")])
    assert r.exit_code == 0, r.output
    assert "camera cam2: 30 frame(s) missing" in " ".join(r.output.split())
    t = _read(tmp_path / "t.csv")
    assert np.all(np.isfinite(t["X"]))
    assert all(c == "cam0+cam1+cam3" for c in t["cameras"][30:60])
    assert all(c == "cam0+cam1+cam2+cam3" for c in t["cameras"][60:])


def test_track_from_a_detections_csv_and_its_bad_input(scene, tmp_path):
    from rigcal import geometry as geo
    from rigcal.result import Calibration
    cal = Calibration.load_json(scene / "calibration.json")
    p = _read(scene / "path.csv")
    P = np.stack([p["X"], p["Y"], p["Z"]], 1)
    rows = ["frame,camera,u,v"]
    for c, (cam, T, name) in enumerate(zip(cal.cameras, cal.T_cam_cam0, cal.camera_names)):
        uv = cam.project(geo.transform_points(T, P))
        rows += [f"{f},{name},{float(u)!r},{float(v)!r}" for f, (u, v) in enumerate(uv)]
    (tmp_path / "d.csv").write_text("\n".join(rows) + "\n")
    runner = CliRunner()
    r = runner.invoke(app, ["track", str(scene / "calibration.json"), "--detections", str(tmp_path / "d.csv"),
                            "--fps", "60", "--out", str(tmp_path / "t.csv")])
    assert r.exit_code == 0, r.output
    t = _read(tmp_path / "t.csv")
    assert np.max(np.abs(t["X"] - P[:, 0])) < 0.1
    (tmp_path / "bad.csv").write_text("frame,camera,u,v\n0,camX,1,2\n")
    for args, words in [(["--detections", str(tmp_path / "bad.csv")], "unknown camera 'camX'"),
                        (["--detections", str(tmp_path / "d.csv"), "--frames", str(scene / "frames")], "one of them"),
                        (["--frames", str(tmp_path / "nothing")], "no such folder"),
                        (["--detections", str(tmp_path / "d.csv"), "--pattern", "cube"], "unknown target")]:
        r = runner.invoke(app, ["track", str(scene / "calibration.json")] + args)
        assert r.exit_code == 2 and words in r.output and len(r.output.strip().splitlines()) == 1, (args, r.output)


def test_detect_writes_the_ball_detections_that_track_reads(scene, tmp_path):
    """`rigcal detect --pattern ball` on the frames folder: detections.csv (frame,camera,u,v), the same
    track as `rigcal track --frames`; the existing file is kept without --overwrite."""
    runner = CliRunner()
    r = runner.invoke(app, ["detect", str(scene / "frames"), "--pattern", "ball:10", "--out", str(tmp_path / "det")])
    assert r.exit_code == 0, r.output
    det = tmp_path / "det" / "detections.csv"
    lines = det.read_text().splitlines()
    assert lines[0] == "frame,camera,u,v" and len(lines) == 1 + 4 * 90
    assert "camera cam3: target found in 90 of 90 images" in r.output
    args = ["track", str(scene / "calibration.json"), "--fps", "60"]
    r1 = runner.invoke(app, args + ["--detections", str(det), "--out", str(tmp_path / "a.csv")])
    r2 = runner.invoke(app, args + ["--frames", str(scene / "frames"), "--out", str(tmp_path / "b.csv")])
    assert r1.exit_code == 0 and r2.exit_code == 0, (r1.output, r2.output)
    assert (tmp_path / "a.csv").read_text() == (tmp_path / "b.csv").read_text()
    r = runner.invoke(app, ["detect", str(scene / "frames"), "--pattern", "ball", "--out", str(tmp_path / "det")])
    assert r.exit_code == 2 and "exists" in r.output and "--overwrite" in r.output
    r = runner.invoke(app, ["detect", str(scene / "frames" / "cam0"), "--pattern", "spot", "--out",
                            str(tmp_path / "one"), "--overlays", str(tmp_path / "ov")])
    assert r.exit_code == 2 and "apply to calibration patterns" in r.output


def test_the_filter_restarts_on_a_manoeuvre_the_cameras_agree_on():
    """A target that jumps 50 units between two frames (far outside the filter's gate) and stays there:
    every camera agrees on it, so after ``reacquire_after`` frames the track follows it again."""
    from rigcal import geometry as geo
    from rigcal.calib.stage1 import calibrate_stage1
    from rigcal.measure.tracking import TrackerOptions, track
    from rigcal.simulate import simulate_scene

    ds, _ = simulate_scene(n_stations=8, n_cameras=3, pixel_sigma=0.2, seed=3)
    cal = calibrate_stage1(ds)
    n = 40
    P = np.column_stack([np.linspace(-50, 50, n), np.zeros(n), np.full(n, 1000.0)])
    P[20:, 1] += 50.0
    uv = np.stack([c.project(geo.transform_points(T, P)) for c, T in zip(cal.cameras, cal.T_cam_cam0)], axis=1)
    pts = track(cal, list(range(n)), uv, TrackerOptions(fps=30.0))
    X = np.array([p.X for p in pts])
    assert [p.status for p in pts[20:22]] == ["predicted", "measured"]
    assert np.max(np.abs(X[22:] - P[22:])) < 1.0


@pytest.mark.slow
def test_two_local_workers_give_the_in_process_track(scene, tmp_path):
    runner = CliRunner()
    outs = []
    for w in ("1", "2"):
        r = runner.invoke(app, ["track", str(scene / "calibration.json"), "--frames", str(scene / "frames"),
                                "--fps", "60", "--workers", w, "--out", str(tmp_path / f"t{w}.csv")])
        assert r.exit_code == 0, r.output
        outs.append((tmp_path / f"t{w}.csv").read_text())
    assert outs[0] == outs[1]
