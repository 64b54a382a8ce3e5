"""OpenCV's distortion-coefficient vectors and rigcal's camera models made from them (private).

OpenCV defines the vector ``(k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4, tauX, tauY)``; mrcal's
``LENSMODEL_OPENCV*``, ROS's ``plumb_bob`` / ``rational_polynomial`` and Kalibr's ``radtan`` are
prefixes of it (or its k1, k2, p1, p2), and rigcal's k1..k3, p1, p2, s1..s4 are the same
coefficients (:mod:`rigcal.camera`): a vector with k4..k6 zero is rigcal's ``callab`` model, one with
any of them nonzero the ``rational`` model.  OpenCV's fisheye vector ``(k1, k2, k3, k4)`` (ROS's
``equidistant``, Kalibr's ``equidistant``) is the ``kb4`` model.  The readers of those formats build
their models here, the writers take the vectors from here.
"""

from __future__ import annotations

from os import PathLike

import numpy as np
from numpy.typing import NDArray

from rigcal.camera import DISTORTION_TERMS, CameraModel
from rigcal.errors import FormatError, InputError

PathArg = str | PathLike[str]
Array = NDArray[np.float64]

__all__ = ["OPENCV_COEFFS", "OPENCV_ORDER", "RATIONAL_COEFFS", "KB4_COEFFS", "camera_from_opencv",
           "camera_from_fisheye", "camera_from_coefficients", "opencv_vector"]

#: rigcal's rational-model coefficients OpenCV's vector holds (all of them)
RATIONAL_COEFFS: tuple[str, ...] = ("k1", "k2", "k3", "k4", "k5", "k6", "p1", "p2", "s1", "s2", "s3", "s4")
#: OpenCV fisheye's vector, rigcal's kb4 coefficients in the same order
KB4_COEFFS: tuple[str, ...] = ("k1", "k2", "k3", "k4")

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
    if c["tauX"] or c["tauY"]:
        raise FormatError(path, line_D, f"{what}: the tilted-sensor model (tauX {c['tauX']}, tauY {c['tauY']}) "
                                        f"has no rigcal equivalent")
    if c["k4"] or c["k5"] or c["k6"]:
        # the rational model: every coefficient of the vector read, terms by the vector's length
        n = D.size if D is not None else 0
        terms = ("radial3", "radial5", "decentering2", "radial7", "rational2", "rational4", "rational6")
        if n >= 12:
            terms += ("thinprism2", "thinprism4")
        return CameraModel(int(width), int(height), float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]),
                           float(K[0, 1]), terms, {k: c[k] for k in RATIONAL_COEFFS if k in
                                                   ("k1", "k2", "k3", "k4", "k5", "k6", "p1", "p2") or n >= 12},
                           str(name), model="rational")
    dist = {_RIGCAL_OF_OPENCV[k]: v for k, v in c.items() if k in _RIGCAL_OF_OPENCV}
    return camera_from_coefficients(width, height, K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1], dist, name)


def camera_from_fisheye(K: Array, D: Array | None, width: int, height: int, name: str, path: PathArg,
                        line_K: int | None = None, line_D: int | None = None,
                        what: str = "distortion coefficients") -> CameraModel:
    """rigcal's kb4 model of an OpenCV fisheye ``(K, D)``: ``D = (k1, k2, k3, k4)``; the skew
    ``alpha`` is ``K[0, 1] / fx`` in OpenCV's convention, rigcal's skew is ``K[0, 1]`` itself."""
    K = np.asarray(K, dtype=float).reshape(3, 3)
    if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or abs(K[2, 2] - 1.0) > 1e-12:
        raise FormatError(path, line_K, f"camera matrix {K.tolist()} is not [[fx, s, cx], [0, fy, cy], [0, 0, 1]]")
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise FormatError(path, line_K, f"focal lengths must be positive, found fx {K[0, 0]}, fy {K[1, 1]}")
    D = np.zeros(4) if D is None else np.asarray(D, dtype=float).ravel()
    if D.size not in (0, 4):
        raise FormatError(path, line_D, f"{what}: the fisheye (equidistant) model has 4 coefficients "
                                        f"k1..k4, found {D.size}")
    D = np.zeros(4) if D.size == 0 else D
    return CameraModel(int(width), int(height), float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]),
                       float(K[0, 1]), None, dict(zip(KB4_COEFFS, D.tolist())), str(name), model="kb4")


def opencv_vector(camera: CameraModel, held: str) -> tuple[str, list[float]]:
    """``(kind, vector)`` of ``camera`` for a format that holds ``held`` coefficients of OpenCV's vector
    (``"opencv"``: all 12; ``"ros"``: 8): ``("opencv", [k1, k2, p1, p2, k3 (, k4, k5, k6 (, s1..s4))])``
    for the callab and rational models -- 5 coefficients, 8 with k4..k6, 12 with thin prism -- and
    ``("fisheye", [k1, k2, k3, k4])`` for kb4.  InputError for another model or a coefficient the
    vector does not hold (p3)."""
    d = camera.distortion
    if camera.model == "kb4":
        return "fisheye", [float(d.get(k, 0.0)) for k in KB4_COEFFS]
    if camera.model not in ("callab", "rational"):
        raise InputError(f"camera {camera.name!r}: the {camera.model} model has no OpenCV distortion vector")
    bad = [p for p in d if p not in RATIONAL_COEFFS and d[p] != 0.0]
    if bad:
        raise InputError(f"camera {camera.name!r}: {', '.join(bad)} cannot be written as OpenCV coefficients")
    g = lambda k: float(d.get(k, 0.0))  # noqa: E731
    vec = [g("k1"), g("k2"), g("p1"), g("p2"), g("k3")]
    prism = any(t in camera.terms for t in ("thinprism2", "thinprism4"))
    if camera.model == "rational" or prism:
        vec += [g("k4"), g("k5"), g("k6")]
    if prism:
        vec += [g("s1"), g("s2"), g("s3"), g("s4")]
    return "opencv", vec


def camera_from_coefficients(width: int, height: int, fx: float, fy: float, cx: float, cy: float, skew: float,
                             dist: dict[str, float], name: str) -> CameraModel:
    """A CameraModel whose terms are those with a nonzero coefficient in ``dist`` (rigcal names)."""
    terms = tuple(t for t, ps in DISTORTION_TERMS.items() if any(dist.get(p, 0.0) != 0.0 for p in ps))
    return CameraModel(width=int(width), height=int(height), fx=float(fx), fy=float(fy), cx=float(cx),
                       cy=float(cy), skew=float(skew), terms=terms,
                       distortion={p: float(dist.get(p, 0.0)) for t in terms for p in DISTORTION_TERMS[t]},
                       name=str(name))
