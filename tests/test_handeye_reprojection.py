"""The reprojection hand-eye method (CalLab Stage 2 "Minimize projection errors"; Strobl & Hirzinger 2008).

Checked here: the analytic Jacobian against central differences in every mode; recovery of the true X,
Z on simulated scenes with an honest covariance (the normalised errors over many seeds have unit RMS);
the unknown pattern scale; the input checks.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rigcal import geometry as geo
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.dataset import Dataset, Station, View
from rigcal.handeye.reprojection import build_reprojection_problem, refine_reprojection
from rigcal.simulate import simulate_scene

OPTS = Stage1Options(terms=("radial3", "radial5"), reject=False)


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------

def perturb(T, rng, deg=2.0, mm=10.0):
    """T moved by a rotation of ``deg`` about a random axis (left) and ``mm`` in a random direction."""
    w = rng.normal(size=3)
    d = rng.normal(size=3)
    w *= np.deg2rad(deg) / np.linalg.norm(w)
    d *= mm / np.linalg.norm(d)
    return geo.transform_from_Rt(geo.matrix_from_rotvec(w) @ T[:3, :3], T[:3, 3] + d)


def pose_error(T, T_true):
    """Left-perturbation error (rotvec of R R_true^T, t - t_true): the covariance's parameterisation."""
    return np.concatenate([geo.rotvec_from_matrix(T[:3, :3] @ T_true[:3, :3].T), T[:3, 3] - T_true[:3, 3]])


def eye_to_hand_truth(truth, seed=0):
    """Eye-to-hand readings for a simulated scene's camera poses: the rig fixed in the world, the
    target on the TCP.  Returns ``(A, X = T_tcp_object, Z = T_world_cam0)`` with ``A_s X = Z B_s``."""
    rng = np.random.default_rng(seed)
    X = geo.transform_from_rt(np.r_[rng.normal(0, 0.3, 3), rng.uniform(-50, 50, 2), rng.uniform(80, 150)])
    Z = geo.transform_from_rt(np.r_[np.array([0.0, np.pi, 0.0]) + rng.normal(0, 0.1, 3),
                                    rng.uniform(400, 800), rng.uniform(-200, 200), rng.uniform(800, 1200)])
    A = np.stack([Z @ B @ geo.invert_transform(X) for B in truth.T_cam0_object])
    return A, X, Z


def scene(n_stations=10, n_cameras=1, seed=0, eye_to_hand=False, pixel_sigma=0.3):
    """Stage 1 calibration of a simulated robot scene, its robot readings and the true X, Z."""
    ds, tr = simulate_scene(n_stations=n_stations, n_cameras=n_cameras, robot=True, seed=seed,
                            pixel_sigma=pixel_sigma)
    cal = calibrate_stage1(ds, OPTS)
    if eye_to_hand:
        A, X, Z = eye_to_hand_truth(tr, seed)
    else:
        A, X, Z = np.stack(tr.T_world_tcp_measured), tr.T_tcp_cam0, tr.T_world_object
    return cal, tr, A, X, Z


def fd_step(name, value):
    if name.endswith((".rx", ".ry", ".rz")):
        return 1e-6
    if name.endswith((".tx", ".ty", ".tz")):
        return 1e-4
    if name.startswith("pattern."):
        return 1e-6
    return 1e-4 * max(1.0, abs(value))       # intrinsics: the projection is (bi)linear in them


# --------------------------------------------------------------------------------------------
# 1. Jacobian vs central differences
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def scenes():
    return {(n, e2h): scene(n_stations=6, n_cameras=n, seed=3, eye_to_hand=e2h)
            for n in (1, 2) for e2h in (False, True)}


