"""The ``tpqp`` command line.

``tpqp`` (or ``tpqp bench``) runs the embedded benchmark: every installed
backend on the UVMS scenarios, results and a Markdown report in
``bench-results/``. ``tpqp simulate`` runs one scenario, ``tpqp report``
rebuilds a report, ``tpqp demo`` solves the demo hierarchy, ``tpqp list``
lists backends, scenarios and profiles.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from typing import NoReturn

import numpy as np

from . import __version__
from ._util import dist_version
from .backends import Solver, available_backends, get_spec, missing_backends
from .exceptions import TpqpError
from .problems import demo_hierarchy
from .solution import Status

EXAMPLES = """examples:
  tpqp                      the default benchmark (same as: tpqp bench)
  tpqp bench --quick        a small benchmark, under a minute
  tpqp bench --scenario uvms-reach --backend icat --backend hqp-daqp --seeds 3
  tpqp bench --full         every installed backend on every UVMS scenario
  tpqp bench --scaling      cost per solve as variables and levels grow
  tpqp bench --backend weighted-daqp --option weighted-daqp:weight_ratio=100
  tpqp simulate uvms-navigate-grasp --backend icat --backend hqp-daqp --plot run.png
  tpqp report bench-results rebuild the Markdown report from saved results
  tpqp demo                 solve the demo hierarchy with every installed backend
  tpqp list                 backends (solver versions), scenarios, profiles
