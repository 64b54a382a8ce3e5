"""Projection uncertainty (rigcal.analysis.uncertainty) and `rigcal uncertainty`.

The acceptance test re-draws the pixel noise of one simulated scene many times, re-calibrates, and
compares the spread of the projections of fixed points with the predicted std, in both frames.
"""


import numpy as np
import pytest

from rigcal import geometry as geo
from rigcal.analysis.uncertainty import (
    NoCovarianceError,
    camera_frame_points,
    camera_projection_std,
    nine_points,
    point_projection_covariance,
    projection_covariance,
    projection_covariance_boards,
    projection_std_map,
    std_from_covariance,
)
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.camera import CameraModel
from rigcal.dataset import Dataset, Station, View
from rigcal.result import ModelSet
from rigcal.simulate import simulate_scene

FAST = Stage1Options(terms=("radial3", "radial5"), reject=False)


def full_camera() -> CameraModel:
    cam = CameraModel(width=1280, height=960, fx=1400.0, fy=1405.0, cx=650.0, cy=470.0, skew=0.7,
                      terms=("radial3", "radial5", "radial7", "decentering2", "decentering4", "thinprism2",
                             "thinprism4"))
    cam.distortion = {"k1": -0.2, "k2": 0.1, "k3": -0.02, "p1": 1e-3, "p2": -8e-4, "p3": 0.1,
                      "s1": 1e-3, "s2": -1e-3, "s3": 5e-4, "s4": 8e-4}
    return cam


def random_spd(n, rng, scale):
    A = rng.normal(size=(n, n)) * scale
    return A @ A.T


@pytest.fixture(scope="module")
def small_cal():
    ds, truth = simulate_scene(n_stations=10, n_cameras=2, seed=11)
    return calibrate_stage1(ds, FAST), truth


# --------------------------------------------------------------------------------------------
# definitions and Jacobians
# --------------------------------------------------------------------------------------------

def test_covariance_uses_the_parameter_jacobian_of_project():
    """C = J Sigma J^T with J the finite-difference derivative of project w.r.t. params."""
    cam = full_camera()
    rng = np.random.default_rng(0)
    uv = np.array([[10.0, 20.0], [640.0, 480.0], [1200.0, 900.0], [300.0, 800.0]])
    p = camera_frame_points(cam, uv, 750.0)
    np.testing.assert_allclose(cam.project(p), uv, atol=1e-6)        # p is seen at uv
    np.testing.assert_allclose(p[:, 2], 750.0)                        # depth along z
    theta = cam.params
    J_fd = np.zeros((len(uv), 2, len(theta)))
    for k in range(len(theta)):
        h = 1e-6 * max(1.0, abs(theta[k]))
        up = cam.with_params(theta + h * np.eye(len(theta))[k]).project(p)
        dn = cam.with_params(theta - h * np.eye(len(theta))[k]).project(p)
        J_fd[:, :, k] = (up - dn) / (2 * h)
    _, _, J = cam.dx_project(p)
    np.testing.assert_allclose(J, J_fd, rtol=1e-6, atol=1e-6)
    Sigma = random_spd(len(theta), rng, 1e-3)
    C = projection_covariance(cam, Sigma, uv, 750.0)
    np.testing.assert_allclose(C, np.einsum("nip,pq,njq->nij", J_fd, Sigma, J_fd), rtol=1e-5)
    # the camera-frame definition only depends on the direction: the distance does not matter
    np.testing.assert_allclose(projection_covariance(cam, Sigma, uv, None), C, rtol=1e-12)
    np.testing.assert_allclose(projection_covariance(cam, Sigma, uv, 3.0), C, rtol=1e-12)


def test_std_scalars_are_rms_per_axis_and_the_largest_eigenvalue():
    rng = np.random.default_rng(1)
    C = np.stack([random_spd(2, rng, 1.0) for _ in range(20)])
    rms, worst = std_from_covariance(C)
    np.testing.assert_allclose(rms, np.sqrt(np.trace(C, axis1=1, axis2=2) / 2))
    np.testing.assert_allclose(worst, np.sqrt(np.linalg.eigvalsh(C)[:, -1]))
    cam = full_camera()
    Sigma = random_spd(len(cam.params), rng, 1e-3)
    rms2, worst2 = camera_projection_std(cam, Sigma, nine_points(cam), 500.0)
    r3, w3 = std_from_covariance(projection_covariance(cam, Sigma, nine_points(cam), 500.0))
    np.testing.assert_allclose(rms2, r3)
    np.testing.assert_allclose(worst2, w3)
    assert np.all(worst2 >= rms2)


