"""Tasks: activations, reference rates, velocity-damper bounds, stacks, errors.

Expected numbers come from closed forms written in the tests (the state is
set so that the task value is known without the code under test).
"""

from __future__ import annotations

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

import tpqp  # noqa: E402
from tpqp import tasks  # noqa: E402
from tpqp.robots import FixedBaseArm, ModelError, load_uvms  # noqa: E402
from tpqp.sim import ScenarioNotFound, make_scenario, scenario_names  # noqa: E402
from tpqp.tasks import Category, Kind, TaskError  # noqa: E402

FLOOR_Z = -40.0  # [m] flat seafloor


@pytest.fixture(scope="module", params=["uvms7", "uvms4"])
def robot(request):
    return load_uvms(request.param)


def mid_joints(robot):
    return 0.5 * (robot.joint_lower + robot.joint_upper)


def place(robot, z=-20.0, roll=0.0, pitch=0.0, yaw=0.0, q=None):
    robot.set_state([1.0, -2.0, z, roll, pitch, yaw], mid_joints(robot) if q is None else q)


# --- activation functions -------------------------------------------------------------


def test_greater_than_activation_values_and_side():
    x_min, band = 2.0, 0.5
    a = tasks.greater_than_activation
    assert a(1.0, x_min, band) == 1.0 and a(x_min, x_min, band) == 1.0  # violated: 1
    assert a(x_min + band, x_min, band) == 0.0 and a(9.0, x_min, band) == 0.0  # past band
    assert a(x_min + band / 2, x_min, band) == pytest.approx(0.5)
    assert a(x_min + band / 3, x_min, band) == pytest.approx(0.75)  # (1 + cos(pi/3)) / 2
    xs = np.linspace(x_min, x_min + band, 2001)
    values = a(xs, x_min, band)
    assert np.all(np.diff(values) < 0.0)  # strictly monotone inside the band
    # C^1: flat at both ends of the band (one-sided slopes -> 0), max slope pi / (2 band)
    h = 1e-6
    assert abs(a(x_min + h, x_min, band) - 1.0) / h < 1e-4
    assert abs(a(x_min + band - h, x_min, band)) / h < 1e-4
    slopes = np.abs(np.diff(values) / np.diff(xs))
    assert slopes.max() == pytest.approx(np.pi / (2 * band), rel=1e-5)


def test_less_than_activation_is_the_mirror():
    x_max, band = 0.1, 0.05
    a = tasks.less_than_activation
    assert a(0.2, x_max, band) == 1.0 and a(x_max, x_max, band) == 1.0
    assert a(x_max - band, x_max, band) == 0.0 and a(-1.0, x_max, band) == 0.0
    assert a(x_max - band / 3, x_max, band) == pytest.approx(0.75)
    xs = np.linspace(x_max - band, x_max, 1001)
    assert np.all(np.diff(a(xs, x_max, band)) > 0.0)


@pytest.mark.parametrize("band", [0.0, -0.1, np.nan, np.inf])
def test_activation_rejects_bad_band(band):
    with pytest.raises(TaskError, match="band"):
        tasks.greater_than_activation(1.0, 0.0, band)
    with pytest.raises(TaskError, match="band"):
        tasks.AltitudeTask([0, 0, FLOOR_Z], 1.0, band)


# --- inequality tasks: activation, reference rate, velocity damper ---------------------


def test_altitude_rows_follow_the_velocity_damper(robot):
    """x >= x_min: lower = gain (x_min - x), upper = +inf, x_star = x_min + band."""
    gain, x_min, band, max_rate = 0.8, 2.0, 1.0, 0.5
    task = tasks.AltitudeTask(
        [5.0, 5.0, FLOOR_Z], minimum=x_min, band=band, gain=gain, max_rate=max_rate
    )
    for altitude in [0.5, 1.9, 2.0, 2.25, 2.5, 2.75, 3.0, 3.5, 10.0]:
        place(robot, z=FLOOR_Z + altitude, roll=0.3, pitch=-0.2, yaw=1.0)
        rows = task.compute(robot)
        assert rows.x[0] == pytest.approx(altitude)
        s = np.clip((altitude - x_min) / band, 0, 1)
        assert rows.activation[0] == pytest.approx((1 + np.cos(np.pi * s)) / 2)
        expected_lower = min(gain * (x_min - altitude), max_rate)
        assert rows.lower[0] == pytest.approx(expected_lower)
        assert rows.upper[0] == np.inf
        expected_rate = gain * (x_min + band - altitude) if altitude < x_min + band else 0.0
        expected_rate = np.clip(expected_rate, -max_rate, max_rate)
        assert rows.xdot[0] == pytest.approx(expected_rate)
        # consistency: the analytic rate satisfies the QP bound wherever it acts
        if rows.activation[0] > 0:
            assert rows.xdot[0] >= rows.lower[0]
        # satisfied objective -> negative lower bound (approach allowed)
        assert (rows.lower[0] < 0) == (altitude > x_min)
    assert task.kind is Kind.INEQUALITY and task.category is Category.SAFETY


