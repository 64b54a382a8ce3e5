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

import importlib

from rigcal._version import __version__

#: public name -> (module, attribute): imported on first use (PEP 562), so that ``import rigcal`` and
#: the command line's start-up load only what a command needs (issue 12: ``rigcal --help`` and a small
#: calibrate do not import the detectors, the exporters or the analysis)
_PUBLIC = {
    "diff_models": ("rigcal.analysis.diff", "diff_models"),
    "projection_std": ("rigcal.analysis.uncertainty", "projection_std"),
    "Stage1Options": ("rigcal.calib.stage1", "Stage1Options"),
    "calibrate": ("rigcal.calib.stage1", "calibrate_stage1"),
    "CameraModel": ("rigcal.camera", "CameraModel"),
    "Dataset": ("rigcal.dataset", "Dataset"),
    "Station": ("rigcal.dataset", "Station"),
    "View": ("rigcal.dataset", "View"),
    "RigcalError": ("rigcal.errors", "RigcalError"),
    "HandEyeOptions": ("rigcal.handeye.calibrate", "HandEyeOptions"),
    "calibrate_handeye": ("rigcal.handeye.calibrate", "calibrate_handeye"),
    "export": ("rigcal.io.exporters", "export_model"),
    "load": ("rigcal.io.importers", "load"),
    "detect_images": ("rigcal.pipeline.detection", "detect_images"),
    "read_dataset": ("rigcal.pipeline.jobs", "read_dataset"),
    "Calibration": ("rigcal.result", "Calibration"),
    "HandEyeResult": ("rigcal.result", "HandEyeResult"),
    "ModelSet": ("rigcal.result", "ModelSet"),
    "simulate_scene": ("rigcal.simulate", "simulate_scene"),
}


def __getattr__(name: str):
    """The public names of :data:`__all__`, imported from their modules on first access."""
    try:
        module, attr = _PUBLIC[name]
    except KeyError:
        raise AttributeError(f"module 'rigcal' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value              # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))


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
