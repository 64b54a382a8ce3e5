"""The Stage 1 rig bundle adjustment: intrinsics, rig extrinsics and station poses, jointly.

Observation ``m`` (station s, camera c, object point X) is predicted as::

    p_cam0 = T_cam0_object(s) X          (station pose, a 6-parameter block of the solver)
    p_cam  = T_cam_cam0(c) p_cam0        (rig extrinsics, global; identity for camera 0: the gauge)
    uv     = project_c(p_cam)            (intrinsics of camera c, global)

and the residual is ``uv - uv_observed`` in pixels.  With a board warp (:mod:`rigcal.calib.board_warp`)
the object point is first moved along the board's normal, ``X' = X + (B(X) c) e_z``, the warp's
coefficients ``c`` global parameters after the rig's: with independent Gaussian pixel noise, least squares
is the maximum-likelihood estimate (DESIGN section 4; CalLab manual, Stage 1).

Rotations are updated on the manifold, ``R <- exp([d]_x) R`` (left perturbation; the Jacobian of
``R p`` with respect to ``d`` is ``-[R p]_x``), translations additively.  Intrinsics enter through a
linear map ``theta = theta0 + M z`` from the free parameters ``z``: this fixes parameters (skew, the
principal point, any named one) or ties fy to fx (fixed aspect ratio) without priors.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Iterator

import numpy as np
from numpy.typing import NDArray

from rigcal import geometry as geo
from rigcal.calib.padded_views import PADDED_CHUNK_POINTS, PaddedViews
from rigcal.camera import CameraModel
from rigcal.errors import InputError
from rigcal.solve.lm import BlockLayout, GroupedJacobian

Array = NDArray[np.float64]


@dataclass
class IntrinsicsOptions:
    """What of a camera's intrinsics is estimated.

    ``fix_principal_point`` and ``fix_aspect_ratio`` mean what OpenCV's flags mean: the principal point
    held at the image centre ``((W - 1) / 2, (H - 1) / 2)`` (pixel (0, 0) the centre of the upper-left
    pixel) unless ``principal_point`` gives it, and ``fx / fy`` held at 1 unless ``aspect_ratio`` gives it;
    never at an internal starting guess.  Both values are one for every camera or a dict per camera name.
    """

    estimate_skew: bool = False
    fix_principal_point: bool = False
    fix_aspect_ratio: bool = False
    fixed: tuple[str, ...] = ()        # parameter names held at their initial value, e.g. ("k3",)
    #: with fix_principal_point: the held (cx, cy), for every camera or per camera name (default the centre)
    principal_point: tuple[float, float] | dict[str, tuple[float, float]] | None = None
    #: with fix_aspect_ratio: the held fx / fy, for every camera or per camera name (default 1)
    aspect_ratio: float | dict[str, float] | None = None
    #: per camera name, more parameters held (the splined model's gauge and unreached control points)
    camera_fixed: dict[str, tuple[str, ...]] = field(default_factory=dict)
    #: per camera name, the stereographic points (sx, sy) of its observations at the start: the metric
    #: of the splined model's gauge constraint (:meth:`rigcal.camera.splined.SplinedLens.constrained_basis`)
    lens_points: dict[str, tuple[Array, Array]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        pp = self.principal_point
        if pp is not None:
            items = pp.items() if isinstance(pp, dict) else [(None, pp)]
            for name, v in items:
                try:
                    cx, cy = (float(x) for x in v)
                except (TypeError, ValueError):
                    raise InputError(f"principal point {v!r}{'' if name is None else f' of camera {name}'}: two "
                                     "numbers CX, CY are needed", option="principal_point") from None
                if not (np.isfinite(cx) and np.isfinite(cy)):
                    raise InputError(f"principal point {v!r} must be finite", option="principal_point")
            if not self.fix_principal_point:
                raise InputError("a principal point is given but fix_principal_point is off: the given point is "
                                 "the one it holds (to start from a value and estimate it, use an intrinsic guess)",
                                 option="principal_point")
        r = self.aspect_ratio
        if r is not None:
            for name, v in (r.items() if isinstance(r, dict) else [(None, r)]):
                if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not np.isfinite(v) or v <= 0:
                    raise InputError(f"aspect ratio {v!r}{'' if name is None else f' of camera {name}'} must be a "
                                     "positive number fx / fy", option="aspect_ratio")
            if not self.fix_aspect_ratio:
                raise InputError("an aspect ratio is given but fix_aspect_ratio is off: the given ratio is the one "
                                 "it holds", option="aspect_ratio")

    def held_principal_point(self, camera: CameraModel) -> tuple[float, float]:
        """The principal point ``fix_principal_point`` holds for ``camera``: the given one, else the centre."""
        pp = self.principal_point
        if isinstance(pp, dict):
            pp = pp.get(camera.name)
        if pp is None:
            return (camera.width - 1) / 2.0, (camera.height - 1) / 2.0
        return float(pp[0]), float(pp[1])

    def held_aspect_ratio(self, camera: CameraModel) -> float:
        """The fx / fy ``fix_aspect_ratio`` holds for ``camera`` (default 1)."""
        r = self.aspect_ratio
        if isinstance(r, dict):
            r = r.get(camera.name)
        return 1.0 if r is None else float(r)

    def with_held_values(self, camera: CameraModel) -> CameraModel:
        """``camera`` with the values the options hold: the principal point, fy = fx / (fx / fy)."""
        changes = {}
        if self.fix_principal_point:
            changes["cx"], changes["cy"] = self.held_principal_point(camera)
        if self.fix_aspect_ratio and "fx" not in self.fixed and "fy" not in self.fixed:
            changes["fy"] = camera.fx / self.held_aspect_ratio(camera)
        return dataclasses.replace(camera, **changes, inverse=None) if changes else camera

    def free_map(self, camera: CameraModel) -> Array:
        """The (P, F) matrix M with ``theta = theta0 + M z`` for this camera's parameter vector."""
        names = camera.param_names
        unknown = [f for f in self.fixed if f not in names and f not in ("skew",)]
        if unknown:
            raise InputError(f"cannot fix {', '.join(map(str, unknown))}: camera {camera.name} has the parameters "
                             f"{', '.join(names)}", option="fixed")
        cols = []
        fixed = set(self.fixed) | set(self.camera_fixed.get(camera.name, ()))
        if not self.estimate_skew:
            fixed.add("skew")
        if self.fix_principal_point:
            fixed |= {"cx", "cy"}
        for i, n in enumerate(names):
            if n in fixed or (self.fix_aspect_ratio and n == "fy"):
                continue
            col = np.zeros(len(names))
            col[i] = 1.0
            if self.fix_aspect_ratio and n == "fx" and "fy" not in fixed:
                col[names.index("fy")] = camera.fy / camera.fx
            cols.append(col)
        constrained = getattr(camera.lens, "constrained_basis", None)
        if constrained is not None and cols:
            # the lens's coefficients move only within a subspace (the splined model: its affine modes
            # removed, which duplicate fx, fy, cx, cy and the frame's roll)
            M = np.stack(cols, axis=1)
            lens_rows = np.arange(5, len(names))
            free_lens = [i for i in lens_rows if M[i].any()]
            keep = [j for j in range(M.shape[1]) if not M[free_lens, j].any()]
            B = constrained([names[i] for i in free_lens], self.lens_points.get(camera.name))
            extra = np.zeros((len(names), B.shape[1]))
            extra[free_lens] = B
            return np.concatenate([M[:, keep], extra], axis=1)
        return np.stack(cols, axis=1) if cols else np.zeros((len(names), 0))


