"""Issue 13: DLT, Tsai, compare-methods, volumetric calibration, point-set design, undistortion."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from rigcal import geometry as geo
from rigcal.analysis.crb import cramer_rao_covariance
from rigcal.calib.bundle import IntrinsicsOptions
from rigcal.camera import CameraModel
from rigcal.classical.compare import compare_methods
from rigcal.classical.design import design_study
from rigcal.classical.dlt import (
    decompose_projection,
    dlt_calibrate,
    dlt_projection_matrix,
    normalise_projection,
    refine_dlt,
)
from rigcal.classical.studies import sensor_error_monte_carlo
from rigcal.classical.tsai import SensorData, _distort, tsai_calibrate
from rigcal.classical.undistortion import fit_grid_distortion, undistort_image
from rigcal.classical.volumetric import calibrate_volumetric, projection_matrices, stereo_reconstruct
from rigcal.cli.app import app
from rigcal.dataset import Dataset, Station, View
from rigcal.errors import DegenerateDataError, FormatError, InputError
from rigcal.io.pointcsv import read_point_csv, write_point_csv
from rigcal.measure.triangulation import OK, PARALLEL, TOO_FEW, triangulate
from rigcal.simulate import simulate_scene

K_TRUE = np.array([[1000.0, 0.8, 640.0], [0.0, 1004.0, 512.0], [0.0, 0.0, 1.0]])
T_TRUE = geo.transform_from_Rt(geo.matrix_from_rotvec([0.2, -0.3, 0.1]), [50.0, -30.0, 800.0])


def _pinhole(X, K=K_TRUE, T=T_TRUE):
    p = X @ T[:3, :3].T + T[:3, 3]
    x = p @ K.T
    return x[:, :2] / x[:, 2:]


# ---------------------------------------------------------------------------------------------- DLT

@pytest.mark.parametrize("method", ["svd", "m34"])
def test_dlt_on_noise_free_points_recovers_P_K_R_t(method):
    X = np.random.default_rng(1).uniform(-200, 200, (40, 3))
    res = dlt_calibrate(X, _pinhole(X), method)
    P = normalise_projection(K_TRUE @ T_TRUE[:3])
    assert np.max(np.abs(res.P - P)) <= 1e-9 * np.max(np.abs(P))
    assert np.max(np.abs(res.K - K_TRUE)) <= 1e-9 * np.max(np.abs(K_TRUE))
    assert np.max(np.abs(res.T_cam_world[:3, :3] - T_TRUE[:3, :3])) <= 1e-9
    assert np.max(np.abs(res.T_cam_world[:3, 3] - T_TRUE[:3, 3])) <= 1e-9 * np.linalg.norm(T_TRUE[:3, 3])
    assert res.rms_px < 1e-8


def test_decomposition_keeps_skew_and_sign():
    K2, T2 = decompose_projection(-3.0 * K_TRUE @ T_TRUE[:3])
    np.testing.assert_allclose(K2, K_TRUE, atol=1e-9)
    np.testing.assert_allclose(T2, T_TRUE, atol=1e-9)


@pytest.mark.parametrize("case,words", [
    ("coplanar", "lie on one plane"), ("collinear", "lie on one line"), ("five", "at least 6 points"),
])
def test_dlt_refuses_degenerate_points_with_the_reason(case, words):
    rng = np.random.default_rng(0)
    X = rng.uniform(-100, 100, (20, 3))
    if case == "coplanar":
        X[:, 2] = 0.3 * X[:, 0] + 5.0
    elif case == "collinear":
        X = np.outer(np.linspace(-1, 1, 20), [1.0, 2.0, 3.0]) * 50
    else:
        X = X[:5]
    with pytest.raises(DegenerateDataError, match=words):
        dlt_projection_matrix(X, _pinhole(X + [0, 0, 0.0]))


@pytest.mark.slow
def test_dlt_then_ml_reaches_the_cramer_rao_bound():
    """300 seeds of 60 non-coplanar points with 0.5 px noise: the RMS error of each intrinsic parameter
    over the seeds is within 10 % of its Cramér–Rao std (computed at the truth).  (With 300 seeds the
    RMS itself is known to about 4 %.)"""
    sigma, n_seeds = 0.5, 300
    X = np.random.default_rng(7).uniform(-200, 200, (60, 3))
    uv0 = _pinhole(X)
    cam = CameraModel(1280, 1024, K_TRUE[0, 0], K_TRUE[1, 1], K_TRUE[0, 2], K_TRUE[1, 2], K_TRUE[0, 1], terms=())
    data = Dataset([Station([View(X, uv0, (1280, 1024))])], ["cam0"])
    names, crb = cramer_rao_covariance(data, [cam], [np.eye(4)], [T_TRUE], sigma, IntrinsicsOptions(estimate_skew=True))
    crb_std = np.sqrt(np.diag(crb.global_cov))
    truth = np.array([cam.fx, cam.fy, cam.cx, cam.cy, cam.skew])
    errs = []
    rng = np.random.default_rng(11)
    for _ in range(n_seeds):
        cal = refine_dlt(X, uv0 + rng.normal(0, sigma, uv0.shape), (1280, 1024))
        c = cal.cameras[0]
        errs.append(np.array([c.fx, c.fy, c.cx, c.cy, c.skew]) - truth)
    ratio = np.sqrt(np.mean(np.array(errs) ** 2, axis=0)) / crb_std
    assert [n.split(".")[1] for n in names] == ["fx", "fy", "cx", "cy", "skew"]
    assert np.all(ratio <= 1.1), ratio
    assert np.all(ratio >= 0.75), ratio            # and not suspiciously below the bound


def test_dlt_refinement_with_distortion_has_covariance():
    X = np.random.default_rng(3).uniform(-200, 200, (60, 3))
    cam = CameraModel(1280, 1024, 1000, 1004, 640, 512, terms=("radial3",), distortion={"k1": -0.2})
    uv = cam.project(geo.transform_points(T_TRUE, X)) + np.random.default_rng(4).normal(0, 0.2, (60, 2))
    cal = refine_dlt(X, uv, (1280, 1024), terms=("radial3",))
    std = cal.covariance.std()
    assert cal.solver.converged and abs(cal.cameras[0].distortion["k1"] + 0.2) < 4 * std["cam0.k1"]
    assert abs(cal.cameras[0].fx - 1000) < 4 * std["cam0.fx"]


# ---------------------------------------------------------------------------------------------- Tsai

SENSOR = SensorData(dx=0.0067, dy=0.0067, Ncx=1280, Nfx=1280, Cx=640, Cy=512)


def _tsai_pixels(X, T, f=8.0, k1=0.0015, sensor=SENSOR):
    p = X @ T[:3, :3].T + T[:3, 3]
    Xd, Yd, _, _ = _distort(f * p[:, 0] / p[:, 2], f * p[:, 1] / p[:, 2], k1)
    return np.stack([sensor.sx * Xd / sensor.dxp + sensor.Cx, Yd / sensor.dy + sensor.Cy], axis=1)


@pytest.mark.parametrize("coplanar", [True, False], ids=["coplanar", "non_coplanar"])
def test_tsai_recovers_f_k1_R_T_within_3_sigma(coplanar):
    """Noise-free: exact.  With 0.2 px noise over 20 seeds: every estimate within 3.5 of its reported
    sigma, and the errors / sigma of each parameter have an RMS near 1 (the sigma are honest)."""
    T = geo.transform_from_Rt(geo.matrix_from_rotvec([0.3, -0.2, 0.1]), [40.0, 60.0, 900.0])
    z = []
    for seed in range(20):
        rng = np.random.default_rng(100 + seed)
        X = rng.uniform(-150, 150, (80, 3))
        if coplanar:
            X[:, 2] = 0.0
        if seed == 0:
            exact = tsai_calibrate(X, _tsai_pixels(X, T), SENSOR)
            assert abs(exact.f - 8.0) < 1e-9 and abs(exact.k1 - 0.0015) < 1e-12 and exact.rms_px < 1e-9
            np.testing.assert_allclose(exact.T_cam_world, T, atol=1e-8)
        res = tsai_calibrate(X, _tsai_pixels(X, T) + rng.normal(0, 0.2, (80, 2)), SENSOR)
        std = res.std()
        assert res.report.converged and res.coplanar == coplanar
        dR = geo.rotvec_from_matrix(res.T_cam_world[:3, :3] @ T[:3, :3].T)
        err = np.r_[dR, res.T_cam_world[:3, 3] - T[:3, 3], res.f - 8.0, res.k1 - 0.0015]
        sd = np.array([std[k] for k in ("rx", "ry", "rz", "tx", "ty", "tz", "f", "k1")])
        if not coplanar:
            err, sd = np.r_[err, res.sensor.sx - 1.0], np.r_[sd, std["sx"]]
        z.append(err / sd)
    z = np.array(z)
    assert np.all(np.abs(z) <= 3.5), np.abs(z).max(axis=0)
    rms = np.sqrt(np.mean(z ** 2, axis=0))
    assert np.all((rms > 0.5) & (rms < 1.5)), rms


def test_tsai_camera_model_reprojects_like_tsai():
    X = np.random.default_rng(2).uniform(-150, 150, (50, 3))
    T = geo.transform_from_Rt(geo.matrix_from_rotvec([0.1, 0.2, 0.0]), [0.0, 20.0, 900.0])
    res = tsai_calibrate(X, _tsai_pixels(X, T, k1=2e-4), SENSOR)
    cam = res.camera((1280, 1024))
    uv = cam.project(geo.transform_points(res.T_cam_world, X))
    assert np.max(np.abs(uv - res.project(X))) < 0.01     # the series of the inverse, 7th order


def test_sensor_toml_is_read_and_refused_with_the_key(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text("[sensor]\ndx = 0.0067\ndy = 0.0067\nNcx = 1280\nNfx = 1280\nCx = 640\nCy = 512\n")
    assert SensorData.from_toml(p) == SENSOR
    p.write_text("dx = 0.0067\ndy = 0.0067\nNcx = 1280\nCx = 640\nCy = 512\n")
    with pytest.raises(FormatError, match="missing sensor data Nfx"):
        SensorData.from_toml(p)
    p.write_text("dx = -1\ndy = 0.0067\nNcx = 1280\nNfx = 1280\nCx = 640\nCy = 512\n")
    with pytest.raises(FormatError, match="dx must be > 0"):
        SensorData.from_toml(p)


@pytest.mark.slow
def test_sensor_data_errors_hit_tsai_translations_in_x_and_y_most():
    """Seed 001's Monte Carlo (docs/classical.md): +-5 % (2 sigma) Gaussian errors in dx, dy, Cx, Cy.
    Tsai's Tx and Ty spread most of the three methods; its mean Tz error is below the DLT's."""
    E = sensor_error_monte_carlo(trials=60, seed=3)
    std = {m: E[m].std(axis=0) for m in E}
    assert std["tsai"][0] > max(std["dlt"][0], std["zhang"][0])
    assert std["tsai"][1] > max(std["dlt"][1], std["zhang"][1])
    assert abs(E["tsai"][:, 2].mean()) < abs(E["dlt"][:, 2].mean())


# --------------------------------------------------------------------------------- compare-methods

def test_compare_methods_on_planar_and_3d_data(tmp_path):
    for planar in (True, False):
        ds, truth = simulate_scene(n_stations=8, planar=planar, terms=("radial3",), pixel_sigma=0.3, seed=2)
        cam = truth.cameras[0]
        sensor = SensorData(dx=8.0 / cam.fx, dy=8.0 / cam.fy, Ncx=cam.width, Nfx=cam.width, Cx=cam.cx, Cy=cam.cy)
        rows = {r.method: r for r in compare_methods(ds, sensor, holdout=0.2)}
        assert set(rows) == {"zhang", "dlt", "tsai"}
        z = rows["zhang"]
        assert abs(z.values["fx"] - cam.fx) < 4 * z.std["fx"] and z.holdout_rms_px < 0.6
        assert rows["tsai"].note == "" and rows["tsai"].holdout_rms_px < 1.0
        if planar:
            assert "lie on one plane" in rows["dlt"].note
        else:
            assert rows["dlt"].note == "" and rows["dlt"].std["fx"] > 0
        json.dumps([r.to_dict() for r in rows.values()])


def test_compare_methods_cli_writes_json_and_refuses_bad_sensor(tmp_path):
    runner = CliRunner()
    assert runner.invoke(app, ["simulate", str(tmp_path / "sim"), "--stations", "6"]).exit_code == 0
    (tmp_path / "s.toml").write_text("dx = 0.0057\ndy = 0.0057\nNcx = 1280\nNfx = 1280\nCx = 640\nCy = 480\n")
    r = runner.invoke(app, ["compare-methods", str(tmp_path / "sim"), "--sensor", str(tmp_path / "s.toml"),
                            "--out", str(tmp_path / "c.json")])
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "c.json").read_text())
    assert [m["method"] for m in doc["methods"]] == ["zhang", "dlt", "tsai"]
    (tmp_path / "bad.toml").write_text("dx = 0.0057\n")
    r = runner.invoke(app, ["compare-methods", str(tmp_path / "sim"), "--sensor", str(tmp_path / "bad.toml")])
    assert r.exit_code == 2 and "missing sensor data" in r.output and len(r.output.strip().splitlines()) == 1


# ------------------------------------------------------------------------------------- volumetric

def _look_at(eye, target=np.zeros(3)):
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross([0, 0, 1.0], z)
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])
    return geo.transform_from_Rt(R, -R @ eye)


RIG_CAMS = [CameraModel(1280, 1024, 1400, 1400, 640, 512, terms=("radial3", "radial5"),
                        distortion={"k1": -0.15, "k2": 0.05}, name="left"),
            CameraModel(1280, 1024, 1380, 1385, 650, 500, terms=("radial3", "radial5"),
                        distortion={"k1": -0.12, "k2": 0.03}, name="right")]
RIG_T = [_look_at(np.array([-150.0, -1800, 300])), _look_at(np.array([150.0, -1800, 300]))]


def _rig_csvs(tmp_path, n=60, sigma=0.3, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-400, 400, (n, 3))
    paths = []
    for c, (cam, T) in enumerate(zip(RIG_CAMS, RIG_T)):
        uv = cam.project(geo.transform_points(T, X)) + rng.normal(0, sigma, (n, 2))
        uv[c::7] = np.nan                                       # some positions unseen by each camera
        paths.append(write_point_csv(tmp_path / f"cam{c}.csv", X, uv, "mm", (1280, 1024)))
    return paths


def test_point_csv_round_trip_keeps_unseen_rows(tmp_path):
    p = _rig_csvs(tmp_path)[0]
    t = read_point_csv(p)
    assert t.units == "mm" and t.image_size == (1280, 1024) and len(t.X) == 60 and (~t.seen).sum() == 9
    write_point_csv(tmp_path / "copy.csv", t.X, t.uv, t.units, t.image_size)
    t2 = read_point_csv(tmp_path / "copy.csv")
    assert np.array_equal(t.X, t2.X) and np.array_equal(np.isnan(t.uv), np.isnan(t2.uv))
    assert np.array_equal(t.uv[t.seen], t2.uv[t2.seen])


@pytest.mark.parametrize("text,words", [
    ("X,Y,Z,u\n1,2,3,4\n", "missing v"), ("X,Y,Z,u,v,w\n", "unknown column"), ("X,Y,Z,u,v\n1,2,3,4\n", "5 fields"),
    ("X,Y,Z,u,v\n1,2,x,4,5\n", "Z:"), ("X,Y,Z,u,v\n1,2,3,4,\n", "both"), ("# units: furlong\nX,Y,Z,u,v\n", "unit"),
])
def test_point_csv_errors_name_file_and_line(tmp_path, text, words):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(FormatError, match=words) as e:
        read_point_csv(p)
    assert str(p) in str(e.value)


def test_volumetric_3d_error_of_new_points_matches_the_predicted_std(tmp_path):
    sigma = 0.3
    cal = calibrate_volumetric([read_point_csv(p) for p in _rig_csvs(tmp_path, sigma=sigma)], ("radial3", "radial5"),
                               ["left", "right"])
    assert cal.solver.converged and cal.camera_names == ["left", "right"]
    rng = np.random.default_rng(9)
    Xt = rng.uniform(-400, 400, (4000, 3))
    uv = np.stack([c.project(geo.transform_points(T, Xt)) for c, T in zip(RIG_CAMS, RIG_T)])
    inside = np.all((uv >= 0) & (uv <= [1279, 1023]), axis=(0, 2))      # new points both cameras see
    Xt = Xt[inside]
    uv = uv[:, inside] + rng.normal(0, sigma, uv[:, inside].shape)
    tri = triangulate(cal, uv, station=0, pixel_sigma=sigma, with_calibration_covariance=True)
    assert np.all(tri.status == OK)
    rms_err = np.sqrt(np.mean(np.sum((tri.X - Xt) ** 2, axis=1)))
    rms_pred = np.sqrt(np.mean(np.einsum("mii->m", tri.cov)))
    assert 0.8 <= rms_err / rms_pred <= 1.2, (rms_err, rms_pred)
    # the seed's linear form (distortion ignored) is worse, never better than the ML triangulation
    X_lin = stereo_reconstruct(projection_matrices(cal), uv)
    assert np.sqrt(np.mean(np.sum((X_lin - Xt) ** 2, axis=1))) > rms_err


def test_volumetric_cli_and_its_errors(tmp_path):
    runner = CliRunner()
    p0, p1 = _rig_csvs(tmp_path)
    r = runner.invoke(app, ["volumetric", str(p0), str(p1), "--names", "left,right", "--out", str(tmp_path / "rig.json")])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["diff", str(tmp_path / "rig.json"), str(tmp_path / "rig.json"), "--camera", "left"])
    assert r.exit_code == 0, r.output                          # a normal calibration: other commands work on it
    t = read_point_csv(p1)
    write_point_csv(tmp_path / "short.csv", t.X[:-1], t.uv[:-1], "mm", (1280, 1024))
    r = runner.invoke(app, ["volumetric", str(p0), str(tmp_path / "short.csv"), "--out", str(tmp_path / "x.json")])
    assert r.exit_code == 2 and "rows" in r.output and len(r.output.strip().splitlines()) == 1
    flat = t.X.copy()
    flat[:, 2] = 0.0
    write_point_csv(tmp_path / "f0.csv", flat, read_point_csv(p0).uv, "mm", (1280, 1024))
    write_point_csv(tmp_path / "f1.csv", flat, t.uv, "mm", (1280, 1024))
    r = runner.invoke(app, ["volumetric", str(tmp_path / "f0.csv"), str(tmp_path / "f1.csv"), "--out",
                            str(tmp_path / "x.json")])
    assert r.exit_code == 2 and "one plane" in r.output, r.output


def test_triangulation_reports_points_it_cannot_measure():
    ds, truth = simulate_scene(n_stations=6, n_cameras=2, pixel_sigma=0.0, seed=1)
    from rigcal.calib.stage1 import calibrate_stage1
    cal = calibrate_stage1(ds)
    X = np.array([[0.0, 0.0, 1000.0], [50.0, 20.0, 900.0], [0.0, 0.0, 1e9]])
    uv = np.stack([c.project(geo.transform_points(T, X)) for c, T in zip(cal.cameras, cal.T_cam_cam0)])
    uv[1, 1] = np.nan                                            # point 1: one camera only
    tri = triangulate(cal, uv)
    assert tri.status[0] == OK and np.allclose(tri.X[0], X[0], rtol=1e-7)
    assert tri.status[1] == TOO_FEW and np.isnan(tri.X[1]).all()
    assert tri.status[2] == PARALLEL and np.isnan(tri.X[2]).all()
    with pytest.raises(InputError):
        triangulate(cal, uv[:1])


# ----------------------------------------------------------------------------------------- design

@pytest.mark.slow
def test_designed_sets_beat_random_and_the_prediction_matches_the_simulation(tmp_path):
    """Seed 002's scale: two cameras, a 0.8 m workspace, n = 7..21."""
    cal = calibrate_volumetric([read_point_csv(p) for p in _rig_csvs(tmp_path)], ("radial3", "radial5"))
    study = design_study(cal, (-400, 400, -400, 400, -400, 400), range(7, 22, 2), "grid", pixel_sigma=0.5,
                         trials=80, seed=1)
    rows = {(r.n, r.strategy): r for r in study.rows}
    for n in range(7, 22, 2):
        des, rnd = rows[(n, "grid")], rows[(n, "random")]
        assert des.simulated < rnd.simulated
        assert abs(des.simulated / des.predicted - 1) <= 0.2
    assert 7 <= study.recommended_n <= 21


