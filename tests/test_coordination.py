"""The arm-vehicle coordination scheme: the level transformation, the ideal-plant
reduction to the single solve, and what it buys with a lagging vehicle."""

from __future__ import annotations

import numpy as np
import pytest

import tpqp
from tests.problems import equality_stack, lexicographic_least_squares
from tpqp.exceptions import TpqpError
from tpqp.sim.coordination import arm_levels

ARM, VEHICLE = slice(0, 7), slice(7, 13)
#: how close each backend answers an equality stack (daqp's hierarchical mode
#: is accurate to about 2e-7 on these stacks, its full solves included)
EXACT_TOL = {"tp": 1e-8, "hqp-daqp": 1e-8, "hqp-quadprog": 1e-8, "daqp-hier": 1e-6}


def test_arm_levels_move_the_vehicle_contribution_to_the_right_hand_side():
    rng = np.random.default_rng(0)
    J = rng.standard_normal((4, 13))
    J[2, ARM] = 0.0  # a vehicle-only row
    lower = np.array([-np.inf, 0.3, -0.2, 0.1])
    upper = np.array([0.5, np.inf, 0.4, 0.1])
    level = tpqp.Level(J, activation=[1.0, 0.5, 1.0, 0.7], lower=lower, upper=upper, name="L")
    v_m = rng.standard_normal(6)
    (arm,) = arm_levels([level], ARM, VEHICLE, v_m)
    assert arm.n == 7 and arm.name == "L"
    for _ in range(5):
        qdot = rng.standard_normal(7)
        full = J @ np.r_[qdot, v_m]
        # J_q qdot against the shifted bounds is J [qdot; v_m] against the given ones
        with np.errstate(invalid="ignore"):
            assert np.allclose((arm.J @ qdot - arm.lower)[[1, 3]], (full - lower)[[1, 3]])
            assert np.allclose((arm.upper - arm.J @ qdot)[[0, 3]], (upper - full)[[0, 3]])
    assert np.isinf(arm.lower[0]) and np.isinf(arm.upper[1])
    assert np.array_equal(arm.activation, [1.0, 0.5, 0.0, 0.7])  # the arm cannot move row 2


def test_arm_levels_reject_a_bad_measurement():
    level = tpqp.Level(np.ones((1, 13)), [0.0])
    with pytest.raises(TpqpError, match="6 finite numbers"):
        arm_levels([level], ARM, VEHICLE, np.zeros(5))
    with pytest.raises(TpqpError, match="6 finite numbers"):
        arm_levels([level], ARM, VEHICLE, np.full(6, np.nan))


@pytest.mark.parametrize("backend", list(EXACT_TOL))
@pytest.mark.parametrize("seed", range(6))
def test_arm_solve_with_the_commanded_vehicle_returns_the_full_solve(backend, seed):
    # an equality stack, closed by minimum velocity: its lexicographic
    # minimum-norm solution is the independent least-squares cascade's; with
    # v_m = v the arm solve must return the same qdot
    if backend not in tpqp.available_backends():
        pytest.skip(f"{backend} not installed")
    rng = np.random.default_rng(seed)
    levels = tpqp.with_minimum_velocity(equality_stack(rng, n=13, levels=3, full_rank=False))
    reference = lexicographic_least_squares(levels)
    full = tpqp.solve(levels, backend).ydot
    tol = EXACT_TOL[backend]
    assert np.abs(full - reference).max() < tol
    arm = tpqp.solve(arm_levels(levels, ARM, VEHICLE, full[VEHICLE]), backend).ydot
    assert np.abs(arm - reference[ARM]).max() < tol


pin = pytest.importorskip("pinocchio")
from tpqp import sim  # noqa: E402


@pytest.mark.parametrize(
    ("scenario", "steps"), [("uvms-navigate-grasp", 240), ("uvms-reach", 120)]
)
def test_ideal_plant_coordination_is_the_single_solve_for_tp(scenario, steps):
    single = sim.simulate(scenario, "tp", steps=steps, saturate=False)
    twice = sim.simulate(scenario, "tp", steps=steps, saturate=False, coordination=True)
    assert twice.coordination and twice.failures == 0
    assert np.abs(twice.ydot - single.ydot).max() < 1e-9
    assert np.abs(twice.configuration - single.configuration).max() < 1e-9


