"""Time per solve of ``tp`` and ``icat`` against a plain reimplementation.

The stack: 13 variables, 6 levels of 2-5 rows, activations in (0, 1], the
last level the minimum velocity. The plain reimplementation is MATH.md 5
written out in numpy with two full SVDs of the 13 x 13 matrices per level,
the straightforward way (about 2.3 ms on the reference machine). Backends
and the reference are interleaved, BLAS pinned to one thread.

Usage: python benchmarks/bench_analytic.py [--repeat N] [--seed S]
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


def stack(seed: int) -> list[tpqp.Level]:
    rng = np.random.default_rng(seed)
    n = 13
    levels = [
        tpqp.Level(
            rng.standard_normal((m, n)),
            rng.uniform(-1, 1, m),
            activation=rng.uniform(0.05, 1.0, m),
            name=f"level {k}",
        )
        for k, m in enumerate((2, 5, 3, 4, 2))
    ]
    return tpqp.with_minimum_velocity(levels)


def plain_icat(levels, reg_threshold=0.01, reg_max=0.01, eta=1.0):
    """MATH.md 5, damped form, two SVDs of n x n per level."""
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    levels = stack(args.seed)
    n = levels[0].n
    solvers = {"tp": tpqp.Solver("tp"), "icat": tpqp.Solver("icat")}
    calls = {name: (lambda s=s: s.backend.solve(levels, n)) for name, s in solvers.items()}
    calls["plain icat (2 SVDs/level)"] = lambda: plain_icat(levels)
    gap = np.abs(solvers["icat"].solve(levels).ydot - plain_icat(levels)).max()
    times: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(50):  # warm-up
        for call in calls.values():
            call()
    for _ in range(args.repeat):  # interleaved
        for name, call in calls.items():
            start = time.perf_counter_ns()
            call()
            times[name].append(time.perf_counter_ns() - start)
    base = float(np.median(times["plain icat (2 SVDs/level)"]))
    print(
        f"stack: n = {n}, {len(levels)} levels, rows {[lv.m for lv in levels]}; "
        f"{args.repeat} interleaved solves, BLAS threads = {os.environ['OPENBLAS_NUM_THREADS']}"
    )
    print(f"max |icat - plain| = {gap:.2e}")
    print(f"{'backend':<28} {'median [us]':>12} {'p95 [us]':>10} {'plain / this':>13}")
    for name, values in times.items():
        med = float(np.median(values))
        p95 = float(np.percentile(values, 95))
        print(f"{name:<28} {med / 1e3:>12.1f} {p95 / 1e3:>10.1f} {base / med:>13.2f}")


if __name__ == "__main__":
    main()
