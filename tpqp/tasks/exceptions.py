"""Exceptions raised by :mod:`tpqp.tasks`."""

from __future__ import annotations

from ..exceptions import TpqpError

__all__ = ["TaskError"]


class TaskError(TpqpError):
    """A task, a priority stack or an action is malformed.

    The message names the task and the parameter that is wrong. Errors about
    the robot itself (unknown frame, bad state) are
    :class:`tpqp.robots.ModelError`; both derive from :class:`tpqp.TpqpError`.
    """
