"""Time per solve of the hierarchical-QP backends against DAQP's one-shot hierarchy.

The stacks: 13 variables, a hard box ``|ydot_i| <= b_i`` and 6 levels of 2-7
rows mixing equality rows, one-sided dampers and two-sided bands (about 40
rows, conflicts between levels common): sequence ``s`` is
``tpqp.problems.DriftingStack(s)``, whose step 0 is
``tpqp.problems.mixed_stack(default_rng(s), levels=6)`` and step ``t`` drifts
it slowly, ``J(t) = J + 0.01 t dJ`` with the bounds shifted by ``0.01 t d``, as
in a control loop. Every reusable solver (``tpqp.Solver``) sees the steps of
a sequence in order, so warm starts (proxqp's native objects) are realistic.

Measured per solve by ``tpqp.bench.timing.interleaved`` (round-robin, the
order rotated every step and every sequence), warm-up sequences excluded,
BLAS pinned to one thread (``tpqp.bench.environment.pin_blas_threads``):

1. ``daqp-hier``: DAQP's compiled one-shot hierarchy, the reference time;
2. a straightforward pure-Python cascade over quadprog (this script):
   level by level, higher equality rows stacked as equality constraints at
   their achieved values, higher inequality rows relaxed by their slack, a
   slack variable per row of the current level, one
   ``qpsolvers.solve_qp(..., solver="quadprog")`` per level and a final
   minimum-norm QP; quadprog gives up ("constraints are inconsistent",
   qpsolvers returns None) when the constraints active at the optimum are
   linearly dependent (equality rows at their achieved values plus held rows
   tight at their slack, more of them than n): those failures are counted,
   and re-run untimed to report the active set's size and rank;
3. one QP of that size (13 variables, the stack's ~40 rows as two-sided
   constraints with feasible bounds around a random point, ``H = I``, ``f``
   random, drawn from ``default_rng([s, 2])``) through
   ``qpsolvers.solve_qp(..., solver="daqp")`` and through ``daqp.solve``;
4. ``hqp-daqp`` and ``hqp-proxqp``: a reusable ``tpqp.Solver`` on tpqp's
   native path, the same with ``native=False`` (``qpsolvers``), and a cold
   ``tpqp.solve`` per call;
5. the generic ``hqp`` backend and every other installed ``hqp-*`` and
   ``weighted-*`` backend; the slow solvers (osqp, scs, highs, cvxpy) are
   timed at step 0 of each sequence only.

Medians and percentiles are of the successful solves (a failure often stops
early; failures are counted apart). Certificates (``tpqp.certify`` at the
default profile's ``certify_tol``) are computed outside the timed region, at
the first and last step of every sequence. Ratios are of medians within this
one run.

Usage: python benchmarks/bench_hqp.py [--stacks K] [--repeat R] [--quick]
"""

from __future__ import annotations

import argparse
import contextlib
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import tpqp
from tpqp._util import quiet
from tpqp.bench.environment import environment, pin_blas_threads
from tpqp.bench.timing import interleaved
from tpqp.problems import DRIFT, DriftingStack, stack_of_tasks
from tpqp.profiles import get_profile

N = 13
LEVELS = 6
#: solvers too slow to time at every step: step 0 of each sequence only
SLOW_SOLVERS = ("osqp", "scs", "highs", "cvxpy")
#: tolerance of the fast path / qpsolvers path comparison
SAME_TOL = 1e-6


# --- problems ---------------------------------------------------------------


@dataclass
class StackSequence:
    """A drifting stack (``levels(t)``) and one QP of its size per sequence."""

    seed: int
    stack: DriftingStack = field(init=False)
    f: np.ndarray = field(init=False)
    x0: np.ndarray = field(init=False)
    widths: tuple[np.ndarray, np.ndarray] = field(init=False)

    def __post_init__(self) -> None:
        self.stack = DriftingStack(self.seed, N, LEVELS)
        rng = np.random.default_rng([self.seed, 2])
        m = sum(level.m for level in self.stack.base)
        self.f = rng.standard_normal(N)
        self.x0 = rng.uniform(-0.2, 0.2, N)
        self.widths = (rng.uniform(0.1, 1.0, m), rng.uniform(0.1, 1.0, m))

    def levels(self, t: int) -> list[tpqp.Level]:
        return self.stack.levels(t)

    def single_qp(self, levels: list[tpqp.Level]) -> tuple[np.ndarray, ...]:
        """One QP of the stack's size: ``H = I``, ``f``, every row, feasible bounds."""
        C = np.vstack([lv.J for lv in levels])
        Cx = C @ self.x0
        return np.eye(N), self.f, C, Cx - self.widths[0], Cx + self.widths[1]


