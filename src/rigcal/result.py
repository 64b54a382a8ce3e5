"""The calibration result and its canonical, versioned JSON form (docs/result-json.md).

A :class:`Calibration` carries what was estimated (camera models, rig extrinsics ``T_cam_cam0``,
station poses ``T_cam0_object``), how well (covariance of the free parameters, per-station pose
standard deviations, residuals of every observation, the dropped outliers) and what produced it (the
solver's report, the settings, rigcal's version, the inputs).  Saving and loading is loss-free:
floats are written with Python's shortest round-trip representation.

A :class:`HandEyeResult` (Stages 2 and 3, produced by :func:`rigcal.handeye.calibrate.calibrate_handeye`)
carries the hand-eye transforms X, Z of ``A_s X = Z B_s``, their covariance, the positioning system's
precision and the per-station Stage 3 figures (:class:`PositioningAccuracy`); a calibration holds it
in ``Calibration.handeye`` and writes it under the JSON's ``handeye`` key.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from numpy.typing import NDArray

from rigcal._version import __version__
from rigcal.arguments import check_instances, is_path, kind_of, paths_text
from rigcal.camera import CameraModel, check_camera
from rigcal.dataset import Dataset, Observations
from rigcal.errors import ArgumentTypeError, FormatError, InputError, OutputExistsError, RigcalError, shown
from rigcal.geometry import check_transform, invert_transform, matrix_from_rotvec
from rigcal.jsontext import parse_json
from rigcal.solve.covariance import check_covariance
from rigcal.solve.lm import SolverReport
from rigcal.textread import read_text

Array = NDArray[np.float64]

FORMAT_NAME = "rigcal.calibration"
FORMAT_VERSION = 2      # 2: observations as named flat columns (version 1 files are read too)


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


# ------------------------------------------------------------------------------------------ hand-eye

#: the hand-eye set-ups: camera rig on the TCP (target fixed) or fixed in the world (target on the TCP)
HANDEYE_SETUPS = ("eye-in-hand", "eye-to-hand")


def frame_names(eye_to_hand: bool) -> tuple[str, str]:
    """Names of X and Z in the result: (``T_tcp_cam0``, ``T_world_object``) or the eye-to-hand pair."""
    return ("T_tcp_object", "T_world_cam0") if eye_to_hand else ("T_tcp_cam0", "T_world_object")


@dataclass
class PositioningAccuracy:
    """Stage 3: per-station world->TCP errors, the system's estimated precision and the corrected poses.

    Row ``k`` of every array belongs to station ``stations[k]`` (a station name of the calibration).
    ``e_k = error_vectors[k] = (w, t)`` is the robot's share of the discrepancy between its reading
    ``A_k = T_world_tcp_measured[k]`` and the pose the camera saw, in the TCP frame (w a rotation
    vector in rad, t in length units); the corrected reading is ``A_k @ exp(e_k)`` with
    ``exp(e) = [[exp([w]x), t], [0, 1]]`` (:mod:`rigcal.handeye.stage3`).
    """

    stations: list[str]
    error_vectors: Array               # (n, 6) robot error (w rad, t) in the TCP frame
    translation_error: Array           # (n,) |t| in length units
    rotation_error_deg: Array          # (n,) |w| in degrees
    sigma_t: float                     # estimated std per axis of the position, length units
    sigma_r_deg: float                 # estimated std per axis of the orientation, degrees
    T_world_tcp_measured: Array        # (n, 4, 4)
    T_world_tcp_corrected: Array       # (n, 4, 4)
    reprojection_rms_measured: Array   # (n,) px: points projected through X, Z and the measured pose
    reprojection_rms_corrected: Array  # (n,) px: ... and the corrected pose

    @property
    def translation_error_rms(self) -> float:
        """RMS over the stations of ``|t_k|`` (length units)."""
        return float(np.sqrt(np.mean(self.translation_error ** 2)))

    @property
    def rotation_error_rms_deg(self) -> float:
        """RMS over the stations of ``|w_k|`` (degrees)."""
        return float(np.sqrt(np.mean(self.rotation_error_deg ** 2)))

    def reprojection_rms(self, corrected: bool = False) -> float:
        """RMS (px) over the stations with points of the per-station reprojection RMS through X, Z and
        the measured (or, with ``corrected``, the corrected) robot poses; NaN when no station has any."""
        return _finite_rms(self.reprojection_rms_corrected if corrected else self.reprojection_rms_measured)

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (docs/result-json.md, ``handeye.stage3``); the measured poses are not in it."""
        return {
            "sigma_t": self.sigma_t, "sigma_r_deg": self.sigma_r_deg,
            "translation_error_rms": self.translation_error_rms,
            "rotation_error_rms_deg": self.rotation_error_rms_deg,
            "reprojection_rms_measured": self.reprojection_rms(),
            "reprojection_rms_corrected": self.reprojection_rms(corrected=True),
            "stations": [{"name": name, "translation_error": float(self.translation_error[k]),
                          "rotation_error_deg": float(self.rotation_error_deg[k]),
                          "error_vector": self.error_vectors[k].tolist(),
                          "T_world_tcp_corrected": self.T_world_tcp_corrected[k].tolist(),
                          "reprojection_rms_measured": float(self.reprojection_rms_measured[k]),
                          "reprojection_rms_corrected": float(self.reprojection_rms_corrected[k])}
                         for k, name in enumerate(self.stations)],
        }

    @classmethod
    def from_dict(cls, d: Any, where: str = "hand-eye result: stage3") -> PositioningAccuracy:
        """The JSON form of :meth:`to_dict` back as arrays (every stored number exactly).

        The measured readings are not stored: they are recovered as ``T_world_tcp_corrected[k] @
        exp(e_k)^-1``, equal to the originals to rounding (about 1e-15 relative).  The summary RMS
        values of the JSON are derived and not read.  Raises :class:`rigcal.errors.InputError` (a
        ``ValueError``) naming the entry for anything malformed.
        """
        rows = _he_list(_he_need(d, "stations", where), f"{where}.stations")
        for k, row in enumerate(rows):
            if not isinstance(row, Mapping):
                raise InputError(f"{where}.stations[{k}]: a JSON {type(row).__name__}, not an object")
        n = len(rows)
        where_s = f"{where}.stations[]"
        names = [_he_str(_he_need(r, "name", where_s), f"{where_s}.name") for r in rows]

        def column(key: str, shape: tuple[int, ...], allow_null: bool = False) -> Array:
            return _he_array([_he_need(r, key, where_s) for r in rows], (n, *shape), f"{where_s}.{key}", allow_null)

        e = column("error_vector", (6,))
        corrected = column("T_world_tcp_corrected", (4, 4))
        D = np.tile(np.eye(4), (n, 1, 1))
        if n:
            D[:, :3, :3] = matrix_from_rotvec(e[:, :3])
            D[:, :3, 3] = e[:, 3:]
        return cls(stations=names, error_vectors=e, translation_error=column("translation_error", ()),
                   rotation_error_deg=column("rotation_error_deg", ()),
                   sigma_t=_he_float(_he_need(d, "sigma_t", where), f"{where}.sigma_t"),
                   sigma_r_deg=_he_float(_he_need(d, "sigma_r_deg", where), f"{where}.sigma_r_deg"),
                   T_world_tcp_measured=corrected @ invert_transform(D), T_world_tcp_corrected=corrected,
                   reprojection_rms_measured=column("reprojection_rms_measured", (), allow_null=True),
                   reprojection_rms_corrected=column("reprojection_rms_corrected", (), allow_null=True))