@pytest.mark.parametrize("n_cameras, eye_to_hand, joint, scale", [
    (1, False, False, False), (1, False, True, False), (1, False, True, True), (1, False, False, True),
    (1, True, False, False), (1, True, True, False), (1, True, True, True),
    (2, False, False, False), (2, False, True, True), (2, True, True, True),
])
def test_jacobian_matches_central_differences(scenes, n_cameras, eye_to_hand, joint, scale):
    cal, _, A, X, Z = scenes[(n_cameras, eye_to_hand)]
    prob, used = build_reprojection_problem(cal, A, range(len(A)), eye_to_hand=eye_to_hand, joint=joint,
                                            estimate_pattern_scale=scale)
    rng = np.random.default_rng(1)
    # away from the optimum, with a non-trivial scale and rig, so every term of the chain matters
    state = prob.state(perturb(X, rng, 1.0, 5.0), perturb(Z, rng, 1.0, 5.0), cal.T_cam_cam0, (1.003, 0.996))
    r, J = prob.linearize(state)
    names = prob.names()
    assert np.allclose(r, prob.residuals(state))
    assert J.shape == (2 * used.sum(), len(names))
    expected = 12 + (sum(M.shape[1] for M in cal.free_maps) + 6 * (n_cameras - 1) if joint else 0) + 2 * scale
    assert len(names) == expected
    if joint and n_cameras == 2:
        assert "right.rig.rx" in names and "right.fx" in names and "left.k2" in names
    theta = np.concatenate([cal.free_maps[c].T @ cal.cameras[c].params for c in range(n_cameras)])
    values = dict(zip(names[12:12 + len(theta)], theta)) if joint else {}
    worst = 0.0
    for j, name in enumerate(names):
        h = fd_step(name, values.get(name, 0.0))
        e = np.zeros(len(names))
        e[j] = h
        fd = (prob.residuals(prob.retract(state, e)) - prob.residuals(prob.retract(state, -e))) / (2 * h)
        rel = np.linalg.norm(fd - J[:, j]) / np.linalg.norm(J[:, j])
        worst = max(worst, rel)
        assert rel < 1e-6, f"column {name}: relative difference {rel:.2e}"
    assert worst < 1e-6


# --------------------------------------------------------------------------------------------
# 2. recovery with an honest covariance
# --------------------------------------------------------------------------------------------

def normalised_errors(n_seeds, *, eye_to_hand=False, joint=True, true_intrinsics=False, n_cameras=1,
                      n_stations=10):
    """(n_seeds, 12) errors of X and Z over their reported std, noise-free robot, 0.3 px pixel noise."""
    z = []
    for seed in range(n_seeds):
        cal, tr, A, X, Z = scene(n_stations=n_stations, n_cameras=n_cameras, seed=seed,
                                 eye_to_hand=eye_to_hand)
        if true_intrinsics:        # the fixed-intrinsics model is then exact too
            cal = dataclasses.replace(cal, cameras=tr.cameras, T_cam_cam0=tr.T_cam_cam0)
        rng = np.random.default_rng(100 + seed)
        res = refine_reprojection(cal, A, range(len(A)), perturb(X, rng), perturb(Z, rng),
                                  eye_to_hand=eye_to_hand, joint=joint)
        assert res.report.converged
        assert res.names[:12] == [f"{p}.{k}" for p in "XZ" for k in ("rx", "ry", "rz", "tx", "ty", "tz")]
        assert 0.3 < res.rms < 0.55               # 0.3 px per coordinate: about 0.42 px per point
        std = np.sqrt(np.diag(res.covariance))[:12]
        z.append(np.concatenate([pose_error(res.X, X), pose_error(res.Z, Z)]) / std)
    return np.array(z)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["joint", "joint_eye_to_hand", "joint_rig", "fixed_stage1_intrinsics"])
def test_recovers_truth_with_honest_std(kind):
    kw = {"joint": dict(n_seeds=60),
          "joint_eye_to_hand": dict(n_seeds=40, eye_to_hand=True),
          "joint_rig": dict(n_seeds=30, n_cameras=2, n_stations=8),
          # intrinsics held at Stage 1's values: their uncertainty enters X's std (consider covariance)
          "fixed_stage1_intrinsics": dict(n_seeds=40, joint=False)}[kind]
    z = normalised_errors(**kw)
    assert np.abs(z).max() < 4.0
    rms = np.sqrt(np.mean(z ** 2, axis=0))
    assert np.all((rms > 0.7) & (rms < 1.3)), rms


