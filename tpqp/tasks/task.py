"""Task base classes: a control objective, its rows, and what both solver families read.

A task has a value ``x(c) in R^m`` and a Jacobian ``J(c)`` with
``xdot = J ydot`` (``ydot = [qdot; v_b; w_b]``). From them, and from its
objective, it gives the fields of its rows in a :class:`tpqp.Level`:

- the analytic fields: the reference rate ``xbar_dot = gain (x_star - x)``,
  saturated to a maximum norm, and the activation ``a`` (1 for equality
  rows, the bell of :mod:`tpqp.tasks.activation` for inequality rows),
  multiplied by the transition activation ``a_p(t)`` of an action change;
- the QP fields: bounds on ``J ydot``. Equality rows: ``lower = upper =
  xbar_dot``. Inequality rows are velocity dampers: for ``x >= x_min``,
  ``lower = gain (x_min - x)`` (negative while the objective holds, so ``x``
  may approach ``x_min`` but not cross it) and ``upper = +inf``; for
  ``x <= x_max``, ``upper = gain (x_max - x)``, ``lower = -inf``. The side
  that demands motion (a violated objective) is clipped to ``max_rate``.

Three families: :class:`EqualityTask` (``x -> x0``), :class:`InequalityTask`
(``x >= x_min`` and/or ``x <= x_max``, row by row) and :class:`VelocityTask`
(an objective on ``ydot`` itself, e.g. ``v = 0``: its value is the
displacement from the current configuration, zero by definition, and its
reference rate is a given velocity).

Tasks know nothing of solvers and import no Pinocchio: they read frame
placements and Jacobians from the robot (any object of the
:class:`tpqp.tasks.robot.Robot` protocol, e.g.
:class:`tpqp.robots.RobotModel`), which computes the kinematics once per
state; the SO(3) maps come from Pinocchio on first use
(:func:`tpqp.tasks.geometry.so3`).
"""

from __future__ import annotations

import abc
import enum
import math
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._util import check_vector
from .activation import _raised_cosine
from .exceptions import TaskError
from .robot import Robot

__all__ = [
    "Category",
    "Kind",
    "TaskRows",
    "Task",
    "EqualityTask",
    "InequalityTask",
    "VelocityTask",
]


class Kind(enum.Enum):
    """Equality (``x = x0``) or inequality (``x >= x_min`` / ``x <= x_max``) objective."""

    EQUALITY = "E"
    INEQUALITY = "I"


class Category(enum.Enum):
    """Objective categories, in order of typical priority."""

    CONSTRAINT = "constraint"
    SAFETY = "safety"
    PREREQUISITE = "prerequisite"
    ACTION_DEFINING = "action-defining"
    OPTIONAL = "optional"

    @property
    def rank(self) -> int:
        """Typical priority, 0 = highest."""
        return list(Category).index(self)


_Vector = NDArray[np.float64]
#: up to this many rows, the rows' fields are computed in Python floats (fewer numpy calls)
_SCALAR_ROWS = 8
_Objective = tuple[_Vector, _Vector, _Vector, _Vector]


class TaskRows(NamedTuple):
    """The rows one task contributes to a level, at one state.

    Attributes:
        task: the task's name.
        kind: equality or inequality.
        category: the task's category.
        x: task value, shape (m,).
        J: Jacobian with respect to ``ydot``, shape (m, n).
        xdot: reference rate (analytic backends), shape (m,).
        activation: row activations in [0, 1] (transition included), shape (m,).
        lower: lower bound on ``J ydot`` (QP backends), shape (m,).
        upper: upper bound on ``J ydot`` (QP backends), shape (m,).

    Arrays may be shared with the robot's kinematics cache or the task:
    treat them as read-only.
    """

    task: str
    kind: Kind
    category: Category
    x: NDArray[np.float64]
    J: NDArray[np.float64]
    xdot: NDArray[np.float64]
    activation: NDArray[np.float64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]

    @property
    def m(self) -> int:
        """Number of rows."""
        return int(self.J.shape[0])


