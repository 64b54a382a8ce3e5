"""Levenberg–Marquardt for problems with one small dense block and many small independent blocks.

The residual vector is made of ``M`` observations of ``k`` components each (k = 2 for pixels).
Observation ``m`` depends on the *global* parameters ``g`` (intrinsics, rig extrinsics: a few dozen)
and on exactly one *block* ``b(m)`` of ``B`` parameters (a station pose, B = 6).  The normal
equations then have the arrow structure::

    [ U    W ] [dg]   [-e_g]        U = sum_m Jg^T Jg            (Pg x Pg, dense)
    [ W^T  V ] [db] = [-e_b]        V = blockdiag(V_b), V_b = sum_{m in b} Jb^T Jb   (B x B each)
                                    W_b = sum_{m in b} Jg^T Jb   (Pg x B each)

and the blocks are eliminated with the Schur complement (Triggs et al., "Bundle adjustment — a modern
synthesis", 2000, section 6.1)::

    S = U - sum_b W_b V_b^-1 W_b^T,   S dg = -e_g + sum_b W_b V_b^-1 e_b,   db_b = V_b^-1 (-e_b - W_b^T dg)

so one iteration costs O(M) and memory is O(M), never a dense (Pg + nB)^2 matrix.

Damping is Marquardt's scaled form ``diag(J^T J)`` (Jacobi column scaling, so one damping value suits
parameters of every magnitude), updated by Nielsen's rule (Nielsen, "Damping parameter in Marquardt's
method", IMM-REP-1999-05).  Termination (relative cost decrease, relative step, scaled gradient, a
stalled damping, the iteration limit) follows the rules of :mod:`rigcal.solve.termination`, shared
with the dense solver :mod:`rigcal.solve.dense`.

The covariance ``sigma^2 (J^T J)^-1`` of the global block and of every station block (its 6x6
diagonal block) comes from the same Schur factorisation in O(n_blocks):
:func:`rigcal.solve.covariance.covariance_after_solve` on the normal equations this solver returns.

This module imports nothing of rigcal beyond :mod:`rigcal.solve`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Protocol

import numpy as np
from numpy.typing import NDArray

from rigcal.errors import ConvergenceError
from rigcal.solve.covariance import Covariance, covariance_from_normal_equations
from rigcal.solve.termination import (
    MAX_LAMBDA,
    LMControl,
    SolverReport,
    nielsen_accept,
    nielsen_reject,
    predicted_decrease,
    scaled_step_norm,
)

Array = NDArray[np.float64]

__all__ = ["BlockProblem", "NormalEquations", "BlockLayout", "GroupedJacobian", "build_normal_equations",
           "solve_damped",
           "levenberg_marquardt", "WeightFn",
           # defined in rigcal.solve.covariance / rigcal.solve.termination, importable from here too
           "Covariance", "covariance_from_normal_equations", "SolverReport", "MAX_LAMBDA", "nielsen_accept",
           "nielsen_reject"]


class BlockProblem(Protocol):
    """What :func:`levenberg_marquardt` needs of a problem.

    ``block_of_obs`` (M,) gives the block index of each observation; it must be sorted ascending and
    every block in ``range(n_blocks)`` must own at least one observation.
    """

    n_global: int
    n_blocks: int
    block_size: int
    block_of_obs: NDArray[np.int64]

    def residuals(self, state: Any) -> Array:            # (M, k)
        ...

    def linearize(self, state: Any) -> tuple[Array, Array, Array]:   # r (M,k), Jg (M,k,Pg), Jb (M,k,B)
        ...

    def retract(self, state: Any, dg: Array, db: Array) -> Any:        # db (n_blocks, B)
        ...


@dataclass
class NormalEquations:
    """The arrow-shaped normal equations of one linearisation."""

    U: Array        # (Pg, Pg)
    V: Array        # (nb, B, B)
    W: Array        # (nb, Pg, B)
    e_g: Array      # (Pg,)  gradient J_g^T r
    e_b: Array      # (nb, B)
    cost: float     # 0.5 * sum r^2 (weighted)
    n_residuals: int = 0   # m, the number of residual components
    #: the unweighted residuals (M, k) at the linearisation point, where the solver keeps them
    #: (:func:`levenberg_marquardt`'s final normal equations): the caller need not evaluate them again
    residuals: Array | None = None


@dataclass
class BlockLayout:
    """Where each observation goes in a zero-padded (n_blocks, L, ...) array, L = largest block.

    Accumulating per-block sums as batched matrix products over the padded array is an order of
    magnitude faster than per-observation outer products followed by a segmented sum.
    """

    block: NDArray[np.int64]      # (M,) block of each observation
    slot: NDArray[np.int64]       # (M,) position of the observation within its block
    n_blocks: int
    length: int                   # L

    @classmethod
    def of(cls, block_of_obs: NDArray[np.int64], n_blocks: int) -> "BlockLayout":
        b = np.asarray(block_of_obs, dtype=np.int64)
        if b.size and np.any(np.diff(b) < 0):
            raise ValueError("observations must be sorted by block")
        starts = np.searchsorted(b, np.arange(n_blocks), side="left")
        counts = np.searchsorted(b, np.arange(n_blocks), side="right") - starts
        if np.any(counts <= 0):
            raise ValueError("every block needs at least one observation")
        slot = np.arange(b.size) - starts[b]
        return cls(b, slot, n_blocks, int(counts.max()))

    def pad(self, a: Array) -> Array:
        """(M, k, ...) -> (n_blocks, L * k, ...) with zero rows where a block has fewer observations."""
        out = np.zeros((self.n_blocks, self.length) + a.shape[1:])
        out[self.block, self.slot] = a
        return out.reshape((self.n_blocks, self.length * a.shape[1]) + a.shape[2:])


@dataclass
class GroupedJacobian:
    """``d r / d g`` of a problem whose observations fall into groups that each see only a few of the
    global parameters (a rig: camera c's points depend on its own intrinsics and rig pose only).

    ``values[g]`` (M_g, k, Q_g) holds the derivatives of group g's observations ``rows[g]`` (indices
    into the residuals, in the same order) with respect to the global columns ``columns[g]``.  Memory
    and time are then O(M Q), not O(M Pg): 16 cameras have Pg = 234 but Q_g <= 15.  ``blocks[g]`` and
    ``layouts[g]`` are the blocks the group sees and its :class:`BlockLayout` over them, fixed for a
    problem and built once (:meth:`plan`).

    ``np.asarray(J)`` and indexing give the dense (M, k, Pg) array (for tests and small problems).
    """

    values: list[Array]
    columns: list[NDArray[np.int64]]
    n_global: int
    rows: list[NDArray[np.int64]]
    blocks: list[NDArray[np.int64]]
    layouts: list[BlockLayout | None]

    @staticmethod
    def plan(rows: list[NDArray[np.int64]], block: NDArray[np.int64]
             ) -> tuple[list[NDArray[np.int64]], list[BlockLayout | None]]:
        """``blocks`` and ``layouts`` per group, for group rows in ascending block order."""
        blocks, layouts = [], []
        for idx in rows:
            ub, local = np.unique(block[idx], return_inverse=True)
            blocks.append(ub)
            layouts.append(BlockLayout.of(local.astype(np.int64), len(ub)) if idx.size else None)
        return blocks, layouts

    @property
    def shape(self) -> tuple[int, int, int]:
        M = sum(len(r) for r in self.rows)
        return (M, self.values[0].shape[1], self.n_global)

    def scaled(self, s: Array) -> "GroupedJacobian":
        """Every observation's rows times ``s`` (M, 1, 1), ``s`` in residual order."""
        return GroupedJacobian([v * s[r] for v, r in zip(self.values, self.rows)], self.columns, self.n_global,
                               self.rows, self.blocks, self.layouts)

    def to_dense(self) -> Array:
        M, k, P = self.shape
        out = np.zeros((M, k, P))
        for v, rows, cols in zip(self.values, self.rows, self.columns):
            out[np.ix_(rows, np.arange(k), cols)] = v
        return out

    def __array__(self, dtype: Any = None, copy: Any = None) -> Array:
        d = self.to_dense()
        return d if dtype is None else d.astype(dtype)

    def __getitem__(self, index: Any) -> Array:
        return self.to_dense()[index]


