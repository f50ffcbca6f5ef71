"""tpqp: task-priority kinematic control, analytic cascades and hierarchical QPs.

Typical use::

    import tpqp
    levels = [tpqp.Level(J1, xdot1), tpqp.Level(J2, xdot2, activation=a2)]
    levels = tpqp.with_minimum_velocity(levels)
    solution = tpqp.solve(levels, backend="icat")
    solution.ydot, solution.status, solution.levels

For a control loop, build the solver once and reuse it::

    solver = tpqp.Solver("icat", reg_form="damped")
    solution = solver.solve(levels)
"""

from __future__ import annotations

__version__ = "0.1.0"

from .backends import (
    Backend,
    BackendSpec,
    Solver,
    available_backends,
    missing_backends,
    register_backend,
    solve,
    unregister_backend,
)
from .certify import Certificate, certify
from .exceptions import BackendNotFound, ProblemError, SolverFailed, TpqpError
from .level import Level, minimum_velocity_level, validate_hierarchy, with_minimum_velocity
from .recommend import Recommendation, recommend
from .solution import LevelDiagnostics, Solution, Status, residuals, violations

__all__ = [
    "__version__",
    "Backend",
    "BackendNotFound",
    "BackendSpec",
    "Certificate",
    "Level",
    "LevelDiagnostics",
    "ProblemError",
    "Recommendation",
    "Solution",
    "Solver",
    "SolverFailed",
    "Status",
    "TpqpError",
    "available_backends",
    "certify",
    "minimum_velocity_level",
    "missing_backends",
    "recommend",
    "register_backend",
    "residuals",
    "solve",
    "unregister_backend",
    "validate_hierarchy",
    "violations",
    "with_minimum_velocity",
]
