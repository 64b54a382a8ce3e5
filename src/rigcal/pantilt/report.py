"""The pan-tilt calibration's HTML report: the parameters with their std, the point, and per camera the
histogram of the projection errors (seed 004's figures 7 and 8).  One self-contained file (inline CSS,
PNG figures as base64), like ``rigcal report``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rigcal.io.textfile import write_texts_atomic
from rigcal.pantilt.calibrate import PanTiltCalibration
from rigcal.pantilt.model import PARAMS


def _num(x: float | None, digits: int = 6) -> str:
    return "held" if x is None else f"{x:.{digits}g}"


def error_histogram(cal: PanTiltCalibration, camera: str, cameras_of_rows: list[str]) -> bytes:
    """PNG: the histogram of one camera's projection errors |r| (px)."""
    from rigcal.report.figures import _fig, to_png  # matplotlib: only when a report is asked for

    sel = np.array([c == camera for c in cameras_of_rows])
    e = np.linalg.norm(cal.residuals[sel], axis=1)
    fig, ax = _fig((6.0, 3.6))
    ax.hist(e, bins=max(10, min(40, e.size // 3)), color="#4477aa", edgecolor="white")
    ax.set_xlabel("projection error [px]")
    ax.set_ylabel("observations")
    ax.set_title(f"{camera}: {e.size} observations, mean {e.mean():.3g} px, max {e.max():.3g} px")
    return to_png(fig)


def write_pantilt_report(cal: PanTiltCalibration, cameras_of_rows: list[str], path: str | Path,
                         overwrite: bool = False) -> Path:
    """Write the report (module docstring) to ``path``; refuses to replace a file without ``overwrite``."""
    from rigcal.report.html import CSS, esc, img, table  # with the figures (matplotlib)

    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>rigcal pan-tilt calibration</title>"
             f"<style>{CSS}</style></head><body><h1>Pan-tilt calibration</h1>",
             f"<p>{esc(cal.solver.termination)}; {cal.solver.iterations} iterations; projection error RMS "
             f"{cal.rms_px:.3g} px (sigma {cal.sigma_px:.3g} px); held (not identifiable): "
             f"{esc(', '.join(cal.held))}.</p>"]
    names = list(cal.cameras)
    rows = []
    keys = list(PARAMS) + [k for k in ("k1", "k2") if any(k in cal.cameras[c] for c in names)]
    for k in keys:
        rows.append([esc(k)] + [f"{_num(cal.cameras[c].get(k))} &plusmn; {_num(cal.std[c].get(k), 3)}"
                                if cal.std[c].get(k) is not None else f"{_num(cal.cameras[c].get(k))} (held)"
                                for c in names])
    parts.append("<h2>Parameters</h2>" + table(["parameter"] + names, rows))
    prow = [[esc(label or "point")] + [f"{v:.6g} &plusmn; {s:.3g}" for v, s in zip(X, cal.point_std[label])]
            for label, X in cal.points.items()]
    parts.append("<h2>The point(s), robot base [mm]</h2>" + table(["point", "X", "Y", "Z"], prow))
    parts.append("<h2>Projection errors</h2>")
    for c in names:
        parts.append(img(error_histogram(cal, c, cameras_of_rows), f"histogram of the projection errors of {c}",
                         f"{esc(c)}: the projection error of every observation (seed 004, figures 7 and 8)"))
    parts.append("</body></html>")
    return write_texts_atomic([(Path(path), "\n".join(parts) + "\n")], overwrite=overwrite)[0]
