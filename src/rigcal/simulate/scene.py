"""Synthetic calibration scenes with ground truth: cameras, rigs, targets, robots and noise.

:func:`simulate_scene` builds a :class:`~rigcal.dataset.Dataset` (what a detector and a robot
controller would deliver) together with the :class:`SceneTruth` that produced it, so that every
estimator can be tested against known values at a realistic noise level.

Frames and conventions (DESIGN section 2): ``T_a_b`` is a 4x4 rigid transform that maps points
expressed in frame ``b`` into frame ``a``, ``p_a = T_a_b @ p_b``.  Frames used here:

* ``object`` — the calibration target; a planar grid lies in its z = 0 plane, point
  ``(col * pitch, row * pitch, 0)`` has the id ``row * columns + col``;
* ``cam0`` (= ``rig``) — the first camera; ``cam<i>`` — camera ``i`` (x right, y down, z forward);
* ``tcp`` — the robot flange / tool centre point; ``world`` — the robot base.

A point of the target seen by camera ``i`` at station ``s`` is at
``p_cami = T_cam_cam0[i] @ T_cam0_object[s] @ p_object`` and its noise-free pixel is
``cameras[i].project(p_cami)``.  For an eye-in-hand robot (the rig on the flange, the target fixed
in the world) the chain ``T_world_tcp_true[s] @ T_tcp_cam0 @ T_cam0_object[s] == T_world_object``
holds exactly; for an eye-to-hand robot (the rig fixed in the world, the target on the flange) it is
``T_world_tcp_true[s] @ T_tcp_object == T_world_cam0 @ T_cam0_object[s]``.

All lengths are in the units of the target pitch (mm for the default 20 mm pitch); the built-in
scene constants (rig baseline, hand-eye offset, robot workspace) are given in mm for a 20 mm pitch
and scale with ``pitch / 20``.  Everything is drawn from ``np.random.default_rng(seed)``, so a scene
is a pure function of the arguments.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from rigcal.camera import CameraModel, dx_distort, radial_fold_radius
from rigcal.dataset import Dataset, Station, View
from rigcal.errors import FormatError, InputError, OutputExistsError
from rigcal.arguments import check_count
from rigcal.geometry import (
    invert_transform,
    matrix_from_rotvec,
    transform_from_Rt,
    transform_points,
)
from rigcal.io.pts import write_pts_folder

Array = NDArray[np.float64]

__all__ = ["SceneTruth", "simulate_scene", "write_scene", "default_camera", "camera_names_for",
           "target_points", "visible_mask", "monotonic_mask"]

TRUTH_FORMAT = "rigcal.scene-truth"
TRUTH_VERSION = 1

#: margin (pixels) a noise-free projection must keep from the image border to count as observed
IMAGE_MARGIN_PX = 3.0
#: a camera that sees fewer points than this at a station gets an empty view
MIN_POINTS_PER_VIEW = 6
#: pose draws per station before settling for the best one
_MAX_POSE_ATTEMPTS = 200
#: candidate directions per outlier (the first that keeps the point inside the image is used)
_OUTLIER_DIRECTIONS = 16


# --------------------------------------------------------------------------------------------
# ground truth
# --------------------------------------------------------------------------------------------

def _mat_or_none(T: Any) -> Array | None:
    return None if T is None else np.array(T, dtype=float).reshape(4, 4)


def _mats_or_none(Ts: Any) -> list[Array] | None:
    return None if Ts is None else [np.array(T, dtype=float).reshape(4, 4) for T in Ts]


def _list_or_none(T: Array | None) -> list | None:
    return None if T is None else np.asarray(T, dtype=float).tolist()


@dataclass(eq=False)
class SceneTruth:
    """The true scene behind a simulated :class:`~rigcal.dataset.Dataset`.

    Attributes
    ----------
    cameras:
        True intrinsics, in rig order; ``cameras[i].name`` is the dataset's camera name.
    T_cam_cam0:
        Per camera, the 4x4 ``T_cam<i>_cam0`` (maps cam0 points into camera i);
        ``T_cam_cam0[0]`` is the identity.
    T_cam0_object:
        Per station, the 4x4 ``T_cam0_object`` (maps target points into cam0).
    T_tcp_cam0:
        Eye-in-hand: the camera rig on the flange, ``T_tcp_cam0`` maps cam0 points into the TCP
        frame.  ``None`` without a robot and for eye-to-hand.
    T_world_object:
        Eye-in-hand: the target fixed in the world (maps target points into the world).  ``None``
        without a robot and for eye-to-hand.
    T_world_tcp_true:
        Per station, the true robot pose ``T_world_tcp`` (maps TCP points into the world).
    T_world_tcp_measured:
        Per station, the noisy robot reading stored in ``Station.T_world_tcp`` (and the .pts files):
        ``T_world_tcp_measured = T_world_tcp_true @ Delta`` with ``Delta`` a random perturbation
        expressed in the TCP frame (see :func:`simulate_scene`).
    pixel_sigma:
        Standard deviation (pixels) of the Gaussian noise added to each image coordinate.
    outliers:
        ``(station, camera, point_id)`` of every injected gross outlier, sorted.
    T_world_cam0:
        Eye-to-hand: the camera rig fixed in the world (maps cam0 points into the world).  ``None``
        without a robot and for eye-in-hand.
    T_tcp_object:
        Eye-to-hand: the target carried by the flange (maps target points into the TCP frame).
        ``None`` without a robot and for eye-in-hand.
    board_warp:
        The target's true warp, ``{"kind", "coefficients", "extent"}`` as a calibration's settings
        give the estimate (:mod:`rigcal.calib.board_warp`), or ``None`` for a flat target.

    Equality (``==``) compares the loss-free dictionary form, i.e. every value exactly.
    """

    cameras: list[CameraModel]
    T_cam_cam0: list[Array]
    T_cam0_object: list[Array]
    T_tcp_cam0: Array | None
    T_world_object: Array | None
    T_world_tcp_true: list[Array] | None
    T_world_tcp_measured: list[Array] | None
    pixel_sigma: float
    outliers: list[tuple[int, int, int]]
    T_world_cam0: Array | None = None
    T_tcp_object: Array | None = None
    board_warp: dict | None = None

    # ----- derived quantities -----
    @property
    def n_cameras(self) -> int:
        return len(self.cameras)

    @property
    def n_stations(self) -> int:
        return len(self.T_cam0_object)

    def T_cam_object(self, station: int, camera: int) -> Array:
        """``T_cam<camera>_object`` at ``station`` (maps target points into that camera)."""
        return self.T_cam_cam0[camera] @ self.T_cam0_object[station]

    def project(self, station: int, camera: int, object_points: Array) -> Array:
        """Noise-free pixels ``(N, 2)`` of target points ``(N, 3)`` seen by ``camera`` at ``station``."""
        p = transform_points(self.T_cam_object(station, camera), np.asarray(object_points, dtype=float))
        return self.cameras[camera].project(p)

    # ----- serialisation -----
    def to_dict(self) -> dict:
        """JSON-ready, loss-free dictionary (Python floats round-trip exactly through ``json``)."""
        return {
            "format": TRUTH_FORMAT,
            "version": TRUTH_VERSION,
            "cameras": [c.to_dict() for c in self.cameras],
            "T_cam_cam0": [_list_or_none(T) for T in self.T_cam_cam0],
            "T_cam0_object": [_list_or_none(T) for T in self.T_cam0_object],
            "T_tcp_cam0": _list_or_none(self.T_tcp_cam0),
            "T_world_object": _list_or_none(self.T_world_object),
            "T_world_tcp_true": None if self.T_world_tcp_true is None
            else [_list_or_none(T) for T in self.T_world_tcp_true],
            "T_world_tcp_measured": None if self.T_world_tcp_measured is None
            else [_list_or_none(T) for T in self.T_world_tcp_measured],
            "pixel_sigma": float(self.pixel_sigma),
            "outliers": [[int(s), int(c), int(p)] for s, c, p in self.outliers],
            "T_world_cam0": _list_or_none(self.T_world_cam0),
            "T_tcp_object": _list_or_none(self.T_tcp_object),
            "board_warp": None if self.board_warp is None else {
                "kind": str(self.board_warp["kind"]),
                "coefficients": [float(c) for c in self.board_warp["coefficients"]],
                "extent": [[float(x) for x in e] for e in self.board_warp["extent"]]},
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "SceneTruth":
        """Inverse of :meth:`to_dict`."""
        fmt = d.get("format", TRUTH_FORMAT)
        if fmt != TRUTH_FORMAT:
            raise InputError(f"not a rigcal scene truth (format {fmt!r})")
        version = int(d.get("version", TRUTH_VERSION))
        if version > TRUTH_VERSION:
            raise InputError(f"scene truth version {version} is newer than this rigcal ({TRUTH_VERSION})")
        return cls(
            cameras=[CameraModel.from_dict(c) for c in d["cameras"]],
            T_cam_cam0=_mats_or_none(d["T_cam_cam0"]) or [],
            T_cam0_object=_mats_or_none(d["T_cam0_object"]) or [],
            T_tcp_cam0=_mat_or_none(d.get("T_tcp_cam0")),
            T_world_object=_mat_or_none(d.get("T_world_object")),
            T_world_tcp_true=_mats_or_none(d.get("T_world_tcp_true")),
            T_world_tcp_measured=_mats_or_none(d.get("T_world_tcp_measured")),
            pixel_sigma=float(d["pixel_sigma"]),
            outliers=[(int(s), int(c), int(p)) for s, c, p in d.get("outliers", [])],
            T_world_cam0=_mat_or_none(d.get("T_world_cam0")),
            T_tcp_object=_mat_or_none(d.get("T_tcp_object")),
            board_warp=None if d.get("board_warp") is None else dict(d["board_warp"]),
        )

    def save_json(self, path: str | Path) -> Path:
        """Write :meth:`to_dict` as JSON to ``path`` (overwrites); returns the path."""
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=1) + "\n", encoding="utf-8")
        return path

    @classmethod
    def load_json(cls, path: str | Path) -> "SceneTruth":
        """Read a file written by :meth:`save_json`."""
        path = Path(path)
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as e:
            raise FormatError(path, e.lineno, f"invalid JSON ({e.msg})") from None
        try:
            return cls.from_dict(d)
        except (KeyError, TypeError, ValueError) as e:
            raise FormatError(path, None, f"not a valid scene truth: {e}") from None

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SceneTruth):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]  # mutable


# --------------------------------------------------------------------------------------------
# building blocks
# --------------------------------------------------------------------------------------------

def camera_names_for(n_cameras: int) -> list[str]:
    """CalLab camera labels: ``["left"]``, ``["left", "right"]``, else ``["0", "1", ...]``."""
    if n_cameras < 1:
        raise InputError(f"at least one camera is needed, got {n_cameras}", option="n_cameras")
    if n_cameras == 1:
        return ["left"]
    if n_cameras == 2:
        return ["left", "right"]
    return [str(i) for i in range(n_cameras)]


def _signed(rng: np.random.Generator, magnitude: float) -> float:
    """``+-magnitude * U(0.5, 1.5)`` with a random sign."""
    return float(rng.choice([-1.0, 1.0]) * magnitude * rng.uniform(0.5, 1.5))


def default_camera(rng: np.random.Generator, image_size: tuple[int, int] = (1280, 960),
                   terms: Sequence[str] = ("radial3", "radial5"), skew: float = 0.0,
                   name: str = "cam0") -> CameraModel:
    """A plausible camera for ``image_size``, randomised slightly by ``rng``.

    ``fx ~ 1.1 * width``, ``fy = fx * (1 + 0.2..1 %)``, principal point within 2 % of the image size
    from the centre ``((w - 1) / 2, (h - 1) / 2)``; distortion of realistic magnitude for each enabled
    term: k1 ~ -0.2, k2 ~ 0.1, k3 ~ -0.02, p1, p2 ~ +-1e-3, p3 ~ +-0.1, s1..s4 ~ +-1e-3.  The same
    number of random values is drawn whatever ``terms`` is, so the pinhole part and each coefficient
    do not depend on which other terms are switched on.
    """
    w, h = int(image_size[0]), int(image_size[1])
    fx = w * rng.uniform(1.05, 1.15)
    fy = fx * (1.0 + rng.uniform(0.002, 0.01))
    cx = (w - 1) / 2.0 + rng.uniform(-0.02, 0.02) * w
    cy = (h - 1) / 2.0 + rng.uniform(-0.02, 0.02) * h
    coeffs = {
        "k1": -0.2 * rng.uniform(0.85, 1.15),
        "k2": 0.1 * rng.uniform(0.85, 1.15),
        "k3": -0.02 * rng.uniform(0.85, 1.15),
        "p1": _signed(rng, 1e-3),
        "p2": _signed(rng, 1e-3),
        "p3": _signed(rng, 0.1),
        "s1": _signed(rng, 1e-3),
        "s2": _signed(rng, 1e-3),
        "s3": _signed(rng, 1e-3),
        "s4": _signed(rng, 1e-3),
    }
    cam = CameraModel(width=w, height=h, fx=float(fx), fy=float(fy), cx=float(cx), cy=float(cy),
                      skew=float(skew), terms=tuple(terms), name=name)
    cam.distortion = {p: float(coeffs[p]) for p in cam.distortion}
    return cam


def target_points(grid: tuple[int, int] = (10, 7), pitch: float = 20.0, planar: bool = True,
                  rng: np.random.Generator | None = None) -> tuple[Array, NDArray[np.int64]]:
    """Target points ``(N, 3)`` in the ``object`` frame and their ids ``(N,)``.

    A ``columns x rows`` grid with spacing ``pitch``: id ``row * columns + col`` is at
    ``(col * pitch, row * pitch, z)``, z = 0 for a planar target, else z ~ U(0, 0.3 * target size)
    per point (target size = the larger side of the grid), drawn from ``rng``.
    """
    cols, rows = int(grid[0]), int(grid[1])
    if cols < 2 or rows < 2:
        raise InputError(f"the grid needs at least 2 x 2 points, got {grid}")
    if not pitch > 0:
        raise InputError(f"the pitch must be positive, got {pitch}")
    r, c = np.divmod(np.arange(cols * rows), cols)
    X = np.stack([c * pitch, r * pitch, np.zeros(cols * rows)], axis=1).astype(float)
    if not planar:
        if rng is None:
            raise InputError("a 3-D target needs a random generator for its depths")
        size = pitch * max(cols - 1, rows - 1)
        X[:, 2] = rng.uniform(0.0, 0.3 * size, len(X))
    return X, np.arange(cols * rows, dtype=np.int64)


def monotonic_mask(camera: CameraModel, xy: Array, samples: int = 16) -> NDArray[np.bool_]:
    """Normalised points ``xy`` (N, 2) inside the region where the distortion is one-to-one.

    The polynomial model folds over far from the centre (barrel distortion turns back), and points
    beyond the fold could project into the image at a wrong place.  A point is kept when its radius
    is below the first zero of the radial part's derivative and the Jacobian determinant of the full
    distortion is positive at ``samples`` points along the segment from the centre to it.
    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    r = np.linalg.norm(xy, axis=1)
    ok = np.isfinite(r) & (r < radial_fold_radius(camera.distortion))
    t = np.arange(1, samples + 1) / samples
    seg = np.where(np.isfinite(xy), xy, 0.0)[:, None, :] * t[None, :, None]
    _, J, _ = dx_distort(seg, camera.distortion)
    det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
    return ok & np.all(det > 0.0, axis=1)


