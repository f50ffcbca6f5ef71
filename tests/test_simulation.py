"""Scenarios, closed-loop simulation and run metrics, against independent computations."""

from __future__ import annotations

import math

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

import tpqp  # noqa: E402
from tpqp import sim  # noqa: E402
from tpqp.exceptions import TpqpError  # noqa: E402
from tpqp.sim.scenarios import SAFETY_TOL, TOOL_POSITION_TOL  # noqa: E402
from tpqp.solution import Solution, Status  # noqa: E402

#: the ideal-plant UVMS scenarios (the *-current ones, on a lagging vehicle in a
#: current, converge only with coordination: tests/test_coordination.py)
UVMS_SCENARIOS = [
    name
    for name in sim.scenario_names()
    if name.startswith("uvms") and not name.endswith("-current")
]
#: the fastest QP cascade in the demo and benchmark timings
FASTEST_HQP = "hqp-daqp"


@pytest.fixture(scope="module")
def runs():
    """icat and hqp-daqp runs of every UVMS scenario, seed 0 (simulated once)."""
    return {
        (name, backend): sim.simulate(name, backend, seed=0, on_failure="continue")
        for name in UVMS_SCENARIOS
        for backend in ("icat", FASTEST_HQP)
    }


@pytest.mark.parametrize("name", UVMS_SCENARIOS)
@pytest.mark.parametrize("backend", ["icat", FASTEST_HQP])
def test_scenario_converges_safely(runs, name, backend):
    result = runs[(name, backend)]
    metrics = result.metrics()
    assert result.failures == 0
    assert metrics.converged, metrics.summary()
    assert metrics.time_to_converge < sim.make_scenario(name).horizon
    assert metrics.safety_violation == 0.0, metrics.summary()
    for task in result.scenario_info["safety"]:
        assert metrics.margins[task] >= -SAFETY_TOL[task], (task, metrics.margins[task])
    assert np.isfinite(result.configuration).all()


def test_navigate_recovers_the_attitude_it_starts_without(runs):
    # the start is tilted 0.144 rad beyond the 0.1 threshold: the prerequisite acts
    icat = runs[("uvms-navigate", "icat")]
    assert icat.values["horizontal attitude"][0, 0] > 0.14
    assert 0.0 < icat.metrics().time_violated["horizontal attitude"] < 1.0
    assert icat.values["horizontal attitude"][-1, 0] <= 0.1
    # the QP's velocity damper J ydot <= gain (x_max - x) closes the gap
    # geometrically, (1 - gain dt)^k per step, while it is violated
    hqp = runs[("uvms-navigate", FASTEST_HQP)]
    gap = hqp.values["horizontal attitude"][:41, 0] - 0.1
    closed_form = gap[0] * (1.0 - 1.0 * hqp.dt) ** np.arange(41)
    assert np.allclose(gap, closed_form, rtol=0.05, atol=2e-4)
    assert hqp.values["horizontal attitude"][-1, 0] <= 0.1


def test_icat_and_hqp_reach_end_at_the_same_tool_pose(runs):
    a, b = runs[("uvms-reach", "icat")], runs[("uvms-reach", FASTEST_HQP)]
    distance = sim.trajectory_distance(a, b)
    assert distance["final_tool"] < 2 * TOOL_POSITION_TOL
    assert distance["final_tool_orientation"] < 0.02
    # and they took different paths: activations against velocity dampers
    assert distance["joint"] > 1e-3


def test_runs_are_deterministic_for_a_seed():
    a = sim.simulate("uvms-random", "icat", seed=3, steps=40)
    b = sim.simulate("uvms-random", "icat", seed=3, steps=40)
    assert np.array_equal(a.configuration, b.configuration)
    assert np.array_equal(a.ydot, b.ydot)
    c = sim.simulate("uvms-random", "icat", seed=4, steps=40)
    assert not np.allclose(a.configuration[0], c.configuration[0])
    assert not np.allclose(
        sim.make_scenario("uvms-random", 3).goals["tool position"],
        sim.make_scenario("uvms-random", 4).goals["tool position"],
    )


def test_random_goals_are_reachable_inside_the_safety_objectives():
    for seed in range(5):
        scenario = sim.make_scenario("uvms-random", seed)
        robot = scenario.robot
        robot.set_configuration(scenario.reference)
        q = robot.q
        assert (q > robot.joint_lower + 0.1).all() and (q < robot.joint_upper - 0.1).all()
        assert robot.vehicle_position[2] - sim.scenarios.SEAFLOOR_Z > sim.scenarios.MIN_ALTITUDE
        # the goal is the tool position of the reference configuration
        assert np.allclose(robot.frame_pose("tool")[1], scenario.goals["tool position"])


