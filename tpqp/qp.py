"""One small QP, solved by any solver: the layer under the QP backends.

Every QP the backends build has the form

.. math::

    \\min_x \\tfrac12 x^T H x + f^T x \\quad \\text{s.t.} \\quad lo \\le C x \\le hi

with dense ``H`` (positive definite), two-sided rows and ``±inf`` allowed in
the bounds (no equality constraints: the backends eliminate them, see
:mod:`tpqp.backends.hqp_`). A :class:`QPSolver` solves it and reports a
:class:`~tpqp.Status` mapped from the solver's native status; it never
raises for a solver failure and never reports an unchecked answer as
solved (non-finite answers become ``NON_FINITE``).

Paths:

- ``qpsolvers``: :func:`qpsolvers.solve_problem` for every solver it knows
  (two-sided rows split into ``G x <= h``; sparse matrices for the solvers
  that want them, so no conversion warning).
- native ``daqp``: ``daqp.solve`` on the two-sided rows directly, no
  conversion (the fast path for control loops).
- native ``quadprog``: ``quadprog.solve_qp`` directly, its errors kept.
- native ``proxqp``: one proxsuite dense QP object per slot (per level),
  updated and warm-started from the previous control step when the sizes
  match.
- ``cvxpy``: the QP modelled in cvxpy, solved by Clarabel through it.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import os
import sys
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .profiles import Profile, get_profile, solver_settings
from .solution import Status

__all__ = ["QPResult", "QPSolver", "classify_native_status", "qp_solvers"]

#: Bound magnitude passed for an infinite bound to solvers that reject inf.
BIG = 1e20


@dataclass
class QPResult:
    """Outcome of one QP.

    Attributes:
        x: the solution, or None when the solver returned none.
        status: mapped status; only ``SOLVED`` is a solution.
        native: the solver's own status, as text.
    """

    x: NDArray[np.float64] | None
    status: Status
    native: str


#: solvers whose C code prints to stdout even when told not to (OSQP 1.x
#: prints "Polishing not needed ..." whatever its verbose flag; highspy prints
#: its banner when the first Highs object is made)
_CHATTY = frozenset({"osqp", "highs"})


@contextlib.contextmanager
def _quiet_stdout():  # type: ignore[no-untyped-def]
    """Silence stdout for the duration: Python's ``sys.stdout`` (bindings that print
    through it, as OSQP's does inside a Jupyter kernel) and file descriptor 1
    (C code printing directly)."""
    sys.stdout.flush()
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            saved = os.dup(1)
        except (OSError, ValueError):  # no file descriptor 1
            yield
            return
        try:
            with open(os.devnull, "w") as devnull:
                os.dup2(devnull.fileno(), 1)
                try:
                    yield
                finally:
                    os.dup2(saved, 1)
        finally:
            os.close(saved)


def classify_native_status(text: str) -> Status:
    """Map a solver's native status text (not "solved") to a :class:`Status`."""
    low = text.lower().replace("_", " ")
    if "inaccurate" in low or "almost" in low or "closest" in low:
        return Status.INACCURATE
    if "iter" in low or "time" in low:
        return Status.MAX_ITER
    if "infeasible" in low or "inconsistent" in low:
        return Status.INFEASIBLE
    return Status.FAILED


def qp_solvers() -> list[str]:
    """QP solvers qpsolvers finds installed (importing them on first call)."""
    import qpsolvers

    return list(qpsolvers.available_solvers)


