"""Terminal summaries of the image jobs (detection and refinement), as rich renderables and lines."""

from __future__ import annotations

from typing import TYPE_CHECKING

from rich.table import Table
from rich.text import Text

if TYPE_CHECKING:  # pragma: no cover
    from rigcal.pipeline.batch import BatchInfo
    from rigcal.pipeline.detection import DetectReport
    from rigcal.pipeline.refinement import RefineReport


def detection_table(report: "DetectReport") -> Table:
    """Per camera: images, images where the pattern was detected, points found."""
    t = Table(title=Text(f"Detection of {report.pattern}"), title_justify="left")
    for col in ("camera", "images", "detected", "points"):
        t.add_column(col, justify="right" if col != "camera" else "left")
    for row in report.camera_summary():
        t.add_row(row.name, str(row.images), str(row.detected), str(row.points))
    return t


def batch_line(info: "BatchInfo | None", what: str = "images") -> str:
    """``"20 images in 0.10 s in this process (small batch)"``, ``"1200 images in 3.6 s on 2 workers
    (local Dask cluster, started in 0.93 s; large batch)"``."""
    if info is None or info.n_items == 0:
        return f"no {what} processed"
    reason = getattr(info, "reason", "")
    if info.mode == "in-process":
        return f"{info.n_items} {what} in {info.run_s:.2f} s in this process" + (f" ({reason})" if reason else "")
    where = {"local-cluster": "local Dask cluster", "scheduler": "Dask scheduler"}[info.mode]
    text = f"{info.n_items} {what} in {info.run_s:.2f} s on {info.workers} worker{'s' if info.workers != 1 else ''}"
    return f"{text} ({where}, started in {info.startup_s:.2f} s{'; ' + reason if reason else ''})"


def found_by(report: "DetectReport") -> dict[str, int]:
    """Images with points per detection method (``{"classic": 24, "sb": 2}``; chessboards: classic =
    ``findChessboardCorners``, sb = the ``findChessboardCornersSB`` fallback), in order of first use."""
    out: dict[str, int] = {}
    for r in report.images:
        if r.ok and r.n_points and getattr(r, "method", ""):
            out[r.method] = out.get(r.method, 0) + 1
    return out


def detection_lines(report: "DetectReport") -> list[str]:
    """What was written, skipped and ignored, and how the batch ran (one line each)."""
    out = []
    if report.pts_files:
        first, last = report.pts_files[0], report.pts_files[-1]
        out.append(f"wrote {len(report.pts_files)} .pts files to {first.parent} "
                   f"({first.name}{' .. ' + last.name if len(report.pts_files) > 1 else ''})")
    elif report.n_usable_stations:
        out.append(f"{report.n_usable_stations} usable stations")
    for key in report.skipped_stations:
        out.append(f"skipped station {key}: no camera found the pattern")
    if report.removed:
        out.append(f"removed {len(report.removed)} older .pts files beyond the last station")
    if report.ignored:
        names = ", ".join(p.name for p in report.ignored[:3]) + (", ..." if len(report.ignored) > 3 else "")
        out.append(f"ignored {len(report.ignored)} images that match no camera's glob ({names})")
    by = found_by(report)
    if by:
        out.append("found by: " + ", ".join(f"{m} {n}" for m, n in by.items()))
    dropped = [r.dropped for r in report.images if r.dropped]
    if dropped:
        out.append(f"{sum(dropped)} point{'s' if sum(dropped) != 1 else ''} dropped in {len(dropped)} "
                   f"image{'s' if len(dropped) != 1 else ''} (refinement ran off, off the local grid, or a dot "
                   f"cut by the image border)")
    if report.overlays:
        out.append(f"wrote {len(report.overlays)} overlays to {report.overlays[0].parent}")
    out.append(batch_line(report.batch, "images"))
    return out


def refine_table(report: "RefineReport") -> Table:
    """Per camera: views and points refined, mean and max shift (pixels)."""
    t = Table(title="Refinement (shift of the points)", title_justify="left")
    for col in ("camera", "views", "points", "mean shift (px)", "max shift (px)"):
        t.add_column(col, justify="right" if col != "camera" else "left")
    for row in report.camera_summary():
        t.add_row(row.name, str(row.views), str(row.points),
                  "-" if row.points == 0 else f"{row.mean_shift:.4f}",
                  "-" if row.points == 0 else f"{row.max_shift:.4f}")
    return t