def test_record_is_consistent_with_independent_quantities(runs):
    result = runs[("uvms-reach", "icat")]
    scenario = sim.make_scenario("uvms-reach")
    goal = scenario.goals["tool position"]
    # the recorded tool error is the distance of the recorded tool position to the goal
    assert np.allclose(
        result.errors["tool position"], np.linalg.norm(result.tool_position - goal, axis=1)
    )
    # forward kinematics of the recorded configurations give the recorded tool positions
    robot = scenario.robot
    for k in (0, 57, result.steps):
        robot.set_configuration(result.configuration[k])
        assert np.allclose(robot.frame_pose("tool")[1], result.tool_position[k], atol=1e-12)
    # first order: the tool moves by J ydot dt over a step (error O(dt^2))
    worst = 0.0
    for k in range(0, result.steps, 25):
        robot.set_configuration(result.configuration[k])
        J = robot.frame_jacobian("tool")[:3]
        step = result.tool_position[k + 1] - result.tool_position[k]
        worst = max(worst, float(np.linalg.norm(step - J @ result.applied[k] * result.dt)))
    assert worst < 5 * result.dt**2
    # the quaternion of the vehicle stays unit-norm on the manifold
    assert np.allclose(np.linalg.norm(result.configuration[:, 3:7], axis=1), 1.0, atol=1e-12)


def test_orientation_errors_are_the_rotation_angle_of_an_independent_axis_angle(runs):
    from scipy.spatial.transform import Rotation

    result = runs[("uvms-reach", "icat")]
    goal = sim.make_scenario("uvms-reach").goals["tool rotation"]
    # the recorded tool orientation error is the angle of goal^T R (scipy's axis-angle)
    angles = Rotation.from_matrix(np.einsum("ji,kjl->kil", goal, result.tool_rotation))
    assert np.allclose(result.errors["tool orientation"], angles.magnitude(), atol=1e-9)
    assert result.errors["tool orientation"][0] > 0.1  # a start away from the goal
    # trajectory_distance: the angle between the two final tool orientations
    other = runs[("uvms-reach", FASTEST_HQP)]
    Ra, Rb = result.tool_rotation[-1], other.tool_rotation[-1]
    expected = Rotation.from_matrix(Ra.T @ Rb).magnitude()
    got = sim.trajectory_distance(result, other)["final_tool_orientation"]
    assert got == pytest.approx(expected, abs=1e-9)


def test_metrics_match_a_hand_computation(runs):
    result = runs[("uvms-navigate-grasp", "icat")]
    metrics = result.metrics()
    jumps = np.linalg.norm(result.ydot[1:] - result.ydot[:-1], axis=1)
    assert metrics.max_jump == pytest.approx(jumps.max())
    assert metrics.max_speed == pytest.approx(np.linalg.norm(result.ydot, axis=1).max())
    # the switch window: from 0.5 s before the switch to 0.5 s after the 2 s ramp
    ((_, t_switch, action),) = result.switches
    assert action == "grasp"
    in_window = (result.t[1:-1] >= t_switch - 0.5) & (result.t[1:-1] <= t_switch + 2.5)
    assert metrics.max_jump_action == pytest.approx(jumps[in_window].max())
    # convergence: from the last sample at or above a threshold, after the switch
    after = result.t >= t_switch
    last_bad = 0
    for name, series in result.errors.items():
        threshold = result.scenario_info["errors"][name].threshold
        bad = np.flatnonzero(~((series < threshold) & after))
        last_bad = max(last_bad, int(bad[-1]) + 1)
    assert metrics.time_to_converge == pytest.approx(result.t[last_bad])
    # margins of the altitude objective: x - x_min
    altitude = result.values["altitude"][:, 0]
    assert metrics.margins["altitude"] == pytest.approx(
        altitude.min() - sim.scenarios.MIN_ALTITUDE
    )
    assert metrics.solve_median == pytest.approx(np.median(result.solve_time))


def test_navigate_grasp_switch_and_continuity():
    comparison = sim.compare("uvms-navigate-grasp", ["tp", "icat", FASTEST_HQP])
    switch_times = {b: r.switches[0][1] for b, r in comparison.results.items()}
    for backend, t_switch in switch_times.items():
        # near the stand-off point (0.3 m) before the 12 s deadline
        assert 2.0 < t_switch < 12.0
        result = comparison.results[backend]
        k = result.switches[0][0]
        assert result.errors["tool position"][k] > 0.05  # the grasp had not begun
    m = comparison.metrics
    # iCAT's claim, measured: its velocity is continuous across the action change;
    # tp and the QP cascade switch rows fully on at the first nonzero activation
    assert m["icat"].max_jump_action < 0.1 * m["tp"].max_jump_action
    assert m["icat"].max_jump_action < 0.1 * m[FASTEST_HQP].max_jump_action
    assert all(metrics.converged for metrics in m.values())
    table = comparison.format()
    assert table.count("\n") == 2 + 2  # header, rule, 3 backends
    assert {row["backend"] for row in comparison.table()} == {"tp", "icat", FASTEST_HQP}


