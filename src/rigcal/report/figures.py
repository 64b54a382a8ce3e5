"""The report's plots (matplotlib, Agg backend), each returned as PNG bytes.

Every function builds one figure, renders it and closes it; none keeps pyplot state.  Image-plane
plots use rigcal's pixel convention: (0, 0) the centre of the upper-left pixel, u right, v down,
the axes spanning the image's pixel edges (-0.5 .. width - 0.5).
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.colors import LogNorm  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from rigcal.camera import CameraModel  # noqa: E402
from rigcal.errors import InputError, OutputExistsError  # noqa: E402
from rigcal.report import maps  # noqa: E402
from rigcal.result import Calibration, HandEyeResult  # noqa: E402

if TYPE_CHECKING:  # pragma: no cover
    from rigcal.analysis.diff import DiffResult

Array = NDArray[np.float64]

DPI = 80
#: width, height of a per-camera image-plane figure (inches)
IMAGE_FIG = (6.4, 5.0)
MAX_ARROWS = 20000
MAX_BARS = 40


def to_png(fig: Any, dpi: int = DPI) -> bytes:
    """Render ``fig`` as PNG bytes and close it."""
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    finally:
        plt.close(fig)
    return buf.getvalue()


def nice_number(x: float) -> float:
    """1, 2 or 5 times a power of ten, the nearest at or below ``x`` (x > 0)."""
    if not (x > 0 and math.isfinite(x)):
        return 1.0
    e = math.floor(math.log10(x))
    for m in (5.0, 2.0, 1.0):
        if m * 10 ** e <= x:
            return m * 10 ** e
    return 10 ** e


def _image_axes(ax: Any, cam: CameraModel) -> None:
    ax.set_xlim(-0.5, cam.width - 0.5)
    ax.set_ylim(cam.height - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")


def _fig(size: tuple[float, float] = IMAGE_FIG, **kw: Any) -> tuple[Any, Any]:
    return plt.subplots(figsize=size, layout="constrained", **kw)


# --------------------------------------------------------------------------------------------
# residuals
# --------------------------------------------------------------------------------------------

def residual_quiver(cal: Calibration, c: int) -> tuple[bytes, dict[str, float]]:
    """Inlier residual vectors (projected - observed) at the observed points, magnified; dropped points
    marked.  Returns the PNG and ``{"magnification", "key", "arrows", "inliers", "dropped"}``."""
    cam = cal.cameras[c]
    o = cal.observations
    sel = (o.camera == c) & cal.inlier & np.all(np.isfinite(cal.residuals), axis=1)
    uv, r = o.image_points[sel], cal.residuals[sel]
    dropped = (o.camera == c) & ~cal.inlier & np.all(np.isfinite(cal.residuals), axis=1)
    n = len(uv)
    step = max(1, int(math.ceil(n / MAX_ARROWS)))
    uv_s, r_s = uv[::step], r[::step]
    norms = np.linalg.norm(r, axis=1)
    typical = float(np.percentile(norms, 95)) if n else 1.0
    diag = math.hypot(cam.width, cam.height)
    mag = nice_number(0.04 * diag / typical) if typical > 0 else 1.0
    key = nice_number(typical) if typical > 0 else 1.0
    fig, ax = _fig()
    q = ax.quiver(uv_s[:, 0], uv_s[:, 1], r_s[:, 0] * mag, r_s[:, 1] * mag, norms[::step], angles="xy",
                  scale_units="xy", scale=1.0, cmap="viridis", width=0.003)
    if n:
        fig.colorbar(q, ax=ax, shrink=0.7, label="|residual| [px]")
        ax.quiverkey(q, 0.80, 1.03, key * mag, f"{key:g} px", labelpos="E", coordinates="axes")
    if dropped.any():
        d = o.image_points[dropped]
        ax.plot(d[:, 0], d[:, 1], "x", color="red", ms=7, mew=1.5, label=f"dropped ({int(dropped.sum())})")
        ax.legend(loc="lower right", fontsize=8, framealpha=0.8)
    _image_axes(ax, cam)
    ax.set_title(f"{cal.camera_names[c]}: residuals x{mag:g}", loc="left", fontsize=10)
    return to_png(fig), {"magnification": mag, "key": key, "arrows": float(len(uv_s)), "inliers": float(n),
                         "dropped": float(dropped.sum()), "step": float(step)}


def binned_residual_map(cal: Calibration, c: int, bins: list[dict], sigma: float) -> tuple[bytes, dict[str, float]]:
    """The model check's residual-vector map (rigcal.analysis.model_check): each image bin's mean residual
    at the bin's centre, magnified; the colour is its size against what the noise allows there,
    ``|mean| / (sigma / sqrt(n))``.  Returns the PNG and ``{"magnification", "key", "bins"}``."""
    cam = cal.cameras[c]
    u = np.array([b["u"] for b in bins], float)
    v = np.array([b["v"] for b in bins], float)
    m = np.array([[b["mean_u"], b["mean_v"]] for b in bins], float).reshape(-1, 2)
    n = np.array([b["n"] for b in bins], float)
    z = np.linalg.norm(m, axis=1) / (sigma / np.sqrt(np.maximum(n, 1.0))) if sigma > 0 else np.zeros(len(n))
    typical = float(np.max(np.linalg.norm(m, axis=1), initial=0.0))
    diag = math.hypot(cam.width, cam.height)
    mag = nice_number(0.08 * diag / typical) if typical > 0 else 1.0
    key = nice_number(typical) if typical > 0 else 1.0
    fig, ax = _fig()
    q = ax.quiver(u, v, m[:, 0] * mag, m[:, 1] * mag, z, angles="xy", scale_units="xy", scale=1.0, cmap="magma_r",
                  width=0.006, clim=(0.0, max(4.0, float(np.max(z, initial=0.0)))))
    if len(u):
        fig.colorbar(q, ax=ax, shrink=0.7, label="|mean| / (sigma / sqrt(n))")
        ax.quiverkey(q, 0.80, 1.03, key * mag, f"{key:.2g} px", labelpos="E", coordinates="axes")
    _image_axes(ax, cam)
    ax.set_title(f"{cal.camera_names[c]}: mean residual per bin x{mag:g}", loc="left", fontsize=10)
    return to_png(fig), {"magnification": mag, "key": key, "bins": float(len(u))}


def residual_histogram(cal: Calibration, c: int) -> tuple[bytes, dict[str, float]]:
    """|r| of the inliers against the Rayleigh density of sigma = sqrt(sigma2), and |r|^2 / sigma^2 against
    the chi-square density with 2 degrees of freedom (log scale, to show the tail)."""
    o = cal.observations
    sel = (o.camera == c) & cal.inlier & np.all(np.isfinite(cal.residuals), axis=1)
    norms = np.linalg.norm(cal.residuals[sel], axis=1)
    sigma = math.sqrt(max(cal.covariance.sigma2, 0.0))
    if not sigma > 0:                  # no estimate (or exact data): the residuals' own, or a token scale
        sigma = float(np.sqrt(np.mean(norms ** 2) / 2)) if norms.size else 0.0
        sigma = sigma if sigma > 0 else 1e-3
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9.6, 3.8), layout="constrained")
    top = max(float(norms.max()) if norms.size else 0.0, 4.5 * sigma)
    bins = np.linspace(0, top, 41)
    a1.hist(norms, bins=bins, density=True, color="#8fb3d9", edgecolor="#4a77a8", lw=0.5, label="inliers")
    x = np.linspace(0, top, 300)
    a1.plot(x, maps.rayleigh_pdf(x, sigma), "k-", lw=1.5, label=f"Rayleigh, sigma {sigma:.3g} px")
    rms = float(np.sqrt(np.mean(norms ** 2))) if norms.size else float("nan")
    if norms.size:
        a1.axvline(3 * rms, color="#c0392b", ls="--", lw=1, label=f"3 x RMS = {3 * rms:.3g} px")
    a1.set_xlabel("|residual| [px]")
    a1.set_ylabel("density [1/px]")
    a1.legend(fontsize=8)
    a1.set_title(f"{cal.camera_names[c]}: residual norms", loc="left", fontsize=10)
    z = norms ** 2 / sigma ** 2
    ztop = max(float(z.max()) if z.size else 0.0, 20.0)
    a2.hist(z, bins=np.linspace(0, ztop, 41), density=True, color="#a9d18e", edgecolor="#5b8f3d", lw=0.5,
            label="inliers")
    xz = np.linspace(0, ztop, 300)
    a2.plot(xz, 0.5 * np.exp(-0.5 * xz), "k-", lw=1.5, label="chi-square, 2 dof")
    a2.set_yscale("log")
    a2.set_ylim(bottom=max(1e-5, 0.2 / max(z.size, 1) / (ztop / 40)))
    a2.set_xlabel("|residual|^2 / sigma^2")
    a2.set_ylabel("density")
    a2.legend(fontsize=8)
    a2.set_title("normalised squared norms (log scale)", loc="left", fontsize=10)
    beyond = float(np.mean(norms > 3 * sigma)) if norms.size else float("nan")
    return to_png(fig), {"sigma": sigma, "rms": rms, "n": float(norms.size), "beyond_3sigma": beyond,
                         "expected_beyond_3sigma": math.exp(-4.5)}


def station_bars(cal: Calibration) -> tuple[bytes, dict[str, Any]]:
    """Per-station RMS of the inlier residuals, worst first: a bar per station (all its cameras), a marker
    per camera."""
    per, overall, points = maps.station_rms(cal)
    valid = np.flatnonzero(np.isfinite(overall))
    order = valid[np.argsort(-overall[valid], kind="stable")]
    shown = order[:MAX_BARS]
    C = len(cal.cameras)
    fig, ax = plt.subplots(figsize=(7.5, 1.3 + 0.2 * max(len(shown), 3)), layout="constrained")
    y = np.arange(len(shown))
    ax.barh(y, overall[shown], height=0.7, color="#c9d6e3", edgecolor="#7a93ad", lw=0.5, label="all cameras")
    colors = plt.get_cmap("tab10")
    markers = "os^Dv<>ph*"
    for c in range(C):
        ax.plot(per[shown, c], y, markers[c % len(markers)], color=colors(c % 10), ms=4.5, ls="none",
                label=cal.camera_names[c])
    ax.axvline(cal.rms, color="#555", ls="--", lw=1, label=f"overall RMS {cal.rms:.3g} px")
    ax.set_yticks(y, [cal.station_names[s] or str(s) for s in shown], fontsize=7 if len(shown) > 30 else 8)
    ax.set_ylim(len(shown) - 0.5, -0.5)
    ax.set_xlim(left=0)
    ax.set_xlabel("RMS residual [px]")
    ax.legend(fontsize=7, loc="lower right", ncols=2 if C > 3 else 1, framealpha=0.85)
    ax.grid(axis="x", alpha=0.3)
    ax.set_title("per-station RMS, worst first", loc="left", fontsize=10)
    return to_png(fig), {"order": order.tolist(), "shown": len(shown), "per": per, "overall": overall,
                         "points": points}


# --------------------------------------------------------------------------------------------
# image-plane maps
# --------------------------------------------------------------------------------------------

def coverage_map(cal: Calibration, c: int) -> tuple[bytes, dict[str, float]]:
    cam = cal.cameras[c]
    ue, ve, counts = maps.coverage_histogram(cal, c)
    fig, ax = _fig()
    shown = np.where(counts > 0, counts, np.nan)
    m = ax.pcolormesh(ue, ve, shown, cmap="magma_r", shading="flat")
    fig.colorbar(m, ax=ax, shrink=0.7, label="observed points per cell")
    _image_axes(ax, cam)
    ax.set_facecolor("#f4f4f4")
    covered = float(np.mean(counts > 0))
    ax.set_title(f"{cal.camera_names[c]}: coverage, {ue[1] - ue[0]:.0f} px cells, {100 * covered:.0f} % covered",
                 loc="left", fontsize=10)
    return to_png(fig), {"covered": covered, "cell": float(ue[1] - ue[0])}


def _levels(z: Array, log: bool) -> tuple[Array, Any]:
    lo, hi = float(np.nanmin(z)), float(np.nanmax(z))
    if log and lo > 0 and hi / lo > 8:
        return np.geomspace(lo, hi * 1.0001, 13), LogNorm(lo, hi * 1.0001)
    return MaxNLocator(12).tick_values(lo, hi), None


def _contour_map(cam: CameraModel, u: Array, v: Array, z: Array, title: str, label: str, cmap: str,
                 log: bool = False) -> bytes:
    """Filled contours of ``z`` over the image; ``log``: geometric levels when z spans more than a factor 8."""
    fig, ax = _fig()
    finite = np.isfinite(z)
    if finite.any() and np.nanmax(z) > np.nanmin(z):
        levels, norm = _levels(z, log)
        cf = ax.contourf(u, v, z, levels=levels, cmap=cmap, norm=norm)
        cs = ax.contour(u, v, z, levels=levels, colors="k", linewidths=0.5)
        ax.clabel(cs, levels[1:-1:2], fontsize=7, fmt="%.3g")
        cb = fig.colorbar(cf, ax=ax, shrink=0.7, label=label)
        if norm is not None:
            cb.set_ticks(levels[::2], labels=[f"{x:.3g}" for x in levels[::2]])
    else:
        value = float(np.nanmax(z)) if finite.any() else float("nan")
        ax.text(0.5, 0.5, f"constant: {value:.3g}", transform=ax.transAxes, ha="center")
    if not finite.all():
        ax.contourf(u, v, (~finite).astype(float), levels=[0.5, 1.5], colors="none", hatches=["//"])
    ax.plot([cam.cx], [cam.cy], "+", color="white", ms=12, mew=2)
    ax.plot([cam.cx], [cam.cy], "+", color="black", ms=10, mew=1)
    _image_axes(ax, cam)
    ax.set_title(title, loc="left", fontsize=10)
    return to_png(fig)


def distortion_map(cam: CameraModel, name: str) -> tuple[bytes, dict[str, float]]:
    u, v, d = maps.distortion_displacement(cam)
    png = _contour_map(cam, u, v, d, f"{name}: |distorted - undistorted| (+ principal point)", "displacement [px]",
                       "YlOrRd")
    return png, {"max": float(np.nanmax(d)) if np.isfinite(d).any() else float("nan"),
                 "failed": float(np.mean(~np.isfinite(d)))}


def uncertainty_map(cam: CameraModel, name: str, u: Array, v: Array, std: Array, distance: float) -> bytes:
    return _contour_map(cam, np.asarray(u, float), np.asarray(v, float), np.asarray(std, float),
                        f"{name}: projection std at distance {distance:.4g}", "std of the projection [px]",
                        "viridis", log=True)


# --------------------------------------------------------------------------------------------
# the rig in 3-D
# --------------------------------------------------------------------------------------------

def _plot3(ax: Any, p: Array, *args: Any, **kw: Any) -> None:
    """Plot cam0-frame points with the camera's y axis (down) shown as -Z (up)."""
    ax.plot(p[:, 0], p[:, 2], -p[:, 1], *args, **kw)


