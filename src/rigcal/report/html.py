"""The HTML report: one self-contained file (inline CSS, PNG figures as base64, no script, no network).

:func:`write_report` takes a rigcal :class:`~rigcal.result.Calibration` or a
:class:`~rigcal.result.ModelSet` (e.g. a model imported from OpenCV, mrcal or ROS files).  The
sections, in order (each a ``<section id=...>`` with an ``<h2>``; docs/report.md says what each shows):

========== ===================================================================================
id          content
========== ===================================================================================
summary     intrinsics ± std per camera, RMS, points, rig extrinsics, the solver's termination
modelcheck  per camera: the omitted terms' score tests, the residual structure with its map, the
            cross-validation difference, the verdict (:mod:`rigcal.analysis.model_check`)
residuals   residual vectors over the image (magnified, the factor stated), dropped points marked
histogram   residual norms against the Rayleigh density (and |r|^2/sigma^2 against chi-square, 2 dof)
stations    per-station RMS, worst first
outliers    the points dropped by outlier rejection
coverage    2-D histogram of the observed points over the image
distortion  |distorted - undistorted| over the image
uncertainty projection std over the image (:func:`rigcal.analysis.uncertainty.projection_std_map`)
rig         the cameras' frusta and the target poses in 3-D
handeye     Stage 2 result and the Stage 3 per-station error histograms
settings    settings, versions, provenance, timing
========== ===================================================================================

A section without data (an imported model has no residuals) is left out; in its place stands a
one-line note ``<p class="omitted" id="omitted-<id>">`` saying why.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import platform
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from rigcal import geometry as geo
from rigcal._version import __version__
from rigcal.analysis.uncertainty import projection_std_map
from rigcal.errors import InputError, OutputExistsError
from rigcal.io.textfile import write_text_atomic
from rigcal.report import figures, maps
from rigcal.report.summary import _fmt
from rigcal.result import Calibration, ModelSet

__all__ = ["write_report", "render_report", "SECTIONS", "Report"]

#: (id, title) of every section, in report order
SECTIONS: tuple[tuple[str, str], ...] = (
    ("summary", "Summary"),
    ("modelcheck", "Model check: do the data support the lens model?"),
    ("residuals", "Residual vectors over the image"),
    ("histogram", "Residual histogram"),
    ("stations", "Worst stations"),
    ("outliers", "Dropped outliers"),
    ("coverage", "Observation coverage"),
    ("distortion", "Distortion magnitude"),
    ("uncertainty", "Projection uncertainty"),
    ("rig", "Cameras and target poses in 3-D"),
    ("handeye", "Hand-eye calibration (Stages 2 and 3)"),
    ("settings", "Settings, versions, provenance, timing"),
)
UNCERTAINTY_GRID = (16, 12)
MAX_OUTLIER_ROWS = 200


class _Omit(Exception):
    """Raised by a section builder: the section has no data; the message says why."""


@dataclass
class Report:
    """What a report is built from: the models, and the whole calibration when there is one."""

    models: ModelSet
    cal: Calibration | None
    distance: float | None = None

    @classmethod
    def of(cls, source: Calibration | ModelSet, distance: float | None = None) -> "Report":
        if isinstance(source, Calibration):
            return cls(ModelSet.from_calibration(source), source, distance)
        if isinstance(source, ModelSet):
            return cls(source, source.calibration, distance)
        raise InputError(f"a report needs a Calibration or a ModelSet, got {type(source).__name__}")

    @property
    def origin(self) -> str:
        if self.cal is not None:
            return "a rigcal calibration"
        return f"a model imported from {self.models.format}" + (f" ({self.models.source})"
                                                                  if self.models.source else "")

    def need_cal(self, what: str) -> Calibration:
        if self.cal is None:
            raise _Omit(f"{self.origin} carries cameras only, no observations: no {what}.")
        return self.cal


# --------------------------------------------------------------------------------------------
# HTML helpers
# --------------------------------------------------------------------------------------------

def esc(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _png_size(png: bytes) -> tuple[int, int]:
    w, h = struct.unpack(">II", png[16:24])
    return int(w), int(h)


def img(png: bytes, alt: str, caption: str = "") -> str:
    w, h = _png_size(png)
    data = base64.b64encode(png).decode("ascii")
    cap = f"<figcaption>{caption}</figcaption>" if caption else ""
    return (f'<figure><img src="data:image/png;base64,{data}" alt="{esc(alt)}" width="{w}" height="{h}">'
            f"{cap}</figure>")


def table(header: list[str], rows: list[list[Any]], cls: str = "") -> str:
    head = "".join(f"<th>{esc(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f'<table class="{cls}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def kv_table(d: dict[str, Any]) -> str:
    return table(["key", "value"], [[esc(k), f"<code>{esc(_short(v))}</code>"] for k, v in d.items()], "kv")


def _short(v: Any, limit: int = 400) -> str:
    s = v if isinstance(v, str) else json.dumps(v, default=str)
    return s if len(s) <= limit else s[:limit] + f" ... ({len(s) - limit} more characters)"


def warning(text: str) -> str:
    return f'<p class="warning"><strong>Warning:</strong> {text}</p>'


def grid(items: list[str]) -> str:
    return '<div class="grid">' + "".join(items) + "</div>"


def _num(x: float, fmt: str = ".4g") -> str:
    return "—" if x is None or not math.isfinite(float(x)) else format(float(x), fmt)


# --------------------------------------------------------------------------------------------
# sections
# --------------------------------------------------------------------------------------------

def _camera_std(rep: Report, c: int) -> dict[str, float] | None:
    if rep.cal is not None:
        return rep.cal.camera_std(c)
    cov = rep.models.covariances[c]
    if cov is None:
        return None
    cam = rep.models.cameras[c]
    return dict(zip(cam.param_names, np.sqrt(np.clip(np.diag(np.asarray(cov, float)), 0, None)).tolist()))


def section_summary(rep: Report) -> str:
    m, cal = rep.models, rep.cal
    parts: list[str] = []
    if cal is not None:
        o = cal.observations
        solved = sum(T is not None for T in cal.T_cam0_object)
        finite = int(np.isfinite(cal.residuals[:, 0]).sum())
        parts.append(f"<p>{len(m.cameras)} camera(s) ({esc(', '.join(m.camera_names))}); {solved} of "
                     f"{len(cal.station_names)} stations solved; {len(o)} observed points, {int(cal.inlier.sum())} "
                     f"used, {len(cal.dropped)} dropped of {finite}; overall RMS residual "
                     f"<strong>{_num(cal.rms)} px</strong>, pixel sigma {_num(math.sqrt(cal.covariance.sigma2))} px "
                     f"(per coordinate, from the residuals).</p>")
        rs = cal.solver
        msg = (f"Solver: <strong>{esc(rs.termination)}</strong> after {rs.iterations} iterations; cost "
               f"{_num(rs.initial_cost, '.6g')} &rarr; {_num(rs.final_cost, '.6g')} (0.5 sum r<sup>2</sup>), "
               f"{rs.n_residuals} residuals, {rs.n_parameters} parameters.")
        if rs.converged:
            parts.append(f'<p class="ok">{msg}</p>')
        else:
            why = ("The iteration limit was reached" if rs.termination == "max iterations"
                   else "The solver did not converge")
            parts.append(warning(msg + f" {why}: the result may not be the optimum."))
        if cal.handeye is not None:
            he = cal.handeye
            line = (f"Hand-eye ({esc(he.setup)}, method {esc(he.method)}): "
                    f"{esc(he.solver.get('termination', '?'))} &mdash; see <a href=\"#handeye\">below</a>.")
            parts.append(f'<p class="ok">{line}</p>' if he.solver_converged else warning(line + " It did not converge."))
    else:
        parts.append(f"<p>{len(m.cameras)} camera(s) ({esc(', '.join(m.camera_names))}) from {esc(rep.origin)}. "
                     "Only the sections that need nothing but the camera models (and their covariance) are "
                     "shown.</p>")
    # intrinsics table
    names: list[str] = []
    for cam in m.cameras:
        names += [n for n in cam.param_names if n not in names]
    stds = [_camera_std(rep, c) for c in range(len(m.cameras))]
    bad = [cal is not None and cal.model_adequate(c) is False for c in range(len(m.cameras))]
    header = ["parameter"] + sum(([n, "± std (model check failed: not to be trusted)" if b else "± std"]
                                  for n, b in zip(m.camera_names, bad)), [])
    rows = []
    for n in names:
        row = [esc(n)]
        for c, cam in enumerate(m.cameras):
            if n in cam.param_names:
                v = float(cam.params[cam.param_names.index(n)])
                if stds[c] is None:
                    row += [f"{v:.6g}", "—"]
                else:
                    row += list(_fmt(v, stds[c][n]))
            else:
                row += ["", ""]
        rows.append(row)
    rows.append(["image size [px]"] + sum(([f"{cam.width} x {cam.height}", ""] for cam in m.cameras), []))
    rows.append(["distortion terms"] + sum(([esc(", ".join(cam.terms) or "none"), ""] for cam in m.cameras), []))
    if cal is not None:
        stats = [cal.residual_stats(c) for c in range(len(m.cameras))]
        rows.append(["RMS residual [px]"] + sum(([_num(s["rms"]), ""] for s in stats), []))
        rows.append(["max residual [px]"] + sum(([_num(s["max"]), ""] for s in stats), []))
        rows.append(["points used"] + sum(([str(s["points"]), ""] for s in stats), []))
    parts.append("<h3>Intrinsics</h3>" + table(header, rows, "num"))
    if any(s is None for s in stds):
        parts.append("<p class=\"note\">—: the model carries no covariance for this camera.</p>")
    if any(bad):
        parts.append(warning("The model check failed for " + ", ".join(n for n, b in zip(m.camera_names, bad) if b)
                             + ": the standard deviations hold only if the lens model were right (see "
                             "the model check below)."))
    # rig extrinsics
    if len(m.cameras) > 1:
        rows = []
        for c in range(1, len(m.cameras)):
            T = np.asarray(m.T_cam_cam0[c], float)
            r = np.rad2deg(geo.rotvec_from_matrix(T[:3, :3]))
            s = cal.rig_std(c) if cal is not None else None
            for k, axis in enumerate("xyz"):
                rows.append([esc(m.camera_names[c]) if k == 0 else "", axis, f"{r[k]:.5f}",
                             "—" if s is None else f"{np.rad2deg(s[k]):.2g}", f"{T[k, 3]:.4f}",
                             "—" if s is None else f"{s[3 + k]:.2g}"])
            rows.append(["", "norm", f"{np.linalg.norm(r):.5f}", "", f"{np.linalg.norm(T[:3, 3]):.4f}", ""])
        parts.append("<h3>Rig extrinsics <code>T_cam_cam0</code> (maps cam0 points into the camera)</h3>"
                     + table(["camera", "axis", "rotation vector [deg]", "±", "translation", "±"], rows, "num"))
    warp = cal.settings.get("board_warp") if cal is not None else None
    if warp:
        rows = [[f"warp{i + 1}", *_fmt(float(c), float(s))] for i, (c, s) in
                enumerate(zip(warp["coefficients"], warp["std"]))]
        parts.append(f"<h3>Board warp ({esc(warp['kind'])})</h3><p>The target's height above its plane, "
                     "estimated with the intrinsics (docs/lens-models.md), in the target's length unit: "
                     "<code>dz = warp1 (1 - xn^2) + warp2 (1 - yn^2)"
                     + (" + warp3 xn yn + warp4 xn (1 - yn^2) + warp5 yn (1 - xn^2)" if len(rows) == 5 else "")
                     + "</code>, xn, yn in [-1, 1] over the board.</p>"
                     + table(["coefficient", "value", "± std"], rows, "num"))
    parts.append('<p class="note">Settings, versions, provenance and timing: <a href="#settings">at the end</a>.'
                 "</p>")
    return "".join(parts)


def section_modelcheck(rep: Report) -> str:
    cal = rep.need_cal("model check")
    if not cal.model_check:
        raise _Omit("the calibration carries no model check (made before rigcal checked its models); "
                    "`rigcal calibrate` adds it")
    parts = ["<p>Every Stage 1 checks its lens model against the data (docs/model-check.md): the score test of "
             "each distortion term the fit leaves out (what adding it would gain, in chi-square units, and how far "
             "it would move fx, fy, cx, cy in the fit's own sigma), the residuals binned over the image and over "
             "the target against what the noise allows, and the difference of the models the even and the odd "
             "stations give against what the noise predicts.  Tests at the level alpha / m (Bonferroni over the "
             "camera's m tests).</p>"]
    sigma = math.sqrt(cal.covariance.sigma2)
    for c, name in enumerate(cal.camera_names):
        e = cal.model_check.get(name)
        if not isinstance(e, dict):
            continue
        verdict = (f'<p class="ok">{esc(name)}: the model is adequate for these data.</p>' if e.get("adequate")
                   else warning(f"{name}: the model is NOT adequate for these data: its standard deviations (above "
                                "and in the uncertainty section) hold only if the model were right, and are not "
                                "to be trusted."))
        parts.append(f"<h3>{esc(name)}</h3>" + verdict)
        rows = []
        for t in e.get("omitted_terms") or []:
            sh = t.get("shift_sigma") or {}
            rows.append([esc(t["term"]), f"{t['chi2']:.4g}", str(t["dof"]), f"{t['p']:.2g}",
                         *[f"{sh.get(k, 0.0):+.2g}" for k in ("fx", "fy", "cx", "cy")],
                         "<strong>missing</strong>" if t.get("missing") else ""])
        if rows:
            parts.append(table(["omitted term", "chi2", "dof", "p", "fx [σ]", "fy [σ]", "cx [σ]", "cy [σ]", ""],
                               rows, "num"))
        rs = e.get("residual_structure") or {}
        if rs.get("p") is not None:
            img_, tgt = rs.get("image", {}), rs.get("target", {})
            parts.append(f"<p>Residual structure: over the image chi2 {img_.get('statistic', 0):.4g} on "
                         f"{img_.get('dof')} dof (p {img_.get('p', 1):.2g}); over the target (bins by "
                         f"{esc(tgt.get('bins_by', ''))}) chi2 {tgt.get('statistic', 0):.4g} on {tgt.get('dof')} dof "
                         f"(p {tgt.get('p', 1):.2g}); combined p {rs['p']:.2g}.</p>")
            if img_.get("bins"):
                png, info = figures.binned_residual_map(cal, c, img_["bins"], sigma)
                parts.append(img(png, f"binned residuals of {name}",
                                 f"{esc(name)}: mean residual of each of {int(info['bins'])} image bins, drawn "
                                 f"<strong>{info['magnification']:g} times</strong> its length; colour: its size "
                                 "against the noise's sigma / sqrt(n).  Noise alone gives short arrows of random "
                                 "direction, mostly below 2."))
        cv = e.get("cross_validation") or {}
        if cv.get("p") is not None:
            parts.append(f"<p>Cross-validation ({cv['halves'][0]} and {cv['halves'][1]} stations, differenced at "
                         f"{cv['points']} observed image cells after the implied rotation): "
                         f"{cv['rms_px']:.3g} px RMS per axis against {cv['predicted_px']:.3g} px predicted by the "
                         f"noise; chi2 {cv['chi2']:.4g} on {cv['dof']} dof, p {cv['p']:.2g}.</p>")
        else:
            parts.append(f'<p class="note">Cross-validation not run: {esc(cv.get("reason", ""))}</p>')
        if e.get("refused"):
            parts.append(f'<p class="note">The automatic choice of terms refused {esc(", ".join(e["refused"]))}: '
                         "cross-validation did not confirm them.</p>")
    return "".join(parts)


def section_residuals(rep: Report) -> str:
    cal = rep.need_cal("residuals")
    items = []
    for c, name in enumerate(cal.camera_names):
        png, info = figures.residual_quiver(cal, c)
        sub = "" if info["step"] == 1 else f" (every {int(info['step'])}th of {int(info['inliers'])} shown)"
        items.append(img(png, f"residual vectors of {name}",
                         f"{esc(name)}: {int(info['arrows'])} inlier residuals{sub}, drawn "
                         f"<strong>{info['magnification']:g} times</strong> their length (the key arrow is "
                         f"{info['key']:g} px of residual); colour = |residual|; red x: {int(info['dropped'])} "
                         "dropped point(s)."))
    return ("<p>Residual = projected - observed pixel, drawn at the observed point. Systematic patterns "
            "(swirls, radial fans, one corner much worse) point at a distortion model that is too simple or at "
            "badly detected points; pure noise looks random.</p>" + grid(items))


def section_histogram(rep: Report) -> str:
    cal = rep.need_cal("residuals")
    items = []
    for c, name in enumerate(cal.camera_names):
        png, info = figures.residual_histogram(cal, c)
        items.append(img(png, f"residual histogram of {name}",
                         f"{esc(name)}: {int(info['n'])} inliers, RMS {_num(info['rms'])} px; "
                         f"{100 * info['beyond_3sigma']:.2f} % beyond 3 sigma (Gaussian: "
                         f"{100 * info['expected_beyond_3sigma']:.2f} %)."))
    sigma = math.sqrt(cal.covariance.sigma2)
    return ("<p>With independent Gaussian pixel noise of std sigma per coordinate (the model the calibration "
            "assumes), |residual| follows the Rayleigh density and |residual|<sup>2</sup>/sigma<sup>2</sup> the "
            "chi-square density with 2 degrees of freedom &mdash; what the CalLab manual says to expect "
            f"(&ldquo;camera error histograms are expected to present Chi-square distribution&rdquo;). Here sigma = "
            f"{_num(sigma)} px, the calibration's estimate from all residuals. A heavy tail means outliers; the "
            "manual's rule: the maximum error should be about three times the RMS.</p>" + grid(items))


def section_stations(rep: Report) -> str:
    cal = rep.need_cal("residuals per station")
    png, info = figures.station_bars(cal)
    order, per, overall, points = info["order"], info["per"], info["overall"], info["points"]
    if not order:
        raise _Omit("no station has an inlier residual.")
    n_shown = info["shown"]
    more = "" if n_shown == len(order) else f" (the {n_shown} worst of {len(order)} shown)"
    rows = [[esc(cal.station_names[s] or s)] + [_num(per[s, c]) for c in range(len(cal.cameras))]
            + [_num(overall[s]), str(int(points[s]))] for s in order[:10]]
    t = table(["station"] + [f"RMS {n} [px]" for n in cal.camera_names] + ["RMS [px]", "points"], rows, "num")
    unsolved = [cal.station_names[s] or str(s) for s, T in enumerate(cal.T_cam0_object) if T is None]
    note = f"<p class=\"note\">Not solved (no residuals): {esc(', '.join(unsolved))}.</p>" if unsolved else ""
    return (f"<p>RMS of the inlier residual norms per station, worst first{more}: the bar over all the "
            "station's cameras, a marker per camera. A station far above the rest is worth a look (motion blur, a "
            "misdetected board, a wrong pairing of the cameras' images).</p>" + img(png, "per-station RMS bars") +
            "<h3>The 10 worst stations</h3>" + t + note)


def section_outliers(rep: Report) -> str:
    cal = rep.need_cal("outlier rejection")
    if not cal.dropped:
        rej = cal.settings.get("reject")
        why = "outlier rejection was off." if rej is False else "outlier rejection dropped no point."
        raise _Omit(why)
    worst = sorted(cal.dropped, key=lambda d: -d.residual)
    rows = [[esc(cal.station_names[d.station] or d.station), esc(cal.camera_names[d.camera]), str(d.point_id),
             f"{d.residual:.3f}"] for d in worst[:MAX_OUTLIER_ROWS]]
    more = "" if len(worst) <= MAX_OUTLIER_ROWS else f" ({len(worst) - MAX_OUTLIER_ROWS} more not listed)"
    total = int(np.isfinite(cal.residuals[:, 0]).sum())
    k = cal.settings.get("reject_k")
    rule = f" beyond {k:g} times the robust RMS" if isinstance(k, (int, float)) else ""
    return (f"<p>{len(worst)} of {total} points dropped{rule} in {cal.settings.get('reject_rounds', '?')} round(s)"
            f"{more}; residual norm at the final solution, worst first.</p>"
            + table(["station", "camera", "point", "residual [px]"], rows, "num"))


def section_coverage(rep: Report) -> str:
    cal = rep.need_cal("observed points")
    items = []
    for c, name in enumerate(cal.camera_names):
        png, info = figures.coverage_map(cal, c)
        items.append(img(png, f"observation coverage of {name}",
                         f"{esc(name)}: {100 * info['covered']:.0f} % of the {info['cell']:.0f} px cells hold at "
                         "least one point (grey: none)."))
    return ("<p>Where the calibration has seen the target. Distortion is only determined where there are "
            "points: an empty border or corner means the model there is an extrapolation.</p>" + grid(items))


def section_distortion(rep: Report) -> str:
    m = rep.models
    items = []
    for c, (cam, name) in enumerate(zip(m.cameras, m.camera_names)):
        png, info = figures.distortion_map(cam, name)
        extra = (f"; hatched: {100 * info['failed']:.1f} % of the image where the model cannot be inverted"
                 if info["failed"] > 0 else "")
        items.append(img(png, f"distortion magnitude of {name}",
                         f"{esc(name)}: up to {_num(info['max'])} px{extra}."))
    return ("<p>At each image position the distance in pixels between where the lens put a point and where an "
            "ideal pinhole camera with the same camera matrix K would have put it (+: the principal point).</p>"
            + grid(items))


def _uncertainty_distance(rep: Report, c: int) -> tuple[float, str]:
    if rep.distance is not None:
        return float(rep.distance), "as asked"
    d = maps.median_depth(rep.cal, c)
    if d is not None:
        return d, "the median depth of the target over the stations"
    return maps.DEFAULT_IMPORTED_DISTANCE, ("the default for a model without station poses: "
                                            f"{maps.DEFAULT_IMPORTED_DISTANCE:g} length units")


def section_uncertainty(rep: Report) -> str:
    m = rep.models
    items, notes = [], []
    for c, (cam, name) in enumerate(zip(m.cameras, m.camera_names)):
        d, why = _uncertainty_distance(rep, c)
        frame = "the camera frame"
        try:
            if rep.cal is not None:
                try:
                    u, v, std = projection_std_map(m, c, d, grid=UNCERTAINTY_GRID, frame="boards")
                    frame = "the calibration targets (mrcal's definition)"
                except ValueError:
                    u, v, std = projection_std_map(m, c, d, grid=UNCERTAINTY_GRID)
            else:
                u, v, std = projection_std_map(m, c, d, grid=UNCERTAINTY_GRID)
        except ValueError as e:
            notes.append(f"{name}: {e}")
            continue
        std = np.array(std, float)
        ok = maps.invertible(cam, u, v)
        std[~ok] = np.nan
        if not np.isfinite(std).any():
            notes.append(f"{name}: the model cannot be inverted anywhere on the grid")
            continue
        png = figures.uncertainty_map(cam, name, u, v, std, d)
        hatched = "" if ok.all() else f"; hatched: where the model cannot be inverted ({100 * np.mean(~ok):.0f} %)"
        items.append(img(png, f"projection uncertainty of {name}",
                         f"{esc(name)}: distance {d:.4g} ({esc(why)}), point held fixed relative to {frame}; "
                         f"std {_num(float(np.nanmin(std)), '.3g')} to {_num(float(np.nanmax(std)), '.3g')} px"
                         f"{hatched}."))
    if not items:
        raise _Omit("no camera has a parameter covariance: " + "; ".join(notes))
    extra = "".join(f'<p class="note">{esc(n)}</p>' for n in notes)
    cal = rep.cal
    for c, name in enumerate(m.camera_names):
        e = (cal.model_check or {}).get(name) if cal is not None else None
        cv = (e or {}).get("cross_validation") or {}
        if cv.get("p") is not None:
            line = (f"{name}: cross-validation difference {cv['rms_px']:.3g} px RMS per axis against "
                    f"{cv['predicted_px']:.3g} px predicted by the noise (p {cv['p']:.2g}).")
            extra += (f'<p class="note">{esc(line)}</p>' if e.get("adequate") else
                      warning(line + " The model check failed: these std are not to be trusted."))
    return ("<p>How far the pixel of a fixed point at the given depth may move because the intrinsics are only "
            "known to their covariance (first order, std per axis: sqrt(trace(C)/2)). Large values towards the "
            "borders are normal where the coverage is thin.</p>" + grid(items) + extra)


def section_rig(rep: Report) -> str:
    m, cal = rep.models, rep.cal
    has_targets = cal is not None and any(T is not None for T in cal.T_cam0_object)
    if len(m.cameras) < 2 and not has_targets:
        raise _Omit(f"one camera and no target poses ({rep.origin}): nothing to place in 3-D.")
    png, info = figures.rig_view(m.cameras, m.camera_names, m.T_cam_cam0, cal)
    what = f"{int(info['targets'])} target poses (observed extent, colour by station order)" if has_targets else \
        "no target poses (the model has none)"
    return (f"<p>Cameras as frusta (drawn {info['frustum_depth']:.3g} length units deep) and {what}, in the cam0 "
            "frame; the 3-D view shows the camera's -y axis up.</p>" + img(png, "3-D view of the rig and targets"))


def section_handeye(rep: Report) -> str:
    cal = rep.cal
    if cal is None:
        raise _Omit(f"{rep.origin} carries no hand-eye result.")
    he = cal.handeye
    if he is None:
        raise _Omit("the calibration has no hand-eye result (run `rigcal handeye` or `calibrate --handeye`).")
    parts = []
    solver = he.solver
    ok = he.solver_converged
    msg = (f"Set-up <strong>{esc(he.setup)}</strong>, method <strong>{esc(he.method)}</strong>; "
           f"termination: <strong>{esc(solver.get('termination', '?'))}</strong>")
    if "iterations" in solver:
        msg += f" after {solver['iterations']} iterations"
    if "ratio_iterations" in solver:
        msg += (f"; precision ratio self-consistent after {solver['ratio_iterations']} re-estimation(s)"
                if solver.get("ratio_converged", True) else
                f"; precision ratio NOT self-consistent after {solver['ratio_iterations']} re-estimation(s)")
    parts.append(f'<p class="ok">{msg}.</p>' if ok else warning(msg + ". The minimisation or the ratio "
                                                               "re-estimation did not converge."))
    std = he.std()
    rows = []
    for key, name, T in (("X", he.frame_names[0], he.X), ("Z", he.frame_names[1], he.Z)):
        r = np.rad2deg(geo.rotvec_from_matrix(T[:3, :3]))
        for k, axis in enumerate("xyz"):
            sr, st = std.get(f"{key}.r{axis}"), std.get(f"{key}.t{axis}")
            rows.append([f"<code>{esc(name)}</code> ({key})" if k == 0 else "", axis, f"{r[k]:.4f}",
                         "—" if sr is None else f"{math.degrees(sr):.2g}", f"{T[k, 3]:.4f}",
                         "—" if st is None else f"{st:.2g}"])
        rows.append(["", "norm", f"{np.linalg.norm(r):.4f}", "", f"{np.linalg.norm(T[:3, 3]):.4f}", ""])
    parts.append(table(["transform", "axis", "rotation vector [deg]", "±", "translation", "±"], rows, "num"))
    sig = [f"positioning precision per axis: sigma_t = <strong>{_num(he.sigma_t)}</strong> length units, "
           f"sigma_r = <strong>{_num(he.sigma_r_deg)}</strong> deg"
           + (f" (ratio {_num(he.ratio_per_rad)} per rad)" if he.ratio_per_rad else "")]
    ps = he.pattern_scale
    if ps:
        sig.append("pattern scale: " + ", ".join(f"{esc(k)} {_num(v, '.6g')}" for k, v in ps.items()
                                                 if isinstance(v, (int, float))))
    parts.append("<p>" + "; ".join(sig) + ".</p>")
    s3 = he.stage3
    if s3 is None or not s3.stations:
        parts.append('<p class="omitted" id="omitted-stage3">Stage 3 histograms: left out &mdash; the hand-eye '
                     "result has no Stage 3 part.</p>")
        return "".join(parts)
    parts.append("<h3>Stage 3: the positioning system's accuracy</h3>")
    parts.append(f"<p>World->TCP error per station as X and Z imply it (the robot's share): RMS "
                 f"{_num(s3.translation_error_rms)} length units and {_num(s3.rotation_error_rms_deg)} "
                 f"deg; estimated per-axis sigmas {_num(s3.sigma_t)} and {_num(s3.sigma_r_deg)} deg. "
                 f"Reprojection RMS through X, Z with the measured robot poses "
                 f"{_num(s3.reprojection_rms())} px, with the corrected poses "
                 f"{_num(s3.reprojection_rms(corrected=True))} px (close to the Stage 1 RMS when the error model "
                 "fits).</p>")
    parts.append(img(figures.handeye_histograms(he), "Stage 3 error histograms",
                     "Histograms of the per-station errors; the curves are the densities of |e| for a 3-D Gaussian "
                     "with the estimated per-axis sigma (Maxwell), for reference."))
    order = sorted(range(len(s3.stations)), key=lambda k: -float(s3.translation_error[k]))
    rows = [[esc(s3.stations[k]), _num(s3.translation_error[k]), _num(s3.rotation_error_deg[k]),
             _num(s3.reprojection_rms_measured[k]), _num(s3.reprojection_rms_corrected[k])] for k in order]
    parts.append("<details open><summary>Per station, worst translation first</summary>"
                 + table(["station", "translation error", "rotation error [deg]", "reprojection measured [px]",
                          "reprojection corrected [px]"], rows, "num") + "</details>")
    return "".join(parts)


def _versions() -> dict[str, str]:
    v = {"rigcal (this report)": __version__, "python": platform.python_version(), "numpy": np.__version__}
    try:
        import cv2  # OpenCV's version for the provenance; a .pts-only report need not load it
        v["opencv"] = cv2.__version__
    except Exception:  # noqa: BLE001 - a missing module is a fact to report, not an error
        v["opencv"] = "not installed"
    for mod in ("scipy", "matplotlib"):
        try:
            v[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001
            v[mod] = "not installed"
    v["platform"] = platform.platform()
    return v


def section_settings(rep: Report) -> str:
    cal = rep.cal
    parts = []
    if cal is not None:
        parts.append("<h3>Settings</h3>" + (kv_table(cal.settings) if cal.settings else "<p>none recorded</p>"))
    else:
        parts.append(f"<p>Source: {esc(rep.models.source or 'not recorded')} (format {esc(rep.models.format)}); "
                     "an imported model records no rigcal settings.</p>")
    parts.append("<h3>Versions</h3>" + kv_table(_versions()))
    if cal is not None:
        prov = dict(cal.provenance)
        inputs = prov.pop("inputs", None)
        parts.append("<h3>Provenance</h3>" + kv_table(prov))
        if inputs:
            shown = [esc(p) for p in inputs[:20]]
            more = f"<li>... {len(inputs) - 20} more</li>" if len(inputs) > 20 else ""
            parts.append(f"<p>Inputs ({len(inputs)}):</p><ul class=\"inputs\">"
                         + "".join(f"<li><code>{p}</code></li>" for p in shown) + more + "</ul>")
        parts.append("<h3>Timing</h3>" + (kv_table({k: f"{v:.3f} s" if isinstance(v, (int, float)) else v
                                                    for k, v in cal.timing.items()})
                                          if cal.timing else "<p>none recorded</p>"))
        if cal.handeye is not None:
            parts.append(f"<p>Hand-eye: {cal.handeye.seconds:.3f} s.</p>")
    return "".join(parts)


BUILDERS: dict[str, Callable[[Report], str]] = {
    "summary": section_summary, "modelcheck": section_modelcheck, "residuals": section_residuals,
    "histogram": section_histogram,
    "stations": section_stations, "outliers": section_outliers, "coverage": section_coverage,
    "distortion": section_distortion, "uncertainty": section_uncertainty, "rig": section_rig,
    "handeye": section_handeye, "settings": section_settings,
}

CSS = """
body{font:14px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,"DejaVu Sans",sans-serif;color:#1d1d1f;
 margin:0 auto;max-width:1240px;padding:0 20px 40px;background:#fff}
header{border-bottom:2px solid #2c5d8f;margin-bottom:8px;padding:14px 0 6px}
h1{font-size:24px;margin:0 0 4px}h2{font-size:19px;margin:0 0 8px;color:#2c5d8f}h3{font-size:15px;margin:14px 0 6px}
nav{font-size:13px;margin:6px 0 10px}nav a{margin-right:12px}
section{border-top:1px solid #d8dee6;padding:14px 0 10px}
figure{margin:6px 0;text-align:center}figure img{max-width:100%;height:auto;border:1px solid #eee}
figcaption{font-size:12.5px;color:#444;text-align:left;margin-top:3px}
.grid{display:grid;grid-template-columns:repeat(auto-fit,minmax(520px,1fr));gap:10px 18px}
table{border-collapse:collapse;margin:6px 0;font-size:13px}
th,td{border:1px solid #d0d7de;padding:2px 8px}th{background:#f0f3f6;text-align:left}
table.num td{text-align:right;font-variant-numeric:tabular-nums}table.num td:first-child{text-align:left}
table.kv td:first-child{white-space:nowrap}code{font-size:12.5px;word-break:break-all}
.warning{background:#fdecea;border-left:5px solid #c0392b;padding:6px 10px;color:#7b1d12}
.ok{background:#eef7ee;border-left:5px solid #3c8d3c;padding:6px 10px}
.omitted{color:#666;font-style:italic;margin:4px 0;padding-left:8px;border-left:3px solid #ccc}
.note{color:#555;font-size:13px}ul.inputs{font-size:12.5px;margin:2px 0}
"""


def render_report(source: Calibration | ModelSet, distance: float | None = None) -> str:
    """The report as one HTML string (see the module docstring)."""
    if distance is not None and not (math.isfinite(float(distance)) and float(distance) > 0):
        raise InputError(f"the distance must be a positive number, got {distance}")
    rep = Report.of(source, distance)
    done: list[str] = []
    present: list[tuple[str, str]] = []
    for sid, title in SECTIONS:
        try:
            body = BUILDERS[sid](rep)
        except _Omit as e:
            done.append(f'<p class="omitted" id="omitted-{sid}"><strong>{esc(title)}</strong>: left out &mdash; '
                        f"{esc(e)}</p>")
            continue
        present.append((sid, title))
        done.append(f'<section id="{sid}"><h2>{esc(title)}</h2>{body}</section>')
    m = rep.models
    label = m.source or (", ".join(map(str, rep.cal.provenance.get("inputs", [])[:1])) if rep.cal else "")
    created = rep.cal.provenance.get("created", "") if rep.cal is not None else ""
    nav = "".join(f'<a href="#{sid}">{esc(t)}</a>' for sid, t in present)
    sub = f"{len(m.cameras)} camera(s): {esc(', '.join(m.camera_names))} &middot; {esc(rep.origin)}"
    if created:
        sub += f" &middot; calibrated {esc(created)}"
    if label and label != m.source:
        sub += f" &middot; <code>{esc(label)}</code>"
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>rigcal report: {esc(', '.join(m.camera_names))}</title><style>{CSS}</style></head><body>"
            f"<header><h1>rigcal calibration report</h1><div>{sub}</div><nav>{nav}</nav></header>"
            + "\n".join(done) + "\n</body></html>\n")


def write_report(source: Calibration | ModelSet, path: str | os.PathLike, overwrite: bool = False,
                 distance: float | None = None) -> Path:
    """Write the self-contained HTML report of ``source`` to ``path``; returns the path.

    Refuses to replace an existing file unless ``overwrite`` (FileExistsError).  ``distance`` (target
    length units) is the depth of the projection-uncertainty map; default: the median depth of the
    target over the stations, or 1000 for a model without stations.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise OutputExistsError(path)
    if not path.resolve().parent.is_dir():
        raise InputError(f"{path.parent}: no such folder")
    text = render_report(source, distance)
    return write_text_atomic(path, text, overwrite=overwrite)
