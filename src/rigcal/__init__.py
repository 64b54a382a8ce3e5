"""rigcal: calibrate cameras, camera rigs and hand-eye systems, then measure with them.

The public API is the names below (``rigcal.__all__``); everything else is reached through its
package (``rigcal.geometry``, ``rigcal.io``, ``rigcal.analysis``, ...) and the modules whose names
start with ``_`` are private.  A typical session::

    import rigcal

    data = rigcal.read_dataset("sim/")                       # CalLab .pts files -> Dataset
    cal = rigcal.calibrate(data, rigcal.Stage1Options(terms=("radial3", "radial5")))
    print(cal.cameras[0].K, cal.camera_std(0), cal.solver.termination)
    cal.save_json("result.json")

Reading: :func:`read_dataset` (``.pts`` files or folders -> :class:`Dataset`), :func:`detect_images`
(images -> a detection report whose ``dataset`` is a :class:`Dataset`, in memory), :func:`load` (any
calibration file rigcal reads -> :class:`Calibration` or :class:`ModelSet`), :func:`simulate_scene`
(a synthetic :class:`Dataset` with its ground truth).

Estimating: :func:`calibrate` (Stage 1: intrinsics, rig extrinsics and station poses of a
:class:`Dataset`, with :class:`Stage1Options`), :func:`calibrate_handeye` (Stages 2 and 3 on a
:class:`Calibration` -> :class:`HandEyeResult`).

Using the result: :func:`projection_std` (projection uncertainty), :func:`diff_models` (the
difference of two models of one camera), :func:`export` (OpenCV, mrcal, Kalibr, ROS files).

Types: :class:`Dataset`, :class:`Station`, :class:`View` (the observations), :class:`CameraModel`,
:class:`Calibration`, :class:`HandEyeResult`, :class:`ModelSet` (the results), :class:`Stage1Options`,
:class:`HandEyeOptions`; every error rigcal raises on purpose is a :class:`RigcalError`.

Conventions (docs/conventions.md): ``T_a_b`` maps points of frame b into frame a; pixel (0, 0) is the
centre of the upper-left pixel; lengths in the target's units; angles in radians.
"""

from rigcal._version import __version__
from rigcal.analysis.diff import diff_models
from rigcal.analysis.uncertainty import projection_std
from rigcal.calib.stage1 import Stage1Options
from rigcal.calib.stage1 import calibrate_stage1 as calibrate
from rigcal.camera import CameraModel
from rigcal.dataset import Dataset, Station, View
from rigcal.errors import RigcalError
from rigcal.handeye.calibrate import HandEyeOptions, calibrate_handeye
from rigcal.io.exporters import export_model as export
from rigcal.io.importers import load
from rigcal.pipeline.detection import detect_images
from rigcal.pipeline.jobs import read_dataset
from rigcal.result import Calibration, HandEyeResult, ModelSet
from rigcal.simulate import simulate_scene

__all__ = [
    # reading
    "read_dataset", "detect_images", "load", "simulate_scene",
    # estimating
    "calibrate", "calibrate_handeye",
    # using the result
    "projection_std", "diff_models", "export",
    # types
    "Dataset", "Station", "View", "CameraModel", "Calibration", "HandEyeResult", "ModelSet", "Stage1Options",
    "HandEyeOptions", "RigcalError",
    "__version__",
]
