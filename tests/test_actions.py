"""Actions: smooth transition activations, continuity of activations and solutions."""

from __future__ import annotations

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

import tpqp  # noqa: E402
from tpqp import tasks  # noqa: E402
from tpqp.robots import load_uvms  # noqa: E402
from tpqp.tasks import TaskError  # noqa: E402

DURATION = 2.0  # [s]
SWITCH = 10.0  # [s]


def test_ramps_closed_forms():
    assert tasks.raised_cosine_ramp(0.0) == 0.0 and tasks.raised_cosine_ramp(1.0) == 1.0
    assert tasks.raised_cosine_ramp(0.5) == pytest.approx(0.5)
    assert tasks.raised_cosine_ramp(1 / 3) == pytest.approx(0.25)  # (1 - cos(pi/3)) / 2
    assert tasks.smoothstep_ramp(0.25) == pytest.approx(3 / 16 - 2 / 64)
    assert tasks.raised_cosine_ramp(-1.0) == 0.0 and tasks.smoothstep_ramp(2.0) == 1.0


@pytest.fixture(scope="module")
def robot():
    robot = load_uvms("uvms7")
    q = 0.5 * (robot.joint_lower + robot.joint_upper)
    robot.set_state([0.0, 0.0, -20.0, 0.02, -0.03, 0.4], q)
    return robot


def mission(robot, ramp="raised_cosine"):
    R, p = robot.frame_pose("tool")
    safety = tasks.JointLimitsTask(band=0.1)
    attitude = tasks.HorizontalAttitudeTask(maximum=0.1, band=0.05)
    vehicle = tasks.VehiclePositionTask(robot.vehicle_position + [2.0, 1.0, 0.0])
    heading = tasks.VehicleHeadingTask(0.8)
    arm_fixed = tasks.ArmFixedTask()
    tool = tasks.ToolPositionTask(p + [0.3, 0.0, -0.2])
    tool_rot = tasks.ToolOrientationTask(R)
    navigate = tasks.Action("navigate", [attitude, vehicle, heading, arm_fixed])
    grasp = tasks.Action("grasp", [attitude, tool, tool_rot])
    manager = tasks.ActionManager(
        [navigate, grasp], initial="navigate", duration=DURATION, ramp=ramp
    )
    stack = tasks.PriorityStack(
        [
            [safety],
            [attitude],
            [arm_fixed],
            [tool, tool_rot],
            [vehicle, heading],
            [tasks.MinimumVelocityTask()],
        ],
        actions=manager,
        robot=robot,
    )
    named = dict(
        safety=safety,
        attitude=attitude,
        vehicle=vehicle,
        heading=heading,
        arm_fixed=arm_fixed,
        tool=tool,
        tool_rot=tool_rot,
    )
    return manager, stack, named


def test_transition_values(robot):
    manager, _, t = mission(robot)
    manager.switch("grasp", SWITCH)
    a = manager.transition_activation
    expected = [
        (SWITCH, 0.0),
        (SWITCH + 0.5, 0.5 - 0.5 * np.cos(np.pi / 4)),
        (SWITCH + 1.0, 0.5),
        (SWITCH + DURATION, 1.0),
        (99.0, 1.0),
    ]
    for time, entering in expected:
        assert a(t["tool"], time) == pytest.approx(entering)
        assert a(t["vehicle"], time) == pytest.approx(1.0 - entering)  # leaving
        assert a(t["attitude"], time) == 1.0  # in both actions
        assert a(t["safety"], time) == 1.0  # in no action: always on
    assert manager.current == "grasp"
    assert manager.in_transition(SWITCH + 1.0) and not manager.in_transition(SWITCH + 2.5)


@pytest.mark.parametrize("ramp", ["raised_cosine", "smoothstep"])
def test_activations_change_continuously(robot, ramp):
    """Level activations sampled every 1 ms across the switch: no jump, max slope bounded."""
    manager, stack, _ = mission(robot, ramp)
    manager.switch("grasp", SWITCH)
    dt = 1e-3
    times = np.arange(SWITCH - 0.1, SWITCH + DURATION + 0.1, dt)
    activations = np.array(
        [np.concatenate([lv.activation for lv in stack.build(robot, t).levels]) for t in times]
    )
    steps = np.abs(np.diff(activations, axis=0)).max()
    max_slope = np.pi / 2 if ramp == "raised_cosine" else 1.5  # of the ramp, per unit s
    assert steps <= max_slope * dt / DURATION * (1 + 1e-9)
    # before the switch: navigate only; after the ramp: grasp only
    first, last = stack.build(robot, times[0]), stack.build(robot, times[-1])
    assert np.all(first.levels[3].activation == 0.0) and np.all(last.levels[3].activation == 1.0)
    assert np.all(first.levels[2].activation == 1.0) and np.all(last.levels[2].activation == 0.0)


