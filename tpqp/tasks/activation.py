r"""Activation functions of inequality objectives.

Inequality activation, for ``x >= x_min`` with band width ``Delta > 0``:

.. math::

    a(x) = \begin{cases}
        1 & x \le x_{min} \\
        \frac{1}{2}\left(1 + \cos\left(\pi \frac{x - x_{min}}{\Delta}\right)\right)
            & x_{min} < x < x_{min} + \Delta \\
        0 & x \ge x_{min} + \Delta
    \end{cases}

and its mirror image for ``x <= x_max`` (1 at and beyond ``x_max``, 0 below
``x_max - Delta``). The raised cosine is C^1 at both ends of the band and
monotone in between.

Transition ramps (action changes): increasing maps of ``[0, 1]`` onto
``[0, 1]``, flat at both ends, used for the time-based activation
``a_p(t)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .exceptions import TaskError

__all__ = [
    "greater_than_activation",
    "less_than_activation",
    "raised_cosine_ramp",
    "smoothstep_ramp",
    "RAMPS",
]


def _raised_cosine(s: NDArray[np.float64]) -> NDArray[np.float64]:
    """1 at s <= 0, 0 at s >= 1, raised cosine between."""
    # minimum/maximum rather than np.clip: same values (NaN included), a third of the cost
    return 0.5 + 0.5 * np.cos(np.pi * np.minimum(np.maximum(s, 0.0), 1.0))


def _check_band(band: ArrayLike) -> NDArray[np.float64]:
    band_arr = np.asarray(band, dtype=float)
    if not (np.isfinite(band_arr).all() and (band_arr > 0.0).all()):
        raise TaskError(f"activation band width must be finite and > 0, got {band!r}")
    return band_arr


def greater_than_activation(x: ArrayLike, minimum: ArrayLike, band: ArrayLike) -> NDArray:
    """Activation of the objective ``x >= minimum``.

    It is 1 at ``x <= minimum`` and 0 at ``x >= minimum + band``.

    Args:
        x: task value, shape (m,) (or broadcastable).
        minimum: threshold ``x_min``, same units as ``x``.
        band: band width ``Delta > 0``, same units.

    Returns:
        Activation in [0, 1], shape of the broadcast.

    Raises:
        TaskError: ``band <= 0`` or not finite.
    """
    band_arr = _check_band(band)
    return _raised_cosine((np.asarray(x, dtype=float) - minimum) / band_arr)


def less_than_activation(x: ArrayLike, maximum: ArrayLike, band: ArrayLike) -> NDArray:
    """Activation of the objective ``x <= maximum``.

    It is 1 at ``x >= maximum`` and 0 at ``x <= maximum - band``.

    Args:
        x: task value, shape (m,) (or broadcastable).
        maximum: threshold ``x_max``, same units as ``x``.
        band: band width ``Delta > 0``, same units.

    Returns:
        Activation in [0, 1], shape of the broadcast.

    Raises:
        TaskError: ``band <= 0`` or not finite.
    """
    band_arr = _check_band(band)
    return _raised_cosine((np.asarray(maximum, dtype=float) - x) / band_arr)


def raised_cosine_ramp(s: ArrayLike) -> NDArray[np.float64]:
    """``(1 - cos(pi s)) / 2`` on [0, 1], clamped outside: 0 -> 0, 1 -> 1, C^1."""
    return 1.0 - _raised_cosine(np.asarray(s, dtype=float))


def smoothstep_ramp(s: ArrayLike) -> NDArray[np.float64]:
    """``3 s^2 - 2 s^3`` on [0, 1], clamped outside: 0 -> 0, 1 -> 1, C^1."""
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


#: transition ramps by name
RAMPS = {"raised_cosine": raised_cosine_ramp, "smoothstep": smoothstep_ramp}
