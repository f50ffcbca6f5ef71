"""The analytic cascades: priority, reduction, continuity, boundedness."""

import numpy as np
import pytest
from problems import (
    activated_stack,
    degenerate_stack,
    equality_stack,
    lexicographic_least_squares,
    random_matrix,
)

import tpqp
from tpqp import Level


def reference_icat(levels, reg_threshold=0.01, reg_max=0.01, eta=1.0):
    """MATH.md 5 written out with full SVDs, as in tpik (the plain reimplementation)."""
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
