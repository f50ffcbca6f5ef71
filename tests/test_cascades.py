"""The analytic cascades: priority, reduction, continuity, boundedness."""

import numpy as np
import pytest

import tpqp
from tpqp import Level
from tpqp.problems import (
    activated_stack,
    degenerate_stack,
    equality_stack,
    lexicographic_least_squares,
    random_matrix,
)


def reference_icat(levels, reg_threshold=0.01, reg_max=0.01, eta=1.0):
    """The iCAT cascade written out with full SVDs, as in tpik (the plain reimplementation)."""
    n = levels[0].n
    rho, Q = np.zeros(n), np.eye(n)

    def reg_pinv(X, a, Qp):
        M = X.T @ np.diag(a) @ X + eta * (np.eye(n) - Qp).T @ (np.eye(n) - Qp)
        U, s, Vt = np.linalg.svd(M)
        r = np.where(s <= reg_threshold, reg_max * (1 + np.cos(np.pi * s / reg_threshold)) / 2, 0)
        g = np.where(s <= 1e-8, 0.0, s / (s**2 + r))
        return Vt.T @ np.diag(g) @ U.T @ X.T @ np.diag(a) @ np.diag(a)

    for level in levels:
        X = level.J @ Q
        W = X @ reg_pinv(X, level.activation, Q)
        T = reg_pinv(X, level.activation, np.eye(n))
        rho = rho + Q @ T @ W @ (level.xdot - level.J @ rho)
        Q = Q @ (np.eye(n) - T @ X)
    return rho


def level_residuals(levels, ydot):
    return np.array([np.linalg.norm(lv.xdot - lv.J @ ydot) for lv in levels])


def priority_stacks(count):
    rng = np.random.default_rng(2024)
    stacks = []
    for i in range(count):
        if i % 2:
            stacks.append(degenerate_stack(rng))
        else:
            stacks.append(equality_stack(rng, levels=int(rng.integers(2, 7)), full_rank=False))
    return stacks


def test_classic_cascade_priority_preservation():
    """Adding lower levels never changes a higher level's residual (exact pinv)."""
    worst = 0.0
    for levels in priority_stacks(240):
        previous = None
        for k in range(1, len(levels) + 1):
            r = level_residuals(levels[:k], tpqp.solve(levels[:k], "tp").ydot)
            if previous is not None:
                worst = max(worst, float(np.abs(r[:-1] - previous).max()))
            previous = r
    assert worst <= 1e-10, worst


def test_classic_cascade_is_the_lexicographic_minimum_norm_solution():
    rng = np.random.default_rng(7)
    for i in range(200):
        levels = degenerate_stack(rng) if i % 2 else equality_stack(rng, full_rank=False)
        expected = lexicographic_least_squares(levels)
        got = tpqp.solve(levels, "tp").ydot
        np.testing.assert_allclose(got, expected, atol=1e-8 * max(1, np.abs(expected).max()))


@pytest.mark.parametrize("eta", [0.0, 1e-3, 1.0])
def test_icat_reduces_to_classic_cascade(eta):
    rng = np.random.default_rng(11)
    worst = 0.0
    for _ in range(100):
        levels = tpqp.with_minimum_velocity(equality_stack(rng, full_rank=True))
        tp = tpqp.solve(levels, "tp").ydot
        icat = tpqp.solve(levels, "icat", reg_form="additive", reg_max=0.0, eta=eta).ydot
        worst = max(worst, float(np.abs(icat - tp).max()))
    assert worst <= 1e-8, worst


def test_icat_default_is_the_damped_form_of_math_md():
    rng = np.random.default_rng(5)
    for _ in range(100):
        levels = activated_stack(rng)
        # some rows fully off, some levels rank deficient
        levels[1] = Level(levels[1].J, levels[1].xdot, activation=[0.0, 1.0, 0.3])
        expected = reference_icat(levels)
        got = tpqp.solve(
            levels, "icat", reg_form="damped", reg_threshold=0.01, reg_max=0.01, eta=1.0
        ).ydot
        np.testing.assert_allclose(got, expected, atol=1e-9 * max(1, np.abs(expected).max()))
        np.testing.assert_array_equal(tpqp.solve(levels, "icat").ydot, got)  # the defaults


