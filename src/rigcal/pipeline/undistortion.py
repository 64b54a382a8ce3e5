"""``rigcal undistort``: the images of a rig, each undistorted with its own camera.

The images are told apart as detect and calibrate tell them (:func:`rigcal.pipeline.images.group_images`):
by the CalLab naming rule (``shot3.left.png``) or by one glob per camera (``--camera NAME=GLOB``); a single
camera's model takes any image.  A camera of the images is the model's camera of the same name, else (the
same count) the one at the same place in the rig.  An image whose camera cannot be told is refused with the
reason, before anything is written.  Every camera's ideal pinhole ``K_new`` (the ``alpha`` framing of
:func:`rigcal.classical.undistortion.new_camera_matrix`) and its maps are made once; the images keep their
file names; ``undistorted.yml`` beside them holds the new cameras in OpenCV's keys (the rig layout of
:mod:`rigcal.io.opencv_yaml` with the rig's ``R_i``, ``T_i``, or the single-camera one), distortion zero.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Mapping, Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from rigcal.camera import CameraModel
from rigcal.camera.remap import remap_image
from rigcal.classical.undistortion import new_camera_matrix, undistortion_source_pixels
from rigcal.errors import InputError
from rigcal.io.opencv_yaml import format_opencv
from rigcal.pipeline.images import collect_images, group_images
from rigcal.result import ModelSet

Array = NDArray[np.float64]
PathArg = str | PathLike[str]

__all__ = ["UndistortJob", "assign_cameras", "undistort_images", "UNDISTORTED_FILE"]

#: the new cameras, written beside the undistorted images
UNDISTORTED_FILE = "undistorted.yml"


@dataclass
class UndistortJob:
    """The images to undistort, each with its camera (an index of the model set), and every camera's
    new matrix ``K_new``."""

    images: list[tuple[Path, int]]
    K_new: dict[int, Array] = field(default_factory=dict)


def assign_cameras(models: ModelSet, paths: Sequence[PathArg], camera_globs: Mapping[str, str] | None = None,
                   camera: str | int | None = None) -> list[tuple[Path, int]]:
    """``(image, camera index)`` of every image (module docstring).  ``camera``: one camera of the model for
    every image (its name or index).  InputError with the reason for an image whose camera cannot be told."""
    if camera is not None:
        if camera_globs:
            raise InputError("one camera for every image and a glob per camera do not go together",
                             option="camera_globs")
        idx = models.camera_index(camera)
        return [(p, idx) for p in collect_images(paths)]
    if camera_globs:
        return _grouped(models, paths, camera_globs)
    groups = group_images(paths)
    if groups.rule == "single":
        if len(models.cameras) != 1:
            raise InputError(f"the images' camera cannot be told (no CalLab names such as shot0.left.png, no glob "
                             f"per camera) and the model has {len(models.cameras)} cameras "
                             f"({', '.join(models.camera_names)}): give a glob per camera, or one camera for every "
                             f"image", option="camera_globs")
        return [(p, 0) for _, row in groups.stations for p in row if p is not None]
    return _match(models, groups)


def _grouped(models: ModelSet, paths: Sequence[PathArg], camera_globs: Mapping[str, str]) -> list[tuple[Path, int]]:
    groups = group_images(paths, camera_globs)
    if groups.ignored:      # detect may leave them out; an undistortion asked for every image given
        shown = ", ".join(p.name for p in groups.ignored[:3]) + (", ..." if len(groups.ignored) > 3 else "")
        raise InputError(f"{len(groups.ignored)} image(s) match no camera's glob ({shown}): their camera cannot be "
                         f"told; add a glob for them or leave them out", option="camera_globs")
    return _match(models, groups)


def _match(models: ModelSet, groups) -> list[tuple[Path, int]]:
    """The images of a grouped set with the model's camera of each group camera: by name, else by place."""
    names = list(groups.camera_names)
    if set(names) <= set(models.camera_names):
        index = [models.camera_names.index(n) for n in names]
    elif len(names) == len(models.cameras):
        index = list(range(len(names)))
    else:
        raise InputError(f"the images are of {len(names)} camera(s) ({', '.join(names)}), the model has "
                         f"{len(models.cameras)} ({', '.join(models.camera_names)}) with other names: name the "
                         "globs after the model's cameras", option="camera_globs")
    return [(p, index[c]) for _, row in groups.stations for c, p in enumerate(row) if p is not None]


def _pinhole(camera: CameraModel, K: Array, name: str) -> CameraModel:
    return CameraModel(camera.width, camera.height, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]),
                       float(K[1, 2]), 0.0, (), {}, name)


def undistort_images(models: ModelSet, paths: Sequence[PathArg], out: PathArg, alpha: float = 0.0,
                     camera_globs: Mapping[str, str] | None = None, camera: str | int | None = None) -> UndistortJob:
    """Undistort every image of ``paths`` with its camera of ``models`` into the folder ``out`` (same file
    names) and write ``out/undistorted.yml`` (module docstring).  An image that cannot be read or does not
    fit its camera stops the job with an InputError naming it (each image is written whole, through a
    temporary file, so no half-written image is left)."""
    job = UndistortJob(assign_cameras(models, paths, camera_globs, camera))
    if not job.images:
        raise InputError("no image given (files, or folders of images)")
    names = [p.name for p, _ in job.images]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise InputError(f"two images are named {dup}: they would overwrite each other in the output folder")
    maps = {}
    for _, c in job.images:
        if c not in maps:
            cam = models.cameras[c]
            job.K_new[c] = new_camera_matrix(cam, alpha)
            maps[c] = undistortion_source_pixels(cam, job.K_new[c])
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for path, c in job.images:
        cam = models.cameras[c]
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise InputError(f"{path}: not an image OpenCV can read")
        if img.shape[:2] != (cam.height, cam.width):
            raise InputError(f"{path}: {img.shape[1]}x{img.shape[0]} pixels, but camera {models.camera_names[c]} is "
                             f"{cam.width}x{cam.height}")
        und = remap_image(img, maps[c])
        target = out / path.name
        tmp = target.with_name(f".{target.name}.tmp{target.suffix}")
        if not cv2.imwrite(str(tmp), und):
            raise InputError(f"{target}: could not be written")
        tmp.replace(target)
    used = sorted(job.K_new)
    cams = [_pinhole(models.cameras[c], job.K_new[c], models.camera_names[c]) for c in used]
    # the rig layout's R_i, T_i relative to the first written camera (p_i = R_i p_0 + T_i)
    T = None if len(used) == 1 else [np.asarray(models.T_cam_cam0[c], float) @
                                     np.linalg.inv(np.asarray(models.T_cam_cam0[used[0]], float)) for c in used]
    text = format_opencv(cams, [models.camera_names[c] for c in used], T)
    tmp = out / f".{UNDISTORTED_FILE}.tmp"
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(out / UNDISTORTED_FILE)
    return job
