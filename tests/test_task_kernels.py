"""The compiled build of a stack's rows against its reference, each task's ``compute``.

``PriorityStack(kernel="numba")`` computes every task's rates, activations
and bounds in one compiled pass (:func:`tpqp.tasks._kernels.stack_rows`);
``kernel="numpy"`` calls each task's :meth:`tpqp.tasks.Task.compute`. They
run the same operations on the same numbers: the tests ask for the same
bits, on random states of the scenarios (transitions under way, tasks near
their thresholds) and on random inequality tasks of every threshold mode.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import tpqp
from tpqp import tasks
from tpqp.robots import load_uvms
from tpqp.sim import ScenarioNotFound, make_scenario
from tpqp.tasks import Category, TaskError
from tpqp.tasks._kernels import stack_rows
from tpqp.tasks.stack import _plan
from tpqp.tasks.task import _rate_norm

FIELDS = ("J", "xdot", "activation", "lower", "upper")


def _assert_same_bits(problem, reference):
    for level, ref in zip(problem.levels, reference.levels, strict=True):
        for field in FIELDS:
            np.testing.assert_array_equal(getattr(level, field), getattr(ref, field))
        assert (level.name, level.hard, level.m, level.n) == (ref.name, ref.hard, ref.m, ref.n)
    for rows, ref_rows in zip(problem.rows, reference.rows, strict=True):
        for r, ref in zip(rows, ref_rows, strict=True):
            assert (r.task, r.kind, r.category) == (ref.task, ref.kind, ref.category)
            for got, expected in zip(r[3:], ref[3:], strict=True):
                np.testing.assert_array_equal(got, expected)


# --- the rate norm ------------------------------------------------------------------


def test_rate_norm_is_the_euclidean_norm_to_round_off():
    rng = np.random.default_rng(1)
    for k in range(2000):
        m = int(rng.integers(1, 14))
        scale = 10.0 ** rng.choice([-200.0, -160.0, -3.0, 0.0, 3.0, 160.0, 200.0])
        rates = (rng.normal(size=m) * scale).tolist()
        if k % 7 == 0:
            rates[0] = 0.0
        expected = math.hypot(*rates)  # correctly rounded (CPython >= 3.10)
        assert _rate_norm(rates) == pytest.approx(expected, rel=4e-16 * m, abs=0.0)
    assert _rate_norm([0.0, 0.0]) == 0.0
    assert _rate_norm([3.0, -4.0]) == 5.0
    assert _rate_norm([math.inf, 1.0]) == math.inf
    assert math.isnan(_rate_norm([math.nan, 1.0]))


# --- the scenarios: compiled against compute, state after state ------------------------


def _scenario(name):
    try:
        return make_scenario(name, 0)
    except ScenarioNotFound as error:  # a robot that is not installed
        pytest.skip(str(error))


@pytest.mark.parametrize(
    "name", ["uvms-navigate-grasp", "uvms-reach", "uvms-joint-limits", "uvms-singular"]
)
def test_compiled_rows_are_those_of_compute_over_random_states(name):
    """300 states each: a closed loop pushed by random velocities, actions switching.

    The kicks drive the tasks through their bands (activations strictly
    between 0 and 1, exactly 0 and exactly 1) and the rates into and out of
    saturation; the switches put transition activations between 0 and 1.
    """
    scenario = _scenario(name)
    robot, stack = scenario.robot, scenario.stack
    reference = tasks.PriorityStack(
        stack.groups, actions=stack.actions, robot=robot, kernel="numpy"
    )
    solver = tpqp.Solver("icat", on_failure="return")
    rng = np.random.default_rng(3)
    actions = list(stack.actions.actions) if stack.actions is not None else []
    seen = {"inside a band": 0, "ramp": 0, "saturated": 0}
    t = 0.0
    for k in range(300):
        if actions and k % 50 == 25:
            stack.actions.switch(actions[(k // 50 + 1) % len(actions)], t)
        problem = stack.build(robot, t)
        assert stack._plan is not None  # the compiled path, after the first build
        _assert_same_bits(problem, reference.build(robot, t))
        for rows in problem.rows:
            for r in rows:
                seen["inside a band"] += int(((r.activation > 0) & (r.activation < 1)).any())
        if stack.actions is not None and stack.actions.in_transition(t):
            seen["ramp"] += 1
        flat = [r for rows in problem.rows for r in rows]
        seen["saturated"] += sum(
            abs(_rate_norm(r.xdot.tolist()) - task.max_rate) < 1e-12
            for task, r in zip(stack.tasks, flat, strict=True)
        )
        ydot = solver.solve(problem.levels).ydot + rng.normal(0.0, 0.2, robot.n)
        robot.integrate_inplace(ydot, scenario.dt)
        t += scenario.dt
    assert seen["inside a band"] > 20 and seen["saturated"] > 10  # coverage, not tolerance
    assert not actions or seen["ramp"] > 20


# --- random inequality and equality tasks: the kernel against _objective -------------------


class _Threshold(tasks.InequalityTask):
    default_category = Category.SAFETY

    def _evaluate(self, robot):
        raise AssertionError("not evaluated")


class _Goal(tasks.EqualityTask):
    default_category = Category.OPTIONAL

    def _evaluate(self, robot):
        raise AssertionError("not evaluated")


def _random_threshold_task(rng, rows, mode):
    minimum = rng.uniform(-2.0, 0.0, rows)
    maximum = rng.uniform(1.0, 3.0, rows)
    band = rng.uniform(0.05, 0.4, rows)
    if mode == 0:
        maximum = None
    elif mode == 1:
        minimum = None
    elif mode == 3:  # mixed: some rows one-sided
        minimum = np.where(rng.random(rows) < 0.4, -np.inf, minimum)
        maximum = np.where(np.isfinite(minimum) & (rng.random(rows) < 0.5), np.inf, maximum)
    max_rate = None if rng.random() < 0.3 else float(rng.uniform(0.01, 0.5))
    gain = float(rng.uniform(0.1, 3.0))
    task = _Threshold(minimum=minimum, maximum=maximum, band=band, max_rate=max_rate, gain=gain)
    task._check_rows(rows)
    return task


def _near_thresholds(rng, task, rows):
    """Values at, inside and beyond the bands (exact band edges included)."""
    x_min = np.where(np.isfinite(task.minimum), task.minimum, 0.5)
    x_max = np.where(np.isfinite(task.maximum), task.maximum, 0.5)
    picks = rng.integers(0, 6, rows)
    x = rng.uniform(-2.5, 3.5, rows)
    x = np.where(picks == 0, x_min, x)
    x = np.where(picks == 1, x_min + task.band, x)
    x = np.where(picks == 2, x_max - task.band * rng.uniform(0.0, 1.0, rows), x)
    return np.where(picks == 3, x_max, x)


def _kernel_rows(task_list, values, transitions, n=3):
    """The kernel's rows for ``task_list`` at ``values`` (one array per task)."""
    shapes = [((x.shape[0], n), x.shape) for x in values]
    plan = _plan(task_list, shapes)
    assert plan is not None
    row_constants, segments = plan.row_constants, plan.segments
    targets = [
        task.target if isinstance(task, tasks.EqualityTask) else task.rate
        for task in task_list
        if not isinstance(task, tasks.InequalityTask)
    ]
    M = sum(x.shape[0] for x in values)
    J = np.ones((M, n))
    X = np.concatenate(values + targets)
    V = np.empty((4, M))
    valid = stack_rows(J, X, row_constants, segments, np.array(transitions, dtype=float), V)
    return V, valid


