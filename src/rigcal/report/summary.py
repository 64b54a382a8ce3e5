"""The terminal summary of a calibration, as rich renderables.

The stations by name; per camera: fx, fy, cx, cy, skew and every distortion coefficient with its standard deviation; RMS
and max residual; the rig extrinsics (``T_cam_cam0``: rotation in degrees, translation in target
units) with standard deviations; the dropped points; the solver's termination.
"""

from __future__ import annotations

from typing import Iterable

import numpy as np
from rich.console import Group, RenderableType
from rich.table import Table
from rich.text import Text

from rigcal import geometry as geo
from rigcal.result import Calibration


def _fmt(value: float, std: float) -> tuple[str, str]:
    if std > 0:
        digits = max(0, min(10, int(-np.floor(np.log10(std))) + 1))
        return f"{value:.{digits}f}", f"{std:.2g}"
    return (f"{value:.6g}", "fixed")


#: a lens with more coefficients than this has them summarised in the terminal table
COLLAPSE_ABOVE = 24


def _collapsed(cam):
    """A predicate: is this parameter name one of the camera's summarised coefficients?  (Called with
    ``""``: None when the camera has none.)"""
    if len(cam.distortion) <= COLLAPSE_ABOVE:
        return lambda name: None if name == "" else False
    return lambda name: True if name == "" else name in cam.distortion


def camera_table(cal: Calibration) -> Table:
    t = Table(title="Intrinsics (value ± standard deviation)", title_justify="left")
    t.add_column("parameter")
    for c, name in enumerate(cal.camera_names):
        t.add_column(name, justify="right")
        # a model that failed its check: its sigma hold only if the model were right (rigcal.analysis.model_check)
        t.add_column("± (model check failed)" if cal.model_adequate(c) is False else "±", justify="right",
                     style="dim")
    names: list[str] = []
    for cam in cal.cameras:
        names += [n for n in cam.param_names if n not in names and not _collapsed(cam)(n)]
    stds = [cal.camera_std(c) for c in range(len(cal.cameras))]
    for n in names:
        row = [n]
        for c, cam in enumerate(cal.cameras):
            if n in cam.param_names:
                row += list(_fmt(float(cam.params[cam.param_names.index(n)]), stds[c][n]))
            else:
                row += ["", ""]
        t.add_row(*row)
    if any(_collapsed(cam)("") is not None for cam in cal.cameras):
        # a model of hundreds of coefficients (the splined model) is summarised; the result file has them all
        rows = {"control values (estimated)": [], "largest |value|": [], "median std": []}
        for c, cam in enumerate(cal.cameras):
            many = [n for n in cam.distortion if _collapsed(cam)(n)]
            if not many:
                for v in rows.values():
                    v += ["", ""]
                continue
            value = np.array([cam.distortion[n] for n in many])
            std = np.array([stds[c][n] for n in many])
            k = int(np.argmax(np.abs(value)))
            rows["control values (estimated)"] += [f"{len(many)} ({int(np.sum(std > 0))})", ""]
            rows["largest |value|"] += [*_fmt(float(value[k]), float(std[k]))]
            rows["median std"] += [f"{np.median(std[std > 0]):.2g}" if np.any(std > 0) else "fixed", ""]
        for label, cells in rows.items():
            t.add_row(f"spline: {label}", *cells)
    stats = [cal.residual_stats(c) for c in range(len(cal.cameras))]
    t.add_section()
    t.add_row(Text("RMS residual [px]"), *sum(([f"{s['rms']:.4f}", ""] for s in stats), []))
    t.add_row(Text("max residual [px]"), *sum(([f"{s['max']:.4f}", ""] for s in stats), []))
    t.add_row("points used", *sum(([str(s["points"]), ""] for s in stats), []))
    return t


def rig_table(cal: Calibration) -> Table | None:
    if len(cal.cameras) < 2:
        return None
    t = Table(title="Rig extrinsics T_cam_cam0 (maps cam0 points into the camera)", title_justify="left")
    for col in ("camera", "axis", Text("rotation vector [deg]"), "±", "translation", "±"):
        t.add_column(col, justify="right")
    for c in range(1, len(cal.cameras)):
        T = cal.T_cam_cam0[c]
        r = np.rad2deg(geo.rotvec_from_matrix(T[:3, :3]))
        s = cal.rig_std(c)
        for k, axis in enumerate("xyz"):
            t.add_row(cal.camera_names[c] if k == 0 else "", axis, f"{r[k]:.5f}", f"{np.rad2deg(s[k]):.2g}",
                      f"{T[k, 3]:.4f}", f"{s[3 + k]:.2g}")
        t.add_row("", "|t|", "", "", f"{np.linalg.norm(T[:3, 3]):.4f}", "", end_section=True)
    return t


def dropped_table(cal: Calibration, limit: int = 15) -> Table | None:
    if not cal.dropped:
        return None
    t = Table(title=f"Dropped outliers: {len(cal.dropped)} of {int(np.isfinite(cal.residuals[:, 0]).sum())} points",
              title_justify="left")
    for col in ("station", "camera", "point", Text("residual [px]")):
        t.add_column(col, justify="right")
    worst = sorted(cal.dropped, key=lambda d: -d.residual)
    for d in worst[:limit]:
        t.add_row(cal.station_names[d.station] or str(d.station), cal.camera_names[d.camera], str(d.point_id),
                  f"{d.residual:.2f}")
    if len(worst) > limit:
        t.add_row("...", "", "", f"({len(worst) - limit} more)")
    return t


