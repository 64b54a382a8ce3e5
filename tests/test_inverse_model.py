"""Issue 14 c): the inverse (undistortion) model — accuracy over the image, staleness, JSON, the CLI, and
the chunked triangulation that uses it."""

from __future__ import annotations

import dataclasses
import statistics
import time

import numpy as np
import pytest
from typer.testing import CliRunner

from rigcal import geometry as geo
from rigcal.calib.stage1 import calibrate_stage1
from rigcal.camera import CameraModel
from rigcal.cli.app import app
from rigcal.errors import InputError
from rigcal.inverse_model import InverseModel
from rigcal.measure.triangulation import CHUNK_POINTS, OK, PARALLEL, TOO_FEW, triangulate
from rigcal.result import Calibration
from rigcal.simulate import simulate_scene

CAMERAS = {
    "mild radial": CameraModel(640, 480, 500.0, 500.0, 320.0, 240.0, distortion={"k1": -0.1, "k2": 0.02}),
    "radial 7th + decentering": CameraModel(
        1920, 1200, 1400.0, 1400.0, 960.0, 600.0, terms=("radial3", "radial5", "radial7", "decentering2"),
        distortion={"k1": -0.25, "k2": 0.12, "k3": -0.03, "p1": 1e-3, "p2": -5e-4}),
    "pincushion, decentering 4th, skew": CameraModel(
        1920, 1080, 1000.0, 1010.0, 955.0, 545.0, skew=0.5, terms=("radial3", "radial5", "decentering2", "decentering4"),
        distortion={"k1": 0.15, "k2": 0.05, "p1": -1e-3, "p2": 1e-3, "p3": 0.01}),
    "thin prism": CameraModel(1280, 960, 1100.0, 1100.0, 650.0, 470.0,
                              terms=("radial3", "radial5", "thinprism2", "thinprism4"),
                              distortion={"k1": -0.2, "k2": 0.08, "s1": 1e-3, "s3": -8e-4, "s2": 2e-4, "s4": 1e-4}),
}


def _random_pixels(cam, n, seed=0):
    rng = np.random.default_rng(seed)
    return np.stack([rng.uniform(-0.5, cam.width - 0.5, n), rng.uniform(-0.5, cam.height - 0.5, n)], axis=-1)


@pytest.mark.parametrize("name", CAMERAS)
def test_back_projection_is_within_1e_3_px_over_the_image(name):
    """Random pixels anywhere on the image (not the fit's or the check's grid): project(unproject) is back
    within 1e-3 px (the fit's own check promises its tolerance, 1e-4 px)."""
    cam = CAMERAS[name].fit_inverse_model()
    assert cam.inverse.max_error_px <= 1e-4
    uv = _random_pixels(cam, 200_000, seed=3)
    x, y = cam.unproject_components(uv[:, 0], uv[:, 1])
    assert np.all(np.isfinite(x))
    back = cam.project(np.stack([x, y, np.ones_like(x)], axis=-1))
    assert np.max(np.linalg.norm(back - uv, axis=1)) < 1e-3
    # and it agrees with the exact (Newton) unprojection
    exact = cam.unproject(uv)
    assert np.max(np.abs(np.stack([x, y], -1) - exact[:, :2])) * cam.fx < 1e-3


def test_a_radial_lens_has_no_grid_and_stops_before_the_fold():
    """Barrel distortion whose radial map flattens inside the image: NaN beyond the model's radius and
    outside the image, exact elsewhere."""
    cam = CameraModel(1280, 1024, 700.0, 700.0, 640.0, 512.0, terms=("radial3",), distortion={"k1": -0.3})
    cam = cam.fit_inverse_model()
    assert not cam.inverse.has_grid
    uv = _random_pixels(cam, 100_000, seed=1)
    x, y = cam.unproject_components(uv[:, 0], uv[:, 1])
    inside = np.isfinite(x)
    assert 0 < inside.mean() < 1                                    # the corners are beyond the slope limit
    back = cam.project(np.stack([x[inside], y[inside], np.ones(inside.sum())], axis=-1))
    assert np.max(np.linalg.norm(back - uv[inside], axis=1)) < 1e-3
    x, _ = cam.unproject_components(np.array([-3.0, 640.0, 1300.0]), np.array([500.0, 512.0, 500.0]))
    assert np.isnan(x[0]) and np.isfinite(x[1]) and np.isnan(x[2])


