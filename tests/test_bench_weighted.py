"""The soft-priority baseline weighted-<solver>: its weights, its checks, its convergence."""

from __future__ import annotations

import numpy as np
import pytest

import tpqp
from tpqp.backends import available_backends
from tpqp.backends.weighted_ import WeightedQP

WEIGHTED = [b for b in available_backends() if b.startswith("weighted-")]


def test_weights_are_geometric_and_raised_for_short_rows():
    J0 = np.array([[3.0, 0.0], [0.0, 1.0]])  # largest squared row norm 9: not divided
    J1 = np.array([[0.0, 0.1]])  # 0.01: raised 100x
    levels = [
        tpqp.Level(np.eye(2), lower=-np.ones(2), upper=np.ones(2), hard=True),
        tpqp.Level(J0, np.zeros(2)),
        tpqp.Level(J1, np.zeros(1)),
    ]
    backend = WeightedQP("weighted-daqp", weight_ratio=10.0, regularization=1e-3)
    weights, epsilon = backend.weights(levels)
    assert weights[0] is None
    assert weights[1] == pytest.approx(1.0)
    assert weights[2] == pytest.approx(0.1 / 0.01)
    assert epsilon == pytest.approx(1e-3 * 0.1)


def test_the_objective_is_scaled_to_its_largest_active_weight():
    """Ranks 0, 1, 2 weigh 1, 0.1, 0.01; with level 0 inactive the QP sees 1 and 0.1."""
    levels = [
        tpqp.Level(np.eye(2), lower=[-1.0, -1.0], upper=[1.0, 1.0], activation=[0.0, 0.0]),
        tpqp.Level(np.array([[1.0, 0.0]]), np.array([0.3])),
        tpqp.Level(np.array([[1.0, 1.0]]), np.array([0.0])),
    ]
    backend = WeightedQP("weighted-daqp", weight_ratio=10.0, regularization=1e-3)
    qp = backend.problem(levels, 2)
    assert qp.extras["objective_scale"] == pytest.approx(0.1)
    assert qp.extras["weights"] == pytest.approx([10.0, 1.0, 0.1])
    assert qp.extras["regularization"] == pytest.approx(1e-3 * 0.01 / 0.1)
    # the minimizer is that of the unscaled weights 0.1, 0.01 (normal equations by hand)
    A = np.array([[1.0, 0.0], [1.0, 1.0]])
    W = np.diag([0.1, 0.01])
    expected = np.linalg.solve(A.T @ W @ A + 1e-5 * np.eye(2), A.T @ W @ np.array([0.3, 0.0]))
    np.testing.assert_allclose(tpqp.solve(levels, "weighted-daqp").ydot, expected, atol=1e-7)


@pytest.mark.parametrize("backend", WEIGHTED)
def test_equality_levels_match_the_weighted_least_squares_closed_form(backend):
    rng = np.random.default_rng(2)
    J0, J1 = 0.2 * rng.standard_normal((2, 5)), 3.0 * rng.standard_normal((4, 5))
    x0, x1 = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 4)
    levels = [tpqp.Level(J0, x0), tpqp.Level(J1, x1)]
    solution = tpqp.solve(levels, backend)
    b0 = 1.0 / min(1.0, np.max(np.sum(J0**2, axis=1)))
    b1 = 0.1 / min(1.0, np.max(np.sum(J1**2, axis=1)))
    eps = 1e-3 * 0.1
    # independent: the normal equations of the stacked, square-root-weighted system
    A = np.vstack([np.sqrt(b0) * J0, np.sqrt(b1) * J1, np.sqrt(eps) * np.eye(5)])
    y = np.concatenate([np.sqrt(b0) * x0, np.sqrt(b1) * x1, np.zeros(5)])
    expected = np.linalg.lstsq(A, y, rcond=None)[0]
    assert solution.ok
    np.testing.assert_allclose(solution.ydot, expected, atol=1e-5)


@pytest.mark.parametrize("backend", WEIGHTED)
def test_an_infeasible_hard_level_is_never_solved(backend):
    # ydot_0 >= 1 and ydot_0 <= 0.77, both hard: no answer holds both
    levels = [
        tpqp.Level(np.array([[1.0, 0.0]]), lower=[1.0], upper=[np.inf], hard=True, name="a"),
        tpqp.Level(np.array([[1.0, 0.0]]), lower=[-np.inf], upper=[0.77], hard=True, name="b"),
        tpqp.Level(np.eye(2), np.array([0.5, 0.5])),
    ]
    solution = tpqp.solve(levels, backend, on_failure="return")
    assert solution.status is not tpqp.Status.SOLVED


def test_a_wrong_answer_reported_solved_is_caught(monkeypatch):
    """A solver answer 1e14 away (quadprog once returned such a point as solved)."""
    from tpqp.qp import QPResult, QPSolver

    def wrong(self, H, f, C, lo, hi, slot=None, time_limit=None):
        return QPResult(np.full(H.shape[0], 1e14), tpqp.Status.SOLVED, "solved")

    monkeypatch.setattr(QPSolver, "solve", wrong)
    levels = [
        tpqp.Level(np.eye(3), lower=-np.ones(3), upper=np.ones(3), hard=True, name="box"),
        tpqp.Level(np.ones((1, 3)), lower=[0.5], upper=[np.inf]),
    ]
    solution = tpqp.solve(levels, "weighted-daqp", on_failure="return")
    assert solution.status is tpqp.Status.INFEASIBLE  # the box is broken by 1e14
    assert "hard level 0" in solution.native_status
    levels[0] = tpqp.Level(np.eye(3), lower=-np.full(3, 1e15), upper=np.full(3, 1e15), hard=True)
    solution = tpqp.solve(levels, "weighted-daqp", on_failure="return")
    assert solution.status is tpqp.Status.INACCURATE  # box holds, objective far above ydot = 0's
    assert "zero-velocity" in solution.native_status


