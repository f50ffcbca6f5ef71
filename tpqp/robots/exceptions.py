"""Exceptions raised by :mod:`tpqp.robots`.

All derive from :class:`tpqp.TpqpError`, so ``except tpqp.TpqpError`` catches
every error a robot model raises.
"""

from __future__ import annotations

import difflib

from ..exceptions import TpqpError

__all__ = ["ModelError", "FrameNotFound", "StateError", "MissingDependency"]


class ModelError(TpqpError):
    """The robot model is unusable (bad URDF, unsupported joint, wrong frame setup)."""


class FrameNotFound(ModelError):
    """A frame name is not in the model.

    Attributes:
        frame: the name that was asked for.
        model: the model's name.
    """

    def __init__(self, frame: str, model: str, known: list[str]) -> None:
        close = difflib.get_close_matches(frame, known, n=3)
        hint = f" (did you mean {', '.join(map(repr, close))}?)" if close else ""
        shown = ", ".join(repr(name) for name in known[:12])
        more = f" and {len(known) - 12} more" if len(known) > 12 else ""
        super().__init__(
            f"model {model!r} has no frame {frame!r}{hint}; its frames are {shown}{more}"
        )
        self.frame = frame
        self.model = model


class StateError(ModelError):
    """A state (vehicle pose, joint positions, velocity, time step) is malformed.

    The message names the field and the entry that is wrong.
    """


class MissingDependency(ModelError, ImportError):
    """An optional dependency is not installed; the message names the pip extra."""
