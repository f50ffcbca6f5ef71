"""The cascade's level QP object and its exact polish (tpqp/kernels/levelqp.py).

Every polished answer is checked against an independent solver (quadprog,
daqp, qpsolvers) and by its own KKT conditions recomputed here; the compiled
twin is checked against the numpy reference.
"""

from __future__ import annotations

import numpy as np
import pytest

import tpqp
from tpqp import Level, ProblemError, Status
from tpqp.backends import hqp_
from tpqp.backends.hqp_ import SOLVER_MODULES, HierarchicalQP, build_level_qp, select_rows
from tpqp.kernels.levelqp import POLISH_ACTIVE_SET, POLISH_EXACT, POLISH_OK, LevelQP, polish_qp
from tpqp.problems import mixed_stack, stack_of_tasks
from tpqp.profiles import get_profile
from tpqp.qp import QPResult

quadprog = pytest.importorskip("quadprog")
daqp = pytest.importorskip("daqp")

INSTALLED = [s for s in SOLVER_MODULES if f"hqp-{s}" in tpqp.available_backends()]
NONE = np.zeros(0)


def random_qp(rng: np.random.Generator, degenerate: bool):
    """A QP ``lo <= C x <= hi`` with a known feasible point, maybe degenerate.

    Degenerate: a rank-deficient cost (``H = A^T A + 1e-10 I``, as the
    cascade's level QPs), repeated and dependent rows, more rows than variables
    tight at the feasible point.
    """
    n = int(rng.integers(1, 14))
    m = int(rng.integers(0, 26))
    A = rng.standard_normal((int(rng.integers(1, n + 1)) if degenerate else n, n))
    H = A.T @ A + (1e-10 if degenerate else 1e-3) * np.eye(n)
    # a least-squares gradient, as the cascade's: f = -A^T b, so that the flat
    # directions of a degenerate H carry no linear cost
    f = -A.T @ (3 * rng.standard_normal(A.shape[0]))
    C = rng.standard_normal((m, n))
    if degenerate and m > 3:
        C[1] = C[0]
        C[2] = C[0] - C[3]
    xf = rng.standard_normal(n)
    lo = C @ xf - rng.uniform(0, 1, m)
    hi = C @ xf + rng.uniform(0, 1, m)
    if degenerate and m > 3:
        tight = rng.random(m) < 0.5  # many rows tight at xf: a degenerate vertex
        lo[tight] = (C @ xf)[tight]
        lo[1], hi[1] = lo[0], hi[0]
    hi[rng.random(m) < 0.3] = np.inf
    lo[rng.random(m) < 0.2] = -np.inf
    return H, f, C, lo, hi, xf


def reference_optimum(H, f, C, lo, hi) -> tuple[float, float]:
    """The optimal cost by independent solvers and its accuracy.

    quadprog and daqp (dual active-set solvers, exact; the lower of their costs,
    both feasible) or, where both give up on a degenerate QP, clarabel through
    qpsolvers (interior point, accurate to about 1e-8).
    """
    costs = []
    upper, lower = np.isfinite(hi), np.isfinite(lo)
    G = np.vstack([-C[upper], C[lower], np.zeros((1, H.shape[0]))])
    b = np.concatenate([-hi[upper], lo[lower], [-1.0]])
    try:
        x = quadprog.solve_qp(H, -f, G.T.copy(), b, 0)[0]
        costs.append(0.5 * x @ H @ x + f @ x)
    except ValueError:  # "constraints are inconsistent" on some degenerate QPs
        pass
    x, _, exitflag, _ = daqp.solve(H, f, C, hi, lo)
    if exitflag == 1:
        x = np.array(x)
        costs.append(0.5 * x @ H @ x + f @ x)
    if costs:
        return min(costs), 1e-8
    import qpsolvers

    x = qpsolvers.solve_qp(
        H, f, -G[:-1], -b[:-1], solver="clarabel", tol_gap_abs=1e-10, tol_gap_rel=1e-10
    )
    return 0.5 * x @ H @ x + f @ x, 1e-6


def kkt_residuals(H, f, C, lo, hi, x):
    """Primal violation and the best dual residual (NNLS on the active rows)."""
    from scipy.optimize import nnls

    Cx = C @ x
    primal = max(0.0, float(np.max(lo - Cx, initial=0.0)), float(np.max(Cx - hi, initial=0.0)))
    scale = 1.0 + np.abs(Cx)
    at_lo = np.isfinite(lo) & (Cx - lo <= 1e-8 * scale)
    at_hi = np.isfinite(hi) & (hi - Cx <= 1e-8 * scale)
    # H x + f = sum mu_i c_i (lower) - sum nu_i c_i (upper), mu, nu >= 0
    A = np.hstack([C[at_lo].T, -C[at_hi].T])
    g = H @ x + f
    if A.shape[1] == 0:
        return primal, float(np.linalg.norm(g))
    _, dual = nnls(A, g)
    return primal, float(dual)