# --- the straightforward cascade --------------------------------------------


class NaiveFailure(Exception):
    """quadprog found no solution (``None``) at one QP of the cascade."""

    def __init__(self, where: str, why: str, rows: int, rank: int) -> None:
        super().__init__(f"{where}: {why}")
        self.where, self.why, self.rows, self.rank = where, why, rows, rank


def naive_quadprog_cascade(
    levels: list[tpqp.Level], eps: float = 1e-10, margin: float = 1e-9, diagnose: bool = False
) -> np.ndarray:
    """Lexicographic minimum-norm solution, the naive way, over quadprog.

    Level by level (hard levels first, as constraints): minimize the squared
    slack of the level's rows (``J y - w`` within the bounds, equality rows as
    equality constraints with their slack) plus ``eps ||y||^2`` (quadprog
    needs a positive definite cost), every higher equality row stacked as an
    equality constraint at its achieved value and every higher inequality row
    relaxed by its optimal slack (plus ``margin`` against round-off). Then the
    minimum-norm ``y`` under all of it. Raises :class:`NaiveFailure` (with
    ``diagnose``, saying whether the active set quadprog met was dependent).
    """
    import qpsolvers

    n = levels[0].n
    # constraints on y: A y = b, G y <= h (grow level by level)
    A = np.zeros((0, n))
    b = np.zeros(0)
    G = np.zeros((0, n))
    h = np.zeros(0)
    for level in levels:
        if not level.hard:
            continue
        eq = level.lower == level.upper
        A, b = np.vstack([A, level.J[eq]]), np.concatenate([b, level.lower[eq]])
        up, lo = np.isfinite(level.upper) & ~eq, np.isfinite(level.lower) & ~eq
        G = np.vstack([G, level.J[up], -level.J[lo]])
        h = np.concatenate([h, level.upper[up], -level.lower[lo]])
    y = None
    for level in levels:
        if level.hard:
            continue
        J, lo_b, up_b = level.J, level.lower, level.upper
        m = J.shape[0]
        eq = lo_b == up_b
        up, lo = np.isfinite(up_b) & ~eq, np.isfinite(lo_b) & ~eq
        # x = [y; w], cost 1/2 (eps ||y||^2 + ||w||^2)
        P = np.diag(np.concatenate([np.full(n, eps), np.ones(m)]))
        q = np.zeros(n + m)
        Jw = np.hstack([J, -np.eye(m)])
        Ax = np.vstack([np.hstack([A, np.zeros((A.shape[0], m))]), Jw[eq]])
        bx = np.concatenate([b, lo_b[eq]])
        Gx = np.vstack([np.hstack([G, np.zeros((G.shape[0], m))]), Jw[up], -Jw[lo]])
        hx = np.concatenate([h, up_b[up], -lo_b[lo]])
        x = qpsolvers.solve_qp(
            P,
            q,
            Gx if hx.size else None,
            hx if hx.size else None,
            Ax if bx.size else None,
            bx if bx.size else None,
            solver="quadprog",
        )
        if x is None:
            raise NaiveFailure(f"level {level.name}", *_why(A, G, h, y, diagnose))
        y = x[:n]
        Jy = J @ y
        w = Jy - np.clip(Jy, lo_b, up_b)
        # hold the level at what it achieved
        A, b = np.vstack([A, J[eq]]), np.concatenate([b, Jy[eq]])
        G = np.vstack([G, J[up], -J[lo]])
        hold_up = up_b[up] + np.maximum(w[up], 0.0) + margin
        hold_lo = lo_b[lo] + np.minimum(w[lo], 0.0) - margin
        h = np.concatenate([h, hold_up, -hold_lo])
    x = qpsolvers.solve_qp(
        np.eye(n),
        np.zeros(n),
        G if h.size else None,
        h if h.size else None,
        A if b.size else None,
        b if b.size else None,
        solver="quadprog",
    )
    if x is None:
        raise NaiveFailure("minimum norm", *_why(A, G, h, y, diagnose))
    return x


