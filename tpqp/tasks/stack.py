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

import numpy as np

from .._util import check_flag
from ..level import Level, split_checked, split_levels
from .actions import ActionManager
from .exceptions import TaskError
from .robot import Robot
from .task import Task, TaskRows

__all__ = ["PriorityGroup", "PriorityStack", "StackProblem"]

_FLOAT = np.dtype(np.float64)
_KERNELS = ("numba", "numpy")
#: (per task its J's shape and its vectors', per level its rows, hard flag and name,
#: structure): see PriorityStack._fast_levels
_Shapes = list[tuple[tuple[int, ...], tuple[int, ...]]]
_Layout = tuple[_Shapes, list[slice], list[bool], list[str], tuple[object, ...]]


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


@dataclass(frozen=True)
class StackProblem:
    """The levels one state produced (the output of :meth:`PriorityStack.build`).

    Attributes:
        levels: one :class:`tpqp.Level` per group, highest priority first.
        rows: per level, the :class:`tpqp.tasks.TaskRows` of its tasks.
        build_time: wall time of the build [s] (tasks and levels; the
            kinematics were computed when the state was set).
        t: the time the transition activations were read at, or None.
    """

    levels: list[Level]
    rows: list[list[TaskRows]] = field(repr=False)
    build_time: float
    t: float | None = None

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
        kernel: ``"numba"`` (default): the builds after the first check the
            values of the stacked rows in one compiled pass
            (:func:`tpqp.tasks._kernels.rows_valid`, loaded on the second
            build); ``"numpy"``: with numpy reductions, the reference. Both
            apply the same rules and raise the same errors.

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
        return levels

    def __repr__(self) -> str:
        inner = "\n    ".join(repr(group) for group in self.groups)
        return f"PriorityStack(\n    {inner}\n)"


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
