"""proxqp through proxsuite's dense ``QP`` objects, one per slot, warm-started.

proxsuite 0.8 has no time-limit setting. Its work is bounded here two ways:
``max_iter_in`` (inner iterations per outer one; proxsuite's default, 1500,
times 10000 outer iterations is minutes on one level QP) is bounded by
:data:`MAX_ITER_IN`, and the outer iterations run in chunks of :data:`CHUNK`: after each
chunk that ends on the iteration limit, the clock is checked against the
call's time limit (the time left of the solve, see
:meth:`tpqp.qp.QPSolver.solve`) and the solve continues, warm-started from
where the chunk stopped, until ``max_iter`` outer iterations in all. The
first chunk is :data:`FIRST` iterations, to measure the pace; each later one
is shortened to the iterations that fit in :data:`SHARE` of the time left at
the pace measured so far, so a solve overruns its limit by less than one
outer iteration.
"""

from __future__ import annotations

import importlib
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..profiles import Profile
from ..solution import Status
from .base import BIG, Adapter, QPResult
from .table import SolverFacts

__all__ = ["ProxQPAdapter", "CHUNK", "FIRST", "SHARE", "MAX_ITER_IN"]

#: outer iterations between two clock checks: each restart from the last
#: iterate slows proxqp down (every 5 iterations: 17 of 300 cross-validation
#: stacks failed instead of 4), every 20 costs nothing measurable (5 of 300)
CHUNK = 20

#: outer iterations of the first chunk, before the pace is known (one outer
#: iteration of an ill-scaled weighted QP took 0.05 s: a first chunk of 20
#: was the whole time limit)
FIRST = 4

#: share of the time left a chunk may plan to use (an outer iteration's cost
#: varies with its inner iterations and the machine's load: 0.8 overran a 1 s
#: limit by up to 16 % on a loaded machine)
SHARE = 0.5

#: inner iterations per outer iteration (proxsuite's default, 1500, made one
#: outer iteration of an ill-scaled weighted QP take 0.7 s; 100: the same
#: failures and certificates on the cross-validation stacks)
MAX_ITER_IN = 100


class ProxQPAdapter(Adapter):
    """proxsuite dense QP objects kept per slot, updated when the sizes match."""

    def __init__(self, facts: SolverFacts, profile: Profile) -> None:
        super().__init__(facts, profile)
        self._proxqp = importlib.import_module("proxsuite").proxqp
        self._solved = self._proxqp.QPSolverOutput.PROXQP_SOLVED
        self._max_iter_reached = self._proxqp.QPSolverOutput.PROXQP_MAX_ITER_REACHED
        self._warm = self._proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self._slots: dict[Any, Any] = {}
        self.max_iter = int(self.settings["max_iter"])

    def _new(self, n: int, m: int) -> Any:
        qp = self._proxqp.dense.QP(n, 0, m)
        settings = qp.settings
        settings.eps_abs = self.settings["eps_abs"]
        settings.eps_rel = self.settings["eps_rel"]
        settings.max_iter = min(CHUNK, self.max_iter)
        settings.max_iter_in = MAX_ITER_IN
        settings.verbose = False
        # proxsuite's default (1e-4) declares some feasible level QPs (feasible
        # by the cascade's margin only) primal infeasible; qpsolvers' wrapper
        # cannot set it, one reason this path is not only faster
        settings.eps_primal_inf = 1e-8
        # a new object starts from proxsuite's default (equality-constrained)
        # initial guess: WARM_START_WITH_PREVIOUS_RESULT on a fresh object starts
        # from zeros and was seen to stop "solved" 3e-3 away from the optimum of
        # a 5-variable projection; later updates and chunks warm-start
        return qp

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
        """Solve the QP with ProxQP (arguments as in :meth:`Adapter.solve`).

        The dense QP object of ``slot`` is updated when the sizes match, and the
        iterations run in chunks until the time limit.

        Returns:
            The result; ``TIME_LIMIT`` when the time ran out before convergence.
        """
        n, m = H.shape[0], C.shape[0]
        lo_b, hi_b = np.maximum(lo, -BIG), np.minimum(hi, BIG)
        args = (C, lo_b, hi_b) if m else (None, None, None)
        qp = self._slots.get(slot)
        start = time.perf_counter()
        if qp is not None and qp.model.dim == n and qp.model.n_in == m:
            qp.update(H, f, None, None, *args)
        else:
            qp = self._new(n, m)
            qp.init(H, f, None, None, *args)
            if slot is not None:
                self._slots[slot] = qp
        done = 0
        qp.settings.max_iter = min(FIRST, self.max_iter)
        while True:
            qp.solve()
            qp.settings.initial_guess = self._warm
            status = qp.results.info.status
            done += max(int(qp.results.info.iter_ext), 1)
            if status != self._max_iter_reached or done >= self.max_iter:
                break
            elapsed = time.perf_counter() - start
            affordable = int(SHARE * (time_limit - elapsed) / (elapsed / done))
            if affordable < 1:
                break
            qp.settings.max_iter = min(CHUNK, affordable, self.max_iter - done)
        seconds = time.perf_counter() - start
        if status == self._solved:
            return QPResult(np.array(qp.results.x), Status.SOLVED, "solved", seconds)
        if slot is not None:  # do not warm-start the next step from a failure
            self._slots.pop(slot, None)
        result = self.failure(str(status).rsplit(".", 1)[-1], seconds, qp.results.x)
        if status == self._max_iter_reached and done < self.max_iter:
            result.native = f"time limit ({time_limit:.3g} s) reached after {done} iterations"
            result.status, result.x = Status.TIME_LIMIT, None
        return result


#: the adapter class of this module (looked up by :class:`~tpqp.qp.QPSolver`)
ADAPTER = ProxQPAdapter
