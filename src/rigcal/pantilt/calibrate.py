"""Calibration of pan-tilt cameras from one (or a few) unknown stationary points (seed 004, eq. 10).

Unknowns: the 19 parameters of every camera (:mod:`rigcal.pantilt.model`; with ``k1, k2`` when the
design gives them) and the position of every point in the robot base; data: the pixels of the points
over many robot/pan/tilt configurations, all cameras in one solve (they share the robot readings and
the points).  Maximum likelihood with independent Gaussian pixel noise: rigcal's dense
Levenberg-Marquardt (:func:`rigcal.solve.dense.dense_levenberg_marquardt`) from the "as designed"
values, each point started by triangulating it with the design.

Identifiability (docs/pantilt.md): the image depends on f, px, py only through ``f px`` and ``f py``
together with where frame 3 sits (moving it along its z axis while f changes keeps the projection
centre ``(u0/px, v0/py, -f)``), so ``f`` of each camera is held at its design value: that is the
gauge.  Any further direction the data leave undetermined is found from the Jacobian (column-scaled,
its smallest singular value against the largest below :data:`RANK_TOL`) and the parameter that
carries it most is held too; the result lists what was estimated (``identifiable``) and gives
``None`` as the std of the rest.  Degenerate data are refused with the reason: a pan or tilt axis that
never moved, a point seen by one camera only, fewer residuals than unknowns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rigcal.errors import DegenerateDataError, InputError
from rigcal.io.pantilt import Design, PanTiltObservations, check_ptu_json
from rigcal.pantilt.model import ANGLES, DISTORTION, PARAMS, project
from rigcal.solve.covariance import covariance_from_jacobian
from rigcal.solve.dense import dense_levenberg_marquardt
from rigcal.solve.termination import SolverReport

Array = NDArray[np.float64]

#: relative singular value below which a direction of the scaled Jacobian counts as undetermined
RANK_TOL = 1e-8
#: the gauge: held at the design value in every camera
GAUGE = ("f",)


def to_internal(params: dict[str, float]) -> dict[str, float]:
    """File units (degrees) to the model's (radians)."""
    return {k: math.radians(v) if k in ANGLES else float(v) for k, v in params.items()}


def to_file(params: dict[str, float]) -> dict[str, float]:
    return {k: math.degrees(v) if k in ANGLES else float(v) for k, v in params.items()}


def robot_internal(robot: Array) -> Array:
    """Robot readings (N, 6) in mm and degrees to mm and radians."""
    out = np.array(robot, dtype=float)
    out[:, 3:] = np.radians(out[:, 3:])
    return out


@dataclass
class Problem:
    """The unknowns' layout: ``names`` ("CAM.PARAM", "point.LABEL.X"), the full vector ``x0`` (internal
    units), per camera its parameter names, and the observations' camera/point indices."""

    design: Design
    obs: PanTiltObservations
    camera_names: list[str]
    camera_params: dict[str, tuple[str, ...]]
    point_labels: list[str]
    names: list[str]
    x0: Array
    cam_index: NDArray[np.int64]
    point_index: NDArray[np.int64]

    def unpack(self, x: Array) -> tuple[dict[str, dict[str, float]], Array]:
        thetas, k = {}, 0
        for c in self.camera_names:
            ps = self.camera_params[c]
            thetas[c] = dict(zip(ps, x[k:k + len(ps)].tolist()))
            k += len(ps)
        return thetas, x[k:].reshape(-1, 3)

    def residuals_and_jacobian(self, x: Array, jacobians: bool = True) -> tuple[Array, Array | None]:
        """Residuals (2N,) (model - observed, px) and the Jacobian (2N, len(x))."""
        thetas, X = self.unpack(x)
        robot = robot_internal(self.obs.robot)
        pan, tilt = np.radians(self.obs.pan), np.radians(self.obs.tilt)
        n = len(self.obs.config)
        r = np.zeros((n, 2))
        J = np.zeros((n, 2, len(x))) if jacobians else None
        offset = 0
        point_offset = sum(len(self.camera_params[c]) for c in self.camera_names)
        for c, name in enumerate(self.camera_names):
            ps = self.camera_params[name]
            sel = np.flatnonzero(self.cam_index == c)
            if sel.size:
                uv, Jt, JX = project(thetas[name], robot[sel], pan[sel], tilt[sel], X[self.point_index[sel]],
                                     jacobians, ps)
                r[sel] = uv - self.obs.uv[sel]
                if jacobians:
                    J[sel, :, offset:offset + len(ps)] = Jt
                    for k, p in enumerate(self.point_index[sel]):
                        J[sel[k], :, point_offset + 3 * p:point_offset + 3 * p + 3] = JX[k]
            offset += len(ps)
        return r.ravel(), (None if J is None else J.reshape(2 * n, len(x)))


