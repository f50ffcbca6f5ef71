"""Every task's Jacobian against central finite differences of its value.

The configuration is perturbed on its manifold, in the ``ydot`` coordinates:
column ``i`` of ``J`` is compared with
``(x(integrate(c, h e_i)) - x(integrate(c, -h e_i))) / (2 h)``, where
``integrate`` is ``pin.integrate`` applied to the Pinocchio velocity built
here from ``ydot = [qdot; v_b; w_b]`` (vehicle twist in the vehicle frame).
Twenty seeded random configurations per task, vehicle pose included, on
both shipped arm variants.
"""

from __future__ import annotations

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from tpqp import tasks  # noqa: E402
from tpqp.robots import FixedBaseArm, load_uvms  # noqa: E402

N_CONFIGURATIONS = 20
STEP = 1e-6
#: infinity-norm tolerance on J - J_fd (values are O(1..30) m or rad; the
#: central difference error is ~STEP^2 |x'''| + 1e-16 |x| / STEP ~ 1e-9)
TOLERANCE = 1e-6
VARIANTS = ["uvms7", "uvms4"]


@pytest.fixture(scope="module", params=VARIANTS)
def robot(request):
    return load_uvms(request.param)


def random_configuration(robot, rng):
    """A random state: vehicle anywhere in a 10 m box, any yaw and roll, pitch within
    +-1.2 rad (yaw stays defined); joints uniform within their limits."""
    eta = np.concatenate(
        (
            rng.uniform([-5, -5, -30], [5, 5, -10]),
            [rng.uniform(-np.pi, np.pi), rng.uniform(-1.2, 1.2), rng.uniform(-np.pi, np.pi)],
        )
    )
    q = rng.uniform(robot.joint_lower, robot.joint_upper)
    return eta, q


def pinocchio_velocity(robot, ydot):
    """ydot = [qdot; v_b; w_b] -> Pinocchio v = [v_b; w_b; qdot] (written out here)."""
    if not robot.has_vehicle:
        return ydot
    l = robot.n_arm  # noqa: E741
    return np.concatenate((ydot[l:], ydot[:l]))


def finite_difference(robot, evaluate, step=STEP):
    """Central difference of evaluate(robot) along each ydot direction."""
    c0 = robot.configuration
    columns = []
    for i in range(robot.n):
        e = np.zeros(robot.n)
        e[i] = step
        robot.set_configuration(pin.integrate(robot.model, c0, pinocchio_velocity(robot, e)))
        plus = np.array(evaluate(robot), dtype=float)
        robot.set_configuration(pin.integrate(robot.model, c0, pinocchio_velocity(robot, -e)))
        minus = np.array(evaluate(robot), dtype=float)
        columns.append((plus - minus) / (2 * step))
    robot.set_configuration(c0)
    return np.stack(columns, axis=-1)


def random_rotation(rng, max_angle=np.pi):
    axis = rng.standard_normal(3)
    axis /= np.linalg.norm(axis)
    return pin.exp3(axis * rng.uniform(0.0, max_angle))


# --- task factories: (robot, rng) -> task, with random goals and targets -------


def tool_position(robot, rng):
    return tasks.ToolPositionTask(robot.frame_pose("tool")[1] + rng.uniform(-1, 1, 3))


def tool_orientation(robot, rng):
    # goal within 2.5 rad of the tool: rho stays away from its discontinuity at pi
    R = robot.frame_pose("tool")[0]
    return tasks.ToolOrientationTask(random_rotation(rng, 2.5) @ R)


def vehicle_position(robot, rng):
    return tasks.VehiclePositionTask(rng.uniform(-10, 10, 3))


def vehicle_orientation(robot, rng):
    return tasks.VehicleOrientationTask(random_rotation(rng, 2.5) @ robot.vehicle_rotation)


def vehicle_orientation_rpy(robot, rng):
    return tasks.VehicleOrientationTask(robot.eta[3:] + rng.uniform(-1.0, 1.0, 3))


def vehicle_heading(robot, rng):
    return tasks.VehicleHeadingTask(rng.uniform(-np.pi, np.pi))


def horizontal_attitude(robot, rng):
    return tasks.HorizontalAttitudeTask(maximum=0.1, band=0.05)


