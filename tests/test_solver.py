"""The rig bundle adjustment's Jacobians, the block-sparse and dense LM loops (termination, rejected
steps, agreement) and the covariance after a solve, against dense references and closed forms."""

import numpy as np
import pytest

from rigcal import geometry as geo
from rigcal.calib.bundle import IntrinsicsOptions, RigProblem, RigState
from rigcal.camera import DISTORTION_TERMS, CameraModel, params_of_terms
from rigcal.solve import (
    MAX_LAMBDA,
    TERMINATIONS,
    SingularNormalMatrix,
    SolverReport,
    covariance_after_solve,
    dense_levenberg_marquardt,
    levenberg_marquardt,
    residual_variance,
    scaled_inverse,
)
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


# --------------------------------------------------------------------------------------------
# the LM loops: termination, rejected steps, dense = block-sparse, the covariance after a solve
# --------------------------------------------------------------------------------------------

class Curves:
    """``y_bj = a exp(-k t_j) + c_b + d_b t_j + noise``: global (a, k), one block (c_b, d_b) per curve.

    ``jacobian_sign=-1`` reports the negated Jacobian (every step then goes uphill: a stall);
    ``jacobian_scale`` multiplies the Jacobian (steps too short by that factor: slow, linear convergence);
    ``trial_scale`` multiplies the residuals of trial points only (every evaluation after the solver's
    first), like a round-off that makes every step at the minimum look worse.
    """

    n_global, block_size = 2, 2

    def __init__(self, n_blocks=4, n_t=12, noise=0.01, seed=0, jacobian_sign=1.0, trial_scale=1.0,
                 jacobian_scale=1.0):
        rng = np.random.default_rng(seed)
        self.n_blocks = n_blocks
        self.t = np.tile(np.linspace(0.0, 3.0, n_t), n_blocks)
        self.block_of_obs = np.repeat(np.arange(n_blocks), n_t)
        self.truth = (np.array([2.0, 1.3]), rng.normal(size=(n_blocks, 2)))
        self.y = self.model(self.truth) + noise * rng.normal(size=self.t.size)
        self.jacobian_sign, self.trial_scale = jacobian_sign * jacobian_scale, trial_scale
        self._evaluated = False

    def _scale(self, s):
        """1 at the solver's first evaluation (its start), ``trial_scale`` at every later one (trials)."""
        first, self._evaluated = not self._evaluated, True
        return 1.0 if first else self.trial_scale

    def model(self, s):
        (a, k), cd = s
        c, d = cd[self.block_of_obs].T
        return a * np.exp(-k * self.t) + c + d * self.t

    def residuals(self, s):                                    # (M, 1)
        return (self.model(s) - self.y)[:, None] * self._scale(s)

    def linearize(self, s):
        (a, k), _ = s
        e = np.exp(-k * self.t)
        Jg = np.stack([e, -a * self.t * e], axis=1)[:, None, :]
        Jb = np.stack([np.ones_like(self.t), self.t], axis=1)[:, None, :]
        return (self.model(s) - self.y)[:, None] * self._scale(s), self.jacobian_sign * Jg, self.jacobian_sign * Jb

    def retract(self, s, dg, db):
        return s[0] + dg, s[1] + db


class LinearBlocks:
    """``r_m = Jg_m g + Jb_m b_(block m) - y_m`` with fixed random Jacobians: linear least squares."""

    def __init__(self, n_global=3, n_blocks=5, block_size=2, k=2, per_block=6, seed=1, column_scale=None):
        rng = np.random.default_rng(seed)
        self.n_global, self.n_blocks, self.block_size = n_global, n_blocks, block_size
        self.block_of_obs = np.repeat(np.arange(n_blocks), per_block)
        M = self.block_of_obs.size
        self.Jg = rng.normal(size=(M, k, n_global))
        self.Jb = rng.normal(size=(M, k, block_size))
        if column_scale is not None:                           # badly scaled global parameters
            self.Jg = self.Jg * np.asarray(column_scale)
        self.y = rng.normal(size=(M, k))

    def residuals(self, s):
        g, b = s
        return (np.einsum("mkp,p->mk", self.Jg, g) + np.einsum("mkq,mq->mk", self.Jb, b[self.block_of_obs])
                - self.y)

    def linearize(self, s):
        return self.residuals(s), self.Jg, self.Jb

    def retract(self, s, dg, db):
        return s[0] + dg, s[1] + db

    def zero(self):
        return np.zeros(self.n_global), np.zeros((self.n_blocks, self.block_size))


