"""The splined stereographic lens model: a cubic B-spline correction surface over the stereographic
projection, the parameterisation of mrcal's ``LENSMODEL_SPLINED_STEREOGRAPHIC_order=3`` (mrcal
documentation, "Lens models: splined stereographic"; implemented here from that description, and
checked against ``mrcal.project`` where mrcal is installed).

A point ``p = (X, Y, Z)`` maps to its stereographic coordinates ``s = 2 (X, Y) / (|p| + Z)``
(``|s| = 2 tan(theta / 2)`` at the angle theta off axis: defined up to 180 degrees), and then::

    (x_d, y_d) = s + D(s)        D(s) = sum_ij c_ij B((s_x - kx_j) / h) B((s_y - ky_i) / h)

with ``B`` the centred uniform cubic B-spline (``B(0) = 2/3``, ``B(+-1) = 1/6``) and ``c_ij`` a 2-vector
per knot.  The knots form an ``nx x ny`` grid centred on the axis with spacing
``h = 2 u_max / (nx - 3)``, ``u_max = 2 tan(fov / 4)``: the spline covers ``|s_x| <= u_max``, the field
``fov`` (degrees, full angle across x), and ``|s_y| <= h (ny - 3) / 2``.  Outside that the model has no
image (NaN).  The pixel is ``u = fx x_d + cx``, ``v = fy y_d + cy`` (no skew).

The pinhole part and the spline overlap (a spline reproduces any affine map), so Stage 1 holds
``fx, fy, cx, cy`` at their initial values (:attr:`SplinedLens.gauge_params`), moves the spline only
orthogonally to the fields of a rotation of the camera frame (:meth:`SplinedLens.constrained_basis`),
holds the control points no observation reaches, and adds a weak prior on the control values (mrcal
regularises likewise).  The coefficients are named ``sx_<i>_<j>``,
``sy_<i>_<j>`` (row i along y, column j along x), in mrcal's order.
"""

from __future__ import annotations

import numpy as np

from rigcal.camera.inversion import newton_invert_2d
from rigcal.camera.lens import Array, Lens
from rigcal.errors import InputError

#: the default knot layout (columns, rows, field of view in degrees)
DEFAULT_CONFIG = {"nx": 12, "ny": 11, "fov_deg": 200.0}


def _weights(t):
    """The four cubic B-spline weights of the control points k-1, k, k+1, k+2 at ``t`` in [0, 1) of
    segment k, and their derivatives by t."""
    t2, t3 = t * t, t * t * t
    w = ((1 - t) ** 3 / 6.0, (3 * t3 - 6 * t2 + 4) / 6.0, (-3 * t3 + 3 * t2 + 3 * t + 1) / 6.0, t3 / 6.0)
    dw = (-(1 - t) ** 2 / 2.0, (3 * t2 - 4 * t) / 2.0, (-3 * t2 + 2 * t + 1) / 2.0, t2 / 2.0)
    return w, dw


