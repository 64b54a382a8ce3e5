"""Tests of rigcal.simulate: synthetic scenes and their ground truth."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rigcal.camera import CameraModel
from rigcal.geometry import invert_transform, rotvec_from_matrix, transform_points
from rigcal.simulate import SceneTruth, simulate_scene, write_scene

ALL_TERMS = ("radial3", "radial5", "radial7", "decentering2", "decentering4", "thinprism2", "thinprism4")


def noise_free_residuals(ds, truth):
    """Observed minus noise-free projected pixels, flattened, with (station, camera, id) labels."""
    res, labels = [], []
    for s, st in enumerate(ds.stations):
        for c, v in enumerate(st.views):
            uv = truth.project(s, c, v.object_points)
            res.append(v.image_points - uv)
            labels += [(s, c, int(p)) for p in v.point_ids]
    return np.concatenate(res).reshape(-1, 2), labels


def test_deterministic_for_a_seed():
    a_ds, a_tr = simulate_scene(n_stations=6, n_cameras=2, robot=True, tcp_sigma_mm=0.2,
                                tcp_sigma_deg=0.05, outlier_fraction=0.02, seed=7)
    b_ds, b_tr = simulate_scene(n_stations=6, n_cameras=2, robot=True, tcp_sigma_mm=0.2,
                                tcp_sigma_deg=0.05, outlier_fraction=0.02, seed=7)
    c_ds, c_tr = simulate_scene(n_stations=6, n_cameras=2, robot=True, tcp_sigma_mm=0.2,
                                tcp_sigma_deg=0.05, outlier_fraction=0.02, seed=8)
    assert a_tr == b_tr
    assert a_tr != c_tr
    for sa, sb in zip(a_ds.stations, b_ds.stations):
        assert sa.name == sb.name
        np.testing.assert_array_equal(sa.T_world_tcp, sb.T_world_tcp)
        for va, vb in zip(sa.views, sb.views):
            np.testing.assert_array_equal(va.image_points, vb.image_points)
            np.testing.assert_array_equal(va.object_points, vb.object_points)
            np.testing.assert_array_equal(va.point_ids, vb.point_ids)
    assert not np.array_equal(a_ds.stations[0].views[0].image_points, c_ds.stations[0].views[0].image_points)


def test_names_and_structure():
    for n, names in [(1, ["left"]), (2, ["left", "right"]), (3, ["0", "1", "2"])]:
        ds, tr = simulate_scene(n_stations=3, n_cameras=n, seed=1)
        assert ds.camera_names == names
        assert [c.name for c in tr.cameras] == names
        assert [s.name for s in ds.stations] == ["shot0", "shot1", "shot2"]
        assert all(s.T_world_tcp is None for s in ds.stations)
        assert tr.T_tcp_cam0 is None and tr.T_world_object is None
        assert tr.T_world_tcp_true is None and tr.T_world_tcp_measured is None
        assert len(tr.T_cam_cam0) == n and len(tr.T_cam0_object) == 3
        np.testing.assert_array_equal(tr.T_cam_cam0[0], np.eye(4))
    # camera 1 of a stereo rig: 120 mm to the right of cam0 (x), looking at the same region
    _, tr = simulate_scene(n_stations=2, n_cameras=2, seed=3)
    C1 = invert_transform(tr.T_cam_cam0[1])[:3, 3]
    np.testing.assert_allclose(C1, [120.0, 0.0, 0.0], atol=1e-9)


def test_default_camera_is_plausible():
    ds, tr = simulate_scene(n_stations=2, n_cameras=2, terms=ALL_TERMS, seed=4)
    for cam in tr.cameras:
        assert cam.image_size == (1280, 960)
        assert 1.05 * 1280 <= cam.fx <= 1.15 * 1280
        assert 1.0 < cam.fy / cam.fx < 1.02
        assert abs(cam.cx - 639.5) <= 0.02 * 1280 and abs(cam.cy - 479.5) <= 0.02 * 960
        assert cam.cx != 639.5 and cam.cy != 479.5
        d = cam.distortion
        assert set(d) == {"k1", "k2", "k3", "p1", "p2", "p3", "s1", "s2", "s3", "s4"}
        assert -0.25 < d["k1"] < -0.15 and 0.05 < d["k2"] < 0.15 and -0.03 < d["k3"] < -0.01
        for p in ("p1", "p2", "s1", "s2", "s3", "s4"):
            assert 4e-4 < abs(d[p]) < 2e-3
        assert 0.04 < abs(d["p3"]) < 0.2
    assert tr.cameras[0].params.tolist() != tr.cameras[1].params.tolist()
    _, tr = simulate_scene(n_stations=2, terms=("radial3",), skew=0.5, seed=4)
    assert set(tr.cameras[0].distortion) == {"k1"} and tr.cameras[0].skew == 0.5


@pytest.mark.parametrize("planar", [True, False])
def test_noise_free_projection_reproduces_the_points(planar):
    ds, tr = simulate_scene(n_stations=8, n_cameras=3, planar=planar, terms=ALL_TERMS, skew=0.3,
                            pixel_sigma=0.0, seed=2)
    res, _ = noise_free_residuals(ds, tr)
    assert len(res) > 1000
    assert np.abs(res).max() < 1e-9
    # the robot does not change the images of the same seed
    ds_r, _ = simulate_scene(n_stations=8, n_cameras=3, planar=planar, terms=ALL_TERMS, skew=0.3,
                             pixel_sigma=0.0, robot=True, seed=2)
    for a, b in zip(ds.stations, ds_r.stations):
        for va, vb in zip(a.views, b.views):
            np.testing.assert_array_equal(va.image_points, vb.image_points)


def test_pixel_noise_statistics():
    ds, tr = simulate_scene(n_stations=30, n_cameras=2, pixel_sigma=0.5, seed=5)
    res, _ = noise_free_residuals(ds, tr)
    assert res.size > 5000
    assert tr.pixel_sigma == 0.5
    assert abs(res.std() / 0.5 - 1.0) < 0.1
    assert np.abs(res.mean(axis=0)).max() < 0.05


def test_points_are_inside_the_image_in_front_and_monotonic():
    # a wide-angle camera with strong barrel distortion: the polynomial folds over inside the image
    wide = CameraModel(width=800, height=600, fx=400.0, fy=401.0, cx=401.0, cy=298.0,
                       terms=("radial3",), distortion={"k1": -0.45})
    ds, tr = simulate_scene(n_stations=15, n_cameras=2, cameras=[wide, wide], pixel_sigma=0.3, seed=6)
    k1 = -0.45
    r_fold = 1.0 / np.sqrt(3 * -k1)
    for s, st in enumerate(ds.stations):
        for c, v in enumerate(st.views):
            assert v.n_points == 0 or v.n_points >= 6
            assert v.image_size == (800, 600)
            if v.n_points == 0:
                continue
            w, h = v.image_size
            assert np.all(v.image_points >= -0.5) and np.all(v.image_points[:, 0] <= w - 0.5)
            assert np.all(v.image_points[:, 1] <= h - 0.5)
            p = transform_points(tr.T_cam_object(s, c), v.object_points)
            assert np.all(p[:, 2] > 0)
            r = np.linalg.norm(p[:, :2] / p[:, 2:], axis=1)
            assert np.all(1 + 3 * k1 * r ** 2 > 0) and r.max() < r_fold
    # the fold really is inside this image, so points were dropped for it
    corner = np.hypot(400 / 400.0, 300 / 401.0)
    assert r_fold < corner


def test_rig_cameras_share_stations():
    ds, tr = simulate_scene(n_stations=20, n_cameras=3, seed=9)
    counts = np.array([[v.n_points for v in s.views] for s in ds.stations])
    n_pts = 70
    assert np.mean(np.all(counts > 0, axis=1)) >= 0.9
    assert np.all(counts.mean(axis=0) > 0.5 * n_pts)
    assert np.all(counts <= n_pts)


def test_outliers_count_and_magnitude():
    ds, tr = simulate_scene(n_stations=10, n_cameras=2, pixel_sigma=0.0, outlier_fraction=0.1, seed=11)
    res, labels = noise_free_residuals(ds, tr)
    n_obs = len(res)
    assert len(tr.outliers) == round(0.1 * n_obs)
    assert tr.outliers == sorted(set(tr.outliers))
    d = np.linalg.norm(res, axis=1)
    is_out = np.array([lab in set(tr.outliers) for lab in labels])
    assert is_out.sum() == len(tr.outliers)
    assert np.all(d[~is_out] < 1e-9)
    assert np.all((d[is_out] >= 10.0 - 1e-9) & (d[is_out] <= 50.0 + 1e-9))
    assert d[is_out].max() > 40 and d[is_out].min() < 20  # spread over the range
    ang = np.arctan2(res[is_out, 1], res[is_out, 0])
    assert np.histogram(ang, bins=4, range=(-np.pi, np.pi))[0].min() > 0.1 * is_out.sum()
    for st in ds.stations:
        for v in st.views:
            w, h = v.image_size
            assert np.all(v.image_points >= -0.5)
            assert np.all(v.image_points <= np.array([w, h]) - 0.5)
    _, tr0 = simulate_scene(n_stations=3, seed=11)
    assert tr0.outliers == []


def test_truth_json_round_trip(tmp_path):
    _, tr = simulate_scene(n_stations=5, n_cameras=2, terms=ALL_TERMS, planar=False, robot=True,
                           tcp_sigma_mm=0.3, tcp_sigma_deg=0.1, outlier_fraction=0.05, seed=12)
    path = tr.save_json(tmp_path / "truth.json")
    back = SceneTruth.load_json(path)
    assert back == tr
    assert json.loads(path.read_text()) == tr.to_dict()
    for a, b in zip(back.T_world_tcp_measured + back.T_cam0_object, tr.T_world_tcp_measured + tr.T_cam0_object):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(back.T_tcp_cam0, tr.T_tcp_cam0)
    assert [c.params.tolist() for c in back.cameras] == [c.params.tolist() for c in tr.cameras]
    assert [c.name for c in back.cameras] == ["left", "right"]
    assert back.outliers == tr.outliers and isinstance(back.outliers[0], tuple)
    # without a robot the optional parts stay None
    _, tr2 = simulate_scene(n_stations=2, seed=12)
    back2 = SceneTruth.from_dict(json.loads(json.dumps(tr2.to_dict())))
    assert back2 == tr2 and back2.T_tcp_cam0 is None and back2.T_world_tcp_true is None
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="bad.json"):
        SceneTruth.load_json(bad)


def test_robot_chain_identity():
    ds, tr = simulate_scene(n_stations=10, n_cameras=2, robot=True, tcp_sigma_mm=0.5, tcp_sigma_deg=0.1,
                            seed=13)
    for s in range(10):
        T = tr.T_world_tcp_true[s] @ tr.T_tcp_cam0 @ tr.T_cam0_object[s]
        np.testing.assert_allclose(T, tr.T_world_object, atol=1e-9)
        np.testing.assert_array_equal(ds.stations[s].T_world_tcp, tr.T_world_tcp_measured[s])
    assert ds.has_tcp()
    # hand-eye offset: about 100 mm from the flange
    assert 50 < np.linalg.norm(tr.T_tcp_cam0[:3, 3]) < 200
    # noise-free readings are the true poses
    _, tr0 = simulate_scene(n_stations=3, robot=True, seed=13)
    for a, b in zip(tr0.T_world_tcp_true, tr0.T_world_tcp_measured):
        np.testing.assert_array_equal(a, b)


def test_robot_reading_noise_statistics():
    sig_mm, sig_deg = 0.5, 0.2
    _, tr = simulate_scene(n_stations=400, grid=(4, 3), pitch=40.0, robot=True, tcp_sigma_mm=sig_mm,
                           tcp_sigma_deg=sig_deg, seed=14)
    # T_measured = T_true @ Delta: Delta = inv(T_true) @ T_measured is expressed in the TCP frame
    D = np.array([invert_transform(t) @ m for t, m in zip(tr.T_world_tcp_true, tr.T_world_tcp_measured)])
    dt = D[:, :3, 3]
    dr = np.rad2deg(rotvec_from_matrix(D[:, :3, :3]))
    assert abs(dt.std() / sig_mm - 1) < 0.1 and abs(dr.std() / sig_deg - 1) < 0.1
    assert np.abs(dt.mean(axis=0)).max() < 0.2 * sig_mm and np.abs(dr.mean(axis=0)).max() < 0.2 * sig_deg
    # independent components
    assert np.abs(np.corrcoef(np.hstack([dt, dr]).T) - np.eye(6)).max() < 0.2


def test_three_d_target_is_not_planar():
    ds, tr = simulate_scene(n_stations=4, planar=False, seed=15)
    assert not ds.is_planar()
    z = np.concatenate([v.object_points[:, 2] for s in ds.stations for v in s.views])
    assert z.min() >= 0 and np.ptp(z) > 0.1 * 180.0 and z.max() <= 0.3 * 180.0
    ds_p, _ = simulate_scene(n_stations=4, planar=True, seed=15)
    assert ds_p.is_planar()
    # the grid layout: id = row * columns + col at (col, row) * pitch
    v = ds_p.stations[0].views[0]
    np.testing.assert_array_equal(v.object_points[:, 0], (v.point_ids % 10) * 20.0)
    np.testing.assert_array_equal(v.object_points[:, 1], (v.point_ids // 10) * 20.0)


def test_camera_override():
    cam = CameraModel(width=640, height=480, fx=700.0, fy=702.0, cx=321.0, cy=238.0,
                      terms=("radial3", "decentering2"), distortion={"k1": -0.1, "p1": 1e-3, "p2": -1e-3},
                      name="mine")
    ds, tr = simulate_scene(n_stations=4, cameras=[cam], pixel_sigma=0.0, seed=16)
    assert tr.cameras[0].name == "left" and cam.name == "mine"
    assert tr.cameras[0].params.tolist() == cam.params.tolist()
    assert ds.image_size(0) == (640, 480)
    assert all(s.views[0].n_points > 0 for s in ds.stations)
    with pytest.raises(ValueError):
        simulate_scene(n_stations=2, n_cameras=3, cameras=[cam, cam])


def test_write_scene(tmp_path):
    ds, tr = simulate_scene(n_stations=3, n_cameras=2, robot=True, seed=17)
    paths = write_scene(tmp_path / "scene", ds, tr)
    assert paths[-1] == tmp_path / "scene" / "truth.json"
    assert [p.name for p in paths[:-1]] == ["shot0.pts", "shot1.pts", "shot2.pts"]
    assert all(p.exists() for p in paths)
    assert SceneTruth.load_json(paths[-1]) == tr
    with pytest.raises(FileExistsError):
        write_scene(tmp_path / "scene", ds, tr)
    assert write_scene(tmp_path / "scene", ds, tr, overwrite=True)[-1] == paths[-1]


# --------------------------------------------------------------------------------------------
# eye-to-hand scenes
# --------------------------------------------------------------------------------------------

def test_eye_to_hand_chain_identity():
    kw = dict(n_stations=12, n_cameras=2, robot=True, tcp_sigma_mm=0.5, tcp_sigma_deg=0.1,
              outlier_fraction=0.02, seed=31)
    ds, tr = simulate_scene(eye_to_hand=True, **kw)
    assert tr.T_tcp_cam0 is None and tr.T_world_object is None
    assert tr.T_world_cam0.shape == (4, 4) and tr.T_tcp_object.shape == (4, 4)
    for s in range(12):
        # T_world_tcp @ T_tcp_object == T_world_cam0 @ T_cam0_object: the target seen from the world
        np.testing.assert_allclose(tr.T_world_tcp_true[s] @ tr.T_tcp_object,
                                   tr.T_world_cam0 @ tr.T_cam0_object[s], rtol=0, atol=1e-9)
        np.testing.assert_array_equal(ds.stations[s].T_world_tcp, tr.T_world_tcp_measured[s])
        R = tr.T_world_tcp_true[s][:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) > 0
    assert ds.has_tcp()
    # plausible constants: the target centre about 100 mm from the flange, its face out along the
    # tool axis; the camera above the workspace looking down; the flange within a robot's reach
    # and pointing up at the camera
    centre = np.array([90.0, 60.0, 0.0])                               # (10, 7) grid, 20 mm pitch
    c_tcp = transform_points(tr.T_tcp_object, centre[None])[0]
    assert 80 <= c_tcp[2] <= 120 and np.abs(c_tcp[:2]).max() <= 40
    assert tr.T_tcp_object[2, 2] < -0.8                                # object z ~ TCP -z
    assert tr.T_world_cam0[2, 2] < -0.9 and 900 <= tr.T_world_cam0[2, 3] <= 1300
    t = np.array([T[:3, 3] for T in tr.T_world_tcp_true])
    assert np.linalg.norm(t, axis=1).max() < 1500 and t[:, 2].min() > 0
    assert min(T[2, 2] for T in tr.T_world_tcp_true) > 0               # tool z up, towards the camera
    # the camera part of the scene is that of the eye-in-hand scene with the same arguments
    ds_ih, tr_ih = simulate_scene(**kw)
    assert tr_ih.T_world_cam0 is None and tr_ih.T_tcp_object is None and tr_ih.T_tcp_cam0 is not None
    for a, b in zip(tr.T_cam0_object, tr_ih.T_cam0_object):
        np.testing.assert_array_equal(a, b)
    for sa, sb in zip(ds.stations, ds_ih.stations):
        for va, vb in zip(sa.views, sb.views):
            np.testing.assert_array_equal(va.image_points, vb.image_points)
    assert tr.outliers == tr_ih.outliers
    # noise-free readings are the true poses
    _, tr0 = simulate_scene(n_stations=3, robot=True, eye_to_hand=True, seed=31)
    for a, b in zip(tr0.T_world_tcp_true, tr0.T_world_tcp_measured):
        np.testing.assert_array_equal(a, b)
    # deterministic, and a different seed gives a different mounting
    assert simulate_scene(eye_to_hand=True, **kw)[1] == tr
    assert not np.array_equal(simulate_scene(n_stations=3, robot=True, eye_to_hand=True, seed=32)[1].T_tcp_object,
                              tr0.T_tcp_object)
    with pytest.raises(ValueError, match="robot"):
        simulate_scene(n_stations=2, eye_to_hand=True)


def test_eye_to_hand_truth_json_round_trip(tmp_path):
    _, tr = simulate_scene(n_stations=4, robot=True, eye_to_hand=True, tcp_sigma_mm=0.3, seed=33)
    back = SceneTruth.load_json(tr.save_json(tmp_path / "truth.json"))
    assert back == tr
    np.testing.assert_array_equal(back.T_world_cam0, tr.T_world_cam0)
    np.testing.assert_array_equal(back.T_tcp_object, tr.T_tcp_object)
    assert back.T_tcp_cam0 is None and back.T_world_object is None
    # the new fields take part in ==
    other = SceneTruth.from_dict(tr.to_dict())
    other.T_tcp_object = other.T_tcp_object.copy()
    other.T_tcp_object[0, 3] += 1e-9
    assert other != tr
    # a truth written before these fields existed still loads, with None for them
    d = tr.to_dict()
    del d["T_world_cam0"], d["T_tcp_object"]
    old = SceneTruth.from_dict(d)
    assert old.T_world_cam0 is None and old.T_tcp_object is None
    # eye-in-hand truths carry None for the eye-to-hand fields
    _, tr_ih = simulate_scene(n_stations=2, robot=True, seed=33)
    d_ih = tr_ih.to_dict()
    assert d_ih["T_world_cam0"] is None and d_ih["T_tcp_object"] is None


# --------------------------------------------------------------------------------------------
# robot noise per TCP axis
# --------------------------------------------------------------------------------------------

def _tcp_errors(tr):
    """Delta = inv(T_true) @ T_measured per station: its translation and rotation vector (deg)."""
    D = np.array([invert_transform(t) @ m for t, m in zip(tr.T_world_tcp_true, tr.T_world_tcp_measured)])
    return D[:, :3, 3], np.rad2deg(rotvec_from_matrix(D[:, :3, :3]))


@pytest.mark.slow
@pytest.mark.parametrize("eye_to_hand", [False, True])
def test_robot_noise_per_axis_statistics(eye_to_hand):
    n = 2000
    sig_mm = np.array([0.1, 0.5, 1.0])
    sig_deg = np.array([0.4, 0.05, 0.2])
    _, tr = simulate_scene(n_stations=n, grid=(4, 3), pitch=40.0, pixel_sigma=0.0, robot=True,
                           eye_to_hand=eye_to_hand, tcp_sigma_mm=sig_mm, tcp_sigma_deg=list(sig_deg), seed=34)
    dt, dr = _tcp_errors(tr)
    # the std of a normal sample's std is sigma / sqrt(2 n); the mean's is sigma / sqrt(n): 4 of those
    tol_std = 4.0 / np.sqrt(2 * n)
    tol_mean = 4.0 / np.sqrt(n)
    for values, sig in ((dt, sig_mm), (dr, sig_deg)):
        np.testing.assert_array_less(np.abs(values.std(axis=0, ddof=1) / sig - 1.0), tol_std)
        np.testing.assert_array_less(np.abs(values.mean(axis=0)) / sig, tol_mean)
    # independent components: |sample correlation| of independent normals ~ 1 / sqrt(n)
    corr = np.corrcoef(np.hstack([dt, dr]).T)
    assert np.abs(corr - np.eye(6)).max() < 4.0 / np.sqrt(n)


def test_robot_noise_vector_of_equal_sigmas_is_the_scalar_noise():
    kw = dict(n_stations=5, robot=True, seed=35)
    _, a = simulate_scene(tcp_sigma_mm=0.4, tcp_sigma_deg=0.1, **kw)
    _, b = simulate_scene(tcp_sigma_mm=[0.4, 0.4, 0.4], tcp_sigma_deg=np.full(3, 0.1), **kw)
    assert a == b
    # a zero std leaves that axis exact
    _, c = simulate_scene(tcp_sigma_mm=[0.0, 0.4, 0.0], tcp_sigma_deg=[0.0, 0.0, 0.1], **kw)
    dt, dr = _tcp_errors(c)
    assert np.abs(dt[:, [0, 2]]).max() < 1e-9 and np.abs(dr[:, :2]).max() < 1e-9
    assert np.abs(dt[:, 1]).min() > 0 and np.abs(dr[:, 2]).min() > 0
    for bad in ([0.1, 0.2], [[0.1, 0.2, 0.3]], [0.1, -0.2, 0.3], -0.1, [0.1, np.nan, 0.1], np.inf):
        with pytest.raises(ValueError, match="tcp_sigma_mm"):
            simulate_scene(n_stations=2, robot=True, tcp_sigma_mm=bad)
    with pytest.raises(ValueError, match="tcp_sigma_deg"):
        simulate_scene(n_stations=2, robot=True, tcp_sigma_deg=[1.0, 2.0, 3.0, 4.0])


def test_scalar_robot_noise_unchanged():
    """Numbers recorded from the code before per-axis noise and eye-to-hand were added: existing
    seeds must keep giving the same scenes."""
    ds, tr = simulate_scene(n_stations=4, n_cameras=1, robot=True, tcp_sigma_mm=0.5, tcp_sigma_deg=0.2, seed=21)
    recorded = {
        0: ([914.1014758151523, 150.2502363022651, 539.2792743325558],
            [0.6343463094704161, 0.5473166551979959, -0.5459388597674111],
            [914.2116851024875, 149.84327864525034, 539.4356390461674]),
        3: ([532.4870585782056, 213.82458186698264, 415.1729839677594],
            [-0.14390054879637382, -0.9558988220336766, 0.2560274869828075],
            [533.3940642612749, 213.73244440601567, 414.3265615807858]),
    }
    for s, (t_meas, row0_meas, t_true) in recorded.items():
        np.testing.assert_allclose(tr.T_world_tcp_measured[s][:3, 3], t_meas, rtol=1e-12)
        np.testing.assert_allclose(tr.T_world_tcp_measured[s][0, :3], row0_meas, rtol=1e-12)
        np.testing.assert_allclose(tr.T_world_tcp_true[s][:3, 3], t_true, rtol=1e-12)
    np.testing.assert_allclose(tr.T_tcp_cam0[:3, 3], [30.256718018062458, -1.7260267885931881, 83.00143398504407],
                               rtol=1e-12)
    np.testing.assert_allclose(ds.stations[2].views[0].image_points[0], [389.33578070989586, 188.27100922305607],
                               rtol=1e-12)
    assert tr.T_world_cam0 is None and tr.T_tcp_object is None


def test_simulate_refuses_a_camera_count_its_scene_cannot_have_and_records_a_board_warp(tmp_path):
    from typer.testing import CliRunner

    from rigcal.cli.app import app
    runner = CliRunner()
    for args, words in [(["--track", "--cameras", "1", "--frames", "5"], "2..16 cameras"),
                        (["--fisheye", "120", "--cameras", "2"], "--fisheye scene has one camera")]:
        r = runner.invoke(app, ["simulate", str(tmp_path / "x"), *args])
        assert r.exit_code == 2 and words in r.output, r.output
    r = runner.invoke(app, ["simulate", str(tmp_path / "w"), "--board-warp", "1,0.6", "--stations", "6"])
    assert r.exit_code == 0, r.output
    truth = SceneTruth.load_json(tmp_path / "w" / "truth.json")
    assert truth.board_warp["kind"] == "paraboloid" and truth.board_warp["coefficients"] == [1.0, 0.6]
