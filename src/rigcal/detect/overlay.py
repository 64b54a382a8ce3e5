"""Draw a detection on its image: every point marked and numbered with its id, plus a caption.

The marks are drawn with ``cv2`` at subpixel precision (``shift`` = 4 fractional bits; OpenCV's
drawing puts integer coordinates at pixel centres, the rigcal convention). Points are joined in
id order (as ``cv2.drawChessboardCorners`` does) and coloured along the id range (blue -> red), so
the order and orientation can be checked at a glance; id 0 gets a larger ring and, when the
target's grid is known and the neighbours of id 0 along x and y were seen, short x (red) and y (green) axis arrows.
Labels are sized from the point spacing and drawn with a dark outline to stay readable on any
background; when the points are too close for readable labels (e.g. the 17 px spacing of the
ROS-Industrial 10x10 dots in 640x480 images) the picture is enlarged by an integer factor.
Corners dropped as gross after refinement (``Detection.dropped_points``,
:mod:`rigcal.detect.consistency`) get a red cross and are counted in the caption.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from rigcal.detect.detection import Detection
from rigcal.detect.image import as_gray, to_uint8
from rigcal.detect.patterns import PatternSpec
from rigcal.detect.subpix import nearest_neighbour_distance
from rigcal.errors import InputError

_SHIFT = 4
_ONE = 1 << _SHIFT
_FONT_HEIGHT_AT_1 = 22.0   # cap height (px) of FONT_HERSHEY_SIMPLEX at fontScale 1
READABLE_SPACING = 28.0    # px between points below which the picture is enlarged
MAX_SCALE = 4


def _bgr(image: NDArray) -> NDArray[np.uint8]:
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[2] in (3, 4) and a.dtype == np.uint8:
        return a[:, :, :3].copy()
    if a.ndim == 3 and a.shape[2] in (3, 4):
        a = a[:, :, :3]
        return np.dstack([to_uint8(np.ascontiguousarray(a[:, :, k])) for k in range(3)])
    return cv2.cvtColor(np.ascontiguousarray(to_uint8(as_gray(a))), cv2.COLOR_GRAY2BGR)


def _colours(n: int) -> NDArray[np.uint8]:
    """n BGR colours along a blue -> green -> red hue ramp."""
    hue = np.linspace(120, 0, max(n, 1)).astype(np.uint8)   # OpenCV hue: 0..180
    hsv = np.stack([hue, np.full_like(hue, 255), np.full_like(hue, 255)], axis=-1)[None]
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0]


def _fixed(p: NDArray[np.float64]) -> tuple[int, int]:
    return int(round(p[0] * _ONE)), int(round(p[1] * _ONE))


def _text(img: NDArray[np.uint8], text: str, org: tuple[int, int], scale: float,
          colour: tuple[int, int, int], thickness: int = 1) -> None:
    # the outline is the same text shifted around (a thicker stroke would also widen the glyph advance)
    font = cv2.FONT_HERSHEY_SIMPLEX
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            if dx or dy:
                cv2.putText(img, text, (org[0] + dx, org[1] + dy), font, scale, (0, 0, 0), thickness, cv2.LINE_AA)
    cv2.putText(img, text, org, font, scale, colour, thickness, cv2.LINE_AA)


def draw_overlay(image: NDArray, detection: Detection, spec: PatternSpec | None = None,
                 scale: int | None = None) -> NDArray[np.uint8]:
    """A BGR uint8 copy of ``image`` with the detection drawn on it (module docstring).

    ``scale``: integer enlargement of the picture (nearest-neighbour, so pixels stay visible).
    By default 1, unless the points are closer than ~28 px: then the copy is enlarged (x2..x4)
    so that every id stays readable — pass ``scale=1`` to always keep the input size.
    """
    img = _bgr(image)
    pts = detection.image_points
    ids = detection.point_ids
    n = len(ids)
    spacing = 0.0
    if n:
        nn = nearest_neighbour_distance(pts)
        spacing = float(np.median(nn)) if np.isfinite(nn).any() else 0.1 * min(img.shape[:2])
        spacing = min(spacing, 0.25 * min(img.shape[:2]))
    if scale is None:
        scale = 1 if n == 0 else int(np.clip(np.ceil(READABLE_SPACING / max(spacing, 1e-9)), 1, MAX_SCALE))
    scale = int(scale)
    if scale < 1:
        raise InputError(f"overlay scale must be a positive integer, got {scale}")
    if scale > 1:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
        pts = scale * (pts + 0.5) - 0.5      # pixel centres stay pixel centres
        spacing *= scale
    h, w = img.shape[:2]
    if n:
        top = int(ids.max()) if spec is None else max(spec.n_points - 1, int(ids.max()))
        colours = _colours(top + 1)
        radius = float(np.clip(0.15 * spacing, 2.0, 8.0))
        thick = 1 if spacing < 40 else 2
        # text: the widest label fits in ~0.6 of the spacing, cap height between 7 px and 2.5 % of the image
        digits = len(str(top))
        (tw, _), _ = cv2.getTextSize("8" * digits, cv2.FONT_HERSHEY_SIMPLEX, 1.0, 1)
        font_scale = min(0.6 * spacing / tw, 0.025 * min(w, h) / _FONT_HEIGHT_AT_1)
        font_scale = max(font_scale, 7.0 / _FONT_HEIGHT_AT_1)
        order = np.argsort(ids)
        for a, b in zip(order[:-1], order[1:]):
            cv2.line(img, _fixed(pts[a]), _fixed(pts[b]), tuple(int(v) for v in colours[ids[b]]), 1,
                     cv2.LINE_AA, _SHIFT)
        for k in order:
            colour = tuple(int(v) for v in colours[ids[k]])
            cv2.circle(img, _fixed(pts[k]), int(round(radius * _ONE)), colour, thick, cv2.LINE_AA, _SHIFT)
            if ids[k] == 0:
                cv2.circle(img, _fixed(pts[k]), int(round(2.2 * radius * _ONE)), (255, 255, 255), thick + 1,
                           cv2.LINE_AA, _SHIFT)
            org = (int(round(pts[k, 0] + 0.6 * radius)), int(round(pts[k, 1] - 0.6 * radius)))
            _text(img, str(int(ids[k])), org, font_scale, (255, 255, 255))
        if spec is not None:
            _axes(img, ids, pts, spec, thick)
    _crosses(img, detection, scale, spacing)
    _caption(img, detection, spec)
    return img


def _crosses(img: NDArray[np.uint8], detection: Detection, scale: int, spacing: float) -> None:
    """A red cross on each corner dropped as gross after refinement (``Detection.dropped_points``)."""
    bad = getattr(detection, "dropped_points", None)
    if bad is None or len(bad) == 0:
        return
    bad = scale * (np.asarray(bad, dtype=float).reshape(-1, 2) + 0.5) - 0.5
    arm = float(np.clip(0.25 * spacing, 4.0, 16.0)) if spacing > 0 else 6.0
    for p in bad:
        for d in (np.array([arm, arm]), np.array([arm, -arm])):
            cv2.line(img, _fixed(p - d), _fixed(p + d), (0, 0, 255), 2, cv2.LINE_AA, _SHIFT)


def _axes(img: NDArray[np.uint8], ids: NDArray[np.int64], pts: NDArray[np.float64], spec: PatternSpec,
          thick: int) -> None:
    """x (red) and y (green) arrows from id 0 towards its neighbours along x and y, when seen."""
    where = {int(i): k for k, i in enumerate(ids)}
    cols = spec.grid_shape[0]
    if 0 not in where:
        return
    p0 = pts[where[0]]
    # acircles: id 1 is 2 pitches along x, id 2*COLS 2 pitches along y (id COLS is diagonal)
    y_id, reach = (2 * cols, 0.8) if spec.kind == "acircles" else (cols, 1.6)
    for other, colour in ((1, (0, 0, 255)), (y_id, (0, 200, 0))):
        if other in where:
            p1 = pts[where[other]]
            tip = p0 + reach * (p1 - p0)
            cv2.arrowedLine(img, _fixed(p0), _fixed(tip), colour, thick + 1, cv2.LINE_AA, _SHIFT, 0.25)


def _caption(img: NDArray[np.uint8], detection: Detection, spec: PatternSpec | None) -> None:
    h, w = img.shape[:2]
    n = detection.n_points
    head = f"{spec}: " if spec is not None else ""
    total = f" of {spec.n_points}" if spec is not None else ""
    dropped = int(getattr(detection, "dropped", 0) or 0)
    lines = [f"{head}{n}{total} points found" + (f", {dropped} dropped (red crosses)" if dropped else "")]
    if detection.message:
        lines.append(detection.message)
    scale = max(0.45, min(1.2, w / 1400.0))
    font = cv2.FONT_HERSHEY_SIMPLEX
    sizes = [cv2.getTextSize(t, font, scale, 1)[0] for t in lines]
    line_h = int(max(s[1] for s in sizes) * 1.8)
    box_w = min(w, max(s[0] for s in sizes) + 16)
    box_h = line_h * len(lines) + 6
    overlay = img.copy()
    cv2.rectangle(overlay, (0, 0), (box_w, box_h), (0, 0, 0), -1)
    cv2.addWeighted(overlay, 0.6, img, 0.4, 0, dst=img)
    colour = (80, 255, 80) if n else (80, 80, 255)
    for i, t in enumerate(lines):
        _text(img, t, (6, line_h * (i + 1) - 2), scale, colour if i == 0 else (255, 255, 255))
