"""The UVMS model: URDFs, state conventions, frame Jacobians, integration, errors."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
from importlib import resources

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

import tpqp  # noqa: E402
from tpqp.robots import (  # noqa: E402
    UVMS,
    FixedBaseArm,
    FrameNotFound,
    MissingDependency,
    ModelError,
    StateError,
    load_uvms,
    matrix_to_rpy,
    rpy_to_matrix,
)

VARIANTS = {"uvms7": 7, "uvms4": 4}


def urdf_path(variant):
    return resources.files("tpqp") / "data" / f"{variant}.urdf"


def Rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def Ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def random_eta(rng):
    return np.concatenate(
        (
            rng.uniform(-10, 10, 3),
            [rng.uniform(-np.pi, np.pi), rng.uniform(-1.4, 1.4), rng.uniform(-np.pi, np.pi)],
        )
    )


@pytest.fixture(scope="module", params=list(VARIANTS))
def robot(request):
    return load_uvms(request.param)


# --- the shipped models ---------------------------------------------------------------


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_urdf_is_plausible(variant):
    """Numbers read from the URDF text itself, not from the model under test."""
    root = ET.parse(urdf_path(variant)).getroot()
    revolute = [j for j in root.iter("joint") if j.get("type") == "revolute"]
    assert len(revolute) == VARIANTS[variant]
    assert not [j for j in root.iter("joint") if j.get("type") == "floating"]
    for joint in revolute:
        limit = joint.find("limit")
        lower, upper = float(limit.get("lower")), float(limit.get("upper"))
        velocity = float(limit.get("velocity"))
        assert -np.pi < lower < upper < np.pi
        assert 0.3 <= velocity <= 2.0  # rad/s: electric subsea arms
    links = {link.get("name") for link in root.iter("link")}
    assert {"base_link", "camera", "tool"} <= links
    box = next(root.iter("box")).get("size").split()
    assert 1.0 <= float(box[0]) <= 2.0  # vehicle length [m]


def test_models_build_with_a_free_flyer(robot):
    l = VARIANTS[robot.name]  # noqa: E741
    assert (robot.n_arm, robot.n, robot.model.nq) == (l, l + 6, l + 7)
    assert robot.joint_names == tuple(f"arm_joint_{i}" for i in range(1, l + 1))
    for name in ("base_link", "camera", "tool"):
        assert robot.has_frame(name)


def test_arm_is_under_the_bow_and_reach_is_plausible(robot):
    robot.set_state(np.zeros(6), np.clip(np.zeros(robot.n_arm), robot.joint_lower, None))
    shoulder = robot.frame_pose("arm_link_2")[1]
    assert shoulder[0] > 0.5 and shoulder[2] < -0.45  # forward half, below the hull
    reaches = []
    rng = np.random.default_rng(0)
    for _ in range(200):
        robot.set_state(np.zeros(6), rng.uniform(robot.joint_lower, robot.joint_upper))
        reaches.append(np.linalg.norm(robot.frame_pose("tool")[1] - shoulder))
    assert 0.6 < max(reaches) < 1.2  # [m]
    camera_axis = robot.frame_pose("camera")[0][:, 2]
    assert camera_axis[0] > 0.8 and camera_axis[2] < -0.3  # forward and down


# --- state conventions ------------------------------------------------------------------


def test_eta_convention_and_round_trip(robot):
    rng = np.random.default_rng(1)
    for _ in range(50):
        eta = random_eta(rng)
        q = rng.uniform(robot.joint_lower, robot.joint_upper)
        robot.set_state(eta, q)
        phi, theta, psi = eta[3:]
        R_expected = Rz(psi) @ Ry(theta) @ Rx(phi)
        assert np.allclose(robot.vehicle_rotation, R_expected, atol=1e-12)
        assert np.allclose(robot.vehicle_position, eta[:3], atol=1e-12)
        assert np.allclose(robot.eta, eta, atol=1e-9)
        assert np.allclose(robot.q, q)
        c = robot.configuration
        assert np.allclose(c[:3], eta[:3]) and np.isclose(np.linalg.norm(c[3:7]), 1.0)
        eta_back, q_back = robot.from_configuration(c)
        assert np.allclose(eta_back, eta, atol=1e-9) and np.allclose(q_back, q)
        assert np.allclose(rpy_to_matrix(*eta[3:]), R_expected)
        assert np.allclose(matrix_to_rpy(R_expected), eta[3:], atol=1e-9)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_pure_body_translation_moves_along_the_vehicle_axis(robot, axis):
    """Surge (axis 0), sway, heave: the vehicle moves along its own axis in the world."""
    rng = np.random.default_rng(2 + axis)
    for _ in range(20):
        eta = random_eta(rng)
        robot.set_state(eta, rng.uniform(robot.joint_lower, robot.joint_upper))
        ydot = np.zeros(robot.n)
        ydot[robot.n_arm + axis] = 0.7  # [m/s]
        eta_new, q_new = robot.from_configuration(robot.integrate(ydot, dt=2.0))
        R = Rz(eta[5]) @ Ry(eta[4]) @ Rx(eta[3])
        assert np.allclose(eta_new[:3] - eta[:3], 1.4 * R[:, axis], atol=1e-12)
        assert np.allclose(rpy_to_matrix(*eta_new[3:]), R, atol=1e-12)
        assert np.allclose(q_new, robot.q)
        # the frame Jacobian agrees: vehicle linear columns are wRb
        assert np.allclose(robot.frame_jacobian("base_link")[:3, robot.linear_columns], R)


def test_body_angular_velocity_rotates_in_the_vehicle_frame(robot):
    rng = np.random.default_rng(5)
    for _ in range(20):
        robot.set_state(random_eta(rng), rng.uniform(robot.joint_lower, robot.joint_upper))
        R0, p0 = robot.vehicle_rotation.copy(), robot.vehicle_position.copy()
        w_b = rng.uniform(-1, 1, 3)
        ydot = np.zeros(robot.n)
        ydot[robot.angular_columns] = w_b
        robot.integrate_inplace(ydot, dt=0.5)
        assert np.allclose(robot.vehicle_rotation, R0 @ pin.exp3(0.5 * w_b), atol=1e-12)
        assert np.allclose(robot.vehicle_position, p0, atol=1e-12)


def test_joint_rates_integrate_linearly(robot):
    rng = np.random.default_rng(6)
    robot.set_state(random_eta(rng), np.full(robot.n_arm, 0.5))
    eta0 = robot.eta
    qdot = rng.uniform(-0.2, 0.2, robot.n_arm)
    robot.integrate_inplace(np.concatenate((qdot, np.zeros(6))), dt=0.1)
    assert np.allclose(robot.q, 0.5 + 0.1 * qdot)
    assert np.allclose(robot.eta, eta0)


def test_velocity_conversion_swaps_blocks(robot):
    l = robot.n_arm  # noqa: E741
    ydot = np.arange(robot.n, dtype=float)
    v = robot.velocity_to_pinocchio(ydot)
    assert np.array_equal(v[:6], ydot[l:]) and np.array_equal(v[6:], ydot[:l])
    assert np.array_equal(robot.velocity_from_pinocchio(v), ydot)


def test_frame_jacobian_against_finite_differences(robot):
    """Frame velocities from FD of placements, independently of any task."""
    rng = np.random.default_rng(7)
    l = robot.n_arm  # noqa: E741
    h = 1e-6
    for _ in range(10):
        robot.set_state(random_eta(rng), rng.uniform(robot.joint_lower, robot.joint_upper))
        c0 = robot.configuration
        for frame in ("tool", "camera", "base_link", f"arm_link_{l - 1}"):
            R0, p0 = robot.frame_pose(frame)
            R0, p0 = R0.copy(), p0.copy()
            J = robot.frame_jacobian(frame)
            for i in range(robot.n):
                ydot = np.zeros(robot.n)
                ydot[i] = h
                v = np.concatenate((ydot[l:], ydot[:l]))
                robot.set_configuration(pin.integrate(robot.model, c0, v))
                Rp, pp = (a.copy() for a in robot.frame_pose(frame))
                robot.set_configuration(pin.integrate(robot.model, c0, -v))
                Rm, pm = (a.copy() for a in robot.frame_pose(frame))
                robot.set_configuration(c0)
                linear = (pp - pm) / (2 * h)
                angular = (pin.log3(Rp @ R0.T) - pin.log3(Rm @ R0.T)) / (2 * h)
                assert np.allclose(J[:3, i], linear, atol=1e-7)
                assert np.allclose(J[3:, i], angular, atol=1e-7)


def test_kinematics_are_cached_per_state(robot):
    robot.set_state(np.zeros(6), np.full(robot.n_arm, 0.3))
    J1 = robot.frame_jacobian("tool")
    assert robot.frame_jacobian("tool") is J1
    assert not J1.flags.writeable
    robot.set_state(np.zeros(6), np.full(robot.n_arm, 0.4))
    assert robot.frame_jacobian("tool") is not J1


def test_a_float_array_state_gives_the_kinematics_of_the_checked_path(robot):
    """A float64 array takes the copy-at-once path; a list the checked conversion."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        quaternion = rng.normal(size=4)
        quaternion *= (1.0 + rng.uniform(-5e-7, 5e-7)) / np.linalg.norm(quaternion)
        c = np.concatenate((rng.uniform(-3, 3, 3), quaternion, rng.uniform(-1, 1, robot.n_arm)))
        robot.set_configuration(c.tolist())
        expected = (robot.configuration, robot.frame_pose("tool"), robot.frame_jacobian("tool"))
        robot.set_configuration(c)
        assert np.array_equal(robot.configuration, expected[0])
        assert np.array_equal(robot.frame_pose("tool")[0], expected[1][0])
        assert np.array_equal(robot.frame_pose("tool")[1], expected[1][1])
        assert np.array_equal(robot.frame_jacobian("tool"), expected[2])
        # renormalized as np.linalg.norm says, the caller's array untouched
        assert np.linalg.norm(robot.configuration[3:7]) == pytest.approx(1.0, abs=1e-15)
        assert np.array_equal(c[3:7], quaternion)
    bad = c.copy()
    bad[7] = np.nan
    with pytest.raises(StateError, match=r"configuration\[7\] is nan"):
        robot.set_configuration(bad)
    huge = c.copy()
    huge[7:9] = 1e308  # finite, but their sum overflows: a false alarm, then accepted
    robot.set_configuration(huge)
    assert robot.q[0] == 1e308


