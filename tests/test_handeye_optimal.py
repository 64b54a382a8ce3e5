"""The optimal (adaptive SE(3) metric) hand-eye method and Stage 3, on simulated robots with known truth."""

import math

import numpy as np
import pytest

from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.geometry import (
    invert_transform,
    matrix_from_rotvec,
    perturb_pose,
    quaternion_from_matrix,
    rotvec_from_matrix,
    rotvec_from_quaternion,
    transform_from_Rt,
)
from rigcal.handeye.calibrate import HandEyeError, HandEyeOptions, calibrate_handeye, handeye_inputs
from rigcal.handeye.optimal import error_model_jacobians
from rigcal.simulate import simulate_scene

FAST = Stage1Options(terms=("radial3", "radial5"), reject=False)


def rand_pose(rng, scale):
    return transform_from_Rt(matrix_from_rotvec(rng.normal(0, 1, 3)), rng.normal(0, scale, 3))


def pose_errors(T, T_true):
    """(w, d) of T against the truth in the perturbation convention of the reported std."""
    return np.concatenate([rotvec_from_matrix(T[:3, :3] @ T_true[:3, :3].T), T[:3, 3] - T_true[:3, 3]])


def scene_and_cal(seed, n=15, sig_t=0.5, sig_r=0.05, **kw):
    ds, truth = simulate_scene(n_stations=n, robot=True, tcp_sigma_mm=sig_t, tcp_sigma_deg=sig_r, seed=seed, **kw)
    return ds, truth, calibrate_stage1(ds, FAST)


def test_log_so3_matches_the_quaternion_route_over_the_whole_range():
    rng = np.random.default_rng(0)
    w = rng.normal(size=(500, 3))
    w *= (rng.uniform(0, np.pi - 1e-7, 500) / np.linalg.norm(w, axis=1))[:, None]
    w[:5] *= 1e-10
    R = matrix_from_rotvec(w)
    assert np.abs(rotvec_from_matrix(R) - w).max() < 1e-9
    assert np.abs(rotvec_from_matrix(R) - rotvec_from_quaternion(quaternion_from_matrix(R))).max() < 1e-9


def test_error_jacobians_match_central_differences():
    rng = np.random.default_rng(1)
    X, Z = rand_pose(rng, 100), rand_pose(rng, 800)
    A = np.stack([rand_pose(rng, 500) for _ in range(8)])
    B = invert_transform(Z) @ A @ X
    A = np.stack([perturb_pose(a, np.r_[rng.normal(0, 0.02, 3), rng.normal(0, 3, 3)]) for a in A])
    s = 1.01
    e, JX, JZ, JB, Js = error_model_jacobians(A, B, X, Z, s)
    h = 1e-6

    def fd(f):
        return np.stack([(f(h * np.eye(6)[k]) - f(-h * np.eye(6)[k])) / (2 * h) for k in range(6)], -1)

    checks = [(JX, fd(lambda d: error_model_jacobians(A, B, perturb_pose(X, d), Z, s)[0])),
              (JZ, fd(lambda d: error_model_jacobians(A, B, X, perturb_pose(Z, d), s)[0])),
              (JB, fd(lambda d: error_model_jacobians(A, perturb_pose(B, np.broadcast_to(d, (8, 6))), X, Z, s)[0])),
              (Js, (error_model_jacobians(A, B, X, Z, s + h)[0] - error_model_jacobians(A, B, X, Z, s - h)[0]) / (2 * h))]
    for J, Jn in checks:
        assert np.abs(J - Jn).max() < 1e-6 * np.abs(J).max()


def test_nelder_mead_and_lm_reach_the_same_optimum():
    _, truth, cal = scene_and_cal(3)
    nm = calibrate_handeye(cal, HandEyeOptions(solver="nelder-mead"))
    lm = calibrate_handeye(cal, HandEyeOptions(solver="lm"))
    std = lm.std()
    d = pose_errors(nm.X, lm.X)
    assert np.all(np.abs(d) < 0.02 * np.array([std[f"X.{k}"] for k in ("rx", "ry", "rz", "tx", "ty", "tz")]))
    assert abs(nm.sigma_t / lm.sigma_t - 1) < 1e-3 and abs(nm.sigma_r / lm.sigma_r - 1) < 1e-3
    assert nm.solver["converged"] and nm.solver["ratio_converged"]