def _grouped_normal_terms(r: Array, Jg: GroupedJacobian, Jb: Array, n_blocks: int
                          ) -> tuple[Array, Array, Array]:
    """U (Pg, Pg), e_g (Pg,) and W (nb, Pg, B) from a :class:`GroupedJacobian`, group by group."""
    P, B = Jg.n_global, Jb.shape[2]
    U = np.zeros((P, P))
    e_g = np.zeros(P)
    W = np.zeros((n_blocks, P, B))
    for g, cols in enumerate(Jg.columns):
        rows = Jg.rows[g]
        if rows.size == 0 or len(cols) == 0:      # a group that sees no free global parameter
            continue
        Jv = Jg.values[g]                                      # (M_g, k, Q_g)
        J2 = Jv.reshape(-1, len(cols))
        U[np.ix_(cols, cols)] += J2.T @ J2
        e_g[cols] += J2.T @ r[rows].reshape(-1)
        lay = Jg.layouts[g]
        Wg = np.swapaxes(lay.pad(Jv), 1, 2) @ lay.pad(Jb[rows])  # (nb_g, Q_g, B)
        W[Jg.blocks[g][:, None], cols[None, :], :] += Wg       # (block, column) pairs are distinct
    return U, e_g, W


def build_normal_equations(r: Array, Jg: Array | GroupedJacobian, Jb: Array, layout: BlockLayout,
                           weights: Array | None = None) -> NormalEquations:
    """Accumulate U, V, W and the gradient from per-observation residuals and Jacobians.

    ``Jg`` is dense (M, k, Pg) or a :class:`GroupedJacobian`; ``weights`` (M,) optional per-observation
    weights (robust IRLS), applied as sqrt to r and J.
    """
    if weights is not None:
        s = np.sqrt(weights)[:, None]
        r = r * s
        Jg = Jg.scaled(s[..., None]) if isinstance(Jg, GroupedJacobian) else Jg * s[..., None]
        Jb = Jb * s[..., None]
    Jb_p = layout.pad(Jb)                          # (nb, L*k, B)
    if isinstance(Jg, GroupedJacobian):
        U, e_g, W = _grouped_normal_terms(r, Jg, Jb, layout.n_blocks)
    else:
        M, k, Pg = Jg.shape
        Jg2 = Jg.reshape(M * k, Pg)
        U = Jg2.T @ Jg2
        e_g = Jg2.T @ r.reshape(-1)
        W = np.swapaxes(layout.pad(Jg), 1, 2) @ Jb_p   # (nb, Pg, B)
    r_p = layout.pad(r)                            # (nb, L*k)
    JbT = np.swapaxes(Jb_p, 1, 2)
    V = JbT @ Jb_p
    e_b = (JbT @ r_p[..., None])[..., 0]
    return NormalEquations(U, V, W, e_g, e_b, 0.5 * float(np.sum(r * r)), int(r.size))


