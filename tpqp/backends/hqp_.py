r"""``hqp-<solver>``: the cascade of hierarchical QPs.

Level ``k`` minimizes the squared violation of its rows while every higher
level is held at its optimal violation; after the last level the remaining
freedom minimizes ``||ydot||^2``. The answer is the lexicographic
minimum-norm solution.

.. math::

    \min_{\dot y, w_k} \tfrac12 \|w_k\|^2 + \tfrac{\epsilon}{2} \|z\|^2
    \;\text{s.t.}\; l_k \le J_k \dot y - w_k \le u_k,\;
    l_i + w_i^{*-} \le J_i \dot y \le u_i + w_i^{*+} \;(i < k)

**Formulation.** Higher *equality* rows are not stacked as equality
constraints: fixed at their optimal values they are often linearly
dependent (repeated rows, rank-deficient levels, conflicts), which several
solvers reject ("constraints are inconsistent", singular KKT systems). The
cascade instead keeps a point ``y`` and an orthonormal basis ``Z`` of the
directions that leave every fixed equality row unchanged, and solves each
level in ``z`` with ``ydot = y + Z z``. Fixing an equality row shrinks
``Z`` to the null space of ``J_e Z`` (one SVD, rank decided with a
tolerance relative to the level's own ``J``), which cannot fail on
dependent rows. Equality rows enter the QP objective as
``||J_e (y + Z z) - l_e||^2`` (their slack eliminated); inequality rows
keep a slack variable each. Higher inequality rows are *held*: their
bounds widened by the optimal slack (``J y`` may not move further out
than it is) plus a small margin against round-off (``hold_margin``).
Rows of the held set that ``Z`` makes constant are dropped from the QP.

The optimal slack of a level is unique (the cost is strictly convex in
``w``), so holding it row by row keeps exactly the set of lexicographic
minimizers.

**Closed forms first.** A level without inequality rows takes the
least-squares step ``z = (J_e Z)^# (l_e - J_e y)`` and calls a QP only if
that step leaves a held inequality: an unconstrained optimum that is
feasible is the constrained optimum. A level of inequality rows that ``y``
already satisfies has zero slack at ``z = 0``. The final minimum-norm step is
``z = -Z^T y`` under the same condition.

**Hard levels** (``Level.hard``) are constraints: they are processed first,
whatever their position, and their optimal violation must be zero (within
the profile's certificate tolerance) or the solve fails as infeasible.

**Activations.** Rows with activation 0 are dropped. A fractional
activation is, by default, a row fully enforced (the velocity-damper bound
already encodes how hard an inequality pushes); with
``weight_by_activation=True`` the row's slack cost on a soft level is
weighted by its activation, ``||A_k w_k||^2``, the bridge to iCAT (a hard
level's rows hold whatever their activation).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._util import module_available
from ..exceptions import BackendNotFound, ProblemError
from ..kernels.levelqp import POLISH_CODES, POLISH_EXACT, LevelQP, unbias_level
from ..level import Level, stacked_source
from ..qp import EXACT_SOLVERS, SOLVER_MODULES, UNCONVERGED, QPResult, QPSolver
from ..solution import Solution, Status
from .registry import Backend, BackendSpec, register_backend

#: QP solvers the compiled cascade can call through their C entry points
COMPILED_QP_SOLVERS = ("daqp", "quadprog")


class _Held:
    """Held inequality rows ``lo <= G ydot <= hi`` (growing, level by level).

    The rows live in buffers of ``capacity`` rows (grown when full), the first
    :attr:`count` in use, so that the compiled steps (``compiled=True``:
    :mod:`tpqp.kernels.steps`) append to them in place; the numpy methods
    below are their reference.
    """

    def __init__(self, n: int, capacity: int = 0, compiled: bool = False) -> None:
        self.buffers = (np.zeros((capacity, n)), np.zeros(capacity), np.zeros(capacity))
        self.count = 0
        self.steps: Any = None
        if compiled:
            from ..kernels import steps

            self.steps = steps

    @property
    def G(self) -> np.ndarray:
        return self.buffers[0][: self.count]

    @property
    def lo(self) -> np.ndarray:
        return self.buffers[1][: self.count]

    @property
    def hi(self) -> np.ndarray:
        return self.buffers[2][: self.count]

    def reserve(self, rows: int) -> None:
        """Make room for ``rows`` more rows."""
        G, lo, hi = self.buffers
        need = self.count + rows
        if need > G.shape[0]:
            size = max(need, 2 * G.shape[0])
            grown = (np.zeros((size, G.shape[1])), np.zeros(size), np.zeros(size))
            for new, old in zip(grown, self.buffers, strict=True):
                new[: self.count] = old[: self.count]
            self.buffers = grown

    def add(self, G: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        self.reserve(G.shape[0])
        end = self.count + G.shape[0]
        self.buffers[0][self.count : end] = G
        self.buffers[1][self.count : end] = lo
        self.buffers[2][self.count : end] = hi
        self.count = end

    def include(self, y: np.ndarray, margin: float) -> None:
        """Widen the bounds so that ``y`` satisfies them with ``margin``.

        A QP answer is accurate to the solver's tolerance only: it may leave a
        held row by that much. Widening by what it left (at most the check in
        the check after each QP) keeps the current point feasible for every later
        level, so round-off cannot make a later QP infeasible; the price, a
        higher level worsened by solver accuracy, is what :func:`tpqp.certify`
        measures.
        """
        if self.steps is not None:
            self.steps.held_include(*self.buffers, self.count, y, float(margin))
        elif self.count:
            Gy = self.G @ y
            np.minimum(self.lo, Gy - margin, out=self.lo)
            np.maximum(self.hi, Gy + margin, out=self.hi)

    def holds(self, y: np.ndarray, slack: float = 0.0) -> bool:
        """Every held row holds at ``y``, within ``slack``."""
        if not self.count:
            return True
        if self.steps is not None:
            return bool(self.steps.held_holds(*self.buffers, self.count, y, float(slack)))
        Gy = self.G @ y
        return bool(((Gy >= self.lo - slack) & (Gy <= self.hi + slack)).all())

    def in_subspace(
        self, y: np.ndarray, Z: np.ndarray, row_tol: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Held rows in ``z`` coordinates: ``lo - G y <= (G Z) z <= hi - G y``."""
        if self.steps is not None:
            Z = np.ascontiguousarray(Z)
            return self.steps.held_in_subspace(*self.buffers, self.count, y, Z, float(row_tol))
        C = self.G @ Z
        Gy = self.G @ y
        # rows that Z makes constant are satisfied at y by construction: drop them
        keep = np.einsum("ij,ij->i", C, C) > row_tol**2
        return C[keep], self.lo[keep] - Gy[keep], self.hi[keep] - Gy[keep]


@dataclass
class _LevelRows:
    """The rows of one level that constrain anything (activation > 0, a finite bound).

    Attributes:
        J: rows, shape (m, n); lo, hi: bounds, shape (m,); a: activations, shape (m,).
        eq: mask of the equality rows (``lo == hi``), shape (m,).
        row_tol: rank tolerance of these rows, ``rtol`` times their scaled norm.
    """

    J: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    a: np.ndarray
    eq: np.ndarray
    row_tol: float


@dataclass
class _Cascade:
    """The state of one solve: the point, the free subspace, the held rows, diagnostics."""

    y: np.ndarray
    Z: np.ndarray
    held: _Held
    order: list[int]
    ranks: list[int | None]
    paths: list[str]
    fallbacks: list[tuple[int | None, str]] = field(default_factory=list)
    polish: list[dict[str, Any]] = field(default_factory=list)
    qp_time: float = 0.0
    qp_calls: int = 0


