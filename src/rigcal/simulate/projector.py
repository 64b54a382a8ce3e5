"""A simulated camera-projector scanner (``rigcal simulate OUT --projector``; seed 001's set-up).

The camera looks at a printed planar target at several poses (:func:`rigcal.simulate.simulate_scene`,
one camera, 1280 x 1024); a pinhole projector (1024 x 768, ``proj_f_px`` pixels) ``baseline`` mm beside
it, turned towards the targets, projects a grid of its pixels onto the target plane at every pose,
and the camera sees those points (pixel noise ``pixel_sigma``; the projector's pixels are exact, as a
decoded pattern's are).  A sphere bar (two spheres of ``sphere_diameter``, ``bar_length`` apart) in
front of the scanner is measured the same way: its surface points that both see, by their camera pixel
and projector pixel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from rigcal import geometry as geo
from rigcal.camera import CameraModel
from rigcal.dataset import Dataset
from rigcal.io.textfile import write_texts_atomic
from rigcal.result import _dumps
from rigcal.simulate.scene import SceneTruth, simulate_scene, write_scene

Array = NDArray[np.float64]

PROJECTOR = "projector"


@dataclass
class ProjectorScene:
    dataset: Dataset                   # the camera's views of the printed target
    truth: SceneTruth
    projector: CameraModel
    T_proj_cam0: Array
    corr_pose: list[str]
    corr_cam_uv: Array
    corr_proj_uv: Array
    sphere_labels: list[str]           # per measured sphere point: "s1" or "s2"
    sphere_cam_uv: Array
    sphere_proj_uv: Array
    sphere_points: Array               # the true points (cam0)
    sphere_centres: Array              # (2, 3) cam0
    sphere_radius: float


def simulate_projector_scene(n_poses: int = 10, pixel_sigma: float = 0.1, seed: int = 0, proj_f_px: float = 1800.0,
                             baseline: float = 200.0, sphere_diameter: float = 25.0, bar_length: float = 200.0,
                             sphere_points: int = 1500) -> ProjectorScene:
    """The scene of the module docstring."""
    rng = np.random.default_rng(seed + 7919)
    data, truth = simulate_scene(n_stations=n_poses, n_cameras=1, image_size=(1280, 1024), pixel_sigma=pixel_sigma,
                                 seed=seed)
    cam = truth.cameras[0]
    depth = float(np.median([T[2, 3] for T in truth.T_cam0_object]))
    toe = math.atan2(baseline, depth)
    R = geo.matrix_from_rotvec([0.0, toe, 0.0])
    T_proj_cam0 = geo.transform_from_Rt(R, -R @ np.array([baseline, 0.0, 0.0]))
    proj = CameraModel(1024, 768, proj_f_px, proj_f_px, 511.5, 383.5, terms=(), name=PROJECTOR)
    gu, gv = np.meshgrid(np.linspace(150, 874, 12), np.linspace(110, 658, 9))
    grid = np.stack([gu.ravel(), gv.ravel()], 1)
    rays = proj.unproject(grid)                                       # in the projector frame
    T_cam0_proj = np.linalg.inv(T_proj_cam0)
    o = T_cam0_proj[:3, 3]
    d = rays @ T_cam0_proj[:3, :3].T
    poses, cam_uv, proj_uv = [], [], []
    names = [st.name for st in data.stations]
    for s, T in enumerate(truth.T_cam0_object):
        n, t = T[:3, 2], T[:3, 3]
        lam = (n @ (t - o)) / (d @ n)
        P = o + lam[:, None] * d
        q = (P - t) @ T[:3, :3]                                       # in the target frame
        uv = cam.project(P)
        ok = (lam > 0) & np.all((uv > 5) & (uv < [cam.width - 5, cam.height - 5]), axis=1) & \
            (np.abs(q[:, 0]) < 400) & (np.abs(q[:, 1]) < 400)
        poses += [names[s]] * int(ok.sum())
        cam_uv.append(uv[ok] + rng.normal(0, pixel_sigma, (int(ok.sum()), 2)))
        proj_uv.append(grid[ok])
    # the sphere bar, centred in front of the scanner
    r = sphere_diameter / 2.0
    centres = np.array([[-bar_length / 2, 0.0, depth], [bar_length / 2, 0.0, depth]])
    labels, pts = [], []
    for k, c in enumerate(centres):
        u = rng.normal(size=(sphere_points * 6, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        P = c + r * u
        to_cam = -P
        to_proj = o - P
        seen = (np.sum(u * to_cam, axis=1) > 0.2 * np.linalg.norm(to_cam, axis=1)) & \
            (np.sum(u * to_proj, axis=1) > 0.2 * np.linalg.norm(to_proj, axis=1))
        P = P[seen][:sphere_points]
        pts.append(P)
        labels += [f"s{k + 1}"] * len(P)
    pts = np.concatenate(pts)
    s_cam = cam.project(pts) + rng.normal(0, pixel_sigma, (len(pts), 2))
    s_proj = proj.project(pts @ T_proj_cam0[:3, :3].T + T_proj_cam0[:3, 3])
    return ProjectorScene(data, truth, proj, T_proj_cam0, poses, np.concatenate(cam_uv), np.concatenate(proj_uv),
                          labels, s_cam, s_proj, pts, centres, r)


def write_projector_scene(out: str | Path, scene: ProjectorScene, scenario_text: str,
                          overwrite: bool = False) -> list[Path]:
    """``OUT/camera/`` (the target views, .pts, and truth.json), ``OUT/correspondences.csv``
    (``pose,cam_u,cam_v,proj_u,proj_v``), ``OUT/sphere_bar.csv`` (``point,camera,u,v``: the camera's and the projector's
    pixels of the sphere-bar points, for ``rigcal triangulate``), ``OUT/projector_truth.json`` and
    ``OUT/scenario.toml`` (seed 001's Monte Carlo set-up)."""
    out = Path(out)
    files = write_scene(out / "camera", scene.dataset, scene.truth, overwrite=overwrite)
    corr = ["pose,cam_u,cam_v,proj_u,proj_v"] + [
        f"{p},{float(a)!r},{float(b)!r},{float(c)!r},{float(d)!r}"
        for p, (a, b), (c, d) in zip(scene.corr_pose, scene.corr_cam_uv, scene.corr_proj_uv)]
    bar = ["point,camera,u,v"]
    cam_name = scene.truth.cameras[0].name
    for i in range(len(scene.sphere_labels)):
        name = f"{scene.sphere_labels[i]}_{i}"
        bar.append(f"{name},{cam_name},{float(scene.sphere_cam_uv[i, 0])!r},{float(scene.sphere_cam_uv[i, 1])!r}")
        bar.append(f"{name},{PROJECTOR},{float(scene.sphere_proj_uv[i, 0])!r},{float(scene.sphere_proj_uv[i, 1])!r}")
    truth = {"projector": scene.projector.to_dict(), "T_proj_cam0": scene.T_proj_cam0.tolist(),
             "sphere_bar": {"centres_cam0": scene.sphere_centres.tolist(), "diameter": 2 * scene.sphere_radius,
                            "length": float(np.linalg.norm(scene.sphere_centres[1] - scene.sphere_centres[0]))}}
    more = [(out / "correspondences.csv", "\n".join(corr) + "\n"), (out / "sphere_bar.csv", "\n".join(bar) + "\n"),
            (out / "projector_truth.json", _dumps(truth, indent=True).decode() + "\n"),
            (out / "scenario.toml", scenario_text)]
    return files + write_texts_atomic(more, overwrite=overwrite)
