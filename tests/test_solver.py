"""The rig bundle adjustment's Jacobians and the block-sparse LM against dense references."""

import numpy as np
import pytest

from rigcal import geometry as geo
from rigcal.calib.bundle import IntrinsicsOptions, RigProblem, RigState
from rigcal.camera import DISTORTION_TERMS, CameraModel, params_of_terms
from rigcal.solve.lm import BlockLayout, build_normal_equations, covariance_from_normal_equations, solve_damped

RNG = np.random.default_rng(11)
TERMS = tuple(DISTORTION_TERMS)
COEFFS = {"k1": -0.2, "k2": 0.1, "k3": -0.02, "p1": 1e-3, "p2": -2e-3, "p3": 0.1, "s1": 1e-3, "s2": -1e-3,
          "s3": 2e-3, "s4": 5e-4}


def make_problem(options, n_obs=80, n_blocks=4, terms=TERMS):
    coeffs = {k: v for k, v in COEFFS.items() if k in params_of_terms(terms)}
    cams = [CameraModel(1280, 960, 1400, 1405, 650, 470, skew=0.5, terms=terms, distortion=coeffs, name=n)
            for n in ("a", "b", "c")]
    fm = [options.free_map(c) for c in cams]
    blk = np.sort(RNG.integers(0, n_blocks, n_obs))
    blk[:n_blocks] = np.arange(n_blocks)
    blk.sort()
    cam = RNG.integers(0, 3, n_obs)
    X = np.c_[RNG.uniform(-100, 100, (n_obs, 2)), RNG.uniform(-10, 10, n_obs)]
    prob = RigProblem(cams, fm, blk, cam, X, RNG.normal(size=(n_obs, 2)), n_blocks=n_blocks)
    state = RigState([c.params for c in cams],
                     np.stack([np.eye(3), geo.matrix_from_rotvec([0.1, 0.2, 0.3]), geo.matrix_from_rotvec([0, -.1, .05])]),
                     np.array([[0, 0, 0], [-100, 1, 2.0], [80, -5, 10]]),
                     geo.matrix_from_rotvec(RNG.normal(0, 0.3, (n_blocks, 3))),
                     np.c_[RNG.uniform(-20, 20, (n_blocks, 2)), RNG.uniform(600, 800, n_blocks)])
    return prob, state


OPTIONS = [IntrinsicsOptions(estimate_skew=True), IntrinsicsOptions(fix_aspect_ratio=True),
           IntrinsicsOptions(fix_principal_point=True, fixed=("k3", "p3"))]


@pytest.mark.parametrize("options", OPTIONS, ids=["skew", "aspect", "fixed"])
def test_bundle_jacobians_match_central_differences(options):
    prob, st = make_problem(options)
    r, Jg, Jb = prob.linearize(st)
    np.testing.assert_allclose(r, prob.residuals(st), atol=1e-12)
    zero_b = np.zeros((prob.n_blocks, 6))
    zero_g = np.zeros(prob.n_global)
    names = prob.global_names()
    for i in range(prob.n_global):
        h = 1e-4
        d = zero_g.copy()
        d[i] = h
        fd = (prob.residuals(prob.retract(st, d, zero_b)) - prob.residuals(prob.retract(st, -d, zero_b))) / (2 * h)
        err = np.abs(fd - Jg[:, :, i]).max() / max(np.abs(Jg[:, :, i]).max(), 1e-300)
        assert err < 1e-6, names[i]
    for b in range(prob.n_blocks):
        for i in range(6):
            h = 1e-4
            d = zero_b.copy()
            d[b, i] = h
            fd = (prob.residuals(prob.retract(st, zero_g, d)) - prob.residuals(prob.retract(st, zero_g, -d))) / (2 * h)
            rows = prob.block == b
            err = np.abs(fd[rows] - Jb[rows, :, i]).max() / np.abs(Jb[rows, :, i]).max()
            assert err < 1e-6, (b, i)
            assert np.all(fd[~rows] == 0)


def dense_jacobian(prob, Jg, Jb):
    M = len(prob.block)
    J = np.zeros((M, 2, prob.n_global + 6 * prob.n_blocks))
    J[:, :, :prob.n_global] = Jg
    for m in range(M):
        o = prob.n_global + 6 * prob.block[m]
        J[m, :, o:o + 6] = Jb[m]
    return J.reshape(2 * M, -1)


def test_schur_step_and_covariance_equal_the_dense_computation():
    # a well-conditioned problem, so that both inversions are accurate to the compared digits
    prob, st = make_problem(IntrinsicsOptions(), n_obs=600, n_blocks=5, terms=("radial3",))
    r, Jg, Jb = prob.linearize(st)
    ne = build_normal_equations(r, Jg, Jb, BlockLayout.of(prob.block, prob.n_blocks))
    J = dense_jacobian(prob, Jg, Jb)
    A = J.T @ J
    g = J.T @ r.ravel()
    lam = 1e-3
    dg, db = solve_damped(ne, lam)
    step = np.linalg.solve(A + lam * np.diag(np.diag(A)), -g)
    np.testing.assert_allclose(np.r_[dg, db.ravel()], step, rtol=1e-6, atol=1e-9 * np.abs(step).max())
    cov = covariance_from_normal_equations(ne, 0.09)
    dense = 0.09 * np.linalg.inv(A)
    P = prob.n_global
    np.testing.assert_allclose(cov.global_cov, dense[:P, :P], rtol=1e-6, atol=1e-12 * np.abs(dense).max())
    for b in range(prob.n_blocks):
        sl = slice(P + 6 * b, P + 6 * b + 6)
        np.testing.assert_allclose(cov.block_cov[b], dense[sl, sl], rtol=1e-6, atol=1e-12 * np.abs(dense[sl, sl]).max())
        np.testing.assert_allclose(cov.global_block_cov[b], dense[:P, sl], rtol=1e-5,
                                   atol=1e-9 * np.abs(dense[:P, sl]).max())


def test_layout_refuses_unsorted_or_empty_blocks():
    with pytest.raises(ValueError, match="sorted"):
        BlockLayout.of(np.array([0, 1, 0]), 2)
    with pytest.raises(ValueError, match="at least one"):
        BlockLayout.of(np.array([0, 0, 2]), 3)
