"""Closed-form hand-eye solvers: exactness, agreement with OpenCV, eye-to-hand and degeneracy checks.

What is compared with OpenCV (``cv2`` 5.1):

* ``X`` (and, for the robot-world methods, ``Z``) as returned by rigcal against the transform
  OpenCV returns for the same inputs, mapped to rigcal's frames as described at each test;
* rotation: the angle of ``R_rigcal^T R_opencv`` in radians; translation: the Euclidean norm of
  ``t_rigcal - t_opencv`` in mm (the data are in mm); both must be below ``TOL_CV = 1e-6``.
  Measured over seeds 0-5 (12 stations, 0.5 mm / 0.1 deg noise): at most 1.3e-13 rad and
  1.3e-10 mm, except Li's ``Z`` (9e-12 rad, 6e-9 mm: its 12n x 24 linear system mixes unit-free
  rotation rows with mm translation rows and is the worst conditioned).

Noise-free data must give the truth to 1e-8 (rotation angle in rad; translation error divided by
the scene size, the largest robot translation).
"""

import cv2
import numpy as np
import pytest

from rigcal import geometry as geo
from rigcal.handeye import closed_form as cf
from rigcal.handeye.closed_form import (
    AX_XB_METHODS,
    AX_ZB_METHODS,
    DegenerateMotionError,
    check_motion,
    solve_ax_xb,
    solve_ax_zb,
    solve_closed_form,
)

