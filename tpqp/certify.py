r"""Lexicographic certificate of a solution.

A control vector ``ydot`` is lexicographically optimal for a hierarchy when,
for every soft level ``k``, its level-``k`` violation :math:`v_k(\dot y)`
(as in :func:`tpqp.violations`) equals the least level-``k`` violation
reachable without increasing the violation of any higher soft level, every
hard level's rows holding exactly:

.. math::

    r_k = \min_y v_k(y) \quad \text{s.t.} \quad
    v_i(y) \le v_i(\dot y) \;\; \forall\, i < k \text{ soft}, \qquad
    l_h \le J_h y \le u_h \;\; \forall\, h \text{ hard}

and the gap is :math:`g_k = v_k(\dot y) - r_k`. A hard level is a
constraint of every reference problem wherever it stands in the list; its
own gap is its violation :math:`v_h(\dot y)`.

Traded tolerance
----------------
A level passes when :math:`-t \max(1, r_k) \le g_k \le t` (``t`` = ``tol``). A
gap *below* ``-t max(1, r_k)`` fails too, and is reported in
:attr:`Certificate.traded` (relative to a large reference :math:`r_k`, as the
conic reference is accurate relative to its own size: a reference of 12.8 has
been seen 1.8e-5 above the optimum that two active-set solvers agreed on):
``ydot`` does better at level ``k`` than any point of the higher levels'
optimal sets can, which it can only do by spending a higher level's
tolerance there. Such trades are cheap: at a higher level ``i`` with a
non-zero optimal violation the violation is flat to first order along its
optimal set, so exceeding it by :math:`d \le t` moves ``J_i y`` by about
:math:`\sqrt{d}` and may lower a lower level by as much. For example,
rows ``x_1 = 1`` and ``x_1 = -1`` at level 0 (optimum :math:`\sqrt 2` at
:math:`x_1 = 0`) and ``x_1 = 1`` at level 1 (optimum 1): the point
:math:`x_1 = \epsilon` exceeds level 0 by
:math:`d = \sqrt{2 + 2\epsilon^2} - \sqrt 2 \approx \epsilon^2/\sqrt 2`,
within ``t`` for :math:`\epsilon = 10^{-3.5}`, and lowers level 1 by
:math:`\epsilon \approx 2^{1/4} \sqrt d`, far more than ``t``: the
certificate fails it as traded.

Reference path
--------------
It shares no code with the backends it checks: one second-order cone program
per soft level, built here with numpy/scipy and solved by clarabel's native
interface (``clarabel.DefaultSolver``, not qpsolvers). For level ``k``, with
variables ``y``, an epigraph variable ``s`` and per-row violations ``t``:

.. math::

    \min\; s \quad \text{s.t.} \quad
    J_k y - t_k \le u_k,\;\; -J_k y - t_k \le -l_k \;\;(\text{finite bounds only}),
    \quad t_k \ge 0 \;\;(\text{implied on equality rows}),
    \quad \|t_k\|_2 \le s,

over the admissible set of the higher levels (below). The reported reference
is not clarabel's objective: it is :math:`v_k(y_{ref})`, recomputed from the
returned point after checking that the point is admissible within
:data:`RECHECK_TOL` (relative to ``1 +`` the size of each bound). A status
other than ``Solved`` (``AlmostSolved`` is accepted only when the point
passes that re-check), or a point that fails it, is retried once with
:data:`CLARABEL_RETRY`, then reported in :attr:`Certificate.failed_levels`
with the reason, never guessed.

The admissible set of the higher levels
---------------------------------------
Taken literally, the definition is ill-conditioned where it matters most:
at a level that is optimal with a non-zero violation :math:`r_i`, loosening
the budget :math:`v_i \le r_i` by :math:`\epsilon` lets the lower levels gain
about :math:`\sqrt{2 r_i \epsilon}` (the violation is flat to first order
along the level's optimal set). A norm budget relaxed by round-off (1e-9)
reports gaps of 1e-5 for exact lexicographic solutions. So a higher soft
level ``i`` enters the problems of the lower levels in one of two forms:

- level ``i`` passed (:math:`g_i \le` ``tol``): its optimal set, through an
  exact equivalent of :math:`v_i(y) \le r_i`. The optimal violation vector
  :math:`t_i^*` is unique (minimum-norm point of a convex set), so
  :math:`v_i(y) \le r_i` holds exactly when no row violates more than at the
  reference point :math:`y_i`; then rows violated at :math:`y_i` (and equality
  rows) have the same :math:`J y` at every optimal point, so they become
  equalities :math:`J y = J y_i` (eliminated: ``y = y_p + Z z``, ``Z`` an
  orthonormal null-space basis by SVD, so the solver never sees dependent
  equalities), and the other rows keep their bounds, widened by
  :data:`FREEZE_SLACK` ``* (||J_row|| (1 + ||y_i||) + |J_row y_i|)`` (relative to
  the row, as its round-off; the lower levels' references spend all of it,
  so it is kept at about 100 times the round-off). When :math:`g_i = 0`
  this is the definition;
  when :math:`0 < g_i \le` ``tol`` the lower levels are compared with the
  lexicographic optimum rather than with a budget loosened by
  ``ydot``'s own slack (a ``ydot`` that spends that slack on a lower level
  gets a negative gap there, which fails as traded when it is below
  ``-tol``). While no higher gap is
  negative, this set is inside the literal one (up to the slack), so a
  positive gap here is a lower bound of the literal gap: it never fails a
  level the definition passes.
- level ``i`` failed (:math:`g_i >` ``tol``, or its reference failed): the
  norm budget of the definition, :math:`\|t_i\|_2 \le b_i` with
  :math:`b_i = v_i(\dot y) + 10^{-9} (1 + v_i(\dot y))` (:data:`BUDGET_SLACK`,
  against round-off), an SOC constraint with ``t_i`` as for level ``k``,
  widened if needed to hold each accepted reference point (which met it
  within the re-check tolerance). The gaps below a failed level are best
  effort: the certificate has failed already.

Because of the flatness above, an interior-point answer with a violation
accurate to 1e-12 may have ``J y`` off by 1e-6, and the next levels fix
``J y``. Each answer is therefore polished: on the face it identifies (level
rows at or beyond a bound, inequality rows without slack) the optimum solves
an equality-constrained least-squares problem, solved exactly by SVD; the
polished point is kept when it is admissible and no worse (both within
:data:`BUDGET_SLACK`).

Violations are Euclidean norms computed without overflow
(:func:`tpqp.solution.stable_norm`: scaled by the largest entry when the
sum of squares would overflow, as for rows near 1e160).

Rows with activation 0 are dropped, and so are rows whose two bounds are
infinite (they impose nothing). A level with no rows left has reference 0;
so has a soft level where ``ydot`` has violation exactly 0 and is admissible
(``ydot`` attains the minimum: no solve). When the admissible equalities
leave a single point, that point is the reference (no solve either).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from .exceptions import BackendNotFound, ProblemError
from .level import Level, as_hierarchy, real_array
from .solution import stable_norm

__all__ = [
    "BUDGET_SLACK",
    "CLARABEL_RETRY",
    "FREEZE_SLACK",
    "CLARABEL_SETTINGS",
    "Certificate",
    "RANK_RTOL",
    "RECHECK_TOL",
    "SCALE_ABOVE",
    "certify",
]

#: relaxation against round-off: norm budgets ``b = B + BUDGET_SLACK * (1 + B)``;
#: a row of a passed level violated at its reference point by more than
#: ``10 BUDGET_SLACK * (||J_row|| (1 + ||y_i||) + |J_row y_i|)`` is fixed there
BUDGET_SLACK = 1e-9
#: the free rows of a passed level are widened by
#: ``FREEZE_SLACK * (||J_row|| (1 + ||y_i||) + |J_row y_i|)``: about 100 times the
#: round-off of ``J_row y``, no more, as the lower levels' references spend all of
#: it (1e-9 there, 1000 times the round-off, moved a reference 3.7e-4 along a row
#: nearly parallel to the optimal set and reported a gap of 7.3e-6 for the exact
#: answer of ``tests/problems.py`` ``fuzz_case("conflicting", 32, 629894073)``)
FREEZE_SLACK = 1e-12
#: a reference point must meet each admissible row within
#: ``RECHECK_TOL * (1 + |bound|)`` and each budget within ``RECHECK_TOL * (1 + B)``
RECHECK_TOL = 1e-7
#: a level with an entry (of ``J`` or a finite bound) above this in magnitude is
#: divided by its largest entry for the reference solves (see ``_Rows``)
SCALE_ABOVE = 1e8
#: singular values below ``RANK_RTOL * max(1, max |entry|)`` count as zero
#: (elimination of the admissible equalities, polishing)
RANK_RTOL = 1e-10
#: clarabel settings of the reference solves: tight, the reference is the ground truth
CLARABEL_SETTINGS: dict[str, Any] = {
    "verbose": False,
    "tol_gap_abs": 1e-10,
    "tol_gap_rel": 1e-10,
    "tol_feas": 1e-10,
    "tol_ktratio": 1e-8,
    "max_iter": 200,
}
#: changes for one retry when a reference solve fails: clarabel occasionally
#: stalls on the nearly non-strictly-feasible sets that optimal sets are
CLARABEL_RETRY: dict[str, Any] = {
    "equilibrate_enable": False,
    "iterative_refinement_reltol": 1e-14,
    "iterative_refinement_abstol": 1e-14,
    "iterative_refinement_max_iter": 20,
}
_SOLVERS = ("clarabel",)
_ACCEPTED = ("Solved", "AlmostSolved")


@dataclass(frozen=True)
class Certificate:
    r"""Result of :func:`certify`: per level, how far ``ydot`` is from the optimum.

    The optimum is the lexicographic one of the stack.

    Attributes:
        ok: every soft gap is in ``[-tol, tol]``, every hard violation is at
            most ``tol`` and no reference solve failed.
        tol: the tolerance on gaps and hard violations.
        gaps: per level, ``violations - references``, shape (N,); NaN where
            the reference solve failed; for a hard level, its violation.
        violations: per level, :math:`v_k(\dot y)`, shape (N,).
        references: per level, the least violation :math:`r_k` reachable
            without increasing a higher level's violation, recomputed from
            the reference point, shape (N,); 0 for hard levels and levels
            without rows; NaN where the reference solve failed.
        hard_violation: largest violation of a hard level (0 without one).
        failed_levels: indices of the levels whose reference solve failed.
        names: the levels' names.
        hard: per level, whether it is hard, shape (N,).
        reference_points: per level, the point :math:`y_{ref}` whose violation
            is the reference (a point that does better than ``ydot`` where a
            gap is positive), or None (hard, no rows, failed).
        statuses: per level, how its reference was obtained: ``"hard"``,
            ``"no rows"``, ``"zero violation"`` or ``"unique point"`` (no
            solve needed), clarabel's status (``"Solved"``,
            ``"AlmostSolved"``, with ``", polished"`` when the polish was
            kept), or why it failed.
        solve_time: wall time of the whole certificate [s].
        traded: per level, shape (N,): the gap is below
            ``-tol * max(1, reference)``, i.e.
            ``ydot`` beats the level's lexicographic optimum by more than the
            tolerance allows, having spent a higher level's tolerance on it
            (see the module docstring); a failure.
    """

    ok: bool
    tol: float
    gaps: NDArray[np.float64]
    violations: NDArray[np.float64]
    references: NDArray[np.float64]
    hard_violation: float
    failed_levels: list[int]
    names: list[str] = field(default_factory=list)
    hard: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))
    reference_points: list[NDArray[np.float64] | None] = field(default_factory=list)
    statuses: list[str] = field(default_factory=list)
    solve_time: float = 0.0
    traded: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))

    @property
    def worst_gap(self) -> float:
        """Largest gap over the levels whose reference is known (NaN if none)."""
        known = self.gaps[np.isfinite(self.gaps)]
        return float(known.max()) if known.size else float("nan")

    @property
    def traded_levels(self) -> list[int]:
        """Indices of the levels whose gap is below ``-tol`` (see :attr:`traded`)."""
        return [int(k) for k in np.flatnonzero(self.traded)]

    def level_ok(self, k: int) -> bool:
        """Level ``k`` passes: its reference is known and its gap is in ``[-tol, tol]``."""
        traded = bool(self.traded[k]) if k < len(self.traded) else False
        return k not in self.failed_levels and bool(self.gaps[k] <= self.tol) and not traded

    def summary(self) -> str:
        """One readable line per level: index, name, violation, reference, gap, OK/FAIL."""
        head = (
            f"lexicographic certificate: {'OK' if self.ok else 'FAIL'} "
            f"(worst gap {self.worst_gap:.3e}, hard violation {self.hard_violation:.3e}, "
            f"tol {self.tol:.1e})"
        )
        if self.failed_levels:
            head += f"; reference failed at levels {self.failed_levels}"
        if self.traded_levels:
            head += (
                f"; traded tolerance at levels {self.traded_levels} (below the optimum by more "
                "than tol: a higher level's tolerance was spent there)"
            )
        lines = [head]
        width = max([len(name) for name in self.names] + [4])
        for k, name in enumerate(self.names):
            kind = "hard" if self.hard[k] else "soft"
            reference = "-" if self.hard[k] else f"{self.references[k]:.3e}"
            line = (
                f"  [{k}] {name or '-':<{width}} {kind} violation={self.violations[k]:.3e} "
                f"reference={reference:<9} gap={self.gaps[k]:+.3e} "
                f"{'OK' if self.level_ok(k) else 'FAIL'}"
            )
            if k in self.failed_levels:
                line += f" (reference failed: {self.statuses[k]})"
            elif k < len(self.traded) and self.traded[k]:
                line += " (TRADED: below the optimum)"
            lines.append(line)
        return "\n".join(lines)


# --- the problem's rows ---------------------------------------------------------


class _Rows:
    """The rows of one level that impose something, scaled if they are huge.

    A level whose entries (``J`` or finite bounds) exceed :data:`SCALE_ABOVE`
    in magnitude is divided by its largest one, ``scale``: every reference
    problem only compares a level's violation with itself (minimum, budget,
    fixed rows), so dividing all its rows by one number changes nothing but
    the units, and keeps clarabel's absolute tolerances meaningful.
    :meth:`violation` is in the level's own units, :meth:`scaled_violation`
    in the scaled ones (those of the budgets).
    """

    __slots__ = (
        "J",
        "lower",
        "upper",
        "has_lower",
        "has_upper",
        "equality",
        "count",
        "scale",
        "norms",
    )

    def __init__(self, level: Level) -> None:
        keep = (level.activation != 0.0) & (np.isfinite(level.lower) | np.isfinite(level.upper))
        J = np.ascontiguousarray(level.J[keep])
        lower, upper = level.lower[keep], level.upper[keep]
        self.has_lower = np.isfinite(lower)
        self.has_upper = np.isfinite(upper)
        largest = max(
            float(np.abs(J).max(initial=0.0)),
            float(np.abs(lower[self.has_lower]).max(initial=0.0)),
            float(np.abs(upper[self.has_upper]).max(initial=0.0)),
        )
        self.scale = largest if largest > SCALE_ABOVE else 1.0
        if self.scale != 1.0:
            J, lower, upper = J / self.scale, lower / self.scale, upper / self.scale
        self.J, self.lower, self.upper = J, lower, upper
        self.norms = np.sqrt(np.einsum("ij,ij->i", J, J))  # scaled rows: no overflow
        self.equality = self.lower == self.upper
        self.count = int(keep.sum())

    def row_violation(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        r"""Scaled violation of each row.

        Returns:
            Per row, :math:`\max(J y - u, 0) + \max(l - J y, 0)` (infinite bounds give 0),
            scaled.
        """
        Jy = self.J @ y
        return np.maximum(Jy - self.upper, 0.0) + np.maximum(self.lower - Jy, 0.0)

    def scaled_violation(self, y: NDArray[np.float64]) -> float:
        """:math:`v(y) / scale`, the 2-norm of :meth:`row_violation`."""
        return stable_norm(self.row_violation(y)) if self.count else 0.0

    def violation(self, y: NDArray[np.float64]) -> float:
        """:math:`v(y)`, in the level's units (overflow-safe)."""
        return self.scale * self.scaled_violation(y)


