"""The bundle-adjustment problem of a data set's observations: the pieces every Stage 1 solve shares.

:func:`build_problem` gathers the observations of a set of stations (and a mask) into a
:class:`rigcal.calib.bundle.RigProblem`; :func:`state_from` makes the solver's state of cameras and poses;
:func:`all_residuals` evaluates every observation at a state; :func:`inlier_dataset` turns a calibration's
inliers back into a :class:`Dataset` for re-solves (cross-validation, Monte Carlo, the term choice).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rigcal.calib.board_warp import WARP_KINDS, warp_basis
from rigcal.calib.bundle import IntrinsicsOptions, RigProblem, RigState
from rigcal.camera import CameraModel
from rigcal.dataset import Dataset, Observations, Station, View
from rigcal.errors import InputError
from rigcal.result import Calibration

Array = NDArray[np.float64]

__all__ = ["BoardWarpSpec", "all_residuals", "build_problem", "held_value", "inlier_dataset", "inlier_problem",
           "intrinsics_options_of",
           "solved_inliers", "state_from", "warp_of"]


@dataclass(frozen=True)
class BoardWarpSpec:
    """A board warp to estimate (:mod:`rigcal.calib.board_warp`): its kind and the board's extent."""

    kind: str
    lo: Array
    hi: Array

    @property
    def n(self) -> int:
        return WARP_KINDS[self.kind]

    def basis(self, object_points: Array) -> Array:
        return warp_basis(object_points[:, :2], self.lo, self.hi, self.kind)


def build_problem(obs: Observations, n_stations: int, cameras: list[CameraModel], station_ids: list[int],
                  options: IntrinsicsOptions, keep: NDArray[np.bool_] | None = None,
                  warp: BoardWarpSpec | None = None, free_maps: list[Array] | None = None
                  ) -> tuple[RigProblem, NDArray[np.int64]]:
    """The bundle-adjustment problem over the observations of ``station_ids`` (and ``keep`` mask), with
    the board ``warp`` among its global parameters when given, and the cameras' free parameters of
    ``options`` (or ``free_maps``, e.g. a calibration's own).

    ``obs`` are all observations of the dataset (``Dataset.observations()``).  Returns the problem and
    the indices (into ``obs``) of its observations.
    """
    block_of_station = -np.ones(n_stations, np.int64)
    block_of_station[station_ids] = np.arange(len(station_ids))
    blk = block_of_station[obs.station]
    sel = blk >= 0
    if keep is not None:
        sel &= keep
    idx = np.flatnonzero(sel)
    idx = idx[np.argsort(blk[idx], kind="stable")]
    free = [options.free_map(c) for c in cameras] if free_maps is None else list(free_maps)
    prob = RigProblem(cameras, free, blk[idx], obs.camera[idx], obs.object_points[idx], obs.image_points[idx],
                      n_blocks=len(station_ids),
                      warp_basis=None if warp is None or not warp.n else warp.basis(obs.object_points[idx]))
    return prob, idx


def state_from(cameras: list[CameraModel], T_cam_cam0: list[Array], T_cam0_object: list[Array],
               warp: Array | None = None) -> RigState:
    Tr = np.stack(T_cam_cam0)
    Ts = np.stack(T_cam0_object)
    return RigState([c.params for c in cameras], Tr[:, :3, :3].copy(), Tr[:, :3, 3].copy(),
                    Ts[:, :3, :3].copy(), Ts[:, :3, 3].copy(), np.zeros(0) if warp is None else np.asarray(warp))


def inlier_dataset(cal: Calibration, image_points: Array | None = None
                   ) -> tuple[Dataset, list[int], NDArray[np.int64]]:
    """A calibration's inlier observations of its solved stations as a :class:`Dataset`, for re-solves.

    Returns ``(dataset, stations, rows)``: the dataset's stations in the calibration's order (a camera
    that sees no inlier there gets an empty view), the calibration's index of each, and the observation
    rows used, in the dataset's order (station, camera, point id).  ``image_points`` (len(rows), 2), in
    that order, replace the observed pixels (e.g. simulated ones)."""
    obs = cal.observations
    solved = np.array([T is not None for T in cal.T_cam0_object])
    ok = cal.inlier & solved[obs.station] & np.all(np.isfinite(cal.residuals), axis=1)
    rows = np.flatnonzero(ok)
    rows = rows[np.lexsort((obs.point_id[rows], obs.camera[rows], obs.station[rows]))]
    if rows.size == 0:
        raise InputError("the calibration has no inlier observations of a solved station")
    uv = obs.image_points[rows] if image_points is None else np.asarray(image_points, dtype=float)
    n_cam = len(cal.cameras)
    key = obs.station[rows] * n_cam + obs.camera[rows]          # ascending: the rows are sorted so
    bounds = np.flatnonzero(np.diff(key)) + 1
    pieces = dict(zip(key[np.r_[0, bounds]].tolist(), np.split(np.arange(len(key)), bounds)))
    stations = sorted(set(obs.station[rows].tolist()))
    out = []
    for s in stations:
        views = []
        for c, model in enumerate(cal.cameras):
            i = pieces.get(s * n_cam + c, np.zeros(0, np.int64))
            views.append(View(obs.object_points[rows[i]], uv[i], model.image_size, obs.point_id[rows[i]]))
        out.append(Station(views, cal.T_world_tcp[s], cal.station_names[s]))
    return Dataset(out, list(cal.camera_names)), stations, rows