TOL_TRUTH = 1e-8
TOL_CV = 1e-6
SEEDS = (0, 1, 2, 3)
CV_AX_XB = {"tsai": cv2.CALIB_HAND_EYE_TSAI, "park": cv2.CALIB_HAND_EYE_PARK,
            "horaud": cv2.CALIB_HAND_EYE_HORAUD, "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
            "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS}
CV_AX_ZB = {"shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, "li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}


# --------------------------------------------------------------------------------------------
# synthetic stations
# --------------------------------------------------------------------------------------------

def _rotations(rng, lo_deg, hi_deg, n):
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return geo.matrix_from_rotvec(axis * np.radians(rng.uniform(lo_deg, hi_deg, (n, 1))))


def _perturb(rng, T, sigma_mm, sigma_deg):
    n = len(T)
    dR = geo.matrix_from_rotvec(rng.normal(size=(n, 3)) * np.radians(sigma_deg))
    return geo.transform_from_Rt(T[:, :3, :3] @ dR, T[:, :3, 3] + rng.normal(size=(n, 3)) * sigma_mm)


def make_stations(seed, n=12, sigma_mm=0.0, sigma_deg=0.0):
    """Random truth X, Z and stations A_s (10-60 deg about varied axes from a common base
    orientation, translations 100-500 mm), B_s = Z^-1 A_s X, then optional noise on A and B.

    The algebra is the same for both set-ups: read X = T_tcp_cam, Z = T_world_object,
    B = T_object_cam (eye-in-hand) or X = T_tcp_object, Z = T_world_cam, B = T_cam_object
    (eye-to-hand).  Returns A, B, X, Z and the scene size (mm).
    """
    rng = np.random.default_rng(seed)
    X = geo.transform_from_Rt(_rotations(rng, 0, 180, 1)[0], rng.uniform(-150, 150, 3))
    Z = geo.transform_from_Rt(_rotations(rng, 0, 180, 1)[0], rng.uniform(-800, 800, 3))
    R0 = _rotations(rng, 0, 180, 1)[0]
    d = rng.normal(size=(n, 3))
    t = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(100, 500, (n, 1))
    A = geo.transform_from_Rt(R0 @ _rotations(rng, 10, 60, n), t)
    B = geo.invert_transform(Z) @ A @ X
    if sigma_mm or sigma_deg:
        A, B = _perturb(rng, A, sigma_mm, sigma_deg), _perturb(rng, B, sigma_mm, sigma_deg)
    return A, B, X, Z, float(np.linalg.norm(t, axis=1).max())


def noisy(seed):
    return make_stations(seed, sigma_mm=0.5, sigma_deg=0.1)


def pose_diff(T, U):
    """(rotation angle of R_T^T R_U in rad, |t_T - t_U|)."""
    a, d = geo.pose_error(T, U)
    return float(a), float(d)


def _cv_list(T):
    return list(np.ascontiguousarray(T[:, :3, :3])), list(np.ascontiguousarray(T[:, :3, 3:]))


def cv_hand_eye(gripper2base, target2cam, method):
    """cv2.calibrateHandEye on stacks of 4x4 poses; returns its cam2gripper as a 4x4."""
    R, t = cv2.calibrateHandEye(*_cv_list(gripper2base), *_cv_list(target2cam), method=CV_AX_XB[method])
    return geo.transform_from_Rt(R, t[:, 0])


def cv_robot_world(world2cam, base2gripper, method):
    """cv2.calibrateRobotWorldHandEye on 4x4 stacks; returns (base2world, gripper2cam) as 4x4s."""
    Rbw, tbw, Rgc, tgc = cv2.calibrateRobotWorldHandEye(*_cv_list(world2cam), *_cv_list(base2gripper),
                                                        method=CV_AX_ZB[method])
    return geo.transform_from_Rt(Rbw, tbw[:, 0]), geo.transform_from_Rt(Rgc, tgc[:, 0])


def assert_truth(T, T_true, scene, what):
    rot, dist = pose_diff(T, T_true)
    assert rot < TOL_TRUTH and dist / scene < TOL_TRUTH, f"{what}: {rot:.2e} rad, {dist / scene:.2e} rel"


def assert_cv(T, T_cv, what):
    rot, dist = pose_diff(T, T_cv)
    assert rot < TOL_CV and dist < TOL_CV, f"{what}: {rot:.2e} rad, {dist:.2e} mm"


# --------------------------------------------------------------------------------------------
# 1. noise-free: every method is exact
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("seed", SEEDS[:2])
@pytest.mark.parametrize("method", AX_XB_METHODS + AX_ZB_METHODS)
def test_noise_free_stations_give_the_truth(method, seed):
    A, B, X, Z, scene = make_stations(seed, n=10 + 2 * seed)
    Xe, Ze = solve_closed_form(A, B, method)
    assert Xe.shape == Ze.shape == (4, 4)
    geo.check_transform(Xe, 1e-9, "X")
    geo.check_transform(Ze, 1e-9, "Z")
    assert_truth(Xe, X, scene, f"{method} X")
    assert_truth(Ze, Z, scene, f"{method} Z")


# --------------------------------------------------------------------------------------------
# 2. agreement with OpenCV on noisy data (eye-in-hand)
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("method", AX_XB_METHODS)
def test_ax_xb_methods_agree_with_opencv_calibrate_hand_eye(method, seed):
    # Eye-in-hand: gripper2base = A_s = T_world_tcp, target2cam = T_cam_object = B_s^-1; OpenCV's
    # cam2gripper is X = T_tcp_cam.  OpenCV uses every pair i < j (i outer loop) with the motions
    # Hg_j^-1 Hg_i = A_j^-1 A_i and Hc_j Hc_i^-1 = B_j^-1 B_i, and its Tsai keeps only the pairs
    # with 0.3 <= 2 sin(theta/2) <= 1.7 on both sides; rigcal reproduces all of it.
    A, B, X, _, _ = noisy(seed)
    X_cv = cv_hand_eye(A, geo.invert_transform(B), method)
    Xe, _ = solve_ax_xb(A, B, method)
    assert_cv(Xe, X_cv, method)
    # the noise is real: both are off the truth by far more than they differ from each other
    assert pose_diff(Xe, X)[0] > 1e-5


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("method", AX_ZB_METHODS)
def test_ax_zb_methods_agree_with_opencv_robot_world_hand_eye(method, seed):
    # OpenCV solves  world2cam_s  base2world = gripper2cam  base2gripper_s, its "world" being the
    # target: world2cam_s = T_cam_object = B_s^-1, base2gripper_s = T_tcp_world = A_s^-1, and it
    # returns base2world = T_object_world = Z^-1 and gripper2cam = T_cam_tcp = X^-1.
    A, B, X, Z, _ = noisy(seed)
    base2world, gripper2cam = cv_robot_world(geo.invert_transform(B), geo.invert_transform(A), method)
    Xe, Ze = solve_ax_zb(A, B, method)
    assert_cv(Xe, geo.invert_transform(gripper2cam), f"{method} X")
    assert_cv(Ze, geo.invert_transform(base2world), f"{method} Z")
    assert pose_diff(Xe, X)[0] > 1e-5


def test_the_pair_orientation_matters_under_noise():
    # Why rigcal forms A_j^-1 A_i (OpenCV's choice) rather than A_i^-1 A_j: the rotation estimate
    # does not change (the motions are inverted on both sides), but the least-squares translation
    # rows (I - R_Aij) t = t_Aij - R t_Bij do, by far more than 1e-6 mm.
    A, B, _, _, _ = noisy(0)
    X_cv = cv_hand_eye(A, geo.invert_transform(B), "park")
    i, j = np.triu_indices(len(A), 1)
    other = cf._park(geo.invert_transform(A[i]) @ A[j], geo.invert_transform(B[i]) @ B[j])
    rot, dist = pose_diff(other, X_cv)
    assert rot < 1e-12 and dist > 1e-3
    assert_cv(solve_ax_xb(A, B, "park")[0], X_cv, "park")


def test_agreement_also_beyond_120_degree_relative_rotations():
    # OpenCV 5.1 makes the quaternion scalar part non-negative (Horaud, Daniilidis) and drops
    # Tsai's motions beyond 116 deg, so it agrees with rigcal's w >= 0 convention everywhere.
    rng = np.random.default_rng(11)
    A, B, X, Z, _ = make_stations(5)
    A = geo.transform_from_Rt(_rotations(rng, 30, 90, len(A)), A[:, :3, 3])
    B = _perturb(rng, geo.invert_transform(Z) @ A @ X, 0.5, 0.1)
    i, j = np.triu_indices(len(A), 1)
    assert np.degrees(geo.rotation_angle(np.swapaxes(A[i, :3, :3], 1, 2) @ A[j, :3, :3])).max() > 140
    for method in AX_XB_METHODS:
        assert_cv(solve_ax_xb(A, B, method)[0], cv_hand_eye(A, geo.invert_transform(B), method), method)


# --------------------------------------------------------------------------------------------
# 3. eye-to-hand
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("method", AX_XB_METHODS + AX_ZB_METHODS)
def test_eye_to_hand_noise_free_gives_the_truth(method):
    # A_s = T_world_tcp, B_s = T_cam_object; X = T_tcp_object, Z = T_world_cam
    A, B, X_tcp_object, Z_world_cam, scene = make_stations(7)
    Xe, Ze = solve_closed_form(A, B, method)
    assert_truth(Xe, X_tcp_object, scene, f"{method} T_tcp_object")
    assert_truth(Ze, Z_world_cam, scene, f"{method} T_world_cam")


@pytest.mark.parametrize("seed", SEEDS[:2])
@pytest.mark.parametrize("method", AX_XB_METHODS)
def test_eye_to_hand_agrees_with_opencv_documented_usage(method, seed):
    # OpenCV's documented eye-to-hand call: base2gripper = A_s^-1 in place of gripper2base and
    # target2cam = T_cam_object = B_s; it returns cam2base = T_world_cam.  That is AX = XB for
    # A^-1 Z = X B^-1, i.e. rigcal's solve_ax_xb(inv(A), inv(B)), whose X is T_world_cam.
    A, B, X, Z, scene = noisy(seed)
    cam2base = cv_hand_eye(geo.invert_transform(A), B, method)
    Z_inv_form, X_inv_form = solve_ax_xb(geo.invert_transform(A), geo.invert_transform(B), method)
    assert_cv(Z_inv_form, cam2base, f"{method} T_world_cam")
    # The direct call solve_ax_xb(A, B) also returns T_tcp_object (equal to OpenCV with the generic
    # mapping target2cam = B_s^-1 = T_object_cam) and T_world_cam, but it forms its motions at
    # the flange end (A_j^-1 A_i) instead of the base end (A_j A_i^-1): a different estimator of
    # T_world_cam.  Without noise both are exact (checked below); with 0.5 mm / 0.1 deg noise they
    # differ at the noise level (measured over seeds 0-5: up to 3e-3 rad and 0.3-7 mm, the size of
    # their errors to the truth; only Horaud's rotations nearly coincide, <= 5e-9 rad), so there is
    # no tight tolerance for that comparison and none is asserted.
    X_direct, _ = solve_ax_xb(A, B, method)
    assert_cv(X_direct, cv_hand_eye(A, geo.invert_transform(B), method), f"{method} T_tcp_object")
    A0, B0, X0, Z0, scene0 = make_stations(seed)
    cam2base0 = cv_hand_eye(geo.invert_transform(A0), B0, method)
    assert_truth(solve_ax_xb(A0, B0, method)[1], cam2base0, scene0, f"{method} noise-free T_world_cam")


@pytest.mark.parametrize("method", AX_ZB_METHODS)
def test_eye_to_hand_robot_world_methods_agree_with_opencv(method):
    # With the target on the flange the same mapping applies; OpenCV's "cam" is then the object
    # and its "world" the camera: world2cam = T_object_cam = B_s^-1, base2gripper = A_s^-1,
    # base2world = T_cam_world = Z^-1, gripper2cam = T_object_tcp = X^-1.
    A, B, _, _, _ = noisy(2)
    base2world, gripper2cam = cv_robot_world(geo.invert_transform(B), geo.invert_transform(A), method)
    Xe, Ze = solve_ax_zb(A, B, method)
    assert_cv(Xe, geo.invert_transform(gripper2cam), f"{method} T_tcp_object")
    assert_cv(Ze, geo.invert_transform(base2world), f"{method} T_world_cam")


# --------------------------------------------------------------------------------------------
# 4. degenerate motions and bad input
# --------------------------------------------------------------------------------------------

def test_check_motion_accepts_good_stations():
    A, B, _, _, _ = noisy(0)
    assert check_motion(A, B) is None
    # the stations pass for the right reason: the relative rotations (angles and axes computed
    # here independently) clear both thresholds, and each test refuses them just past its margin
    i, j = np.triu_indices(len(A), 1)
    rel = geo.rotvec_from_matrix(np.swapaxes(A[i, :3, :3], 1, 2) @ A[j, :3, :3])
    angle = np.degrees(np.linalg.norm(rel, axis=1))
    assert angle.max() > 2.0
    axes = rel[angle >= 2.0] / np.linalg.norm(rel[angle >= 2.0], axis=1, keepdims=True)
    common = np.linalg.eigh(axes.T @ axes)[1][:, -1]
    spread = np.degrees(np.arccos(np.clip(np.abs(axes @ common), 0.0, 1.0))).max()
    assert spread > 2.0
    with pytest.raises(DegenerateMotionError, match="too little rotation"):
        check_motion(A, B, min_rotation_deg=1.001 * angle.max())
    with pytest.raises(DegenerateMotionError, match="the axes of the 1 relative robot rotations"):
        check_motion(A, B, min_rotation_deg=0.999 * angle.max())      # one axis left: parallel to itself
    assert check_motion(A, B, parallel_tol_deg=0.999 * spread) is None
    with pytest.raises(DegenerateMotionError, match="rotation axes are parallel"):
        check_motion(A, B, parallel_tol_deg=1.001 * spread)


def test_two_stations_are_too_few():
    A, B, _, _, _ = make_stations(0)
    with pytest.raises(DegenerateMotionError, match="too few stations: 2 given, at least 3"):
        check_motion(A[:2], B[:2])


def test_rotations_about_one_axis_are_degenerate():
    rng = np.random.default_rng(3)
    _, _, X, Z, _ = make_stations(0)
    axis = np.array([0.3, -0.2, 0.9]) / np.linalg.norm([0.3, -0.2, 0.9])
    R0 = _rotations(rng, 20, 40, 1)[0]
    A = geo.transform_from_Rt(geo.matrix_from_rotvec(np.radians(rng.uniform(-60, 60, (8, 1))) * axis) @ R0,
                              rng.uniform(-300, 300, (8, 3)))
    B = geo.invert_transform(Z) @ A @ X
    with pytest.raises(DegenerateMotionError, match="all rotation axes are parallel.*rotate the robot "
                                                    "about at least two different axes"):
        check_motion(A, B)
    # a robot-sized wobble (0.01 deg) keeps the axes within the tolerance: still degenerate; one
    # station turned about a clearly different axis is not
    wobble = geo.matrix_from_rotvec(rng.normal(size=(8, 3)) * np.radians(0.01))
    with pytest.raises(DegenerateMotionError, match="parallel"):
        check_motion(geo.transform_from_Rt(A[:, :3, :3] @ wobble, A[:, :3, 3]), B)
    A2 = A.copy()
    A2[-1, :3, :3] = geo.matrix_from_rotvec([0.5, 0.0, 0.0]) @ A[-1, :3, :3]
    check_motion(A2, B)


def test_too_little_rotation():
    rng = np.random.default_rng(4)
    A, B, _, _, _ = make_stations(0)
    A = geo.transform_from_Rt(A[0, :3, :3] @ _rotations(rng, 0.0, 0.8, len(A)), A[:, :3, 3])
    with pytest.raises(DegenerateMotionError, match=r"too little rotation: the largest relative robot "
                                                    r"rotation is 1(\.\d+)? deg; at least 2 deg is needed"):
        check_motion(A, B)
    check_motion(A, B, min_rotation_deg=0.5, parallel_tol_deg=0.0)  # the threshold is a parameter
    pure_translation = geo.transform_from_Rt(np.broadcast_to(A[0, :3, :3], (3, 3, 3)), A[:3, :3, 3])
    with pytest.raises(DegenerateMotionError, match="rotation is 0 deg; at least 0.5 deg is needed"):
        check_motion(pure_translation, B[:3], min_rotation_deg=0.5)


@pytest.mark.parametrize("bad, message", [("nan", "non-finite"), ("scaled", "not a proper rotation"),
                                          ("row", "last row")])
@pytest.mark.parametrize("which", ["A", "B"])
def test_non_rigid_or_non_finite_matrices_are_refused(bad, message, which):
    A, B, _, _, _ = make_stations(0)
    T = (A if which == "A" else B).copy()
    if bad == "nan":
        T[4, 0, 3] = np.nan
    elif bad == "scaled":
        T[4, :3, :3] *= 1.01
    else:
        T[4, 3, 0] = 0.5
    args = (T, B) if which == "A" else (A, T)
    with pytest.raises(DegenerateMotionError, match=rf"{which}\[4\].*{message}.*station 4"):
        check_motion(*args)


def test_shape_errors_are_value_errors():
    A, B, _, _, _ = make_stations(0)
    with pytest.raises(ValueError, match=r"shape \(n, 4, 4\)"):
        check_motion(A[:, :3], B)
    with pytest.raises(ValueError, match="same number of stations"):
        check_motion(A, B[:-1])


@pytest.mark.parametrize("method", AX_XB_METHODS + AX_ZB_METHODS)
def test_solvers_check_the_motion_first(method, monkeypatch):
    A, B, _, _, _ = make_stations(0)
    with pytest.raises(DegenerateMotionError, match="too few stations"):
        solve_closed_form(A[:2], B[:2], method)
    calls = []

    class Stop(Exception):
        pass

    def spy(*args, **kwargs):
        calls.append(args)
        raise Stop

    monkeypatch.setattr(cf, "check_motion", spy)
    solver = solve_ax_xb if method in AX_XB_METHODS else solve_ax_zb
    with pytest.raises(Stop):
        solver(A, B, method)
    assert len(calls) == 1 and calls[0][0] is A and calls[0][1] is B


def test_tsai_refuses_when_too_few_pairs_have_usable_rotations():
    # relative rotations of 2-10 deg pass check_motion but are all below Tsai's (and OpenCV's)
    # 17.3 deg limit; the other methods still solve the (noise-free) problem exactly
    rng = np.random.default_rng(5)
    A, _, X, Z, scene = make_stations(0)
    A = geo.transform_from_Rt(A[0, :3, :3] @ _rotations(rng, 2, 5, len(A)), A[:, :3, 3])
    B = geo.invert_transform(Z) @ A @ X
    check_motion(A, B)
    with pytest.raises(DegenerateMotionError, match=r"tsai uses only station pairs whose relative "
                                                    r"rotation is between 17\.2\d* and 116\.\d+ deg"):
        solve_ax_xb(A, B, "tsai")
    assert_truth(solve_ax_xb(A, B, "park")[0], X, scene, "park")


def test_unknown_method_names_the_valid_ones():
    A, B, _, _, _ = make_stations(0)
    with pytest.raises(ValueError, match="tsai, park, horaud, andreff, daniilidis, shah, li"):
        solve_closed_form(A, B, "kabsch")
    with pytest.raises(ValueError, match="valid names: tsai, park, horaud, andreff, daniilidis$"):
        solve_ax_xb(A, B, "shah")
    with pytest.raises(ValueError, match="valid names: shah, li$"):
        solve_ax_zb(A, B, "park")
    assert AX_XB_METHODS == ("tsai", "park", "horaud", "andreff", "daniilidis")
    assert AX_ZB_METHODS == ("shah", "li")
    np.testing.assert_allclose(solve_closed_form(A, B, "PARK")[0], solve_ax_xb(A, B)[0])
