r"""``weighted-<solver>``: soft priorities, one QP (the baseline, as pink and mink do).

.. math::

    \min_{\dot y, w} \sum_k \beta_k \left( \|J_{e,k} \dot y - l_{e,k}\|^2
    + \|w_{I,k}\|^2 \right) + \epsilon \|\dot y\|^2
    \;\text{s.t.}\; l_{I,k} \le J_{I,k} \dot y - w_{I,k} \le u_{I,k},
    \; \text{hard rows hold}

The weights are what a careful pink or mink user sets by hand, computed:

- ``beta_k = weight_ratio^-k / s_k``: geometric in the soft level's rank ``k``
  (0 for the highest; every soft level counts, active or not, so a weight
  never changes when a level switches on), divided by the level's magnitude
  ``s_k = min(1, max_i ||J_{k,i}||^2)`` (its largest squared row norm, at
  most 1; 1 for an all-zero level). A level of short rows (a manipulability
  gradient of norm 0.06) is raised so that a residual of one unit of
  ``ydot`` costs it its rank's weight; a level of long rows keeps its
  geometric weight: dividing it down as well put it level with the next one
  (a tool pose row of norm 2.4 lost a factor 5.6 of the decade to the arm's
  posture task below, which then held the tool 0.06 rad off its goal).
- ``epsilon = regularization * min_k weight_ratio^-k``: the damping sits
  ``regularization`` (default 1e-3) below the smallest level weight, so it
  never outweighs a task (the old absolute 1e-6 with weights 100^-k did on
  every stack of more than 3 soft levels and the robot stood still).
- The whole objective is divided by the largest weight of a level with
  active rows. The minimizer is the same, but the weights the solver sees
  start at 1 rather than at ``weight_ratio^-k``: a solver's absolute
  tolerances (OSQP's ``eps_abs``, DAQP's) are then on the scale of the
  objective. Unscaled, OSQP failed from step 17 on (383 of 400 steps) of
  ``uvms4-reach`` seed 3, where the largest active weight was 3e-5, and
  stopped 17 % above the optimum on that step's QP.

Every level trades against every other: this is what strict priorities are
compared with. Hard levels are constraints (two-sided rows, equality rows as
``l = u``), checked after the solve: a hard row the answer violates beyond
the profile's certificate tolerance (as a distance in ``ydot`` space,
``excess_i / ||J_i||``, relative to ``max(1, ||ydot||, |b_i| / ||J_i||)``)
turns the status into ``INFEASIBLE``
(gross violation) or ``INACCURATE``, never ``SOLVED``. So does an answer
whose objective is above the objective of the zero-velocity point when that
point satisfies the hard rows (a solver that returned a wrong, often huge,
``ydot``).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..level import Level
from ..qp import QPResult, QPSolver
from ..solution import Solution, Status
from .hqp_ import SOLVER_MODULES
from .registry import Backend, BackendSpec, register_backend

#: a hard violation above this (relative, see ``_hard_violation``) is called infeasible
GROSS_VIOLATION = 1e-3


@dataclass
class WeightedProblem:
    """The QP a :class:`WeightedQP` solves for one hierarchy.

    Attributes:
        H, f: the objective ``1/2 x^T H x + f^T x`` over ``x = (ydot, w)``.
        C, lower, upper: the rows ``lower <= C x <= upper`` (hard rows, then
            the soft inequality rows with their slacks).
        const: the objective's constant term (``1/2 sum beta_k ||b_k||^2`` of
            the equality rows), so that ``value + const`` is the weighted cost.
        hard_rows: per hard level ``(k, J, lower, upper)`` of its active rows.
        slack_rows: per soft level with inequality rows ``(J, lower, upper,
            slack weights)``.
        extras: the weights, the regularization and the objective's scale.
    """

    H: np.ndarray
    f: np.ndarray
    C: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    const: float
    hard_rows: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]
    slack_rows: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]
    extras: dict[str, Any]

    def value(self, x: np.ndarray) -> float:
        """The weighted cost at ``x`` (objective plus constant)."""
        return 0.5 * float(x @ self.H @ x) + float(self.f @ x) + self.const


class WeightedQP(Backend):
    """One weighted QP over all levels.

    Options:
        solver: the QP solver (a qpsolvers name or ``"cvxpy"``).
        profile: tolerance profile.
        weight_ratio: ratio between the weights of consecutive soft levels, > 1
            (default 10: a pink/mink user's usual decade per priority).
        regularization: damping ``epsilon`` of ``||ydot||^2`` relative to the
            smallest soft level weight, > 0 (default 1e-3).
        scale_levels: raise the weight of a level of short rows by its largest
            squared row norm (default True; False gives the bare geometric
            weights).
        weight_by_activation: weight each row's cost by its activation squared.
        native: use tpqp's direct solver APIs where they exist.
    """

    defaults = {
        "solver": "daqp",
        "profile": "default",
        "weight_ratio": 10.0,
        "regularization": 1e-3,
        "scale_levels": True,
        "weight_by_activation": False,
        "native": True,
    }

    def check_options(self) -> None:
        """Validate the options and set up the QP solver.

        Raises:
            ProblemError: a bad option value; the message names the option.
            BackendNotFound: the QP solver is not installed.
        """
        self.profile = self.profile_option()
        self.ratio = self.number("weight_ratio", minimum=1.0, strict=True)
        self.regularization = self.number("regularization", strict=True)
        self.scale_levels = self.flag("scale_levels")
        self.by_activation = self.flag("weight_by_activation")
        native = self.flag("native")
        self.qp = QPSolver(str(self.options["solver"]), self.profile, native)

    def weights(self, levels: Sequence[Level]) -> tuple[list[float | None], float]:
        """Per level its weight ``beta_k`` (None for a hard level), and ``epsilon``.

        Args:
            levels: the hierarchy, highest priority first.

        Returns:
            ``(weights, epsilon)`` as defined in the module docstring.
        """
        weights: list[float | None] = []
        base = []
        rank = 0
        for level in levels:
            if level.hard:
                weights.append(None)
                continue
            geometric = self.ratio ** (-rank)
            rank += 1
            scale = 1.0
            if self.scale_levels and level.m:
                largest = float(np.max(np.sum(level.J**2, axis=1)))
                if np.isfinite(largest) and largest > 0.0:
                    # raised for small rows only: a level is never weighted
                    # below its rank's weight (see the module docstring)
                    scale = min(1.0, largest)
            weights.append(geometric / scale)
            base.append(geometric)
        epsilon = self.regularization * (min(base) if base else 1.0)
        return weights, epsilon

    def problem(self, levels: Sequence[Level], n: int) -> WeightedProblem:
        """The weighted QP of ``levels`` over ``x = (ydot, w)`` (``w``: the slacks).

        Args:
            levels: the hierarchy, highest priority first.
            n: number of velocity variables.

        Returns:
            the :class:`WeightedProblem`: ``min 1/2 x^T H x + f^T x`` subject to
            ``lower <= C x <= upper``.
        """
        weights, epsilon = self.weights(levels)
        # the objective divided by the largest weight of a level with rows in
        # it: the same minimizer, but the weights the QP sees start at 1
        # instead of weight_ratio^-k, which solvers with absolute tolerances
        # (daqp, proxqp, osqp) otherwise round away
        present = [
            w for w, level in zip(weights, levels, strict=True)
            if w is not None and level.m and bool(np.any(level.activation > 0))
        ]  # fmt: skip
        top = max(present) if present else 1.0
        weights = [None if w is None else w / top for w in weights]
        epsilon /= top
        Hy = epsilon * np.eye(n)
        fy = np.zeros(n)
        slack_rows: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        hard_rows: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
        const = 0.0  # the objective's constant term, for the sanity check
        for k, level in enumerate(levels):
            rows = (level.activation > 0) & (np.isfinite(level.lower) | np.isfinite(level.upper))
            J, lo, hi = level.J[rows], level.lower[rows], level.upper[rows]
            beta = weights[k]
            if beta is None:
                hard_rows.append((k, J, lo, hi))
                continue
            a = level.activation[rows] if self.by_activation else None
            eq = lo == hi
            Je = J[eq] if a is None else a[eq, None] * J[eq]
            be = lo[eq] if a is None else a[eq] * lo[eq]
            Hy += beta * (Je.T @ Je)
            fy -= beta * (Je.T @ be)
            const += 0.5 * beta * float(be @ be)
            if (~eq).any():
                wi = np.ones(int((~eq).sum())) if a is None else a[~eq] ** 2
                slack_rows.append((J[~eq], lo[~eq], hi[~eq], beta * wi))
        mi = sum(r[0].shape[0] for r in slack_rows)
        nv = n + mi
        H = np.zeros((nv, nv))
        H[:n, :n] = Hy
        f = np.zeros(nv)
        f[:n] = fy
        C_blocks, lo_blocks, hi_blocks = [], [], []
        for _, J, lo, hi in hard_rows:
            C_blocks.append(np.hstack([J, np.zeros((J.shape[0], mi))]))
            lo_blocks.append(lo)
            hi_blocks.append(hi)
        start = n
        for J, lo, hi, w in slack_rows:
            m = J.shape[0]
            idx = np.arange(start, start + m)
            H[idx, idx] = w
            block = np.zeros((m, nv))
            block[:, :n] = J
            block[:, idx] = -np.eye(m)
            C_blocks.append(block)
            lo_blocks.append(lo)
            hi_blocks.append(hi)
            start += m
        C = np.vstack(C_blocks) if C_blocks else np.zeros((0, nv))
        lo = np.concatenate(lo_blocks) if lo_blocks else np.zeros(0)
        hi = np.concatenate(hi_blocks) if hi_blocks else np.zeros(0)
        return WeightedProblem(
            H, f, C, lo, hi, const, hard_rows, slack_rows,
            {"weights": weights, "regularization": epsilon, "objective_scale": top},
        )  # fmt: skip

    def solve(self, levels: Sequence[Level], n: int) -> Solution:
        """Solve the hierarchy as one weighted QP (in closed form without constraint rows).

        Returns:
            The solution; the QP solver's status and native status when it fails,
            and ``NON_FINITE``, ``INACCURATE`` or ``INFEASIBLE`` when its "solved"
            answer fails the check: the hard rows hold, and the objective is not
            above that of ``ydot = 0`` where that point is feasible.
        """
        deadline = time.perf_counter() + self.profile.time_limit  # the whole solve's
        qp = self.problem(levels, n)
        H, f, C, lo, hi = qp.H, qp.f, qp.C, qp.lower, qp.upper
        const, hard_rows, slack_rows = qp.const, qp.hard_rows, qp.slack_rows
        extras: dict = dict(qp.extras)
        if C.shape[0] == 0:
            # no constraint row: the minimizer solves H x = -f (H is positive
            # definite through epsilon); qpsolvers' unconstrained path calls
            # such well-posed problems "unbounded below" (clarabel, 2026-12)
            result = _unconstrained(H, f)
            extras["closed_form"] = True
        else:
            left = deadline - time.perf_counter()
            result = self.qp.solve(H, f, C, lo, hi, slot="weighted", time_limit=left)
        common: dict[str, Any] = {
            "backend": self.name,
            "options": dict(self.options),
            "qp_time": float(getattr(result, "time", 0.0) or 0.0),
            "qp_calls": 0 if extras.get("closed_form") else 1,
            "extras": extras,
        }
        if result.x is None or result.status is not Status.SOLVED:
            return Solution(
                ydot=np.zeros(n), status=result.status, solver=self.qp.solver,
                native_status=result.native, **common,
            )  # fmt: skip
        x = np.asarray(result.x, dtype=float)
        status, failed, note = self._check(x, n, H, f, const, hard_rows, slack_rows)
        if status is not Status.SOLVED:
            extras["check"] = note
            return Solution(
                ydot=x[:n], status=status, failed_level=failed, solver=self.qp.solver,
                native_status=f"{result.native}; {note}", **common,
            )  # fmt: skip
        return Solution(ydot=x[:n], **common)

    def _check(
        self, x: np.ndarray, n: int, H: np.ndarray, f: np.ndarray, const: float,
        hard_rows: list, slack_rows: list,
    ) -> tuple[Status, int | None, str]:  # fmt: skip
        """Check a solver's "solved" answer: hard rows hold, objective not above ``ydot = 0``'s."""
        if not np.isfinite(x).all():
            return Status.NON_FINITE, None, "non-finite answer"
        ydot = x[:n]
        tol = self.profile.certify_tol
        zero_feasible = True
        for k, J, lo, hi in hard_rows:
            if not J.shape[0]:
                continue
            Jy = J @ ydot
            excess = np.maximum(lo - Jy, 0.0) + np.maximum(Jy - hi, 0.0)
            # as a distance in ydot space (excess / |J_i|: a row of norm 1e-6 broken
            # by 1e-7 is 0.1 away from its feasible set), relative to the larger of
            # 1, |ydot| and the bound's distance |b_i| / |J_i|
            norm = np.linalg.norm(J, axis=1)
            norm = np.where(norm > 0.0, norm, 1.0)
            bound = np.where(np.isfinite(lo), np.abs(lo), 0.0)
            bound = np.maximum(bound, np.where(np.isfinite(hi), np.abs(hi), 0.0))
            size = np.maximum(np.linalg.norm(ydot), bound / norm)
            relative = (excess / norm) / np.maximum(1.0, size)
            i = int(np.argmax(relative))
            if relative[i] > tol:
                status = Status.INFEASIBLE if relative[i] > GROSS_VIOLATION else Status.INACCURATE
                return (
                    status,
                    k,
                    (
                        f"hard level {k} row {i} violated by {excess[i]:.3g} "
                        f"({excess[i] / norm[i]:.3g} in ydot units) after the solver "
                        "reported solved"
                    ),
                )
            zero_feasible &= bool(np.all(lo <= 0.0) and np.all(hi >= 0.0))
        if zero_feasible:
            # the point ydot = 0 with the smallest slacks is feasible: the optimum
            # cannot cost more than it
            x0 = np.zeros_like(x)
            start = n
            for _, lo, hi, _ in slack_rows:
                m = lo.shape[0]
                x0[start : start + m] = np.minimum(0.0, hi) + np.maximum(0.0, lo)
                start += m
            value = 0.5 * float(x @ H @ x) + float(f @ x) + const
            reference = 0.5 * float(x0 @ H @ x0) + float(f @ x0) + const
            if value > reference + tol * max(1.0, abs(reference)):
                return (
                    Status.INACCURATE,
                    None,
                    (
                        f"objective {value:.3g} above {reference:.3g}, the zero-velocity "
                        f"point's (||ydot|| = {np.linalg.norm(ydot):.3g})"
                    ),
                )
        return Status.SOLVED, None, ""


def _unconstrained(H: np.ndarray, f: np.ndarray) -> QPResult:
    """``argmin 1/2 x^T H x + f^T x`` for a symmetric positive definite ``H``, by Cholesky."""
    try:
        factor = np.linalg.cholesky(H)
    except np.linalg.LinAlgError as error:
        return QPResult(None, Status.FAILED, f"closed form: H not positive definite ({error})")
    x = -np.linalg.solve(factor.T, np.linalg.solve(factor, f))
    return QPResult(x, Status.SOLVED, "solved (closed form, no constraint rows)")


for _solver, (_module, _extra) in SOLVER_MODULES.items():
    register_backend(
        BackendSpec(
            f"weighted-{_solver}",
            WeightedQP,
            f"one QP with soft priorities (scaled geometric weights), {_solver}",
            requires=(_module,),
            extra=_extra,
            fixed=(("solver", _solver),),
        )
    )

__all__ = ["WeightedProblem", "WeightedQP"]