def test_a_stale_model_is_refused():
    cam = CAMERAS["mild radial"].fit_inverse_model()
    assert cam.with_params(cam.params * 1.01).inverse is None       # new parameters drop the model
    moved = dataclasses.replace(cam, fx=cam.fx + 1.0)               # ... a copy that keeps it refuses it
    with pytest.raises(InputError, match="stale"):
        moved.unproject_components(np.array([1.0]), np.array([2.0]))
    with pytest.raises(InputError, match="no inverse model"):
        CAMERAS["mild radial"].unproject_components(np.array([1.0]), np.array([2.0]))


def test_the_model_round_trips_through_the_camera_json():
    cam = CAMERAS["radial 7th + decentering"].fit_inverse_model()
    back = CameraModel.from_dict(cam.to_dict())
    assert back.inverse == cam.inverse
    uv = _random_pixels(cam, 5000)
    a = cam.unproject_components(uv[:, 0], uv[:, 1])
    b = back.unproject_components(uv[:, 0], uv[:, 1])
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    d = cam.to_dict()
    d["inverse_model"]["grid_e_x"] = d["inverse_model"]["grid_e_x"][:-1]
    with pytest.raises(InputError, match="inverse_model: grid_e_x"):
        CameraModel.from_dict(d)
    d = cam.to_dict()
    d["inverse_model"]["s_max"] = "big"
    with pytest.raises(InputError, match="inverse_model: s_max must be a number"):
        CameraModel.from_dict(d)
    with pytest.raises(InputError, match="not an object"):
        InverseModel.from_dict([1, 2])


@pytest.fixture(scope="module")
def rig():
    ds, _ = simulate_scene(n_stations=8, n_cameras=3, terms=("radial3", "radial5", "decentering2"),
                           pixel_sigma=0.3, seed=5)
    cal = calibrate_stage1(ds)
    cal.cameras = [c.fit_inverse_model() for c in cal.cameras]
    return cal


def _pixels(cal, X):
    return np.stack([c.project(geo.transform_points(T, X)) for c, T in zip(cal.cameras, cal.T_cam_cam0)])


def test_triangulation_with_the_inverse_model(rig):
    X = np.random.default_rng(2).uniform([-250, -150, 700], [250, 150, 1300], (3000, 3))
    uv = _pixels(rig, X)
    for method in ("linear", "ml"):
        a = triangulate(rig, uv, method=method)
        b = triangulate(rig, uv, method=method, inverse_model=True)
        assert np.all(b.status == OK)
        # the inverse model's 1e-4 px reaches the linear point as ~1e-6 of its depth; ml refines it away
        tol = 1e-5 * 1300 if method == "linear" else 1e-9 * 1300
        assert np.max(np.abs(a.X - b.X)) < tol


def test_chunks_give_the_same_points_as_one_batch(rig):
    """Across chunk boundaries, with points seen by 1, 2 or 3 cameras and a degenerate one: every point's
    result equals the one of a batch holding it alone among few points."""
    n = CHUNK_POINTS + 1500
    rng = np.random.default_rng(4)
    X = rng.uniform([-250, -150, 700], [250, 150, 1300], (n, 3))
    uv = _pixels(rig, X) + rng.normal(0, 0.3, (3, n, 2))
    uv[0, ::4] = np.nan
    uv[1, ::8] = np.nan                                             # every 8th point: one camera only
    uv[:, 5] = uv[:, 6]
    uv[2, 7] = np.nan                                               # point 7: 2 cameras...
    o1 = np.linalg.inv(rig.T_cam_cam0[1])[:3, 3]                     # ... both on one ray through cam1's centre
    far = o1 + 1e9 * (np.array([0.0, 0.0, 1000.0]) - o1)
    uv[0, 7] = rig.cameras[0].project(far)
    big = triangulate(rig, uv, method="ml")
    pick = np.r_[0:10, CHUNK_POINTS - 5:CHUNK_POINTS + 5, n - 3:n]
    small = triangulate(rig, uv[:, pick], method="ml")
    assert list(big.status[pick]) == list(small.status)
    assert np.allclose(big.X[pick], small.X, rtol=0, atol=1e-9, equal_nan=True)
    assert np.allclose(big.cov[pick], small.cov, rtol=1e-9, atol=1e-12, equal_nan=True)
    assert big.status[8] == TOO_FEW and big.status[7] in (PARALLEL, OK)
    assert np.all(np.isnan(big.X[big.status != OK]))


