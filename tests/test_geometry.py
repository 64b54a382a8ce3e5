"""Rotations, poses, homographies, RQ and averaging: conventions and inverses."""

import re

import numpy as np
import pytest
from scipy.linalg import expm

from rigcal import geometry as geo
from rigcal.errors import InputError, RigcalError

RNG = np.random.default_rng(7)


def random_rotvecs(n, max_angle=np.pi):
    axis = RNG.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return axis * RNG.uniform(0, max_angle, (n, 1))


def test_rotvec_matrix_round_trip_including_small_angles():
    r = np.concatenate([random_rotvecs(200), random_rotvecs(20, 1e-9)])
    R = geo.matrix_from_rotvec(r)
    np.testing.assert_allclose(np.swapaxes(R, 1, 2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(geo.rotvec_from_matrix(R), r, rtol=0, atol=1e-12)
    np.testing.assert_allclose(geo.matrix_from_rotvec(geo.rotvec_from_matrix(R)), R, rtol=0, atol=1e-12)


def near_pi_rotvecs():
    """Rotation vectors of angle pi - delta, delta log-uniform in [1e-6, 1e-2] and its two ends, and pi."""
    axis = RNG.normal(size=(212, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    delta = np.r_[10.0 ** RNG.uniform(-6, -2, 200), 1e-6, 1e-6, 1e-2, 1e-2, np.zeros(8)]
    # exactly pi about the frame axes too (the log's branch cut: R symmetric, sin = 0)
    axis[-3:] = np.eye(3)
    return axis * (np.pi - delta)[:, None], delta


def test_rotvec_matrix_quaternion_round_trips_near_pi():
    """Near pi the log loses the axis through sin(theta) -> 0: every route must still invert exactly.

    Below pi the rotation vector is unique; at pi r and -r are the same rotation (and q and -q).
    A log taken through sin(theta) alone errs by ~eps / delta in the axis (1e-10 at delta = 1e-6).
    """
    r, delta = near_pi_rotvecs()
    below, at_pi = delta > 0, delta == 0
    angle = np.linalg.norm(r, axis=1)
    assert np.all(np.pi - angle[below] >= 1e-6 * (1 - 1e-9)) and np.all(np.pi - angle[below] <= 1e-2 * (1 + 1e-9))
    np.testing.assert_allclose(angle[at_pi], np.pi, rtol=0, atol=1e-15)
    assert np.all(angle[-3:] == np.pi)

    def same_up_to_sign(a, b, tol):
        err = np.minimum(np.abs(a - b).max(axis=-1), np.abs(a + b).max(axis=-1))
        assert err.max() < tol, err.max()

    R = geo.matrix_from_rotvec(r)
    np.testing.assert_allclose(geo.rotation_angle(R), angle, rtol=0, atol=1e-12)
    # rotation vector -> matrix -> rotation vector
    back = geo.rotvec_from_matrix(R)
    np.testing.assert_allclose(back[below], r[below], rtol=0, atol=1e-12)
    same_up_to_sign(back[at_pi], r[at_pi], 1e-12)
    np.testing.assert_allclose(np.linalg.norm(back, axis=1), angle, rtol=0, atol=1e-12)
    np.testing.assert_allclose(geo.matrix_from_rotvec(back), R, rtol=0, atol=1e-12)
    # rotation vector -> quaternion -> rotation vector / matrix
    q = geo.quaternion_from_rotvec(r)
    np.testing.assert_allclose(q[:, 0], np.cos(angle / 2), rtol=0, atol=1e-15)
    np.testing.assert_allclose(geo.rotvec_from_quaternion(q)[below], r[below], rtol=0, atol=1e-12)
    same_up_to_sign(geo.rotvec_from_quaternion(q)[at_pi], r[at_pi], 1e-12)
    np.testing.assert_allclose(geo.matrix_from_quaternion(q), R, rtol=0, atol=1e-12)
    # matrix -> quaternion -> matrix
    qm = geo.quaternion_from_matrix(R)
    assert np.all(qm[:, 0] >= 0)
    np.testing.assert_allclose(qm[below], q[below], rtol=0, atol=1e-12)
    same_up_to_sign(qm[at_pi], q[at_pi], 1e-12)
    np.testing.assert_allclose(geo.matrix_from_quaternion(qm), R, rtol=0, atol=1e-12)


def test_rotvec_is_axis_times_angle_right_handed():
    # 90 degrees about z maps x onto y
    R = geo.matrix_from_rotvec([0, 0, np.pi / 2])
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-15)


def test_quaternion_is_w_first_and_round_trips():
    q = geo.quaternion_from_rotvec([0, 0, np.pi / 2])
    np.testing.assert_allclose(q, [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)], atol=1e-15)
    R = geo.matrix_from_rotvec(random_rotvecs(100))
    np.testing.assert_allclose(geo.matrix_from_quaternion(geo.quaternion_from_matrix(R)), R, atol=1e-12)


def test_callab_euler_zyx_convention():
    rx, ry, rz = 0.3, -0.2, 1.1
    Rx = geo.matrix_from_rotvec([rx, 0, 0])
    Ry = geo.matrix_from_rotvec([0, ry, 0])
    Rz = geo.matrix_from_rotvec([0, 0, rz])
    np.testing.assert_allclose(geo.matrix_from_euler_zyx(rx, ry, rz), Rz @ Ry @ Rx, atol=1e-15)
    np.testing.assert_allclose(geo.euler_zyx_from_matrix(Rz @ Ry @ Rx), [rx, ry, rz], atol=1e-12)


def test_transform_conventions_compose_and_invert():
    T_a_b = geo.transform_from_rt(np.r_[random_rotvecs(1)[0], 1, 2, 3])
    T_b_c = geo.transform_from_rt(np.r_[random_rotvecs(1)[0], -4, 5, 0.5])
    p_c = RNG.normal(size=(5, 3))
    p_b = geo.transform_points(T_b_c, p_c)
    np.testing.assert_allclose(geo.transform_points(T_a_b @ T_b_c, p_c), geo.transform_points(T_a_b, p_b))
    np.testing.assert_allclose(geo.invert_transform(T_a_b) @ T_a_b, np.eye(4), atol=1e-14)
    np.testing.assert_allclose(geo.rt_from_transform(geo.transform_from_rt([0.1, 0.2, 0.3, 4, 5, 6])),
                               [0.1, 0.2, 0.3, 4, 5, 6], atol=1e-14)


def test_check_validators_reject_bad_input():
    with pytest.raises(ValueError, match="3x3"):
        geo.check_rotation_matrix(np.eye(4))
    with pytest.raises(ValueError, match="proper rotation"):
        geo.check_rotation_matrix(np.diag([1, 1, -1.0]))
    with pytest.raises(ValueError, match="last row"):
        T = np.eye(4)
        T[3, 0] = 1
        geo.check_transform(T)


def test_homography_dlt_recovers_exact_homography_batched_with_padding():
    H_true = np.array([[1.2, 0.1, 30], [-0.05, 0.9, 10], [1e-4, 2e-4, 1]])
    src = RNG.uniform(-100, 100, (2, 30, 2))
    h = np.concatenate([src, np.ones((2, 30, 1))], -1) @ H_true.T
    dst = h[..., :2] / h[..., 2:]
    mask = np.ones((2, 30), bool)
    mask[1, 20:] = False
    dst[1, 20:] = 1e6  # padding must be ignored
    H = geo.homography_dlt(src, dst, mask)
    np.testing.assert_allclose(H, np.broadcast_to(H_true, (2, 3, 3)), rtol=1e-8, atol=1e-10)


def test_rq_gives_upper_triangular_positive_diagonal_and_rotation():
    for _ in range(20):
        M = RNG.normal(size=(3, 3))
        K, R = geo.rq(M)
        np.testing.assert_allclose(K @ R, M, atol=1e-12)
        np.testing.assert_allclose(np.tril(K, -1), 0, atol=1e-12)
        assert np.all(np.diag(K) > 0)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_robust_average_ignores_a_bad_minority():
    T_true = geo.transform_from_rt([0.1, -0.2, 0.05, -120, 3, 2])
    noise = [geo.transform_from_rt(np.r_[RNG.normal(0, 1e-3, 3), RNG.normal(0, 0.1, 3)]) for _ in range(12)]
    Ts = [n @ T_true for n in noise]
    Ts += [geo.transform_from_rt([0.5, 0.3, -0.4, 50, -40, 30]) @ T_true,
           geo.transform_from_rt([-0.3, 0.2, 0.1, -30, 20, 90]) @ T_true]
    T_avg, w = geo.robust_average_transforms(np.stack(Ts))
    ang, dist = geo.pose_error(T_avg, T_true)
    assert ang < 2e-3 and dist < 0.2
    assert np.all(w[-2:] < 0.01 * np.median(w[:12]))


# --------------------------------------------------------------------------------------------
# shape checks at the boundary: every public function refuses a wrong shape and says what it got
# --------------------------------------------------------------------------------------------

I3, I4 = np.eye(3), np.eye(4)
SHAPE_REFUSALS = [
    (geo.hat, (np.ones(2),), "hat: v must have shape (..., 3), got (2,)"),
    (geo.matrix_from_rotvec, (np.ones(4),), "matrix_from_rotvec: r must have shape (..., 3), got (4,)"),
    (geo.rotvec_from_matrix, (I4,), "rotvec_from_matrix: R must have shape (..., 3, 3), got (4, 4)"),
    (geo.inverse_left_jacobian_so3, (np.ones(6),),
     "inverse_left_jacobian_so3: phi must have shape (..., 3), got (6,)"),
    (geo.quaternion_from_matrix, (np.ones(3),), "quaternion_from_matrix: R must have shape (..., 3, 3), got (3,)"),
    (geo.matrix_from_quaternion, (np.ones(3),), "matrix_from_quaternion: q must have shape (..., 4), got (3,)"),
    (geo.rotvec_from_quaternion, (np.ones((2, 3)),),
     "rotvec_from_quaternion: q must have shape (..., 4), got (2, 3)"),
    (geo.quaternion_from_rotvec, (np.ones(4),), "quaternion_from_rotvec: r must have shape (..., 3), got (4,)"),
    (geo.matrix_from_euler_zyx, (np.ones(2), np.ones(3), 0.0),
     "matrix_from_euler_zyx: the shapes of rx, ry, rz do not broadcast: (2,), (3,), ()"),
    (geo.euler_zyx_from_matrix, (np.ones((3, 2)),),
     "euler_zyx_from_matrix: R must have shape (..., 3, 3), got (3, 2)"),
    (geo.rotation_angle, (np.ones((5, 3)),), "rotation_angle: R must have shape (..., 3, 3), got (5, 3)"),
    (geo.transform_from_rt, (np.ones(3),), "transform_from_rt: rt must have shape (..., 6), got (3,)"),
    (geo.rt_from_transform, (I3,), "rt_from_transform: T must have shape (..., 4, 4), got (3, 3)"),
    (geo.transform_from_Rt, (I3, np.ones(4)), "transform_from_Rt: t must have shape (..., 3), got (4,)"),
    (geo.transform_from_Rt, (np.ones((2, 3, 3)), np.ones((3, 3))),
     "transform_from_Rt: the batch shapes of R (2, 3, 3) and t (3, 3) do not broadcast"),
    (geo.invert_transform, (I3,), "invert_transform: T_a_b must have shape (..., 4, 4), got (3, 3)"),
    (geo.transform_points, (I4, np.ones((5, 2))), "transform_points: p_b must have shape (..., 3), got (5, 2)"),
    (geo.pose_error, (I4, I3), "pose_error: T_b must have shape (..., 4, 4), got (3, 3)"),
    (geo.perturb_pose, (I4, np.ones(3)), "perturb_pose: xi must have shape (..., 6), got (3,)"),
    (geo.twist_of_perturbation, (I3,), "twist_of_perturbation: T must have shape (..., 4, 4), got (3, 3)"),
    (geo.adjoint, (np.ones((4, 3)),), "adjoint: T must have shape (..., 4, 4), got (4, 3)"),
    (geo.dx_inverse_pose, (I3,), "dx_inverse_pose: T must have shape (..., 4, 4), got (3, 3)"),
    (geo.pose_error_vector, (I3, I4), "pose_error_vector: T_meas must have shape (..., 4, 4), got (3, 3)"),
    (geo.dx_error_vector, (np.ones(3),), "dx_error_vector: e must have shape (..., 6), got (3,)"),
    (geo.chain_left_rotation, (np.ones(3), np.ones(3)), "chain_left_rotation: J must have shape (..., k, 3), got (3,)"),
    (geo.chain_left_rotation, (np.ones((5, 2, 3)), np.ones((5, 2))),
     "chain_left_rotation: q must have shape (..., 3), got (5, 2)"),
    (geo.average_rotations, (I3,), "average_rotations: R must have shape (n, 3, 3), got (3, 3)"),
    (geo.average_rotations, (np.stack([I3, I3]), np.ones(3)),
     "average_rotations: weights must have shape (2,), got (3,)"),
    (geo.robust_average_transforms, (I4,), "robust_average_transforms: T must have shape (n, 4, 4), got (4, 4)"),
    (geo.homography_dlt, (np.ones((5, 2)), np.ones((4, 2))),
     "homography_dlt: src and dst must have one shape (..., N, 2), got (5, 2) and (4, 2)"),
    (geo.homography_dlt, (np.ones((5, 3)), np.ones((5, 3))),
     "homography_dlt: src must have shape (..., 2), got (5, 3)"),
    (geo.homography_dlt, (np.ones((5, 2)), np.ones((5, 2)), np.ones(4, bool)),
     "homography_dlt: mask must have shape (5,) (one flag per point), got (4,)"),
    (geo.rq, (np.ones((2, 3, 3)),), "rq: M must have shape (3, 3), got (2, 3, 3)"),
    (geo.check_transform, (np.stack([I4, I4]), 1e-6, "X0", 0),
     "X0 must be a 4x4 transform: shape (4, 4), got (2, 4, 4)"),
    (geo.check_transform, (I4, 1e-6, "A", 1), "A must be a 4x4 transform: shape (n, 4, 4), got (4, 4)"),
    (geo.check_rotation_matrix, (I4,), "R must be a 3x3 rotation matrix: shape (..., 3, 3), got (4, 4)"),
    (geo.matrix_from_rotvec, (["a", "b", "c"],),
     "matrix_from_rotvec: r must be an array of numbers with shape (..., 3)"),
]


@pytest.mark.parametrize("func, args, message", SHAPE_REFUSALS,
                         ids=[f"{f.__name__}-{i}" for i, (f, _, _) in enumerate(SHAPE_REFUSALS)])
def test_public_functions_refuse_wrong_shapes_and_say_what_they_got(func, args, message):
    with pytest.raises(InputError, match=re.escape(message)) as info:
        func(*args)
    assert isinstance(info.value, ValueError) and isinstance(info.value, RigcalError)


def test_batched_checks_name_the_first_bad_element():
    T = np.stack([np.eye(4)] * 5)
    T[3, 0, 3] = np.nan
    with pytest.raises(InputError, match=re.escape("A (robot poses)[3] has non-finite values")):
        geo.check_transform(T, name="A (robot poses)", leading=1)
    T[3, 0, 3] = 0.0
    T[2, :3, :3] *= 1.1
    with pytest.raises(InputError, match=re.escape("B[2]: not a proper rotation matrix (orthonormality error 2.1")):
        geo.check_transform(T, name="B")
    R = np.stack([np.eye(3), np.diag([1.0, 1.0, -1.0])])
    with pytest.raises(InputError, match=re.escape("element [1]: not a proper rotation matrix") + ".*det -1"):
        geo.check_rotation_matrix(R)
    # a good stack passes and comes back as the same values
    np.testing.assert_array_equal(geo.check_transform(np.stack([np.eye(4)] * 2), leading=1), np.stack([np.eye(4)] * 2))


# --------------------------------------------------------------------------------------------
# the SE(3) helpers: perturbation, twist, adjoint, inverse and pose error, against their definitions
# --------------------------------------------------------------------------------------------

def hat6(xi):
    """4x4 ``hat(a, b) = [[ [a]x, b ], [0, 0]]`` of twists (..., 6)."""
    xi = np.asarray(xi, float)
    H = np.zeros(xi.shape[:-1] + (4, 4))
    H[..., :3, :3] = geo.hat(xi[..., :3])
    H[..., :3, 3] = xi[..., 3:]
    return H


def random_poses(n, scale=100.0):
    return geo.transform_from_rt(np.c_[random_rotvecs(n), RNG.normal(0, scale, (n, 3))])


def test_hat_is_the_cross_product_and_batched():
    v, u = RNG.normal(size=(2, 7, 3))
    np.testing.assert_allclose(geo.hat(v) @ u[..., None], np.cross(v, u)[..., None], atol=1e-14)
    np.testing.assert_array_equal(geo.hat(v), -np.swapaxes(geo.hat(v), 1, 2))


def test_perturb_pose_is_the_left_perturbation_and_matches_its_twist():
    T = random_poses(6)
    xi = RNG.normal(size=(6, 6)) * np.r_[0.3, 0.3, 0.3, 5, 5, 5]
    Tp = geo.perturb_pose(T, xi)
    np.testing.assert_allclose(Tp[:, :3, :3], geo.matrix_from_rotvec(xi[:, :3]) @ T[:, :3, :3], atol=1e-14)
    np.testing.assert_allclose(Tp[:, :3, 3], T[:, :3, 3] + xi[:, 3:], atol=1e-12)
    np.testing.assert_array_equal(Tp[:, 3], np.broadcast_to([0, 0, 0, 1.0], (6, 4)))
    # first order: T <- (I + hat(P xi)) T with P = twist_of_perturbation(T); the rest is O(eps^2)
    P = geo.twist_of_perturbation(T)
    err = []
    for eps in (1e-4, 1e-5):
        lin = (np.eye(4) + hat6(np.einsum("nij,nj->ni", P, eps * xi))) @ T
        err.append(np.abs(geo.perturb_pose(T, eps * xi) - lin).max())
    # a wrong twist leaves a first-order error (~ eps |t| |w| ~ 1e-2 here): the remainder must be quadratic
    assert err[0] < 1e-7 and err[1] < 0.02 * err[0]


def test_adjoint_carries_twists_through_a_pose():
    T = random_poses(5)
    xi = RNG.normal(size=(5, 6))
    lhs = T @ hat6(xi) @ geo.invert_transform(T)
    rhs = hat6(np.einsum("nij,nj->ni", geo.adjoint(T), xi))
    np.testing.assert_allclose(lhs, rhs, atol=1e-11)


def test_dx_inverse_pose_matches_central_differences():
    T = random_poses(4)
    J = geo.dx_inverse_pose(T)
    h = 1e-6
    for k in range(6):
        d = np.zeros(6)
        d[k] = h
        Tinv = geo.invert_transform(T)
        cols = []
        for s in (1.0, -1.0):
            Ti = geo.invert_transform(geo.perturb_pose(T, s * d))
            # the perturbation (w', d') of T^-1 that gives Ti: R' = exp(w') R, t' = t + d'
            cols.append(np.c_[geo.rotvec_from_matrix(Ti[:, :3, :3] @ np.swapaxes(Tinv[:, :3, :3], 1, 2)),
                              Ti[:, :3, 3] - Tinv[:, :3, 3]])
        fd = (cols[0] - cols[1]) / (2 * h)
        np.testing.assert_allclose(fd, J[:, :, k], rtol=0, atol=1e-6 * np.abs(J).max())


def test_pose_error_vector_and_its_jacobian_up_to_near_pi():
    T_meas = random_poses(5)
    # discrepancies up to 3.1 rad, where the inverse left Jacobian is far from the identity
    turn = random_rotvecs(5, 1.0)
    turn[0] *= 3.1 / np.linalg.norm(turn[0])
    D_true = geo.transform_from_rt(np.c_[turn, RNG.normal(0, 10, (5, 3))])
    T_pred = T_meas @ D_true
    e, D = geo.pose_error_vector(T_meas, T_pred)
    np.testing.assert_allclose(D, D_true, atol=1e-10)
    np.testing.assert_allclose(e, geo.rt_from_transform(D_true), atol=1e-10)
    angle, dist = geo.pose_error(T_meas, T_pred)
    np.testing.assert_allclose(angle, np.linalg.norm(turn, axis=1), atol=1e-12)
    np.testing.assert_allclose(dist, np.linalg.norm(T_pred[:, :3, 3] - T_meas[:, :3, 3], axis=1), rtol=1e-12)
    # d e / d (left twist of D), by central differences with the exact exponential of the twist
    E = geo.dx_error_vector(e)
    h = 1e-6
    for k in range(6):
        eta = np.zeros(6)
        eta[k] = h
        ep = geo.pose_error_vector(np.eye(4), expm(hat6(eta)) @ D)[0]
        em = geo.pose_error_vector(np.eye(4), expm(hat6(-eta)) @ D)[0]
        np.testing.assert_allclose((ep - em) / (2 * h), E[:, :, k], rtol=0, atol=1e-6)


def test_inverse_left_jacobian_is_the_derivative_of_the_log():
    phi = np.r_[random_rotvecs(20, 3.1), random_rotvecs(3, 1e-6)]
    Jinv = geo.inverse_left_jacobian_so3(phi)
    R = geo.matrix_from_rotvec(phi)
    h = 1e-7
    for k in range(3):
        a = np.zeros(3)
        a[k] = h
        fd = (geo.rotvec_from_matrix(geo.matrix_from_rotvec(a) @ R)
              - geo.rotvec_from_matrix(geo.matrix_from_rotvec(-a) @ R)) / (2 * h)
        np.testing.assert_allclose(fd, Jinv[:, :, k], rtol=0, atol=1e-6)
    assert np.all(np.isfinite(geo.inverse_left_jacobian_so3(np.array([np.pi, 0.0, 0.0]))))


def test_chain_left_rotation_is_J_times_minus_hat_and_the_derivative_of_a_turned_point():
    q = RNG.normal(size=(9, 3))
    J = RNG.normal(size=(9, 2, 3))
    out = geo.chain_left_rotation(J, q)
    np.testing.assert_allclose(out, J @ -geo.hat(q), atol=1e-14)
    # f(w) = J exp([w]x) q: d f / d w at 0
    h = 1e-7
    for k in range(3):
        w = np.zeros(3)
        w[k] = h
        fp = np.einsum("nij,nj->ni", J, q @ geo.matrix_from_rotvec(w).T)
        fm = np.einsum("nij,nj->ni", J, q @ geo.matrix_from_rotvec(-w).T)
        np.testing.assert_allclose((fp - fm) / (2 * h), out[:, :, k], rtol=0, atol=1e-7)


def test_homography_needs_four_points_per_set():
    src = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    with pytest.raises(ValueError, match="a homography needs at least 4 points, got 2"):
        geo.homography_dlt(src[:2], src[:2])
    batch = np.stack([src, src])
    mask = np.array([[True] * 4, [True, True, True, False]])
    with pytest.raises(ValueError, match=r"at least 4 points, got 3 \(set \(1,\)\)"):
        geo.homography_dlt(batch, batch, mask)

