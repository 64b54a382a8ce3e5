"""The inverse ("undistortion") model: closed-form back-projection fitted to a camera's distortion.

DESIGN section 3 and seed 003's "modified distortion model": a tracker writes the *undistorted*
normalised coordinates as a function of the *distorted* ones, ``x_u = x_d (1 + k1 r_d^2 + k2 r_d^4)``, so
that the 3-D reconstruction needs no iteration.  A short series like that one is not accurate enough for
rigcal's lens models (issue 14 asks for 1e-3 px): fitted by least squares, a radial series of 10 terms
still leaves 0.75 px on a wide lens whose image corners reach 80 % of the distortion's fold, and a lens
with 1e-3 decentering keeps 0.02 px, the part second order in the decentering, whatever the
order.  So rigcal keeps the structure and tabulates it::

    x_u = x_d g(s_d) + e_x(u, v),    y_u = y_d g(s_d) + e_y(u, v),    s_d = x_d^2 + y_d^2

* ``g`` is the exact inverse of the radial part, ``g(s_d) = r_u / r_d`` (r_d = r_u (1 + k1 r_u^2 + k2
  r_u^4 + k3 r_u^6)), tabulated on a uniform grid of ``s_d`` and linearly interpolated;
* ``e = (x_u, y_u) - (x_d, y_d) g`` is what the radial inverse leaves (decentering, thin prism and their
  coupling with the radial terms, to all orders): small and smooth, tabulated on a regular grid of
  pixels (step ``step_px``) and bilinearly interpolated; absent for a purely radial lens.

The tables are filled from the exact undistortion (Newton on the forward model), so the only error is
interpolation: linear interpolation with step h is off by at most ``h^2/8`` times the second derivative.
:func:`fit_inverse_model` refines both steps until the *forward* check, ``|project(unproject(uv)) - uv|``
in pixels on a grid the fit did not use, is within the tolerance, and records what it reached.  Where the
distortion is not invertible (beyond its fold) the table holds NaN, and so does the back-projection;
outside the image as well.  Evaluation is about 30 elementwise operations and 6 table look-ups per
point, run in chunks that stay in the CPU cache (3-4x faster than whole-array numpy at 1e6 points).

This module holds only the model's algebra (numpy; ``rigcal.errors``); :mod:`rigcal.camera` fits it to a
camera (``CameraModel.fit_inverse_model``) and carries it (``CameraModel.inverse``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np
from numpy.typing import NDArray

from rigcal.errors import InputError, shown

Array = NDArray[np.float64]

#: the default tolerance of the forward check (px); issue 14 asks for 1e-3 px, the default keeps 10x margin
DEFAULT_TOL_PX = 1e-4
#: points per chunk of the evaluation: ~10 temporaries of this size stay in a 2 MB cache
CHUNK = 16384
RADIAL_NODES = (1024, 4096, 16384, 65536)
GRID_STEPS_PX = (32.0, 16.0, 8.0, 4.0, 2.0)


@dataclass(frozen=True, eq=False)
class InverseModel:
    """The tables of the inverse model (module docstring) and what its fit reached.

    ``radial_g`` (K + 1,) is ``g`` at ``s_d = k s_max / K``; ``grid_e`` (2, nv, nu) the residual ``e`` at the
    pixels ``(-0.5 + i step_px, -0.5 + j step_px)`` (shape (2, 0, 0) for a radial lens), kept to float32
    precision (e is at most a few pixels: 1e-6 px).  Beyond ``s_max`` the model gives NaN.  ``width, height``
    the image; ``max_error_px``/``rms_error_px`` the forward check; ``fitted_params`` the camera's
    parameter vector the tables were filled from: a camera whose parameters differ refuses the model as
    stale.  Fixed camera coefficients ``fx, fy, cx, cy, skew`` are taken from ``fitted_params``.
    """

    s_max: float
    radial_g: Array
    step_px: float
    grid_e: Array
    width: int
    height: int
    fitted_params: tuple[float, ...]
    max_error_px: float = float("inf")
    rms_error_px: float = float("inf")
    _dg: Array = field(init=False, repr=False)
    _grid: NDArray[np.complex64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "radial_g", np.asarray(self.radial_g, dtype=float))
        e = np.asarray(self.grid_e, dtype=np.float32)          # the grid is stored to float32 precision
        object.__setattr__(self, "grid_e", e.astype(float))
        object.__setattr__(self, "_dg", np.diff(self.radial_g))
        object.__setattr__(self, "_grid", (e[0] + 1j * e[1]).astype(np.complex64) if e.size else
                           np.zeros((0, 0), np.complex64))

    @property
    def has_grid(self) -> bool:
        return self.grid_e.size > 0

    def unproject_components(self, u: Array, v: Array) -> tuple[Array, Array]:
        """Undistorted normalised ``(x_u, y_u)`` of pixel components ``u, v`` (1-D, one length); NaN outside
        the image or the fitted region.  The fast path: chunked, in-place, no Python loop over points."""
        u = np.asarray(u, dtype=float).ravel()
        v = np.asarray(v, dtype=float).ravel()
        xu = np.empty_like(u)
        yu = np.empty_like(u)
        for a in range(0, u.size, CHUNK):
            b = min(a + CHUNK, u.size)
            xu[a:b], yu[a:b] = self._chunk(u[a:b], v[a:b])
        return xu, yu

    def _chunk(self, u: Array, v: Array) -> tuple[Array, Array]:
        fx, fy, cx, cy, skew = self.fitted_params[:5]
        K = self.radial_g.size - 1
        yd = v - cy
        yd *= 1.0 / fy
        xd = u - cx
        if skew:
            xd -= skew * yd
        xd *= 1.0 / fx
        s = xd * xd
        s += yd * yd
        t = s * (K / self.s_max)
        i = t.astype(np.intp)
        np.clip(i, 0, K - 1, out=i)
        t -= i
        g = self._dg.take(i)
        g *= t
        g += self.radial_g.take(i)
        xd *= g
        yd *= g
        bad = s > self.s_max
        if self.has_grid:
            # e as complex64 (e_x + i e_y): one look-up fetches both components, half the cache footprint;
            # float32 keeps e (a few pixels at most) to 1e-6 px
            nv, nu = self._grid.shape
            p = u + 0.5
            p *= 1.0 / self.step_px
            q = v + 0.5
            q *= 1.0 / self.step_px
            ip = p.astype(np.intp)
            np.clip(ip, 0, nu - 2, out=ip)
            iq = q.astype(np.intp)
            np.clip(iq, 0, nv - 2, out=iq)
            p -= ip
            q -= iq
            p32 = p.astype(np.float32)
            q32 = q.astype(np.float32)
            k = iq * nu
            k += ip
            table = self._grid.ravel()
            e00 = table.take(k)
            e01 = table.take(k + 1)
            k += nu
            e10 = table.take(k)
            e11 = table.take(k + 1)
            e01 -= e00
            e01 *= p32
            e00 += e01
            e11 -= e10
            e11 *= p32
            e10 += e11
            e10 -= e00
            e10 *= q32
            e00 += e10
            xd += e00.real
            yd += e00.imag
        bad |= (u < -0.5) | (u > self.width - 0.5) | (v < -0.5) | (v > self.height - 0.5)
        if bad.any():
            xd[bad] = np.nan
            yd[bad] = np.nan
        return xd, yd

    def check_fits(self, params: Array, where: str) -> None:
        """Refuse a model fitted to other camera parameters (``where`` names the camera)."""
        if len(self.fitted_params) != len(params) or not np.array_equal(np.asarray(self.fitted_params), params):
            raise InputError(f"{where}: the inverse model was fitted to other camera parameters (stale); "
                             "fit it again for this calibration")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, InverseModel):
            return NotImplemented
        return (self.s_max == other.s_max and self.step_px == other.step_px and self.width == other.width
                and self.height == other.height and self.fitted_params == other.fitted_params
                and np.array_equal(self.radial_g, other.radial_g, equal_nan=True)
                and np.array_equal(self.grid_e, other.grid_e, equal_nan=True))

    # ---------------------------------------------------------------- JSON
    def to_dict(self) -> dict[str, Any]:
        """The JSON form: the tables as flat number lists (NaN: null), the grid's shape beside them."""
        return {"kind": "radial-table+grid", "s_max": self.s_max, "radial_g": self.radial_g.tolist(),
                "step_px": self.step_px, "grid_shape": list(self.grid_e.shape[1:]),
                "grid_e_x": self.grid_e[0].ravel().tolist(), "grid_e_y": self.grid_e[1].ravel().tolist(),
                "width": self.width, "height": self.height, "fitted_params": list(self.fitted_params),
                "max_error_px": self.max_error_px, "rms_error_px": self.rms_error_px}

    @classmethod
    def from_dict(cls, d: Any, where: str = "inverse_model") -> "InverseModel":
        """The model of :meth:`to_dict`'s mapping; a missing or malformed entry raises InputError naming it."""
        if not isinstance(d, Mapping):
            raise InputError(f"{where}: a JSON {type(d).__name__}, not an object")

        def number(key: str) -> float:
            v = d.get(key)
            if v is None and key.endswith("_px") and key != "step_px":
                return float("nan")
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise InputError(f"{where}: {key} must be a number, got {shown(v)}")
            return float(v)

        def numbers(key: str) -> Array:
            v = d.get(key)
            if isinstance(v, np.ndarray):
                return v.astype(float)
            if not isinstance(v, list) or not all(x is None or (isinstance(x, (int, float)) and not isinstance(x, bool))
                                                  for x in v):
                raise InputError(f"{where}: {key} must be a list of numbers, got {shown(v)}")
            return np.array([np.nan if x is None else x for x in v], dtype=float)

        s_max, step = number("s_max"), number("step_px")
        if not (s_max > 0 and step > 0):
            raise InputError(f"{where}: s_max and step_px must be positive")
        g = numbers("radial_g")
        if g.size < 2:
            raise InputError(f"{where}: radial_g needs at least 2 values, got {g.size}")
        shape = d.get("grid_shape")
        if not (isinstance(shape, list) and len(shape) == 2 and all(isinstance(n, int) and n >= 0 for n in shape)):
            raise InputError(f"{where}: grid_shape must be [rows, columns], got {shown(shape)}")
        ex, ey = numbers("grid_e_x"), numbers("grid_e_y")
        n = shape[0] * shape[1]
        if ex.size != n or ey.size != n or (n and min(shape) < 2):
            raise InputError(f"{where}: grid_e_x and grid_e_y must hold rows x columns = {n} values (at least 2x2), "
                             f"got {ex.size} and {ey.size}")
        size = [d.get("width"), d.get("height")]
        if not all(isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in size):
            raise InputError(f"{where}: width and height must be whole numbers of pixels, got {shown(size)}")
        params = numbers("fitted_params")
        if params.size < 5:
            raise InputError(f"{where}: fitted_params must hold the camera's parameters, got {params.size}")
        return cls(s_max, g, step, np.stack([ex.reshape(shape), ey.reshape(shape)]), size[0], size[1],
                   tuple(params.tolist()), number("max_error_px"), number("rms_error_px"))


