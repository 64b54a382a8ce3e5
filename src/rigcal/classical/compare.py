"""DLT, Tsai and Zhang side by side on the same data (``rigcal compare-methods``).

Tiscareño et al. (seed 001) compare the three classical methods by their parameters and by how their
errors reach a measurement.  :func:`compare_methods` runs them on one data set (camera 0 of a
:class:`~rigcal.dataset.Dataset`), holding out a fraction of every view's points:

* **Zhang** — rigcal's Stage 1 on every view's training points: Zhang's closed form (DLT for 3-D
  targets), then the maximum-likelihood bundle adjustment with the chosen distortion terms.
* **DLT** — :mod:`rigcal.classical.dlt` (linear, distortion ignored) on the *reference view*: the view
  with the most points, which must be non-coplanar (a 3-D target); the std are the first-order
  (Cramér–Rao) std of the pinhole-with-skew parameters at the DLT solution, with the pixel sigma of
  its residuals.
* **Tsai** — :mod:`rigcal.classical.tsai` on the reference view (coplanar or not), with the sensor data;
  its pinhole equivalents ``fx = f sx / dx'``, ``fy = f / dy`` are reported beside f and k1.

For each: the intrinsics with std, the pose of the reference view, the reprojection RMS of the
training points, and on the held-out points the 2-D RMS (pixels) and the 3-D error (target units): the
distance of each held-out object point from the ray its pixel back-projects to.  The held-out figures
leave out the gross points of the data (:func:`compare_methods`), for every method alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from rigcal import geometry as geo
from rigcal.analysis.crb import cramer_rao_covariance
from rigcal.calib.bundle import IntrinsicsOptions
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.classical.dlt import dlt_calibrate, project_with_matrix
from rigcal.classical.tsai import SensorData, tsai_calibrate
from rigcal.dataset import Dataset, Station, View
from rigcal.errors import DegenerateDataError, InputError, RigcalError
from rigcal.solve import robust_rms_norm

Array = NDArray[np.float64]

INTRINSICS = ("fx", "fy", "cx", "cy", "skew", "k1")
POSE = ("rx", "ry", "rz", "tx", "ty", "tz")


@dataclass
class MethodResult:
    """One row of the comparison; ``note`` says why a method did not run (then the numbers are NaN)."""

    method: str
    view: str
    values: dict[str, float] = field(default_factory=dict)
    std: dict[str, float] = field(default_factory=dict)
    pose: dict[str, float] = field(default_factory=dict)
    train_rms_px: float = math.nan
    holdout_rms_px: float = math.nan
    holdout_3d: float = math.nan
    #: held-out points left out as gross errors of the data (:func:`compare_methods`)
    holdout_excluded: int = 0
    note: str = ""

    def to_dict(self) -> dict:
        f = lambda d: {k: float(v) for k, v in d.items()}  # noqa: E731 - numpy scalars to JSON numbers
        return {"method": self.method, "view": self.view, "intrinsics": f(self.values), "std": f(self.std),
                "pose": f(self.pose), "train_rms_px": self.train_rms_px, "holdout_rms_px": self.holdout_rms_px,
                "holdout_3d_error": self.holdout_3d, "holdout_excluded": self.holdout_excluded, "note": self.note}


def _split(n: int, fraction: float, rng: np.random.Generator) -> NDArray[np.bool_]:
    """Mask of the held-out points of a view of n points (at least 1 when fraction > 0, and at least
    6 kept)."""
    k = min(int(round(fraction * n)), max(n - 6, 0))
    if fraction > 0:
        k = max(k, 1 if n > 6 else 0)
    mask = np.zeros(n, bool)
    mask[rng.choice(n, size=k, replace=False)] = True
    return mask


def _ray_distance(X: Array, origin: Array, direction: Array) -> Array:
    """Distance of points X (n, 3) from rays (origin (3,) or (n, 3), direction (n, 3)), object frame."""
    d = direction / np.linalg.norm(direction, axis=1, keepdims=True)
    v = X - origin
    return np.linalg.norm(v - np.sum(v * d, axis=1, keepdims=True) * d, axis=1)


def _pose_dict(T: Array) -> dict[str, float]:
    rt = geo.rt_from_transform(T)
    return dict(zip(POSE, [float(x) for x in rt]))


def _rms(r: Array) -> float:
    return float(np.sqrt(np.mean(np.sum(r ** 2, axis=1)))) if len(r) else math.nan


#: a held-out point whose error under the robust method (Zhang: outlier rejection) exceeds this many
#: robust RMS of the held-out errors is a gross point of the data, left out of every method's figures
HOLDOUT_REJECT_K = 3.0


def compare_methods(dataset: Dataset, sensor: SensorData | None = None, holdout: float = 0.2,
                    terms: tuple[str, ...] = ("radial3",), seed: int = 0) -> list[MethodResult]:
    """Zhang, DLT and Tsai on camera 0 of ``dataset`` (module docstring): one :class:`MethodResult` each.

    The held-out figures are on the held-out *inliers*: a held-out point whose error under Zhang's
    calibration (the one method with outlier rejection) exceeds :data:`HOLDOUT_REJECT_K` robust RMS is a
    gross point of the data and counts for no method (each row says how many were left out)."""
    if not (0.0 <= holdout < 1.0):
        raise InputError(f"holdout must be a fraction in [0, 1), got {holdout!r}", option="holdout")
    rng = np.random.default_rng(seed)
    views = [(s, st.views[0]) for s, st in enumerate(dataset.stations) if st.views and st.views[0].n_points >= 6]
    if not views:
        raise DegenerateDataError("compare-methods: no view of camera 0 has 6 or more points")
    held = {s: _split(v.n_points, holdout, rng) for s, v in views}
    ref_s, ref_v = max(views, key=lambda sv: sv[1].n_points)
    ref_name = dataset.stations[ref_s].name
    ref_train = ~held[ref_s]
    X_ref, uv_ref = ref_v.object_points[ref_train], ref_v.image_points[ref_train]
    X_ref_h, uv_ref_h = ref_v.object_points[held[ref_s]], ref_v.image_points[held[ref_s]]
    zhang, gross = _zhang(dataset, views, held, terms, ref_s, ref_name)
    # the reference view's held-out inliers (Zhang's verdict) for the single-view methods
    good = np.ones(int(held[ref_s].sum()), bool) if gross.get(ref_s) is None else ~gross[ref_s]
    out = [zhang, _dlt(X_ref, uv_ref, X_ref_h[good], uv_ref_h[good], ref_v, ref_name)]
    out.append(_tsai(X_ref, uv_ref, X_ref_h[good], uv_ref_h[good], sensor, ref_name))
    for row in out[1:]:
        if not row.note:
            row.holdout_excluded = int((~good).sum())
    return out


def _zhang(dataset: Dataset, views, held, terms, ref_s: int, ref_name: str
           ) -> tuple[MethodResult, dict[int, NDArray[np.bool_]]]:
    """Zhang's row and, per station, which of its held-out points are gross (module docstring)."""
    row = MethodResult("zhang", f"all {len(views)} views")
    stations = []
    for s, v in views:
        keep = ~held[s]
        stations.append(Station([View(v.object_points[keep], v.image_points[keep], v.image_size,
                                      None if v.point_ids is None else v.point_ids[keep])],
                                name=dataset.stations[s].name))
    try:
        cal = calibrate_stage1(Dataset(stations, dataset.camera_names[:1]), Stage1Options(terms=tuple(terms)))
    except RigcalError as e:
        row.note = f"not computed: {e}"
        return row, {}
    cam = cal.cameras[0]
    std = cal.covariance.std()
    row.values = {k: float(getattr(cam, k)) if k != "k1" else float(cam.distortion.get("k1", math.nan))
                  for k in INTRINSICS}
    row.std = {k: float(std.get(f"{cal.camera_names[0]}.{k}", 0.0)) for k in INTRINSICS if k != "skew"}
    idx = [i for i, (s, _) in enumerate(views) if s == ref_s][0]
    if cal.T_cam0_object[idx] is not None:
        row.pose = _pose_dict(cal.T_cam0_object[idx])
    r = cal.residuals[cal.inlier]
    row.train_rms_px = _rms(r[np.isfinite(r[:, 0])])
    pred, dist, where = [], [], []
    for i, (s, v) in enumerate(views):
        h = held[s]
        T = cal.T_cam0_object[i]
        if not h.any() or T is None:
            continue
        p = geo.transform_points(T, v.object_points[h])
        pred.append(cam.project(p) - v.image_points[h])
        rays = cam.unproject(v.image_points[h]) @ T[:3, :3]            # directions in the object frame
        dist.append(_ray_distance(v.object_points[h], geo.invert_transform(T)[:3, 3], rays))
        where.append(s)
    gross: dict[int, NDArray[np.bool_]] = {}
    if pred:
        norms = np.linalg.norm(np.concatenate(pred), axis=1)
        bad = ~(norms <= HOLDOUT_REJECT_K * robust_rms_norm(norms[np.isfinite(norms)]))
        pieces = np.split(bad, np.cumsum([len(x) for x in pred])[:-1])
        gross = dict(zip(where, pieces))
        keep = ~bad
        row.holdout_rms_px = _rms(np.concatenate(pred)[keep])
        row.holdout_3d = float(np.sqrt(np.mean(np.concatenate(dist)[keep] ** 2)))
        row.holdout_excluded = int(bad.sum())
    return row, gross


