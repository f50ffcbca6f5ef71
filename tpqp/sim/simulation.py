"""Closed-loop kinematic simulation of a scenario with any backend.

At each control step ``k`` (time ``t_k = k dt``) :func:`simulate` fires the
scenario's due action switches, builds the levels of the current state,
solves them, and integrates ``ydot`` over ``dt`` on the configuration
manifold (``pin.integrate``: the vehicle pose moves on SE(3), the arm joints
additively). It records what a comparison needs (time, configuration,
``ydot``, every task's value and activation, per-level violations and
residuals, per-step build and solve time and status, the tool and vehicle
poses and the scenario's errors) as NumPy arrays in a
:class:`~tpqp.sim.SimulationResult`, which also exports a tidy (long-format) table.

The plant (:mod:`tpqp.sim.plant`) decides what the robot does with the
command: ``"ideal"`` applies it (the default), ``"vehicle-lag"`` is a sluggish
vehicle in a current with a quick arm. With ``coordination=True`` each step
solves twice (:mod:`tpqp.sim.coordination`): the full stack, whose vehicle
part goes to the vehicle, then the arm alone with the measured vehicle
velocity on the right-hand side.

A step whose solver fails is recorded with its status; the run then stops
(``on_failure="stop"``, the default) or goes on with the robot held still
for that step (``ydot = 0``, ``on_failure="continue"``). A failed step never
moves the robot with a partial or non-finite velocity.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..backends import Solver
from ..exceptions import SolverFailed, TpqpError
from ..solution import Solution, Status, residuals, violations
from ..tasks import InequalityTask
from .coordination import ANALYTIC_BACKENDS, arm_levels, joint_velocity_level
from .plant import Plant, make_plant
from .result import InequalityInfo, SimulationResult
from .scenarios import ActionSwitch, Scenario, make_scenario

__all__ = [
    "ON_FAILURE",
    "Run",
    "VEHICLE_VELOCITY_LIMIT",
    "simulate",
    "velocity_limits",
]

ON_FAILURE = ("stop", "continue")
#: vehicle velocity limits of the plant, ``[v_b; w_b]`` [m/s, rad/s]
VEHICLE_VELOCITY_LIMIT = np.array([1.0, 1.0, 1.0, 0.5, 0.5, 0.5])


def velocity_limits(robot: Any) -> NDArray[np.float64]:
    """The plant's limit on every entry of ``ydot`` (arm joints, then the vehicle)."""
    limits = np.asarray(robot.joint_velocity_limit, dtype=float)
    limits = np.where(np.isfinite(limits) & (limits > 0.0), limits, np.inf)
    if robot.has_vehicle:
        limits = np.concatenate([limits, VEHICLE_VELOCITY_LIMIT])
    return limits


def _solver(backend: str | Solver, options: Mapping[str, Any]) -> tuple[Solver, str]:
    if isinstance(backend, Solver):
        if options:
            raise TpqpError("give backend options to the Solver, not to simulate(), with a Solver")
        return backend, backend.name
    if not isinstance(backend, str):
        raise TpqpError(f"backend must be a name or a tpqp.Solver, got {type(backend).__name__}")
    solver = Solver(backend, on_failure="return", **options)
    return solver, backend


def _arm_solver(solver: Solver) -> Solver:
    """A second solver of the same backend and options, for the arm-only hierarchy."""
    fixed = {key for key, _ in solver.spec.fixed}
    options = {k: v for k, v in solver.backend.options.items() if k not in fixed}
    return Solver(solver.name, on_failure="return", **options)


def _scenario_info(scenario: Scenario) -> dict[str, Any]:
    inequalities = {
        task.name: InequalityInfo(np.array(task.minimum), np.array(task.maximum))
        for task in scenario.stack.tasks
        if isinstance(task, InequalityTask)
    }
    actions = scenario.stack.actions
    return {
        "errors": {e.name: e for e in scenario.errors},
        "safety": tuple(scenario.safety),
        "inequalities": inequalities,
        "transition_duration": None if actions is None else actions.duration,
        "horizon": scenario.horizon,
    }