def test_a_design_does_not_depend_on_where_the_worlds_origin_is(tmp_path):
    # the world's origin moved onto camera 0 (as a volumetric calibration whose points are given in
    # camera 0's frame has it): m34 = 1 of the DLT model was then a division by zero, "sees none of the volume"
    import dataclasses
    cal = calibrate_volumetric([read_point_csv(p) for p in _rig_csvs(tmp_path, n=40)], ("radial3",))
    volume = np.array([-200, 200, -200, 200, -200, 200], float)
    T0 = np.asarray(cal.T_cam0_object[0], float)
    d = T0[:3, :3].T @ T0[:3, 3]                               # minus camera 0's centre in the world
    shift = np.eye(4)
    shift[:3, 3] = -d
    moved = dataclasses.replace(cal, T_cam0_object=[T0 @ shift] + list(cal.T_cam0_object[1:]))
    a = design_study(cal, volume, (7, 9), "grid", trials=20, n_test=60, seed=2)
    b = design_study(moved, volume + np.repeat(d, 2), (7, 9), "grid", trials=20, n_test=60, seed=2)
    for ra, rb in zip(a.rows, b.rows):
        assert (ra.n, ra.strategy) == (rb.n, rb.strategy)
        assert rb.predicted == pytest.approx(ra.predicted, rel=1e-6) and rb.simulated == pytest.approx(ra.simulated, rel=1e-6)
    assert np.allclose(b.designed_points[9], a.designed_points[9] + d)


