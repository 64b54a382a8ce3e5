"""Image input for detection: read a file as grayscale, and the intensity conversions detectors need.

* :func:`load_image` reads a file with ``cv2.imdecode(..., IMREAD_GRAYSCALE | IMREAD_ANYDEPTH |
  IMREAD_IGNORE_ORIENTATION)``: the same gray image as ``cv2.imread(path, IMREAD_GRAYSCALE)``
  (the decoder's own colour -> gray conversion, which differs from ``cv2.cvtColor`` by one grey
  level in about half the pixels of a colour PNG — enough to change which ArUco markers OpenCV
  finds), but 16-bit files keep their precision and no EXIF rotation is applied (calibration
  wants the sensor's pixel frame, identical for every image of a camera). It returns ``uint8``
  for 8-bit files and ``uint16`` for 16-bit files (``float32`` for floating-point files).
* :func:`as_gray` does the same for an array already in memory (BGR, BGRA, 1-channel, any of
  uint8 / uint16 / float).
* :func:`to_uint8` maps any gray image to the 8-bit image OpenCV's detectors require: uint8 is
  used as is; other depths are stretched linearly between robust low/high percentiles (a
  12-bit camera stored in 16 bits would otherwise be nearly black after ``/257``).
* :func:`to_float` gives the float32 image the subpixel refinements work on, at the file's full
  precision (``cv2.cornerSubPix`` accepts 8-bit or 32-bit float images, see its documentation:
  https://docs.opencv.org/4.x/dd/d1a/group__imgproc__feature.html).
"""

from __future__ import annotations

import os
import re
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np
from numpy.typing import NDArray

from rigcal.detect.errors import DetectionError
from rigcal.errors import InputError

#: what the JPEG decoder says when it fills damaged data with made-up pixels (the image decodes, but
#: its points would come from invented grey): such a file is refused like an undecodable one
_DAMAGED = re.compile(r"Corrupt JPEG data|Premature end of JPEG")
#: OpenCV's own log lines ("[ WARN:0@16.7] global grfmt_png.cpp:792 ..."): its log level governs them
_OPENCV_LOG = re.compile(r"\[\s*(WARN|INFO|DEBUG|ERROR|FATAL|VERBOSE)\b")


@contextmanager
def native_stderr_captured() -> Iterator[list[str]]:
    """The lines the image codecs (libpng, libjpeg, libtiff) print on the process's stderr while the
    block runs, kept off the user's terminal and returned (filled in when the block ends).

    The codecs write to file descriptor 2 directly, past Python and OpenCV's log level; rigcal promises
    one line per problem on stderr, so their warnings ("libpng warning: iCCP: known incorrect sRGB
    profile", harmless) are collected here and the ones that matter become the reason of rigcal's own
    message (:func:`load_image`).  Without a file descriptor 2 nothing is captured.
    """
    lines: list[str] = []
    try:
        saved = os.dup(2)
    except OSError:
        yield lines
        return
    with tempfile.TemporaryFile() as tmp:
        try:
            sys.stderr.flush()
            os.dup2(tmp.fileno(), 2)
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            lines.extend(ln.strip() for ln in tmp.read().decode("utf-8", "replace").splitlines()
                         if ln.strip() and not _OPENCV_LOG.match(ln.strip()))


def load_image(path: str | os.PathLike[str]) -> NDArray:
    """Read ``path`` as a 2-D grayscale array (uint8, or uint16 for 16-bit files).

    Raises :class:`DetectionError` ``"cannot read image <path>: <reason>"`` (one line) for a
    missing, unreadable, empty (0-byte) or corrupt / undecodable file, and for a JPEG whose decoder
    reports damaged data.  The codecs' own messages never reach stderr (:func:`native_stderr_captured`).
    """
    p = Path(path)

    def fail(reason: str) -> DetectionError:
        return DetectionError(f"cannot read image {p}: {reason}", str(p))

    try:
        if p.is_dir():
            raise fail("is a directory")
        if not p.exists():
            raise fail("no such file")
        if p.stat().st_size == 0:
            raise fail("empty file (0 bytes)")
        buf = np.fromfile(str(p), dtype=np.uint8)
    except OSError as e:
        raise fail(e.strerror or type(e).__name__) from None
    with native_stderr_captured() as decoder_said:
        img = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE | cv2.IMREAD_ANYDEPTH | cv2.IMREAD_IGNORE_ORIENTATION)
    damaged = [ln for ln in decoder_said if _DAMAGED.search(ln)]
    if img is None or img.size == 0:
        said = f": {decoder_said[0]}" if decoder_said else ""
        raise fail(f"not a decodable image (corrupt, truncated or unsupported format{said})")
    if damaged:                # decoded, but with made-up pixels where the data was damaged
        raise fail(f"damaged image data ({damaged[0]})")
    try:
        return as_gray(img)
    except ValueError as e:
        raise fail(str(e)) from None


def as_gray(img: NDArray) -> NDArray:
    """A 2-D grayscale view or copy of ``img`` (H x W, H x W x 1, BGR or BGRA), dtype preserved."""
    a = np.asarray(img)
    if a.dtype == bool:
        a = a.astype(np.uint8) * 255
    if a.dtype == np.float64:
        a = a.astype(np.float32)
    if a.dtype not in (np.uint8, np.uint16, np.float32):
        raise InputError(f"unsupported pixel type {a.dtype}")
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim == 2:
        if a.shape[0] == 0 or a.shape[1] == 0:
            raise InputError("empty image (0 pixels)")
        return np.ascontiguousarray(a)
    if a.ndim == 3 and a.shape[2] in (3, 4):
        code = cv2.COLOR_BGR2GRAY if a.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        return cv2.cvtColor(np.ascontiguousarray(a), code)
    raise InputError(f"unsupported image shape {a.shape} (expected H x W, H x W x 3 or H x W x 4)")


def to_uint8(gray: NDArray) -> NDArray[np.uint8]:
    """8-bit version of a gray image for OpenCV's detectors (uint8 returned unchanged)."""
    if gray.dtype == np.uint8:
        return gray
    g = gray.astype(np.float32)
    sample = g[:: max(1, g.shape[0] // 256), :: max(1, g.shape[1] // 256)]
    finite = sample[np.isfinite(sample)]
    if finite.size == 0:
        return np.zeros(g.shape, np.uint8)
    lo, hi = np.percentile(finite, [0.1, 99.9])
    if hi <= lo:
        lo, hi = float(finite.min()), float(finite.max())
    scale = 255.0 / (hi - lo) if hi > lo else 0.0
    out = (np.nan_to_num(g, nan=lo) - lo) * scale
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def to_float(gray: NDArray) -> NDArray[np.float32]:
    """float32 copy of a gray image at full precision (for subpixel refinement)."""
    return np.ascontiguousarray(gray, dtype=np.float32)


def image_size(gray: NDArray) -> tuple[int, int]:
    """(width, height) of an image array."""
    return int(gray.shape[1]), int(gray.shape[0])
