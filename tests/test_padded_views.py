"""The one-camera view-padded normal equations (rigcal.calib.padded_views) against the generic path.

Both compute the same sums of the same Jacobians; they may differ only by floating-point rounding.
"""

import numpy as np
import pytest

from rigcal import geometry as geo
from rigcal.calib import stage1 as s1
from rigcal.calib.bundle import IntrinsicsOptions, RigProblem
from rigcal.calib.init import initialise
from rigcal.simulate import simulate_scene
from rigcal.solve import cauchy_weights
from rigcal.solve.lm import BlockLayout, _normal_equations

TERMS = ("radial3", "radial5", "radial7", "decentering2", "thinprism2")


def _problems(iopt, partial: bool, seed: int = 0):
    ds, _ = simulate_scene(n_stations=12, terms=TERMS, pixel_sigma=0.3, seed=seed)
    if partial:   # views of different sizes: the padding must weigh nothing
        rng = np.random.default_rng(seed)
        for st in ds.stations:
            v = st.views[0]
            keep = np.sort(rng.choice(len(v.object_points), size=rng.integers(40, len(v.object_points) + 1),
                                      replace=False))
            st.views[0] = type(v)(object_points=v.object_points[keep], image_points=v.image_points[keep],
                                  image_size=v.image_size, point_ids=keep.astype(np.int64))
    init = initialise(ds, TERMS)
    obs = ds.observations()
    ids = [s for s, T in enumerate(init.T_cam0_object) if T is not None]
    prob, _ = s1.build_problem(obs, ds.n_stations, init.cameras, ids, iopt)
    generic = RigProblem(prob.cameras, prob.free_maps, prob.block, prob.camera, prob.object_points,
                         prob.image_points, prob.n_blocks, padded=False)
    state = s1.state_from(init.cameras, init.T_cam_cam0, [init.T_cam0_object[s] for s in ids])
    return prob, generic, state


@pytest.mark.parametrize("partial", [False, True], ids=["full_views", "partial_views"])
@pytest.mark.parametrize("iopt", [IntrinsicsOptions(), IntrinsicsOptions(estimate_skew=True, fix_aspect_ratio=True,
                                                                          fixed=("k3",))],
                         ids=["default", "skew_aspect_fixed"])
@pytest.mark.parametrize("robust", [False, True], ids=["ls", "irls"])
def test_padded_normal_equations_equal_the_generic_ones(partial, iopt, robust):
    prob, generic, state = _problems(iopt, partial)
    assert prob._padded is not None and generic._padded is None
    lay = BlockLayout.of(prob.block, prob.n_blocks)
    weight_fn = cauchy_weights(0.5) if robust else None
    a, r_a, w_a = _normal_equations(prob, state, lay, weight_fn)
    b, r_b, w_b = _normal_equations(generic, state, lay, weight_fn)
    for name in ("U", "V", "W", "e_g", "e_b"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-11 * np.max(np.abs(y)), err_msg=name)
    assert a.cost == pytest.approx(b.cost, rel=1e-12) and a.n_residuals == b.n_residuals
    np.testing.assert_allclose(r_a, r_b, rtol=0, atol=1e-9)
    np.testing.assert_allclose(prob.residuals(state), generic.residuals(state), rtol=0, atol=1e-9)
    if robust:
        np.testing.assert_allclose(w_a, w_b, rtol=1e-12)
    else:
        assert w_a is None and w_b is None


def test_padded_path_applies_a_camera_pose_other_than_the_identity():
    """The rig transform of camera 0 is the identity by the gauge; the code still handles any."""
    prob, generic, state = _problems(IntrinsicsOptions(), partial=True, seed=2)
    state.R_cam_cam0 = geo.matrix_from_rotvec(np.array([[0.01, -0.02, 0.015]]))
    state.t_cam_cam0 = np.array([[3.0, -1.0, 2.0]])
    lay = BlockLayout.of(prob.block, prob.n_blocks)
    a, _, _ = _normal_equations(prob, state, lay, None)
    b, _, _ = _normal_equations(generic, state, lay, None)
    for name in ("U", "V", "W", "e_g", "e_b"):
        y = getattr(b, name)
        np.testing.assert_allclose(getattr(a, name), y, rtol=0, atol=1e-11 * np.max(np.abs(y)), err_msg=name)


