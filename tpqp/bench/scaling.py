"""Cost per solve as the problem grows: a variables sweep and a levels sweep.

The stacks
----------
:func:`random_stack` (:mod:`tpqp.problems`) draws ``n_levels`` task levels of
:func:`rows_per_level` rows each (``round(0.4 n)``, at least 1: about
``2 n`` rows over 5 levels, so lower levels conflict with higher ones, as in
a real stack), closed by the minimum-velocity level ``J = I, xdot = 0``.
Each row is, with probability 1/2:

- an *equality* row: ``J ydot = xdot``, ``xdot`` uniform in [-0.5, 0.5],
  activation 1 (an action-defining task);
- an *inequality* row, a velocity damper as in :func:`tpqp.problems.demo_hierarchy`:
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

from .._util import check_count
from ..exceptions import TpqpError
from ..problems import DRIFT, ROWS_PER_VARIABLE, random_stack, rows_per_level, stack_sequence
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
    groups = [("variables", check_count(n, "n", 1), VARIABLES_SWEEP_LEVELS) for n in variables]
    groups += [("levels", LEVELS_SWEEP_N, check_count(L, "n_levels", 1)) for L in levels]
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
