"""Read camera models from any file rigcal knows into a :class:`~rigcal.result.ModelSet`.

:func:`load_models` looks at the content (and the extension where the content is ambiguous):

=====================================  ==============================================================
content                                read as
=====================================  ==============================================================
JSON with ``"format": "rigcal.calibration"``  rigcal's calibration (:meth:`ModelSet.from_calibration`)
``%YAML`` first line, or JSON of
``opencv-matrix`` nodes                 OpenCV (:func:`rigcal.io.opencv_yaml.read_opencv`)
a Python dict with ``'lensmodel'``, or
a ``.cameramodel`` file                 mrcal (:func:`rigcal.io.mrcal_model.read_cameramodel`)
YAML with ``cam0:``, ``cam1:`` ...      Kalibr camchain (:func:`rigcal.io.kalibr.read_camchain`)
YAML with ``camera_matrix`` (no tags)
or ``K``/``D`` + ``width``/``height``   ROS camera_info (:func:`rigcal.io.ros_camera_info.read_camera_info`)
a ``.m`` file, or ``fc = [`` /          Bouguet toolbox script, rigcal's or ``Calib_Results.m``
``fc_left = [`` assignments             (:func:`rigcal.io.bouguet.read_bouguet_m`; no code runs)
a ``.mat`` file                         Bouguet toolbox ``Calib_Results.mat`` (:func:`rigcal.io.bouguet.read_bouguet_mat`)
a ``.par`` file                         HH / CalLab camera parameters (:func:`rigcal.io.par.read_par`)
=====================================  ==============================================================

Imported models carry intrinsics and rig extrinsics only (no covariance, except a Bouguet file's
diagonal one from its ``*_error`` fields).  Every failure is a
:class:`~rigcal.errors.FormatError` naming the file and, where known, the line.
"""

from __future__ import annotations

import re
from os import PathLike
from pathlib import Path

import numpy as np

from rigcal.camera import CameraModel
from rigcal.errors import FormatError, InputError
from rigcal.io._yaml import YamlMap, load_yaml
from rigcal.io.bouguet import read_bouguet_m, read_bouguet_mat
from rigcal.io.kalibr import read_camchain
from rigcal.io.mrcal_model import read_cameramodel
from rigcal.io.opencv_yaml import read_opencv
from rigcal.io.par import read_par
from rigcal.io.ros_camera_info import read_camera_info
from rigcal.io.textfile import read_text
from rigcal.jsontext import parse_json
from rigcal.result import Calibration, ModelSet, unreadable_calibration
from rigcal.arguments import check_path

PathArg = str | PathLike[str]

__all__ = ["load_models", "detect_format"]


def _strip_comments(text: str) -> str:
    return "\n".join(ln for ln in text.splitlines() if not ln.lstrip().startswith("#")).strip()


def detect_format(path: PathArg, text: str) -> str:
    """``rigcal``, ``opencv``, ``mrcal``, ``kalibr``, ``ros`` or ``bouguet`` for the file's content."""
    return _sniff(path, text)[0]


#: an assignment ``fc = [`` or ``fc_left = [`` at the start of a line: a Bouguet-toolbox script
_BOUGUET_M = re.compile(r"^\s*fc(?:_left)?\s*=\s*\[", re.MULTILINE)


def _sniff_json(p: Path, body: str):
    """``(format, parsed object)`` of a file that looks like JSON, or None when it is YAML after all
    (``#`` comments, then a flow mapping, which is no JSON)."""
    try:
        d = parse_json(p, body, "camera or calibration file")
    except FormatError:
        if "lensmodel" in body or "distortion_model" in body or "lens_model" in body:
            return "mrcal", None              # a Python-literal .cameramodel under another name
        if not body.startswith(("{", "[")):
            return None
        raise
    if not isinstance(d, dict):
        raise FormatError(p, None, f"a JSON {type(d).__name__}, not an object: no camera model or calibration")
    if d.get("format") == SCENE_TRUTH_FORMAT:
        return "truth", d                     # the ground truth `rigcal simulate` writes (truth.json)
    if d.get("format") == "rigcal.calibration" or ("format" in d and "cameras" in d):
        return "rigcal", d                    # a rigcal file (Calibration.from_dict checks the format)
    if "lensmodel" in d:
        return "mrcal", None
    return "opencv", None


def _sniff(path: PathArg, text: str):
    """``(format, the parsed JSON object or None)``."""
    p = Path(path)
    body = text.lstrip("\ufeff").lstrip()
    if p.suffix.lower() == ".cameramodel":
        return "mrcal", None
    if body.startswith("%YAML"):
        return "opencv", None
    if p.suffix.lower() == ".m" or _BOUGUET_M.search(text):
        return "bouguet", None
    if body.startswith("<"):
        raise FormatError(p, None, "OpenCV XML files are not read by rigcal; convert to YAML or JSON "
                                   "(cv2.FileStorage reads XML and writes .yml)")
    if _strip_comments(body).startswith(("{", "[")):
        fmt = _sniff_json(p, body)
        if fmt is not None:
            return fmt
    tree = load_yaml(p, text)
    if not isinstance(tree, YamlMap):
        raise FormatError(p, None, "not a camera model file rigcal knows (OpenCV, mrcal, Kalibr, ROS, rigcal)")
    if "cam0" in tree and isinstance(tree["cam0"], dict):
        return "kalibr", None
    if any(getattr(v, "tag", "").endswith("opencv-matrix") for v in tree.values()):
        return "opencv", None
    if "camera_matrix" in tree or (("K" in tree or "k" in tree) and "width" in tree):
        return "ros", None
    raise FormatError(p, None, "not a camera model file rigcal knows: no cam0 (Kalibr), camera_matrix (ROS) or "
                               "!!opencv-matrix (OpenCV) entry")