def test_horizontal_attitude_is_an_upper_bound_on_the_tilt(robot):
    """x <= x_max: upper = gain (x_max - x), lower = -inf, 1 beyond the threshold."""
    gain, x_max, band = 1.5, 0.1, 0.05
    task = tasks.HorizontalAttitudeTask(maximum=x_max, band=band, gain=gain)
    for roll, pitch in [(0.0, 0.0), (0.02, 0.0), (0.0, -0.06), (0.07, 0.0), (0.0, 0.2)]:
        place(robot, roll=roll, pitch=pitch, yaw=2.0)
        tilt = np.arccos(np.cos(roll) * np.cos(pitch))  # angle between k_b and k_w
        rows = task.compute(robot)
        assert rows.x[0] == pytest.approx(tilt, abs=1e-12)
        s = np.clip((x_max - tilt) / band, 0, 1)
        assert rows.activation[0] == pytest.approx((1 + np.cos(np.pi * s)) / 2)
        assert rows.upper[0] == pytest.approx(gain * (x_max - tilt))
        assert rows.lower[0] == -np.inf
        expected = gain * (x_max - band - tilt) if tilt > x_max - band else 0.0
        assert rows.xdot[0] == pytest.approx(expected)
        if rows.activation[0] > 0:
            assert rows.xdot[0] <= rows.upper[0]
    place(robot, roll=0.0, pitch=0.0)
    assert np.all(task.jacobian(robot) == 0.0)  # at rho = 0: the norm's minimum


def test_joint_limits_are_two_sided(robot):
    gain, band, margin = 2.0, 0.2, 0.05
    task = tasks.JointLimitsTask(band=band, margin=margin, gain=gain)
    q = mid_joints(robot)
    lo, hi = robot.joint_lower + margin, robot.joint_upper - margin
    q[0] = lo[0] - 0.01  # violated lower limit
    q[1] = hi[1] - 0.1  # inside the upper band: activation (1 + cos(pi/2)) / 2 = 0.5
    place(robot, q=q)
    rows = task.compute(robot)
    assert np.allclose(rows.x, q)
    assert rows.activation[0] == 1.0 and rows.activation[1] == pytest.approx(0.5)
    assert np.all(rows.activation[2:] == 0.0)
    assert rows.xdot[0] == pytest.approx(gain * (lo[0] + band - q[0]))  # pushes up
    assert rows.xdot[1] == pytest.approx(gain * (hi[1] - band - q[1]))  # pushes down
    assert np.all(rows.xdot[2:] == 0.0)
    assert np.allclose(rows.lower, gain * (lo - q)) and np.allclose(rows.upper, gain * (hi - q))
    assert rows.lower[0] > 0 and rows.upper[1] > 0 and rows.lower[1] < 0
    J = task.jacobian(robot)
    assert (
        np.array_equal(J[:, : robot.n_arm], np.eye(robot.n_arm)) and not J[:, robot.n_arm :].any()
    )


# --- equality tasks ----------------------------------------------------------------------


def test_equality_reference_rate_and_saturation(robot):
    place(robot, z=-20.0)
    goal = np.array([4.0, 2.0, -17.0])
    error = goal - np.array([1.0, -2.0, -20.0])  # norm sqrt(9 + 16 + 9)
    rows = tasks.VehiclePositionTask(goal, gain=0.5).compute(robot)
    assert np.allclose(rows.xdot, 0.5 * error)
    assert np.array_equal(rows.lower, rows.xdot) and np.array_equal(rows.upper, rows.xdot)
    assert np.all(rows.activation == 1.0)
    saturated = tasks.VehiclePositionTask(goal, gain=0.5, max_rate=0.3).compute(robot)
    assert np.linalg.norm(saturated.xdot) == pytest.approx(0.3)
    assert np.allclose(saturated.xdot, 0.3 * error / np.linalg.norm(error))


def test_orientation_error_is_the_rotation_vector(robot):
    place(robot, yaw=0.5)
    task = tasks.VehicleOrientationTask([0.0, 0.0, 0.0], gain=2.0)
    rows = task.compute(robot)
    assert np.allclose(rows.x, [0.0, 0.0, 0.5])
    assert np.allclose(rows.xdot, [0.0, 0.0, -1.0])
    # L(rho) rho = rho: the exact Jacobian keeps the axis (w aligned with rho)
    l = robot.n_arm  # noqa: E741
    w_b = np.array([0.0, 0.0, -1.0])
    ydot = np.concatenate((np.zeros(l + 3), w_b))
    assert np.allclose(task.jacobian(robot) @ ydot, [0.0, 0.0, -1.0])
    # at a general error rho, the Jacobian is [n n^T + N(theta)] J_w, written out here
    rho = np.array([0.3, -1.1, 0.7])
    theta = np.linalg.norm(rho)
    n = rho / theta
    nx = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    P = np.eye(3) - np.outer(n, n)
    N = theta / 2 * (1 / np.tan(theta / 2) * np.eye(3) - nx) @ P
    R = robot.vehicle_rotation
    task.set_goal(pin.exp3(rho).T @ R)  # R goal^T = exp(rho)
    rows = task.compute(robot)
    assert np.allclose(rows.x, rho)
    J_w = robot.frame_jacobian(robot.vehicle_frame)[3:]
    assert np.allclose(rows.J, (np.outer(n, n) + N) @ J_w)