@pytest.mark.slow
def test_reported_std_and_ratio_are_honest_over_seeds():
    """RMS over seeds of (error / reported std) near 1 for X and Z; the precision ratio is recovered."""
    sig_t, sig_r = 0.5, 0.05
    z, ratios = [], []
    for seed in range(40):
        _, truth, cal = scene_and_cal(100 + seed, sig_t=sig_t, sig_r=sig_r)
        r = calibrate_handeye(cal, HandEyeOptions(solver="lm"))
        std = np.sqrt(np.diag(r.covariance))
        z.append(np.concatenate([pose_errors(r.X, truth.T_tcp_cam0), pose_errors(r.Z, truth.T_world_object)]) / std)
        ratios.append((r.sigma_t / r.sigma_r) / (sig_t / math.radians(sig_r)))
    rms = np.sqrt(np.mean(np.square(z), axis=0))
    # 40 seeds: the RMS of 40 unit normals lies in [0.75, 1.25] with probability > 99 %
    assert np.all((rms > 0.75) & (rms < 1.25)), rms
    assert abs(np.median(ratios) - 1) < 0.15


@pytest.mark.slow
def test_stage3_recovers_the_per_station_robot_errors():
    """Acceptance c: estimated vs true translation-error magnitudes, 20 stations at 1 mm robot noise.

    Two things limit the estimate: X and Z are fitted from the same 20 stations (their 6 translation
    parameters absorb ~6/60 of the error variance, about 0.3 mm per axis at 1 mm), and the camera
    poses' own errors at 0.3 px (about 0.3 mm in the camera position) enter every station.  They
    cap the magnitude correlation near 0.9 and make it vary from seed to seed (0.68-0.94 over
    seeds 0-9).  With the true X, Z and nearly exact camera poses (an oracle at 0.02 px) the same
    Stage 3 code recovers the errors almost exactly.
    """
    from rigcal.handeye.stage3 import positioning_accuracy

    corr, corr_vec, corr_oracle = [], [], []
    for seed in range(10):
        ds, truth = simulate_scene(n_stations=20, robot=True, tcp_sigma_mm=1.0, tcp_sigma_deg=0.01, seed=seed)
        cal = calibrate_stage1(ds, FAST)
        D = [invert_transform(Tm) @ Tt for Tt, Tm in zip(truth.T_world_tcp_true, truth.T_world_tcp_measured)]
        t_true = np.array([d[:3, 3] for d in D])
        r = calibrate_handeye(cal, HandEyeOptions(solver="lm"))
        est = r.stage3.error_vectors[:, 3:]
        corr.append(np.corrcoef(r.stage3.translation_error, np.linalg.norm(t_true, axis=1))[0, 1])
        corr_vec.append(np.corrcoef(est.ravel(), t_true.ravel())[0, 1])
        ds0, _ = simulate_scene(n_stations=20, robot=True, tcp_sigma_mm=1.0, tcp_sigma_deg=0.01, seed=seed,
                                pixel_sigma=0.02)
        cal0 = calibrate_stage1(ds0, FAST)
        A, B, _, st = handeye_inputs(cal0)
        e = error_model_jacobians(A, B, truth.T_tcp_cam0, truth.T_world_object)[0]
        oracle = positioning_accuracy(cal0, st, A, truth.T_tcp_cam0, truth.T_world_object, e, 1.0, 1.0)
        corr_oracle.append(np.corrcoef(oracle.translation_error, np.linalg.norm(t_true, axis=1))[0, 1])
        if seed == 0:
            # the corrected readings are closer to the truth than the measured ones
            em = np.linalg.norm(t_true, axis=1)
            ec = [np.linalg.norm(Tc[:3, 3] - Tt[:3, 3])
                  for Tc, Tt in zip(r.stage3.T_world_tcp_corrected, truth.T_world_tcp_true)]
            assert np.median(ec) < 0.6 * np.median(em)
            assert abs(r.stage3.sigma_t - 1.0) < 0.35
    assert np.median(corr) >= 0.8 and min(corr) > 0.6
    assert np.median(corr_vec) >= 0.9
    assert min(corr_oracle) > 0.98


@pytest.mark.slow
def test_eye_to_hand_recovers_both_transforms():
    zs = []
    for seed in range(12):
        ds, truth = simulate_scene(n_stations=15, robot=True, eye_to_hand=True, tcp_sigma_mm=0.5, tcp_sigma_deg=0.05,
                                   seed=200 + seed)
        r = calibrate_handeye(calibrate_stage1(ds, FAST), HandEyeOptions(eye_to_hand=True, solver="lm"))
        assert r.setup == "eye-to-hand"
        std = np.sqrt(np.diag(r.covariance))
        zs.append(np.concatenate([pose_errors(r.X, truth.T_tcp_object), pose_errors(r.Z, truth.T_world_cam0)]) / std)
    assert np.abs(zs).max() < 4.5
    assert np.all(np.sqrt(np.mean(np.square(zs), axis=0)) < 1.6)


