"""mrcal's ``optimization_inputs`` of a rigcal calibration: the solve mrcal's tools re-linearise.

A ``.cameramodel`` that carries ``optimization_inputs`` (mrcal documentation, "Camera model file
formats" and the docstring of ``mrcal.optimize``) lets ``mrcal-show-projection-uncertainty``,
``mrcal-show-projection-diff`` and ``mrcal.projection_uncertainty`` recompute the Jacobian of the
calibration at the stored solution.  The dict holds, in mrcal's terms:

* ``intrinsics`` (Ncameras, 4 + Ndistortion) and one ``lensmodel`` for every camera;
* ``extrinsics_rt_fromref`` (Ncameras − 1, 6): ``rt_cam_ref`` of cameras 1.. (the reference frame is
  camera 0, rigcal's rig frame ``cam0``), i.e. ``rt(T_cam_cam0)``;
* ``frames_rt_toref`` (Nframes, 6): the board in the reference frame, ``rt(T_cam0_object T_object_grid)``,
  where ``T_object_grid`` moves mrcal's board origin (grid point (0, 0) at the board frame's origin,
  point (i, j) at (i s, j s, 0)) onto the corner of rigcal's target points;
* ``observations_board`` (Nobservations, H, W, 3): per (frame, camera) view the pixel (x, y) of each
  grid point and its weight, 1 for the points rigcal's final solve used, −1 (mrcal's outlier mark)
  for points rejected or not detected;
* ``indices_frame_camintrinsics_camextrinsics`` (Nobservations, 3) int32, (frame, camera, camera − 1),
  sorted by frame then camera, as mrcal requires;
* ``imagersizes``, ``calibration_object_spacing`` and the ``do_optimize_*`` flags (all True except the
  board warp); regularisation off, so that the stored solution is the optimum of mrcal's cost too
  (rigcal's cost has no regulariser).

mrcal holds a target only as a square grid of points (spacing ``s``) on a plane, one lens model for all
cameras, and every intrinsic free: :func:`mrcal_solve_limits` says why a calibration cannot be written
this way (a 3-D or irregular target, held intrinsics, a board warp, a lens model mrcal lacks), and
:func:`optimization_inputs` raises InputError with that reason.

The file's text is :func:`rigcal.io.mrcal_model.format_cameramodel` with ``solve=``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rigcal import geometry as geo
from rigcal.errors import InputError
from rigcal.io.mrcal_model import LENSMODELS, lensmodel_for, mrcal_intrinsics

Array = NDArray[np.float64]

__all__ = ["BoardGrid", "board_grid", "mrcal_solve_limits", "optimization_inputs"]

#: relative tolerance of a target point on its grid position (rigcal detect's targets are exact)
GRID_TOL = 1e-6


class BoardGrid:
    """A planar square grid a target's points lie on: ``point(i, j) = origin + (i s, j s, 0)`` in the
    target frame, i over ``width`` columns, j over ``height`` rows; ``col``, ``row`` per observation."""

    def __init__(self, origin: Array, spacing: float, width: int, height: int, col: NDArray, row: NDArray):
        self.origin, self.spacing, self.width, self.height = origin, spacing, width, height
        self.col, self.row = col, row


def board_grid(object_points: Array) -> BoardGrid | str:
    """The square grid (:class:`BoardGrid`) the target points ``object_points`` (M, 3) lie on, or the reason
    they do not (a string): points off one plane z = const, or not on integer multiples of one spacing in x
    and y."""
    P = np.asarray(object_points, dtype=float)
    if len(P) < 4:
        return "fewer than 4 target points"
    lo, hi = P.min(axis=0), P.max(axis=0)
    size = float(np.max(hi - lo))
    if size <= 0:
        return "the target points coincide"
    if hi[2] - lo[2] > GRID_TOL * size:
        return "the target is not a plane z = constant (mrcal's boards are flat grids)"
    gaps = []
    for axis in (0, 1):
        u = np.unique(np.round((P[:, axis] - lo[axis]) / (GRID_TOL * size)) * (GRID_TOL * size))
        d = np.diff(u)
        gaps.append(d[d > 10 * GRID_TOL * size].min() if np.any(d > 10 * GRID_TOL * size) else np.inf)
    spacing = float(min(gaps))
    if not np.isfinite(spacing):
        return "the target points lie on a line"
    ij = (P[:, :2] - lo[:2]) / spacing
    if np.max(np.abs(ij - np.rint(ij))) > 1e-4:
        return ("the target points are not a square grid of one spacing (mrcal's boards are; an asymmetric or "
                "irregular target has no mrcal board)")
    ij = np.rint(ij).astype(int)
    # the spacing of every point, to the digits a target's size is given in (30 mm, not 29.99999999999997)
    n2 = np.sum(ij * ij)
    spacing = float(f"{np.sum((P[:, :2] - lo[:2]) * ij) / n2:.12g}") if n2 else spacing
    W, H = int(ij[:, 0].max()) + 1, int(ij[:, 1].max()) + 1
    return BoardGrid(lo.copy(), spacing, W, H, ij[:, 0], ij[:, 1])


def mrcal_solve_limits(cal) -> list[str]:
    """Why the calibration ``cal`` cannot be given to mrcal as its optimisation (empty: it can)."""
    why = []
    if cal.settings.get("board_warp", "none") not in (None, "none"):
        why.append("it estimated a board warp, which mrcal parameterises differently")
    models = {c.model for c in cal.cameras}
    if not models <= {"callab", "rational"}:
        why.append(f"its {', '.join(sorted(models - {'callab', 'rational'}))} lens model is not one of mrcal's "
                   f"LENSMODEL_OPENCV* models")
    else:
        kinds = {lensmodel_for(c) for c in cal.cameras}
        if len(kinds) > 1 and "rational" in models and "callab" in models:
            why.append("its cameras mix the rational and callab models (mrcal's solve has one lens model)")
    for c, cam in enumerate(cal.cameras):
        if cam.skew != 0.0:
            why.append(f"camera {cal.camera_names[c]} has a skew (mrcal has none)")
        n_free = np.asarray(cal.free_maps[c]).shape[1]
        expected = len(cam.params) - 1          # every parameter but the skew
        if n_free < expected:
            why.append(f"camera {cal.camera_names[c]} has held intrinsics (mrcal frees all of them)")
    grid = board_grid(cal.observations.object_points)
    if isinstance(grid, str):
        why.append(grid)
    return why


def _common_lensmodel(cal) -> str:
    """The one mrcal lens model that holds every camera's terms (the largest one any camera needs)."""
    return max((lensmodel_for(c) for c in cal.cameras), key=lambda m: LENSMODELS[m])