def test_joint_refines_intrinsics_and_rig():
    cal, tr, A, X, Z = scene(n_stations=8, n_cameras=2, seed=5)
    rng = np.random.default_rng(0)
    res = refine_reprojection(cal, A, range(8), perturb(X, rng), perturb(Z, rng), joint=True)
    std = res.std()
    for c, name in enumerate(cal.camera_names):
        for p in ("fx", "fy", "cx", "cy", "k1", "k2"):
            err = getattr(res.cameras[c], p) if p[0] != "k" else res.cameras[c].distortion[p]
            true = getattr(tr.cameras[c], p) if p[0] != "k" else tr.cameras[c].distortion[p]
            assert abs(err - true) < 4 * std[f"{name}.{p}"], (name, p)
    e = pose_error(res.T_cam_cam0[1], tr.T_cam_cam0[1])
    s = np.array([std[f"right.rig.{k}"] for k in ("rx", "ry", "rz", "tx", "ty", "tz")])
    assert np.all(np.abs(e) < 4 * s)
    assert np.allclose(res.T_cam_cam0[0], np.eye(4))
    # without joint the input models are returned untouched
    res2 = refine_reprojection(cal, A, range(8), res.X, res.Z)
    assert res2.cameras[0] == cal.cameras[0] and np.array_equal(res2.T_cam_cam0[1], cal.T_cam_cam0[1])
    assert res2.pattern_scale is None and len(res2.names) == 12


def test_used_observations_and_residuals():
    cal, _, A, X, Z = scene(n_stations=8, seed=2)
    stations = [1, 2, 4, 6]
    cal.inlier[:5] = False                         # station 0: ignored anyway
    cal.inlier[np.flatnonzero(cal.observations.station == 2)[:3]] = False
    res = refine_reprojection(cal, A[stations], stations, X, Z)
    expect = np.isin(cal.observations.station, stations) & cal.inlier
    assert np.array_equal(res.used, expect)
    assert res.residuals.shape == (expect.sum(), 2)
    assert np.isclose(res.rms, np.sqrt(np.mean(np.sum(res.residuals ** 2, axis=1))))
    assert np.isclose(res.sigma2, np.sum(res.residuals ** 2) / (res.residuals.size - 12))
    assert np.allclose(res.covariance, res.covariance.T)


# --------------------------------------------------------------------------------------------
# 3. unknown pattern dimensions (Strobl & Hirzinger 2008)
# --------------------------------------------------------------------------------------------

def scaled_target_scene(seed, s_true, n_stations=12):
    """Images of a target whose true points are ``S x`` while the dataset keeps the nominal ``x``."""
    ds, tr = simulate_scene(n_stations=n_stations, robot=True, seed=seed, pixel_sigma=0.0)
    rng = np.random.default_rng(50 + seed)
    S = np.array([s_true[0], s_true[1], 1.0])
    stations = []
    for s, st in enumerate(ds.stations):
        views = []
        for c, v in enumerate(st.views):
            uv = v.image_points
            if v.n_points:
                uv = tr.project(s, c, v.object_points * S) + 0.3 * rng.standard_normal(uv.shape)
            views.append(View(v.object_points, uv, v.image_size, v.point_ids))
        stations.append(Station(views, st.T_world_tcp, st.name))
    cal = calibrate_stage1(Dataset(stations, ds.camera_names), OPTS)
    return cal, tr, np.stack(tr.T_world_tcp_measured), rng


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pattern_scale_is_recovered(seed):
    s_true = np.array([1.002, 0.997])
    cal, tr, A, rng = scaled_target_scene(seed, s_true)
    X0, Z0 = perturb(tr.T_tcp_cam0, rng), perturb(tr.T_world_object, rng)
    res = refine_reprojection(cal, A, range(len(A)), X0, Z0, joint=True, estimate_pattern_scale=True)
    std = res.std()
    s_std = np.array([std["pattern.sx"], std["pattern.sy"]])
    assert res.names[-2:] == ["pattern.sx", "pattern.sy"]
    assert np.all(s_std < 1e-3)
    assert np.all(np.abs(res.pattern_scale - s_true) < 3 * s_std), (res.pattern_scale - s_true) / s_std
    z = np.concatenate([pose_error(res.X, tr.T_tcp_cam0), pose_error(res.Z, tr.T_world_object)]) / np.sqrt(
        np.diag(res.covariance))[:12]
    assert np.abs(z).max() < 4.0
    # ignoring the wrong pattern dimensions leaves a model error the robot cannot absorb
    res0 = refine_reprojection(cal, A, range(len(A)), X0, Z0, joint=True)
    assert res0.rms > 1.4 * res.rms