def select_rows(level: Level, rtol: float) -> _LevelRows | None:
    """The rows of ``level`` that constrain anything, scaled; None if there are none.

    Rows with activation 0 or no finite bound are dropped. A soft level is
    divided by its largest row norm (its minimizers do not change: the cost is
    scaled by a constant), a hard level row by row by each row's norm (the same
    feasible set); all-zero rows are left as they are. Every threshold and QP
    tolerance after this is then relative to the rows' norms: absolute
    tolerances against rows of norm 1e-6 would accept an answer far from the
    optimum, against rows of norm 1e6 would reject every answer.
    """
    a = level.activation
    rows = (a > 0.0) & (np.isfinite(level.lower) | np.isfinite(level.upper))
    if not rows.any():
        return None
    if rows.all():
        J, lo, hi = level.J, level.lower, level.upper
    else:
        J, lo, hi, a = level.J[rows], level.lower[rows], level.upper[rows], a[rows]
    norms = _row_norms(J)
    if level.hard:
        scale = np.where(norms > 0.0, norms, 1.0)
        J, lo, hi = J / scale[:, None], lo / scale, hi / scale
    else:
        biggest = float(norms.max())
        if biggest > 0.0 and biggest != 1.0:
            J, lo, hi = J / biggest, lo / biggest, hi / biggest
    return _LevelRows(J, lo, hi, a, lo == hi, rtol * _frobenius(J))


def _row_norms(J: np.ndarray) -> np.ndarray:
    """Euclidean norm of every row of ``J``, shape (m,), without overflow."""
    big = np.abs(J).max(axis=1, initial=0.0)
    safe = np.where(big > 0.0, big, 1.0)
    return big * np.sqrt(((J / safe[:, None]) ** 2).sum(axis=1))


def _frobenius(J: np.ndarray) -> float:
    """``||J||_F`` computed without overflow (scaled by the largest entry first)."""
    big = float(np.abs(J).max(initial=0.0))
    if big == 0.0 or not np.isfinite(big):
        return big
    return big * float(np.linalg.norm(J / big))


def build_level_qp(
    level: int | None,
    y: np.ndarray,
    Z: np.ndarray,
    held: _Held,
    Aw: np.ndarray,
    bw: np.ndarray,
    Ji: np.ndarray,
    li: np.ndarray,
    ui: np.ndarray,
    wi: np.ndarray | None,
    row_tol: float,
    regularization: float,
) -> LevelQP:
    r"""One level's QP in ``x = [z; w_I]``, ``ydot = y + Z z``.

    .. math::

        \min \tfrac12 \|A_w z - b_w\|^2 + \tfrac{\epsilon}{2}\|z\|^2
        + \tfrac12 \|W_I w_I\|^2 \;\text{s.t.}\;
        lo_h - G y \le G Z z \le hi_h - G y,\;
        l_I - J_I y \le J_I Z z - w_I \le u_I - J_I y

    Args:
        level: index of the level in the hierarchy.
        y: current point, shape (n,).
        Z: free subspace, shape (n, r).
        held: the held rows of the higher levels.
        Aw: the (activation-weighted) equality rows in ``z``, ``A_w = W_E J_E Z``,
            shape (m_E, r).
        bw: their right-hand side, ``b_w = W_E (l_E - J_E y)``, shape (m_E,).
        Ji: the inequality rows, shape (m_I, n).
        li: their lower bounds, shape (m_I,).
        ui: their upper bounds, shape (m_I,).
        wi: slack weights (activations) of the inequality rows, or None (1).
        row_tol: rows of ``G Z`` with a norm at or below this are dropped.
        regularization: ``epsilon``, the weight of ``||z||^2``.
    """
    r = Z.shape[1]
    mi = Ji.shape[0]
    H = np.zeros((r + mi, r + mi))
    Hz = Aw.T @ Aw
    Hz.flat[:: r + 1] += regularization
    H[:r, :r] = Hz
    idx = np.arange(r, r + mi)
    H[idx, idx] = 1.0 if wi is None else np.maximum(wi * wi, 1e-12)
    f = np.zeros(r + mi)
    f[:r] = -Aw.T @ bw
    Ch, hlo, hhi = held.in_subspace(y, Z, row_tol)
    C = np.zeros((Ch.shape[0] + mi, r + mi))
    C[: Ch.shape[0], :r] = Ch
    Jy = Ji @ y
    C[Ch.shape[0] :, :r] = Ji @ Z
    C[Ch.shape[0] :, r:] = -np.eye(mi)
    lo = np.concatenate([hlo, li - Jy])
    hi = np.concatenate([hhi, ui - Jy])
    x0 = np.zeros(r + mi)
    x0[r:] = Jy - np.clip(Jy, li, ui)  # z = 0 with its current slack: feasible
    return LevelQP(H, f, C, lo, hi, x0, y, Z, level=level, held=int(Ch.shape[0]))


def minimum_norm_qp(y: np.ndarray, Z: np.ndarray, held: _Held) -> LevelQP:
    """The final step's QP: ``min 1/2 ||y + Z z||^2`` under the held rows, in ``z``."""
    C, lo, hi = held.in_subspace(y, Z, 1e-12)
    r = Z.shape[1]
    return LevelQP(np.eye(r), Z.T @ y, C, lo, hi, np.zeros(r), y, Z, None, int(C.shape[0]))


#: rows ``a_i, a_j`` count as orthogonal when ``|a_i . a_j| <= cosine |a_i| |a_j|``
#: (:func:`separable_step`; the compiled ``tpqp.kernels.steps.SEPARABLE_COSINE``)
SEPARABLE_COSINE = 1e-14
#: the closed form needs ``w_i^2 |a_i|^2 >= margin * epsilon`` on every moving row
#: (:func:`separable_step`; the compiled ``tpqp.kernels.steps.SEPARABLE_MARGIN``)
SEPARABLE_MARGIN = 1e4


def separable_step(
    Ae: np.ndarray,
    te: np.ndarray,
    AiZ: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    wi: np.ndarray | None,
    row_tol: float,
    regularization: float,
) -> np.ndarray | None:
    r"""The closed form of a level whose rows are pairwise orthogonal in ``z``; None if not.

    With the rows ``a_i`` of ``[A_e; J_I Z]`` pairwise orthogonal (zero rows
    aside), every row reaches its target at once, so the level's optimal
    violation is 0, and the least-norm point that reaches them is

    .. math::

        z = \sum_i a_i \, t_i / \|a_i\|^2,\quad
        t_i = b_i \text{ (equality)},\; \operatorname{clip}(0, l_i, u_i)
        \text{ (inequality)}:

    the limit of the level QP's Tikhonov-regularized answer as its de-bias
    rounds go on (row ``i``'s error shrinks by ``epsilon / (epsilon +
    |a_i|^2)`` per round), as the least-squares step is for a level of
    equality rows. A row that is zero in ``z`` cannot move and adds nothing
    (the QP leaves its slack where it is); a row of norm in ``(0, row_tol]``
    is left to the QP (its answer there is its regularization's), and so is a
    level with a row whose weighted squared norm ``w_i^2 |a_i|^2`` is below
    ``SEPARABLE_MARGIN epsilon``: the rounds shrink that row's error by
    ``epsilon / (epsilon + w_i^2 |a_i|^2)`` each, too slowly to reach this
    point, which is taken only where it is the QP path's answer to round-off.
    Orthogonal:
    ``|a_i . a_j| <= SEPARABLE_COSINE |a_i| |a_j|``, so that a row misses its
    target by at most ``SEPARABLE_COSINE sqrt(m) |a_i| ||z||``, far below the
    round-off threshold of the level's fix.

    Args:
        Ae: equality rows in ``z`` (weighted or not), shape (m_E, r).
        te: their targets (weighted as ``Ae``), shape (m_E,).
        AiZ: inequality rows in ``z``, shape (m_I, r).
        lo: their lower bounds minus their value at ``y``, shape (m_I,).
        hi: their upper bounds minus their value at ``y``, shape (m_I,).
        wi: the inequality rows' slack weights (activations), or None (1).
        row_tol: the level's rank tolerance.
        regularization: the level QP's ``epsilon``.
    """
    A = np.concatenate([Ae, AiZ])
    t = np.concatenate([te, np.minimum(np.maximum(0.0, lo), hi)])
    sq = np.einsum("ij,ij->i", A, A)
    norms = np.sqrt(sq)
    if ((sq > 0.0) & (norms <= row_tol)).any():
        return None
    w2 = np.ones(A.shape[0])  # the equality rows come weighted
    if wi is not None:
        w2[Ae.shape[0] :] = wi * wi
    if ((sq > 0.0) & (w2 * sq < SEPARABLE_MARGIN * regularization)).any():
        return None
    off = np.abs(A @ A.T)
    np.fill_diagonal(off, 0.0)
    if (off > SEPARABLE_COSINE * np.outer(norms, norms)).any():
        return None
    moving = sq > 0.0
    return A[moving].T @ (t[moving] / sq[moving])


