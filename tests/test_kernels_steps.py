"""The compiled steps of the Python cascade (tpqp/kernels/steps.py) against their numpy twins.

``hqp-<solver>`` with ``kernel="numba"`` runs each level's glue around its QP
solver call compiled: ``prepare_level`` (rows, scaling, SVD, closed forms, the
level QP's arrays) before it, ``fix_level`` (null-space update, held rows,
the violation) after it, and the held-row checks. ``kernel="numpy"`` is the
reference. Each step is compared with its numpy twin on random inputs, then
whole solves on the fuzz stacks, over osqp and proxqp (approximate solvers,
polished) and daqp (exact).
"""

from __future__ import annotations

import numpy as np
import pytest

import tpqp
from tpqp import Level, Status
from tpqp.backends.hqp_ import HierarchicalQP, LevelStep, _Held, prepare_level
from tpqp.problems import FUZZ_KINDS

pytest.importorskip("numba")
steps = pytest.importorskip("tpqp.kernels.steps")


def random_level(rng: np.random.Generator, n: int) -> Level:
    """Mixed rows: equalities, one-sided, bands, free rows, activations 0 to 1, scales."""
    m = int(rng.integers(1, 8))
    J = rng.standard_normal((m, n)) * 10.0 ** rng.uniform(-3, 3, (m, 1))
    if m > 2 and rng.random() < 0.3:
        J[1] = 2.0 * J[0]  # dependent rows
    if rng.random() < 0.1:
        J[0] = 0.0  # an all-zero row
    target = rng.uniform(-1.5, 1.5, m)
    lower, upper = np.full(m, -np.inf), np.full(m, np.inf)
    kinds = rng.integers(0, 5, m) if rng.random() < 0.7 else np.zeros(m, dtype=int)
    for i, kind in enumerate(kinds):
        if kind == 0:
            lower[i] = upper[i] = target[i]
        elif kind == 1:
            lower[i] = target[i]
        elif kind == 2:
            upper[i] = target[i]
        elif kind == 3:
            lower[i], upper[i] = target[i] - 0.3, target[i] + 0.3
        # kind 4: no finite bound, the row is dropped
    activation = np.where(rng.random(m) < 0.15, 0.0, rng.uniform(0.1, 1.0, m))
    if rng.random() < 0.5:
        activation[:] = 1.0
    return Level(J, lower=lower, upper=upper, activation=activation, hard=bool(rng.random() < 0.3))


def random_state(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, _Held, _Held]:
    """A point, an orthonormal free subspace (possibly empty) and the same held rows twice."""
    r = int(rng.integers(0, n + 1))
    Z = np.ascontiguousarray(np.linalg.qr(rng.standard_normal((n, n)))[0][:, :r])
    y = rng.uniform(-1.0, 1.0, n)
    reference, compiled = _Held(n), _Held(n, 4, compiled=True)
    h = int(rng.integers(0, 6))
    G = rng.standard_normal((h, n))
    Gy = G @ y
    lo = Gy - rng.uniform(0.0, 1.0, h)
    hi = Gy + rng.uniform(0.0, 1.0, h)
    lo[rng.random(h) < 0.2] = -np.inf
    for held in (reference, compiled):
        held.add(G, lo, hi)
    return y, Z, reference, compiled


def projector(rows: np.ndarray) -> np.ndarray:
    """Orthogonal projector onto the span of the (orthonormal) rows: basis-free."""
    return rows.T @ rows


def assert_same_step(a: LevelStep, b: LevelStep, scale: float) -> None:
    assert a.path == b.path and a.rank == b.rank
    assert a.row_tol == pytest.approx(b.row_tol, rel=1e-14, abs=0.0)
    for name in ("Je", "be", "Ji", "li", "ui"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-14, atol=0)
    if a.rank:
        assert a.Vt is not None and b.Vt is not None
        # singular vectors are unique up to a rotation within repeated values:
        # compare the row space and the null space they split
        np.testing.assert_allclose(projector(a.Vt[: a.rank]), projector(b.Vt[: b.rank]), atol=1e-9)
    if a.y_new is None or b.y_new is None:
        assert a.y_new is None and b.y_new is None
    else:
        np.testing.assert_allclose(a.y_new, b.y_new, rtol=0, atol=1e-10 * scale)
    if a.qp is None or b.qp is None:
        assert a.qp is None and b.qp is None
        return
    assert a.qp.held == b.qp.held and a.qp.level == b.qp.level
    for name in ("H", "f", "C", "lo", "hi", "x0"):
        x, y = getattr(a.qp, name), getattr(b.qp, name)
        assert x.shape == y.shape, name
        big = 1.0 + float(np.abs(y[np.isfinite(y)]).max(initial=0.0))
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12 * big, err_msg=name)


