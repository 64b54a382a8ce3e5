"""The pan-tilt camera model of seed 004 (Gatla et al., a Biclops head on a robot): a Denavit-Hartenberg
chain from the robot's tool frame to a camera on a pan-tilt unit, and the projection of its equation (6).

Frames (``A_T_B`` maps points of frame B into frame A; docs/pantilt.md has each matrix):

* ``B_T_E`` the robot reading: ``T(x, y, z) Rz(yaw) Ry(pitch) Rx(roll)``  (seed eq. 1)
* ``E_T_0``: ``T(tx, ty, tz) Rx(theta_x) Ry(theta_y) Rz(theta_z)``         (eq. 2)
* ``0_T_1``: the pan rotation ``Rz(theta_p)``                               (eq. 3)
* ``1_T_2``: the tilt link ``Rx(alpha_1) Tx(a_1) Rz(theta_1 + theta_t) Tz(d_1)`` (eq. 4, Craig's form)
* ``2_T_3``: the camera link ``Rx(alpha_2) Tx(a_2) Rz(theta_2) Tz(d_2)``    (eq. 5)

Frame 3 sits on the sensor (z out of the lens, x right, y down); a point ``(x, y, z)`` there images at
``u = (f px x + u0 z) / (z + f)``, ``v = (f py y + v0 z) / (z + f)`` (eq. 6): the projection centre is
``(u0/px, v0/py, -f)`` in frame 3.  Optional radial distortion about the principal point, in the
normalised coordinates ``a / (f px)``, ``b / (f py)`` of ``(a, b) = (u - u0, v - v0)``: ``(u, v) ->
(u0 + a D, v0 + b D)``, ``D = 1 + k1 s + k2 s^2``, s the squared normalised radius.

Jacobians are analytic: a chain ``E_1 E_2 ... E_n`` of elementary factors (a rotation about, or a
translation along, one axis) takes a base point X to ``p = E_n^-1 ... E_1^-1 X``; with ``y_k`` the point
in the frame after factor k and ``M_k`` the rotation from that frame to frame 3, ``dp/dq_k =
-M_k (e_a x y_k)`` for a rotation about axis a, ``-M_k e_a`` for a translation, and ``dp/dX = M_0``.
Everything is batched over configurations (numpy, no loop over points).  Internal units: lengths as
given (mm), angles in radians; the files use degrees (:mod:`rigcal.io.pantilt`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rigcal.io.pantilt import DISTORTION, PARAMS, ROBOT  # noqa: F401  (the files' keys are the model's names)

Array = NDArray[np.float64]

#: parameters that are angles (degrees in files, radians inside)
ANGLES = frozenset({"theta_x", "theta_y", "theta_z", "theta_1", "alpha_1", "theta_2", "alpha_2"})
_AXIS = {"x": 0, "y": 1, "z": 2}


def _chain(theta: dict[str, float], robot: Array, pan: Array, tilt: Array) -> list[tuple[str, str, Array, str | None]]:
    """The factors ``(kind R|T, axis, value (N,), parameter name or None)`` from the base to frame 3."""
    n = pan.shape[0]

    def c(name: str) -> Array:
        return np.full(n, theta[name])

    return [
        ("T", "x", robot[:, 0], None), ("T", "y", robot[:, 1], None), ("T", "z", robot[:, 2], None),
        ("R", "z", robot[:, 3], None), ("R", "y", robot[:, 4], None), ("R", "x", robot[:, 5], None),
        ("T", "x", c("tx"), "tx"), ("T", "y", c("ty"), "ty"), ("T", "z", c("tz"), "tz"),
        ("R", "x", c("theta_x"), "theta_x"), ("R", "y", c("theta_y"), "theta_y"), ("R", "z", c("theta_z"), "theta_z"),
        ("R", "z", pan, None),
        ("R", "x", c("alpha_1"), "alpha_1"), ("T", "x", c("a_1"), "a_1"),
        ("R", "z", theta["theta_1"] + tilt, "theta_1"), ("T", "z", c("d_1"), "d_1"),
        ("R", "x", c("alpha_2"), "alpha_2"), ("T", "x", c("a_2"), "a_2"),
        ("R", "z", c("theta_2"), "theta_2"), ("T", "z", c("d_2"), "d_2"),
    ]


def _rotation(axis: str, q: Array) -> Array:
    """Rotation matrices (N, 3, 3) about ``axis`` by angles ``q`` (N,)."""
    c, s = np.cos(q), np.sin(q)
    R = np.zeros(q.shape + (3, 3))
    i = _AXIS[axis]
    j, k = (i + 1) % 3, (i + 2) % 3
    R[:, i, i] = 1.0
    R[:, j, j] = c
    R[:, k, k] = c
    R[:, j, k] = -s
    R[:, k, j] = s
    return R


def rotation_zyx(yaw: Array, pitch: Array, roll: Array) -> Array:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` (N, 3, 3), the robot reading's rotation (seed eq. 1)."""
    return _rotation("z", yaw) @ _rotation("y", pitch) @ _rotation("x", roll)


