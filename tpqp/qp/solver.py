"""``QPSolver``: one solver at one accuracy, through the adapter the table names."""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..profiles import Profile, get_profile
from ..solution import Status
from .base import UNCONVERGED, Adapter, QPResult
from .table import SOLVERS, SolverFacts

__all__ = ["QPSolver", "qp_solvers"]


def qp_solvers() -> list[str]:
    """QP solvers qpsolvers finds installed (importing them on first call)."""
    import qpsolvers

    return list(qpsolvers.available_solvers)


def _facts(solver: str) -> SolverFacts:
    """The table's row, or a generic qpsolvers row for a solver the table does not list."""
    facts = SOLVERS.get(solver)
    if facts is not None:
        return facts
    return SolverFacts(
        solver,
        solver,
        solver,
        exact=False,
        quiet="settings",
        settings=lambda p: {},
        time_limit="unknown (not in tpqp's table: qpsolvers' defaults)",
    )


class QPSolver:
    r"""Solve small dense QPs with one solver at one accuracy profile.

    Every QP has the form

    .. math::

        \min_x \tfrac12 x^T H x + f^T x \quad \text{s.t.} \quad lo \le C x \le hi

    with dense ``H`` (positive definite), two-sided rows and ``±inf`` allowed
    in the bounds. The answer's status is mapped from the solver's native
    status by the table (:data:`tpqp.qp.SOLVERS`); a solver error never
    escapes (it becomes ``FAILED`` with its message) and a non-finite answer
    is ``NON_FINITE``, never ``SOLVED``.

    Args:
        solver: qpsolvers name (``"osqp"``, ``"daqp"``, ...) or ``"cvxpy"``.
        profile: tolerance profile name or :class:`~tpqp.profiles.Profile`.
        native: use tpqp's direct path through the solver's own API where
            the table names one (daqp, proxqp, quadprog, highs); False goes
            through qpsolvers.

    Raises:
        BackendNotFound: the solver is not installed.
        ProblemError: unknown profile.
    """

    def __init__(self, solver: str, profile: str | Profile = "default", native: bool = True):
        self.solver = solver
        self.profile = get_profile(profile)
        self.facts = _facts(solver)
        module = self.facts.native if native and self.facts.native else self.facts.generic
        self.native = module == self.facts.native
        adapter_class = importlib.import_module(f"{__package__}.{module}").ADAPTER
        self.adapter: Adapter = adapter_class(self.facts, self.profile)
        self.settings = self.adapter.settings
        self._solve = self.adapter.solve

    @property
    def path(self) -> str:
        """Which code path solves: ``native``, ``qpsolvers`` or ``cvxpy``."""
        return self.adapter.path

    def solve(
        self,
        H: NDArray[np.float64],
        f: NDArray[np.float64],
        C: NDArray[np.float64],
        lo: NDArray[np.float64],
        hi: NDArray[np.float64],
        slot: Any = None,
        time_limit: float | None = None,
    ) -> QPResult:
        """Solve the QP.

        Args:
            H: Hessian, shape (n, n).
            f: linear cost, shape (n,).
            C: constraint rows, shape (m, n).
            lo: lower bounds, shape (m,).
            hi: upper bounds, shape (m,).
            slot: names the problem for solvers that keep state (proxqp's
                warm-started objects, one per slot).
            time_limit: seconds this QP may take [s]; None: the profile's
                ``time_limit``. A caller solving several QPs under one
                deadline passes the time left; with none left (``<= 0``) the
                solver is not called and the status is ``TIME_LIMIT``.

        Returns:
            The :class:`QPResult`, with ``time`` the seconds inside the
            native call.
        """
        limit = self.profile.time_limit if time_limit is None else float(time_limit)
        if not limit > 0.0:
            return QPResult(None, Status.TIME_LIMIT, "time limit reached before this QP")
        try:
            result = self._solve(H, f, C, lo, hi, slot, limit)
        except Exception as error:  # solver errors are failures, never escape
            return QPResult(None, Status.FAILED, f"{type(error).__name__}: {error}")
        if result.status is Status.SOLVED and (
            result.x is None or not np.isfinite(result.x).all()
        ):
            result.status = Status.NON_FINITE
        elif result.status is not Status.SOLVED and result.x is not None:
            if result.status not in UNCONVERGED or not np.isfinite(result.x).all():
                result.x = None  # only an unconverged solver's finite iterate is kept
        return result