def test_design_cli_refuses_bad_options(tmp_path):
    runner = CliRunner()
    for args, words in [(["--volume", "1,2,3"], "six"), (["--volume", "0,1,0,1,1,0"], "Z0 < Z1"),
                        (["--volume", "0,1,0,1,0,1", "--points", "3..9"], "6..10000"),
                        (["--volume", "0,1,0,1,0,1", "--strategy", "best"], "--strategy")]:
        r = runner.invoke(app, ["design", "--cameras", str(tmp_path / "none.json")] + args)
        assert r.exit_code == 2 and words in r.output, (args, r.output)


# ----------------------------------------------------------------------------------- undistortion

CAM = CameraModel(800, 600, 600, 600, 410, 290, terms=("radial3", "radial5"), distortion={"k1": -0.25, "k2": 0.08})


def _board(x, y, S, sq=0.08):
    """An 8 x 6 chessboard of squares ``sq`` (normalised units) sampled at ideal coordinates x, y of an
    S-times supersampled image, averaged down (antialiased)."""
    inside = (np.abs(x) < 4 * sq) & (np.abs(y) < 3 * sq)
    img = np.where(inside, ((np.floor(x / sq) + np.floor(y / sq)) % 2) * 200 + 30, 230)
    H, W = img.shape[0] // S, img.shape[1] // S
    return img.reshape(H, S, W, S).mean(axis=(1, 3)).astype(np.uint8)


