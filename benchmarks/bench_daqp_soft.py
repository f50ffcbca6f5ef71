"""DAQP's hierarchy with per-row soft weights (``daqp-hier``, ``raw_violations=True``).

DAQP's hierarchical mode minimizes row-normalized violations; with equal
per-row soft weights (daqp 0.11's ``Model.soft_weights``) every level
minimizes its raw squared violation, the cascade's objective. This measures,
in one process, interleaved per stack (``tpqp.bench.timing.interleaved``: a
failed solve is counted, its time dropped), BLAS on one thread:

- time per solve (median, and ratio to DAQP's plain hierarchy) of
  ``daqp-hier`` (row-normalized), ``daqp-hier raw_violations=True`` (which
  hands stacks with rows parallel across levels to the ``hqp`` cascade),
  ``hqp-daqp`` and ``hqp-quadprog``;
- outside the timed region: the share of stacks certified by
  :func:`tpqp.certify` (default profile tolerance, 1e-5), the share that fell
  back to the cascade, and the largest per-level violation difference to
  ``hqp-quadprog`` (relative to ``1 + max violation``).

Stack sets: ``mixed`` (13 variables, a hard box, 6 levels of 2-7 rows mixing
equality rows, one-sided and two-sided inequality rows, conflicts common),
``repeated`` (13-variable equality stacks of unit rows where a level repeats
a row of a higher level with another target: the case DAQP's hierarchy
answers wrongly), ``sot30`` (30 variables, a box of 30 narrow intervals,
then 3+3+6+6 equality rows).

Usage: python benchmarks/bench_daqp_soft.py [--stacks K] [--repeat R] [--quick]
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import numpy as np

import tpqp
from tpqp import Level
from tpqp._util import dist_version
from tpqp.bench.environment import pin_blas_threads
from tpqp.bench.timing import interleaved

METHODS = {
    "daqp-hier": ("daqp-hier", {}),
    "daqp-hier raw": ("daqp-hier", {"raw_violations": True}),
    "hqp-daqp": ("hqp-daqp", {}),
    "hqp-quadprog": ("hqp-quadprog", {}),
}


def mixed(rng: np.random.Generator, n: int = 13, levels: int = 6) -> list[Level]:
    """A hard box, then levels of equality, one-sided and two-sided rows."""
    bound = rng.uniform(0.5, 2.0, n)
    out = [Level(np.eye(n), lower=-bound, upper=bound, hard=True, name="box")]
    for k in range(levels):
        m = int(rng.integers(2, 8))
        J = rng.standard_normal((m, n)) * rng.uniform(0.2, 5.0, (m, 1))
        lower = rng.uniform(-1.0, 1.0, m)
        kind = rng.integers(0, 3, m)
        upper = np.where(
            kind == 0, lower, np.where(kind == 1, np.inf, lower + rng.uniform(0, 1, m))
        )
        out.append(Level(J, lower=lower, upper=upper, name=f"mix{k}"))
    return out


def repeated(rng: np.random.Generator, n: int = 13) -> list[Level]:
    """Unit-row equality levels; each level after the first repeats a higher row."""
    out: list[Level] = []
    for k in range(int(rng.integers(3, 7))):
        m = int(rng.integers(2, 6))
        J = rng.standard_normal((m, n))
        if out:
            J[0] = out[int(rng.integers(0, len(out)))].J[0]
        J /= np.linalg.norm(J, axis=1)[:, None]
        out.append(Level(J, rng.uniform(-1, 1, m), name=f"rep{k}"))
    return out


def sot30(rng: np.random.Generator, n: int = 30) -> list[Level]:
    """A box of narrow intervals, then 3+3+6+6 equality rows."""
    center = rng.uniform(-1, 1, n)
    width = rng.uniform(0.01, 0.1, n)
    out = [Level(np.eye(n), lower=center - width, upper=center + width, name="box")]
    for k, m in enumerate((3, 3, 6, 6)):
        out.append(Level(rng.standard_normal((m, n)), rng.uniform(-1, 1, m), name=f"task{k}"))
    return out


SETS = {"mixed": mixed, "repeated": repeated, "sot30": sot30}


def run(kind: str, stacks: int, repeat: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    problems = [SETS[kind](rng) for _ in range(stacks)]
    solvers = {
        name: tpqp.Solver(backend, on_failure="return", **opts)
        for name, (backend, opts) in METHODS.items()
    }
    times: dict[str, list[int]] = {name: [] for name in METHODS}
    answers: dict[str, list] = {name: [] for name in METHODS}

    def case(solver: tpqp.Solver, levels: list[Level]) -> Callable[[], tpqp.Solution]:
        return lambda: solver.solve(levels)

    for k, levels in enumerate(problems):
        for name in METHODS:  # warm-up, and the answer checked below
            answers[name].append(solvers[name].solve(levels))
        # interleaved round-robin, the first method rotated from stack to stack
        names = list(METHODS)[k % len(METHODS) :] + list(METHODS)[: k % len(METHODS)]
        cases = {name: case(solvers[name], levels) for name in names}
        for name, ns in interleaved(cases, repeat, warmup=0).items():
            times[name].extend(ns.tolist())
    base = float(np.median(times["daqp-hier"])) * 1e-9
    print(f"\n{kind}: {stacks} stacks x {repeat} timed solves, n = {problems[0][0].n}")
    print(
        f"{'method':<16}{'median us':>10}{'ratio':>8}{'solved':>8}{'certified':>10}"
        f"{'fell back':>10}{'max dviol':>11}"
    )
    for name in METHODS:
        solved = certified = fell = 0
        worst = 0.0
        for levels, solution, ref in zip(
            problems, answers[name], answers["hqp-quadprog"], strict=True
        ):
            fell += "fallback" in solution.extras
            if not solution.ok:
                continue
            solved += 1
            certified += tpqp.certify(levels, solution.ydot, tol=1e-5).ok
            if ref.ok:
                ours = tpqp.violations(levels, solution.ydot)
                theirs = tpqp.violations(levels, ref.ydot)
                worst = max(worst, float(np.abs(ours - theirs).max() / (1 + theirs.max())))
        median = float(np.median(times[name])) * 1e-9
        print(
            f"{name:<16}{median * 1e6:>10.1f}{median / base:>8.2f}{solved / stacks:>8.0%}"
            f"{certified / stacks:>10.0%}{fell / stacks:>10.0%}{worst:>11.2e}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stacks", type=int, default=100, help="stacks per set (100)")
    parser.add_argument("--repeat", type=int, default=10, help="timed solves per stack (10)")
    parser.add_argument("--quick", action="store_true", help="10 stacks x 3 solves")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    stacks, repeat = (10, 3) if args.quick else (args.stacks, args.repeat)
    pin_blas_threads(1, backends=[backend for backend, _ in METHODS.values()])
    print(f"daqp {dist_version('daqp')}, tpqp {tpqp.__version__}")
    for kind in SETS:
        run(kind, stacks, repeat, args.seed)


if __name__ == "__main__":
    main()
