"""One level QP: DAQP's C API from compiled code against ``daqp.solve`` from Python.

The QPs are the level QPs the cascade solves (recorded from ``hqp-daqp`` with
``kernel="numpy"``: every call of its daqp adapter) on two problems, as in
``benchmarks/bench_cascade.py``:

- the 41-row hierarchy: 13 variables, a hard box and 6 levels of 2-7 mixed
  rows (step 0 of ``tpqp.problems.DriftingStack(seed)``);
- the 30-variable stack of tasks (``tpqp.problems.stack_of_tasks(seed)``).

Methods, per QP, with the settings of the default profile (as ``hqp-daqp``):

1. ``solve_dense (compiled)``: :func:`tpqp.kernels.daqp_c.solve_dense`
   called in a compiled loop (workspace buffers reused);
2. ``solve_dense + certify``: the same, then :func:`certify_kkt`;
3. ``daqp.solve (Python)``: daqp's Cython wrapper called from Python on the
   same arrays;
4. ``DAQP internal``: the setup and solve time DAQP measures inside
   ``daqp_quadprog`` (its own clock), the floor of any caller;
5. ``solve_dense eps_prox=0``: method 1 without the proximal iterations
   (exact on a positive definite ``H``; the level QPs have the Tikhonov
   term), for comparison.

Timing: CPU time (``time.process_time``) of ``--calls`` consecutive calls,
divided by the number of calls; the methods interleaved in a random order at
every repetition; medians per method over QPs and repetitions; ratios are of
medians within this one process. ``per solve`` sums the medians of the QPs of
one stack (the QP time of one cascade solve).

``--quadprog``: the same for quadprog, on the level QPs ``hqp-quadprog``
(``kernel="numpy"``) hands to its quadprog adapter:

1. ``quadprog_c (compiled)``: :func:`tpqp.kernels.quadprog_c.solve_dense`
   called in a compiled loop (workspace buffers reused);
2. ``quadprog_c margin=1e-10``: the same with the inequality sides moved out
   by ``1e-10 (1 + |bound|)`` (no false "no solution" on these QPs);
3. ``solve_qp (Python)``: ``quadprog.solve_qp`` from Python on the one-sided
   rows built once outside the timing (the floor of a Python caller);
4. ``tpqp adapter``: tpqp's quadprog adapter (``tpqp/qp/quadprog_.py``), as
   ``hqp-quadprog`` calls it (split rows, call, result object);
5. ``daqp_c (compiled)``: method 1 of the daqp section on the same QPs.

``--warm``: DAQP's warm start (``sense`` flags,
:func:`tpqp.kernels.daqp_c.solve_dense_warm`) on the same level QPs, with the
settings the compiled cascade gives DAQP (``tpqp.kernels.cascade.solver_settings``):

1. ``cold``: :func:`solve_dense` (DAQP starts from the equality rows);
2. ``warm: feasible start``: started from the rows at a bound at the level
   QP's feasible start (``z = 0``, each slack at the row's current
   violation), the independent ones (the cascade's guess for a level's first call);
3. ``warm: answer's set``: started from the cold answer's working set on
   ``f`` shifted as a proximal round shifts it (the cascade's guess for a round).

Per method: the median time per QP, DAQP's mean iterations per call, and
how many calls DAQP answered (exit flag 1) and its multipliers certify. A
level QP whose feasible start is a degenerate vertex (more rows at a bound
than variables, spanning all of them; or so for the held rows alone in
``z``) is counted apart: the cascade gives it to the primal active set.

Usage: python benchmarks/bench_qp_c.py [--stacks K] [--repeat R] [--calls N] [--quadprog | --warm]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

import tpqp  # noqa: E402
from tpqp.kernels.daqp_c import (  # noqa: E402
    AVAILABLE,
    REASON,
    SENSE_EQUALITY,
    certify_kkt,
    make_settings,
    make_workspace,
    solve_dense,
    solve_dense_warm,
)
from tpqp.problems import DriftingStack, stack_of_tasks  # noqa: E402
from tpqp.qp import daqp_ as daqp_adapter  # noqa: E402
from tpqp.qp.table import solver_settings  # noqa: E402

QP = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def record(levels: list[tpqp.Level]) -> list[QP]:
    """The level QPs ``hqp-daqp`` (Python cascade) hands to daqp on ``levels``."""
    seen: list[QP] = []
    original = daqp_adapter.DAQPAdapter.solve

    def spy(self, H, f, C, lo, hi, slot, time_limit):  # type: ignore[no-untyped-def]
        arrays = (np.array(a, dtype=np.float64, order="C") for a in (H, f, C, lo, hi))
        seen.append(tuple(arrays))  # type: ignore[arg-type]
        return original(self, H, f, C, lo, hi, slot, time_limit)

    daqp_adapter.DAQPAdapter.solve = spy  # type: ignore[method-assign]
    try:
        tpqp.Solver("hqp-daqp", kernel="numpy", on_failure="return").solve(levels)
    finally:
        daqp_adapter.DAQPAdapter.solve = original  # type: ignore[method-assign]
    return seen


@njit(cache=True)
def _loop(H, f, C, lo, hi, settings, problem, result, x, lam, sense, calls, certify):
    flag = 0
    for _ in range(calls):
        xs, ls, flag, _it = solve_dense(H, f, C, lo, hi, settings, problem, result, x, lam, sense)
        if certify:
            certify_kkt(H, f, C, lo, hi, xs, ls)
    return flag


def timing(stacks: int, repeat: int, calls: int) -> None:
    import daqp

    rng = np.random.default_rng(0)
    kwargs = solver_settings("daqp", "default")
    settings = make_settings(
        kwargs["primal_tol"], kwargs["iter_limit"], kwargs["eps_prox"], kwargs["time_limit"]
    )
    work = make_workspace(128, 128)
    problems = {
        "41-row hierarchy (n=13)": [DriftingStack(s).levels(0) for s in range(stacks)],
        "stack of tasks (n=30)": [stack_of_tasks(s) for s in range(stacks)],
    }
    plain = make_settings(kwargs["primal_tol"], kwargs["iter_limit"], 0.0, kwargs["time_limit"])
    labels = [
        "solve_dense (compiled)",
        "solve_dense + certify",
        "daqp.solve (Python)",
        "DAQP internal",
        "solve_dense eps_prox=0",
    ]
    for title, cases in problems.items():
        per_qp: list[list[float]] = [[] for _ in labels]
        per_solve: list[list[float]] = [[] for _ in labels]
        shapes: list[tuple[int, int]] = []
        certified = 0
        certified_plain = 0
        plain_flags: dict[int, int] = {}
        total = 0
        for levels in cases:
            qps = record(levels)
            stack_medians = np.zeros(len(labels))
            for H, f, C, lo, hi in qps:
                shapes.append(C.shape)
                sense = np.where(lo == hi, SENSE_EQUALITY, 0).astype(np.intc)
                xs, ls, flag, _ = solve_dense(H, f, C, lo, hi, settings, *work)
                total += 1
                certified += bool(certify_kkt(H, f, C, lo, hi, xs, ls)[0])
                xs, ls, flag, _ = solve_dense(H, f, C, lo, hi, plain, *work)
                plain_flags[flag] = plain_flags.get(flag, 0) + 1
                certified_plain += flag == 1 and bool(certify_kkt(H, f, C, lo, hi, xs, ls)[0])

                def compiled(certify: bool, s=settings, H=H, f=f, C=C, lo=lo, hi=hi) -> None:
                    _loop(H, f, C, lo, hi, s, *work, calls, certify)

                def python(H=H, f=f, C=C, lo=lo, hi=hi, sense=sense) -> None:
                    for _ in range(calls):
                        daqp.solve(H, f, C, hi, lo, sense, **kwargs)

                compiled(False)
                compiled(True)
                compiled(False, plain)
                python()  # warm
                samples: list[list[float]] = [[] for _ in labels]
                for _ in range(repeat):
                    for i in rng.permutation([0, 1, 2, 4]):
                        start = time.process_time()
                        if i == 2:
                            python()
                        elif i == 4:
                            compiled(False, plain)
                        else:
                            compiled(bool(i))
                        samples[i].append((time.process_time() - start) / calls)
                    info = daqp.solve(H, f, C, hi, lo, sense, **kwargs)[3]
                    samples[3].append(info["setup_time"] + info["solve_time"])
                for i in range(len(labels)):
                    per_qp[i].extend(samples[i])
                    stack_medians[i] += float(np.median(samples[i]))
            for i in range(len(labels)):
                per_solve[i].append(stack_medians[i])
        ref = float(np.median(per_qp[2]))
        m = [s[0] for s in shapes]
        n = [s[1] for s in shapes]
        print(
            f"\n{title}: {len(cases)} stacks, {total} level QPs "
            f"({min(n)}-{max(n)} variables, {min(m)}-{max(m)} rows), "
            f"{repeat} repetitions x {calls} calls, CPU-time medians; "
            f"certified by certify_kkt: {certified}/{total} "
            f"(eps_prox=0: {certified_plain}/{total}, exit flags {plain_flags})"
        )
        print(f"  {'method':<24} {'per QP[us]':>10} {'/daqp.solve':>11} {'per solve[us]':>13}")
        for i, label in enumerate(labels):
            t = float(np.median(per_qp[i]))
            s = float(np.median(per_solve[i]))
            print(f"  {label:<24} {t * 1e6:>10.2f} {t / ref:>11.2f} {s * 1e6:>13.1f}")


def feasible_start(
    H: np.ndarray, C: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, int]:
    """The level QP's feasible start ``z = 0``, each slack at its row's violation, and ``r``.

    The slack columns are the last ones, each with a single entry ``-1`` (in
    its level row); at ``z = 0`` that row reads ``-w``, so ``w`` starts at
    ``-clip(0, lo, hi)``. ``r`` is the number of ``z`` columns.
    """
    n = H.shape[0]
    x0 = np.zeros(n)
    r = n
    for j in range(n - 1, -1, -1):
        col = C[:, j]
        rows = np.flatnonzero(col)
        if rows.size != 1 or col[rows[0]] != -1.0:
            break
        i = rows[0]
        x0[j] = -min(max(0.0, lo[i]), hi[i])
        r = j
    return x0, r


@njit(cache=True)
def _loop_warm(H, f, C, lo, hi, settings, problem, result, x, lam, sense, start, calls, warm):
    flag = 0
    iters = 0
    for _ in range(calls):
        if warm:
            _xs, _ls, flag, iters = solve_dense_warm(
                H, f, C, lo, hi, settings, problem, result, x, lam, sense, start
            )
        else:
            _xs, _ls, flag, iters = solve_dense(
                H, f, C, lo, hi, settings, problem, result, x, lam, sense
            )
    return flag, iters


def timing_warm(stacks: int, repeat: int, calls: int) -> None:
    from tpqp.kernels.cascade import _working_guess, solver_settings
    from tpqp.profiles import get_profile

    rng = np.random.default_rng(0)
    settings = solver_settings("daqp", get_profile("default"))
    regularization = float(tpqp.Solver("hqp-daqp").backend.regularization)
    work = make_workspace(128, 128)
    problems = {
        "41-row hierarchy (n=13)": [DriftingStack(s).levels(0) for s in range(stacks)],
        "stack of tasks (n=30)": [stack_of_tasks(s) for s in range(stacks)],
    }
    labels = ["cold", "warm: feasible start", "warm: answer's set"]
    for title, cases in problems.items():
        times: list[list[float]] = [[] for _ in labels]
        iters: list[list[int]] = [[] for _ in labels]
        answered = [0 for _ in labels]
        total = 0
        vertices = 0
        for levels in cases:
            for H, f, C, lo, hi in record(levels):
                m = C.shape[0]
                x0, r = feasible_start(H, C, lo, hi)
                guess = np.zeros(max(m, 1), dtype=np.int64)
                tight, rank = _working_guess(C, lo, hi, x0, 1e-9, guess)
                # the cascade's test: a degenerate vertex of all rows, or of the held
                # rows (no slack column) alone in z
                held = ~(C[:, r:] != 0).any(axis=1)
                pin = np.zeros(max(m, 1), dtype=np.int64)
                Ch = np.ascontiguousarray(C[held][:, :r])
                held_tight, held_rank = _working_guess(
                    Ch, lo[held].copy(), hi[held].copy(), np.zeros(r), 1e-9, pin
                )
                held_vertex = 0 < r < held.sum() and held_rank == r and held_tight > r
                if (rank == H.shape[0] and tight > H.shape[0]) or held_vertex:
                    vertices += 1
                    continue
                total += 1
                xs, ls, flag, _ = solve_dense(H, f, C, lo, hi, settings, *work)
                answer = np.sign(ls).astype(np.int64)
                shifted = f.copy()
                shifted[:r] -= regularization * xs[:r]  # a proximal round's shift
                runs = [
                    (f, guess, False),
                    (f, guess, True),
                    (shifted, answer, True),
                ]
                for i, (g, start, warm) in enumerate(runs):
                    xs, ls, flag, it = (
                        solve_dense_warm(H, g, C, lo, hi, settings, *work, start)
                        if warm
                        else solve_dense(H, g, C, lo, hi, settings, *work)
                    )
                    iters[i].append(it)
                    answered[i] += flag == 1 and bool(certify_kkt(H, g, C, lo, hi, xs, ls)[0])
                    _loop_warm(H, g, C, lo, hi, settings, *work, start, 1, warm)
                for _ in range(repeat):
                    for i in rng.permutation(len(runs)):
                        g, start, warm = runs[i]
                        t0 = time.process_time()
                        _loop_warm(H, g, C, lo, hi, settings, *work, start, calls, warm)
                        times[i].append((time.process_time() - t0) / calls)
        print(
            f"\n{title}: {len(cases)} stacks, {total} level QPs (and {vertices} with a "
            f"degenerate vertex start, left out), {repeat} repetitions x {calls} calls, "
            "CPU-time medians"
        )
        head = f"  {'method':<24} {'per QP[us]':>10} {'/cold':>6} {'iterations':>10}"
        print(f"{head} {'answered':>9}")
        ref = float(np.median(times[0]))
        for i, label in enumerate(labels):
            t = float(np.median(times[i]))
            print(
                f"  {label:<24} {t * 1e6:>10.2f} {t / ref:>6.2f} "
                f"{np.mean(iters[i]):>10.1f} {answered[i]:>5}/{total}"
            )


def record_quadprog(levels: list[tpqp.Level]) -> list[QP]:
    """The level QPs ``hqp-quadprog`` (Python cascade) hands to quadprog on ``levels``."""
    from tpqp.qp import quadprog_ as quadprog_adapter

    seen: list[QP] = []
    original = quadprog_adapter.QuadprogAdapter.solve

    def spy(self, H, f, C, lo, hi, slot, time_limit):
        arrays = (np.array(a, dtype=np.float64, order="C") for a in (H, f, C, lo, hi))
        seen.append(tuple(arrays))  # type: ignore[arg-type]
        return original(self, H, f, C, lo, hi, slot, time_limit)

    quadprog_adapter.QuadprogAdapter.solve = spy  # type: ignore[method-assign]
    try:
        tpqp.Solver("hqp-quadprog", kernel="numpy", on_failure="return").solve(levels)
    finally:
        quadprog_adapter.QuadprogAdapter.solve = original  # type: ignore[method-assign]
    return seen


def timing_quadprog(stacks: int, repeat: int, calls: int) -> None:
    import quadprog

    from tpqp.kernels import quadprog_c
    from tpqp.profiles import get_profile
    from tpqp.qp.quadprog_ import QuadprogAdapter
    from tpqp.qp.table import SOLVERS

    if not quadprog_c.AVAILABLE:
        raise SystemExit(f"quadprog from compiled code is not available: {quadprog_c.REASON}")

    @njit
    def loop(H, f, C, lo, hi, fwork, iwork, x, lam, calls, margin):
        status = 0
        for _ in range(calls):
            status = quadprog_c.solve_dense(H, f, C, lo, hi, fwork, iwork, x, lam, margin)[2]
        return status

    adapter = QuadprogAdapter(SOLVERS["quadprog"], get_profile("default"))
    rng = np.random.default_rng(0)
    work = quadprog_c.make_workspace(128, 128)
    kwargs = solver_settings("daqp", "default")
    settings = make_settings(
        kwargs["primal_tol"], kwargs["iter_limit"], kwargs["eps_prox"], kwargs["time_limit"]
    )
    daqp_work = make_workspace(128, 128)
    problems = {
        "41-row hierarchy (n=13)": [DriftingStack(s).levels(0) for s in range(stacks)],
        "stack of tasks (n=30)": [stack_of_tasks(s) for s in range(stacks)],
    }
    labels = [
        "quadprog_c (compiled)",
        "quadprog_c margin=1e-10",
        "solve_qp (Python)",
        "tpqp adapter",
        "daqp_c (compiled)",
    ]
    for title, cases in problems.items():
        per_qp: list[list[float]] = [[] for _ in labels]
        per_solve: list[list[float]] = [[] for _ in labels]
        shapes: list[tuple[int, int]] = []
        no_solution = [0, 0]
        total = 0
        for levels in cases:
            qps = record_quadprog(levels)
            stack_medians = np.zeros(len(labels))
            for H, f, C, lo, hi in qps:
                shapes.append(C.shape)
                total += 1
                eq = lo == hi
                up, low = np.isfinite(hi) & ~eq, np.isfinite(lo) & ~eq
                A = np.vstack([C[eq], -C[up], C[low]]).T.copy()
                b = np.concatenate([lo[eq], -hi[up], lo[low]])
                meq = int(eq.sum())
                for k, margin in enumerate((0.0, 1e-10)):
                    no_solution[k] += loop(H, f, C, lo, hi, *work, 1, margin) == 1  # type: ignore[call-arg]

                def compiled(margin: float, H=H, f=f, C=C, lo=lo, hi=hi) -> None:
                    loop(H, f, C, lo, hi, *work, calls, margin)  # type: ignore[call-arg]

                def python(H=H, f=f, A=A, b=b, meq=meq) -> None:
                    for _ in range(calls):
                        try:
                            if b.size:
                                quadprog.solve_qp(H, -f, A, b, meq)
                            else:
                                quadprog.solve_qp(H, -f)
                        except ValueError:
                            pass

                def through_adapter(H=H, f=f, C=C, lo=lo, hi=hi) -> None:
                    for _ in range(calls):
                        adapter.solve(H, f, C, lo, hi, None, np.inf)

                def with_daqp(H=H, f=f, C=C, lo=lo, hi=hi) -> None:
                    _loop(H, f, C, lo, hi, settings, *daqp_work, calls, False)  # type: ignore[call-arg]

                runs = [
                    lambda: compiled(0.0),
                    lambda: compiled(1e-10),
                    python,
                    through_adapter,
                    with_daqp,
                ]
                for run in runs:
                    run()  # warm
                samples: list[list[float]] = [[] for _ in labels]
                for _ in range(repeat):
                    for i in rng.permutation(len(runs)):
                        start = time.process_time()
                        runs[i]()
                        samples[i].append((time.process_time() - start) / calls)
                for i in range(len(labels)):
                    per_qp[i].extend(samples[i])
                    stack_medians[i] += float(np.median(samples[i]))
            for i in range(len(labels)):
                per_solve[i].append(stack_medians[i])
        ref = float(np.median(per_qp[2]))
        m = [s[0] for s in shapes]
        n = [s[1] for s in shapes]
        print(
            f"\n{title}: {len(cases)} stacks, {total} level QPs "
            f"({min(n)}-{max(n)} variables, {min(m)}-{max(m)} rows), "
            f"{repeat} repetitions x {calls} calls, CPU-time medians; "
            f"quadprog's 'no solution': {no_solution[0]}/{total} "
            f"(margin=1e-10: {no_solution[1]}/{total})"
        )
        print(f"  {'method':<24} {'per QP[us]':>10} {'/solve_qp':>11} {'per solve[us]':>13}")
        for i, label in enumerate(labels):
            t = float(np.median(per_qp[i]))
            s = float(np.median(per_solve[i]))
            print(f"  {label:<24} {t * 1e6:>10.2f} {t / ref:>11.2f} {s * 1e6:>13.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stacks", type=int, default=10)
    parser.add_argument("--repeat", type=int, default=15)
    parser.add_argument("--calls", type=int, default=20)
    parser.add_argument(
        "--quadprog", action="store_true", help="quadprog_c against quadprog.solve_qp instead"
    )
    parser.add_argument(
        "--warm", action="store_true", help="DAQP warm started against cold instead"
    )
    args = parser.parse_args()
    if args.warm:
        if not AVAILABLE:
            raise SystemExit(f"DAQP's C API is not available: {REASON}")
        timing_warm(args.stacks, args.repeat, args.calls)
        return
    if args.quadprog:
        timing_quadprog(args.stacks, args.repeat, args.calls)
        return
    if not AVAILABLE:
        raise SystemExit(f"DAQP's C API is not available: {REASON}")
    timing(args.stacks, args.repeat, args.calls)


if __name__ == "__main__":
    main()