def _why(A, G, h, y, diagnose: bool) -> tuple[str, int, int]:
    """Why quadprog found no solution: is the active set at the last point dependent?

    ``y`` (the last level's answer, 0 before the first) satisfies every
    stacked constraint; the higher equality rows and the inequality rows
    tight there (a violated row held at its slack, a box row at its bound)
    are the active set quadprog works from. More of them than their rank is
    the degenerate case its dual active-set method gives up on ("constraints
    are inconsistent"). Returns the verdict, the active rows and their rank.
    """
    if not diagnose:
        return "no solution", 0, 0
    y = np.zeros(A.shape[1]) if y is None else y
    active = np.vstack([A, G[G @ y - h > -1e-7]])
    rank = int(np.linalg.matrix_rank(active)) if active.size else 0
    kind = "dependent" if rank < active.shape[0] else "independent"
    return f"no solution, {kind} active set", active.shape[0], rank


# --- methods ----------------------------------------------------------------


@dataclass
class Method:
    """One timed call ``call(levels, qp) -> answer or None`` and its records."""

    name: str
    call: Callable
    every_step: bool = True  # False: step 0 of each sequence only
    hierarchy: bool = True  # its answer is a ydot to certify
    times: dict[tuple[int, int], int] = field(default_factory=dict)  # (s, t) -> ns, solved
    calls: int = 0
    failures: int = 0
    answers: dict[tuple[int, int], np.ndarray | None] = field(default_factory=dict)
    reasons: dict[str, int] = field(default_factory=dict)
    gaps: list[float] = field(default_factory=list)
    over_tol: int = 0
    cert_failed: int = 0


def solver_call(backend: str, **options) -> Callable:
    solver = tpqp.Solver(backend, on_failure="return", **options)

    def call(levels, qp):
        solution = solver.solve(levels)
        return solution.ydot if solution.ok else solution

    return call


def cold_call(backend: str) -> Callable:
    def call(levels, qp):
        solution = tpqp.solve(levels, backend, on_failure="return")
        return solution.ydot if solution.ok else solution

    return call


def naive_call(levels, qp):
    try:
        return naive_quadprog_cascade(levels)
    except NaiveFailure as error:
        return str(error).split(":", 1)[-1].strip()
    except Exception as error:  # quadprog's ValueError, qpsolvers' errors
        return f"{type(error).__name__}: {error}"


def qpsolvers_daqp_call(levels, qp):
    import qpsolvers

    H, f, C, lo, hi = qp
    return qpsolvers.solve_qp(H, f, np.vstack([C, -C]), np.concatenate([hi, -lo]), solver="daqp")


def daqp_call(levels, qp):
    import daqp

    H, f, C, lo, hi = qp
    x, _, exitflag, _ = daqp.solve(H, f, C, hi, lo)
    return np.array(x) if exitflag == 1 else f"exitflag {exitflag}"


def build_methods() -> list[Method]:
    available = tpqp.available_backends()
    methods = [
        Method("daqp-hier", solver_call("daqp-hier")),
        Method("naive quadprog cascade", naive_call),
        Method("1 QP: qpsolvers.solve_qp daqp", qpsolvers_daqp_call, hierarchy=False),
        Method("1 QP: daqp.solve", daqp_call, hierarchy=False),
    ]
    for solver in ("daqp", "proxqp"):
        backend = f"hqp-{solver}"
        if backend not in available:
            continue
        methods += [
            Method(f"{backend} Solver native", solver_call(backend)),
            Method(f"{backend} Solver native=False", solver_call(backend, native=False)),
            Method(f"{backend} tpqp.solve (cold)", cold_call(backend)),
        ]
    skip = {"daqp-hier", "hqp-daqp", "hqp-proxqp"}
    for backend in available:
        if backend in skip or not (backend == "hqp" or backend.startswith(("hqp-", "weighted-"))):
            continue
        slow = backend.split("-", 1)[-1] in SLOW_SOLVERS
        methods.append(Method(backend, solver_call(backend), every_step=not slow))
    return methods


