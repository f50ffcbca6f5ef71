"""The result every backend returns."""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .level import Level

__all__ = [
    "Status",
    "LevelDiagnostics",
    "Solution",
    "violations",
    "residuals",
    "all_finite",
    "stable_norm",
]

#: below this sum of squares, squaring may have lost the small entries (underflow)
_TINY_SQUARES = 1e-280


def stable_norm(x: NDArray[np.float64]) -> float:
    """Euclidean norm of a vector without overflow or underflow, shape (m,) -> float.

    ``sqrt(x @ x)`` when that is safe; otherwise (the sum of squares
    overflows past 1.8e308, i.e. entries above about 1e154, or underflows)
    the vector is scaled by its largest magnitude first:
    ``s * ||x / s||`` with ``s = max |x_i|``. NaN or infinity in ``x`` give
    NaN or infinity.
    """
    with np.errstate(over="ignore", under="ignore"):  # both are handled below
        square = float(x @ x)
    if _TINY_SQUARES < square < math.inf:
        return math.sqrt(square)
    if square == 0.0 and not x.any():
        return 0.0
    scale = float(np.abs(x).max())
    if scale == 0.0 or not math.isfinite(scale):
        return scale if not np.isnan(x).any() else math.nan
    y = x / scale
    return scale * math.sqrt(float(y @ y))


def all_finite(x: NDArray[np.float64]) -> bool:
    """Every entry of ``x`` is finite (one sum; the exact test only if the sum is not finite).

    The sum of finite entries is finite unless it overflows (entries near
    1.8e308); NaN or infinity anywhere makes it NaN or infinity. Only when
    the sum is not finite is the entry-by-entry test run. A short float64
    vector (the answer of a control step) is summed as Python floats, a third
    of the cost of numpy's reduction (any float dtype: an array numba returns
    has a float64 dtype equal to, but not the same object as, numpy's own).
    """
    if type(x) is np.ndarray and x.size <= 64 and x.dtype.kind == "f":
        if math.isfinite(sum(x.tolist())):
            return True
        return bool(np.isfinite(x).all())
    try:
        total = float(np.add.reduce(x, axis=None))
    except (TypeError, ValueError):
        return bool(np.isfinite(np.asarray(x, dtype=float)).all())
    return math.isfinite(total) or bool(np.isfinite(x).all())


class Status(enum.Enum):
    """Outcome of a solve. Only :attr:`SOLVED` counts as a solution."""

    SOLVED = "solved"
    #: the solver stopped on a "solved inaccurate" or "almost solved" status
    INACCURATE = "inaccurate"
    #: iteration limit reached
    MAX_ITER = "max_iter"
    #: the time limit of the solve (the profile's ``time_limit``) reached
    TIME_LIMIT = "time_limit"
    #: a hard level (or a constraint set) is infeasible
    INFEASIBLE = "infeasible"
    #: the answer holds NaN or infinity
    NON_FINITE = "non_finite"
    #: any other failure (solver error, unknown native status)
    FAILED = "failed"


def violations(levels: Sequence[Level], ydot: NDArray[np.float64]) -> NDArray[np.float64]:
    r"""Per level, the norm of the bound violation of ``J ydot`` (what the certificate compares).

    .. math:: \| \max(J y - u, 0) + \max(l - J y, 0) \|_2

    Rows with activation 0 impose nothing and are not counted. The norm is
    computed without overflow (:func:`stable_norm`).

    Args:
        levels: the hierarchy.
        ydot: control vector, shape (n,).

    Returns:
        Array of shape (len(levels),).
    """
    out = np.empty(len(levels))
    for k, level in enumerate(levels):
        Jy = level.J @ ydot
        v = np.maximum(Jy - level.upper, 0.0) + np.maximum(level.lower - Jy, 0.0)
        v[level.activation == 0.0] = 0.0
        out[k] = stable_norm(v)
    return out


