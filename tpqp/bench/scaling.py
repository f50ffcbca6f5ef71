"""Cost per solve as the problem grows: a variables sweep and a levels sweep.

The stacks
----------
:func:`random_stack` draws ``n_levels`` task levels of
:func:`rows_per_level` rows each (``round(0.4 n)``, at least 1: about
``2 n`` rows over 5 levels, so lower levels conflict with higher ones, as in
a real stack), closed by the minimum-velocity level ``J = I, xdot = 0``.
Each row is, with probability 1/2:

- an *equality* row: ``J ydot = xdot``, ``xdot`` uniform in [-0.5, 0.5],
  activation 1 (an action-defining task);
- an *inequality* row, a velocity damper as in :mod:`tpqp.demo`:
  ``J ydot >= l`` (``upper = +inf``), ``l`` uniform in [0.05, 0.3] and the
  analytic backends' reference rate ``xdot = l``, activation uniform in
  [0.05, 1) (a safety task in its transition band).

``J`` is standard normal. Step ``t`` of a sequence drifts the stack slowly,
``J + 0.01 t dJ`` and every bound and reference rate ``+ 0.01 t d``, so that
a reusable solver sees a control loop's sequence of nearby problems, never
the same one twice. Levels are drawn one after the other from
``numpy.random.default_rng(seed)``: with the same ``n`` and seed, the stack of
``L + 1`` levels is the stack of ``L`` levels plus one, so the levels sweep
adds a level to the same problem. No hard level (no box): every backend,
analytic or QP, solves the same stack.

The sweeps
----------
- ``"variables"``: ``n`` in :data:`VARIABLES` (6 to 50) at
  :data:`VARIABLES_SWEEP_LEVELS` task levels;
- ``"levels"``: ``n_levels`` in :data:`LEVELS` (1 to 10) at
  ``n =`` :data:`LEVELS_SWEEP_N` (the 13 variables of a 7-joint UVMS).

Per (sweep, size, seed), the backends are timed by
:func:`tpqp.bench.timing.interleaved` in warm mode (one reusable
:class:`tpqp.Solver` each, ``on_failure="return"``; a solve that is not ok,
or raises, is a failure and the run goes on), all on the same drifting
sequence of ``warmup + repeats`` steps.

The rows (:data:`SCALING_COLUMNS`, long format, one per sweep, backend, size, seed)
------------------------------------------------------------------------------------
=====================  =========================================================
column                 meaning
=====================  =========================================================
``sweep``              ``"variables"`` or ``"levels"``
``backend``            registry name
``n``                  number of variables
``n_levels``           task levels (the closing minimum-velocity level is
                       not counted)
``rows``               rows of the task levels (the minimum-velocity level's
                       ``n`` rows not counted)
``seed``               seed of the stack sequence
``solves``             measured solves (``repeats``), failures included
``failures``           measured solves that failed (not ok, or raised)
``median_s``           median time of the successful solves [s]; NaN if none
``p95_s``              95th percentile of those [s]; NaN if none
``max_s``              maximum of those [s]; NaN if none
``ratio_to_baseline``  ``median_s`` over the baseline backend's ``median_s``
                       at the same sweep, size and seed (same run); NaN when
                       either has no successful solve
``baseline``           the baseline backend of that ratio
``failure``            the first failure's reason, ``""`` if none
=====================  =========================================================

Baseline: the ``baseline`` argument; by default ``"tp"`` (the classic
cascade, always installed) when it is among the backends, else the first
backend given. A fixed baseline keeps a backend's ratio comparable across
sizes, which "the fastest at each size" would not.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from .._util import check_count
from ..exceptions import TpqpError
from ..level import Level, minimum_velocity_level
from .timing import interleaved, ratios, solved, summarize_all, warm_case

__all__ = [
    "DRIFT",
    "LEVELS",
    "LEVELS_SWEEP_N",
    "ROWS_PER_VARIABLE",
    "SCALING_COLUMNS",
    "VARIABLES",
    "VARIABLES_SWEEP_LEVELS",
    "random_stack",
    "rows_per_level",
    "run_scaling",
    "stack_sequence",
]

#: the columns of :func:`run_scaling`'s rows, in order (see the module docstring)
SCALING_COLUMNS: tuple[str, ...] = (
    "sweep",
    "backend",
    "n",
    "n_levels",
    "rows",
    "seed",
    "solves",
    "failures",
    "median_s",
    "p95_s",
    "max_s",
    "ratio_to_baseline",
    "baseline",
    "failure",
)

#: numbers of variables of the variables sweep
VARIABLES: tuple[int, ...] = (6, 10, 13, 20, 30, 40, 50)
#: task levels of the variables sweep (plus the minimum-velocity level)
VARIABLES_SWEEP_LEVELS = 5
#: numbers of task levels of the levels sweep
LEVELS: tuple[int, ...] = tuple(range(1, 11))
#: variables of the levels sweep
LEVELS_SWEEP_N = 13
#: rows per task level, per variable
ROWS_PER_VARIABLE = 0.4
#: drift per step of a sequence (of ``J`` and of the bounds)
DRIFT = 0.01


def rows_per_level(n: int) -> int:
    """Rows of each task level of an ``n``-variable stack: ``max(1, round(0.4 n))``."""
    return max(1, round(ROWS_PER_VARIABLE * n))


def _check_size(value: Any, what: str) -> int:
    return check_count(value, what, 1)


def _draw(n: int, n_levels: int, seed: int) -> list[dict[str, np.ndarray]]:
    """The arrays of each task level and their drift, level after level."""
    rng = np.random.default_rng(seed)
    m = rows_per_level(n)
    out = []
    for _ in range(n_levels):
        inequality = rng.random(m) < 0.5
        out.append(
            {
                "J": rng.standard_normal((m, n)),
                "inequality": inequality,
                "rate": np.where(inequality, rng.uniform(0.05, 0.3, m), rng.uniform(-0.5, 0.5, m)),
                "activation": np.where(inequality, rng.uniform(0.05, 1.0, m), 1.0),
                "dJ": rng.standard_normal((m, n)),
                "d": rng.uniform(-1.0, 1.0, m),
            }
        )
    return out


def _levels(drawn: list[dict[str, np.ndarray]], n: int, step: int) -> list[Level]:
    s = DRIFT * step
    out = []
    for k, level in enumerate(drawn):
        rate = level["rate"] + s * level["d"]
        upper = np.where(level["inequality"], np.inf, rate)
        out.append(
            Level(
                level["J"] + s * level["dJ"],
                rate,
                activation=level["activation"],
                lower=rate,
                upper=upper,
                name=f"mixed{k}",
            )
        )
    out.append(minimum_velocity_level(n))
    return out


def random_stack(n: int, n_levels: int, seed: int = 0, step: int = 0) -> list[Level]:
    """Step ``step`` of the seeded random stack (module docstring).

    Args:
        n: number of variables, ``>= 1``.
        n_levels: task levels, ``>= 1``; the minimum-velocity level is appended.
        seed: seed of ``numpy.random.default_rng``.
        step: step of the slow drift (0: the stack as drawn).

    Returns:
        ``n_levels + 1`` levels of ``n`` variables: ``n_levels`` task levels of
        :func:`rows_per_level` rows, then the minimum-velocity level.
    """
    n = _check_size(n, "n")
    n_levels = _check_size(n_levels, "n_levels")
    return _levels(_draw(n, n_levels, seed), n, step)


def stack_sequence(n: int, n_levels: int, seed: int, steps: int) -> list[list[Level]]:
    """Steps ``0 .. steps - 1`` of :func:`random_stack` (drawn once)."""
    n = _check_size(n, "n")
    n_levels = _check_size(n_levels, "n_levels")
    steps = _check_size(steps, "steps")
    drawn = _draw(n, n_levels, seed)
    return [_levels(drawn, n, t) for t in range(steps)]


def run_scaling(
    backends: Sequence[str],
    *,
    variables: Sequence[int] = VARIABLES,
    levels: Sequence[int] = LEVELS,
    repeats: int = 20,
    seeds: Sequence[int] = (0, 1, 2),
    warmup: int = 3,
    baseline: str | None = None,
    options: Mapping[str, Mapping[str, Any]] | None = None,
    progress: Callable[[int, int], Any] | None = None,
) -> list[dict[str, Any]]:
    """Time every backend on both sweeps; one row per (sweep, backend, size, seed).

    Args:
        backends: registry names, timed interleaved at every size.
        variables: ``n`` of the variables sweep (empty: skip that sweep).
        levels: task levels of the levels sweep (empty: skip it).
        repeats: measured solves per backend, size and seed.
        seeds: seeds of the stack sequences; each is a separate row.
        warmup: unrecorded solves before them (same sequence, its first steps).
        baseline: backend of ``ratio_to_baseline``; default ``"tp"`` when
            among ``backends``, else ``backends[0]``.
        options: per backend, its options (default none).
        progress: called as ``progress(done, total)`` after each (sweep,
            size, seed) group, ``total`` groups in all.

    Returns:
        Rows with exactly the keys :data:`SCALING_COLUMNS`, in that order.
        BLAS threads are not touched: pin them first
        (:func:`tpqp.bench.environment.pin_blas_threads`).

    Raises:
        BackendNotFound: a backend is unknown or not installed (before any timing).
        TpqpError: no backends, a repeated one, a baseline not among them,
            or a bad size or count.
        ProblemError: a bad backend option.
    """
    from ..backends import get_spec

    backends = list(backends)
    if not backends:
        raise TpqpError("run_scaling: no backends to time")
    if len(set(backends)) != len(backends):
        raise TpqpError(f"run_scaling: a backend is listed twice: {backends}")
    for backend in backends:
        get_spec(backend)
    if baseline is None:
        baseline = "tp" if "tp" in backends else backends[0]
    elif baseline not in backends:
        raise TpqpError(
            f"run_scaling: baseline {baseline!r} is not among the backends: {', '.join(backends)}"
        )
    options = options or {}
    groups = [("variables", _check_size(n, "n"), VARIABLES_SWEEP_LEVELS) for n in variables]
    groups += [("levels", LEVELS_SWEEP_N, _check_size(L, "n_levels")) for L in levels]
    seeds = [int(seed) for seed in seeds]
    if not seeds:
        raise TpqpError("run_scaling: no seeds")
    repeats = check_count(repeats, "repeats", 1)
    warmup = check_count(warmup, "warmup", 0)

    rows: list[dict[str, Any]] = []
    total = len(groups) * len(seeds)
    done = 0
    for sweep, n, n_levels in groups:
        for seed in seeds:
            stacks = stack_sequence(n, n_levels, seed, warmup + repeats)
            cases = {
                backend: warm_case(backend, stacks, **dict(options.get(backend, {})))
                for backend in backends
            }
            timings = interleaved(cases, repeats, warmup, ok=solved)
            summaries = summarize_all(timings)
            try:
                ratio = ratios(summaries, baseline)
            except TpqpError:  # the baseline failed every solve here
                ratio = dict.fromkeys(backends, float("nan"))
            task_rows = n_levels * rows_per_level(n)
            for backend in backends:
                summary = summaries[backend]
                rows.append(
                    {
                        "sweep": sweep,
                        "backend": backend,
                        "n": n,
                        "n_levels": n_levels,
                        "rows": task_rows,
                        "seed": seed,
                        "solves": timings.calls,
                        "failures": timings.failures[backend],
                        "median_s": summary["median"],
                        "p95_s": summary["p95"],
                        "max_s": summary["max"],
                        "ratio_to_baseline": ratio[backend],
                        "baseline": baseline,
                        "failure": timings.reasons.get(backend, ""),
                    }
                )
            done += 1
            if progress is not None:
                progress(done, total)
    return rows