# --- the 30-variable stack of tasks ------------------------------------------


def stack_of_tasks_timing(repeat: int) -> list[str]:
    """Median solve time of each exact backend on the stack of tasks, by ratio (lines)."""
    levels = stack_of_tasks()
    names = ["daqp-hier", "hqp", "hqp-daqp", "hqp-quadprog"]
    variants = [(name, {}) for name in names] + [("hqp-daqp", {"polish": False})]
    solvers = {
        name + (" polish=False" if opts else ""): tpqp.Solver(name, on_failure="return", **opts)
        for name, opts in variants
    }
    last: dict[str, tpqp.Solution] = {}
    shares: dict[str, list[float]] = {label: [] for label in solvers}

    def case(label: str) -> Callable[[], str]:
        def call() -> str:
            last[label] = solvers[label].solve(levels)
            return label

        return call

    def ok(label: str) -> bool:  # outside the timed region
        solution = last[label]
        shares[label].append(solution.qp_time / max(solution.solve_time, 1e-12))
        return solution.ok

    # one warm-up round: numba compile or cache load
    timings = interleaved({label: case(label) for label in solvers}, max(repeat, 5), 1, ok=ok)
    ref = float(np.median(timings["daqp-hier"]))
    tol = get_profile("default").certify_tol
    lines = ["", "stack of tasks (n = 30, a box of 30 narrow intervals, then 3+3+6+6 eq. rows):"]
    for label in solvers:
        solution, t = last[label], timings[label]
        cert = tpqp.certify(levels, solution.ydot, tol=tol) if solution.ok else None
        state = "solved" if solution.ok else solution.status.value
        gap = f"{cert.worst_gap:.1e}" if cert is not None else "-"
        median = float(np.median(t)) if t.size else float("nan")
        lines.append(
            f"  {label:<24} {median / 1e3:>9.1f} us  /daqp-hier {median / ref:6.2f}"
            f"  qp share {np.median(shares[label]):4.0%}  {state}, worst gap {gap}"
        )
    return lines


# --- run --------------------------------------------------------------------


def run(methods: list[Method], sequences: list[StackSequence], steps: int, record: bool) -> None:
    """Every method on every step of every sequence, timed by ``timing.interleaved``.

    One round per step: each method is called once per step, in an order
    rotated by one place per step and per sequence (no method always goes
    first at step 0, where the slow solvers join in).
    """
    for s, seq in enumerate(sequences):
        stacks = []
        for t in range(steps):
            levels = seq.levels(t)
            stacks.append((levels, seq.single_qp(levels)))
        shift = s % len(methods)
        rotated = methods[shift:] + methods[:shift]
        time_steps(rotated, stacks, s, 0, 1, record)
        if steps > 1:
            time_steps([m for m in rotated if m.every_step], stacks, s, 1, steps - 1, record)


def time_steps(
    group: list[Method], stacks: list[tuple], s: int, first: int, count: int, record: bool
) -> None:
    """Steps ``first .. first + count - 1`` of sequence ``s``, interleaved over ``group``.

    The answers are kept outside the timed region, by the ``ok`` predicate.
    """
    step = dict.fromkeys((m.name for m in group), first)

    def case(method: Method) -> Callable[[], tuple[Method, int, Any]]:
        def call() -> tuple[Method, int, Any]:
            t = step[method.name]
            step[method.name] = t + 1
            return method, t, method.call(*stacks[t])

        return call

    def ok(value: tuple[Method, int, Any]) -> bool:
        method, t, out = value
        solved = isinstance(out, np.ndarray)
        if record:
            method.answers[s, t] = out if solved else None
            if not solved:
                reason = failure_reason(out, stacks[t][0])
                method.reasons[reason] = method.reasons.get(reason, 0) + 1
        return solved

    timings = interleaved({m.name: case(m) for m in group}, count, 0, ok=ok)
    if not record:
        return
    for method in group:
        method.calls += count
        method.failures += timings.failures[method.name]
        steps = range(first, first + count)
        solved = [t for t in steps if method.answers.get((s, t)) is not None]
        for t, ns in zip(solved, timings[method.name], strict=True):
            method.times[s, t] = int(ns)