def test_nine_points_are_at_10_50_90_percent():
    cam = CameraModel(width=1000, height=800, fx=900, fy=900, cx=500, cy=400)
    q = nine_points(cam)
    assert q.shape == (9, 2)
    np.testing.assert_allclose(q[4], [499.5, 399.5])                  # the image centre
    np.testing.assert_allclose(q[0], [99.5, 79.5])
    np.testing.assert_allclose(q[8], [899.5, 719.5])
    np.testing.assert_allclose(q[:3, 1], 79.5)                         # row by row, top first
    np.testing.assert_allclose(q[::3, 0], 99.5)


def test_fixed_parameters_contribute_nothing():
    cam = full_camera()
    P = len(cam.params)
    Sigma = np.zeros((P, P))
    i = cam.param_names.index("cx")
    Sigma[i, i] = 0.25                                                # only cx uncertain: 0.5 px in u
    C = projection_covariance(cam, Sigma, nine_points(cam), 100.0)
    np.testing.assert_allclose(C[:, 0, 0], 0.25)
    np.testing.assert_allclose(C[:, 1, 1], 0.0, atol=1e-30)


def test_boards_frame_at_infinity_is_the_limit_of_far_points(small_cal):
    cal, _ = small_cal
    q = nine_points(cal.cameras[1])
    far = projection_covariance_boards(cal, 1, q, 1e9)
    inf = projection_covariance_boards(cal, 1, q, None)
    np.testing.assert_allclose(far, inf, rtol=1e-5)
    near = projection_covariance_boards(cal, 1, q, 300.0)
    assert not np.allclose(near, inf, rtol=1e-2)                     # distance matters in this frame


def test_std_map_matches_the_pointwise_std(small_cal):
    cal, _ = small_cal
    ms = ModelSet.from_calibration(cal)
    u, v, std = projection_std_map(ms, 1, 500.0, grid=(5, 4))
    assert u.shape == (5,) and v.shape == (4,) and std.shape == (4, 5)
    assert u[0] == 0 and u[-1] == cal.cameras[1].width - 1 and v[-1] == cal.cameras[1].height - 1
    uu, vv = np.meshgrid(u, v)
    rms, worst = camera_projection_std(cal.cameras[1], cal.camera_covariance(1), np.stack([uu, vv], -1).reshape(-1, 2), 500.0)
    np.testing.assert_allclose(std.ravel(), rms)
    _, _, w = projection_std_map(ms, 1, 500.0, grid=(5, 4), kind="worst")
    np.testing.assert_allclose(w.ravel(), worst)
    _, _, b = projection_std_map(ms, 1, 500.0, grid=(5, 4), frame="boards")
    assert np.all(b < std)                                          # the camera frame is the pessimistic one


def test_no_covariance_is_a_clear_error(small_cal):
    cal, _ = small_cal
    ms = ModelSet(cameras=list(cal.cameras), camera_names=list(cal.camera_names), T_cam_cam0=list(cal.T_cam_cam0),
                  source="x.yaml", format="opencv")
    with pytest.raises(NoCovarianceError, match="no parameter covariance"):
        projection_std_map(ms, 0, 500.0)
    ms.covariances = [cal.camera_covariance(0), cal.camera_covariance(1)]
    projection_std_map(ms, 0, 500.0)
    with pytest.raises(NoCovarianceError, match="rigcal calibration"):
        projection_std_map(ms, 0, 500.0, frame="boards")
    with pytest.raises(ValueError, match="no camera"):
        projection_std_map(ms, 5, 500.0)
    with pytest.raises(ValueError, match="must be"):
        projection_covariance(cal.cameras[0], np.eye(3), nine_points(cal.cameras[0]), 1.0)


