"""Kannala-Brandt fisheye model with four coefficients (KB4), as OpenCV's ``cv2.fisheye`` and Kalibr's
``pinhole-equi`` (Kannala & Brandt, "A generic camera model and calibration method for conventional,
wide-angle, and fish-eye lenses", PAMI 2006).

With ``rho = sqrt(X^2 + Y^2)`` and the angle off the optical axis ``theta = atan2(rho, Z)``::

    theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)
    (x_d, y_d) = theta_d (X, Y) / rho                 ((X/Z, Y/Z) on the axis, rho = 0)

then the pixel ``u = fx x_d + skew y_d + cx``, ``v = fy y_d + cy``.  OpenCV's fisheye skew ``alpha`` is
``skew / fx`` (its ``u = fx (x_d + alpha y_d) + cx``).  Unlike the pinhole models, points behind the
camera's plane (``Z <= 0``, theta >= 90 degrees) project: the model covers theta up to where
``theta_d`` stops growing (or 180 degrees).  OpenCV's own fisheye functions take ``theta = atan(rho/Z)``
and so stop at 90 degrees.

>>> from rigcal.camera import CameraModel
>>> cam = CameraModel(1000, 1000, 300.0, 300.0, 499.5, 499.5, model="kb4",
...                   distortion={"k1": -0.01, "k2": 0.002})
>>> uv = cam.project([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])          # 90 degrees off axis, on the axis
>>> uv.round(3)
array([[964.849, 499.5  ],
       [499.5  , 499.5  ]])
>>> cam.unproject(uv, normalize=True).round(12)
array([[1., 0., 0.],
       [0., 0., 1.]])
"""

from __future__ import annotations

import numpy as np

from rigcal.camera.lens import Lens

#: on-axis points (rho below this fraction of |p|) take the limit of theta_d / rho
_AXIS = 1e-12


class KB4Lens(Lens):
    """Kannala-Brandt KB4 (module docstring)."""

    name = "kb4"
    title = "Kannala-Brandt fisheye, 4 coefficients (OpenCV fisheye, Kalibr pinhole-equi)"
    terms_table = {"theta3": ("k1",), "theta5": ("k2",), "theta7": ("k3",), "theta9": ("k4",)}
    params_order = ("k1", "k2", "k3", "k4")
    default_terms = ("theta3", "theta5", "theta7", "theta9")
    term_prerequisites = {"theta5": "theta3", "theta7": "theta5", "theta9": "theta7"}
    auto_start = ("theta3", "theta5")
    wide = True

    @staticmethod
    def _k(coeffs):
        return [float(coeffs.get(f"k{i}", 0.0)) for i in range(1, 5)]

    def project(self, X, Y, Z, coeffs, params, jacobians):
        k1, k2, k3, k4 = self._k(coeffs)
        rho2 = X * X + Y * Y
        rho = np.sqrt(rho2)
        n2 = rho2 + Z * Z
        theta = np.arctan2(rho, Z)
        t2 = theta * theta
        poly = 1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))
        theta_d = theta * poly
        axis = rho <= _AXIS * np.sqrt(n2)
        safe_rho = np.where(axis, 1.0, rho)
        # g = theta_d / rho; on the axis its limit 1/Z (Z > 0); behind the camera on the axis: no image
        g = np.where(axis, 1.0 / np.where(Z > 0, Z, np.nan), theta_d / safe_rho)
        xd = g * X
        yd = g * Y
        if not jacobians:
            return xd, yd, None, None
        dpoly = 1.0 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))   # d theta_d / d theta
        inv_n2 = 1.0 / n2
        # dg/dX = a X, dg/dY = a Y with a = theta_d' Z / (rho^2 n^2) - theta_d / rho^3; on the axis
        # (Z > 0) its limit 2 (k1 - 1/3) / Z^3
        a = np.where(axis, 2.0 * (k1 - 1.0 / 3.0) / (Z * Z * Z),
                     dpoly * Z * inv_n2 / (safe_rho * safe_rho) - theta_d / (safe_rho * safe_rho * safe_rho))
        dgz = -dpoly * inv_n2                                  # X dg/dZ = -X theta_d' / n^2
        J_p = ((g + a * X * X, a * X * Y, X * dgz), (a * X * Y, g + a * Y * Y, Y * dgz))
        Jc = []
        for p in params:                                       # d theta_d / d k_i = theta^(2i+1)
            i = int(p[1])
            # on the axis theta^(2i+1)/rho -> 0 (i >= 1)
            h = np.where(axis, 0.0, theta ** (2 * i + 1) / safe_rho)
            Jc.append((h * X, h * Y))
        return xd, yd, J_p, Jc

    def theta_of(self, theta_d, coeffs, max_iterations: int = 50):
        """Angles theta (0 <= theta < pi) with ``theta (1 + k1 theta^2 + ...) = theta_d``, by Newton from
        theta_d; NaN where it does not converge or lands where theta_d no longer grows."""
        k1, k2, k3, k4 = self._k(coeffs)
        th = np.minimum(np.asarray(theta_d, dtype=float).copy(), 3.0)
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            for _ in range(max_iterations):
                t2 = th * th
                f = th * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - theta_d
                df = 1.0 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
                step = f / df
                th = th - step
                if not np.any(np.abs(step) > 1e-15):
                    break
            t2 = th * th
            f = th * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - theta_d
            df = 1.0 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
            ok = (np.abs(f) < 1e-12) & (df > 0) & (th >= 0) & (th < np.pi)
        return np.where(ok, th, np.nan)

    def unproject(self, xd, yd, coeffs):
        theta_d = np.hypot(xd, yd)
        theta = self.theta_of(theta_d, coeffs)
        s = np.where(theta_d > 0, np.sin(theta) / np.where(theta_d > 0, theta_d, 1.0), 1.0)
        return s * xd, s * yd, np.cos(theta)


KB4 = KB4Lens()