def load_models(path: PathArg, image_size: tuple[int, int] | None = None, extrinsics: PathArg | None = None):
    """The camera models of a file (module docstring for the formats).

    ``image_size`` (w, h) serves OpenCV files without one (the stereo_calib sample's
    ``intrinsics.yml``), ``extrinsics`` the R, T file that goes with such a file.  Every model is
    validated (:func:`rigcal.camera.check_camera`, rigid rig transforms, positive semi-definite
    covariances: :class:`~rigcal.result.ModelSet`); a failure is one :class:`FormatError` naming the file.
    """
    try:
        return _load_models(Path(path), image_size, extrinsics)
    except FormatError:
        raise
    except InputError as e:
        raise FormatError(Path(path), None, str(e)) from None


def _load_models(p: Path, image_size: tuple[int, int] | None, extrinsics: PathArg | None):
    if p.suffix.lower() == ".mat":              # binary: Bouguet's Calib_Results.mat
        if extrinsics is not None:
            raise FormatError(p, None, "an extrinsics file only completes an OpenCV intrinsics file; this is a "
                                       "Bouguet .mat file")
        return read_bouguet_mat(p)
    if p.suffix.lower() == ".par":              # HH / CalLab camera parameters
        if extrinsics is not None:
            raise FormatError(p, None, "an extrinsics file only completes an OpenCV intrinsics file; this is a "
                                       ".par file")
        return _models_of_par(p)
    text = read_text(p)
    fmt, obj = _sniff(p, text)
    if extrinsics is not None and fmt != "opencv":
        raise FormatError(p, None, f"an extrinsics file only completes an OpenCV intrinsics file; this is a {fmt} file")
    if extrinsics is not None and not Path(extrinsics).is_file():
        raise FormatError(Path(extrinsics), None, "no such file")
    if fmt == "rigcal":
        try:
            cal = Calibration.from_dict(obj)
        except InputError as e:             # names the entry (cameras[0].fx) and what is wrong
            raise FormatError(p, None, unreadable_calibration(str(e))) from None
        except (KeyError, TypeError, ValueError, IndexError) as e:
            what = f"missing entry {e}" if isinstance(e, KeyError) else str(e)
            raise FormatError(p, None, f"not a readable rigcal calibration: {what}") from None
        return ModelSet.from_calibration(cal, source=str(p))
    if fmt == "truth":
        return _models_of_truth(p, obj)
    if fmt == "opencv":
        return read_opencv(p, image_size, extrinsics, text=text)
    if fmt == "mrcal":
        return read_cameramodel(p, text)
    if fmt == "kalibr":
        return read_camchain(p, text)
    if fmt == "bouguet":
        return read_bouguet_m(p, text)
    return read_camera_info(p, text)


#: the ``format`` of the ground truth of a simulated scene (``rigcal simulate``'s truth.json)
SCENE_TRUTH_FORMAT = "rigcal.scene-truth"


def _models_of_truth(path: Path, d: dict) -> ModelSet:
    """The true cameras and rig of a simulated scene (``truth.json``: its ``cameras`` in rigcal's camera
    form and ``T_cam_cam0``), e.g. to difference a calibration against its truth; no covariances."""
    try:
        cams = [CameraModel.from_dict(c, where=f"cameras[{k}]") for k, c in enumerate(d["cameras"])]
        Ts = [np.asarray(T, dtype=float) for T in d["T_cam_cam0"]]
        if any(T.shape != (4, 4) for T in Ts) or len(Ts) != len(cams):
            raise ValueError("T_cam_cam0 must hold one 4x4 transform per camera")
    except InputError as e:
        raise FormatError(path, None, f"not a readable scene truth: {e}") from None
    except (KeyError, TypeError, ValueError) as e:
        what = f"missing entry {e}" if isinstance(e, KeyError) else str(e)
        raise FormatError(path, None, f"not a readable scene truth: {what}") from None
    return ModelSet(cameras=cams, camera_names=[c.name for c in cams], T_cam_cam0=Ts, source=str(path),
                    format="truth")


def _models_of_par(path: Path) -> ModelSet:
    """The cameras of an HH ``.par`` file (:func:`rigcal.io.par.read_par`): ``left`` and, for a stereo
    file, ``right`` with ``T_cam1_cam0`` from its R, T; no covariances (the format has none)."""
    par = read_par(path)
    rig = [np.eye(4)]
    if len(par.cameras) > 1:
        if par.T_cam1_cam0 is None:
            raise FormatError(path, None, "two cameras but no R, T between them")
        rig.append(np.asarray(par.T_cam1_cam0, dtype=float))
    return ModelSet(cameras=list(par.cameras), camera_names=[c.name for c in par.cameras], T_cam_cam0=rig,
                    source=str(path), format="par")


def load(path: PathArg) -> "Calibration | ModelSet":
    """Any calibration file rigcal reads: a rigcal JSON result as its :class:`~rigcal.result.Calibration`
    (residuals, stations, hand-eye and all), another tool's camera models (OpenCV YAML/JSON, mrcal
    ``.cameramodel``, Kalibr camchain, ROS camera_info, Bouguet ``.m``/``.mat``) as a
    :class:`~rigcal.result.ModelSet`.

    Raises :class:`rigcal.errors.FormatError` (file, line, reason) for a file it cannot read.
    """
    check_path(path, "load")
    models = load_models(path)
    return models.calibration if models.calibration is not None else models