def build_problem(design: Design, obs: PanTiltObservations) -> Problem:
    """The unknowns and their design values; refuses degenerate data (module docstring)."""
    names_c = list(design.cameras)
    cam_index = np.array([names_c.index(c) for c in obs.camera])
    labels = sorted(set(obs.point), key=lambda s: (len(s), s))
    point_index = np.array([labels.index(p) for p in obs.point])
    if not np.all(np.isfinite(obs.uv)):
        raise InputError(f"{obs.source}: every row needs its pixel u, v")
    for p, label in enumerate(labels):
        seen_by = {obs.camera[k] for k in np.flatnonzero(point_index == p)}
        if len(seen_by) < 2 and len(names_c) > 1:
            raise DegenerateDataError(f"point {label or '(the point)'} is seen by camera {seen_by.pop()} only: "
                                      "every camera must see it (one solve ties the cameras through it)")
    for c, name in enumerate(names_c):
        sel = cam_index == c
        if not sel.any():
            raise DegenerateDataError(f"camera {name} has no observations")
        for axis, values in (("pan", obs.pan[sel]), ("tilt", obs.tilt[sel])):
            if np.ptp(values) < 1e-6:
                raise DegenerateDataError(f"camera {name}: the {axis} never moved ({values[0]:g} degrees in every "
                                          f"configuration): its axis cannot be calibrated")
    camera_params = {n: PARAMS + (DISTORTION if design.cameras[n].distortion else ()) for n in names_c}
    names, x0 = [], []
    for n in names_c:
        internal = to_internal(design.cameras[n].params)
        names += [f"{n}.{p}" for p in camera_params[n]]
        x0 += [internal.get(p, 0.0) for p in camera_params[n]]
    for label in labels:
        names += [f"point{'.' + label if label else ''}.{a}" for a in "XYZ"]
        x0 += list(design.point)
    return Problem(design, obs, names_c, camera_params, labels, names, np.array(x0), cam_index, point_index)


def _start_points(problem: Problem, x: Array, free_points: list[int]) -> Array:
    """Each point triangulated with the design parameters (Gauss-Newton on its pixels only)."""
    x = x.copy()
    for _ in range(30):
        r, J = problem.residuals_and_jacobian(x)
        if not np.all(np.isfinite(r)):
            break
        Jp = J[:, free_points]
        try:
            dx = np.linalg.lstsq(Jp, -r, rcond=None)[0]
        except np.linalg.LinAlgError:
            break
        x[free_points] += dx
        if np.max(np.abs(dx)) < 1e-9:
            break
    return x


def identifiable_set(J: Array, names: list[str], held: set[str]) -> tuple[list[int], list[str]]:
    """The indices of the parameters the Jacobian determines, holding ``held`` and then, while the
    column-scaled Jacobian is rank deficient, the parameter with the largest share of its weakest
    direction; returns them and the names held beyond ``held``."""
    free = [i for i, n in enumerate(names) if n not in held]
    extra: list[str] = []
    while free:
        A = J[:, free]
        s = np.linalg.norm(A, axis=0)
        if np.any(s == 0):
            k = int(np.argmin(s))
        else:
            _, sv, Vt = np.linalg.svd(A / s, full_matrices=False)
            if sv[-1] >= RANK_TOL * sv[0]:
                break
            k = int(np.argmax(np.abs(Vt[-1])))
        extra.append(names[free[k]])
        free.pop(k)
    return free, extra