def sweep(backend, steps=1000, **options):
    """ydot along a sweep of one row's activation from 1 to 0."""
    rng = np.random.default_rng(99)
    n = 13
    J0 = random_matrix(rng, 2, n)
    J1 = random_matrix(rng, 6, n)
    out = []
    for a in np.linspace(1.0, 0.0, steps + 1):
        levels = tpqp.with_minimum_velocity(
            [
                Level(J0, [0.3, -0.2], activation=[1.0, a], name="inequality"),
                Level(J1, np.linspace(-0.5, 0.5, 6), name="tool"),
            ]
        )
        out.append(tpqp.solve(levels, backend, **options).ydot)
    return np.array(out)


def test_icat_is_continuous_in_the_activation_where_tp_jumps():
    icat = sweep("icat")
    tp = sweep("tp")
    icat_steps = np.linalg.norm(np.diff(icat, axis=0), axis=1)
    tp_steps = np.linalg.norm(np.diff(tp, axis=0), axis=1)
    jump = tp_steps.max()
    # tp holds the row fully until its activation reaches 0, then drops it at once
    assert jump > 0.05
    assert np.sort(tp_steps)[-2] < 1e-12
    # iCAT: ydot(a) is a continuous function of a (products of continuous
    # spectral maps, whose denominators the regularization keeps away from 0),
    # so the same total change as tp's jump is spread over the sweep. Measured
    # on this stack: total change 3.39 (tp's jump), largest iCAT step 0.031 (0.9 %
    # of it, near a = 0.98, where a^2 weighting changes fastest).
    assert np.linalg.norm(icat[-1] - icat[0]) == pytest.approx(jump, rel=1e-6)
    assert icat_steps.max() < jump / 50
    # and no hidden jump: every step is within 3x of one of its neighbours
    neighbours = np.maximum(
        np.r_[icat_steps[1:2], icat_steps[:-1]], np.r_[icat_steps[1:], icat_steps[-2:-1]]
    )
    assert (icat_steps <= 3 * neighbours + 1e-9).all()


def singular_levels():
    n = 13
    rng = np.random.default_rng(8)
    J = random_matrix(rng, 6, n)
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    singular = (U * np.r_[s[:-1], 0.0]) @ Vt
    nearly = (U * np.r_[s[:-1], 1e-9]) @ Vt
    xdot = np.ones(6)
    return {"singular": [Level(singular, xdot)], "nearly singular": [Level(nearly, xdot)]}


@pytest.mark.parametrize("case", ["singular", "nearly singular"])
@pytest.mark.parametrize(
    "backend, options, bound",
    [
        ("tp", dict(pinv="dls", damping=0.05), 1 / (2 * 0.05)),  # sigma/(sigma^2+mu^2)<=1/(2mu)
        ("tp", dict(pinv="svd", reg_threshold=0.01, reg_max=0.01), None),
        ("icat", {}, None),
    ],
)
def test_regularized_forms_stay_bounded_near_singularity(case, backend, options, bound):
    levels = singular_levels()[case]
    ydot = tpqp.solve(levels, backend, **options).ydot
    e = np.linalg.norm(levels[0].xdot)
    if bound is None:  # largest gain of the map over a fine grid of singular values
        grid = np.linspace(0, 3, 300001)
        if backend == "tp":
            g = grid / (grid**2 + tpqp.linalg.raised_cosine(grid, 0.01, 0.01) + 1e-300)
        else:  # icat, one level, A = I, Q = I: V f(S) S^{1/2} U^T on sigma = sqrt(s)
            s = grid**2
            g = grid * tpqp.linalg.icat_spectral_map(s, "damped", 0.01, 0.01, 0.0)
        bound = g.max()
    assert np.linalg.norm(ydot) <= bound * e * (1 + 1e-6)
    assert np.linalg.norm(ydot) < 1e3
    exact = tpqp.solve(levels, "tp").ydot
    if case == "nearly singular":
        assert np.linalg.norm(exact) > 1e6  # the exact inverse explodes there (1/sigma = 1e9)


def test_tp_pinv_forms_agree_far_from_singularity():
    rng = np.random.default_rng(1)
    levels = tpqp.with_minimum_velocity(equality_stack(rng))
    exact = tpqp.solve(levels, "tp").ydot
    svd = tpqp.solve(levels, "tp", pinv="svd", reg_threshold=1e-3, reg_max=1e-2).ydot
    dls = tpqp.solve(levels, "tp", pinv="dls", damping=1e-6).ydot
    np.testing.assert_allclose(svd, exact, atol=1e-12)
    np.testing.assert_allclose(dls, exact, atol=1e-9)