class RoundOffFloor:
    """``r = [x - u_m, y_b - v_m]`` with u = (1, 1 + 2^-52): the optimum x = 1 + 2^-53 is not a double.

    From x = 1 every step, however damped, rounds back to x = 1: the cost cannot change, the fit is
    at the round-off floor of its residuals (what noise-free data give).
    """

    n_global, block_size, n_blocks = 1, 1, 2

    def __init__(self):
        self.block_of_obs = np.array([0, 1])
        self.u = np.array([1.0, 1.0 + 2.0 ** -52])
        self.v = np.array([3.0, -2.0])

    def residuals(self, s):
        return np.stack([s[0][0] - self.u, s[1][self.block_of_obs, 0] - self.v], axis=1)

    def linearize(self, s):
        M = self.u.size
        Jg = np.zeros((M, 2, 1))
        Jg[:, 0, 0] = 1.0
        Jb = np.zeros((M, 2, 1))
        Jb[:, 1, 0] = 1.0
        return self.residuals(s), Jg, Jb

    def retract(self, s, dg, db):
        return s[0] + dg, s[1] + db


class Unresponsive(RoundOffFloor):
    """The same Jacobian, but residuals far above the floor that do not respond to the parameters
    (a quantised or frozen residual): the cost cannot change although the model promises it all."""

    def residuals(self, s):
        return np.stack([np.full(2, 5.0), np.full(2, -3.0)], axis=1)


def pack(prob, s):
    return np.r_[s[0], np.asarray(s[1]).ravel()]


def unpack(prob, x):
    return x[:prob.n_global], x[prob.n_global:].reshape(prob.n_blocks, prob.block_size)


def dense_view(prob):
    """The block problem as the dense solver's three callables over the flat parameter vector."""
    P = prob.n_global

    def linearize(x):
        r, Jg, Jb = prob.linearize(unpack(prob, x))
        M, k = r.shape
        J = np.zeros((M, k, P + prob.n_blocks * prob.block_size))
        J[:, :, :P] = Jg
        cols = P + prob.block_size * prob.block_of_obs[:, None] + np.arange(prob.block_size)     # (M, B)
        J[np.arange(M)[:, None, None], np.arange(k)[None, :, None], cols[:, None, :]] = Jb
        return r.ravel(), J.reshape(M * k, -1)

    def residuals(x):
        return prob.residuals(unpack(prob, x)).ravel()

    def retract(x, dx):
        return pack(prob, prob.retract(unpack(prob, x), dx[:P], dx[P:].reshape(prob.n_blocks, prob.block_size)))

    return linearize, residuals, retract


def solve(kind, prob, start, **kw):
    """Run the block-sparse or the dense LM on ``prob`` from ``start``: (flat solution, report)."""
    if kind == "block":
        s, rep, _ = levenberg_marquardt(prob, start, **kw)
        return pack(prob, s), rep
    x, rep, _, _ = dense_levenberg_marquardt(*dense_view(prob), pack(prob, start), **kw)
    return x, rep


KINDS = ["block", "dense"]
FAR = (np.array([1.0, 0.3]), np.zeros((4, 2)))       # a start from which the first steps are rejected


def accounting_holds(rep):
    """Every trial step is one iteration: accepted ones add a history entry, rejected ones do not."""
    return rep.iterations == len(rep.history) - 1 + rep.rejected


@pytest.mark.parametrize("kind", KINDS)
def test_linear_problem_converges_on_the_gradient_after_one_step(kind):
    prob = LinearBlocks()
    x, rep = solve(kind, prob, prob.zero(), initial_lambda=1e-12)
    assert rep.termination == "converged: gradient" and rep.converged
    assert rep.iterations == 1 and rep.rejected == 0 and accounting_holds(rep)
    r, J = dense_view(prob)[0](pack(prob, prob.zero()))
    x_ls = np.linalg.lstsq(J, -r, rcond=None)[0]
    np.testing.assert_allclose(x, x_ls, rtol=0, atol=1e-9 * np.abs(x_ls).max())
    assert rep.final_cost == pytest.approx(0.5 * np.sum((r + J @ x_ls) ** 2), rel=1e-12)