def test_singular_start_measures_what_exact_inverses_do(runs):
    # the stretched arm: the exact cascade commands larger velocities than iCAT's
    # regularized one, and the plant saturates them
    icat = runs[("uvms-singular", "icat")].metrics()
    hqp = runs[("uvms-singular", FASTEST_HQP)].metrics()
    assert hqp.max_speed > icat.max_speed
    assert hqp.saturated_steps > icat.saturated_steps
    result = runs[("uvms-singular", FASTEST_HQP)]
    # those large commands are the exact answer, not an excursion of the cascade:
    # DAQP's one-shot hierarchy, a different algorithm (the cascade takes closed-form
    # steps here), commands the same velocities over the first steps, where the
    # speeds are largest (to DAQP's ~1e-6 accuracy)
    steps = 20
    other = sim.simulate("uvms-singular", "daqp-hier", seed=0, steps=steps)
    np.testing.assert_allclose(result.ydot[:steps], other.ydot, rtol=0, atol=1e-5)
    limits = sim.velocity_limits(sim.make_scenario("uvms-singular").robot)
    assert (np.abs(result.applied) <= limits * (1 + 1e-12)).all()
    # saturation keeps the direction
    k = int(np.argmax(np.linalg.norm(result.ydot, axis=1)))
    cos = result.applied[k] @ result.ydot[k]
    assert cos == pytest.approx(np.linalg.norm(result.applied[k]) * np.linalg.norm(result.ydot[k]))
    # the vehicle is held: its velocity is zero at every step
    assert np.abs(result.ydot[:, 7:]).max() < 1e-9


class FailingAfter:
    """A Solver whose solve fails from the ``k``-th call on (raises, or returns a failure)."""

    def __init__(self, k: int, raises: bool):
        self.inner = tpqp.Solver("icat")
        self.name = "icat-failing"
        self.k, self.raises, self.calls = k, raises, 0

    def solve(self, levels):
        self.calls += 1
        solution = self.inner.solve(levels)
        if self.calls <= self.k:
            return solution
        failed = Solution(
            ydot=np.full(solution.ydot.shape, np.nan), backend=self.name, status=Status.FAILED
        )
        if self.raises:
            raise tpqp.SolverFailed("injected failure", level=2, solution=failed)
        return failed


@pytest.fixture
def failing(monkeypatch):
    monkeypatch.setattr(sim.simulation, "Solver", FailingAfter)
    return FailingAfter


@pytest.mark.parametrize("raises", [False, True])
def test_failure_mid_run_stop(failing, raises):
    result = sim.simulate("uvms-reach", failing(5, raises), steps=30, on_failure="stop")
    assert result.stopped and result.steps == 6 and result.failures == 1
    assert result.status[5] is Status.FAILED
    assert result.messages[0][0] == 5
    assert np.isfinite(result.configuration).all() and np.isfinite(result.ydot).all()
    assert result.configuration.shape[0] == 6  # states 0..5: the failed step made none
    assert not result.metrics().converged


def test_failure_mid_run_continue(failing):
    result = sim.simulate("uvms-reach", failing(5, False), steps=12, on_failure="continue")
    assert not result.stopped and result.steps == 12 and result.failures == 7
    assert np.isfinite(result.configuration).all()
    # a failed step holds the robot still
    assert np.array_equal(result.ydot[5:], np.zeros_like(result.ydot[5:]))
    assert np.array_equal(result.configuration[6], result.configuration[12])
    assert result.metrics().failures == 7


def test_bad_arguments():
    with pytest.raises(sim.ScenarioNotFound, match="uvms-reach"):
        sim.make_scenario("uvms-reech")
    with pytest.raises(TpqpError, match="steps"):
        sim.simulate("uvms-reach", "icat", steps=0)
    with pytest.raises(TpqpError, match="on_failure"):
        sim.simulate("uvms-reach", "icat", on_failure="ignore")
    with pytest.raises(tpqp.BackendNotFound):
        sim.simulate("uvms-reach", "no-such-backend")
    with pytest.raises(TpqpError, match="Solver"):
        sim.simulate("uvms-reach", tpqp.Solver("icat"), reg_max=0.0)
    with pytest.raises(TpqpError, match="twice"):
        sim.compare("uvms-reach", ["icat", "icat"], steps=2)
    a = sim.simulate("uvms-reach", "icat", steps=2)
    b = sim.simulate("uvms-navigate", "icat", steps=2)
    with pytest.raises(TpqpError, match="one scenario"):
        sim.trajectory_distance(a, b)
    scenario = sim.make_scenario("uvms-navigate-grasp")
    scenario.stack.actions.switch("grasp", 1.0)
    with pytest.raises(TpqpError, match="fresh"):
        sim.simulate(scenario, "icat", steps=2)


