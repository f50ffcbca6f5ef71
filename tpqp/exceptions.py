"""Exceptions raised by tpqp.

Every error that leaves tpqp is a :class:`TpqpError`. It is a ``ValueError``
so that callers who only guard against bad values still catch it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # at run time a cycle: solution -> level -> exceptions
    from .solution import Solution


class TpqpError(ValueError):
    """Base class of every tpqp exception."""


class ProblemError(TpqpError):
    """The problem (levels, fields, options) is malformed.

    The message names the level (index and name), the row and the field.
    """


class FrozenLevelError(ProblemError, AttributeError):
    """An attribute of a :class:`tpqp.Level` was assigned or deleted after creation.

    A level is validated once, at construction; its arrays are read-only and
    its attributes cannot be rebound. Also an ``AttributeError``, as for a
    frozen dataclass.
    """


class BackendNotFound(TpqpError):
    """The requested backend does not exist or its solver is not installed."""


class SolverFailed(TpqpError):
    """A backend did not produce a valid solution.

    Attributes:
        level: index of the level whose solve failed, or None if the failure
            is not attached to one level (e.g. a one-shot hierarchy).
        solver: name of the solver that failed.
        status: the native status reported by the solver, as text.
        solution: the failed :class:`tpqp.Solution`, holding the last good
            partial answer when there is one.
    """

    def __init__(
        self,
        message: str,
        *,
        level: int | None = None,
        solver: str | None = None,
        status: str | None = None,
        solution: Solution | None = None,
    ) -> None:
        super().__init__(message)
        self.level = level
        self.solver = solver
        self.status = status
        self.solution: Solution | None = solution
