"""OpenCV's rational lens model (``CALIB_RATIONAL_MODEL``): a ratio of radial polynomials.

With ``x = X/Z, y = Y/Z``, ``s = r^2 = x^2 + y^2`` (OpenCV's calib3d documentation, "Camera Calibration
and 3D Reconstruction")::

    R   = (1 + k1 s + k2 s^2 + k3 s^3) / (1 + k4 s + k5 s^2 + k6 s^3)
    x_d = x R + 2 p1 x y + p2 (s + 2 x^2) + s1 s + s2 s^2
    y_d = y R + p1 (s + 2 y^2) + 2 p2 x y + s3 s + s4 s^2

so OpenCV's distortion vector ``(k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4)`` is this model exactly
(tauX, tauY = 0).  The decentering and thin-prism parts are CalLab's (:mod:`rigcal.camera.callab`).

>>> from rigcal.camera import CameraModel
>>> cam = CameraModel(640, 480, 500.0, 500.0, 319.5, 239.5, model="rational",
...                   distortion={"k1": -0.3, "k4": 0.1})
>>> cam.terms
('radial3', 'radial5', 'radial7', 'rational2', 'rational4', 'rational6', 'decentering2')
>>> bool(np.allclose(cam.project(cam.unproject(cam.project([0.3, -0.2, 1.0]))), cam.project([0.3, -0.2, 1.0])))
True
"""

from __future__ import annotations

import numpy as np

from rigcal.camera.callab import _distortion_components
from rigcal.camera.inversion import newton_invert_2d
from rigcal.camera.lens import Lens, chain_normalisation, unit_rays

_TANGENTIAL = ("p1", "p2", "s1", "s2", "s3", "s4")


