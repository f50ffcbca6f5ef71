"""Priority stack: ordered groups of tasks -> list of :class:`tpqp.Level`.

Building and solving stay separate (pink's ``build_ik`` / ``solve_ik``):
:meth:`PriorityStack.build` returns a :class:`StackProblem` holding the
levels, each task's rows and the build time; pass ``problem.levels`` to any
backend (``tpqp.solve(problem.levels, "icat")``). The tasks of one group are
stacked into one level, never mixed across levels.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import partial
from itertools import repeat
from operator import attrgetter, is_, itemgetter

import numpy as np

from .._util import check_flag
from ..level import Level, split_checked, split_levels
from .actions import ActionManager
from .exceptions import TaskError
from .robot import Robot
from .task import (
    _SCALAR_ROWS,
    EqualityTask,
    InequalityTask,
    Task,
    TaskRows,
    VelocityTask,
    _new_rows,
)

__all__ = ["PriorityGroup", "PriorityStack", "StackProblem"]

_FLOAT = np.dtype(np.float64)
_KERNELS = ("numba", "numpy")
#: (per task its J's shape and its vectors', per level its rows, hard flag and name,
#: structure): see PriorityStack._fast_levels
_Shapes = list[tuple[tuple[int, ...], tuple[int, ...]]]
_Layout = tuple[_Shapes, list[slice], list[bool], list[str], tuple[object, ...]]
#: how the compiled build reads a task's target: EqualityTask.target, VelocityTask.rate,
#: none (an InequalityTask: its thresholds, recorded once)
_TARGET, _RATE, _THRESHOLDS = 0, 1, 2
_binding_of = attrgetter("_bound_model", "gain", "max_rate")
_thresholds_of = attrgetter("_row_constants")
_shape_of = attrgetter("shape")
_group_key = attrgetter("tasks", "hard", "name")
_value_of, _jacobian_of = itemgetter(0), itemgetter(1)


class _Plan:
    """What :meth:`PriorityStack._compiled_levels` reads, recorded by :func:`_plan`.

    Attributes:
        entries: per task ``(task, J shape, x shape, source, thresholds,
            gain, max_rate)``, as recorded (a change drops the plan).
        row_constants: the rows' constants of
            :func:`tpqp.tasks._kernels.stack_rows`, shape (7, M).
        segments: the tasks' segments of ``stack_rows``, shape (T, 6).
        ones: T ones (the transition activations of a stack without actions).
        tasks, J_shapes, x_shapes: the same per task, as lists: the build
            checks each of them in one C-level pass.
        bindings: per task ``(model, gain, max_rate)`` as recorded (the
            model set by :meth:`PriorityStack._levels`), compared as tuples
            (identity first, then equality: an equal gain gives the same
            rows).
        sourced: per equality or velocity task, in stack order, the getter of
            its target or rate and the task; target_shapes their shapes.
        bounded, thresholds: the inequality tasks and their recorded
            thresholds (``_row_constants``, compared by identity).
        ids: ``id`` of every task (the keys of the transition activations).
        model, groups: the robot's model and, per group, ``(tasks, hard,
            name)`` (set by :meth:`PriorityStack._levels`).
    """

    __slots__ = (
        "entries",
        "row_constants",
        "segments",
        "ones",
        "tasks",
        "bindings",
        "J_shapes",
        "x_shapes",
        "sourced",
        "target_shapes",
        "bounded",
        "thresholds",
        "ids",
        "model",
        "groups",
    )

    def __init__(
        self,
        entries: list[tuple[Task, tuple[int, ...], tuple[int, ...], int, object, float, float]],
        row_constants: np.ndarray,
        segments: np.ndarray,
    ) -> None:
        self.entries = entries
        self.row_constants = row_constants
        self.segments = segments
        self.ones = np.ones(len(entries))
        self.tasks = [entry[0] for entry in entries]
        self.J_shapes = [entry[1] for entry in entries]
        self.x_shapes = [entry[2] for entry in entries]
        self.bindings: list[tuple[object, float, float]] = []
        getters = {_TARGET: attrgetter("target"), _RATE: attrgetter("rate")}
        self.sourced = [(getters[e[3]], e[0]) for e in entries if e[3] != _THRESHOLDS]
        self.target_shapes = [e[2] for e in entries if e[3] != _THRESHOLDS]
        self.bounded = [e[0] for e in entries if e[3] == _THRESHOLDS]
        self.thresholds = [e[4] for e in entries if e[3] == _THRESHOLDS]
        self.ids = [id(task) for task in self.tasks]
        self.model: object = None
        self.groups: list[tuple[object, ...]] = []


class PriorityGroup:
    """Tasks of one priority level.

    Args:
        tasks: the tasks, stacked in this order.
        name: the level's name (default: the task names joined by " + ").
        hard: the level's rows are hard constraints for the QP backends.

    Raises:
        TaskError: empty group or an item that is not a Task.
    """

    def __init__(self, tasks: Iterable[Task], name: str | None = None, hard: bool = False):
        self.tasks = tuple(tasks)
        if not self.tasks:
            raise TaskError(f"priority group {name!r} is empty")
        for task in self.tasks:
            if not isinstance(task, Task):
                raise TaskError(
                    f"priority group {name!r}: {task!r} is a {type(task).__name__}, "
                    "expected a tpqp.tasks.Task"
                )
        self.name = name if name is not None else " + ".join(task.name for task in self.tasks)
        self.hard = check_flag(hard, "hard", f"priority group {self.name!r}", error=TaskError)

    def __iter__(self) -> Iterator[Task]:
        return iter(self.tasks)

    def __repr__(self) -> str:
        tags = ", ".join(f"{task.name} {task.tag}" for task in self.tasks)
        return f"PriorityGroup({self.name!r}: {tags}{', hard' if self.hard else ''})"


@dataclass(frozen=True, init=False)
class StackProblem:
    """The levels one state produced (the output of :meth:`PriorityStack.build`).

    Args:
        levels: see Attributes.
        rows: the rows, or a function of no arguments that makes them (called
            on the first read of :attr:`rows`: a control loop that only
            solves the levels never pays for them).
        build_time: see Attributes.
        t: see Attributes.

    Attributes:
        levels: one :class:`tpqp.Level` per group, highest priority first.
        rows: per level, the :class:`tpqp.tasks.TaskRows` of its tasks.
        build_time: wall time of the build [s] (tasks and levels; the
            kinematics were computed when the state was set).
        t: the time the transition activations were read at, or None.
    """

    levels: list[Level]
    build_time: float
    t: float | None
    _rows: list[list[TaskRows]] | Callable[[], list[list[TaskRows]]] = field(
        repr=False, compare=False
    )

    def __init__(
        self,
        levels: list[Level],
        rows: list[list[TaskRows]] | Callable[[], list[list[TaskRows]]],
        build_time: float,
        t: float | None = None,
    ) -> None:
        setattr_ = object.__setattr__  # frozen: the dataclass's own __init__ does the same
        setattr_(self, "levels", levels)
        setattr_(self, "_rows", rows)
        setattr_(self, "build_time", build_time)
        setattr_(self, "t", t)

    @property
    def rows(self) -> list[list[TaskRows]]:
        """Per level, the :class:`tpqp.tasks.TaskRows` of its tasks (made on first read)."""
        rows = self._rows
        if callable(rows):
            rows = rows()
            object.__setattr__(self, "_rows", rows)
        return rows

    def describe(self) -> str:
        """A table of levels and tasks: rows, activation range, kind and category."""
        lines = []
        for k, (level, rows) in enumerate(zip(self.levels, self.rows, strict=True)):
            hard = ", hard" if level.hard else ""
            lines.append(f"level {k}: {level.name} ({level.m} rows{hard})")
            for r in rows:
                a = r.activation
                lines.append(
                    f"    {r.task:<24} [{r.kind.value}, {r.category.value}] m={r.m} "
                    f"activation {a.min():.3g}..{a.max():.3g}"
                )
        return "\n".join(lines)


class PriorityStack:
    """Ordered groups of tasks, highest priority first.

    Args:
        groups: each item a :class:`PriorityGroup`, a sequence of tasks (one
            group) or a single task (a group of one).
        actions: an :class:`ActionManager` whose transition activations
            multiply the tasks' activations (tasks in no action: 1).
        robot: if given, every task is bound to it now, so that a bad frame
            name or size fails here rather than at the first build.
        kernel: ``"numba"`` (default): the builds after the first compute
            the rates, activations and bounds of every task's rows and check
            the stacked values in one compiled pass
            (:func:`tpqp.tasks._kernels.stack_rows`, loaded on the second
            build), for the tasks whose rows are those of
            :class:`EqualityTask`, :class:`VelocityTask` or (up to 8 rows)
            :class:`InequalityTask`; a stack with another task takes the
            numpy path. ``"numpy"``: each task's :meth:`Task.compute` and a
            vectorized check, the reference. Both give the same bits and
            raise the same errors.

    Raises:
        TaskError: no group, a task in two groups, an action task missing
            from the stack, an unknown ``kernel``, or (with ``robot``) a task
            that does not fit it.
        tpqp.robots.ModelError: (with ``robot``) an unknown frame name.
    """

    def __init__(
        self,
        groups: Sequence[PriorityGroup | Sequence[Task] | Task],
        *,
        actions: ActionManager | None = None,
        robot: Robot | None = None,
        kernel: str = "numba",
    ) -> None:
        if kernel not in _KERNELS:
            raise TaskError(
                f"PriorityStack: kernel must be one of {list(_KERNELS)}, got {kernel!r}"
            )
        self.kernel = kernel
        self._rows_valid: Callable[[np.ndarray, np.ndarray], bool] | None = None
        self._stack_rows: Callable[..., bool] | None = None
        if isinstance(groups, (Task, PriorityGroup)) or len(groups) == 0:
            raise TaskError("PriorityStack needs a sequence of groups (at least one)")
        self.groups: list[PriorityGroup] = []
        for item in groups:
            if isinstance(item, PriorityGroup):
                self.groups.append(item)
            elif isinstance(item, Task):
                self.groups.append(PriorityGroup([item]))
            else:
                self.groups.append(PriorityGroup(item))
        seen: set[int] = set()
        for group in self.groups:
            for task in group.tasks:
                if id(task) in seen:
                    raise TaskError(f"task {task.name!r} appears in two priority groups")
                seen.add(id(task))
        if actions is not None:
            if not isinstance(actions, ActionManager):
                raise TaskError(f"actions must be an ActionManager, got {type(actions).__name__}")
            for task in actions.tasks:
                if id(task) not in seen:
                    raise TaskError(
                        f"task {task.name!r} of the actions is not in the priority stack"
                    )
        self.actions = actions
        self._layout: _Layout | None = None
        self._plan: _Plan | None = None
        if robot is not None:
            self.bind(robot)

    @property
    def tasks(self) -> list[Task]:
        """Every task, in priority order."""
        return [task for group in self.groups for task in group.tasks]

    def bind(self, robot: Robot) -> None:
        """Bind every task to ``robot`` (resolve frames, check sizes)."""
        for task in self.tasks:
            task.bind(robot)

    def build(self, robot: Robot, t: float | None = None) -> StackProblem:
        """Levels for the robot's current state.

        Args:
            robot: a :class:`tpqp.robots.RobotModel` with its state set.
            t: time [s] for the action transitions (required with actions).

        The first build, and every build after a change of structure (the
        robot's model, the groups, a hard flag or name, a task's row count),
        validates everything and records the layout of the stacked rows;
        the builds in between reuse it and check only the new data (each
        task's shapes, and the values once for all levels).

        Returns:
            The levels, the rows of every task and the build time. The levels
            own their arrays: a later build never changes them (keep them,
            e.g. in a :class:`tpqp.Solution`, as long as needed).

        Raises:
            TaskError: actions without ``t``, or a task undefined at this state.
            tpqp.ProblemError: rows that make an invalid level (the message
                names the level, the row and the field).
        """
        start = time.perf_counter()
        if self.actions is not None:
            if t is None:
                raise TaskError("this stack has actions: give the time t to build(robot, t)")
            transitions = self.actions.transition_activations(t)
        else:
            transitions = {}
        plan = self._plan
        if plan is not None:
            built = self._compiled_levels(plan, robot, transitions)
            if built is not None:
                return StackProblem(built[0], built[1], time.perf_counter() - start, t)
        all_rows: list[list[TaskRows]] = []
        flat: list[TaskRows] = []
        for group in self.groups:
            rows = [task.compute(robot, transitions.get(id(task), 1.0)) for task in group.tasks]
            all_rows.append(rows)
            flat.extend(rows)
        layout = self._layout
        levels = None if layout is None else self._fast_levels(layout, robot, flat)
        if levels is None:
            levels = self._levels(flat, all_rows, robot)
        return StackProblem(levels, all_rows, time.perf_counter() - start, t)

    def _structure(self, robot: Robot) -> tuple[object, ...]:
        """What the layout of the stacked rows depends on, beyond each task's rows.

        The robot's model, and per group its tasks, hard flag and name.
        """
        return (robot.model, *[(g.tasks, g.hard, g.name) for g in self.groups])

    def _fast_levels(
        self, layout: _Layout, robot: Robot, flat: list[TaskRows]
    ) -> list[Level] | None:
        """The levels through the layout of the previous build, or None if it does not apply.

        The layout (each task's shapes, each level's rows, hard flag and
        name, what they depend on) is recorded by :meth:`_levels`, the full
        path, at the first build and whenever the structure changes: another
        model; a group added, removed or changed, its hard flag or name; a
        task's row count; rows that do not stack. When the rows fit it, they
        are stacked into two new arrays with one call each, the shapes
        checked per task (cheap: a task may change its rows at any step) and
        the values, what is new, by :func:`tpqp.level.split_checked`'s one
        vectorized test.

        Nothing is written in place: the levels of a build stay valid after
        the next build. A :class:`tpqp.Solution` keeps its levels (for its
        residual report) and the transition handling of the QP backends
        compares a level's activations with the previous step's: levels
        refreshed in place would change under both. New arrays cost two
        allocations per step.
        """
        shapes, slices, hard, names, structure = layout
        if self._structure(robot) != structure:
            return None
        try:
            for r, (J_shape, rows) in zip(flat, shapes, strict=True):
                # stacked, vectors of other lengths could still add up to the right total
                # and shift the rows of the tasks after them: every task checked
                if not (
                    r.J.shape == J_shape
                    and r.xdot.shape == rows
                    and r.activation.shape == rows
                    and r.lower.shape == rows
                    and r.upper.shape == rows
                ):
                    return None
            J = np.concatenate([r.J for r in flat], axis=0)
            V = np.concatenate(
                [r.xdot for r in flat]
                + [r.activation for r in flat]
                + [r.lower for r in flat]
                + [r.upper for r in flat]
            ).reshape(4, J.shape[0])
        except (AttributeError, TypeError, ValueError):
            return None  # rows that do not stack: the full path says why
        if J.dtype != _FLOAT or V.dtype != _FLOAT:
            return None
        # the values are new: checked in one compiled pass, or by split_checked (one
        # vectorized test), which on a bad value raises the constructor's message for the
        # first bad level, as the full path
        valid = False
        if self.kernel == "numba":
            if self._rows_valid is None:
                from ._kernels import rows_valid  # numba: on first use only

                self._rows_valid = rows_valid
            valid = self._rows_valid(J, V)
        return split_checked(J, V, slices, hard, names, values_checked=valid)

    def _levels(
        self, flat: list[TaskRows], all_rows: list[list[TaskRows]], robot: Robot
    ) -> list[Level]:
        """One level per group, from every task's rows stacked once and validated once.

        The Jacobians are stacked into one (M, n) array and the four row
        vectors into one (4, M) array; each level's fields are views of them
        (:func:`tpqp.level.split_levels`). A task whose rows do not fit (a
        Jacobian of the wrong width, vectors of the wrong length) gets the
        constructor's full validation, which names the level and the field.
        On success, the layout is recorded for :meth:`_fast_levels`.
        """
        groups = self.groups
        self._layout = None
        self._plan = None
        try:
            if not _rows_aligned(flat):
                raise ValueError("rows of different lengths")
            J = np.concatenate([r.J for r in flat], axis=0)
            V = np.concatenate(
                [r.xdot for r in flat]
                + [r.activation for r in flat]
                + [r.lower for r in flat]
                + [r.upper for r in flat]
            ).reshape(4, J.shape[0])
            if J.dtype != np.float64 or V.dtype != np.float64:
                raise ValueError("not float64")
        except (ValueError, AttributeError):  # rows that do not stack: each level says why
            return [_level(rows, group) for rows, group in zip(all_rows, groups, strict=True)]
        sizes = [sum(r.J.shape[0] for r in rows) for rows in all_rows]
        hard = [group.hard for group in groups]
        names = [str(group.name) for group in groups]
        levels = split_levels(J, V, sizes, hard, names)
        slices = []
        first = 0
        for size in sizes:
            slices.append(slice(first, first + size))
            first += size
        shapes = [(r.J.shape, r.J.shape[:1]) for r in flat]
        self._layout = (shapes, slices, hard, names, self._structure(robot))
        if self.kernel == "numba":
            plan = self._plan = _plan(self.tasks, shapes)
            if plan is not None:
                plan.model = robot.model
                plan.groups = list(map(_group_key, groups))
                plan.bindings = [(robot.model, e[5], e[6]) for e in plan.entries]
        return levels

    def _compiled_levels(
        self, plan: _Plan, robot: Robot, transitions: dict[int, float]
    ) -> tuple[list[Level], Callable[[], list[list[TaskRows]]]] | None:
        """The levels and a maker of their rows in one compiled pass, or None if it cannot.

        The plan (:func:`_plan`) is recorded with the layout by the full
        path, for a stack whose every task has the rows of
        :class:`EqualityTask`, :class:`VelocityTask` or :class:`InequalityTask`
        (up to 8 rows). Per task, in Python: its value and Jacobian
        (``_evaluate``), their shapes checked as in :meth:`_fast_levels`, and
        its target or rate (read at every build: a new goal applies at once);
        then the stacked values, the recorded constants and the transition
        activations go through :func:`tpqp.tasks._kernels.stack_rows`, which
        computes every rate, activation and bound as ``Task.compute`` does
        (the same bits) and checks the values, and
        :func:`tpqp.level.split_checked` makes the levels. Anything the plan
        does not cover (a structure change, a task unbound or rebound, a new
        gain, ``max_rate`` or thresholds, another shape, a transition outside
        [0, 1]) drops the plan and the layout and returns None: the full
        path then handles it, raises its errors and records them again.
        """
        layout = self._layout
        model = robot.model
        tasks = plan.tasks
        # every check a C-level pass over the tasks (identity tests, list comparisons)
        if (
            layout is None
            or model is not plan.model
            or list(map(_group_key, self.groups)) != plan.groups
            or list(map(_binding_of, tasks)) != plan.bindings
        ):
            return self._drop_plan()
        pairs = [task._evaluate(robot) for task in tasks]
        values: list[np.ndarray] = list(map(_value_of, pairs))
        jacobians: list[np.ndarray] = list(map(_jacobian_of, pairs))
        # targets and rates read at every build: a new goal applies at once
        targets = [get(task) for get, task in plan.sourced]
        if (
            list(map(_shape_of, jacobians)) != plan.J_shapes
            or list(map(_shape_of, values)) != plan.x_shapes
            or list(map(_shape_of, targets)) != plan.target_shapes
            or not all(map(is_, map(_thresholds_of, plan.bounded), plan.thresholds))
        ):
            return self._drop_plan()
        if transitions:
            weights = list(map(transitions.get, plan.ids, repeat(1.0)))
            for weight in weights:  # Python floats: cheaper than numpy reductions here
                if not 0.0 <= weight <= 1.0:  # NaN fails too
                    return self._drop_plan()  # Task.compute names the task
            activations = np.array(weights, dtype=float)
        else:
            activations = plan.ones
        try:
            J = np.concatenate(jacobians, axis=0)
            X = np.concatenate(values + targets)
        except (TypeError, ValueError):
            return self._drop_plan()
        if J.dtype != _FLOAT or X.dtype != _FLOAT:
            return self._drop_plan()
        V = np.empty((4, J.shape[0]))
        kernel = self._stack_rows
        if kernel is None:
            from ._kernels import stack_rows  # numba: on first use only

            kernel = self._stack_rows = stack_rows
        valid = kernel(J, X, plan.row_constants, plan.segments, activations, V)
        _, slices, hard, names, _ = layout
        levels = split_checked(J, V, slices, hard, names, values_checked=valid)
        return levels, partial(_task_rows, layout[4], values, jacobians, V)

    def _drop_plan(self) -> tuple[list[Level], Callable[[], list[list[TaskRows]]]] | None:
        """Forget the layout and the plan (the next full path records them again): None."""
        self._layout = None
        self._plan = None
        return None

    def __repr__(self) -> str:
        inner = "\n    ".join(repr(group) for group in self.groups)
        return f"PriorityStack(\n    {inner}\n)"


def _task_rows(
    structure: tuple[object, ...],
    values: list[np.ndarray],
    jacobians: list[np.ndarray],
    V: np.ndarray,
) -> list[list[TaskRows]]:
    """The rows of a compiled build (:class:`StackProblem` makes them on first read).

    Args:
        structure: the stack's structure at the build (``_structure``: the
            model, then per group its tasks, hard flag and name).
        values: each task's value, in stack order.
        jacobians: each task's Jacobian.
        V: the stacked ``(xdot, activation, lower, upper)``, read-only.
    """
    xdot, activation, lower, upper = V
    all_rows: list[list[TaskRows]] = []
    k = stop = 0
    for group in structure[1:]:
        rows = []
        for task in group[0]:  # type: ignore[index]
            first = stop
            stop = first + values[k].shape[0]
            rows.append(
                _new_rows(
                    TaskRows,
                    (
                        task.name,
                        task.kind,
                        task.category,
                        values[k],
                        jacobians[k],
                        xdot[first:stop],
                        activation[first:stop],
                        lower[first:stop],
                        upper[first:stop],
                    ),
                )
            )
            k += 1
        all_rows.append(rows)
    return all_rows


def _plan(tasks: list[Task], shapes: _Shapes) -> _Plan | None:
    """What :meth:`PriorityStack._compiled_levels` needs, or None if a task is not covered.

    Covered: a task whose rows are computed by the base classes' own
    methods (``compute``, ``_saturate`` and ``_objective``, with
    ``EqualityTask._target`` or ``InequalityTask._scalar_rows``, i.e. up to
    8 inequality rows): :func:`tpqp.tasks._kernels.stack_rows` runs the
    same operations. A subclass that overrides any of them keeps its own
    rows, through the numpy path.

    Returns:
        The :class:`_Plan`: per task ``(task, J shape, x shape, source,
        thresholds, gain, max_rate)`` (the last three as recorded: a change
        drops the plan); the rows' constants, shape (7, M), and the tasks'
        segments, shape (T, 6), of :func:`tpqp.tasks._kernels.stack_rows`.
    """
    from ._kernels import RULE_MAXIMUM, RULE_MINIMUM, RULE_NEARER, RULE_RATE, RULE_TARGET

    entries: list[tuple[Task, tuple[int, ...], tuple[int, ...], int, object, float, float]] = []
    constants: list[list[float]] = []
    segments: list[tuple[float, ...]] = []
    first = 0
    offset = sum(x_shape[0] for _, x_shape in shapes)  # targets follow the values in X
    rules = (RULE_MINIMUM, RULE_MAXIMUM, RULE_NEARER)  # by InequalityTask's rule 0, 1, 2
    for task, (J_shape, x_shape) in zip(tasks, shapes, strict=True):
        cls = type(task)
        m = x_shape[0]
        if cls.compute is not Task.compute or cls._saturate is not Task._saturate:
            return None
        recorded: object = None
        clamp = 0
        target = -1
        if isinstance(task, EqualityTask) and cls._objective is EqualityTask._objective:
            if getattr(cls, "_target", None) is not EqualityTask._target:
                return None
            source, target = _TARGET, offset
            constants.extend([float(RULE_TARGET)] + [0.0] * 6 for _ in range(m))
        elif isinstance(task, VelocityTask) and cls._objective is VelocityTask._objective:
            source, target = _RATE, offset
            constants.extend([float(RULE_RATE)] + [0.0] * 6 for _ in range(m))
        elif (
            isinstance(task, InequalityTask)
            and cls._objective is InequalityTask._objective
            and getattr(cls, "_scalar_rows", None) is InequalityTask._scalar_rows
            and task._m == m
            and m <= _SCALAR_ROWS
        ):
            source = _THRESHOLDS
            recorded = task._row_constants
            constants.extend(
                [float(rules[rule]), *map(float, rest)] for rule, *rest in task._row_constants
            )
            clamp = int(m == 1)
        else:
            return None
        if target >= 0:
            offset += m
        entries.append((task, J_shape, x_shape, source, recorded, task.gain, task.max_rate))
        segments.append((first, first + m, clamp, target, task.gain, task.max_rate))
        first += m
    row_constants = np.array(constants, dtype=float).reshape(first, 7).T.copy()
    table = np.array(segments, dtype=float).reshape(-1, 6)
    return _Plan(entries, row_constants, table)


def _rows_aligned(flat: list[TaskRows]) -> bool:
    """Every task's four vectors have shape (m,), m its Jacobian's rows.

    Stacked, vectors of other lengths could still add up to the right total
    and shift the rows of the tasks after them.
    """
    for r in flat:
        shape = r.J.shape[:1]
        if not (
            r.xdot.shape == shape
            and r.activation.shape == shape
            and r.lower.shape == shape
            and r.upper.shape == shape
        ):
            return False
    return True


def _level(rows: list[TaskRows], group: PriorityGroup) -> Level:
    """The level of one group, through the constructor (full validation)."""
    return Level(
        np.concatenate([r.J for r in rows], axis=0),
        np.concatenate([r.xdot for r in rows]),
        np.concatenate([r.activation for r in rows]),
        np.concatenate([r.lower for r in rows]),
        np.concatenate([r.upper for r in rows]),
        group.hard,
        group.name,
    )
