"""The Python hierarchical-QP cascade's glue, compiled (``kernel="numba"``) against numpy.

The ``hqp-<solver>`` backends outside the compiled exact path run the cascade
in Python, one QP solver call per level. With ``kernel="numba"`` each level's
glue around that call (rows, scaling, SVD, closed forms, QP assembly, held
rows, the fix decision and the null-space update) is compiled
(``tpqp/kernels/steps.py``) and the QP answers are polished by the compiled
polish; ``kernel="numpy"`` is the readable reference of both.

Problems, as in ``benchmarks/bench_cascade.py``:

- the 41-row hierarchy: 13 variables, a hard box and 6 levels of 2-7 mixed
  rows (step 0 of ``tpqp.problems.DriftingStack(seed)``);
- the 30-variable stack of tasks: a box of 30 narrow intervals, then 3, 3, 6
  and 6 equality rows (``tpqp.problems.stack_of_tasks(seed)``).

Timing: CPU time (``time.process_time``) per solve, every method interleaved
in a random order at each repetition, medians per method; ratios are of
medians in this one process. ``overhead`` is the median over solves of
``(solve_time - qp_time) / solve_time``: the share of a solve spent outside
the QP solver calls (``qp_time`` is the solvers' own time where they report
one, else the wall time of the call).

``--steps`` times the compiled steps alone instead: the inputs of every
``prepare_level`` and ``fix_level`` call of the Python cascade over daqp are
recorded on the problems above, then each call is repeated in a compiled loop
(no Python dispatch) and its CPU time per call reported, with the share of the
SVDs in it (the equality rows' and the violated rows' ``np.linalg.svd``).

Usage: python benchmarks/bench_glue.py [--stacks K] [--repeat R] [--solver S ...] [--steps]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import tpqp  # noqa: E402
from tpqp.problems import DriftingStack, stack_of_tasks  # noqa: E402

SOLVERS = ("osqp", "proxqp", "clarabel", "daqp")
KERNELS = ("numba", "numpy")


def problems(stacks: int) -> dict[str, list[list[tpqp.Level]]]:
    return {
        "41-row hierarchy (n=13)": [DriftingStack(s).levels(0) for s in range(stacks)],
        "stack of tasks (n=30)": [stack_of_tasks(s) for s in range(stacks)],
    }


def timing(solvers: list[str], stacks: int, repeat: int) -> None:
    rng = np.random.default_rng(0)
    labels: list[str] = []
    methods: list[tpqp.Solver] = []
    for solver in solvers:
        for kernel in KERNELS:
            method = tpqp.Solver(f"hqp-{solver}", on_failure="return", kernel=kernel)
            method.backend.warmup()
            labels.append(f"hqp-{solver} kernel={kernel}")
            methods.append(method)
    for title, cases in problems(stacks).items():
        times: list[list[float]] = [[] for _ in labels]
        overhead: list[list[float]] = [[] for _ in labels]
        failed = [0 for _ in labels]
        for levels in cases:
            for method in methods:
                method.solve(levels)  # warm: compiled steps, native objects
            for _ in range(repeat):
                for i in rng.permutation(len(methods)):
                    start = time.process_time()
                    out = methods[i].solve(levels)
                    times[i].append(time.process_time() - start)
                    failed[i] += not out.ok
                    if out.solve_time > 0:
                        overhead[i].append(max(out.solve_time - out.qp_time, 0.0) / out.solve_time)
        print(f"\n{title}: {len(cases)} stacks x {repeat} repetitions, CPU-time medians")
        print(f"  {'method':<28} {'median[us]':>10} {'/numpy':>7} {'overhead':>9} failed")
        for i, label in enumerate(labels):
            t = float(np.median(times[i]))
            base = float(np.median(times[i - i % len(KERNELS) + KERNELS.index("numpy")]))
            share = f"{np.median(overhead[i]):.0%}" if overhead[i] else "-"
            print(f"  {label:<28} {t * 1e6:>10.1f} {t / base:>7.2f} {share:>9} {failed[i]}")


def recorded_steps(cases: list[list[tpqp.Level]]) -> tuple[list[tuple], list[tuple]]:
    """The arguments of every compiled ``prepare_level`` and ``fix_level`` call on ``cases``."""
    from tpqp.kernels import steps

    def copies(args: tuple) -> tuple:
        return tuple(a.copy() if isinstance(a, np.ndarray) else a for a in args)

    prepared: list[tuple] = []
    fixed: list[tuple] = []
    prepare, fix = steps.prepare_level, steps.fix_level
    solver = tpqp.Solver("hqp", solver={"default": "daqp"})
    solver.backend.warmup()

    def record_prepare(*args: object) -> object:
        prepared.append(copies(args))
        return prepare(*args)

    def record_fix(*args: object) -> object:
        fixed.append(copies(args))
        return fix(*args)

    steps.prepare_level, steps.fix_level = record_prepare, record_fix
    try:
        for levels in cases:
            solver.solve(levels)
    finally:
        steps.prepare_level, steps.fix_level = prepare, fix
    return prepared, fixed


def step_timing(stacks: int, repeat: int) -> None:
    from numba import njit

    from tpqp.kernels import steps

    @njit
    def loop_prepare(count, args):  # type: ignore[no-untyped-def]
        for _ in range(count):
            out = steps.prepare_level(*args)
        return out

    @njit
    def loop_fix(count, args):  # type: ignore[no-untyped-def]
        for _ in range(count):  # writes the held buffers past nh only: the same every time
            out = steps.fix_level(*args)
        return out

    @njit
    def loop_lapack(count, A):  # type: ignore[no-untyped-def]
        for _ in range(count):
            out = np.linalg.svd(A, full_matrices=True)
        return out

    def per_call(loop: object, *args: object) -> float:
        loop(1, *args)  # type: ignore[operator]
        samples = []
        for _ in range(repeat):
            start = time.process_time()
            loop(50, *args)  # type: ignore[operator]
            samples.append((time.process_time() - start) / 50)
        return float(np.median(samples))

    for title, cases in problems(stacks).items():
        prepared, fixed = recorded_steps(cases)
        svds: list[np.ndarray] = []
        for args in prepared:
            out = steps.prepare_level(*args)
            Je, Z = out[4], args[9]
            if Je.shape[0] and Z.shape[1]:  # unweighted (the default backends)
                svds.append(np.ascontiguousarray(Je @ Z))
        for args in fixed:
            Z, Vt, rank, _Je, _be, Ji, li, ui, y_new, exact, threshold = args[:11]
            if rank:
                Z = Z @ Vt[rank:].T
            if Ji.shape[0] and Z.shape[1]:
                Jy = Ji @ y_new
                w = Jy - np.clip(Jy, li, ui)
                if exact:
                    limit = 1e-9 * (1.0 + np.abs(Ji).sum(axis=1) * np.abs(y_new).max())
                else:
                    limit = np.full(w.shape, threshold)
                violated = np.abs(w) > limit
                if violated.any():
                    svds.append(np.ascontiguousarray(Ji[violated] @ Z))
        t_prepare = [per_call(loop_prepare, args) for args in prepared]
        t_fix = [per_call(loop_fix, args) for args in fixed]
        t_svd = [per_call(loop_lapack, A) for A in svds]
        k = len(cases)
        print(f"\n{title}: {k} stacks, compiled steps per solve (CPU time, medians)")
        print(f"  prepare_level: {len(prepared) / k:.1f} calls, {sum(t_prepare) / k * 1e6:.1f} us")
        print(f"  fix_level:     {len(fixed) / k:.1f} calls, {sum(t_fix) / k * 1e6:.1f} us")
        print(f"  their SVDs:    {len(svds) / k:.1f} calls, {sum(t_svd) / k * 1e6:.1f} us")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stacks", type=int, default=10)
    parser.add_argument("--repeat", type=int, default=10)
    parser.add_argument("--solver", action="append", choices=SOLVERS, help="default: all")
    parser.add_argument("--steps", action="store_true", help="the compiled steps alone")
    args = parser.parse_args()
    if args.steps:
        step_timing(args.stacks, args.repeat)
    else:
        timing(args.solver or list(SOLVERS), args.stacks, args.repeat)


if __name__ == "__main__":
    main()
