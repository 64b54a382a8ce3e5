"""The camera object: the affine pixel map after a lens model, with projection Jacobians, unprojection,
undistortion of points and images, and JSON.

A :class:`CameraModel` is ``u = fx x_d + skew y_d + cx``, ``v = fy y_d + cy`` (pixel (0, 0) the centre
of the upper-left pixel) after its lens (:attr:`CameraModel.lens`, one of
:data:`rigcal.camera.family.LENS_MODELS`) maps a camera-frame point ``p = (X, Y, Z)`` (x right, y down,
z forward) to the distorted normalised ``(x_d, y_d)``.  The parameter vector is the pinhole
``fx, fy, cx, cy, skew`` then the lens coefficients its ``terms`` switch on, in the lens's order.

>>> cam = CameraModel(640, 480, fx=500.0, fy=500.0, cx=319.5, cy=239.5, terms=("radial3",),
...                   distortion={"k1": -0.1})
>>> uv = cam.project([[0.1, -0.05, 1.0], [0.0, 0.0, 2.0]])
>>> uv.round(3)
array([[369.438, 214.531],
       [319.5  , 239.5  ]])
>>> np.allclose(cam.project(cam.unproject(uv)), uv)
True
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rigcal.camera.callab import distort, radial_slope_radius, undistort
from rigcal.camera.family import MODEL_NAMES, lens_model, split_model_spec
from rigcal.camera.lens import Lens
from rigcal.camera.remap import remap_image
from rigcal.errors import ArgumentTypeError, InputError, shown
from rigcal.geometry import check_shape
from rigcal.inverse_model import DEFAULT_TOL_PX, InverseModel, fit_inverse_model

Array = NDArray[np.float64]

#: the linear (pinhole) intrinsics in their canonical order
PINHOLE_PARAMS: tuple[str, ...] = ("fx", "fy", "cx", "cy", "skew")

# --------------------------------------------------------------------------------------------
# the camera model object
# --------------------------------------------------------------------------------------------

MAX_IMAGE_SIDE = 100_000   # px: larger than any sensor; a bigger value is a typo or a hostile file
#: the inverse model covers the image up to the radius where the radial map's slope falls to this
INVERSE_MIN_SLOPE = 0.25


def check_camera(camera: "CameraModel", where: str = "camera") -> "CameraModel":
    """Return ``camera`` after checking it can be a camera: image size whole numbers in
    1..100000 px, focal lengths finite and positive, principal point, skew and every distortion
    coefficient finite.  The one validator every reader uses (rigcal JSON, OpenCV, mrcal, Kalibr,
    ROS, .par, Bouguet); ``where`` starts the message (``"camera left"``).

    >>> check_camera(CameraModel(width=640, height=480, fx=-5.0, fy=500.0, cx=320.0, cy=240.0))
    Traceback (most recent call last):
    ...
    rigcal.errors.InputError: camera: fx must be a finite positive number of pixels, got -5.0
    """
    for key in ("width", "height"):
        v = getattr(camera, key)
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 < v <= MAX_IMAGE_SIDE:
            raise InputError(f"{where}: {key} must be a whole number of pixels in 1..{MAX_IMAGE_SIDE}, got {v!r}")
    for key in ("fx", "fy"):
        v = getattr(camera, key)
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"{where}: {key} must be a finite positive number of pixels, got {v!r}")
    for key in ("cx", "cy", "skew"):
        if not math.isfinite(getattr(camera, key)):
            raise InputError(f"{where}: {key} must be finite, got {getattr(camera, key)!r}")
    bad = [k for k, v in camera.distortion.items() if not math.isfinite(v)]
    if bad:
        raise InputError(f"{where}: distortion coefficient {bad[0]} must be finite, got {camera.distortion[bad[0]]!r}")
    camera.lens.check_coefficients(camera.distortion, where)
    return camera


def _check_numbers(cam: "CameraModel") -> None:
    """The image size whole numbers >= 1 and the pinhole parameters numbers (ArgumentTypeError names the first
    that is not: ``CameraModel("640", ...)`` would otherwise fail far from here)."""
    for name in ("width", "height"):        # the values (>= 1) are checked by check_camera
        v = getattr(cam, name)
        if isinstance(v, (float, np.floating)) and float(v).is_integer():
            setattr(cam, name, int(v))
        elif isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise ArgumentTypeError(f"CameraModel takes {name} as a whole number of pixels, got {v!r:.40}",
                                    option=name)
    for name in ("fx", "fy", "cx", "cy", "skew"):
        v = getattr(cam, name)
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise ArgumentTypeError(f"CameraModel takes {name} as a number (pixels), got {type(v).__name__} {v!r:.40}",
                                    option=name)
    if not isinstance(cam.distortion, dict):
        raise ArgumentTypeError(f"CameraModel takes distortion as a dict of coefficient name -> value, got "
                                f"{type(cam.distortion).__name__}", option="distortion")


@dataclass
class CameraModel:
    """Intrinsics of one camera: pinhole ``fx, fy, cx, cy, skew``, the lens ``model`` and its ``terms``.

    ``distortion`` maps the lens's coefficient names (``lens.params_order``) to values; coefficients
    not switched on by ``terms`` are zero.  ``terms=None`` takes the model's default terms.
    ``width``/``height`` are the image size in pixels.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    skew: float = 0.0
    terms: tuple[str, ...] | None = None
    distortion: dict[str, float] = field(default_factory=dict)
    name: str = "cam0"
    #: the fitted inverse model (:meth:`fit_inverse_model`), or None
    inverse: InverseModel | None = None
    #: the lens model's name (:data:`rigcal.camera.family.MODEL_NAMES`)
    model: str = "callab"
    #: the lens model's layout, for a model that has one (the splined model's knots)
    lens_config: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        _check_numbers(self)
        name, spec_config = split_model_spec(self.model)
        if name != self.model:
            self.model, self.lens_config = name, {**spec_config, **self.lens_config}
        lens = lens_model(self.model, self.lens_config)
        self.lens_config = dict(lens.config)
        if self.terms is None:
            self.terms = lens.default_terms
        self.terms = lens.check_terms(self.terms)
        on = lens.params_of_terms(self.terms)
        unknown = [p for p in self.distortion if p not in lens.params_order]
        if unknown:
            known = ", ".join(lens.params_order[:12]) + (", ..." if len(lens.params_order) > 12 else "")
            raise InputError(f"distortion coefficient(s) {', '.join(unknown[:6])}{', ...' if len(unknown) > 6 else ''} "
                             f"are not coefficients of the {self.model} model ({known})")
        nonzero = [p for p in set(self.distortion) - set(on) if self.distortion[p] != 0.0]
        if nonzero:
            raise InputError(f"distortion coefficient(s) {nonzero} given but their term is not enabled")
        self.distortion = {p: float(self.distortion.get(p, 0.0)) for p in on}

    @property
    def lens(self) -> Lens:
        """The lens model object (:mod:`rigcal.camera.lens`)."""
        return lens_model(self.model, self.lens_config)

    @property
    def coefficient_names(self) -> tuple[str, ...]:
        """The lens coefficients switched on by :attr:`terms`, in the lens's order."""
        return tuple(self.distortion)

    # ----- parameter vector -----
    @property
    def param_names(self) -> tuple[str, ...]:
        """Names of the parameter vector: the pinhole parameters then the enabled coefficients."""
        return PINHOLE_PARAMS + tuple(self.distortion)

    @property
    def params(self) -> Array:
        """Parameter vector in the order of :attr:`param_names`."""
        return np.array([self.fx, self.fy, self.cx, self.cy, self.skew] + list(self.distortion.values()))

    def with_params(self, params: ArrayLike) -> "CameraModel":
        """A copy of this model with the parameter vector replaced."""
        params = np.asarray(params, dtype=float)
        names = self.param_names
        if params.shape != (len(names),):
            raise InputError(f"with_params: expected {len(names)} parameters, got shape {params.shape}")
        d = dict(zip(names, params.tolist()))
        # new parameters: an inverse model fitted to the old ones no longer applies
        return dataclasses.replace(self, fx=d["fx"], fy=d["fy"], cx=d["cx"], cy=d["cy"], skew=d["skew"],
                                   distortion={p: d[p] for p in self.distortion}, inverse=None)

    @property
    def K(self) -> Array:
        """3x3 camera matrix ``[[fx, skew, cx], [0, fy, cy], [0, 0, 1]]``."""
        return np.array([[self.fx, self.skew, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def image_size(self) -> tuple[int, int]:
        return (self.width, self.height)

    # ----- projection -----
    def project(self, p_cam: ArrayLike) -> Array:
        """Pixels ``(..., 2)`` of points ``p_cam`` (..., 3) in the camera frame; points the lens cannot image
        give NaN (pinhole-based models: Z <= 0).

        >>> cam = CameraModel(640, 480, 500.0, 500.0, 319.5, 239.5, terms=())
        >>> cam.project([[0.1, -0.1, 1.0], [1.0, 0.0, -1.0]])
        array([[369.5, 189.5],
               [  nan,   nan]])
        >>> cam.project(np.zeros((5, 2)))
        Traceback (most recent call last):
        ...
        rigcal.errors.InputError: project: points must have shape (..., 3), got (5, 2)
        """
        return self._dx_project(check_shape(p_cam, (3,), "points", "project"), jacobians=False)[0]

    def dx_project(self, p_cam: ArrayLike, jacobians: bool = True
                   ) -> tuple[Array, Array | None, Array | None]:
        """Projection of camera-frame points ``p_cam`` (..., 3) and its Jacobians.

        Returns ``(uv, J_p, J_theta)``: ``uv`` (..., 2); ``J_p = d uv / d p_cam`` (..., 2, 3);
        ``J_theta = d uv / d params`` (..., 2, P) in the order of :attr:`param_names`.
        With ``A = [[fx, skew], [0, fy]]``: ``J_p = A J_xy J_n`` where ``J_n = d (X/Z, Y/Z) / d p``, and
        the distortion columns of ``J_theta`` are ``A J_c``.  Points with Z <= 0 give NaN.
        ``jacobians=False`` returns ``(uv, None, None)``.

        >>> cam = CameraModel(640, 480, 500.0, 500.0, 319.5, 239.5, terms=())
        >>> uv, J_p, J_theta = cam.dx_project([0.0, 0.0, 2.0])
        >>> J_p                                    # d u / d X = fx / Z
        array([[250.,   0.,  -0.],
               [  0., 250.,  -0.]])
        >>> J_theta.shape, cam.param_names
        ((2, 5), ('fx', 'fy', 'cx', 'cy', 'skew'))
        """
        return self._dx_project(check_shape(p_cam, (3,), "points", "dx_project"), jacobians)

    def project_components(self, X: Array, Y: Array, Z: Array, jacobians: bool = True) -> tuple:
        """:meth:`dx_project` on points given as component arrays ``X, Y, Z`` (one shape, any).

        Returns ``(u, v, J_p, J_theta)``: the pixel components; ``J_p = ((du/dX, du/dY, du/dZ),
        (dv/dX, dv/dY, dv/dZ))``; ``J_theta`` a list over :attr:`param_names` of ``(du/d theta,
        dv/d theta)`` pairs, where a derivative that is the same for every point (0 or 1) is a float.
        Without ``jacobians``, ``J_p`` and ``J_theta`` are None.  Component arrays keep every derivative
        contiguous, for callers that lay the Jacobians out their own way (the bundle adjustment's
        view-padded normal equations); points with Z <= 0 give NaN.
        """
        xd, yd, J_l, Jc = self.lens.project(X, Y, Z, self.distortion, tuple(self.distortion), jacobians)
        fx, fy, sk = self.fx, self.fy, self.skew
        u = fx * xd + sk * yd + self.cx
        v = fy * yd + self.cy
        if not jacobians:
            return u, v, None, None
        # A @ J_lens with A = [[fx, skew], [0, fy]], written out per point component
        if sk == 0.0:
            J_p = (tuple(fx * j for j in J_l[0]), tuple(fy * j for j in J_l[1]))
            J_dist = [(fx * cx_, fy * cy_) for cx_, cy_ in Jc]
        else:
            J_p = (tuple(fx * a + sk * b for a, b in zip(*J_l)), tuple(fy * j for j in J_l[1]))
            J_dist = [(fx * cx_ + sk * cy_, fy * cy_) for cx_, cy_ in Jc]
        J_theta: list[tuple] = [(xd, 0.0), (0.0, yd), (1.0, 0.0), (0.0, 1.0), (yd, 0.0)] + J_dist
        return u, v, J_p, J_theta

    def _dx_project(self, p: Array, jacobians: bool) -> tuple[Array, Array | None, Array | None]:
        """:meth:`dx_project` on a checked float array ``p`` (..., 3)."""
        u, v, J_c, J_th = self.project_components(p[..., 0], p[..., 1], p[..., 2], jacobians)
        uv = np.empty(p.shape[:-1] + (2,))
        uv[..., 0] = u
        uv[..., 1] = v
        if not jacobians:
            return uv, None, None
        J_p = np.empty(p.shape[:-1] + (2, 3))
        for i in range(2):
            for j in range(3):
                J_p[..., i, j] = J_c[i][j]
        J_theta = np.empty(p.shape[:-1] + (2, len(J_th)))
        for k, (du, dv) in enumerate(J_th):
            J_theta[..., 0, k] = du
            J_theta[..., 1, k] = dv
        return uv, J_p, J_theta

    def normalised_from_pixels(self, uv: ArrayLike) -> Array:
        """Distorted normalised coordinates ``(x_d, y_d)`` (..., 2) of pixels ``uv`` (..., 2): the inverse affine map.

        >>> CameraModel(640, 480, 500.0, 500.0, 319.5, 239.5).normalised_from_pixels([369.5, 189.5])
        array([ 0.1, -0.1])
        """
        uv = check_shape(uv, (2,), "pixels", "normalised_from_pixels")
        yd = (uv[..., 1] - self.cy) / self.fy
        xd = (uv[..., 0] - self.cx - self.skew * yd) / self.fx
        return np.stack([xd, yd], axis=-1)

    def unproject(self, uv: ArrayLike, inverse_model: bool = False, normalize: bool = False) -> Array:
        """Rays ``(..., 3)`` in the camera frame, with z = 1, through pixels ``uv`` (..., 2); unit rays with
        ``normalize=True`` (the only form for directions 90 degrees or more off axis, which a wide lens
        sees: their z = 1 ray is NaN).

        Iterative undistortion (:func:`undistort`, to about 1e-7 px); NaN where it does not converge.
        ``inverse_model=True`` back-projects in closed form with the fitted inverse model
        (:attr:`inverse`, accurate to its ``max_error_px``; NaN beyond its fitted radius).

        >>> cam = CameraModel(640, 480, 500.0, 500.0, 319.5, 239.5, terms=("radial3",), distortion={"k1": -0.1})
        >>> cam.unproject([[319.5, 239.5]])
        array([[0., 0., 1.]])
        >>> cam.unproject(np.zeros((5, 3)))
        Traceback (most recent call last):
        ...
        rigcal.errors.InputError: unproject: pixels must have shape (..., 2), got (5, 3)
        """
        uv = check_shape(uv, (2,), "pixels", "unproject")
        ray = np.empty(uv.shape[:-1] + (3,))
        if inverse_model:
            x, y = self.unproject_components(uv[..., 0].ravel(), uv[..., 1].ravel())
            ray[..., 0], ray[..., 1] = x.reshape(uv.shape[:-1]), y.reshape(uv.shape[:-1])
            ray[..., 2] = 1.0
        elif self.model == "callab":
            ray[..., :2] = undistort(self.normalised_from_pixels(uv), self.distortion)[0]
            ray[..., 2] = 1.0
        else:
            xyd = self.normalised_from_pixels(uv)
            X, Y, Z = self.lens.unproject(xyd[..., 0].ravel(), xyd[..., 1].ravel(), self.distortion)
            for i, comp in enumerate((X, Y, Z)):
                ray[..., i] = comp.reshape(uv.shape[:-1])
            if not normalize:
                with np.errstate(invalid="ignore", divide="ignore"):
                    ray /= np.where(ray[..., 2:] > 0, ray[..., 2:], np.nan)
            return ray
        if normalize:
            ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
        return ray

    def unproject_components(self, u: Array, v: Array) -> tuple[Array, Array]:
        """Undistorted normalised ``(x, y)`` (1-D) of pixel components ``u, v`` by the inverse model (closed form).

        Raises :class:`InputError` when the camera has no inverse model or one fitted to other parameters."""
        inv = self.inverse
        if inv is None:
            raise InputError(f"camera {self.name}: no inverse model (fit one at calibration time)")
        if self.model != "callab":
            raise InputError(f"camera {self.name}: the inverse model is for the callab model, not {self.model}")
        inv.check_fits(self.params, f"camera {self.name}")
        return inv.unproject_components(u, v)

    def fit_inverse_model(self, tol_px: float = DEFAULT_TOL_PX) -> "CameraModel":
        """This camera with :attr:`inverse` fitted over the whole image (:mod:`rigcal.inverse_model`).

        The tables are filled from the exact undistortion; the forward check (``|project(unproject(uv))
        - uv|``) runs on a grid of 257 x 257 pixels offset from the tables' nodes, plus the image border.
        Read ``inverse.max_error_px`` for what was reached (the finest tables when ``tol_px`` is not).
        Only the callab model has one (InputError otherwise: the others unproject by iteration)."""
        if self.model != "callab":
            raise InputError(f"camera {self.name}: the inverse model is fitted for the callab model only; "
                             f"the {self.model} model unprojects by iteration")
        w, h = self.width, self.height
        corners = self.normalised_from_pixels([[-0.5, -0.5], [w - 0.5, -0.5], [-0.5, h - 0.5], [w - 0.5, h - 0.5]])
        s_max = float(np.max(np.sum(corners ** 2, axis=1))) * (1.0 + 1e-9)
        radial = {k: self.distortion[k] for k in ("k1", "k2", "k3") if k in self.distortion}
        # the model stops where the radial map flattens (slope d r_d / d r_u below INVERSE_MIN_SLOPE, before
        # its fold): there one pixel spans many undistorted ones and no calibration constrains the lens
        r_slope = radial_slope_radius(radial, INVERSE_MIN_SLOPE)
        if np.isfinite(r_slope):
            r_d = float(distort([[r_slope, 0.0]], radial)[0, 0])
            s_max = min(s_max, r_d * r_d)

        def radial_inverse(r_d: Array) -> Array:
            xy, _ = undistort(np.stack([r_d, np.zeros_like(r_d)], axis=-1), radial)
            return xy[:, 0]

        def undistort_exact(u: Array, v: Array) -> tuple[Array, Array]:
            xy, _ = undistort(self.normalised_from_pixels(np.stack([u, v], axis=-1)), self.distortion)
            return xy[:, 0], xy[:, 1]

        n = 257
        t = (np.arange(n) + 0.37) / n
        uc, vc = np.meshgrid(-0.5 + t * w, -0.5 + t * h)
        edge = np.linspace(0.0, 1.0, 4 * n)
        uc = np.concatenate([uc.ravel(), -0.5 + edge * w, -0.5 + edge * w, np.full(4 * n, -0.5), np.full(4 * n, w - 0.5)])
        vc = np.concatenate([vc.ravel(), np.full(4 * n, -0.5), np.full(4 * n, h - 0.5), -0.5 + edge * h, -0.5 + edge * h])
        uv_check = np.stack([uc, vc], axis=-1)

        def forward_error_px(model: InverseModel) -> Array:
            x, y = model.unproject_components(uc, vc)
            back = self.project(np.stack([x, y, np.ones_like(x)], axis=-1))
            return np.linalg.norm(back - uv_check, axis=1)

        has_grid = any(t.startswith(("decentering", "thinprism")) for t in self.terms) and any(
            self.distortion.get(k, 0.0) != 0.0 for k in ("p1", "p2", "p3", "s1", "s2", "s3", "s4"))
        model = fit_inverse_model(self.params, (w, h), radial_inverse, undistort_exact, forward_error_px, s_max,
                                  has_grid, tol_px)
        return dataclasses.replace(self, inverse=model)

    def undistort_points(self, uv: ArrayLike) -> Array:
        """Pixels (..., 2) of an ideal (distortion-free) camera with the same ``K`` seeing the rays of ``uv`` (..., 2).

        >>> cam = CameraModel(640, 480, 500.0, 500.0, 319.5, 239.5, terms=("radial3",), distortion={"k1": -0.1})
        >>> cam.undistort_points(cam.project([0.2, 0.1, 1.0])).round(9)
        array([419.5, 289.5])
        """
        uv = check_shape(uv, (2,), "pixels", "undistort_points")
        ray = self.unproject(uv)
        x, y = ray[..., 0], ray[..., 1]
        return np.stack([self.fx * x + self.skew * y + self.cx, self.fy * y + self.cy], axis=-1)

    def undistort_image(self, image: NDArray, interpolation: int | None = None) -> NDArray:
        """Resample ``image`` (h, w) or (h, w, channels) into the ideal pinhole camera with this ``K``
        (:func:`rigcal.camera.remap.remap_image`: OpenCV's fixed-point grid, as cv2.undistort)."""

        image = np.asarray(image)
        if image.ndim not in (2, 3):
            raise InputError(f"undistort_image: image must have shape (h, w) or (h, w, channels), got {image.shape}")
        h, w = image.shape[:2]
        vv, uu = np.mgrid[0:h, 0:w].astype(float)
        yd = (vv - self.cy) / self.fy
        xd = (uu - self.cx - self.skew * yd) / self.fx
        if self.model == "callab":
            xyd = distort(np.stack([xd, yd], -1), self.distortion)
            src = np.stack([self.fx * xyd[..., 0] + self.skew * xyd[..., 1] + self.cx,
                            self.fy * xyd[..., 1] + self.cy], axis=-1)
        else:
            src = self.project(np.stack([xd, yd, np.ones_like(xd)], -1))
        return remap_image(image, src, interpolation)

    # ----- serialisation -----
    def to_dict(self) -> dict:
        d = {"name": self.name, "model": self.model, "width": int(self.width), "height": int(self.height),
             "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy, "skew": self.skew,
             "terms": list(self.terms), "distortion": dict(self.distortion)}
        if self.lens_config:
            d["config"] = dict(self.lens_config)
        if self.inverse is not None:
            d["inverse_model"] = self.inverse.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: Mapping, where: str | None = None) -> "CameraModel":
        """The camera of :meth:`to_dict`'s mapping; anything malformed raises :class:`InputError` naming the
        entry (``where``, default ``camera NAME``): a missing or non-numeric parameter, a size that is no
        whole number, a model other than ``callab``, an unknown term, a coefficient that is not a number
        or belongs to no term.  Values are then checked by :func:`check_camera`."""
        if not isinstance(d, Mapping):
            raise InputError(f"{where or 'camera'}: a JSON {type(d).__name__}, not an object")
        where = where or f"camera {d.get('name', '')!s}"
        for key in ("width", "height", "fx", "fy", "cx", "cy"):
            if key not in d:
                raise InputError(f"{where}: {key} is missing")
        for key in ("width", "height"):         # a fractional or boolean size is no image size
            v = d[key]
            if isinstance(v, bool) or not (isinstance(v, int) or (isinstance(v, float) and v.is_integer())):
                raise InputError(f"{where}: {key} must be a whole number of pixels, got {shown(v)}")
        for key in ("fx", "fy", "cx", "cy", "skew"):
            if key in d and (isinstance(d[key], bool) or not isinstance(d[key], (int, float))):
                raise InputError(f"{where}: {key} must be a number, got {shown(d[key])}")
        model = d.get("model", "callab")
        if model not in MODEL_NAMES:
            raise InputError(f"{where}: model {shown(model)} is not a camera model rigcal knows "
                             f"({', '.join(MODEL_NAMES)})")
        config = d.get("config", {})
        if not isinstance(config, Mapping):
            raise InputError(f"{where}: config must be an object, got {shown(config)}")
        try:
            lens = lens_model(model, config)
        except InputError as e:
            raise InputError(f"{where}: config: {e}") from None
        terms = d.get("terms", lens.default_terms)
        if not isinstance(terms, (list, tuple)) or not all(isinstance(t, str) for t in terms):
            raise InputError(f"{where}: terms must be a list of names, got {shown(terms)}")
        unknown = [t for t in terms if t not in lens.terms_table]
        if unknown:
            raise InputError(f"{where}: terms: {shown(unknown[0])} is not a distortion term of the {model} model "
                             f"({', '.join(lens.terms_table)})")
        missing = [t for t in lens.required_terms if t not in terms]
        if missing:
            raise InputError(f"{where}: terms: the {model} model needs the term {missing[0]}")
        dist = d.get("distortion", {})
        if not isinstance(dist, Mapping):
            raise InputError(f"{where}: distortion must be an object of coefficients, got {shown(dist)}")
        allowed = {p for t in terms for p in lens.terms_table[t]}
        for k, v in dist.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise InputError(f"{where}: distortion {k} must be a number, got {shown(v)}")
            if k not in allowed:
                raise InputError(f"{where}: distortion {k} is a coefficient of none of the terms "
                                 f"{', '.join(terms) or '(none)'}")
        name = d.get("name", "cam0")
        if not isinstance(name, str):
            raise InputError(f"{where}: name must be a string, got {shown(name)}")
        inverse = d.get("inverse_model")
        return cls(width=int(d["width"]), height=int(d["height"]), fx=float(d["fx"]), fy=float(d["fy"]),
                   cx=float(d["cx"]), cy=float(d["cy"]), skew=float(d.get("skew", 0.0)),
                   terms=tuple(terms), distortion={k: float(v) for k, v in dist.items()}, name=name, model=model,
                   lens_config=dict(config),
                   inverse=None if inverse is None else InverseModel.from_dict(inverse, f"{where}: inverse_model"))