def test_icat_ranks_and_all_off_levels():
    rng = np.random.default_rng(4)
    levels = activated_stack(rng, sizes=(2, 3))
    off = Level(levels[0].J, levels[0].xdot, activation=[0.0, 0.0])
    sol = tpqp.solve([off, *levels[1:]], "icat")
    assert sol.ranks[0] == 0
    np.testing.assert_allclose(sol.ydot, tpqp.solve(levels[1:], "icat").ydot, atol=1e-14)


# --- hard levels -------------------------------------------------------------

ANALYTIC = [
    (name, kernel) for name in ("tp", "icat") for kernel in ("numba", "numpy")
]  # fmt: skip


def box_and_task(n=8, seed=0):
    rng = np.random.default_rng(seed)
    bound = rng.uniform(0.2, 0.5, n)
    box = Level(np.eye(n), lower=-bound, upper=bound, hard=True, name="box")
    task = Level(random_matrix(rng, 6, n), rng.uniform(-1, 1, 6) * 3, name="task")
    return box, task, bound


@pytest.mark.parametrize("name, kernel", ANALYTIC)
def test_hard_box_scales_the_output_uniformly_into_it(name, kernel):
    """tpik's saturation: ydot = s y with s = min_i b_i / |y_i|, wherever the box is."""
    box, task, bound = box_and_task()
    free = tpqp.solve([task], name, kernel=kernel).ydot
    s = min(1.0, float(np.min(bound / np.abs(free))))  # closed form, computed here
    assert s < 0.5  # the box binds: before, tp/icat returned ydot = 0 here
    for stack in ([box, task], [task, box]):
        sol = tpqp.solve(stack, name, kernel=kernel)
        assert sol.status is tpqp.Status.SOLVED
        assert sol.extras["hard_scale"] == pytest.approx(s, rel=1e-12)
        np.testing.assert_allclose(sol.ydot, s * free, rtol=0, atol=1e-13)
        assert np.all(np.abs(sol.ydot) <= bound * (1 + 1e-12))
        assert np.abs(sol.ydot / bound).max() == pytest.approx(1.0, rel=1e-12)  # it touches


@pytest.mark.parametrize("name, kernel", ANALYTIC)
def test_hard_box_that_does_not_bind_changes_nothing(name, kernel):
    box, task, bound = box_and_task()
    loose = Level(np.eye(8), lower=-100 * bound, upper=100 * bound, hard=True, name="loose")
    sol = tpqp.solve([loose, task], name, kernel=kernel)
    assert sol.extras["hard_scale"] == 1.0
    np.testing.assert_array_equal(sol.ydot, tpqp.solve([task], name, kernel=kernel).ydot)


@pytest.mark.parametrize("name, kernel", ANALYTIC)
def test_hard_equalities_come_first_and_the_rest_is_scaled_around_them(name, kernel):
    rng = np.random.default_rng(3)
    n = 6
    box, task, bound = box_and_task(n, seed=3)
    Je = random_matrix(rng, 2, n)
    be = np.array([0.05, -0.04])
    hard_eq = Level(Je, be, hard=True, name="hard equality")
    y_h = np.linalg.pinv(Je) @ be  # the point the hard rows fix first
    assert np.all(np.abs(y_h) < bound)
    # independent: the task solved in the null space of Je, then saturated around y_h
    Z = np.linalg.svd(Je)[2][2:].T
    step = Z @ np.linalg.lstsq(task.J @ Z, task.xdot - task.J @ y_h, rcond=None)[0]
    if name == "icat":  # iCAT's regularized inverse: take its own unscaled answer
        step = tpqp.solve([hard_eq, task], name, kernel=kernel).ydot - y_h
    s = float(
        np.min(np.where(np.abs(y_h + step) > bound, (np.sign(step) * bound - y_h) / step, 1))
    )
    assert 0.01 < s < 0.9  # the box binds, the step is not all cut
    sol = tpqp.solve([task, box, hard_eq], name, kernel=kernel)
    assert sol.status is tpqp.Status.SOLVED
    assert sol.extras["hard_scale"] == pytest.approx(s, rel=1e-9)
    np.testing.assert_allclose(sol.ydot, y_h + s * step, atol=1e-9)
    np.testing.assert_allclose(Je @ sol.ydot, be, atol=1e-12)  # still exact
    assert np.all(np.abs(sol.ydot) <= bound * (1 + 1e-12))