def failure_reason(out, levels: list[tpqp.Level]) -> str:
    if out is None:
        return "None"
    if isinstance(out, str):
        return out
    if out.failed_level is None:
        where = "minimum norm" if out.partial else "whole problem"
    else:
        where = f"level {levels[out.failed_level].name}"
    return f"{where}: {out.status.value} ({out.native_status})"


def certify_all(methods, sequences, steps, tol) -> None:
    for s, seq in enumerate(sequences):
        for t in sorted({0, steps - 1}):
            levels = seq.levels(t)
            for method in methods:
                ydot = method.answers.get((s, t))
                if not method.hierarchy or ydot is None:
                    continue
                cert = tpqp.certify(levels, ydot, tol)
                method.cert_failed += bool(cert.failed_levels)
                gap = max(cert.worst_gap, cert.hard_violation)
                if np.isfinite(gap):
                    method.gaps.append(gap)
                    method.over_tol += gap > tol


def diagnose_naive(method: Method, sequences: list[StackSequence]) -> None:
    """Re-run the naive cascade's failed steps, untimed, to say why they failed."""
    method.reasons = {}
    sizes: dict[str, list[tuple[int, int]]] = {}
    for (s, t), answer in sorted(method.answers.items()):
        if answer is not None:
            continue
        try:
            naive_quadprog_cascade(sequences[s].levels(t), diagnose=True)
            reason = "passed when re-run"
        except NaiveFailure as error:
            reason = f"{error.where}: {error.why}"
            sizes.setdefault(reason, []).append((error.rows, error.rank))
        except Exception as error:
            reason = f"{type(error).__name__}: {error}"
        method.reasons[reason] = method.reasons.get(reason, 0) + 1
    for reason, pairs in sizes.items():
        rows, ranks = zip(*pairs, strict=True)
        count = method.reasons.pop(reason)
        detail = f"{min(rows)}-{max(rows)} active rows of rank {min(ranks)}-{max(ranks)}"
        method.reasons[f"{reason} ({detail})"] = count


def compare(a: Method, b: Method) -> str:
    """Max |a - b| over the steps both solved, and the steps only one solved."""
    diffs, only_a, only_b = [], 0, 0
    for key, xa in a.answers.items():
        if key not in b.answers:
            continue
        xb = b.answers[key]
        if xa is None and xb is not None:
            only_a += 1
        elif xb is None and xa is not None:
            only_b += 1
        elif xa is not None:
            diffs.append(float(np.abs(xa - xb).max()))
    far = sum(d > SAME_TOL for d in diffs)
    worst = f"{max(diffs):.1e}" if diffs else "-"
    verdict = "identical" if not far else f"DIFFER on {far}"
    return (
        f"{a.name} vs {b.name}: {len(diffs)} steps both solved, max |diff| {worst} -> "
        f"{verdict}; failed only in the first: {only_a}, only in the second: {only_b}"
    )


def median(times: dict[tuple[int, int], int]) -> float:
    return float(np.median(list(times.values()))) if times else float("nan")


def ratio(a: float, b: float) -> str:
    """``a / b`` for the table, "-" when either has no solved call."""
    return f"{a / b:.2f}" if np.isfinite(a) and np.isfinite(b) else "-"