def solve_damped(ne: NormalEquations, lam: float) -> tuple[Array, Array]:
    """Solve the damped normal equations (diag(J^T J) scaled damping) by the Schur complement."""
    dU = np.diag(ne.U).copy()
    dV = np.einsum("bii->bi", ne.V).copy()
    # keep columns with no information from making the system singular
    dU[dU <= 0] = 1.0
    dV[dV <= 0] = 1.0
    Ud = ne.U + lam * np.diag(dU)
    Vd = ne.V + lam * dV[:, :, None] * np.eye(ne.V.shape[1])
    Vinv = np.linalg.inv(Vd)
    WVinv = ne.W @ Vinv                                    # (nb, Pg, B)
    # sum_b W_b V_b^-1 W_b^T as one (Pg, nb B) @ (nb B, Pg) product (BLAS; an einsum would loop)
    S = Ud - np.tensordot(WVinv, ne.W, axes=([0, 2], [0, 2]))
    rhs = -ne.e_g + np.einsum("bij,bj->i", WVinv, ne.e_b)
    if S.size:
        dg = np.linalg.solve(S, rhs)
    else:
        dg = np.zeros(0)
    db = -np.einsum("bij,bj->bi", Vinv, ne.e_b + np.einsum("bji,j->bi", ne.W, dg))
    return dg, db


WeightFn = Callable[[Array], Array]