@functools.lru_cache(maxsize=1)
def _distorted_board(S: int = 4):
    """The board as CAM sees it: each pixel's ideal coordinates by the exact inverse of CAM's distortion
    (once per pixel), interpolated linearly to the supersamples (a smooth map: far below 0.001 px)."""
    import cv2
    vv, uu = np.mgrid[0:CAM.height, 0:CAM.width].astype(float)
    ray = CAM.unproject(np.stack([uu.ravel(), vv.ravel()], 1))
    x = ray[:, 0].reshape(uu.shape)
    y = ray[:, 1].reshape(uu.shape)
    size = (CAM.width * S, CAM.height * S)
    xs = cv2.resize(x, size, interpolation=cv2.INTER_LINEAR)
    ys = cv2.resize(y, size, interpolation=cv2.INTER_LINEAR)
    return _board(xs, ys, S)


def _line_rms(img):
    import cv2
    ok, corners = cv2.findChessboardCornersSB(img, (7, 5))
    assert ok
    c = cv2.cornerSubPix(img, corners, (5, 5), (-1, -1),
                         (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)).reshape(5, 7, 2)
    devs = []
    for line in list(c) + list(c.transpose(1, 0, 2)):
        m = line.mean(0)
        devs.append((line - m) @ np.linalg.svd(line - m)[2][1])
    return float(np.sqrt(np.mean(np.concatenate(devs) ** 2)))