def rig_view(cameras: Sequence[CameraModel], names: Sequence[str], T_cam_cam0: Sequence[Array],
             cal: Calibration | None) -> tuple[bytes, dict[str, float]]:
    """The cameras' frusta and the target poses in the cam0 frame: a 3-D view and a top view."""
    poses = maps.camera_poses(list(T_cam_cam0))
    outlines = maps.target_outlines(cal) if cal is not None else []
    centres = np.array([T[:3, 3] for T in poses])
    depth = maps.median_depth(cal, 0) if cal is not None else None
    baseline = float(np.max(np.linalg.norm(centres - centres[0], axis=1))) if len(centres) > 1 else 0.0
    size = 0.2 * depth if depth else (0.6 * baseline if baseline > 0 else 1.0)
    fig = plt.figure(figsize=(11.0, 5.2), layout="constrained")
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    top = fig.add_subplot(1, 2, 2)
    colors = plt.get_cmap("tab10")
    pts_all = [centres]
    for c, (cam, T) in enumerate(zip(cameras, poses)):
        f = maps.frustum(cam, T, size)
        pts_all.append(f)
        col = colors(c % 10)
        for k in range(1, 5):
            seg = f[[0, k]]
            _plot3(ax, seg, color=col, lw=1)
            top.plot(seg[:, 0], seg[:, 2], color=col, lw=1)
        ring = f[[1, 2, 3, 4, 1]]
        _plot3(ax, ring, color=col, lw=1.5, label=names[c])
        top.plot(ring[:, 0], ring[:, 2], color=col, lw=1.5, label=names[c])
    cmap = plt.get_cmap("viridis")
    n = max(len(outlines), 1)
    for k, (s, rect) in enumerate(outlines):
        col = cmap(k / max(n - 1, 1))
        pts_all.append(rect)
        _plot3(ax, rect, color=col, lw=0.9, alpha=0.8)
        top.plot(rect[:, 0], rect[:, 2], color=col, lw=0.9, alpha=0.8)
    allp = np.concatenate(pts_all)
    lo, hi = allp.min(0), allp.max(0)
    mid, half = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2, 1e-9) * 1.05
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[2] - half, mid[2] + half)
    ax.set_zlim(-mid[1] - half, -mid[1] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (cam0)")
    ax.set_ylabel("z (cam0, forward)")
    ax.set_zlabel("-y (cam0, up)")
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(5))
    ax.view_init(elev=22, azim=-62)
    ax.legend(fontsize=8, loc="upper left")
    ax.set_title("cameras and target poses, cam0 frame", loc="left", fontsize=10)
    top.set_aspect("equal", adjustable="datalim")
    top.set_xlabel("x (cam0)")
    top.set_ylabel("z (cam0, forward)")
    top.grid(alpha=0.3)
    top.set_title("top view (looking down the -y axis)", loc="left", fontsize=10)
    return to_png(fig), {"targets": float(len(outlines)), "frustum_depth": size}