class Run:
    """One closed-loop run, advanced a step at a time (what :func:`simulate` loops over).

    Several runs can be stepped in lockstep (the benchmark interleaves
    backends this way). Arguments as :func:`simulate`; ``hook(k, problem,
    solution)`` is called after each solve, outside the timed region (the
    benchmark times cold solves and certifies sampled steps there).
    """

    def __init__(
        self,
        scenario: Scenario | str,
        backend: str | Solver = "icat",
        *,
        seed: int = 0,
        steps: int | None = None,
        on_failure: str = "stop",
        saturate: bool = True,
        hook: Callable[[int, Any, Any], None] | None = None,
        plant: str | Plant | None = None,
        coordination: bool = False,
        **options: Any,
    ) -> None:
        if on_failure not in ON_FAILURE:
            raise TpqpError(f"on_failure must be one of {ON_FAILURE}, got {on_failure!r}")
        if isinstance(scenario, str):
            scenario = make_scenario(scenario, seed)
        self.solver, self.backend = _solver(backend, options)
        if not isinstance(coordination, (bool, np.bool_)):
            raise TpqpError(f"coordination must be True or False, got {coordination!r}")
        if plant is None or (isinstance(plant, str) and plant == scenario.plant):
            self.plant = make_plant(scenario.plant, **scenario.plant_parameters)
        else:
            self.plant = make_plant(plant)
        #: coordination needs a vehicle; on a fixed base it is the single solve
        self.coordination = bool(coordination) and bool(scenario.robot.has_vehicle)
        self.arm_solver = _arm_solver(self.solver) if self.coordination else None
        if steps is None:
            steps = scenario.steps
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
            raise TpqpError(f"steps must be a positive integer, got {steps!r}")
        actions = scenario.stack.actions
        if actions is not None and actions.switch_time != 0.0:
            raise TpqpError(
                f"scenario {scenario.name!r} has already switched actions; build a fresh one "
                "with make_scenario() for each run"
            )
        names = [task.name for task in scenario.stack.tasks]
        if len(set(names)) != len(names):
            raise TpqpError(f"scenario {scenario.name!r}: task names must be unique, got {names}")
        scenario.reset()
        self.plant.reset(scenario.robot, scenario.seed)
        self.scenario = scenario
        self.on_failure = on_failure
        self.hook = hook
        self.total = int(steps)
        robot = scenario.robot
        n = robot.n
        self.k = 0
        self.stopped = False
        self._limits = velocity_limits(robot) if saturate else np.full(n, np.inf)
        self._configurations = [robot.configuration.copy()]
        self._ydot = np.zeros((self.total, n))
        self._applied = np.zeros((self.total, n))
        self._full = np.zeros((self.total, n)) if self.coordination else None
        self._saturated = np.zeros(self.total, dtype=bool)
        self._split = np.zeros((self.total, 2))
        self._solve_time = np.zeros(self.total)
        self._step_time = np.zeros(self.total)
        self._build_time = np.zeros(self.total)
        self._status: list[Status] = []
        self._violations: list[NDArray[np.float64]] = []
        self._residuals: list[NDArray[np.float64]] = []
        self._values: dict[str, list[NDArray[np.float64]]] = {name: [] for name in names}
        self._activations: dict[str, list[NDArray[np.float64]]] = {name: [] for name in names}
        self._errors: dict[str, list[float]] = {e.name: [] for e in scenario.errors}
        self._tools: list[NDArray[np.float64]] = []
        self._rotations: list[NDArray[np.float64]] = []
        self._vehicles: list[NDArray[np.float64]] = []
        self._pending: list[ActionSwitch] = list(scenario.switches)
        self._switches: list[tuple[int, float, str]] = []
        self._messages: list[tuple[int, str]] = []
        self._level_names: list[str] = []

    @property
    def done(self) -> bool:
        """Every step ran, or the run stopped on a failure."""
        return self.stopped or self.k >= self.total

    def _record_state(self, problem: Any) -> None:
        robot = self.scenario.robot
        for rows in problem.rows:
            for r in rows:
                self._values[r.task].append(np.array(r.x, dtype=float))
                self._activations[r.task].append(np.array(r.activation, dtype=float))
        for measure in self.scenario.errors:
            self._errors[measure.name].append(measure.function(robot))
        R, p = robot.frame_pose(robot.tool_frame)
        self._tools.append(p.copy())
        self._rotations.append(R.copy())
        if robot.has_vehicle:
            self._vehicles.append(robot.eta)

    def step(self) -> Status:
        """Run control step ``k``: switch actions, build, solve, integrate. Return its status."""
        if self.done:
            raise TpqpError("this run is over: every step ran or it stopped on a failure")
        scenario, robot, k = self.scenario, self.scenario.robot, self.k
        t = k * scenario.dt
        while self._pending and self._pending[0].due(robot, t):
            switch = self._pending.pop(0)
            scenario.stack.actions.switch(switch.action, t)
            self._switches.append((k, t, switch.action))
        problem = scenario.stack.build(robot, t)
        if not self._level_names:
            self._level_names = [level.name for level in problem.levels]
        self._record_state(problem)
        failure = None
        solution: Solution | None
        start = time.perf_counter_ns()
        try:
            solution = self.solver.solve(problem.levels)
        except SolverFailed as exc:  # a Solver built with on_failure="raise"
            solution = exc.solution
            failure = str(exc)
        self._step_time[k] = (time.perf_counter_ns() - start) * 1e-9
        self._build_time[k] = problem.build_time
        answer = None if solution is None else solution.ydot
        status = Status.FAILED if solution is None else solution.status
        if solution is not None:
            self._solve_time[k] = solution.solve_time
        solved = status is Status.SOLVED and answer is not None and bool(np.isfinite(answer).all())
        if status is Status.SOLVED and not solved:
            status = Status.NON_FINITE
        if answer is None or not solved:
            if failure is None:
                failure = f"step {k} (t = {t:.3f} s): {self.backend} returned {status.value}"
            self._messages.append((k, failure))
            answer = np.zeros(robot.n)
        ydot: NDArray[np.float64] = answer
        if self.hook is not None:
            self.hook(k, problem, solution)
        scale = float(np.min(self._limits / np.maximum(np.abs(ydot), 1e-300)))
        self._saturated[k] = scale < 1.0
        command = ydot * min(1.0, scale)
        applied = None
        if solved and self.coordination:
            ydot, applied, status = self._coordinate(k, t, problem, solution, ydot, command)
            solved = status is Status.SOLVED
        self._status.append(status)
        self._ydot[k] = ydot
        self._violations.append(violations(problem.levels, ydot))
        self._residuals.append(residuals(problem.levels, ydot))
        self.k = k + 1
        if not solved and self.on_failure == "stop":
            self.stopped = True
            return status
        if applied is None:
            applied = self._apply(command)
        self._applied[k] = applied
        J = robot.frame_jacobian(robot.tool_frame)[:3]
        arm = robot.arm_columns
        self._split[k, 0] = np.linalg.norm(J[:, arm] @ applied[arm])
        if robot.has_vehicle:
            vehicle = robot.vehicle_columns
            self._split[k, 1] = np.linalg.norm(J[:, vehicle] @ applied[vehicle])
        robot.integrate_inplace(applied, scenario.dt)
        self._configurations.append(robot.configuration.copy())
        return status

    def _apply(self, command: NDArray[np.float64]) -> NDArray[np.float64]:
        """The plant's applied velocity for a (saturated) command of the whole system."""
        robot, dt = self.scenario.robot, self.scenario.dt
        applied = np.empty(robot.n)
        arm = robot.arm_columns
        if robot.has_vehicle:
            vehicle = robot.vehicle_columns
            applied[vehicle] = self.plant.vehicle(robot, command[vehicle], dt)
        applied[arm] = self.plant.arm(command[arm], dt)
        return applied

    def _coordinate(
        self,
        k: int,
        t: float,
        problem: Any,
        solution: Any,
        ydot: NDArray[np.float64],
        command: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], Status]:
        """Send the vehicle part, solve for the arm with the measured vehicle velocity.

        The arm solve transforms the levels the full solve answered: the given
        ones, or, when a backend blended ramping rows (``transitions=
        "continuous"``), its blended levels, so both solves agree on the
        transition.

        Returns the step's command ``[qdot_arm; v]``, the applied velocity and
        the arm solve's status (a failed arm solve holds the arm still; the
        vehicle has its command already).
        """
        robot, dt = self.scenario.robot, self.scenario.dt
        arm, vehicle = robot.arm_columns, robot.vehicle_columns
        assert self._full is not None and self.arm_solver is not None
        self._full[k] = ydot
        measured = self.plant.vehicle(robot, command[vehicle], dt)
        blended = solution.extras.get("transitions", {}).get("levels")
        source = problem.levels if blended is None else blended
        levels = arm_levels(source, arm, vehicle, measured)
        bounds = joint_velocity_level(self._limits[arm])
        if bounds is not None and self.arm_solver.name not in ANALYTIC_BACKENDS:
            levels = [bounds, *levels]
        start = time.perf_counter_ns()
        answer = self.arm_solver.solve(levels)  # built with on_failure="return"
        self._step_time[k] += (time.perf_counter_ns() - start) * 1e-9
        self._solve_time[k] += answer.solve_time
        status = answer.status
        qdot: NDArray[np.float64] = answer.ydot
        if status is Status.SOLVED and not np.isfinite(qdot).all():
            status = Status.NON_FINITE
        out = np.array(ydot, dtype=float)
        if status is not Status.SOLVED:
            self._messages.append(
                (k, f"step {k} (t = {t:.3f} s): {self.backend} (arm solve) returned "
                    f"{status.value}")
            )  # fmt: skip
            qdot = np.zeros(robot.n_arm)
        out[arm] = qdot
        limits = self._limits[arm]
        scale = float(np.min(limits / np.maximum(np.abs(qdot), 1e-300)))
        self._saturated[k] |= scale < 1.0
        applied = np.empty(robot.n)
        applied[vehicle] = measured
        applied[arm] = self.plant.arm(qdot * min(1.0, scale), dt)
        return out, applied, status

    def result(self) -> SimulationResult:
        """The record so far (call once the run is :attr:`done`)."""
        scenario, robot, run = self.scenario, self.scenario.robot, self.k
        if not self.stopped and len(self._tools) < len(self._configurations):
            # the final state (a stopped run ends at its failed step's state)
            self._record_state(scenario.stack.build(robot, run * scenario.dt))
        states = len(self._configurations)
        dt = scenario.dt
        return SimulationResult(
            scenario=scenario.name,
            backend=self.backend,
            seed=scenario.seed,
            dt=dt,
            t=dt * np.arange(states, dtype=np.float64),
            configuration=np.array(self._configurations),
            ydot=self._ydot[:run].copy(),
            applied=self._applied[:run].copy(),
            status=list(self._status),
            solve_time=self._solve_time[:run].copy(),
            step_time=self._step_time[:run].copy(),
            build_time=self._build_time[:run].copy(),
            level_names=list(self._level_names),
            violations=np.array(self._violations).reshape(run, -1),
            residuals=np.array(self._residuals).reshape(run, -1),
            values={key: np.array(v[:states]) for key, v in self._values.items()},
            activations={key: np.array(v[:states]) for key, v in self._activations.items()},
            errors={key: np.array(v[:states]) for key, v in self._errors.items()},
            tool_position=np.array(self._tools[:states]),
            tool_rotation=np.array(self._rotations[:states]),
            vehicle=np.array(self._vehicles[:states]) if robot.has_vehicle else None,
            switches=list(self._switches),
            stopped=self.stopped,
            messages=list(self._messages),
            scenario_info=_scenario_info(scenario),
            plant=self.plant.describe(),
            coordination=self.coordination,
            full_ydot=None if self._full is None else self._full[:run].copy(),
            saturated=self._saturated[:run].copy(),
            tool_split=self._split[:run].copy(),
        )


