"""Stage 1 on simulated data with known truth: efficiency (Cramér–Rao bound), honest standard deviations,
outlier rejection, every distortion term, rigs with missing stations, and clear refusals."""

import numpy as np
import pytest

from rigcal import geometry as geo
from rigcal.analysis.crb import cramer_rao_covariance
from rigcal.calib.bundle import IntrinsicsOptions
from rigcal.calib.init import InitialisationError
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.errors import InputError
from rigcal.camera import DISTORTION_TERMS
from rigcal.dataset import View
from rigcal.result import Calibration
from rigcal.simulate import simulate_scene

SIGMA = 0.3
CHECKED = ("fx", "fy", "cx", "cy", "k1")


def normalised_errors(n_cameras, seeds, outlier_fraction=0.0):
    """Per seed: estimate errors divided by (a) the CRB at the truth and (b) the reported std.

    Also returns the outlier bookkeeping (fraction of injected outliers dropped, of good points dropped).
    """
    z_crb, z_std, found, wrong = [], [], [], []
    for seed in seeds:
        ds, truth = simulate_scene(n_stations=20, n_cameras=n_cameras, pixel_sigma=SIGMA, seed=seed,
                                   outlier_fraction=outlier_fraction)
        cal = calibrate_stage1(ds, Stage1Options(reject=outlier_fraction > 0))
        names, crb = cramer_rao_covariance(ds, truth.cameras, truth.T_cam_cam0, truth.T_cam0_object, SIGMA)
        crb_std = dict(zip(names, crb.global_std))
        zc, zs = [], []
        for c in range(n_cameras):
            cam, true, std = cal.cameras[c], truth.cameras[c], cal.camera_std(c)
            for k in CHECKED:
                e = cam.params[cam.param_names.index(k)] - true.params[true.param_names.index(k)]
                zc.append(e / crb_std[f"{cam.name}.{k}"])
                zs.append(e / std[k])
        for c in range(1, n_cameras):
            Te, Tt = cal.T_cam_cam0[c], truth.T_cam_cam0[c]
            e = np.r_[geo.rotvec_from_matrix(Te[:3, :3] @ Tt[:3, :3].T), Te[:3, 3] - Tt[:3, 3]]
            zc += list(e / np.array([crb_std[f"{cal.camera_names[c]}.rig.{k}"] for k in
                                     ("rx", "ry", "rz", "tx", "ty", "tz")]))
            zs += list(e / cal.rig_std(c))
        z_crb.append(zc)
        z_std.append(zs)
        if outlier_fraction > 0:
            # simulate keeps target ids; the in-memory dataset keeps them too, so compare directly
            injected = {tuple(o) for o in truth.outliers}
            dropped = {(d.station, d.camera, d.point_id) for d in cal.dropped}
            found.append(len(injected & dropped) / len(injected))
            wrong.append(len(dropped - injected) / (len(cal.inlier) - len(injected)))
    return np.array(z_crb), np.array(z_std), np.array(found), np.array(wrong)


@pytest.fixture(scope="module")
def mono():
    return normalised_errors(1, range(300))


@pytest.fixture(scope="module")
def stereo():
    return normalised_errors(2, range(200))


@pytest.mark.slow
def test_single_camera_reaches_the_cramer_rao_bound(mono):
    z_crb, _, _, _ = mono
    ratio = np.sqrt(np.mean(z_crb ** 2, axis=0))          # RMS error / CRB std, per parameter
    assert np.all(ratio <= 1.1), dict(zip(CHECKED, ratio.round(3)))


@pytest.mark.slow
def test_stereo_rig_reaches_the_cramer_rao_bound(stereo):
    z_crb, _, _, _ = stereo
    ratio = np.sqrt(np.mean(z_crb ** 2, axis=0))
    assert np.all(ratio <= 1.1), ratio.round(3)


@pytest.mark.slow
@pytest.mark.parametrize("which", ["mono", "stereo"])
def test_reported_standard_deviations_match_the_spread(which, request):
    _, z_std, _, _ = request.getfixturevalue(which)
    spread = np.std(z_std, axis=0)                         # 1 when the reported std is right
    assert np.all(np.abs(spread - 1) <= 0.15), spread.round(3)


@pytest.fixture(scope="module")
def stereo_outliers():
    return normalised_errors(2, range(100), outlier_fraction=0.03)