def test_polish_finds_the_optimum_from_perturbed_answers():
    """Answers off by 1e-6 (a solver's tolerance) become the exact optimum."""
    rng = np.random.default_rng(0)
    counted = {"ok": 0, "active set": 0}
    for trial in range(400):
        H, f, C, lo, hi, xf = random_qp(rng, degenerate=trial % 2 == 1)
        reference, accuracy = reference_optimum(H, f, C, lo, hi)
        x, _, exitflag, _ = daqp.solve(H, f, C, hi, lo)
        if exitflag != 1:  # daqp's own failure: start from the feasible point instead
            x = xf
        noisy = np.array(x) + 1e-6 * rng.standard_normal(H.shape[0])
        xp, code, _, _ = polish_qp(H, f, C, lo, hi, noisy, xf, 1e-5, 20, 2000)
        assert code in POLISH_EXACT, (trial, code)
        counted["ok" if code == POLISH_OK else "active set"] += 1
        cost = 0.5 * xp @ H @ xp + f @ xp
        assert cost <= reference + accuracy * (1 + abs(reference)), (trial, cost - reference)
        primal, dual = kkt_residuals(H, f, C, lo, hi, xp)
        assert primal <= 1e-9 * (1 + np.abs(xp).max() * np.abs(C).max(initial=1.0))
        assert dual <= 1e-7 * (1 + np.linalg.norm(H @ xp + f) + np.linalg.norm(f)), (trial, dual)
    assert counted["ok"] > 300  # phase 1 settles on most answers


@pytest.fixture(scope="module")
def qps_10000() -> list[tuple]:
    """The 10,000 QPs of the primal active-set tests, drawn once (seed 1; every
    second one degenerate): ``(H, f, C, lo, hi, xf)``."""
    rng = np.random.default_rng(1)
    return [random_qp(rng, degenerate=trial % 2 == 1) for trial in range(10_000)]


@pytest.fixture(scope="module")
def compiled_10000(qps_10000) -> list[tuple]:
    """The compiled primal active set (phase 2 alone, from the feasible point) on each
    of the 10,000 QPs, solved once for the tests that check it."""
    fast = pytest.importorskip("tpqp.kernels.levelqp_numba").polish_qp
    return [fast(H, f, C, lo, hi, xf, xf, 1e-5, 0, 5000) for H, f, C, lo, hi, xf in qps_10000]


def test_primal_active_set_matches_daqp_and_quadprog_on_10000_qps(qps_10000, compiled_10000):
    """Phase 2 alone (no rounds from a solver's answer) is an exact QP solver."""
    worst = 0.0
    compared = 0
    for trial, ((H, f, C, lo, hi, _), answer) in enumerate(
        zip(qps_10000, compiled_10000, strict=True)
    ):
        xp, code, _, _ = answer
        assert code == POLISH_ACTIVE_SET, (trial, code)
        cost = 0.5 * xp @ H @ xp + f @ xp
        reference, accuracy = reference_optimum(H, f, C, lo, hi)
        gap = (cost - reference) / (1 + abs(reference))
        assert gap <= accuracy, (trial, gap)
        worst = max(worst, gap if accuracy == 1e-8 else 0.0)
        compared += 1
        Cx = C @ xp
        assert (Cx >= lo - 1e-9 * (1 + np.abs(lo))).all()
        assert (Cx <= hi + 1e-9 * (1 + np.abs(hi))).all()
    assert compared == 10_000
    assert worst <= 1e-8, worst


def test_compiled_polish_matches_the_numpy_reference():
    """Same outcome, same point to 1e-10 on well-conditioned QPs; on degenerate ones
    (``H = A^T A + 1e-10 I``: curvature 1e-10 along the null space of ``A``) the
    point is determined only to about ``1e-16 / 1e-10`` along those directions,
    so the two builds' LAPACK round-off moves it there, and the cost (which
    those directions barely change) is compared instead."""
    exact = 0
    fast = pytest.importorskip("tpqp.kernels.levelqp_numba").polish_qp
    rng = np.random.default_rng(2)
    for trial in range(1000):
        degenerate = trial % 2 == 1
        H, f, C, lo, hi, xf = random_qp(rng, degenerate=degenerate)
        x = xf + 0.1 * rng.standard_normal(xf.shape)
        a = polish_qp(H, f, C, lo, hi, x, xf, 1e-5, 20, 2000)
        b = fast(H, f, C, lo, hi, x, xf, 1e-5, 20, 2000)
        # the route may differ (phase 1 settles in one build, phase 2 finishes in
        # the other: a working-set decision at a round-off tie), the answer not
        assert (a[1] in POLISH_EXACT) == (b[1] in POLISH_EXACT), trial
        if not degenerate:
            np.testing.assert_allclose(b[0], a[0], atol=1e-10 * (1 + np.abs(a[0]).max()))
        ca, cb = (0.5 * p @ H @ p + f @ p for p in (a[0], b[0]))
        assert abs(ca - cb) <= 1e-10 * (1 + abs(ca)), (trial, ca - cb)
        exact += a[1] in POLISH_EXACT
    assert exact == 1000


