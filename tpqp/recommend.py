"""Choosing a backend: verdicts over a user's own stacks or over ``tpqp bench`` results.

:func:`recommend` ranks backends and says why. The rules, the same for both
sources:

- **Families.** ``tp``, ``hqp``, ``hqp-<solver>`` and ``daqp-hier`` are
  *strict*: they aim at the lexicographic optimum, and a certificate
  (:func:`tpqp.certify`) can tell them right or wrong. ``icat`` is
  *regularized* (damped pseudo-inverses, activation ramps) and
  ``weighted-<solver>`` *soft* (one weighted QP): they trade priorities on
  purpose, so their certificate gaps are reported, not held against them.
- **Success** of a run is *solved and certified*: the fraction of steps
  solved times the fraction of the sampled solved steps whose certificate
  passed. The raw solved rate is kept next to it.
- **Eligible for "fastest strict"**: a strict backend with every run
  completed and converged (when convergence is measured), no safety
  violation, no solver failure, at least one certificate sampled and every
  sampled certificate passed. **Eligible for "fastest regularized/soft"**: a
  regularized or soft backend with every run completed and converged, no
  safety violation and no solver failure. **Smoothest**: among the backends
  whose every run converged, the smallest median over runs of the largest
  velocity jump.
- **Ties.** The statistic of a backend is the median over its runs (seeds,
  or stacks), with a 95 % percentile-bootstrap interval of that median
  (:func:`bootstrap_ci`, 2000 resamples, fixed seed). The best backend is
  the one with the smallest median; every eligible backend whose interval
  overlaps the best one's is *tied* with it and named with it: two
  backends whose intervals overlap are never ranked as different.
- **Red flags** (any family): certificate failures (strict only), runs that
  did not converge, a safety violation, saturated steps, a velocity jump
  more than :data:`EXPLODING_JUMP` times the median largest jump of the
  scenario, solver failures and failed runs with their reasons.

Across scenarios, a backend is ranked by the geometric mean over the
scenarios of its median time divided by the scenario's fastest eligible
median of the same category, among the backends eligible in *every*
scenario (an interval is not defined there: the scenarios are different
problems, not samples of one).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .exceptions import TpqpError

__all__ = [
    "BOOTSTRAP_RESAMPLES",
    "CRITERIA",
    "EXPLODING_JUMP",
    "FAMILIES",
    "BackendRecord",
    "Recommendation",
    "Verdict",
    "bootstrap_ci",
    "family",
    "recommend",
]

#: resamples of :func:`bootstrap_ci`
BOOTSTRAP_RESAMPLES = 2000
#: a largest jump above this many times the scenario's median largest jump is a red flag
EXPLODING_JUMP = 10.0
#: what :func:`recommend` can rank by
CRITERIA = ("speed", "smoothness", "accuracy")
#: the families, in the order verdicts name them
FAMILIES = ("strict", "regularized", "soft")


def family(backend: str) -> str:
    """The family of a backend by its name: ``"strict"``, ``"regularized"`` or ``"soft"``.

    ``weighted-*`` is soft, ``icat`` regularized, every other backend
    (``tp``, ``hqp``, ``hqp-*``, ``daqp-hier``, third-party ones) strict.
    """
    if backend.startswith("weighted"):
        return "soft"
    if backend == "icat" or backend.startswith("icat"):
        return "regularized"
    return "strict"


def bootstrap_ci(
    values: Sequence[float], level: float = 0.95, resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = 0,
) -> tuple[float, float, float]:  # fmt: skip
    """Median of ``values`` and its percentile-bootstrap confidence interval.

    Args:
        values: the sample (NaN dropped), e.g. one median time per seed [s].
        level: confidence level of the interval, in (0, 1).
        resamples: bootstrap resamples (with replacement, same size).
        seed: seed of the resampling (the same values give the same interval).

    Returns:
        ``(median, low, high)``; NaN for an empty sample; ``low == high ==
        median`` for a single value (no spread can be estimated from one).
    """
    if not 0.0 < level < 1.0:
        raise TpqpError(f"bootstrap level must be in (0, 1), got {level!r}")
    x = np.asarray([v for v in values if isinstance(v, (int, float)) and math.isfinite(v)],
                   dtype=float)  # fmt: skip
    if x.size == 0:
        return math.nan, math.nan, math.nan
    median = float(np.median(x))
    if x.size == 1:
        return median, median, median
    rng = np.random.default_rng(seed)
    draws = x[rng.integers(0, x.size, size=(int(resamples), x.size))]
    medians = np.median(draws, axis=1)
    alpha = (1.0 - level) / 2.0
    low, high = np.quantile(medians, [alpha, 1.0 - alpha])
    return median, float(low), float(high)


@dataclass
class BackendRecord:
    """One backend on one scenario (or one sample of stacks), over its runs.

    Attributes:
        backend: backend name.
        family: ``strict``, ``regularized`` or ``soft`` (:func:`family`).
        runs: runs recorded (seeds, or stacks).
        completed: runs that did not raise.
        times: per completed run that solved a step, its median solve time [s].
        qp_times: per run, median time inside QP solver calls [s] (NaN unknown).
        solved_rate: per completed run, the fraction of steps solved.
        cert_samples: sampled certificates, summed over the runs.
        cert_passed: of which passed.
        cert_gap: largest certificate gap over the runs (NaN: none sampled).
        converged: per completed run, True/False, or None when not measured.
        safety: largest safety violation over the runs (0: none).
        jumps: per completed run, its largest velocity jump (NaN: not measured).
        jump_action: largest jump around an action switch over the runs.
        jump_activation: largest jump around an activation transition.
        saturated: saturated steps summed over the runs.
        failures: solver failures summed over the runs.
        messages: failed runs and first solver failures, ``"seed 3: reason"``.
        final_error: per completed run, its first scenario error at the end.
        aggregate: ``"worst"`` (bench seeds: the worst run's solved rate) or
            ``"mean"`` (stacks: the fraction of stacks solved).
    """

    backend: str
    family: str
    runs: int = 0
    completed: int = 0
    times: list[float] = field(default_factory=list)
    qp_times: list[float] = field(default_factory=list)
    solved_rate: list[float] = field(default_factory=list)
    cert_samples: int = 0
    cert_passed: int = 0
    cert_gap: float = math.nan
    converged: list[bool | None] = field(default_factory=list)
    safety: float = 0.0
    jumps: list[float] = field(default_factory=list)
    jump_action: float = math.nan
    jump_activation: float = math.nan
    saturated: int = 0
    failures: int = 0
    messages: list[str] = field(default_factory=list)
    final_error: list[float] = field(default_factory=list)
    aggregate: str = "worst"

    @property
    def raw_solved(self) -> float:
        """The solved rate: the worst run's (seeds), or the mean (stacks, each 0 or 1)."""
        if not self.solved_rate:
            return 0.0
        if self.aggregate == "mean":
            return float(np.mean(self.solved_rate))
        return min(self.solved_rate)

    @property
    def certified_fraction(self) -> float:
        """Passed over sampled certificates (NaN when none was sampled)."""
        return self.cert_passed / self.cert_samples if self.cert_samples else math.nan

    @property
    def success(self) -> float:
        """Solved and certified: smallest solved rate times the certified fraction.

        Without a sampled certificate this is the solved rate alone.
        """
        frac = self.certified_fraction
        return self.raw_solved * (frac if math.isfinite(frac) else 1.0)

    @property
    def all_converged(self) -> bool:
        """Every run completed and converged (True when convergence is not measured)."""
        if self.completed < self.runs or not self.completed:
            return False
        return all(c is not False for c in self.converged)

    def speed(self) -> tuple[float, float, float]:
        """Median solve time over the runs and its 95 % bootstrap interval [s]."""
        return bootstrap_ci(self.times)

    def smoothness(self) -> tuple[float, float, float]:
        """Median over the runs of the largest velocity jump, and its interval."""
        return bootstrap_ci(self.jumps)

    def accuracy(self) -> tuple[float, float, float]:
        """The largest certificate gap (one number: no interval)."""
        return self.cert_gap, self.cert_gap, self.cert_gap

    def exclusion(self) -> str | None:
        """Why this backend cannot be named fastest of its category, or None."""
        if not self.completed:
            return "no run completed"
        if self.completed < self.runs:
            return f"{self.runs - self.completed} of {self.runs} runs raised"
        if self.failures:
            return f"{self.failures} solver failures"
        bad = sum(c is False for c in self.converged)
        if bad:
            return f"did not converge on {bad} of {self.completed} runs"
        if self.safety > 0:
            return f"safety violation {self.safety:.3g}"
        if not self.times:
            return "no timed step"
        if self.family == "strict":
            if not self.cert_samples:
                return "no certificate sampled"
            if self.cert_passed < self.cert_samples:
                return (
                    f"failed {self.cert_samples - self.cert_passed} of {self.cert_samples} "
                    f"certificates (worst gap {self.cert_gap:.2g})"
                )
        return None


@dataclass
class Verdict:
    """The verdict on one scenario (or on a sample of stacks, or across scenarios).

    Attributes:
        scenario: the scenario's name, ``"stacks"`` or ``"all scenarios"``.
        criterion: what ``best`` is ranked by (one of :data:`CRITERIA`).
        best: per category (``"strict"``, ``"regularized/soft"``), the best
            eligible backend, or None when none is eligible.
        tied: per category, the eligible backends whose interval overlaps
            the best one's (the best excluded).
        smoothest: the converged backend with the smallest median largest
            jump, and those tied with it.
        ranking: per category, ``(backend, median, low, high)`` of the
            eligible backends, best first.
        excluded: backend -> why it is not eligible.
        flags: backend -> red flags.
        why: sentences on why the families differ, computed from the numbers.
        records: backend -> its :class:`BackendRecord` (empty across scenarios).
    """

    scenario: str
    criterion: str
    best: dict[str, str | None]
    tied: dict[str, list[str]]
    smoothest: tuple[str | None, list[str]]
    ranking: dict[str, list[tuple[str, float, float, float]]]
    excluded: dict[str, str]
    flags: dict[str, list[str]]
    why: list[str]
    records: dict[str, BackendRecord] = field(default_factory=dict)
    relative: bool = False

    def headline(self) -> str:
        """One line per category: the best backend, its ties, and the smoothest."""
        unit = {"speed": "median", "smoothness": "median largest jump",
                "accuracy": "worst gap"}[self.criterion]  # fmt: skip
        if self.relative:
            unit = "geometric mean of its ratio to each scenario's best"
        parts = []
        measured = any(c is not None for r in self.records.values() for c in r.converged)
        soft = "regularized/soft, converged" if measured or self.relative else (
            "regularized/soft, solved")  # fmt: skip
        for category, label in (("strict", "strict, certified"),
                                ("regularized/soft", soft)):  # fmt: skip
            best = self.best.get(category)
            what = "fastest" if self.criterion == "speed" else "best"
            if best is None:
                parts.append(f"{what} {label}: none eligible")
                continue
            row = next(r for r in self.ranking[category] if r[0] == best)
            value = f"{row[1]:.2f}" if self.relative else _quantity(row[1], self.criterion)
            text = f"{what} {label}: {best} ({unit} {value}"
            if math.isfinite(row[2]) and row[2] != row[3]:
                text += f", 95 % CI {_quantity(row[2], self.criterion)}–"
                text += f"{_quantity(row[3], self.criterion)}"
            text += ")"
            if self.tied.get(category):
                text += f", tied with {', '.join(self.tied[category])} (intervals overlap)"
            parts.append(text)
        smooth, ties = self.smoothest
        if smooth is not None:
            text = f"smoothest converged: {smooth}"
            if ties:
                text += f", tied with {', '.join(ties)}"
            parts.append(text)
        return "; ".join(parts) + "."

    def summary(self) -> str:
        """The headline, the reasons, the exclusions and the red flags, as text."""
        lines = [f"{self.scenario}: {self.headline()}"]
        lines += [f"  why: {w}" for w in self.why]
        for backend, reason in self.excluded.items():
            lines.append(f"  not ranked: {backend}: {reason}")
        for backend, flags in self.flags.items():
            lines.append(f"  red flags: {backend}: {'; '.join(flags)}")
        return "\n".join(lines)


@dataclass
class Recommendation:
    """What :func:`recommend` returns: a verdict per scenario and across them.

    Attributes:
        verdicts: scenario -> :class:`Verdict`, in the order of the source.
        overall: the verdict across scenarios (None with a single scenario).
        criterion: the ranking criterion.
    """

    verdicts: dict[str, Verdict]
    overall: Verdict | None
    criterion: str

    @property
    def best(self) -> str | None:
        """The recommended strict backend: across scenarios if there, else the only scenario's."""
        verdict = self.overall or next(iter(self.verdicts.values()), None)
        return None if verdict is None else verdict.best.get("strict")

    def summary(self) -> str:
        """Every verdict as text, the cross-scenario one first."""
        parts = [self.overall.summary()] if self.overall is not None else []
        parts += [v.summary() for v in self.verdicts.values()]
        return "\n".join(parts)


def _quantity(value: float, criterion: str) -> str:
    if not math.isfinite(value):
        return "—"
    if criterion == "speed":
        us = value * 1e6
        return f"{us:.0f} µs" if us >= 100 else f"{us:.3g} µs"
    return f"{value:.3g}"


def _finite(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


# --- records from bench rows -------------------------------------------------


def records_from_rows(rows: Iterable[Mapping[str, Any]]) -> dict[str, dict[str, BackendRecord]]:
    """Group ``tpqp bench`` rows (:mod:`tpqp.bench.schema`) into records.

    Args:
        rows: typed rows, as :func:`tpqp.bench.report.load_results` returns.

    Returns:
        scenario -> backend label -> :class:`BackendRecord` (a backend run
        at several profiles is labelled ``"backend (profile)"``).
    """
    rows = list(rows)
    profiles: dict[str, set[str]] = {}
    for row in rows:
        profiles.setdefault(str(row["backend"]), set()).add(str(row["profile"]))
    out: dict[str, dict[str, BackendRecord]] = {}
    for row in rows:
        backend = str(row["backend"])
        label = backend if len(profiles[backend]) == 1 else f"{backend} ({row['profile']})"
        scenario = out.setdefault(str(row["scenario"]), {})
        record = scenario.setdefault(label, BackendRecord(label, family(backend)))
        record.runs += 1
        seed = row.get("seed", "?")
        if row.get("status") != "completed":
            record.messages.append(f"seed {seed}: run failed: {row.get('message') or '?'}")
            continue
        record.completed += 1
        solved = float(row["solved_rate"]) if _finite(row.get("solved_rate")) else 0.0
        record.solved_rate.append(solved)
        if solved > 0 and _finite(row.get("warm_median_s")):
            record.times.append(float(row["warm_median_s"]))
        if _finite(row.get("qp_median_s")):
            record.qp_times.append(float(row["qp_median_s"]))
        record.cert_samples += int(row.get("cert_samples") or 0)
        record.cert_passed += int(row.get("cert_passed") or 0)
        if _finite(row.get("cert_worst_gap")):
            gap = float(row["cert_worst_gap"])
            record.cert_gap = (
                gap if not math.isfinite(record.cert_gap) else max(record.cert_gap, gap)
            )
        converged = row.get("converged")
        record.converged.append(None if converged is None else bool(converged))
        if _finite(row.get("safety_violation")):
            record.safety = max(record.safety, float(row["safety_violation"]))
        record.jumps.append(float(row["max_jump"]) if _finite(row.get("max_jump")) else math.nan)
        for attr, column in (("jump_action", "max_jump_action"),
                             ("jump_activation", "max_jump_activation")):  # fmt: skip
            if _finite(row.get(column)):
                old = getattr(record, attr)
                value = float(row[column])
                setattr(record, attr, value if not math.isfinite(old) else max(old, value))
        record.saturated += int(row.get("saturated_steps") or 0)
        failures = int(row.get("failures") or 0)
        record.failures += failures
        if failures and row.get("message"):
            record.messages.append(f"seed {seed}: {failures} failures, first: {row['message']}")
        if _finite(row.get("final_error_1")):
            record.final_error.append(float(row["final_error_1"]))
    return out


# --- records from stacks -----------------------------------------------------


def _takes_profile(backend: str) -> bool:
    from .backends import get_spec

    return "profile" in getattr(get_spec(backend).factory, "defaults", {})


def records_from_stacks(
    stacks: Sequence[Sequence[Any]], candidates: Sequence[str], *, profile: str = "default",
    repeats: int = 5, options: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, BackendRecord]:  # fmt: skip
    """Solve every stack with every candidate: time, status and certificate per stack.

    Each stack is one run. Its time is the median of ``repeats`` warm solves
    by one reusable :class:`tpqp.Solver` per candidate (the candidates
    interleaved, in an order rotated by one per repeat); its first answer is
    certified by :func:`tpqp.certify` at the profile's certificate tolerance.

    Args:
        stacks: lists of :class:`tpqp.Level`, each a hierarchy.
        candidates: backend names.
        profile: tolerance profile of the QP backends and of the certificate.
        repeats: timed solves per stack and candidate, >= 1.
        options: backend -> extra options.

    Returns:
        backend -> :class:`BackendRecord` (``converged`` not measured).
    """
    from .backends import Solver
    from .certify import certify
    from .profiles import get_profile
    from .solution import Status

    tol = get_profile(profile).certify_tol
    options = options or {}
    solvers = {}
    for name in candidates:
        extra = dict(options.get(name, {}))
        if _takes_profile(name):
            extra.setdefault("profile", profile)
        solvers[name] = Solver(name, on_failure="return", **extra)
    records = {name: BackendRecord(name, family(name), aggregate="mean") for name in candidates}
    for index, levels in enumerate(stacks):
        levels = list(levels)
        times: dict[str, list[float]] = {name: [] for name in candidates}
        first: dict[str, Any] = {}
        order = list(candidates)
        for r in range(int(repeats)):
            shift = r % len(order)
            for name in order[shift:] + order[:shift]:
                start = time.perf_counter_ns()
                try:
                    solution = solvers[name].solve(levels)
                except TpqpError as error:
                    first.setdefault(name, error)
                    continue
                times[name].append((time.perf_counter_ns() - start) * 1e-9)
                first.setdefault(name, solution)
        for name in candidates:
            record = records[name]
            record.runs += 1
            answer = first.get(name)
            if answer is None or isinstance(answer, TpqpError):
                record.messages.append(f"stack {index}: {answer}")
                continue
            record.completed += 1
            record.converged.append(None)
            record.jumps.append(math.nan)
            solved = answer.status is Status.SOLVED and bool(np.isfinite(answer.ydot).all())
            record.solved_rate.append(1.0 if solved else 0.0)
            if not solved:
                record.failures += 1
                record.messages.append(
                    f"stack {index}: {answer.status.value}"
                    + (f" ({answer.native_status})" if answer.native_status else "")
                )
                continue
            record.times.append(float(np.median(times[name])))
            record.qp_times.append(float(answer.qp_time))
            try:
                certificate = certify(levels, answer.ydot, tol)
            except TpqpError as error:
                record.messages.append(f"stack {index}: certificate failed: {error}")
                continue
            record.cert_samples += 1
            record.cert_passed += bool(certificate.ok)
            gaps = np.asarray(certificate.gaps, dtype=float)
            gaps = gaps[np.isfinite(gaps)]
            if gaps.size:
                gap = float(gaps.max())
                record.cert_gap = (
                    gap if not math.isfinite(record.cert_gap) else max(record.cert_gap, gap)
                )
    return records


# --- the verdict -------------------------------------------------------------


def _rank(records: Sequence[BackendRecord], criterion: str
          ) -> tuple[str | None, list[str], list[tuple[str, float, float, float]]]:  # fmt: skip
    stats = []
    for r in records:
        median, low, high = getattr(r, criterion)()
        if math.isfinite(median):
            stats.append((r.backend, median, low, high))
    stats.sort(key=lambda s: (s[1], s[0]))
    if not stats:
        return None, [], []
    best = stats[0]
    tied = [s[0] for s in stats[1:] if s[2] <= best[3]]
    return best[0], tied, stats


def _flags(records: Mapping[str, BackendRecord]) -> dict[str, list[str]]:
    largest = [j for r in records.values() for j in r.jumps if math.isfinite(j)]
    typical = float(np.median(largest)) if largest else math.nan
    out: dict[str, list[str]] = {}
    for name, r in records.items():
        flags = []
        if r.family == "strict" and r.cert_passed < r.cert_samples:
            flags.append(
                f"failed {r.cert_samples - r.cert_passed}/{r.cert_samples} certificates, "
                f"worst gap {r.cert_gap:.2g}"
            )
        bad = sum(c is False for c in r.converged)
        if bad:
            flags.append(f"not converged on {bad}/{r.completed} runs")
        if r.safety > 0:
            flags.append(f"safety violation {r.safety:.3g}")
        if r.saturated:
            flags.append(f"{r.saturated} saturated steps")
        worst = max((j for j in r.jumps if math.isfinite(j)), default=math.nan)
        if math.isfinite(worst) and typical > 0 and worst > EXPLODING_JUMP * typical:
            flags.append(f"largest jump {worst:.3g}, {worst / typical:.0f}x the scenario's median")
        if r.failures:
            flags.append(f"{r.failures} solver failures")
        flags += r.messages
        if flags:
            out[name] = flags
    return out


def _why(records: Mapping[str, BackendRecord], best: Mapping[str, str | None]) -> list[str]:
    """Sentences on why the families differ, each computed from the records."""
    out = []
    strict = best.get("strict")
    rs = records.get(strict) if strict else None
    icat = records.get("icat")
    if rs is not None and icat is not None and icat.completed:
        for attr, what in (("jump_action", "at the action switch"),
                           ("jump_activation", "at activation transitions")):  # fmt: skip
            a, b = getattr(icat, attr), getattr(rs, attr)
            if _finite(a) and _finite(b) and a > 0 and b > 2 * a:
                out.append(
                    f"icat's largest jump {what} is {b / a:.0f}x smaller than {strict}'s "
                    f"({a:.3g} vs {b:.3g}): its activations ramp rows in and out, while a "
                    f"hierarchical QP enforces a row fully from its first non-zero activation."
                )
                break
    soft = [r for r in records.values() if r.family == "soft" and r.completed]
    if rs is not None and soft:
        ref = bootstrap_ci(rs.final_error)[0]
        worse = [(r.backend, bootstrap_ci(r.final_error)[0]) for r in soft]
        worse = [(b, e) for b, e in worse if math.isfinite(e) and math.isfinite(ref)]
        if worse:
            name, err = max(worse, key=lambda w: w[1])
            if err > 10 * max(ref, 1e-9) and err > 1e-3:
                out.append(
                    f"soft priorities leave a final task error of {err:.3g} ({name}) against "
                    f"{ref:.3g} for {strict}: the weighted QP trades the task against the lower "
                    "levels instead of satisfying it first."
                )
    gaps = [(r.backend, r.cert_gap) for r in records.values()
            if r.family != "strict" and _finite(r.cert_gap)]  # fmt: skip
    if rs is not None and gaps and _finite(rs.cert_gap):
        name, gap = max(gaps, key=lambda g: g[1])
        if gap > 10 * max(rs.cert_gap, 1e-12):
            out.append(
                f"{name} is {gap:.2g} from the lexicographic optimum at worst (certificate gap), "
                f"{strict} {rs.cert_gap:.2g}: regularization and weights buy continuity or "
                "speed with priority."
            )
    soft_best = best.get("regularized/soft")
    if rs is not None and soft_best and records[soft_best].times and rs.times:
        ratio = bootstrap_ci(rs.times)[0] / bootstrap_ci(records[soft_best].times)[0]
        if ratio > 1.5 or ratio < 1 / 1.5:
            faster, slower, factor = (
                (soft_best, strict, ratio) if ratio > 1 else (strict, soft_best, 1 / ratio)
            )
            out.append(f"{faster} solves {factor:.1f}x faster than {slower} here.")
    if rs is not None and rs.qp_times and rs.times:
        # a QP time of 0 is "none reported" as often as "no QP called": no claim then
        qp, total = bootstrap_ci(rs.qp_times)[0], bootstrap_ci(rs.times)[0]
        if math.isfinite(qp) and math.isfinite(total) and total > 0:
            if qp > 0:
                out.append(
                    f"{strict} spends {100 * qp / total:.0f} % of its median step inside QP "
                    f"solver calls, {100 * (1 - qp / total):.0f} % in tpqp's own code."
                )
    return out


def _verdict(scenario: str, records: dict[str, BackendRecord], criterion: str) -> Verdict:
    excluded: dict[str, str] = {}
    eligible: dict[str, list[BackendRecord]] = {"strict": [], "regularized/soft": []}
    for name, r in records.items():
        reason = r.exclusion()
        if reason is not None:
            excluded[name] = reason
            continue
        eligible["strict" if r.family == "strict" else "regularized/soft"].append(r)
    best: dict[str, str | None] = {}
    tied: dict[str, list[str]] = {}
    ranking: dict[str, list[tuple[str, float, float, float]]] = {}
    for category, members in eligible.items():
        best[category], tied[category], ranking[category] = _rank(members, criterion)
    converged = [r for r in records.values() if r.all_converged and r.completed]
    smooth, smooth_tied, _ = _rank(converged, "smoothness")
    return Verdict(
        scenario, criterion, best, tied, (smooth, smooth_tied), ranking, excluded,
        _flags(records), _why(records, best), records,
    )  # fmt: skip


def _overall(verdicts: Mapping[str, Verdict], criterion: str) -> Verdict:
    """Geometric mean over scenarios of median / the scenario's best, backends eligible in all."""
    best: dict[str, str | None] = {}
    tied: dict[str, list[str]] = {}
    ranking: dict[str, list[tuple[str, float, float, float]]] = {}
    excluded: dict[str, str] = {}
    for category in ("strict", "regularized/soft"):
        per = [{b: m for b, m, _, _ in v.ranking.get(category, [])} for v in verdicts.values()]
        common = set(per[0]) if per else set()
        for p in per[1:]:
            common &= set(p)
        everywhere = {b for p in per for b in p}
        for b in sorted(everywhere - common):
            missing = [s for s, p in zip(verdicts, per, strict=True) if b not in p]
            excluded[b] = f"not eligible on {', '.join(missing)}"
        scores = []
        for b in common:
            logs = [math.log(p[b] / min(p.values())) for p in per if min(p.values()) > 0]
            score = math.exp(sum(logs) / len(logs)) if logs else math.nan
            scores.append((b, score, score, score))
        scores.sort(key=lambda s: (s[1], s[0]))
        ranking[category] = scores
        best[category] = scores[0][0] if scores else None
        tied[category] = []
    smooth = [v.smoothest[0] for v in verdicts.values() if v.smoothest[0]]
    common_smooth = smooth[0] if smooth and all(s == smooth[0] for s in smooth) else None
    why = []
    for category in ("strict", "regularized/soft"):
        if ranking[category]:
            text = ", ".join(f"{b} {s:.2f}" for b, s, _, _ in ranking[category][:5])
            why.append(
                f"{category}: geometric mean over {len(verdicts)} scenarios of the median "
                f"{criterion} over the scenario's best eligible one's: {text}."
            )
    return Verdict("all scenarios", criterion, best, tied, (common_smooth, []), ranking,
                   excluded, {}, why, relative=True)  # fmt: skip


def recommend(
    source: Any,
    *,
    candidates: Sequence[str] | None = None,
    criteria: str = "speed",
    profile: str = "default",
    repeats: int = 5,
    options: Mapping[str, Mapping[str, Any]] | None = None,
) -> Recommendation:
    """Rank backends on a user's stacks or on ``tpqp bench`` results, and say why.

    Args:
        source: one of

            - a sequence of stacks (each a list of :class:`tpqp.Level`):
              every candidate solves every stack (timed, certified; see
              :func:`records_from_stacks`), one verdict named ``"stacks"``;
            - bench rows (dicts with the columns of
              :data:`tpqp.bench.schema.RESULT_COLUMNS`, typed as
              :func:`tpqp.bench.report.load_results` gives them);
            - a path to a ``tpqp bench`` output directory.
        candidates: backends to consider (default: every installed one for
            stacks, every one in the results otherwise).
        criteria: rank by ``"speed"`` (median solve time), ``"smoothness"``
            (median largest velocity jump) or ``"accuracy"`` (worst gap).
        profile: tolerance profile for stacks (solvers and certificate).
        repeats: timed solves per stack and candidate (stacks only).
        options: backend -> extra backend options (stacks only).

    Returns:
        The :class:`Recommendation`: a :class:`Verdict` per scenario and one
        across scenarios, with the rules of this module.

    Raises:
        TpqpError: an unknown criterion, an empty or unreadable source, an
            unknown candidate.
    """
    if criteria not in CRITERIA:
        raise TpqpError(f"criteria must be one of {', '.join(CRITERIA)}, got {criteria!r}")
    if isinstance(source, (str, Path)):
        from .bench.report import load_results

        source = load_results(source)[0]
    items = list(source)
    if not items:
        raise TpqpError("recommend: the source holds no stack and no result row")
    if isinstance(items[0], Mapping):
        grouped = records_from_rows(items)
        if candidates is not None:
            wanted = set(candidates)
            grouped = {s: {b: r for b, r in recs.items() if b.split(" (")[0] in wanted}
                       for s, recs in grouped.items()}  # fmt: skip
    else:
        from .backends import available_backends, get_spec

        names = list(candidates) if candidates is not None else available_backends()
        for name in names:
            get_spec(name)
        if int(repeats) < 1:
            raise TpqpError(f"repeats must be >= 1, got {repeats!r}")
        records = records_from_stacks(
            items, names, profile=profile, repeats=int(repeats), options=options
        )
        grouped = {"stacks": records}
    verdicts = {s: _verdict(s, recs, criteria) for s, recs in grouped.items() if recs}
    overall = _overall(verdicts, criteria) if len(verdicts) > 1 else None
    return Recommendation(verdicts, overall, criteria)
