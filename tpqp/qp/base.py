"""What every QP adapter shares: the result type, the adapter interface, status texts."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..solution import Status

if TYPE_CHECKING:
    from ..profiles import Profile
    from .table import SolverFacts

__all__ = ["BIG", "UNCONVERGED", "Adapter", "QPResult", "classify_native_status"]

#: Bound magnitude passed for an infinite bound to solvers that reject inf.
BIG = 1e20

#: statuses of a solver that stopped before converging: its last iterate is kept
UNCONVERGED = (Status.MAX_ITER, Status.INACCURATE)


@dataclass
class QPResult:
    """Outcome of one QP.

    Attributes:
        x: the solution, shape (n,), or None when the solver returned none.
            With status ``MAX_ITER`` or ``INACCURATE`` it may hold the
            solver's last iterate: an answer to check (the HQP cascade's exact
            polish may finish it), never a solution.
        status: mapped status; only ``SOLVED`` is a solution.
        native: the solver's own status, as text.
        time: wall time spent inside the native solver call [s] (0.0 when
            unknown); tpqp's conversions before and after are not counted.
    """

    x: NDArray[np.float64] | None
    status: Status
    native: str
    time: float = 0.0


def classify_native_status(text: str) -> Status:
    """Map a native status text the solver table does not list to a :class:`Status`.

    The table (:data:`tpqp.qp.SOLVERS`) maps every status each solver
    documents; this keyword rule is the fallback for texts it does not list
    (an exception's message, a status added by a newer solver version).
    """
    low = text.lower().replace("_", " ")
    if "inaccurate" in low or "almost" in low or "closest" in low:
        return Status.INACCURATE
    if "time" in low:
        return Status.TIME_LIMIT
    if "iter" in low:
        return Status.MAX_ITER
    if "infeasible" in low or "inconsistent" in low:
        return Status.INFEASIBLE
    return Status.FAILED


class Adapter:
    """One native path to one solver: builds its call, runs it, maps its status.

    Subclasses (one module per native path) implement :meth:`solve`; the
    constructor runs once per :class:`~tpqp.qp.QPSolver`, so imports and
    settings translation happen there, never per call.

    Args:
        facts: the solver's row of the table.
        profile: the accuracy profile.
    """

    #: which path this adapter is (``native``, ``qpsolvers``, ``cvxpy``)
    path = "native"

    def __init__(self, facts: SolverFacts, profile: Profile) -> None:
        self.facts = facts
        self.profile = profile
        self.settings: dict[str, Any] = facts.settings(profile)
        #: seconds the last call spent outside the solver's own time limit
        #: (building and converting the problem): the estimate for the next call
        self.overhead = 0.0

    def limited(self, time_limit: float) -> dict[str, Any]:
        """The settings with the solver's own time limit set for a call of ``time_limit`` [s].

        The solver gets ``time_limit`` minus :attr:`overhead`, the time the
        last call spent outside it. A solver without a time-limit setting
        (:attr:`SolverFacts.limit_setting` None) keeps its settings: its
        iteration bound is all there is.
        """
        key = self.facts.limit_setting
        if key is None:
            return self.settings
        return {**self.settings, key: max(time_limit - self.overhead, 1e-6)}

    def out_of_time(self, time_limit: float) -> QPResult | None:
        """A ``TIME_LIMIT`` result if ``time_limit`` [s] is below :attr:`overhead`, else None.

        A call that cannot even build its problem in the time left is not started.
        """
        if time_limit > self.overhead:
            return None
        text = f"time left ({time_limit:.3g} s) below the set-up time ({self.overhead:.3g} s)"
        return QPResult(None, Status.TIME_LIMIT, text)

    def solve(
        self,
        H: NDArray[np.float64],
        f: NDArray[np.float64],
        C: NDArray[np.float64],
        lo: NDArray[np.float64],
        hi: NDArray[np.float64],
        slot: Any,
        time_limit: float,
    ) -> QPResult:  # pragma: no cover - interface
        """Solve ``min 1/2 x^T H x + f^T x`` s.t. ``lo <= C x <= hi``.

        Args:
            H: Hessian, shape (n, n), positive definite.
            f: linear cost, shape (n,).
            C: constraint rows, shape (m, n) (m may be 0).
            lo: lower bounds, shape (m,), ``-inf`` allowed.
            hi: upper bounds, shape (m,), ``+inf`` allowed.
            slot: names the problem for adapters that keep state between calls.
            time_limit: seconds this call may take (> 0), given to the solver's
                own time limit where it has one.
        """
        raise NotImplementedError

    def failure(self, code: Any, seconds: float, iterate: Any = None) -> QPResult:
        """A result without solution for the native status ``code``.

        ``iterate`` (the solver's last point) is kept only when the status
        means the solver stopped before converging (``MAX_ITER``,
        ``INACCURATE``) and the point is finite.
        """
        text, status = self.facts.status(code)
        x = None
        if iterate is not None and status in UNCONVERGED:
            candidate = np.array(iterate, dtype=float).ravel()
            if candidate.size and np.isfinite(candidate).all():
                x = candidate
        return QPResult(x, status, text, seconds)
