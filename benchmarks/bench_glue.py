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

Usage: python benchmarks/bench_glue.py [--stacks K] [--repeat R] [--solver S ...]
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stacks", type=int, default=10)
    parser.add_argument("--repeat", type=int, default=10)
    parser.add_argument("--solver", action="append", choices=SOLVERS, help="default: all")
    args = parser.parse_args()
    timing(args.solver or list(SOLVERS), args.stacks, args.repeat)


if __name__ == "__main__":
    main()