def visible_mask(camera: CameraModel, p_cam: Array, margin: float = IMAGE_MARGIN_PX
                 ) -> tuple[NDArray[np.bool_], Array]:
    """Which camera-frame points ``p_cam`` (N, 3) the camera observes, and their pixels (N, 2).

    Observed: in front of the camera (Z > 0), inside the one-to-one region of the distortion
    (:func:`monotonic_mask`) and projecting at least ``margin`` pixels inside the image, whose
    border is at -0.5 and width - 0.5 (pixel centres at integers).
    """
    p_cam = np.asarray(p_cam, dtype=float).reshape(-1, 3)
    front = p_cam[:, 2] > 0.0
    xy = np.full((len(p_cam), 2), np.nan)
    xy[front] = p_cam[front, :2] / p_cam[front, 2:3]
    uv = camera.project(p_cam)
    with np.errstate(invalid="ignore"):
        inside = ((uv[:, 0] >= margin - 0.5) & (uv[:, 0] <= camera.width - 0.5 - margin)
                  & (uv[:, 1] >= margin - 0.5) & (uv[:, 1] <= camera.height - 0.5 - margin))
    mask = front & inside & monotonic_mask(camera, xy)
    return mask, uv


def _look_at(C: Array, P: Array) -> Array:
    """``R_cam0_cam`` of a camera at ``C`` whose optical axis (z) points at ``P`` with y kept near cam0's y."""
    z = (P - C) / np.linalg.norm(P - C)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def _noise_sigma(value: Any, name: str) -> float | Array:
    """A noise std given as a scalar (returned as ``float``) or a 3-vector (per axis, ``(3,)`` array)."""
    a = np.asarray(value, dtype=float)
    if a.shape not in ((), (3,)):
        raise InputError(f"{name} must be a number or 3 numbers (one per TCP axis), got shape {a.shape}")
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise InputError(f"{name} must be finite and non-negative, got {value!r}")
    return float(a) if a.ndim == 0 else a.copy()