@contextlib.contextmanager
def silenced() -> Iterator[None]:
    """What the solvers print (osqp's polish notes, HiGHS' banner) and their warnings."""
    with quiet(descriptor=True), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stacks", type=int, default=30, help="sequences K (default 30)")
    parser.add_argument("--repeat", type=int, default=20, help="steps R per sequence (20)")
    parser.add_argument("--quick", action="store_true", help="4 sequences of 4 steps")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first sequence")
    args = parser.parse_args()
    if args.quick:
        args.stacks, args.repeat = min(args.stacks, 4), min(args.repeat, 4)
    steps = max(args.repeat, 1)
    tol = get_profile("default").certify_tol
    pinned = pin_blas_threads(1, backends=tpqp.available_backends())
    wall = time.perf_counter()

    methods = build_methods()
    sequences = [StackSequence(args.seed + k) for k in range(args.stacks)]
    warmup = [StackSequence(10_000 + k) for k in range(3)]
    with silenced():
        run(methods, warmup, 3, record=False)
        run(methods, sequences, steps, record=True)
    timed = time.perf_counter() - wall
    with silenced():
        certify_all(methods, sequences, steps, tol)
        diagnose_naive(methods[1], sequences)
    certified = time.perf_counter() - wall - timed

    rows = [sum(lv.m for lv in seq.levels(0)) for seq in sequences]
    env = environment()
    dirty = {"true": ", tpqp/ modified", "false": ""}.get(env["git_dirty"], "")
    print(f"tpqp {env['tpqp_version']} (git {env['git_commit'][:12]}{dirty}); {env['cpu_model']}")
    print(
        f"stacks: n = {N}, hard box + {LEVELS} mixed levels, {min(rows)}-{max(rows)} rows "
        f"(median {int(np.median(rows))}); {args.stacks} sequences x {steps} drifting steps "
        f"(J + {DRIFT} t dJ), interleaved; BLAS threads = {pinned['requested']}"
    )
    print(
        f"slow solvers ({', '.join(SLOW_SOLVERS)}): timed at step 0 of each sequence only "
        f"(1 repeat, {args.stacks} solves)"
    )
    print(
        f"certificates: tpqp.certify at certify_tol = {tol:g} (default profile), steps 0 and "
        f"{steps - 1}, outside the timed region"
    )
    print("medians and p95 of the solved calls (a failure often stops early: counted apart)")
    ref = median(methods[0].times)
    naive = median(methods[1].times)
    header = (
        f"{'method':<34} {'median[us]':>10} {'p95[us]':>9} {'/daqp-hier':>10} {'/naive':>7} "
        f"{'failures':>10} {'worst gap':>10} {'gap>tol':>8}"
    )
    print()
    print(header)
    print("-" * len(header))
    for method in methods:
        med = median(method.times)
        p95 = float(np.percentile(list(method.times.values()), 95)) if method.times else np.nan
        fails = f"{method.failures}/{method.calls}"
        if method.hierarchy and method.gaps:
            gap = f"{max(method.gaps):.1e}"
            over = f"{method.over_tol}/{len(method.gaps)}"
        else:
            gap, over = "-", "-"
        if method.cert_failed:
            over += f" ({method.cert_failed} ref failed)"
        print(
            f"{method.name:<34} {med / 1e3:>10.1f} {p95 / 1e3:>9.1f} {ratio(med, ref):>10} "
            f"{ratio(med, naive):>7} {fails:>10} {gap:>10} {over:>8}"
        )
    print("(/daqp-hier, /naive: this method's median over the reference's; < 1 is faster)")

    by_name = {method.name: method for method in methods}
    print()
    print("fast path gain (median of the qpsolvers path / median of the fast path):")
    pairs = [
        ("1 QP: qpsolvers.solve_qp daqp", "1 QP: daqp.solve"),
        ("hqp-daqp Solver native=False", "hqp-daqp Solver native"),
        ("hqp-daqp tpqp.solve (cold)", "hqp-daqp Solver native"),
        ("hqp-proxqp Solver native=False", "hqp-proxqp Solver native"),
        ("hqp-proxqp tpqp.solve (cold)", "hqp-proxqp Solver native"),
    ]
    pairs = [(a, b) for a, b in pairs if a in by_name and b in by_name]
    for slow, fast in pairs:
        a, b = by_name[slow].times, by_name[fast].times
        gain = median(a) / median(b)
        both = [key for key in a if key in b]
        paired = np.median([a[key] / b[key] for key in both]) if both else np.nan
        print(f"  {fast:<30} over {slow:<32} x{gain:5.2f} (median paired ratio x{paired:.2f})")
    print()
    print(f"same answers (within {SAME_TOL:g}, every step; first = fast path):")
    for slow, fast in pairs:
        print("  " + compare(by_name[fast], by_name[slow]))

    print()
    print("failure reasons:")
    for method in methods:
        for reason, count in sorted(method.reasons.items(), key=lambda item: -item[1]):
            print(f"  {method.name:<34} {count:>4} x {reason}")
    if not any(method.reasons for method in methods):
        print("  none")
    with silenced():
        lines = stack_of_tasks_timing(steps)
    print("\n".join(lines))
    print()
    print(f"wall time: {timed:.1f} s timed runs, {certified:.1f} s certificates")


if __name__ == "__main__":
    main()