def test_frame_poses_follow_the_state_by_name_and_index(robot):
    """Placements are resolved once per frame and read again at every state."""
    fid = robot.frame_id("tool")
    for value in (0.1, 0.2):
        robot.set_state(np.zeros(6), np.full(robot.n_arm, value))
        placement = robot.data.oMf[fid]
        for frame in ("tool", fid):
            R, p = robot.frame_pose(frame)
            assert np.array_equal(R, placement.rotation)
            assert np.array_equal(p, placement.translation)
            assert not R.flags.writeable and not p.flags.writeable
            J_pin = pin.getFrameJacobian(robot.model, robot.data, fid, pin.LOCAL_WORLD_ALIGNED)
            # ydot = [qdot; v_b; w_b], Pinocchio's v = [v_b; w_b; qdot]
            expected = np.hstack((J_pin[:, 6:], J_pin[:, :6]))
            assert np.array_equal(robot.frame_jacobian(frame), expected)


def test_copy_is_independent(robot):
    robot.set_state(np.zeros(6), np.full(robot.n_arm, 0.3))
    other = robot.copy()
    other.set_state(np.ones(6), np.full(robot.n_arm, 0.5))
    assert np.allclose(robot.q, 0.3) and np.allclose(other.q, 0.5)


def test_fixed_base_arm_from_urdf():
    with resources.as_file(urdf_path("uvms7")) as path:
        arm = FixedBaseArm.from_urdf(path)
    assert (arm.n_arm, arm.n, arm.has_vehicle) == (7, 7, False)
    arm.set_state(np.full(7, 0.4))
    qdot = np.linspace(-0.1, 0.1, 7)
    assert np.allclose(arm.integrate(qdot, 0.5), 0.4 + 0.5 * qdot)
    assert arm.frame_jacobian("tool").shape == (6, 7)