# --------------------------------------------------------------------------------------------
# 4. input checks
# --------------------------------------------------------------------------------------------

def test_rejects_bad_input():
    cal, _, A, X, Z = scene(n_stations=6, seed=4)
    with pytest.raises(ValueError, match="at least 3 stations"):
        refine_reprojection(cal, A[:2], [0, 1], X, Z)
    with pytest.raises(ValueError, match="5 robot poses A for 6 stations"):
        refine_reprojection(cal, A[:5], range(6), X, Z)
    with pytest.raises(ValueError, match=r"\(n, 4, 4\)"):
        refine_reprojection(cal, A[:, :3], range(6), X, Z)
    with pytest.raises(ValueError, match="more than once"):
        refine_reprojection(cal, A[:4], [0, 1, 2, 2], X, Z)
    with pytest.raises(ValueError, match="out of range"):
        refine_reprojection(cal, A[:3], [0, 1, 9], X, Z)
    with pytest.raises(ValueError, match="X0"):
        refine_reprojection(cal, A, range(6), X[:3], Z)
    bad = A.copy()
    bad[2, :3, :3] *= 1.1
    with pytest.raises(ValueError, match="A"):
        refine_reprojection(cal, bad, range(6), X, Z)
    poses = list(cal.T_cam0_object)
    poses[3] = None
    with pytest.raises(ValueError, match="no pose"):
        refine_reprojection(dataclasses.replace(cal, T_cam0_object=poses), A, range(6), X, Z)


@pytest.mark.slow
def test_std_under_robot_errors_are_cluster_robust():
    """Robot errors move all points of a station together: the plain LS std were ~20x too small.

    The per-station sandwich is used once the residuals exceed Stage 1's; with 15 stations it is
    still biased low (rms z up to ~2.5 measured over 30 seeds) but no longer an order of magnitude off.
    """
    from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
    from rigcal.handeye.calibrate import HandEyeOptions, calibrate_handeye
    from rigcal.simulate import simulate_scene

    z = []
    for seed in range(15):
        ds, truth = simulate_scene(n_stations=15, robot=True, tcp_sigma_mm=0.5, tcp_sigma_deg=0.05, seed=900 + seed)
        cal = calibrate_stage1(ds, Stage1Options(terms=("radial3", "radial5"), reject=False))
        r = calibrate_handeye(cal, HandEyeOptions(method="reprojection"))
        assert any("per-station sandwich" in w for w in r.warnings)
        z.append(pose_error(r.X, truth.T_tcp_cam0) / np.sqrt(np.diag(r.covariance)[:6]))
    rms = np.sqrt(np.mean(np.square(z), axis=0))
    assert np.all(rms < 3.5), rms


def test_joint_stage3_sees_the_stations_through_the_joint_cameras():
    # robot errors make the joint fit move the intrinsics away from Stage 1's: Stage 3's reprojection
    # through X, Z must then be the solver's own (the model X, Z were fitted with), not Stage 1's cameras'
    from rigcal.handeye.calibrate import HandEyeOptions, calibrate_handeye
    ds, tr = simulate_scene(n_stations=12, robot=True, seed=5, tcp_sigma_mm=0.5, tcp_sigma_deg=0.05)
    cal = calibrate_stage1(ds, OPTS)
    res = calibrate_handeye(cal, HandEyeOptions(method="reprojection", joint=True))
    assert res.cameras[0].fx != cal.cameras[0].fx
    # (Stage 3's figure is the RMS of the stations' RMS, the solver's that of every point: near, not equal;
    # through Stage 1's cameras it was several times the solver's)
    assert res.stage3.reprojection_rms() == pytest.approx(res.solver["rms_px"], rel=0.03)
    # a rig: camera 0 then has no free global parameter in the re-solve of the station poses
    ds, tr = simulate_scene(n_stations=10, n_cameras=2, robot=True, seed=6, tcp_sigma_mm=0.3)
    res = calibrate_handeye(calibrate_stage1(ds, OPTS), HandEyeOptions(method="reprojection", joint=True))
    assert res.stage3.reprojection_rms() == pytest.approx(res.solver["rms_px"], rel=0.03)
