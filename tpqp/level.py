r"""The numeric problem: priority levels at one instant.

A hierarchy is a sequence of :class:`Level`, highest priority first, all
acting on the same control vector ``ydot`` of size ``n``. A level carries
the fields both families of backends need:

- the analytic cascades (``tp``, ``icat``) read ``J``, ``xdot`` (the
  reference rate :math:`\bar{\dot x}`) and ``activation``;
- the hierarchical QPs read ``J``, ``lower``, ``upper`` (bounds on
  ``J @ ydot``), ``hard`` and, when asked to, ``activation``.

No level is ever added implicitly: :func:`with_minimum_velocity` appends the
closing minimum-velocity level when the caller asks for it.

Two ways in. ``Level(J, xdot, ...)`` takes anything array-like, converts it
and validates every field. On the hot path of a control loop, where the
arrays are already float64 of the right shapes (tasks, compiled code),
:meth:`Level.from_arrays` builds one level and :func:`split_levels` builds a
whole hierarchy from stacked arrays with one vectorized value check for all
levels together; both fall back to the full validation, with its messages,
as soon as that check fails. Every path gives the same read-only level.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Sequence
from operator import attrgetter, is_
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._util import check_flag
from .exceptions import FrozenLevelError, ProblemError

__all__ = [
    "Level",
    "as_hierarchy",
    "real_array",
    "minimum_velocity_level",
    "split_checked",
    "split_levels",
    "stacked_source",
    "StackedRows",
    "validate_hierarchy",
    "with_minimum_velocity",
]

_set = object.__setattr__
#: the fields a level of split_checked makes on first read (Level.__getattr__)
_ARRAY_FIELDS = frozenset(("J", "xdot", "activation", "lower", "upper"))
_FLOAT = np.dtype(np.float64)
_sum, _min, _max = np.add.reduce, np.minimum.reduce, np.maximum.reduce


def _label(name: str, index: int | None = None) -> str:
    where = "level" if index is None else f"level {index}"
    return f"{where} {name!r}" if name else where


def _is_sparse(value: Any) -> bool:
    """A scipy.sparse matrix or array (without importing scipy)."""
    return type(value).__module__.startswith("scipy.sparse") and hasattr(value, "toarray")


def real_array(value: Any, field: str, label: str) -> NDArray[np.float64]:
    """``value`` as a new float64 array; ProblemError naming the field on non-real input.

    The conversion every :class:`Level` field goes through (``label`` starts
    the messages, e.g. ``"level 'tool'"``).

    Accepted: real numbers (float, int, bool) in any array-like, scipy.sparse
    matrices (densified with ``toarray()``: every backend works on dense
    arrays), object arrays of real numbers. Refused: strings (numpy would
    parse ``"1.0"``), complex numbers (numpy would drop the imaginary part),
    anything else, and integers too large for a float64 (``10**400``).
    """
    if _is_sparse(value):
        value = value.toarray()
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError, OverflowError) as error:
        raise ProblemError(f"{label}: {field} must be an array of real numbers: {error}") from None
    kind = arr.dtype.kind
    if kind in "fiub":
        with np.errstate(over="ignore"):
            return np.array(arr, dtype=float)
    if kind == "c":
        raise ProblemError(
            f"{label}: {field} has complex entries (dtype {arr.dtype}); tpqp works with real "
            f"numbers (pass {field}.real if the imaginary part is zero by construction)"
        )
    if kind == "O":
        out = np.empty(arr.shape)
        for index in np.ndindex(arr.shape):
            item = arr[index]
            where = _where(index, field)
            if isinstance(item, bool | np.bool_):
                out[index] = float(item)
                continue
            if not isinstance(item, numbers.Real) or isinstance(item, complex):
                raise ProblemError(
                    f"{label}: {where} is {item!r} ({type(item).__name__}), expected a real number"
                )
            try:
                out[index] = float(item)
            except OverflowError:
                raise ProblemError(
                    f"{label}: {where} is too large for a float64 (about 1.8e308 at most)"
                ) from None
        return out
    raise ProblemError(
        f"{label}: {field} must be an array of real numbers, got dtype {arr.dtype} "
        f"({type(value).__name__})"
    )


def _where(index: tuple[int, ...], field: str) -> str:
    if len(index) == 0:
        return field
    if len(index) == 1:
        return f"row {index[0]} of {field}"
    return f"row {index[0]}, column {index[1]} of {field}"


def _values_ok(J: NDArray[np.float64], V: NDArray[np.float64]) -> bool:
    """One vectorized test of every value rule, for arrays of the right shapes.

    ``V`` stacks ``(xdot, activation, lower, upper)``, shape (4, m). True
    means valid. False may be a false alarm (a sum of finite entries that
    overflows): callers then run the full validation, which names the field.
    NaN propagates through sums and minima and fails every comparison, and
    ``upper - lower`` is NaN or negative exactly when ``lower > upper``,
    ``lower = +inf`` or ``upper = -inf``.
    """
    if V.shape[1] == 0:
        return math.isfinite(float(_sum(J, None)))
    xdot, activation, lower, upper = V
    # the ufuncs' reduce directly: the ndarray methods add a Python-level call each
    return (
        math.isfinite(float(_sum(J, None)) + float(_sum(xdot)))
        and float(_min(activation)) >= 0.0
        and float(_max(activation)) <= 1.0
        and float(_min(upper - lower)) >= 0.0
    )


class Level:
    """One priority level of a hierarchy at one instant.

    Args:
        J: task Jacobian, shape (m, n). Real numbers; a scipy.sparse matrix
            is densified.
        xdot: reference rate used by the analytic backends, shape (m,).
            Default: zeros when no bound is given; the point of
            ``[lower, upper]`` closest to zero, row by row, when both are.
        activation: activation of each row in [0, 1], shape (m,). Default
            ones. A row with activation 0 imposes nothing.
        lower: lower bound on ``J @ ydot``, shape (m,), used by the QP
            backends; ``-inf`` allowed. Default ``xdot`` (equality rows).
        upper: upper bound on ``J @ ydot``, shape (m,), used by the QP
            backends; ``+inf`` allowed. Default ``xdot`` (equality rows).
        hard: the rows are constraints that must hold exactly (QP backends
            give them no slack; an infeasible hard level is an error). A
            bool (or numpy bool): ``"False"`` or ``0`` is refused.
        name: name used in messages and diagnostics.

    A one-sided ``Level(J, lower=l)`` is refused unless ``xdot`` or
    ``upper`` is given too: it could mean ``J ydot >= l`` (pass
    ``upper=np.inf``) or ``l <= J ydot <= xdot`` with a reference rate
    (pass ``xdot``; the missing bound defaults to it). The same holds for
    ``upper`` alone.

    Raises:
        ProblemError: on a ``J`` or vector that is not an array of real
            numbers, a non-finite ``J`` or ``xdot``, NaN anywhere, a shape
            mismatch, an activation outside [0, 1], ``lower > upper``, a
            one-sided bound without ``xdot``, or a non-bool ``hard``; the
            message names the level, the row and the field.

    The arrays are copied and made read-only, and the attributes cannot be
    reassigned (:class:`~tpqp.exceptions.FrozenLevelError`), so a level
    cannot change after it was validated.

    Attributes:
        m: number of rows.
        n: number of variables (size of ``ydot``).
    """

    __slots__ = (
        "J",
        "xdot",
        "activation",
        "lower",
        "upper",
        "hard",
        "name",
        "m",
        "n",
        "_stack",
        "_rows",
    )

    J: NDArray[np.float64]
    xdot: NDArray[np.float64]
    activation: NDArray[np.float64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    hard: bool
    name: str
    m: int
    n: int
    _stack: StackedRows | None  # the split that made it (None: built alone)
    _rows: slice | None  # its rows in the split's arrays, made for it alone (None: built alone)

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
        if _fast_fill(self, J, xdot, activation, lower, upper, hard, name):
            return  # float64 arrays of the right shapes, valid values: copied, done
        name = str(name)
        label = _label(name)
        hard = check_flag(hard, "hard", label, error=ProblemError)
        J_arr = real_array(J, "J", label)
        if J_arr.ndim == 1:
            raise ProblemError(
                f"{label}: J must be 2-D, shape (m, n); got shape {J_arr.shape} "
                "(use J[None, :] for a single row)"
            )
        if J_arr.ndim != 2:
            raise ProblemError(f"{label}: J must be 2-D, shape (m, n); got {J_arr.shape}")
        m, n = J_arr.shape
        if n == 0:
            raise ProblemError(f"{label}: J has no columns (n = 0)")
        _check_finite(J_arr, "J", label)
        lower_arr = None if lower is None else _bound(lower, "lower", m, np.inf, label)
        upper_arr = None if upper is None else _bound(upper, "upper", m, -np.inf, label)
        if xdot is None and (lower is None) != (upper is None):
            given, other = ("lower", "upper") if upper is None else ("upper", "lower")
            free = "np.inf" if given == "lower" else "-np.inf"
            raise ProblemError(
                f"{label}: only {given} is given; pass {other}={free} for the one-sided bound "
                f"{'J ydot >= lower' if given == 'lower' else 'J ydot <= upper'}, or xdot (the "
                f"reference rate, which the missing {other} bound then defaults to)"
            )

        if xdot is None:
            xdot_arr = np.zeros(m)
            if lower_arr is not None:
                xdot_arr = np.maximum(xdot_arr, lower_arr)
            if upper_arr is not None:
                xdot_arr = np.minimum(xdot_arr, upper_arr)
        else:
            xdot_arr = _vector(xdot, "xdot", m, label)
            _check_finite(xdot_arr, "xdot", label)
        if lower_arr is None:
            lower_arr = xdot_arr.copy()
        if upper_arr is None:
            upper_arr = xdot_arr.copy()
        bad = lower_arr > upper_arr
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise ProblemError(
                f"{label}: row {row} has lower {float(lower_arr[row])!r} > upper "
                f"{float(upper_arr[row])!r}"
            )

        if activation is None:
            act_arr = np.ones(m)
        else:
            act_arr = _vector(activation, "activation", m, label)
            bad = ~((act_arr >= 0.0) & (act_arr <= 1.0))  # also catches NaN
            if bad.any():
                row = int(np.flatnonzero(bad)[0])
                raise ProblemError(
                    f"{label}: row {row} of activation is {float(act_arr[row])!r}, "
                    "expected a value in [0, 1]"
                )
        for array in (J_arr, xdot_arr, act_arr, lower_arr, upper_arr):
            array.flags.writeable = False
        self._fill(J_arr, xdot_arr, act_arr, lower_arr, upper_arr, hard, name)

    def _fill(
        self,
        J: NDArray[np.float64],
        xdot: NDArray[np.float64],
        activation: NDArray[np.float64],
        lower: NDArray[np.float64],
        upper: NDArray[np.float64],
        hard: bool,
        name: str,
    ) -> None:
        _set(self, "J", J)
        _set(self, "xdot", xdot)
        _set(self, "activation", activation)
        _set(self, "lower", lower)
        _set(self, "upper", upper)
        _set(self, "hard", hard)
        _set(self, "name", name)
        m, n = J.shape
        _set(self, "m", m)
        _set(self, "n", n)
        _set(self, "_stack", None)  # built alone: no stacked source (see stacked_source)
        _set(self, "_rows", None)

    @classmethod
    def from_arrays(
        cls,
        J: NDArray[np.float64],
        xdot: NDArray[np.float64],
        activation: NDArray[np.float64],
        lower: NDArray[np.float64],
        upper: NDArray[np.float64],
        hard: bool = False,
        name: str = "",
    ) -> Level:
        """A level from arrays that already have the right type and shapes (fast).

        For the hot path: every field given, ``J`` a float64 ndarray of shape
        (m, n) with ``n >= 1``, the vectors float64 ndarrays of shape (m,),
        ``hard`` a bool, ``name`` a str. The arrays are copied (as by the
        constructor) and the values checked by one vectorized test; if the
        types, shapes or values are not right, this is ``Level(J, xdot,
        activation, lower, upper, hard, name)``, which raises the
        :class:`~tpqp.ProblemError` naming the row and the field.

        The constructor takes the same fast path when it is given every field
        this way; ``from_arrays`` says so explicitly at the call site.

        Returns:
            The level, identical to the one the constructor builds.
        """
        level = object.__new__(cls)
        if _fast_fill(level, J, xdot, activation, lower, upper, hard, name):
            return level
        return cls(J, xdot, activation, lower, upper, hard, name)

    if not TYPE_CHECKING:  # for type checkers a Level has its fields and nothing else

        def __getattr__(self, field: str) -> Any:
            """The array fields of a level of :func:`split_checked`, made on their first read.

            Called by Python only for a slot not set yet: a level of a split
            holds its rows (``_rows``) and the split's read-only arrays
            (``_stack``) and makes the views ``J``, ``xdot``, ``activation``,
            ``lower`` and ``upper`` of its rows when one of them is first read
            (a backend given the whole split reads the stacked arrays and never
            asks). They are the same read-only views, of the same memory, as
            made eagerly; a level built alone has them from the start.
            """
            if field in _ARRAY_FIELDS:
                stack = object.__getattribute__(self, "_stack")
                if stack is not None:
                    rows = object.__getattribute__(self, "_rows")
                    J, V = stack.frozen
                    _set(self, "J", J[rows])
                    _set(self, "xdot", V[0, rows])
                    _set(self, "activation", V[1, rows])
                    _set(self, "lower", V[2, rows])
                    _set(self, "upper", V[3, rows])
                    return object.__getattribute__(self, field)
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {field!r}")

    # --- immutability -----------------------------------------------------------

    def __setattr__(self, field: str, value: Any) -> None:
        raise FrozenLevelError(
            f"{_label(self.name)}: field {field!r} cannot be reassigned, a Level is read-only "
            "once validated; build a new Level"
        )

    def __delattr__(self, field: str) -> None:
        raise FrozenLevelError(
            f"{_label(self.name)}: field {field!r} cannot be deleted, a Level is read-only"
        )

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        return (
            Level.from_arrays,
            (self.J, self.xdot, self.activation, self.lower, self.upper, self.hard, self.name),
        )

    def __copy__(self) -> Level:
        return self  # immutable

    def __deepcopy__(self, memo: dict[int, Any]) -> Level:
        return self  # immutable

    # --- views --------------------------------------------------------------

    def _label(self, index: int | None = None) -> str:
        return _label(self.name, index)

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


# --- validation helpers -----------------------------------------------------------


def _fast_fill(
    level: Level,
    J: Any,
    xdot: Any,
    activation: Any,
    lower: Any,
    upper: Any,
    hard: Any,
    name: Any,
) -> bool:
    """Fill ``level`` from arrays already of the right type and shapes, if they are valid.

    Every field a float64 ndarray (``J`` of shape (m, n), ``n >= 1``, the
    vectors of shape (m,)), ``hard`` a bool, ``name`` a str, and the values
    pass :func:`_values_ok`: the arrays are copied (``J`` into one array, the
    vectors into one (4, m) array), made read-only and set. Returns False,
    with ``level`` untouched, otherwise: the caller then runs the full
    validation, which names the row and the field of what is wrong.
    """
    if not (
        type(J) is np.ndarray
        and type(xdot) is np.ndarray
        and type(activation) is np.ndarray
        and type(lower) is np.ndarray
        and type(upper) is np.ndarray
        and type(hard) is bool
        and type(name) is str
    ):
        return False
    if not (
        J.dtype == _FLOAT
        and xdot.dtype == _FLOAT
        and activation.dtype == _FLOAT
        and lower.dtype == _FLOAT
        and upper.dtype == _FLOAT
        and J.ndim == 2
        and J.shape[1] > 0
        and xdot.shape == activation.shape == lower.shape == upper.shape == J.shape[:1]
    ):
        return False
    V = np.array((xdot, activation, lower, upper))
    J = np.array(J)
    if not _values_ok(J, V):
        return False
    J.flags.writeable = False
    V.flags.writeable = False
    level._fill(J, V[0], V[1], V[2], V[3], hard, name)
    return True


def _vector(value: ArrayLike, field: str, m: int, label: str) -> NDArray[np.float64]:
    arr = real_array(value, field, label)
    if arr.ndim == 0 and m == 1:
        arr = arr.reshape(1)
    if arr.shape != (m,):
        raise ProblemError(
            f"{label}: {field} must have shape ({m},) to match J's {m} rows; got shape {arr.shape}"
        )
    return arr


def _check_finite(arr: NDArray[np.float64], field: str, label: str) -> None:
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        row = int(bad[0])
        where = f"row {row}" + (f", column {int(bad[1])}" if arr.ndim == 2 else "")
        raise ProblemError(
            f"{label}: {where} of {field} is {float(arr[tuple(bad)])!r}, expected a finite number"
        )


def _bound(
    value: ArrayLike, field: str, m: int, forbidden: float, label: str
) -> NDArray[np.float64]:
    arr = _vector(value, field, m, label)
    # one comparison rejects NaN and the forbidden infinity together
    ok = arr < forbidden if forbidden > 0 else arr > forbidden
    if not ok.all():
        row = int(np.flatnonzero(~ok)[0])
        allowed = "-inf" if forbidden > 0 else "+inf"
        raise ProblemError(
            f"{label}: row {row} of {field} is {float(arr[row])!r}; "
            f"{field} bounds may be finite or {allowed} only"
        )
    return arr


# --- hierarchies ------------------------------------------------------------------


def split_levels(
    J: NDArray[np.float64],
    V: NDArray[np.float64],
    sizes: Sequence[int],
    hard: Sequence[bool],
    names: Sequence[str],
) -> list[Level]:
    """A whole hierarchy from stacked arrays, validated in one pass (fast).

    Level ``k`` holds rows ``offsets[k]:offsets[k + 1]`` (``offsets`` the
    running sum of ``sizes``) of the stacked arrays. The levels take
    ownership of ``J`` and ``V``: they are made read-only and each level's
    fields are views of them (contiguous), so the caller must hand over
    arrays it created for this purpose and keep no writeable view.

    This is also the fast way into a solve. The levels remember the stacked
    arrays they are views of, and a backend given exactly these levels, all
    of them and in this order (the list returned, or a copy of it), reads
    ``J`` and ``V`` as they are instead of concatenating the levels' rows
    again (``tp``, ``icat``, the ``hqp`` cascades): a control loop that
    stacks its tasks' rows itself and calls ``split_levels`` once per step
    gets that path, as :class:`tpqp.tasks.PriorityStack` does. Any other
    sequence (levels of two calls mixed, reordered, one left out or given
    twice, a level added, levels built one by one) is packed as before, with
    the same answer. The answer cannot be stale: a level's fields cannot be
    reassigned and its arrays are read-only views of the very memory the
    fast path reads, and a new call (a new step) gives new arrays.

    Args:
        J: every level's Jacobian stacked, float64 C-contiguous, shape (M, n).
        V: ``(xdot, activation, lower, upper)`` of every row, float64
            C-contiguous, shape (4, M).
        sizes: rows of each level (each >= 0), summing to ``M``.
        hard: per level, a bool.
        names: per level, its name.

    Returns:
        The levels, highest priority first, identical to the ones
        ``Level(J_k, xdot_k, activation_k, lower_k, upper_k, hard_k, name_k)``
        gives.

    Raises:
        ProblemError: a malformed input; on a bad value, the message of the
            constructor for the first bad level (level, row, field).
    """
    M = J.shape[0] if type(J) is np.ndarray and J.ndim == 2 else -1
    if not (
        M >= 0
        and J.shape[1] > 0
        and J.dtype == _FLOAT
        and type(V) is np.ndarray
        and V.dtype == _FLOAT
        and V.shape == (4, M)
        and J.flags.c_contiguous
        and V.flags.c_contiguous
        and len(sizes) == len(hard) == len(names)
        and sum(sizes) == M
        and min(sizes, default=0) >= 0
    ):
        raise ProblemError(
            "split_levels needs float64 C-contiguous J of shape (M, n >= 1) and V of shape "
            "(4, M), and sizes summing to M with one hard flag and one name per level; got "
            f"J {getattr(J, 'shape', None)}, V {getattr(V, 'shape', None)}, sizes {list(sizes)}"
        )
    slices = []
    start = 0
    for size in sizes:
        slices.append(slice(start, start + size))
        start += size
    flags = [
        flag
        if type(flag) is bool
        else check_flag(flag, "hard", _label(str(name), k), error=ProblemError)
        for k, (flag, name) in enumerate(zip(hard, names, strict=True))
    ]
    return split_checked(J, V, slices, flags, [str(name) for name in names])


def split_checked(
    J: NDArray[np.float64],
    V: NDArray[np.float64],
    slices: Sequence[slice],
    hard: Sequence[bool],
    names: Sequence[str],
    *,
    values_checked: bool = False,
) -> list[Level]:
    """:func:`split_levels` for a layout already checked: the values alone are checked.

    For a caller that checked the layout once (:class:`tpqp.tasks.PriorityStack`
    records it at its first build): ``J`` (M, n) and ``V`` (4, M) float64
    C-contiguous arrays it created, ``slices`` the rows of each level
    (``slice(a, b)``, consecutive, covering ``0:M``), ``hard`` bools,
    ``names`` strs. Only the values are new, and they are checked here as by
    :func:`split_levels`; the layout is the caller's responsibility.

    ``values_checked=True`` says the caller has run the same value test
    itself and it passed (the stack runs it compiled); it is not run again.

    The compiled kernels read the stacked arrays as float64 C-contiguous ones
    without another check, so that much of the layout is tested here (two
    flags): an array in another memory order is copied into C order (its
    values unchanged), one of another dtype is refused.

    Raises:
        ProblemError: a bad value: the constructor's message for the first
            bad level (level, row, field); ``J`` or ``V`` not float64.
    """
    if not (J.flags.c_contiguous and V.flags.c_contiguous):
        J, V = np.ascontiguousarray(J), np.ascontiguousarray(V)
    if J.dtype != _FLOAT or V.dtype != _FLOAT:
        field = "J" if J.dtype != _FLOAT else "V"
        bad = J.dtype if field == "J" else V.dtype
        raise ProblemError(f"split_checked: {field} must be a float64 array, got {bad}")
    if not values_checked and not _values_ok(J, V):
        for rows, flag, name in zip(slices, hard, names, strict=True):  # the first bad one raises
            Level(J[rows], V[0, rows], V[1, rows], V[2, rows], V[3, rows], flag, name)
    stack = StackedRows(J, V)  # before the freeze: its views stay writeable (see there)
    J.setflags(write=False)  # (cheaper than through ndarray.flags)
    V.setflags(write=False)
    n = J.shape[1]
    levels: list[Level] = []
    append = levels.append
    tokens: list[slice] = []
    token = tokens.append
    for rows, flag, name in zip(slices, hard, names, strict=True):
        start, stop = rows.start, rows.stop
        own = slice(start, stop)  # a new object: the level's identity in stacked_source
        level = _Unfrozen(flag, name, stop - start, n, stack, own)
        level.__class__ = Level  # type: ignore[assignment]  # same slots: see _Unfrozen
        token(own)
        append(level)  # type: ignore[arg-type]  # a Level now (typing.cast: a Python call)
    stack.views = tokens
    return levels


class StackedRows:
    """The stacked arrays the levels of one :func:`split_checked` call are views of.

    Each of those levels holds it (privately); :func:`stacked_source` gives it
    back for a sequence that is exactly these levels, in order. Backends
    then read the rows from here instead of concatenating them.

    The arrays here are views of the same memory as the levels' fields, made
    before :func:`split_checked` turned the stacked arrays read-only, so they
    are writeable: the compiled kernels (numba) take them as the same types
    as the buffers they pack levels into, where read-only arrays would make
    numba compile every kernel a second time. Nothing writes to them: the
    kernels only read their inputs (tests/test_stacked.py checks that the
    levels are unchanged by every solve), and nothing outside the backends
    sees this object.

    Attributes:
        J: every level's Jacobian stacked, shape (M, n), C-contiguous.
        xdot, activation, lower, upper: the row vectors, shape (M,) each,
            C-contiguous (rows of the stacked ``V``).
        n: number of variables.
        views: each level's rows (a ``slice`` made for it alone, which its
            ``_rows`` holds and which cannot be reassigned), in order: the
            levels' identity.
        frozen: ``(J, V)`` themselves, read-only once split: what the levels
            make their fields from.
    """

    __slots__ = ("J", "xdot", "activation", "lower", "upper", "n", "views", "frozen")

    def __init__(self, J: NDArray[np.float64], V: NDArray[np.float64]) -> None:
        # views made before split_checked freezes J and V: they stay writeable
        self.J = J.view()
        # indexed, not unpacked: iterating over an ndarray costs three times more
        self.xdot = V[0]
        self.activation = V[1]
        self.lower = V[2]
        self.upper = V[3]
        self.n: int = J.shape[1]
        self.views: list[slice] = []
        self.frozen = (J, V)


def stacked_source(levels: Sequence[Level]) -> StackedRows | None:
    """The stacked arrays ``levels`` are views of, if they are one split's levels in order.

    ``levels`` must be exactly the levels one :func:`split_levels` (or
    :func:`split_checked`) call returned: all of them, in their order, each
    once. Then the rows of level ``k`` are rows ``offsets[k]:offsets[k + 1]``
    of the returned arrays, ``offsets`` the running sum of the levels'
    ``m``. Anything else (levels built one by one, levels of two calls, out of
    order, one missing or repeated, not a Level) gives None: the caller packs
    the levels itself. The test is one identity comparison per level (each
    level of a split holds a ``slice`` object made for it alone, the split
    the list of them).
    """
    try:
        stack = levels[0]._stack
        if stack is None:
            return None
        views = stack.views
        if len(levels) == len(views) and all(map(is_, map(_rows_of, levels), views)):
            return stack
    except (AttributeError, IndexError, KeyError, TypeError):
        pass  # not a sequence of levels: validate_hierarchy says why
    return None


_rows_of = attrgetter("_rows")


class _Unfrozen:
    """A :class:`Level`'s memory layout without its frozen ``__setattr__``: fills it fast.

    :func:`split_checked` fills one with plain attribute stores and turns it
    into a Level by assigning ``__class__`` (allowed: the same slots on the
    same base), about half the cost of ``object.__setattr__`` calls, which
    counts at eight levels per control step. The array fields are left
    unset: :meth:`Level.__getattr__` makes them on their first read.
    """

    __slots__ = Level.__slots__

    def __init__(
        self, hard: bool, name: str, m: int, n: int, stack: StackedRows, rows: slice
    ) -> None:
        self.hard = hard
        self.name = name
        self.m = m
        self.n = n
        self._stack = stack
        self._rows = rows


def validate_hierarchy(levels: Sequence[Level]) -> int:
    """Check that ``levels`` is a valid hierarchy and return its ``n``.

    Args:
        levels: the levels, highest priority first: a list, a tuple or
            another sequence (see :func:`as_hierarchy` for iterators).

    Returns:
        The number of variables ``n`` shared by every level.

    Raises:
        ProblemError: on an empty hierarchy, an item that is not a
            :class:`Level`, levels with different ``n``, or ``levels`` not a
            sequence (a generator: use :func:`as_hierarchy`, or a list).
    """
    if type(levels) is not list and type(levels) is not tuple:
        if isinstance(levels, Level):
            raise ProblemError(
                "expected a sequence of Level, got a single Level (wrap it in a list)"
            )
        if not isinstance(levels, Sequence):
            raise ProblemError(
                f"expected a sequence of Level (a list), got a {type(levels).__name__}; "
                "pass list(levels)"
            )
    if len(levels) == 0:
        raise ProblemError("the hierarchy is empty: give at least one Level")
    first = levels[0]
    if not isinstance(first, Level):
        raise ProblemError(f"level 0 is a {type(first).__name__}, expected tpqp.Level")
    n = first.n
    for index, level in enumerate(levels):
        if type(level) is not Level and not isinstance(level, Level):
            raise ProblemError(f"level {index} is a {type(level).__name__}, expected tpqp.Level")
        if level.n != n:
            raise ProblemError(
                f"{level._label(index)}: J has {level.n} columns, but {first._label(0)} "
                f"has {n}; every level acts on the same ydot"
            )
    return n


def as_hierarchy(levels: Iterable[Level]) -> tuple[Sequence[Level], int]:
    """``levels`` as a validated sequence, and its ``n``.

    Like :func:`validate_hierarchy`, but an iterator or generator of levels
    is accepted and read once into a list (what ``tpqp.solve`` and
    ``tpqp.certify`` do).

    Raises:
        ProblemError: see :func:`validate_hierarchy`; also a non-iterable.
    """
    if type(levels) is not list and type(levels) is not tuple:
        if not isinstance(levels, Sequence | Level):
            try:
                levels = list(levels)
            except TypeError:
                raise ProblemError(
                    f"expected a sequence of Level (a list), got a {type(levels).__name__}"
                ) from None
    return levels, validate_hierarchy(levels)


def minimum_velocity_level(n: int, name: str = "minimum velocity") -> Level:
    """The closing level ``J = I, xdot = 0`` of size ``n``."""
    return Level(np.eye(n), np.zeros(n), name=name)


def with_minimum_velocity(levels: Sequence[Level]) -> list[Level]:
    """Return ``levels`` followed by the minimum-velocity level ``J = I, xdot = 0``."""
    levels, n = as_hierarchy(levels)
    return [*levels, minimum_velocity_level(n)]