class QPSolver:
    """Solve small dense QPs with one solver at one accuracy profile.

    Args:
        solver: qpsolvers name (``"osqp"``, ``"daqp"``, ...) or ``"cvxpy"``.
        profile: tolerance profile name or :class:`~tpqp.profiles.Profile`.
        native: use tpqp's fast path through the solver's own API where one
            exists (daqp, proxqp, quadprog); False goes through qpsolvers.
    """

    def __init__(self, solver: str, profile: str | Profile = "default", native: bool = True):
        self.solver = solver
        self.profile = get_profile(profile)
        self.settings = solver_settings(solver, self.profile)
        self.native = native and solver in ("daqp", "proxqp", "quadprog")
        self._slots: dict[Any, Any] = {}
        if solver == "cvxpy":
            self._cp = importlib.import_module("cvxpy")
        elif self.native and solver == "daqp":
            self._daqp = importlib.import_module("daqp")
        elif self.native and solver == "proxqp":
            self._proxsuite = importlib.import_module("proxsuite")
        elif self.native and solver == "quadprog":
            self._quadprog = importlib.import_module("quadprog")
        else:
            self._qpsolvers = importlib.import_module("qpsolvers")
            if solver not in self._qpsolvers.available_solvers:
                from .exceptions import BackendNotFound

                raise BackendNotFound(
                    f"QP solver {solver!r} is not installed; installed: "
                    f"{', '.join(self._qpsolvers.available_solvers)}"
                )

    @property
    def path(self) -> str:
        """Which code path solves: ``native``, ``qpsolvers`` or ``cvxpy``."""
        if self.solver == "cvxpy":
            return "cvxpy"
        return "native" if self.native else "qpsolvers"

    def solve(
        self,
        H: NDArray[np.float64],
        f: NDArray[np.float64],
        C: NDArray[np.float64],
        lo: NDArray[np.float64],
        hi: NDArray[np.float64],
        slot: Any = None,
    ) -> QPResult:
        """Solve the QP; ``slot`` names the problem for solvers that keep state."""
        try:
            if self.solver == "cvxpy":
                result = self._solve_cvxpy(H, f, C, lo, hi)
            elif self.native and self.solver == "daqp":
                result = self._solve_daqp(H, f, C, lo, hi)
            elif self.native and self.solver == "proxqp":
                result = self._solve_proxqp(H, f, C, lo, hi, slot)
            elif self.native and self.solver == "quadprog":
                result = self._solve_quadprog(H, f, C, lo, hi)
            else:
                result = self._solve_qpsolvers(H, f, C, lo, hi)
        except Exception as error:  # solver errors are failures, never escape
            return QPResult(None, Status.FAILED, f"{type(error).__name__}: {error}")
        if result.status is Status.SOLVED and (
            result.x is None or not np.isfinite(result.x).all()
        ):
            result.status = Status.NON_FINITE
        return result

    def solve_proximal(
        self,
        H: NDArray[np.float64],
        f: NDArray[np.float64],
        C: NDArray[np.float64],
        lo: NDArray[np.float64],
        hi: NDArray[np.float64],
        x0: NDArray[np.float64],
        rho: float = 1.0,
        max_iter: int = 100,
        slot: Any = None,
    ) -> QPResult:
        """Proximal-point iterations from the feasible point ``x0``.

        ``x_{k+1} = argmin 1/2 x^T H x + f^T x + rho/2 ||x - x_k||^2`` under the
        same constraints: every inner QP is well conditioned (``H + rho I``),
        and a fixed point is a minimizer of the original QP. Dual active-set
        solvers (daqp, quadprog) declare some degenerate, only positive
        semidefinite level QPs infeasible; this is how the cascade retries them.
        """
        n = H.shape[0]
        Hr = H + rho * np.eye(n)
        x = np.array(x0, dtype=float)
        step_tol = max(self.profile.tol, 1e-12)
        result = QPResult(x, Status.SOLVED, "solved")
        for iteration in range(1, max_iter + 1):
            result = self.solve(Hr, f - rho * x, C, lo, hi, slot=slot)
            if result.status is not Status.SOLVED or result.x is None:
                return result
            step = float(np.linalg.norm(result.x - x))
            x = result.x
            if step <= step_tol * (1.0 + float(np.linalg.norm(x))):
                return QPResult(x, Status.SOLVED, f"solved (proximal, {iteration} iterations)")
        return QPResult(
            None, Status.MAX_ITER, f"proximal iterations did not converge ({max_iter})"
        )

    # --- qpsolvers ----------------------------------------------------------

    def _solve_qpsolvers(self, H, f, C, lo, hi) -> QPResult:
        qpsolvers = self._qpsolvers
        upper = np.isfinite(hi)
        lower = np.isfinite(lo)
        G = np.vstack([C[upper], -C[lower]])
        h = np.concatenate([hi[upper], -lo[lower]])
        P: Any = H
        if self.solver in ("osqp", "scs", "highs", "clarabel"):  # sparse solvers
            from scipy import sparse

            P, G = sparse.csc_matrix(H), sparse.csc_matrix(G)
        problem = qpsolvers.Problem(P, f, G if h.size else None, h if h.size else None)
        quiet = _quiet_stdout() if self.solver in _CHATTY else contextlib.nullcontext()
        with warnings.catch_warnings(), quiet:
            warnings.simplefilter("ignore")
            solution = qpsolvers.solve_problem(problem, solver=self.solver, **self.settings)
        if solution.found:
            return QPResult(np.asarray(solution.x, dtype=float), Status.SOLVED, "solved")
        native = _qpsolvers_native_status(self.solver, solution.extras)
        return QPResult(None, classify_native_status(native), native)

    # --- daqp ---------------------------------------------------------------

    def _solve_daqp(self, H, f, C, lo, hi) -> QPResult:
        x, _, exitflag, _ = self._daqp.solve(
            np.ascontiguousarray(H),
            np.ascontiguousarray(f),
            np.ascontiguousarray(C),
            np.ascontiguousarray(hi),
            np.ascontiguousarray(lo),
            **self.settings,
        )
        if exitflag == 1:
            return QPResult(np.array(x), Status.SOLVED, "optimal")
        native = _DAQP_EXIT.get(exitflag, f"exitflag {exitflag}")
        return QPResult(None, classify_native_status(native), native)

    # --- quadprog ----------------------------------------------------------

    def _solve_quadprog(self, H, f, C, lo, hi) -> QPResult:
        # quadprog: min 1/2 x^T G x - a^T x  s.t.  C^T x >= b (the first meq as equalities)
        upper, lower = np.isfinite(hi), np.isfinite(lo)
        A = np.vstack([-C[upper], C[lower]])
        b = np.concatenate([-hi[upper], lo[lower]])
        try:
            x = self._quadprog.solve_qp(H, -f, A.T.copy(), b, 0)[0]
        except ValueError as error:  # quadprog reports failures as ValueError
            return QPResult(None, classify_native_status(str(error)), str(error))
        return QPResult(np.array(x), Status.SOLVED, "solved")

    # --- proxqp -------------------------------------------------------------

    def _solve_proxqp(self, H, f, C, lo, hi, slot) -> QPResult:
        proxqp = self._proxsuite.proxqp
        n, m = H.shape[0], C.shape[0]
        lo_b, hi_b = np.maximum(lo, -BIG), np.minimum(hi, BIG)
        args = (C, lo_b, hi_b) if m else (None, None, None)
        qp = self._slots.get(slot)
        if qp is not None and qp.model.dim == n and qp.model.n_in == m:
            qp.update(H, f, None, None, *args)
        else:
            qp = proxqp.dense.QP(n, 0, m)
            qp.settings.eps_abs = self.settings["eps_abs"]
            qp.settings.eps_rel = self.settings["eps_rel"]
            qp.settings.max_iter = self.settings["max_iter"]
            qp.settings.verbose = False
            # proxsuite's default (1e-4) declares some feasible level QPs (feasible
            # by the cascade's margin only) primal infeasible; qpsolvers' wrapper
            # cannot set it, one reason this path is not only faster
            qp.settings.eps_primal_inf = 1e-8
            qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            qp.init(H, f, None, None, *args)
            if slot is not None:
                self._slots[slot] = qp
        qp.solve()
        status = qp.results.info.status
        if status == proxqp.QPSolverOutput.PROXQP_SOLVED:
            return QPResult(np.array(qp.results.x), Status.SOLVED, "solved")
        native = str(status).rsplit(".", 1)[-1]
        if slot is not None:  # do not warm-start the next step from a failure
            self._slots.pop(slot, None)
        return QPResult(None, classify_native_status(native), native)

    # --- cvxpy --------------------------------------------------------------

    def _solve_cvxpy(self, H, f, C, lo, hi) -> QPResult:
        cp = self._cp
        x = cp.Variable(H.shape[0])
        constraints = []
        upper, lower = np.isfinite(hi), np.isfinite(lo)
        if upper.any():
            constraints.append(C[upper] @ x <= hi[upper])
        if lower.any():
            constraints.append(C[lower] @ x >= lo[lower])
        objective = cp.Minimize(0.5 * cp.quad_form(x, cp.psd_wrap(H)) + f @ x)
        problem = cp.Problem(objective, constraints)
        settings = solver_settings("clarabel", self.profile)
        problem.solve(solver=cp.CLARABEL, **settings)
        if problem.status == cp.OPTIMAL:
            return QPResult(np.array(x.value, dtype=float), Status.SOLVED, "optimal")
        return QPResult(None, classify_native_status(str(problem.status)), str(problem.status))


_DAQP_EXIT = {
    3: "no degrees of freedom left (hierarchy)",
    2: "soft optimal",
    -1: "infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration limit",
    -5: "nonconvex",
    -6: "overdetermined initial active set",
    -7: "time limit",
    -8: "unsupported",
}


def _qpsolvers_native_status(solver: str, extras: dict[str, Any]) -> str:
    """The native status qpsolvers keeps in ``Solution.extras``, as text."""
    info = extras.get("info")
    if solver == "scs" and isinstance(extras.get("status"), str):
        return str(extras["status"])
    if info is not None and hasattr(info, "status"):
        return str(info.status).rsplit(".", 1)[-1]
    if "status" in extras:
        return str(extras["status"]).rsplit(".", 1)[-1]
    return "not found (no native status reported)"