class _SoftBlock:
    """``G_y y + G_t t <= h``: the rows of one soft level with their violation ``t``.

    Rows: ``J y - t <= u`` (finite u), ``-J y - t <= -l`` (finite l),
    ``-t <= 0`` (rows that are not equalities, where it is not implied).
    """

    __slots__ = ("G_y", "G_t", "h", "count")

    def __init__(self, rows: _Rows) -> None:
        eye = np.eye(rows.count)
        up, lo, ineq = rows.has_upper, rows.has_lower, ~rows.equality
        zeros = np.zeros((int(ineq.sum()), rows.J.shape[1]))
        self.G_y = np.vstack([rows.J[up], -rows.J[lo], zeros])
        self.G_t = -np.vstack([eye[up], eye[lo], eye[ineq]])
        self.h = np.concatenate([rows.upper[up], -rows.lower[lo], np.zeros(int(ineq.sum()))])
        self.count = rows.count


class _Budget:
    """A failed soft level, held by the norm budget ``||t|| <= bound``."""

    __slots__ = ("index", "rows", "block", "budget", "bound")

    def __init__(self, index: int, rows: _Rows, block: _SoftBlock, budget: float) -> None:
        self.index = index
        self.rows = rows
        self.block = block
        self.budget = budget / rows.scale  # in the rows' scaled units, as the block
        self.bound = self.budget + BUDGET_SLACK * (1.0 + self.budget)


