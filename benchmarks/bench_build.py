"""The whole control step against the solve alone, split into its phases.

For each UVMS scenario, at the scenario's initial state and at a state a
few control steps later (tasks active, transitions under way), time in one
process, interleaved round by round (every timed call runs once per round,
so a disturbance of the shared machine hits all of them alike):

- ``kin``: ``robot.set_configuration(q)``, the kinematics of a new state
  (one ``pin.computeJointJacobians`` and ``pin.updateFramePlacements``);
- ``eval``: the same, then every task's value and Jacobian (the frames'
  placements and Jacobians read from the robot for the first time);
- ``build``: the same, then ``PriorityStack.build(robot, t)`` (the values
  and Jacobians, the transition activations, every rate, activation and
  bound, the stacking and the :class:`tpqp.Level` creation);
- ``solve``: ``tpqp.Solver(backend).solve(levels)`` for ``icat`` and
  ``hqp-daqp`` on the levels of that state;
- ``step``: ``set_configuration``, ``build`` and ``solve`` in one call, the
  whole control step but the integration.

The table gives the phases as differences (``tasks = eval - kin``, ``rows
= build - eval``: the transition activations, every rate, activation and
bound, the stacking and the levels) and the ratio ``step / solve`` per
backend, and ``in-step``: the solve's share of the step over the solve
alone, ``(step - build) / solve``. Above 1, the solve costs more right
after a build than in a loop of solves of the same levels (the build's
work leaves the caches and branch predictors colder for it): that part of
``step / solve`` is no cost of the build's own. ``--tasks`` adds, per
task, a new state then that task's value and Jacobian (its frames read
first), less the state alone: the build computes the rows of every task in
one pass, not one ``Task.compute`` per task. Times are medians over
``--repeat`` rounds of the mean of ``--inner`` calls (``--cpu``: the
process CPU clock, less disturbed by other processes). Compare runs by
these ratios, not by their absolute times, on a shared machine. BLAS
pinned to one thread. Last, the per-call overhead of ``tpqp.Solver.solve``
itself, with a backend that does nothing but return a ``Solution``.

Runs against any tpqp tree on ``PYTHONPATH`` (the public API, plus the
tasks' ``_evaluate`` to split the evaluation from the rows), so that a
before/after comparison is two runs of this file.

Usage: python benchmarks/bench_build.py [--repeat N] [--inner K] [--tasks] [--cpu]
[--scenario NAME ...]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402

import tpqp  # noqa: E402
from tpqp.sim import make_scenario  # noqa: E402

SCENARIOS = ("uvms-navigate-grasp", "uvms-reach", "uvms-singular", "uvms4-reach")
BACKENDS = ("icat", "hqp-daqp")

CLOCK = time.perf_counter


def _interleaved(calls: dict[str, Callable[[], object]], repeat: int, inner: int) -> dict:
    """Median over ``repeat`` rounds of the mean time of ``inner`` calls [s], per call.

    Each round runs every call ``inner`` times, one call after the other.
    """
    rounds: dict[str, list[float]] = {key: [] for key in calls}
    for _ in range(repeat):
        for key, call in calls.items():
            start = CLOCK()
            for _ in range(inner):
                call()
            rounds[key].append((CLOCK() - start) / inner)
    return {key: float(np.median(values)) for key, values in rounds.items()}


class _NoopBackend(tpqp.Backend):
    """Returns zeros at once, as a Solution: what is left is Solver.solve's own cost."""

    defaults = {"option": 1.0}

    def solve(self, levels, n):
        return tpqp.Solution(ydot=np.zeros(n), backend=self.name, options=dict(self.options))


def _solver_overhead(levels, repeat: int, inner: int) -> tuple[float, float]:
    """``(Solver.solve with the no-op backend, the no-op backend alone)`` [s]."""
    tpqp.register_backend(tpqp.BackendSpec("bench-noop", _NoopBackend, "no-op (benchmark)"))
    solver = tpqp.Solver("bench-noop")
    n = levels[0].n
    times = _interleaved(
        {
            "total": lambda: solver.solve(levels),
            "alone": lambda: solver.backend.solve(levels, n),
        },
        repeat,
        inner * 10,
    )
    return times["total"], times["alone"]


def _states(name: str, steps: int):
    """``(scenario, t)`` at the initial state and after ``steps`` icat steps."""
    scenario = make_scenario(name, 0)
    yield scenario, 0.0
    solver = tpqp.Solver("icat", on_failure="return")
    t = 0.0
    for _ in range(steps):
        t += scenario.dt
        problem = scenario.stack.build(scenario.robot, t)
        scenario.robot.integrate_inplace(solver.solve(problem.levels).ydot, scenario.dt)
    yield scenario, t