def test_kernel_rows_are_those_of_objective_for_random_tasks():
    """1200 random stacks of 1 to 4 tasks: every threshold mode, 1 to 8 rows, ramps."""
    rng = np.random.default_rng(7)
    modes_seen = set()
    for _ in range(1200):
        task_list, values = [], []
        for _task in range(int(rng.integers(1, 5))):
            kind = rng.integers(0, 4)
            rows = int(rng.integers(1, 9))
            if kind == 0:
                m = int(rng.integers(1, 7))
                max_rate = None if rng.random() < 0.3 else float(rng.uniform(0.01, 0.5))
                task = _Goal(gain=float(rng.uniform(0.1, 3.0)), max_rate=max_rate)
                task.target = rng.normal(size=m)
                x = task.target + rng.normal(size=m) * 10.0 ** rng.uniform(-3, 1)
            elif kind == 1:
                task = tasks.MinimumVelocityTask(max_rate=float(rng.uniform(0.1, 1.0)))
                m = int(rng.integers(1, 7))
                task.rate = rng.normal(size=m)
                x = np.zeros(m)
            else:
                mode = int(rng.integers(0, 4))
                modes_seen.add(mode)
                task = _random_threshold_task(rng, rows, mode)
                x = _near_thresholds(rng, task, rows)
            task_list.append(task)
            values.append(x)
        transitions = [1.0 if rng.random() < 0.5 else float(rng.uniform(0, 1)) for _ in values]
        V, valid = _kernel_rows(task_list, values, transitions)
        assert valid
        first = 0
        for task, x, weight in zip(task_list, values, transitions, strict=True):
            expected = task._objective(x)
            stop = first + x.shape[0]
            for field, row in enumerate(expected):
                if field == 1:
                    row = row * weight if weight != 1.0 else row
                np.testing.assert_array_equal(V[field, first:stop], row)
            first = stop
    assert modes_seen == {0, 1, 2, 3}