def test_prepare_level_matches_its_numpy_twin_on_random_levels():
    rng = np.random.default_rng(11)
    paths: set[str] = set()
    for _ in range(1000):
        n = int(rng.integers(1, 9))
        level = random_level(rng, n)
        y, Z, reference, compiled = random_state(rng, n)
        weighted = bool(rng.random() < 0.3)
        b = prepare_level(3, level, y, Z, reference, 1e-10, weighted, 1e-10, kernel="numpy")
        a = prepare_level(3, level, y, Z, compiled, 1e-10, weighted, 1e-10, kernel="numba")
        assert_same_step(a, b, 1.0 + float(np.abs(y).max()))
        paths.add(b.path)
    # every path was taken
    assert paths == {"empty", "closed-form", "satisfied", "separable", "no freedom", "qp"}


def fixer(hold_margin: float = 1e-10, fix_threshold: float = 1e-6) -> HierarchicalQP:
    backend = tpqp.Solver("hqp-daqp", kernel="numba").backend
    assert isinstance(backend, HierarchicalQP)
    backend.hold_margin, backend.fix_threshold = hold_margin, fix_threshold
    return backend


def test_fix_level_matches_its_numpy_twin_on_random_levels():
    rng = np.random.default_rng(12)
    backend = fixer()
    fixed = 0
    for trial in range(1000):
        n = int(rng.integers(1, 9))
        level = random_level(rng, n)
        y, Z, reference, compiled = random_state(rng, n)
        step = prepare_level(0, level, y, Z, reference, 1e-10, False, 1e-10)
        # a point where some rows are satisfied, some violated, some within round-off
        y_new = y + 0.5 * rng.standard_normal(n) * (rng.random() < 0.8)
        exact = bool(rng.random() < 0.7)
        states = []
        for kernel, held in (("numpy", reference), ("numba", compiled)):
            backend.kernel = kernel
            state = type("State", (), {"Z": Z.copy(), "held": held})()
            violation = backend._fix_level(state, step, y_new, exact)  # noqa: SLF001
            states.append((state.Z, held, violation))
        (Za, ha, va), (Zb, hb, vb) = states[1], states[0]
        assert Za.shape == Zb.shape, trial
        np.testing.assert_allclose(Za @ Za.T, Zb @ Zb.T, atol=1e-9, err_msg=str(trial))
        assert ha.count == hb.count
        np.testing.assert_array_equal(ha.G, hb.G)
        np.testing.assert_array_equal(ha.lo, hb.lo)
        np.testing.assert_array_equal(ha.hi, hb.hi)
        # the violation recomputed here from the rows and the point
        Jy = step.Ji @ y_new
        slack = float(np.linalg.norm(Jy - np.clip(Jy, step.li, step.ui)))
        residual = float(np.linalg.norm(step.Je @ y_new - step.be)) if step.Je.size else 0.0
        assert va == pytest.approx(max(slack, residual), rel=1e-12, abs=1e-300)
        assert vb == pytest.approx(va, rel=1e-12, abs=1e-300)
        fixed += Za.shape[1] < Z.shape[1] - step.rank
    assert fixed > 100  # violated rows were fixed by the null space, not only held