def termination_text(cal: Calibration) -> Text:
    rep = cal.solver
    style = "green" if rep.converged else "bold red"
    msg = (f"Solver: {rep.termination} after {rep.iterations} iterations; final cost {rep.final_cost:.6g} "
           f"(0.5 sum r^2), pixel sigma {np.sqrt(cal.covariance.sigma2):.4f} px; "
           f"{len(cal.dropped)} point(s) dropped in {cal.settings.get('reject_rounds', 0)} round(s)")
    if not rep.converged:
        why = "the iteration limit was reached" if rep.termination == "max iterations" else "the solver stalled"
        msg += f"\nWARNING: {why}: the result may not be the optimum."
    return Text(msg, style=style)


GROSS_SIGMAS = 5.0   # a residual beyond this many pixel sigmas is no Gaussian noise (1 in ~270 000 for 2-D)


def gross_residual_text(cal: Calibration) -> Text | None:
    """A warning when a point kept without outlier rejection has a residual beyond 5 pixel sigmas:
    a gross point, or a distortion model that does not fit the lens; None otherwise."""
    if cal.settings.get("reject", True):
        return None
    n = np.linalg.norm(cal.residuals[cal.inlier], axis=1)
    sigma = float(np.sqrt(cal.covariance.sigma2))
    if not len(n) or not np.isfinite(sigma) or sigma <= 0 or np.nanmax(n) <= GROSS_SIGMAS * sigma:
        return None
    inl = np.flatnonzero(cal.inlier)
    k = int(inl[np.nanargmax(n)])
    worst = float(n[np.nanargmax(n)])
    where = (f"station {cal.station_names[cal.observations.station[k]]}, "
             f"camera {cal.camera_names[cal.observations.camera[k]]}, point {cal.observations.point_id[k]}")
    count = int(np.sum(n > GROSS_SIGMAS * sigma))
    return Text(f"WARNING: without outlier rejection {count} point(s) have residuals beyond {GROSS_SIGMAS:g} pixel "
                f"sigmas (largest {worst:.3g} px = {worst / sigma:.1f} sigma: {where}): a gross point, or a model "
                "that does not fit (the distortion, or a station whose cameras did not see one target pose); "
                "drop --no-reject, or try a richer --distortion", style="bold yellow")


def warp_text(cal: Calibration) -> Text | None:
    """The estimated board warp's coefficients with their std (rigcal.calib.board_warp), or None."""
    w = cal.settings.get("board_warp")
    if not w:
        return None
    vals = ", ".join(f"warp{i + 1} = {c:.4g} ± {s:.2g}" for i, (c, s) in enumerate(zip(w["coefficients"], w["std"])))
    return Text(f"Board warp ({w['kind']}, target length units): {vals}")


def stations_text(cal: Calibration, limit: int = 24) -> Text:
    """One line naming the stations by their keys (the user's own names), the unsolved ones marked."""
    names = [n if T is not None else f"{n} (not solved)" for n, T in zip(cal.station_names, cal.T_cam0_object)]
    shown = ", ".join(names[:limit]) + (f", ... ({len(names) - limit} more)" if len(names) > limit else "")
    return Text(f"Stations ({len(names)}): {shown}")


def refused_text(cal: Calibration) -> Text | None:
    """The points dropped before the solve as impossible (rigcal.calib.sanity), a line per view."""
    lines = cal.settings.get("refused_points") or []
    if not lines:
        return None
    return Text("\n".join(f"WARNING: {ln}" for ln in lines), style="bold yellow")


def model_check_text(cal: Calibration) -> Text | None:
    """One line per camera on its model check (rigcal.analysis.model_check), or None when unchecked."""
    if not cal.model_check:
        return None
    lines = []
    for name in cal.camera_names:
        e = cal.model_check.get(name)
        if not isinstance(e, dict):
            continue
        rs, cv = e.get("residual_structure") or {}, e.get("cross_validation") or {}
        bits = [f"{len(e.get('missing') or [])} of {len(e.get('omitted_terms') or [])} omitted terms missing"]
        if rs.get("p") is not None:
            bits.append(f"residual structure over the {rs.get('worst', 'image')}: bin means "
                        f"{rs['statistic'] ** 0.5:.2g}x the noise's (p {rs['p']:.2g})")
        if cv.get("p") is not None:
            bits.append(f"cross-validation {cv['rms_px']:.2g} px against {cv['predicted_px']:.2g} predicted "
                        f"(p {cv['p']:.2g})")
        verdict = "adequate" if e.get("adequate") else "NOT adequate: the σ are not to be trusted"
        lines.append(f"Model check {name}: {verdict} ({'; '.join(bits)})")
    if not lines:
        return None
    bad = any(not (cal.model_check.get(n) or {}).get("adequate", True) for n in cal.camera_names)
    return Text("\n".join(lines), style="bold yellow" if bad else "green")


def calibration_summary(cal: Calibration) -> RenderableType:
    """Everything above as one group, ready for ``rich.console.Console.print``."""
    parts: Iterable = [refused_text(cal), stations_text(cal), camera_table(cal), rig_table(cal), warp_text(cal),
                       dropped_table(cal), termination_text(cal), gross_residual_text(cal), model_check_text(cal)]
    return Group(*[p for p in parts if p is not None])