def _dlt(X, uv, Xh, uvh, view: View, ref_name: str) -> MethodResult:
    row = MethodResult("dlt", ref_name)
    try:
        res = dlt_calibrate(X, uv)
    except RigcalError as e:
        row.note = f"not applicable: {e}"
        return row
    K = res.K
    row.values = {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2], "skew": K[0, 1], "k1": math.nan}
    row.values = {k: float(v) for k, v in row.values.items()}
    row.pose = _pose_dict(res.T_cam_world)
    row.train_rms_px = res.rms_px
    dof = 2 * len(X) - 11
    sigma = math.sqrt(float(np.sum(res.residuals ** 2)) / dof) if dof > 0 else math.nan
    cam = res.camera(view.image_size)
    if math.isfinite(sigma) and sigma > 0:
        data = Dataset([Station([View(X, uv, view.image_size)])], ["cam0"])
        names, cov = cramer_rao_covariance(data, [cam], [np.eye(4)], [res.T_cam_world], sigma,
                                           IntrinsicsOptions(estimate_skew=True))
        sd = np.sqrt(np.maximum(np.diag(cov.global_cov), 0.0))
        row.std = {n.split(".", 1)[1]: float(v) for n, v in zip(names, sd)}
    if len(Xh):
        row.holdout_rms_px = _rms(project_with_matrix(res.P, Xh) - uvh)
        T = res.T_cam_world
        rays = (np.linalg.solve(K, np.column_stack([uvh, np.ones(len(uvh))]).T).T) @ T[:3, :3]
        row.holdout_3d = float(np.sqrt(np.mean(_ray_distance(Xh, geo.invert_transform(T)[:3, 3], rays) ** 2)))
    return row