def camera_frames(theta: dict[str, float], robot: Array, pan: Array, tilt: Array) -> tuple[Array, Array]:
    """``B_T_3``: rotation (N, 3, 3) and origin (N, 3) of frame 3 in the robot base, per configuration."""
    R = np.tile(np.eye(3), (pan.shape[0], 1, 1))
    t = np.zeros((pan.shape[0], 3))
    for kind, axis, q, _ in _chain(theta, robot, pan, tilt):
        if kind == "R":
            R = R @ _rotation(axis, q)
        else:
            t = t + R[:, :, _AXIS[axis]] * q[:, None]
    return R, t


def project(theta: dict[str, float], robot: Array, pan: Array, tilt: Array, X: Array,
            jacobians: bool = True, names: tuple[str, ...] = PARAMS) -> tuple[Array, Array | None, Array | None]:
    """Pixels (N, 2) of base points ``X`` (N, 3) seen by the camera ``theta`` (its parameters, internal
    units; ``k1``, ``k2`` optional) at the robot readings ``robot`` (N, 6: x, y, z, yaw, pitch, roll in
    radians), pan and tilt angles (N,).  With ``jacobians``: ``J_theta`` (N, 2, len(names)) with respect
    to the parameters ``names`` and ``J_X`` (N, 2, 3).  Points at or behind the projection centre
    (``z + f <= 0``) give NaN."""
    robot = np.asarray(robot, dtype=float)
    pan = np.asarray(pan, dtype=float)
    tilt = np.asarray(tilt, dtype=float)
    X = np.asarray(X, dtype=float)
    n = pan.shape[0]
    chain = _chain(theta, robot, pan, tilt)
    # forward: the point in the frame after each factor (y_k); rotations kept for the backward pass
    y = X.copy()
    ys, rots = [], []
    for kind, axis, q, _ in chain:
        if kind == "R":
            Rk = _rotation(axis, q)
            y = np.einsum("nji,nj->ni", Rk, y)                      # R^T y
            rots.append(Rk)
        else:
            y = y.copy()
            y[:, _AXIS[axis]] -= q
            rots.append(None)
        ys.append(y)
    p = y
    f, u0, v0, px, py = (theta[k] for k in ("f", "u0", "v0", "px", "py"))
    k1, k2 = theta.get("k1", 0.0), theta.get("k2", 0.0)
    w = p[:, 2] + f
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_w = np.where(w > 0, 1.0 / w, np.nan)
    u = (f * px * p[:, 0] + u0 * p[:, 2]) * inv_w
    v = (f * py * p[:, 1] + v0 * p[:, 2]) * inv_w
    Fx, Fy = f * px, f * py
    a, b = u - u0, v - v0
    s = (a / Fx) ** 2 + (b / Fy) ** 2
    D = 1.0 + k1 * s + k2 * s * s
    uv = np.stack([u0 + a * D, v0 + b * D], axis=-1)
    if not jacobians:
        return uv, None, None
    # d(u, v)/dp of the ideal projection
    J_ideal = np.zeros((n, 2, 3))
    J_ideal[:, 0, 0] = Fx * inv_w
    J_ideal[:, 0, 2] = (u0 - u) * inv_w
    J_ideal[:, 1, 1] = Fy * inv_w
    J_ideal[:, 1, 2] = (v0 - v) * inv_w
    # distortion: d(ud, vd)/d(a, b), and its direct derivatives in Fx, Fy, k1, k2
    Ds = k1 + 2.0 * k2 * s
    Jab = np.empty((n, 2, 2))
    Jab[:, 0, 0] = D + a * Ds * 2 * a / Fx ** 2
    Jab[:, 0, 1] = a * Ds * 2 * b / Fy ** 2
    Jab[:, 1, 0] = b * Ds * 2 * a / Fx ** 2
    Jab[:, 1, 1] = D + b * Ds * 2 * b / Fy ** 2
    ds_dFx, ds_dFy = -2 * a * a / Fx ** 3, -2 * b * b / Fy ** 3
    J_p = Jab @ J_ideal                                               # (N, 2, 3)
    # backward: M_k, the rotation from the frame after factor k to frame 3
    col = {name: i for i, name in enumerate(names)}
    J_theta = np.zeros((n, 2, len(names)))
    M = np.tile(np.eye(3), (n, 1, 1))
    for k in range(len(chain) - 1, -1, -1):
        kind, axis, _, name = chain[k]
        if name is not None and name in col:
            e = np.zeros(3)
            e[_AXIS[axis]] = 1.0
            d_local = -np.cross(e, ys[k]) if kind == "R" else -np.broadcast_to(e, ys[k].shape)
            dp = np.einsum("nij,nj->ni", M, d_local)
            J_theta[:, :, col[name]] += np.einsum("nij,nj->ni", J_p, dp)
        if kind == "R":
            M = M @ np.swapaxes(rots[k], 1, 2)                        # M_{k-1} = M_k R_k^T
    J_X = J_p @ M                                                     # dp/dX = M_0
    # intrinsics: the ideal pixel's derivatives, then through the distortion
    du = {"f": (px * p[:, 0] - u) * inv_w, "u0": p[:, 2] * inv_w, "px": f * p[:, 0] * inv_w}
    dv = {"f": (py * p[:, 1] - v) * inv_w, "v0": p[:, 2] * inv_w, "py": f * p[:, 1] * inv_w}
    dFx = {"f": px, "px": f}
    dFy = {"f": py, "py": f}
    for name in ("f", "u0", "v0", "px", "py"):
        if name not in col:
            continue
        da = du.get(name, 0.0) - (1.0 if name == "u0" else 0.0)
        db = dv.get(name, 0.0) - (1.0 if name == "v0" else 0.0)
        gx = Jab[:, 0, 0] * da + Jab[:, 0, 1] * db
        gy = Jab[:, 1, 0] * da + Jab[:, 1, 1] * db
        ds = ds_dFx * dFx.get(name, 0.0) + ds_dFy * dFy.get(name, 0.0)
        gx = gx + a * Ds * ds + (1.0 if name == "u0" else 0.0)
        gy = gy + b * Ds * ds + (1.0 if name == "v0" else 0.0)
        J_theta[:, 0, col[name]] = gx
        J_theta[:, 1, col[name]] = gy
    if "k1" in col:
        J_theta[:, 0, col["k1"]], J_theta[:, 1, col["k1"]] = a * s, b * s
    if "k2" in col:
        J_theta[:, 0, col["k2"]], J_theta[:, 1, col["k2"]] = a * s * s, b * s * s
    return uv, J_theta, J_X