def test_kernel_value_check_refuses_what_the_level_refuses():
    task = _random_threshold_task(np.random.default_rng(0), 3, 2)
    for bad in (np.nan, np.inf):
        x = np.array([0.5, bad, 0.5])
        _, valid = _kernel_rows([task], [x], [1.0])
        assert not valid


# --- the compiled path's guards ----------------------------------------------------------


class _Probe(tasks.InequalityTask):
    """x >= 0 on one row whose value is set by hand (the kernel's rows: a covered task)."""

    default_category = Category.SAFETY
    value = 0.5

    def _bind(self, robot):
        self._check_rows(1)

    def _evaluate(self, robot):
        J = np.zeros((1, robot.n))
        J[0, 0] = 1.0
        return np.array([self.value]), J


class _OwnRows(tasks.EqualityTask):
    """Overrides _objective: not covered by the kernel."""

    default_category = Category.OPTIONAL
    target = np.zeros(1)

    def _evaluate(self, robot):
        return np.zeros(1), np.ones((1, robot.n))

    def _objective(self, x):
        ones = np.ones(1)
        return ones, ones, ones, ones


@pytest.fixture(scope="module")
def robot():
    robot = load_uvms("uvms7")
    middle = 0.5 * (robot.joint_lower + robot.joint_upper)
    robot.set_state([0.0, 0.0, -20.0, 0.0, 0.0, 0.3], middle)
    return robot


def test_a_task_with_its_own_rows_keeps_the_numpy_path(robot):
    stack = tasks.PriorityStack([[_OwnRows()], [tasks.MinimumVelocityTask()]], robot=robot)
    for _ in range(3):
        levels = stack.build(robot).levels
        assert stack._plan is None
        assert levels[0].xdot[0] == 1.0


