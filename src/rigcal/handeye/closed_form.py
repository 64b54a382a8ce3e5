r"""Closed-form hand-eye solvers for :math:`A_s X = Z B_s` (and its two-station form AX = XB).

Conventions (DESIGN.md section 2): ``T_a_b`` (4x4) maps points of frame ``b`` into frame ``a``.
For every station ``s`` the robot reading ``A_s`` and the camera measurement ``B_s`` satisfy

.. math::  A_s X = Z B_s

* **eye-in-hand** (camera on the flange): ``A_s = T_world_tcp_s`` (OpenCV "gripper2base"),
  ``X = T_tcp_cam`` (OpenCV "cam2gripper"), ``Z = T_world_object`` and
  ``B_s = T_object_cam_s``, the inverse of the camera's target pose ``T_cam_object_s``
  (OpenCV "target2cam");
* **eye-to-hand** (target on the flange, camera fixed): ``A_s = T_world_tcp_s``,
  ``X = T_tcp_object``, ``Z = T_world_cam`` and ``B_s = T_cam_object_s``.

The same functions solve both set-ups; only the meaning of ``B_s``, ``X`` and ``Z`` changes.

Two stations ``i < j`` give one relative motion.  Eliminating ``Z`` between them gives

.. math::  (A_j^{-1} A_i)\, X = X\, (B_j^{-1} B_i), \qquad  A_{ij} X = X B_{ij},

which is the classic AX = XB problem.  The AX = XB solvers use **every** station pair ``i < j``
(``n (n - 1) / 2`` motions, ``i`` the outer and ``j`` the inner index) with the motion formed as
``A_j^-1 A_i`` and ``B_j^-1 B_i``: exactly the pairs, order and orientation that
``cv2.calibrateHandEye`` uses (its ``Hgij = Hg_j^-1 Hg_i`` and ``Hcij = Hc_j Hc_i^-1`` with
``Hg = A``, ``Hc = B^-1``), so that the estimators are identical, not merely equivalent (Tsai
also keeps only OpenCV's pairs with usable rotations, see :func:`solve_ax_xb`).  ``Z`` follows
from ``Z = A_s X B_s^-1`` averaged over the stations.

The AX = ZB (robot-world/hand-eye) solvers follow the papers' (and OpenCV's) formulation
:math:`A'_s X' = Z' B'_s` in which ``A'_s`` is the camera's measurement "world to camera" and
``B'_s`` the robot's "base to gripper": ``A'_s = B_s^-1``, ``B'_s = A_s^-1``, ``X' = Z^-1`` and
``Z' = X^-1``.  (Inverting both sides of ``A X = Z B`` gives exactly this.)  The rotation
estimates of Shah do not depend on which of the two forms is written, its least-squares
translations and Li's joint rotation/translation system do, so the papers' form is kept.

Each method is the closed-form (linear) estimator of its paper; none iterates.  For noise-free
data all of them return the exact solution; under noise they weight the equations differently
and differ at the noise level.  A nonlinear refinement belongs elsewhere.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rigcal.errors import DegenerateDataError, InputError
from rigcal.geometry import (
    Array,
    average_rotations,
    check_transform,
    hat,
    invert_transform,
    matrix_from_quaternion,
    quaternion_from_matrix,
    rotation_angle,
    rotvec_from_matrix,
    transform_from_Rt,
)

AX_XB_METHODS = ("tsai", "park", "horaud", "andreff", "daniilidis")
AX_ZB_METHODS = ("shah", "li")

__all__ = ["AX_XB_METHODS", "AX_ZB_METHODS", "DegenerateMotionError", "check_motion", "solve_ax_xb",
           "solve_ax_zb", "solve_closed_form"]


class DegenerateMotionError(DegenerateDataError):
    """The stations do not determine the hand-eye transforms; the message says why."""


# --------------------------------------------------------------------------------------------
# input validation and motion degeneracy
# --------------------------------------------------------------------------------------------

def _check_stack(T: ArrayLike, name: str) -> Array:
    """``T`` as an ``(n, 4, 4)`` float array of finite rigid transforms (named in the errors)."""
    T = np.asarray(T, dtype=float)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise InputError(f"{name} must be a stack of 4x4 transforms with shape (n, 4, 4), got {T.shape}")
    try:
        check_transform(T, name=name)
    except ValueError:
        for s in range(len(T)):  # only on failure: name the first bad station
            try:
                check_transform(T[s], name=f"{name}[{s}]")
            except ValueError as e:
                raise DegenerateMotionError(f"{e} (station {s} is not a finite rigid transform)") from None
        raise  # pragma: no cover  (the batch failed, so one station fails)
    return T


def check_motion(A: ArrayLike, B: ArrayLike, min_rotation_deg: float = 2.0,
                 parallel_tol_deg: float = 2.0) -> None:
    r"""Refuse station sets from which the hand-eye transforms cannot be determined.

    Parameters
    ----------
    A, B : array_like, shape (n, 4, 4)
        Robot readings ``A_s = T_world_tcp_s`` and camera measurements ``B_s`` (see the module
        docstring); both must be finite rigid transforms (:func:`rigcal.geometry.check_transform`).
    min_rotation_deg : float
        A relative robot rotation smaller than this carries no usable rotation information.
    parallel_tol_deg : float
        Rotation axes closer than this to one common axis count as parallel.

    Raises
    ------
    ValueError
        ``A`` or ``B`` is not an ``(n, 4, 4)`` stack, or their station counts differ.
    DegenerateMotionError
        * a matrix is non-finite or not rigid;
        * fewer than 3 stations (AX = XB needs two motions, i.e. three stations);
        * every relative robot rotation :math:`R_{A_i}^T R_{A_j}` (``i < j``) is smaller than
          ``min_rotation_deg`` (the rotation of X is then undetermined);
        * the rotation axes of all relative robot rotations of at least ``min_rotation_deg``
          (the axes of :math:`A_i^{-1} A_j`, in the flange frame, as undirected lines) deviate by
          at most ``parallel_tol_deg`` from their common principal direction: a rotation of X
          about that axis, and the translation of X along it, are then unobservable (two
          motions with non-parallel axes are needed: Tsai & Lenz 1989; Park & Martin 1994).

    Notes
    -----
    The common direction is the principal eigenvector of :math:`\sum_k a_k a_k^T` over the unit
    axes :math:`a_k`; the test costs :math:`O(n^2)` for ``n`` stations.
    """
    A = _check_stack(A, "A")
    B = _check_stack(B, "B")
    n = len(A)
    if len(B) != n:
        raise InputError(f"A and B must have the same number of stations, got {n} and {len(B)}")
    if n < 3:
        raise DegenerateMotionError(
            f"too few stations: {n} given, at least 3 are needed (two relative motions with "
            "different rotation axes)")
    R = A[:, :3, :3]
    i, j = np.triu_indices(n, 1)
    angle = np.degrees(rotation_angle(np.swapaxes(R[i], -1, -2) @ R[j]))     # of every relative motion
    largest = float(angle.max())
    if largest < min_rotation_deg:
        raise DegenerateMotionError(
            f"too little rotation: the largest relative robot rotation is {largest:.3g} deg; "
            f"at least {min_rotation_deg:g} deg is needed")
    keep = angle >= min_rotation_deg
    r = rotvec_from_matrix(np.swapaxes(R[i[keep]], 1, 2) @ R[j[keep]])
    axes = r / np.linalg.norm(r, axis=1, keepdims=True)
    _, vecs = np.linalg.eigh(axes.T @ axes)
    common = vecs[:, -1]
    deviation = np.degrees(np.arccos(np.clip(np.abs(axes @ common), 0.0, 1.0)))
    spread = float(deviation.max())
    if spread <= parallel_tol_deg:
        raise DegenerateMotionError(
            f"all rotation axes are parallel within {parallel_tol_deg:g} deg (the axes of the "
            f"{int(keep.sum())} relative robot rotations of at least {min_rotation_deg:g} deg deviate "
            f"at most {spread:.3g} deg from one common axis, about which the hand-eye rotation is "
            "unobservable): rotate the robot about at least two different axes")


# --------------------------------------------------------------------------------------------
# small algebra helpers (batched)
# --------------------------------------------------------------------------------------------

def _pair_motions(A: Array, B: Array) -> tuple[Array, Array]:
    """Relative motions ``A_j^-1 A_i`` and ``B_j^-1 B_i`` of all pairs ``i < j``, (K, 4, 4) each."""
    i, j = np.triu_indices(len(A), 1)  # i outer, j inner: OpenCV's loop order
    return invert_transform(A[j]) @ A[i], invert_transform(B[j]) @ B[i]


def _kron(P: Array, Q: Array) -> Array:
    """Batched Kronecker product ``(..., a, b) x (..., c, d) -> (..., a c, b d)``."""
    K = np.einsum("...ij,...kl->...ikjl", P, Q)
    s = K.shape
    return K.reshape(s[:-4] + (s[-4] * s[-3], s[-2] * s[-1]))


def _lstsq(M: Array, y: Array) -> Array:
    """Minimum-norm least-squares solution of ``M x = y`` (SVD based)."""
    return np.linalg.lstsq(M, y, rcond=None)[0]


def _quat_left(q: Array) -> Array:
    """``Q(q)`` with ``q * p == Q(q) @ p`` (Hamilton product, w-first), (..., 4) -> (..., 4, 4)."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([w, -x, -y, -z, x, w, -z, y, y, z, w, -x, z, -y, x, w],
                    axis=-1).reshape(q.shape[:-1] + (4, 4))