class _Infeasible(Exception):
    """Internal: the admissible equalities are inconsistent."""


class _Admissible:
    """The set every remaining reference problem is restricted to.

    - equalities (hard equality rows, then the rows a passed level fixes),
      eliminated: ``y = y_p + Z z``, ``Z`` an orthonormal basis of their null
      space; all of them are kept in ``E y = e`` for the re-check;
    - inequalities ``F y <= f`` (the other hard rows first, then the free rows
      of the passed levels);
    - the norm budgets of the failed soft levels.
    """

    def __init__(self, hard_rows: list[_Rows], n: int) -> None:
        self.y_p = np.zeros(n)
        self.Z = np.eye(n)
        self.E, self.e = np.zeros((0, n)), np.zeros(0)
        self.F, self.f = np.zeros((0, n)), np.zeros(0)
        #: per row of ``F``, the further widening of the retry (see :meth:`bounds`)
        self.wide = np.zeros(0)
        self.budgets: list[_Budget] = []
        for rows in hard_rows:
            eq = rows.equality
            up, lo = rows.has_upper & ~eq, rows.has_lower & ~eq
            self._add_inequalities(
                np.vstack([rows.J[up], -rows.J[lo]]),
                np.concatenate([rows.upper[up], -rows.lower[lo]]),
            )
            self._add_equalities(rows.J[eq], rows.lower[eq], "hard")
        self.n_hard = self.F.shape[0]

    def _add_inequalities(
        self, G: NDArray[np.float64], g: NDArray[np.float64], wide: Any = None
    ) -> None:
        self.F = np.vstack([self.F, G])
        self.f = np.concatenate([self.f, g])
        self.wide = np.concatenate([self.wide, np.zeros(g.shape) if wide is None else wide])

    def bounds(self, widened: bool) -> NDArray[np.float64]:
        """``f``, or with the frozen rows widened to :data:`BUDGET_SLACK` (the retry).

        The references spend all of a row's widening, so it is round-off size
        (:data:`FREEZE_SLACK`); when clarabel cannot solve a level on a set
        that thin (no interior: "insufficient progress"), the level is solved
        again with the rows widened to :data:`BUDGET_SLACK`.
        """
        return self.f + self.wide if widened else self.f

    def _add_equalities(self, R: NDArray[np.float64], c: NDArray[np.float64], what: str) -> None:
        if R.shape[0] == 0:
            return
        self.E = np.vstack([self.E, R])
        self.e = np.concatenate([self.e, c])
        if self.Z.shape[1]:
            U, sv, Vt = np.linalg.svd(R @ self.Z, full_matrices=True)
            rank = int((sv > RANK_RTOL * max(1.0, float(np.abs(R).max()))).sum())
            z_p = Vt[:rank].T @ ((U[:, :rank].T @ (c - R @ self.y_p)) / sv[:rank])
            self.y_p = self.y_p + self.Z @ z_p
            self.Z = self.Z @ Vt[rank:].T
        residual = np.abs(R @ self.y_p - c)
        if (residual > RECHECK_TOL * (1.0 + np.abs(c))).any():
            raise _Infeasible(
                f"the {what} equality rows are inconsistent (residual {residual.max():.2e})"
            )

    def freeze(self, rows: _Rows, y_ref: NDArray[np.float64]) -> None:
        """Restrict to the optimal set of a passed level, given its reference point.

        No row may violate more than at ``y_ref``: a row violated at ``y_ref``
        has the same ``J y`` at every optimal point (the optimal violation
        vector is unique) and becomes an equality ``J y = J y_ref``, so does
        an equality row (``J y = l`` if it holds at ``y_ref``); the other rows
        keep their bounds, widened by the slack.

        The slack of row ``i`` is relative to the row, as its round-off is:
        ``FREEZE_SLACK * (||J_i|| (1 + ||y_ref||) + |J_i y_ref|)``. An absolute
        slack would let a row of norm 1e-12 move ``y`` by 1e3 along it. A row
        counts as violated above ``10 BUDGET_SLACK`` times the same size: the
        reference point's own accuracy, not the slack's.
        """
        Jy = rows.J @ y_ref
        size = rows.norms * (1.0 + stable_norm(y_ref)) + np.abs(Jy)
        slack = FREEZE_SLACK * size
        violated = rows.row_violation(y_ref) > 10.0 * BUDGET_SLACK * size
        fixed = rows.equality | violated
        value = np.where(violated, Jy, np.clip(Jy, rows.lower, rows.upper))
        up, lo = ~fixed & rows.has_upper, ~fixed & rows.has_lower
        extra = (BUDGET_SLACK - FREEZE_SLACK) * size
        self._add_inequalities(
            np.vstack([rows.J[up], -rows.J[lo]]),
            np.concatenate(
                [
                    np.maximum(rows.upper[up], Jy[up]) + slack[up],
                    -(np.minimum(rows.lower[lo], Jy[lo]) - slack[lo]),
                ]
            ),
            np.concatenate([extra[up], extra[lo]]),
        )
        self._add_equalities(rows.J[fixed], value[fixed], "frozen")

    def include(self, y: NDArray[np.float64]) -> None:
        """Widen the norm budgets to hold ``y``, an accepted reference point.

        ``y`` met them within the re-check tolerance; the next problems fix
        rows at ``J y``, so ``y`` must stay admissible.
        """
        for budget in self.budgets:
            v = budget.rows.scaled_violation(y)
            budget.bound = max(budget.bound, v + BUDGET_SLACK * (1.0 + v))

    def problem(self, y: NDArray[np.float64], tol: float) -> str:
        """Why ``y`` is not admissible within ``tol`` (relative); '' if it is."""
        if not np.isfinite(y).all():
            return "the reference point is not finite"
        if self.E.shape[0]:
            excess = np.abs(self.E @ y - self.e) - tol * (1.0 + np.abs(self.e))
            if excess.max() > 0.0:
                return f"the point misses an equality row by {excess.max():.2e}"
        if self.F.shape[0]:
            excess = self.F @ y - self.f - tol * (1.0 + np.abs(self.f))
            worst = int(np.argmax(excess))
            if excess[worst] > 0.0:
                what = "a hard row" if worst < self.n_hard else "a higher level's row"
                return f"the point violates {what} by {excess[worst]:.2e}"
        for budget in self.budgets:
            over = budget.rows.scaled_violation(y) - budget.bound
            if over > tol * (1.0 + budget.budget):
                return f"the point exceeds level {budget.index}'s budget by {over:.2e}"
        return ""


