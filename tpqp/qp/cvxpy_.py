"""The QP modelled in cvxpy and solved by Clarabel through it."""

from __future__ import annotations

import importlib
import time
import warnings
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..profiles import Profile
from ..solution import Status
from .base import Adapter, QPResult
from .table import SolverFacts

__all__ = ["CvxpyAdapter"]


class CvxpyAdapter(Adapter):
    """``cp.Problem(cp.Minimize(1/2 x^T H x + f^T x), [C x <= hi, C x >= lo])``.

    ``time`` is the whole ``Problem.solve`` call: cvxpy's canonicalization is
    part of this path's cost, and cvxpy does not separate it reliably.

    Clarabel's time limit does not cover cvxpy's modelling (building the
    problem and canonicalizing it), which took 0.2 s per level QP on a loaded
    machine and made cascades overrun the solve's time limit. The modelling
    time of the last call is the estimate for the next (:attr:`overhead`):
    Clarabel gets the time left minus that estimate, and a call with less
    time left than the estimate is not started (``TIME_LIMIT``).
    """

    path = "cvxpy"

    def __init__(self, facts: SolverFacts, profile: Profile) -> None:
        super().__init__(facts, profile)
        self._cp = importlib.import_module("cvxpy")

    def solve(
        self,
        H: NDArray[np.float64],
        f: NDArray[np.float64],
        C: NDArray[np.float64],
        lo: NDArray[np.float64],
        hi: NDArray[np.float64],
        slot: Any,
        time_limit: float,
    ) -> QPResult:
        """Solve the QP through CVXPY with Clarabel (arguments as in :meth:`Adapter.solve`).

        Returns:
            The result; CVXPY's status as the native status when not optimal.
        """
        cp = self._cp
        begin = time.perf_counter()
        late = self.out_of_time(time_limit)
        if late is not None:
            return late
        x = cp.Variable(H.shape[0])
        constraints = []
        upper, lower = np.isfinite(hi), np.isfinite(lo)
        if upper.any():
            constraints.append(C[upper] @ x <= hi[upper])
        if lower.any():
            constraints.append(C[lower] @ x >= lo[lower])
        objective = cp.Minimize(0.5 * cp.quad_form(x, cp.psd_wrap(H)) + f @ x)
        problem = cp.Problem(objective, constraints)
        start = time.perf_counter()
        try:
            with warnings.catch_warnings():  # "may be inaccurate": the status says so
                warnings.simplefilter("ignore")
                problem.solve(solver=cp.CLARABEL, **self.limited(time_limit))
        except cp.error.SolverError as error:
            return QPResult(
                None, Status.FAILED, f"solver error: {error}", time.perf_counter() - start
            )
        seconds = time.perf_counter() - start
        inside = getattr(problem.solver_stats, "solve_time", None) or 0.0
        self.overhead = max(time.perf_counter() - begin - float(inside), 0.0)
        if problem.status == cp.OPTIMAL and x.value is not None:
            return QPResult(np.array(x.value, dtype=float), Status.SOLVED, "optimal", seconds)
        return self.failure(str(problem.status), seconds, x.value)


#: the adapter class of this module (looked up by :class:`~tpqp.qp.QPSolver`)
ADAPTER = CvxpyAdapter
