"""Camera models: the pinhole pixel map after one of several lens models, with analytic Jacobians.

* :mod:`rigcal.camera.model` — :class:`CameraModel` (project / unproject / undistort / JSON) and
  :func:`check_camera`;
* :mod:`rigcal.camera.lens` — the lens interface and the CalLab polynomial lens;
  :mod:`rigcal.camera.callab` its distortion functions (:func:`distort`, :func:`undistort`, ...);
* :mod:`rigcal.camera.rational`, :mod:`rigcal.camera.kb4`, :mod:`rigcal.camera.omni` — OpenCV's rational
  model, Kannala-Brandt KB4 (fisheye) and the unified omnidirectional model;
* :mod:`rigcal.camera.family` — the models by name (:func:`lens_model`);
* :mod:`rigcal.camera.grid` — regular pixel grids over an image.

Names of this package are re-exported here: ``from rigcal.camera import CameraModel``.
"""

from rigcal.camera.callab import (
                                  DEFAULT_TERMS,
                                  DISTORTION_PARAMS,
                                  DISTORTION_TERMS,
                                  UNDISTORT_CHUNK,
                                  check_terms,
                                  distort,
                                  dx_distort,
                                  params_of_terms,
                                  radial_fold_radius,
                                  radial_slope_radius,
                                  undistort,
)
from rigcal.camera.family import LENS_MODELS, MODEL_NAMES, lens_model, split_model_spec
from rigcal.camera.grid import GRID_EXTENTS, grid_shape, pixel_grid
from rigcal.camera.lens import Lens
from rigcal.camera.model import INVERSE_MIN_SLOPE, MAX_IMAGE_SIDE, PINHOLE_PARAMS, CameraModel, check_camera

__all__ = ["CameraModel", "check_camera", "Lens", "LENS_MODELS", "MODEL_NAMES", "lens_model", "split_model_spec", "DEFAULT_TERMS",
           "DISTORTION_PARAMS", "DISTORTION_TERMS", "PINHOLE_PARAMS", "UNDISTORT_CHUNK", "MAX_IMAGE_SIDE",
           "INVERSE_MIN_SLOPE", "GRID_EXTENTS", "check_terms", "distort", "dx_distort", "params_of_terms",
           "radial_fold_radius", "radial_slope_radius", "undistort", "grid_shape", "pixel_grid"]