# --- entry point ------------------------------------------------------------------


def _import_clarabel() -> Any:
    try:
        import clarabel
    except ImportError as error:
        raise BackendNotFound(
            "tpqp.certify needs clarabel, which is not installed: pip install 'tpqp[clarabel]'"
        ) from error
    return clarabel


def _validate(
    levels: Sequence[Level], ydot: ArrayLike, tol: float, solver: str
) -> tuple[Sequence[Level], NDArray[np.float64]]:
    levels, n = as_hierarchy(levels)
    if solver not in _SOLVERS:
        raise ProblemError(f"unknown certify solver {solver!r}; supported: {', '.join(_SOLVERS)}")
    if isinstance(tol, bool) or not isinstance(tol, (int, float, np.integer, np.floating)):
        raise ProblemError(f"tol must be a number > 0, got {tol!r}")
    if not (np.isfinite(tol) and tol > 0):
        raise ProblemError(f"tol must be a finite number > 0, got {tol!r}")
    y = real_array(ydot, "ydot", "certify")
    if y.shape != (n,):
        raise ProblemError(
            f"ydot must have shape ({n},) to match the levels' {n} columns; got shape {y.shape}"
        )
    bad = ~np.isfinite(y)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ProblemError(f"entry {i} of ydot is {float(y[i])!r}, expected a finite number")
    return levels, y