@dataclass
class HandEyeResult:
    """A hand-eye calibration (Stage 2) and the positioning accuracy it implies (Stage 3).

    In the generic form ``A_s X = Z B_s`` with the robot readings ``A_s = T_world_tcp``:

    * eye-in-hand (rig on the TCP, target fixed): ``X = T_tcp_cam0``, ``Z = T_world_object``;
    * eye-to-hand (rig fixed, target on the TCP): ``X = T_tcp_object``, ``Z = T_world_cam0``

    (``T_a_b`` maps points of frame b into frame a; :attr:`frame_names` gives the pair).  ``X``, ``Z``
    are (4, 4).  ``covariance`` (P, P) is that of the parameters ``names`` (``X.rx`` ... ``X.tz``,
    ``Z.rx`` ... ``Z.tz``: a rotation as a small turn about each axis in rad, then the translation;
    then e.g. ``pattern.scale``), None for the closed forms.  ``sigma_t`` (length units) and
    ``sigma_r`` (rad) are the positioning system's estimated per-axis precision; ``solver`` is the
    minimiser's report (``termination``, ``converged``, ``iterations``, for the optimal method
    ``ratio_iterations``, ``ratio_converged``, ...).  ``cameras`` are the re-estimated camera models
    of a joint reprojection fit (None otherwise).  :meth:`to_dict` / :meth:`from_dict` are the JSON
    form of docs/result-json.md (``handeye``).
    """

    setup: str                              # "eye-in-hand" or "eye-to-hand"
    method: str
    X: Array                                # (4, 4) T_tcp_cam0 or T_tcp_object
    Z: Array                                # (4, 4) T_world_object or T_world_cam0
    stations: list[str]                     # names of the stations used, in the order of stage3's rows
    names: list[str] = field(default_factory=list)          # parameter names of ``covariance``
    covariance: Array | None = None
    pattern_scale: dict[str, float | None] | None = None    # {"scale", "std"} or {"sx", "sy", "sx_std", "sy_std"}
    sigma_t: float = float("nan")
    sigma_r: float = float("nan")
    solver: dict[str, Any] = field(default_factory=dict)
    stage3: PositioningAccuracy | None = None
    cameras: list[CameraModel] | None = None  # joint reprojection: the re-estimated intrinsics
    warnings: list[str] = field(default_factory=list)
    implausible: bool = False               # the robot errors are too large for a right set-up
    seconds: float = 0.0

    @property
    def eye_to_hand(self) -> bool:
        return self.setup == "eye-to-hand"

    @property
    def frame_names(self) -> tuple[str, str]:
        """The names of X and Z: (``T_tcp_cam0``, ``T_world_object``) or (``T_tcp_object``, ``T_world_cam0``)."""
        return frame_names(self.eye_to_hand)     # the module-level function

    @property
    def T_cam0_tcp(self) -> Array | None:
        """(4, 4) maps TCP points into cam0 (``X^-1``, CalLab's ``Rc``, ``Tc``); None for eye-to-hand."""
        return None if self.eye_to_hand else invert_transform(self.X)

    @property
    def T_world_cam0(self) -> Array | None:
        """(4, 4) maps cam0 points into the world (robot base) frame (``Z``); None for eye-in-hand,
        where the camera moves with the TCP."""
        return self.Z if self.eye_to_hand else None

    @property
    def sigma_r_deg(self) -> float:
        return math.degrees(self.sigma_r)

    @property
    def ratio_per_rad(self) -> float | None:
        """The precision ratio ``sigma_t / sigma_r`` (length units per rad); None when sigma_r is not positive."""
        return self.sigma_t / self.sigma_r if self.sigma_r > 0 else None

    @property
    def solver_converged(self) -> bool:
        """The minimisation converged and (optimal method) the precision ratio is self-consistent."""
        return bool(self.solver.get("converged", True) and self.solver.get("ratio_converged", True))

    @property
    def converged(self) -> bool:
        """Stage 2 ended well: :attr:`solver_converged` and the result is not :attr:`implausible`."""
        return self.solver_converged and not self.implausible

    def std(self) -> dict[str, float]:
        """Standard deviation of every parameter in ``names`` (empty without a covariance)."""
        if self.covariance is None:
            return {}
        return dict(zip(self.names, np.sqrt(np.clip(np.diag(self.covariance), 0, None)).tolist()))

    def station_indices(self, calibration_station_names: Sequence[str]) -> list[int]:
        """Indices of :attr:`stations` among a calibration's station names (ValueError naming a missing one)."""
        names = list(calibration_station_names)
        missing = [s for s in self.stations if s not in names]
        if missing:
            raise InputError(f"hand-eye station(s) {', '.join(missing[:5])} are not stations of the calibration")
        return [names.index(s) for s in self.stations]

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (docs/result-json.md, ``handeye``); :meth:`from_dict` reads it back."""
        xn, zn = self.frame_names
        d: dict[str, Any] = {
            "setup": self.setup, "method": self.method, xn: self.X.tolist(), zn: self.Z.tolist(),
            "X": xn, "Z": zn, "stations": self.stations,
            "parameters": self.names, "covariance": None if self.covariance is None else self.covariance.tolist(),
            "std": self.std(), "sigma_t": self.sigma_t, "sigma_r_deg": self.sigma_r_deg, "sigma_r": self.sigma_r,
            "ratio_per_rad": self.ratio_per_rad,
            "pattern_scale": self.pattern_scale, "solver": self.solver,
            "stage3": None if self.stage3 is None else self.stage3.to_dict(), "seconds": self.seconds,
            "warnings": list(self.warnings), "implausible": self.implausible,
        }
        if self.cameras is not None:
            d["cameras"] = [c.to_dict() for c in self.cameras]
        return d

    @classmethod
    def from_dict(cls, d: Any) -> HandEyeResult:
        """The JSON form of :meth:`to_dict` back, arrays as numpy, every stored number exactly.

        ``std``, ``ratio_per_rad`` and ``sigma_r_deg`` are derived (from the covariance, the sigmas)
        and not read, except ``sigma_r_deg`` in files written before ``sigma_r`` (rad) was stored.
        Keys added in later versions (``sigma_r``, ``warnings``, ``implausible``, ``cameras``) may be
        absent.  The Stage 3 measured poses: :meth:`PositioningAccuracy.from_dict`.
        Raises :class:`rigcal.errors.InputError` (a ``ValueError``) naming the entry for anything
        malformed.
        """
        where = "hand-eye result"
        if not isinstance(d, Mapping):
            raise InputError(f"{where}: a JSON {type(d).__name__}, not an object")
        setup = _he_need(d, "setup", where)
        if setup not in HANDEYE_SETUPS:
            raise InputError(f"{where}: setup {setup!r} is not one of {', '.join(HANDEYE_SETUPS)}")
        xn, zn = frame_names(setup == "eye-to-hand")
        for key, name in (("X", xn), ("Z", zn)):
            if d.get(key) != name:
                raise InputError(f"{where}: {key} is {d.get(key)!r}, but an {setup} result calls it {name!r}")
        names = [_he_str(x, f"{where}.parameters") for x in _he_list(d.get("parameters") or [], f"{where}.parameters")]
        cov = d.get("covariance")
        stations = [_he_str(x, f"{where}.stations") for x in _he_list(_he_need(d, "stations", where),
                                                                      f"{where}.stations")]
        sigma_t = _he_float(_he_need(d, "sigma_t", where), f"{where}.sigma_t")
        sigma_r = (_he_float(d["sigma_r"], f"{where}.sigma_r") if d.get("sigma_r") is not None else
                   math.radians(_he_float(_he_need(d, "sigma_r_deg", where), f"{where}.sigma_r_deg")))
        stage3 = None if d.get("stage3") is None else PositioningAccuracy.from_dict(d["stage3"], f"{where}: stage3")
        if stage3 is not None and stage3.stations != stations:
            raise InputError(f"{where}: the Stage 3 stations ({', '.join(stage3.stations[:5])}) are not the "
                             f"result's ({', '.join(stations[:5])})")
        cameras = None
        if d.get("cameras") is not None:
            cameras = []
            for k, c in enumerate(_he_list(d["cameras"], f"{where}.cameras")):
                try:
                    cameras.append(CameraModel.from_dict(c))
                except (KeyError, TypeError, ValueError, AttributeError) as e:
                    raise InputError(f"{where}.cameras[{k}]: not a camera model ({e})") from None
        return cls(
            setup=setup, method=_he_str(_he_need(d, "method", where), f"{where}.method"),
            X=_he_array(_he_need(d, xn, where), (4, 4), f"{where}.{xn}"),
            Z=_he_array(_he_need(d, zn, where), (4, 4), f"{where}.{zn}"),
            stations=stations, names=names,
            covariance=None if cov is None else _he_array(cov, (len(names), len(names)), f"{where}.covariance"),
            pattern_scale=None if d.get("pattern_scale") is None else
            {str(k): None if v is None else _he_float(v, f"{where}.pattern_scale.{k}")
             for k, v in _he_mapping(d["pattern_scale"], f"{where}.pattern_scale").items()},
            sigma_t=sigma_t, sigma_r=sigma_r,
            solver=dict(_he_mapping(d.get("solver") or {}, f"{where}.solver")),
            stage3=stage3, cameras=cameras,
            warnings=[_he_str(w, f"{where}.warnings") for w in _he_list(d.get("warnings") or [], f"{where}.warnings")],
            implausible=_he_bool(d.get("implausible", False), f"{where}.implausible"),
            seconds=_he_float(d.get("seconds", 0.0), f"{where}.seconds"),
        )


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
    handeye: HandEyeResult | None = None     # Stages 2 and 3, attached by rigcal.pipeline.jobs.run_handeye
    #: per camera name, the check of the lens model against the data (rigcal.analysis.model_check), or None
    model_check: dict[str, Any] | None = None

    def model_adequate(self, c: int) -> bool | None:
        """Whether camera ``c``'s model passed its model check (None: not checked)."""
        if not self.model_check:
            return None
        entry = self.model_check.get(self.camera_names[c])
        return None if not isinstance(entry, Mapping) else bool(entry.get("adequate", True))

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
        """The JSON form (docs/result-json.md) as plain Python: lists, numbers, ``None`` for NaN."""
        return orjson.loads(calibration_json_bytes(self))

    def json_tree(self) -> dict[str, Any]:
        """The JSON form with numpy arrays left as arrays (what :func:`calibration_json_bytes` writes)."""
        o = self.observations
        return {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "created": self.provenance["created"],
            "provenance": self.provenance,
            "cameras": [dict(cam.to_dict(), std=self.camera_std(i)) for i, cam in enumerate(self.cameras)],
            "camera_names": list(self.camera_names),
            "rig": [{"camera": self.camera_names[c], "T_cam_cam0": np.asarray(T, float), "std": self.rig_std(c)}
                    for c, T in enumerate(self.T_cam_cam0)],
            "stations": [{"name": self.station_names[s],
                          "T_cam0_object": T,
                          "std": self.covariance.station_std[s],
                          "cov": self._station_cov(s),
                          "cross": self._station_cross(s),
                          "T_world_tcp": self.T_world_tcp[s]}
                         for s, T in enumerate(self.T_cam0_object)],
            "covariance": {"names": self.covariance.names, "matrix": self.covariance.matrix,
                           "sigma2": self.covariance.sigma2},
            "free_maps": list(self.free_maps),
            # named flat columns: one JSON array per coordinate reads and writes several times faster
            # than an array of small [x, y, z] arrays (version 1)
            "observations": {"station": o.station, "camera": o.camera, "point_id": o.point_id,
                             "object_x": o.object_points[:, 0], "object_y": o.object_points[:, 1],
                             "object_z": o.object_points[:, 2], "image_u": o.image_points[:, 0],
                             "image_v": o.image_points[:, 1], "residual_u": self.residuals[:, 0],
                             "residual_v": self.residuals[:, 1], "inlier": self.inlier},
            "dropped": [vars(d) for d in self.dropped],
            "solver": self.solver.to_dict(),
            "settings": self.settings,
            "timing": self.timing,
            "handeye": None if self.handeye is None else self.handeye.to_dict(),
            "model_check": self.model_check,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Calibration":
        """The calibration of a result JSON's object; anything malformed raises :class:`InputError`
        (a missing key, a wrong type, a bad shape: one line, never a traceback)."""
        try:
            return cls._from_dict(d)
        except RigcalError:
            raise
        except KeyError as e:
            raise InputError(f"the key {e} is missing") from None
        except RecursionError:
            raise InputError("nested too deep") from None
        except (TypeError, ValueError, IndexError, OverflowError, AttributeError) as e:
            raise InputError(_short_message(e)) from None

    @classmethod
    def _from_dict(cls, d: dict[str, Any]) -> "Calibration":
        # every entry is read through _need/_list/_array..., which name it as a path in the file
        # (``cameras[0].fx``, ``stations[3].T_cam0_object``) when it is missing or malformed
        if not isinstance(d, dict):
            raise InputError(f"a JSON {type(d).__name__}, not an object")
        if d.get("format") != FORMAT_NAME:
            raise InputError(f"format {shown(d.get('format'))} is not {FORMAT_NAME!r}")
        version = d.get("version", 0)
        if isinstance(version, bool) or not isinstance(version, (int, float)) or not math.isfinite(version):
            raise InputError(f"version must be a number, found {shown(version)}")
        if version > FORMAT_VERSION:
            raise InputError(f"calibration format version {d['version']} is newer than this rigcal "
                             f"understands ({FORMAT_VERSION})")
        n_cam, n_st = _check_lengths(d)
        o = _he_mapping(_he_need(d, "observations", "the calibration"), "observations")
        obs, residuals, inlier = (_observations_v1(o) if version < 2 else _observations_v2(o))
        for key, idx, n in (("camera", obs.camera, n_cam), ("station", obs.station, n_st)):
            bad = np.flatnonzero((idx < 0) | (idx >= n))
            if bad.size:
                raise InputError(f"observations.{key}[{int(bad[0])}] = {int(idx[bad[0]])} is not one of the "
                                 f"{n} {key}s")
        s = _he_mapping(_he_need(d, "solver", "the calibration"), "solver")
        st = [_he_mapping(x, f"stations[{k}]") for k, x in enumerate(d["stations"])]
        rig = [_he_mapping(x, f"rig[{k}]") for k, x in enumerate(d["rig"])]
        cv = _he_mapping(_he_need(d, "covariance", "the calibration"), "covariance")
        cov_names = [_he_str(x, "covariance.names") for x in _he_list(_he_need(cv, "names", "covariance"),
                                                                      "covariance.names")]
        sigma2 = _he_float(_he_need(cv, "sigma2", "covariance"), "covariance.sigma2")
        if not (math.isfinite(sigma2) and sigma2 >= 0):
            raise InputError(f"covariance.sigma2: {sigma2!r} is not a variance (a finite number >= 0)")

        def pose(x: Mapping, key: str, where: str, shape: tuple[int, ...] = (4, 4)) -> Array | None:
            v = x.get(key)
            return None if v is None else _he_array(v, shape, f"{where}.{key}", allow_null=True)

        cameras = [CameraModel.from_dict(_he_mapping(c, f"cameras[{k}]"), where=f"cameras[{k}]")
                   for k, c in enumerate(d["cameras"])]
        for k, c in enumerate(d["cameras"]):
            for name, v in _he_mapping(c.get("std") or {}, f"cameras[{k}].std").items():
                if v is not None and not (_he_float(v, f"cameras[{k}].std.{name}") >= 0):
                    raise InputError(f"cameras[{k}].std.{name}: {v!r} is not a standard deviation (>= 0)")
        solver_keys = ("termination", "converged", "iterations", "initial_cost", "final_cost", "n_residuals",
                       "n_parameters")
        sv = [_he_need(s, k, "solver") for k in solver_keys]
        cal = cls(
            cameras=cameras,
            camera_names=[_he_str(x, f"camera_names[{k}]") for k, x in enumerate(d["camera_names"])],
            T_cam_cam0=[_he_array(_he_need(r, "T_cam_cam0", f"rig[{k}]"), (4, 4), f"rig[{k}].T_cam_cam0")
                        for k, r in enumerate(rig)],
            T_cam0_object=[pose(x, "T_cam0_object", f"stations[{k}]") for k, x in enumerate(st)],
            station_names=[_he_str(_he_need(x, "name", f"stations[{k}]"), f"stations[{k}].name")
                           for k, x in enumerate(st)],
            T_world_tcp=[pose(x, "T_world_tcp", f"stations[{k}]") for k, x in enumerate(st)],
            covariance=ParameterCovariance(cov_names,
                                           _he_array(_he_need(cv, "matrix", "covariance"), (len(cov_names),) * 2,
                                                     "covariance.matrix"),
                                           [pose(x, "std", f"stations[{k}]", (6,)) for k, x in enumerate(st)],
                                           sigma2,
                                           [pose(x, "cov", f"stations[{k}]", (6, 6)) for k, x in enumerate(st)],
                                           [pose(x, "cross", f"stations[{k}]", (len(cov_names), 6))
                                            for k, x in enumerate(st)]),
            free_maps=[_bulk(M, None, f"free_maps[{k}]")
                       for k, M in enumerate(_he_list(_he_need(d, "free_maps", "the calibration"), "free_maps"))],
            residuals=residuals,
            observations=obs,
            inlier=inlier,
            dropped=[_dropped(x, f"dropped[{k}]") for k, x in
                     enumerate(_he_list(d.get("dropped") or [], "dropped"))],
            solver=SolverReport(_he_str(sv[0], "solver.termination"), _he_bool(sv[1], "solver.converged"),
                                int(_he_float(sv[2], "solver.iterations")),
                                _he_float(sv[3], "solver.initial_cost") if sv[3] is not None else math.nan,
                                _he_float(sv[4], "solver.final_cost") if sv[4] is not None else math.nan,
                                int(_he_float(sv[5], "solver.n_residuals")),
                                int(_he_float(sv[6], "solver.n_parameters"))),
            settings=dict(_he_mapping(d.get("settings") or {}, "settings")),
            timing=dict(_he_mapping(d.get("timing") or {}, "timing")),
            provenance=dict(_he_mapping(d.get("provenance") or {}, "provenance")),
            handeye=None if d.get("handeye") is None else HandEyeResult.from_dict(d["handeye"]),
            model_check=_model_check(d.get("model_check")),
        )
        for cam, name, T in zip(cal.cameras, cal.camera_names, cal.T_cam_cam0):
            check_camera(cam, f"camera {name}")
            check_transform(T, LOADED_RIGID_TOL, f"T_cam_cam0 of camera {name}", leading=0)
        located = [k for k, T in enumerate(cal.T_cam0_object) if T is not None]
        if located:
            # one batched check (1000 stations: 80 ms one by one); on a failure, the station by name
            try:
                check_transform(np.stack([cal.T_cam0_object[k] for k in located]), LOADED_RIGID_TOL, leading=1)
            except InputError:
                for k in located:
                    check_transform(cal.T_cam0_object[k], LOADED_RIGID_TOL,
                                    f"T_cam0_object of station {cal.station_names[k]}", leading=0)
                raise
        check_covariance(cal.covariance.matrix, "covariance.matrix")
        if len(cal.covariance.matrix) != len(cal.covariance.names):
            raise InputError(f"covariance.matrix is {len(cal.covariance.matrix)}x{len(cal.covariance.matrix)} for "
                             f"{len(cal.covariance.names)} names")
        if len(cal.free_maps) != len(cal.cameras):
            raise InputError(f"{len(cal.free_maps)} free_maps for {len(cal.cameras)} cameras")
        for c, (cam, name, M) in enumerate(zip(cal.cameras, cal.camera_names, cal.free_maps)):
            n_free = sum(1 for n in cal.covariance.names if n.startswith(f"{name}.") and ".rig." not in n)
            if M.ndim != 2 or M.shape != (len(cam.params), n_free):
                raise InputError(f"free_maps[{c}] has shape {M.shape}, camera {name} needs "
                                 f"({len(cam.params)}, {n_free})")
        return cal

    def save_json(self, path: str | os.PathLike, overwrite: bool = False) -> Path:
        """Write the canonical JSON atomically; refuses to replace an existing file unless ``overwrite``."""
        return write_bytes_atomic(path, calibration_json_bytes(self), overwrite)

    @classmethod
    def load_json(cls, path: str | os.PathLike) -> "Calibration":
        """Read a result JSON; a file that is no readable calibration raises :class:`FormatError` naming it."""
        p = Path(path)
        d = parse_json(p, read_text(p), "calibration file")
        try:
            return cls.from_dict(d)
        except InputError as e:
            raise FormatError(p, None, unreadable_calibration(str(e))) from None


@dataclass
class ModelSet:
    """Cameras of one rig: models, names, ``T_cam_cam0`` and (when known) parameter covariances."""

    cameras: list[CameraModel]
    camera_names: list[str]
    T_cam_cam0: list[Array]
    #: per camera the (P, P) covariance of ``CameraModel.params`` (``param_names`` order), or None
    covariances: list[Array | None] = field(default_factory=list)
    source: str = ""
    format: str = "rigcal"              # "rigcal", "opencv", "mrcal", "ros", "kalibr", "bouguet", "par"
    calibration: "Calibration | None" = None
    #: the length unit of the translations (``mm``, ``cm``, ``m``, ``in``) when the file says it, else None
    length_unit: str | None = None

    def __post_init__(self) -> None:
        self.cameras = check_instances(self.cameras, CameraModel, "ModelSet", "cameras")
        if not self.covariances:
            self.covariances = [None] * len(self.cameras)
        if not (len(self.cameras) == len(self.camera_names) == len(self.T_cam_cam0) == len(self.covariances)):
            raise InputError("cameras, camera_names, T_cam_cam0 and covariances differ in length")
        if not self.cameras:
            raise InputError("no camera")
        # what every reader produces is checked here, once: a camera, a rigid rig, a covariance
        for cam, name, T, C in zip(self.cameras, self.camera_names, self.T_cam_cam0, self.covariances):
            check_camera(cam, f"camera {name}")
            check_transform(T, LOADED_RIGID_TOL, f"T_cam_cam0 of camera {name}", leading=0)
            if C is not None:
                check_covariance(C, f"covariance of camera {name}")
                if C.shape[0] != len(cam.params):
                    raise InputError(f"covariance of camera {name}: {C.shape[0]}x{C.shape[0]} for "
                                     f"{len(cam.params)} parameters")

    @classmethod
    def from_calibration(cls, cal: "Calibration", source: str = "") -> "ModelSet":
        return cls(cameras=list(cal.cameras), camera_names=list(cal.camera_names),
                   T_cam_cam0=[np.asarray(T, float) for T in cal.T_cam_cam0],
                   covariances=[cal.camera_covariance(c) for c in range(len(cal.cameras))],
                   source=source, format="rigcal", calibration=cal,
                   length_unit=cal.settings.get("length_unit") if isinstance(cal.settings.get("length_unit"), str)
                   else None)

    @classmethod
    def of(cls, source: "ModelSet | Calibration") -> "ModelSet":
        """``source`` itself when it is a ModelSet, else the models of a :class:`Calibration`."""
        return source if isinstance(source, ModelSet) else cls.from_calibration(source)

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
        raise InputError(f"no camera {name_or_index!r}; the cameras are {', '.join(self.camera_names)}")


def calibration_json_text(cal: "Calibration") -> str:
    """The canonical JSON text of ``cal``: what :meth:`Calibration.save_json` writes."""
    return calibration_json_bytes(cal).decode("utf-8")


_NUMPY = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS


def _dumps(x: Any, indent: bool = False) -> bytes:
    """orjson text of ``x``: numpy arrays as arrays, NaN as ``null``, floats in their shortest exact form."""
    return orjson.dumps(x, option=_NUMPY | (orjson.OPT_INDENT_2 if indent else 0))


def calibration_json_bytes(cal: "Calibration") -> bytes:
    """The canonical JSON of ``cal`` as UTF-8 bytes (docs/result-json.md).

    Laid out for reading and for speed: one top-level entry per line group; the small entries
    (cameras, rig, covariance, solver, settings, hand-eye) indented; each station on one line; each
    observation column (``station``, ..., ``image_u``, ``residual_v``, ``inlier``) one flat array on one
    line.  Serialised by orjson (numpy arrays directly; floats in the shortest text that reads back as
    the same double, so a round trip is exact to the bit; NaN as ``null``).
    """
    parts: list[bytes] = []
    for key, value in cal.json_tree().items():
        if key == "observations":
            body = b"{\n" + b",\n".join(b'  "' + k.encode() + b'": ' + _dumps(np.ascontiguousarray(v))
                                        for k, v in value.items()) + b"\n }"
        elif key == "cameras":
            body = b"[\n" + b",\n".join(b"  " + _camera_json(cam) for cam in value) + b"\n ]" if value else b"[]"
        elif key == "stations":
            body = (b"[\n" + b",\n".join(b"  " + _dumps(st) for st in value) + b"\n ]") if value else b"[]"
        else:
            body = _dumps(value, indent=True).replace(b"\n", b"\n ")
        parts.append(b' "' + key.encode() + b'": ' + body)
    return b"{\n" + b",\n".join(parts) + b"\n}\n"


def _camera_json(cam: dict[str, Any]) -> bytes:
    """One camera's JSON, indented, with its inverse model's tables (if any) on one line."""
    cam = dict(cam)
    inverse = cam.pop("inverse_model", None)
    body = _dumps(cam, indent=True).replace(b"\n", b"\n   ")
    if inverse is not None:
        body = body[:-1].rstrip() + b',\n    "inverse_model": ' + _dumps(inverse) + b"\n   }"
    return body


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_json_atomic(path: str | os.PathLike, data: Any, overwrite: bool = False) -> Path:
    """Write ``data`` as JSON to ``path`` via a temporary file and a rename (no half-written file)."""
    return write_bytes_atomic(path, _dumps(data, indent=True) + b"\n", overwrite)


def write_bytes_atomic(path: str | os.PathLike, data: bytes, overwrite: bool = False) -> Path:
    """Write ``data`` to ``path`` via a temporary file and a rename (no half-written file)."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise OutputExistsError(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~_umask())          # mkstemp makes 0600; give the usual umask permissions
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


#: rotation matrices read from files carry their writer's rounding (8-10 significant digits)
LOADED_RIGID_TOL = 1e-5

def unreadable_calibration(message: str) -> str:
    """``not a readable rigcal calibration: <message>`` (the one prefix of every such error), unless the
    message says what the file is not already."""
    return message if message.startswith("not a") else f"not a readable rigcal calibration: {message}"


def _check_lengths(d: dict[str, Any]) -> tuple[int, int]:
    """(cameras, stations) of a result JSON object, after checking that the per-camera and
    per-station lists agree."""
    cams, names, rig, stations = (_he_need(d, k, "the calibration") for k in ("cameras", "camera_names", "rig",
                                                                               "stations"))
    for key, v in (("cameras", cams), ("camera_names", names), ("rig", rig), ("stations", stations)):
        if not isinstance(v, list):
            raise InputError(f"{key}: a JSON {type(v).__name__}, not a list")
    if not cams:
        raise InputError("cameras is empty: a calibration has at least one camera")
    if not (len(cams) == len(names) == len(rig)):
        raise InputError(f"{len(cams)} cameras, {len(names)} camera_names and {len(rig)} rig entries: "
                         "one of each per camera")
    return len(cams), len(stations)


def _short_message(e: BaseException) -> str:
    text = str(e)
    return text if len(text) <= 200 else text[:200] + "..."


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


# ------------------------------------------------------------------ reading a hand-eye entry

def _finite_rms(x: Array) -> float:
    """RMS of the finite entries of ``x`` (NaN when there are none)."""
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x ** 2))) if x.size else float("nan")


def _observations_v1(o: Mapping[str, Any]) -> tuple[Observations, Array, NDArray[np.bool_]]:
    """Observations of a version-1 file: ``object_points``, ``image_points``, ``residuals`` as arrays of rows."""
    col = {k: _he_need(o, k, "observations") for k in ("station", "camera", "point_id", "object_points",
                                                     "image_points", "residuals", "inlier")}
    lengths = {k: len(v) for k, v in col.items() if isinstance(v, list)}
    _same_length(lengths, "station")
    obs = Observations(_bulk(col["station"], (-1,), "observations.station", np.int64),
                       _bulk(col["camera"], (-1,), "observations.camera", np.int64),
                       _bulk(col["point_id"], (-1,), "observations.point_id", np.int64),
                       _bulk(col["object_points"], (-1, 3), "observations.object_points"),
                       _bulk(col["image_points"], (-1, 2), "observations.image_points"))
    return (obs, _bulk(col["residuals"], (-1, 2), "observations.residuals", allow_null=True),
            _bulk(col["inlier"], (-1,), "observations.inlier", bool))


#: the columns of a version-2 ``observations`` entry, in the order they are written
OBSERVATION_COLUMNS = ("station", "camera", "point_id", "object_x", "object_y", "object_z", "image_u", "image_v",
                       "residual_u", "residual_v", "inlier")


def _observations_v2(o: Mapping[str, Any]) -> tuple[Observations, Array, NDArray[np.bool_]]:
    """Observations of a version-2 file: one flat array per column (:data:`OBSERVATION_COLUMNS`)."""
    col = {k: _he_need(o, k, "observations") for k in OBSERVATION_COLUMNS}
    for k, v in col.items():
        if not isinstance(v, list):
            raise InputError(f"observations.{k}: a JSON {type(v).__name__}, not a list")
    _same_length({k: len(v) for k, v in col.items()}, "station")

    def floats(*keys: str, allow_null: bool = False) -> Array:
        return np.stack([_bulk(col[k], (-1,), f"observations.{k}", allow_null=allow_null) for k in keys], axis=1)

    obs = Observations(_bulk(col["station"], (-1,), "observations.station", np.int64),
                       _bulk(col["camera"], (-1,), "observations.camera", np.int64),
                       _bulk(col["point_id"], (-1,), "observations.point_id", np.int64),
                       floats("object_x", "object_y", "object_z"), floats("image_u", "image_v"))
    return obs, floats("residual_u", "residual_v", allow_null=True), _bulk(col["inlier"], (-1,),
                                                                        "observations.inlier", bool)


def _same_length(lengths: Mapping[str, int], first: str) -> None:
    m = lengths.get(first, 0)
    for k, n in lengths.items():
        if n != m:
            raise InputError(f"observations.{k} has {n} entries, observations.{first} {m}")


def _bulk(x: Any, shape: tuple[int, ...] | None, where: str, dtype: Any = float, allow_null: bool = False) -> Array:
    """A large array of a result JSON (observations, maps) converted at once, then checked: a list of
    numbers (``null`` as NaN with ``allow_null``) of ``shape`` (-1 for any length)."""
    if not isinstance(x, list):
        raise InputError(f"{where}: a JSON {type(x).__name__}, not a list")
    if not x:
        return np.zeros((0,) + tuple(n for n in (shape or ())[1:] if n > 0), dtype)
    try:
        raw = np.array(x)
    except ValueError:                                     # ragged nesting
        raise InputError(f"{where}: not a rectangular array") from None
    if raw.dtype == object and allow_null:
        try:
            raw = np.array([[np.nan if v is None else v for v in row] if isinstance(row, list) else
                            (np.nan if row is None else row) for row in x], dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"{where}: not an array of numbers") from None
    if raw.dtype.kind not in "biuf":
        raise InputError(f"{where}: not an array of numbers")
    if dtype is bool and raw.dtype.kind != "b":
        raise InputError(f"{where}: not an array of true/false")
    if dtype is not bool and raw.dtype.kind == "b":
        raise InputError(f"{where}: not an array of numbers (true/false found)")
    if np.issubdtype(np.dtype(dtype), np.integer) and raw.dtype.kind == "f":
        if not np.all(np.isfinite(raw)) or np.any(raw != np.round(raw)) or np.any(np.abs(raw) > 2.0 ** 53):
            raise InputError(f"{where}: not an array of whole numbers (of at most 2^53)")
    a = raw.astype(dtype)
    if shape is not None and (a.ndim != len(shape) or any(n >= 0 and m != n for m, n in zip(a.shape, shape))):
        want = "x".join("N" if n < 0 else str(n) for n in shape)
        raise InputError(f"{where}: shape {'x'.join(map(str, raw.shape))}, expected {want}")
    if dtype is float and not allow_null and not np.all(np.isfinite(a)):
        raise InputError(f"{where}: holds a value that is not a finite number")
    return a


def _model_check(x: Any) -> dict[str, Any] | None:
    """A result's ``model_check`` (per camera name, an object with a boolean ``adequate``), or None."""
    if x is None:
        return None
    m = _he_mapping(x, "model_check")
    for name, entry in m.items():
        e = _he_mapping(entry, f"model_check.{name}")
        _he_bool(_he_need(e, "adequate", f"model_check.{name}"), f"model_check.{name}.adequate")
    return dict(m)


def _dropped(x: Any, where: str) -> "DroppedPoint":
    x = _he_mapping(x, where)
    return DroppedPoint(*(int(_he_float(_he_need(x, k, where), f"{where}.{k}")) for k in ("station", "camera",
                                                                                        "point_id")),
                        _he_float(_he_need(x, "residual", where), f"{where}.residual"))


def _he_need(d: Any, key: str, where: str) -> Any:
    if not isinstance(d, Mapping):
        raise InputError(f"{where}: a JSON {type(d).__name__}, not an object")
    if key not in d:
        raise InputError(f"{where}: no {key!r}")
    return d[key]


def _he_list(x: Any, where: str) -> list[Any]:
    if not isinstance(x, list):
        raise InputError(f"{where}: a JSON {type(x).__name__}, not a list")
    return x


def _he_mapping(x: Any, where: str) -> Mapping[str, Any]:
    if not isinstance(x, Mapping):
        raise InputError(f"{where}: a JSON {type(x).__name__}, not an object")
    return x


def _he_str(x: Any, where: str) -> str:
    if not isinstance(x, str):
        raise InputError(f"{where}: {x!r} is not a string")
    return x


def _he_bool(x: Any, where: str) -> bool:
    if not isinstance(x, bool):
        raise InputError(f"{where}: {x!r} is not true or false")
    return x


def _he_float(x: Any, where: str) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise InputError(f"{where}: {x!r} is not a number")
    return float(x)


def _he_array(x: Any, shape: tuple[int, ...], where: str, allow_null: bool = False) -> Array:
    """Nested lists of numbers (null -> NaN with ``allow_null``) as a float array of exactly ``shape``."""
    if isinstance(x, list):
        try:
            raw = np.array(x)
        except ValueError:                 # ragged nesting
            raw = None
        if raw is not None and raw.dtype.kind in "iuf":      # the common case, checked at C speed
            if raw.shape != shape:
                raise InputError(f"{where}: shape {raw.shape}, expected {shape}")
            return raw.astype(float)

    def check(v: Any) -> Any:
        if isinstance(v, list):
            return [check(y) for y in v]
        if v is None and allow_null:
            return math.nan
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise InputError(f"{where}: {v!r} is not a number")
        return v
    checked = check(x)
    try:
        a = np.array(checked, dtype=float)
    except ValueError as e:            # ragged nesting
        raise InputError(f"{where}: not a rectangular array of numbers ({e})") from None
    if a.shape != shape:
        raise InputError(f"{where}: shape {a.shape}, expected {shape}")
    return a

def check_models(value: Any, fn: str, name: str = "models") -> Any:
    """``value`` when it is a Calibration or a ModelSet, else ArgumentTypeError (a path: read it with load)."""
    if isinstance(value, (Calibration, ModelSet)):
        return value
    if is_path(value):
        raise ArgumentTypeError(f"{fn} takes a Calibration or a ModelSet as {name}; read the file with "
                                f"rigcal.load({paths_text(value)})", option=name)
    raise ArgumentTypeError(f"{fn} takes a Calibration or a ModelSet as {name}, not {kind_of(value)} "
                            f"(rigcal.calibrate gives one, rigcal.load reads one from a file)", option=name)

def check_calibration(value: Any, fn: str) -> Any:
    """``value`` when it is a Calibration, else ArgumentTypeError saying how to get one."""
    if isinstance(value, Calibration):
        return value
    if is_path(value):
        raise ArgumentTypeError(f"{fn} takes a Calibration; read the file with rigcal.load({paths_text(value)})",
                                option="cal")
    if isinstance(value, Dataset):
        raise ArgumentTypeError(f"{fn} takes a Calibration; calibrate the Dataset first: rigcal.calibrate(dataset)",
                                option="cal")
    raise ArgumentTypeError(f"{fn} takes a Calibration (rigcal.calibrate's result, or rigcal.load of a rigcal "
                            f"JSON), not {kind_of(value)}", option="cal")