def test_mostly_empty_layout_keeps_the_generic_path():
    """One view of 70 points among views of 5: the padded layout would be mostly padding."""
    prob, _, _ = _problems(IntrinsicsOptions(), partial=False)
    block = np.r_[np.zeros(70, np.int64), np.repeat(np.arange(1, 11), 5)]
    M = len(block)
    small = RigProblem(prob.cameras, prob.free_maps, block, np.zeros(M, np.int64), prob.object_points[:M],
                       prob.image_points[:M], n_blocks=11)
    assert small._padded is None and small.normal_equations(None, None, False) is None


def test_padded_gradient_matches_finite_differences_of_the_cost():
    """e_g and e_b are the gradient of 0.5 |r|^2 in the solver's update coordinates (retract), also
    with a camera-0 pose other than the identity."""
    prob, _, state = _problems(IntrinsicsOptions(), partial=True, seed=3)
    state.R_cam_cam0 = geo.matrix_from_rotvec(np.array([[0.02, 0.01, -0.01]]))
    state.t_cam_cam0 = np.array([[1.0, 2.0, -3.0]])
    lay = BlockLayout.of(prob.block, prob.n_blocks)
    ne, _, _ = _normal_equations(prob, state, lay, None)
    nb, P = prob.n_blocks, prob.n_global

    def cost(dg, db):
        r = prob.residuals(prob.retract(state, dg, db))
        return 0.5 * float(np.sum(r * r))

    scale = np.sqrt(np.r_[np.diag(ne.U), np.einsum("bii->bi", ne.V).ravel()])
    num = np.zeros(P + 6 * nb)
    for i in range(P + 6 * nb):
        h = 1e-4 / scale[i] * np.sqrt(ne.cost)
        e = np.zeros(P + 6 * nb)
        e[i] = h
        num[i] = (cost(e[:P], e[P:].reshape(nb, 6)) - cost(-e[:P], -e[P:].reshape(nb, 6))) / (2 * h)
    ana = np.r_[ne.e_g, ne.e_b.ravel()]
    np.testing.assert_allclose(ana, num, rtol=1e-5, atol=1e-6 * np.max(np.abs(ana)))


def test_normal_equations_updated_for_a_rejection_round_equal_a_fresh_build():
    """Stage 1 takes the dropped points' terms out of the previous normal equations (and puts the
    re-admitted ones back) instead of re-linearising every point."""
    from rigcal.calib.stage1 import _updated_normal_equations, all_residuals
    ds, _ = simulate_scene(n_stations=10, pixel_sigma=0.3, outlier_fraction=0.03, seed=5)
    init = initialise(ds, ("radial3", "radial5"))
    obs = ds.observations()
    ids = [s for s, T in enumerate(init.T_cam0_object) if T is not None]
    state = s1.state_from(init.cameras, init.T_cam_cam0, [init.T_cam0_object[s] for s in ids])
    rng = np.random.default_rng(0)
    keep_old = rng.random(len(obs)) > 0.05
    keep_new = keep_old.copy()
    keep_new[rng.choice(len(obs), 20, replace=False)] ^= True          # some dropped, some taken back
    iopt = IntrinsicsOptions()

    def fresh(keep):
        prob, _ = s1.build_problem(obs, ds.n_stations, init.cameras, ids, iopt, keep)
        return _normal_equations(prob, state, BlockLayout.of(prob.block, prob.n_blocks), None)[0]

    r_all = all_residuals(obs, ds.n_stations, init.cameras, state, ids)
    got_ids, got, r = _updated_normal_equations(obs, ds.n_stations, init.cameras, iopt, state, ids, fresh(keep_old),
                                                keep_old, keep_new, r_all)
    want = fresh(keep_new)
    assert got_ids == ids and got.n_residuals == want.n_residuals and r is r_all
    for name in ("U", "V", "W", "e_g", "e_b"):
        y = getattr(want, name)
        np.testing.assert_allclose(getattr(got, name), y, rtol=0, atol=1e-9 * np.max(np.abs(y)), err_msg=name)
    assert got.cost == pytest.approx(want.cost, rel=1e-9)