_new_rows = tuple.__new__
_ONES: dict[int, NDArray[np.float64]] = {}


def _ones(m: int) -> NDArray[np.float64]:
    """A read-only array of ``m`` ones (shared: the activation of equality rows)."""
    ones = _ONES.get(m)
    if ones is None:
        ones = np.ones(m)
        ones.flags.writeable = False
        _ONES[m] = ones
    return ones


def _rate_norm(rates: list[float]) -> float:
    """Euclidean norm of a reference rate, for its saturation: ``sqrt(sum r_i^2)``.

    The plain sum of squares in row order (the compiled stack build,
    :func:`tpqp.tasks._kernels.stack_rows`, runs the same operations, so
    both give the same bits); scaled by the largest ``|r_i|`` when the sum
    overflows or underflows, so that huge or tiny rates keep an accurate
    norm. A NaN or an infinite rate gives a NaN or an infinite norm.
    """
    total = 0.0
    for rate in rates:
        total += rate * rate
    if 1e-300 < total < 1e300:
        return math.sqrt(total)
    scale = 0.0
    for rate in rates:
        size = abs(rate)
        if size > scale:
            scale = size
    if not 0.0 < scale < math.inf:  # zero rates (sum 0), or a NaN or an infinite rate
        return total
    total = 0.0
    for rate in rates:
        ratio = rate / scale
        total += ratio * ratio
    return scale * math.sqrt(total)


def _positive(value: Any, what: str, owner: str, allow_inf: bool = False) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise TaskError(f"{owner}: {what} must be a number, got {value!r}") from None
    if math.isnan(number) or number <= 0.0 or (math.isinf(number) and not allow_inf):
        bound = "> 0" + ("" if allow_inf else " and finite")
        raise TaskError(f"{owner}: {what} must be {bound}, got {value!r}")
    return number


