r"""Continuous task transitions for the hierarchical-QP cascade (option ``transitions``).

The strict cascade (``transitions="strict"``, the default) enforces a row fully
from its first non-zero activation and drops it at activation 0, so its
command jumps when a task enters or leaves. ``transitions="continuous"``
follows the *intermediate desired value* approach (J. Lee, N. Mansard,
J. Park, "Intermediate Desired Value Approach for Task Transition of Robots
in Kinematic Control", IEEE T-RO 28(6), 2012; cast in a QP hierarchy by
S. Kim, K. Jang, S. Park et al., "Continuous task transition approach for
robot controller based on hierarchical quadratic programming", IEEE RA-L
4(2), 2019): a row in transition (activation ``0 < a < 1``) is not given its
reference but a blend of it with what the rest of the hierarchy would do
without it.

Per control step:

1. Find the ramping rows: rows of the non-hard levels with ``0 < a < 1`` and
   a finite bound. None: the strict cascade, unchanged. A ramping row is
   *leaving* when its activation fell since the previous call (the backend
   remembers the activations of each level), *entering* otherwise.
2. The reference of an entering row is the hierarchy without the entering
   rows (leaving rows as given): ``ydot_w``; of a leaving row, the hierarchy
   without the leaving rows (entering rows as given). Per ramping row
   ``p = J ydot_w``. Two references, so that rows entering while others
   leave (an action switch) each blend against what the hierarchy does at
   the end they come from or go to: at the start of a switch the entering
   rows ask for what the old action does, at its end the leaving rows ask
   for what the new action does.
3. Replace each ramping row's bounds and solve again, strictly:

   .. math::

       \text{equality row: } l' = u' = a\, \bar{\dot x} + (1 - a)\, p

       \text{inequality row: } l' = a\, l + (1 - a) \min(l, p),\quad
       u' = a\, u + (1 - a) \max(u, p)

   (an infinite bound stays infinite), with activation 1 on those rows.

At ``a = 1`` a row is its strict self; as ``a -> 0`` it demands exactly what
the hierarchy without it does, so the answer tends to ``ydot_w`` (a point
that satisfies every level of the restricted problem optimally is its
lexicographic minimum-norm solution); in between the command moves
continuously with ``a``. An inequality row that ``ydot_w`` already
satisfies keeps its bounds. Hard levels are constraints and are never
blended.

What it gives up: while a row ramps, the answer is the lexicographic optimum
of the *blended* problem, not of the given one; :func:`tpqp.certify` against
the given levels reports the difference (the blended levels are in
``extras["transitions"]["levels"]``). It costs up to two extra cascades per
step during a ramp, none otherwise. The activation memory belongs to the
backend instance (a :class:`tpqp.Solver` kept across a run): the first call
of a new run, or a level whose name or size changed, counts its ramping rows
as entering.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..level import Level
from ..solution import Solution

__all__ = [
    "TRANSITIONS",
    "blend_levels",
    "leaving_rows",
    "ramping_rows",
    "solve_continuous",
    "without_rows",
]

#: values of the ``transitions`` option of the ``hqp-*`` backends
TRANSITIONS = ("strict", "continuous")


def ramping_rows(levels: Sequence[Level]) -> list[np.ndarray]:
    """Per level, the rows in transition: ``0 < a < 1``, a finite bound, level not hard."""
    out = []
    for level in levels:
        a = level.activation
        rows = (a > 0.0) & (a < 1.0) & (np.isfinite(level.lower) | np.isfinite(level.upper))
        out.append(rows & (not level.hard))
    return out


def without_rows(levels: Sequence[Level], ramping: Sequence[np.ndarray]) -> list[Level]:
    """``levels`` with the ramping rows switched off (activation 0)."""
    out = []
    for level, rows in zip(levels, ramping, strict=True):
        if not rows.any():
            out.append(level)
            continue
        a = np.array(level.activation)
        a[rows] = 0.0
        out.append(Level(level.J, level.xdot, a, level.lower, level.upper, level.hard, level.name))
    return out


def blend_levels(
    levels: Sequence[Level], ramping: Sequence[np.ndarray], ydot_without: np.ndarray
) -> list[Level]:
    """The levels whose ramping rows carry the intermediate desired values.

    Args:
        levels: the hierarchy, highest priority first.
        ramping: per level, a boolean mask of its ramping rows (:func:`ramping_rows`).
        ydot_without: the solution without the ramping rows, shape (n,).

    Returns:
        The levels with the blended bounds (module docstring) and activation 1
        on the ramping rows; other rows untouched.
    """
    out = []
    for level, rows in zip(levels, ramping, strict=True):
        if not rows.any():
            out.append(level)
            continue
        a = level.activation[rows]
        p = level.J[rows] @ ydot_without
        lo, hi = level.lower[rows], level.upper[rows]
        eq = lo == hi
        with np.errstate(invalid="ignore"):  # inf * 0 where a bound is infinite
            new_lo = np.where(np.isfinite(lo), a * lo + (1.0 - a) * np.minimum(lo, p), -np.inf)
            new_hi = np.where(np.isfinite(hi), a * hi + (1.0 - a) * np.maximum(hi, p), np.inf)
        target = a * lo + (1.0 - a) * p
        new_lo = np.where(eq, target, new_lo)
        new_hi = np.where(eq, target, new_hi)
        lower, upper = np.array(level.lower), np.array(level.upper)
        xdot, activation = np.array(level.xdot), np.array(level.activation)
        lower[rows], upper[rows] = new_lo, np.maximum(new_hi, new_lo)
        xdot[rows] = np.clip(xdot[rows], lower[rows], upper[rows])
        activation[rows] = 1.0
        out.append(Level(level.J, xdot, activation, lower, upper, level.hard, level.name))
    return out


def leaving_rows(
    levels: Sequence[Level], ramping: Sequence[np.ndarray], previous: dict[Any, np.ndarray]
) -> list[np.ndarray]:
    """Per level, the ramping rows whose activation fell since the previous call.

    ``previous`` maps ``(index, name, m)`` of a level to its activations at the
    previous call; a level it does not know has no leaving rows.
    """
    out = []
    for k, (level, rows) in enumerate(zip(levels, ramping, strict=True)):
        before = previous.get((k, level.name, level.m))
        if before is None:
            out.append(np.zeros(level.m, dtype=bool))
        else:
            out.append(rows & (level.activation < before))
    return out


def solve_continuous(backend: Any, levels: Sequence[Level], n: int) -> Solution:
    """Solve ``levels`` with continuous transitions (``backend.solve`` run strictly inside).

    Args:
        backend: a :class:`tpqp.backends.hqp_.HierarchicalQP` (its ``solve``
            calls this function when ``transitions="continuous"``); it keeps
            the previous call's activations to tell leaving rows from
            entering ones.
        levels: the validated hierarchy, highest priority first.
        n: number of variables.

    Returns:
        The blended solve's :class:`tpqp.Solution` (or the strict one when no
        row ramps), with ``extras["transitions"]``: ``entering`` and
        ``leaving`` (row masks per level), ``without_entering`` and
        ``without_leaving`` (the reference solutions, or None) and
        ``levels`` (the blended levels); ``qp_time`` and ``qp_calls`` summed
        over every cascade. A failed reference solve is returned as that
        failure (``extras["transitions"]["stage"]`` names it).
    """
    ramping = ramping_rows(levels)
    previous = getattr(backend, "_transition_activations", {})
    backend._transition_activations = {
        (k, level.name, level.m): level.activation for k, level in enumerate(levels)
    }
    if not any(rows.any() for rows in ramping):
        backend._strict_pass = True
        try:
            return backend.solve(levels, n)
        finally:
            backend._strict_pass = False
    leaving = leaving_rows(levels, ramping, previous)
    entering = [rows & ~out for rows, out in zip(ramping, leaving, strict=True)]
    info: dict[str, Any] = {"entering": entering, "leaving": leaving}
    spent: list[Solution] = []
    references: dict[str, np.ndarray | None] = {}
    backend._strict_pass = True
    try:
        for stage, rows in (("without_entering", entering), ("without_leaving", leaving)):
            references[stage] = None
            if not any(r.any() for r in rows):
                continue
            reference = backend.solve(without_rows(levels, rows), n)
            if not reference.ok:
                reference.extras["transitions"] = {**info, "stage": stage}
                return reference
            spent.append(reference)
            references[stage] = reference.ydot
        blended = list(levels)
        for stage, rows in (("without_entering", entering), ("without_leaving", leaving)):
            ydot_w = references[stage]
            if ydot_w is not None:
                blended = blend_levels(blended, rows, ydot_w)
        solution = backend.solve(blended, n)
    finally:
        backend._strict_pass = False
    for reference in spent:
        solution.qp_time += reference.qp_time
        solution.qp_calls += reference.qp_calls
    solution.extras["transitions"] = {**info, "stage": "blended", **references, "levels": blended}
    return solution