@dataclass
class PanTiltCalibration:
    """The result: per camera its parameters (file units) and their std (None: held), the points and
    their std, the covariance of the estimated parameters (internal units, ``free_names``), the pixel
    residuals and their RMS, the solver's report."""

    cameras: dict[str, dict[str, float]]
    std: dict[str, dict[str, float | None]]
    points: dict[str, Array]
    point_std: dict[str, Array]
    free_names: list[str]
    covariance: Array
    held: list[str]
    residuals: Array
    rms_px: float
    sigma_px: float
    solver: SolverReport
    sizes: dict[str, tuple[int, int]] = field(default_factory=dict)
    distortion: dict[str, bool] = field(default_factory=dict)

    def theta(self, camera: str) -> dict[str, float]:
        return to_internal(self.cameras[camera])

    def to_json(self) -> dict[str, Any]:
        """ptu.json (issue 15 contract, docs/pantilt.md)."""
        first = next(iter(self.points))
        return {
            "format": "rigcal-pantilt", "version": 1,
            "cameras": {c: {"params": self.cameras[c], "std": self.std[c], "width": self.sizes[c][0],
                            "height": self.sizes[c][1], "distortion": self.distortion[c]} for c in self.cameras},
            "point": {"X": float(self.points[first][0]), "Y": float(self.points[first][1]),
                      "Z": float(self.points[first][2]), "std": self.point_std[first].tolist()},
            "points": {k: {"X": float(v[0]), "Y": float(v[1]), "Z": float(v[2]), "std": self.point_std[k].tolist()}
                       for k, v in self.points.items()},
            "rms_px": self.rms_px, "sigma_px": self.sigma_px,
            "identifiable": list(self.free_names), "held": list(self.held),
            "covariance": {"names": list(self.free_names), "units": "mm, rad, px, px/mm",
                           "matrix": self.covariance.tolist()},
            "solver": self.solver.to_dict(),
        }

    @classmethod
    def from_json(cls, d: dict[str, Any], where: str = "ptu.json") -> "PanTiltCalibration":
        """The calibration of a ptu.json object; anything malformed raises InputError naming ``where``."""
        check_ptu_json(d, where)
        try:
            cal = cls._from_checked(d)
        except (TypeError, ValueError, KeyError, AttributeError, IndexError) as e:
            raise InputError(f"{where}: malformed pan-tilt calibration ({str(e).splitlines()[0][:120]})") from None
        n = len(cal.free_names)
        if cal.covariance.shape != (n, n) or not np.all(np.isfinite(cal.covariance)):
            raise InputError(f"{where}: covariance.matrix must be {n} x {n} finite numbers (one per name)")
        return cal

    @classmethod
    def _from_checked(cls, d: dict[str, Any]) -> "PanTiltCalibration":
        cams = {c: {k: float(v) for k, v in e["params"].items()} for c, e in d["cameras"].items()}
        pts = d.get("points") or {"": d["point"]}
        cov = d["covariance"]
        rep = d.get("solver", {})
        solver = SolverReport(str(rep.get("termination", "")), bool(rep.get("converged", True)),
                              int(rep.get("iterations", 0)), float(rep.get("initial_cost", 0.0)),
                              float(rep.get("final_cost", 0.0)), int(rep.get("n_residuals", 0)),
                              int(rep.get("n_parameters", 0)))
        return cls(cams, {c: dict(e.get("std", {})) for c, e in d["cameras"].items()},
                   {k: np.array([v["X"], v["Y"], v["Z"]], float) for k, v in pts.items()},
                   {k: np.array(v.get("std", [np.nan] * 3), float) for k, v in pts.items()},
                   list(cov["names"]), np.array(cov["matrix"], float), list(d.get("held", [])),
                   np.zeros((0, 2)), float(d["rms_px"]), float(d.get("sigma_px", d["rms_px"])), solver,
                   {c: (int(e.get("width", 0)), int(e.get("height", 0))) for c, e in d["cameras"].items()},
                   {c: bool(e.get("distortion", False)) for c, e in d["cameras"].items()})