def _tsai(X, uv, Xh, uvh, sensor: SensorData | None, ref_name: str) -> MethodResult:
    row = MethodResult("tsai", ref_name)
    if sensor is None:
        row.note = "not run: Tsai's method needs the camera's sensor data (dx, dy, Ncx, Nfx, Cx, Cy)"
        return row
    try:
        res = tsai_calibrate(X, uv, sensor)
    except RigcalError as e:
        row.note = f"not computed: {e}"
        return row
    s = res.sensor
    row.values = {k: float(v) for k, v in {"fx": res.f * s.sx / s.dxp, "fy": res.f / s.dy, "cx": s.Cx, "cy": s.Cy,
                                           "skew": 0.0, "k1": res.k1, "f_mm": res.f, "sx": s.sx}.items()}
    std = res.std()
    row.std = {"fx": std.get("f", math.nan) * s.sx / s.dxp, "fy": std.get("f", math.nan) / s.dy,
               "k1": std.get("k1", math.nan), "f_mm": std.get("f", math.nan)}
    if "sx" in std:
        row.std["sx"] = std["sx"]
    row.pose = _pose_dict(res.T_cam_world)
    row.train_rms_px = res.rms_px
    if len(Xh):
        row.holdout_rms_px = _rms(res.project(Xh) - uvh)
        # the ray of a pixel: (Xu, Yu, f) in the camera frame, Xu = Xd (1 + k1 r^2)
        Xd = s.dxp * (uvh[:, 0] - s.Cx) / s.sx
        Yd = s.dy * (uvh[:, 1] - s.Cy)
        g = 1.0 + res.k1 * (Xd ** 2 + Yd ** 2)
        T = res.T_cam_world
        rays = np.column_stack([Xd * g, Yd * g, np.full(len(Xd), res.f)]) @ T[:3, :3]
        row.holdout_3d = float(np.sqrt(np.mean(_ray_distance(Xh, geo.invert_transform(T)[:3, 3], rays) ** 2)))
    return row