# --- bad input ----------------------------------------------------------------------------


def test_bad_state_raises(robot):
    l = robot.n_arm  # noqa: E741
    with pytest.raises(StateError, match=r"eta must have shape \(6,\)"):
        robot.set_state(np.zeros(5), np.zeros(l))
    with pytest.raises(StateError, match=rf"q must have shape \({l},\)"):
        robot.set_state(np.zeros(6), np.zeros(l + 1))
    with pytest.raises(StateError, match=r"eta\[4\] is nan"):
        robot.set_state([0, 0, 0, 0, np.nan, 0], np.zeros(l))
    with pytest.raises(StateError, match=r"q\[1\] is inf"):
        robot.set_state(np.zeros(6), [0.0, np.inf] + [0.0] * (l - 2))
    with pytest.raises(StateError, match="quaternion"):
        robot.set_configuration(np.concatenate(([0, 0, 0, 0, 0, 0, 2.0], np.zeros(l))))
    with pytest.raises(StateError, match="ydot must have shape"):
        robot.integrate(np.zeros(l), 0.1)
    with pytest.raises(StateError, match="dt must be finite"):
        robot.integrate(np.zeros(robot.n), np.nan)
    with pytest.raises(StateError, match=r"ydot\[0\] is nan"):
        robot.integrate(np.r_[np.nan, np.zeros(robot.n - 1)], 0.1)
    assert issubclass(StateError, tpqp.TpqpError)


