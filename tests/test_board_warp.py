"""Board warp (issue 17, deliver 3, acceptance c): the warp's Jacobian columns against central differences
(one camera and a rig), a warp of 1 mm over a 500 mm board recovered within 3 sigma, ignoring it
biasing the intrinsics by more than 3 sigma, and bad requests refused."""

import numpy as np
import pytest

from rigcal.calib.board_warp import board_extent, check_warp_kind, warp_basis, warped_points
from rigcal.calib.bundle import IntrinsicsOptions
from rigcal.calib.stage1 import BoardWarpSpec, Stage1Options, build_problem, calibrate_stage1, state_from
from rigcal.camera import CameraModel
from rigcal.errors import InputError
from rigcal.simulate.scene import simulate_scene
from rigcal.simulate.wide import simulate_wide_scene

CAMERA = CameraModel(1280, 960, 1100.0, 1101.0, 640.5, 479.0, 0.0, ("radial3", "radial5"), {"k1": -0.15, "k2": 0.05})


def _fd_check(dataset, truth, kind):
    obs = dataset.observations()
    lo, hi = board_extent(obs.object_points)
    spec = BoardWarpSpec(kind, lo, hi)
    prob, _ = build_problem(obs, dataset.n_stations, truth.cameras, list(range(dataset.n_stations)),
                            IntrinsicsOptions(), None, spec)
    c = np.linspace(0.3, -0.2, spec.n)
    state = state_from(truth.cameras, truth.T_cam_cam0, truth.T_cam0_object, c)
    _, Jg, _ = prob.linearize(state)
    dense = Jg.to_dense() if hasattr(Jg, "to_dense") else Jg
    for k in range(spec.n):
        h = 1e-4
        dg = np.zeros(prob.n_global)
        dg[prob.warp_offset + k] = h
        zero = np.zeros((prob.n_blocks, 6))
        fd = (prob.residuals(prob.retract(state, dg, zero)) - prob.residuals(prob.retract(state, -dg, zero))) / (2 * h)
        an = dense[:, :, prob.warp_offset + k]
        assert np.abs(fd - an).max() < 1e-6 * np.abs(an).max(), f"d r / d warp{k + 1}"


@pytest.mark.parametrize("kind", ["paraboloid", "cubic5"])
def test_warp_jacobian_matches_central_differences_one_camera(kind):
    ds, truth = simulate_wide_scene(CAMERA, n_stations=6, grid=(11, 8), pitch=50.0, max_angle_deg=28, seed=1)
    _fd_check(ds, truth, kind)


def test_warp_jacobian_matches_central_differences_rig():
    ds, truth = simulate_scene(n_stations=6, n_cameras=2, seed=2)
    _fd_check(ds, truth, "cubic5")


@pytest.mark.parametrize("kind,warp", [("paraboloid", (1.0, 0.6)), ("cubic5", (1.0, 0.6, 0.3, -0.2, 0.25))])
def test_a_1mm_warp_over_500mm_is_recovered_and_ignoring_it_biases_the_intrinsics(kind, warp):
    ds, _ = simulate_wide_scene(CAMERA, n_stations=25, grid=(11, 8), pitch=50.0, pixel_sigma=0.2, seed=3,
                                max_angle_deg=28, warp=warp)
    flat = calibrate_stage1(ds, Stage1Options(reject=False))
    fitted = calibrate_stage1(ds, Stage1Options(reject=False, board_warp=kind))
    w = fitted.settings["board_warp"]
    z = (np.array(w["coefficients"]) - warp) / np.array(w["std"])
    assert w["kind"] == kind and np.all(np.abs(z) < 3.0), z
    for cal, biased in ((flat, True), (fitted, False)):
        cam, std = cal.cameras[0], cal.camera_std(0)
        zf = abs(cam.fx - CAMERA.fx) / std["fx"]
        assert (zf > 3.0) if biased else (zf < 3.0), zf
    names = fitted.covariance.names
    assert [n for n in names if n.startswith("board.")] == [f"board.warp{i + 1}" for i in range(len(warp))]


def test_the_basis_has_no_plane_and_warped_points_move_along_the_normal():
    xy = np.array([[0.0, 0.0], [500.0, 0.0], [0.0, 350.0], [500.0, 350.0], [250.0, 175.0]])
    B = warp_basis(xy, np.array([0.0, 0.0]), np.array([500.0, 350.0]), "paraboloid")
    np.testing.assert_allclose(B[:4], 0.0, atol=1e-15)         # the corners stay, the centre rises
    np.testing.assert_allclose(B[4], [1.0, 1.0])
    X = np.c_[xy, np.zeros(5)]
    W = warped_points(X, [1.0, 0.5], np.array([0.0, 0.0]), np.array([500.0, 350.0]))
    np.testing.assert_array_equal(W[:, :2], X[:, :2])
    assert W[4, 2] == 1.5


def test_bad_warp_requests_are_refused():
    with pytest.raises(InputError, match="board warp 'bent' is not one rigcal knows"):
        check_warp_kind("bent")
    with pytest.raises(InputError, match="this target is 3-D"):
        board_extent(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 5.0]]))
    ds, _ = simulate_scene(n_stations=4, planar=False, seed=4)
    with pytest.raises(InputError, match="planar target"):
        calibrate_stage1(ds, Stage1Options(board_warp="paraboloid"))
