"""HiGHS through highspy's ``Highs.passModel``, its model status read.

qpsolvers 4.13 keeps only ``found`` from a HiGHS solve, not the model status
(a time limit, "unbounded" and an error all look alike there); this path
reads ``Highs.getModelStatus()`` and maps every value it can take.

Two-sided rows are split into one-sided ones (``C x <= hi``, ``-C x <= -lo``)
as qpsolvers does: HiGHS 1.16's QP solver takes two-sided rows, but failed
("solve error", or proximal retries that did not converge) on 16 of 300 of
tpqp's cross-validation stacks with them, against 10 of 300 split.
"""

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

__all__ = ["HighsAdapter"]


class HighsAdapter(Adapter):
    """One ``highspy.Highs`` object, its options set once, a new model per call.

    HiGHS's ``time_limit`` is measured on the object's run clock, which keeps
    counting across calls (a reused object otherwise hits a 1 s limit after
    1 s of solves in all); it is reset relative to that clock before each run.
    """

    def __init__(self, facts: SolverFacts, profile: Profile) -> None:
        super().__init__(facts, profile)
        highspy = importlib.import_module("highspy")
        self._sparse = importlib.import_module("scipy.sparse")
        self._highs = highspy.Highs()
        for option, value in self.settings.items():
            self._highs.setOptionValue(option, value)
        self._highs.setOptionValue("log_to_console", False)
        self._optimal = highspy.HighsModelStatus.kOptimal
        self._error = highspy.HighsStatus.kError
        self._colwise = highspy.MatrixFormat.kColwise
        self._triangular = highspy.HessianFormat.kTriangular
        self._minimize = highspy.ObjSense.kMinimize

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
        """Solve the QP with HiGHS, a new model per call (arguments as in :meth:`Adapter.solve`).

        Returns:
            The result; HiGHS's model status as the native status when not optimal,
            ``FAILED`` when HiGHS rejects the model.
        """
        upper, lower = np.isfinite(hi), np.isfinite(lo)
        G = np.vstack([C[upper], -C[lower]])
        h = np.concatenate([hi[upper], -lo[lower]])
        n, m = H.shape[0], G.shape[0]
        Q = self._sparse.csc_matrix(np.tril(H))  # HiGHS reads the lower triangle
        A = self._sparse.csc_matrix(G) if m else self._sparse.csc_matrix((0, n))
        free = np.full(n, np.inf)
        highs = self._highs
        start = time.perf_counter()
        passed = highs.passModel(
            n,
            m,
            int(A.nnz),
            int(Q.nnz),
            self._colwise,
            self._triangular,
            self._minimize,
            0.0,
            np.asarray(f, dtype=float),
            -free,
            free,
            np.full(m, -np.inf),
            h,
            A.indptr.astype(np.int32),
            A.indices.astype(np.int32),
            A.data.astype(float),
            Q.indptr.astype(np.int32),
            Q.indices.astype(np.int32),
            Q.data.astype(float),
            np.zeros(n, dtype=np.int32),  # every column continuous
        )
        if passed == self._error:  # a warning (tiny entries dropped) is not a rejection
            return QPResult(None, Status.FAILED, f"HiGHS rejected the model ({passed})")
        # HiGHS measures its time limit on the object's clock, which keeps
        # running between calls: the limit is set relative to it each time
        highs.setOptionValue("time_limit", highs.getRunTime() + time_limit)
        highs.run()
        status = highs.getModelStatus()
        seconds = time.perf_counter() - start
        if status == self._optimal:
            x = np.array(highs.getSolution().col_value, dtype=float)
            return QPResult(x, Status.SOLVED, "optimal", seconds)
        return self.failure(str(getattr(status, "name", status)).rsplit(".", 1)[-1], seconds)


#: the adapter class of this module (looked up by :class:`~tpqp.qp.QPSolver`)
ADAPTER = HighsAdapter