def test_new_goals_gains_and_thresholds_apply_at_once(robot):
    position = tasks.ToolPositionTask([1.0, 0.0, -20.0], gain=1.0)
    probe = _Probe(minimum=0.0, band=1.0, gain=2.0, name="probe")
    stack = tasks.PriorityStack([[probe], [position], [tasks.MinimumVelocityTask()]], robot=robot)
    reference = tasks.PriorityStack(stack.groups, robot=robot, kernel="numpy")
    for change in range(6):
        if change == 1:
            position.set_goal([0.5, 0.5, -19.5])
        elif change == 2:
            position.gain = 0.25
        elif change == 3:
            probe.max_rate = 0.01
        elif change == 4:
            probe._minimum_spec = 0.4  # new thresholds, as a rebind would set them
            probe._set_thresholds(1)
        for _ in range(2):
            problem = stack.build(robot)
            _assert_same_bits(problem, reference.build(robot))
        assert stack._plan is not None
    x_tool = robot.frame_pose("tool")[1]
    expected = 0.25 * (np.array([0.5, 0.5, -19.5]) - x_tool)
    np.testing.assert_allclose(problem.levels[1].xdot, expected, rtol=0.0, atol=1e-15)
    # x = 0.5 inside the new band [0.4, 1.4]: rate 2 (1.4 - 0.5) clamped to max_rate 0.01
    assert problem.levels[0].xdot[0] == 0.01
    assert problem.levels[0].lower[0] == pytest.approx(2.0 * (0.4 - 0.5))


def test_a_bad_value_on_the_compiled_path_names_the_level(robot):
    probe = _Probe(minimum=0.0, band=1.0, name="probe")
    stack = tasks.PriorityStack(
        [tasks.PriorityGroup([probe], name="guarded"), [tasks.MinimumVelocityTask()]],
        robot=robot,
    )
    stack.build(robot)
    stack.build(robot)
    assert stack._plan is not None
    probe.value = math.nan
    with pytest.raises(tpqp.ProblemError, match="level 'guarded'"):
        stack.build(robot)
    probe.value = 0.5
    stack.build(robot)


def test_a_transition_outside_0_1_raises_on_the_compiled_path(robot, monkeypatch):
    position = tasks.ToolPositionTask([1.0, 0.0, -20.0], name="reach")
    velocity = tasks.MinimumVelocityTask()
    manager = tasks.ActionManager(
        [tasks.Action("a", [position]), tasks.Action("b", [velocity])], initial="a", duration=1.0
    )
    stack = tasks.PriorityStack([[position], [velocity]], actions=manager, robot=robot)
    stack.build(robot, 0.0)
    stack.build(robot, 0.0)
    assert stack._plan is not None
    monkeypatch.setattr(manager, "transition_activations", lambda t: {id(position): 1.5})
    with pytest.raises(TaskError, match="task 'reach': transition activation 1.5 not in"):
        stack.build(robot, 0.0)


# --- the pointing kernel against its numpy reference --------------------------------------


def _random_state(robot, rng):
    eta = np.r_[rng.uniform(-2, 2, 3), rng.uniform(-0.6, 0.6, 2), rng.uniform(-np.pi, np.pi)]
    robot.set_state(eta, rng.uniform(robot.joint_lower, robot.joint_upper))


@pytest.mark.parametrize("horizontal", [True, False])
def test_pointing_kernel_matches_numpy(robot, horizontal):
    """400 states: random targets, targets on the axis (theta ~ 0) and behind it (~ pi)."""
    rng = np.random.default_rng(11 + horizontal)
    compiled = tasks.VehicleAlignmentTask([1.0, 0.0, 0.0], horizontal=horizontal)
    reference = tasks.VehicleAlignmentTask([1.0, 0.0, 0.0], horizontal=horizontal, kernel="numpy")
    camera = tasks.CameraCenteringTask([1.0, 0.0, 0.0])
    camera_reference = tasks.CameraCenteringTask([1.0, 0.0, 0.0], kernel="numpy")
    kinds = {"near 0": 0, "near pi": 0, "general": 0}
    for k in range(400):
        _random_state(robot, rng)
        pairs = ((compiled, reference, "base_link"), (camera, camera_reference, "camera"))
        for task, ref, frame in pairs:
            R, p = robot.frame_pose(frame)
            axis = R @ task.axis
            distance = rng.uniform(0.05, 20.0)
            if k % 4 == 0:  # on the axis, up to 1e-10 rad off
                target = p + distance * (axis + rng.normal(size=3) * 1e-10 * (k % 8 == 0))
            elif k % 4 == 1:  # behind
                target = p - distance * (axis + rng.normal(size=3) * 1e-7 * (k % 8 == 1))
            else:
                target = p + rng.normal(size=3) * distance
            task.set_target(target)
            ref.set_target(target)
            x, J = task.value(robot), task.jacobian(robot)
            x_ref, J_ref = ref.value(robot), ref.jacobian(robot)
            np.testing.assert_allclose(x, x_ref, rtol=0.0, atol=1e-15)
            # the two differ in the round-off of R axis and c J6 (BLAS there, a loop here),
            # which the Jacobian's 1 / sin(theta) amplifies near 0 and pi
            theta = float(x_ref[0])
            scale = max(1.0, float(np.abs(J_ref).max())) / max(math.sin(theta), 1e-300)
            if theta >= 1e-9:
                np.testing.assert_allclose(J, J_ref, rtol=0.0, atol=4e-16 * scale)
            else:  # the minimum: zero Jacobians
                assert not J.any() and not J_ref.any()
            near = "near 0" if theta < 1e-6 else "near pi" if theta > np.pi - 1e-6 else "general"
            kinds[near] += 1
    assert min(kinds.values()) > 100