# --------------------------------------------------------------------------------------------
# hand-eye Stage 3
# --------------------------------------------------------------------------------------------

def handeye_histograms(he: HandEyeResult) -> bytes:
    """Stage 3: histograms of the per-station world->TCP translation and rotation errors, with the
    Maxwell densities (|e| of a 3-D Gaussian) of the estimated per-axis sigmas for reference (PNG bytes).

    ``he.stage3`` must be there (ValueError otherwise).
    """
    s3 = he.stage3
    if s3 is None:
        raise InputError("the hand-eye result has no Stage 3 part to plot")
    t = np.array(s3.translation_error, float)
    r = np.array(s3.rotation_error_deg, float)
    fig, axes = plt.subplots(1, 2, figsize=(9.6, 3.6), layout="constrained")
    for ax, x, sigma, unit, what, col in ((axes[0], t, s3.sigma_t, "length units", "translation", "#8fb3d9"),
                                          (axes[1], r, s3.sigma_r_deg, "deg", "rotation", "#f5b971")):
        x = x[np.isfinite(x)]
        top = max(float(x.max()) if x.size else 0.0, 3.5 * sigma if sigma and sigma > 0 else 0.0) or 1.0
        nb = int(np.clip(np.sqrt(max(x.size, 1)) * 2, 6, 30))
        bins = np.linspace(0, top * 1.02, nb + 1)
        ax.hist(x, bins=bins, color=col, edgecolor="#555", lw=0.5, label=f"{x.size} stations")
        if sigma and sigma > 0 and math.isfinite(sigma):
            xs = np.linspace(0, bins[-1], 300)
            ax.plot(xs, x.size * (bins[1] - bins[0]) * maps.maxwell_pdf(xs, sigma), "k-", lw=1.3,
                    label=f"Maxwell, sigma {sigma:.3g} per axis")
        ax.set_xlabel(f"{what} error [{unit}]")
        ax.set_ylabel("stations")
        ax.legend(fontsize=8)
        ax.set_title(f"world->TCP {what} error per station", loc="left", fontsize=10)
    return to_png(fig)