def test_level_qp_is_inspectable_and_solvable_by_qpsolvers():
    qpsolvers = pytest.importorskip("qpsolvers")
    rng = np.random.default_rng(3)
    levels = mixed_stack(rng, levels=3)
    n = levels[0].n
    held = hqp_._Held(n)
    box = select_rows(levels[0], 1e-10)
    assert box is not None
    held.add(box.J, box.lo, box.hi)
    rows = select_rows(levels[1], 1e-10)
    assert rows is not None
    eq = rows.eq
    y, Z = np.zeros(n), np.eye(n)
    qp = build_level_qp(
        1, y, Z, held, rows.J[eq], rows.lo[eq], rows.J[~eq], rows.lo[~eq], rows.hi[~eq],
        None, rows.row_tol, 1e-10,
    )  # fmt: skip
    assert isinstance(qp, LevelQP)
    assert qp.r == n and qp.slack_rows == int((~eq).sum()) and qp.held == n
    # x0 is feasible, and the qpsolvers problem has the same optimum as the polish
    Cx0 = qp.C @ qp.x0
    assert (Cx0 >= qp.lo - 1e-12).all() and (Cx0 <= qp.hi + 1e-12).all()
    solution = qpsolvers.solve_problem(qp.to_qpsolvers(), solver="quadprog")
    xp, code, _, _ = polish_qp(qp.H, qp.f, qp.C, qp.lo, qp.hi, solution.x, qp.x0, 1e-5, 20, 999)
    assert code in POLISH_EXACT
    assert abs(qp.cost(xp) - qp.cost(solution.x)) <= 1e-8 * (1 + abs(qp.cost(xp)))
    # the level's violation at ydot: equality residual and the inequality slack
    ydot = qp.ydot(xp)
    w = qp.slack(xp)
    Ji = rows.J[~eq]
    Jy = Ji @ ydot
    np.testing.assert_allclose(w, Jy - np.clip(Jy, rows.lo[~eq], rows.hi[~eq]), atol=1e-9)


@pytest.mark.parametrize("solver", INSTALLED)
def test_stack_of_tasks_every_solved_answer_is_optimal_at_every_level(solver):
    """Within 1e-6 (relative) of the optimal violation of every level, above or below."""
    levels = stack_of_tasks()
    solution = tpqp.solve(levels, f"hqp-{solver}", on_failure="return")
    if not solution.ok:  # a failure is allowed, reported with its level and status
        assert solution.failed_level is not None and solution.native_status
        return
    certificate = tpqp.certify(levels, solution.ydot, tol=1e-6)
    assert not certificate.failed_levels
    for k in range(len(levels)):
        v, r = certificate.violations[k], certificate.references[k]
        assert abs(v - r) <= 1e-6 * max(1.0, r), (solver, k, v, r)


class _Noisy:
    """A QP solver whose answers are off by ``noise`` (a solver's round-off)."""

    def __init__(self, qp, noise: float, rng: np.random.Generator) -> None:
        self.qp, self.noise, self.rng = qp, noise, rng

    def solve(self, H, f, C, lo, hi, slot=None, time_limit=None):
        result = self.qp.solve(H, f, C, lo, hi, slot=slot, time_limit=time_limit)
        if result.x is None:
            return result
        x = result.x + self.noise * self.rng.standard_normal(result.x.shape)
        return QPResult(x, result.status, result.native)


@pytest.mark.parametrize("polish", [True, False])
def test_round_off_in_a_level_qp_does_not_spoil_the_lower_levels(monkeypatch, polish):
    """Answers off by 1e-6 (DAQP left a row violated by 1.1e-6): polished, the
    violated-vs-held decision cannot flip and every answer stays certified."""
    rng = np.random.default_rng(4)
    original = HierarchicalQP._qp_solver

    def noisy(self, name):
        return _Noisy(original(self, name), 1.2e-6, rng)

    monkeypatch.setattr(HierarchicalQP, "_qp_solver", noisy)
    tol = get_profile("default").certify_tol
    solver = tpqp.Solver("hqp-quadprog", on_failure="return", polish=polish, kernel="numpy")
    bad = solved = 0
    for seed in range(40):
        levels = mixed_stack(np.random.default_rng(100 + seed), levels=5)
        solution = solver.solve(levels)
        if not solution.ok:
            continue
        solved += 1
        bad += not tpqp.certify(levels, solution.ydot, tol=tol).ok
    if polish:  # quadprog itself rejects 1 of these degenerate level QPs (reported)
        assert solved >= 38 and bad == 0
    else:  # the unpolished cascade is spoiled by the same noise on some stacks
        assert bad > 0