@pytest.mark.parametrize("kind", KINDS)
def test_cost_termination_before_a_trial_the_model_calls_negligible(kind):
    """Near the minimum the Gauss-Newton model is exact: once it promises <= cost_tol f (and no single
    parameter promises more), the solve ends without evaluating the trial."""
    prob = Curves()
    x, rep = solve(kind, prob, FAR, cost_tol=1e-10, initial_lambda=1e-7)
    assert rep.termination == "converged: cost" and rep.converged and accounting_holds(rep)
    h = rep.history
    assert abs(h[-2] - h[-1]) > 1e-10 * h[-2]           # not the accepted-step rule: the model's
    assert rep.final_cost == h[-1] < rep.initial_cost == h[0]
    x_ref, _ = solve(kind, prob, FAR, cost_tol=1e-15, initial_lambda=1e-7)
    np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-6)


@pytest.mark.parametrize("kind", KINDS)
def test_cost_termination_after_an_accepted_step(kind):
    """A Jacobian 4x too large: each step is a quarter of the Gauss-Newton one and achieves ~0.44 of
    the decrease the model predicts, so a step the model still values (> cost_tol f) is accepted with
    a decrease below the tolerance: the accepted-step rule ends the solve."""
    prob = Curves(jacobian_scale=4.0)
    near = (prob.truth[0] + 0.05, prob.truth[1] + 0.05)   # where the model is nearly exact (from FAR: slow)
    x, rep = solve(kind, prob, near, cost_tol=1e-10, initial_lambda=1e-7)
    assert rep.termination == "converged: cost" and rep.converged and accounting_holds(rep)
    h = rep.history
    assert abs(h[-2] - h[-1]) <= 1e-10 * h[-2] and abs(h[-3] - h[-2]) > 1e-10 * h[-3]
    assert rep.final_cost == h[-1] < rep.initial_cost == h[0]


@pytest.mark.parametrize("kind", KINDS)
def test_step_termination_after_an_accepted_step(kind):
    prob = Curves()
    _, rep = solve(kind, prob, FAR, cost_tol=0.0, gradient_tol=0.0, step_tol=1e-4, initial_lambda=1e-7)
    assert rep.termination == "converged: step" and rep.converged and accounting_holds(rep)
    # a scaled step of <= 1e-4 sqrt(2 f) changes the cost by ~1e-8 f: far from the cost test
    assert 0 < rep.history[-2] - rep.history[-1] < 1e-6 * rep.history[-2]


@pytest.mark.parametrize("kind", KINDS)
def test_iteration_limit_is_reported_as_not_converged(kind):
    x, rep = solve(kind, Curves(), FAR, max_iterations=3, initial_lambda=1e-7)
    assert rep.termination == "max iterations" and not rep.converged
    assert rep.iterations == 3 and accounting_holds(rep)


@pytest.mark.parametrize("kind", KINDS)
def test_first_steps_rejected_then_the_damping_finds_the_minimum(kind):
    prob = Curves()
    # one iteration: the (nearly Gauss-Newton) first step overshoots and is rejected; nothing moves
    x1, rep1 = solve(kind, prob, FAR, max_iterations=1, initial_lambda=1e-12)
    assert rep1.rejected == 1 and rep1.iterations == 1 and rep1.history == [rep1.initial_cost]
    assert rep1.final_cost == rep1.initial_cost and np.array_equal(x1, pack(prob, FAR))
    assert rep1.termination == "max iterations" and not rep1.converged
    # the full solve raises the damping until steps are accepted and reaches the least-squares fit
    x, rep = solve(kind, prob, FAR, initial_lambda=1e-12)
    assert rep.converged and rep.rejected >= 2 and accounting_holds(rep)
    assert np.all(np.diff(rep.history) < 0)                   # accepted steps only ever decrease the cost
    x_ref, _ = solve(kind, prob, (prob.truth[0].copy(), prob.truth[1].copy()), cost_tol=1e-15)
    np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-6)