@dataclass
class LevelStep:
    """One level of the cascade up to its QP solver call (see :func:`prepare_level`).

    Attributes:
        path: ``"empty"`` (no row constrains anything), ``"closed-form"``,
            ``"satisfied"``, ``"separable"`` (:func:`separable_step`), ``"no
            freedom"``, or ``"qp"``: :attr:`qp` to solve.
        rank: rank of the equality rows in the free subspace.
        row_tol: rank tolerance of the level's rows.
        Vt: right singular vectors of the equality rows in the free subspace,
            shape (r, r), or None when there are none (rank 0).
        Je, be: the scaled equality rows, shape (m_E, n), and their values.
        Ji, li, ui: the scaled inequality rows, shape (m_I, n), and their bounds.
        y_new: the point a closed form reaches (the current point on
            ``"satisfied"``, ``"no freedom"`` and ``"empty"``), None on ``"qp"``.
        qp: the level QP on ``"qp"``, else None.
    """

    path: str
    rank: int
    row_tol: float
    Vt: np.ndarray | None
    Je: np.ndarray
    be: np.ndarray
    Ji: np.ndarray
    li: np.ndarray
    ui: np.ndarray
    y_new: np.ndarray | None
    qp: LevelQP | None


def prepare_level(
    k: int,
    level: Level,
    y: np.ndarray,
    Z: np.ndarray,
    held: _Held,
    rtol: float,
    weighted: bool,
    regularization: float,
    kernel: str = "numpy",
    separable: bool = True,
) -> LevelStep:
    """Level ``k`` of the cascade up to its QP solver call: rows, SVD, closed form or QP.

    The rows that constrain anything, scaled (:func:`select_rows`); the SVD
    of the (weighted) equality rows in the free subspace ``Z``; the closed
    forms: a level without inequality rows takes the least-squares step if it
    keeps every held row, a level of inequality rows that ``y`` satisfies
    stays at ``y``, a level whose rows are pairwise orthogonal in ``Z`` takes
    :func:`separable_step` if it keeps every held row (then it is also the
    optimum under them), a level without freedom left stays at ``y``;
    otherwise its QP (:func:`build_level_qp`).

    Args:
        k: index of the level in the hierarchy.
        level: the level.
        y: current point, shape (n,).
        Z: free subspace, shape (n, r).
        held: the held rows of the higher levels (compiled buffers with
            ``kernel="numba"``).
        rtol: rank tolerance relative to the level's scaled Frobenius norm.
        weighted: weight each row's cost by its activation.
        regularization: ``epsilon``, the weight of ``||z||^2`` in the QP.
        kernel: ``"numpy"`` (this function, the reference) or ``"numba"``
            (:func:`tpqp.kernels.steps.prepare_step`, the same step compiled).
        separable: try :func:`separable_step` (False: such a level solves its QP).
    """
    if kernel == "numba":
        return _prepare_compiled(k, level, y, Z, held, rtol, weighted, regularization, separable)
    n = y.shape[0]
    rows = select_rows(level, rtol)
    if rows is None:
        none = np.zeros((0, n))
        return LevelStep("empty", 0, 0.0, None, none, np.zeros(0), none, np.zeros(0),
                         np.zeros(0), y, None)  # fmt: skip
    r = Z.shape[1]
    eq, ineq = rows.eq, ~rows.eq
    weights = rows.a if weighted and not level.hard else None  # soft levels' trade-offs
    Je, be = rows.J[eq], rows.lo[eq]
    Ji, li, ui = rows.J[ineq], rows.lo[ineq], rows.hi[ineq]
    Ae = Je @ Z
    bw = be - Je @ y
    if weights is not None:
        we = weights[eq]
        Aw, bw = we[:, None] * Ae, we * bw
    else:
        Aw = Ae
    # SVD of the (weighted) equality rows in the free subspace: it gives the
    # closed-form step and, afterwards, the null space that fixes them
    Vt = None
    rank = 0
    if Ae.shape[0] and r:
        U, s, Vt = np.linalg.svd(Aw, full_matrices=True)
        rank = int((s > rows.row_tol).sum())
    path, y_new = "qp", None
    if not ineq.any() and r:
        assert Vt is not None
        z = Vt[:rank].T @ ((U[:, :rank].T @ bw) / s[:rank])
        candidate = y + Z @ z
        if held.holds(candidate):
            path, y_new = "closed-form", candidate
    elif not eq.any():
        Jy = Ji @ y
        if ((Jy >= li) & (Jy <= ui)).all():
            path, y_new = "satisfied", y
    if y_new is None and separable and r and Ji.shape[0]:
        Jy = Ji @ y
        wi = weights[ineq] if weights is not None else None
        z = separable_step(Aw, bw, Ji @ Z, li - Jy, ui - Jy, wi, rows.row_tol, regularization)
        if z is not None:
            candidate = y + Z @ z
            if held.holds(candidate):
                path, y_new = "separable", candidate
    if y_new is None and r == 0:
        path, y_new = "no freedom", y
    qp = None
    if y_new is None:
        wi = weights[ineq] if weights is not None else None
        qp = build_level_qp(k, y, Z, held, Aw, bw, Ji, li, ui, wi, rows.row_tol, regularization)
    return LevelStep(path, rank, rows.row_tol, Vt, Je, be, Ji, li, ui, y_new, qp)


#: no equality rows (the compiled fix takes an array)
_NO_ROWS = np.zeros((0, 0))
#: path codes of :func:`tpqp.kernels.steps.prepare_step`
_PATHS = {1: "empty", 2: "closed-form", 3: "satisfied", 4: "no freedom", 5: "qp", 8: "separable"}


def _prepare_compiled(
    k: int,
    level: Level,
    y: np.ndarray,
    Z: np.ndarray,
    held: _Held,
    rtol: float,
    weighted: bool,
    regularization: float,
    separable: bool,
) -> LevelStep:
    """:func:`prepare_level` in one compiled call (``kernel="numba"``)."""
    from ..kernels import steps

    G, hlo, hhi = held.buffers
    (code, rank, row_tol, Vt, Je, be, Ji, li, ui, y_new, H, f, C, lo, hi, x0, nc) = (
        steps.prepare_step(
            level.J, level.lower, level.upper, level.activation, bool(level.hard), float(rtol),
            bool(weighted), float(regularization), y, np.ascontiguousarray(Z), G, hlo, hhi,
            held.count, bool(separable),
        )
    )  # fmt: skip
    path = _PATHS[int(code)]
    qp = None
    if path == "qp":
        qp = LevelQP(H, f, C, lo, hi, x0, y, Z, level=k, held=int(nc))
        y_new = None
    return LevelStep(path, int(rank), float(row_tol), Vt if rank else None, Je, be, Ji, li, ui,
                     y_new, qp)  # fmt: skip