class SplinedLens(Lens):
    """The splined stereographic model (module docstring) for one knot layout."""

    name = "splined"
    title = "splined stereographic (cubic B-spline correction; mrcal's LENSMODEL_SPLINED_STEREOGRAPHIC)"
    wide = True
    #: held at their initial values in Stage 1 (the spline's affine modes take their place; the frame's
    #: rotation is taken out of the spline, :meth:`constrained_basis`)
    gauge_params: tuple[str, ...] = ("fx", "fy", "cx", "cy")
    #: the regularisation (:meth:`rigcal.calib.bundle.RigProblem.prior`): each control value's pixel
    #: effect ``fx c`` costs ``(fx c / prior_sigma_px)^2 / 2``, far below one observation's for any real
    #: correction, enough to pin the near-gauge direction (a tilt of the frame)
    prior_sigma_px = 1000.0
    def prior_operator(self) -> Array:
        """``D`` (K, 2 nx ny): the prior residuals are ``fx D c`` (c the control values in
        :attr:`params_order`), each of unit variance: ``I / prior_sigma_px``."""
        return np.eye(2 * self.nx * self.ny) / self.prior_sigma_px

    def __init__(self, nx: int = DEFAULT_CONFIG["nx"], ny: int = DEFAULT_CONFIG["ny"],
                 fov_deg: float = DEFAULT_CONFIG["fov_deg"]):
        for key, v, lo in (("nx", nx, 4), ("ny", ny, 4)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not lo <= v <= 100:
                raise InputError(f"splined model: {key} must be a whole number in {lo}..100, got {v!r}")
        if isinstance(fov_deg, bool) or not isinstance(fov_deg, (int, float)) or not 0 < fov_deg < 360:
            raise InputError(f"splined model: fov_deg must be in (0, 360) degrees, got {fov_deg!r}")
        self.nx, self.ny, self.fov_deg = int(nx), int(ny), float(fov_deg)
        self.u_max = 2.0 * np.tan(np.radians(self.fov_deg) / 4.0)
        self.h = 2.0 * self.u_max / (self.nx - 3)
        self.kx = (np.arange(self.nx) - (self.nx - 1) / 2.0) * self.h
        self.ky = (np.arange(self.ny) - (self.ny - 1) / 2.0) * self.h
        names = [f"s{c}_{i}_{j}" for i in range(self.ny) for j in range(self.nx) for c in "xy"]
        self.params_order = tuple(names)
        self.terms_table = {"spline": self.params_order}
        self.default_terms = ("spline",)
        self.required_terms = ("spline",)

    @property
    def config(self) -> dict:
        return {"nx": self.nx, "ny": self.ny, "fov_deg": self.fov_deg}

    def mrcal_name(self) -> str:
        """mrcal's name of this layout."""
        fov = int(self.fov_deg) if float(self.fov_deg).is_integer() else self.fov_deg
        return f"LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx={self.nx}_Ny={self.ny}_fov_x_deg={fov}"

    def _grid(self, coeffs):
        """The control values as (ny, nx, 2)."""
        return np.array([coeffs.get(n, 0.0) for n in self.params_order], dtype=float).reshape(self.ny, self.nx, 2)

    def _locate(self, sx, sy):
        """Per point: the first of its 4 x 4 control points (column j0, row i0), t in each axis, and
        whether the point is inside the spline's domain (the far edges included)."""
        fx = (sx - self.kx[0]) / self.h
        fy = (sy - self.ky[0]) / self.h
        with np.errstate(invalid="ignore"):
            inside = (fx >= 1) & (fx <= self.nx - 2) & (fy >= 1) & (fy <= self.ny - 2)
        jx = np.clip(np.floor(np.where(inside, fx, 1.0)), 1, self.nx - 3).astype(np.int64)
        iy = np.clip(np.floor(np.where(inside, fy, 1.0)), 1, self.ny - 3).astype(np.int64)
        return jx - 1, iy - 1, np.where(inside, fx - jx, 0.0), np.where(inside, fy - iy, 0.0), inside

    def _surface(self, sx, sy, coeffs, gradients: bool):
        """``(D_x, D_y, dD/ds (2x2 components) or None, weights, flat indices, inside)``."""
        grid = self._grid(coeffs)
        j0, i0, tx, ty, inside = self._locate(sx, sy)
        wx, dwx = _weights(tx)
        wy, dwy = _weights(ty)
        Dx = np.zeros_like(sx)
        Dy = np.zeros_like(sx)
        g = [np.zeros_like(sx) for _ in range(4)] if gradients else None
        W = np.empty(sx.shape + (16,))
        idx = np.empty(sx.shape + (16,), np.int64)
        k = 0
        for a in range(4):
            for b in range(4):
                w = wy[a] * wx[b]
                cij = grid[i0 + a, j0 + b]
                Dx = Dx + w * cij[..., 0]
                Dy = Dy + w * cij[..., 1]
                if gradients:
                    wdx = wy[a] * dwx[b] / self.h
                    wdy = dwy[a] * wx[b] / self.h
                    g[0] += wdx * cij[..., 0]
                    g[1] += wdy * cij[..., 0]
                    g[2] += wdx * cij[..., 1]
                    g[3] += wdy * cij[..., 1]
                W[..., k] = w
                idx[..., k] = (i0 + a) * self.nx + (j0 + b)
                k += 1
        nan = np.where(inside, 1.0, np.nan)
        return Dx * nan, Dy * nan, g, W, idx, inside

    def project(self, X, Y, Z, coeffs, params, jacobians):
        n = np.sqrt(X * X + Y * Y + Z * Z)
        s = n + Z
        inv_s = 2.0 / np.where(s > 0, s, np.nan)
        sx, sy = X * inv_s, Y * inv_s
        Dx, Dy, g, W, idx, inside = self._surface(np.nan_to_num(sx), np.nan_to_num(sy), coeffs, jacobians)
        xd, yd = sx + Dx, sy + Dy
        if not jacobians:
            return xd, yd, None, None
        # d s / d p: ds_x/dX = 2/s - s_x X/(n s), ds_x/dY = -s_x Y/(n s), ds_x/dZ = -s_x/n (the same for y)
        inv_ns = 1.0 / (n * np.where(s > 0, s, np.nan))
        S = ((inv_s - sx * X * inv_ns, -sx * Y * inv_ns, -sx / n),
             (-sy * X * inv_ns, inv_s - sy * Y * inv_ns, -sy / n))
        a00, a01, a10, a11 = 1.0 + g[0], g[1], g[2], 1.0 + g[3]
        J_p = (tuple(a00 * S[0][c] + a01 * S[1][c] for c in range(3)),
               tuple(a10 * S[0][c] + a11 * S[1][c] for c in range(3)))
        Jc = []
        if params:
            # the weight of every control point at every point: 16 nonzero per point
            flat_W = np.zeros(X.shape + (self.nx * self.ny,))
            np.put_along_axis(flat_W, idx, np.where(inside[..., None], W, 0.0), axis=-1)
            zero = np.zeros_like(X)
            index = {name: k for k, name in enumerate(self.params_order)}
            for p in params:
                k = index[p]
                w = flat_W[..., k // 2]
                Jc.append((w, zero) if k % 2 == 0 else (zero, w))
        return xd, yd, J_p, Jc

    @property
    def span(self) -> tuple[float, float]:
        """The half widths of the spline's domain in stereographic x and y."""
        return float(self.kx[-2]), float(self.ky[-2])

    def spec(self) -> str:
        """The command line's name of this layout, ``splined:NXxNY:FOV``."""
        return f"splined:{self.nx}x{self.ny}:{self.fov_deg:g}"

    def covers(self, sx, sy):
        """True where stereographic points ``(sx, sy)`` lie in the spline's domain."""
        return self._locate(np.asarray(sx, float), np.asarray(sy, float))[4]

    def constrained_basis(self, names: list[str], points: tuple[Array, Array] | None = None) -> np.ndarray:
        """An orthonormal basis (len(names), F) of the moves of the coefficients ``names`` (the free ones)
        that leave out the spline's rotation modes.  A rotation of the camera frame by a small angle
        ``e`` moves every stereographic point ``s`` by a field a cubic B-spline reproduces exactly (it
        reproduces every polynomial of degree <= 3; with knots ``k``, ``s_x s_y`` has the coefficients
        ``kx ky`` and ``s_x^2 - s_y^2`` the coefficients ``kx^2 - ky^2``):

        * about the optical axis (roll): ``e (-s_y, s_x)``;
        * about the y axis: ``e (1 + (s_x^2 - s_y^2) / 4, s_x s_y / 2)``; about x: the same with x and
          y swapped.

        The spline absorbs any of them to first order, and the rest of the model (the board poses) the
        rotation itself, so each is a gauge (roll exactly, the tilts nearly: a flat, curved valley a
        solver crawls along).  With fx, fy, cx, cy held (:attr:`gauge_params`) and the spline moving only
        in the complement of these three fields, the camera frame is the one whose spline has no
        rotation component and the normal equations stay regular; the spline's affine modes take the
        place of the held pinhole values.

        ``points = (sx, sy)``, the stereographic points of the observations: the complement is taken in
        their metric ``N = B^T B`` (B the basis functions at the points), ``A^T N c = 0``, so a move the
        data cannot tell from a rotation (a rotation field changed only at control points few points
        reach) is left out too.  Without them, the plain orthogonal complement ``A^T c = 0``."""
        index = {n: k for k, n in enumerate(self.params_order)}
        rows = np.array([index[n] for n in names], dtype=np.int64)
        every = np.arange(len(self.params_order))
        cell, comp = every // 2, every % 2
        kx, ky = self.kx[cell % self.nx], self.ky[cell // self.nx]
        on_x = comp == 0
        A = np.stack([np.where(on_x, -ky, kx),
                      np.where(on_x, 1.0 + (kx ** 2 - ky ** 2) / 4.0, kx * ky / 2.0),
                      np.where(on_x, kx * ky / 2.0, 1.0 + (ky ** 2 - kx ** 2) / 4.0)], axis=1)
        if points is not None and len(points[0]):
            N = self._knot_normal_matrix(np.asarray(points[0], float), np.asarray(points[1], float))
            n = self.nx * self.ny
            A = np.einsum("kl,lcm->kcm", N, A.reshape(n, 2, -1)).reshape(2 * n, -1)
        A = A[rows]
        A = A[:, np.abs(A).sum(axis=0) > 0]
        # the orthogonal complement of A's columns: the last singular vectors of the full SVD
        U, s, _ = np.linalg.svd(A, full_matrices=True)
        rank = int(np.sum(s > 1e-10 * s.max())) if len(s) else 0
        return U[:, rank:]

    def _knot_normal_matrix(self, sx: Array, sy: Array) -> Array:
        """``B^T B`` (knots, knots) of the basis functions at the stereographic points inside the knots."""
        _, _, _, W, idx, inside = self._surface(sx, sy, {}, False)
        W, idx = W[inside], idx[inside]
        n = self.nx * self.ny
        # B (points, knots) is 16-sparse per row: its normal matrix by accumulation over the pairs
        N = np.zeros((n, n))
        np.add.at(N, (idx[:, :, None], idx[:, None, :]), W[:, :, None] * W[:, None, :])
        return N

    #: Stage 1 starts a splined camera from this model's fit (the spline fitted to its projection,
    #: :meth:`coefficients_fitted_to`): a zero spline on the focal-length search's stereographic start is
    #: too far from a real fisheye for the bundle adjustment, which then stops in a local minimum
    seed_model = "kb4"

    def coefficients_fitted_to(self, X, Y, Z, xd, yd, params: tuple[str, ...] | None = None,
                               ridge: float = 1e-9) -> dict[str, float]:
        """The control values whose model maps the camera-frame points ``(X, Y, Z)`` closest to the
        normalised image points ``(xd, yd)`` (linear least squares: the spline is linear in them; ``ridge``
        times the largest diagonal keeps the control points no point reaches at zero).  Points beyond the
        knots are left out; ``params`` is ignored (every control value is fitted)."""
        X, Y, Z = (np.asarray(a, float).ravel() for a in (X, Y, Z))
        xd, yd = np.asarray(xd, float).ravel(), np.asarray(yd, float).ravel()
        s = np.sqrt(X * X + Y * Y + Z * Z) + Z
        with np.errstate(divide="ignore", invalid="ignore"):
            sx, sy = 2.0 * X / s, 2.0 * Y / s
        ok = np.isfinite(sx) & np.isfinite(sy) & np.isfinite(xd) & np.isfinite(yd)
        sx, sy, xd, yd = sx[ok], sy[ok], xd[ok], yd[ok]
        _, _, _, W, idx, inside = self._surface(sx, sy, {}, False)
        W, idx = W[inside], idx[inside]
        n = self.nx * self.ny
        N = self._knot_normal_matrix(sx, sy)
        rhs = np.zeros((n, 2))
        for c, target in enumerate((xd[inside] - sx[inside], yd[inside] - sy[inside])):
            np.add.at(rhs[:, c], idx, W * target[:, None])
        N[np.diag_indices(n)] += ridge * max(float(N.diagonal().max()), 1.0)
        grid = np.linalg.solve(N, rhs)                    # (knots, 2), knot k = i nx + j
        return {name: float(grid[k // 2, k % 2]) for k, name in enumerate(self.params_order)}

    def reached_params(self, sx, sy) -> set[str]:
        """The coefficients whose basis function is nonzero at some of the stereographic points ``(sx, sy)``
        (the others no observation constrains)."""
        j0, i0, _, _, inside = self._locate(np.asarray(sx, float), np.asarray(sy, float))
        cells = set()
        for a in range(4):
            for b in range(4):
                cells.update(((i0[inside] + a) * self.nx + (j0[inside] + b)).tolist())
        return {self.params_order[2 * k + c] for k in cells for c in (0, 1)}

    def _forward(self, coeffs):
        def f(sx, sy):
            Dx, Dy, g, _, _, _ = self._surface(sx, sy, coeffs, True)
            return sx + Dx, sy + Dy, 1.0 + g[0], g[1], g[2], 1.0 + g[3]
        return f

    def unproject(self, xd, yd, coeffs):
        sx, sy = newton_invert_2d(self._forward(coeffs), xd, yd)
        r2 = sx * sx + sy * sy                        # the inverse stereographic projection
        return 4.0 * sx / (4.0 + r2), 4.0 * sy / (4.0 + r2), (4.0 - r2) / (4.0 + r2)


def parse_splined_spec(text: str) -> dict:
    """``"splined"`` or ``"splined:NXxNY:FOV"`` -> the config (InputError for anything else)."""
    parts = text.split(":")
    if parts[0] != "splined" or len(parts) not in (1, 3):
        raise InputError(f"a splined model is written splined or splined:NXxNY:FOV (e.g. splined:12x9:200), "
                         f"got {text!r}")
    if len(parts) == 1:
        return dict(DEFAULT_CONFIG)
    try:
        nx, ny = (int(v) for v in parts[1].lower().split("x"))
        fov = float(parts[2])
    except ValueError:
        raise InputError(f"a splined model is written splined:NXxNY:FOV (e.g. splined:12x9:200), got {text!r}") \
            from None
    return {"nx": nx, "ny": ny, "fov_deg": fov}