def altitude(robot, rng):
    normal = np.array([0.0, 0.0, 1.0]) + rng.uniform(-0.3, 0.3, 3)
    return tasks.AltitudeTask(
        [0.0, 0.0, -40.0] + rng.uniform(-1, 1, 3), 2.0, 1.0, seafloor_normal=normal
    )


def tool_altitude(robot, rng):
    return tasks.AltitudeTask([0.0, 0.0, -40.0], 0.5, 0.5, frame="tool")


def joint_limits(robot, rng):
    return tasks.JointLimitsTask(band=0.2, margin=0.05)


def manipulability(robot, rng):
    return tasks.ManipulabilityTask(0.01, 0.01)


def manipulability_linear(robot, rng):
    return tasks.ManipulabilityTask(0.01, 0.01, rows="linear")


def manipulability_angular(robot, rng):
    return tasks.ManipulabilityTask(0.01, 0.01, rows="angular")


def manipulability_numpy(robot, rng):
    return tasks.ManipulabilityTask(0.01, 0.01, kernel="numpy")


def camera_centering(robot, rng):
    R, p = robot.frame_pose("camera")
    target = p + R @ np.array([0.0, 0.0, 3.0]) + rng.uniform(-1.5, 1.5, 3)
    return tasks.CameraCenteringTask(target, 0.1, 0.05)


def vehicle_alignment(robot, rng):
    return tasks.VehicleAlignmentTask(robot.vehicle_position + rng.uniform(-8, 8, 3))


def vehicle_alignment_3d(robot, rng):
    target = robot.vehicle_position + rng.uniform(-8, 8, 3)
    return tasks.VehicleAlignmentTask(target, horizontal=False)


def arm_shape(robot, rng):
    return tasks.ArmShapeTask(rng.uniform(robot.joint_lower, robot.joint_upper))


def obstacle_avoidance(robot, rng):
    obstacles = [(robot.frame_pose("tool")[1] + rng.uniform(-1, 1, 3), 0.2)]
    obstacles.append(tasks.Obstacle(tuple(robot.vehicle_position + rng.uniform(-4, 4, 3)), 1.0))
    last_link = f"arm_link_{robot.n_arm}"
    bodies = [
        ("tool", 0.05),
        tasks.BodySphere(last_link, 0.08, (0.02, -0.03, 0.05)),
        ("base_link", 0.9, (0.3, 0.1, -0.2)),
    ]
    return tasks.ObstacleAvoidanceTask(obstacles, bodies, minimum=0.2, band=0.3)


CONFIGURATION_TASKS = {
    "tool position": tool_position,
    "tool orientation": tool_orientation,
    "vehicle position": vehicle_position,
    "vehicle orientation": vehicle_orientation,
    "vehicle orientation (rpy goal)": vehicle_orientation_rpy,
    "vehicle heading": vehicle_heading,
    "horizontal attitude": horizontal_attitude,
    "altitude": altitude,
    "altitude (tool frame)": tool_altitude,
    "joint limits": joint_limits,
    "manipulability": manipulability,
    "manipulability (linear rows)": manipulability_linear,
    "manipulability (angular rows)": manipulability_angular,
    "manipulability (numpy kernel)": manipulability_numpy,
    "camera centering": camera_centering,
    "vehicle alignment": vehicle_alignment,
    "vehicle alignment (3-D)": vehicle_alignment_3d,
    "arm shape": arm_shape,
    "obstacle avoidance": obstacle_avoidance,
}


def worst_error(robot, factory, seed):
    """Worst |J - J_fd| over N_CONFIGURATIONS random states (also used for reports)."""
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(N_CONFIGURATIONS):
        robot.set_state(*random_configuration(robot, rng))
        task = factory(robot, rng)
        J = task.jacobian(robot)
        J_fd = finite_difference(robot, task.value)
        assert J.shape == J_fd.shape == (task.value(robot).shape[0], robot.n)
        worst = max(worst, float(np.abs(J - J_fd).max()))
    return worst


@pytest.mark.parametrize("name", list(CONFIGURATION_TASKS))
def test_task_jacobian_matches_finite_differences(robot, name):
    seed = 1000 + list(CONFIGURATION_TASKS).index(name)
    assert worst_error(robot, CONFIGURATION_TASKS[name], seed) < TOLERANCE