def _random_rotvec(rng: np.random.Generator, angle_lo: float, angle_hi: float) -> Array:
    """Rotation vector with a uniformly random axis and an angle ~ U(angle_lo, angle_hi) (radians)."""
    axis = rng.standard_normal(3)
    axis /= np.linalg.norm(axis)
    return axis * rng.uniform(angle_lo, angle_hi)


def _rig_extrinsics(rng: np.random.Generator, n_cameras: int, baseline: float, fixation: float
                    ) -> list[Array]:
    """``T_cam<i>_cam0`` for a rig: camera i > 0 at ``baseline`` from cam0 (camera 1 along +x, the
    others spread on a circle in cam0's xy plane), its axis aimed at cam0's axis point at depth
    ``fixation``, then turned by a random rotation of about 2 degrees per axis."""
    T = [np.eye(4)]
    P = np.array([0.0, 0.0, fixation])
    for i in range(1, n_cameras):
        a = 2.0 * np.pi * (i - 1) / max(n_cameras - 1, 1)
        C = baseline * np.array([np.cos(a), np.sin(a), 0.0])
        R = _look_at(C, P) @ matrix_from_rotvec(rng.normal(0.0, np.deg2rad(2.0), 3))
        T.append(invert_transform(transform_from_Rt(R, C)))
    return T


