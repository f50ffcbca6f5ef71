"""Tolerance profiles: one accuracy, translated into each solver's own settings.

A profile is a name, an absolute tolerance ``tol`` (relative tolerances are
0: the problems are small and well scaled, and a relative criterion lets a
solver stop early on large right-hand sides) and the certificate tolerance a
solution at that accuracy is checked against. :data:`SOLVER_SETTINGS` is the
one table that translates it into each solver's parameters (the names are
the ones qpsolvers forwards and the native APIs take; checked against osqp
1.1, proxsuite 0.8, clarabel 0.11, daqp 0.11, HiGHS 1.16, piqp 0.7, SCS 3.3).

=================  ==========  ================  ==================================
profile            tol         certificate tol   use
=================  ==========  ================  ==================================
``default``        1e-7        1e-5              control loops
``low_accuracy``   1e-3        1e-2              fast, approximate
``high_accuracy``  1e-9        1e-6              cross-validation
=================  ==========  ================  ==================================
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .exceptions import ProblemError

__all__ = ["Profile", "PROFILES", "get_profile", "solver_settings", "SOLVER_SETTINGS"]


@dataclass(frozen=True)
class Profile:
    """A named accuracy.

    Attributes:
        name: profile name.
        tol: absolute tolerance given to the solvers (relative tolerances 0).
        certify_tol: tolerance of :func:`tpqp.certify` for solutions computed
            at this accuracy (the cascade compounds solver errors over levels).
        max_iter: iteration limit given to iterative solvers.
        time_limit: time limit of one QP [s], for the solvers that take one.
    """

    name: str
    tol: float
    certify_tol: float
    max_iter: int
    time_limit: float = 1.0


PROFILES: dict[str, Profile] = {
    "default": Profile("default", 1e-7, 1e-5, 10000),
    "low_accuracy": Profile("low_accuracy", 1e-3, 1e-2, 4000),
    "high_accuracy": Profile("high_accuracy", 1e-9, 1e-6, 50000),
}


def get_profile(profile: str | Profile) -> Profile:
    """Return the profile of that name (or the profile itself)."""
    if isinstance(profile, Profile):
        return profile
    try:
        return PROFILES[profile]
    except (KeyError, TypeError):
        raise ProblemError(
            f"unknown tolerance profile {profile!r}; profiles: {', '.join(PROFILES)}"
        ) from None


#: solver -> function of the profile giving that solver's settings.
SOLVER_SETTINGS: dict[str, Callable[[Profile], dict[str, Any]]] = {
    "osqp": lambda p: {
        "eps_abs": p.tol,
        "eps_rel": 0.0,
        "max_iter": p.max_iter,
        "polishing": True,
        "time_limit": p.time_limit,
        "verbose": False,
    },
    "proxqp": lambda p: {"eps_abs": p.tol, "eps_rel": 0.0, "max_iter": p.max_iter},
    "clarabel": lambda p: {
        "tol_feas": p.tol,
        "tol_gap_abs": p.tol,
        "tol_gap_rel": 0.0,
        "max_iter": 500,
        "time_limit": p.time_limit,
    },
    # eps_prox > 0: proximal-point iterations, exact on the semidefinite level QPs
    # (a slack-only level has no curvature in z but the Tikhonov term)
    "daqp": lambda p: {
        "primal_tol": min(p.tol, 1e-6),
        "iter_limit": p.max_iter,
        "eps_prox": 1e-6,
        "time_limit": p.time_limit,
    },
    "quadprog": lambda p: {},  # dual active set, exact up to round-off: no tolerance
    "highs": lambda p: {
        "primal_feasibility_tolerance": p.tol,
        "dual_feasibility_tolerance": p.tol,
        "time_limit": p.time_limit,
        "output_flag": False,
    },
    "piqp": lambda p: {"eps_abs": p.tol, "eps_rel": 0.0, "max_iter": 500},
    "scs": lambda p: {
        "eps_abs": p.tol,
        "eps_rel": 0.0,
        "max_iters": p.max_iter,
        "time_limit_secs": p.time_limit,
    },
}


def solver_settings(solver: str, profile: str | Profile) -> dict[str, Any]:
    """The settings of ``solver`` for ``profile`` (empty for an unlisted solver)."""
    translate = SOLVER_SETTINGS.get(solver)
    return {} if translate is None else translate(get_profile(profile))
