"""The facts about each QP solver, in one table.

One row (:class:`SolverFacts`) per solver: its import module and pip extra,
whether its answers are exact up to round-off (active-set) or accurate to a
tolerance only, how its output is silenced, how the accuracy profile
translates into its own settings (checked against osqp 1.1, proxsuite 0.8,
clarabel 0.11, daqp 0.11, HiGHS 1.16, piqp 0.7, SCS 3.3, quadprog 0.1, cvxpy
1.7), where its time limit goes, which adapter module solves it, and every
native status it documents with its meaning as a tpqp :class:`~tpqp.Status`.

Time limits: the profile's ``time_limit`` bounds one whole solve, not one
QP; a caller solving several QPs (the HQP cascade) passes each call the time
left (:meth:`~tpqp.qp.QPSolver.solve`), and every solver that has a time
limit receives it in the setting ``limit_setting`` names. proxsuite 0.8 and
piqp 0.7 have no time-limit setting: the ``proxqp_`` adapter checks the clock
between chunks of iterations, piqp's iterations (500) bound it. quadprog has
neither (a finite active-set method: at most a few ``2^m`` steps, in
practice ``m``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from ..profiles import Profile, get_profile
from ..solution import Status
from .base import classify_native_status

__all__ = ["SolverFacts", "SOLVERS", "SOLVER_MODULES", "EXACT_SOLVERS", "solver_settings"]

S = Status


@dataclass(frozen=True)
class SolverFacts:
    """Everything tpqp knows about one QP solver.

    Attributes:
        name: the solver's qpsolvers name (``"cvxpy"`` for cvxpy).
        module: the Python module to import.
        extra: the tpqp pip extra that installs it.
        exact: an active-set solver whose answers are exact up to round-off.
        quiet: how its output is silenced: ``"settings"`` (its own verbosity
            setting suffices) or ``"python-stdout"`` (it writes through
            ``sys.stdout`` whatever its settings: filtered for the solving
            thread only, see :mod:`tpqp.qp.quiet`).
        settings: the profile translated into the solver's own settings.
        time_limit: where the profile's time limit goes, in words.
        limit_setting: the key of :attr:`settings` that receives the time
            left for a call [s] (None: the solver has no such setting).
        statuses: native status (code or name) -> (meaning, tpqp status).
        native: the adapter module of tpqp's direct path, or None.
        generic: the adapter module used otherwise (``qpsolvers_`` or
            ``cvxpy_``).
        qpsolvers_status: reads the native status from a qpsolvers
            ``Solution.extras`` (None: qpsolvers does not report it).
        sparse: the qpsolvers path passes scipy sparse matrices.
    """

    name: str
    module: str
    extra: str
    exact: bool
    quiet: str
    settings: Callable[[Profile], dict[str, Any]]
    time_limit: str
    statuses: Mapping[Any, tuple[str, Status]] = field(default_factory=dict)
    native: str | None = None
    generic: str = "qpsolvers_"
    qpsolvers_status: Callable[[Mapping[str, Any]], Any] | None = None
    sparse: bool = False
    limit_setting: str | None = None

    def status(self, code: Any) -> tuple[str, Status]:
        """The meaning and tpqp status of native status ``code``.

        A code the table does not list keeps its text and is classified by
        keyword (:func:`~tpqp.qp.classify_native_status`).
        """
        known = self.statuses.get(code)
        if known is not None:
            return known
        text = str(code)
        return text, classify_native_status(text)


def _enum_name(value: Any) -> str:
    """``SolverStatus.Solved`` / ``QPSolverOutput.PROXQP_SOLVED`` -> the bare name."""
    return str(getattr(value, "name", value)).rsplit(".", 1)[-1]


def _info_status(extras: Mapping[str, Any]) -> Any:
    info = extras.get("info")
    return None if info is None else _enum_name(getattr(info, "status", None))


#: OSQP 1.x ``info.status_val``
_OSQP = {
    1: ("solved", S.SOLVED),
    2: ("solved inaccurate", S.INACCURATE),
    3: ("primal infeasible", S.INFEASIBLE),
    4: ("primal infeasible inaccurate", S.INFEASIBLE),
    # H is positive definite in every tpqp QP: a dual infeasibility
    # certificate (an unbounded direction) is a numerical failure
    5: ("dual infeasible (unbounded direction: numerical failure)", S.FAILED),
    6: ("dual infeasible inaccurate (numerical failure)", S.FAILED),
    7: ("maximum iterations reached", S.MAX_ITER),
    8: ("time limit reached", S.TIME_LIMIT),
    9: ("problem non convex", S.FAILED),
    10: ("interrupted (SIGINT)", S.FAILED),
    11: ("unsolved", S.FAILED),
}

#: proxsuite 0.8 ``QPSolverOutput``
_PROXQP = {
    "PROXQP_SOLVED": ("solved", S.SOLVED),
    "PROXQP_MAX_ITER_REACHED": ("maximum iterations reached", S.MAX_ITER),
    "PROXQP_PRIMAL_INFEASIBLE": ("primal infeasible", S.INFEASIBLE),
    "PROXQP_DUAL_INFEASIBLE": ("dual infeasible (numerical failure)", S.FAILED),
    "PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE": ("solved closest primal feasible", S.INACCURATE),
    "PROXQP_NOT_RUN": ("not run", S.FAILED),
}

#: clarabel 0.11 ``SolverStatus`` (also what cvxpy reports through it)
_CLARABEL = {
    "Solved": ("solved", S.SOLVED),
    "AlmostSolved": ("almost solved", S.INACCURATE),
    "PrimalInfeasible": ("primal infeasible", S.INFEASIBLE),
    "AlmostPrimalInfeasible": ("almost primal infeasible", S.INFEASIBLE),
    "DualInfeasible": ("dual infeasible (numerical failure)", S.FAILED),
    "AlmostDualInfeasible": ("almost dual infeasible (numerical failure)", S.FAILED),
    "MaxIterations": ("maximum iterations reached", S.MAX_ITER),
    "MaxTime": ("time limit reached", S.TIME_LIMIT),
    "NumericalError": ("numerical error", S.FAILED),
    "InsufficientProgress": ("insufficient progress", S.FAILED),
    "CallbackTerminated": ("terminated by callback", S.FAILED),
    "Unsolved": ("unsolved", S.FAILED),
}

#: daqp 0.11 exit flags
_DAQP = {
    1: ("optimal", S.SOLVED),
    2: ("soft optimal", S.SOLVED),
    3: ("no degrees of freedom left (hierarchy)", S.FAILED),
    -1: ("infeasible", S.INFEASIBLE),
    -2: ("cycling", S.FAILED),
    -3: ("unbounded", S.FAILED),
    -4: ("iteration limit", S.MAX_ITER),
    -5: ("nonconvex", S.FAILED),
    -6: ("overdetermined initial active set", S.FAILED),
    -7: ("time limit", S.TIME_LIMIT),
    -8: ("unsupported", S.FAILED),
}

#: quadprog 0.1 raises ValueError with these messages
_QUADPROG = {
    "constraints are inconsistent, no solution": (
        "constraints are inconsistent, no solution",
        S.INFEASIBLE,
    ),
    "matrix G is not positive definite": ("matrix G is not positive definite", S.FAILED),
}

#: HiGHS 1.16 ``HighsModelStatus``
_HIGHS = {
    "kOptimal": ("optimal", S.SOLVED),
    "kInfeasible": ("infeasible", S.INFEASIBLE),
    "kUnbounded": ("unbounded (numerical failure: H is positive definite)", S.FAILED),
    "kUnboundedOrInfeasible": ("unbounded or infeasible", S.FAILED),
    "kTimeLimit": ("time limit reached", S.TIME_LIMIT),
    "kIterationLimit": ("iteration limit reached", S.MAX_ITER),
    "kSolutionLimit": ("solution limit reached", S.MAX_ITER),
    "kObjectiveBound": ("objective bound reached", S.FAILED),
    "kObjectiveTarget": ("objective target reached", S.FAILED),
    "kInterrupt": ("interrupted", S.FAILED),
    "kHighsInterrupt": ("interrupted", S.FAILED),
    "kMemoryLimit": ("memory limit reached", S.FAILED),
    "kModelEmpty": ("model empty", S.FAILED),
    "kModelError": ("model error", S.FAILED),
    "kLoadError": ("load error", S.FAILED),
    "kPresolveError": ("presolve error", S.FAILED),
    "kPostsolveError": ("postsolve error", S.FAILED),
    "kSolveError": ("solve error", S.FAILED),
    "kNotset": ("model status not set", S.FAILED),
    "kUnknown": ("unknown model status", S.FAILED),
}

#: piqp 0.7 ``Status``
_PIQP = {
    "PIQP_SOLVED": ("solved", S.SOLVED),
    "PIQP_MAX_ITER_REACHED": ("maximum iterations reached", S.MAX_ITER),
    "PIQP_PRIMAL_INFEASIBLE": ("primal infeasible", S.INFEASIBLE),
    "PIQP_DUAL_INFEASIBLE": ("dual infeasible (numerical failure)", S.FAILED),
    "PIQP_NUMERICS": ("numerical error", S.FAILED),
    "PIQP_UNSOLVED": ("unsolved", S.FAILED),
    "PIQP_INVALID_SETTINGS": ("invalid settings", S.FAILED),
}

#: SCS 3.x ``info["status_val"]``
_SCS = {
    1: ("solved", S.SOLVED),
    2: ("solved inaccurate (iteration or time limit reached)", S.INACCURATE),
    0: ("unfinished", S.FAILED),
    -1: ("unbounded (numerical failure)", S.FAILED),
    -2: ("infeasible", S.INFEASIBLE),
    -3: ("indeterminate", S.FAILED),
    -4: ("failed", S.FAILED),
    -5: ("interrupted (SIGINT)", S.FAILED),
    -6: ("unbounded inaccurate (numerical failure)", S.FAILED),
    -7: ("infeasible inaccurate", S.INFEASIBLE),
}

#: cvxpy ``Problem.status`` (solver errors are raised, and become FAILED)
_CVXPY = {
    "optimal": ("optimal", S.SOLVED),
    "optimal_inaccurate": ("optimal inaccurate", S.INACCURATE),
    "infeasible": ("infeasible", S.INFEASIBLE),
    "infeasible_inaccurate": ("infeasible inaccurate", S.INFEASIBLE),
    "unbounded": ("unbounded (numerical failure)", S.FAILED),
    "unbounded_inaccurate": ("unbounded inaccurate (numerical failure)", S.FAILED),
    "infeasible_or_unbounded": ("infeasible or unbounded", S.FAILED),
    "user_limit": ("iteration or time limit reached", S.MAX_ITER),
    "solver_error": ("solver error", S.FAILED),
}


def _clarabel_settings(p: Profile) -> dict[str, Any]:
    return {
        "tol_feas": p.tol,
        "tol_gap_abs": p.tol,
        "tol_gap_rel": 0.0,
        "max_iter": 500,
        "time_limit": p.time_limit,
        "verbose": False,
    }


SOLVERS: dict[str, SolverFacts] = {
    s.name: s
    for s in (
        SolverFacts(
            "osqp",
            "osqp",
            "osqp",
            exact=False,
            # OSQP 1.1 prints "Polishing not needed ..." through sys.stdout
            # whatever its verbose flag
            quiet="python-stdout",
            settings=lambda p: {
                "eps_abs": p.tol,
                "eps_rel": 0.0,
                # every tpqp QP is strictly convex: a dual infeasibility
                # certificate is a numerical failure, and OSQP's default
                # (1e-4) found one on level QPs whose curvature is the 1e-10
                # regularization alone (and on weighted QPs, directions only
                # the low levels weigh); this keeps it iterating instead
                "eps_dual_inf": 1e-14,
                # its primal test is absolute too (1e-4 by default): at the
                # profile's tolerance it holds only for a real certificate
                "eps_prim_inf": p.tol,
                "max_iter": p.max_iter,
                "polishing": True,
                "time_limit": p.time_limit,
                "verbose": False,
            },
            time_limit="time_limit",
            limit_setting="time_limit",
            statuses=_OSQP,
            native="osqp_",
            qpsolvers_status=lambda e: None if e.get("info") is None else e["info"].status_val,
            sparse=True,
        ),
        SolverFacts(
            "proxqp",
            "proxsuite",
            "proxqp",
            exact=False,
            quiet="settings",
            settings=lambda p: {
                "eps_abs": p.tol,
                "eps_rel": 0.0,
                "max_iter": p.max_iter,
                "verbose": False,
            },
            time_limit="none in proxsuite 0.8: the native adapter bounds max_iter_in and "
            "checks the clock between chunks of outer iterations; through qpsolvers only "
            "max_iter bounds it",
            statuses=_PROXQP,
            native="proxqp_",
            qpsolvers_status=_info_status,
        ),
        SolverFacts(
            "clarabel",
            "clarabel",
            "clarabel",
            exact=False,
            quiet="settings",
            settings=_clarabel_settings,
            time_limit="time_limit",
            limit_setting="time_limit",
            statuses=_CLARABEL,
            qpsolvers_status=lambda e: _enum_name(e.get("status")),
            sparse=True,
        ),
        SolverFacts(
            "daqp",
            "daqp",
            "daqp",
            exact=True,
            quiet="settings",
            # eps_prox > 0: proximal-point iterations, exact on the semidefinite
            # level QPs (a slack-only level has no curvature in z but the
            # Tikhonov term)
            settings=lambda p: {
                "primal_tol": min(p.tol, 1e-6),
                "iter_limit": p.max_iter,
                "eps_prox": 1e-6,
                "time_limit": p.time_limit,
            },
            time_limit="time_limit",
            limit_setting="time_limit",
            statuses=_DAQP,
            native="daqp_",
        ),
        SolverFacts(
            "quadprog",
            "quadprog",
            "quadprog",
            exact=True,
            quiet="settings",
            settings=lambda p: {},  # dual active set, exact up to round-off
            time_limit="none (finite active-set method, no iteration setting)",
            statuses=_QUADPROG,
            native="quadprog_",
        ),
        SolverFacts(
            "highs",
            "highspy",
            "highs",
            exact=False,
            quiet="settings",
            settings=lambda p: {
                "primal_feasibility_tolerance": p.tol,
                "dual_feasibility_tolerance": p.tol,
                "time_limit": p.time_limit,
                "output_flag": False,
            },
            time_limit="time_limit",
            limit_setting="time_limit",
            statuses=_HIGHS,
            native="highs_",
            sparse=True,
        ),
        SolverFacts(
            "piqp",
            "piqp",
            "piqp",
            exact=False,
            quiet="settings",
            settings=lambda p: {"eps_abs": p.tol, "eps_rel": 0.0, "max_iter": 500},
            time_limit="none in piqp 0.7: max_iter (500 interior-point iterations) bounds it",
            statuses=_PIQP,
            qpsolvers_status=_info_status,
        ),
        SolverFacts(
            "scs",
            "scs",
            "scs",
            exact=False,
            quiet="settings",
            settings=lambda p: {
                "eps_abs": p.tol,
                "eps_rel": 0.0,
                "max_iters": p.max_iter,
                "time_limit_secs": p.time_limit,
                "verbose": False,
            },
            time_limit="time_limit_secs",
            limit_setting="time_limit_secs",
            statuses=_SCS,
            qpsolvers_status=lambda e: e.get("status_val"),
            sparse=True,
        ),
        SolverFacts(
            "cvxpy",
            "cvxpy",
            "cvxpy",
            exact=False,
            quiet="settings",
            settings=_clarabel_settings,  # cvxpy solves through Clarabel
            time_limit="time_limit (Clarabel's, through cvxpy)",
            limit_setting="time_limit",
            statuses=_CVXPY,
            generic="cvxpy_",
        ),
    )
}

#: import name of each solver and its tpqp extra
SOLVER_MODULES: dict[str, tuple[str, str]] = {
    s.name: (s.module, s.extra) for s in SOLVERS.values()
}

#: active-set solvers whose answers are exact up to round-off
EXACT_SOLVERS: tuple[str, ...] = tuple(s.name for s in SOLVERS.values() if s.exact)


def solver_settings(solver: str, profile: str | Profile) -> dict[str, Any]:
    """The settings of ``solver`` for ``profile`` (empty for an unlisted solver)."""
    facts = SOLVERS.get(solver)
    return {} if facts is None else facts.settings(get_profile(profile))