def test_transition_multiplies_the_task_activation(robot):
    manager, stack, t = mission(robot)
    robot2 = robot.copy()
    robot2.set_state([0, 0, -20, 0.0, 0.075, 0.0], robot.q)  # tilt 0.075: in the band
    manager.switch("navigate", 0.0)
    tilt_activation = (1 + np.cos(np.pi * (0.1 - 0.075) / 0.05)) / 2
    attitude = stack.build(robot2, 5.0).rows[1][0]
    assert attitude.activation[0] == pytest.approx(tilt_activation)
    # a task leaving mid-band: its activation is a(x) * a_p(t)
    leaving = tasks.Action("leave", [t["vehicle"]])
    only_vehicle = tasks.ActionManager(
        [leaving, tasks.Action("idle", [])], initial="leave", duration=DURATION
    )
    stack2 = tasks.PriorityStack([[t["attitude"]], [t["vehicle"]]], actions=only_vehicle)
    only_vehicle.switch("idle", 1.0)
    rows = stack2.build(robot2, 1.5).rows
    assert rows[0][0].activation[0] == pytest.approx(tilt_activation)  # in no action
    assert np.allclose(rows[1][0].activation, 1 - tasks.raised_cosine_ramp(0.25))


def test_switch_mid_transition_is_continuous(robot):
    manager, _, t = mission(robot)
    manager.switch("grasp", SWITCH)
    before = manager.transition_activation(t["tool"], SWITCH + 0.7)
    manager.switch("navigate", SWITCH + 0.7)
    assert manager.transition_activation(t["tool"], SWITCH + 0.7) == pytest.approx(before)
    halfway = before * (1 - tasks.raised_cosine_ramp(0.5))
    assert manager.transition_activation(t["tool"], SWITCH + 1.7) == pytest.approx(halfway)
    assert manager.transition_activation(t["tool"], SWITCH + 2.7) == 0.0


def test_icat_solution_is_continuous_across_the_transition(robot):
    manager, stack, _ = mission(robot)
    manager.switch("grasp", SWITCH)
    dt = 2e-3
    solutions = np.array(
        [
            tpqp.solve(stack.build(robot, t).levels, "icat").ydot
            for t in np.arange(SWITCH - 0.02, SWITCH + DURATION + 0.02, dt)
        ]
    )
    jumps = np.linalg.norm(np.diff(solutions, axis=0), axis=1)
    assert jumps.max() < 0.02  # [mixed units / 2 ms]; a cut-off task would jump by ~1
    ends = np.linalg.norm(solutions[0] - solutions[-1])
    assert ends > 0.1  # the two actions do command different motions


def test_bad_actions(robot):
    manager, _, t = mission(robot)
    with pytest.raises(TaskError, match="duration must be finite and > 0"):
        tasks.ActionManager([tasks.Action("a", [])], initial="a", duration=0.0)
    with pytest.raises(TaskError, match="unknown action 'dock'"):
        manager.switch("dock", 1.0)
    manager.switch("grasp", 5.0)
    with pytest.raises(TaskError, match="not before the previous switch"):
        manager.switch("navigate", 4.0)
    with pytest.raises(TaskError, match="unknown ramp"):
        tasks.ActionManager([tasks.Action("a", [])], initial="a", ramp="linear")
    with pytest.raises(TaskError, match="two actions are named"):
        tasks.ActionManager([tasks.Action("a", []), tasks.Action("a", [])], initial="a")
    with pytest.raises(TaskError, match="lists a task twice"):
        tasks.Action("a", [t["tool"], t["tool"]])
    with pytest.raises(TaskError, match="not in the priority stack"):
        tasks.PriorityStack([[t["safety"]]], actions=manager)
    stack = tasks.PriorityStack([[t[k] for k in t]], actions=manager)
    with pytest.raises(TaskError, match="give the time t"):
        stack.build(robot)