def _quat_right(q: Array) -> Array:
    """``W(q)`` with ``p * q == W(q) @ p`` (Hamilton product, w-first), (..., 4) -> (..., 4, 4)."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([w, -x, -y, -z, x, w, z, -y, y, -z, w, x, z, y, -x, w],
                    axis=-1).reshape(q.shape[:-1] + (4, 4))


def _nearest_rotation(M: Array) -> Array:
    r"""Rotation nearest (Frobenius) to ``M`` after making its determinant positive.

    ``M`` is first scaled by :math:`\operatorname{sign}(\det M) / |\det M|^{1/3}` (Andreff et al.
    2001, eq. 15), which undoes the overall sign ambiguity of a null-space or singular vector,
    then projected with the SVD :math:`M = U S V^T \mapsto U \operatorname{diag}(1, 1, \det U V^T) V^T`.
    """
    det = np.linalg.det(M)
    if not np.isfinite(det) or abs(det) < 1e-12 * max(np.abs(M).max(), 1e-300) ** 3:
        raise DegenerateMotionError("the linear system gives a singular rotation block: the motions "
                                    "do not determine the rotation")
    U, _, Vt = np.linalg.svd(np.sign(det) * M)
    return U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt


def _translation_from_rotation(Ra: Array, ta: Array, tb: Array, R: Array) -> Array:
    r"""Least-squares ``t`` of :math:`(I - R_{A_{ij}})\, t = t_{A_{ij}} - R\, t_{B_{ij}}` over all pairs.

    The translation rows of :math:`A_{ij} X = X B_{ij}` once the rotation ``R`` of X is fixed
    (Tsai & Lenz 1989 eq. 15; Park & Martin 1994; Horaud & Dornaika 1995).
    """
    C = (np.eye(3) - Ra).reshape(-1, 3)
    d = (ta - tb @ R.T).reshape(-1)
    return _lstsq(C, d)


# --------------------------------------------------------------------------------------------
# AX = XB methods: each takes the pair motions (K, 4, 4) and returns X (4, 4)
# --------------------------------------------------------------------------------------------

# Tsai: the motions used are those of OpenCV (5.1, the release tested): both |P_A| and |P_B|,
# |P| = 2 sin(theta / 2), within [0.3, 1.7], i.e. rotations of about 17.25 to 116.4 deg.  Small
# rotations carry little information about the axis (Tsai & Lenz 1989 analyse the error against
# the rotation angle); the upper limit keeps OpenCV away from 120 deg, beyond which its
# quaternion sign (chosen per matrix) could disagree between the two motions of a pair.  rigcal
# keeps both limits so that its Tsai is OpenCV's.
TSAI_MIN_P = 0.3
TSAI_MAX_P = 1.7


def _tsai(Ma: Array, Mb: Array) -> Array:
    Ra, Rb = Ma[:, :3, :3], Mb[:, :3, :3]
    # modified Rodrigues vectors P = 2 sin(theta / 2) n (quaternion vector parts, w >= 0)
    pa = 2.0 * quaternion_from_matrix(Ra)[:, 1:]
    pb = 2.0 * quaternion_from_matrix(Rb)[:, 1:]
    na, nb = np.linalg.norm(pa, axis=1), np.linalg.norm(pb, axis=1)
    keep = (na >= TSAI_MIN_P) & (nb >= TSAI_MIN_P) & (na <= TSAI_MAX_P) & (nb <= TSAI_MAX_P)
    if keep.sum() < 2:
        lo, hi = (np.degrees(2.0 * np.arcsin(p / 2.0)) for p in (TSAI_MIN_P, TSAI_MAX_P))
        raise DegenerateMotionError(
            f"tsai uses only station pairs whose relative rotation is between {lo:.4g} and {hi:.4g} deg "
            f"(robot and camera); {int(keep.sum())} of {len(keep)} pairs qualify and at least 2 are "
            "needed: add stations with larger rotations or use another method")
    Ma, Mb, Ra, pa, pb = Ma[keep], Mb[keep], Ra[keep], pa[keep], pb[keep]
    # [P_a + P_b]x P' = P_b - P_a  (eq. 12), P' = P_X / (2 cos(theta_X / 2))
    p = _lstsq(hat(pa + pb).reshape(-1, 3), (pb - pa).reshape(-1))
    # P_X = 2 P' / sqrt(1 + |P'|^2) (eq. 14), i.e. the unit quaternion [1, P'] / sqrt(1 + |P'|^2)
    R = matrix_from_quaternion(np.concatenate([[1.0], p]))
    return transform_from_Rt(R, _translation_from_rotation(Ra, Ma[:, :3, 3], Mb[:, :3, 3], R))


def _park(Ma: Array, Mb: Array) -> Array:
    Ra, Rb = Ma[:, :3, :3], Mb[:, :3, :3]
    alpha, beta = rotvec_from_matrix(Ra), rotvec_from_matrix(Rb)
    M = np.einsum("ki,kj->ij", beta, alpha)  # M = sum beta alpha^T
    # Theta_X = (M^T M)^(-1/2) M^T = V U^T for M = U S V^T (the polar factor), det forced to +1
    U, _, Vt = np.linalg.svd(M)
    V = Vt.T
    R = V @ np.diag([1.0, 1.0, np.sign(np.linalg.det(V @ U.T))]) @ U.T
    return transform_from_Rt(R, _translation_from_rotation(Ra, Ma[:, :3, 3], Mb[:, :3, 3], R))


def _horaud(Ma: Array, Mb: Array) -> Array:
    Ra, Rb = Ma[:, :3, :3], Mb[:, :3, :3]
    qa, qb = quaternion_from_matrix(Ra), quaternion_from_matrix(Rb)
    # q_a * q = q * q_b  <=>  (Q(q_a) - W(q_b)) q = 0; minimise q^T [sum C^T C] q with |q| = 1
    C = _quat_left(qa) - _quat_right(qb)
    N = np.einsum("kji,kjl->il", C, C)
    _, vecs = np.linalg.eigh(N)
    R = matrix_from_quaternion(vecs[:, 0])
    return transform_from_Rt(R, _translation_from_rotation(Ra, Ma[:, :3, 3], Mb[:, :3, 3], R))


def _andreff(Ma: Array, Mb: Array) -> Array:
    Ra, Rb, ta, tb = Ma[:, :3, :3], Mb[:, :3, :3], Ma[:, :3, 3], Mb[:, :3, 3]
    K = len(Ma)
    # unknowns [vec_r(R_X) (row-major), t_X]:
    #   (I_9 - R_A (x) R_B) vec_r(R_X) = 0                 (R_A R_X R_B^T = R_X)
    #   (I_3 (x) t_B^T) vec_r(R_X) + (I_3 - R_A) t_X = t_A  (R_X t_B + t_X = R_A t_X + t_A)
    M = np.zeros((K, 12, 12))
    M[:, :9, :9] = np.eye(9) - _kron(Ra, Rb)
    M[:, 9:, :9] = _kron(np.broadcast_to(np.eye(3), (K, 3, 3)), tb[:, None, :])
    M[:, 9:, 9:] = np.eye(3) - Ra
    y = np.zeros((K, 12))
    y[:, 9:] = ta
    x = _lstsq(M.reshape(-1, 12), y.reshape(-1))
    return transform_from_Rt(_nearest_rotation(x[:9].reshape(3, 3)), x[9:])


def _dual_quaternion(M: Array) -> tuple[Array, Array]:
    """Unit dual quaternion ``(q, q')`` of rigid motions: ``q`` from R (w >= 0), ``q' = (0, t) q / 2``."""
    q = quaternion_from_matrix(M[..., :3, :3])
    t = np.concatenate([np.zeros(M.shape[:-2] + (1,)), M[..., :3, 3]], axis=-1)
    return q, 0.5 * np.einsum("...ij,...j->...i", _quat_left(t), q)


def _daniilidis(Ma: Array, Mb: Array) -> Array:
    qa, da = _dual_quaternion(Ma)
    qb, db = _dual_quaternion(Mb)
    a, b, ap, bp = qa[:, 1:], qb[:, 1:], da[:, 1:], db[:, 1:]
    K = len(Ma)
    # eq. 31: [a - b, [a + b]x, 0, 0; a' - b', [a' + b']x, a - b, [a + b]x] [q; q'] = 0
    S = np.zeros((K, 6, 8))
    S[:, :3, 0] = a - b
    S[:, :3, 1:4] = hat(a + b)
    S[:, 3:, 0] = ap - bp
    S[:, 3:, 1:4] = hat(ap + bp)
    S[:, 3:, 4] = a - b
    S[:, 3:, 5:8] = hat(a + b)
    _, _, Vt = np.linalg.svd(S.reshape(-1, 8))
    v7, v8 = Vt[6], Vt[7]  # the two smallest right singular vectors span the solutions
    u1, w1, u2, w2 = v7[:4], v7[4:], v8[:4], v8[4:]
    # x = l1 v7 + l2 v8 must satisfy q . q' = 0 (eq. 34):  l^T Q l = 0 with
    Q = np.array([[u1 @ w1, 0.5 * (u1 @ w2 + u2 @ w1)], [0.5 * (u1 @ w2 + u2 @ w1), u2 @ w2]])
    mu, E = np.linalg.eigh(Q)
    if mu[0] < 0.0 < mu[1]:  # the two null lines of an indefinite 2x2 quadratic form
        cands = [np.sqrt(mu[1]) * E[:, 0] + s * np.sqrt(-mu[0]) * E[:, 1] for s in (1.0, -1.0)]
    else:  # (noise) no exact root: the direction closest to one
        cands = [E[:, np.argmin(np.abs(mu))]]
    # of the two lines take the one with the larger rotation part (eq. 35; the other root is the
    # spurious (0, q) direction), then scale it to |q| = 1
    dq = [(l[0] * v7 + l[1] * v8) / np.linalg.norm(l) for l in cands]
    x = max(dq, key=lambda d: np.linalg.norm(d[:4]))
    x = x / np.linalg.norm(x[:4])
    q, qp = x[:4], x[4:]
    t = 2.0 * _quat_right(q * np.array([1.0, -1.0, -1.0, -1.0])) @ qp  # t = 2 q' q*
    return transform_from_Rt(matrix_from_quaternion(q), t[1:])


_AX_XB = {"tsai": _tsai, "park": _park, "horaud": _horaud, "andreff": _andreff,
          "daniilidis": _daniilidis}


# --------------------------------------------------------------------------------------------
# AX = ZB methods in the papers' form A' X' = Z' B' (A' world->camera, B' base->gripper)
# --------------------------------------------------------------------------------------------

def _shah(Ap: Array, Bp: Array) -> tuple[Array, Array]:
    Ra, Rb, ta, tb = Ap[:, :3, :3], Bp[:, :3, :3], Ap[:, :3, 3], Bp[:, :3, 3]
    # R_A R_X R_B^T = R_Z  =>  (R_B (x) R_A) vec(R_X) = vec(R_Z) (column-major vec), so vec(R_X) and
    # vec(R_Z) are the leading right and left singular vectors of K = sum_s R_B (x) R_A.
    U, _, Vt = np.linalg.svd(_kron(Rb, Ra).sum(axis=0))
    RX = _nearest_rotation(Vt[0].reshape(3, 3, order="F"))
    RZ = _nearest_rotation(U[:, 0].reshape(3, 3, order="F"))
    # translations: -R_A t_X + t_Z = t_A - R_Z t_B
    n = len(Ap)
    C = np.zeros((n, 3, 6))
    C[:, :, :3] = -Ra
    C[:, :, 3:] = np.eye(3)
    t = _lstsq(C.reshape(-1, 6), (ta - tb @ RZ.T).reshape(-1))
    return transform_from_Rt(RX, t[:3]), transform_from_Rt(RZ, t[3:])


def _li(Ap: Array, Bp: Array) -> tuple[Array, Array]:
    Ra, Rb, ta, tb = Ap[:, :3, :3], Bp[:, :3, :3], Ap[:, :3, 3], Bp[:, :3, 3]
    n = len(Ap)
    I3 = np.broadcast_to(np.eye(3), (n, 3, 3))
    # unknowns [vec_r(R_X), vec_r(R_Z), t_X, t_Z] (row-major vec), eq. 19 of Li et al.:
    #   (R_A (x) I) vec_r(R_X) - (I (x) R_B^T) vec_r(R_Z) = 0      (R_A R_X = R_Z R_B)
    #   (I (x) t_B^T) vec_r(R_Z) - R_A t_X + t_Z = t_A             (R_A t_X + t_A = R_Z t_B + t_Z)
    M = np.zeros((n, 12, 24))
    M[:, :9, :9] = _kron(Ra, I3)
    M[:, :9, 9:18] = -_kron(I3, np.swapaxes(Rb, 1, 2))
    M[:, 9:, 9:18] = _kron(I3, tb[:, None, :])
    M[:, 9:, 18:21] = -Ra
    M[:, 9:, 21:] = np.eye(3)
    y = np.zeros((n, 12))
    y[:, 9:] = ta
    x = _lstsq(M.reshape(-1, 24), y.reshape(-1))
    RX = _nearest_rotation(x[:9].reshape(3, 3))
    RZ = _nearest_rotation(x[9:18].reshape(3, 3))
    return transform_from_Rt(RX, x[18:21]), transform_from_Rt(RZ, x[21:24])


_AX_ZB = {"shah": _shah, "li": _li}


# --------------------------------------------------------------------------------------------
# public solvers
# --------------------------------------------------------------------------------------------

def _average_Z(A: Array, B: Array, X: Array) -> Array:
    """Chordal rotation mean and mean translation of ``Z_s = A_s X B_s^-1``."""
    Zs = A @ X @ invert_transform(B)
    return transform_from_Rt(average_rotations(Zs[:, :3, :3]), Zs[:, :3, 3].mean(axis=0))


def solve_ax_xb(A: ArrayLike, B: ArrayLike, method: str = "park") -> tuple[Array, Array]:
    r"""Hand-eye transform X from the relative motions :math:`A_{ij} X = X B_{ij}`, then Z.

    Parameters
    ----------
    A : array_like, shape (n, 4, 4)
        Robot readings ``T_world_tcp_s``.
    B : array_like, shape (n, 4, 4)
        Camera measurements: ``T_object_cam_s`` (eye-in-hand) or ``T_cam_object_s``
        (eye-to-hand), so that :math:`A_s X = Z B_s`.
    method : {"tsai", "park", "horaud", "andreff", "daniilidis"}
        * ``"tsai"`` -- R. Y. Tsai, R. K. Lenz, "A new technique for fully autonomous and efficient
          3D robotics hand/eye calibration", IEEE T-RA 5(3):345-358, 1989.  Linear least squares
          :math:`[P_A + P_B]_\times P' = P_B - P_A` in the modified Rodrigues vectors
          :math:`P = 2 \sin(\theta/2)\, n`, :math:`P_X = 2P'/\sqrt{1 + |P'|^2}`.
        * ``"park"`` -- F. C. Park, B. J. Martin, "Robot sensor calibration: solving AX = XB on
          the Euclidean group", IEEE T-RA 10(5):717-721, 1994.
          :math:`R_X = (M^T M)^{-1/2} M^T`, :math:`M = \sum \beta \alpha^T` with
          :math:`\alpha = \log R_A`, :math:`\beta = \log R_B` (rotation vectors).
        * ``"horaud"`` -- R. Horaud, F. Dornaika, "Hand-eye calibration", IJRR 14(3):195-210,
          1995 (the linear quaternion form): the unit quaternion minimising
          :math:`\sum |q_A q - q q_B|^2 = q^T \sum (Q(q_A) - W(q_B))^T (Q(q_A) - W(q_B))\, q`.
        * ``"andreff"`` -- N. Andreff, R. Horaud, B. Espiau, "Robot hand-eye calibration using
          structure-from-motion", IJRR 20(3):228-248, 2001: one linear least-squares system in
          :math:`(\operatorname{vec} R_X, t_X)` built with Kronecker products,
          :math:`(I_9 - R_A \otimes R_B) \operatorname{vec} R_X = 0`,
          :math:`(I_3 \otimes t_B^T) \operatorname{vec} R_X + (I - R_A) t_X = t_A`;
          :math:`R_X` is then projected onto SO(3), :math:`t_X` is kept from the joint solve.
        * ``"daniilidis"`` -- K. Daniilidis, "Hand-eye calibration using dual quaternions",
          IJRR 18(3):286-298, 1999: the unit dual quaternion of X in the 2-D null space of the
          stacked screw equations (eq. 31), fixed by :math:`q^T q' = 0` and :math:`|q| = 1`.

        Tsai, Park and Horaud solve the rotation first and the translation afterwards by
        :math:`(I - R_{A_{ij}}) t_X = t_{A_{ij}} - R_X t_{B_{ij}}` (least squares).

    Returns
    -------
    X, Z : ndarray, shape (4, 4)
        ``X`` from the method; ``Z`` the chordal rotation average
        (:func:`rigcal.geometry.average_rotations`) of :math:`A_s X B_s^{-1}` with their mean
        translation.

    Raises
    ------
    DegenerateMotionError
        From :func:`check_motion`, which runs first.
    ValueError
        An unknown method.

    Notes
    -----
    Pairs: all ``i < j`` with motions :math:`A_{ij} = A_j^{-1} A_i`, :math:`B_{ij} = B_j^{-1} B_i`
    (OpenCV's ``calibrateHandEye`` pairing, see the module docstring).  Quaternions are taken with
    ``w >= 0`` for both motions of a pair.  ``"tsai"`` uses only the pairs whose robot and camera
    rotations both have :math:`0.3 \le 2 \sin(\theta/2) \le 1.7` (about 17.3 to 116.4 deg), as
    OpenCV does, and raises :class:`DegenerateMotionError` when fewer than two qualify.

    The result equals ``cv2.calibrateHandEye(R(A), t(A), R(B^-1), t(B^-1),
    method=CALIB_HAND_EYE_<METHOD>)`` (OpenCV 5.1; its "cam2gripper" is ``X``) to
    rounding.  OpenCV's documented eye-to-hand call (``base2gripper = A^-1`` in place of
    gripper2base, ``target2cam = T_cam_object``, result "cam2base") is
    ``solve_ax_xb(inv(A), inv(B))[0]``: the same problem with the roles of X and Z swapped
    (:math:`A^{-1} Z = X B^{-1}`), whose motions are formed at the other end of the chain, so it is a
    different estimator of ``T_world_cam`` than the ``Z`` returned here (both are exact without
    noise).
    """
    key = method.lower() if isinstance(method, str) else method
    if key not in _AX_XB:
        raise InputError(f"unknown AX = XB method {method!r}; valid names: {', '.join(AX_XB_METHODS)}",
                         option="method")
    check_motion(A, B)
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    X = _AX_XB[key](*_pair_motions(A, B))
    return X, _average_Z(A, B, X)


def solve_ax_zb(A: ArrayLike, B: ArrayLike, method: str = "shah") -> tuple[Array, Array]:
    r"""Hand-eye ``X`` and robot-world ``Z`` simultaneously from :math:`A_s X = Z B_s`.

    Parameters
    ----------
    A : array_like, shape (n, 4, 4)
        Robot readings ``T_world_tcp_s``.
    B : array_like, shape (n, 4, 4)
        Camera measurements ``T_object_cam_s`` (eye-in-hand) or ``T_cam_object_s`` (eye-to-hand).
    method : {"shah", "li"}
        Both are written, as in the papers, for :math:`A'_s X' = Z' B'_s` with
        :math:`A'_s = B_s^{-1}` (world/target to camera), :math:`B'_s = A_s^{-1}` (base to
        gripper), :math:`X' = Z^{-1}`, :math:`Z' = X^{-1}`.

        * ``"shah"`` -- M. Shah, "Solving the robot-world/hand-eye calibration problem using the
          Kronecker product", J. Mechanisms Robotics 5(3):031007, 2013.
          :math:`\operatorname{vec} R_{X'}`, :math:`\operatorname{vec} R_{Z'}` are the leading right
          and left singular vectors of :math:`\sum_s R_{B'_s} \otimes R_{A'_s}` (each projected onto
          SO(3)); then the translations by least squares from
          :math:`-R_{A'_s} t_{X'} + t_{Z'} = t_{A'_s} - R_{Z'} t_{B'_s}`.
        * ``"li"`` -- A. Li, L. Wang, D. Wu, "Simultaneous robot-world and hand-eye calibration
          using dual-quaternions and Kronecker product", Int. J. Phys. Sci. 5(10):1530-1536,
          2010, the Kronecker-product linear method (their eq. 19): one least-squares system in
          :math:`(\operatorname{vec} R_{X'}, \operatorname{vec} R_{Z'}, t_{X'}, t_{Z'})`;
          rotations projected onto SO(3), translations kept from the joint solve.  The rotation
          and translation rows are not rescaled, so the weighting depends on the length unit.

    Returns
    -------
    X, Z : ndarray, shape (4, 4)
        ``X = T_tcp_cam`` and ``Z = T_world_object`` (eye-in-hand), or ``X = T_tcp_object`` and
        ``Z = T_world_cam`` (eye-to-hand).

    Raises
    ------
    DegenerateMotionError
        From :func:`check_motion`, which runs first.
    ValueError
        An unknown method.

    Notes
    -----
    The result equals ``cv2.calibrateRobotWorldHandEye(R(B^-1), t(B^-1), R(A^-1), t(A^-1),
    method=CALIB_ROBOT_WORLD_HAND_EYE_<METHOD>)`` with ``X = inv(gripper2cam)`` and
    ``Z = inv(base2world)`` (OpenCV's "world" is the target frame) to rounding.
    """
    key = method.lower() if isinstance(method, str) else method
    if key not in _AX_ZB:
        raise InputError(f"unknown AX = ZB method {method!r}; valid names: {', '.join(AX_ZB_METHODS)}",
                         option="method")
    check_motion(A, B)
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    Xp, Zp = _AX_ZB[key](invert_transform(B), invert_transform(A))
    return invert_transform(Zp), invert_transform(Xp)


def solve_closed_form(A: ArrayLike, B: ArrayLike, method: str) -> tuple[Array, Array]:
    """Dispatch to :func:`solve_ax_xb` or :func:`solve_ax_zb` by method name; returns ``(X, Z)``.

    ``method`` is one of :data:`AX_XB_METHODS` or :data:`AX_ZB_METHODS` (case-insensitive); any
    other name raises ``ValueError`` listing the valid ones.
    """
    key = method.lower() if isinstance(method, str) else method
    if key in _AX_XB:
        return solve_ax_xb(A, B, key)
    if key in _AX_ZB:
        return solve_ax_zb(A, B, key)
    raise InputError(f"unknown hand-eye method {method!r}; valid names: "
                     f"{', '.join(AX_XB_METHODS + AX_ZB_METHODS)}", option="method")