"""

DEFAULT_OUT = "bench-results"


class UsageError(TpqpError):
    """A bad command-line argument, found before any work is done (exit status 2)."""


def _did_you_mean(name: str, choices: Sequence[str]) -> str:
    import difflib

    close = difflib.get_close_matches(name, list(choices), n=3, cutoff=0.6)
    return f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""


def _check_backends(names: Sequence[str]) -> list[str]:
    """The names, each an installed backend, or a UsageError with a suggestion."""
    from .backends.registry import _REGISTRY

    installed = available_backends()
    for name in names:
        if name in installed:
            continue
        if name in _REGISTRY:
            get_spec(name)  # raises BackendNotFound naming the extra to install
        raise UsageError(
            f"unknown backend {name!r}{_did_you_mean(name, installed)} (see: tpqp list)"
        )
    return list(names)


def _check_scenarios(names: Sequence[str]) -> list[str]:
    try:
        from .sim import scenario_names
    except ImportError:
        raise UsageError("the scenarios need Pinocchio: pip install 'tpqp[robot]'") from None
    known = scenario_names()
    for name in names:
        if name not in known:
            raise UsageError(
                f"unknown scenario {name!r}{_did_you_mean(name, known)} (see: tpqp list)"
            )
    return list(names)


def _parse_value(text: str) -> object:
    """``--option`` values: true/false as bools, then int, then float, else the string."""
    lowered = text.strip().lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _parse_options(items: Sequence[str] | None, backends: Sequence[str]) -> dict[str, dict]:
    """``BACKEND:KEY=VALUE`` items -> backend -> options, each checked by building the backend."""
    options: dict[str, dict] = {}
    for item in items or ():
        head, sep, value = item.partition("=")
        backend, colon, key = head.partition(":")
        if not sep or not colon or not backend or not key:
            raise UsageError(f"--option {item!r}: expected BACKEND:KEY=VALUE, e.g. icat:eta=0.5")
        if backend not in backends:
            raise UsageError(
                f"--option {item!r}: backend {backend!r} is not in this run "
                f"({', '.join(backends)}){_did_you_mean(backend, backends)}"
            )
        valid = list(getattr(get_spec(backend).factory, "defaults", {}))
        if key not in valid:
            raise UsageError(
                f"--option {item!r}: backend {backend!r} has no option {key!r}"
                f"{_did_you_mean(key, valid)}; its options: {', '.join(valid) or 'none'}"
            )
        options.setdefault(backend, {})[key] = _parse_value(value)
    for backend, given in options.items():
        try:
            get_spec(backend).create(**given)
        except TpqpError as error:
            raise UsageError(f"--option: {error}") from None
    return options


#: figure formats ``--plot`` writes (matplotlib's Agg canvas)
PLOT_FORMATS = ("png", "pdf", "svg", "jpg", "jpeg", "eps", "ps", "tif", "tiff", "webp")
#: metrics formats ``simulate --out`` writes
METRICS_FORMATS = ("csv", "json", "md")


def _check_file(path: str, formats: Sequence[str], option: str) -> str:
    """A writable file path whose extension is one of ``formats``."""
    import os

    suffix = os.path.splitext(path)[1].lower().lstrip(".")
    if suffix not in formats:
        hint = _did_you_mean(suffix, formats) if suffix else ""
        raise UsageError(
            f"{option} {path!r}: the extension must be one of "
            f"{', '.join('.' + f for f in formats)}{hint}"
        )
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise UsageError(f"{option} {path!r}: directory {parent!r} does not exist")
    if not os.access(parent, os.W_OK):
        raise UsageError(f"{option} {path!r}: directory {parent!r} is not writable")
    if os.path.isdir(path):
        raise UsageError(f"{option} {path!r} is a directory")
    return path


def _check_out_dir(path: str) -> str:
    """An output directory that exists and is writable, or can be created."""
    from pathlib import Path

    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".tpqp-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise UsageError(f"cannot write to the output directory {path!r}: {exc}") from None
    return path


def _median_time(solver: Solver, levels, repeat: int) -> float:
    times = np.empty(repeat)
    for i in range(repeat):
        times[i] = solver.solve(levels).solve_time
    return float(np.median(times))


def cmd_demo(args: argparse.Namespace) -> int:
    """Run ``tpqp demo``: solve a random hierarchy with the backends and print the results.

    Prints, per backend, the status, the median solve time and each level's
    residual and bound violation.

    Returns:
        The exit code: 1 if a backend failed and ``--strict`` is set, else 0.
    """
    levels = demo_hierarchy(args.seed)
    backends = _check_backends(args.backend) if args.backend else available_backends()
    names = [lv.name for lv in levels]
    print(f"demo hierarchy: n = {levels[0].n}, {len(levels)} levels: {', '.join(names)}")
    print(
        "per-level residual ||A (xdot - J ydot)|| and bound violation, median over "
        f"{args.repeat} solves\n"
    )
    width = max([len("backend"), *(len(b) for b in backends)])
    header = f"{'backend':<{width}} {'status':<11} {'time [us]':>10}  " + "  ".join(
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
        print(f"{name:<{width}} {solution.status.value:<11} {elapsed * 1e6:>10.1f}  {cells}")
        failures += solution.status is not Status.SOLVED
    return 1 if failures and args.strict else 0


def cmd_list(args: argparse.Namespace) -> int:
    """Run ``tpqp list``: the installed and missing backends, scenarios and profiles.

    Returns:
        The exit code, 0.
    """
    from .profiles import PROFILES

    print("installed backends:")
    for name in available_backends():
        spec = get_spec(name)
        # a module and its distribution share the name, except Pinocchio's
        dists = ["pin" if m == "pinocchio" else m for m in spec.requires]
        versions = ", ".join(f"{d} {dist_version(d, '?')}" for d in dists) or "numpy only"
        print(f"  {name:<18} {spec.description} [{versions}]")
    missing = missing_backends()
    if missing:
        print("missing backends (pip extra to install):")
        for name, extra in missing.items():
            print(f"  {name:<18} pip install 'tpqp[{extra}]'")
    print("scenarios:")
    try:
        from .sim import describe_scenarios
    except ImportError:
        print("  (none: the scenarios need Pinocchio, pip install 'tpqp[robot]')")
    else:
        for name, text, installed in describe_scenarios():
            note = "" if installed else "  [not installed: pip install 'tpqp[example-robots]']"
            print(f"  {name:<22} {text}{note}")
    print("tolerance profiles (QP solver tolerance, certificate tolerance):")
    for name, profile in PROFILES.items():
        print(f"  {name:<14} tol {profile.tol:g}, certified at {profile.certify_tol:g}")
    return 0


#: seconds between two progress lines when stderr is not a terminal
PROGRESS_EVERY = 15.0


class _Remaining:
    """Seconds left from the rate since the first step.

    The first step of a run carries the imports and the numba compilation
    (38 s of a 5 min default run): a rate that includes it overestimates the
    rest a thousandfold after one step. The rate is taken over the steps after
    the first one; until there is one, nothing is estimated.
    """

    def __init__(self) -> None:
        self.first: tuple[float, int] | None = None  # (elapsed, done) at the first call
        self.now: tuple[float, int] = (0.0, 0)

    def update(self, elapsed: float, done: int) -> None:
        if self.first is None:
            self.first = (elapsed, done)
        self.now = (elapsed, done)

    def left(self, total: int) -> float:
        if self.first is None or self.now[1] <= self.first[1]:
            return math.nan
        rate = (self.now[0] - self.first[0]) / (self.now[1] - self.first[1])
        return rate * max(total - self.now[1], 0)


def _progress(label: str):
    """A progress callback: a tqdm bar on a terminal, a line every PROGRESS_EVERY s otherwise."""
    import time

    if not sys.stderr.isatty():
        start = time.monotonic()
        last = [start]
        estimate = _Remaining()

        def line(done: int, total: int, text: str = "") -> None:
            now = time.monotonic()
            estimate.update(now - start, done)
            if now - last[0] < PROGRESS_EVERY and done < total and done != 1:
                return
            last[0] = now
            elapsed = now - start
            left = estimate.left(total)
            if done == 1:
                eta = (
                    " (the first step: imports and compiling the kernels, "
                    "left out of the estimate)"
                )
            else:
                eta = f", about {left:.0f} s left" if math.isfinite(left) else ""
            where = f", {text}" if text else ""
            print(
                f"tpqp {label}: {100 * done / max(total, 1):.0f} % ({done}/{total}){where}, "
                f"{elapsed:.0f} s{eta}",
                file=sys.stderr,
                flush=True,
            )

        return line, lambda: None
    try:
        from tqdm import tqdm
    except ImportError:
        return None, lambda: None
    bar = tqdm(total=0, desc=label, unit="step", leave=False)

    def update(done: int, total: int, text: str = "") -> None:
        bar.total = total
        bar.n = done
        if text:
            bar.set_postfix_str(text, refresh=False)
        bar.refresh()

    return update, bar.close


#: ``tpqp bench`` without ``--backend`` or ``--full``: one of each kind of
#: method and QP solver (exact active set, first order, interior point), so the
#: default run stays within about 5 minutes on 2 cores
DEFAULT_BACKENDS = (
    "tp", "icat", "hqp", "hqp-daqp", "hqp-quadprog", "hqp-proxqp", "hqp-osqp",
    "hqp-clarabel", "daqp-hier", "weighted-daqp", "weighted-osqp",
)  # fmt: skip
DEFAULT_SEEDS = 5
QUICK_SEEDS = 1


def _bench_setup(args: argparse.Namespace) -> dict:
    """Every bench argument checked, before any work: names, options, output."""
    from .bench.runner import DEFAULT_SCENARIOS, FULL_SCENARIOS, QUICK_SCENARIOS, QUICK_STEPS

    if args.quick and args.full:
        raise UsageError("--quick and --full exclude each other")
    if args.backend:
        backends = _check_backends(args.backend)
    elif args.full:
        backends = available_backends()
    else:
        installed = set(available_backends())
        backends = [b for b in DEFAULT_BACKENDS if b in installed]
    if args.scenario:
        scenarios = _check_scenarios(args.scenario)
    elif args.scaling:
        scenarios = []
    else:
        chosen = QUICK_SCENARIOS if args.quick else FULL_SCENARIOS if args.full else (
            DEFAULT_SCENARIOS)  # fmt: skip
        scenarios = _check_scenarios(chosen)
    options = _parse_options(args.option, backends)
    sweep = _parse_sweep(args.sweep, backends, options)
    seeds = args.seeds or list(range(QUICK_SEEDS if args.quick else DEFAULT_SEEDS))
    if args.workers is not None and args.scheduler is not None:
        raise UsageError("--workers and --scheduler exclude each other")
    if args.scaling and (args.workers or args.scheduler or args.sweep):
        raise UsageError("--workers, --scheduler and --sweep are not used by --scaling")
    steps = args.steps if args.steps is not None else (QUICK_STEPS if args.quick else None)
    if args.scaling and args.option:
        raise UsageError("--option is not used by --scaling (it times default backends)")
    _check_out_dir(args.out)
    return {"backends": backends, "scenarios": scenarios, "options": options,
            "seeds": seeds, "steps": steps, "sweep": sweep}  # fmt: skip


def _parse_sweep(items: Sequence[str] | None, backends: Sequence[str],
                 options: dict[str, dict]) -> dict[str, dict[str, list]]:  # fmt: skip
    """``BACKEND:KEY=V1,V2,...`` items -> backend -> option -> values, each value checked."""
    sweep: dict[str, dict[str, list]] = {}
    for item in items or ():
        head, sep, values = item.partition("=")
        parsed = [_parse_value(v) for v in values.split(",") if v.strip()]
        if not sep or not parsed:
            raise UsageError(f"--sweep {item!r}: expected BACKEND:KEY=V1,V2,..., "
                             "e.g. icat:reg_threshold=0.001,0.01")  # fmt: skip
        for value in parsed:  # checks the backend, key and value like --option
            _parse_options([f"{head}={value}"], backends)
        backend, _, key = head.partition(":")
        if key in options.get(backend, {}):
            raise UsageError(f"--sweep {item!r}: {backend}:{key} is also given by --option")
        if len(set(map(repr, parsed))) != len(parsed):
            raise UsageError(f"--sweep {item!r}: a value is repeated")
        sweep.setdefault(backend, {})[key] = parsed
    return sweep


def cmd_bench(args: argparse.Namespace) -> int:
    """Run ``tpqp bench``: the benchmark campaign and its report.

    With ``--scaling``, the scaling study instead. The rows already in
    ``--out`` are kept unless ``--rerun``.

    Returns:
        The exit code: 0, or 130 when interrupted (finished runs are kept).
    """
    import time

    setup = _bench_setup(args)
    from .bench.report import write_report
    from .bench.runner import run_bench

    backends, scenarios = setup["backends"], setup["scenarios"]
    out = args.out
    if args.scaling:
        return _scaling(args, backends, setup["seeds"])
    where = (f", {args.workers} local Dask workers" if args.workers else
             f", Dask scheduler {args.scheduler}" if args.scheduler else "")  # fmt: skip
    print(
        f"tpqp bench: {len(scenarios)} scenarios x {len(backends)} backends x "
        f"{len(setup['seeds'])} seeds, profile {args.profile!r}{where} -> {out}/",
        flush=True,
    )
    start = time.perf_counter()
    update, close = _progress("bench")
    try:
        rows = run_bench(
            scenarios, backends, out=out, profile=args.profile, seeds=setup["seeds"],
            steps=setup["steps"], rerun=args.rerun, progress=update, options=setup["options"],
            notify=lambda text: print(f"tpqp bench: {text}", file=sys.stderr, flush=True),
            sweep=setup["sweep"], workers=args.workers, scheduler=args.scheduler,
            timeout=args.timeout, plant=args.plant, coordination=args.coordination,
        )  # fmt: skip
    except KeyboardInterrupt:
        print(f"tpqp bench: interrupted; finished runs are in {out}/results.csv, "
              "run the same command again to resume", file=sys.stderr)  # fmt: skip
        return 130
    finally:
        close()
    report = write_report(out)
    wanted = set(scenarios)
    mine = [r for r in rows if r["scenario"] in wanted and r["backend"].split("[")[0] in backends]
    print(_headline(mine, scenarios))
    _print_failures(mine)
    print(f"report: {report} ({time.perf_counter() - start:.0f} s)")
    return 0


def _print_failures(rows) -> None:
    """Every failed run and every run with solver failures, named with its reason."""
    bad = [r for r in rows if r["status"] != "completed" or r["failures"]]
    if not bad:
        return
    print(f"\n{len(bad)} runs failed or had solver failures:")
    for r in sorted(bad, key=lambda r: (r["scenario"], r["backend"], r["seed"])):
        what = "run failed" if r["status"] != "completed" else f"{r['failures']} failed steps"
        print(
            f"  {r['scenario']} / {r['backend']} / seed {r['seed']}: {what}: "
            f"{r['message'] or 'no message'}"
        )


def _headline(rows, scenarios) -> str:
    from .recommend import recommend

    if not rows:
        return ""
    result = recommend(rows)
    lines = []
    if result.overall is not None:
        lines.append(f"\nall scenarios: {result.overall.headline()}")
    for scenario in scenarios:
        verdict = result.verdicts.get(scenario)
        if verdict is not None:
            lines.append(f"\n{scenario}: {verdict.headline()}")
            for backend, reason in verdict.excluded.items():
                lines.append(f"  not ranked: {backend}: {reason}")
    return "\n".join(lines)


def _scaling(args: argparse.Namespace, backends: list[str], seeds: list[int]) -> int:
    import csv
    import json
    from pathlib import Path

    from .bench.environment import environment, pin_blas_threads
    from .bench.report import write_report
    from .bench.scaling import SCALING_COLUMNS, run_scaling

    out = Path(args.out)
    threads = pin_blas_threads(1, backends=backends)
    quick = args.quick
    update, close = _progress("scaling")
    try:
        rows = run_scaling(
            backends,
            variables=(6, 13, 30, 50) if quick else (6, 10, 13, 20, 30, 40, 50),
            levels=(1, 3, 6, 10) if quick else tuple(range(1, 11)),
            repeats=5 if quick else 20,
            seeds=seeds,
            progress=update,
        )
    finally:
        close()
    with (out / "scaling.csv").open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=SCALING_COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    payload = {"environment": environment(), "threads": threads}
    (out / "scaling.json").write_text(json.dumps(payload, indent=1, default=str) + "\n")
    print(f"scaling: {len(rows)} rows -> {out / 'scaling.csv'}")
    print(f"report: {write_report(out)}")
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    """Run ``tpqp simulate``: one scenario with each backend, and its metrics table.

    Returns:
        The exit code, 0.

    Raises:
        UsageError: an unknown backend or scenario, a bad ``--option``, an output
            file of an unsupported format, or ``--plot`` without matplotlib.
    """
    backends = _check_backends(args.backend or ["icat", "hqp-daqp"])
    _check_scenarios([args.scenario])
    options = _parse_options(args.option, backends)
    if args.out:
        _check_file(args.out, METRICS_FORMATS, "--out")
    if args.plot:
        _check_file(args.plot, PLOT_FORMATS, "--plot")
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise UsageError("--plot needs matplotlib: pip install 'tpqp[bench]'") from None
    from . import sim

    comparison = sim.compare(
        args.scenario, backends, seed=args.seed, steps=args.steps, options=options,
        plant=args.plant, coordination=args.coordination,
    )  # fmt: skip
    first = next(iter(comparison.results.values()))
    print(f"{args.scenario} (seed {args.seed}), {first.steps} steps\n")
    if options:
        print("options: " + "; ".join(f"{b}: {o}" for b, o in options.items()) + "\n")
    print(comparison.format())
    if len(backends) >= 2:
        distance = comparison.distance(backends[0], backends[1])
        print(
            f"\n{backends[0]} vs {backends[1]}: max joint-space distance "
            f"{distance['joint']:.3g}, max tool distance {distance['tool']:.3g} m"
        )
    if args.out:
        _write_metrics(args.out, comparison)
        print(f"metrics: {args.out}")
    if args.plot:
        _plot_runs(args.plot, comparison)
        print(f"plot: {args.plot}")
    return 0


def _write_metrics(path: str, comparison) -> None:
    import csv
    import json

    rows = comparison.table()
    try:
        with open(path, "w", newline="") as handle:
            if path.lower().endswith(".json"):
                json.dump(rows, handle, indent=1, default=float)
            elif path.lower().endswith(".md"):
                handle.write(comparison.format() + "\n")
            else:
                columns = list(dict.fromkeys(key for row in rows for key in row))
                writer = csv.DictWriter(handle, fieldnames=columns)
                writer.writeheader()
                writer.writerows(rows)
    except OSError as exc:
        raise TpqpError(f"cannot write {path!r}: {exc}") from None


def _plot_runs(path: str, comparison) -> None:
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise TpqpError("plots need matplotlib: pip install 'tpqp[bench]'") from None
    figure = Figure(figsize=(10, 6.5), layout="constrained")
    FigureCanvasAgg(figure)
    errors_ax, jump_ax = figure.subplots(2, 1, sharex=True)
    for backend, result in comparison.results.items():
        for name, series in result.errors.items():
            errors_ax.semilogy(result.t, np.maximum(series, 1e-12), label=f"{backend}: {name}")
        jump = np.linalg.norm(np.diff(result.ydot, axis=0), axis=1)
        jump_ax.semilogy(result.t[1 : 1 + jump.size], np.maximum(jump, 1e-12), label=backend)
        for _, t_switch, _ in result.switches:
            jump_ax.axvline(t_switch, color="0.6", linestyle=":")
    errors_ax.set_ylabel("error [m, rad]")
    errors_ax.legend(fontsize=7, ncol=2)
    jump_ax.set_ylabel("||ydot(t+dt) - ydot(t)||")
    jump_ax.set_xlabel("t [s]")
    jump_ax.legend(fontsize=7)
    figure.suptitle(f"{comparison.scenario} (seed {comparison.seed})")
    try:
        figure.savefig(path, dpi=110)
    except OSError as exc:
        raise TpqpError(f"cannot write {path!r}: {exc}") from None


def cmd_report(args: argparse.Namespace) -> int:
    """Run ``tpqp report``: write ``report.md`` for a ``tpqp bench`` output directory.

    Returns:
        The exit code, 0.
    """
    from .bench.report import write_report

    print(f"report: {write_report(args.directory)}")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``tpqp: error: ...`` and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"tpqp: error: {message} (see: {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``tpqp`` argument parser.

    Its subcommands are ``bench`` (the default), ``simulate``, ``report``,
    ``demo`` and ``list``.

    Returns:
        The parser; each subcommand sets ``func``, the function that runs it.
    """
    from .profiles import PROFILES

    parser = _Parser(
        prog="tpqp",
        description="Task-priority control: analytic cascades and hierarchical QPs compared.",
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"tpqp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    raw = argparse.RawDescriptionHelpFormatter

    bench = sub.add_parser(
        "bench", help="benchmark backends on the scenarios (the default command)",
        formatter_class=raw,
        description="Closed-loop scenarios x backends: per-step solve times (warm and cold), "
        "certificate gaps, convergence, safety and velocity continuity; writes results.csv, "
        "results.json, traces/ and report.md with plots to --out. Existing rows are skipped "
        "(resumable) unless --rerun.",
        epilog="examples:\n  tpqp bench\n  tpqp bench --quick --out /tmp/bench\n"
        "  tpqp bench --scenario uvms-reach --backend icat --backend hqp-daqp --seeds 3\n"
        "  tpqp bench --scaling --backend tp --backend icat --backend hqp-daqp\n"
        "  tpqp bench --backend icat --seeds 0-99 --workers 2 "
        "--sweep icat:reg_threshold=0.001,0.01,0.1",
    )  # fmt: skip
    bench.add_argument(
        "--scenario",
        action="append",
        metavar="S",
        help="scenario (repeatable; default: the embedded set, see tpqp list)",
    )
    bench.add_argument(
        "--backend",
        action="append",
        metavar="B",
        help="backend (repeatable; default: every installed one)",
    )
    bench.add_argument(
        "--profile",
        default="default",
        choices=list(PROFILES),
        help="tolerance profile of the QP backends (default: default)",
    )
    bench.add_argument("--steps", type=_positive, help="steps per run (default: the horizon)")
    bench.add_argument(
        "--seeds",
        type=_seeds,
        metavar="K|A-B|A,B,...",
        help=f"K: seeds 0..K-1 (default {DEFAULT_SEEDS}; --quick {QUICK_SEEDS}); "
        "A-B: A to B inclusive; A,B,...: these seeds (ranges allowed in lists)",
    )
    bench.add_argument(
        "--quick",
        action="store_true",
        help="2 scenarios, short runs (under a minute); with --scaling: fewer sizes",
    )
    bench.add_argument(
        "--full",
        action="store_true",
        help="every installed backend on every 7- and 4-joint scenario "
        "(default: 11 backends, 6 scenarios, about 5 minutes)",
    )
    bench.add_argument(
        "--option",
        action="append",
        metavar="BACKEND:KEY=VALUE",
        help="a backend option (repeatable; VALUE read as a number, "
        "true/false or text), e.g. --option icat:eta=0.5",
    )
    bench.add_argument(
        "--scaling",
        action="store_true",
        help="cost per solve versus variables (6..50) and levels (1..10)",
    )
    bench.add_argument(
        "--sweep",
        action="append",
        metavar="BACKEND:KEY=V1,V2,...",
        help="run every value of a backend option (repeatable: the cartesian "
        "product); rows labelled e.g. icat[reg_threshold=0.01]",
    )
    bench.add_argument(
        "--workers",
        type=_positive,
        metavar="N",
        help="run the (scenario, seed, option set) units on a local Dask "
        "cluster of N worker processes (needs tpqp[dist])",
    )
    bench.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run them on the Dask scheduler at ADDRESS, e.g. "
        "tcp://127.0.0.1:8786 (needs tpqp[dist])",
    )
    bench.add_argument(
        "--timeout",
        type=_positive_float,
        default=10.0,
        metavar="S",
        help="seconds to wait for the scheduler and a worker (default 10)",
    )
    bench.add_argument(
        "--plant",
        choices=["ideal", "vehicle-lag"],
        help="plant model of every run (default: each scenario's own, ideal "
        "for most); recorded in the rows' options",
    )
    bench.add_argument(
        "--coordination",
        action="store_true",
        help="arm-vehicle coordination for every backend: a second solve for "
        "the arm alone with the measured vehicle velocity",
    )
    bench.add_argument("--rerun", action="store_true", help="run again rows already in --out")
    bench.add_argument("--out", default=DEFAULT_OUT, metavar="DIR",
                       help=f"output directory (default: {DEFAULT_OUT})")  # fmt: skip
    bench.set_defaults(func=cmd_bench)

    simulate = sub.add_parser(
        "simulate", help="run one scenario with some backends: metrics table and plots",
        formatter_class=raw,
        epilog="example:\n  tpqp simulate uvms-navigate-grasp --backend tp --backend icat "
        "--backend hqp-daqp --plot grasp.png",
    )  # fmt: skip
    simulate.add_argument("scenario", help="scenario name (see tpqp list)")
    simulate.add_argument(
        "--backend",
        action="append",
        metavar="B",
        help="backend (repeatable; default: icat and hqp-daqp)",
    )
    simulate.add_argument("--seed", type=_seed, default=0, help="scenario seed (default 0)")
    simulate.add_argument(
        "--option",
        action="append",
        metavar="BACKEND:KEY=VALUE",
        help="a backend option (repeatable), e.g. --option tp:pinv=dls",
    )
    simulate.add_argument("--steps", type=_positive, help="steps (default: the horizon)")
    simulate.add_argument(
        "--out", metavar="FILE", help="write the metrics table (.csv, .json or .md)"
    )
    simulate.add_argument("--plot", metavar="PNG", help="plot errors and velocity jumps")
    simulate.add_argument(
        "--plant",
        choices=["ideal", "vehicle-lag"],
        help="plant model (default: the scenario's own, ideal for most)",
    )
    simulate.add_argument(
        "--coordination",
        action="store_true",
        help="arm-vehicle coordination: a second solve for the arm alone "
        "with the measured vehicle velocity",
    )
    simulate.set_defaults(func=cmd_simulate)  # fmt: skip

    report = sub.add_parser(
        "report",
        help="rebuild report.md and its plots from saved results",
        epilog="example: tpqp report bench-results",
    )
    report.add_argument("directory", help="a tpqp bench output directory")
    report.set_defaults(func=cmd_report)

    demo = sub.add_parser(
        "demo",
        help="solve the built-in demo hierarchy with every backend",
        epilog="example: tpqp demo --backend icat --repeat 1000",
    )
    demo.add_argument(
        "--backend",
        action="append",
        metavar="B",
        help="backend to run (repeatable); default: every installed one",
    )
    demo.add_argument("--seed", type=_seed, default=0, help="seed of the demo stack (default 0)")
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
        "list", help="backends (with solver versions), scenarios and tolerance profiles",
        epilog="example: tpqp list",
    )  # fmt: skip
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


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not value > 0 or not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def _seeds(text: str) -> list[int]:
    """``K`` (seeds 0..K-1), ``A-B`` (inclusive) or ``A,B,...`` (items may be ranges)."""
    text = text.strip()
    if text.isdigit():
        count = int(text)
        if count <= 0:
            raise argparse.ArgumentTypeError(f"expected a positive seed count, got {count}")
        return list(range(count))
    seeds: dict[int, None] = {}  # ordered, without repeats
    for item in text.split(","):
        first, dash, last = item.strip().partition("-")
        if not first.isdigit() or (dash and not last.isdigit()):
            raise argparse.ArgumentTypeError(
                f"expected K, A-B or A,B,... with seeds >= 0, got {text!r} (item {item!r})"
            )
        low, high = int(first), int(last) if dash else int(first)
        if high < low:
            raise argparse.ArgumentTypeError(f"seed range {item!r} is empty ({high} < {low})")
        seeds.update(dict.fromkeys(range(low, high + 1)))
    return list(seeds)


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a seed >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a seed >= 0, got {value}")
    return value


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``tpqp`` command; ``bench`` is the default subcommand.

    Args:
        argv: the arguments (default ``sys.argv[1:]``).

    Returns:
        The exit code: the subcommand's, or 2 after printing a tpqp error.
    """
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or (argv[0].startswith("-") and argv[0] not in ("-h", "--help", "--version")):
        argv = ["bench", *argv]  # the benchmark is the default command
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except TpqpError as error:
        print(f"tpqp: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