# --------------------------------------------------------------------------------------------

def plot_difference(result: "DiffResult", path: str | Path, overwrite: bool = False, arrow_scale: float | None = None
                    ) -> Path:
    """Write a PNG map of a :class:`DiffResult`: the norms as a heat map, the vectors as arrows.

    The arrows are drawn on the grid, magnified so that the longest one spans about one grid cell
    (``arrow_scale`` pixels of image per pixel of difference overrides it; the factor is in the
    title).  The nine test points are marked.  matplotlib's Agg canvas, no display needed.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise OutputExistsError(path)
    u, v = result.u, result.v
    w = float(u[-1] - u[0]) or 1.0
    h = float(v[-1] - v[0]) or 1.0
    fig = Figure(figsize=(8.0, 8.0 * h / w + 0.8), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    du, dv = (u[1] - u[0]), (v[1] - v[0])
    im = ax.imshow(result.norms, origin="upper", cmap="viridis", interpolation="bilinear",
                   extent=(u[0] - du / 2, u[-1] + du / 2, v[-1] + dv / 2, v[0] - dv / 2))
    fig.colorbar(im, ax=ax, label="|difference| (px)", shrink=0.8)
    longest = float(np.nanmax(result.norms)) if np.any(np.isfinite(result.norms)) else 0.0
    scale = arrow_scale if arrow_scale is not None else (min(du, dv) / longest if longest > 0 else 1.0)
    vec = np.nan_to_num(result.vectors)
    ax.quiver(result.q[..., 0], result.q[..., 1], vec[..., 0] * scale, vec[..., 1] * scale, color="white",
              angles="xy", scale_units="xy", scale=1.0, width=0.003)
    ax.plot(result.nine[:, 0], result.nine[:, 1], "r+", markersize=8)
    ax.set_xlim(u[0] - du / 2, u[-1] + du / 2)
    ax.set_ylim(v[-1] + dv / 2, v[0] - dv / 2)
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    fit = f"rotation fitted ({result.rotation_deg:.3g} deg)" if result.fit_rotation else "no rotation fitted"
    dist = "infinity" if result.distance is None else f"{result.distance:g}"
    ax.set_title(f"{result.names[0]} vs {result.names[1]}: RMS {result.rms:.3g} px, max {result.max:.3g} px\n"
                 f"distance {dist}, {fit}; arrows x{scale:.3g}", fontsize=9)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", bbox_inches="tight")
    return path