class Task(abc.ABC):
    """Base class of every task.

    Args:
        gain: gain ``lambda > 0`` of the reference rate [1/s].
        max_rate: maximum norm of the reference rate (units of ``x`` per
            second); None for no saturation.
        category: objective category; default the task's usual one.
        name: name used in levels and messages.

    Raises:
        TaskError: ``gain <= 0``, ``max_rate <= 0``, or a category that is not
            a :class:`Category`.

    Subclasses implement :meth:`_evaluate` (value and Jacobian together, since
    they share intermediate results) and, if they read frames or joints,
    :meth:`_bind` (resolve names and check sizes against a robot, once).
    """

    kind: ClassVar[Kind]
    default_category: ClassVar[Category]
    default_name: ClassVar[str] = "task"

    def __init__(
        self,
        *,
        gain: float = 1.0,
        max_rate: float | None = None,
        category: Category | str | None = None,
        name: str | None = None,
    ) -> None:
        self.name = str(name) if name is not None else self.default_name
        self.gain = _positive(gain, "gain", self._label())
        self.max_rate = (
            math.inf if max_rate is None else _positive(max_rate, "max_rate", self._label(), True)
        )
        if category is None:
            category = self.default_category
        try:
            self.category = Category(category)
        except ValueError:
            known = ", ".join(c.value for c in Category)
            raise TaskError(
                f"{self._label()}: unknown category {category!r}; expected one of {known}"
            ) from None
        self._bound_model: object | None = None

    # --- binding to a robot --------------------------------------------------

    def bind(self, robot: Robot) -> None:
        """Resolve frame names and check sizes against ``robot``'s model.

        Called automatically the first time the task meets a model, and by
        :class:`tpqp.tasks.PriorityStack` at construction when given a robot.

        Raises:
            TaskError: a parameter does not fit the robot (sizes, a vehicle
                task on a fixed-base arm, ...).
            tpqp.robots.ModelError: an unknown frame name.
        """
        self._bind(robot)
        self._bound_model = robot.model

    def _bind(self, robot: Robot) -> None:  # noqa: B027 - optional hook
        """Hook: resolve names and check sizes (default: nothing to do)."""

    def _ensure_bound(self, robot: Robot) -> None:
        if robot.model is not self._bound_model:
            self.bind(robot)

    def _require_vehicle(self, robot: Robot) -> None:
        if not getattr(robot, "has_vehicle", False):
            raise TaskError(
                f"{self._label()}: needs a vehicle, but robot {robot.name!r} has a fixed base"
            )

    # --- value and Jacobian ----------------------------------------------------

    @abc.abstractmethod
    def _evaluate(self, robot: Robot) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Value ``x`` shape (m,) and Jacobian ``J`` shape (m, n) at the robot's state."""

    def value(self, robot: Robot) -> NDArray[np.float64]:
        """Task value ``x(c)`` at the robot's state, shape (m,)."""
        self._ensure_bound(robot)
        return self._evaluate(robot)[0]

    def jacobian(self, robot: Robot) -> NDArray[np.float64]:
        """Jacobian ``dx/dydot`` at the robot's state, shape (m, n)."""
        self._ensure_bound(robot)
        return self._evaluate(robot)[1]

    # --- rows ------------------------------------------------------------------

    @abc.abstractmethod
    def _objective(self, x: _Vector) -> _Objective:
        """``(xdot, activation, lower, upper)`` for a value ``x``, before the transition."""

    def compute(self, robot: Robot, transition: float = 1.0) -> TaskRows:
        """Every field of the task's rows at the robot's state.

        Args:
            robot: a :class:`tpqp.robots.RobotModel` with its state set.
            transition: time-based transition activation ``a_p(t)`` in [0, 1],
                multiplied into the activation.

        Returns:
            The task's rows.

        Raises:
            TaskError: ``transition`` outside [0, 1], or the state makes the
                task undefined (the message says why).
        """
        if not 0.0 <= transition <= 1.0:
            raise TaskError(f"{self._label()}: transition activation {transition!r} not in [0, 1]")
        if robot.model is not self._bound_model:
            self.bind(robot)
        x, J = self._evaluate(robot)
        xdot, activation, lower, upper = self._objective(x)
        if transition != 1.0:
            activation = activation * transition
        # tuple.__new__ directly: the NamedTuple's own __new__ is a Python call around it
        return _new_rows(
            TaskRows, (self.name, self.kind, self.category, x, J, xdot, activation, lower, upper)
        )

    def reference_rate(self, robot: Robot) -> NDArray[np.float64]:
        """Reference rate ``xbar_dot`` at the robot's state, shape (m,)."""
        return self.compute(robot).xdot

    def activation(self, robot: Robot) -> NDArray[np.float64]:
        """Row activations at the robot's state (no transition), shape (m,)."""
        return self.compute(robot).activation

    def _saturate(self, xdot: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.max_rate < math.inf:
            norm = _rate_norm(xdot.tolist())  # a few rows: cheaper than a numpy reduction
            if norm > self.max_rate:
                xdot = xdot * (self.max_rate / norm)
        return xdot

    # --- printing ----------------------------------------------------------------

    @property
    def tag(self) -> str:
        """``[E|I, category]``: equality or inequality, and the objective category."""
        return f"[{self.kind.value}, {self.category.value}]"

    def _label(self) -> str:
        return f"task {self.name!r}"

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, {self.tag}, gain={self.gain:g})"


class EqualityTask(Task):
    """Objective ``x(c) = x_star``: reference rate ``gain (x_star - x)``, activation 1.

    Subclasses give ``x_star`` through :meth:`_target` (default: the
    ``target`` attribute, set by the subclass).
    """

    kind = Kind.EQUALITY
    target: NDArray[np.float64]

    def _target(self) -> NDArray[np.float64]:
        return self.target

    def _objective(self, x: _Vector) -> _Objective:
        xdot = self._saturate(self.gain * (self._target() - x))
        return xdot, _ones(x.shape[0]), xdot, xdot