class HierarchicalQP(Backend):
    """Cascade of QPs, one per level, over any QP solver.

    Options:
        solver: QP solver for every level (a qpsolvers name, or
            ``"cvxpy"``); a list gives one per level (in hierarchy order, the
            final minimum-norm step uses the first), a mapping from level
            index or level name to solver overrides some levels.
        profile: tolerance profile (``default``, ``low_accuracy``,
            ``high_accuracy``), see :mod:`tpqp.profiles`.
        regularization: Tikhonov weight ``epsilon`` on ``||z||^2`` in every
            level's QP, keeping it strictly convex (quadprog needs it);
            small enough that :func:`tpqp.certify` passes.
        weight_by_activation: weight each soft level row's slack cost by its
            activation (a bool; a hard level's rows hold whatever their
            activation).
        native: use tpqp's direct solver APIs where they exist (daqp,
            proxqp: warm-started objects kept per level between calls);
            False goes through ``qpsolvers.solve_problem`` (same answers).
        rtol: rank tolerance of fixed equality rows, relative to the level's
            Frobenius norm (as the ``tp`` backend).
        fallback: QP solver that retries a level whose QP failed, or whose
            answer the polish could not certify (None: no retry). The answer
            records it (``extras["paths"]``: ``qp:a->b``,
            ``extras["fallbacks"]``), so a benchmark can count them. DAQP
            0.11 declares some feasible, degenerate level QPs infeasible; the
            generic ``hqp`` backend retries those with quadprog.
        hold_margin: how far a held inequality row may move past its optimal
            slack, against round-off. None: 1e-10 for polished answers and the
            active-set solvers (daqp, quadprog: exact answers), the profile's
            tolerance for the others (``polish=False``). Keep it small:
            relaxing a higher level by ``d`` lets a lower level change by about
            ``sqrt(d)`` on degenerate stacks.
        polish: make every QP answer exact on its active set (a bool, default
            True; see :mod:`tpqp.kernels.levelqp`): the rows within
            ``100 tol`` of a bound become equalities, the equality-constrained
            QP is solved exactly, and the answer is accepted only if it meets
            the KKT conditions (every row holds, multipliers of the right
            sign) at a cost no larger than the solver's. An answer that cannot
            be certified goes to ``fallback``, else the solve ends
            ``INACCURATE`` at that level. Whether a row of a level is violated
            (fixed in the null space) or satisfied (held) is decided on the
            polished point. ``extras["polish"]`` records each QP's outcome.
        separable: take the closed form of a level whose rows are pairwise
            orthogonal in the free subspace (a bool, default True; path
            ``separable``, see :func:`separable_step`): its optimal violation
            is 0 and the least-norm point reaching it is explicit, the limit
            of the level QP's regularized answer and its de-bias rounds, taken
            when it keeps every held row. False solves such a level's QP.
        kernel: ``"numba"`` (compiled on first use and cached, see
            :meth:`warmup`) or ``"numpy"`` (the readable reference: the cascade
            below in Python, polished in numpy). With ``"numba"`` the QP
            solvers' answers are polished by the compiled polish, and the
            whole cascade runs in one compiled call
            (:mod:`tpqp.kernels.cascade`) where it can: ``hqp`` with its
            default solver (every level QP solved by the compiled dense
            active-set method from its feasible start, KKT-checked; paths
            ``qp:active-set``), and one ``solver`` for every level among
            ``daqp`` and ``quadprog`` with ``native=True`` (``hqp-daqp``,
            ``hqp-quadprog``: the solver's C routine called from compiled
            code, its answer certified by its own multipliers or else
            polished, the Tikhonov bias removed by proximal rounds solved on
            the answer's working set with one factorization, a round whose
            working set changes solved by the same solver; a call that returns
            no answer is retried by the compiled active set, path
            ``qp:<solver>->active-set``). ``qp_time`` then counts the time
            inside the QP solves only (the solver calls and the rounds; the
            certificate and the polish are overhead), ``qp_calls`` each of
            them (each round is a QP). A level the kernel cannot certify
            reruns the solve on this Python path with the QP solver and
            fallback (``extras["kernel_fallback"]`` says why); a C library its
            binding did not verify keeps every solve on the Python path.
    """

    #: the exact path of this backend may run as one compiled call (``hqp``)
    compiled_cascade = False

    defaults = {
        "solver": "daqp",
        "profile": "default",
        "regularization": 1e-10,
        "weight_by_activation": False,
        "native": True,
        "rtol": 1e-10,
        "hold_margin": None,
        "fallback": None,
        "polish": True,
        "separable": True,
        "kernel": "numba",
        "transitions": "strict",  # continuous task transitions: tpqp/backends/transitions.py
    }

    def check_options(self) -> None:
        """Validate the options and choose the tolerances that follow from them.

        Raises:
            ProblemError: a bad option value, or an unknown QP solver name.
            BackendNotFound: a named QP solver is not installed.
        """
        self.profile = self.profile_option()
        self.regularization = self.number("regularization")
        self.rtol = self.number("rtol")
        self.weighted = self.flag("weight_by_activation")
        self.native = self.flag("native")
        self.polish = self.flag("polish")
        self.separable = self.flag("separable")
        self.kernel = self.choice("kernel", ("numba", "numpy"))
        self.choice("transitions", ("strict", "continuous"))  # transitions.TRANSITIONS
        solver = self.options["solver"]
        names = _solver_names(solver)
        if names is None:
            raise ProblemError(
                f"backend {self.name!r}: option solver={solver!r} must be a solver name, "
                "a list of names or a mapping from level to name"
            )
        fallback = self.options["fallback"]
        if fallback is not None:
            if not isinstance(fallback, str):
                raise ProblemError(
                    f"backend {self.name!r}: option fallback={fallback!r} must be a solver "
                    "name or None"
                )
            names = [*names, fallback]
        if not names:
            raise ProblemError(f"backend {self.name!r}: option solver={solver!r} names no solver")
        for name in names:
            if name not in SOLVER_MODULES:
                raise ProblemError(
                    f"backend {self.name!r}: unknown QP solver {name!r}; "
                    f"known: {', '.join(SOLVER_MODULES)}"
                )
            module, extra = SOLVER_MODULES[name]
            if not module_available(module):
                raise BackendNotFound(
                    f"backend {self.name!r}: QP solver {name!r} is not installed: "
                    f"pip install 'tpqp[{extra}]'"
                )
        self._qp: dict[str, QPSolver] = {}
        self._polish_qp: Any = None
        self._run_cascade: Any = None
        self._qp_settings: np.ndarray | None = None
        #: the level-QP solver of the compiled cascade: the own active set (hqp
        #: with its default solver), daqp or quadprog through their C entry points
        #: (hqp-daqp, hqp-quadprog: one solver for every level); None: the Python path
        self.compiled_solver: str | None = None
        if self.kernel == "numba" and self.polish:
            if type(self).compiled_cascade and solver == type(self).defaults["solver"]:
                self.compiled_solver = "active-set"
            elif solver in COMPILED_QP_SOLVERS and self.native:
                self.compiled_solver = solver
        #: the whole cascade runs in one compiled call (a C solver: if its binding
        #: verified the installed library, decided on the first solve or warm-up,
        #: which import numba; ``import tpqp`` and the construction do not)
        self.compiled = self.compiled_solver is not None
        #: an unpolished QP answer's row whose slack exceeds this is violated:
        #: fixed, not held (a polished answer uses a round-off bound instead)
        self.fix_threshold = 10 * self.profile.tol
        if self.options["hold_margin"] is None:
            # polished answers are exact, whatever solver produced them
            exact = self.polish or all(name in EXACT_SOLVERS for name in names)
            self.hold_margin = 1e-10 if exact else self.profile.tol
        else:
            self.hold_margin = self.number("hold_margin")

    # --- solver choice ------------------------------------------------------

    def _qp_solver(self, name: str) -> QPSolver:
        qp = self._qp.get(name)
        if qp is None:
            qp = self._qp[name] = QPSolver(name, self.profile, self.native)
        return qp

    def _solver_for(self, index: int, level: Level) -> str:
        solver = self.options["solver"]
        if isinstance(solver, str):
            return solver
        if isinstance(solver, Mapping):
            default = solver.get("default", "daqp")
            return str(solver.get(index, solver.get(level.name, default)))
        if index >= len(solver):
            raise ProblemError(
                f"backend {self.name!r}: option solver lists {len(solver)} solvers, "
                f"but the hierarchy has a level {index}"
            )
        return str(solver[index])

    def _default_solver(self) -> str:
        solver = self.options["solver"]
        if isinstance(solver, str):
            return solver
        if isinstance(solver, Mapping):
            return str(solver.get("default", "daqp"))
        return str(solver[0])

    # --- the cascade --------------------------------------------------------

    def solve(self, levels: Sequence[Level], n: int) -> Solution:
        """Solve the hierarchy level by level, one QP per level.

        Every QP of the solve shares one deadline, the profile's ``time_limit``.
        With ``transitions="continuous"`` the strict cascade is run inside the
        continuous-transition pass; it runs compiled when :attr:`compiled` is set.

        Returns:
            The solution; on a failure, its status, the level that failed and the
            QP solver's native status.
        """
        # continuous task transitions (tpqp/backends/transitions.py) wrap the strict cascade
        inner = getattr(self, "_strict_pass", False)  # set by transitions.solve_continuous
        if not inner:  # one deadline per solve, shared by every QP of every cascade pass
            self._deadline = time.perf_counter() + self.profile.time_limit
        if self.options["transitions"] == "continuous" and not inner:
            from .transitions import solve_continuous

            return solve_continuous(self, levels, n)
        if self.compiled and self._compiled_kernel() is not None:
            return self._solve_compiled(levels, n)
        return self._solve_python(levels, n)

    def warmup(self) -> None:
        """Compile (or load from numba's cache) this backend's kernels now.

        The first solve with ``kernel="numba"`` otherwise pays it: a compile
        into an empty numba cache takes about a minute on a loaded machine
        (once per install: the machine code is cached next to the module), a
        fresh process then imports numba and loads the cache in a few seconds
        (``benchmarks/bench_cascade.py --compile``). A no-op with
        ``kernel="numpy"``. For ``hqp-daqp`` and
        ``hqp-quadprog`` it also decides whether the compiled cascade can call
        the solver's C library (:attr:`compiled` is False afterwards if not).
        """
        if self.kernel != "numba":
            return
        if self.compiled and self._compiled_kernel() is not None:
            # a box, a conflicting equality level and a band: every kind of step runs
            levels = [
                Level(np.eye(2), lower=[-1.0, -1.0], upper=[1.0, 1.0], hard=True),
                Level(np.array([[1.0, 1.0]]), [3.0]),
                Level(np.array([[1.0, -1.0]]), lower=[0.5], upper=[0.7]),
            ]
            self._deadline = time.perf_counter() + self.profile.time_limit
            self._solve_compiled(levels, 2)
        else:  # the Python cascade's compiled steps and polish (tpqp/kernels/steps.py)
            self._kernel_steps()

    def _compiled_kernel(self) -> Any:
        """The compiled cascade, or None if the chosen C solver is not bound.

        None also sets :attr:`compiled` False: the binding did not verify the
        installed library, and the solves take the Python path.
        """
        if self._run_cascade is None:
            ready = time.perf_counter()
            from ..kernels import cascade

            available = {
                "active-set": True,
                "daqp": cascade.DAQP_AVAILABLE,
                "quadprog": cascade.QUADPROG_AVAILABLE,
            }
            if not available[str(self.compiled_solver)]:
                self.compiled, self.compiled_solver = False, None
                return None
            self._run_cascade = cascade.run_cascade
            # set-up, not the solve's time (outside a solve there is no deadline yet)
            self._deadline = getattr(self, "_deadline", 0.0) + time.perf_counter() - ready
        return self._run_cascade

    def _solve_compiled(self, levels: Sequence[Level], n: int) -> Solution:
        """The whole cascade in one compiled call; the Python path if it cannot certify.

        Per QP, ``extras["polish"]`` records the solver, its outcome (a C
        solver's answer ``certified`` by its own multipliers, else polished, else
        rejected), the solver's and the polish's iterations and the solver's exit
        flag. ``qp_time`` is the time inside the QP solves only (the solver
        calls and the de-bias rounds, each a QP): a C solver's certificate and
        the polish are overhead (the active set is the solver, all of it is QP
        time).
        """
        run = self._compiled_kernel()
        if self._qp_settings is None:
            self._call_constants()
        kc, name, numbers, solver = self._constants
        J, lo, hi, act, offsets, hard, order, order_list = self._packed(levels, n)
        y, status, failed, value, ranks, paths, calls, qp_time, polish = run(
            J, lo, hi, act, offsets, hard, order, *numbers,
            self._deadline - time.perf_counter(), *solver,
        )  # fmt: skip
        # Python numbers once (tolist), not a numpy scalar per field; a level
        # whose start is a degenerate vertex was solved by the active set
        path_list = paths.tolist()
        records = [
            {
                "level": None if row[0] < 0 else int(row[0]),
                "solver": (
                    "active-set"
                    if row[0] >= 0 and path_list[int(row[0])] == kc.PATH_QP_VERTEX
                    else name
                ),
                "outcome": kc.OUTCOMES[int(row[1])],
                "iterations": int(row[2]),
                "active": int(row[3]),
                "moved": row[4],
                "polish_iterations": int(row[5]),
                "exitflag": int(row[6]),
            }
            for row in polish.tolist()
        ]
        failed_at = None if failed < 0 else int(failed)
        if status != 0 and status not in (kc.CASCADE_HARD_VIOLATED, kc.CASCADE_TIME_LIMIT):
            # not certified in the compiled cascade: the Python path decides
            solution = self._solve_python(levels, n)
            where = "minimum-norm step" if failed_at is None else f"level {failed_at}"
            reason = f"{name} {kc.CASCADE_FAILURES[int(status)]}"
            if value:
                reason += f" ({kc.OUTCOMES[int(value)]}"
                if int(value) == kc.OUTCOME_SOLVER_FAILED and records:
                    reason += f", exit flag {records[-1]['exitflag']}"
                reason += ")"
            solution.extras["kernel_fallback"] = {
                "level": failed_at,
                "reason": f"{where}: {reason}",
            }
            solution.extras["polish"] = records + list(solution.extras.get("polish", []))
            solution.qp_time += float(qp_time)
            solution.qp_calls += int(calls)
            return solution
        names = self._path_names
        extras: dict[str, Any] = {
            "paths": [names[p] for p in path_list],
            "order": list(order_list),
            "fallbacks": [],
            "polish": records,
        }
        rank_list: list[int | None] = [None if r < 0 else r for r in ranks.tolist()]
        if status == kc.CASCADE_TIME_LIMIT:  # no rerun can help: the solve's time is spent
            where = "the minimum-norm step" if failed_at is None else f"level {failed_at}"
            return Solution(
                ydot=y,
                backend=self.name,
                status=Status.TIME_LIMIT,
                options=dict(self.options),
                ranks=rank_list,
                failed_level=failed_at,
                solver=name,
                native_status=(
                    f"no time left ({self.profile.time_limit:g} s per solve, at {where})"
                ),
                partial=True,
                qp_time=float(qp_time),
                qp_calls=int(calls),
                extras=extras,
            )
        if status == kc.CASCADE_HARD_VIOLATED:
            return Solution(
                ydot=y,
                backend=self.name,
                status=Status.INFEASIBLE,
                options=dict(self.options),
                ranks=rank_list,
                failed_level=failed_at,
                solver=name,
                native_status=f"hard level violated by {value:.3g}",
                partial=True,
                qp_time=float(qp_time),
                qp_calls=int(calls),
                extras=extras,
            )
        extras["regularization"] = self.regularization
        solution = Solution._solved(y, self.name, dict(self.options), rank_list)
        solution.qp_time = float(qp_time)
        solution.qp_calls = int(calls)
        solution.extras = extras
        return solution

    def _call_constants(self) -> None:
        """What every compiled solve passes on unchanged, computed at the first one.

        ``_constants``: the cascade module, the C solver's name, the options as
        the kernel's Python floats and bool, in its order (``rtol`` to
        ``certify_tol``; fixed once the backend is built: :meth:`check_options`
        validated them), and its last three arguments (the solver's code, its
        settings buffer and whether separable levels take their closed form).
        Also the settings and the path names.
        """
        from ..kernels import cascade as kc

        name = str(self.compiled_solver)
        self._qp_settings = kc.solver_settings(name, self.profile)
        self._path_names = {code: text.format(solver=name) for code, text in kc.PATH_NAMES.items()}
        tol = self.profile.tol
        numbers = (
            float(self.rtol),
            float(self.regularization),
            bool(self.weighted),
            float(self.hold_margin),
            float(max(100 * tol, 1e-9)),  # act_tol: rows this close to a bound start active
            float(100 * tol + 1e-9),  # held_tol: how far a QP answer may leave a held row
            float(self.profile.certify_tol),
        )
        solver = (kc.SOLVER_CODES[name], self._qp_settings, bool(self.separable))
        self._constants = (kc, name, numbers, solver)

    def _packed(self, levels: Sequence[Level], n: int) -> tuple[Any, ...]:
        """The levels packed for :func:`tpqp.kernels.cascade.run_cascade`.

        ``(J, lower, upper, activation, offsets, hard, order, order_list)``: the
        rows stacked, the level boundaries, the hard flags and the solve order
        (hard levels first) as arrays and as a list. The rows of one
        :func:`~tpqp.level.split_levels` call's levels, all of them in order
        (:func:`~tpqp.level.stacked_source`), are its stacked arrays as they
        are; other levels are concatenated (one ``np.concatenate`` per field:
        the levels' arrays are float64 already). The structure part (every
        level's row count and hardness) is kept from the last solve: a control
        loop solves the same structure at every step.
        """
        # one int per level: its row count, or its complement (< 0) for a hard level
        key = tuple([~lv.m if lv.hard else lv.m for lv in levels])
        cached = getattr(self, "_structure", None)
        if cached is None or cached[0] != key:
            count = len(levels)
            sizes = [~m if m < 0 else m for m in key]
            offsets = np.zeros(count + 1, dtype=np.int64)
            np.cumsum(sizes, out=offsets[1:])
            hard = np.array([m < 0 for m in key], dtype=np.bool_)
            order_list = [k for k in range(count) if key[k] < 0]
            order_list += [k for k in range(count) if key[k] >= 0]
            order = np.array(order_list, dtype=np.int64)
            cached = self._structure = (key, offsets, hard, order, order_list)
        _, offsets, hard, order, order_list = cached
        if not levels:
            empty = np.zeros(0)
            return np.zeros((0, n)), empty, empty, empty, offsets, hard, order, order_list
        stack = stacked_source(levels)
        if stack is not None:
            J, lo, hi, act = stack.J, stack.lower, stack.upper, stack.activation
            return J, lo, hi, act, offsets, hard, order, order_list
        J = np.concatenate([lv.J for lv in levels])
        lo = np.concatenate([lv.lower for lv in levels])
        hi = np.concatenate([lv.upper for lv in levels])
        act = np.concatenate([lv.activation for lv in levels])
        return J, lo, hi, act, offsets, hard, order, order_list

    def _solve_python(self, levels: Sequence[Level], n: int) -> Solution:
        """The cascade in Python, level by level (the reference of the compiled one).

        With ``kernel="numba"`` each level's glue around its QP solver call is
        compiled (:mod:`tpqp.kernels.steps`: one call before the solver, one
        after); the logic here (solver per level, retries, deadline, statuses)
        is the same for both kernels.
        """
        compiled = self.kernel == "numba"
        if compiled:
            self._kernel_steps()
        order = [k for k, lv in enumerate(levels) if lv.hard]
        order += [k for k, lv in enumerate(levels) if not lv.hard]
        state = _Cascade(
            y=np.zeros(n),
            Z=np.eye(n),
            held=_Held(n, sum(lv.m for lv in levels), compiled),
            order=order,
            ranks=[None] * len(levels),
            paths=[""] * len(levels),
        )
        for k in order:
            failed = self._solve_level(state, k, levels[k])
            if failed is not None:
                return failed
        failed = self._minimum_norm(state)
        if failed is not None:
            return failed
        return Solution(
            ydot=state.y,
            backend=self.name,
            options=dict(self.options),
            ranks=state.ranks,
            qp_time=state.qp_time,
            qp_calls=state.qp_calls,
            extras={**self._extras(state), "regularization": self.regularization},
        )

    def _kernel_steps(self) -> Any:
        """The compiled steps, compiled (or loaded from numba's cache) on first use."""
        if getattr(self, "_steps", None) is None:
            ready = time.perf_counter()
            from ..kernels import steps

            # every kind of step on a 2-variable hierarchy: a hard box (satisfied),
            # an equality row (closed form), a band (its QP), each fixed
            levels = [
                Level(np.eye(2), lower=[-1.0, -1.0], upper=[1.0, 1.0], hard=True),
                Level(np.array([[1.0, 1.0]]), [0.5]),
                Level(np.array([[1.0, -1.0]]), lower=[0.5], upper=[0.7]),
            ]
            y, Z, held = np.zeros(2), np.eye(2), _Held(2, 4, compiled=True)
            for k, level in enumerate(levels):
                step = prepare_level(k, level, y, Z, held, 1e-10, False, 1e-10, "numba")
                y_new = y if step.y_new is None else step.y_new
                Z = self._fix_compiled(Z, held, step, y_new, True)[0]
            held.include(y, 0.0)
            held.in_subspace(y, Z, 1e-12)
            one, box = np.ones(1), np.ones((1, 1))
            steps.polish_level(box, one, box, -one, one, one, one, 1e-9, 8, 20, 1e-10, 1)
            self._steps = steps
            # set-up, not the solve's time (outside a solve there is no deadline yet)
            self._deadline = getattr(self, "_deadline", 0.0) + time.perf_counter() - ready
        return self._steps

    def _extras(self, state: _Cascade) -> dict[str, Any]:
        return {
            "paths": state.paths,
            "order": state.order,
            "fallbacks": state.fallbacks,
            "polish": state.polish,
        }

    def _failure(
        self, state: _Cascade, k: int | None, solver: str, status: Status, native: str
    ) -> Solution:
        """The last good point, with the level that failed and why."""
        return Solution(
            ydot=state.y,
            backend=self.name,
            status=status,
            options=dict(self.options),
            ranks=state.ranks,
            failed_level=k,
            solver=solver,
            native_status=native,
            partial=True,
            qp_time=state.qp_time,
            qp_calls=state.qp_calls,
            extras=self._extras(state),
        )

    def _solve_level(self, state: _Cascade, k: int, level: Level) -> Solution | None:
        """Solve level ``k`` (closed form or QP), fix it; a failure or None."""
        step = prepare_level(
            k, level, state.y, state.Z, state.held, self.rtol, self.weighted,
            self.regularization, self.kernel, self.separable,
        )  # fmt: skip
        state.ranks[k], state.paths[k] = step.rank, step.path
        if step.path == "empty":
            return None
        solver = self._solver_for(k, level)
        exact = True  # closed forms are exact; a QP answer is exact once polished
        if step.qp is not None:
            x, path, failed = self._solve_qp(state, k, solver, step.qp)
            state.paths[k] = path
            if failed is not None:
                return failed
            assert x is not None
            y_new = step.qp.ydot(x)
            exact = self.polish
        else:
            assert step.y_new is not None
            y_new = step.y_new
        violation = self._fix_level(state, step, y_new, exact)
        if level.hard and violation > self.profile.certify_tol:
            return self._failure(  # y is still the last good answer
                state, k, solver, Status.INFEASIBLE, f"hard level violated by {violation:.3g}"
            )
        state.y = y_new
        return None

    def _fix_level(
        self, state: _Cascade, step: LevelStep, y_new: np.ndarray, exact: bool
    ) -> float:
        """Fix a solved level at its optimum, for every lower level; its violation at ``y_new``.

        Equality rows by the null space; inequality rows at their optimal
        slack: a violated row (``w != 0``) stays exactly where it is at every
        lexicographic optimum (the optimal slack is unique), so it is fixed
        like an equality row, by the null space; that keeps degenerate active
        sets (more active rows than freedom) out of the later QPs. Satisfied
        rows are held. On an exact point (closed form, polished QP answer) a
        row is violated when its slack exceeds round-off,
        ``1e-9 (1 + ||J_i||_1 ||y||_inf)``; on an unpolished answer when it
        exceeds ``10 tol``, so that solver round-off cannot fix a satisfied row.

        Returns the level's violation at ``y_new``, the larger of the norms of
        the inequality slack and the equality residual (a hard level's check).
        With ``kernel="numba"``: :func:`tpqp.kernels.steps.fix_level`.
        """
        if self.kernel == "numba":
            state.Z, violation = self._fix_compiled(state.Z, state.held, step, y_new, exact)
            return violation
        Ji, li, ui, Je, be = step.Ji, step.li, step.ui, step.Je, step.be
        if step.rank and step.Vt is not None:
            state.Z = state.Z @ step.Vt[step.rank :].T
        eq_residual = float(np.linalg.norm(Je @ y_new - be)) if Je.shape[0] else 0.0
        if not Ji.shape[0]:
            return eq_residual
        Jy = Ji @ y_new
        w = Jy - np.clip(Jy, li, ui)
        if exact:
            threshold = 1e-9 * (1.0 + np.abs(Ji).sum(axis=1) * float(np.abs(y_new).max()))
        else:
            threshold = np.full(w.shape, self.fix_threshold)
        violated = np.abs(w) > threshold
        Z = state.Z
        if violated.any() and Z.shape[1]:
            _, sv, Vtv = np.linalg.svd(Ji[violated] @ Z, full_matrices=True)
            state.Z = Z @ Vtv[int((sv > step.row_tol).sum()) :].T
        kept = ~violated
        if kept.any():
            margin = self.hold_margin
            state.held.add(Ji[kept], li[kept] - margin, ui[kept] + margin)
        return max(_violation(Jy, li, ui), eq_residual)

    def _fix_compiled(
        self, Z: np.ndarray, held: _Held, step: LevelStep, y_new: np.ndarray, exact: bool
    ) -> tuple[np.ndarray, float]:
        """:meth:`_fix_level` in one compiled call: the new ``Z`` and the violation."""
        from ..kernels import steps

        held.reserve(step.Ji.shape[0])
        Vt = _NO_ROWS if step.Vt is None else step.Vt
        Z, held.count, violation = steps.fix_level(
            Z, Vt, step.rank, step.Je, step.be, step.Ji, step.li, step.ui, y_new, bool(exact),
            float(self.fix_threshold), float(step.row_tol), *held.buffers, held.count,
            float(self.hold_margin),
        )  # fmt: skip
        return Z, float(violation)

    def _minimum_norm(self, state: _Cascade) -> Solution | None:
        """The remaining freedom minimizes ``||ydot||^2``; a failure or None."""
        Z = state.Z
        if not Z.shape[1]:
            return None
        candidate = state.y - Z @ (Z.T @ state.y)
        if state.held.holds(candidate):
            state.y = candidate
            return None
        qp = minimum_norm_qp(state.y, Z, state.held)
        x, _, failed = self._solve_qp(state, None, self._default_solver(), qp)
        if failed is not None:
            return failed
        assert x is not None
        state.y = qp.ydot(x)
        return None

    # --- one QP: solve, retry, polish, check ---------------------------------

    def _solve_qp(
        self, state: _Cascade, k: int | None, solver: str, qp: LevelQP
    ) -> tuple[np.ndarray | None, str, Solution | None]:
        """Solve a level QP with retries and the polish: ``(x, path, failure)``."""
        slot: Any = "minimum norm" if k is None else k
        result = self._run(state, solver, qp, slot)
        path = f"qp:{solver}"
        finished = None  # an unconverged iterate the exact polish finished, before any retry
        if self.polish and result.x is not None and result.status in UNCONVERGED:
            finished, _ = self._polished(state, k, qp, result.x, solver)
            if finished is not None:
                result = QPResult(finished, Status.SOLVED, f"{result.native}, polished")
                path += " (polished)"
        if result.status is not Status.SOLVED and result.status is not Status.TIME_LIMIT:
            # x0 is feasible by construction, so a failure here is the solver's,
            # not the problem's: retry with proximal iterations from that point
            state.fallbacks.append((k, result.native))
            result = self._proximal(state, solver, qp, slot)
            path = f"qp:{solver}+proximal"
        fallback = self.options["fallback"]
        if result.status is Status.TIME_LIMIT:  # no retry can help: the solve's time is spent
            where = "the minimum-norm step" if k is None else f"level {k}"
            native = f"{result.native} ({self.profile.time_limit:g} s per solve, at {where})"
            return None, path, self._failure(state, k, solver, result.status, native)
        if result.status is not Status.SOLVED and fallback is not None:
            state.fallbacks.append((k, result.native))
            result = self._run(state, fallback, qp, slot)
            path, solver, fallback = f"qp:{solver}->{fallback}", fallback, None
        unsolved = result.status is not Status.SOLVED
        if result.x is None or (unsolved and not self.polish):
            return None, path, self._failure(state, k, solver, result.status, result.native)
        x: np.ndarray | None
        x = result.x
        if self.polish and finished is None:  # a finished iterate is polished already
            x, reason = self._polished(state, k, qp, x, solver)
            if x is None and fallback is not None:
                state.fallbacks.append((k, f"{solver}: {reason}"))
                retry = self._run(state, fallback, qp, slot)
                path, solver = f"qp:{solver}->{fallback}", fallback
                if retry.status is Status.SOLVED and retry.x is not None:
                    x, reason = self._polished(state, k, qp, retry.x, solver)
                else:
                    reason = f"{retry.status.value} ({retry.native})"
            if x is None:
                where = "minimum-norm step" if k is None else f"level {k}"
                native = f"{result.native}; {where}: answer not certified, polish {reason}"
                status = result.status if unsolved else Status.INACCURATE
                return None, path, self._failure(state, k, solver, status, native)
            if unsolved:
                path += " (polished)"
        ydot = qp.ydot(x)
        if not state.held.holds(ydot, 100 * self.profile.tol + 1e-9):
            native = "answer leaves the held constraints"
            return None, path, self._failure(state, k, solver, Status.INACCURATE, native)
        state.held.include(ydot, 0.0)
        return x, path, None

    def _polished(
        self, state: _Cascade, k: int | None, qp: LevelQP, x: np.ndarray, solver: str
    ) -> tuple[np.ndarray | None, str]:
        """The polished answer and ``"polished"``, or None and why it was rejected."""
        act_tol = max(100 * self.profile.tol, 1e-9)
        rounds = 8  # then the primal active set finishes
        arrays = (qp.H, qp.f, qp.C, qp.lo, qp.hi, x, qp.x0)
        # C-contiguous and writable float arrays (some solvers return read-only
        # answers): one compiled signature, the one compiled before the solve
        H, f, C, lo, hi, x, x0 = (np.require(a, float, ["C", "W"]) for a in arrays)
        iterations = 20 * (qp.C.shape[0] + H.shape[0]) + 20
        if self.kernel == "numba":  # the polish and its de-bias rounds in one compiled call
            eps = self.regularization if k is not None else 0.0
            xp, code, used, active, _rounds = self._kernel_steps().polish_level(
                H, f, C, lo, hi, x, x0, float(act_tol), rounds, iterations, float(eps), qp.r
            )
        else:
            polish = self._polish_function()
            xp, code, used, active = polish(
                H, f, C, lo, hi, x, x0, float(act_tol), rounds, iterations
            )
            if int(code) in POLISH_EXACT and k is not None and self.regularization > 0.0:
                xp, refined = self._unbiased(H, f, C, lo, hi, xp, x0, float(act_tol), qp)
                used += refined
        outcome = POLISH_CODES[int(code)]
        state.polish.append(
            {
                "level": k,
                "solver": solver,
                "outcome": outcome,
                "iterations": int(used),
                "active": int(active),
                "moved": float(np.abs(xp - x).max(initial=0.0)),
            }
        )
        if int(code) not in POLISH_EXACT:
            return None, outcome.removeprefix("rejected: ")
        return xp, outcome

    def _unbiased(
        self, H: np.ndarray, f: np.ndarray, C: np.ndarray, lo: np.ndarray, hi: np.ndarray,
        x: np.ndarray, x0: np.ndarray, act_tol: float, qp: LevelQP,
    ) -> tuple[np.ndarray, int]:  # fmt: skip
        """Remove the Tikhonov bias of ``epsilon ||z||^2`` from a polished level answer.

        Up to three proximal rounds ``f - epsilon [z_j; 0]``, solved on the
        working set of the polished point with one factorization, a round that
        fails its certificate there polished in full (numpy
        :func:`tpqp.kernels.levelqp.unbias_level`, the reference of the
        compiled polish's rounds). The rounds are part of the polish: on this
        path neither ``qp_calls`` nor ``qp_time`` counts them. Returns the
        point and the polish iterations spent.
        """
        xr, used, _calls, _active = unbias_level(
            H, f, C, lo, hi, x, x0, act_tol, self.regularization, qp.r
        )
        return xr, int(used)

    def _polish_function(self) -> Any:
        polish_qp: Any  # a numba dispatcher or its numpy reference
        if self._polish_qp is None:
            ready = time.perf_counter()
            if self.kernel == "numba":
                from ..kernels.levelqp_numba import polish_qp
            else:
                from ..kernels.levelqp import polish_qp
            one, box = np.ones(1), np.ones((1, 1))  # compiled (or loaded) now, on a 1-row QP
            polish_qp(box, one, box, -one, one, one, one, 1e-9, 8, 20)
            self._polish_qp = polish_qp
            # set-up, not the solve's time (outside a solve there is no deadline yet)
            self._deadline = getattr(self, "_deadline", 0.0) + time.perf_counter() - ready
        return self._polish_qp

    def _run(self, state: _Cascade, solver: str, qp: LevelQP, slot: Any) -> QPResult:
        """One QP solver call, timed and counted.

        Unpolished, an answer worse than ``x0`` is refused.
        """
        if solver not in self._qp:  # its first use imports it: set-up, not the solve's time
            ready = time.perf_counter()
            self._qp_solver(solver)
            self._deadline += time.perf_counter() - ready
        start = time.perf_counter()
        left = self._deadline - start  # the time left of this solve
        result = self._qp_solver(solver).solve(
            qp.H, qp.f, qp.C, qp.lo, qp.hi, slot=slot, time_limit=left
        )
        elapsed = time.perf_counter() - start
        native_time = float(getattr(result, "time", 0.0) or 0.0)
        state.qp_time += native_time if native_time > 0.0 else elapsed
        state.qp_calls += 1
        if not self.polish and result.status is Status.SOLVED and result.x is not None:
            # (the polish checks a polished answer exactly instead)
            x, x0 = result.x, qp.x0
            value, start_value = qp.cost(x), qp.cost(x0)
            if value > start_value + 10 * self.profile.tol * (1.0 + abs(start_value)):
                native = f"{result.native}, but worse than the feasible start"
                return QPResult(None, Status.INACCURATE, native)
        return result

    def _proximal(
        self, state: _Cascade, solver: str, qp: LevelQP, slot: Any, rho: float = 1.0
    ) -> QPResult:
        """Proximal-point iterations from the feasible point ``x0``.

        ``x_{j+1} = argmin 1/2 x^T H x + f^T x + rho/2 ||x - x_j||^2`` under the
        same constraints: every inner QP is well conditioned (``H + rho I``), and
        a fixed point is a minimizer of the level QP. Dual active-set solvers
        (daqp, quadprog) declare some degenerate, only positive semidefinite
        level QPs infeasible; this is how the cascade retries them.
        """
        Hr = qp.H + rho * np.eye(qp.H.shape[0])
        x = np.array(qp.x0, dtype=float)
        step_tol = max(self.profile.tol, 1e-12)
        max_iter = 100
        inner = LevelQP(Hr, qp.f, qp.C, qp.lo, qp.hi, qp.x0, qp.y, qp.Z, qp.level, qp.held)
        for iteration in range(1, max_iter + 1):
            inner.f = qp.f - rho * x
            inner.x0 = x
            result = self._run(state, solver, inner, slot)
            if result.status is not Status.SOLVED or result.x is None:
                return result
            step = float(np.linalg.norm(result.x - x))
            x = result.x
            if step <= step_tol * (1.0 + float(np.linalg.norm(x))):
                return QPResult(x, Status.SOLVED, f"solved (proximal, {iteration} iterations)")
        native = f"proximal iterations did not converge ({max_iter})"
        # the last iterate is feasible to the solver's accuracy: the polish may
        # still certify it (it is an answer to check, not a solution)
        return QPResult(x if self.polish else None, Status.MAX_ITER, native)