@pytest.mark.parametrize("alpha", [0.0, 0.5, 1.0])
def test_undistorted_grid_lines_are_straight(alpha):
    img = _distorted_board()
    assert _line_rms(img) > 0.3                                   # the distortion bends the lines
    und, K = undistort_image(img, CAM, alpha)
    assert _line_rms(und) <= 0.1


def test_undistort_cli_writes_every_image_and_keeps_existing_ones(tmp_path):
    import cv2

    from rigcal.io.exporters import export_model
    from rigcal.result import ModelSet
    export_model(ModelSet([CAM], ["cam0"], [np.eye(4)]), "opencv", tmp_path / "cam.yml")
    (tmp_path / "in").mkdir()
    cv2.imwrite(str(tmp_path / "in" / "a.png"), _distorted_board())
    runner = CliRunner()
    r = runner.invoke(app, ["undistort", str(tmp_path / "cam.yml"), str(tmp_path / "in"), "--out", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    out = cv2.imread(str(tmp_path / "o" / "a.png"), cv2.IMREAD_GRAYSCALE)
    assert out.shape == (600, 800) and _line_rms(out) <= 0.1
    r = runner.invoke(app, ["undistort", str(tmp_path / "cam.yml"), str(tmp_path / "in"), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "exists" in r.output
    r = runner.invoke(app, ["undistort", str(tmp_path / "cam.yml"), str(tmp_path / "in"), "--out", str(tmp_path / "o"),
                            "--alpha", "2"])
    assert r.exit_code == 2 and "--alpha" in r.output


def test_grid_fit_finds_the_distortion_centre_and_straightens_the_grid():
    ds, truth = simulate_scene(n_stations=3, terms=("radial3", "radial5"), pixel_sigma=0.05, seed=1)
    fit = fit_grid_distortion(ds, ("radial3", "radial5"))
    t = truth.cameras[0]
    assert fit.report.converged and fit.rms_px < 0.1
    assert abs(fit.camera.cx - t.cx) < 2.0 and abs(fit.camera.cy - t.cy) < 2.0
    # undistorted with the fit, each view's points are a homography of the grid (to the noise)
    for st in ds.stations:
        v = st.views[0]
        ideal = fit.camera.unproject(v.image_points)[:, :2]
        H = geo.homography_dlt(v.object_points[:, :2], ideal)
        g = np.column_stack([v.object_points[:, :2], np.ones(v.n_points)]) @ H.T
        resid = (g[:, :2] / g[:, 2:] - ideal) * fit.camera.fx
        assert np.sqrt(np.mean(resid ** 2)) < 0.15


@pytest.mark.parametrize("fov", [120.0, 180.0])
def test_a_fisheye_is_undistorted_to_a_pinhole_frame_of_its_central_field(fov):
    # its border reaches 60..90 degrees off axis, or lies outside the image circle: the frame holds
    # the rays up to MAX_PINHOLE_ANGLE_DEG, and every output pixel of alpha = 0 has its source pixel
    from rigcal.classical.undistortion import MAX_PINHOLE_ANGLE_DEG, new_camera_matrix, undistortion_maps
    from rigcal.simulate.wide import fisheye_camera
    cam = fisheye_camera((1280, 960), fov)
    for alpha in (0.0, 1.0):
        K = new_camera_matrix(cam, alpha)
        assert np.isfinite(K).all() and K[0, 0] > 0 and K[1, 1] > 0
        # the frame's half width is at most tan(limit) off axis
        assert (cam.width - 1) / (2 * K[0, 0]) <= np.tan(np.radians(MAX_PINHOLE_ANGLE_DEG)) * 1.001
    mu, mv = undistortion_maps(cam, new_camera_matrix(cam, 0.0))
    assert np.all((mu >= -0.5) & (mu <= cam.width - 0.5) & (mv >= -0.5) & (mv <= cam.height - 0.5))