@pytest.mark.parametrize("kind", KINDS)
def test_wrong_jacobian_stalls_and_says_so(kind):
    prob = Curves(jacobian_sign=-1.0)
    x, rep = solve(kind, prob, FAR)
    assert rep.termination == "stalled: damping at its limit, no step decreases the cost"
    assert rep.termination in TERMINATIONS and not rep.converged
    assert rep.rejected == rep.iterations and rep.iterations < 100 and accounting_holds(rep)
    assert rep.final_cost == rep.initial_cost and np.array_equal(x, pack(prob, FAR))
    # Nielsen's growth lam * 2, * 4, * 8, ... from the initial damping passes MAX_LAMBDA after k
    # rejections, 2^(k (k + 1) / 2) > MAX_LAMBDA / lam0
    lam0 = 1e-7 if kind == "block" else 1e-6
    k = next(k for k in range(1, 100) if lam0 * 2.0 ** (k * (k + 1) / 2) > MAX_LAMBDA)
    assert rep.iterations == k


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("cost_tol", [1e-12, 1e-25], ids=["gain_below_tol", "gain_below_round_off"])
def test_round_off_rejections_at_the_minimum_converge_on_the_cost_not_a_stall(kind, cost_tol):
    """At a numerical minimum every trial looks worse by round-off (here 2e-14 of the cost): convergence.

    With cost_tol = 1e-12 the step's model gain and the one-parameter gain f max cos^2 (~1e-20 f) are
    below the tolerance: the solve ends before any trial (the model rule).  With 1e-25 they are above
    the tolerance but below the cost's round-off; every trial is rejected and the damping grows until
    the step's own prediction is below the tolerance, still far below MAX_LAMBDA.
    """
    prob = Curves()
    x_min, _ = solve(kind, prob, FAR, cost_tol=1e-15, initial_lambda=1e-7)
    worse = Curves(trial_scale=1.0 + 1e-14)
    # the gradient test is off: only the rejection rule can end this solve before the damping limit
    x, rep = solve(kind, worse, unpack(worse, x_min), gradient_tol=0.0, cost_tol=cost_tol)
    assert rep.termination == "converged: cost" and rep.converged
    assert rep.rejected == rep.iterations and np.array_equal(x, x_min)
    if cost_tol == 1e-12:
        assert rep.iterations == 0
    else:
        assert 1 < rep.iterations < 12


@pytest.mark.parametrize("kind", KINDS)
def test_a_fit_at_the_round_off_floor_converges_on_the_step(kind):
    prob = RoundOffFloor()
    start = (np.array([1.0]), prob.v[:, None].copy())
    x, rep = solve(kind, prob, start)
    assert rep.termination == "converged: step" and rep.converged
    assert rep.rejected == rep.iterations == 1 and np.array_equal(x, pack(prob, start))
    assert rep.final_cost == 0.5 * 2.0 ** -104


@pytest.mark.parametrize("kind", ["block", "dense"])
def test_an_unchanged_cost_above_the_round_off_floor_is_a_stall_not_convergence(kind):
    prob = Unresponsive()
    start = (np.array([1.0]), prob.v[:, None].copy())
    x, rep = solve(kind, prob, start)
    assert rep.termination == "stalled: damping at its limit, no step decreases the cost" and not rep.converged
    assert rep.rejected == rep.iterations > 1 and rep.final_cost == rep.initial_cost == 0.5 * 68.0


def test_dense_and_block_sparse_solvers_take_the_same_steps():
    prob = Curves(n_blocks=6, seed=3)
    start = (np.array([1.0, 0.3]), np.zeros((6, 2)))
    kw = dict(cost_tol=1e-13, step_tol=1e-12, gradient_tol=1e-10, initial_lambda=1e-9)
    s, rep_b, ne = levenberg_marquardt(prob, start, **kw)
    x, rep_d, r, J = dense_levenberg_marquardt(*dense_view(prob), pack(prob, start), **kw)
    assert rep_b.rejected > 0
    for key in ("termination", "converged", "iterations", "rejected", "n_residuals", "n_parameters"):
        assert getattr(rep_b, key) == getattr(rep_d, key), key
    np.testing.assert_allclose(rep_b.history, rep_d.history, rtol=1e-9)
    np.testing.assert_allclose(pack(prob, s), x, rtol=0, atol=1e-9)
    cov_b, cov_d = covariance_after_solve(ne), covariance_after_solve(J, r)
    assert cov_b.sigma2 == pytest.approx(cov_d.sigma2, rel=1e-9) and cov_b.dof == cov_d.dof == 72 - 14
    P = prob.n_global
    np.testing.assert_allclose(cov_b.global_cov, cov_d.global_cov[:P, :P], rtol=1e-7)
    for b in range(prob.n_blocks):
        sl = slice(P + 2 * b, P + 2 * b + 2)
        np.testing.assert_allclose(cov_b.block_cov[b], cov_d.global_cov[sl, sl], rtol=1e-7)
        np.testing.assert_allclose(cov_b.global_block_cov[b], cov_d.global_cov[:P, sl], rtol=1e-7, atol=1e-15)


