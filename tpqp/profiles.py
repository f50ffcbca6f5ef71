"""Tolerance profiles: one accuracy, translated into each solver's own settings.

A profile is a name, an absolute tolerance ``tol`` (relative tolerances are
0: the problems are small and well scaled, and a relative criterion lets a
solver stop early on large right-hand sides) and the certificate tolerance a
solution at that accuracy is checked against. The solver table
(:data:`tpqp.qp.SOLVERS`) translates it into each solver's parameters.

=================  ==========  ================  ==================================
profile            tol         certificate tol   use
=================  ==========  ================  ==================================
``default``        1e-7        1e-5              control loops
``low_accuracy``   1e-3        1e-2              fast, approximate
``high_accuracy``  1e-9        1e-6              cross-validation
=================  ==========  ================  ==================================
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .exceptions import ProblemError

__all__ = ["Profile", "PROFILES", "get_profile", "solver_settings"]


@dataclass(frozen=True)
class Profile:
    """A named accuracy.

    Attributes:
        name: profile name.
        tol: absolute tolerance given to the solvers (relative tolerances 0).
        certify_tol: tolerance of :func:`tpqp.certify` for solutions computed
            at this accuracy (the cascade compounds solver errors over levels).
        max_iter: iteration limit given to iterative solvers.
        time_limit: time limit of one solve [s], shared by every QP of the solve
            (each QP is given the time left, in the settings of the solvers that
            take a time limit).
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


def solver_settings(solver: str, profile: str | Profile) -> dict[str, Any]:
    """The settings of ``solver`` for ``profile`` (empty for an unlisted solver).

    The translation lives with the other facts about each solver, in
    :data:`tpqp.qp.SOLVERS`; this is a shortcut to it.
    """
    from .qp.table import solver_settings as translate

    return translate(solver, profile)