def test_held_rows_compiled_match_numpy():
    rng = np.random.default_rng(13)
    for _ in range(500):
        n = int(rng.integers(1, 9))
        y, Z, reference, compiled = random_state(rng, n)
        point = y + 0.3 * rng.standard_normal(n)
        slack = float(rng.choice([0.0, 1e-9, 0.1]))
        assert compiled.holds(point, slack) == reference.holds(point, slack)
        for a, b in zip(
            compiled.in_subspace(point, Z, 1e-10),
            reference.in_subspace(point, Z, 1e-10),
            strict=True,
        ):
            assert a.shape == b.shape
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        margin = float(rng.choice([0.0, 1e-10]))
        compiled.include(point, margin)
        reference.include(point, margin)
        np.testing.assert_allclose(compiled.lo, reference.lo, rtol=0, atol=1e-14)
        np.testing.assert_allclose(compiled.hi, reference.hi, rtol=0, atol=1e-14)
        Gp = reference.G @ point
        assert (reference.lo <= Gp - margin + 1e-15).all()
        assert (reference.hi >= Gp + margin - 1e-15).all()


def test_held_rows_grow_past_their_capacity():
    held = _Held(2, 1, compiled=True)
    rows = np.arange(10.0).reshape(5, 2)
    held.add(rows[:3], -np.ones(3), np.ones(3))
    held.add(rows[3:], -2 * np.ones(2), 2 * np.ones(2))
    np.testing.assert_array_equal(held.G, rows)
    np.testing.assert_array_equal(held.lo, [-1, -1, -1, -2, -2])
    assert held.holds(np.zeros(2)) and not held.holds(np.ones(2))


def test_polish_level_matches_the_numpy_polish_and_its_debias_rounds():
    """The compiled polish with its Tikhonov de-bias rounds in one call, against the
    numpy polish and ``HierarchicalQP._unbiased``, on the level QPs of random levels,
    from their feasible start: same outcome, same cost, the point where it is unique
    (to the conditioning of the QP's Hessian)."""
    rng = np.random.default_rng(14)
    backend = fixer()
    compared = 0
    while compared < 300:
        n = int(rng.integers(1, 9))
        y, Z, reference, _ = random_state(rng, n)
        step = prepare_level(1, random_level(rng, n), y, Z, reference, 1e-10, False, 1e-10)
        if step.qp is None:
            continue
        qp = step.qp
        answers = []
        for kernel in ("numba", "numpy"):
            backend.kernel, backend._polish_qp = kernel, None  # noqa: SLF001
            state = type("State", (), {"polish": []})()
            xp, outcome = backend._polished(state, 1, qp, qp.x0, "daqp")  # noqa: SLF001
            answers.append((xp, outcome, state.polish[0]))
        (xa, oa, ra), (xb, ob, rb) = answers
        assert oa == ob and ra["outcome"] == rb["outcome"], (oa, ob)
        if xa is not None and xb is not None:
            ca, cb = qp.cost(xa), qp.cost(xb)
            assert abs(ca - cb) <= 1e-10 * (1.0 + abs(cb)), (ca, cb)
            if np.linalg.cond(qp.H) < 1e6:
                np.testing.assert_allclose(xa, xb, rtol=0, atol=1e-8 * (1 + np.abs(xb).max()))
        compared += 1


def violations(levels: list[Level], ydot: np.ndarray) -> np.ndarray:
    """Each level's violation ``||J y - clip(J y, l, u)||`` in row-norm units (rows with
    activation > 0; a soft level divided by its largest row norm, a hard row by its own)."""
    out = []
    for level in levels:
        keep = level.activation > 0
        J, lo, hi = level.J[keep], level.lower[keep], level.upper[keep]
        norms = np.linalg.norm(J, axis=1) if J.size else np.zeros(0)
        if level.hard:
            s = np.where(norms > 0, norms, 1.0)
        else:
            s = np.full(J.shape[0], norms.max() if norms.size and norms.max() > 0 else 1.0)
        Jy = (J / s[:, None]) @ ydot
        out.append(float(np.linalg.norm(Jy - np.clip(Jy, lo / s, hi / s))))
    return np.array(out)


#: per QP solver: fuzz seeds per kind and size (7 kinds, 3 sizes)
FUZZ_SEEDS = {"osqp": 48, "daqp": 48, "proxqp": 16}
SIZES = (3, 6, 13)


