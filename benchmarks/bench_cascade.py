"""The compiled exact cascade (``hqp``) against its Python reference and DAQP's hierarchy.

Two problems, as in ``benchmarks/bench_hqp.py``:

- the 41-row hierarchy: 13 variables, a hard box and 6 levels of 2-7 mixed
  rows (step 0 of ``tpqp.problems.DriftingStack(seed)``, seeds 0..K-1);
- the 30-variable stack of tasks: a box of 30 narrow intervals, then 3, 3, 6
  and 6 equality rows (``tpqp.problems.stack_of_tasks(seed)``).

Methods, each a reusable ``tpqp.Solver`` (warmed up first) except the last:

1. ``hqp``: the whole cascade in one compiled call (``kernel="numba"``), every
   level QP solved by the compiled active set;
2. ``hqp-daqp``: the compiled cascade calling DAQP's C ``daqp_quadprog``;
3. ``hqp-quadprog``: the compiled cascade calling quadprog's C ``qpgen2_``;
4. ``hqp-daqp python``: the Python cascade over daqp's Python API with the
   compiled polish (``hqp-daqp`` before it ran compiled; ``solver`` given as a
   mapping keeps it on that path);
5. ``hqp-quadprog python``: the same over quadprog;
6. ``hqp kernel=numpy``: the Python cascade over daqp, numpy polish;
7. ``daqp-hier``: tpqp's backend around DAQP's one-shot hierarchy;
8. ``daqp.solve (one-shot)``: DAQP's hierarchy called directly on the rows
   ``daqp-hier`` builds (built once, outside the timing).

``qp share`` is the median of ``qp_time / solve_time`` (the time inside the QP
solver calls; the rest, ``1 - qp share``, is tpqp's overhead).

Timing: CPU time (``time.process_time``) per solve, the methods interleaved in
a random order at every repetition, the median per method and problem; ratios
are of medians within this one process. ``--compile`` measures the first-call
cost in fresh processes instead: numba's cache emptied (a compile), then
loaded (the cache filled by that run).

Usage: python benchmarks/bench_cascade.py [--stacks K] [--repeat R] [--compile]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from functools import partial  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import tpqp  # noqa: E402
from tpqp.problems import DriftingStack, stack_of_tasks  # noqa: E402

METHODS: list[tuple[str, str, dict]] = [
    ("hqp", "hqp", {}),
    ("hqp-daqp", "hqp-daqp", {}),
    ("hqp-quadprog", "hqp-quadprog", {}),
    ("hqp-daqp python", "hqp", {"solver": {"default": "daqp"}, "fallback": None}),
    ("hqp-quadprog python", "hqp", {"solver": {"default": "quadprog"}, "fallback": None}),
    ("hqp kernel=numpy", "hqp", {"kernel": "numpy"}),
    ("daqp-hier", "daqp-hier", {}),
]


def one_shot(levels: list[tpqp.Level]) -> Callable[[], object]:
    """DAQP's hierarchy on the rows ``daqp-hier`` builds, as a call of daqp alone."""
    import daqp

    backend = tpqp.Solver("daqp-hier").backend
    stack = backend._stack(levels)  # noqa: SLF001 - the backend's own rows
    n = levels[0].n
    H, f = np.eye(n), np.zeros(n)
    sense = np.zeros(stack.A.shape[0], dtype=np.intc)
    bp = np.array(stack.breaks, dtype=np.intc)
    settings = backend.settings

    def call() -> object:
        return daqp.solve(H, f, stack.A, stack.hi, stack.lo, sense, bp, **settings)

    return call


def problems(stacks: int) -> dict[str, list[list[tpqp.Level]]]:
    return {
        "41-row hierarchy (n=13)": [DriftingStack(s).levels(0) for s in range(stacks)],
        "stack of tasks (n=30)": [stack_of_tasks(s) for s in range(stacks)],
    }


def timing(stacks: int, repeat: int) -> None:
    rng = np.random.default_rng(0)
    solvers = [tpqp.Solver(name, on_failure="return", **opts) for _, name, opts in METHODS]
    for solver in solvers:
        warm = getattr(solver.backend, "warmup", None)
        if warm is not None:
            warm()
    labels = [label for label, _, _ in METHODS] + ["daqp.solve (one-shot)"]
    for title, cases in problems(stacks).items():
        times: list[list[float]] = [[] for _ in labels]
        qp_share: list[list[float]] = [[] for _ in labels]
        failed = [0 for _ in labels]
        for levels in cases:
            calls: list[Callable[[], object]] = [partial(s.solve, levels) for s in solvers]
            calls.append(one_shot(levels))
            for call in calls:
                call()  # warm: native objects, caches
            for _ in range(repeat):
                for i in rng.permutation(len(calls)):
                    start = time.process_time()
                    out = calls[i]()
                    times[i].append(time.process_time() - start)
                    if isinstance(out, tpqp.Solution):
                        failed[i] += not out.ok
                        if out.solve_time > 0:
                            qp_share[i].append(out.qp_time / out.solve_time)
        ref = float(np.median(times[labels.index("daqp-hier")]))
        raw = float(np.median(times[labels.index("daqp.solve (one-shot)")]))
        print(f"\n{title}: {len(cases)} stacks x {repeat} repetitions, CPU-time medians")
        print(
            f"  {'method':<24} {'median[us]':>10} {'/daqp-hier':>10} {'/one-shot':>9} "
            f"{'qp share':>9} failed"
        )
        for i, label in enumerate(labels):
            t = float(np.median(times[i]))
            share = f"{np.median(qp_share[i]):.0%}" if qp_share[i] else "-"
            print(
                f"  {label:<24} {t * 1e6:>10.1f} {t / ref:>10.2f} {t / raw:>9.2f} "
                f"{share:>9} {failed[i]}"
            )


FIRST_CALL = """
import time
t0 = time.perf_counter()
import tpqp
solver = tpqp.Solver("hqp")
t1 = time.perf_counter()
solver.backend.warmup()
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
"""


def first_call() -> None:
    """Compile into an empty cache, then load that cache, each in a fresh process."""
    import tpqp.kernels as kernels

    cache = Path(kernels.__file__).parent / "__pycache__"
    for entry in cache.glob("*.nb[ic]"):
        if entry.name.startswith(("cascade.", "levelqp.", "daqp_c.", "quadprog_c.")):
            entry.unlink()
    for label in ("compile (empty cache)", "cache load"):
        out = subprocess.run(
            [sys.executable, "-c", FIRST_CALL], capture_output=True, text=True, check=True
        )
        imp, warm = (float(v) for v in out.stdout.split())
        print(f"  {label:<22} import tpqp + Solver {imp:6.2f} s, warmup {warm:7.2f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stacks", type=int, default=10)
    parser.add_argument("--repeat", type=int, default=20)
    parser.add_argument("--compile", action="store_true", help="first-call cost only")
    args = parser.parse_args()
    if args.compile:
        first_call()
    else:
        timing(args.stacks, args.repeat)


if __name__ == "__main__":
    main()