def test_ideal_plant_coordination_is_the_single_solve_for_hqp_through_the_switch():
    # up to step 200: navigation, the switch at 9.6 s and half the transition
    # (later the arm alone is near-singular and round-off is amplified)
    single = sim.simulate("uvms-navigate-grasp", "hqp-daqp", steps=200, saturate=False)
    twice = sim.simulate(
        "uvms-navigate-grasp", "hqp-daqp", steps=200, saturate=False, coordination=True
    )
    assert twice.switches and twice.failures == 0
    assert np.abs(twice.ydot - single.ydot).max() < 1e-8
    # the first solve of each step is the single solve itself
    assert np.abs(twice.full_ydot - single.ydot).max() < 1e-8


@pytest.mark.parametrize(
    "backend",
    [
        b
        for b in tpqp.available_backends()
        if b in ("tp", "icat", "daqp-hier") or b.startswith("hqp")
    ],
)
def test_coordination_runs_with_every_backend_of_both_families(backend):
    result = sim.simulate(
        "uvms-navigate-grasp-current", backend, steps=30, coordination=True, on_failure="continue"
    )
    assert result.coordination and result.failures == 0, result.messages
    # the arm's command is the arm solve's, the vehicle's the full solve's
    assert np.array_equal(result.ydot[:, VEHICLE], result.full_ydot[:, VEHICLE])
    assert np.isfinite(result.configuration).all()


@pytest.fixture(scope="module")
def lagging():
    """uvms-navigate-grasp-current with and without coordination, icat and hqp-daqp."""
    return {
        (backend, coordination): sim.simulate(
            "uvms-navigate-grasp-current",
            backend,
            coordination=coordination,
            on_failure="continue",
        )
        for backend in ("icat", "hqp-daqp")
        for coordination in (False, True)
    }


@pytest.mark.parametrize("backend", ["icat", "hqp-daqp"])
def test_coordination_reduces_the_tool_error_while_the_vehicle_lags(lagging, backend):
    alone = sim.plant_metrics(lagging[(backend, False)])
    coordinated = sim.plant_metrics(lagging[(backend, True)])
    assert alone.plant == "vehicle-lag" and coordinated.coordination
    # the vehicle lags its command for seconds after the grasp starts
    assert alone.lagging_time > 2.0 and coordinated.lagging_time > 2.0
    # the RMS tool-position error from the grasp's start to the end (the same
    # window in both runs); measured (seed 0): icat 0.1014 -> 0.0913 m,
    # hqp-daqp 0.1027 -> 0.0815 m
    assert coordinated.tool_error_rms < alone.tool_error_rms
    # without coordination the current leaves a steady tool error (the
    # kinematic loop is proportional): measured 0.0185 / 0.0178 m, above the
    # 0.01 m threshold; with it the arm takes the drift up: 1e-4 m or less
    final_alone = lagging[(backend, False)].errors["tool position"][-1]
    final_coordinated = lagging[(backend, True)].errors["tool position"][-1]
    assert final_alone > 0.01
    assert final_coordinated < 0.05 * final_alone
    assert not lagging[(backend, False)].metrics().converged
    assert lagging[(backend, True)].metrics().converged
    # the vehicle does less of the tool's motion when the arm compensates
    assert coordinated.vehicle_share < alone.vehicle_share


def test_effort_split_is_recomputed_from_the_applied_velocities(lagging):
    result = lagging[("icat", True)]
    robot = sim.make_scenario("uvms-navigate-grasp-current").robot
    for k in (0, 150, 300):
        robot.set_configuration(result.configuration[k])
        J = robot.frame_jacobian(robot.tool_frame)[:3]
        arm = np.linalg.norm(J[:, ARM] @ result.applied[k, ARM])
        vehicle = np.linalg.norm(J[:, VEHICLE] @ result.applied[k, VEHICLE])
        assert result.tool_split[k] == pytest.approx([arm, vehicle], rel=1e-9, abs=1e-15)
    share = sim.plant_metrics(result).vehicle_share
    assert share == pytest.approx(result.tool_split[:, 1].sum() / result.tool_split.sum())


def test_coordination_must_be_a_bool():
    with pytest.raises(TpqpError, match="coordination"):
        sim.simulate("uvms-reach", "icat", steps=1, coordination="yes")


def test_a_given_solver_is_copied_for_the_arm_solve():
    solver = tpqp.Solver("hqp-daqp", transitions="continuous")
    run = sim.Run("uvms-navigate-grasp", solver, steps=3, coordination=True)
    assert run.arm_solver is not solver and run.arm_solver.name == "hqp-daqp"
    assert run.arm_solver.backend.options["transitions"] == "continuous"
    while not run.done:
        run.step()
    assert run.result().failures == 0