@pytest.mark.parametrize("solver", list(FUZZ_SEEDS))
def test_compiled_glue_matches_numpy_on_fuzz_stacks(solver, fuzz_references):
    """Same status, level and paths; ``ydot`` to 1e-10 (relative) where the optimum is unique.

    Both kernels call the same QP solver on the same level QPs (to round-off)
    and polish its answer exactly. A closed-form step whose point is on a held
    bound to round-off may be taken by one kernel and solved as a QP (same
    optimum) by the other: the paths may differ there, rarely. Where ``ydot``
    differs by more than 1e-10 the level is degenerate (several optimal faces;
    a held row's margin of 1e-10 lets a lower level move by up to its square
    root): the per-level violations, computed here, must then agree to 1e-9.

    The reference is ``hqp-<solver>``'s Python cascade, the same cascade as the
    compiled side's but for the kernel, shared with the other tests of the
    session that compare against it (tests/conftest.py).
    """
    pytest.importorskip(solver if solver != "proxqp" else "proxsuite")
    # the solver given as a mapping: the Python cascade (daqp by name runs the whole
    # compiled cascade over DAQP's C API with kernel="numba", checked elsewhere)
    options = {"solver": {"default": solver}, "fallback": None, "on_failure": "return"}
    compiled = tpqp.Solver("hqp", kernel="numba", **options)
    assert not compiled.backend.compiled
    unique = solved = total = moved = 0
    for kind in FUZZ_KINDS:
        for case in fuzz_references.cases(kind, SIZES, range(FUZZ_SEEDS[solver])):
            a = compiled.solve(case.levels)
            b = fuzz_references.reference(f"hqp-{solver}", case)
            total += 1
            assert a.status is b.status, (case, a.native_status, b.native_status)
            assert a.failed_level == b.failed_level, case
            assert a.ranks == b.ranks, case
            if a.status is not Status.SOLVED:
                continue
            solved += 1
            # a closed form whose point lies on a held bound to round-off
            # (1e-15) is taken by one kernel, the same optimum's QP by the other
            moved += [p.split(" ")[0] for p in a.extras["paths"]] != [
                p.split(" ")[0] for p in b.extras["paths"]
            ]
            scale = 1.0 + float(np.abs(b.ydot).max())
            if np.abs(a.ydot - b.ydot).max() <= 1e-10 * scale:
                unique += 1
                continue
            va, vb = violations(case.levels, a.ydot), violations(case.levels, b.ydot)
            np.testing.assert_allclose(va, vb, rtol=0, atol=1e-9 * scale, err_msg=repr(case))
    assert total == len(FUZZ_KINDS) * len(SIZES) * FUZZ_SEEDS[solver]
    # not vacuous: most stacks are solved, and most solved ones agree to 1e-10
    assert solved >= total // 2 and unique >= solved // 2, (total, solved, unique)
    assert moved <= solved // 50, moved


def test_compiled_glue_reports_a_violated_hard_level_as_numpy_does():
    box = Level(np.eye(2), lower=[-1.0, -1.0], upper=[1.0, 1.0], hard=True, name="box")
    out = Level(np.array([[1.0, 0.0]]), [2.0], hard=True, name="out")
    task = Level(np.array([[0.0, 1.0]]), [0.5], name="task")
    for kernel in ("numba", "numpy"):
        solution = tpqp.solve([task, box, out], "hqp-osqp", kernel=kernel, on_failure="return")
        assert solution.status is Status.INFEASIBLE and solution.failed_level == 2
        assert "hard level violated by 1" in solution.native_status
        np.testing.assert_allclose(solution.ydot, [0.0, 0.0], atol=1e-12)


def test_compiled_glue_closed_forms_and_qp_paths():
    """A conflicting equality level behind a box (its QP), then a free one (closed form)."""
    box = Level(np.eye(3), lower=-np.ones(3), upper=np.ones(3), hard=True, name="box")
    eq = Level(np.array([[1.0, 1.0, 0.0]]), [3.0], name="eq")
    free = Level(np.array([[0.0, 0.0, 1.0]]), [0.25], name="free")
    solution = tpqp.solve([box, eq, free], "hqp-osqp", kernel="numba")
    # the closed form of eq, (1.5, 1.5), leaves the box: its QP ends on the corner
    np.testing.assert_allclose(solution.ydot, [1.0, 1.0, 0.25], atol=1e-12)
    assert solution.extras["paths"][0] == "satisfied"
    assert solution.extras["paths"][1].startswith("qp:osqp")
    assert solution.extras["paths"][2] == "closed-form"
    assert solution.ranks == [0, 1, 1] and solution.qp_calls >= 1
