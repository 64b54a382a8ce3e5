"""Reference results shipped with the bundled OpenCV stereo set, read from the files beside it.

* ``reference/left_intrinsics.yml`` — OpenCV's ``calibration`` sample on the 13 left images
  (``CALIB_FIX_ASPECT_RATIO``, 5-coefficient model k1 k2 p1 p2 k3): camera matrix, distortion,
  average reprojection error.  Read with ``cv2.FileStorage`` (OpenCV's own reader of its format).
* ``reference/bouguet_example5/{left,right}_summary.txt`` — Bouguet's Camera Calibration Toolbox,
  stereo example 5 (the same images): the camera matrices.
* Bouguet's published stereo translation after joint optimisation (``T``, mm, with its uncertainty),
  transcribed in ``SOURCE.md`` from the toolbox's example page; it is not in a data file, so it is
  given here with that citation.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from rigcal.data import opencv_left_right_path
from rigcal.errors import FormatError

Array = NDArray[np.float64]

#: Bouguet toolbox, stereo example 5, after joint optimisation (SOURCE.md): X_right = R X_left + T
BOUGUET_STEREO_T_MM = np.array([-99.80198, 1.12443, 0.05041])
#: the toolbox's printed ± of T (about three standard deviations, as the toolbox documents its uncertainties)
BOUGUET_STEREO_T_STD_MM = np.array([0.142, 0.11352, 0.49773])


@dataclass
class OpenCVReference:
    K: Array
    distortion: Array          # k1 k2 p1 p2 k3
    rms: float                 # avg_reprojection_error (px)
    flags: int


def opencv_left_reference(folder: Path | None = None) -> OpenCVReference:
    """OpenCV's sample calibration of the left camera (``reference/left_intrinsics.yml``)."""
    import cv2  # OpenCV's own reader for its own file; only the demo and tests ask for the reference

    path = (folder or opencv_left_right_path()) / "reference" / "left_intrinsics.yml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        raise FormatError(path, None, "cv2.FileStorage cannot read the file")
    try:
        return OpenCVReference(fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat().ravel(),
                               float(fs.getNode("avg_reprojection_error").real()), int(fs.getNode("flags").real()))
    finally:
        fs.release()


def bouguet_camera_matrix(camera: str, folder: Path | None = None) -> Array:
    """Bouguet's camera matrix of ``camera`` ("left" or "right") from its summary file."""
    path = (folder or opencv_left_right_path()) / "reference" / "bouguet_example5" / f"{camera}_summary.txt"
    text = path.read_text()
    m = re.search(r"intrinsics:\s*\[(.*?)\]\s*\]", text, re.S)
    if m is None:
        raise FormatError(path, None, "no 'intrinsics:' matrix")
    numbers = [float(x) for x in re.findall(r"[-+]?\d+\.?\d*(?:[eE][-+]?\d+)?", m.group(1))]
    if len(numbers) != 9:
        raise FormatError(path, None, f"the intrinsics matrix has {len(numbers)} numbers, not 9")
    return np.array(numbers).reshape(3, 3)