def certify(
    levels: Sequence[Level], ydot: ArrayLike, tol: float = 1e-6, *, solver: str = "clarabel"
) -> Certificate:
    """Check that ``ydot`` is a lexicographic optimum of ``levels``.

    Args:
        levels: the hierarchy, highest priority first.
        ydot: the control vector to certify, shape (n,).
        tol: tolerance on every gap and on the hard violations, > 0.
        solver: the reference solver; only ``"clarabel"`` (its native API).

    Returns:
        The :class:`Certificate`: per level the violation, the reference,
        the gap, and whether the reference solve failed.

    Raises:
        ProblemError: invalid levels, ``ydot`` of the wrong shape or not
            finite, ``tol <= 0``, unknown solver.
        BackendNotFound: clarabel is not installed.
    """
    start = time.perf_counter()
    levels, y = _validate(levels, ydot, tol, solver)
    clarabel = _import_clarabel()
    n = y.shape[0]

    rows = [_Rows(level) for level in levels]
    hard = np.array([level.hard for level in levels], dtype=bool)
    vio = np.array([r.violation(y) for r in rows])
    hard_violation = float(vio[hard].max(initial=0.0))
    settings = []
    for changes in ({}, CLARABEL_RETRY):
        attempt = clarabel.DefaultSettings()
        for key, value in {**CLARABEL_SETTINGS, **changes}.items():
            setattr(attempt, key, value)
        settings.append(attempt)

    references = np.zeros(len(levels))
    points: list[NDArray[np.float64] | None] = [None] * len(levels)
    statuses = ["hard" if h else "" for h in hard]
    failed: list[int] = []
    admissible: _Admissible | None = None
    infeasible = ""
    try:
        admissible = _Admissible([r for r, h in zip(rows, hard, strict=True) if h and r.count], n)
    except _Infeasible as error:
        infeasible = str(error)
    for k, level_rows in enumerate(rows):
        if hard[k]:
            continue
        if level_rows.count == 0:
            statuses[k] = "no rows"
            continue
        y_ref: NDArray[np.float64] | None = None
        if admissible is None:
            statuses[k] = infeasible
        elif vio[k] == 0.0 and not admissible.problem(y, RECHECK_TOL):
            statuses[k], y_ref = "zero violation", y  # admissible, attains the minimum 0
        else:
            statuses[k], y_ref = _solve_level(clarabel, settings, admissible, level_rows)
            if y_ref is None and admissible.wide.any():  # the frozen rows widened
                first = statuses[k]
                statuses[k], y_ref = _solve_level(
                    clarabel, settings, admissible, level_rows, widened=True
                )
                statuses[k] = f"{first}; widened rows: {statuses[k]}"
        if admissible is None or y_ref is None:
            failed.append(k)
            references[k] = np.nan
            if admissible is not None:
                admissible.budgets.append(
                    _Budget(k, level_rows, _SoftBlock(level_rows), float(vio[k]))
                )
            continue
        references[k] = level_rows.violation(y_ref)
        point = y_ref.copy()
        point.flags.writeable = False
        points[k] = point
        admissible.include(y_ref)
        if vio[k] - references[k] > tol:
            admissible.budgets.append(
                _Budget(k, level_rows, _SoftBlock(level_rows), float(vio[k]))
            )
            continue
        try:
            admissible.freeze(level_rows, y_ref)
        except _Infeasible as error:
            admissible, infeasible = None, f"{error} (after level {k})"

    gaps = vio - references
    gaps[hard] = vio[hard]
    # NaN (failed reference) compares False; relative to a large reference,
    # whose conic solve is accurate to its own size only
    traded = ~hard & (gaps < -tol * np.maximum(1.0, np.abs(references)))
    ok = (
        bool(np.all(gaps[~hard] <= tol))
        and not traded.any()
        and hard_violation <= tol
        and not failed
    )
    for array in (gaps, vio, references, hard, traded):
        array.flags.writeable = False
    return Certificate(
        ok=ok,
        tol=float(tol),
        gaps=gaps,
        violations=vio,
        references=references,
        hard_violation=hard_violation,
        failed_levels=failed,
        names=[level.name for level in levels],
        hard=hard,
        reference_points=points,
        statuses=statuses,
        solve_time=time.perf_counter() - start,
        traded=traded,
    )


