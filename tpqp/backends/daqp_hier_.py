"""``daqp-hier``: DAQP's native hierarchical mode, the whole hierarchy in one call.

DAQP (Arnström, Bemporad, Axehill) solves a hierarchy of soft constraint
levels lexicographically in one active-set pass::

    daqp.solve(H, f, A, bupper, blower, sense, break_points)

with ``H = I``, ``f = 0`` here (the lexicographic minimum-norm problem: each
level minimizes its squared violation while the higher levels keep theirs,
then ``||ydot||^2`` is minimized) and ``break_points[i]`` the cumulative end
row of level ``i``. DAQP's level 0 is hard; tpqp's hard levels go there (all
of them: hard levels are constraints whatever their position) and the soft
levels follow in order. With no hard level, level 0 is empty.

**Row-normalized or raw violations.** By default DAQP measures each soft
row's slack on the *row-normalized* constraint (``a_i^T x / ||a_i||``), so
on a level whose rows have different norms it minimizes
``sum_i (v_i / ||a_i||)^2`` instead of the raw ``sum_i v_i^2`` of the
``hqp`` cascade. daqp 0.11 (the PyPI build) exposes per-row soft weights
(``Model.soft_weights(rho_l, rho_u)``: reciprocal quadratic weights of the
slack of each row *in the row's own units*); equal weights on every row make
each level minimize the raw squared violation. ``raw_violations=True`` does
that (through ``daqp.Model``). In both modes the rows are scaled first (see
*Scaling*): DAQP's own row norms overflowed on entries near 1e160 (every row
became zero and ``ydot = 0`` came back solved). Where DAQP then exits with an error, the
``fallback`` backend (default ``hqp``, the cascade) re-solves the stack.

**Rows dropped.** Rows with activation 0 or two infinite bounds impose
nothing. Rows of a soft level whose norm is below ``rtol`` times the level's largest row norm
are zero rows: their value ``a_i^T ydot`` cannot change, so a non-zero
target is a constant violation, not an infeasibility; they are dropped (as
the cascade does), DAQP's normalization would divide by their norm. Norms
are computed scaled (no overflow on entries near 1e160).

**Parallel rows.** DAQP's hierarchy (both modes, daqp 0.11) returns wrong
answers with a success flag when a row is parallel to an *equality* row of
a higher DAQP level (a task repeating a higher task's row with another
target): on random stacks of unit rows with such repeats, 28 of 60 fail the
lexicographic certificate, against 0 of 60 without; rows parallel to a
higher *inequality* row (a joint-limit row under a velocity box) were
answered right in 60 of 60. Such pairs are detected before the call
(``|a_i^T a_j| >= (1 - 1e-9) ||a_i|| ||a_j||``, one Gram matrix of the
normalized rows) and listed in ``extras["parallel_rows"]``; the stack then
goes to the fallback (``extras["fallback"]`` says so; in the row-normalized
mode the fallback gets the row-normalized stack, so the objective is the
same), or, with none, the answer is reported ``INACCURATE`` (it may be
right, but DAQP cannot be trusted on it). A last soft level that is the
minimum-velocity level (``J = I``, ``ydot = 0``) is not passed to DAQP:
its ``H = I`` minimizes ``||ydot||^2`` last already (and those identity
rows would be parallel to any axis-aligned row; DAQP answered 100 of 100
such stacks right).

**Scaling.** Each soft level is divided by its largest row norm (a uniform
scale does not change its minimizers), each hard row by its own norm (the
same feasible set); exactly zero hard rows are dropped, and reported
infeasible when their bounds exclude 0.

**Checks.** A hard row violated by more than the profile's certificate
tolerance (in the row's own units: violation over row norm) is reported
``INFEASIBLE``, and a
non-finite answer ``NON_FINITE``, whatever DAQP's exit flag said.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..exceptions import ProblemError
from ..level import Level
from ..qp import SOLVERS
from ..solution import Solution, Status
from .registry import Backend, BackendSpec, get_spec, register_backend

#: reciprocal soft weight of every row in ``raw_violations`` mode (rows scaled
#: per level to a largest norm of 1); small, so that the ``||ydot||^2`` term
#: DAQP keeps while solving a level biases its violation by about this much
RAW_RHO = 1e-8


def row_norms(J: np.ndarray) -> np.ndarray:
    """Euclidean norm of every row of ``J`` (shape (m, n)), without overflow.

    Where the plain sum of squares could have over- or underflowed (an entry
    beyond about 1e150 or below 1e-150, or a zero row), each row is divided
    by its largest magnitude before squaring: ``||a|| = s ||a / s||`` with
    ``s = max |a_j|``.
    """
    squares = np.einsum("ij,ij->i", J, J)
    if squares.size and 1e-290 < squares.min() and squares.max() < 1e290:
        return np.sqrt(squares)
    scale = np.abs(J).max(axis=1) if J.shape[1] else np.zeros(J.shape[0])
    safe = np.where(scale > 0.0, scale, 1.0)
    return scale * np.sqrt(np.einsum("ij,ij->i", J / safe[:, None], J / safe[:, None]))


@dataclass
class _Stack:
    """The rows passed to DAQP and what the checks need (stacked order)."""

    A: np.ndarray  # scaled rows, shape (m, n)
    lo: np.ndarray  # scaled lower bounds, shape (m,)
    hi: np.ndarray  # scaled upper bounds, shape (m,)
    breaks: list[int]  # cumulative end row of each DAQP level
    order: list[int]  # tpqp level of each DAQP level's rows, hard ones first
    dropped: list[tuple[int, int]]  # (tpqp level, row) of the zero rows dropped
    unit: np.ndarray  # the rows of A normalized, shape (m, n)
    level: np.ndarray  # DAQP level of each row of A, shape (m,)
    hard_unit: np.ndarray  # active hard rows, normalized
    hard_lo: np.ndarray
    hard_hi: np.ndarray
    hard_level: np.ndarray  # tpqp level of each hard row


def _is_minimum_velocity(level: Level) -> bool:
    """``J = I``, ``ydot = 0`` as equality rows, fully active: ``||ydot||^2`` minimized."""
    J = level.J
    return (
        J.shape[0] == J.shape[1]
        and bool((level.activation == 1.0).all())
        and bool((level.lower == 0.0).all() and (level.upper == 0.0).all())
        and np.array_equal(J, np.eye(J.shape[0]))
    )


def _row_normalized(level: Level) -> Level:
    """The level with every row divided by its norm (zero rows kept as they are)."""
    norms = row_norms(level.J)
    d = np.where(norms > 0.0, norms, 1.0)
    return Level(
        level.J / d[:, None],
        level.xdot / d,
        activation=level.activation,
        lower=level.lower / d,
        upper=level.upper / d,
        hard=level.hard,
        name=level.name,
    )


class DAQPHierarchical(Backend):
    """DAQP's one-shot hierarchical QP.

    Options:
        profile: tolerance profile (see :mod:`tpqp.profiles`).
        raw_violations: give DAQP per-row soft weights so that every level
            minimizes its raw squared violation (the cascade's objective)
            instead of the row-normalized one.
        fallback: backend that re-solves a stack on which DAQP exits with an
            error or cannot be trusted (parallel rows, below); None reports
            the failure. ``"auto"``: ``hqp`` when installed. In the
            row-normalized mode the fallback solves the row-normalized stack
            (every row divided by its norm), whose raw objective is DAQP's.
        rtol: a row whose norm is at most ``rtol`` times its level's largest
            row norm is a zero row, dropped.
    """

    defaults = {"profile": "default", "raw_violations": False, "fallback": "auto", "rtol": 1e-12}

    def check_options(self) -> None:
        """Validate the options, set up DAQP's settings and build the fallback backend.

        Raises:
            ProblemError: a bad option value, or a ``fallback`` that is not another
                backend's name (nor None).
            BackendNotFound: the ``fallback`` backend is unknown or not installed.
        """
        self.profile = self.profile_option()
        self.raw = self.flag("raw_violations")
        self.rtol = self.number("rtol")
        settings = SOLVERS["daqp"].settings(self.profile)
        settings.pop("eps_prox", None)  # H = I is positive definite
        self.settings = settings
        self._daqp = importlib.import_module("daqp")
        fallback = self.options["fallback"]
        if fallback == "auto":
            fallback = "hqp" if get_spec("hqp").available else None
        if fallback is not None:
            if not isinstance(fallback, str) or fallback == self.name or fallback == "daqp-hier":
                raise ProblemError(
                    f"backend {self.name!r}: option fallback={fallback!r} must name another "
                    "backend, or be None"
                )
            self._fallback: Backend | None = get_spec(fallback).create(profile=self.profile.name)
        else:
            self._fallback = None
        self.fallback_name = fallback

    def _stack(self, levels: Sequence[Level]) -> _Stack:
        """DAQP's rows: every hard level first, then each soft level, zero rows dropped.

        Vectorized over the whole stack (one norm per row, one scale per soft
        level, each hard row by its own norm): this is the backend's per-call
        cost around DAQP.
        """
        hard = [k for k, lv in enumerate(levels) if lv.hard]
        soft = [k for k, lv in enumerate(levels) if not lv.hard]
        if soft and _is_minimum_velocity(levels[soft[-1]]):
            soft.pop()  # DAQP's H = I minimizes ||ydot||^2 last already
        order = hard + soft
        members = [levels[k] for k in order]
        sizes = [lv.J.shape[0] for lv in members]
        J = np.vstack([lv.J for lv in members])
        lower = np.concatenate([lv.lower for lv in members])
        upper = np.concatenate([lv.upper for lv in members])
        active = np.concatenate([lv.activation for lv in members]) > 0.0
        rows = active & (np.isfinite(lower) | np.isfinite(upper))
        is_hard = np.repeat(np.array([lv.hard for lv in members]), sizes)
        # DAQP level of each row: 0 for every hard level, then one per soft level
        daqp_level = np.repeat(np.array([0] * len(hard) + list(range(1, len(soft) + 1))), sizes)
        norms = row_norms(J)
        starts = np.cumsum([0, *sizes[:-1]])
        top = np.repeat(np.maximum.reduceat(np.where(rows, norms, 0.0), starts), sizes)
        zero = rows & np.where(is_hard, norms == 0.0, norms <= self.rtol * top)
        scale = np.where(is_hard, norms, top)
        scale[scale == 0.0] = 1.0
        keep = rows & ~zero
        d = scale[keep]
        Jk = J[keep]
        A = Jk / d[:, None]
        lo = lower[keep] / d
        hi = upper[keep] / d
        kept_level = daqp_level[keep]
        breaks = np.cumsum(np.bincount(kept_level, minlength=1 + len(soft))).tolist()
        source = np.repeat(np.array(order, dtype=int), sizes)
        dropped: list[tuple[int, int]] = []
        if zero.any():
            local = np.arange(J.shape[0]) - np.repeat(starts, sizes)
            dropped = [(int(k), int(i)) for k, i in zip(source[zero], local[zero], strict=True)]
        unit = Jk / norms[keep][:, None]
        hard_rows = active & is_hard
        hs = norms[hard_rows]
        hs[hs == 0.0] = 1.0
        return _Stack(
            A,
            lo,
            hi,
            breaks,
            order,
            dropped,
            unit,
            kept_level,
            J[hard_rows] / hs[:, None],
            lower[hard_rows] / hs,
            upper[hard_rows] / hs,
            source[hard_rows],
        )

    @staticmethod
    def _parallel_rows(stack: _Stack) -> list[tuple[int, int]]:
        """Parallel row pairs whose higher row is an equality row.

        Returns:
            Pairs ``(i, j)`` in stacked order, ``i`` in a higher DAQP level than ``j``, of
            parallel rows where row ``i`` is an equality row.
        """
        level = stack.level
        eq = stack.lo == stack.hi
        if stack.A.shape[0] < 2 or not eq[level < level.max()].any():
            return []  # no equality row above the last level: nothing to check
        higher_eq = eq[:, None] & (level[:, None] < level[None, :])
        U = stack.unit
        pairs = np.argwhere(higher_eq & (np.abs(U @ U.T) >= 1.0 - 1e-9))
        return [(int(i), int(j)) for i, j in pairs]

    def _daqp_solve(self, A, lo, hi, breaks, n):
        sense = np.zeros(A.shape[0], dtype=np.intc)
        bp = np.array(breaks, dtype=np.intc)
        if not self.raw:
            return self._daqp.solve(np.eye(n), np.zeros(n), A, hi, lo, sense, bp, **self.settings)
        model = self._daqp.Model()
        model.settings = self.settings
        model.setup(np.eye(n), np.zeros(n), A, hi, lo, sense, bp)
        rho = np.full(A.shape[0], RAW_RHO)
        model.soft_weights(rho_l=rho, rho_u=rho)
        return model.solve()

    def solve(self, levels: Sequence[Level], n: int) -> Solution:
        """Solve the hierarchy with one call to DAQP's hierarchical solver.

        Returns:
            The solution. DAQP's failure, a non-finite answer, a violated hard
            level, or rows parallel to a higher equality row (where DAQP's
            hierarchy is unreliable: ``INACCURATE``) give a status other than
            ``SOLVED`` with the native status; with a fallback backend, those
            stacks are solved by it instead.
        """
        stack = self._stack(levels)
        A, lo, hi, breaks, order = stack.A, stack.lo, stack.hi, stack.breaks, stack.order
        parallel = self._parallel_rows(stack)
        if parallel and self._fallback is not None:
            reason = {"parallel_rows": parallel, "raw_violations": self.raw, "order": order}
            return self._fall_back(levels, n, "parallel rows in different levels", 0.0, reason, 0)
        start = time.perf_counter()
        x, _, exitflag, info = self._daqp_solve(A, lo, hi, breaks, n)
        qp_time = time.perf_counter() - start
        extras: dict[str, Any] = {
            "exitflag": int(exitflag),
            "iterations": int(info["iterations"]),
            "break_points": breaks,
            "order": order,
            "dropped_rows": stack.dropped,
            "raw_violations": self.raw,
            "parallel_rows": parallel,
        }
        native, status = SOLVERS["daqp"].status(int(exitflag))
        ydot = np.array(x, dtype=float)
        if status is Status.SOLVED:
            if not np.isfinite(ydot).all():
                status, native = Status.NON_FINITE, f"{native}, but the answer is not finite"
            else:
                worst = self._hard_violation(stack, ydot)
                if worst is not None:
                    status = Status.INFEASIBLE
                    native = f"{native}, but hard level {worst[0]} is violated by {worst[1]:.3g}"
                elif parallel:
                    status = Status.INACCURATE
                    native = (
                        f"{native}, but rows {parallel[0]} (stacked order) are parallel to a "
                        "higher equality row, where DAQP's hierarchy is unreliable"
                    )
        if status is not Status.SOLVED and self._fallback is not None:
            return self._fall_back(levels, n, native, qp_time, extras)
        if status is Status.SOLVED:
            return Solution(
                ydot=ydot,
                backend=self.name,
                options=dict(self.options),
                ranks=[None] * len(levels),
                qp_time=qp_time,
                qp_calls=1,
                extras=extras,
            )
        return Solution(
            ydot=np.zeros(n),
            backend=self.name,
            status=status,
            options=dict(self.options),
            ranks=[None] * len(levels),
            solver="daqp",
            native_status=native,
            qp_time=qp_time,
            qp_calls=1,
            extras=extras,
        )

    def _hard_violation(self, stack: _Stack, ydot: np.ndarray) -> tuple[int, float] | None:
        """The first hard level violated beyond the certificate tolerance, and by how much.

        Each hard row is measured in its own units (violation divided by the
        row's norm, the distance of ``ydot`` to the row's feasible slab); a zero
        row is violated when its bounds exclude 0.
        """
        if not stack.hard_level.size:
            return None
        Jy = stack.hard_unit @ ydot
        violation = np.maximum(Jy - stack.hard_hi, 0.0) + np.maximum(stack.hard_lo - Jy, 0.0)
        bad = violation > self.profile.certify_tol
        if not bad.any():
            return None
        first = int(stack.hard_level[bad].min())
        return first, float(violation[stack.hard_level == first].max())

    def _fall_back(self, levels, n, native, qp_time, extras, calls=1) -> Solution:
        """Re-solve with the fallback backend; the answer records why and both QP costs."""
        assert self._fallback is not None
        stack = levels if self.raw else [_row_normalized(level) for level in levels]
        solution = self._fallback.solve(stack, n)
        solution.backend = self.name
        solution.options = dict(self.options)
        solution.qp_time += qp_time
        solution.qp_calls += calls
        solution.extras = {
            **extras,
            "fallback": self.fallback_name,
            "daqp_status": native,
            "fallback_extras": solution.extras,
        }
        return solution


register_backend(
    BackendSpec(
        "daqp-hier",
        DAQPHierarchical,
        "DAQP's native one-shot hierarchical QP (break_points)",
        requires=("daqp",),
        extra="daqp",
    )
)

__all__ = ["DAQPHierarchical", "row_norms"]
