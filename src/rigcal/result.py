"""The calibration result and its canonical, versioned JSON form (docs/result-json.md).

A :class:`Calibration` carries what was estimated (camera models, rig extrinsics ``T_cam_cam0``,
station poses ``T_cam0_object``), how well (covariance of the free parameters, per-station pose
standard deviations, residuals of every observation, the dropped outliers) and what produced it (the
solver's report, the settings, rigcal's version, the inputs).  Saving and loading is loss-free:
floats are written with Python's shortest round-trip representation.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rigcal import __version__
from rigcal.camera import CameraModel
from rigcal.dataset import Observations
from rigcal.solve.lm import SolverReport

Array = NDArray[np.float64]

FORMAT_NAME = "rigcal.calibration"
FORMAT_VERSION = 1


@dataclass
class DroppedPoint:
    """A point removed by outlier rejection, with its residual norm (pixels) at the final solution."""

    station: int
    camera: int
    point_id: int
    residual: float


@dataclass
class ParameterCovariance:
    """Covariance of the free global parameters (named), station pose std devs, residual variance."""

    names: list[str]
    matrix: Array
    station_std: list[Array | None]    # per station: std of (rx, ry, rz, tx, ty, tz) of T_cam0_object
    sigma2: float                      # estimated per-coordinate pixel variance
    #: per station: the full 6x6 covariance of that std's (rx..tz) perturbation of T_cam0_object
    #: (R <- exp(w) R, t <- t + d; the hand-eye error model uses it).  None where not known.
    station_cov: list[Array | None] | None = None
    #: per station: the (n_global, 6) cross-covariance of the global parameters with that pose.  With
    #: it the poses' joint covariance follows: Cov(a, b) = cross_a^T matrix^-1 cross_b (a != b), the
    #: correlation that the shared intrinsics induce between all stations.
    station_cross: list[Array | None] | None = None

    def std(self) -> dict[str, float]:
        return dict(zip(self.names, np.sqrt(np.clip(np.diag(self.matrix), 0, None)).tolist()))


@dataclass
class Calibration:
    cameras: list[CameraModel]
    camera_names: list[str]
    T_cam_cam0: list[Array]
    T_cam0_object: list[Array | None]
    station_names: list[str]
    T_world_tcp: list[Array | None]
    covariance: ParameterCovariance
    free_maps: list[Array]
    residuals: Array                    # (M, 2) every observation; NaN where the station is not solved
    observations: Observations
    inlier: NDArray[np.bool_]           # (M,) used in the final solve
    dropped: list[DroppedPoint]
    solver: SolverReport
    settings: dict[str, Any] = field(default_factory=dict)
    timing: dict[str, float] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)
    handeye: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        self.provenance.setdefault("created", _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"))
        self.provenance.setdefault("rigcal_version", __version__)

    # ------------------------------------------------------------------ derived views
    def camera_std(self, c: int) -> dict[str, float]:
        """Standard deviation of every parameter of camera ``c`` (0 for fixed parameters)."""
        names = self.cameras[c].param_names
        prefix = f"{self.camera_names[c]}."
        idx = [i for i, n in enumerate(self.covariance.names) if n.startswith(prefix) and ".rig." not in n]
        cov_z = self.covariance.matrix[np.ix_(idx, idx)]
        M = self.free_maps[c]
        cov = M @ cov_z @ M.T
        return dict(zip(names, np.sqrt(np.clip(np.diag(cov), 0, None)).tolist()))

    def camera_covariance(self, c: int) -> Array:
        """Covariance (P, P) of camera ``c``'s full parameter vector (``CameraModel.param_names``)."""
        prefix = f"{self.camera_names[c]}."
        idx = [i for i, n in enumerate(self.covariance.names) if n.startswith(prefix) and ".rig." not in n]
        M = self.free_maps[c]
        return M @ self.covariance.matrix[np.ix_(idx, idx)] @ M.T

    def rig_std(self, c: int) -> Array:
        """Std of the rig extrinsics of camera ``c`` (rotation rad about the cam axes, translation)."""
        if c == 0:
            return np.zeros(6)
        std = self.covariance.std()
        return np.array([std[f"{self.camera_names[c]}.rig.{k}"] for k in ("rx", "ry", "rz", "tx", "ty", "tz")])

    def residual_stats(self, c: int) -> dict[str, float]:
        """RMS (of the norm) and max residual norm of camera ``c`` over the inliers, and the point count."""
        sel = (self.observations.camera == c) & self.inlier
        n = np.linalg.norm(self.residuals[sel], axis=1)
        if n.size == 0:
            return {"rms": float("nan"), "max": float("nan"), "points": 0}
        return {"rms": float(np.sqrt(np.mean(n ** 2))), "max": float(n.max()), "points": int(n.size)}

    @property
    def rms(self) -> float:
        n = np.linalg.norm(self.residuals[self.inlier], axis=1)
        return float(np.sqrt(np.mean(n ** 2)))

    def _station_cov(self, s: int) -> Array | None:
        sc = self.covariance.station_cov
        return None if sc is None else sc[s]

    def _station_cross(self, s: int) -> Array | None:
        sc = self.covariance.station_cross
        return None if sc is None else sc[s]

    def stations_joint_covariance(self, stations: list[int]) -> Array | None:
        """(6n, 6n) joint covariance of the listed stations' poses, with the correlations through the
        shared global parameters; block-diagonal when the cross-covariances are not known, None
        when a station has no covariance at all."""
        blocks = [self.station_covariance(s) for s in stations]
        if any(b is None for b in blocks):
            return None
        n = len(stations)
        C = np.zeros((6 * n, 6 * n))
        cross = [self._station_cross(s) for s in stations]
        if all(c is not None for c in cross) and self.covariance.matrix.size:
            K = np.stack(cross)                                         # (n, Pg, 6)
            Ginv = np.linalg.pinv(self.covariance.matrix)
            C = np.einsum("agi,gh,bhj->aibj", K, Ginv, K).reshape(6 * n, 6 * n)
        for k, b in enumerate(blocks):
            C[6 * k:6 * k + 6, 6 * k:6 * k + 6] = b
        return C

    def station_covariance(self, s: int) -> Array | None:
        """6x6 covariance of station ``s``'s pose perturbation; diag(std^2) when only the std is known."""
        full = self._station_cov(s)
        if full is not None:
            return full
        std = self.covariance.station_std[s]
        return None if std is None else np.diag(np.asarray(std, float) ** 2)

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict[str, Any]:
        o = self.observations
        return {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "created": self.provenance["created"],
            "provenance": self.provenance,
            "cameras": [dict(cam.to_dict(), std=self.camera_std(i)) for i, cam in enumerate(self.cameras)],
            "camera_names": list(self.camera_names),
            "rig": [{"camera": self.camera_names[c], "T_cam_cam0": _mat(T), "std": self.rig_std(c).tolist()}
                    for c, T in enumerate(self.T_cam_cam0)],
            "stations": [{"name": self.station_names[s],
                          "T_cam0_object": None if T is None else _mat(T),
                          "std": None if self.covariance.station_std[s] is None
                          else self.covariance.station_std[s].tolist(),
                          "cov": None if self._station_cov(s) is None else _mat(self._station_cov(s)),
                          "cross": None if self._station_cross(s) is None else _mat(self._station_cross(s)),
                          "T_world_tcp": None if self.T_world_tcp[s] is None else _mat(self.T_world_tcp[s])}
                         for s, T in enumerate(self.T_cam0_object)],
            "covariance": {"names": self.covariance.names, "matrix": _mat(self.covariance.matrix),
                           "sigma2": self.covariance.sigma2},
            "free_maps": [_mat(M) for M in self.free_maps],
            "observations": {"station": o.station.tolist(), "camera": o.camera.tolist(),
                             "point_id": o.point_id.tolist(), "object_points": _mat(o.object_points),
                             "image_points": _mat(o.image_points), "residuals": _mat(self.residuals),
                             "inlier": self.inlier.tolist()},
            "dropped": [vars(d) for d in self.dropped],
            "solver": self.solver.to_dict(),
            "settings": self.settings,
            "timing": self.timing,
            "handeye": self.handeye,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Calibration":
        if not isinstance(d, dict):
            raise ValueError(f"not a rigcal calibration (a JSON {type(d).__name__}, not an object)")
        if d.get("format") != FORMAT_NAME:
            raise ValueError(f"not a rigcal calibration (format {d.get('format')!r})")
        if int(d.get("version", 0)) > FORMAT_VERSION:
            raise ValueError(f"calibration format version {d['version']} is newer than this rigcal "
                             f"understands ({FORMAT_VERSION})")
        o = d["observations"]
        obs = Observations(np.array(o["station"], np.int64), np.array(o["camera"], np.int64),
                           np.array(o["point_id"], np.int64), _arr(o["object_points"], (-1, 3)),
                           _arr(o["image_points"], (-1, 2)))
        s = d["solver"]
        st = d["stations"]
        return cls(
            cameras=[CameraModel.from_dict(c) for c in d["cameras"]],
            camera_names=list(d["camera_names"]),
            T_cam_cam0=[_arr(r["T_cam_cam0"]) for r in d["rig"]],
            T_cam0_object=[None if x["T_cam0_object"] is None else _arr(x["T_cam0_object"]) for x in st],
            station_names=[x["name"] for x in st],
            T_world_tcp=[None if x["T_world_tcp"] is None else _arr(x["T_world_tcp"]) for x in st],
            covariance=ParameterCovariance(list(d["covariance"]["names"]),
                                           _arr(d["covariance"]["matrix"], (len(d["covariance"]["names"]),) * 2),
                                           [None if x["std"] is None else np.array(x["std"], float) for x in st],
                                           float(d["covariance"]["sigma2"]),
                                           [None if x.get("cov") is None else _arr(x["cov"], (6, 6)) for x in st],
                                           [None if x.get("cross") is None else _arr(x["cross"], (-1, 6))
                                            for x in st]),
            free_maps=[_arr(M, None) for M in d["free_maps"]],
            residuals=_arr(o["residuals"], (-1, 2)),
            observations=obs,
            inlier=np.array(o["inlier"], bool),
            dropped=[DroppedPoint(**x) for x in d["dropped"]],
            solver=SolverReport(s["termination"], s["converged"], s["iterations"], s["initial_cost"],
                                s["final_cost"], s["n_residuals"], s["n_parameters"]),
            settings=d.get("settings", {}),
            timing=d.get("timing", {}),
            provenance=dict(d.get("provenance", {})),
            handeye=d.get("handeye"),
        )

    def save_json(self, path: str | os.PathLike, overwrite: bool = False) -> Path:
        """Write the canonical JSON atomically; refuses to replace an existing file unless ``overwrite``."""
        return write_json_atomic(path, self.to_dict(), overwrite)

    @classmethod
    def load_json(cls, path: str | os.PathLike) -> "Calibration":
        with open(path, encoding="utf-8") as f:
            return cls.from_dict(json.load(f, parse_constant=_reject_constant))


@dataclass
class ModelSet:
    """Cameras of one rig: models, names, ``T_cam_cam0`` and (when known) parameter covariances."""

    cameras: list[CameraModel]
    camera_names: list[str]
    T_cam_cam0: list[Array]
    #: per camera the (P, P) covariance of ``CameraModel.params`` (``param_names`` order), or None
    covariances: list[Array | None] = field(default_factory=list)
    source: str = ""
    format: str = "rigcal"              # "rigcal", "opencv", "mrcal", "ros", "kalibr"
    calibration: "Calibration | None" = None

    def __post_init__(self) -> None:
        if not self.covariances:
            self.covariances = [None] * len(self.cameras)
        if not (len(self.cameras) == len(self.camera_names) == len(self.T_cam_cam0) == len(self.covariances)):
            raise ValueError("cameras, camera_names, T_cam_cam0 and covariances differ in length")

    @classmethod
    def from_calibration(cls, cal: "Calibration", source: str = "") -> "ModelSet":
        return cls(cameras=list(cal.cameras), camera_names=list(cal.camera_names),
                   T_cam_cam0=[np.asarray(T, float) for T in cal.T_cam_cam0],
                   covariances=[cal.camera_covariance(c) for c in range(len(cal.cameras))],
                   source=source, format="rigcal", calibration=cal)

    def camera_index(self, name_or_index: str | int | None) -> int:
        """Index of a camera given by name or index (None: the first); ValueError naming the choices."""
        if name_or_index is None:
            return 0
        if isinstance(name_or_index, int) or str(name_or_index).isdigit():
            k = int(name_or_index)
            if 0 <= k < len(self.cameras):
                return k
        elif name_or_index in self.camera_names:
            return self.camera_names.index(name_or_index)
        raise ValueError(f"no camera {name_or_index!r}; the cameras are {', '.join(self.camera_names)}")


def write_json_atomic(path: str | os.PathLike, data: Any, overwrite: bool = False) -> Path:
    """Write ``data`` as JSON to ``path`` via a temporary file and a rename (no half-written file)."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite to replace it")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(data, f, indent=1, allow_nan=False)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def _reject_constant(name: str) -> float:
    raise ValueError(f"non-finite number {name} in a calibration file")


def _mat(a: Array) -> Any:
    """Nested lists with NaN written as null (JSON has no NaN)."""
    a = np.asarray(a, dtype=float)
    out = a.tolist()
    if np.all(np.isfinite(a)):
        return out

    def fix(x: Any) -> Any:
        if isinstance(x, list):
            return [fix(y) for y in x]
        return None if (x is None or not math.isfinite(x)) else x
    return fix(out)


def _arr(x: Any, shape: tuple[int, ...] | None = (4, 4)) -> Array:
    a = np.array([[np.nan if v is None else v for v in row] if isinstance(row, list) else
                  (np.nan if row is None else row) for row in x], dtype=float) if len(x) else np.zeros((0,))
    if shape is not None:
        a = a.reshape(shape)
    return a
