"""The simulated camera-projector scanner of seed 001 (Tiscareño et al.), the scene every Monte Carlo
pipeline runs on.

* The camera: ``width x height`` pixels of pitch ``dx, dy`` (mm), focal length ``f`` (mm), image centre
  ``(Cu, Cv)``, radial distortion ``k1`` (1/mm^2) in Tsai's model (``X_u = X_d (1 + k1 r_d^2)`` in sensor
  millimetres) — the seed's 1280 x 1024, 0.0067 mm, k1 = 0.0015 (f = 16 mm is not given there).
* The calibration target: two perpendicular 8 x 8 grids of 20 mm pitch (a 3-D target: DLT and Tsai need
  non-coplanar points), seen from ``views`` poses about 0.7 m away; the world frame is the target's
  frame in the first view, which DLT and Tsai calibrate from, and Zhang (Stage 1) uses them all.
* The projector: a pinhole ``proj_width x proj_height`` (the seed's 1024 x 768) with focal length
  ``proj_f_px`` pixels, ``baseline`` mm beside the camera and turned ``toe_in_deg`` towards it; it
  projects a grid of its pixels onto ``planes`` planes ``z = z_k`` of the world, where the camera sees
  them (the projector "as an inverse camera", calibrated by DLT through the camera).
* Test points: a grid on the plane z = 0, for the measurement errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from rigcal import geometry as geo
from rigcal.camera import CameraModel
from rigcal.classical.tsai import SensorData, _distort
from rigcal.errors import InputError

Array = NDArray[np.float64]


@dataclass(frozen=True)
class SceneSpec:
    """The scene's numbers (module docstring); every one may be set in the scenario's ``[scene]`` table."""

    width: int = 1280
    height: int = 1024
    dx: float = 0.0067
    dy: float = 0.0067
    f: float = 16.0
    Cu: float = 640.0
    Cv: float = 512.0
    k1: float = 0.0015
    views: int = 6
    distance: float = 700.0
    proj_width: int = 1024
    proj_height: int = 768
    proj_f_px: float = 1800.0
    baseline: float = 200.0
    toe_in_deg: float = 14.0
    planes: tuple[float, ...] = (0.0, 40.0, 80.0)
    pattern: tuple[int, int] = (10, 8)
    test_grid: tuple[int, int] = (7, 7)
    test_extent: float = 60.0
    test_z: float = 0.0
    #: seed 001's protocol for Tsai: after the calibration (given erroneous dx, dy, Cu, Cv) the scanner
    #: works with its nominal camera data and the calibrated f, k1 and pose (False: with the erroneous
    #: data throughout, which is self-consistent and hides most of the error)
    tsai_measures_nominal: bool = True
    layout_seed: int = 0

    def __post_init__(self) -> None:
        for name in ("dx", "dy", "f", "distance", "proj_f_px", "test_extent"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
                raise InputError(f"scene: {name} must be a positive number, got {v!r}")
        for name in ("width", "height", "proj_width", "proj_height", "views"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InputError(f"scene: {name} must be a whole number >= 1, got {v!r}")
        if self.views < 3:
            raise InputError(f"scene: Zhang needs at least 3 views, got views = {self.views}")
        if len(set(self.planes)) < 2:
            raise InputError("scene: the projector's DLT needs points on at least 2 distinct planes")

    @property
    def sensor(self) -> SensorData:
        return SensorData(dx=self.dx, dy=self.dy, Ncx=self.width, Nfx=self.width, Cx=self.Cu, Cy=self.Cv)


def target_points() -> Array:
    """The 3-D target (128, 3): two perpendicular 8 x 8 grids, 20 mm pitch."""
    g = np.arange(8) * 20.0 - 70
    a, b = np.meshgrid(g, g)
    return np.concatenate([np.stack([a.ravel(), b.ravel(), np.zeros(64)], 1),
                           np.stack([a.ravel(), np.zeros(64), b.ravel() + 80], 1)])


def tsai_pixels(spec: SceneSpec, sensor: SensorData, T_cam_world: Array, X: Array) -> Array:
    """Pixels of world points through the true camera (Tsai's model with ``spec.k1``)."""
    p = X @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    Xd, Yd, _, _ = _distort(spec.f * p[:, 0] / p[:, 2], spec.f * p[:, 1] / p[:, 2], spec.k1)
    return np.stack([Xd / sensor.dxp + sensor.Cx, Yd / sensor.dy + sensor.Cy], 1)


def tsai_rays(sensor: SensorData, f: float, k1: float, uv: Array, sx: float = 1.0) -> Array:
    """Normalised rays (n, 2) of pixels through Tsai's model (closed form: ``X_u = X_d (1 + k1 r_d^2)``)."""
    xd = (uv[:, 0] - sensor.Cx) * sensor.dxp / sx
    yd = (uv[:, 1] - sensor.Cy) * sensor.dy
    g = 1.0 + k1 * (xd * xd + yd * yd)
    return np.stack([xd * g / f, yd * g / f], 1)


def plane_intersection(rays: Array, T_cam_world: Array, z: float | Array) -> Array:
    """World points (n, 3) where camera rays (n, 2: x, y at depth 1) meet the planes ``Z = z`` of the world."""
    R, t = T_cam_world[:3, :3], T_cam_world[:3, 3]
    d = np.column_stack([rays, np.ones(len(rays))]) @ R             # R^T (x, y, 1): directions in the world
    o = -R.T @ t                                                   # the centre in the world
    s = (np.asarray(z, dtype=float) - o[2]) / d[:, 2]
    return o + s[:, None] * d


@dataclass
class Scene:
    """The true scene: camera and projector, their poses in the world, and every observation's truth."""

    spec: SceneSpec
    camera_views: list[Array]                 # T_cam_world of each target view (view 0: the world)
    T_proj_world: Array
    K_proj: Array
    X_target: Array                           # (128, 3)
    uv_target: list[Array]                    # true camera pixels of the target per view
    proj_uv: Array                            # (P, 2) projector pattern pixels (exact)
    plane_z: Array                            # (P,) the plane of each projected point
    X_projected: Array                        # (P, 3) where they land
    uv_projected: Array                       # (P, 2) the camera's true pixels of them
    X_test: Array                             # (T, 3) on z = 0
    uv_test_cam: Array                        # true camera pixels of the test points
    uv_test_proj: Array                       # their projector pixels
    camera_model: CameraModel = field(repr=False, default=None)   # rigcal's model of the true camera

    @property
    def T_cam_world(self) -> Array:
        return self.camera_views[0]


def build_scene(spec: SceneSpec | None = None) -> Scene:
    """The scene of ``spec`` (module docstring); deterministic (``layout_seed``)."""
    spec = spec or SceneSpec()
    rng = np.random.default_rng(spec.layout_seed)
    sensor = spec.sensor
    views = [geo.transform_from_Rt(geo.matrix_from_rotvec(rng.normal(0, 0.25, 3) + [0.3, 0, 0]),
                                   [rng.normal(0, 20), rng.normal(0, 20), spec.distance + rng.normal(0, 60)])
             for _ in range(spec.views)]
    X = target_points()
    uv_t = [tsai_pixels(spec, sensor, T, X) for T in views]
    T_cw = views[0]
    # the projector beside the camera, turned towards the target's centre
    a = math.radians(spec.toe_in_deg)
    T_proj_cam = geo.transform_from_Rt(geo.matrix_from_rotvec([0.0, a, 0.0]),
                                       geo.matrix_from_rotvec([0.0, a, 0.0]) @ np.array([-spec.baseline, 0.0, 0.0]))
    T_pw = T_proj_cam @ T_cw
    K_p = np.array([[spec.proj_f_px, 0.0, spec.proj_width / 2 - 0.5], [0.0, spec.proj_f_px, spec.proj_height / 2 - 0.5],
                    [0.0, 0.0, 1.0]])
    # the pattern's centre part: on the planes it covers about the target's extent, the region the
    # camera is calibrated over (beyond it a 7th-order fit extrapolates)
    gu = np.linspace(0.36, 0.64, spec.pattern[0]) * spec.proj_width
    gv = np.linspace(0.33, 0.67, spec.pattern[1]) * spec.proj_height
    uu, vv = np.meshgrid(gu, gv)
    grid = np.stack([uu.ravel(), vv.ravel()], 1)
    proj_uv = np.concatenate([grid] * len(spec.planes))
    plane_z = np.repeat(np.asarray(spec.planes, dtype=float), len(grid))
    rays_p = (np.column_stack([proj_uv, np.ones(len(proj_uv))]) @ np.linalg.inv(K_p).T)[:, :2]
    X_proj = plane_intersection(rays_p, T_pw, plane_z)
    uv_proj = tsai_pixels(spec, sensor, T_cw, X_proj)
    g = np.linspace(-spec.test_extent, spec.test_extent, spec.test_grid[0])
    h = np.linspace(-spec.test_extent, spec.test_extent, spec.test_grid[1])
    a_, b_ = np.meshgrid(g, h)
    X_test = np.stack([a_.ravel(), b_.ravel(), np.full(a_.size, spec.test_z)], 1)
    uv_tc = tsai_pixels(spec, sensor, T_cw, X_test)
    pp = X_test @ T_pw[:3, :3].T + T_pw[:3, 3]
    uv_tp = (pp / pp[:, 2:3]) @ K_p.T
    kf = spec.k1 * spec.f ** 2
    cam = CameraModel(spec.width, spec.height, spec.f / sensor.dxp, spec.f / spec.dy, spec.Cu, spec.Cv,
                      terms=("radial3", "radial5", "radial7"), distortion={"k1": -kf, "k2": 3 * kf ** 2,
                                                                            "k3": -12 * kf ** 3})
    for name, uv, (w, h_) in (("target", np.concatenate(uv_t), (spec.width, spec.height)),
                              ("projected points", uv_proj, (spec.width, spec.height)),
                              ("test points", uv_tc, (spec.width, spec.height)),
                              ("projector test points", uv_tp[:, :2], (spec.proj_width, spec.proj_height))):
        if not (np.all(np.isfinite(uv)) and np.all((uv >= 0) & (uv <= [w, h_]))):
            raise InputError(f"scene: the {name} leave the image; change the scene's geometry")
    return Scene(spec, views, T_pw, K_p, X, uv_t, proj_uv, plane_z, X_proj, uv_proj, X_test, uv_tc, uv_tp[:, :2], cam)
