"""quadprog through ``quadprog.solve_qp``, its errors kept."""

from __future__ import annotations

import importlib
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..profiles import Profile
from ..solution import Status
from .base import Adapter, QPResult
from .table import SolverFacts

__all__ = ["QuadprogAdapter"]


class QuadprogAdapter(Adapter):
    """``quadprog.solve_qp(G, a, C^T, b, meq)``: min 1/2 x^T G x - a^T x s.t. C^T x >= b.

    Two-sided rows become one or two one-sided rows (``-C x >= -hi``,
    ``C x >= lo``, infinite sides dropped). With no row left, quadprog is
    called without constraints (``C=None``): an empty ``(n, 0)`` constraint
    matrix makes quadprog 0.1 raise ``IndexError``.

    quadprog declares some feasible QPs infeasible: when rows that are tight
    at the optimum are linearly dependent (copies, parallel rows, a level's
    held rows), round-off makes one of them look violated and its
    infeasibility test fires. Such a QP is solved once more with every side
    moved out by :attr:`RETRY_MARGIN` ``(1 + |bound|)``; the answer says so in
    its native status, and the cascade's polish or tolerance judges it
    against the original bounds, as any other answer.
    """

    #: relative widening of the bounds for the retry of a "no solution" answer
    RETRY_MARGIN = 1e-10

    def __init__(self, facts: SolverFacts, profile: Profile) -> None:
        super().__init__(facts, profile)
        self._solve = importlib.import_module("quadprog").solve_qp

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
        """Solve the QP with ``quadprog.solve_qp`` (arguments as in :meth:`Adapter.solve`).

        Returns:
            The result; quadprog's error message as the native status on a failure.
        """
        upper, lower = np.isfinite(hi), np.isfinite(lo)
        if upper.any() or lower.any():
            A = np.vstack([-C[upper], C[lower]]).T.copy()
            b = np.concatenate([-hi[upper], lo[lower]])
        else:
            A = b = None
        start = time.perf_counter()
        try:
            x = self._solve(H, -f, A, b, 0)[0]
        except ValueError as error:  # quadprog reports failures as ValueError
            if b is None or "inconsistent" not in str(error):
                return self.failure(str(error), time.perf_counter() - start)
            try:
                x = self._solve(H, -f, A, b - self.RETRY_MARGIN * (1.0 + np.abs(b)), 0)[0]
            except ValueError:
                return self.failure(str(error), time.perf_counter() - start)
            status = f"solved (bounds widened by {self.RETRY_MARGIN:g} after: {error})"
            return QPResult(np.array(x), Status.SOLVED, status, time.perf_counter() - start)
        return QPResult(np.array(x), Status.SOLVED, "solved", time.perf_counter() - start)


#: the adapter class of this module (looked up by :class:`~tpqp.qp.QPSolver`)
ADAPTER = QuadprogAdapter