def optimization_inputs(cal) -> tuple[dict, list[str]]:
    """mrcal's ``optimization_inputs`` of the rigcal calibration ``cal`` (module docstring) and the notes a
    user should read (e.g. a coefficient mrcal frees that rigcal's fit held at zero).  InputError with
    :func:`mrcal_solve_limits`' reasons when mrcal cannot hold the solve."""
    why = mrcal_solve_limits(cal)
    if why:
        raise InputError("the calibration cannot be written as mrcal's optimisation: " + "; ".join(why),
                         option="approximate")
    lensmodel = _common_lensmodel(cal)
    n_dist = LENSMODELS[lensmodel]
    notes = []
    intrinsics = []
    for c, cam in enumerate(cal.cameras):
        own, values = mrcal_intrinsics(cam)
        values = list(values) + [0.0] * (4 + n_dist - len(values))
        intrinsics.append(values[:4 + n_dist])
        if LENSMODELS[own] < n_dist or len(cam.distortion) < n_dist:
            notes.append(f"camera {cal.camera_names[c]}: mrcal's {lensmodel} frees coefficients rigcal's fit held "
                         f"at 0 (its terms {', '.join(cam.terms) or 'none'}); mrcal's uncertainty is of the larger "
                         f"model")
    obs = cal.observations
    grid = board_grid(obs.object_points)
    assert not isinstance(grid, str)
    T_object_grid = np.eye(4)
    T_object_grid[:3, 3] = grid.origin
    frames = [s for s, T in enumerate(cal.T_cam0_object) if T is not None]
    frame_of = {s: k for k, s in enumerate(frames)}
    ok = cal.inlier & np.all(np.isfinite(cal.residuals), axis=1)
    views = sorted({(int(s), int(c)) for s, c in zip(obs.station, obs.camera) if int(s) in frame_of})
    board = np.zeros((len(views), grid.height, grid.width, 3))
    board[..., 2] = -1.0
    view_index = {v: k for k, v in enumerate(views)}
    k = np.array([view_index.get((int(s), int(c)), -1) for s, c in zip(obs.station, obs.camera)])
    use = k >= 0
    board[k[use], grid.row[use], grid.col[use], :2] = obs.image_points[use]
    board[k[use], grid.row[use], grid.col[use], 2] = np.where(ok[use], 1.0, -1.0)
    indices = np.array([(frame_of[s], c, c - 1) for s, c in views], dtype=np.int32).reshape(-1, 3)
    d = {
        "intrinsics": np.array(intrinsics, dtype=float),
        "extrinsics_rt_fromref": np.array([geo.rt_from_transform(np.asarray(T, float))
                                           for T in cal.T_cam_cam0[1:]], dtype=float).reshape(-1, 6),
        "frames_rt_toref": np.array([geo.rt_from_transform(np.asarray(cal.T_cam0_object[s], float) @ T_object_grid)
                                     for s in frames], dtype=float).reshape(-1, 6),
        "points": None,
        "observations_board": board,
        "indices_frame_camintrinsics_camextrinsics": indices,
        "observations_point": None,
        "indices_point_camintrinsics_camextrinsics": None,
        "lensmodel": lensmodel,
        "imagersizes": np.array([[c.width, c.height] for c in cal.cameras], dtype=np.int32),
        "calobject_warp": None,
        "Npoints_fixed": 0,
        "do_optimize_intrinsics_core": True,
        "do_optimize_intrinsics_distortions": True,
        "do_optimize_extrinsics": True,
        "do_optimize_frames": True,
        "do_optimize_calobject_warp": False,
        "calibration_object_spacing": float(grid.spacing),
        "verbose": False,
        "do_apply_outlier_rejection": False,
        "do_apply_regularization": False,
    }
    return d, notes
