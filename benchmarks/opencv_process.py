"""The OpenCV side of the whole-process benchmark (issue 12): what a user of cv2.calibrateCamera runs on the
same CalLab ``.pts`` files as ``rigcal calibrate``: read every file (a minimal numpy reader: the point
lines ``x y z u v`` of each camera block), calibrate camera 0 with the same lens model as rigcal's
``radial3,radial5,radial7,decentering2`` (OpenCV's k1, k2, p1, p2, k3), write K, D and the RMS as JSON.

Run: ``python benchmarks/opencv_process.py FOLDER OUT.json``
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np


def read_view(path: Path) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """Object points (N, 3), image points (N, 2) and image size of the first camera block of a .pts file."""
    rows = []
    for line in path.read_text().splitlines():
        content = line.split("#", 1)[0].split()
        if content:
            rows.append(content)
    # rows: magic, the 6-number pose, "W H", count, count point rows, then further cameras
    w, h = int(rows[2][0]), int(rows[2][1])
    n = int(rows[3][0])
    pts = np.array(rows[4:4 + n], dtype=np.float64)
    return pts[:, :3], pts[:, 3:5], (w, h)


def main(folder: str, out: str) -> None:
    files = sorted(Path(folder).glob("*.pts"), key=lambda p: (len(p.stem), p.stem))
    obj, img, size = [], [], None
    for f in files:
        o, i, size = read_view(f)
        if len(o) >= 6:
            obj.append(o.astype(np.float32))
            img.append(i.astype(np.float32))
    rms, K, D, _, _ = cv2.calibrateCamera(obj, img, size, None, None)
    Path(out).write_text(json.dumps({"rms": rms, "K": K.tolist(), "D": D.ravel().tolist()}))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