def test_covariance_after_solve_is_the_linear_least_squares_closed_form():
    """y = X beta + e: beta_hat = X^+ y, s^2 = RSS / (m - n), Cov(beta_hat) = s^2 (X^T X)^-1."""
    rng = np.random.default_rng(5)
    m, n = 40, 4
    X = rng.normal(size=(m, n)) * np.array([1e-6, 1.0, 1e3, 1e8])        # parameters of very different units
    y = X @ rng.normal(size=n) + 0.3 * rng.normal(size=m)
    beta = np.linalg.lstsq(X, y, rcond=None)[0]
    r = X @ beta - y
    # the textbook route: X = QR, (X^T X)^-1 = R^-1 R^-T
    Rinv = np.linalg.inv(np.linalg.qr(X, mode="r"))
    s2 = float(r @ r) / (m - n)
    cov = covariance_after_solve(X, r)
    assert cov.dof == m - n and cov.sigma2 == pytest.approx(s2, rel=1e-12)
    assert residual_variance(0.5 * float(r @ r), m, n) == pytest.approx(s2, rel=1e-14)
    np.testing.assert_allclose(cov.global_cov, s2 * Rinv @ Rinv.T, rtol=1e-9)
    np.testing.assert_allclose(cov.global_std, np.sqrt(s2 * np.sum(Rinv ** 2, axis=1)), rtol=1e-9)
    # a known noise level (whitened residuals): no estimate, no degrees of freedom
    known = covariance_after_solve(X / 0.3, sigma2=1.0)
    assert known.dof is None and known.sigma2 == 1.0
    np.testing.assert_allclose(known.global_cov, 0.09 * Rinv @ Rinv.T, rtol=1e-9)
    # an unobservable parameter (a column that repeats another) is refused, not inverted into noise
    with pytest.raises(SingularNormalMatrix):
        covariance_after_solve(np.c_[X, 2.0 * X[:, 1]], np.r_[r])
    with pytest.raises(np.linalg.LinAlgError):
        covariance_after_solve(np.c_[X, 2.0 * X[:, 1]], sigma2=1.0)


def test_block_covariance_after_solve_is_the_linear_least_squares_closed_form():
    prob = LinearBlocks(column_scale=[1e-4, 1.0, 1e5])
    s, rep, ne = levenberg_marquardt(prob, prob.zero(), initial_lambda=1e-12)
    r, J = dense_view(prob)[0](pack(prob, s))
    m, n = J.shape
    assert ne.n_residuals == m and rep.n_parameters == n
    Rinv = np.linalg.inv(np.linalg.qr(J, mode="r"))
    s2 = float(r @ r) / (m - n)
    dense = s2 * Rinv @ Rinv.T
    cov = covariance_after_solve(ne)
    assert cov.dof == m - n and cov.sigma2 == pytest.approx(s2, rel=1e-10)
    P, B = prob.n_global, prob.block_size
    np.testing.assert_allclose(cov.global_cov, dense[:P, :P], rtol=1e-8)
    for b in range(prob.n_blocks):
        sl = slice(P + B * b, P + B * b + B)
        np.testing.assert_allclose(cov.block_cov[b], dense[sl, sl], rtol=1e-8)
        np.testing.assert_allclose(cov.global_block_cov[b], dense[:P, sl], rtol=1e-7,
                                   atol=1e-9 * np.abs(dense[:P, sl]).max())
    # a global parameter that no residual sees
    prob.Jg[:, :, 1] = 0.0
    _, _, ne0 = levenberg_marquardt(prob, prob.zero(), max_iterations=1)
    with pytest.raises(SingularNormalMatrix):
        covariance_after_solve(ne0)


def test_scaled_inverse_checks_its_input():
    A = np.array([[4.0, 2.0], [2.0, 3.0]])
    np.testing.assert_allclose(scaled_inverse(A) @ A, np.eye(2), atol=1e-15)
    assert scaled_inverse(np.zeros((0, 0))).shape == (0, 0)
    with pytest.raises(ValueError, match=r"square matrix, got shape \(2, 3\)"):
        scaled_inverse(np.ones((2, 3)))
    with pytest.raises(SingularNormalMatrix):
        scaled_inverse(np.ones((2, 2)))


def test_solver_report_documents_every_termination():
    doc = SolverReport.__doc__
    for t in TERMINATIONS:
        assert f'"{t}"' in doc, t