# --- one reference problem ----------------------------------------------------------


def _solve_level(
    clarabel: Any, settings: list[Any], admissible: _Admissible, rows: _Rows, widened: bool = False
) -> tuple[str, NDArray[np.float64] | None]:
    """The reference SOCP of one level: (status text, reference point or None).

    Solved with each of ``settings`` in turn until one answer is accepted.

    In the coordinates ``y = y_p + Z z`` of the admissible equalities, the
    variables are ``x = [z, s, t_b..., t_k]`` (``t_b`` for each budgeted
    level), in clarabel's form ``A x + w = b``, ``w`` in NonnegativeCone x
    SOC(bound_b, t_b)... x SOC(s, t_k).
    """
    y_p, Z = admissible.y_p, admissible.Z
    d = Z.shape[1]
    if d == 0:  # the equalities leave a single point
        problem = admissible.problem(y_p, RECHECK_TOL)
        if problem:
            return f"the admissible equalities leave one point, and {problem}", None
        return "unique point", y_p

    # inequalities on y alone, in z; rows that z cannot move are checked, then dropped
    f = admissible.bounds(widened)
    G = admissible.F @ Z
    g = f - admissible.F @ y_p
    scale = 1.0 + np.abs(admissible.F).max(axis=1, initial=0.0)
    moving = np.abs(G).max(axis=1, initial=0.0) > RANK_RTOL * scale
    if (g[~moving] < -RECHECK_TOL * (1.0 + np.abs(f[~moving]))).any():
        return "the admissible equalities violate an inequality row", None
    G, g = G[moving], g[moving]

    blocks = [budget.block for budget in admissible.budgets] + [_SoftBlock(rows)]
    offsets = np.cumsum([d + 1] + [blk.count for blk in blocks])
    n_nonneg = G.shape[0] + sum(blk.h.shape[0] for blk in blocks)
    soc_sizes = [blk.count + 1 for blk in blocks]
    A = np.zeros((n_nonneg + sum(soc_sizes), int(offsets[-1])))
    b = np.zeros(A.shape[0])
    row = G.shape[0]
    A[:row, :d] = G
    b[:row] = g
    for j, blk in enumerate(blocks):
        p = blk.h.shape[0]
        A[row : row + p, :d] = blk.G_y @ Z
        A[row : row + p, offsets[j] : offsets[j + 1]] = blk.G_t
        b[row : row + p] = blk.h - blk.G_y @ y_p
        row += p
    for j, blk in enumerate(blocks):  # w = b - A x = (bound or s, t) in the cone
        if j < len(admissible.budgets):
            b[row] = admissible.budgets[j].bound
        else:
            A[row, d] = -1.0
        A[row + 1 : row + 1 + blk.count, offsets[j] : offsets[j + 1]] = -np.eye(blk.count)
        row += blk.count + 1

    q = np.zeros(A.shape[1])
    q[d] = 1.0
    cones = [clarabel.NonnegativeConeT(n_nonneg)] if n_nonneg else []
    cones.extend(clarabel.SecondOrderConeT(size) for size in soc_sizes)
    P = sp.csc_matrix((A.shape[1], A.shape[1]))
    A_csc = sp.csc_matrix(A)
    reasons = []
    for attempt, attempt_settings in enumerate(settings):
        suffix = " (retry)" if attempt else ""
        try:
            solution = clarabel.DefaultSolver(P, q, A_csc, b, cones, attempt_settings).solve()
        except Exception as error:  # only tpqp errors leave tpqp: a failed level instead
            reasons.append(f"clarabel error: {error}{suffix}")
            continue
        status = str(solution.status)
        if status not in _ACCEPTED:
            reasons.append(status + suffix)
            continue
        z = np.array(solution.x[:d], dtype=float)
        y_ref = y_p + Z @ z
        problem = admissible.problem(y_ref, RECHECK_TOL)
        if problem:
            reasons.append(f"{status}, but {problem}{suffix}")
            continue
        polished = _polish(admissible, rows, G, g, z, y_ref)
        if polished is not None:
            return f"{status}, polished{suffix}", polished
        return status + suffix, y_ref
    return "; ".join(reasons), None


