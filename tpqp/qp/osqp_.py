"""OSQP through its own ``osqp.OSQP`` object, the native status read from its info.

The problem is the one qpsolvers builds for OSQP (two-sided rows split into
``G x <= h``, scipy CSC matrices, the same settings), so the answers are
qpsolvers' to the bit; what this path removes is the per-call cost around
the solver. ``osqp.OSQP()`` without an ``algebra`` looks for its CUDA and MKL
builds on every construction, and the imports that fail are not cached by
Python: on the benchmark stacks those lookups took longer than OSQP's own
setup and solve of a level QP, and were counted as solver time.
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
from .quiet import quiet_stdout
from .table import SolverFacts

__all__ = ["OsqpAdapter"]

#: OSQP's status value of a solved problem
_SOLVED = 1


class OsqpAdapter(Adapter):
    """A new ``osqp.OSQP(algebra="builtin")`` per call: set up, solved, status read."""

    def __init__(self, facts: SolverFacts, profile: Profile) -> None:
        super().__init__(facts, profile)
        self._osqp = importlib.import_module("osqp").OSQP
        self._csc = importlib.import_module("scipy.sparse").csc_matrix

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
        """Solve the QP with OSQP (arguments as in :meth:`Adapter.solve`).

        Returns:
            The result; OSQP's status as the native status when not solved (its
            last iterate kept when it stopped unconverged).
        """
        late = self.out_of_time(time_limit)
        if late is not None:
            return late
        begin = time.perf_counter()
        upper, lower = np.isfinite(hi), np.isfinite(lo)
        G = np.vstack([C[upper], -C[lower]])
        h = np.concatenate([hi[upper], -lo[lower]])
        solver = self._osqp(algebra="builtin")
        with quiet_stdout():
            start = time.perf_counter()
            if h.size:
                solver.setup(self._csc(H), f, self._csc(G), np.full(h.shape, -np.inf), h,
                             **self.limited(time_limit))  # fmt: skip
            else:
                solver.setup(self._csc(H), f, None, None, None, **self.limited(time_limit))
            result = solver.solve(raise_error=False)
            seconds = time.perf_counter() - start
        self.overhead = max(time.perf_counter() - begin - seconds, 0.0)
        code = int(result.info.status_val)
        if code == _SOLVED:
            return QPResult(np.array(result.x, dtype=float), Status.SOLVED, "solved", seconds)
        return self.failure(code, seconds, result.x)


#: the adapter class of this module (looked up by :class:`~tpqp.qp.QPSolver`)
ADAPTER = OsqpAdapter