def test_tidy_table_round_trip(tmp_path):
    result = sim.simulate("uvms-navigate", "icat", steps=5)
    records = result.to_records()
    n, nq, N = result.ydot.shape[1], result.configuration.shape[1], result.steps
    rows_per_state = sum(v.shape[1] for v in result.values.values()) * 2 + len(result.errors)
    L = len(result.level_names)
    expected = 2 * N * n + (N + 1) * (nq + rows_per_state) + 2 * N * L + 4 * N
    assert len(records) == expected
    picked = [r["value"] for r in records if r["series"] == "ydot" and r["index"] == 2]
    assert np.array_equal(picked, result.ydot[:, 2])
    path = result.write_csv(tmp_path / "run.csv")
    lines = path.read_text().splitlines()
    assert lines[0] == "step,t,series,index,value" and len(lines) == expected + 1


def test_catalogue():
    names = sim.scenario_names()
    for kind in ("reach", "navigate", "navigate-grasp", "singular", "joint-limits", "random"):
        assert f"uvms-{kind}" in names and f"uvms4-{kind}" in names
    assert "arm-reach" in names
    for kind in ("reach-current", "navigate-grasp-current"):
        scenario = sim.make_scenario(f"uvms-{kind}")
        assert scenario.plant == "vehicle-lag"
        assert scenario.plant_parameters["current"] == (0.05, -0.03, 0.0)
        assert sim.make_scenario(f"uvms-{kind.removesuffix('-current')}").plant == "ideal"
    installed = sim.available_scenarios()
    assert set(UVMS_SCENARIOS) <= set(installed)
    described = {name: ok for name, _, ok in sim.describe_scenarios()}
    assert set(described) == set(names)
    scenario = sim.make_scenario("uvms4-reach")
    assert scenario.robot.n_arm == 4 and scenario.steps == 400  # 20 s at 20 Hz
    assert math.isclose(scenario.dt, 0.05)


def test_fixed_base_scenario_when_installed():
    pytest.importorskip("example_robot_data")
    result = sim.simulate("arm-reach", "icat", on_failure="continue")
    assert result.metrics().converged


def test_ideal_plant_object_gives_the_default_run():
    default = sim.simulate("uvms-reach", "icat", steps=40)
    explicit = sim.simulate("uvms-reach", "icat", steps=40, plant=sim.IdealPlant())
    assert np.array_equal(default.configuration, explicit.configuration)
    assert default.plant == {"plant": "ideal"} and not default.coordination
    assert default.full_ydot is None and not default.saturated.any()


def test_scenario_plant_is_used_unless_told_otherwise():
    lagging = sim.simulate("uvms-reach-current", "icat", steps=40)
    ideal = sim.simulate("uvms-reach-current", "icat", steps=40, plant="ideal")
    assert lagging.plant["plant"] == "vehicle-lag" and lagging.plant["current"] == [0.05, -0.03, 0]
    # the lagging vehicle starts at rest: the first applied vehicle velocity is
    # the first lag step of the command plus the current in vehicle axes
    vehicle = slice(7, 13)
    assert not np.allclose(lagging.applied[:, vehicle], lagging.ydot[:, vehicle], atol=1e-3)
    assert np.array_equal(ideal.applied, ideal.ydot)
    # same seed, same plant: the same run
    again = sim.simulate("uvms-reach-current", "icat", steps=40)
    assert np.array_equal(again.configuration, lagging.configuration)


def test_naming_the_scenarios_plant_keeps_its_parameters():
    named = sim.simulate("uvms-reach-current", "icat", steps=20, plant="vehicle-lag")
    own = sim.simulate("uvms-reach-current", "icat", steps=20)
    assert named.plant == own.plant and named.plant["current"] == [0.05, -0.03, 0.0]
    assert np.array_equal(named.configuration, own.configuration)
    # on an ideal-plant scenario the name gives the plant's defaults
    other = sim.simulate("uvms-reach", "icat", steps=20, plant="vehicle-lag")
    assert other.plant == sim.VehicleLagPlant().describe()