def simulate(
    scenario: Scenario | str,
    backend: str | Solver = "icat",
    *,
    seed: int = 0,
    steps: int | None = None,
    on_failure: str = "stop",
    saturate: bool = True,
    hook: Callable[[int, Any, Any], None] | None = None,
    plant: str | Plant | None = None,
    coordination: bool = False,
    **options: Any,
) -> SimulationResult:
    """Run ``scenario`` in closed loop with ``backend``.

    Args:
        scenario: a :class:`Scenario`, or a name for :func:`make_scenario`
            (with ``seed``). A given Scenario object is reset to its start
            first; its action manager must not have switched yet.
        backend: a backend name (a reusable :class:`tpqp.Solver` is built
            with ``options``) or a :class:`tpqp.Solver`.
        seed: the scenario's seed when ``scenario`` is a name.
        steps: number of control steps (default: the scenario's horizon / dt).
        on_failure: ``"stop"`` or ``"continue"`` (hold still for the step).
        saturate: the plant's actuators saturate: a commanded ``ydot`` beyond
            the robot's velocity limits (arm joints: the model's; vehicle:
            :data:`VEHICLE_VELOCITY_LIMIT`) is scaled down uniformly (its
            direction kept) before it is integrated. The record keeps both
            the commanded and the applied velocity.
        hook: called as ``hook(k, problem, solution)`` after every solve,
            outside the timed region.
        plant: ``"ideal"``, ``"vehicle-lag"`` or a :class:`tpqp.sim.Plant`;
            None: the scenario's own plant. A name is built with the
            scenario's plant parameters when it names the scenario's plant
            (``"vehicle-lag"`` on a ``*-current`` scenario keeps its current),
            with the plant's defaults otherwise.
        coordination: solve twice per step, the full stack then the arm alone
            with the measured vehicle velocity (:func:`tpqp.sim.arm_levels`);
            on a fixed-base robot there is nothing to coordinate and the run
            is the single solve.
        **options: backend options (with a backend name).

    Returns:
        The :class:`~tpqp.sim.SimulationResult`.

    Raises:
        TpqpError: bad ``steps`` or ``on_failure``, unknown backend or
            scenario, bad options.
    """
    run = Run(
        scenario, backend, seed=seed, steps=steps, on_failure=on_failure, saturate=saturate,
        hook=hook, plant=plant, coordination=coordination, **options,
    )  # fmt: skip
    while not run.done:
        run.step()
    return run.result()
