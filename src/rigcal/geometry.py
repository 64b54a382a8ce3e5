"""Rotations, rigid poses, homographies and RQ decomposition: pure, batched array functions.

Conventions (see docs/conventions.md):

* ``T_a_b`` is a 4x4 homogeneous matrix that maps points expressed in frame ``b`` into frame ``a``:
  ``p_a = T_a_b @ p_b``.  ``T_a_b @ T_b_c == T_a_c``.
* ``rt_a_b`` is the same pose as a 6-vector ``[r (rotation vector, rad), t]`` with
  ``p_a = R(r) p_b + t``.
* Rotation vectors are axis * angle (radians); quaternions are w-first ``[w, x, y, z]``.
* CalLab's "Euler ZYX (movable frame)" is ``R = Rz(rz) @ Ry(ry) @ Rx(rx)``.

SO(3) and SE(3), the one helper set of rigcal (Stage 1, hand-eye and the analyses all use it):

* ``hat(v) = [v]x`` with ``[v]x u = v x u``; ``exp([r]x) = matrix_from_rotvec(r)`` (Rodrigues) and
  its inverse ``log = rotvec_from_matrix`` (angle in [0, pi]).
* **Perturbation convention** (docs/conventions.md): a pose ``T_a_b = (R, t)`` is moved by a
  6-vector ``xi = (w, d)`` as ``R <- exp([w]x) R``, ``t <- t + d`` (:func:`perturb_pose`): ``w`` in
  radians about the axes of the pose's *target* frame ``a``, ``d`` in length units.  Every
  covariance of a pose in rigcal (station poses, rig extrinsics, hand-eye X and Z) is that of
  ``xi``.  To first order the perturbation is the left twist ``T <- (I + hat(a, b)) T``, with
  ``hat(a, b) = [[[a]x, b], [0, 0]]`` (4x4) and ``(a, b) = (w, d + [t]x w)``
  (:func:`twist_of_perturbation`), on which the adjoint acts
  (:func:`adjoint`).  A point ``q = R x`` turned by ``w`` moves by ``-[q]x w``
  (:func:`chain_left_rotation`).
* The pose error of a prediction against a measurement is ``e = (log R_D, t_D)`` of
  ``D = T_meas^-1 T_pred`` (:func:`pose_error_vector`), in the measured frame.

Every function broadcasts over leading dimensions: a ``(..., 3)`` rotation vector gives a
``(..., 3, 3)`` matrix.  Public functions check the shapes of their array arguments (O(1)) and raise
:class:`rigcal.errors.InputError` (a ``ValueError``) that says what they got; the ``check_*``
validators below do it.  This module imports nothing of rigcal but :mod:`rigcal.errors` (a leaf).

>>> R = matrix_from_rotvec([0.0, 0.0, np.pi / 2])      # 90 deg about z maps x onto y
>>> np.round(R @ [1.0, 0.0, 0.0], 12) + 0.0
array([0., 1., 0.])
>>> np.allclose(rotvec_from_matrix(R), [0, 0, np.pi / 2])
True
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rigcal.errors import InputError

Array = NDArray[np.float64]

_EPS = 1e-12


# --------------------------------------------------------------------------------------------
# validators at the boundary
# --------------------------------------------------------------------------------------------

def _shape_spec(trailing: tuple[int, ...], leading: int | None) -> str:
    """``"(..., 3)"``, ``"(n, 4, 4)"`` or ``"(3, 3)"``: the shape a check asks for."""
    lead = ["..."] if leading is None else (["n"] if leading == 1 else [f"n{i}" for i in range(leading)])
    dims = lead + [str(d) for d in trailing]
    return "(" + ", ".join(dims) + ("," if len(dims) == 1 else "") + ")"


def check_shape(a: ArrayLike, trailing: tuple[int, ...], name: str, where: str | None = None,
                leading: int | None = None, kind: str | None = None) -> Array:
    """``a`` as a float array, after checking that its shape ends in ``trailing``.

    ``leading=None`` allows any number of leading (batch) dimensions, ``(..., *trailing)``; an int
    asks for exactly that many (``1``: a stack ``(n, *trailing)``; ``0``: ``trailing`` itself).
    Otherwise raises :class:`~rigcal.errors.InputError` naming ``where`` (the public function),
    ``name`` (the argument), what it must be (``kind``, e.g. ``"a 4x4 transform"``) and the shape
    it got.  O(1) beyond the conversion to an array.

    >>> check_shape(np.zeros((5, 3)), (3,), "points", "project").shape
    (5, 3)
    >>> check_shape(np.zeros((5, 2)), (3,), "points", "project")
    Traceback (most recent call last):
    ...
    rigcal.errors.InputError: project: points must have shape (..., 3), got (5, 2)
    """
    prefix = f"{where}: " if where else ""
    try:
        arr = np.asarray(a, dtype=float)
    except (TypeError, ValueError) as e:
        raise InputError(f"{prefix}{name} must be an array of numbers with shape "
                         f"{_shape_spec(trailing, leading)} ({e})") from None
    nd = len(trailing)
    if (arr.ndim < nd or arr.shape[arr.ndim - nd:] != trailing
            or (leading is not None and arr.ndim != nd + leading)):
        must = f"be {kind}: shape" if kind else "have shape"
        raise InputError(f"{prefix}{name} must {must} {_shape_spec(trailing, leading)}, got {arr.shape}")
    return arr


def _first_bad(bad: NDArray[np.bool_]) -> str:
    """``"[i, j]"``: the batch index of the first True of ``bad`` (``""`` for an unbatched check)."""
    if bad.ndim == 0:
        return ""
    return "[" + ", ".join(str(int(i)) for i in np.unravel_index(int(np.flatnonzero(bad)[0]), bad.shape)) + "]"


def check_rotation_matrix(R: ArrayLike, tol: float = 1e-6, name: str | None = None) -> Array:
    """Return ``R`` (..., 3, 3) as float array after checking each is a proper rotation (orthonormal, det +1).

    ``name`` (e.g. ``"R"``) starts the error message; for a stack the message names the first bad
    element, ``R[4]``.

    >>> check_rotation_matrix(np.diag([1.0, 1.0, -1.0]))
    Traceback (most recent call last):
    ...
    rigcal.errors.InputError: not a proper rotation matrix (orthonormality error 0.00e+00, det -1)
    """
    R = check_shape(R, (3, 3), name or "R", kind="a 3x3 rotation matrix")
    if R.size == 0:
        return R
    err = np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)).max(axis=(-2, -1))
    det = np.linalg.det(R)
    bad = ~(err <= tol) | (det < 0)                    # NaN is bad too
    if np.any(bad):
        i = _first_bad(bad)
        head = f"{name}{i}: " if name else (f"element {i}: " if i else "")
        raise InputError(f"{head}not a proper rotation matrix (orthonormality error {float(err[bad].flat[0]):.2e}, "
                         f"det {float(det[bad].flat[0]):.3g})")
    return R


def check_transform(T: ArrayLike, tol: float = 1e-6, name: str = "a transform", leading: int | None = None
                    ) -> Array:
    """Return ``T`` (..., 4, 4) as float array after checking each is a finite rigid transform.

    ``name`` starts the error message (e.g. ``"T_cam1_cam0"``); for a batch the message names the
    first bad element (``A[4]``).  ``leading`` as in :func:`check_shape`: ``0`` asks for one
    (4, 4) transform, ``1`` for a stack (n, 4, 4), None (default) for any batch shape.

    >>> T = np.eye(4)
    >>> T[3, 0] = 1.0
    >>> check_transform(np.stack([np.eye(4), T]), name="A")
    Traceback (most recent call last):
    ...
    rigcal.errors.InputError: A[1]: the last row of a rigid transform must be [0 0 0 1]
    """
    T = check_shape(T, (4, 4), name, leading=leading, kind="a 4x4 transform")
    finite = np.isfinite(T).all(axis=(-2, -1))
    if not np.all(finite):
        raise InputError(f"{name}{_first_bad(~finite)} has non-finite values")
    check_rotation_matrix(T[..., :3, :3], tol, name)
    row = np.abs(T[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=-1)
    if np.any(row > tol):
        raise InputError(f"{name}{_first_bad(row > tol)}: the last row of a rigid transform must be [0 0 0 1]")
    return T


# --------------------------------------------------------------------------------------------
# rotations
# --------------------------------------------------------------------------------------------

def hat(v: ArrayLike) -> Array:
    """Cross-product matrix ``[v]x`` (..., 3, 3) of vectors ``v`` (..., 3): ``[v]x @ u == cross(v, u)``.

    ``[v]x = [[0, -v_z, v_y], [v_z, 0, -v_x], [-v_y, v_x, 0]]``, the element of so(3) whose
    exponential is :func:`matrix_from_rotvec`.

    >>> hat([1.0, 2.0, 3.0]) @ [4.0, 5.0, 6.0]
    array([-3.,  6., -3.])
    """
    v = check_shape(v, (3,), "v", "hat")
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1] = -v[..., 2]
    S[..., 0, 2] = v[..., 1]
    S[..., 1, 0] = v[..., 2]
    S[..., 1, 2] = -v[..., 0]
    S[..., 2, 0] = -v[..., 1]
    S[..., 2, 1] = v[..., 0]
    return S


def matrix_from_rotvec(r: ArrayLike) -> Array:
    """``exp([r]x)``: rotation matrices (..., 3, 3) of rotation vectors ``r`` (..., 3) (axis * angle, rad).

    Rodrigues' formula ``R = I + sin(a) [k]x + (1 - cos(a)) [k]x^2`` with ``r = a k``, ``|k| = 1``;
    the Taylor series for tiny angles keeps the result smooth at ``r = 0``.  ``R`` maps points of the
    rotated frame into the reference one (``p_a = R p_b`` for ``R_a_b``).

    >>> np.round(matrix_from_rotvec([0.0, 0.0, np.pi / 2]), 12) + 0.0
    array([[ 0., -1.,  0.],
           [ 1.,  0.,  0.],
           [ 0.,  0.,  1.]])
    >>> matrix_from_rotvec(np.ones(4))
    Traceback (most recent call last):
    ...
    rigcal.errors.InputError: matrix_from_rotvec: r must have shape (..., 3), got (4,)
    """
    r = check_shape(r, (3,), "r", "matrix_from_rotvec")
    theta2 = np.sum(r * r, axis=-1)[..., None, None]
    theta = np.sqrt(theta2)
    small = theta2 < 1e-12
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    K = hat(r)
    return np.eye(3) + a * K + b * (K @ K)


#: above this angle (rad) :func:`rotvec_from_matrix` takes the quaternion route (sin(theta) -> 0 at pi)
_LOG_NEAR_PI = 3.0


def rotvec_from_matrix(R: ArrayLike) -> Array:
    """``log``: rotation vectors (..., 3) of rotation matrices (..., 3, 3); the angle is in [0, pi].

    The inverse of :func:`matrix_from_rotvec`.  With ``v = vee(R - R^T) / 2 = sin(theta) k`` and
    ``cos(theta) = (tr R - 1) / 2``, ``theta = atan2(|v|, cos(theta))`` and ``r = theta v / |v|``
    (series ``1 + theta^2 / 6`` for tiny ``|v|``).  Near pi ``|v|`` vanishes and loses the axis, so
    above 3 rad the quaternion route (Shepperd's method, :func:`quaternion_from_matrix`) takes over:
    accurate over the whole range, and several times faster than the quaternion route everywhere.

    >>> np.round(rotvec_from_matrix(matrix_from_rotvec([0.1, -0.2, 0.3])), 12)
    array([ 0.1, -0.2,  0.3])
    >>> float(np.linalg.norm(rotvec_from_matrix(np.diag([1.0, -1.0, -1.0]))))    # pi about x
    3.14159...
    """
    R = check_shape(R, (3, 3), "R", "rotvec_from_matrix")
    v = 0.5 * np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                        R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    s = np.linalg.norm(v, axis=-1)
    c = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)
    th = np.arctan2(s, c)
    tiny = s <= 1e-8
    f = np.where(tiny, 1.0 + th ** 2 / 6.0, th / np.where(tiny, 1.0, s))
    w = v * f[..., None]
    far = th > _LOG_NEAR_PI
    if np.any(far):
        w[far] = rotvec_from_quaternion(quaternion_from_matrix(R[far]))
    return w


def inverse_left_jacobian_so3(phi: ArrayLike) -> Array:
    """``J_l^-1(phi)`` (..., 3, 3) of rotation vectors ``phi`` (..., 3).

    The derivative of the log under a left perturbation:
    ``log(exp([a]x) exp([phi]x)) = phi + J_l^-1(phi) a + O(a^2)``, with
    ``J_l^-1 = I - [phi]x / 2 + (1 / theta^2 - cot(theta / 2) / (2 theta)) [phi]x^2``
    (Barfoot, "State Estimation for Robotics", 2017, eq. 7.76; finite up to 2 pi) and the series
    ``1 / 12 + theta^2 / 720`` below 1e-4 rad.

    >>> inverse_left_jacobian_so3(np.zeros(3))
    array([[1., 0., 0.],
           [0., 1., 0.],
           [0., 0., 1.]])
    """
    phi = check_shape(phi, (3,), "phi", "inverse_left_jacobian_so3")
    th = np.linalg.norm(phi, axis=-1)
    K = hat(phi)
    small = th < 1e-4
    ts = np.where(small, 1.0, th)
    c = np.where(small, 1.0 / 12.0 + th ** 2 / 720.0,
                 1.0 / ts ** 2 - np.cos(0.5 * ts) / (2.0 * ts * np.sin(0.5 * ts)))
    return np.eye(3) - 0.5 * K + c[..., None, None] * (K @ K)


def quaternion_from_matrix(R: ArrayLike) -> Array:
    """Unit quaternions ``[w, x, y, z]`` (..., 4), w >= 0, of rotation matrices (..., 3, 3).

    Shepperd's method: the largest of ``4w^2 = 1 + tr R``, ``4x^2 = 1 + R_00 - R_11 - R_22``, ... picks
    the component that divides the others, so it is accurate for every rotation.

    >>> np.round(quaternion_from_matrix(matrix_from_rotvec([0.0, 0.0, np.pi / 2])), 6)
    array([0.707107, 0.      , 0.      , 0.707107])
    """
    R = check_shape(R, (3, 3), "R", "quaternion_from_matrix")
    shape = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    tr = np.trace(R, axis1=1, axis2=2)
    # candidate squared magnitudes of 4w^2, 4x^2, 4y^2, 4z^2
    cand = np.stack([1 + tr,
                     1 + R[:, 0, 0] - R[:, 1, 1] - R[:, 2, 2],
                     1 - R[:, 0, 0] + R[:, 1, 1] - R[:, 2, 2],
                     1 - R[:, 0, 0] - R[:, 1, 1] + R[:, 2, 2]], axis=1)
    k = np.argmax(cand, axis=1)
    q = np.empty((R.shape[0], 4))
    s = np.sqrt(np.maximum(cand[np.arange(len(k)), k], _EPS)) * 2.0  # = 4 * |component|
    m = k == 0
    q[m] = np.stack([s[m] / 4, (R[m, 2, 1] - R[m, 1, 2]) / s[m], (R[m, 0, 2] - R[m, 2, 0]) / s[m],
                     (R[m, 1, 0] - R[m, 0, 1]) / s[m]], axis=1)
    m = k == 1
    q[m] = np.stack([(R[m, 2, 1] - R[m, 1, 2]) / s[m], s[m] / 4, (R[m, 0, 1] + R[m, 1, 0]) / s[m],
                     (R[m, 0, 2] + R[m, 2, 0]) / s[m]], axis=1)
    m = k == 2
    q[m] = np.stack([(R[m, 0, 2] - R[m, 2, 0]) / s[m], (R[m, 0, 1] + R[m, 1, 0]) / s[m], s[m] / 4,
                     (R[m, 1, 2] + R[m, 2, 1]) / s[m]], axis=1)
    m = k == 3
    q[m] = np.stack([(R[m, 1, 0] - R[m, 0, 1]) / s[m], (R[m, 0, 2] + R[m, 2, 0]) / s[m],
                     (R[m, 1, 2] + R[m, 2, 1]) / s[m], s[m] / 4], axis=1)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1.0
    return q.reshape(shape + (4,))


def matrix_from_quaternion(q: ArrayLike) -> Array:
    """Rotation matrices (..., 3, 3) of quaternions ``[w, x, y, z]`` (..., 4), normalised first.

    >>> np.round(matrix_from_quaternion([1.0, 0.0, 0.0, 1.0]), 12) + 0.0     # 90 deg about z
    array([[ 0., -1.,  0.],
           [ 1.,  0.,  0.],
           [ 0.,  0.,  1.]])
    """
    q = check_shape(q, (4,), "q", "matrix_from_quaternion")
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < _EPS):
        raise InputError("matrix_from_quaternion: a zero quaternion has no rotation")
    w, x, y, z = np.moveaxis(q / n, -1, 0)
    R = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                  2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                  2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1)
    return R.reshape(q.shape[:-1] + (3, 3))


def rotvec_from_quaternion(q: ArrayLike) -> Array:
    """Rotation vectors (..., 3) of unit quaternions ``[w, x, y, z]`` (..., 4); the angle is in [0, pi].

    ``r = 2 atan2(|q_v|, w) q_v / |q_v|`` after turning ``q`` to ``w >= 0``.

    >>> np.round(rotvec_from_quaternion([np.cos(0.25), 0.0, np.sin(0.25), 0.0]), 12) + 0.0
    array([0. , 0.5, 0. ])
    """
    q = check_shape(q, (4,), "q", "rotvec_from_quaternion")
    q = np.where(q[..., :1] < 0, -q, q)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    small = s < 1e-8
    scale = np.where(small, 2.0 / np.maximum(q[..., :1], _EPS), angle / np.where(small, 1.0, s))
    return v * scale


def quaternion_from_rotvec(r: ArrayLike) -> Array:
    """Unit quaternions ``[w, x, y, z]`` (..., 4) of rotation vectors (..., 3): ``(cos(a/2), sin(a/2) k)``.

    >>> np.round(quaternion_from_rotvec([0.0, 0.0, np.pi / 2]), 6)
    array([0.707107, 0.      , 0.      , 0.707107])
    """
    r = check_shape(r, (3,), "r", "quaternion_from_rotvec")
    theta = np.linalg.norm(r, axis=-1, keepdims=True)
    small = theta < 1e-8
    half = np.where(small, 0.5 - theta ** 2 / 48.0, np.sin(theta / 2) / np.where(small, 1.0, theta))
    return np.concatenate([np.cos(theta / 2), r * half], axis=-1)


def matrix_from_euler_zyx(rx: ArrayLike, ry: ArrayLike, rz: ArrayLike) -> Array:
    """CalLab's movable-frame Euler ZYX: ``R = Rz(rz) @ Ry(ry) @ Rx(rx)`` (angles in radians).

    ``rx``, ``ry``, ``rz`` are scalars or arrays that broadcast to one shape ``S``; returns (*S, 3, 3).

    >>> R = matrix_from_euler_zyx(0.0, 0.0, np.pi / 2)
    >>> np.allclose(R, matrix_from_rotvec([0.0, 0.0, np.pi / 2]))
    True
    """
    angles = [check_shape(a, (), name, "matrix_from_euler_zyx") for a, name in ((rx, "rx"), (ry, "ry"), (rz, "rz"))]
    try:
        rx, ry, rz = np.broadcast_arrays(*angles)
    except ValueError:
        raise InputError(f"matrix_from_euler_zyx: the shapes of rx, ry, rz do not broadcast: "
                         f"{', '.join(str(a.shape) for a in angles)}") from None
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    R = np.stack([cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx,
                  sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx,
                  -sy, cy * sx, cy * cx], axis=-1)
    return R.reshape(rx.shape + (3, 3))


def euler_zyx_from_matrix(R: ArrayLike) -> Array:
    """Inverse of :func:`matrix_from_euler_zyx`: ``(..., 3)`` array ``[rx, ry, rz]`` in radians.

    At gimbal lock (ry = +-pi/2) rx is set to 0 and rz absorbs the remaining rotation.
    ``R`` is (..., 3, 3).

    >>> np.round(euler_zyx_from_matrix(matrix_from_euler_zyx(0.3, -0.2, 1.1)), 12)
    array([ 0.3, -0.2,  1.1])
    """
    R = check_shape(R, (3, 3), "R", "euler_zyx_from_matrix")
    sy = -R[..., 2, 0]
    ry = np.arcsin(np.clip(sy, -1.0, 1.0))
    cy = np.sqrt(R[..., 0, 0] ** 2 + R[..., 1, 0] ** 2)
    lock = cy < 1e-9
    rx = np.where(lock, 0.0, np.arctan2(R[..., 2, 1], R[..., 2, 2]))
    rz = np.where(lock, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), np.arctan2(R[..., 1, 0], R[..., 0, 0]))
    return np.stack([rx, ry, rz], axis=-1)


def rotation_angle(R: ArrayLike) -> Array:
    """Rotation angles (...,), radians in [0, pi], of rotation matrices (..., 3, 3).

    >>> float(rotation_angle(matrix_from_rotvec([0.0, 0.3, 0.4])))
    0.5
    """
    R = check_shape(R, (3, 3), "R", "rotation_angle")
    return np.linalg.norm(rotvec_from_matrix(R), axis=-1)


# --------------------------------------------------------------------------------------------
# rigid poses
# --------------------------------------------------------------------------------------------

def transform_from_rt(rt: ArrayLike) -> Array:
    """4x4 ``T_a_b`` from ``rt_a_b = [r, t]`` (rotation vector, then translation); ``(..., 6) -> (..., 4, 4)``.

    ``p_a = R(r) p_b + t``.

    >>> transform_from_rt([0, 0, 0, 1, 2, 3])[:3, 3]
    array([1., 2., 3.])
    """
    rt = check_shape(rt, (6,), "rt", "transform_from_rt")
    T = np.zeros(rt.shape[:-1] + (4, 4))
    T[..., :3, :3] = matrix_from_rotvec(rt[..., :3])
    T[..., :3, 3] = rt[..., 3:]
    T[..., 3, 3] = 1.0
    return T


def rt_from_transform(T: ArrayLike) -> Array:
    """``rt_a_b = [r, t]`` (..., 6) of rigid transforms ``T_a_b`` (..., 4, 4); inverse of :func:`transform_from_rt`.

    >>> np.round(rt_from_transform(transform_from_rt([0.1, 0.2, 0.3, 4, 5, 6])), 12)
    array([0.1, 0.2, 0.3, 4. , 5. , 6. ])
    """
    T = check_shape(T, (4, 4), "T", "rt_from_transform")
    return np.concatenate([rotvec_from_matrix(T[..., :3, :3]), T[..., :3, 3]], axis=-1)


def transform_from_Rt(R: ArrayLike, t: ArrayLike) -> Array:
    """4x4 ``T`` (..., 4, 4) with rotation ``R`` (..., 3, 3) and translation ``t`` (..., 3); batches broadcast.

    >>> transform_from_Rt(np.eye(3), [1.0, 2.0, 3.0])
    array([[1., 0., 0., 1.],
           [0., 1., 0., 2.],
           [0., 0., 1., 3.],
           [0., 0., 0., 1.]])
    """
    R = check_shape(R, (3, 3), "R", "transform_from_Rt")
    t = check_shape(t, (3,), "t", "transform_from_Rt")
    try:
        batch = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    except ValueError:
        raise InputError(f"transform_from_Rt: the batch shapes of R {R.shape} and t {t.shape} do not "
                         "broadcast") from None
    T = np.zeros(batch + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert_transform(T_a_b: ArrayLike) -> Array:
    """``T_b_a = (R^T, -R^T t)`` (..., 4, 4) from ``T_a_b = (R, t)`` (..., 4, 4), without a general inverse.

    >>> T_a_b = transform_from_rt([0.1, 0.2, 0.3, 4, 5, 6])
    >>> np.allclose(invert_transform(T_a_b) @ T_a_b, np.eye(4))
    True
    """
    T = check_shape(T_a_b, (4, 4), "T_a_b", "invert_transform")
    R = T[..., :3, :3]
    Rt = np.swapaxes(R, -1, -2)
    return transform_from_Rt(Rt, -(Rt @ T[..., :3, 3:])[..., 0])


def transform_points(T_a_b: ArrayLike, p_b: ArrayLike) -> Array:
    """Points ``p_a = R p_b + t`` (..., N, 3) of points ``p_b`` (..., N, 3) in frame b, ``T_a_b`` (..., 4, 4).

    >>> transform_points(transform_from_rt([0, 0, np.pi / 2, 1, 0, 0]), [[1.0, 0.0, 0.0]]).round(12) + 0.0
    array([[1., 1., 0.]])
    """
    T = check_shape(T_a_b, (4, 4), "T_a_b", "transform_points")
    p = check_shape(p_b, (3,), "p_b", "transform_points")
    return p @ np.swapaxes(T[..., :3, :3], -1, -2) + T[..., None, :3, 3]


def pose_error(T_a: ArrayLike, T_b: ArrayLike) -> tuple[Array, Array]:
    """Rotation angle (rad) and translation distance (...,) between two poses (..., 4, 4) of the same frames.

    The norms of the two halves of :func:`pose_error_vector` ``(T_a, T_b)``: the angle of
    ``R_a^T R_b`` and ``|t_a - t_b|``.

    >>> angle, distance = pose_error(np.eye(4), transform_from_rt([0, 0, 0.1, 3, 4, 0]))
    >>> float(angle), float(distance)
    (0.1, 5.0)
    """
    T_a = check_shape(T_a, (4, 4), "T_a", "pose_error")
    T_b = check_shape(T_b, (4, 4), "T_b", "pose_error")
    e, _ = pose_error_vector(T_a, T_b)
    return np.linalg.norm(e[..., :3], axis=-1), np.linalg.norm(e[..., 3:], axis=-1)


# --------------------------------------------------------------------------------------------
# perturbations of poses: the left perturbation, twists, adjoints, pose errors (SE(3))
# --------------------------------------------------------------------------------------------

def perturb_pose(T: ArrayLike, xi: ArrayLike) -> Array:
    """Poses (..., 4, 4) moved by perturbations ``xi = (w, d)`` (..., 6): ``R <- exp([w]x) R``, ``t <- t + d``.

    The perturbation convention of rigcal (module docstring): ``w`` (rad) turns the pose about the
    axes of its target frame ``a`` (of ``T_a_b``), ``d`` shifts its translation.  The batch shapes of
    ``T`` and ``xi`` broadcast.

    >>> perturb_pose(np.eye(4), [0, 0, 0, 1.0, 2.0, 3.0])[:3, 3]
    array([1., 2., 3.])
    """
    T = check_shape(T, (4, 4), "T", "perturb_pose")
    xi = check_shape(xi, (6,), "xi", "perturb_pose")
    shape = np.broadcast_shapes(T.shape, xi.shape[:-1] + (4, 4))
    out = T.copy() if shape == T.shape else np.array(np.broadcast_to(T, shape))   # the copy is the result
    out[..., :3, :3] = matrix_from_rotvec(xi[..., :3]) @ out[..., :3, :3]
    out[..., :3, 3] = out[..., :3, 3] + xi[..., 3:]
    return out


def twist_of_perturbation(T: ArrayLike) -> Array:
    """(..., 6, 6) map from a perturbation ``(w, d)`` of poses ``T`` (..., 4, 4) to its left twist.

    :func:`perturb_pose` moves ``T`` to first order as ``T <- (I + hat(a, b)) T`` with the twist
    ``(a, b) = (w, d + [t]x w)``, so the map is ``[[I, 0], [[t]x, I]]``.

    >>> P = twist_of_perturbation(transform_from_rt([0, 0, 0, 1.0, 0, 0]))
    >>> P @ [0, 0, 1.0, 0, 0, 0]                     # w = z, d = 0: the twist (w, t x w)
    array([ 0.,  0.,  1.,  0., -1.,  0.])
    """
    t = check_shape(T, (4, 4), "T", "twist_of_perturbation")[..., :3, 3]
    P = np.zeros(t.shape[:-1] + (6, 6))
    P[..., :3, :3] = np.eye(3)
    P[..., 3:, 3:] = np.eye(3)
    P[..., 3:, :3] = hat(t)
    return P


def adjoint(T: ArrayLike) -> Array:
    """Adjoint (..., 6, 6) of poses ``T = (R, t)`` (..., 4, 4) acting on left twists ``(a, b)``.

    ``T hat(a, b) T^-1 = hat(R a, R b + [t]x R a)``, i.e. ``Ad(T) = [[R, 0], [[t]x R, R]]``: a twist
    expressed in T's source frame, carried into its target frame.

    >>> np.allclose(adjoint(np.eye(4)), np.eye(6))
    True
    """
    T = check_shape(T, (4, 4), "T", "adjoint")
    R, t = T[..., :3, :3], T[..., :3, 3]
    Ad = np.zeros(T.shape[:-2] + (6, 6))
    Ad[..., :3, :3] = R
    Ad[..., 3:, 3:] = R
    Ad[..., 3:, :3] = hat(t) @ R
    return Ad


def dx_inverse_pose(T: ArrayLike) -> Array:
    """(..., 6, 6) derivative of the perturbation of ``T^-1`` w.r.t. a perturbation ``(w, d)`` of ``T`` (..., 4, 4).

    With ``T = (R, t)`` perturbed as ``R <- exp([w]x) R``, ``t <- t + d``, the inverse ``(R^T, -R^T t)``
    moves, in the same convention, by ``w' = -R^T w`` and ``d' = -R^T d - R^T [t]x w``:
    ``[[-R^T, 0], [-R^T [t]x, -R^T]]``.

    >>> np.allclose(dx_inverse_pose(np.eye(4)), -np.eye(6))
    True
    """
    T = check_shape(T, (4, 4), "T", "dx_inverse_pose")
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    J = np.zeros(T.shape[:-2] + (6, 6))
    J[..., :3, :3] = -Rt
    J[..., 3:, 3:] = -Rt
    J[..., 3:, :3] = -Rt @ hat(T[..., :3, 3])
    return J


def pose_error_vector(T_meas: ArrayLike, T_pred: ArrayLike) -> tuple[Array, Array]:
    """Error ``e = (log R_D, t_D)`` (..., 6) of predicted poses against measured ones, and ``D`` (..., 4, 4).

    ``D = T_meas^-1 T_pred`` is the discrepancy in the measured pose's source frame; ``log R_D`` (rad)
    is the rotation vector of :func:`rotvec_from_matrix` and ``t_D = R_meas^T (t_pred - t_meas)``, whose
    norm is the distance of the two origins.  The batch shapes of the two poses broadcast.

    >>> e, D = pose_error_vector(np.eye(4), transform_from_rt([0, 0, 0.1, 1.0, 0, 0]))
    >>> np.round(e, 12)
    array([0. , 0. , 0.1, 1. , 0. , 0. ])
    """
    T_meas = check_shape(T_meas, (4, 4), "T_meas", "pose_error_vector")
    T_pred = check_shape(T_pred, (4, 4), "T_pred", "pose_error_vector")
    Rt = np.swapaxes(T_meas[..., :3, :3], -1, -2)
    D = np.zeros(np.broadcast_shapes(T_meas.shape, T_pred.shape))
    D[..., :3, :3] = Rt @ T_pred[..., :3, :3]
    D[..., :3, 3] = np.einsum("...ij,...j->...i", Rt, T_pred[..., :3, 3] - T_meas[..., :3, 3])
    D[..., 3, 3] = 1.0
    e = np.concatenate([rotvec_from_matrix(D[..., :3, :3]), D[..., :3, 3]], axis=-1)
    return e, D


def dx_error_vector(e: ArrayLike) -> Array:
    """(..., 6, 6) derivative of the pose error ``e(D)`` (..., 6) w.r.t. a left twist ``(a, b)`` of ``D``.

    ``D <- (I + hat(a, b)) D`` changes ``log R_D`` by ``J_l^-1(log R_D) a``
    (:func:`inverse_left_jacobian_so3`) and ``t_D`` by ``a x t_D + b``: ``[[J_l^-1, 0], [-[t_D]x, I]]``.

    >>> np.allclose(dx_error_vector(np.zeros(6)), np.eye(6))
    True
    """
    e = check_shape(e, (6,), "e", "dx_error_vector")
    E = np.zeros(e.shape[:-1] + (6, 6))
    E[..., :3, :3] = inverse_left_jacobian_so3(e[..., :3])
    E[..., 3:, :3] = -hat(e[..., 3:])
    E[..., 3:, 3:] = np.eye(3)
    return E


def chain_left_rotation(J: ArrayLike, q: ArrayLike) -> Array:
    """``J @ -[q]x`` (..., k, 3): a Jacobian ``J = d f / d q`` (..., k, 3) chained through a left turn of ``q``.

    ``q`` is (..., 3); the batch shapes of ``J`` and ``q`` broadcast.  A point ``q = R x`` whose
    rotation is perturbed as ``R <- exp([w]x) R`` moves by ``-[q]x w``, so ``d f / d w = J @ -[q]x``;
    row ``i`` of the result is ``cross(q, J[i])``, computed without forming ``[q]x``.

    >>> chain_left_rotation([[1.0, 0.0, 0.0]], [0.0, 0.0, 2.0])      # f = x of q = (0, 0, 2)
    array([[0., 2., 0.]])
    """
    J = check_shape(J, (3,), "J", "chain_left_rotation")
    q = check_shape(q, (3,), "q", "chain_left_rotation")
    if J.ndim < 2:
        raise InputError(f"chain_left_rotation: J must have shape (..., k, 3), got {J.shape}")
    qx, qy, qz = q[..., None, 0], q[..., None, 1], q[..., None, 2]
    a0, a1, a2 = J[..., 0], J[..., 1], J[..., 2]
    out = np.empty(np.broadcast_shapes(J.shape, q.shape[:-1] + (1, 3)))
    out[..., 0] = qy * a2 - qz * a1
    out[..., 1] = qz * a0 - qx * a2
    out[..., 2] = qx * a1 - qy * a0
    return out


# --------------------------------------------------------------------------------------------
# averaging
# --------------------------------------------------------------------------------------------

def average_rotations(R: ArrayLike, weights: ArrayLike | None = None) -> Array:
    """Chordal L2 mean of rotations (n, 3, 3): the rotation nearest (Frobenius) to the weighted sum.

    Hartley et al., "Rotation averaging", IJCV 2013, section 5.  ``weights`` (n,) default to 1.

    >>> R = matrix_from_rotvec([[0.0, 0.0, 0.1], [0.0, 0.0, 0.3]])
    >>> np.round(rotvec_from_matrix(average_rotations(R)), 12) + 0.0
    array([0. , 0. , 0.2])
    """
    R = check_shape(R, (3, 3), "R", "average_rotations", leading=1)
    w = (np.ones(len(R)) if weights is None
         else check_shape(weights, (len(R),), "weights", "average_rotations", leading=0))
    M = np.einsum("n,nij->ij", w, R)
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def robust_average_transforms(T: ArrayLike, iterations: int = 20) -> tuple[Array, Array]:
    """Robust mean of rigid transforms (n, 4, 4) that should all be the same pose.

    Starts from the medoid (the input with the smallest median discrepancy to the others) and
    iterates a re-weighted mean whose weights down-weight poses far from the current estimate
    (Cauchy weights on a combined angle/distance discrepancy scaled by its median), so a minority
    of bad stations cannot drag the result.  Returns the averaged transform (4, 4) and the final
    weight (n,) of each input (near 0 for outliers).

    >>> T = transform_from_rt([[0, 0, 0.1, 1, 0, 0], [0, 0, 0.1, 1, 0, 0], [0, 0, 2.0, 9, 9, 9]])
    >>> T_mean, w = robust_average_transforms(T)
    >>> bool(np.allclose(T_mean, T[0])), bool(w[2] < 1e-3 * w[0])
    (True, True)
    """
    T = check_shape(T, (4, 4), "T", "robust_average_transforms", leading=1)
    n = len(T)
    if n == 0:
        raise InputError("robust_average_transforms: no transforms to average")
    R, t = T[:, :3, :3], T[:, :3, 3]
    # start: the input that has the smallest median discrepancy to all others (a medoid)
    ang = rotation_angle(np.einsum("aji,bjk->abik", R, R))
    dist = np.linalg.norm(t[:, None] - t[None], axis=-1)
    ang_s = np.median(ang) + 1e-12
    dist_s = np.median(dist) + 1e-12
    start = np.argmin(np.median(ang / ang_s + dist / dist_s, axis=1))
    R_mean, t_mean = R[start], t[start]
    w = np.ones(n)
    for _ in range(iterations):
        a = rotation_angle(R_mean.T @ R)
        d = np.linalg.norm(t - t_mean, axis=1)
        sa = 1.4826 * np.median(a) + 1e-9
        sd = 1.4826 * np.median(d) + 1e-9
        e2 = (a / (2.0 * sa)) ** 2 + (d / (2.0 * sd)) ** 2
        w = 1.0 / (1.0 + e2)
        R_new = average_rotations(R, w)
        t_new = (w[:, None] * t).sum(0) / w.sum()
        done = rotation_angle(R_new.T @ R_mean) < 1e-12 and np.linalg.norm(t_new - t_mean) < 1e-12 * (
            1 + np.linalg.norm(t_mean))
        R_mean, t_mean = R_new, t_new
        if done:
            break
    return transform_from_Rt(R_mean, t_mean), w


# --------------------------------------------------------------------------------------------
# homography and RQ
# --------------------------------------------------------------------------------------------

def _normalising_similarity(p: Array, mask: Array) -> Array:
    """Hartley normalisation (..., 3, 3): centroid to 0, mean distance sqrt(2); masked points ignored."""
    m = mask[..., None].astype(float)
    cnt = np.maximum(m.sum(axis=-2), 1.0)
    c = (p * m).sum(axis=-2) / cnt
    d = (np.linalg.norm(p - c[..., None, :], axis=-1) * mask).sum(axis=-1) / cnt[..., 0]
    s = np.sqrt(2.0) / np.maximum(d, _EPS)
    N = np.zeros(p.shape[:-2] + (3, 3))
    N[..., 0, 0] = s
    N[..., 1, 1] = s
    N[..., 0, 2] = -s * c[..., 0]
    N[..., 1, 2] = -s * c[..., 1]
    N[..., 2, 2] = 1.0
    return N


def homography_dlt(src: ArrayLike, dst: ArrayLike, mask: ArrayLike | None = None) -> Array:
    """Normalised DLT homography ``H`` with ``dst ~ H src`` for batches of point sets.

    ``src``, ``dst``: (..., N, 2); ``mask``: (..., N) booleans marking valid points (padding is
    allowed so that many views of different sizes are solved in one batched SVD). Hartley &
    Zisserman, Multiple View Geometry, algorithm 4.2. Returns (..., 3, 3) with ``H[2, 2] = 1``.

    >>> src = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    >>> np.round(homography_dlt(src, 2.0 * src + [3.0, 4.0]), 9) + 0.0
    array([[2., 0., 3.],
           [0., 2., 4.],
           [0., 0., 1.]])
    """
    src = check_shape(src, (2,), "src", "homography_dlt")
    dst = check_shape(dst, (2,), "dst", "homography_dlt")
    if src.ndim < 2 or dst.shape != src.shape:
        raise InputError(f"homography_dlt: src and dst must have one shape (..., N, 2), got {src.shape} and "
                         f"{dst.shape}")
    mask = np.ones(src.shape[:-1], bool) if mask is None else np.asarray(mask, bool)
    if mask.shape != src.shape[:-1]:
        raise InputError(f"homography_dlt: mask must have shape {src.shape[:-1]} (one flag per point), "
                         f"got {mask.shape}")
    counts = mask.sum(axis=-1)
    if np.any(counts < 4):
        where = "" if counts.ndim == 0 else \
            f" (set {tuple(int(i) for i in np.unravel_index(int(np.argmin(counts)), counts.shape))})"
        raise InputError(f"homography_dlt: a homography needs at least 4 points, got {int(np.min(counts))}{where}")
    Ns, Nd = _normalising_similarity(src, mask), _normalising_similarity(dst, mask)
    xs = src @ np.swapaxes(Ns[..., :2, :2], -1, -2) + Ns[..., None, :2, 2]
    xd = dst @ np.swapaxes(Nd[..., :2, :2], -1, -2) + Nd[..., None, :2, 2]
    # The DLT rows of a point, with a = (X, Y, 1): [a, 0, -u a] and [0, a, -v a].  The smallest right
    # singular vector of A is the smallest eigenvector of A^T A (9x9), whose 3x3 blocks are moments
    # sum_w a a^T for the weights w = 1, u, v, u^2 + v^2 (masked points weigh 0): no (2N, 9) matrix.
    u, v = xd[..., 0], xd[..., 1]
    m = mask.astype(float)
    a = np.concatenate([xs, np.ones(xs.shape[:-1] + (1,))], axis=-1)          # (..., N, 3)
    w = np.stack([m, m * u, m * v, m * (u * u + v * v)], axis=-2)               # (..., 4, N)
    S = (w[..., :, :, None] * a[..., None, :, :]).swapaxes(-1, -2) @ a[..., None, :, :]   # (..., 4, 3, 3)
    S0, Su, Sv, Suv = S[..., 0, :, :], S[..., 1, :, :], S[..., 2, :, :], S[..., 3, :, :]
    AtA = np.zeros(xs.shape[:-2] + (9, 9))
    AtA[..., 0:3, 0:3] = S0
    AtA[..., 3:6, 3:6] = S0
    AtA[..., 0:3, 6:9] = -Su
    AtA[..., 6:9, 0:3] = -Su
    AtA[..., 3:6, 6:9] = -Sv
    AtA[..., 6:9, 3:6] = -Sv
    AtA[..., 6:9, 6:9] = Suv
    _, vecs = np.linalg.eigh(AtA)
    Hn = vecs[..., :, 0].reshape(xs.shape[:-2] + (3, 3))
    H = np.linalg.inv(Nd) @ Hn @ Ns
    return H / H[..., 2:3, 2:3]


def rq(M: ArrayLike) -> tuple[Array, Array]:
    """RQ decomposition ``M = K @ R`` of a 3x3 matrix with K upper triangular, diag(K) > 0, R orthonormal.

    Computed from the QR decomposition of the row-reversed transpose (Hartley & Zisserman A4.1.1).
    Returns ``(K, R)``, both (3, 3).

    >>> K, R = rq(np.diag([2.0, 3.0, 1.0]) @ matrix_from_rotvec([0.1, 0.2, 0.3]))
    >>> np.round(np.diag(K), 12)
    array([2., 3., 1.])
    """
    M = check_shape(M, (3, 3), "M", "rq", leading=0)
    P = np.eye(3)[::-1]
    Q, Rr = np.linalg.qr((P @ M).T)
    K = P @ Rr.T @ P
    R = P @ Q.T
    signs = np.sign(np.diag(K))
    signs[signs == 0] = 1.0
    S = np.diag(signs)
    return K @ S, S @ R