def test_qp_time_and_calls_count_every_solver_call(monkeypatch):
    calls = []
    original = HierarchicalQP._run

    def counted(self, state, solver, qp, slot):
        calls.append(solver)
        return original(self, state, solver, qp, slot)

    monkeypatch.setattr(HierarchicalQP, "_run", counted)
    levels = mixed_stack(np.random.default_rng(5), levels=5)
    # the Python cascade (kernel="numba" runs hqp-daqp compiled, without _run)
    solution = tpqp.solve(levels, "hqp-daqp", kernel="numpy")
    assert solution.qp_calls == len(calls) > 0
    assert solution.qp_time > 0.0
    assert solution.qp_time <= solution.solve_time
    assert len(solution.extras["polish"]) >= sum(
        p.startswith("qp:") for p in solution.extras["paths"]
    )
    # equality-only stack: closed forms only, no QP
    calls.clear()
    eq = [Level(np.eye(3)[:2], [1.0, 2.0]), Level(np.ones((1, 3)), [0.5])]
    closed = tpqp.solve(eq, "hqp-daqp")
    assert closed.qp_calls == 0 and closed.qp_time == 0.0 and not calls
    assert closed.extras["paths"] == ["closed-form", "closed-form"]


@pytest.mark.parametrize(
    "options",
    [
        {"solver": 5},
        {"solver": ["daqp", 3]},
        {"weight_by_activation": "no"},
        {"native": 1},
        {"polish": "yes"},
        {"kernel": "c++"},
        {"fallback": 2},
    ],
)
def test_bad_options_raise_problem_error(options):
    levels = [Level(np.eye(2), [1.0, 2.0])]
    with pytest.raises(ProblemError) as error:
        tpqp.solve(levels, "hqp", **options)
    assert next(iter(options)) in str(error.value)


def test_numba_and_numpy_polish_agree_on_random_stacks():
    """The Python cascade over daqp with the compiled and the numpy polish (the whole
    compiled cascade of ``hqp`` is checked in tests/test_kernels_cascade.py)."""
    rng = np.random.default_rng(6)
    # daqp for every level given as a mapping: the Python cascade (a solver name would
    # run the compiled cascade with kernel="numba")
    python = {"solver": {"default": "daqp"}, "fallback": None, "on_failure": "return"}
    numba_solver = tpqp.Solver("hqp", kernel="numba", **python)
    numpy_solver = tpqp.Solver("hqp", kernel="numpy", **python)
    for _ in range(60):
        levels = mixed_stack(rng)
        a, b = numba_solver.solve(levels), numpy_solver.solve(levels)
        assert a.status is b.status
        if a.status is Status.SOLVED:
            np.testing.assert_allclose(a.ydot, b.ydot, atol=1e-10)
            assert a.extras["paths"] == b.extras["paths"]


def level_scaled(levels: list[Level]) -> list[Level]:
    """The same hierarchy with each soft level divided by its largest row norm and each
    hard row by its own norm: the same feasible and optimal sets, in row-norm units."""
    out = []
    for level in levels:
        norms = np.linalg.norm(level.J, axis=1)
        if level.hard:
            s = np.where(norms > 0, norms, 1.0)
        else:
            s = np.full(level.m, norms.max() if norms.max() > 0 else 1.0)
        out.append(
            Level(
                level.J / s[:, None],
                lower=level.lower / s,
                upper=level.upper / s,
                hard=level.hard,
                name=level.name,
            )
        )
    return out


INF = np.inf
#: fuzz reproducers (badly scaled rows)
SCALED_1 = [  # n = 1: absolute QP tolerances against slack costs of 1e-8
    Level(
        np.array([[0.001820394910197578], [-0.00020612355446443214]]),
        lower=[-0.0002664665820639021, 7.995917660860114e-05],
        upper=[-0.0002664665820639021, INF],
        name="r0",
    ),
    Level(
        np.array([[-868.6151266526214], [-4262.116892769745], [47729.31396057529]]),
        lower=[-INF, -2827.1728716455254, -INF],
        upper=[-472.84775484366133, -2827.1728716455254, -23836.213620190778],
        name="r1",
    ),
]


