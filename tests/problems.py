"""The shared problem factories, for tests that import them as ``problems``.

They live in :mod:`tpqp.problems`; this module re-exports them.
"""

from tpqp.problems import *  # noqa: F403
from tpqp.problems import __all__  # noqa: F401


def stacked_arrays(levels, order="C"):
    """``(J, V, slices)`` of ``levels`` stacked: J (M, n), V (4, M) rows xdot,
    activation, lower, upper, in memory ``order``, and each level's rows."""
    import numpy as np

    J = np.asarray(np.concatenate([lv.J for lv in levels]), order=order)
    fields = ("xdot", "activation", "lower", "upper")
    V = np.asarray(
        np.array([np.concatenate([getattr(lv, f) for lv in levels]) for f in fields]),
        order=order,
    )
    ends = np.cumsum([lv.m for lv in levels]).tolist()
    slices = [slice(a, b) for a, b in zip([0, *ends[:-1]], ends, strict=True)]
    return J, V, slices


def split_copy(levels):
    """The same levels from one ``split_levels`` call (fresh stacked arrays)."""
    from tpqp.level import split_levels

    J, V, _slices = stacked_arrays(levels)
    return split_levels(
        J, V, [lv.m for lv in levels], [lv.hard for lv in levels], [lv.name for lv in levels]
    )