def fit_inverse_model(params: Array, image_size: tuple[int, int], radial_inverse: Callable[[Array], Array],
                      undistort_exact: Callable[[Array, Array], tuple[Array, Array]],
                      forward_error_px: Callable["[InverseModel]", Array], s_max: float, has_grid: bool,
                      tol_px: float = DEFAULT_TOL_PX) -> InverseModel:
    """The coarsest tables whose forward check is within ``tol_px`` (the finest tried when none is).

    ``params`` the camera's parameter vector (``fx, fy, cx, cy, skew`` first); ``radial_inverse(r_d)``
    the exact undistorted radius of the radial part (NaN beyond its fold); ``undistort_exact(u, v)`` the
    exact undistorted normalised coordinates of pixels (NaN where not invertible); ``forward_error_px``
    the forward error (px) of a model at check pixels; ``s_max`` the largest squared distorted radius
    to tabulate; ``has_grid``: the lens has non-radial terms.  The radial table is refined first (on
    its own, to tol/4), then the pixel grid.
    """
    w, h = image_size
    params = np.asarray(params, dtype=float)
    empty = np.zeros((2, 0, 0))
    model: InverseModel | None = None
    for K in RADIAL_NODES:
        r_d = np.sqrt(np.linspace(0.0, s_max, K + 1))
        with np.errstate(invalid="ignore", divide="ignore"):
            g = np.where(r_d > 0, radial_inverse(r_d) / np.where(r_d > 0, r_d, 1.0), 1.0)
        model = InverseModel(s_max, g, 1.0, empty, w, h, tuple(params.tolist()))
        if has_grid:
            break
        err = _finite(forward_error_px(model))
        if err.size and err.max() <= tol_px:
            break
    assert model is not None
    if has_grid:
        # the radial table alone against the exact radial inverse (the grid then takes the rest)
        for K in RADIAL_NODES:
            r_d = np.sqrt(np.linspace(0.0, s_max, K + 1))
            with np.errstate(invalid="ignore", divide="ignore"):
                g = np.where(r_d > 0, radial_inverse(r_d) / np.where(r_d > 0, r_d, 1.0), 1.0)
            mid = np.sqrt(np.linspace(0.5 * s_max / K, s_max * (1 - 0.5 / K), K))
            with np.errstate(invalid="ignore"):
                exact = radial_inverse(mid) / mid
            interp = 0.5 * (g[:-1] + g[1:])
            dev = _finite(np.abs(interp - exact) * mid * max(params[0], params[1]))
            if dev.size and dev.max() <= tol_px / 4:
                break
        for step in GRID_STEPS_PX:
            us = np.arange(-0.5, w - 0.5 + step, step)
            vs = np.arange(-0.5, h - 0.5 + step, step)
            if us.size < 2 or vs.size < 2:
                continue
            uu, vv = np.meshgrid(us, vs)
            xu, yu = undistort_exact(uu.ravel(), vv.ravel())
            base = InverseModel(s_max, g, step, empty, w, h, tuple(params.tolist()))
            xr, yr = base.unproject_components(np.clip(uu.ravel(), -0.5, w - 0.5), np.clip(vv.ravel(), -0.5, h - 0.5))
            e = np.stack([(xu - xr).reshape(uu.shape), (yu - yr).reshape(uu.shape)])
            model = InverseModel(s_max, g, step, e, w, h, tuple(params.tolist()))
            err = _finite(forward_error_px(model))
            if err.size and err.max() <= tol_px:
                break
    err = _finite(forward_error_px(model))
    mx = float(err.max()) if err.size else float("inf")
    rms = float(np.sqrt(np.mean(err ** 2))) if err.size else float("inf")
    return InverseModel(model.s_max, model.radial_g, model.step_px, model.grid_e, w, h, model.fitted_params, mx, rms)


def _finite(a: Array) -> Array:
    a = np.asarray(a, dtype=float).ravel()
    return a[np.isfinite(a)]