def _polish(
    admissible: _Admissible,
    rows: _Rows,
    G: NDArray[np.float64],
    g: NDArray[np.float64],
    z: NDArray[np.float64],
    y_ref: NDArray[np.float64],
) -> NDArray[np.float64] | None:
    """Solve the level exactly on the face ``y_ref`` identifies (None if that fails).

    Face: level rows at or beyond a bound (least-squares targets: that
    bound), inequality rows ``G z <= g`` without slack (equalities). A row
    the least-squares step violates joins the equalities (three rounds at
    most). The result is kept if it is admissible (``BUDGET_SLACK``) and its
    violation is no worse than ``y_ref``'s.
    """
    best = rows.scaled_violation(y_ref)
    if best == 0.0:
        return None
    y_p, Z = admissible.y_p, admissible.Z
    a = rows.J @ y_ref
    margin = RECHECK_TOL * (1.0 + np.abs(a))
    at_upper = rows.has_upper & (a >= rows.upper - margin)
    at_lower = rows.has_lower & (a <= rows.lower + margin) & ~at_upper
    target_rows = at_upper | at_lower
    T = (rows.J @ Z)[target_rows]
    target = (np.where(at_upper, rows.upper, rows.lower) - rows.J @ y_p)[target_rows]
    active = (g - G @ z) <= RECHECK_TOL * (1.0 + np.abs(g))
    for _ in range(3):
        z_new, N = _project(G[active], g[active], z)
        if N.shape[1] and T.shape[0]:
            z_new = z_new + N @ np.linalg.lstsq(T @ N, target - T @ z_new, rcond=None)[0]
        violated = (G @ z_new - g) > BUDGET_SLACK * (1.0 + np.abs(g))
        if (violated & ~active).any():
            active |= violated
            continue
        y_new = y_p + Z @ z_new
        if admissible.problem(y_new, BUDGET_SLACK):
            return None
        return (
            y_new if rows.scaled_violation(y_new) <= best + BUDGET_SLACK * (1.0 + best) else None
        )
    return None


def _project(
    G: NDArray[np.float64], g: NDArray[np.float64], z: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The point of ``G x = g`` nearest ``z`` (least squares), and a basis of null(G)."""
    if G.shape[0] == 0:
        return z, np.eye(z.shape[0])
    U, sv, Vt = np.linalg.svd(G, full_matrices=True)
    rank = int((sv > RANK_RTOL * max(1.0, float(np.abs(G).max()))).sum())
    z_new = z + Vt[:rank].T @ ((U[:, :rank].T @ (g - G @ z)) / sv[:rank])
    return z_new, Vt[rank:].T