def _normal_equations(problem: Any, state: Any, layout: BlockLayout, weight_fn: WeightFn | None,
                      weighted: bool = True) -> tuple[NormalEquations, Array, Array | None]:
    """:func:`_data_normal_equations` plus the problem's prior on its global parameters, when it has one:
    ``problem.prior(state)`` returns ``(r_p (K,), J_p (K, Pg))`` or None, residuals of a Gaussian prior
    (a regularisation) whose ``0.5 |r_p|^2`` joins the cost and whose ``J_p^T J_p``, ``J_p^T r_p`` join
    ``U`` and ``e_g``.  The residual count stays the data's."""
    ne, r, w = _data_normal_equations(problem, state, layout, weight_fn, weighted)
    prior = getattr(problem, "prior", None)
    pr = prior(state) if prior is not None else None
    if pr is not None:
        r_p, J_p = pr
        ne.U = ne.U + J_p.T @ J_p
        ne.e_g = ne.e_g + J_p.T @ r_p
        ne.cost = ne.cost + 0.5 * float(r_p @ r_p)
    return ne, r, w


def prior_cost(problem: Any, state: Any) -> float:
    """``0.5 |r_p|^2`` of the problem's prior at ``state`` (0 without one)."""
    prior = getattr(problem, "prior", None)
    pr = prior(state) if prior is not None else None
    return 0.0 if pr is None else 0.5 * float(pr[0] @ pr[0])


def _data_normal_equations(problem: Any, state: Any, layout: BlockLayout, weight_fn: WeightFn | None,
                           weighted: bool = True) -> tuple[NormalEquations, Array, Array | None]:
    """The normal equations of the data at ``state``, the residuals (M, k) and the weights (M,) or None.

    A problem whose ``normal_equations(state, weight_fn, weighted)`` returns them (not None) computes
    them itself.  A problem with ``linearize_chunks`` (observations in consecutive block ranges) is linearised and
    summed chunk by chunk, so that each chunk's Jacobians stay in cache (and memory holds one chunk's
    Jacobians, not all of them); otherwise in one piece.
    """
    direct = getattr(problem, "normal_equations", None)
    if direct is not None:
        out = direct(state, weight_fn, weighted)
        if out is not None:
            return out
    chunks = getattr(problem, "linearize_chunks", None)
    if chunks is None:
        r, Jg, Jb = problem.linearize(state)
        w = None if weight_fn is None else weight_fn(r)
        return build_normal_equations(r, Jg, Jb, layout, w if weighted else None), r, w
    P, B, nb = problem.n_global, problem.block_size, problem.n_blocks
    U, e_g = np.zeros((P, P)), np.zeros(P)
    V, W, e_b = np.zeros((nb, B, B)), np.zeros((nb, P, B)), np.zeros((nb, B))
    r_all = np.empty((len(problem.block_of_obs), 2))
    w_all = None if weight_fn is None else np.empty(len(problem.block_of_obs))
    cost, n_res = 0.0, 0
    for blocks, rows, r, Jg, Jb in chunks(state):
        w = None if weight_fn is None else weight_fn(r)
        r_all[rows] = r
        if w_all is not None:
            w_all[rows] = w
        ne = build_normal_equations(r, Jg, Jb, BlockLayout.of(problem.block_of_obs[rows] - blocks.start,
                                                              blocks.stop - blocks.start),
                                    w if weighted else None)
        U += ne.U
        e_g += ne.e_g
        V[blocks], W[blocks], e_b[blocks] = ne.V, ne.W, ne.e_b
        cost += ne.cost
        n_res += ne.n_residuals
    return NormalEquations(U, V, W, e_g, e_b, cost, n_res), r_all, w_all


