"""The terminal summary of a hand-eye calibration (Stage 2) and of the positioning accuracy (Stage 3)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from rich.console import Group, RenderableType
from rich.table import Table
from rich.text import Text

from rigcal import geometry as geo
from rigcal.result import HandEyeResult


def _pose_rows(t: Table, label: str, T: Any, std: dict[str, float], key: str) -> None:
    T = np.asarray(T, float)
    r = np.rad2deg(geo.rotvec_from_matrix(T[:3, :3]))
    for k, axis in enumerate("xyz"):
        sr = std.get(f"{key}.r{axis}")
        st = std.get(f"{key}.t{axis}")
        t.add_row(label if k == 0 else "", axis, f"{r[k]:.4f}", "" if sr is None else f"{math.degrees(sr):.2g}",
                  f"{T[k, 3]:.4f}", "" if st is None else f"{st:.2g}")
    t.add_row("", "norm", f"{np.linalg.norm(r):.4f}", "", f"{np.linalg.norm(T[:3, 3]):.4f}", "", end_section=True)


def handeye_summary(he: HandEyeResult) -> RenderableType:
    """Rich renderables for a hand-eye result (``Calibration.handeye``): X and Z with their std, the
    positioning system's precision, the Stage 3 figures and the solver's termination."""
    t = Table(title=Text(f"Hand-eye ({he.setup}, method {he.method}): rotation vector [deg] and translation, "
                         "± standard deviation (of the rotation as a small turn about each axis)"),
              title_justify="left")
    for col in ("transform", "axis", Text("rotation [deg]"), "±", "translation", "±"):
        t.add_column(col, justify="right")
    std = he.std()
    x_name, z_name = he.frame_names
    _pose_rows(t, x_name, he.X, std, "X")
    _pose_rows(t, z_name, he.Z, std, "Z")
    parts: list[RenderableType] = [t]
    sigma_r_deg = he.sigma_r_deg
    lines = [f"Positioning system precision per axis: {he.sigma_t:.4g} (length units), "
             f"{sigma_r_deg:.4g} deg; ratio {he.sigma_t / math.radians(sigma_r_deg):.4g} per rad"
             if sigma_r_deg else ""]
    solver = he.solver
    ps = he.pattern_scale
    if ps:
        lines.append("Pattern scale: " + ", ".join(f"{k} {v:.6g}" for k, v in ps.items() if v is not None))
    s3 = he.stage3
    if s3 is not None:
        # the first station with the largest translation error
        worst = max(range(len(s3.stations)), key=lambda k: s3.translation_error[k])
        lines.append(f"Stage 3: world->TCP error RMS {s3.translation_error_rms:.4g} (length units), "
                     f"{s3.rotation_error_rms_deg:.4g} deg; worst station {s3.stations[worst]} "
                     f"({float(s3.translation_error[worst]):.4g}, {float(s3.rotation_error_deg[worst]):.4g} deg); "
                     f"reprojection RMS through X, Z with the measured poses {s3.reprojection_rms():.4g} px")
        if solver.get("camera_covariance"):
            # only then is the correction a share of the error (else it is the whole error, and the
            # corrected poses reproject exactly as Stage 1 does)
            lines[-1] += f", with the corrected poses {s3.reprojection_rms(corrected=True):.4g} px"
    ok = he.solver_converged
    msg = f"Solver: {solver.get('termination', '?')}"
    if "ratio_iterations" in solver:
        msg += f"; precision ratio self-consistent after {solver['ratio_iterations']} re-estimation(s)"
    if not ok:
        msg += "\nWARNING: the minimisation or the ratio re-estimation did not converge."
    parts.append(Text("\n".join(x for x in lines if x)))
    parts.append(Text(msg, style="green" if ok else "bold red"))
    return Group(*parts)