def test_rotation_error_near_zero_and_pi(robot):
    place(robot, roll=0.2, pitch=-0.1, yaw=0.7)
    R = robot.frame_pose("tool")[0]
    task = tasks.ToolOrientationTask(np.eye(3))
    rng = np.random.default_rng(0)
    for angle in [0.0, 1e-9, 1e-4, 0.5, 2.9, 3.05, np.pi - 1e-7]:
        axis = rng.standard_normal(3)
        axis /= np.linalg.norm(axis)
        task.set_goal(pin.exp3(axis * angle).T @ R)
        assert np.allclose(task.value(robot), axis * angle, atol=1e-8)


def test_heading_error_wraps(robot):
    place(robot, yaw=3.0)
    rows = tasks.VehicleHeadingTask(-3.0, gain=1.0).compute(robot)
    assert rows.x[0] == pytest.approx(6.0 - 2 * np.pi)
    assert rows.xdot[0] == pytest.approx(2 * np.pi - 6.0)


def test_manipulability_is_product_of_singular_values(robot):
    rng = np.random.default_rng(3)
    place(robot, q=rng.uniform(robot.joint_lower, robot.joint_upper))
    J = robot.frame_jacobian("tool")[:, : robot.n_arm]
    expected = np.sqrt(np.linalg.det(J @ J.T if robot.n_arm >= 6 else J.T @ J))
    assert tasks.ManipulabilityTask().manipulability(robot) == pytest.approx(expected)
    assert not tasks.ManipulabilityTask().jacobian(robot)[:, robot.n_arm :].any()


