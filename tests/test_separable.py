"""The closed form of a level whose rows are pairwise orthogonal in the free subspace.

Such a level's rows constrain independent directions: each reaches its target
(its equality value, or the point of its interval nearest to where it is), the
optimal violation is 0, and the least-norm point doing so is explicit
(``tpqp.backends.hqp_.separable_step``, compiled in ``tpqp.kernels.steps``). It is
checked here against the level's QP solved as the cascade solves it when the
closed form is off (``separable=False``: DAQP, the exact polish, the de-bias
rounds), on random separable levels of every kind (boxes, scaled and permuted
identity rows, orthogonal rows from a QR inside a free subspace, zero rows,
equality and inequality mixes, rows whose bounds contain their value, held
rows that the point keeps or leaves), then whole solves with and without it.
"""

from __future__ import annotations

import copy
import time

import numpy as np
import pytest

import tpqp
from tpqp import Level
from tpqp.backends.hqp_ import (
    HierarchicalQP,
    _Cascade,
    _Held,
    prepare_level,
)
from tpqp.kernels.levelqp import polish_qp, unbias_level
from tpqp.problems import stack_of_tasks

pytest.importorskip("daqp")


def orthonormal(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.linalg.qr(rng.standard_normal((n, n)))[0]


def random_separable(rng: np.random.Generator) -> tuple[Level, np.ndarray, np.ndarray]:
    """A level whose rows are pairwise orthogonal in ``Z``, a point ``y`` and ``Z``."""
    n = int(rng.integers(1, 10))
    kind = int(rng.integers(0, 4))
    if kind in (0, 1):  # a box or scaled, permuted identity rows; Z from identity columns
        m = n if kind == 0 else int(rng.integers(1, n + 1))
        J = np.eye(n)[rng.permutation(n)[:m]]
        if kind == 1:
            J *= rng.choice([-1.0, 1.0], (m, 1)) * rng.uniform(0.2, 5.0, (m, 1))
        r = n if rng.random() < 0.5 else int(rng.integers(1, n + 1))
        Z = np.eye(n)[:, np.sort(rng.permutation(n)[:r])]  # the other rows are 0 in z
    elif kind == 2:  # orthogonal rows in a random subspace, plus a part outside it
        r = int(rng.integers(1, n + 1))
        Z = orthonormal(rng, n)[:, :r]
        m = int(rng.integers(1, r + 1))
        rows = orthonormal(rng, r)[:m] * rng.uniform(0.2, 5.0, (m, 1))
        outside = rng.standard_normal((m, n)) @ (np.eye(n) - Z @ Z.T)
        J = rows @ Z.T + (outside if rng.random() < 0.7 else 0.0)
    else:  # rows of an orthogonal matrix, scaled, the whole space free
        m = int(rng.integers(1, n + 1))
        J = orthonormal(rng, n)[:m] * rng.uniform(0.2, 5.0, (m, 1))
        Z = np.eye(n)
    y = rng.uniform(-1.0, 1.0, n)
    value = J @ y
    lower, upper = np.full(m, -np.inf), np.full(m, np.inf)
    for i in range(m):
        target = value[i] + rng.uniform(-2.0, 2.0)
        kind_i = int(rng.integers(0, 5))
        if kind_i == 0:  # equality
            lower[i] = upper[i] = target
        elif kind_i == 1:
            lower[i] = target
        elif kind_i == 2:
            upper[i] = target
        elif kind_i == 3:  # a band, away from the current value or not
            lower[i], upper[i] = target - 0.1, target + 0.1
        else:  # a band that contains the current value: the row stays where it is
            lower[i], upper[i] = value[i] - rng.uniform(0, 1), value[i] + rng.uniform(0, 1)
    activation = rng.uniform(0.3, 1.0, m) if rng.random() < 0.3 else np.ones(m)
    level = Level(J, lower=lower, upper=upper, activation=activation, hard=rng.random() < 0.3)
    return level, y, np.ascontiguousarray(Z)


def random_held(rng: np.random.Generator, y: np.ndarray) -> tuple[_Held, _Held]:
    """Held rows around ``y`` (none half the time), numpy and compiled buffers."""
    n = y.shape[0]
    h = 0 if rng.random() < 0.5 else int(rng.integers(1, 5))
    G = rng.standard_normal((h, n))
    Gy = G @ y
    lo, hi = Gy - rng.uniform(0.0, 3.0, h), Gy + rng.uniform(0.0, 3.0, h)
    reference, compiled = _Held(n), _Held(n, 4, compiled=True)
    for held in (reference, compiled):
        held.add(G, lo, hi)
    return reference, compiled


@pytest.fixture(scope="module")
def backend() -> HierarchicalQP:
    """The Python cascade over DAQP, numpy polish: the QP path the closed form replaces."""
    backend = tpqp.Solver("hqp-daqp", kernel="numpy").backend
    assert isinstance(backend, HierarchicalQP)
    return backend


def qp_path(backend: HierarchicalQP, step, y, Z, held: _Held) -> tuple[np.ndarray, _Cascade]:
    """The level's QP solved, polished and de-biased as the cascade does; the point."""
    state = _Cascade(y=y, Z=Z, held=held, order=[0], ranks=[None], paths=[""])
    backend._deadline = time.perf_counter() + 1e6  # noqa: SLF001
    x, _path, failed = backend._solve_qp(state, 0, "daqp", step.qp)  # noqa: SLF001
    assert failed is None, failed.native_status
    assert x is not None
    return step.qp.ydot(x), state


def least_norm_reaching_every_row(level: Level, y: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """``y + Z z`` with the least ``||z||`` that puts every row within its bounds (quadprog).

    The level's own rows (activation > 0, a finite bound), unscaled, those that are 0
    in ``z`` left out (they cannot move), as constraints of ``min 1/2 ||z||^2``: a
    well-conditioned QP, solved independently of the cascade and its scaling.
    """
    import quadprog

    keep = (level.activation > 0) & (np.isfinite(level.lower) | np.isfinite(level.upper))
    J, lo, hi = level.J[keep], level.lower[keep], level.upper[keep]
    A = J @ Z
    moving = np.einsum("ij,ij->i", A, A) > 0.0
    A, lo, hi, Jy = A[moving], lo[moving], hi[moving], (J @ y)[moving]
    eq = lo == hi
    rows = [A[eq], A[~eq & np.isfinite(lo)], -A[~eq & np.isfinite(hi)]]
    bounds = [(lo - Jy)[eq], (lo - Jy)[~eq & np.isfinite(lo)], -(hi - Jy)[~eq & np.isfinite(hi)]]
    C, b = np.concatenate(rows), np.concatenate(bounds)
    r = Z.shape[1]
    if not C.shape[0]:
        return y.copy()
    z = quadprog.solve_qp(np.eye(r), np.zeros(r), C.T, b, int(eq.sum()))[0]
    return y + Z @ z


def test_the_closed_form_is_the_level_qp_answer_on_random_separable_levels(backend):
    """On >= 1000 separable levels: the closed form is the least-norm point of violation 0
    (an independent QP, to 1e-10), and the level's QP solved as the cascade does
    (DAQP, polish, de-bias rounds) reaches the same violation of every row (to 1e-10)
    and fixes the level the same way (the same rows held, the same free subspace).

    The QP path's point itself agrees only along the rows that move: along a
    direction no row constrains (a row inside its band), its ``epsilon ||z||^2``
    term is the only force, a curvature of 1e-10 that leaves the solver's answer
    up to about 1e-6 off the least-norm point and the rounds keep it there.
    Harmless to the cascade (those rows are held, not fixed, and a lower level or
    the final minimum-norm step decides that direction): whole solves with and
    without the closed form agree to 1e-10 (the tests below)."""
    rng = np.random.default_rng(2026)
    compared = refused_by_held = 0
    kinds: set[str] = set()
    while compared < 1000:
        level, y, Z = random_separable(rng)
        reference, compiled = random_held(rng, y)
        weighted = bool(rng.random() < 0.3)
        args = (y, Z)
        step = prepare_level(0, level, *args, reference, 1e-10, weighted, 1e-10)
        forced = prepare_level(0, level, *args, reference, 1e-10, weighted, 1e-10, separable=False)
        twin = prepare_level(0, level, *args, compiled, 1e-10, weighted, 1e-10, kernel="numba")
        assert twin.path == step.path, (twin.path, step.path)
        if step.path in ("satisfied", "closed-form", "empty"):
            continue
        assert forced.qp is not None  # off, the level solves its QP
        if step.path == "qp":  # separable rows whose point leaves a held row
            free = prepare_level(0, level, y, Z, _Held(y.shape[0]), 1e-10, weighted, 1e-10)
            assert free.path in ("separable", "closed-form") and free.y_new is not None
            assert not reference.holds(free.y_new)
            refused_by_held += 1
            continue
        assert step.path == "separable" and step.qp is None and step.y_new is not None
        scale = 1.0 + float(np.abs(step.y_new).max())
        assert twin.y_new is not None
        np.testing.assert_allclose(twin.y_new, step.y_new, rtol=0, atol=1e-12 * scale)
        want = least_norm_reaching_every_row(level, y, Z)
        np.testing.assert_allclose(step.y_new, want, rtol=0, atol=1e-10 * scale)
        y_qp, state = qp_path(backend, forced, y, Z, copy.deepcopy(reference))
        for J, lo, hi in ((forced.Je, forced.be, forced.be), (forced.Ji, forced.li, forced.ui)):
            wa, wb = J @ step.y_new, J @ y_qp
            wa, wb = wa - np.clip(wa, lo, hi), wb - np.clip(wb, lo, hi)
            np.testing.assert_allclose(wa, wb, rtol=0, atol=1e-10 * scale)
        # the level fixed on either point: the same rows held, the same free subspace
        closed = _Cascade(y=y, Z=Z, held=copy.deepcopy(reference), order=[0], ranks=[None],
                          paths=[""])  # fmt: skip
        va = backend._fix_level(closed, step, step.y_new, True)  # noqa: SLF001
        vb = backend._fix_level(state, forced, y_qp, True)  # noqa: SLF001
        assert closed.held.count == state.held.count
        np.testing.assert_allclose(closed.Z @ closed.Z.T, state.Z @ state.Z.T, atol=1e-9)
        assert va == pytest.approx(vb, rel=0, abs=1e-9 * scale)
        kinds.add(f"{int(np.isfinite(level.lower).sum())}-{forced.Je.shape[0]}")
        compared += 1
    assert refused_by_held >= 20  # the held-row test is exercised, not vacuous
    assert len(kinds) >= 20


def test_the_debias_rounds_converge_to_the_closed_form_at_epsilon_over_one_plus_epsilon():
    """A box of unit rows: each proximal round divides the distance by ``(1 + eps) / eps``.

    ``eps = 0.1`` makes the rate measurable; the closed form itself is taken
    only where the rows' squared norms exceed ``SEPARABLE_MARGIN eps``, so it
    is computed at the default ``eps``.
    """
    rng = np.random.default_rng(5)
    eps = 0.1
    for _ in range(50):
        n = int(rng.integers(1, 12))
        c = rng.uniform(-1.0, 1.0, n)
        level = Level(np.eye(n), lower=c - 0.05, upper=c + 0.05)
        y, Z, held = np.zeros(n), np.eye(n), _Held(n)
        step = prepare_level(0, level, y, Z, held, 1e-10, False, 1e-10)
        assert prepare_level(0, level, y, Z, held, 1e-10, False, eps).path == "qp"
        forced = prepare_level(0, level, y, Z, held, 1e-10, False, eps, separable=False)
        assert step.path == "separable" and step.y_new is not None and forced.qp is not None
        exact = np.clip(0.0, c - 0.05, c + 0.05)  # the interval's point nearest to 0
        np.testing.assert_allclose(step.y_new, exact, rtol=0, atol=1e-15)
        qp = forced.qp
        x, code, _used, _active = polish_qp(qp.H, qp.f, qp.C, qp.lo, qp.hi, qp.x0, qp.x0,
                                            1e-9, 8, 1000)  # fmt: skip
        assert int(code) in (0, 1)
        ratio = eps / (1.0 + eps)
        np.testing.assert_allclose(x[:n], exact / (1.0 + eps), rtol=1e-12, atol=1e-15)
        xr, _used, calls, _active = unbias_level(qp.H, qp.f, qp.C, qp.lo, qp.hi, x, qp.x0,
                                                 1e-9, eps, n)  # fmt: skip
        assert calls == 3
        np.testing.assert_allclose(exact - xr[:n], exact * ratio**4, rtol=1e-8, atol=1e-15)


@pytest.mark.parametrize("name", ["hqp-daqp", "hqp-quadprog", "hqp"])
@pytest.mark.parametrize("kernel", ["numba", "numpy"])
def test_the_stack_of_tasks_box_takes_the_closed_form_and_keeps_its_answer(name, kernel):
    pytest.importorskip("quadprog")
    if kernel == "numba":
        pytest.importorskip("numba")
    on = tpqp.Solver(name, kernel=kernel)
    off = tpqp.Solver(name, kernel=kernel, separable=False)
    for seed in range(4):
        levels = stack_of_tasks(seed)
        a, b = on.solve(levels), off.solve(levels)
        assert a.ok and b.ok
        assert a.extras["paths"][0] == "separable" and b.extras["paths"][0].startswith("qp:")
        assert a.extras["paths"][1:] == b.extras["paths"][1:]
        assert a.qp_calls < b.qp_calls
        scale = 1.0 + float(np.abs(b.ydot).max())
        np.testing.assert_allclose(a.ydot, b.ydot, rtol=0, atol=1e-10 * scale)


def test_a_held_row_the_point_leaves_sends_the_level_to_its_qp():
    """Box rows after a level that holds ``x0 + x1 <= 0``: the box's point (1, 1) leaves it."""
    first = Level(np.array([[1.0, 1.0]]), lower=[-np.inf], upper=[0.0], hard=True)
    box = Level(np.eye(2), lower=[1.0, 1.0], upper=[2.0, 2.0])
    for kernel in ("numba", "numpy"):
        solution = tpqp.solve([first, box], "hqp-daqp", kernel=kernel)
        assert solution.extras["paths"] == ["satisfied", "qp:daqp"]
        # the box's least violation under x0 + x1 <= 0: its corner (1, 1) projected
        np.testing.assert_allclose(solution.ydot, [0.0, 0.0], atol=1e-9)


def test_separable_is_a_boolean_option():
    with pytest.raises(tpqp.ProblemError, match="separable"):
        tpqp.Solver("hqp-daqp", separable="yes")


def _edge_stacks(seed: int, count: int):
    """Stacks whose first level has orthogonal rows at the edges of the closed form.

    Rows a few orders below the level's largest (down to 1e-13 of it, above
    the rank tolerance or below it), activations from 1e-12 to 1, one-sided,
    two-sided and equality bounds, orthogonality perturbed in the last
    digits; then a level of random rows and a random task. The level is soft:
    a hard level's rows are scaled one by one, so a tiny hard row is a unit
    row with a huge bound, which the closed form reaches exactly and the
    regularized QP does not (it reports the level violated). The
    orthogonal level comes first so that both paths start it from the same
    point: a level the regularization dominates (a tiny row that both send
    to the QP) amplifies a difference of round-off in its start.
    """
    rng = np.random.default_rng(seed)
    for _ in range(count):
        n = int(rng.integers(2, 7))
        m2 = int(rng.integers(1, n + 1))
        Q = orthonormal(rng, n) if rng.random() < 0.5 else np.eye(n)[rng.permutation(n)]
        J2 = Q[:m2] * rng.uniform(0.1, 10, (m2, 1))
        if rng.random() < 0.2:
            J2 = J2 + rng.choice([1e-16, 1e-14, 1e-12]) * rng.standard_normal(J2.shape)
        if m2 > 1 and rng.random() < 0.4:
            J2[0] *= rng.choice([1e-3, 1e-5, 1e-7, 1e-9, 1e-13])
        lo, hi = np.full(m2, -np.inf), np.full(m2, np.inf)
        for i in range(m2):
            c, kind = rng.uniform(-2, 2), int(rng.integers(0, 4))
            if kind == 0:
                lo[i] = hi[i] = c
            elif kind == 1:
                lo[i] = c
            elif kind == 2:
                hi[i] = c
            else:
                lo[i], hi[i] = c - 0.3, c + 0.3
        act = np.ones(m2)
        if rng.random() < 0.5:
            act = np.where(rng.random(m2) < 0.4, rng.choice([1e-12, 1e-6, 1e-3, 0.3]), 1.0)
        levels = [Level(J2, lower=lo, upper=hi, activation=act)]
        m1 = int(rng.integers(0, n))
        if m1:
            v = rng.standard_normal(m1)
            levels.append(Level(rng.standard_normal((m1, n)), lower=v - 0.5, upper=v + 0.5))
        levels.append(Level(rng.standard_normal((2, n)), rng.standard_normal(2)))
        yield levels, bool(rng.random() < 0.5)


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
def test_the_closed_form_never_changes_a_solve_at_small_norms_and_activations(kernel):
    """With and without the closed form, every solve ends alike: same status, same point.

    The second algorithm is the level QP the cascade solves with
    ``separable=False``. A row whose weighted squared norm is close to the
    regularization (a small row, a row entering at a small activation with
    ``weight_by_activation``) is left to that QP: there the rounds do not
    reach the least-norm point, and a closed form taken anyway moved answers
    by orders of magnitude (a velocity of 3e8 against 3 on one such level).
    """
    if kernel == "numba":
        pytest.importorskip("numba")
    mismatches = []
    for trial, (levels, weighted) in enumerate(_edge_stacks(11, 250)):
        options = dict(kernel=kernel, on_failure="return", weight_by_activation=weighted)
        on = tpqp.Solver("hqp-daqp", **options).solve(levels)
        off = tpqp.Solver("hqp-daqp", separable=False, **options).solve(levels)
        if on.ok != off.ok:
            mismatches.append((trial, on.status.name, off.status.name))
        elif on.ok:
            scale = 1.0 + float(np.abs(off.ydot).max())
            if float(np.abs(on.ydot - off.ydot).max()) > 1e-9 * scale:
                mismatches.append((trial, on.ydot.tolist(), off.ydot.tolist()))
    assert not mismatches


def test_a_row_near_the_regularization_goes_to_the_qp():
    """A soft box row of scaled norm 5e-10 (above the rank tolerance): the QP decides it."""
    J = np.array([[0.0, 4.1947e-09, 0.0], [0.0, 0.0, 8.5096], [2.1468, 0.0, 0.0]])
    box = Level(J, lower=[-np.inf, -1.4589, -1.5824], upper=[-1.3749, -0.8589, -1.5824])
    task = Level(
        np.array([[1.8048, -0.9708, 0.9976], [-0.2134, -0.1655, 1.8721]]), [-0.1954, 1.1469]
    )
    for kernel in ("numpy", "numba"):
        on = tpqp.Solver("hqp-daqp", kernel=kernel).solve([box, task])
        off = tpqp.Solver("hqp-daqp", kernel=kernel, separable=False).solve([box, task])
        assert on.extras["paths"][0] == "qp:daqp"
        np.testing.assert_allclose(on.ydot, off.ydot, rtol=0, atol=1e-10)
        assert abs(on.ydot[1]) < 10.0  # not the 3e8 of the least-norm point


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
def test_a_hard_level_holds_whatever_its_activations_with_weights(kernel):
    """``weight_by_activation`` weighs soft levels only: a feasible hard level holds.

    Its rows at activation 1e-6 once had slack weights of 1e-12, cheaper than
    the regularization, and the level QP left them violated (reported
    infeasible) although the rows can all hold, as the row values show here.
    """
    hard = Level(
        np.array([[1.1592, 0.0], [0.0, 5.6768]]),
        lower=[-0.5367, -np.inf],
        upper=[-0.5367, -1.0047],
        activation=[1e-6, 1e-6],
        hard=True,
    )
    soft = Level(np.array([[1.0327, -1.7332]]), [0.4389])
    last = Level(np.array([[1.4811, -0.1481], [0.6967, 0.9876]]), [1.3902, -0.2614])
    for separable in (True, False):
        solution = tpqp.Solver(
            "hqp-daqp", kernel=kernel, weight_by_activation=True, separable=separable
        ).solve([soft, hard, last])
        assert solution.status is tpqp.Status.SOLVED
        values = hard.J @ solution.ydot
        assert abs(values[0] - (-0.5367)) <= 1e-12
        assert values[1] <= -1.0047 + 1e-12