class InequalityTask(Task):
    """Objective ``x >= minimum`` and/or ``x <= maximum``, row by row.

    Args:
        minimum: ``x_min``, scalar or shape (m,); None (or ``-inf`` entries)
            for no lower threshold.
        maximum: ``x_max``, scalar or shape (m,); None (or ``+inf``) for none.
        band: activation band width ``Delta > 0``, scalar or shape (m,).
        **kwargs: see :class:`Task`.

    For ``x >= x_min`` the activation is 1 at ``x <= x_min`` and 0 at
    ``x >= x_min + Delta``, and ``x_star = x_min + Delta``; symmetric for
    ``x <= x_max``. A row with both thresholds uses the one it is closer to;
    its two bands must not overlap (``x_max - x_min >= 2 Delta``). Where the
    activation is 0 the reference rate is 0 (it is ``gain (x_star - x)``
    elsewhere, continuous at the band edge, saturated as a whole).

    Raises:
        TaskError: ``band <= 0``, no threshold, NaN thresholds,
            ``minimum > maximum`` or overlapping bands.
    """

    kind = Kind.INEQUALITY

    def __init__(
        self,
        *,
        minimum: ArrayLike | None = None,
        maximum: ArrayLike | None = None,
        band: ArrayLike,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        self._minimum_spec = minimum
        self._maximum_spec = maximum
        self._band_spec = band
        try:
            band_arr = np.asarray(band, dtype=float)
        except (TypeError, ValueError):
            raise TaskError(f"{self._label()}: band must be numbers, got {band!r}") from None
        if band_arr.ndim > 1 or not (np.isfinite(band_arr).all() and (band_arr > 0).all()):
            raise TaskError(f"{self._label()}: band width must be finite and > 0, got {band!r}")
        self._m: int | None = None
        self._set_thresholds(None)

    def _set_thresholds(self, m: int | None) -> None:
        """Broadcast thresholds and band to ``m`` rows (None: only check what can be)."""
        shape = () if m is None else (m,)

        def broadcast(value: ArrayLike | None, fill: float, what: str) -> NDArray[np.float64]:
            try:
                arr = np.asarray(fill if value is None else value, dtype=float)
            except (TypeError, ValueError):
                raise TaskError(
                    f"{self._label()}: {what} must be numbers, got {value!r}"
                ) from None
            if np.isnan(arr).any():
                raise TaskError(f"{self._label()}: {what} has NaN entries: {value!r}")
            if m is None:
                return arr
            try:
                return np.broadcast_to(arr, shape).astype(float)
            except ValueError:
                raise TaskError(
                    f"{self._label()}: {what} must be a scalar or have shape ({m},); "
                    f"got shape {arr.shape}"
                ) from None

        minimum = broadcast(self._minimum_spec, -np.inf, "minimum")
        maximum = broadcast(self._maximum_spec, np.inf, "maximum")
        band = broadcast(self._band_spec, 1.0, "band")
        if m is None:
            if minimum.ndim == 0 and maximum.ndim == 0 and band.ndim == 0:
                self._check_thresholds(minimum, maximum, band)
            return
        self._check_thresholds(minimum, maximum, band)
        self._m = m
        self.minimum = minimum
        self.maximum = maximum
        self.band = band
        self._has_min = np.isfinite(minimum)
        self._has_max = np.isfinite(maximum)
        if not (self._has_min | self._has_max).all():
            row = int(np.flatnonzero(~(self._has_min | self._has_max))[0])
            raise TaskError(
                f"{self._label()}: row {row} has neither a minimum nor a maximum "
                "(give at least one threshold)"
            )
        self._both = self._has_min & self._has_max
        self._middle = np.where(self._both, 0.5 * (minimum + maximum), 0.0)
        self._star_min = np.where(self._has_min, minimum + band, 0.0)
        self._star_max = np.where(self._has_max, maximum - band, 0.0)
        self._minimum_finite = np.where(self._has_min, minimum, 0.0)
        self._maximum_finite = np.where(self._has_max, maximum, 0.0)
        if (self._has_min & ~self._has_max).all():
            self._mode = "min"
        elif (self._has_max & ~self._has_min).all():
            self._mode = "max"
        elif self._both.all():
            self._mode = "both"
        else:
            self._mode = "mixed"
        # per row, for _scalar_rows: which threshold rules it (0 the minimum, 1 the maximum,
        # 2 the nearer one), the thresholds, the band, the middle and both x_star
        self._row_constants = [
            (
                2 if has_min and has_max else (0 if has_min else 1),
                x_min,
                x_max,
                width,
                0.5 * (x_min + x_max),
                x_min + width,
                x_max - width,
            )
            for x_min, x_max, width, has_min, has_max in zip(
                minimum.tolist(),
                maximum.tolist(),
                band.tolist(),
                (minimum > -np.inf).tolist(),
                (maximum < np.inf).tolist(),
                strict=True,
            )
        ]
        self._no_lower = np.full(m, -np.inf)
        self._no_upper = np.full(m, np.inf)
        self._no_lower.flags.writeable = False
        self._no_upper.flags.writeable = False

    def _check_thresholds(self, minimum: _Vector, maximum: _Vector, band: _Vector) -> None:
        if (minimum == np.inf).any() or (maximum == -np.inf).any():
            raise TaskError(f"{self._label()}: minimum may not be +inf nor maximum -inf")
        if (minimum > maximum).any():
            raise TaskError(f"{self._label()}: minimum {minimum!r} is above maximum {maximum!r}")
        both = np.isfinite(minimum) & np.isfinite(maximum)
        if (both & (maximum - minimum < 2.0 * band)).any():
            raise TaskError(
                f"{self._label()}: the activation bands of the minimum and of the maximum "
                f"overlap: need maximum - minimum >= 2 band, got minimum {minimum!r}, "
                f"maximum {maximum!r}, band {band!r}"
            )

    def _check_rows(self, m: int) -> None:
        """Broadcast the thresholds to ``m`` rows (call from :meth:`_bind`)."""
        if self._m != m:
            self._set_thresholds(m)

    def bind(self, robot: Robot) -> None:  # noqa: D102 - same as Task.bind
        super().bind(robot)
        if self._m is None:
            x, _ = self._evaluate(robot)
            self._check_rows(x.shape[0])

    def _objective(self, x: _Vector) -> _Objective:
        if self._m is not None and self._m <= _SCALAR_ROWS and x.shape == (self._m,):
            rows = np.array(self._scalar_rows(x.tolist()))  # one array, four row views
            return rows[0], rows[1], rows[2], rows[3]
        return self._vector_rows(x)

    def _vector_rows(self, x: _Vector) -> _Objective:
        """:meth:`_objective` in numpy arrays, for any number of rows."""
        gain = self.gain
        if self._mode == "min":
            activation = _raised_cosine((x - self._minimum_finite) / self.band)
            x_star = self._star_min
        elif self._mode == "max":
            activation = _raised_cosine((self._maximum_finite - x) / self.band)
            x_star = self._star_max
        elif self._mode == "both":  # every row has both thresholds (joint limits)
            # ruled by the nearer threshold: x - x_min <= x_max - x exactly when x <= middle
            to_min = x - self._minimum_finite
            to_max = self._maximum_finite - x
            activation = _raised_cosine(np.minimum(to_min, to_max) / self.band)
            x_star = np.where(to_min <= to_max, self._star_min, self._star_max)
        else:
            below = np.where(self._both, x <= self._middle, self._has_min)  # ruled by the min
            activation = np.where(
                below,
                _raised_cosine((x - self._minimum_finite) / self.band),
                _raised_cosine((self._maximum_finite - x) / self.band),
            )
            x_star = np.where(below, self._star_min, self._star_max)
        xdot = self._saturate(np.where(activation > 0.0, gain * (x_star - x), 0.0))
        if self._mode == "max":
            lower = self._no_lower
        else:
            lower = np.minimum(gain * (self._minimum_finite - x), self.max_rate)
            if self._mode == "mixed":
                lower = np.where(self._has_min, lower, -np.inf)
        if self._mode == "min":
            upper = self._no_upper
        else:
            upper = np.maximum(gain * (self._maximum_finite - x), -self.max_rate)
            if self._mode == "mixed":
                upper = np.where(self._has_max, upper, np.inf)
        return xdot, activation, lower, upper

    def _scalar_rows(self, x: list[float]) -> tuple[list[float], ...]:
        """:meth:`_vector_rows` row by row in Python floats (fewer numpy calls: few rows).

        The same operations on the same numbers as the vector path, but for
        the cosine (``math.cos``, not ``np.cos``: they may differ in the last
        bit) and for one row, whose saturated rate is clamped to
        ``[-max_rate, max_rate]`` (the norm of one row).
        """
        gain, max_rate = self.gain, self.max_rate
        rates, activations, lowers, uppers = [], [], [], []
        cos, pi, inf = math.cos, math.pi, math.inf
        for value, (rule, x_min, x_max, band, middle, star_min, star_max) in zip(
            x, self._row_constants, strict=True
        ):
            if rule == 0 or (rule == 2 and value <= middle):  # ruled by the minimum
                s = min(max((value - x_min) / band, 0.0), 1.0)
                x_star = star_min
            else:
                s = min(max((x_max - value) / band, 0.0), 1.0)
                x_star = star_max
            a = 0.5 + 0.5 * cos(pi * s)
            rates.append(gain * (x_star - value) if a > 0.0 else 0.0)
            activations.append(a)
            lowers.append(min(gain * (x_min - value), max_rate) if rule != 1 else -inf)
            uppers.append(max(gain * (x_max - value), -max_rate) if rule != 0 else inf)
        if len(rates) == 1:
            rates[0] = max(-max_rate, min(max_rate, rates[0]))  # the norm of one row
        elif max_rate < math.inf:
            norm = _rate_norm(rates)
            if norm > max_rate:
                scale = max_rate / norm
                rates = [rate * scale for rate in rates]
        return rates, activations, lowers, uppers


class VelocityTask(Task):
    """Objective on ``ydot`` itself: ``J ydot = rate`` (e.g. ``v = 0``).

    There is no configuration error to close: the value is the displacement
    from the current configuration in the task's coordinates, zero by
    definition, and the reference rate is ``rate`` (default 0), saturated to
    ``max_rate``. ``gain`` is unused. Subclasses implement
    :meth:`_velocity_jacobian`.

    Args:
        rate: desired ``J ydot``, scalar or shape (m,); default 0.
        **kwargs: see :class:`Task`.

    Raises:
        TaskError: non-finite ``rate`` or a shape that does not fit the task.
    """

    kind = Kind.EQUALITY

    def __init__(self, *, rate: ArrayLike = 0.0, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        rate_arr = np.asarray(rate) if np.ndim(rate) == 0 else None
        if rate_arr is None:
            rate_arr = check_vector(rate, "rate", self._label(), error=TaskError)
        elif not isinstance(rate, (int, float, np.number)) or not np.isfinite(rate_arr):
            raise TaskError(f"{self._label()}: rate must be a finite number, got {rate!r}")
        rate_arr = rate_arr.astype(float)
        self._rate_spec = rate_arr
        self.rate: NDArray[np.float64] = rate_arr

    @abc.abstractmethod
    def _velocity_jacobian(self, robot: Robot) -> NDArray[np.float64]:
        """Selection Jacobian, shape (m, n)."""

    def bind(self, robot: Robot) -> None:  # noqa: D102 - same as Task.bind
        super().bind(robot)
        m = self._velocity_jacobian(robot).shape[0]
        try:
            self.rate = np.broadcast_to(self._rate_spec, (m,)).astype(float)
        except ValueError:
            raise TaskError(
                f"{self._label()}: rate must be a scalar or have shape ({m},); "
                f"got shape {self._rate_spec.shape}"
            ) from None

    def _evaluate(self, robot: Robot) -> tuple[_Vector, _Vector]:
        J = self._velocity_jacobian(robot)
        return np.zeros(J.shape[0]), J

    def _objective(self, x: _Vector) -> _Objective:
        xdot = self._saturate(self.rate)
        return xdot, _ones(x.shape[0]), xdot, xdot
