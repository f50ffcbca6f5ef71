"""daqp through its own ``daqp.solve``: the two-sided rows passed as they are."""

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

__all__ = ["DAQPAdapter"]


class DAQPAdapter(Adapter):
    """``daqp.solve(H, f, C, hi, lo)``: no conversion, the fast path for control loops."""

    def __init__(self, facts: SolverFacts, profile: Profile) -> None:
        super().__init__(facts, profile)
        self._solve = importlib.import_module("daqp").solve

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
        """Solve the QP with one ``daqp.solve`` call (arguments as in :meth:`Adapter.solve`).

        Returns:
            The result; DAQP's exit flag as the native status when it is not 1.
        """
        H, f, C = np.ascontiguousarray(H), np.ascontiguousarray(f), np.ascontiguousarray(C)
        hi, lo = np.ascontiguousarray(hi), np.ascontiguousarray(lo)
        start = time.perf_counter()
        x, _, exitflag, _ = self._solve(H, f, C, hi, lo, **self.limited(time_limit))
        seconds = time.perf_counter() - start
        if exitflag == 1:
            return QPResult(x, Status.SOLVED, "optimal", seconds)  # a fresh array per call
        return self.failure(int(exitflag), seconds)


#: the adapter class of this module (looked up by :class:`~tpqp.qp.QPSolver`)
ADAPTER = DAQPAdapter
