"""Actions and smooth transitions between them (activation ramps).

An action is the set of tasks active during a phase (e.g. "navigate", then
"grasp"). All tasks of all actions live in one priority stack; an
:class:`ActionManager` gives each task a time-based transition activation
``a_p(t)`` in [0, 1], multiplied into the task's activation. When the action
changes at ``t0``, every task ramps from the value it had at ``t0`` to 1 (it
belongs to the new action) or 0 (it does not) over ``duration`` seconds
along a smooth ramp (raised cosine or smoothstep): tasks are never cut on or
off, and a switch in the middle of a transition starts from where the
previous one was. Tasks of the stack that belong to no action are always
active (``a_p = 1``): typically the safety tasks and the closing level.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from .activation import RAMPS
from .exceptions import TaskError
from .task import Task

__all__ = ["Action", "ActionManager"]

_EXACT_ENDS = tuple(RAMPS.values())  # ramps known to map 0 -> 0.0 and 1 -> 1.0 exactly


class Action:
    """A named set of tasks.

    Args:
        name: the action's name.
        tasks: the tasks active during the action.

    Raises:
        TaskError: an item that is not a :class:`tpqp.tasks.Task`, or a duplicate.
    """

    def __init__(self, name: str, tasks: Iterable[Task]) -> None:
        self.name = str(name)
        self.tasks = tuple(tasks)
        for task in self.tasks:
            if not isinstance(task, Task):
                raise TaskError(
                    f"action {self.name!r}: {task!r} is a {type(task).__name__}, expected a Task"
                )
        if len({id(task) for task in self.tasks}) != len(self.tasks):
            raise TaskError(f"action {self.name!r} lists a task twice")

    def __contains__(self, task: object) -> bool:
        return any(task is other for other in self.tasks)

    def __repr__(self) -> str:
        return f"Action({self.name!r}, {[task.name for task in self.tasks]})"


class ActionManager:
    """Which action is running, and every task's transition activation ``a_p(t)``.

    Args:
        actions: the actions (distinct names).
        initial: name of the action running at ``start_time`` (fully active,
            no ramp).
        duration: ramp duration [s], > 0.
        ramp: ``"raised_cosine"`` (default), ``"smoothstep"``, or a callable
            mapping [0, 1] onto [0, 1] increasingly.
        start_time: time [s] of the initial action.

    Raises:
        TaskError: no action, duplicate names, unknown ``initial`` or
            ``ramp``, ``duration <= 0``.

    Example::

        manager = ActionManager([navigate, grasp], initial="navigate", duration=2.0)
        manager.switch("grasp", t=10.0)
        manager.transition_activation(tool_position, t=11.0)  # 0.5
    """

    def __init__(
        self,
        actions: Sequence[Action],
        *,
        initial: str,
        duration: float = 1.0,
        ramp: str | Callable[[float], float] = "raised_cosine",
        start_time: float = 0.0,
    ) -> None:
        if len(actions) == 0:
            raise TaskError("ActionManager: give at least one action")
        self.actions: dict[str, Action] = {}
        for action in actions:
            if not isinstance(action, Action):
                raise TaskError(f"ActionManager: {action!r} is not an Action")
            if action.name in self.actions:
                raise TaskError(f"ActionManager: two actions are named {action.name!r}")
            self.actions[action.name] = action
        self._check_name(initial)
        duration = float(duration)
        if not (math.isfinite(duration) and duration > 0.0):
            raise TaskError(
                f"ActionManager: duration must be finite and > 0 [s], got {duration!r} "
                "(tasks are never cut on and off)"
            )
        self.duration = duration
        self._ramp: Callable[[float], Any]
        if callable(ramp):
            self._ramp = ramp
        elif ramp in RAMPS:
            self._ramp = RAMPS[ramp]
        else:
            raise TaskError(f"ActionManager: unknown ramp {ramp!r}; known: {list(RAMPS)}")
        seen: dict[int, Task] = {}
        for action in actions:
            for task in action.tasks:
                seen.setdefault(id(task), task)
        self.tasks: tuple[Task, ...] = tuple(seen.values())
        self.current = initial
        self.switch_time = float(start_time)
        start = {id(t): (1.0 if t in self.actions[initial] else 0.0) for t in self.tasks}
        self._from = dict(start)
        self._to = dict(start)

    def _check_name(self, name: str) -> None:
        if name not in self.actions:
            raise TaskError(f"unknown action {name!r}; the actions are {list(self.actions)}")

    def _progress(self, t: float) -> float:
        s = min(max((t - self.switch_time) / self.duration, 0.0), 1.0)  # not np.clip: slow
        if (s == 0.0 or s == 1.0) and self._ramp in _EXACT_ENDS:
            return s  # before or after the ramp: the shipped ramps give 0 and 1 exactly
        return float(self._ramp(np.float64(s)))

    def switch(self, name: str, t: float) -> None:
        """Start the transition to action ``name`` at time ``t`` [s].

        Raises:
            TaskError: unknown action, non-finite ``t`` or ``t`` before the
                previous switch.
        """
        self._check_name(name)
        t = float(t)
        if not math.isfinite(t) or t < self.switch_time:
            raise TaskError(
                f"switch to {name!r} at t={t!r}: time must be finite and not before the "
                f"previous switch (t={self.switch_time!r})"
            )
        current = self.transition_activations(t)
        target = self.actions[name]
        self._from = {key: current[key] for key in self._from}
        self._to = {id(task): (1.0 if task in target else 0.0) for task in self.tasks}
        self.current = name
        self.switch_time = t

    def transition_activations(self, t: float) -> dict[int, float]:
        """``a_p(t)`` of every task of the actions, keyed by ``id(task)``."""
        s = self._progress(float(t))
        return {key: a0 + (self._to[key] - a0) * s for key, a0 in self._from.items()}

    def transition_activation(self, task: Task, t: float) -> float:
        """``a_p(t)`` of one task: 1 for a task in no action."""
        key = id(task)
        if key not in self._from:
            return 1.0
        s = self._progress(float(t))
        a0 = self._from[key]
        return a0 + (self._to[key] - a0) * s

    def in_transition(self, t: float) -> bool:
        """Whether a ramp is still running at ``t``."""
        return float(t) < self.switch_time + self.duration and self._from != self._to

    def __repr__(self) -> str:
        return (
            f"ActionManager(current={self.current!r}, actions={list(self.actions)}, "
            f"duration={self.duration:g})"
        )