def test_weighted_osqp_solves_feasible_mixed_stacks():
    """It failed 23 of 300 such stacks ("dual infeasible", max_iter) with weights 100^-k.

    With weights 10^-k (not divided for long rows) one of these 100 stacks has a
    Hessian of condition 1.4e8 that OSQP does not solve to 1e-7 within the
    profile's 10000 iterations (it does with 100000): it says "solved
    inaccurate", which is reported, never called solved. No feasible stack is
    called infeasible.
    """
    from tpqp.problems import mixed_stack

    if "weighted-osqp" not in WEIGHTED:
        pytest.skip("osqp not installed")
    rng = np.random.default_rng(0)
    solver = tpqp.Solver("weighted-osqp", on_failure="return")
    solutions = [solver.solve(mixed_stack(rng)) for _ in range(100)]
    statuses = [s.status for s in solutions]
    assert statuses.count(tpqp.Status.SOLVED) == 99
    inaccurate = [s for s in solutions if s.status is not tpqp.Status.SOLVED]
    assert [s.status for s in inaccurate] == [tpqp.Status.INACCURATE]
    assert inaccurate[0].native_status == "solved inaccurate"


def test_a_hard_row_of_small_norm_is_checked_in_ydot_units(monkeypatch):
    """fuzz: weighted-daqp SOLVED with a 1e-6-norm box row 0.28 outside (y units)."""
    from tpqp.qp import QPResult, QPSolver

    answer = np.array([0.0, 1.28])

    def solver(self, H, f, C, lo, hi, slot=None, time_limit=None):
        x = np.zeros(H.shape[0])
        x[:2] = answer
        return QPResult(x, tpqp.Status.SOLVED, "solved")

    monkeypatch.setattr(QPSolver, "solve", solver)
    # 1e-6 * y_1 <= 1e-6: the row is broken by 2.8e-7 in its own units, 0.28 in ydot
    box = tpqp.Level(np.array([[0.0, 1e-6]]), lower=np.array([-1e-6]), upper=np.array([1e-6]),
                     hard=True, name="box")  # fmt: skip
    levels = [box, tpqp.Level(np.eye(2), lower=[0.0, 2.0], upper=[np.inf, np.inf])]
    solution = tpqp.solve(levels, "weighted-daqp", on_failure="return")
    assert solution.status is tpqp.Status.INFEASIBLE
    assert "0.28 in ydot units" in solution.native_status
    answer[1] = 1.0 + 5e-6  # 5e-6 in ydot units, below the 1e-5 tolerance: accepted
    assert tpqp.solve(levels, "weighted-daqp", on_failure="return").status is tpqp.Status.SOLVED


def test_bad_options_are_refused():
    with pytest.raises(tpqp.ProblemError, match="scale_levels"):
        tpqp.Solver("weighted-daqp", scale_levels="no")
    with pytest.raises(tpqp.ProblemError, match="regularization"):
        tpqp.Solver("weighted-daqp", regularization=0.0)


def test_the_baseline_moves_the_robot():
    """uvms-reach: the old weights (down to 1e-14 under a 1e-6 damping) left 1.8 m of error."""
    sim = pytest.importorskip("tpqp.sim")
    result = sim.simulate("uvms-reach", "weighted-daqp", seed=0)
    metrics = result.metrics()
    assert metrics.converged
    assert metrics.final_errors["tool position"] < 0.01


def test_the_baseline_converges_on_the_random_goal_scenario():
    """uvms-random seed 0: with every level divided by its largest squared row norm,
    the tool pose (rows of norm 2.4) lost a factor 5.6 to the arm's posture task and
    stayed 0.044 rad off its goal orientation (threshold 0.02) on 5 of 5 seeds."""
    sim = pytest.importorskip("tpqp.sim")
    metrics = sim.simulate("uvms-random", "weighted-daqp", seed=0).metrics()
    assert metrics.converged
    assert metrics.final_errors["tool orientation"] < 0.02


@pytest.mark.skipif("weighted-osqp" not in WEIGHTED, reason="osqp not installed")
@pytest.mark.parametrize(
    ("scenario", "seed"),
    [("uvms4-reach", 3), ("uvms-reach", 0)],
)
def test_weighted_osqp_does_not_fail_on_the_reach_scenarios(scenario, seed):
    """uvms4-reach seed 3 failed 383 of 400 steps (largest active weight 3e-5: OSQP's
    absolute tolerances on a tiny objective); uvms-reach seed 0, the objective scaled,
    284 ("dual infeasible" under OSQP's default 1e-4 infeasibility tolerance)."""
    sim = pytest.importorskip("tpqp.sim")
    result = sim.simulate(scenario, "weighted-osqp", seed=seed, on_failure="continue")
    assert result.failures == 0
    assert result.metrics().converged