# --------------------------------------------------------------------------------------------
# acceptance b): predicted std == empirical spread over re-calibrations
# --------------------------------------------------------------------------------------------

def _move(T, p, direction):
    """``T p`` for points, ``R p`` for directions (points at infinity)."""
    return p @ T[:3, :3].T if direction else geo.transform_points(T, p)


def _recalibration_spread(n_cameras, camera, distances, N=200, sigma=0.3, seed=3):
    """Empirical and predicted RMS-per-axis std at the nine points of ``camera``, per distance and frame.

    One scene (fixed geometry: the truth's station poses and cameras), the pixel noise re-drawn ``N``
    times, each set calibrated.  Camera frame: the nine points, fixed in the TRUE camera's frame (from
    its unprojection at the distance), are projected with each re-calibrated camera.  Boards frame
    (mrcal's): the same points are fixed in each TRUE target frame, carried back with each
    re-calibration's station poses and rig extrinsics, averaged over the stations and projected.
    Empirical: RMS per axis of the pixel about the true one; predicted: median over the
    re-calibrations of the reported std.
    """
    ds, truth = simulate_scene(n_stations=12, n_cameras=n_cameras, pixel_sigma=sigma, seed=seed)
    cam = truth.cameras[camera]
    clean = [[truth.project(s, c, v.object_points) for c, v in enumerate(st.views)]
             for s, st in enumerate(ds.stations)]
    q9 = nine_points(cam)
    fixed = {}
    for D in distances:
        p = camera_frame_points(cam, q9, D)
        p0 = _move(geo.invert_transform(truth.T_cam_cam0[camera]), p, D is None)
        fixed[D] = (p, [_move(geo.invert_transform(T), p0, D is None) for T in truth.T_cam0_object])
    rng = np.random.default_rng(2024)
    q = {(D, f): [] for D in distances for f in ("camera", "boards")}
    pred = {(D, f): [] for D in distances for f in ("camera", "boards")}
    for _ in range(N):
        stations = [Station([View(v.object_points, clean[s][c] + rng.normal(0.0, sigma, clean[s][c].shape),
                                  v.image_size, v.point_ids) for c, v in enumerate(st.views)], st.T_world_tcp, st.name)
                    for s, st in enumerate(ds.stations)]
        cal = calibrate_stage1(Dataset(stations, ds.camera_names), FAST)
        est = cal.cameras[camera]
        for D in distances:
            p, p_obj = fixed[D]
            p0 = np.mean([_move(T, po, D is None) for T, po in zip(cal.T_cam0_object, p_obj)], axis=0)
            q[D, "camera"].append(est.project(p))
            q[D, "boards"].append(est.project(_move(cal.T_cam_cam0[camera], p0, D is None)))
            pred[D, "camera"].append(camera_projection_std(est, cal.camera_covariance(camera), q9, D)[0])
            pred[D, "boards"].append(std_from_covariance(projection_covariance_boards(cal, camera, q9, D))[0])
    out = {}
    for key in q:
        emp = np.sqrt(np.mean(np.sum((np.array(q[key]) - q9) ** 2, axis=-1), axis=0) / 2)
        out[key] = (emp, np.median(pred[key], axis=0))
        print(f"{'cam%d' % camera} D={key[0]} {key[1]:6s} empirical {np.round(emp, 4)}\n"
              f"{'':22s}predicted {np.round(out[key][1], 4)}\n{'':22s}ratio     {np.round(emp / out[key][1], 3)}")
    return out


@pytest.mark.slow
def test_predicted_std_matches_the_spread_of_recalibrations():
    """Acceptance: the predicted projection std at the nine points matches the empirical spread over
    N = 200 simulated re-calibrations (12 stations, 0.3 px) within 15 %, in both frames.  The RMS of
    a Gaussian sample of N has a relative standard error of about 1 / sqrt(2 N) = 5 %, so 15 % is three
    standard errors (the nine points are strongly correlated: this is close to one test, not nine)."""
    print()
    res = _recalibration_spread(1, 0, (500.0,))
    for emp, pred in res.values():
        np.testing.assert_allclose(emp, pred, rtol=0.15)
    assert np.all(res[500.0, "boards"][1] < res[500.0, "camera"][1])