@pytest.mark.parametrize("backend", ["hqp", "hqp-daqp", "hqp-quadprog", "hqp-proxqp"])
def test_badly_scaled_rows_are_solved_in_row_norm_units(backend):
    if backend != "hqp" and backend.split("-", 1)[1] not in INSTALLED:
        pytest.skip("solver not installed")
    solution = tpqp.solve(SCALED_1, backend, on_failure="return")
    assert solution.ok
    certificate = tpqp.certify(level_scaled(SCALED_1), solution.ydot, tol=1e-5)
    assert certificate.ok, certificate.summary()


def test_a_hard_box_of_rows_of_any_norm_holds():
    """``|s_i y_i| <= s_i b_i`` with ``s_i`` in 1e-6..1e6 is the box ``|y_i| <= b_i``."""
    rng = np.random.default_rng(7)
    for _ in range(20):
        n = 6
        s = 10.0 ** rng.uniform(-6, 6, n)
        b = rng.uniform(0.3, 2.0, n)
        box = Level(np.diag(s), lower=-s * b, upper=s * b, hard=True, name="box")
        J = rng.standard_normal((4, n)) * 10.0 ** rng.uniform(-3, 3)
        task = Level(J, J @ rng.uniform(-5, 5, n), name="task")
        for backend in ("hqp", "hqp-quadprog"):
            solution = tpqp.solve([box, task], backend, on_failure="return")
            assert solution.ok
            assert (np.abs(solution.ydot) <= b * (1 + 1e-7)).all(), backend
            certificate = tpqp.certify(level_scaled([box, task]), solution.ydot, tol=1e-5)
            assert certificate.ok, certificate.summary()


def test_primal_active_set_numpy_and_compiled_agree_on_the_10000_qps(qps_10000, compiled_10000):
    """The 10,000 QPs above through both builds: the same outcome; the same point to
    1e-10 where the optimum is unique (``H = A^T A + 1e-3 I``). On the degenerate
    ones (``H = A^T A + 1e-10 I``) both stop where the KKT conditions hold to their
    tolerance, a multiplier of about ``1e-10 ||H x + f||`` that moves the point
    along a direction of curvature 1e-10 and the cost by up to about 1e-8 relative
    (trial 9087: 1e-9, both KKT residuals 2e-11): there the cost is compared to the
    1e-8 the daqp/quadprog comparison above holds."""
    answers = zip(qps_10000, compiled_10000, strict=True)
    for trial, ((H, f, C, lo, hi, xf), b) in enumerate(answers):
        degenerate = trial % 2 == 1
        a = polish_qp(H, f, C, lo, hi, xf, xf, 1e-5, 0, 5000)
        assert a[1] == b[1] == POLISH_ACTIVE_SET, (trial, a[1], b[1])
        ca, cb = (0.5 * p @ H @ p + f @ p for p in (a[0], b[0]))
        if degenerate:
            assert abs(ca - cb) <= 1e-8 * (1 + abs(ca)), (trial, ca - cb)
        else:
            np.testing.assert_allclose(b[0], a[0], atol=1e-10 * (1 + np.abs(a[0]).max()))
            assert abs(ca - cb) <= 1e-10 * (1 + abs(ca)), (trial, ca - cb)


def test_a_row_parallel_to_the_working_set_does_not_block_a_round_off_step(qps_10000):
    """Trial 7015 of the 10,000 QPs: rows 0 and 1 are the same row; a step of 6e-7
    stopped by the copy of a working-set row at zero length swapped the two forever
    (a cycle the numpy build of the previous QR fell into too)."""
    fast = pytest.importorskip("tpqp.kernels.levelqp_numba").polish_qp
    H, f, C, lo, hi, xf = qps_10000[7015]
    assert np.array_equal(C[0], C[1])
    reference, accuracy = reference_optimum(H, f, C, lo, hi)
    for solve in (polish_qp, fast):
        xp, code, _, _ = solve(H, f, C, lo, hi, xf, xf, 1e-5, 0, 5000)
        assert code == POLISH_ACTIVE_SET
        cost = 0.5 * xp @ H @ xp + f @ xp
        assert cost <= reference + accuracy * (1 + abs(reference))