def levenberg_marquardt(problem: BlockProblem, state: Any, *, max_iterations: int = 100,
                        cost_tol: float = 1e-12, step_tol: float = 1e-12, gradient_tol: float = 1e-10,
                        weight_fn: WeightFn | None = None, initial_lambda: float = 1e-7,
                        on_step: Callable[[int, float, float], None] | None = None,
                        start: tuple[NormalEquations, Array] | None = None
                        ) -> tuple[Any, SolverReport, NormalEquations]:
    """Minimise ``0.5 * sum ||r_m||^2`` (optionally IRLS-weighted) over the problem's parameters.

    ``weight_fn`` maps residuals (M, k) to per-observation weights (M,) for a robust loss; it is
    re-evaluated at each linearisation (iteratively re-weighted least squares).  ``on_step(iteration,
    cost, step)`` is called after each accepted step (the cost 0.5 sum r^2 and the scaled step norm),
    e.g. for a progress line.  ``start = (ne, r)``: the normal equations and residuals at ``state``,
    when the caller has them (least squares only): the solve then begins without linearising.
    Returns the final state, the report and the undamped normal equations at the final state (for
    the covariance), with the residuals there (``ne.residuals``).
    """
    layout = BlockLayout.of(problem.block_of_obs, problem.n_blocks)

    def weighted_cost(r: Array, w: Array | None) -> float:
        s = np.sum(r * r, axis=1)
        return 0.5 * float(np.sum(s if w is None else w * s))

    if start is not None:
        # the caller already has the undamped normal equations and residuals at ``state`` (e.g. after a
        # rejection round: the previous ones with the dropped points taken out); least squares only
        if weight_fn is not None:
            raise ValueError("a start with normal equations is for least squares (no weight_fn)")
        (ne, r), w = start, None
    else:
        ne, r, w = _normal_equations(problem, state, layout, weight_fn)
    if not (np.isfinite(ne.cost) and np.all(np.isfinite(ne.e_g)) and np.all(np.isfinite(ne.e_b))):
        # never "converged" on NaN: a non-finite residual or Jacobian at the start (an absurd value in
        # the data or in the initial guess) has no least-squares answer
        bad = int(np.sum(~np.isfinite(r)))
        raise ConvergenceError(f"the cost at the start is not finite ({bad} non-finite residual value(s)): "
                               "check the data for absurd or non-finite values")
    ctl = LMControl(ne.cost, max_iterations=max_iterations, cost_tol=cost_tol, step_tol=step_tol,
                    gradient_tol=gradient_tol, initial_lambda=initial_lambda, n_residuals=r.size)
    n_params = problem.n_global + problem.n_blocks * problem.block_size
    while ctl.next_iteration():
        diag = np.concatenate([np.diag(ne.U), np.einsum("bii->bi", ne.V).ravel()])
        grad = np.concatenate([ne.e_g, ne.e_b.ravel()])
        if ctl.gradient_converged(grad, diag, ne.cost):
            break
        dg, db = solve_damped(ne, ctl.lam)
        step = np.concatenate([dg, db.ravel()])
        pred = predicted_decrease(step, grad, _apply_JTJ(ne, dg, db))
        if ctl.model_converged(ne.cost, pred):
            break
        new_state = problem.retract(state, dg, db)
        if weight_fn is None:
            # least squares: linearise at the trial state straight away (its cost comes with it).  Near
            # the optimum nearly every step is accepted, and a separate residual pass would be wasted
            trial = _normal_equations(problem, new_state, layout, None)
            new_cost = trial[0].cost
        else:
            # IRLS: the trial is judged with the current weights, then re-linearised with new ones
            new_cost = weighted_cost(problem.residuals(new_state), w) + prior_cost(problem, new_state)
        if ctl.judge(ne.cost, new_cost, pred):
            old_cost = ne.cost
            state = new_state
            ne, r, w = trial if weight_fn is None else _normal_equations(problem, state, layout, weight_fn)
            step_norm = scaled_step_norm(step, diag)
            if on_step is not None:
                on_step(ctl.iterations, ne.cost, step_norm)
            if ctl.accepted(old_cost, ne.cost, step_norm):
                break
        elif ctl.done:
            break
    # undamped normal equations at the final state, unweighted, for the covariance
    if weight_fn is not None:
        ne, r, _ = _normal_equations(problem, state, layout, weight_fn, weighted=False)
    ne.residuals = r
    return state, ctl.report(ne.cost, r.size, n_params), ne


def _apply_JTJ(ne: NormalEquations, dg: Array, db: Array) -> Array:
    """``J^T J @ [dg, db]`` from the blocks (for the model decrease)."""
    top = ne.U @ dg + np.einsum("bij,bj->i", ne.W, db)
    bottom = np.einsum("bji,j->bi", ne.W, dg) + np.einsum("bij,bj->bi", ne.V, db)
    return np.concatenate([top, bottom.ravel()])