def _violation(Jy: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """``||J y - clip(J y, lo, hi)||``: how far the rows are outside their bounds."""
    if not Jy.size:
        return 0.0
    return float(np.linalg.norm(Jy - np.clip(Jy, lo, hi)))


def _solver_names(solver: Any) -> list[str] | None:
    """The solver names an option ``solver`` gives, or None if it is not one."""
    if isinstance(solver, str):
        return [solver]
    if isinstance(solver, Mapping):
        names = list(solver.values())
    elif isinstance(solver, Sequence):
        names = list(solver)
    else:
        return None
    if not all(isinstance(name, str) for name in names):
        return None
    return names


class GenericHierarchicalQP(HierarchicalQP):
    """``hqp``: the cascade with the recommended defaults (daqp, quadprog fallback)."""

    defaults = {**HierarchicalQP.defaults, "fallback": "quadprog"}
    compiled_cascade = True


register_backend(
    BackendSpec(
        "hqp",
        GenericHierarchicalQP,
        "cascade of hierarchical QPs (daqp, quadprog fallback); choose with solver=",
        requires=("daqp", "quadprog"),
        extra="all",
    )
)
for _solver, (_module, _extra) in SOLVER_MODULES.items():
    register_backend(
        BackendSpec(
            f"hqp-{_solver}",
            HierarchicalQP,
            f"cascade of hierarchical QPs, each solved by {_solver}",
            requires=(_module,),
            extra=_extra,
            fixed=(("solver", _solver),),
        )
    )

__all__ = [
    "HierarchicalQP",
    "LevelQP",
    "LevelStep",
    "SOLVER_MODULES",
    "build_level_qp",
    "prepare_level",
    "select_rows",
]