@pytest.mark.parametrize("seed", range(40))
def test_working_set_qr_factors_the_independent_rows(seed):
    """``C_W^T = Q [R; 0]`` (Q orthogonal, R upper triangular) on the rows kept, the
    rank of numpy's SVD, the dependent rows left out; numpy and compiled the same."""
    numba_twin = pytest.importorskip("tpqp.kernels.levelqp_numba")
    from tpqp.kernels import levelqp

    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 12))
    m = int(rng.integers(1, 16))
    C = rng.standard_normal((m, n)) * 10.0 ** rng.uniform(-3, 3, (m, 1))
    if m > 3:
        C[1] = -2.0 * C[0]
        C[3] = C[0] + C[2]
    order = rng.permutation(m)
    c_norm = np.linalg.norm(C, axis=1)
    out = []
    for build in (levelqp, numba_twin._globals):
        qr = build["_working_set_qr"] if isinstance(build, dict) else build._working_set_qr
        side = np.ones(m, dtype=np.int64)
        out.append((*qr(C, order, c_norm, side), side))
    (k, rows, R, V, tau, side), compiled = out
    assert compiled[0] == k and np.array_equal(compiled[1], rows)
    assert np.array_equal(compiled[5], side)
    for got, want in zip(compiled[2:5], (R, V, tau), strict=True):
        np.testing.assert_allclose(got, want, atol=1e-12 * (1 + np.abs(want).max(initial=0.0)))
    # Q from its reflectors, independently of the helpers that apply them
    Q = np.eye(n)
    for j in range(k):
        Q = Q @ (np.eye(n) - tau[j] * np.outer(V[j], V[j]))
    np.testing.assert_allclose(Q.T @ Q, np.eye(n), atol=1e-13)
    scale = np.abs(C).max()
    np.testing.assert_allclose(Q[:, :k] @ np.triu(R[:k, :k]), C[rows].T, atol=1e-12 * scale)
    np.testing.assert_array_equal(np.tril(R[:k, :k], -1), 0.0)
    assert k == np.linalg.matrix_rank(C / c_norm[:, None])
    assert (side[rows] == 1).all() and (side == 0).sum() == m - k
    # Q accumulated from its reflectors, numpy and compiled, against the explicit product
    for build in (levelqp, numba_twin._globals):
        get = build.get if isinstance(build, dict) else lambda name, b=build: getattr(b, name)
        np.testing.assert_allclose(get("_q_matrix")(V, tau, np.int64(k), n), Q, atol=1e-13)


@pytest.mark.parametrize("seed", range(20))
def test_appending_a_row_updates_the_factors_and_the_reduced_hessian(seed):
    """One row appended to ``C_W^T = Q [R; 0]`` and to ``Q2^T H Q2`` by a reflection:
    the factors of the grown working set, and the reduced Hessian recomputed from
    the new ``Q2``; a dependent row is refused; numpy and compiled the same."""
    numba_twin = pytest.importorskip("tpqp.kernels.levelqp_numba")
    from tpqp.kernels import levelqp

    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 12))
    k = int(rng.integers(0, n))
    C = rng.standard_normal((k + 2, n))
    C[k + 1] = C[:k].sum(axis=0) if k else 0.0  # dependent on the first k rows
    A = rng.standard_normal((n, n))
    H = A.T @ A + 1e-3 * np.eye(n)
    c_norm = np.linalg.norm(C, axis=1)
    results = []
    for build in (levelqp, numba_twin._globals):
        get = build.get if isinstance(build, dict) else lambda name, b=build: getattr(b, name)
        side = np.ones(k + 2, dtype=np.int64)
        kk, rows_k, R, V, tau = get("_working_set_qr")(C[:k], np.arange(k), c_norm, side)
        assert kk == k
        Q = get("_q_matrix")(V, tau, np.int64(k), n)
        Hr = Q[:, k:].T @ H @ Q[:, k:]
        rows = np.zeros(n, dtype=np.int64)
        rows[:k] = rows_k
        if k:
            refused, _, _ = get("_append_row")(C[k + 1], k + 1, c_norm, Q.copy(), R, rows, k)
            assert not refused
        ok, w, t = get("_append_row")(C[k], k, c_norm, Q, R, rows, k)
        assert ok
        get("_reflect_symmetric")(Hr, w, t)
        results.append((Q, R, Hr[1:, 1:], rows))
    (Q, R, Hr, rows), compiled = results
    for got, want in zip(compiled, (Q, R, Hr, rows), strict=True):
        np.testing.assert_allclose(got, want, atol=1e-12 * (1 + np.abs(want).max(initial=0.0)))
    np.testing.assert_allclose(Q.T @ Q, np.eye(n), atol=1e-13)
    np.testing.assert_allclose(
        Q[:, : k + 1] @ np.triu(R[: k + 1, : k + 1]), C[: k + 1].T, atol=1e-12
    )
    np.testing.assert_allclose(
        Hr, Q[:, k + 1 :].T @ H @ Q[:, k + 1 :], atol=1e-12 * np.abs(H).max()
    )
    assert list(rows[: k + 1]) == list(range(k + 1))