@dataclass
class RigState:
    """Current parameter values: full intrinsic vectors, rig rotations/translations, station poses."""

    theta: list[Array]          # per camera, full parameter vector (CameraModel.param_names)
    R_cam_cam0: Array           # (n_cam, 3, 3)
    t_cam_cam0: Array           # (n_cam, 3)
    R_cam0_object: Array        # (n_st, 3, 3) for the stations in the solve
    t_cam0_object: Array        # (n_st, 3)
    warp: Array = field(default_factory=lambda: np.zeros(0))   # the board warp's coefficients (or none)

    def T_cam_cam0(self) -> Array:
        return geo.transform_from_Rt(self.R_cam_cam0, self.t_cam_cam0)

    def T_cam0_object(self) -> Array:
        return geo.transform_from_Rt(self.R_cam0_object, self.t_cam0_object)


def _times(J: Array, A: Array) -> Array:
    """``J @ A`` for stacked Jacobians J (M, k, n) and one (n, m) matrix, as a single (M k, n) @ (n, m)
    product: numpy would otherwise multiply M small matrices one by one (twice as slow)."""
    M, k, n = J.shape
    return (J.reshape(M * k, n) @ A).reshape(M, k, A.shape[1])


@dataclass
class RigProblem:
    """Residuals and Jacobians of the rig bundle adjustment over a set of observations.

    The observation arrays must be sorted by ``block`` (the index of the station among the stations in
    the solve).
    """

    cameras: list[CameraModel]          # templates (terms, size, names); values come from the state
    free_maps: list[Array]              # per camera (P, F)
    block: NDArray[np.int64]            # (M,) station block of each observation
    camera: NDArray[np.int64]           # (M,)
    object_points: Array                # (M, 3)
    image_points: Array                 # (M, 2)
    n_blocks: int
    block_size: int = 6
    #: one camera: compute residuals and normal equations in the view-padded layout
    #: (:mod:`rigcal.calib.padded_views`) when the views are of similar size; False keeps the generic path
    padded: bool = True
    #: (M, n) the board warp's basis functions at each observation's point (None: a flat board)
    warp_basis: Array | None = None

    #: observations per chunk of :meth:`linearize_chunks`: a chunk's Jacobians (about 5 MB) stay in
    #: cache while its normal equations are summed, which keeps the cost per point flat up to 5000 views
    CHUNK_POINTS = 20_000
    #: ... and at least this many per camera: a rig's chunk is linearised camera by camera, and pieces
    #: much smaller than this pay numpy's per-call overhead (16 cameras x 500 stations: 7 % faster)
    CHUNK_POINTS_PER_CAMERA = 5_000

    def __post_init__(self) -> None:
        self._layout = BlockLayout.of(self.block, self.n_blocks)
        self._object_padded = self._layout.pad(self.object_points[:, None, :]).reshape(
            self.n_blocks, self._layout.length, 3)
        offsets = np.cumsum([0] + [M.shape[1] for M in self.free_maps])
        self.intrinsic_offsets = offsets[:-1]
        self.n_intrinsics = int(offsets[-1])
        self.rig_offsets = self.n_intrinsics + 6 * np.arange(len(self.cameras) - 1)
        self.n_warp = 0 if self.warp_basis is None else int(self.warp_basis.shape[1])
        self.warp_offset = self.n_intrinsics + 6 * (len(self.cameras) - 1)
        self._padded = None
        self._prior_operators: dict[int, Array] = {}     # per camera, its lens's prior operator (built once)
        if len(self.cameras) == 1 and self.padded and not self.n_warp:
            self._padded = PaddedViews.of(self.cameras[0], self.free_maps[0], self._layout, self.object_points,
                                          self.image_points, PADDED_CHUNK_POINTS)
        # a rig: camera c's points see only its intrinsics and its rig pose (a GroupedJacobian, O(M Q))
        self._columns = []
        for c, Mf in enumerate(self.free_maps):
            cols = np.arange(self.intrinsic_offsets[c], self.intrinsic_offsets[c] + Mf.shape[1])
            if c > 0:
                cols = np.r_[cols, self.rig_offsets[c - 1] + np.arange(6)]
            cols = np.r_[cols, self.warp_offset + np.arange(self.n_warp)]     # the warp: every camera's
            self._columns.append(cols.astype(np.int64))
        if len(self.cameras) > 1:
            # camera-major order for the per-camera work: one gather in, one scatter out, and each
            # camera's points a contiguous slice (no per-camera gathers of the large Jacobians)
            self._perm = np.argsort(self.camera, kind="stable")
            bounds = np.r_[0, np.cumsum(np.bincount(self.camera, minlength=len(self.cameras)))]
            self._slices = [slice(int(bounds[c]), int(bounds[c + 1])) for c in range(len(self.cameras))]
            self._group_rows = [self._perm[sl] for sl in self._slices]
            self._image_perm = self.image_points[self._perm]
            self._blocks, self._layouts = GroupedJacobian.plan(self._group_rows, self.block)

    @property
    def block_of_obs(self) -> NDArray[np.int64]:
        return self.block

    @property
    def n_global(self) -> int:
        return self.n_intrinsics + 6 * (len(self.cameras) - 1) + self.n_warp

    # ------------------------------------------------------------------
    def _object_in_cam0(self, state: RigState) -> tuple[Array, Array]:
        """``q = R_s X`` and ``p_cam0 = q + t_s`` for every observation, in the problem's (block) order."""
        # per station a (L, 3) @ (3, 3) product over the padded layout, then back to observations
        q = (self._object_padded @ np.swapaxes(state.R_cam0_object, 1, 2))[self.block, self._layout.slot]
        if self.n_warp:                          # R (X + dz e_z) = R X + dz (R's third column)
            q = q + (self.warp_basis @ state.warp)[:, None] * state.R_cam0_object[self.block, :, 2]
        return q, q + state.t_cam0_object[self.block]

    def _warp_columns(self, J_p0: Array, rows: Array | slice = slice(None)) -> Array:
        """``d uv / d c`` (m, 2, n_warp) of observations ``rows`` whose ``d uv / d p_cam0`` is ``J_p0``."""
        Rz = self._R_normal[rows]
        d = np.einsum("mij,mj->mi", J_p0, Rz)
        return d[:, :, None] * self.warp_basis[rows][:, None, :]

    def _points(self, state: RigState) -> tuple[Array, Array, Array]:
        """``q``, ``p_cam0`` and ``p_cam`` of a one-camera problem (a rig works camera by camera)."""
        q, p0 = self._object_in_cam0(state)
        return q, p0, p0 @ state.R_cam_cam0[0].T + state.t_cam_cam0[0]

    def chunks(self) -> list[tuple[slice, slice, "RigProblem"]]:
        """``(blocks, observations, sub-problem)`` over consecutive block ranges of about
        :data:`CHUNK_POINTS` observations each (:data:`CHUNK_POINTS_PER_CAMERA` per camera for a large rig) (built once; each sub-problem's blocks are local)."""
        if getattr(self, "_chunks", None) is None:
            M = len(self.block)
            size = max(self.CHUNK_POINTS, self.CHUNK_POINTS_PER_CAMERA * len(self.cameras))
            starts = np.searchsorted(self.block, np.arange(self.n_blocks + 1), side="left")
            out, b0 = [], 0
            while b0 < self.n_blocks:
                b1 = int(np.searchsorted(starts, starts[b0] + size, side="right")) - 1
                b1 = min(max(b1, b0 + 1), self.n_blocks)
                m0, m1 = int(starts[b0]), int(starts[b1]) if b1 < self.n_blocks else M
                sub = RigProblem(self.cameras, self.free_maps, self.block[m0:m1] - b0, self.camera[m0:m1],
                                 self.object_points[m0:m1], self.image_points[m0:m1], n_blocks=b1 - b0,
                                 warp_basis=None if self.warp_basis is None else self.warp_basis[m0:m1])
                out.append((slice(b0, b1), slice(m0, m1), sub))
                b0 = b1
            self._chunks = out
        return self._chunks

    def linearize_chunks(self, state: RigState) -> Iterator[tuple[slice, slice, Array, Any, Array]]:
        """:meth:`linearize` chunk by chunk (:meth:`chunks`): ``(blocks, observations, r, Jg, Jb)``."""
        for blocks, rows, sub in self.chunks():
            st = RigState(state.theta, state.R_cam_cam0, state.t_cam_cam0, state.R_cam0_object[blocks],
                          state.t_cam0_object[blocks], state.warp)
            yield (blocks, rows) + sub.linearize(st)

    def _camera_points(self, state: RigState, p0: Array, c: int, sl: slice) -> Array:
        """``p_cam`` of camera c's points (``p0`` in camera-major order)."""
        return p0[sl] if c == 0 else p0[sl] @ state.R_cam_cam0[c].T + state.t_cam_cam0[c]

    def normal_equations(self, state: RigState, weight_fn: Any, weighted: bool
                         ) -> tuple[Any, Array, Array | None] | None:
        """The normal equations, residuals and weights in one pass (the view-padded layout), or None
        when the problem has no such layout (a rig, or views of very different sizes): the solver then
        linearises chunk by chunk (:meth:`linearize_chunks`)."""
        if self._padded is None:
            return None
        return self._padded.normal_equations(state.theta[0], state.R_cam0_object, state.t_cam0_object,
                                             state.R_cam_cam0[0], state.t_cam_cam0[0], weight_fn, weighted)

    def residuals(self, state: RigState) -> Array:
        if self._padded is not None:
            return self._padded.residuals(state.theta[0], state.R_cam0_object, state.t_cam0_object,
                                          state.R_cam_cam0[0], state.t_cam_cam0[0])
        if len(self.cameras) == 1:
            _, _, p = self._points(state)
            return self.cameras[0].with_params(state.theta[0]).project(p) - self.image_points
        p0 = self._object_in_cam0(state)[1][self._perm]
        r_perm = np.empty_like(self._image_perm)
        for c, sl in enumerate(self._slices):
            cam = self.cameras[c].with_params(state.theta[c])
            r_perm[sl] = cam.project(self._camera_points(state, p0, c, sl)) - self._image_perm[sl]
        r = np.empty_like(r_perm)
        r[self._perm] = r_perm
        return r

    def linearize(self, state: RigState) -> tuple[Array, Array | GroupedJacobian, Array]:
        """Residuals (M, 2), ``d r / d global`` and ``d r / d station pose`` (M, 2, 6).

        One camera: ``d r / d global`` is dense (M, 2, Pg).  A rig: a :class:`GroupedJacobian` whose
        group is the camera, with camera c's columns (its free intrinsics, then for c > 0 its rig pose).
        """
        if self.n_warp:
            self._R_normal = state.R_cam0_object[self.block, :, 2]
        if len(self.cameras) == 1:
            q, _, p = self._points(state)
            cam = self.cameras[0].with_params(state.theta[0])
            uv, J_p, J_th = cam.dx_project(p)
            # d uv / d p_cam0 = J_p R_cam_cam0 (the identity by the gauge, but any is handled)
            R0 = state.R_cam_cam0[0]
            J_p0 = J_p if np.array_equal(R0, np.eye(3)) else _times(J_p, R0)
            Jb = np.empty((len(self.block), 2, 6))
            # d p_cam0 / d (rotation perturbation) = -[q]_x (geometry.chain_left_rotation)
            Jb[:, :, :3] = geo.chain_left_rotation(J_p0, q)
            Jb[:, :, 3:] = J_p0
            Jg = _times(J_th, self.free_maps[0])
            if self.n_warp:
                Jg = np.concatenate([Jg, self._warp_columns(J_p0)], axis=2)
            return uv - self.image_points, Jg, Jb
        q, p0 = self._object_in_cam0(state)
        q, p0 = q[self._perm], p0[self._perm]
        r_perm = np.empty_like(self._image_perm)
        Jb_perm = np.empty((len(self.block), 2, 6))
        values = []
        for c, sl in enumerate(self._slices):
            cam = self.cameras[c].with_params(state.theta[c])
            pc = self._camera_points(state, p0, c, sl)
            uv, J_p, J_th = cam.dx_project(pc)
            r_perm[sl] = uv - self._image_perm[sl]
            # d uv / d p_cam0 (camera 0 is the rig frame: R = I by the gauge)
            J_p0 = J_p if c == 0 else _times(J_p, state.R_cam_cam0[c])
            Jb_perm[sl, :, :3] = geo.chain_left_rotation(J_p0, q[sl])
            Jb_perm[sl, :, 3:] = J_p0
            F = self.free_maps[c].shape[1]
            Jc = np.empty((pc.shape[0], 2, len(self._columns[c])))
            Jc[:, :, :F] = _times(J_th, self.free_maps[c])
            if c > 0:
                Jc[:, :, F:F + 3] = geo.chain_left_rotation(J_p, pc - state.t_cam_cam0[c])   # R_c p_cam0
                Jc[:, :, F + 3:F + 6] = J_p
            if self.n_warp:
                Jc[:, :, Jc.shape[2] - self.n_warp:] = self._warp_columns(J_p0, self._perm[sl])
            values.append(Jc)
        r = np.empty_like(r_perm)
        r[self._perm] = r_perm
        Jb = np.empty_like(Jb_perm)
        Jb[self._perm] = Jb_perm
        return r, GroupedJacobian(values, self._columns, self.n_global, self._group_rows, self._blocks,
                                  self._layouts), Jb

    def prior(self, state: RigState) -> tuple[Array, Array] | None:
        """The lens models' regularisation as prior residuals on the global parameters, or None when no
        camera's lens has one: ``fx D c`` with the lens's ``prior_operator()`` D over its coefficients c
        (the splined model: a weak pull of every control value towards zero and, optionally, of its
        third differences; mrcal regularises likewise), with the Jacobian by the free parameters."""
        rows_r, rows_J = [], []
        for c, (cam, Mf, o) in enumerate(zip(self.cameras, self.free_maps, self.intrinsic_offsets)):
            operator = getattr(cam.lens, "prior_operator", None)
            if operator is None or Mf.shape[1] == 0:
                continue
            D = self._prior_operators.setdefault(c, operator())
            fx = float(state.theta[c][0])
            coeffs = state.theta[c][5:]
            Dc = D @ coeffs
            rows_r.append(fx * Dc)
            J = np.zeros((D.shape[0], self.n_global))
            J[:, o:o + Mf.shape[1]] = fx * (D @ Mf[5:]) + np.outer(Dc, Mf[0])
            rows_J.append(J)
        if not rows_r:
            return None
        return np.concatenate(rows_r), np.concatenate(rows_J)

    def retract(self, state: RigState, dg: Array, db: Array) -> RigState:
        theta = [state.theta[c] + self.free_maps[c] @ dg[o:o + self.free_maps[c].shape[1]]
                 for c, o in enumerate(self.intrinsic_offsets)]
        Rr, tr = state.R_cam_cam0.copy(), state.t_cam_cam0.copy()
        for c in range(1, len(self.cameras)):
            ro = self.rig_offsets[c - 1]
            Rr[c] = geo.matrix_from_rotvec(dg[ro:ro + 3]) @ Rr[c]
            tr[c] = tr[c] + dg[ro + 3:ro + 6]
        Rs = geo.matrix_from_rotvec(db[:, :3]) @ state.R_cam0_object
        ts = state.t_cam0_object + db[:, 3:]
        warp = state.warp + dg[self.warp_offset:self.warp_offset + self.n_warp] if self.n_warp else state.warp
        return RigState(theta, Rr, tr, Rs, ts, warp)

    # ------------------------------------------------------------------
    def global_names(self) -> list[str]:
        """Names of the free global parameters, e.g. ``left.fx``, ``right.rig.rx``."""
        names: list[str] = []
        for cam, Mf in zip(self.cameras, self.free_maps):
            pn = cam.param_names
            for j in range(Mf.shape[1]):
                nz = np.flatnonzero(Mf[:, j])
                if len(nz) > 1 and nz.min() >= 5:           # a combination of lens coefficients
                    names.append(f"{cam.name}.lens_mode{j}")
                else:
                    names.append(f"{cam.name}.{pn[int(nz[0]) if len(nz) else 0]}")
        for cam in self.cameras[1:]:
            names += [f"{cam.name}.rig.{k}" for k in ("rx", "ry", "rz", "tx", "ty", "tz")]
        return names + [f"board.warp{i + 1}" for i in range(self.n_warp)]