def calibrate_pantilt(design: Design, obs: PanTiltObservations, max_iterations: int = 200) -> PanTiltCalibration:
    """Estimate every identifiable parameter and the points (module docstring)."""
    problem = build_problem(design, obs)
    names = problem.names
    n_points = len(problem.point_labels)
    point_cols = list(range(len(names) - 3 * n_points, len(names)))
    x = _start_points(problem, problem.x0, point_cols)
    r, J = problem.residuals_and_jacobian(x)
    if not np.all(np.isfinite(r)):
        raise DegenerateDataError("the design puts a point behind a camera in some configuration: check the "
                                  "design's parameters and the robot readings' units (mm, degrees)")
    held = {f"{c}.{g}" for c in problem.camera_names for g in GAUGE}
    free, extra = identifiable_set(J, names, held)
    if r.size <= len(free):
        raise DegenerateDataError(f"{r.size // 2} observations give {r.size} pixel residuals for {len(free)} "
                                  f"unknowns: take more configurations (seed 004 uses 60)")
    free_arr = np.array(free)

    def linearize(state: Array) -> tuple[Array, Array]:
        rr, JJ = problem.residuals_and_jacobian(state)
        return rr, JJ[:, free_arr]

    def residuals(state: Array) -> Array:
        rr = problem.residuals_and_jacobian(state, jacobians=False)[0]
        return np.where(np.isfinite(rr), rr, 1e12)

    def retract(state: Array, dx: Array) -> Array:
        out = state.copy()
        out[free_arr] += dx
        return out

    x, report, r, Jf = dense_levenberg_marquardt(linearize, residuals, retract, x, max_iterations=max_iterations)
    # the data at the solution may leave a further direction undetermined: check again
    _, J = problem.residuals_and_jacobian(x)
    free2, extra2 = identifiable_set(J, names, held | set(extra))
    if extra2:
        extra += extra2
        free_arr = np.array(free2)
        Jf = J[:, free_arr]
    m, n = r.size, free_arr.size
    sigma2 = float(r @ r) / max(m - n, 1)
    cov = covariance_from_jacobian(Jf, sigma2)
    std_free = dict(zip([names[i] for i in free_arr], np.sqrt(np.maximum(np.diag(cov), 0.0)).tolist()))
    thetas, X = problem.unpack(x)
    cameras, std = {}, {}
    for c in problem.camera_names:
        ps = problem.camera_params[c]
        cameras[c] = to_file(thetas[c])
        std[c] = {}
        for p in ps:
            s = std_free.get(f"{c}.{p}")
            std[c][p] = None if s is None else (math.degrees(s) if p in ANGLES else s)
    points, point_std = {}, {}
    for k, label in enumerate(problem.point_labels):
        points[label] = X[k]
        point_std[label] = np.array([std_free.get(names[point_cols[3 * k + a]], np.nan) for a in range(3)])
    res = r.reshape(-1, 2)
    return PanTiltCalibration(cameras, std, points, point_std, [names[i] for i in free_arr], cov,
                              sorted(held) + extra, res, float(np.sqrt(np.mean(np.sum(res ** 2, axis=1)))),
                              math.sqrt(sigma2), report,
                              {c: (design.cameras[c].width, design.cameras[c].height) for c in problem.camera_names},
                              {c: design.cameras[c].distortion for c in problem.camera_names})


def condition_number(J: Array) -> float:
    """Condition number of the column-scaled Jacobian (the planning figure of merit)."""
    s = np.linalg.norm(J, axis=0)
    sv = np.linalg.svd(J / np.where(s > 0, s, 1.0), compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")


__all__ = ["calibrate_pantilt", "PanTiltCalibration", "build_problem", "identifiable_set", "condition_number"]