@pytest.mark.slow
def test_predicted_std_of_a_rig_camera_matches_the_spread_of_recalibrations():
    """The same for the second camera of a stereo rig (its rig extrinsics enter the boards frame),
    near (500, about the calibration distance) and at infinity (rotations only)."""
    print()
    res = _recalibration_spread(2, 1, (500.0, None))
    for emp, pred in res.values():
        np.testing.assert_allclose(emp, pred, rtol=0.15)
    # the boards-frame uncertainty is smallest near the distance the targets were seen at
    assert np.all(res[500.0, "boards"][1] < res[None, "boards"][1])
    np.testing.assert_allclose(res[500.0, "camera"][1], res[None, "camera"][1])   # no distance dependence


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def result_json(small_cal, tmp_path_factory):
    cal, _ = small_cal
    path = tmp_path_factory.mktemp("unc") / "cal.json"
    cal.save_json(path)
    return path


def test_cli_prints_the_grid_and_the_summary(cli, result_json, small_cal):
    cal, _ = small_cal
    r = cli("uncertainty", result_json, "--distance", "500", "--camera", "right", "--grid", "4x3")
    assert r.exit_code == 0, r.output
    assert "camera right" in r.output and "median" in r.output and "1279" in r.output
    _, _, std = projection_std_map(ModelSet.from_calibration(cal), 1, 500.0, grid=(4, 3))
    assert f"max {std.max():.4g} px" in r.output
    r = cli("uncertainty", result_json, "--distance", "inf", "--frame", "boards", "--worst")
    assert r.exit_code == 0, r.output
    assert "worst-direction" in r.output and "boards frame" in r.output and "infinity" in r.output


def test_cli_errors(cli, result_json, small_cal, monkeypatch, tmp_path):
    r = cli("uncertainty", result_json, "--distance", "500", "--camera", "middle")
    assert r.exit_code == 2 and "no camera 'middle'" in r.output and "left, right" in r.output
    r = cli("uncertainty", tmp_path / "missing.json", "--distance", "500")
    assert r.exit_code == 2 and "no such file" in r.output
    r = cli("uncertainty", result_json, "--distance", "-1")
    assert r.exit_code == 2 and "positive" in r.output
    r = cli("uncertainty", result_json, "--distance", "500", "--frame", "world")
    assert r.exit_code == 2 and "--frame" in r.output
    bad = tmp_path / "bad.json"
    bad.write_text("{\"format\": \"something else\"}")
    r = cli("uncertainty", bad, "--distance", "500")
    assert r.exit_code == 2 and "bad.json" in r.output

    cal, _ = small_cal
    bare = ModelSet(cameras=list(cal.cameras), camera_names=list(cal.camera_names), T_cam_cam0=list(cal.T_cam_cam0),
                    source="imported.yaml", format="opencv")
    import rigcal.cli.analysis as analysis
    monkeypatch.setattr(analysis, "load_model_set", lambda path: bare)
    r = cli("uncertainty", result_json, "--distance", "500")
    assert r.exit_code == 2 and "no parameter covariance" in r.output
    bare.covariances = [cal.camera_covariance(0), cal.camera_covariance(1)]
    r = cli("uncertainty", result_json, "--distance", "500", "--frame", "boards")
    assert r.exit_code == 2 and "rigcal calibration" in r.output
    assert cli("uncertainty", result_json, "--distance", "500").exit_code == 0


def test_projection_std_refuses_pixels_of_the_wrong_shape(tmp_path):
    import rigcal

    cal = rigcal.calibrate(rigcal.simulate_scene(n_stations=6, seed=4)[0])
    assert rigcal.projection_std(cal, uv=np.array([[600.0, 400.0], [10.0, 20.0]]), distance=800.0).shape == (2,)
    with pytest.raises(rigcal.RigcalError, match=r"projection_std: uv must have shape \(n, 2\), got \(4, 3\)"):
        rigcal.projection_std(cal, uv=np.ones((4, 3)))
    with pytest.raises(ValueError, match=r"point_projection_covariance: p_cam must have shape \(n, 3\), got \(4, 2\)"):
        point_projection_covariance(cal.cameras[0], cal.camera_covariance(0), np.ones((4, 2)))