def residuals(levels: Sequence[Level], ydot: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per level, the activation-weighted residual ``||A (xdot - J ydot)||``."""
    return np.array([stable_norm(lv.activation * (lv.xdot - lv.J @ ydot)) for lv in levels])


@dataclass(frozen=True)
class LevelDiagnostics:
    """What a solution does at one level.

    Attributes:
        index: position in the hierarchy (0 = highest priority).
        name: the level's name.
        rows: number of rows.
        residual: ``||A (xdot - J ydot)||``, the analytic backends' objective.
        violation: bound violation of ``J ydot`` (see :func:`violations`).
        rank: rank of the level seen by the backend (projected Jacobian),
            when the backend knows it.
    """

    index: int
    name: str
    rows: int
    residual: float
    violation: float
    rank: int | None


@dataclass
class Solution:
    """Result of :func:`tpqp.solve` or :meth:`tpqp.Solver.solve`.

    Attributes:
        ydot: the control vector, shape (n,). When the solve failed and
            ``partial`` is True, the last good partial answer (the levels
            before ``failed_level``); when it failed and ``partial`` is False
            (a one-shot solver), zeros: no answer.
        backend: name of the backend that produced it.
        status: outcome; only ``Status.SOLVED`` is a solution.
        solve_time: wall time of the backend's solve [s].
        build_time: time spent building the levels [s], when known.
        options: the options the backend used (defaults filled in).
        ranks: per level, the rank the backend saw, or None.
        failed_level: index of the level whose solve failed, if any.
        solver: solver that failed (QP backends), if any.
        native_status: the solver's own status text, if any.
        partial: ``ydot`` is a partial answer (levels before
            ``failed_level`` only).
        qp_time: wall time spent inside QP solver calls [s] (0 for the
            analytic backends and for levels that took a closed form).
        qp_calls: number of QPs solved (retries and fallbacks included).
        extras: what a backend alone knows.
    """

    ydot: NDArray[np.float64]
    backend: str
    status: Status = Status.SOLVED
    solve_time: float = 0.0
    build_time: float | None = None
    options: dict[str, Any] = field(default_factory=dict)
    ranks: list[int | None] = field(default_factory=list)
    failed_level: int | None = None
    solver: str | None = None
    native_status: str | None = None
    partial: bool = False
    qp_time: float = 0.0
    qp_calls: int = 0
    extras: dict[str, Any] = field(default_factory=dict)
    _levels: Sequence[Level] = field(default=(), repr=False, compare=False)
    #: the backend tested every entry of ``ydot`` finite (``Solver.solve`` then skips it)
    _finite: bool = field(default=False, repr=False, compare=False)

    @classmethod
    def _solved(
        cls,
        ydot: NDArray[np.float64],
        backend: str,
        options: dict[str, Any],
        ranks: list[Any],
        finite: bool = False,
    ) -> Solution:
        """``Solution(ydot=ydot, backend=backend, options=options, ranks=ranks)``, faster.

        The hot path of the compiled backends: the instance's fields are set
        from one copy of the defaults (:data:`_DEFAULTS`, read from the
        dataclass's own fields) instead of by the generated ``__init__``,
        about half its cost. Same object: tests/test_stacked.py compares the
        two. ``finite``: the caller tested every entry of ``ydot`` finite.
        """
        solution = _new(cls)
        fields = _DEFAULTS.copy()
        fields["ydot"] = ydot
        fields["backend"] = backend
        fields["options"] = options
        fields["ranks"] = ranks
        fields["extras"] = {}
        fields["_finite"] = finite
        solution.__dict__ = fields
        return solution

    @property
    def ok(self) -> bool:
        """True when the status is solved and ``ydot`` is finite."""
        return self.status is Status.SOLVED and all_finite(self.ydot)

    @cached_property
    def levels(self) -> list[LevelDiagnostics]:
        """Per-level diagnostics, computed from ``ydot`` on first access."""
        res = residuals(self._levels, self.ydot)
        vio = violations(self._levels, self.ydot)
        ranks = self.ranks or [None] * len(self._levels)
        return [
            LevelDiagnostics(k, lv.name, lv.m, float(res[k]), float(vio[k]), ranks[k])
            for k, lv in enumerate(self._levels)
        ]

    def summary(self) -> str:
        """One readable line per level."""
        head = f"{self.backend}: {self.status.value}, {self.solve_time * 1e6:.1f} us"
        if self.failed_level is not None:
            head += f", failed at level {self.failed_level}"
            if self.solver:
                head += f" ({self.solver}: {self.native_status})"
        rows = [
            f"  [{d.index}] {d.name or '-':<20} rows={d.rows:<3} residual={d.residual:.3e} "
            f"violation={d.violation:.3e} rank={d.rank}"
            for d in self.levels
        ]
        return "\n".join([head, *rows])


_new = object.__new__
#: every field's default but those without one or with a factory, which
#: :meth:`Solution._solved` sets (tests/test_stacked.py checks that it sets them all)
_DEFAULTS: dict[str, Any] = {
    f.name: f.default for f in dataclasses.fields(Solution) if f.default is not dataclasses.MISSING
}
