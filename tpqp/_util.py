"""Private helpers shared across tpqp's modules (not part of the public API).

One home for what several modules need: the validation of user input
(booleans, finite vectors, rotation matrices, counts), read-only arrays,
whether an optional module is installed, a distribution's version, and
quiet output. Each validator raises the tpqp exception the caller names,
with a message that names the field.

Nothing here imports an optional dependency: ``import tpqp`` stays light.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import importlib.util
import io
import os
import sys
from collections.abc import Iterator
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from .exceptions import ProblemError, TpqpError

__all__ = [
    "check_count",
    "check_flag",
    "check_regularization",
    "check_rotation",
    "check_vector",
    "dist_version",
    "module_available",
    "quiet",
    "readonly",
]

_MODULES: dict[str, bool] = {}
_Array = TypeVar("_Array", bound=np.ndarray)


def check_flag(value: Any, what: str, owner: str, error: type[TpqpError] = TpqpError) -> bool:
    """``value`` as a bool; ``error`` unless a bool or a numpy bool (``"no"`` or 1 refused).

    Args:
        value: the user's value.
        what: the field's name, e.g. ``"hard"``.
        owner: what the field belongs to (a level's or a task's label).
        error: the tpqp exception to raise.
    """
    if not isinstance(value, bool | np.bool_):
        raise error(
            f"{owner}: {what} must be True or False, got {value!r} ({type(value).__name__})"
        )
    return bool(value)


def check_vector(
    value: Any,
    what: str,
    owner: str,
    size: int | None = None,
    error: type[TpqpError] = TpqpError,
) -> NDArray[np.float64]:
    """``value`` as a finite float vector (of length ``size`` if given), else ``error``."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise error(f"{owner}: {what} must be numbers, got {value!r}") from None
    if arr.ndim != 1 or (size is not None and arr.shape[0] != size):
        want = f"({size},)" if size is not None else "(m,)"
        raise error(f"{owner}: {what} must have shape {want}, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        index = int(np.flatnonzero(~np.isfinite(arr))[0])
        number = float(arr[index])
        raise error(f"{owner}: {what}[{index}] is {number!r}, expected a finite number")
    return arr


def check_rotation(
    value: Any, what: str, owner: str, error: type[TpqpError] = TpqpError
) -> NDArray[np.float64]:
    """``value`` (a 3x3 matrix or anything with a ``rotation``, e.g. a ``pin.SE3``) as a rotation.

    Raises ``error`` unless ``R^T R = I`` to 1e-6 and ``det R > 0``.
    """
    rotation = getattr(value, "rotation", value)
    try:
        R = np.array(rotation, dtype=float)
    except (TypeError, ValueError):
        raise error(f"{owner}: {what} must be a 3x3 rotation matrix, got {value!r}") from None
    if R.shape != (3, 3) or not np.isfinite(R).all():
        raise error(f"{owner}: {what} must be a finite 3x3 rotation matrix, got {R!r}")
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0.0:
        raise error(f"{owner}: {what} is not a rotation matrix (R^T R != I or det < 0)")
    return R


def check_count(value: Any, name: str, minimum: int, error: type[TpqpError] = TpqpError) -> int:
    """``value`` as an int ``>= minimum``; ``error`` for a bool, a float or a smaller int."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise error(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_regularization(threshold: float, peak: float, eta: float = 0.0) -> None:
    """ProblemError unless ``reg_threshold > 0``, ``reg_max >= 0`` and ``eta >= 0``, all finite."""
    if not threshold > 0.0 or not np.isfinite(threshold):
        raise ProblemError(f"reg_threshold must be a finite number > 0, got {threshold!r}")
    if not peak >= 0.0 or not np.isfinite(peak):
        raise ProblemError(f"reg_max must be a finite number >= 0, got {peak!r}")
    if not eta >= 0.0 or not np.isfinite(eta):
        raise ProblemError(f"eta must be a finite number >= 0, got {eta!r}")


def readonly(array: _Array) -> _Array:
    """``array`` itself, marked read-only (shared state a caller must not change)."""
    array.flags.writeable = False
    return array


def module_available(module: str) -> bool:
    """Whether ``module`` can be imported, without importing it (cached per process)."""
    if module not in _MODULES:
        _MODULES[module] = importlib.util.find_spec(module) is not None
    return _MODULES[module]


def dist_version(dist: str, missing: str = "not installed") -> str:
    """The installed version of distribution ``dist``, or ``missing``."""
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return missing


@contextlib.contextmanager
def quiet(descriptor: bool = False) -> Iterator[None]:
    """Drop what is written to ``sys.stdout`` and ``sys.stderr`` meanwhile.

    For scripts and notebooks around a solver that prints its progress.
    Process-wide (it swaps the streams), so not for solves running in other
    threads: the backends silence their solvers themselves, thread by thread.

    Args:
        descriptor: also point file descriptor 1 at the null device, for
            what a solver prints from C (a banner, a polish note). Leave it
            False in a notebook kernel, whose output is not descriptor 1.
    """
    sink = io.StringIO()
    with contextlib.ExitStack() as stack:
        if descriptor:
            stack.enter_context(_null_descriptor(1))
        stack.enter_context(contextlib.redirect_stdout(sink))
        stack.enter_context(contextlib.redirect_stderr(sink))
        yield


@contextlib.contextmanager
def _null_descriptor(fd: int) -> Iterator[None]:
    sys.stdout.flush()
    saved = os.dup(fd)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)