def test_calibrate_and_triangulate_with_inverse_model_on_the_command_line(tmp_path):
    runner = CliRunner()
    assert runner.invoke(app, ["simulate", str(tmp_path / "sim"), "--cameras", "2", "--stations", "8"]).exit_code == 0
    r = runner.invoke(app, ["calibrate", str(tmp_path / "sim"), "--out", str(tmp_path / "plain.json")])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["calibrate", str(tmp_path / "sim"), "--inverse-model", "--out", str(tmp_path / "cal.json")])
    assert r.exit_code == 0, r.output
    assert "inverse model:" in r.output
    cal = Calibration.load_json(tmp_path / "cal.json")
    assert all(c.inverse is not None and c.inverse.max_error_px <= 1e-4 for c in cal.cameras)
    assert set(cal.settings["inverse_model"]["max_error_px"]) == set(cal.camera_names)
    X = np.random.default_rng(0).uniform([-100, -80, 800], [100, 80, 1200], (50, 3))
    uv = _pixels(cal, X)
    rows = ["point,camera,u,v"] + [f"p{i},{name},{float(uv[c, i, 0])!r},{float(uv[c, i, 1])!r}"
                                   for c, name in enumerate(cal.camera_names) for i in range(len(X))]
    (tmp_path / "obs.csv").write_text("\n".join(rows) + "\n")
    r = runner.invoke(app, ["triangulate", str(tmp_path / "cal.json"), str(tmp_path / "obs.csv"),
                            "--inverse-model", "--method", "linear", "--out", str(tmp_path / "pts.csv")])
    assert r.exit_code == 0, r.output
    got = np.loadtxt(tmp_path / "pts.csv", delimiter=",", skiprows=1, usecols=(1, 2, 3))
    assert np.max(np.abs(got - X)) < 1e-3
    r = runner.invoke(app, ["triangulate", str(tmp_path / "plain.json"), str(tmp_path / "obs.csv"),
                            "--inverse-model"])
    assert r.exit_code == 2
    assert "no inverse model" in r.output and "--inverse-model" in r.output and "Traceback" not in r.output


@pytest.mark.timing
def test_inverse_back_projection_is_faster_than_cv2_undistort_points():
    """Issue 14 c): 1e6 pixels, median of 5 interleaved rounds."""
    cv2 = pytest.importorskip("cv2")
    cam = CameraModel(1280, 960, 1400.0, 1405.0, 640.0, 480.0, terms=("radial3", "radial5", "decentering2"),
                      distortion={"k1": -0.2, "k2": 0.1, "p1": 0.001, "p2": -0.0005}).fit_inverse_model()
    uv = _random_pixels(cam, 1_000_000, seed=9)
    K = cam.K
    D = np.array([-0.2, 0.1, 0.001, -0.0005, 0.0])
    pts = uv.reshape(-1, 1, 2)
    ours, theirs = [], []
    for _ in range(5):
        t = time.perf_counter()
        cam.unproject_components(uv[:, 0], uv[:, 1])
        ours.append(time.perf_counter() - t)
        t = time.perf_counter()
        cv2.undistortPoints(pts, K, D)
        theirs.append(time.perf_counter() - t)
    assert statistics.median(ours) < statistics.median(theirs), (ours, theirs)