def _axis_point(T_cam_cam0: Array, depth: float) -> Array:
    """The point of camera's optical axis at cam0-depth ``depth``, in cam0 coordinates."""
    T_cam0_cam = invert_transform(T_cam_cam0)
    C, a = T_cam0_cam[:3, 3], T_cam0_cam[:3, 2]
    return C + a * (depth - C[2]) / a[2]


def _draw_station_pose(rng: np.random.Generator, cameras: list[CameraModel], T_cam_cam0: list[Array],
                       d0: float, centre_obj: Array) -> Array:
    """One random ``T_cam0_object``: the target centre at cam0-depth ``U(0.6, 1.2) * d0`` near the point
    all cameras look at, tilted by U(10, 45) degrees about a random in-plane axis, with a random
    in-plane rotation U(-180, 180) degrees."""
    depth = rng.uniform(0.6, 1.2) * d0
    tilt = np.deg2rad(rng.uniform(10.0, 45.0))
    phi = rng.uniform(0.0, 2.0 * np.pi)
    spin = rng.uniform(-np.pi, np.pi)
    off = rng.uniform(-1.0, 1.0, 2)
    aim = np.mean([_axis_point(T, depth) for T in T_cam_cam0], axis=0)
    cam0 = cameras[0]
    aim[0] += 0.6 * off[0] * depth * (cam0.width / 2.0) / cam0.fx
    aim[1] += 0.6 * off[1] * depth * (cam0.height / 2.0) / cam0.fy
    R = matrix_from_rotvec(tilt * np.array([np.cos(phi), np.sin(phi), 0.0])) @ matrix_from_rotvec(
        np.array([0.0, 0.0, spin]))
    return transform_from_Rt(R, aim - R @ centre_obj)