def all_residuals(obs: Observations, n_stations: int, cameras: list[CameraModel], state: RigState,
                  station_ids: list[int], solved: tuple[NDArray[np.int64], Array] | None = None,
                  warp: BoardWarpSpec | None = None) -> Array:
    """Residuals (M, 2) of every observation; NaN for stations not in the solve.

    ``solved = (idx, r)``: the residuals ``r`` the solver already has for the observations ``idx`` (its
    problem's); only the other observations of the solved stations (the dropped points) are evaluated."""
    r = np.full((len(obs), 2), np.nan)
    todo = np.isin(obs.station, station_ids)
    if solved is not None:
        idx, r_solved = solved
        r[idx] = r_solved
        todo[idx] = False
    if not todo.any():
        return r
    block = {s: b for b, s in enumerate(station_ids)}
    with_points = set(np.unique(obs.station[todo]).tolist())
    ids = [s for s in station_ids if s in with_points]
    prob, idx = build_problem(obs, n_stations, cameras, ids, IntrinsicsOptions(), todo, warp)
    sub = [block[s] for s in ids]
    r[idx] = prob.residuals(RigState(state.theta, state.R_cam_cam0, state.t_cam_cam0,
                                     state.R_cam0_object[sub], state.t_cam0_object[sub], state.warp))
    return r


def warp_of(cal: Calibration) -> tuple[BoardWarpSpec | None, Array | None]:
    """The board warp a calibration estimated (its spec and coefficients), or ``(None, None)``."""
    w = cal.settings.get("board_warp")
    if not isinstance(w, dict):
        return None, None
    return (BoardWarpSpec(str(w["kind"]), np.asarray(w["extent"][0], float), np.asarray(w["extent"][1], float)),
            np.asarray(w["coefficients"], float))


def held_value(settings: dict, key: str, flag: str):
    """The held principal points or aspect ratios a calibration's settings record (per camera), or None."""
    v = settings.get(key)
    if not settings.get(flag) or not isinstance(v, dict):
        return None
    return {str(n): (tuple(float(x) for x in x_) if isinstance(x_, (list, tuple)) else float(x_)) for n, x_ in v.items()}



def intrinsics_options_of(cal: Calibration) -> IntrinsicsOptions:
    """The intrinsics options a calibration was solved with (its ``settings``)."""
    s = cal.settings
    return IntrinsicsOptions(estimate_skew=bool(s.get("estimate_skew", False)),
                             fix_principal_point=bool(s.get("fix_principal_point", False)),
                             fix_aspect_ratio=bool(s.get("fix_aspect_ratio", False)),
                             principal_point=held_value(s, "principal_point", "fix_principal_point"),
                             aspect_ratio=held_value(s, "aspect_ratio", "fix_aspect_ratio"),
                             fixed=tuple(s.get("fixed", ())))


def solved_inliers(cal: Calibration) -> tuple[NDArray[np.bool_], list[int]]:
    """The inlier mask over the solved stations and those stations, ascending."""
    obs = cal.observations
    solved = np.array([T is not None for T in cal.T_cam0_object])
    keep = cal.inlier & solved[obs.station] & np.all(np.isfinite(cal.residuals), axis=1)
    ids = sorted(set(obs.station[keep].tolist()))
    return keep, ids


def inlier_problem(cal: Calibration, cameras: list[CameraModel] | None = None,
                   options: IntrinsicsOptions | None = None, keep: NDArray[np.bool_] | None = None,
                   inliers: NDArray[np.bool_] | None = None
                   ) -> tuple[RigProblem, RigState, NDArray[np.int64], list[int]]:
    """The bundle-adjustment problem of a calibration's inliers (or of ``keep``, a subset of them) with
    ``cameras`` (default the calibration's; e.g. with more terms, their new coefficients at zero), and
    the state at the calibration's solution.  Returns ``(problem, state, rows, station ids)``: ``rows``
    index the calibration's observations in the problem's order.  ``inliers``: :func:`solved_inliers`'s
    mask, when the caller has it."""
    cams = list(cal.cameras if cameras is None else cameras)
    inl = solved_inliers(cal)[0] if inliers is None else inliers     # (the caller's, when it has them)
    keep = inl if keep is None else (keep & inl)
    ids = sorted(set(cal.observations.station[keep].tolist()))
    warp, coeffs = warp_of(cal)
    # the calibration's own cameras keep its free maps (a lens gauge, the aspect ratio it was solved with)
    own = cameras is None and options is None and len(cal.free_maps) == len(cams)
    prob, rows = build_problem(cal.observations, len(cal.T_cam0_object), cams, ids,
                               options or intrinsics_options_of(cal), keep, warp,
                               list(cal.free_maps) if own else None)
    state = state_from(cams, list(cal.T_cam_cam0), [cal.T_cam0_object[s] for s in ids], coeffs)
    return prob, state, rows, ids