@pytest.mark.slow
def test_outlier_rejection_finds_gross_errors_and_keeps_good_points(stereo_outliers):
    z_crb, _, found, wrong = stereo_outliers
    assert found.mean() >= 0.95 and found.min() >= 0.9
    assert wrong.mean() < 0.005
    ratio = np.sqrt(np.mean(z_crb ** 2, axis=0))           # against the clean CRB
    assert np.all(ratio <= 1.2), ratio.round(3)


def test_without_rejection_outliers_stay_and_spoil_the_fit():
    ds, truth = simulate_scene(n_stations=15, pixel_sigma=SIGMA, outlier_fraction=0.03, seed=5)
    kept = calibrate_stage1(ds, Stage1Options(reject=False))
    cleaned = calibrate_stage1(ds, Stage1Options(reject=True))
    assert kept.dropped == [] and kept.inlier.all()
    assert kept.rms > 5 * cleaned.rms


TERM_CASES = [("radial3",), ("radial3", "radial5"), ("radial3", "radial5", "radial7"),
              ("radial3", "decentering2"), ("radial3", "decentering2", "decentering4"),
              ("radial3", "thinprism2"), ("radial3", "thinprism2", "thinprism4")]


@pytest.mark.parametrize("planar", [True, False], ids=["planar", "3d"])
@pytest.mark.parametrize("terms", TERM_CASES, ids=["+".join(t) for t in TERM_CASES])
def test_every_distortion_term_recovers_its_truth(terms, planar):
    ds, truth = simulate_scene(n_stations=25, terms=terms, planar=planar, pixel_sigma=SIGMA, seed=3)
    cal = calibrate_stage1(ds, Stage1Options(terms=terms, reject=False))
    assert cal.solver.converged
    cam, true, std = cal.cameras[0], truth.cameras[0], cal.camera_std(0)
    for i, name in enumerate(cam.param_names):
        if name == "skew":
            continue
        z = (cam.params[i] - true.params[true.param_names.index(name)]) / std[name]
        assert abs(z) <= 3, f"{name}: {z:.2f} sigma"


def test_skew_is_estimated_when_asked():
    ds, truth = simulate_scene(n_stations=25, pixel_sigma=SIGMA, skew=2.5, seed=4)
    cal = calibrate_stage1(ds, Stage1Options(intrinsics=IntrinsicsOptions(estimate_skew=True), reject=False))
    std = cal.camera_std(0)
    assert abs(cal.cameras[0].skew - 2.5) <= 3 * std["skew"]
    fixed = calibrate_stage1(ds, Stage1Options(reject=False))
    assert fixed.cameras[0].skew == 0.0 and fixed.camera_std(0)["skew"] == 0.0


def test_fixed_aspect_ratio_and_principal_point_are_held_as_opencv_means_them():
    # OpenCV's CALIB_FIX_PRINCIPAL_POINT and CALIB_FIX_ASPECT_RATIO: the image centre, fx / fy = 1; never
    # the closed-form start
    ds, truth = simulate_scene(n_stations=15, pixel_sigma=SIGMA, seed=6)
    cal = calibrate_stage1(ds, Stage1Options(intrinsics=IntrinsicsOptions(fix_principal_point=True,
                                                                          fix_aspect_ratio=True), reject=False))
    cam = cal.cameras[0]
    assert (cam.cx, cam.cy) == ((cam.width - 1) / 2, (cam.height - 1) / 2)
    assert cam.fx == cam.fy
    assert cal.camera_std(0)["cx"] == 0.0 and cal.settings["principal_point"] == {"left": [cam.cx, cam.cy]}
    given = calibrate_stage1(ds, Stage1Options(intrinsics=IntrinsicsOptions(
        fix_principal_point=True, principal_point={"left": (641.0, 478.5)}, fix_aspect_ratio=True,
        aspect_ratio=1.002), reject=False))
    g = given.cameras[0]
    assert (g.cx, g.cy) == (641.0, 478.5) and g.fx / g.fy == pytest.approx(1.002, rel=1e-14)
    with pytest.raises(InputError, match="fix_principal_point is off"):
        IntrinsicsOptions(principal_point=(1.0, 2.0))


