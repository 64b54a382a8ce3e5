"""The lens-model interface every camera model of rigcal shares, and the CalLab polynomial lens behind it.

A camera is the affine pixel map ``u = fx x_d + skew y_d + cx``, ``v = fy y_d + cy``
(:class:`rigcal.camera.CameraModel`) after a *lens*: a map from a point ``p = (X, Y, Z)`` in the camera
frame (x right, y down, z forward) to its distorted normalised coordinates ``(x_d, y_d)``.  A lens
says:

* which *terms* it has (named groups of coefficients, switched on per camera) and the coefficients'
  canonical order;
* :meth:`Lens.project`: ``(x_d, y_d)`` of component arrays ``X, Y, Z`` with the Jacobians
  ``d (x_d, y_d) / d p`` and ``d (x_d, y_d) / d c`` for the coefficients ``c`` switched on;
* :meth:`Lens.unproject`: the unit ray of ``(x_d, y_d)``, NaN where the inversion fails (a fold, a
  region the model does not cover, no convergence);
* :meth:`Lens.check_coefficients`: the coefficients' bounds (omni: ``xi > -1``);
* ``wide``: the lens can see 90 degrees and more off axis, so Zhang's homographies cannot initialise it
  (:func:`rigcal.calib.init.initialise` then searches the focal length over the unprojection of the
  lens with its :meth:`Lens.base_coefficients`).

Points a lens cannot image give NaN (the pinhole-based models: ``Z <= 0``).  The lenses are stateless
(the splined one carries its knot layout, :attr:`Lens.config`); :func:`rigcal.camera.family.lens_model`
returns the one for a name.
"""

from __future__ import annotations

from typing import Iterable, Mapping

import numpy as np
from numpy.typing import NDArray

from rigcal.camera.callab import (
    DEFAULT_TERMS,
    DISTORTION_PARAMS,
    DISTORTION_TERMS,
    _distortion_components,
    check_terms,
    undistort,
)
from rigcal.errors import InputError

Array = NDArray[np.float64]

#: ``(d x_d / d (X, Y, Z), d y_d / d (X, Y, Z))``: the lens Jacobian by point components
PointJacobian = tuple[tuple, tuple]


class Lens:
    """Base of the lens models (module docstring).  Subclasses set the class attributes and implement
    :meth:`project` and :meth:`unproject`."""

    #: the model's name in rigcal JSON (``"model"``) and on the command line (``--model``)
    name: str = ""
    #: one line for help texts and reports
    title: str = ""
    #: term -> the coefficients it switches on
    terms_table: dict[str, tuple[str, ...]] = {}
    #: every coefficient, in canonical order (the camera's parameter vector follows it)
    params_order: tuple[str, ...] = ()
    default_terms: tuple[str, ...] = ()
    #: terms the model cannot do without (omni's mirror parameter xi)
    required_terms: tuple[str, ...] = ()
    #: term -> the lower-order term it extends: the automatic choice of terms
    #: (:mod:`rigcal.calib.term_choice`) tries it only once that one is in, and drops that one only after it
    term_prerequisites: dict[str, str] = {}
    #: the automatic choice's tiers, most common corrections first (empty: one tier of every term); a term
    #: of a later tier is added only when cross-validation confirms it (:mod:`rigcal.calib.term_choice`)
    term_tiers: tuple[tuple[str, ...], ...] = ()
    #: the terms the automatic choice starts from (None: :attr:`default_terms`); a model whose default
    #: holds nearly aliased terms (the rational model's numerator and denominator) starts smaller
    auto_start: tuple[str, ...] | None = None

    @property
    def auto_start_terms(self) -> tuple[str, ...]:
        """The automatic choice's first terms (:attr:`auto_start`, else the default terms)."""
        return self.check_terms(self.default_terms if self.auto_start is None else self.auto_start)
    #: True when the lens sees 90 degrees and more off axis (initialised by unprojection, not Zhang)
    wide: bool = False
    #: a simpler model whose Stage 1 fit starts this one's (None: the model starts from its own
    #: initialisation); such a lens implements ``coefficients_fitted_to(X, Y, Z, xd, yd)``
    seed_model: str | None = None

    @property
    def config(self) -> dict:
        """The model's fixed layout (the splined model's knots); empty for the others."""
        return {}

    def tier_of(self, term: str) -> int:
        """The automatic choice's tier of ``term`` (0 the first; :attr:`term_tiers`)."""
        for i, tier in enumerate(self.term_tiers):
            if term in tier:
                return i
        return 0

    def check_terms(self, terms: Iterable[str]) -> tuple[str, ...]:
        """``terms`` validated and in canonical order (duplicates removed); the required ones added."""
        terms = [t.strip() for t in terms if t.strip()]
        unknown = [t for t in terms if t not in self.terms_table]
        if unknown:
            raise InputError(f"unknown distortion term(s) {', '.join(unknown)} of the {self.name} model; "
                             f"known: {', '.join(self.terms_table)}")
        return tuple(t for t in self.terms_table if t in terms or t in self.required_terms)

    def params_of_terms(self, terms: Iterable[str]) -> tuple[str, ...]:
        """Coefficient names switched on by ``terms``, in canonical order."""
        on = {p for t in self.check_terms(terms) for p in self.terms_table[t]}
        return tuple(p for p in self.params_order if p in on)

    def base_coefficients(self) -> dict[str, float]:
        """The coefficients of the undistorted base model the initialisation starts from (zeros)."""
        return {}

    def check_coefficients(self, coeffs: Mapping[str, float], where: str) -> None:
        """Raise :class:`InputError` when a coefficient is outside the model's bounds."""

    def project(self, X: Array, Y: Array, Z: Array, coeffs: Mapping[str, float], params: tuple[str, ...],
                jacobians: bool) -> tuple[Array, Array, PointJacobian | None, list | None]:
        """``(x_d, y_d, J_p, J_c)`` of camera-frame points given as component arrays.

        ``J_p = ((dx_d/dX, dx_d/dY, dx_d/dZ), (dy_d/dX, dy_d/dY, dy_d/dZ))``; ``J_c`` a list over ``params``
        of ``(dx_d/dc, dy_d/dc)``.  Both None without ``jacobians``.  Points the lens cannot image: NaN."""
        raise NotImplementedError

    def unproject(self, xd: Array, yd: Array, coeffs: Mapping[str, float]) -> tuple[Array, Array, Array]:
        """The unit ray ``(X, Y, Z)`` through distorted normalised coordinates ``(x_d, y_d)`` (1-D arrays),
        NaN where the inversion fails."""
        raise NotImplementedError


