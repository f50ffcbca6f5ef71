"""The numeric problem: priority levels at one instant.

A hierarchy is a sequence of :class:`Level`, highest priority first, all
acting on the same control vector ``ydot`` of size ``n``. A level carries
the fields both families of backends need:

- the analytic cascades (``tp``, ``icat``) read ``J``, ``xdot`` (the
  reference rate :math:`\\bar{\\dot x}`) and ``activation``;
- the hierarchical QPs read ``J``, ``lower``, ``upper`` (bounds on
  ``J @ ydot``), ``hard`` and, when asked to, ``activation``.

No level is ever added implicitly: :func:`with_minimum_velocity` appends the
closing minimum-velocity level when the caller asks for it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .exceptions import ProblemError

__all__ = ["Level", "validate_hierarchy", "with_minimum_velocity", "minimum_velocity_level"]


def _frozen(array: NDArray[np.float64]) -> NDArray[np.float64]:
    array.flags.writeable = False
    return array


class Level:
    """One priority level of a hierarchy at one instant.

    Args:
        J: task Jacobian, shape (m, n).
        xdot: reference rate used by the analytic backends, shape (m,).
            Default: when no bounds are given, zeros; otherwise the point of
            ``[lower, upper]`` closest to zero, row by row (the least
            reference rate that satisfies the bounds).
        activation: activation of each row in [0, 1], shape (m,). Default
            ones. A row with activation 0 imposes nothing.
        lower: lower bound on ``J @ ydot``, shape (m,), used by the QP
            backends; ``-inf`` allowed. Default ``xdot`` (equality rows).
        upper: upper bound on ``J @ ydot``, shape (m,), used by the QP
            backends; ``+inf`` allowed. Default ``xdot`` (equality rows).
        hard: the rows are constraints that must hold exactly (QP backends
            give them no slack; an infeasible hard level is an error).
        name: name used in messages and diagnostics.

    Raises:
        ProblemError: on a non-finite ``J`` or ``xdot``, NaN anywhere, a
            shape mismatch, an activation outside [0, 1] or ``lower > upper``;
            the message names the level, the row and the field.

    The arrays are copied and made read-only, so a level cannot change after
    it was validated.
    """

    __slots__ = ("J", "xdot", "activation", "lower", "upper", "hard", "name")

    J: NDArray[np.float64]
    xdot: NDArray[np.float64]
    activation: NDArray[np.float64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    hard: bool
    name: str

    def __init__(
        self,
        J: ArrayLike,
        xdot: ArrayLike | None = None,
        activation: ArrayLike | None = None,
        lower: ArrayLike | None = None,
        upper: ArrayLike | None = None,
        hard: bool = False,
        name: str = "",
    ) -> None:
        self.name = str(name)
        self.hard = bool(hard)
        J_arr = np.array(J, dtype=float)
        if J_arr.ndim == 1:
            raise ProblemError(
                f"{self._label()}: J must be 2-D, shape (m, n); got shape {J_arr.shape} "
                "(use J[None, :] for a single row)"
            )
        if J_arr.ndim != 2:
            raise ProblemError(f"{self._label()}: J must be 2-D, shape (m, n); got {J_arr.shape}")
        m, n = J_arr.shape
        if n == 0:
            raise ProblemError(f"{self._label()}: J has no columns (n = 0)")
        self._check_finite(J_arr, "J")

        lower_arr = None if lower is None else self._bound(lower, "lower", m, np.inf)
        upper_arr = None if upper is None else self._bound(upper, "upper", m, -np.inf)
        if xdot is None:
            xdot_arr = np.zeros(m)
            if lower_arr is not None:
                xdot_arr = np.maximum(xdot_arr, lower_arr)
            if upper_arr is not None:
                xdot_arr = np.minimum(xdot_arr, upper_arr)
        else:
            xdot_arr = self._vector(xdot, "xdot", m)
            self._check_finite(xdot_arr, "xdot")
        if lower_arr is None:
            lower_arr = xdot_arr.copy()
        if upper_arr is None:
            upper_arr = xdot_arr.copy()
        bad = lower_arr > upper_arr
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise ProblemError(
                f"{self._label()}: row {row} has lower {float(lower_arr[row])!r} > upper "
                f"{float(upper_arr[row])!r}"
            )

        if activation is None:
            act_arr = np.ones(m)
        else:
            act_arr = self._vector(activation, "activation", m)
            bad = ~((act_arr >= 0.0) & (act_arr <= 1.0))  # also catches NaN
            if bad.any():
                row = int(np.flatnonzero(bad)[0])
                raise ProblemError(
                    f"{self._label()}: row {row} of activation is {float(act_arr[row])!r}, "
                    "expected a value in [0, 1]"
                )

        self.J = _frozen(J_arr)
        self.xdot = _frozen(xdot_arr)
        self.activation = _frozen(act_arr)
        self.lower = _frozen(lower_arr)
        self.upper = _frozen(upper_arr)

    # --- validation helpers -------------------------------------------------

    def _label(self, index: int | None = None) -> str:
        where = "level" if index is None else f"level {index}"
        return f"{where} {self.name!r}" if self.name else where

    def _vector(self, value: ArrayLike, field: str, m: int) -> NDArray[np.float64]:
        arr = np.array(value, dtype=float)
        if arr.ndim == 0 and m == 1:
            arr = arr.reshape(1)
        if arr.shape != (m,):
            raise ProblemError(
                f"{self._label()}: {field} must have shape ({m},) to match J's {m} rows; "
                f"got shape {arr.shape}"
            )
        return arr

    def _check_finite(self, arr: NDArray[np.float64], field: str) -> None:
        if not np.isfinite(arr).all():
            bad = np.argwhere(~np.isfinite(arr))[0]
            row = int(bad[0])
            where = f"row {row}" + (f", column {int(bad[1])}" if arr.ndim == 2 else "")
            raise ProblemError(
                f"{self._label()}: {where} of {field} is {float(arr[tuple(bad)])!r}, "
                "expected a finite number"
            )

    def _bound(
        self, value: ArrayLike, field: str, m: int, forbidden: float
    ) -> NDArray[np.float64]:
        arr = self._vector(value, field, m)
        # one comparison rejects NaN and the forbidden infinity together
        ok = arr < forbidden if forbidden > 0 else arr > forbidden
        if not ok.all():
            row = int(np.flatnonzero(~ok)[0])
            allowed = "-inf" if forbidden > 0 else "+inf"
            raise ProblemError(
                f"{self._label()}: row {row} of {field} is {float(arr[row])!r}; "
                f"{field} bounds may be finite or {allowed} only"
            )
        return arr

    # --- views --------------------------------------------------------------

    @property
    def m(self) -> int:
        """Number of rows."""
        return int(self.J.shape[0])

    @property
    def n(self) -> int:
        """Number of variables (size of ``ydot``)."""
        return int(self.J.shape[1])

    @property
    def is_equality(self) -> NDArray[np.bool_]:
        """Per row: ``lower == upper`` (an equality row for the QP backends)."""
        return np.asarray(self.lower == self.upper)

    def __repr__(self) -> str:
        kind = "hard, " if self.hard else ""
        eq = int(self.is_equality.sum())
        return (
            f"Level({self.name!r}, {kind}{self.m}x{self.n}, {eq} equality rows, "
            f"activation in [{self.activation.min(initial=1.0):.3g}, "
            f"{self.activation.max(initial=0.0):.3g}])"
        )


def validate_hierarchy(levels: Sequence[Level]) -> int:
    """Check that ``levels`` is a valid hierarchy and return its ``n``.

    Args:
        levels: the levels, highest priority first.

    Returns:
        The number of variables ``n`` shared by every level.

    Raises:
        ProblemError: on an empty hierarchy, an item that is not a
            :class:`Level`, or levels with different ``n``.
    """
    if isinstance(levels, Level):
        raise ProblemError("expected a sequence of Level, got a single Level (wrap it in a list)")
    if len(levels) == 0:
        raise ProblemError("the hierarchy is empty: give at least one Level")
    first = levels[0]
    if not isinstance(first, Level):
        raise ProblemError(f"level 0 is a {type(first).__name__}, expected tpqp.Level")
    n = first.n
    for index, level in enumerate(levels):
        if not isinstance(level, Level):
            raise ProblemError(f"level {index} is a {type(level).__name__}, expected tpqp.Level")
        if level.n != n:
            raise ProblemError(
                f"{level._label(index)}: J has {level.n} columns, but {first._label(0)} "
                f"has {n}; every level acts on the same ydot"
            )
    return n


def minimum_velocity_level(n: int, name: str = "minimum velocity") -> Level:
    """The closing level ``J = I, xdot = 0`` of size ``n``."""
    return Level(np.eye(n), np.zeros(n), name=name)


def with_minimum_velocity(levels: Sequence[Level]) -> list[Level]:
    """Return ``levels`` followed by the minimum-velocity level ``J = I, xdot = 0``."""
    n = validate_hierarchy(levels)
    return [*levels, minimum_velocity_level(n)]