@pytest.mark.parametrize("rows", ["all", "linear", "angular"])
def test_manipulability_kernel_matches_numpy(robot, rows):
    """The compiled value and gradient against the numpy reference, singular states included."""
    rng = np.random.default_rng(4)
    compiled = tasks.ManipulabilityTask(rows=rows)
    reference = tasks.ManipulabilityTask(rows=rows, kernel="numpy")
    compiled.bind(robot)
    reference.bind(robot)
    singular = 0
    for k in range(300):
        q = rng.uniform(robot.joint_lower, robot.joint_upper)
        if k % 3 == 0:  # stretched: elbow and wrist straight, roll axes aligned
            q[rng.choice(robot.n_arm, size=robot.n_arm // 2, replace=False)] = 0.0
        place(robot, roll=rng.uniform(-1, 1), yaw=rng.uniform(-3, 3), q=q)
        x, J = compiled._evaluate(robot)
        x_ref, J_ref = reference._evaluate(robot)
        s = np.linalg.svd(robot.frame_jacobian("tool")[reference._ROWS[rows], : robot.n_arm])[1]
        singular += int(s[-1] <= 1e-9 * s[0])
        scale = max(1.0, float(np.abs(J_ref).max()))
        assert abs(x[0] - x_ref[0]) <= 1e-13 * max(1.0, abs(x_ref[0]))
        assert np.abs(J - J_ref).max() <= 1e-12 * scale
        assert J.shape == J_ref.shape == (1, robot.n) and not J[0, robot.n_arm :].any()
    if rows != "angular":  # (aligned joint axes do not make the angular rows rank-deficient)
        assert singular > 0  # the near-singular branch was exercised


def test_obstacle_distance_between_spheres(robot):
    place(robot)
    R, p = robot.frame_pose("tool")
    center = p + np.array([0.0, 0.0, -1.0])
    task = tasks.ObstacleAvoidanceTask([(center, 0.3)], [("tool", 0.1)], minimum=0.2, band=0.3)
    assert task.value(robot)[0] == pytest.approx(1.0 - 0.3 - 0.1)
    offset = tasks.ObstacleAvoidanceTask(
        [(center, 0.3)], [tasks.BodySphere("tool", 0.1, tuple(R.T @ [0.0, 0.0, -0.2]))]
    )
    assert offset.value(robot)[0] == pytest.approx(0.8 - 0.4)


def test_camera_centering_angle(robot):
    place(robot, yaw=0.4)
    R, p = robot.frame_pose("camera")
    axis = R[:, 2]
    side = R[:, 0]
    target = p + 5.0 * (np.cos(0.2) * axis + np.sin(0.2) * side)
    assert tasks.CameraCenteringTask(target).value(robot)[0] == pytest.approx(0.2)


def test_velocity_tasks(robot):
    place(robot)
    l = robot.n_arm  # noqa: E741
    rows = tasks.VehicleMotionTask().compute(robot)
    assert rows.J.shape == (6, l + 6) and np.array_equal(rows.J[:, l:], np.eye(6))
    assert np.all(rows.xdot == 0.0) and np.all(rows.lower == 0) and np.all(rows.upper == 0)
    surge = tasks.VehicleMotionTask(rate=[0.5, 0, 0, 0, 0, 0]).compute(robot)
    assert np.allclose(surge.xdot, [0.5, 0, 0, 0, 0, 0])
    assert tasks.ArmFixedTask().tag == "[E, constraint]"
    assert tasks.VehicleMotionTask(category="constraint").category is Category.CONSTRAINT


# --- stack, levels and backends ----------------------------------------------------------


def realistic_stack(robot, goal, goal_rotation):
    return tasks.PriorityStack(
        [
            [tasks.JointLimitsTask(band=0.1)],
            [tasks.AltitudeTask([0, 0, FLOOR_Z], minimum=1.5, band=1.0)],
            [tasks.HorizontalAttitudeTask(maximum=0.1, band=0.05)],
            [tasks.ManipulabilityTask(0.005, 0.005)],
            tasks.PriorityGroup(
                [
                    tasks.ToolPositionTask(goal, gain=0.5, max_rate=0.3),
                    tasks.ToolOrientationTask(goal_rotation, gain=0.5, max_rate=0.3),
                ],
                name="tool pose",
            ),
            [tasks.ArmShapeTask(mid_joints(robot), gain=0.2)],
            [tasks.MinimumVelocityTask()],
        ],
        robot=robot,
    )


def test_stack_builds_levels(robot):
    place(robot)
    R, p = robot.frame_pose("tool")
    stack = realistic_stack(robot, p + [0.3, 0.1, -0.2], R)
    problem = stack.build(robot)
    l = robot.n_arm  # noqa: E741
    assert [level.m for level in problem.levels] == [l, 1, 1, 1, 6, l, l + 6]
    assert all(level.n == l + 6 for level in problem.levels)
    assert problem.levels[4].name == "tool pose"
    assert problem.levels[0].name == "joint limits"
    assert problem.build_time > 0.0
    tool = problem.rows[4]
    assert [r.task for r in tool] == ["tool position", "tool orientation"]
    assert np.array_equal(problem.levels[4].J, np.vstack([r.J for r in tool]))
    assert np.array_equal(problem.levels[4].xdot, np.concatenate([r.xdot for r in tool]))
    assert "tool pose" in problem.describe()
    hard = tasks.PriorityStack([tasks.PriorityGroup([tasks.ArmFixedTask()], hard=True)])
    assert hard.build(robot).levels[0].hard


@pytest.mark.parametrize("backend", ["icat", "tp"])
def test_closed_loop_reaches_the_tool_goal(robot, backend):
    """Solve, integrate, repeat: the tool reaches a goal 0.4 m away, safety kept."""
    place(robot, z=FLOOR_Z + 3.0, yaw=0.3)
    R, p = (a.copy() for a in robot.frame_pose("tool"))
    goal = p + np.array([0.25, -0.2, -0.2])
    goal_rotation = pin.exp3(np.array([0.0, 0.3, 0.2])) @ R
    stack = realistic_stack(robot, goal, goal_rotation)
    robot = robot.copy()
    dt = 0.05
    for _ in range(400):
        solution = tpqp.solve(stack.build(robot).levels, backend)
        robot.integrate_inplace(solution.ydot, dt)
    R_end, p_end = robot.frame_pose("tool")
    assert np.linalg.norm(p_end - goal) < 5e-3  # [m]
    assert np.linalg.norm(pin.log3(R_end @ goal_rotation.T)) < 1e-2  # [rad]
    assert robot.vehicle_position[2] - FLOOR_Z > 1.5 - 0.05  # altitude kept
    tilt = np.arccos(np.clip(robot.vehicle_rotation[2, 2], -1, 1))
    assert tilt < 0.1 + 0.01


# --- bad input ---------------------------------------------------------------------------


@pytest.mark.parametrize("gain", [-1.0, 0.0, np.nan, np.inf, "fast"])
def test_bad_gain(gain):
    with pytest.raises(TaskError, match="gain"):
        tasks.ToolPositionTask([0, 0, 0], gain=gain)


def test_bad_task_parameters(robot):
    with pytest.raises(TaskError, match="max_rate"):
        tasks.ToolPositionTask([0, 0, 0], max_rate=-1.0)
    with pytest.raises(TaskError, match=r"goal must have shape \(3,\)"):
        tasks.ToolPositionTask([0, 0])
    with pytest.raises(TaskError, match=r"goal\[1\] is nan"):
        tasks.VehiclePositionTask([0, np.nan, 0])
    with pytest.raises(TaskError, match="not a rotation"):
        tasks.ToolOrientationTask(2 * np.eye(3))
    with pytest.raises(TaskError, match="category"):
        tasks.ToolPositionTask([0, 0, 0], category="urgent")
    with pytest.raises(TaskError, match="wider than the threshold"):
        tasks.HorizontalAttitudeTask(maximum=0.1, band=0.2)
    with pytest.raises(TaskError, match="overlap"):
        tasks.JointLimitsTask(band=2.0).bind(robot)
    with pytest.raises(TaskError, match="margin"):
        tasks.JointLimitsTask(margin=-0.1)
    with pytest.raises(TaskError, match="no arm joint 'elbow'"):
        tasks.ArmShapeTask([0.0], joints=["elbow"]).bind(robot)
    with pytest.raises(TaskError, match="preferred has 2 entries"):
        tasks.ArmShapeTask([0.0, 0.0]).bind(robot)
    with pytest.raises(TaskError, match="seafloor_normal must be non-zero"):
        tasks.AltitudeTask([0, 0, 0], seafloor_normal=[0, 0, 0])
    with pytest.raises(TaskError, match="rows must be one of"):
        tasks.ManipulabilityTask(rows="position")
    with pytest.raises(TaskError, match="kernel must be one of"):
        tasks.ManipulabilityTask(kernel="c")
    with pytest.raises(TaskError, match="obstacle 0 radius must be >= 0"):
        tasks.ObstacleAvoidanceTask([([0, 0, 0], -1.0)])
    with pytest.raises(TaskError, match="minimum .* above maximum"):
        tasks.PointingTask([1, 0, 0], frame="tool", axis=[0, 0, 1], minimum=1.0, maximum=0.5)
    with pytest.raises(TaskError, match="transition activation"):
        tasks.MinimumVelocityTask().compute(robot, transition=1.5)


def test_unknown_frame_fails_at_stack_construction(robot):
    task = tasks.ToolPositionTask([0, 0, 0], frame="gripper")
    with pytest.raises(ModelError, match="no frame 'gripper'"):
        tasks.PriorityStack([[task]], robot=robot)


def test_vehicle_task_on_a_fixed_base_arm():
    from importlib import resources

    with resources.as_file(resources.files("tpqp") / "data" / "uvms7.urdf") as path:
        arm = FixedBaseArm.from_urdf(path)
    with pytest.raises(TaskError, match="needs a vehicle"):
        tasks.HorizontalAttitudeTask().bind(arm)
    with pytest.raises(TaskError, match="has no camera frame"):
        tasks.CameraCenteringTask([1, 0, 0]).bind(arm)


def test_bad_stacks(robot):
    task = tasks.MinimumVelocityTask()
    with pytest.raises(TaskError, match="two priority groups"):
        tasks.PriorityStack([[task], [task]])
    with pytest.raises(TaskError, match="at least one"):
        tasks.PriorityStack([])
    with pytest.raises(TaskError, match="is empty"):
        tasks.PriorityStack([[]])
    with pytest.raises(TaskError, match="expected a tpqp.tasks.Task"):
        tasks.PriorityStack([["joint limits"]])


def test_undefined_state_is_reported(robot):
    place(robot)
    p = robot.frame_pose("camera")[1]
    with pytest.raises(TaskError, match="target is at the frame origin"):
        tasks.CameraCenteringTask(p.copy()).value(robot)
    place(robot, pitch=np.pi / 2)
    with pytest.raises(TaskError, match="yaw is undefined"):
        tasks.VehicleHeadingTask(0.0).value(robot)


class _ConstantRows(tasks.VelocityTask):
    """Two rows ``J = value * ones``: a Jacobian the test chooses."""

    default_category = Category.OPTIONAL
    value = 1.0

    def _velocity_jacobian(self, robot):
        return np.full((2, robot.n), self.value)


def test_stack_build_is_the_level_constructor(robot):
    """The stacked, once-validated build gives the levels Level() gives for each group."""
    place(robot)
    R, p = robot.frame_pose("tool")
    stack = realistic_stack(robot, p + [0.3, 0.1, -0.2], R)
    problem = stack.build(robot)
    for level, rows, group in zip(problem.levels, problem.rows, stack.groups, strict=True):
        ref = tpqp.Level(
            np.concatenate([r.J for r in rows]),
            np.concatenate([r.xdot for r in rows]),
            np.concatenate([r.activation for r in rows]),
            np.concatenate([r.lower for r in rows]),
            np.concatenate([r.upper for r in rows]),
            group.hard,
            group.name,
        )
        for field in ("J", "xdot", "activation", "lower", "upper"):
            np.testing.assert_array_equal(getattr(level, field), getattr(ref, field))
            assert not getattr(level, field).flags.writeable
        assert (level.hard, level.name) == (ref.hard, ref.name)
    # the levels own their arrays: later builds do not change them
    J0 = problem.levels[4].J.copy()
    place(robot, z=-25.0)
    stack.build(robot)
    np.testing.assert_array_equal(problem.levels[4].J, J0)


def test_stack_build_names_the_level_of_a_bad_task(robot):
    place(robot)
    bad = _ConstantRows(name="constant")
    stack = tasks.PriorityStack(
        [
            [tasks.JointLimitsTask()],
            tasks.PriorityGroup([bad], name="chosen"),
            [tasks.MinimumVelocityTask()],
        ],
        robot=robot,
    )
    bad.value = np.nan
    with pytest.raises(tpqp.ProblemError, match=r"level 'chosen': row 0, column 0 of J is nan"):
        stack.build(robot)
    bad.value = np.inf
    with pytest.raises(tpqp.ProblemError, match=r"level 'chosen': row 0, column 0 of J is inf"):
        stack.build(robot)
    bad.value = 1e307  # finite, but the stacked sum overflows: a false alarm, then accepted
    with np.errstate(over="ignore"):
        problem = stack.build(robot)
    assert problem.levels[1].J.shape == (2, robot.n) and (problem.levels[1].J == 1e307).all()


def test_compiled_row_check_agrees_with_the_numpy_one():
    """rows_valid against tpqp.level._values_ok, on valid rows and on every kind of bad value."""
    from tpqp.level import _values_ok
    from tpqp.tasks._kernels import rows_valid

    rng = np.random.default_rng(5)
    bad_values = {
        (0, None): [np.nan, np.inf, -np.inf],  # J
        (1, 0): [np.nan, np.inf, -np.inf],  # xdot
        (1, 1): [np.nan, -1e-300, 1.0 + 1e-15, np.inf],  # activation
        (1, 2): [np.nan, np.inf],  # lower (+inf, or above upper: below)
        (1, 3): [np.nan, -np.inf],  # upper
    }
    seen = {True: 0, False: 0}
    for k in range(600):
        M, n = int(rng.integers(0, 12)), int(rng.integers(1, 8))
        J = rng.normal(size=(M, n))
        xdot = rng.normal(size=M)
        lower = xdot - rng.uniform(0.0, 1.0, M) * (rng.uniform(size=M) < 0.5)
        upper = np.where(rng.uniform(size=M) < 0.3, np.inf, xdot + rng.uniform(0.0, 1.0, M))
        lower = np.where(rng.uniform(size=M) < 0.3, -np.inf, lower)
        V = np.array((xdot, rng.choice([0.0, 0.3, 1.0], M), lower, upper))
        if M and k % 2:
            (which, field), values = list(bad_values.items())[k % len(bad_values)]
            row = int(rng.integers(M))
            value = values[(k // 10) % len(values)]
            if which == 0:
                J[row, int(rng.integers(n))] = value
            else:
                V[field, row] = value
            if k % 5 == 0:  # lower above upper
                V[2, row], V[3, row] = 1.0, 0.5
        with np.errstate(invalid="ignore"):  # inf - inf: NaN, which both refuse
            expected = _values_ok(J, V)
        assert rows_valid(J, V) is expected
        seen[expected] += 1
    assert min(seen.values()) > 100


def test_stack_kernels_build_the_same_levels(robot):
    rng = np.random.default_rng(6)
    groups = [
        [tasks.JointLimitsTask()],
        [tasks.ManipulabilityTask(kernel="numpy")],
        [tasks.ToolPositionTask([1.0, 0.0, -20.0])],
        [tasks.MinimumVelocityTask()],
    ]
    compiled = tasks.PriorityStack(groups, robot=robot)
    reference = tasks.PriorityStack(groups, robot=robot, kernel="numpy")
    for _ in range(5):
        place(robot, q=rng.uniform(robot.joint_lower, robot.joint_upper))
        _assert_same_levels(compiled.build(robot).levels, reference.build(robot).levels)
    with pytest.raises(TaskError, match="kernel must be one of"):
        tasks.PriorityStack(groups, kernel="C")


@pytest.mark.parametrize("hard", ["True", 1, None, np.array([True])])
def test_priority_group_hard_must_be_a_bool(hard):
    with pytest.raises(TaskError, match="hard must be True or False"):
        tasks.PriorityGroup([tasks.MinimumVelocityTask()], hard=hard)
    assert tasks.PriorityGroup([tasks.MinimumVelocityTask()], hard=np.bool_(True)).hard is True


@pytest.mark.parametrize(
    "make",
    [
        lambda flag: tasks.ToolOrientationTask(np.eye(3), exact_jacobian=flag),
        lambda flag: tasks.VehicleOrientationTask(np.eye(3), exact_jacobian=flag),
        lambda flag: tasks.VehicleAlignmentTask([1.0, 0.0, 0.0], horizontal=flag),
    ],
)
def test_task_flags_must_be_bools(make):
    for bad in ("False", 0, None):
        with pytest.raises(TaskError, match="must be True or False"):
            make(bad)
    make(np.bool_(False))


# --- the robot protocol ------------------------------------------------------------------


def test_import_of_tasks_loads_no_pinocchio():
    import subprocess
    import sys

    code = "import sys, tpqp.tasks; print('pinocchio' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    # without Pinocchio, the first SO(3) use names the extra to install
    code = (
        "import sys; sys.modules['pinocchio'] = None\n"
        "from tpqp.tasks.geometry import so3\n"
        "try:\n    so3()\nexcept ImportError as e:\n    print(type(e).__name__, e)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.startswith("MissingDependency") and "'tpqp[robot]'" in out.stdout


class _PointRobot:
    """A robot of the Robot protocol without Pinocchio: one frame whose origin is q itself."""

    model = object()
    name = "point"
    n = n_arm = 3
    has_vehicle = False
    joint_names = ("x", "y", "z")
    joint_lower = np.full(3, -1.0)
    joint_upper = np.full(3, 1.0)
    tool_frame = "tool"

    def __init__(self, q):
        self._q = np.array(q, dtype=float)

    @property
    def q(self):
        return self._q.copy()

    @property
    def arm_columns(self):
        return slice(0, 3)

    def frame_id(self, frame):
        if frame not in ("tool", 0):
            raise ModelError(f"no frame {frame!r}")
        return 0

    def frame_pose(self, frame):
        return np.eye(3), self._q

    def frame_jacobian(self, frame):
        return np.vstack((np.eye(3), np.zeros((3, 3))))


def test_tasks_read_any_object_of_the_robot_protocol():
    robot = _PointRobot([0.2, -0.4, 0.9])
    goal = np.array([0.5, 0.5, 0.5])
    stack = tasks.PriorityStack(
        [[tasks.JointLimitsTask(band=0.2)], [tasks.ToolPositionTask(goal, gain=2.0)]],
        robot=robot,
    )
    levels = stack.build(robot).levels
    # joint limits: z = 0.9 is inside the band of the upper limit 1.0: (1 + cos(pi/2)) / 2
    assert levels[0].activation[2] == pytest.approx(0.5)
    assert np.array_equal(levels[0].activation[:2], [0.0, 0.0])
    assert np.array_equal(levels[1].J, np.eye(3))  # d(tool origin)/dq of this robot
    assert np.allclose(levels[1].xdot, 2.0 * (goal - robot.q))


# --- the build's layout fast path -------------------------------------------------------


def _full_build(stack, robot, t):
    """The build through the full path: the layout forgotten first."""
    stack._layout = None
    return stack.build(robot, t)


def _assert_same_levels(levels, reference):
    assert len(levels) == len(reference)
    for level, ref in zip(levels, reference, strict=True):
        for field in ("J", "xdot", "activation", "lower", "upper"):
            np.testing.assert_array_equal(getattr(level, field), getattr(ref, field))
            assert not getattr(level, field).flags.writeable
        assert (level.hard, level.name, level.m, level.n) == (ref.hard, ref.name, ref.m, ref.n)


def _constructor_levels(problem, stack):
    """Each group's level through the Level constructor, from the rows of the build."""
    return [
        tpqp.Level(
            np.concatenate([r.J for r in rows]),
            np.concatenate([r.xdot for r in rows]),
            np.concatenate([r.activation for r in rows]),
            np.concatenate([r.lower for r in rows]),
            np.concatenate([r.upper for r in rows]),
            group.hard,
            group.name,
        )
        for rows, group in zip(problem.rows, stack.groups, strict=True)
    ]


@pytest.mark.parametrize("name", scenario_names())
def test_fast_build_gives_the_full_build_over_a_run(name, monkeypatch):
    """Bit for bit, at every step of a closed loop whose actions switch back and forth.

    The fast path (the layout of the previous build) must be the one taken
    once the layout is known, and give the levels of the full path and of
    the Level constructor, while tasks ramp in and out (transition
    activations strictly between 0 and 1, and exactly 0).
    """
    try:
        scenario = make_scenario(name, 0)
    except ScenarioNotFound as error:  # a robot that is not installed
        pytest.skip(str(error))
    robot, stack = scenario.robot, scenario.stack
    full_builds = []
    full = stack._levels
    monkeypatch.setattr(stack, "_levels", lambda *a: full_builds.append(1) or full(*a))
    solver = tpqp.Solver("icat", on_failure="return")
    actions = list(stack.actions.actions) if stack.actions is not None else []
    ramps = 0
    t = 0.0
    for k in range(80):
        if actions and k % 20 == 10:
            stack.actions.switch(actions[(k // 20 + 1) % len(actions)], t)
        built = len(full_builds)
        problem = stack.build(robot, t)
        assert len(full_builds) == built + (k == 0)  # the full path at the first build only
        reference = _full_build(stack, robot, t)
        _assert_same_levels(problem.levels, reference.levels)
        _assert_same_levels(problem.levels, _constructor_levels(problem, stack))
        if stack.actions is not None and stack.actions.in_transition(t):
            ramps += 1
        robot.integrate_inplace(solver.solve(problem.levels).ydot, scenario.dt)
        t += scenario.dt
    assert not actions or ramps > 0


class _RowsOnDemand(tasks.VelocityTask):
    """``m`` rows ``J = value``: a task whose row count changes when ``m`` does."""

    default_category = Category.OPTIONAL
    m = 2
    value = 1.0

    def _velocity_jacobian(self, robot):
        return np.full((self.m, robot.n), self.value)

    def _objective(self, x):
        zeros = np.zeros(self.m)
        return zeros, np.ones(self.m), zeros, zeros


def test_a_structure_change_takes_the_full_path(robot, monkeypatch):
    place(robot)
    changing = _RowsOnDemand(name="changing")
    group = tasks.PriorityGroup([tasks.JointLimitsTask(), changing], name="first")
    stack = tasks.PriorityStack([group, [tasks.MinimumVelocityTask()]], robot=robot)
    full_builds = []
    full = stack._levels
    monkeypatch.setattr(stack, "_levels", lambda *a: full_builds.append(1) or full(*a))

    def build(expect_full):
        built = len(full_builds)
        problem = stack.build(robot)
        assert len(full_builds) == built + expect_full
        _assert_same_levels(problem.levels, _constructor_levels(problem, stack))
        return problem

    build(True)  # the first build
    build(False)
    changing.m = 3  # a task's row count
    assert build(True).levels[0].m == robot.n_arm + 3
    build(False)
    group.hard = True  # a hard flag
    assert build(True).levels[0].hard is True
    build(False)
    group.name = "renamed"  # a name
    assert build(True).levels[0].name == "renamed"
    stack.groups.append(tasks.PriorityGroup([tasks.ArmFixedTask()]))  # a group
    assert len(build(True).levels) == 3
    build(False)
    other = robot.copy()  # a robot of the same model: the same layout
    other.set_configuration(robot.configuration)
    stack.build(other)
    assert len(full_builds) == 5


class _MisalignedRows(tasks.VelocityTask):
    """Two rows whose xdot has one entry too many and activation one too few."""

    default_category = Category.OPTIONAL

    def _velocity_jacobian(self, robot):
        return np.ones((2, robot.n))

    def _objective(self, x):
        return np.zeros(3), np.ones(1), np.zeros(2), np.zeros(2)


def test_rows_of_inconsistent_lengths_are_refused_on_both_paths(robot):
    """Their total is right (8 = 4 x 2): stacked blindly, the rows would shift."""
    place(robot)
    bad = _MisalignedRows(name="misaligned")
    good = _RowsOnDemand(name="good")
    stack = tasks.PriorityStack(
        [tasks.PriorityGroup([good], name="ok"), tasks.PriorityGroup([bad], name="bad")],
        robot=robot,
    )
    with pytest.raises(tpqp.ProblemError, match=r"level 'bad': xdot must have shape \(2,\)"):
        stack.build(robot)  # the full path (first build)
    stack.groups[1] = tasks.PriorityGroup([_RowsOnDemand(name="fine")], name="bad")
    stack.build(robot)  # a layout recorded
    stack.groups[1] = tasks.PriorityGroup([bad], name="bad")
    with pytest.raises(tpqp.ProblemError, match=r"level 'bad': xdot must have shape \(2,\)"):
        stack.build(robot)


@pytest.mark.parametrize("rows", range(1, 9))
def test_inequality_rows_in_floats_match_the_vector_rows(rows):
    """Python-float rows (up to 8 rows) against numpy's, over every threshold mode."""
    rng = np.random.default_rng(rows)
    for trial in range(60):
        mode = trial % 4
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
        max_rate = None if rows == 1 or trial % 3 else float(rng.uniform(0.05, 0.5))
        task = tasks.InequalityTask.__new__(_Threshold)
        _Threshold.__init__(task, minimum=minimum, maximum=maximum, band=band, max_rate=max_rate)
        task._check_rows(rows)
        x = rng.uniform(-2.5, 3.5, rows)
        scalar = task._objective(x)
        vector = task._vector_rows(x)
        for got, expected in zip(scalar, vector, strict=True):
            assert got.shape == (rows,)
            np.testing.assert_array_equal(np.isinf(got), np.isinf(expected))
            finite = np.isfinite(expected)
            np.testing.assert_allclose(got[finite], expected[finite], rtol=0.0, atol=4e-16)


class _Threshold(tasks.InequalityTask):
    default_category = Category.SAFETY

    def _evaluate(self, robot):
        raise AssertionError("not evaluated")