def chain_normalisation(x: Array, y: Array, inv_z: Array, j00: Array, j01: Array, j10: Array, j11: Array
                        ) -> PointJacobian:
    """``J_xy @ J_n`` written out: the Jacobian by ``p`` of a distortion of ``(x, y) = (X/Z, Y/Z)`` whose
    Jacobian by ``(x, y)`` is ``[[j00, j01], [j10, j11]]`` (``J_n = [[1/Z, 0, -x/Z], [0, 1/Z, -y/Z]]``)."""
    return ((j00 * inv_z, j01 * inv_z, -(j00 * x + j01 * y) * inv_z),
            (j10 * inv_z, j11 * inv_z, -(j10 * x + j11 * y) * inv_z))


def unit_rays(x: Array, y: Array, z: Array) -> tuple[Array, Array, Array]:
    """``(x, y, z) / |(x, y, z)|`` on component arrays."""
    n = np.sqrt(x * x + y * y + z * z)
    return x / n, y / n, z / n



class CallabLens(Lens):
    """CalLab's pinhole with polynomial distortion (:mod:`rigcal.camera.callab`): radial 3rd/5th/7th,
    decentering 2nd/4th and thin-prism 2nd/4th order terms of the normalised ``(X/Z, Y/Z)``."""

    name = "callab"
    title = "pinhole + CalLab polynomial distortion (radial, decentering, thin prism)"
    terms_table = DISTORTION_TERMS
    params_order = DISTORTION_PARAMS
    default_terms = DEFAULT_TERMS
    term_prerequisites = {"radial5": "radial3", "radial7": "radial5", "decentering4": "decentering2"}
    # Brown-Conrady's terms (OpenCV's and Bouguet's five coefficients) first; CalLab's finer corrections
    # after: decentering2 and thinprism2 together hold a sensor tilt, which the principal point and the
    # poses absorb to second order (docs/model-check.md), so they are told apart only by small effects
    term_tiers = (("radial3", "radial5", "radial7", "decentering2"), ("decentering4", "thinprism2", "thinprism4"))

    def check_terms(self, terms: Iterable[str]) -> tuple[str, ...]:
        return check_terms(terms)                 # with the CalLab rule: decentering4 needs decentering2

    def project(self, X, Y, Z, coeffs, params, jacobians):
        inv_z = 1.0 / np.where(Z <= 0, np.nan, Z)
        x = X * inv_z
        y = Y * inv_z
        xd, yd, j00, j01, j10, j11, Jc = _distortion_components(x, y, coeffs, params, jacobians)
        if not jacobians:
            return xd, yd, None, None
        return xd, yd, chain_normalisation(x, y, inv_z, j00, j01, j10, j11), Jc

    def unproject(self, xd, yd, coeffs):
        xy, _ = undistort(np.stack([xd, yd], axis=-1), coeffs)
        return unit_rays(xy[..., 0], xy[..., 1], np.ones_like(xd))


CALLAB = CallabLens()
