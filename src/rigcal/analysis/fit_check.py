"""Is a fitted lens model one-to-one over the image?  A fold (two directions imaged at one pixel, or the
projection turning back) makes unprojection ambiguous and the model useless there.

Over a grid of pixels covering the image every pixel is unprojected (each unprojection converge-checked
by projecting the ray back: it must land within ``ROUNDTRIP_TOL_PX``), and the rays are mapped to their
stereographic coordinates ``s = 2 (x, y) / (1 + z)`` (defined for every direction but straight back).
On a one-to-one model the map pixel -> s keeps its orientation: the Jacobian determinant of the grid's
cells, by finite differences, has one sign.  A cell with the other sign is a fold; a pixel whose ray
does not round-trip is outside the model's invertible region.  The region the observations covered
(the grid nodes next to an observed pixel) is checked on its own too: a fold there means the fit is not to be trusted,
one only beyond it a model not to be used out there.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from rigcal.camera import CameraModel, grid_shape, pixel_grid

Array = NDArray[np.float64]

#: a pixel's unprojection counts as converged when its ray projects back within this many pixels
ROUNDTRIP_TOL_PX = 1e-6


@dataclass
class FitCheck:
    """The outcome of :func:`check_invertible`."""

    grid: tuple[int, int]               # pixels along u and v
    invertible_fraction: float          # of the grid's pixels whose unprojection converged and round-trips
    folded_fraction: float              # of the grid's cells whose orientation is reversed
    covered_folded_fraction: float      # the same next to the observations (0 without them)
    covered_invertible_fraction: float  # of the grid's pixels next to the observations
    roundtrip_max_px: float             # the largest round-trip error of the converged pixels

    @property
    def ok(self) -> bool:
        """No fold and nothing left un-unprojected where the observations were."""
        return self.covered_folded_fraction == 0.0 and self.covered_invertible_fraction == 1.0

    def warnings(self, name: str) -> list[str]:
        """One line per finding worth telling, for camera ``name``."""
        out = []
        if self.covered_folded_fraction > 0 or self.covered_invertible_fraction < 1:
            out.append(f"camera {name}: the fitted model is not one-to-one where the observations are "
                       f"({100 * self.covered_folded_fraction:.2g} % of the covered image folded, "
                       f"{100 * (1 - self.covered_invertible_fraction):.2g} % not invertible): do not trust it; "
                       f"try fewer distortion terms or another --model")
        elif self.folded_fraction > 0 or self.invertible_fraction < 1:
            out.append(f"camera {name}: beyond the observed region the model folds or cannot be inverted "
                       f"({100 * self.folded_fraction:.2g} % of the image folded, "
                       f"{100 * (1 - self.invertible_fraction):.2g} % not invertible): do not use it there")
        return out

    def to_dict(self) -> dict:
        return asdict(self)


def check_invertible(camera: CameraModel, covered_uv: Array | None = None, n_long: int = 97) -> FitCheck:
    """Check ``camera`` over a grid of ``n_long`` pixels along its longer side (module docstring);
    ``covered_uv`` (N, 2) are the observed pixels, whose bounding box is checked on its own."""
    nu, nv = grid_shape(camera.image_size, n_long)
    _, _, uv = pixel_grid(camera.image_size, (nu, nv), "edges")
    flat = uv.reshape(-1, 2)
    ray = camera.unproject(flat, normalize=True)
    with np.errstate(invalid="ignore"):
        back = camera.project(ray)
        err = np.linalg.norm(back - flat, axis=1)
        ok = np.isfinite(err) & (err <= ROUNDTRIP_TOL_PX)
        s = 2.0 * ray[:, :2] / (1.0 + ray[:, 2:3])
    s = np.where(ok[:, None], s, np.nan).reshape(nv, nu, 2)
    # the orientation of each cell: the cross product of its u and v edges in s
    du = s[:-1, 1:] - s[:-1, :-1]
    dv = s[1:, :-1] - s[:-1, :-1]
    det = du[..., 0] * dv[..., 1] - du[..., 1] * dv[..., 0]
    finite = np.isfinite(det)
    sign = np.sign(np.median(det[finite])) if finite.any() else 1.0
    folded = finite & (det * sign <= 0)
    ok2 = ok.reshape(nv, nu)
    in_box = np.zeros((nv, nu), bool)
    if covered_uv is not None and len(covered_uv):
        # the grid nodes next to an observation: the observed pixels binned to their nearest node, and
        # each such node's 8 neighbours
        cu = np.clip(np.rint((covered_uv[:, 0] - uv[0, 0, 0]) / (uv[0, 1, 0] - uv[0, 0, 0])), 0, nu - 1)
        cv = np.clip(np.rint((covered_uv[:, 1] - uv[0, 0, 1]) / (uv[1, 0, 1] - uv[0, 0, 1])), 0, nv - 1)
        fin = np.isfinite(cu) & np.isfinite(cv)
        hit = np.zeros((nv + 2, nu + 2), bool)
        hit[cv[fin].astype(int) + 1, cu[fin].astype(int) + 1] = True
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                in_box |= hit[1 + dy:nv + 1 + dy, 1 + dx:nu + 1 + dx]
    box_cells = in_box[:-1, :-1] & in_box[1:, 1:]
    return FitCheck(
        grid=(nu, nv), invertible_fraction=float(ok.mean()), folded_fraction=float(folded.sum() / folded.size),
        covered_folded_fraction=float(folded[box_cells].mean()) if box_cells.any() else 0.0,
        covered_invertible_fraction=float(ok2[in_box].mean()) if in_box.any() else 1.0,
        roundtrip_max_px=float(err[ok].max()) if ok.any() else float("nan"))
