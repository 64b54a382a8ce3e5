"""OpenCV's distortion-coefficient vector and rigcal's camera model made from it (private).

OpenCV defines the vector ``(k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4, tauX, tauY)``; mrcal's
``LENSMODEL_OPENCV*``, ROS's ``plumb_bob`` / ``rational_polynomial`` and Kalibr's ``radtan`` are
prefixes of it (or its k1, k2, p1, p2), and rigcal's k1..k3, p1, p2, s1..s4 are the same
coefficients (:mod:`rigcal.camera`).  The readers of those formats build their models here.
"""

from __future__ import annotations

from os import PathLike

import numpy as np
from numpy.typing import NDArray

from rigcal.camera import DISTORTION_TERMS, CameraModel
from rigcal.errors import FormatError

PathArg = str | PathLike[str]
Array = NDArray[np.float64]

__all__ = ["OPENCV_COEFFS", "OPENCV_ORDER", "camera_from_opencv", "camera_from_coefficients"]

#: rigcal coefficients OpenCV's distortion vector holds
OPENCV_COEFFS: tuple[str, ...] = ("k1", "k2", "k3", "p1", "p2", "s1", "s2", "s3", "s4")
#: OpenCV's 14 coefficients in its order (k4..k6, tauX, tauY have no rigcal counterpart)
OPENCV_ORDER: tuple[str, ...] = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4",
                                 "tauX", "tauY")
_RIGCAL_OF_OPENCV = {"k1": "k1", "k2": "k2", "p1": "p1", "p2": "p2", "k3": "k3",
                     "s1": "s1", "s2": "s2", "s3": "s3", "s4": "s4"}


def camera_from_opencv(K: Array, D: Array | None, width: int, height: int, name: str, path: PathArg,
                       line_K: int | None = None, line_D: int | None = None,
                       what: str = "distortion coefficients") -> CameraModel:
    """rigcal's model of an OpenCV ``(K, D)``; FormatError for what rigcal cannot represent."""
    K = np.asarray(K, dtype=float).reshape(3, 3)
    if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or abs(K[2, 2] - 1.0) > 1e-12:
        raise FormatError(path, line_K, f"camera matrix {K.tolist()} is not [[fx, s, cx], [0, fy, cy], [0, 0, 1]]")
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise FormatError(path, line_K, f"focal lengths must be positive, found fx {K[0, 0]}, fy {K[1, 1]}")
    coeffs = np.zeros(14)
    if D is not None:
        D = np.asarray(D, dtype=float).ravel()
        if D.size not in (0, 4, 5, 8, 12, 14):
            raise FormatError(path, line_D, f"{what}: OpenCV has 4, 5, 8, 12 or 14 coefficients, found {D.size}")
        coeffs[:D.size] = D
    c = dict(zip(OPENCV_ORDER, coeffs.tolist()))
    if c["k4"] or c["k5"] or c["k6"]:
        raise FormatError(path, line_D, f"{what}: the rational model (k4 {c['k4']}, k5 {c['k5']}, k6 {c['k6']}) "
                                        f"has no rigcal equivalent")
    if c["tauX"] or c["tauY"]:
        raise FormatError(path, line_D, f"{what}: the tilted-sensor model (tauX {c['tauX']}, tauY {c['tauY']}) "
                                        f"has no rigcal equivalent")
    dist = {_RIGCAL_OF_OPENCV[k]: v for k, v in c.items() if k in _RIGCAL_OF_OPENCV}
    return camera_from_coefficients(width, height, K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1], dist, name)


def camera_from_coefficients(width: int, height: int, fx: float, fy: float, cx: float, cy: float, skew: float,
                             dist: dict[str, float], name: str) -> CameraModel:
    """A CameraModel whose terms are those with a nonzero coefficient in ``dist`` (rigcal names)."""
    terms = tuple(t for t, ps in DISTORTION_TERMS.items() if any(dist.get(p, 0.0) != 0.0 for p in ps))
    return CameraModel(width=int(width), height=int(height), fx=float(fx), fy=float(fy), cx=float(cx),
                       cy=float(cy), skew=float(skew), terms=terms,
                       distortion={p: float(dist.get(p, 0.0)) for t in terms for p in DISTORTION_TERMS[t]},
                       name=str(name))