def test_three_camera_rig_with_missing_views():
    ds, truth = simulate_scene(n_stations=18, n_cameras=3, pixel_sigma=SIGMA, seed=8)
    # camera 2 misses a third of the stations, camera 1 misses two, cam0 misses one
    for s in range(0, 18, 3):
        ds.stations[s].views[2] = View(np.zeros((0, 3)), np.zeros((0, 2)), ds.stations[s].views[2].image_size)
    for s in (4, 10):
        ds.stations[s].views[1] = View(np.zeros((0, 3)), np.zeros((0, 2)), ds.stations[s].views[1].image_size)
    ds.stations[7].views[0] = View(np.zeros((0, 3)), np.zeros((0, 2)), ds.stations[7].views[0].image_size)
    cal = calibrate_stage1(ds, Stage1Options(reject=False))
    assert cal.solver.converged
    assert all(T is not None for T in cal.T_cam0_object)          # station 7 is located through cam 1, 2
    for c in (1, 2):
        ang, dist = geo.pose_error(cal.T_cam_cam0[c], truth.T_cam_cam0[c])
        std = cal.rig_std(c)
        assert ang <= 4 * np.linalg.norm(std[:3]) and dist <= 4 * np.linalg.norm(std[3:])


def test_one_bad_station_does_not_spoil_the_rig_initialisation():
    from rigcal.calib.init import initialise
    ds, truth = simulate_scene(n_stations=12, n_cameras=2, pixel_sigma=SIGMA, seed=9)
    clean = initialise(ds, ("radial3", "radial5"))
    v = ds.stations[3].views[1]
    # a station whose right-camera points are badly wrong (e.g. mislabelled): shifted by 40 px
    ds.stations[3].views[1] = View(v.object_points, v.image_points + 40.0, v.image_size, v.point_ids)
    spoiled = initialise(ds, ("radial3", "radial5"))
    T_bad = spoiled.T_cam_object[1][3] @ geo.invert_transform(spoiled.T_cam_object[0][3])
    ang_bad, _ = geo.pose_error(T_bad, clean.T_cam_cam0[1])
    ang, dist = geo.pose_error(spoiled.T_cam_cam0[1], clean.T_cam_cam0[1])
    assert np.rad2deg(ang_bad) > 1.0                       # the bad station alone is far off
    assert np.rad2deg(ang) < 0.1 * np.rad2deg(ang_bad) and dist < 1.0   # the average hardly moves


def test_camera_sharing_no_station_with_the_rig_is_refused():
    ds, _ = simulate_scene(n_stations=8, n_cameras=2, pixel_sigma=SIGMA, seed=2)
    for s, st in enumerate(ds.stations):
        c = 1 if s < 4 else 0   # the two cameras never see the target at the same station
        st.views[c] = View(np.zeros((0, 3)), np.zeros((0, 2)), st.views[c].image_size)
    with pytest.raises(InitialisationError, match="share no station"):
        calibrate_stage1(ds)


def test_too_few_views_is_refused():
    ds, _ = simulate_scene(n_stations=2, pixel_sigma=SIGMA, seed=2)
    with pytest.raises(InitialisationError, match="at least 3"):
        calibrate_stage1(ds)


def test_noise_free_data_give_the_truth():
    ds, truth = simulate_scene(n_stations=10, n_cameras=2, pixel_sigma=0.0, seed=12)
    cal = calibrate_stage1(ds, Stage1Options(reject=False))
    for c in range(2):
        np.testing.assert_allclose(cal.cameras[c].params, truth.cameras[c].params, rtol=1e-7, atol=1e-9)
    assert cal.rms < 1e-6


def test_result_json_round_trip_is_loss_free(tmp_path):
    ds, _ = simulate_scene(n_stations=10, n_cameras=2, pixel_sigma=SIGMA, outlier_fraction=0.02, seed=13)
    cal = calibrate_stage1(ds)
    path = cal.save_json(tmp_path / "r.json")
    back = Calibration.load_json(path)
    assert back.to_dict() == cal.to_dict()
    for a, b in zip(back.cameras, cal.cameras):
        np.testing.assert_array_equal(a.params, b.params)
    with pytest.raises(FileExistsError):
        cal.save_json(path)


def test_every_term_is_known_to_the_tests():
    covered = {t for case in TERM_CASES for t in case}
    assert covered == set(DISTORTION_TERMS)


def test_the_solver_reports_its_progress_step_by_step():
    """The progress line (issue 12): each accepted step says its phase, iteration, cost and step."""
    from rigcal import simulate_scene as _simulate
    data, _ = _simulate(n_stations=8, seed=3, outlier_fraction=0.02)
    lines: list[str] = []
    calibrate_stage1(data, progress=lines.append)
    assert lines and all(": iteration " in ln and ", cost " in ln and ", step " in ln for ln in lines)
    phases = {ln.split(":")[0] for ln in lines}
    assert "least squares" in phases and "robust pre-solve" in phases
    assert any(p.startswith("rejection round") for p in phases)