def _perturb(rng: np.random.Generator, T: Array, sigma_t: float | Array, sigma_r: float | Array) -> Array:
    """``T @ Delta``, Delta = (exp(w), dt), w ~ N(0, diag(sigma_r)^2) rad, dt ~ N(0, diag(sigma_t)^2).

    ``sigma_t``, ``sigma_r``: a scalar (the same std on every axis) or a 3-vector (std per axis of
    the frame ``Delta`` is expressed in).  The draws are the same either way: three standard normals
    for ``w``, then three for ``dt``, scaled element-wise.
    """
    w = rng.normal(0.0, 1.0, 3) * sigma_r
    dt = rng.normal(0.0, 1.0, 3) * sigma_t
    return T @ transform_from_Rt(matrix_from_rotvec(w), dt)


# --------------------------------------------------------------------------------------------
# the scene
# --------------------------------------------------------------------------------------------

def simulate_scene(
    n_stations: int = 20,
    n_cameras: int = 1,
    terms: Sequence[str] = ("radial3", "radial5"),
    planar: bool = True,
    grid: tuple[int, int] = (10, 7),
    pitch: float = 20.0,
    image_size: tuple[int, int] = (1280, 960),
    pixel_sigma: float = 0.3,
    outlier_fraction: float = 0.0,
    outlier_range: tuple[float, float] = (10.0, 50.0),
    robot: bool = False,
    tcp_sigma_mm: float | Sequence[float] = 0.0,
    tcp_sigma_deg: float | Sequence[float] = 0.0,
    skew: float = 0.0,
    cameras: list[CameraModel] | None = None,
    seed: int = 0,
    eye_to_hand: bool = False,
) -> tuple[Dataset, SceneTruth]:
    """Simulate a calibration data set of a camera (rig) looking at a target, with its ground truth.

    Parameters
    ----------
    n_stations:
        Number of stations (target / rig placements), named ``shot0``, ``shot1``, ...
    n_cameras:
        Cameras in the rig, named as CalLab does (:func:`camera_names_for`).
    terms:
        Distortion terms of the default cameras (see :mod:`rigcal.camera`).
    planar:
        A planar ``grid`` (z = 0) or a 3-D target (the grid with random z in [0, 0.3 * size]).
    grid, pitch:
        ``(columns, rows)`` of the target and the point spacing (length unit of the scene).
    image_size:
        ``(width, height)`` of the default cameras.
    pixel_sigma:
        Gaussian noise (pixels) added independently to u and v of every observed point.
    outlier_fraction, outlier_range:
        ``round(outlier_fraction * observed points)`` distinct observed points are moved by a
        distance ~ U(*outlier_range) pixels in a uniformly random direction (re-drawn, up to 16
        times, until the point stays inside the image; failing that, towards the image centre).
        They are listed in ``truth.outliers``.
    robot:
        A robot moves the rig (eye-in-hand) or the target (``eye_to_hand``); each station gets the
        robot reading ``Station.T_world_tcp``.  Without a robot, ``Station.T_world_tcp`` is None.
    tcp_sigma_mm, tcp_sigma_deg:
        Noise of the robot readings: ``T_world_tcp_measured = T_world_tcp_true @ Delta`` (right side,
        i.e. the error is expressed in the TCP frame), ``Delta`` a rotation by a rotation vector
        ``w`` and a translation ``dt`` (scene length units), independent per station.  A scalar gives
        isotropic noise, ``w ~ N(0, (tcp_sigma_deg in rad)^2 I3)``, ``dt ~ N(0, tcp_sigma_mm^2 I3)``;
        a 3-vector gives independent, non-identically distributed components with the std of each
        TCP-frame axis (x, y, z), ``w ~ N(0, diag(tcp_sigma_deg in rad)^2)``,
        ``dt ~ N(0, diag(tcp_sigma_mm)^2)``.  Both forms draw the same random numbers, so a scalar
        ``s`` and the vector ``[s, s, s]`` give the same scene.
    skew:
        Skew (pixels) of the default cameras.
    cameras:
        Override the true intrinsics (one model per camera; then ``n_cameras`` is ``len(cameras)``
        and ``terms``, ``image_size``, ``skew`` are not used).  The models are copied and renamed to
        the CalLab camera names.
    seed:
        Seed of ``np.random.default_rng``; the scene depends on nothing else.
    eye_to_hand:
        With ``robot=True``: the rig is fixed in the world and the target is carried by the robot.
        Then ``truth.T_world_cam0`` and ``truth.T_tcp_object`` are set (``T_tcp_cam0`` and
        ``T_world_object`` are None) and ``T_world_tcp_true[s] @ T_tcp_object == T_world_cam0 @
        T_cam0_object[s]``.  The cameras, target poses, pixels and outliers are those of the
        eye-in-hand scene of the same arguments; only the robot part differs.  ``ValueError``
        without ``robot``.

    Returns
    -------
    (dataset, truth):
        ``dataset.stations[s].views[i]`` holds the points camera ``i`` observes at station ``s``
        (in front of it, in the one-to-one region of its distortion, at least 3 px inside the
        image); a camera that observes fewer than 6 points gets an empty view.  Station poses are
        drawn (up to 200 times) until every camera observes at least half of the target.

    Geometry: the target centre is placed at a depth of 0.6..1.2 x the distance ``d0`` at which it
    fills half of cam0's image, near the region all cameras look at; rig camera i > 0 sits
    120 mm (x pitch / 20) from cam0 — camera 1 along +x — aimed at cam0's axis point at ``d0``
    with about 2 degrees of extra random rotation and its own random intrinsics.

    Robot (lengths in mm for a 20 mm pitch, scaled by ``pitch / 20``).  Eye-in-hand: cam0 sits at
    (+-40, +-40, 80..120) mm in the TCP frame, turned by 5..30 degrees about a random axis; the
    target lies on a table at (500..900, -300..300, -50..50) mm in the world, its z axis pointing
    down (then turned by N(0, 5 degrees) about each axis).  Eye-to-hand: the target centre sits at
    (+-40, +-40, 80..120) mm in the TCP frame, its face turned towards +z of the tool (object z along
    TCP -z, then turned by 5..30 degrees about a random axis); cam0 hangs above the workspace at
    (500..900, -300..300, 900..1300) mm in the world looking down (then turned by N(0, 5 degrees)
    about each axis), so the flange points up at it.
    """
    check_count(n_stations, "simulate_scene", "n_stations", 1)
    check_count(n_cameras, "simulate_scene", "n_cameras", 1)
    check_count(seed, "simulate_scene", "seed", 0)
    if n_stations < 1:
        raise InputError(f"at least one station is needed, got {n_stations}", option="n_stations")
    if not 0.0 <= outlier_fraction <= 1.0:
        raise InputError(f"outlier_fraction must be in [0, 1], got {outlier_fraction}", option="outlier_fraction")
    lo, hi = float(outlier_range[0]), float(outlier_range[1])
    if not 0.0 <= lo <= hi:
        raise InputError(f"outlier_range must be 0 <= low <= high, got {outlier_range}")
    for name, value, low in (("pitch", pitch, None), ("pixel_sigma", pixel_sigma, 0.0), ("skew", skew, None)):
        if not math.isfinite(float(value)):
            raise InputError(f"{name} must be a finite number, got {value!r}", option=name)
    if not pitch > 0:
        raise InputError(f"pitch must be positive, got {pitch!r}", option="pitch")
    if pixel_sigma < 0:
        raise InputError(f"pixel_sigma must be non-negative, got {pixel_sigma!r}", option="pixel_sigma")
    w, h = (int(x) for x in image_size)
    if not (0 < w <= 100_000 and 0 < h <= 100_000):
        raise InputError(f"image_size must be 1..100000 px each, got {image_size!r}", option="image_size")
    sig_t = _noise_sigma(tcp_sigma_mm, "tcp_sigma_mm")
    sig_deg = _noise_sigma(tcp_sigma_deg, "tcp_sigma_deg")
    if eye_to_hand and not robot:
        raise InputError("an eye-to-hand scene needs a robot (the robot carries the target)", option="robot")
    if cameras is not None:
        if not cameras:
            raise InputError("cameras must hold at least one camera model")
        if n_cameras not in (1, len(cameras)):
            raise InputError(f"n_cameras={n_cameras} but {len(cameras)} camera models given")
        n_cameras = len(cameras)
    names = camera_names_for(n_cameras)
    rng = np.random.default_rng(seed)
    unit = pitch / 20.0  # scene constants below are in mm for a 20 mm pitch

    # --- cameras and rig ---
    if cameras is None:
        cams = [default_camera(rng, image_size, terms, skew, name) for name in names]
    else:
        cams = [dataclasses.replace(c, name=name, distortion=dict(c.distortion))
                for c, name in zip(cameras, names)]
    X, ids = target_points(grid, pitch, planar, rng)
    size = X[:, :2].max(axis=0) - X[:, :2].min(axis=0)               # (width, height) of the target
    centre_obj = np.array([size[0] / 2.0, size[1] / 2.0, 0.5 * (X[:, 2].min() + X[:, 2].max())])
    c0 = cams[0]
    d0 = max(2.0 * c0.fx * size[0] / c0.width, 2.0 * c0.fy * size[1] / c0.height)
    T_cam_cam0 = _rig_extrinsics(rng, n_cameras, 120.0 * unit, d0)

    # --- station poses and visibility ---
    n_pts = len(X)
    keep_min = min(MIN_POINTS_PER_VIEW, n_pts)
    wanted = max(keep_min, int(math.ceil(0.5 * n_pts)))
    T_cam0_object: list[Array] = []
    masks: list[list[NDArray[np.bool_]]] = []
    uv_true: list[list[Array]] = []
    for _ in range(n_stations):
        best: tuple[int, Array, list, list] | None = None
        for _attempt in range(_MAX_POSE_ATTEMPTS):
            T = _draw_station_pose(rng, cams, T_cam_cam0, d0, centre_obj)
            vis = [visible_mask(cam, transform_points(Tc @ T, X)) for cam, Tc in zip(cams, T_cam_cam0)]
            worst = min(int(m.sum()) for m, _ in vis)
            if best is None or worst > best[0]:
                best = (worst, T, [m for m, _ in vis], [uv for _, uv in vis])
            if worst >= wanted:
                break
        assert best is not None
        _, T, m, uv = best
        m = [mi if mi.sum() >= keep_min else np.zeros_like(mi) for mi in m]
        T_cam0_object.append(T)
        masks.append(m)
        uv_true.append(uv)

    # --- pixel noise (drawn for every observed point, whatever sigma is) ---
    sel_st, sel_cam, sel_idx, uv_list = [], [], [], []
    for s in range(n_stations):
        for c in range(n_cameras):
            idx = np.flatnonzero(masks[s][c])
            sel_st.append(np.full(len(idx), s))
            sel_cam.append(np.full(len(idx), c))
            sel_idx.append(idx)
            uv_list.append(uv_true[s][c][idx])
    st_all = np.concatenate(sel_st).astype(np.int64)
    cam_all = np.concatenate(sel_cam).astype(np.int64)
    idx_all = np.concatenate(sel_idx).astype(np.int64)
    uv_all = np.concatenate(uv_list).reshape(-1, 2)
    uv_all = uv_all + rng.standard_normal(uv_all.shape) * pixel_sigma

    # --- gross outliers ---
    n_obs = len(uv_all)
    n_out = int(round(outlier_fraction * n_obs))
    pick = np.sort(rng.choice(n_obs, size=n_out, replace=False)) if n_out else np.zeros(0, np.int64)
    dist = rng.uniform(lo, hi, n_out)
    ang = rng.uniform(0.0, 2.0 * np.pi, (n_out, _OUTLIER_DIRECTIONS))
    if n_out:
        wh = np.array([cams[c].image_size for c in cam_all[pick]], dtype=float)
        p0 = uv_all[pick]
        cand = p0[:, None, :] + dist[:, None, None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        ok = ((cand >= -0.5) & (cand <= wh[:, None, :] - 0.5)).all(axis=-1)
        first = np.argmax(ok, axis=1)
        moved = cand[np.arange(n_out), first]
        none_ok = ~ok.any(axis=1)
        if none_ok.any():
            to_centre = (wh[none_ok] - 1.0) / 2.0 - p0[none_ok]
            to_centre /= np.maximum(np.linalg.norm(to_centre, axis=1, keepdims=True), 1e-12)
            moved[none_ok] = p0[none_ok] + dist[none_ok, None] * to_centre
        uv_all[pick] = moved
    outliers = sorted((int(st_all[k]), int(cam_all[k]), int(ids[idx_all[k]])) for k in pick)

    # --- robot (eye-in-hand, or eye-to-hand) ---
    T_tcp_cam0 = T_world_object = T_world_cam0 = T_tcp_object = None
    T_true = T_meas = None
    if robot and eye_to_hand:
        # the target on the flange: its centre ~100 mm out along the tool axis, its face (object -z)
        # looking out along the tool axis (TCP +z), then turned about a random axis
        R_to = matrix_from_rotvec([np.pi, 0.0, 0.0]) @ matrix_from_rotvec(
            _random_rotvec(rng, np.deg2rad(5), np.deg2rad(30)))
        c_tcp = unit * np.array([rng.uniform(-40, 40), rng.uniform(-40, 40), rng.uniform(80, 120)])
        T_tcp_object = transform_from_Rt(R_to, c_tcp - R_to @ centre_obj)
        # the rig hangs above the workspace, cam0 looking down (its z axis along world -z)
        R_wc = matrix_from_rotvec([np.pi, 0.0, 0.0]) @ matrix_from_rotvec(rng.normal(0, np.deg2rad(5), 3))
        t_wc = unit * np.array([rng.uniform(500, 900), rng.uniform(-300, 300), rng.uniform(900, 1300)])
        T_world_cam0 = transform_from_Rt(R_wc, t_wc)
        T_object_tcp = invert_transform(T_tcp_object)
        T_true = [T_world_cam0 @ T @ T_object_tcp for T in T_cam0_object]
        sig_r = np.deg2rad(sig_deg)
        T_meas = [_perturb(rng, T, sig_t, sig_r) for T in T_true]
    elif robot:
        t_he = unit * np.array([rng.uniform(-40, 40), rng.uniform(-40, 40), rng.uniform(80, 120)])
        T_tcp_cam0 = transform_from_Rt(matrix_from_rotvec(_random_rotvec(rng, np.deg2rad(5), np.deg2rad(30))),
                                       t_he)
        # the target lies on a table in front of the robot, its z axis pointing down (away from the camera)
        R_wo = matrix_from_rotvec([np.pi, 0.0, 0.0]) @ matrix_from_rotvec(rng.normal(0, np.deg2rad(5), 3))
        t_wo = unit * np.array([rng.uniform(500, 900), rng.uniform(-300, 300), rng.uniform(-50, 50)])
        T_world_object = transform_from_Rt(R_wo, t_wo)
        T_cam0_tcp = invert_transform(T_tcp_cam0)
        T_true = [T_world_object @ invert_transform(T) @ T_cam0_tcp for T in T_cam0_object]
        sig_r = np.deg2rad(sig_deg)
        T_meas = [_perturb(rng, T, sig_t, sig_r) for T in T_true]

    # --- assemble ---
    starts = np.searchsorted(st_all * n_cameras + cam_all, np.arange(n_stations * n_cameras + 1))
    stations = []
    for s in range(n_stations):
        views = []
        for c in range(n_cameras):
            a, b = starts[s * n_cameras + c], starts[s * n_cameras + c + 1]
            k = idx_all[a:b]
            views.append(View(object_points=X[k].copy(), image_points=uv_all[a:b].copy(),
                              image_size=cams[c].image_size, point_ids=ids[k].copy()))
        stations.append(Station(views=views, T_world_tcp=None if T_meas is None else T_meas[s].copy(),
                                name=f"shot{s}"))
    dataset = Dataset(stations=stations, camera_names=list(names))
    truth = SceneTruth(cameras=cams, T_cam_cam0=T_cam_cam0, T_cam0_object=T_cam0_object,
                       T_tcp_cam0=T_tcp_cam0, T_world_object=T_world_object, T_world_tcp_true=T_true,
                       T_world_tcp_measured=T_meas, pixel_sigma=float(pixel_sigma), outliers=outliers,
                       T_world_cam0=T_world_cam0, T_tcp_object=T_tcp_object)
    return dataset, truth


def sensor_toml_text(camera: CameraModel, pitch_mm: float = 0.005) -> str:
    """Tsai's sensor data of a simulated pinhole camera, as ``rigcal compare-methods --sensor`` reads them: a
    sensor element pitch ``dy = pitch_mm`` and ``dx = dy fy / fx`` (Tsai's ``fx = f / dx``, ``fy = f / dy``
    with sx = 1), ``Ncx = Nfx`` = the image width, ``(Cx, Cy)`` the true principal point."""
    dy = float(pitch_mm)
    dx = dy * camera.fy / camera.fx
    return ("# Tsai's sensor data of the simulated camera " + repr(camera.name) + " (rigcal compare-methods --sensor)\n"
            "[sensor]\n"
            f"dx = {dx!r}        # mm, sensor element pitch in x (dy fy / fx)\n"
            f"dy = {dy!r}        # mm\n"
            f"Ncx = {int(camera.width)}\n"
            f"Nfx = {int(camera.width)}\n"
            f"Cx = {float(camera.cx)!r}    # px: the true principal point\n"
            f"Cy = {float(camera.cy)!r}\n")


def write_scene(folder: str | Path, dataset: Dataset, truth: SceneTruth, project: str = "shot",
                overwrite: bool = False) -> list[Path]:
    """Write a simulated scene: CalLab ``<project><i>.pts`` files and ``truth.json`` into ``folder``.

    The .pts files go through :func:`rigcal.io.pts.write_pts_folder`; ``truth.json`` is
    :meth:`SceneTruth.save_json`.  An existing ``truth.json`` is refused (FileExistsError, nothing
    written) unless ``overwrite``.  Returns the written paths: the .pts files, then ``truth.json``.
    """
    folder = Path(folder)
    truth_path = folder / "truth.json"
    if truth_path.exists() and not overwrite:
        raise OutputExistsError(truth_path)
    folder.mkdir(parents=True, exist_ok=True)
    # a simulated station's name is its number: in the files it is the file's own name, <project><i>
    named = Dataset([dataclasses.replace(s, name=f"{project}{i}") for i, s in enumerate(dataset.stations)],
                    list(dataset.camera_names))
    paths = [Path(p) for p in write_pts_folder(named, folder, project=project, overwrite=overwrite)]
    truth.save_json(truth_path)
    return paths + [truth_path]
