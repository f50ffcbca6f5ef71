"""The ``tpqp`` command line.

``tpqp`` (or ``tpqp demo``) solves the built-in demo hierarchy with every
installed backend and prints a table; ``tpqp list`` lists the backends.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np

from . import __version__
from .backends import Solver, available_backends, get_spec, missing_backends
from .demo import demo_hierarchy
from .exceptions import TpqpError
from .solution import Status

EXAMPLES = """examples:
  tpqp                      solve the demo hierarchy with every installed backend
  tpqp demo --backend icat --backend tp --repeat 500
  tpqp list                 installed and missing backends
"""


def _median_time(solver: Solver, levels, repeat: int) -> float:
    times = np.empty(repeat)
    for i in range(repeat):
        times[i] = solver.solve(levels).solve_time
    return float(np.median(times))


def cmd_demo(args: argparse.Namespace) -> int:
    levels = demo_hierarchy(args.seed)
    backends = args.backend or available_backends()
    for name in backends:
        get_spec(name)  # fail on a bad name before printing anything
    names = [lv.name for lv in levels]
    print(f"demo hierarchy: n = {levels[0].n}, {len(levels)} levels: {', '.join(names)}")
    print(
        "per-level residual ||A (xdot - J ydot)|| and bound violation, median over "
        f"{args.repeat} solves\n"
    )
    header = f"{'backend':<16} {'status':<11} {'time [us]':>10}  " + "  ".join(
        f"L{k} res/viol".rjust(17) for k in range(len(levels))
    )
    print(header)
    print("-" * len(header))
    failures = 0
    for name in backends:
        solver = Solver(name, on_failure="return")
        solution = solver.solve(levels)
        elapsed = _median_time(solver, levels, args.repeat) if solution.ok else solution.solve_time
        cells = "  ".join(f"{d.residual:8.2e}/{d.violation:8.2e}" for d in solution.levels)
        print(f"{name:<16} {solution.status.value:<11} {elapsed * 1e6:>10.1f}  {cells}")
        failures += solution.status is not Status.SOLVED
    return 1 if failures and args.strict else 0


def cmd_list(args: argparse.Namespace) -> int:
    print("installed backends:")
    for name in available_backends():
        print(f"  {name:<16} {get_spec(name).description}")
    missing = missing_backends()
    if missing:
        print("missing backends (pip extra to install):")
        for name, extra in missing.items():
            print(f"  {name:<16} pip install 'tpqp[{extra}]'")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tpqp",
        description="Task-priority control: analytic cascades and hierarchical QPs compared.",
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"tpqp {__version__}")
    sub = parser.add_subparsers(dest="command")
    demo = sub.add_parser(
        "demo",
        help="solve the built-in demo hierarchy with every backend (the default)",
        epilog="example: tpqp demo --backend icat --repeat 1000",
    )
    demo.add_argument(
        "--backend",
        action="append",
        metavar="B",
        help="backend to run (repeatable); default: every installed one",
    )
    demo.add_argument("--seed", type=int, default=0, help="seed of the demo stack (default 0)")
    demo.add_argument(
        "--repeat",
        type=_positive,
        default=200,
        help="solves per backend for the median time (default 200)",
    )
    demo.add_argument(
        "--strict", action="store_true", help="exit with status 1 if any backend fails"
    )
    demo.set_defaults(func=cmd_demo)
    lst = sub.add_parser(
        "list", help="list installed and missing backends", epilog="example: tpqp list"
    )
    lst.set_defaults(func=cmd_list)
    return parser


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or (argv[0].startswith("-") and argv[0] not in ("-h", "--help", "--version")):
        argv = ["demo", *argv]  # the demo is the default command
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except TpqpError as error:
        print(f"tpqp: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
