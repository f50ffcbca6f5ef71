"""Any solver qpsolvers knows, through ``qpsolvers.solve_problem``.

Two-sided rows are split into ``G x <= h``; the solvers the table marks
``sparse`` get scipy sparse matrices (no conversion warning). The native
status is read from qpsolvers' ``Solution.extras`` as the table says; for
the solvers qpsolvers does not report it (daqp, quadprog, HiGHS in qpsolvers
4.13), the failure says so and names the native path that does.
"""

from __future__ import annotations

import contextlib
import importlib
import time
import warnings
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import BackendNotFound
from ..profiles import Profile
from ..solution import Status
from .base import Adapter, QPResult
from .quiet import quiet_stdout
from .table import SolverFacts

__all__ = ["QpsolversAdapter"]


class QpsolversAdapter(Adapter):
    """``qpsolvers.solve_problem(Problem(P, q, G, h), solver=name, **settings)``."""

    path = "qpsolvers"

    def __init__(self, facts: SolverFacts, profile: Profile) -> None:
        super().__init__(facts, profile)
        self._qpsolvers = importlib.import_module("qpsolvers")
        if facts.name not in self._qpsolvers.available_solvers:
            raise BackendNotFound(
                f"QP solver {facts.name!r} is not installed; installed: "
                f"{', '.join(self._qpsolvers.available_solvers)}"
            )
        self._csc = importlib.import_module("scipy.sparse").csc_matrix if facts.sparse else None
        self._quiet = quiet_stdout if facts.quiet == "python-stdout" else contextlib.nullcontext
        self._read_status = facts.qpsolvers_status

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
        """Solve the QP with ``qpsolvers.solve_problem`` (arguments as in :meth:`Adapter.solve`).

        Returns:
            The result; when no solution is found, the solver's own status where
            qpsolvers reports it.
        """
        late = self.out_of_time(time_limit)
        if late is not None:
            return late
        begin = time.perf_counter()
        upper, lower = np.isfinite(hi), np.isfinite(lo)
        G: Any = np.vstack([C[upper], -C[lower]])
        h = np.concatenate([hi[upper], -lo[lower]])
        P: Any = H
        if self._csc is not None:
            P, G = self._csc(H), self._csc(G)
        problem = self._qpsolvers.Problem(P, f, G if h.size else None, h if h.size else None)
        with warnings.catch_warnings(), self._quiet():
            warnings.simplefilter("ignore")
            start = time.perf_counter()
            solution = self._qpsolvers.solve_problem(
                problem, solver=self.facts.name, **self.limited(time_limit)
            )
            seconds = time.perf_counter() - start
        inside = getattr(solution, "solve_time", None) or seconds  # qpsolvers >= 4.4 times it
        self.overhead = max(time.perf_counter() - begin - float(inside), 0.0)
        if solution.found:
            return QPResult(np.asarray(solution.x, dtype=float), Status.SOLVED, "solved", seconds)
        if self._read_status is None:
            return QPResult(
                None,
                Status.FAILED,
                f"not solved; qpsolvers does not report {self.facts.name}'s native status "
                "(native=True reads it)",
                seconds,
            )
        return self.failure(self._read_status(solution.extras or {}), seconds, solution.x)


#: the adapter class of this module (looked up by :class:`~tpqp.qp.QPSolver`)
ADAPTER = QpsolversAdapter
