r"""One small QP, solved by any solver: the layer under the QP backends.

Every QP the backends build has the form

.. math::

    \min_x \tfrac12 x^T H x + f^T x \quad \text{s.t.} \quad lo \le C x \le hi

with dense ``H`` (positive definite), two-sided rows and ``±inf`` allowed in
the bounds (no equality constraints: the backends eliminate them). A
:class:`QPSolver` solves it and reports a :class:`~tpqp.Status` mapped from
the solver's native status; it never raises for a solver failure and never
reports an unchecked answer as solved.

Layout (as qpsolvers' ``solvers/<name>_.py``):

- :mod:`tpqp.qp.table`: the facts about each solver, one row each
  (:data:`SOLVERS`): module, extra, exact or not, output silencing, settings
  per profile, time limit, native statuses and their meaning.
- one adapter module per native path: :mod:`~tpqp.qp.daqp_`,
  :mod:`~tpqp.qp.proxqp_`, :mod:`~tpqp.qp.quadprog_`,
  :mod:`~tpqp.qp.highs_`, :mod:`~tpqp.qp.cvxpy_`, and the generic
  :mod:`~tpqp.qp.qpsolvers_`; the table names which one a solver uses.
- :mod:`tpqp.qp.quiet`: thread-safe silencing of a solver that prints
  whatever its settings say (OSQP).

Importing this package imports no solver: adapters import theirs when a
:class:`QPSolver` is made.
"""

from __future__ import annotations

from .base import BIG, UNCONVERGED, QPResult, classify_native_status
from .solver import QPSolver, qp_solvers
from .table import EXACT_SOLVERS, SOLVER_MODULES, SOLVERS, SolverFacts, solver_settings

__all__ = [
    "BIG",
    "EXACT_SOLVERS",
    "QPResult",
    "QPSolver",
    "SOLVERS",
    "SOLVER_MODULES",
    "SolverFacts",
    "UNCONVERGED",
    "classify_native_status",
    "qp_solvers",
    "solver_settings",
]