@pytest.mark.parametrize("seed", range(20))
def test_dropping_a_row_updates_the_factors_and_the_reduced_hessian(seed):
    """One row removed from ``C_W^T = Q [R; 0]`` by Givens rotations: the factors
    of the other rows (in their order), ``Q`` orthogonal, and the reduced Hessian
    of the grown ``Q2`` as recomputed from it; numpy and compiled the same."""
    numba_twin = pytest.importorskip("tpqp.kernels.levelqp_numba")
    from tpqp.kernels import levelqp

    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 12))
    k = int(rng.integers(1, n + 1))
    j = int(rng.integers(0, k))
    C = rng.standard_normal((k, n))
    A = rng.standard_normal((n, n))
    H = A.T @ A + 1e-3 * np.eye(n)
    c_norm = np.linalg.norm(C, axis=1)
    results = []
    for build in (levelqp, numba_twin._globals):
        get = build.get if isinstance(build, dict) else lambda name, b=build: getattr(b, name)
        side = np.ones(k, dtype=np.int64)
        kk, rows_k, R, V, tau = get("_working_set_qr")(C, np.arange(k), c_norm, side)
        assert kk == k
        Q = get("_q_matrix")(V, tau, np.int64(k), n)
        Hr = np.ascontiguousarray(Q[:, k:].T @ H @ Q[:, k:])
        rows = np.zeros(n, dtype=np.int64)
        rows[:k] = rows_k
        Hr = get("_drop_row")(j, H, Q, R, rows, k, Hr)
        results.append((Q, R, Hr, rows))
    (Q, R, Hr, rows), compiled = results
    for got, want in zip(compiled, (Q, R, Hr, rows), strict=True):
        np.testing.assert_allclose(got, want, atol=1e-12 * (1 + np.abs(want).max(initial=0.0)))
    kept = [i for i in range(k) if i != j]
    assert list(rows[: k - 1]) == kept
    np.testing.assert_allclose(Q.T @ Q, np.eye(n), atol=1e-13)
    np.testing.assert_array_equal(np.tril(R[: k - 1, : k - 1], -1), 0.0)
    np.testing.assert_allclose(Q[:, : k - 1] @ R[: k - 1, : k - 1], C[kept].T, atol=1e-12)
    np.testing.assert_allclose(
        Hr, Q[:, k - 1 :].T @ H @ Q[:, k - 1 :], atol=1e-12 * np.abs(H).max()
    )


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
def test_a_solver_point_past_a_row_may_be_cheaper_by_the_lagrangian_bound(kernel):
    """Closed form: ``min 1/2 h x^2 + g x`` s.t. ``x <= 0`` with ``g = -1e6``: ``x* = 0``,
    multiplier ``1e6``. A solver's point ``1e-14`` past the row is cheaper than the
    optimum by ``1e-8`` (more than the cost tolerance, ``1e-9``), which the
    Lagrangian bound allows exactly (``1e6 * 1e-14``): the polish must return
    the optimum, not reject it as "polished cost larger" (it did, which made the
    Python cascade end ``INACCURATE`` on a degenerate fuzz stack, quadprog's
    answer 1e-14 past an ill-conditioned vertex).
    """
    if kernel == "numba":
        from tpqp.kernels.levelqp_numba import polish_qp as polish
    else:
        polish = polish_qp
    H, f = np.array([[1e-10]]), np.array([-1e6])
    C, lo, hi = np.ones((1, 1)), np.array([-np.inf]), np.array([0.0])
    past = np.array([1e-14])
    x, code, _used, _active = polish(H, f, C, lo, hi, past, np.array([-1.0]), 1e-9, 8, 60)
    assert int(code) in POLISH_EXACT
    assert abs(x[0]) <= 1e-15


