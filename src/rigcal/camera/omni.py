"""The unified (omnidirectional) camera model with radial-tangential distortion: Kalibr's ``omni`` camera
with ``radtan`` distortion (Mei & Rives, "Single view point omnidirectional camera calibration from
planar grids", ICRA 2007; Geyer & Daniilidis 2000).

The point is projected onto the unit sphere, then from a centre ``xi`` behind the sphere's centre onto
the normalised plane, then distorted by the radial-tangential polynomial (CalLab's radial3, radial5 and
decentering2 terms, which are Kalibr's ``[k1, k2, r1, r2]``)::

    m = (X, Y) / (Z + xi |p|)
    (x_d, y_d) = radtan(m; k1, k2, p1, p2)

and ``u = fx x_d + skew y_d + cx``, ``v = fy y_d + cy`` (Kalibr: ``[xi, fu, fv, pu, pv]``, no skew).
``xi = 0`` is the pinhole; points with ``Z + xi |p| <= 0`` have no image.  ``xi`` must be > -1: a
fisheye fits ``xi > 1``, a mirror ``0..1``, and a narrow lens may fit a small negative ``xi`` (a
pincushion-like profile; its field then ends at ``acos(-xi)`` off axis).

>>> from rigcal.camera import CameraModel
>>> cam = CameraModel(1000, 1000, 250.0, 250.0, 499.5, 499.5, model="omni", distortion={"xi": 1.2, "k1": -0.05})
>>> cam.terms
('mirror', 'radial3', 'radial5', 'decentering2')
>>> ray = cam.unproject(cam.project([[0.5, -0.3, -0.1]]), normalize=True)
>>> (ray * np.linalg.norm([0.5, -0.3, -0.1])).round(9)
array([[ 0.5, -0.3, -0.1]])
"""

from __future__ import annotations

import numpy as np

from rigcal.camera.callab import _distortion_components, undistort
from rigcal.camera.lens import Lens
from rigcal.errors import InputError

_RADTAN = ("k1", "k2", "p1", "p2")


class OmniLens(Lens):
    """The unified model with radial-tangential distortion (module docstring)."""

    name = "omni"
    title = "unified omnidirectional model (Mei), radial-tangential distortion (Kalibr omni-radtan)"
    terms_table = {"mirror": ("xi",), "radial3": ("k1",), "radial5": ("k2",), "decentering2": ("p1", "p2")}
    params_order = ("xi", "k1", "k2", "p1", "p2")
    default_terms = ("mirror", "radial3", "radial5", "decentering2")
    required_terms = ("mirror",)
    term_prerequisites = {"radial5": "radial3"}
    auto_start = ("mirror", "radial3")
    wide = True

    def base_coefficients(self) -> dict[str, float]:
        return {"xi": 1.0}

    def check_coefficients(self, coeffs, where):
        xi = coeffs.get("xi", 0.0)
        if not xi > -1:
            raise InputError(f"{where}: omni's xi must be > -1, got {xi!r}")

    def project(self, X, Y, Z, coeffs, params, jacobians):
        xi = float(coeffs.get("xi", 0.0))
        n = np.sqrt(X * X + Y * Y + Z * Z)
        d = Z + xi * n
        inv_d = 1.0 / np.where(d <= 0, np.nan, d)
        mx = X * inv_d
        my = Y * inv_d
        radtan = {k: v for k, v in coeffs.items() if k in _RADTAN}
        rparams = tuple(p for p in params if p in _RADTAN)
        xd, yd, j00, j01, j10, j11, Jr = _distortion_components(mx, my, radtan, rparams, jacobians)
        if not jacobians:
            return xd, yd, None, None
        # d m / d p: dm_x/dX = 1/d - mx xi X/(n d), dm_x/dY = -mx xi Y/(n d), dm_x/dZ = -mx (1 + xi Z/n)/d
        inv_n = 1.0 / n
        qx = xi * X * inv_n * inv_d
        qy = xi * Y * inv_n * inv_d
        qz = (1.0 + xi * Z * inv_n) * inv_d
        m = ((inv_d - mx * qx, -mx * qy, -mx * qz), (-my * qx, inv_d - my * qy, -my * qz))
        J_p = tuple(tuple(ja * m[0][c] + jb * m[1][c] for c in range(3)) for ja, jb in ((j00, j01), (j10, j11)))
        it = iter(Jr)
        Jc = []
        for p in params:
            if p == "xi":                                   # d m / d xi = -m n / d
                dmx, dmy = -mx * n * inv_d, -my * n * inv_d
                Jc.append((j00 * dmx + j01 * dmy, j10 * dmx + j11 * dmy))
            else:
                Jc.append(next(it))
        return xd, yd, J_p, Jc

    def unproject(self, xd, yd, coeffs):
        xi = float(coeffs.get("xi", 0.0))
        radtan = {k: v for k, v in coeffs.items() if k in _RADTAN}
        m, _ = undistort(np.stack([xd, yd], axis=-1), radtan)
        mx, my = m[..., 0], m[..., 1]
        r2 = mx * mx + my * my
        disc = 1.0 + (1.0 - xi * xi) * r2
        with np.errstate(invalid="ignore"):
            factor = (xi + np.sqrt(np.where(disc >= 0, disc, np.nan))) / (r2 + 1.0)
        return factor * mx, factor * my, factor - xi


OMNI = OmniLens()