# --- velocity tasks: J ydot against velocities measured independently -----------


def arm_displacement(robot):
    return robot.q


def test_arm_fixed_selects_joint_rates(robot):
    rng = np.random.default_rng(7)
    task = tasks.ArmFixedTask()
    for _ in range(N_CONFIGURATIONS):
        robot.set_state(*random_configuration(robot, rng))
        J_fd = finite_difference(robot, arm_displacement)
        assert np.abs(task.jacobian(robot) - J_fd).max() < TOLERANCE
        assert np.all(task.value(robot) == 0.0)


def test_vehicle_motion_selects_body_twist(robot):
    rng = np.random.default_rng(8)
    task = tasks.VehicleMotionTask()
    vehicle = robot.frame_id("base_link")
    for _ in range(N_CONFIGURATIONS):
        robot.set_state(*random_configuration(robot, rng))
        T0 = robot.frame_placement(vehicle)

        def body_displacement(r, T0=T0):
            return pin.log6(T0.inverse() * r.frame_placement(vehicle)).vector

        J_fd = finite_difference(robot, body_displacement)
        assert np.abs(task.jacobian(robot) - J_fd).max() < TOLERANCE


def test_minimum_velocity_is_identity_in_ydot(robot):
    rng = np.random.default_rng(9)
    task = tasks.MinimumVelocityTask()
    for _ in range(5):
        robot.set_state(*random_configuration(robot, rng))
        c0 = robot.configuration
        l = robot.n_arm  # noqa: E741

        def displacement(r, c0=c0):
            v = pin.difference(r.model, c0, r.configuration)
            return np.concatenate((v[6:], v[:6]))

        J_fd = finite_difference(robot, displacement)
        assert np.abs(task.jacobian(robot) - J_fd).max() < TOLERANCE
        assert task.jacobian(robot).shape == (l + 6, l + 6)


# --- orientation: exact versus angular-velocity Jacobian ---------------------------


def test_orientation_angular_jacobian_is_the_derivative_at_the_goal(robot):
    rng = np.random.default_rng(10)
    robot.set_state(*random_configuration(robot, rng))
    R = robot.frame_pose("tool")[0]
    task = tasks.ToolOrientationTask(R, exact_jacobian=False)
    J_fd = finite_difference(robot, task.value)
    assert np.abs(task.jacobian(robot) - J_fd).max() < TOLERANCE
    # away from the goal the two differ, and only the exact one is the derivative
    far = tasks.ToolOrientationTask(pin.exp3(np.array([0.0, 0.0, 1.5])) @ R)
    far_angular = tasks.ToolOrientationTask(far.goal, exact_jacobian=False)
    J_fd = finite_difference(robot, far.value)
    assert np.abs(far.jacobian(robot) - J_fd).max() < TOLERANCE
    assert np.abs(far_angular.jacobian(robot) - J_fd).max() > 0.1


# --- fixed-base arm: the same tasks with ydot = qdot -------------------------------


@pytest.mark.parametrize("variant", VARIANTS)
def test_fixed_base_arm_jacobians(variant):
    from importlib import resources

    with resources.as_file(resources.files("tpqp") / "data" / f"{variant}.urdf") as path:
        arm = FixedBaseArm.from_urdf(path)
    rng = np.random.default_rng(11)
    for _ in range(N_CONFIGURATIONS):
        arm.set_state(rng.uniform(arm.joint_lower, arm.joint_upper))
        for factory in (
            tool_position,
            tool_orientation,
            manipulability,
            manipulability_numpy,
            joint_limits,
        ):
            task = factory(arm, rng)
            J_fd = finite_difference(arm, task.value)
            assert np.abs(task.jacobian(arm) - J_fd).max() < TOLERANCE


def test_example_robot_jacobians():
    pytest.importorskip("example_robot_data")
    from tpqp.robots import load_example_robot

    arm = load_example_robot("panda")
    rng = np.random.default_rng(12)
    for _ in range(5):
        arm.set_state(rng.uniform(arm.joint_lower, arm.joint_upper))
        for factory in (tool_position, tool_orientation, manipulability):
            task = factory(arm, rng)
            assert np.abs(task.jacobian(arm) - finite_difference(arm, task.value)).max() < 1e-6