def test_unknown_frame_names_the_frame(robot):
    with pytest.raises(FrameNotFound, match=r"no frame 'tol' \(did you mean 'tool'"):
        robot.frame_jacobian("tol")
    with pytest.raises(ModelError, match="out of range"):
        robot.frame_pose(10_000)


def test_bad_models_raise():
    with pytest.raises(ModelError, match="unknown UVMS variant 'uvms9'.*uvms7"):
        load_uvms("uvms9")
    with pytest.raises(ModelError, match="does not exist"):
        UVMS.from_urdf("/nonexistent/robot.urdf")
    with resources.as_file(urdf_path("uvms4")) as path:
        fixed = pin.buildModelFromUrdf(str(path))
        with pytest.raises(ModelError, match="free flyer"):
            UVMS(fixed)
        with pytest.raises(FrameNotFound, match="'gripper'"):
            UVMS.from_urdf(path, tool_frame="gripper")
        with pytest.raises(ModelError, match="vehicle frame 'camera'"):
            UVMS.from_urdf(path, vehicle_frame="camera")
    continuous = pin.Model()
    continuous.addJoint(0, pin.JointModelRUBZ(), pin.SE3.Identity(), "wheel")
    continuous.addFrame(pin.Frame("tool", 1, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    with pytest.raises(ModelError, match="'wheel'.*nq=2"):
        FixedBaseArm(continuous, tool_frame="tool")


def test_example_robot_loader_names_the_extra(monkeypatch):
    from tpqp.robots import load_example_robot

    monkeypatch.setitem(sys.modules, "example_robot_data", None)  # import fails
    with pytest.raises(MissingDependency, match=r"pip install 'tpqp\[example-robots\]'"):
        load_example_robot("panda")


def test_tpqp_imports_without_pinocchio():
    code = (
        "import sys; sys.modules['pinocchio'] = None\n"
        "import tpqp, tpqp.tasks\n"
        "try:\n"
        "    import tpqp.robots\n"
        "except tpqp.TpqpError as e:\n"
        '    assert isinstance(e, ImportError) and "tpqp[robot]" in str(e), e\n'
        "    print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