@pytest.mark.parametrize("seed", range(20))
def test_the_triangular_solves_and_reflections_of_the_polish(seed):
    """The helpers the compiled twin writes as loops (substitutions, ``Q^T g`` from the
    reflectors, row norms, the largest change) against explicit products: the
    residual of each solve, ``Q`` multiplied out from its reflectors; numpy and
    compiled alike. A matrix that is not positive definite has no Cholesky factor."""
    numba_twin = pytest.importorskip("tpqp.kernels.levelqp_numba")
    from tpqp.kernels import levelqp

    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(1, 14))
    k = int(rng.integers(0, n + 1))
    C = rng.standard_normal((k, n))
    side = np.ones(k, dtype=np.int64)
    c_norm = np.linalg.norm(C, axis=1)
    kq, rows, R, V, tau = levelqp._working_set_qr(C, np.arange(k), c_norm, side)
    assert kq == k  # random rows: independent
    Q = np.eye(n)
    for j in range(k):
        Q = Q @ (np.eye(n) - tau[j] * np.outer(V[j], V[j]))
    B = rng.standard_normal((n, n))
    A = B @ B.T + 0.1 * np.eye(n)
    L = np.linalg.cholesky(A)
    b, g = rng.standard_normal(k), rng.standard_normal(n)
    Rk = np.triu(R[:k, :k])
    for build in (levelqp, numba_twin._globals):
        get = build.get if isinstance(build, dict) else lambda name, b=build: getattr(b, name)
        y = get("_r_solve")(R, np.int64(k), b)
        np.testing.assert_allclose(Rk @ y, b, atol=1e-10 * (1 + np.abs(b).max(initial=0)))
        y = get("_rt_solve")(R, np.int64(k), b)
        np.testing.assert_allclose(Rk.T @ y, b, atol=1e-10 * (1 + np.abs(b).max(initial=0)))
        u = get("_cholesky_solve")(L, g)
        np.testing.assert_allclose(A @ u, g, atol=1e-10 * (1 + np.abs(g).max()))
        factor, definite = get("_cholesky")(A)
        assert definite
        np.testing.assert_allclose(factor @ factor.T, A, atol=1e-12 * np.abs(A).max())
        assert not get("_cholesky")(A - 2 * np.linalg.eigvalsh(A).max() * np.eye(n))[1]
        np.testing.assert_allclose(
            get("_qt_times")(V, tau, np.int64(k), g), (Q.T @ g)[:k], atol=1e-13 * np.abs(g).max()
        )
        np.testing.assert_allclose(get("_row_norms")(C), c_norm, rtol=1e-14)
        step, size = get("_change")(g, b[:1].repeat(n) if k else np.zeros(n))
        assert step == np.abs(g - (b[:1].repeat(n) if k else 0.0)).max()
        assert size == np.abs(g).max()


def test_the_compiled_round_certificate_decides_as_the_numpy_one():
    """The rounds' KKT certificate (written as loops in the compiled twin) on 3000
    points built around a known answer: working rows on their bounds with
    multipliers of a known sign, the other rows inside or outside their bounds,
    exact or perturbed by 100 times a tolerance. Both kernels decide the same, and
    as the construction says."""
    numba_twin = pytest.importorskip("tpqp.kernels.levelqp_numba")
    from tpqp.kernels import levelqp

    rng = np.random.default_rng(7)
    decided = {True: 0, False: 0}
    for _ in range(3000):
        n = int(rng.integers(1, 10))
        m = int(rng.integers(0, 12))
        k = int(rng.integers(0, min(m, n) + 1))
        C = rng.standard_normal((m, n))
        x = rng.standard_normal(n)
        B = rng.standard_normal((n, n))
        H = B @ B.T + np.eye(n)
        c_norm = np.linalg.norm(C, axis=1)
        Cx = C @ x
        side = np.zeros(m, dtype=np.int64)
        side[:k] = rng.choice([-1, 1], k)
        lo, hi = Cx - rng.uniform(0.1, 1, m), Cx + rng.uniform(0.1, 1, m)
        lo[:k] = np.where(side[:k] < 0, Cx[:k], lo[:k])
        hi[:k] = np.where(side[:k] > 0, Cx[:k], hi[:k])
        # multipliers of the right sign: H x + g = C_W^T lam, lam <= 0 at an upper bound
        lam = -side[:k] * rng.uniform(0.1, 1, k)
        g = C[:k].T @ lam - H @ x
        Qf, Rf = np.linalg.qr(C[:k].T, mode="complete") if k else (np.eye(n), np.zeros((n, 0)))
        expected = True
        case = rng.integers(0, 4)
        if case == 1 and k:  # one multiplier of the wrong sign (the rows are independent)
            j = rng.integers(0, k)
            g -= 2 * lam[j] * C[j]
            expected = False
        elif case == 2 and m > k:  # an inactive row violated
            i = rng.integers(k, m)
            hi[i] = Cx[i] - 0.05
            lo[i] = min(lo[i], hi[i] - 0.1)
            expected = False
        elif case == 3 and n > k:  # stationarity off by 100 tolerances, outside span(C_W^T)
            q = Qf[:, k] / np.abs(Qf[:, k]).max()
            g += 1e-8 * (1 + np.abs(H @ x).max() + np.abs(g).max()) * q
            expected = False
        rows = np.arange(k, dtype=np.int64)
        Q1t = np.ascontiguousarray(Qf[:, :k].T)
        Rk = np.ascontiguousarray(Rf[:k, :k])
        args = (H, g, C, lo, hi, x, side, rows, Q1t, Rk, c_norm)
        a = levelqp._round_certified(*args)
        b = numba_twin._globals["_round_certified"](*args)
        assert a == b
        assert a == expected
        decided[bool(a)] += 1
    assert min(decided.values()) > 500, decided