def test_pattern_scale_is_estimated_from_metric_robot_motion():
    """A target printed 0.4 % too large: the nominal pitch biases the poses, the scale is recovered."""
    true_scale = 1.004
    ds, truth = simulate_scene(n_stations=15, robot=True, tcp_sigma_mm=0.1, tcp_sigma_deg=0.01, seed=11,
                               pitch=20.0 * true_scale)
    for st in ds.stations:
        for v in st.views:
            v.object_points[:] = v.object_points / true_scale        # what the user believes the target is
    cal = calibrate_stage1(ds, FAST)
    r = calibrate_handeye(cal, HandEyeOptions(estimate_pattern_scale=True, solver="lm"))
    s, std = r.pattern_scale["scale"], r.pattern_scale["std"]
    assert abs(s - true_scale) < 3 * std and std < 5e-4
    plain = calibrate_handeye(cal, HandEyeOptions(solver="lm"))
    assert plain.sigma_t > 1.5 * r.sigma_t                          # the wrong scale shows as robot error


def test_degenerate_motion_is_refused_with_the_reason():
    _, truth, cal = scene_and_cal(5, n=6)
    two = [T if s < 2 else None for s, T in enumerate(cal.T_world_tcp)]
    with pytest.raises(HandEyeError, match="at least 3 stations"):
        calibrate_handeye(cal, T_world_tcp=two)
    # every robot pose a rotation about one fixed axis (through the same point): axes parallel
    rng = np.random.default_rng(0)
    X, Z = truth.T_tcp_cam0, truth.T_world_object
    A = [transform_from_Rt(matrix_from_rotvec([0, 0, a]), [500.0, 0, 300]) for a in np.linspace(-0.6, 0.6, 6)]
    for s, a in enumerate(A):
        cal.T_cam0_object[s] = invert_transform(X) @ invert_transform(a) @ Z
    with pytest.raises(HandEyeError, match="parallel"):
        calibrate_handeye(cal, T_world_tcp=A)
    small = [transform_from_Rt(matrix_from_rotvec(rng.normal(0, 1e-3, 3)), rng.normal(0, 50, 3)) for _ in range(6)]
    with pytest.raises(HandEyeError, match="too little rotation"):
        calibrate_handeye(cal, T_world_tcp=small)
    with pytest.raises(HandEyeError, match="unknown hand-eye method"):
        calibrate_handeye(cal, HandEyeOptions(method="magic"))


def test_handeye_inputs_carry_the_joint_pose_covariance():
    _, _, cal = scene_and_cal(9, n=6)
    A, B, cov, stations = handeye_inputs(cal)
    assert cov.shape == (36, 36) and np.allclose(cov, cov.T)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    # off-diagonal blocks: the stations are correlated through the shared intrinsics
    assert np.abs(cov[:6, 6:12]).max() > 0
    # the pose itself is the inverse of the Stage 1 pose for eye-in-hand
    assert np.allclose(B[0] @ cal.T_cam0_object[stations[0]], np.eye(4), atol=1e-9)


def test_result_goes_into_the_json_and_the_par(tmp_path):
    from rigcal.io.par import read_par
    from rigcal.pipeline.jobs import OutputPaths, write_outputs
    from rigcal.result import Calibration

    _, truth, cal = scene_and_cal(4)
    cal.handeye = calibrate_handeye(cal, HandEyeOptions(solver="lm"))
    write_outputs(cal, OutputPaths(tmp_path / "c.json", tmp_path / "c.par"))
    back = Calibration.load_json(tmp_path / "c.json")
    assert back.handeye.setup == "eye-in-hand" and len(back.handeye.stage3.stations) == 15
    assert back.handeye.frame_names == ("T_tcp_cam0", "T_world_object")
    assert np.allclose(back.handeye.X, cal.handeye.X)
    par = read_par(tmp_path / "c.par")
    T_cam0_tcp = invert_transform(cal.handeye.X)
    assert np.allclose(par.T_cam0_tcp, T_cam0_tcp, atol=1e-9)
    assert np.allclose(cal.handeye.T_cam0_tcp, T_cam0_tcp, atol=1e-12) and cal.handeye.T_world_cam0 is None