def _calls(scenario, t: float, solvers: dict) -> dict[str, Callable[[], object]]:
    """The timed calls of one state (see the module docstring)."""
    robot, stack = scenario.robot, scenario.stack
    q = robot.configuration
    tasks = stack.tasks
    levels = stack.build(robot, t).levels

    def kin() -> None:
        robot.set_configuration(q)

    def evaluate() -> None:
        robot.set_configuration(q)
        for task in tasks:
            task._evaluate(robot)

    def build() -> None:
        robot.set_configuration(q)
        stack.build(robot, t)

    calls: dict[str, Callable[[], object]] = {
        "kin": kin,
        "eval": evaluate,
        "build": build,
    }
    for backend, solver in solvers.items():
        solver.solve(levels)  # first call (compile or cache load) outside the timing

        def solve(solver=solver) -> None:
            solver.solve(levels)

        def step(solver=solver) -> None:
            robot.set_configuration(q)
            solver.solve(stack.build(robot, t).levels)

        calls[f"solve {backend}"] = solve
        calls[f"step {backend}"] = step
    return calls


def _task_calls(scenario) -> dict[str, Callable[[], object]]:
    """Per task: a new state, then that task's value and Jacobian (its frames read first).

    And the state alone.
    """
    robot, stack = scenario.robot, scenario.stack
    q = robot.configuration

    def one(task) -> Callable[[], object]:
        def call() -> None:
            robot.set_configuration(q)
            task._evaluate(robot)

        return call

    calls = {task.name: one(task) for task in stack.tasks}
    calls["(kinematics)"] = lambda: robot.set_configuration(q)
    return calls


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=15, help="rounds per timing")
    parser.add_argument("--inner", type=int, default=40, help="calls per round")
    parser.add_argument("--steps", type=int, default=40, help="control steps to the 2nd state")
    parser.add_argument("--tasks", action="store_true", help="also time each task's rows")
    parser.add_argument("--cpu", action="store_true", help="time with the process CPU clock")
    parser.add_argument("--scenario", action="append", help="only these scenarios")
    args = parser.parse_args(argv)
    global CLOCK
    CLOCK = time.process_time if args.cpu else time.perf_counter

    print(
        "times in us (medians); tasks = values and Jacobians, rows = rates, activations, "
        "bounds, stacking and Level creation; step/s = whole step / solve; in-step = "
        "(step - build) / solve"
    )
    head = f"{'scenario':<20} {'t':>4} {'M':>4} {'kin':>6} {'tasks':>6} {'rows':>6} {'build':>6}"
    for backend in BACKENDS:
        head += f" {backend:>9} {'step/s':>6} {'in-step':>7}"
    print(head)
    ratios: dict[str, list[float]] = {backend: [] for backend in BACKENDS}
    in_step: dict[str, list[float]] = {backend: [] for backend in BACKENDS}
    last_levels = None
    for name in args.scenario or SCENARIOS:
        try:
            states = list(_states(name, args.steps))
        except tpqp.TpqpError as error:
            print(f"{name:<20} skipped: {error}")
            continue
        for scenario, t in states:
            solvers = {b: tpqp.Solver(b, on_failure="return") for b in BACKENDS}
            calls = _calls(scenario, t, solvers)
            last_levels = scenario.stack.build(scenario.robot, t).levels
            m = sum(level.m for level in last_levels)
            medians = _interleaved(calls, args.repeat, args.inner)
            times = {key: value * 1e6 for key, value in medians.items()}
            kin, ev, bd = times["kin"], times["eval"], times["build"]
            line = f"{name:<20} {t:4.2f} {m:4d} {kin:6.1f} {ev - kin:6.1f} {bd - ev:6.1f}"
            line += f" {bd:6.1f}"
            for backend in BACKENDS:
                solve, step = times[f"solve {backend}"], times[f"step {backend}"]
                ratios[backend].append(step / solve)
                in_step[backend].append((step - bd) / solve)
                line += f" {solve:9.1f} {step / solve:6.2f} {(step - bd) / solve:7.2f}"
            print(line, flush=True)
            if args.tasks:
                costs = _interleaved(_task_calls(scenario), args.repeat, args.inner)
                kin_alone = costs.pop("(kinematics)")
                for task_name, cost in costs.items():
                    print(f"    {task_name:<28} {(cost - kin_alone) * 1e6:8.1f}")
    for backend, values in ratios.items():
        if values:
            print(
                f"step / solve with {backend}: median {np.median(values):.2f}, "
                f"max {np.max(values):.2f}; (step - build) / solve: median "
                f"{np.median(in_step[backend]):.2f}"
            )
    if last_levels is not None:
        total, alone = _solver_overhead(last_levels, args.repeat, args.inner)
        print(
            f"Solver.solve overhead ({len(last_levels)} levels, no-op backend): "
            f"{(total - alone) * 1e6:.1f} us (total {total * 1e6:.1f} us, of which the "
            f"backend's Solution {alone * 1e6:.1f} us)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
