"""Time per solve of ``tp`` and ``icat`` against a plain reimplementation.

Three stacks, 6 levels each (the last the minimum velocity): 13 variables
with levels of 2-5 rows, 9 variables with 2-4 rows, 6 variables with 1-3
rows; activations in (0, 1].
The plain reimplementation is the iCAT cascade written out in numpy with two
full SVDs of the n x n matrices per level, the straightforward way (about
2.3 ms at n = 13 on the reference machine). Every backend runs twice, with
its compiled level loop (``kernel="numba"``, the default) and with the numpy
reference loop (``kernel="numpy"``, the code before the kernels); all are
interleaved in one process, BLAS pinned to one thread, so compare ratios.

The compiled backends run on the levels two ways: built one by one
(``tpqp.Level``; the backend packs their rows into reused buffers), and the
same levels from one ``tpqp.level.split_levels`` call (as
``tpqp.tasks.PriorityStack`` builds them: the backend reads the stacked rows
as they are, rows ``..., split_levels``).

Also measured: the first-call cost (import of the kernel module and numba's
cache load, in a fresh process; ``--compile`` also times a compile into an
empty cache directory), and the per-call overhead of ``tpqp.Solver.solve``
around the kernel (``validate_hierarchy``, the split's identity test
``stacked_source``, packing into the backend's reused buffers, against
packing into fresh arrays, ``Solution``), and what a new step's
``split_levels`` costs (stacking the rows, the levels; outside the solve).

Each entry is timed warm (10 calls in a row, per call: the steady state
of a loop) and cold (its first call after the previous entry's, clock
read included); ratios are taken warm to warm and cold to cold. The CPU
clock is a system call (about 4 us on a virtual machine): a warm time
carries a tenth of one, about 0.4 us per call, which ``--batch 100``
(calls in a row) cuts to 0.04 us.

Times are per-call CPU time of the thread (``time.thread_time_ns``) by
default: on a shared machine, wall time inflates long calls (the plain
reference, preempted mid-call) more than short ones and flatters the
ratios; ``--clock wall`` uses ``time.perf_counter_ns``.

Usage: python benchmarks/bench_analytic.py [--repeat N] [--seed S] [--compile]
       [--clock cpu|wall] [--n 13|9|6 ...] [--no-first-call] [--batch B]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import tpqp  # noqa: E402
from tpqp.backends.tp_ import pack  # noqa: E402
from tpqp.level import split_levels, validate_hierarchy  # noqa: E402
from tpqp.solution import Solution  # noqa: E402

try:  # runs against a tree from before the split's fast path too (a before/after pair)
    from tpqp.level import stacked_source
except ImportError:
    stacked_source = None

SIZES = {13: (2, 5, 3, 4, 2), 9: (2, 4, 2, 3, 2), 6: (2, 3, 1, 2, 2)}


def stack(seed: int, n: int = 13) -> list[tpqp.Level]:
    rng = np.random.default_rng(seed)
    levels = [
        tpqp.Level(
            rng.standard_normal((m, n)),
            rng.uniform(-1, 1, m),
            activation=rng.uniform(0.05, 1.0, m),
            name=f"level {k}",
        )
        for k, m in enumerate(SIZES[n])
    ]
    return tpqp.with_minimum_velocity(levels)


def stacked(levels: list[tpqp.Level]) -> list[tpqp.Level]:
    """The same levels from one :func:`tpqp.level.split_levels` call (fresh arrays)."""
    J = np.concatenate([lv.J for lv in levels])
    V = np.array([np.concatenate([getattr(lv, field) for lv in levels]) for field in FIELDS])
    return split_levels(
        J, V, [lv.m for lv in levels], [lv.hard for lv in levels], [lv.name for lv in levels]
    )


FIELDS = ("xdot", "activation", "lower", "upper")


def plain_icat(levels, reg_threshold=0.01, reg_max=0.01, eta=1.0):
    """iCAT, damped form, two SVDs of n x n per level."""
    n = levels[0].n
    rho, Q, eye = np.zeros(n), np.eye(n), np.eye(n)

    def reg_pinv(X, A, Qp):
        M = X.T @ A @ X + eta * (eye - Qp).T @ (eye - Qp)
        U, s, Vt = np.linalg.svd(M)
        r = np.where(s <= reg_threshold, reg_max * (1 + np.cos(np.pi * s / reg_threshold)) / 2, 0)
        g = np.where(s <= 1e-8, 0.0, s / (s**2 + r))
        return Vt.T @ np.diag(g) @ U.T @ X.T @ A @ A

    for level in levels:
        A = np.diag(level.activation)
        X = level.J @ Q
        W = X @ reg_pinv(X, A, Q)
        T = reg_pinv(X, A, eye)
        rho = rho + Q @ T @ W @ (level.xdot - level.J @ rho)
        Q = Q @ (eye - T @ X)
    return rho


FIRST_CALL = """
import time
t0 = time.perf_counter()
import tpqp
t1 = time.perf_counter()
for name in ("tp", "icat"):
    tpqp.Solver(name).backend.warmup()
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
"""


def first_call(compile_too: bool) -> None:
    env = dict(os.environ)
    runs = {"cache load (fresh process)": env}
    if compile_too:
        runs = {"compile (empty cache)": {**env, "NUMBA_CACHE_DIR": tempfile.mkdtemp()}, **runs}
    for label, run_env in runs.items():
        out = subprocess.run(
            [sys.executable, "-c", FIRST_CALL], env=run_env, capture_output=True, text=True
        )
        if out.returncode:
            print(f"first call, {label}: failed\n{out.stderr}")
            continue
        t_import, t_warm = (float(v) for v in out.stdout.split())
        print(
            f"first call, {label}: import tpqp {t_import:.2f} s, tp + icat warmup() {t_warm:.2f} s"
        )


CLOCK = {"cpu": time.thread_time_ns, "wall": time.perf_counter_ns}


def interleaved(
    calls: dict, repeat: int, clock=time.thread_time_ns, batch: int = 10
) -> tuple[dict[str, list[float]], dict[str, list[float]]]:
    """Per-call times [ns], warm and cold: ``repeat`` rounds over every entry.

    In each round an entry is called once alone (its *cold* time: it runs
    right after the previous entry, whose code and data have evicted its
    own from the caches), then ``batch`` times in a row (its *warm* time
    per call: batches amortize the clock read, which costs microseconds on
    a virtual machine). Rounds interleave the entries.

    The two differ by far more than the clock read: measured at n = 13,
    the first ``Solver("icat").solve`` after a call of the plain reference
    costs about 150 us more than the next one (about 50 us of it in the
    kernel, the rest in the Python and numpy code around it), the plain
    reference itself about 200 us more. The warm time is the steady state
    of a loop over stacks (how compiled references such as GRAAL-Lab/tpik
    are timed); the cold time is what a solve costs amid other work.
    """
    warm: dict[str, list[float]] = {name: [] for name in calls}
    cold: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(5):  # warm-up
        for call in calls.values():
            call()
    for _ in range(repeat):
        for name, call in calls.items():
            start = clock()
            call()
            middle = clock()
            for _ in range(batch):
                call()
            cold[name].append(middle - start)
            warm[name].append((clock() - middle) / batch)
    return warm, cold


def run_stack(n: int, seed: int, repeat: int, clock: str, batch: int = 10) -> None:
    """Time every backend and the overhead parts on the n-variable stack."""
    levels = stack(seed, n)
    solvers = {
        f"{name} {kernel}": tpqp.Solver(name, kernel=kernel)
        for name in ("tp", "icat")
        for kernel in ("numba", "numpy")
    }
    for solver in solvers.values():
        solver.backend.warmup()
    calls = {label: (lambda s=s: s.solve(levels)) for label, s in solvers.items()}
    # the same levels as one split_levels call makes them (PriorityStack's levels)
    split = stacked(levels)
    for name in ("tp", "icat"):
        calls[f"{name} numba, split_levels"] = lambda s=solvers[f"{name} numba"]: s.solve(split)
    calls["plain icat (2 SVDs/level)"] = lambda: plain_icat(levels)
    backend = solvers["icat numba"].backend
    solvers["icat numba"].solve(levels)  # creates the packing buffers of this shape
    (buffers,) = backend._buffers.values()
    kernel = backend._kernel_function()
    out = np.empty(buffers.size)
    if hasattr(buffers, "tail"):
        args = (buffers.J, buffers.xdot, buffers.act, *buffers.tail)
    else:  # the tree before
        args = buffers.args
    calls["icat numba: kernel alone"] = lambda: kernel(*args, out)
    calls["  validate_hierarchy"] = lambda: validate_hierarchy(levels)
    if stacked_source is not None:
        calls["  stacked_source"] = lambda: stacked_source(split)
    calls["  split_levels (a new step)"] = lambda: stacked(levels)
    calls["  pack (reused buffers)"] = lambda: (
        np.concatenate([lv.J for lv in levels], out=buffers.J),
        np.concatenate(
            [lv.xdot for lv in levels] + [lv.activation for lv in levels], out=buffers.vectors
        ),
    )
    calls["  pack (fresh arrays)"] = lambda: pack(
        [(lv.J, lv.xdot, lv.activation) for lv in levels], n
    )
    ydot = np.zeros(n)
    calls["  Solution(...)"] = lambda: Solution(
        ydot=ydot, backend="icat", options=dict(backend.options), ranks=[0] * len(levels)
    )
    gap = np.abs(solvers["icat numba"].solve(levels).ydot - plain_icat(levels)).max()
    for name in ("tp", "icat"):  # the split's fast path gives the packing path's answer
        a, b = (solvers[f"{name} numba"].solve(lv).ydot for lv in (levels, split))
        assert np.array_equal(a, b), f"{name}: split_levels changed the answer"
    times, cold = interleaved(calls, repeat, CLOCK[clock], batch)
    base = float(np.median(times["plain icat (2 SVDs/level)"]))
    base_cold = float(np.median(cold["plain icat (2 SVDs/level)"]))
    icat_numpy = float(np.median(times["icat numpy"]))
    print(
        f"\nstack: n = {n}, {len(levels)} levels, rows {[lv.m for lv in levels]}; "
        f"{repeat} interleaved rounds (1 cold call, then {batch} warm calls), {clock} time, "
        f"BLAS threads = {os.environ['OPENBLAS_NUM_THREADS']}"
    )
    print(f"max |icat - plain| = {gap:.2e}")
    print(
        f"{'call':<28} {'warm [us]':>10} {'p95 [us]':>9} {'/ plain':>8} {'/ icat numpy':>13}"
        f" {'cold [us]':>10} {'/ plain cold':>13}"
    )
    for name, values in times.items():
        med = float(np.median(values))
        p95 = float(np.percentile(values, 95))
        first = float(np.median(cold[name]))
        print(
            f"{name:<28} {med / 1e3:>10.1f} {p95 / 1e3:>9.1f} {med / base:>8.4f} "
            f"{med / icat_numpy:>13.4f} {first / 1e3:>10.1f} {first / base_cold:>13.4f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=200, help="rounds of 10 calls")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--compile", action="store_true", help="also time a compile")
    parser.add_argument("--clock", choices=sorted(CLOCK), default="cpu")
    parser.add_argument(
        "--n", type=int, action="append", choices=sorted(SIZES), help="only these stacks"
    )
    parser.add_argument("--no-first-call", action="store_true", help="skip the fresh process")
    parser.add_argument("--batch", type=int, default=10, help="warm calls in a row per round")
    args = parser.parse_args()
    if not args.no_first_call:
        first_call(args.compile)
    for n in args.n or SIZES:
        run_stack(n, args.seed, args.repeat, args.clock, args.batch)


if __name__ == "__main__":
    main()