@pytest.mark.parametrize("name, kernel", ANALYTIC)
def test_infeasible_hard_levels_are_reported_never_solved(name, kernel):
    x = [[1.0, 0.0]]
    task = Level(np.eye(2), [1.0, 2.0], name="task")
    cases = {
        "inconsistent equalities": [
            Level(x, [0.0], hard=True, name="x = 0"),
            task,
            Level(x, [1.0], hard=True, name="x = 1"),
        ],
        "equality outside the box": [
            Level(np.eye(2), lower=[-1.0, -1.0], upper=[1.0, 1.0], hard=True, name="box"),
            Level(x, [2.0], hard=True, name="x = 2"),
            task,
        ],
    }
    for label, levels in cases.items():
        sol = tpqp.solve(levels, name, kernel=kernel, on_failure="return")
        assert sol.status is tpqp.Status.INFEASIBLE, label
        assert levels[sol.failed_level].hard
        assert "violated by 1" in sol.native_status, sol.native_status
        np.testing.assert_array_equal(sol.ydot, 0.0)
        with pytest.raises(tpqp.SolverFailed, match="infeasible"):
            tpqp.solve(levels, name, kernel=kernel)


@pytest.mark.parametrize("name", ["tp", "icat"])
def test_hard_inequality_excluding_zero_is_refused_with_the_enforcing_backends(name):
    levels = [
        Level(np.eye(2), [1.0, 2.0], name="task"),
        Level([[1.0, 0.0]], lower=[1.0], upper=[np.inf], hard=True, name="x >= 1"),
    ]
    sol = tpqp.solve(levels, name, on_failure="return")
    assert sol.status is tpqp.Status.FAILED and sol.failed_level == 1
    with pytest.raises(tpqp.SolverFailed, match=r"level 1 'x >= 1': row 0 .*hqp-\*"):
        tpqp.solve(levels, name)


@pytest.mark.parametrize("name", ["tp", "icat"])
def test_hard_rows_with_activation_zero_impose_nothing(name):
    task = Level(np.eye(2), [1.0, 2.0], name="task")
    off = Level(np.eye(2), [5.0, 0.0], activation=[0.0, 1.0], hard=True, name="half off")
    sol = tpqp.solve([off, task], name)
    np.testing.assert_allclose(sol.ydot, [1.0, 0.0], atol=1e-12)


# --- badly scaled J ------------------------------------------------------------


@pytest.mark.parametrize("kernel", ["numba", "numpy"])
@pytest.mark.parametrize("scale", [1e160, 1e-160])
def test_tp_is_right_for_huge_and_tiny_jacobians(kernel, scale):
    """tp with the exact inverse is scale-invariant: ydot(c J, x) = ydot(J, x) / c."""
    rng = np.random.default_rng(12)
    J = random_matrix(rng, 4, 7)
    xdot = rng.uniform(-1, 1, 4)
    sol = tpqp.solve([Level(J * scale, xdot)], "tp", kernel=kernel)
    assert sol.ranks == [4]
    np.testing.assert_allclose(sol.ydot * scale, np.linalg.pinv(J) @ xdot, rtol=1e-12)


@pytest.mark.parametrize("kernel", ["numba", "numpy"])
def test_icat_refuses_a_jacobian_that_would_overflow_with_a_status(kernel):
    rng = np.random.default_rng(12)
    levels = [Level(np.eye(3), [1.0, 2.0, 3.0]), Level(rng.standard_normal((2, 3)) * 1e160)]
    sol = tpqp.solve(levels, "icat", kernel=kernel, on_failure="return")
    assert sol.status is tpqp.Status.FAILED
    assert sol.native_status.startswith("level 1: max |J| =")
    assert sol.failed_level == 1
    with pytest.raises(tpqp.SolverFailed, match="failed at level 1"):
        tpqp.solve(levels, "icat", kernel=kernel)
    # below the limit (1e150 / sqrt(9)) it solves: J^T A J is still finite
    ok = tpqp.solve([Level(np.eye(3) * 3e149, [1.0, 2.0, 3.0])], "icat", kernel=kernel)
    np.testing.assert_allclose(ok.ydot * 3e149, [1.0, 2.0, 3.0], rtol=1e-12)
