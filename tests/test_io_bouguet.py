"""Bouguet-toolbox .m export (rigcal.io.bouguet): text checks everywhere, execution in Octave if present."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from rigcal.camera import CameraModel
from rigcal.geometry import rotvec_from_matrix, transform_from_rt, transform_points
from rigcal.io import format_bouguet_m, write_bouguet_m

OCTAVE = shutil.which("octave-cli") or shutil.which("octave")
needs_octave = pytest.mark.skipif(OCTAVE is None,
                                  reason="octave not installed; apt-get install octave to run this check")

TARGET = np.array([[x, y, 0.0] for x in (-60.0, 0.0, 45.0) for y in (-30.0, 10.0, 50.0)])


def _camera(name: str, **dist) -> CameraModel:
    terms = {"k1": "radial3", "k2": "radial5", "k3": "radial7", "p1": "decentering2", "p2": "decentering2",
             "p3": "decentering4", "s1": "thinprism2", "s3": "thinprism2", "s2": "thinprism4",
             "s4": "thinprism4"}
    return CameraModel(width=720, height=576, fx=582.967047, fy=637.142179, cx=351.518722, cy=270.907065,
                       skew=1.085273, terms=tuple({terms[k] for k in dist}), distortion=dist, name=name)


LEFT = _camera("left", k1=-0.380399, k2=0.144080, k3=-0.0123, p1=1.2e-3, p2=-4.5e-4)
RIGHT = CameraModel(width=640, height=480, fx=581.217191, fy=635.306281, cx=361.527961, cy=265.353278,
                    skew=1.590155, terms=("radial3", "radial5"), distortion={"k1": -0.374112, "k2": 0.139243},
                    name="right")
POSES = [transform_from_rt([0.1, -0.2, 0.05, 10.0, -20.0, 600.0]),
         transform_from_rt([-0.3, 0.25, 2.9, -15.0, 5.0, 750.0]),
         transform_from_rt([0.0, 0.0, 0.0, 0.0, 0.0, 500.0])]
T10 = transform_from_rt([0.01, -0.37, 0.02, -112.0, 1.7, -31.0])


def parse_m(text: str) -> dict[str, np.ndarray]:
    """The assignments ``name = [ a b ; c d ];`` of a written script, as 2-D arrays."""
    out = {}
    for line in text.splitlines():
        m = re.fullmatch(r"(\w+) = (.*);", line)
        if m and not m.group(2).startswith("{"):       # cell arrays (station_names) are not numbers
            rows = m.group(2).strip("[] ").split(";")
            out[m.group(1)] = np.array([[float(t) for t in r.split()] for r in rows if r.split()] or [[]])
    return out


def run_octave(script: Path, names: list[str], extra: str = "") -> dict[str, np.ndarray]:
    """Run ``script`` in Octave and read back variables (column-major flattened) at full precision."""
    prints = "".join(f"fprintf('{n}'); fprintf(' %.17g', {n}(:)); fprintf('\\n');" for n in names)
    code = f"run('{script}'); {extra} {prints}"
    res = subprocess.run([OCTAVE, "--no-gui", "--norc", "--quiet", "--eval", code], capture_output=True,
                         text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert res.returncode == 0, res.stderr
    values = {}
    for line in res.stdout.splitlines():
        name, *nums = line.split()
        values[name] = np.array([float(v) for v in nums])
    assert sorted(values) == sorted(names), res.stdout
    return values


# ------------------------------------------------------------------------------------------
# text checks (no Octave needed)
# ------------------------------------------------------------------------------------------

def test_single_camera_variables():
    text = format_bouguet_m([LEFT], [POSES[0], None, POSES[2]])
    v = parse_m(text)
    np.testing.assert_array_equal(v["fc"].ravel(), [LEFT.fx, LEFT.fy])
    np.testing.assert_array_equal(v["cc"].ravel(), [LEFT.cx, LEFT.cy])
    assert v["alpha_c"].item() == LEFT.skew / LEFT.fx
    np.testing.assert_array_equal(v["kc"].ravel(), [-0.380399, 0.144080, 1.2e-3, -4.5e-4, -0.0123])
    assert v["kc"].shape == (5, 1) and v["fc"].shape == (2, 1)
    assert (v["nx"].item(), v["ny"].item(), v["n_ima"].item()) == (720, 576, 3)
    np.testing.assert_array_equal(v["active_images"], [[1, 0, 1]])
    np.testing.assert_array_equal(v["KK"], LEFT.K)
    np.testing.assert_allclose(v["omc_1"].ravel(), rotvec_from_matrix(POSES[0][:3, :3]), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(v["Tc_3"].ravel(), [0, 0, 500])
    np.testing.assert_array_equal(v["Rc_1"], POSES[0][:3, :3])
    assert np.isnan(v["omc_2"]).all() and np.isnan(v["Tc_2"]).all() and np.isnan(v["Rc_2"]).all()
    assert "WARNING" not in text and "Not representable" not in text


def test_terms_outside_the_toolbox_are_listed_and_flagged():
    cam = _camera("wide", k1=-0.3, p1=1e-3, p2=0.0, p3=0.2, s1=1e-4, s3=0.0)
    text = format_bouguet_m([cam], [POSES[0]])
    assert "% WARNING: camera wide uses p3, s1" in text
    assert "Not representable in kc, left out: p3 = 0.2, s1 = 0.0001, s3 = 0.0" in text
    zero = _camera("zero", k1=-0.3, s1=0.0, s3=0.0)
    text = format_bouguet_m([zero], [])
    assert "WARNING" not in text and "left out: s1 = 0.0, s3 = 0.0" in text
    assert parse_m(text)["n_ima"].item() == 0


def test_stereo_variables():
    poses = [[POSES[0], T10 @ POSES[0]], [None, T10 @ POSES[1]], [POSES[2], None]]
    text = format_bouguet_m([LEFT, RIGHT], poses, T10)
    v = parse_m(text)
    np.testing.assert_array_equal(v["R"], T10[:3, :3])
    np.testing.assert_array_equal(v["T"].ravel(), T10[:3, 3])
    np.testing.assert_allclose(v["om"].ravel(), rotvec_from_matrix(T10[:3, :3]), atol=1e-15)
    np.testing.assert_array_equal(v["fc_right"].ravel(), [RIGHT.fx, RIGHT.fy])
    assert v["alpha_c_left"].item() == LEFT.skew / LEFT.fx
    np.testing.assert_array_equal(v["active_images_left"], [[1, 0, 1]])
    np.testing.assert_array_equal(v["active_images_right"], [[1, 1, 0]])
    np.testing.assert_array_equal(v["active_images"], [[1, 0, 0]])
    np.testing.assert_array_equal(v["Tc_right_2"].ravel(), (T10 @ POSES[1])[:3, 3])
    assert np.isnan(v["Tc_left_2"]).all() and np.isnan(v["omc_right_3"]).all()
    assert (v["nx_right"].item(), v["ny_right"].item()) == (640, 480)
    assert "fc =" not in text and "omc_1 =" not in text


def test_three_cameras_and_bad_input(tmp_path):
    text = format_bouguet_m([LEFT, RIGHT, LEFT], [[POSES[0], None, None]])
    assert "holds cameras 0 (left) and 1 (right) only" in text
    assert "pose of the right camera w.r.t. the left camera is not known" in text
    with pytest.raises(ValueError, match="2 poses for 3 cameras"):
        format_bouguet_m([LEFT, RIGHT, LEFT], [[POSES[0], None]])
    with pytest.raises(ValueError, match="one pose given for 2 cameras"):
        format_bouguet_m([LEFT, RIGHT], [POSES[0]])
    with pytest.raises(ValueError, match="single camera"):
        format_bouguet_m([LEFT], [POSES[0]], T10)
    with pytest.raises(ValueError, match="station 0, camera 0"):
        format_bouguet_m([LEFT], [2 * np.eye(4)])
    path = tmp_path / "c.m"
    path.write_text("keep")
    with pytest.raises(FileExistsError):
        write_bouguet_m(path, [LEFT], [POSES[0]])
    assert path.read_text() == "keep"
    write_bouguet_m(path, [LEFT], [POSES[0]], overwrite=True)
    assert "fc = " in path.read_text()


# ------------------------------------------------------------------------------------------
# execution in Octave
# ------------------------------------------------------------------------------------------

# Bouguet's model written out in Octave, projecting the target with image 1's pose
_PROJECT = ("X = [{X}]'; Xc = Rc_1 * X + Tc_1 * ones(1, columns(X)); xn = Xc(1:2,:) ./ Xc([3 3],:);"
            "r2 = sum(xn.^2, 1); rad = 1 + kc(1)*r2 + kc(2)*r2.^2 + kc(5)*r2.^3;"
            "dx = [2*kc(3)*xn(1,:).*xn(2,:) + kc(4)*(r2 + 2*xn(1,:).^2);"
            "      kc(3)*(r2 + 2*xn(2,:).^2) + 2*kc(4)*xn(1,:).*xn(2,:)];"
            "xd = xn .* [rad; rad] + dx;"
            "uv = [fc(1)*(xd(1,:) + alpha_c*xd(2,:)) + cc(1); fc(2)*xd(2,:) + cc(2)];"
            "th = norm(omc_1); k = omc_1 / th; K = [0 -k(3) k(2); k(3) 0 -k(1); -k(2) k(1) 0];"
            "rod_err = max(max(abs(eye(3) + sin(th)*K + (1-cos(th))*K*K - Rc_1)));")


def test_station_names_are_written_as_a_cell_array_and_in_the_image_comments():
    text = format_bouguet_m([LEFT], [POSES[0], None, POSES[2]], station_names=["left01", "it's 2", "a  b"])
    assert "station_names = {'left01', 'it''s 2', 'a b'};" in text.splitlines()
    assert "%-- Image #2 (station it's 2):" in text and "%-- Image #3 (station a b):" in text
    stereo = format_bouguet_m([LEFT, RIGHT], [[POSES[0], T10 @ POSES[0]]], T10, station_names=["07"])
    assert "station_names = {'07'};" in stereo and "%-- Image #1 (station 07):" in stereo
    with pytest.raises(ValueError, match="2 station names for 3 stations"):
        format_bouguet_m([LEFT], [POSES[0], None, POSES[2]], station_names=["a", "b"])


@needs_octave
def test_single_camera_runs_in_octave(tmp_path):
    path = write_bouguet_m(tmp_path / "Calib_Results.m", [LEFT], [POSES[0], None, POSES[2]],
                           station_names=["left01", "left02", "it's 3"])
    X = "; ".join(" ".join(map(repr, p)) for p in TARGET.tolist())
    names = "n_names = numel(station_names); name3 = double(station_names{3});"
    v = run_octave(path, ["fc", "cc", "alpha_c", "kc", "nx", "ny", "n_ima", "omc_1", "Tc_1", "omc_2",
                          "active_images", "uv", "rod_err", "n_names", "name3"], _PROJECT.format(X=X) + names)
    assert v["n_names"][0] == 3 and "".join(map(chr, v["name3"].astype(int))) == "it's 3"
    np.testing.assert_array_equal(v["fc"], [LEFT.fx, LEFT.fy])
    np.testing.assert_array_equal(v["cc"], [LEFT.cx, LEFT.cy])
    assert v["alpha_c"][0] == LEFT.skew / LEFT.fx
    np.testing.assert_array_equal(v["kc"], [-0.380399, 0.144080, 1.2e-3, -4.5e-4, -0.0123])
    np.testing.assert_array_equal(np.concatenate([v["nx"], v["ny"], v["n_ima"]]), [720, 576, 3])
    np.testing.assert_array_equal(v["Tc_1"], POSES[0][:3, 3])
    np.testing.assert_allclose(v["omc_1"], rotvec_from_matrix(POSES[0][:3, :3]), atol=1e-15)
    assert np.isnan(v["omc_2"]).all()
    np.testing.assert_array_equal(v["active_images"], [1, 0, 1])
    assert v["rod_err"][0] < 1e-14                      # omc_1 is the rotation vector of Rc_1
    # the toolbox's projection of the written parameters is rigcal's projection
    uv = LEFT.project(transform_points(POSES[0], TARGET))
    np.testing.assert_allclose(v["uv"].reshape(-1, 2), uv, rtol=0, atol=1e-9)


@needs_octave
def test_stereo_runs_in_octave(tmp_path):
    poses = [[POSES[0], T10 @ POSES[0]], [None, T10 @ POSES[1]]]
    path = write_bouguet_m(tmp_path / "Calib_Results_stereo.m", [LEFT, RIGHT], poses, T10)
    X = "; ".join(" ".join(map(repr, p)) for p in TARGET.tolist())
    extra = (f"X = [{X}]'; Xr = R * (Rc_left_1 * X + Tc_left_1 * ones(1, columns(X))) + T * ones(1, columns(X));"
             "Xr_direct = Rc_right_1 * X + Tc_right_1 * ones(1, columns(X));")
    v = run_octave(path, ["om", "T", "R", "fc_left", "fc_right", "kc_left", "kc_right", "alpha_c_right",
                          "omc_left_2", "Tc_right_2", "active_images", "Xr", "Xr_direct"], extra)
    np.testing.assert_array_equal(v["R"], T10[:3, :3].ravel(order="F"))
    np.testing.assert_array_equal(v["T"], T10[:3, 3])
    np.testing.assert_allclose(v["om"], rotvec_from_matrix(T10[:3, :3]), atol=1e-15)
    np.testing.assert_array_equal(v["fc_right"], [RIGHT.fx, RIGHT.fy])
    np.testing.assert_array_equal(v["kc_right"], [-0.374112, 0.139243, 0, 0, 0])
    assert v["alpha_c_right"][0] == RIGHT.skew / RIGHT.fx
    assert np.isnan(v["omc_left_2"]).all()
    np.testing.assert_array_equal(v["Tc_right_2"], (T10 @ POSES[1])[:3, 3])
    np.testing.assert_array_equal(v["active_images"], [1, 0])
    # X_right = R * X_left + T agrees with the right camera's own pose of the target
    np.testing.assert_allclose(v["Xr"], v["Xr_direct"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(v["Xr"].reshape(-1, 3), transform_points(T10 @ POSES[0], TARGET), atol=1e-9)
