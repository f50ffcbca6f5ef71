"""The timing method, independent of robots: time, interleave, summarize, compare.

How a benchmark case is timed:

1. One call is timed by :func:`time_call`: ``time.perf_counter_ns`` around
   the call, nothing else inside the timed region (building the problem and
   checking the answer happen outside). The garbage collector is left on, as
   in a control loop.
2. Cases are interleaved by :func:`interleaved`: in every round each case is
   called once, in the order of the cases rotated by one place per round
   (round ``r`` starts with case ``r mod k``), so no case always goes first
   and slow drifts of the machine (frequency, other load) spread over every
   case alike. Warm-up rounds run the same way and are not recorded.
3. A call that raises an :class:`Exception`, or whose return value fails the
   ``ok`` predicate, is a *failure*: it is counted, its first reason is kept,
   its time is dropped (a failure often stops early and would flatter the
   median) and the other cases go on. ``KeyboardInterrupt`` still stops the
   run.
4. :func:`summarize` gives count, median, p95, max and mean in seconds of the
   successful calls; :func:`ratios` divides every case's statistic by a
   baseline case's *of the same run* (no cross-run or shifted means).

:func:`warm_case` and :func:`cold_case` turn a backend and a list of stacks
into a case: warm reuses one :class:`tpqp.Solver` (what a control loop does),
cold calls :func:`tpqp.solve` afresh each time (construction included).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._util import check_count
from ..exceptions import TpqpError
from ..level import Level, validate_hierarchy

__all__ = [
    "Timings",
    "cold_and_warm_cases",
    "cold_case",
    "interleaved",
    "ratios",
    "solved",
    "summarize",
    "summarize_all",
    "time_call",
    "warm_case",
]

#: keys of :func:`summarize`'s result; every one but ``count`` in seconds
SUMMARY_KEYS: tuple[str, ...] = ("count", "median", "p95", "max", "mean")


def time_call(fn: Callable[[], Any]) -> int:
    """Wall time of one call ``fn()`` [ns], by ``time.perf_counter_ns``.

    An exception raised by ``fn`` propagates (nothing is timed then).
    """
    start = time.perf_counter_ns()
    fn()
    return time.perf_counter_ns() - start


class Timings(dict[str, NDArray[np.int64]]):
    """Result of :func:`interleaved`: per case, the times of its successful calls [ns].

    A ``dict`` from case name to a 1-D ``int64`` array (in call order), plus:

    Attributes:
        calls: measured calls per case (the ``repeats`` asked).
        failures: per case, how many measured calls failed (raised, or
            returned a value the ``ok`` predicate rejected); those calls have
            no time in the arrays, so ``len(self[name]) + failures[name] == calls``.
        reasons: per case with a failure, the first one, as text
            (``"SolverFailed: ..."`` for an exception, ``"rejected: status
            failed at level 2 (daqp: ...)"`` for a rejected Solution).
    """

    def __init__(
        self,
        times: Mapping[str, Sequence[int]],
        failures: Mapping[str, int],
        reasons: Mapping[str, str],
        calls: int,
    ) -> None:
        super().__init__({name: np.asarray(t, dtype=np.int64) for name, t in times.items()})
        self.calls = calls
        self.failures = dict(failures)
        self.reasons = dict(reasons)


def _describe(value: Any) -> str:
    """A short text for a rejected return value (a Solution's status, else its repr)."""
    status = getattr(value, "status", None)
    if status is None:
        return repr(value)[:200]
    text = f"status {getattr(status, 'value', status)}"
    if getattr(value, "failed_level", None) is not None:
        text += f" at level {value.failed_level}"
    if getattr(value, "native_status", None):
        text += f" ({value.solver}: {value.native_status})"
    return text


def interleaved(
    cases: Mapping[str, Callable[[], Any]],
    repeats: int,
    warmup: int = 3,
    *,
    ok: Callable[[Any], bool] | None = None,
) -> Timings:
    """Time every case ``repeats`` times, interleaved round-robin, after ``warmup`` rounds.

    Round ``r`` (warm-up rounds included) calls the cases in their mapping
    order rotated by ``r``: with cases ``a, b, c``, rounds go ``a b c``,
    ``b c a``, ``c a b``, ``a b c``, ... Each case is called exactly
    ``warmup + repeats`` times, in order, so a case that steps through a
    sequence of problems sees the same problem at the same call as the others.

    Args:
        cases: case name -> callable without arguments.
        repeats: measured calls per case, ``>= 1``.
        warmup: unrecorded calls per case before them, ``>= 0`` (they load
            modules, fill caches and build solver objects).
        ok: predicate on a call's return value, evaluated outside the timed
            region; False counts the call as a failure. Default: every call
            that returns is a success (e.g. :func:`solved` for solve cases).

    Returns:
        :class:`Timings`: per case the ns times of its successful calls, with
        the failure counts and first reasons. A failure never stops the run.

    Raises:
        TpqpError: no cases, a case that is not callable, or bad counts.
    """
    repeats = check_count(repeats, "repeats", 1)
    warmup = check_count(warmup, "warmup", 0)
    names = list(cases)
    if not names:
        raise TpqpError("interleaved: no cases to time")
    for name in names:
        if not callable(cases[name]):
            raise TpqpError(f"interleaved: case {name!r} is not callable")
    times: dict[str, list[int]] = {name: [] for name in names}
    failures = dict.fromkeys(names, 0)
    reasons: dict[str, str] = {}
    clock = time.perf_counter_ns
    k = len(names)
    for round_ in range(warmup + repeats):
        record = round_ >= warmup
        shift = round_ % k
        for name in names[shift:] + names[:shift]:
            fn = cases[name]
            start = clock()
            try:
                value = fn()
            except Exception as error:  # a failure of one case, not of the run
                reason = f"{type(error).__name__}: {error}"
            else:
                elapsed = clock() - start
                if ok is None or ok(value):
                    if record:
                        times[name].append(elapsed)
                    continue
                reason = f"rejected: {_describe(value)}"
            if record:
                failures[name] += 1
                reasons.setdefault(name, reason)
    return Timings(times, failures, reasons, repeats)


def summarize(times_ns: ArrayLike) -> dict[str, float | int]:
    """Count, median, 95th percentile, max and mean of call times.

    Args:
        times_ns: call times [ns], shape (count,).

    Returns:
        ``{"count": int, "median": s, "p95": s, "max": s, "mean": s}``, the
        times in seconds (floats); p95 by linear interpolation between
        order statistics (numpy's default percentile).

    Raises:
        TpqpError: (a ``ValueError``) no times, not 1-D, or a non-finite or
            negative time.
    """
    t = np.asarray(times_ns, dtype=float)
    if t.ndim != 1:
        raise TpqpError(f"summarize: expected a 1-D sequence of times [ns], got shape {t.shape}")
    if t.size == 0:
        raise TpqpError("summarize: no times to summarize (every call failed, or none was made)")
    if not (np.isfinite(t).all() and (t >= 0).all()):
        raise TpqpError("summarize: times must be finite and non-negative [ns]")
    s = t * 1e-9
    return {
        "count": int(s.size),
        "median": float(np.median(s)),
        "p95": float(np.percentile(s, 95)),
        "max": float(s.max()),
        "mean": float(s.mean()),
    }


def summarize_all(timings: Mapping[str, ArrayLike]) -> dict[str, dict[str, float | int]]:
    """:func:`summarize` of every case, failed cases included.

    A case without a successful call gets ``count`` 0 and NaN statistics
    instead of an error. Each summary also holds ``failures`` (from a
    :class:`Timings`; 0 for a plain mapping).
    """
    failures = getattr(timings, "failures", {})
    out: dict[str, dict[str, float | int]] = {}
    for name, times in timings.items():
        if np.asarray(times).size:
            summary = summarize(times)
        else:
            summary = {"count": 0, **dict.fromkeys(SUMMARY_KEYS[1:], float("nan"))}
        summary["failures"] = int(failures.get(name, 0))
        out[name] = summary
    return out


def ratios(
    summaries: Mapping[str, Mapping[str, float | int]], baseline: str, stat: str = "median"
) -> dict[str, float]:
    """Every case's ``stat`` divided by the baseline case's, all from the same run.

    Args:
        summaries: case name -> summary (:func:`summarize` or
            :func:`summarize_all`), the baseline among them.
        baseline: name of the reference case.
        stat: which statistic, one of ``median``, ``p95``, ``max``, ``mean``.

    Returns:
        case name -> ratio (the baseline's is 1.0; < 1 is faster; NaN for a
        case without successful calls).

    Raises:
        TpqpError: (a ``ValueError``) the baseline is missing, it has no
            successful call (count 0 or a non-finite or zero statistic), or
            ``stat`` is unknown.
    """
    if stat not in SUMMARY_KEYS[1:]:
        raise TpqpError(f"ratios: unknown statistic {stat!r}; use one of {SUMMARY_KEYS[1:]}")
    if baseline not in summaries:
        raise TpqpError(
            f"ratios: baseline {baseline!r} is not among the cases: {', '.join(summaries)}"
        )
    reference = float(summaries[baseline].get(stat, float("nan")))
    if not summaries[baseline].get("count", 0) or not np.isfinite(reference) or reference <= 0:
        raise TpqpError(
            f"ratios: baseline {baseline!r} failed (no successful call, {stat} = {reference}); "
            "choose another baseline"
        )
    return {
        name: float(summary.get(stat, float("nan"))) / reference
        for name, summary in summaries.items()
    }


# --- solve cases -------------------------------------------------------------


def solved(result: Any) -> bool:
    """``ok`` predicate for solve cases: the result is a :class:`tpqp.Solution` that is ok."""
    return bool(getattr(result, "ok", False))


def _stacks(stacks: Sequence[Sequence[Level]]) -> list[Sequence[Level]]:
    stacks = list(stacks)
    if not stacks:
        raise TpqpError("a solve case needs at least one stack of levels")
    for stack in stacks:
        validate_hierarchy(stack)
    return stacks


def warm_case(
    backend: str, stacks: Sequence[Sequence[Level]], **options: Any
) -> Callable[[], Any]:
    """A case that reuses one ``tpqp.Solver(backend, on_failure="return", **options)``.

    Call ``i`` solves ``stacks[i mod len(stacks)]``: a sequence of slowly
    varying stacks is seen in order, as in a control loop (warm starts). The
    solver is built here, so an unknown backend or option fails now.

    Raises:
        BackendNotFound, ProblemError: unknown backend, bad option or stack.
    """
    from ..backends import Solver

    stacks = _stacks(stacks)
    solver = Solver(backend, on_failure="return", **options)
    count = len(stacks)
    step = 0

    def call() -> Any:
        nonlocal step
        levels = stacks[step % count]
        step += 1
        return solver.solve(levels)

    return call


def cold_case(
    backend: str, stacks: Sequence[Sequence[Level]], **options: Any
) -> Callable[[], Any]:
    """A case that calls ``tpqp.solve(levels, backend, on_failure="return", **options)``.

    Every call builds the backend afresh (what a one-off user pays); call
    ``i`` solves ``stacks[i mod len(stacks)]``. The backend and options are
    checked here once.

    Raises:
        BackendNotFound, ProblemError: unknown backend, bad option or stack.
    """
    from ..backends import Solver, solve

    stacks = _stacks(stacks)
    Solver(backend, on_failure="return", **options)  # fail now, not in every call
    count = len(stacks)
    step = 0

    def call() -> Any:
        nonlocal step
        levels = stacks[step % count]
        step += 1
        return solve(levels, backend, on_failure="return", **options)

    return call


def cold_and_warm_cases(
    backends: Sequence[str],
    stacks: Sequence[Sequence[Level]],
    options: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, Callable[[], Any]]:
    """``"<backend>:cold"`` and ``"<backend>:warm"`` cases of every backend.

    Args:
        backends: registry names.
        stacks: the stacks every case steps through.
        options: per backend, its options (default none).

    Use with ``interleaved(cases, repeats, ok=solved)``.
    """
    options = options or {}
    out: dict[str, Callable[[], Any]] = {}
    for backend in backends:
        extra = dict(options.get(backend, {}))
        out[f"{backend}:cold"] = cold_case(backend, stacks, **extra)
        out[f"{backend}:warm"] = warm_case(backend, stacks, **extra)
    return out