class RationalLens(Lens):
    """OpenCV's rational model (module docstring)."""

    name = "rational"
    title = "pinhole + OpenCV rational distortion (k1..k6, p1, p2, thin prism s1..s4)"
    terms_table = {"radial3": ("k1",), "radial5": ("k2",), "radial7": ("k3",), "rational2": ("k4",),
                   "rational4": ("k5",), "rational6": ("k6",), "decentering2": ("p1", "p2"),
                   "thinprism2": ("s1", "s3"), "thinprism4": ("s2", "s4")}
    params_order = ("k1", "k2", "k3", "k4", "k5", "k6", "p1", "p2", "s1", "s2", "s3", "s4")
    #: OpenCV's CALIB_RATIONAL_MODEL: 8 coefficients
    default_terms = ("radial3", "radial5", "radial7", "rational2", "rational4", "rational6", "decentering2")
    term_prerequisites = {"radial5": "radial3", "radial7": "radial5", "rational4": "rational2",
                          "rational6": "rational4"}
    term_tiers = (("radial3", "radial5", "radial7", "rational2", "rational4", "rational6", "decentering2"),
                  ("thinprism2", "thinprism4"))
    auto_start = ("radial3", "rational2")
    #: started from a CalLab fit: the rational model with no denominator is CalLab's polynomial, and from
    #: zero distortion its numerator and denominator (alike to first order) can run off together
    seed_model = "callab"

    def coefficients_fitted_to(self, X, Y, Z, xd, yd, params: tuple[str, ...] | None = None) -> dict[str, float]:
        """The coefficients (of ``params``, default all) whose model maps the camera-frame points
        ``(X, Y, Z)`` closest to the normalised image points ``(xd, yd)``: the model multiplied out,
        ``x_d (1 + k4 s + k5 s^2 + k6 s^3) = x (1 + k1 s + k2 s^2 + k3 s^3) + t(x, y)`` (``s = |x|^2``, ``t``
        the decentering and thin-prism displacement, whose product with the denominator is left out), is
        linear in them: least squares."""
        X, Y, Z = (np.asarray(a, float).ravel() for a in (X, Y, Z))
        xd, yd = np.asarray(xd, float).ravel(), np.asarray(yd, float).ravel()
        fit = tuple(p for p in (params or self.params_order) if p in self.params_order)
        out = {p: 0.0 for p in self.params_order}
        ok = np.isfinite(X) & np.isfinite(Y) & (Z > 0) & np.isfinite(xd) & np.isfinite(yd)
        if not fit or ok.sum() < len(fit):
            return out
        x, y, xd, yd = X[ok] / Z[ok], Y[ok] / Z[ok], xd[ok], yd[ok]
        s = x * x + y * y
        tang = tuple(p for p in fit if p in _TANGENTIAL)
        _, _, _, _, _, _, Jt = _distortion_components(x, y, {}, tang, True)
        cols = []
        for p in fit:
            if p in ("k1", "k2", "k3"):
                i = int(p[1])
                cols.append((x * s ** i, y * s ** i))
            elif p in ("k4", "k5", "k6"):
                i = int(p[1]) - 3
                cols.append((-xd * s ** i, -yd * s ** i))
            else:
                cols.append(tuple(np.broadcast_to(j, x.shape) for j in Jt[tang.index(p)]))
        A = np.concatenate([np.stack([c[0] for c in cols], axis=1), np.stack([c[1] for c in cols], axis=1)])
        b = np.concatenate([xd - x, yd - y])
        c, *_ = np.linalg.lstsq(A, b, rcond=None)
        out.update({p: float(v) for p, v in zip(fit, c) if np.isfinite(v)})
        return out
        x0, y0, _, Jc = self.project(X[ok], Y[ok], Z[ok], {}, fit, True)
        A = np.concatenate([np.stack([np.broadcast_to(j[0], x0.shape) for j in Jc], axis=1),
                            np.stack([np.broadcast_to(j[1], y0.shape) for j in Jc], axis=1)])
        b = np.concatenate([xd[ok] - x0, yd[ok] - y0])
        c, *_ = np.linalg.lstsq(A, b, rcond=None)
        out.update({p: float(v) for p, v in zip(fit, c) if np.isfinite(v)})
        return out

    def _components(self, x, y, coeffs, params, jacobians):
        """``(x_d, y_d, j00, j01, j10, j11, J_c)`` of normalised ``(x, y)``: the rational radial part here,
        the decentering and thin-prism parts by the CalLab code."""
        tang = {k: v for k, v in coeffs.items() if k in _TANGENTIAL}
        tparams = tuple(p for p in params if p in _TANGENTIAL)
        xd, yd, j00, j01, j10, j11, Jt = _distortion_components(x, y, tang, tparams, jacobians)
        k = [float(coeffs.get(f"k{i}", 0.0)) for i in range(1, 7)]
        s = x * x + y * y
        num = 1.0 + s * (k[0] + s * (k[1] + s * k[2]))
        den = 1.0 + s * (k[3] + s * (k[4] + s * k[5]))
        R = num / den
        xd = xd + x * (R - 1.0)
        yd = yd + y * (R - 1.0)
        if not jacobians:
            return xd, yd, None, None, None, None, None
        dnum = k[0] + s * (2 * k[1] + 3 * s * k[2])
        dden = k[3] + s * (2 * k[4] + 3 * s * k[5])
        dR = (dnum - R * dden) / den                      # d R / d s
        j00 = j00 + (R - 1.0) + 2 * x * x * dR
        j11 = j11 + (R - 1.0) + 2 * y * y * dR
        cross = 2 * x * y * dR
        j01 = j01 + cross
        j10 = j10 + cross
        powers = {"k1": s, "k2": s * s, "k3": s * s * s}
        Jc = []
        it = iter(Jt)
        for p in params:
            if p in _TANGENTIAL:
                Jc.append(next(it))
            elif p in powers:                             # d R / d k_i = s^i / den
                g = powers[p] / den
                Jc.append((x * g, y * g))
            else:                                         # d R / d k_(3+i) = -R s^i / den
                g = -R * powers[f"k{int(p[1]) - 3}"] / den
                Jc.append((x * g, y * g))
        return xd, yd, j00, j01, j10, j11, Jc

    def project(self, X, Y, Z, coeffs, params, jacobians):
        inv_z = 1.0 / np.where(Z <= 0, np.nan, Z)
        x = X * inv_z
        y = Y * inv_z
        xd, yd, j00, j01, j10, j11, Jc = self._components(x, y, coeffs, params, jacobians)
        if not jacobians:
            return xd, yd, None, None
        return xd, yd, chain_normalisation(x, y, inv_z, j00, j01, j10, j11), Jc

    def unproject(self, xd, yd, coeffs):
        x, y = newton_invert_2d(lambda a, b: self._components(a, b, coeffs, (), True)[:6], xd, yd)
        return unit_rays(x, y, np.ones_like(x))


RATIONAL = RationalLens()