def test_pointing_kernel_raises_the_numpy_errors(robot):
    R, p = robot.frame_pose("base_link")
    for kernel in ("numba", "numpy"):
        above = tasks.VehicleAlignmentTask(p + [0.0, 0.0, -3.0], kernel=kernel)
        with pytest.raises(TaskError, match="the target is above or below the frame origin"):
            above.value(robot)
        at = tasks.VehicleAlignmentTask(p, horizontal=False, kernel=kernel)
        with pytest.raises(TaskError, match="the target is at the frame origin"):
            at.value(robot)
        vertical = tasks.VehicleAlignmentTask(p + 1.0, axis=R.T @ [0.0, 0.0, 1.0], kernel=kernel)
        with pytest.raises(TaskError, match="the pointing axis is vertical"):
            vertical.value(robot)
    with pytest.raises(TaskError, match="kernel must be one of"):
        tasks.VehicleAlignmentTask([1.0, 0.0, 0.0], kernel="C")


def test_horizontal_attitude_kernel_matches_numpy(robot):
    """400 attitudes: tilts from 1e-12 rad to upside down (the kernel leaves 0 and pi)."""
    rng = np.random.default_rng(13)
    compiled = tasks.HorizontalAttitudeTask()
    reference = tasks.HorizontalAttitudeTask(kernel="numpy")
    tilts = []
    for k in range(400):
        tilt = 10.0 ** rng.uniform(-12.0, 0.1)
        direction = rng.uniform(-np.pi, np.pi)
        roll, pitch = tilt * math.cos(direction), tilt * math.sin(direction)
        if k % 5 == 0:  # near upside down
            roll, pitch = math.copysign(np.pi - tilt, roll), 0.0
        eta = np.r_[rng.uniform(-2, 2, 3), roll, pitch, rng.uniform(-np.pi, np.pi)]
        robot.set_state(eta, rng.uniform(robot.joint_lower, robot.joint_upper))
        x, J = compiled.value(robot), compiled.jacobian(robot)
        x_ref, J_ref = reference.value(robot), reference.jacobian(robot)
        np.testing.assert_array_equal(x, x_ref)  # the same float operations
        scale = max(1.0, float(np.abs(J_ref).max()))
        np.testing.assert_allclose(J, J_ref, rtol=0.0, atol=4e-16 * scale)
        tilts.append(float(x_ref[0]))
    tilts = np.array(tilts)
    assert (tilts < 1e-9).sum() > 20 and ((tilts > 1e-9) & (tilts < 1e-6)).sum() > 50
    assert (tilts > np.pi - 1e-6).sum() > 20
    with pytest.raises(TaskError, match="kernel must be one of"):
        tasks.HorizontalAttitudeTask(kernel="C")
