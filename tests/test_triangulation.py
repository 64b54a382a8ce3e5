"""Issue 14 (part): N-view triangulation (measure/triangulation.py), `rigcal triangulate` and `rigcal accuracy`."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from rigcal import geometry as geo
from rigcal.calib.stage1 import calibrate_stage1
from rigcal.cli.app import app
from rigcal.errors import FormatError
from rigcal.io.measurements import POINTS_HEADER, read_observations
from rigcal.measure.triangulation import METHODS, OK, triangulate
from rigcal.simulate import simulate_scene


@pytest.fixture(scope="module")
def rig():
    ds, _ = simulate_scene(n_stations=8, n_cameras=3, terms=("radial3", "radial5"), pixel_sigma=0.3, seed=4)
    return calibrate_stage1(ds)


def _points(n, seed=0):
    return np.random.default_rng(seed).uniform([-250, -150, 700], [250, 150, 1300], (n, 3))


def _pixels(cal, X):
    return np.stack([c.project(geo.transform_points(T, X)) for c, T in zip(cal.cameras, cal.T_cam_cam0)])


@pytest.mark.parametrize("method", METHODS)
def test_noise_free_points_are_exact(rig, method):
    X = _points(2000)
    tri = triangulate(rig, _pixels(rig, X), method=method)
    assert np.all(tri.status == OK) and np.all(tri.n_cameras == 3)
    assert np.max(np.abs(tri.X - X)) <= 1e-9 * np.max(np.abs(X))
    assert np.nanmax(tri.rms_px) < 1e-6


def test_ml_beats_linear_and_the_std_is_honest(rig):
    """12 000 points, 0.5 px noise, 2 or 3 cameras each: (error / predicted std) has RMS 0.9..1.1 per
    axis, and the ML error is below the linear one on average."""
    rng = np.random.default_rng(8)
    X = _points(12_000, seed=1)
    uv = _pixels(rig, X) + rng.normal(0, 0.5, (3, 12_000, 2))
    uv[0, ::3] = np.nan                                            # a third of the points seen by 2 cameras
    ml = triangulate(rig, uv, method="ml", pixel_sigma=0.5)
    lin = triangulate(rig, uv, method="linear", pixel_sigma=0.5)
    z = (ml.X - X) / ml.std
    rms = np.sqrt(np.mean(z ** 2, axis=0))
    assert np.all((rms > 0.9) & (rms < 1.1)), rms
    e_ml = np.linalg.norm(ml.X - X, axis=1)
    e_lin = np.linalg.norm(lin.X - X, axis=1)
    assert e_ml.mean() <= e_lin.mean()


def _write_obs(path, cal, X, uv, skip=()):
    rows = ["point,camera,u,v"]
    for c, name in enumerate(cal.camera_names):
        for i in range(len(X)):
            if (c, i) not in skip:
                rows.append(f"p{i},{name},{float(uv[c, i, 0])!r},{float(uv[c, i, 1])!r}")
    path.write_text("\n".join(rows) + "\n")


def test_triangulate_cli_writes_the_contracted_files(rig, tmp_path):
    X = _points(20)
    uv = _pixels(rig, X)
    rig.save_json(tmp_path / "rig.json")
    skip = {(c, 5) for c in (1, 2)}                               # p5 seen by one camera only
    _write_obs(tmp_path / "obs.csv", rig, X, uv, skip)
    r = CliRunner().invoke(app, ["triangulate", str(tmp_path / "rig.json"), str(tmp_path / "obs.csv"), "--out",
                                 str(tmp_path / "p.csv"), "--ply", str(tmp_path / "p.ply"), "--method", "linear"])
    assert r.exit_code == 0, r.output
    lines = (tmp_path / "p.csv").read_text().splitlines()
    assert lines[0] == ",".join(POINTS_HEADER) and len(lines) == 21
    row5 = lines[6].split(",")
    assert row5[0] == "p5" and row5[1:8] == [""] * 7 and row5[8] == "1"
    row0 = lines[1].split(",")
    np.testing.assert_allclose([float(v) for v in row0[1:4]], X[0], rtol=1e-9)
    assert row0[8] == "3" and "p5" in r.output and "fewer than 2 cameras" in r.output
    ply = (tmp_path / "p.ply").read_text().splitlines()
    assert ply[0] == "ply" and "element vertex 19" in ply


@pytest.mark.parametrize("text,words", [
    ("point,camera,u,v\np1,nosuch,1,2\n", "unknown camera 'nosuch'"),
    ("point,camera,u\np1,cam0,1\n", "header"),
    ("point,camera,u,v\np1,cam0,1,x\n", "v:"),
    ("point,camera,u,v\np1,cam0,1,2\np1,cam0,3,4\n", "again"),
])
def test_bad_observation_files_are_one_line_errors(rig, tmp_path, text, words):
    (tmp_path / "o.csv").write_text(text.replace("cam0", rig.camera_names[0]))
    with pytest.raises(FormatError, match=words):
        read_observations(tmp_path / "o.csv", rig.camera_names)
    rig.save_json(tmp_path / "rig.json")
    r = CliRunner().invoke(app, ["triangulate", str(tmp_path / "rig.json"), str(tmp_path / "o.csv")])
    assert r.exit_code == 2 and len(r.output.strip().splitlines()) == 1 and "Traceback" not in r.output


def test_accuracy_reports_every_camera_subset(rig, tmp_path):
    X = _points(40)
    uv = _pixels(rig, X) + np.random.default_rng(2).normal(0, 0.3, (3, 40, 2))
    rig.save_json(tmp_path / "rig.json")
    _write_obs(tmp_path / "obs.csv", rig, X, uv)
    (tmp_path / "t.csv").write_text("point,X,Y,Z\n" + "\n".join(f"p{i},{x!r},{y!r},{z!r}"
                                                                for i, (x, y, z) in enumerate(X.tolist())) + "\n")
    r = CliRunner().invoke(app, ["accuracy", str(tmp_path / "rig.json"), str(tmp_path / "obs.csv"), "--truth",
                                 str(tmp_path / "t.csv")], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    names = rig.camera_names
    for sub in ["+".join(names)] + ["+".join(p) for p in ([names[0], names[1]], [names[0], names[2]],
                                                          [names[1], names[2]])]:
        assert sub in r.output, sub


def test_a_measured_surface_patch_is_meshed_into_the_ply(rig, tmp_path):
    g = np.stack(np.meshgrid(np.linspace(-100, 100, 8), np.linspace(-80, 80, 6)), -1).reshape(-1, 2)
    X = np.column_stack([g, 1000 + 0.001 * (g ** 2).sum(1)])            # a gently curved sheet
    rig.save_json(tmp_path / "rig.json")
    _write_obs(tmp_path / "obs.csv", rig, X, _pixels(rig, X))
    r = CliRunner().invoke(app, ["triangulate", str(tmp_path / "rig.json"), str(tmp_path / "obs.csv"), "--ply",
                                 str(tmp_path / "s.ply"), "--mesh"])
    assert r.exit_code == 0, r.output
    lines = (tmp_path / "s.ply").read_text().splitlines()
    assert "element vertex 48" in lines
    n_faces = int(next(ln for ln in lines if ln.startswith("element face")).split()[-1])
    end = lines.index("end_header")
    V = np.array([[float(v) for v in ln.split()] for ln in lines[end + 1:end + 49]])
    F = np.array([[int(v) for v in ln.split()[1:]] for ln in lines[end + 49:]])
    assert len(F) == n_faces and F.min() == 0 and F.max() == 47
    # the triangles tile the 200 x 160 patch (its projection on x, y), none folded over
    a = np.cross(V[F[:, 1], :2] - V[F[:, 0], :2], V[F[:, 2], :2] - V[F[:, 0], :2])
    assert abs(np.abs(a).sum() / 2 - 200 * 160) < 1e-6 * 200 * 160
    assert np.all(np.sign(a) == np.sign(a[0]))
    r = CliRunner().invoke(app, ["triangulate", str(tmp_path / "rig.json"), str(tmp_path / "obs.csv"), "--mesh"])
    assert r.exit_code == 2 and "--ply" in r.output
