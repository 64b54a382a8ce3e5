"""Normal equations of a one-camera bundle adjustment, computed view by view in a padded layout.

The generic path (:meth:`rigcal.calib.bundle.RigProblem.linearize`) builds per-observation Jacobians
(M, 2, P) in observation order, then scatters them into per-view padded arrays to sum the blocks of
``J^T J``.  For one camera the whole computation can stay in the padded layout from the start: the
object points of view ``b`` fill row ``b`` of (n_views, L) component arrays (L = the largest view;
empty slots repeat the view's first point and get weight 0), every derivative is one contiguous
(n_views, L) array, and one batched product per chunk of views gives all the blocks::

    J_b  = [d r / d z ; d r / d xi_b]        (Q, 2L) for view b: free intrinsics z (F), pose xi_b (6)
    G_b  = J_b J_b^T = [[U_b, W_b], [W_b^T, V_b]],    e_b = J_b r_b
    U    = sum_b U_b,   e_g = sum_b e_b[:F]

No gather, scatter or strided write touches the Jacobians.  The maths is the model of
:mod:`rigcal.calib.bundle` (same residuals, same left-perturbation pose update), so the normal
equations agree with the generic path's to rounding (tests/test_solver.py checks it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from rigcal.camera import CameraModel
from rigcal.solve.lm import BlockLayout, NormalEquations

Array = NDArray[np.float64]

#: the padded layout is used when at least this fraction of its slots hold observations (views of
#: similar size: a full board in every view); views of very different sizes keep the generic path
MIN_FILL = 0.5
#: observations per chunk of views: the chunk's Jacobians (about 1.5 MB) stay in the caches while its
#: blocks are summed (measured on 2 cores: 6000 is about twice as fast as 20000 or one piece)
PADDED_CHUNK_POINTS = 6000


@dataclass
class PaddedViews:
    """One camera's observations laid out as (n_views, L) component arrays (see the module docstring).

    ``obj`` (3, n_views, L) object points, ``img`` (2, n_views, L) measured pixels, ``mask``
    (n_views, L) 1 for a real observation and 0 for padding; ``layout`` maps observations to slots.
    """

    camera: CameraModel
    free_map: Array
    layout: BlockLayout
    obj: Array
    img: Array
    mask: Array
    chunk_views: int

    @classmethod
    def of(cls, camera: CameraModel, free_map: Array, layout: BlockLayout, object_points: Array,
           image_points: Array, chunk_points: int) -> "PaddedViews | None":
        """The padded layout of observations sorted by view, or None when it would be mostly padding."""
        nb, L = layout.n_blocks, layout.length
        if len(layout.block) < MIN_FILL * nb * L:
            return None
        first = np.searchsorted(layout.block, np.arange(nb))     # a real observation of every view
        obj = np.repeat(object_points[first].T[:, :, None], L, axis=2)
        img = np.repeat(image_points[first].T[:, :, None], L, axis=2)
        obj[:, layout.block, layout.slot] = object_points.T
        img[:, layout.block, layout.slot] = image_points.T
        mask = np.zeros((nb, L))
        mask[layout.block, layout.slot] = 1.0
        return cls(camera, free_map, layout, obj, img, mask, max(1, chunk_points // L))

    def _chunks(self) -> range:
        return range(0, self.layout.n_blocks, self.chunk_views)

    def _camera_points(self, R: Array, t: Array, R0: Array, t0: Array, views: slice) -> tuple:
        """``q = R_b X`` and ``p_cam = R0 (q + t_b) + t0`` as component arrays (n, L) each."""
        X, Y, Z = self.obj[0, views], self.obj[1, views], self.obj[2, views]
        q = [R[:, i, 0, None] * X + R[:, i, 1, None] * Y + R[:, i, 2, None] * Z for i in range(3)]
        p = [q[i] + t[:, i, None] for i in range(3)]
        if not (np.array_equal(R0, np.eye(3)) and not np.any(t0)):
            p = [R0[i, 0] * p[0] + R0[i, 1] * p[1] + R0[i, 2] * p[2] + t0[i] for i in range(3)]
        return q, p

    def residuals(self, theta: Array, R: Array, t: Array, R0: Array, t0: Array) -> Array:
        """Residuals (M, 2) in observation order, for station rotations R (nb, 3, 3), translations t."""
        cam = self.camera.with_params(theta)
        r = np.empty((self.layout.n_blocks, self.layout.length, 2))
        for b0 in self._chunks():
            v = slice(b0, b0 + self.chunk_views)
            _, p = self._camera_points(R[v], t[v], R0, t0, v)
            u, w, _, _ = cam.project_components(*p, jacobians=False)
            r[v, :, 0] = u - self.img[0, v]
            r[v, :, 1] = w - self.img[1, v]
        return r[self.layout.block, self.layout.slot]

    def normal_equations(self, theta: Array, R: Array, t: Array, R0: Array, t0: Array,
                         weight_fn: Callable[[Array], Array] | None, weighted: bool
                         ) -> tuple[NormalEquations, Array, Array | None]:
        """``(normal equations, residuals (M, 2), weights (M,) or None)``, as
        :func:`rigcal.solve.lm._normal_equations` returns them; ``weight_fn`` maps residuals (M, 2)
        to IRLS weights, applied (as their square root on r and J) when ``weighted``."""
        cam = self.camera.with_params(theta)
        lay, M = self.layout, self.free_map
        nb, L = lay.n_blocks, lay.length
        F = M.shape[1]
        Q = F + 6
        # the free columns as combinations of the parameter columns (usually one parameter each)
        combos = [[(p, float(M[p, f])) for p in np.flatnonzero(M[:, f])] for f in range(F)]
        r_pad = np.empty((nb, 2, L))
        w_pad = None if weight_fn is None else np.zeros((nb, L))
        U, e_g = np.zeros((F, F)), np.zeros(F)
        V, W, e_b = np.empty((nb, 6, 6)), np.empty((nb, F, 6)), np.empty((nb, 6))
        cost = 0.0
        for b0 in self._chunks():
            v = slice(b0, min(b0 + self.chunk_views, nb))
            n = v.stop - v.start
            q, p = self._camera_points(R[v], t[v], R0, t0, v)
            u, w, J_p, J_th = cam.project_components(*p)
            np.subtract(u, self.img[0, v], out=r_pad[v, 0])
            np.subtract(w, self.img[1, v], out=r_pad[v, 1])
            s = self.mask[v]
            if w_pad is not None:
                # the weights of the real observations, from their residuals in observation order
                sel = (lay.block >= v.start) & (lay.block < v.stop)
                bl, sl = lay.block[sel] - v.start, lay.slot[sel]
                w_pad[v][bl, sl] = weight_fn(r_pad[v][bl, :, sl])
                if weighted:
                    s = s * np.sqrt(w_pad[v])
            # J (n, Q, 2, L) of the weighted residuals s r: every column written once, already times s
            J = np.empty((n, Q, 2, L))
            for f, terms in enumerate(combos):
                for k in range(2):
                    col = 0.0
                    for par, coef in terms:
                        d = J_th[par][k]
                        col = col + (d if coef == 1.0 else coef * d)
                    if isinstance(col, float):
                        J[:, f, k] = s if col == 1.0 else col * s
                    else:
                        np.multiply(col, s, out=J[:, f, k])
            # pose: rotation columns d r / d w = J_p0 @ -[q]x (row i: cross(q, J_p0[i])), translation J_p0,
            # J_p0 = J_p R0 the derivative with respect to the point in the cam0 (rig) frame
            for k in range(2):
                a = J_p[k]
                if not np.array_equal(R0, np.eye(3)):
                    a = tuple(a[0] * R0[0, j] + a[1] * R0[1, j] + a[2] * R0[2, j] for j in range(3))
                for j in range(3):
                    np.multiply(a[j], s, out=J[:, F + 3 + j, k])
                a0, a1, a2 = J[:, F + 3, k], J[:, F + 4, k], J[:, F + 5, k]
                J[:, F, k] = q[1] * a2 - q[2] * a1
                J[:, F + 1, k] = q[2] * a0 - q[0] * a2
                J[:, F + 2, k] = q[0] * a1 - q[1] * a0
            J2 = J.reshape(n, Q, 2 * L)
            r2 = (r_pad[v] * s[:, None, :]).reshape(n, 2 * L, 1)
            G = J2 @ J2.transpose(0, 2, 1)                          # (n, Q, Q)
            e = (J2 @ r2)[..., 0]                                   # (n, Q)
            U += G[:, :F, :F].sum(axis=0)
            e_g += e[:, :F].sum(axis=0)
            W[v], V[v], e_b[v] = G[:, :F, F:], G[:, F:, F:], e[:, F:]
            cost += 0.5 * float(np.sum(r2 * r2))
        r = r_pad[lay.block, :, lay.slot]
        w_obs = None if w_pad is None else w_pad[lay.block, lay.slot]
        return NormalEquations(U, V, W, e_g, e_b, cost, int(r.size)), r, w_obs
