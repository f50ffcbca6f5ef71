"""The QP layer (tpqp.qp): the solver table, every adapter, statuses, time limits.

Answers are checked against closed forms (projections onto an orthogonal
polytope), statuses against the solvers' own enums, and each defect fixed in
the layer has its minimal reproducer here.
"""

from __future__ import annotations

import importlib
import io
import sys
import threading
import time

import numpy as np
import pytest

import tpqp
from tpqp import Level, Status
from tpqp._util import module_available
from tpqp.problems import mixed_stack
from tpqp.profiles import Profile
from tpqp.qp import EXACT_SOLVERS, SOLVER_MODULES, SOLVERS, QPSolver
from tpqp.qp.quiet import quiet_stdout

INSTALLED = [name for name, facts in SOLVERS.items() if module_available(facts.module)]
#: (solver, native) pairs: the native path where the table names one, and qpsolvers
PATHS = [(s, True) for s in INSTALLED] + [
    (s, False) for s in INSTALLED if SOLVERS[s].native is not None
]
#: answer tolerance of each solver at the default profile (tol 1e-7): the
#: interior-point solvers stop at a duality gap of 1e-7, which leaves x about
#: its square root... in practice 3e-6 on these projections
ACCURACY = {
    "daqp": 1e-9,
    "quadprog": 1e-9,
    "osqp": 1e-5,
    "scs": 1e-4,
    "clarabel": 1e-5,
    "cvxpy": 1e-5,
}


def projection_qp(rng, n, m):
    """``min 1/2 ||x - c||^2`` s.t. ``lo <= Q x <= hi``, rows of ``Q`` orthonormal.

    With ``y = Q x`` the problem separates: ``y = clip(Q c, lo, hi)``, and the
    part of ``c`` orthogonal to the rows is kept.
    """
    Q = np.linalg.qr(rng.standard_normal((n, n)))[0][:m]
    c = rng.standard_normal(n) * 2.0
    lo = rng.uniform(-1.0, 0.0, m)
    hi = lo + rng.uniform(0.0, 1.5, m)
    lo[rng.uniform(size=m) < 0.2] = -np.inf
    hi[rng.uniform(size=m) < 0.2] = np.inf
    Qc = Q @ c
    expected = c + Q.T @ (np.clip(Qc, lo, hi) - Qc)
    return np.eye(n), -c, Q, lo, hi, expected


def test_table_has_the_facts_of_every_solver():
    assert SOLVER_MODULES == {
        "osqp": ("osqp", "osqp"),
        "proxqp": ("proxsuite", "proxqp"),
        "clarabel": ("clarabel", "clarabel"),
        "daqp": ("daqp", "daqp"),
        "quadprog": ("quadprog", "quadprog"),
        "highs": ("highspy", "highs"),
        "piqp": ("piqp", "piqp"),
        "scs": ("scs", "scs"),
        "cvxpy": ("cvxpy", "cvxpy"),
    }
    assert set(EXACT_SOLVERS) == {"daqp", "quadprog"}
    for facts in SOLVERS.values():
        for module in filter(None, (facts.native, facts.generic)):
            adapter = importlib.import_module(f"tpqp.qp.{module}").ADAPTER
            assert issubclass(adapter, tpqp.qp.base.Adapter)
        assert facts.quiet in ("settings", "python-stdout")
        settings = facts.settings(tpqp.profiles.get_profile("default"))
        if "limit" not in facts.time_limit.split()[0] and facts.time_limit.split()[0] != "none":
            raise AssertionError(f"{facts.name}: time limit {facts.time_limit!r}")
        if facts.time_limit.startswith("time_limit"):
            key = facts.time_limit.split()[0]
            assert settings[key] == 1.0, facts.name


@pytest.mark.parametrize(("solver", "native"), PATHS)
def test_every_path_solves_projections_exactly(solver, native):
    rng = np.random.default_rng(3)
    qp = QPSolver(solver, "default", native=native)
    assert qp.native is (native and SOLVERS[solver].native is not None)
    tol = ACCURACY.get(solver, 1e-6)
    for trial in range(8):
        n = int(rng.integers(2, 8))
        m = int(rng.integers(1, n + 1))
        H, f, C, lo, hi, expected = projection_qp(rng, n, m)
        start = time.perf_counter()
        result = qp.solve(H, f, C, lo, hi, slot=trial % 2)
        wall = time.perf_counter() - start
        assert result.status is Status.SOLVED, (solver, native, result.native)
        assert np.abs(result.x - expected).max() <= tol, (solver, native)
        assert 0.0 < result.time <= wall  # the native call is part of the call


@pytest.mark.parametrize(("solver", "native"), PATHS)
def test_no_constraint_rows(solver, native):
    """quadprog raised IndexError inside tpqp's call when no row was left."""
    rng = np.random.default_rng(4)
    n = 4
    A = rng.standard_normal((n, n))
    H = A @ A.T + np.eye(n)
    f = rng.standard_normal(n)
    expected = -np.linalg.solve(H, f)
    qp = QPSolver(solver, "default", native=native)
    tol = 1e3 * ACCURACY.get(solver, 1e-6)
    for C, lo, hi in (
        (np.zeros((0, n)), np.zeros(0), np.zeros(0)),
        (np.ones((2, n)), np.full(2, -np.inf), np.full(2, np.inf)),  # rows, no bound
    ):
        result = qp.solve(H, f, C, lo, hi)
        assert result.status is Status.SOLVED, (solver, result.native)
        assert np.abs(result.x - expected).max() <= tol * (1 + np.abs(expected).max())


@pytest.mark.skipif(not module_available("quadprog"), reason="quadprog not installed")
def test_quadprog_false_no_solution_is_retried():
    """hqp-quadprog called stack_of_tasks(3) infeasible at level 2 (quadprog's own verdict).

    The level QPs hold box rows that are tight and parallel at the optimum;
    quadprog's infeasibility test fires on their round-off. The answer must
    now be the cascade's answer over another exact QP solver (DAQP's dual
    active set; ``daqp-hier`` is no reference here: it minimizes row-scaled
    violations, a different optimum on these stacks).
    """
    from tpqp.problems import stack_of_tasks

    for seed in (3, 5, 11):
        levels = stack_of_tasks(seed)
        solution = tpqp.solve(levels, "hqp-quadprog", kernel="numpy")
        assert solution.status is Status.SOLVED, (seed, solution.failed_level)
        reference = tpqp.solve(levels, "hqp-daqp", kernel="numpy").ydot
        assert np.abs(solution.ydot - reference).max() <= 1e-8 * (1 + np.abs(reference).max())
    # an infeasible QP stays infeasible after the retry: x >= 1 and x <= 0
    result = QPSolver("quadprog").solve(
        np.eye(1), np.zeros(1), np.ones((2, 1)), np.array([1.0, -np.inf]),
        np.array([np.inf, 0.0]),
    )  # fmt: skip
    assert result.status is not Status.SOLVED


def test_weighted_quadprog_solves_equality_only_stacks():
    """weighted-quadprog failed on every equality-only stack (IndexError in tpqp's call).

    Closed form: ``(sum_k beta_k J_k^T J_k + eps I) ydot = sum_k beta_k J_k^T b_k``
    with bare geometric weights ``beta_k = 10^-k`` and ``eps = 1e-6 * min_k beta_k``.
    """
    rng = np.random.default_rng(5)
    for _ in range(5):
        levels = [Level(rng.standard_normal((2, 4)), rng.standard_normal(2)) for _ in range(2)]
        solution = tpqp.solve(
            levels, "weighted-quadprog", weight_ratio=10.0, scale_levels=False,
            regularization=1e-6,
        )  # fmt: skip
        M = 1e-7 * np.eye(4)
        r = np.zeros(4)
        for k, level in enumerate(levels):
            M += 10.0**-k * level.J.T @ level.J
            r += 10.0**-k * level.J.T @ level.xdot
        np.testing.assert_allclose(solution.ydot, np.linalg.solve(M, r), atol=1e-9)


@pytest.mark.parametrize(("solver", "native"), PATHS)
def test_infeasible_qp_is_infeasible(solver, native):
    """``x_0 >= 1`` and ``x_0 <= 0``: every path says infeasible, in its own words."""
    C = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    lo, hi = np.array([1.0, -np.inf]), np.array([np.inf, 0.0])
    qp = QPSolver(solver, "default", native=native)
    result = qp.solve(np.eye(3), np.zeros(3), C, lo, hi)
    if not native and SOLVERS[solver].qpsolvers_status is None:
        # qpsolvers keeps no status for this solver: said so, never guessed
        assert result.status is Status.FAILED and "does not report" in result.native
        return
    assert result.status is Status.INFEASIBLE, (solver, native, result.native)
    assert "infeasible" in result.native or "inconsistent" in result.native


def _native_statuses(solver):
    """Every status the installed solver's enum defines, as the table keys it."""
    if solver == "osqp":
        from osqp import SolverStatus

        return [member.value for member in SolverStatus]
    if solver == "proxqp":
        import proxsuite

        enum = proxsuite.proxqp.QPSolverOutput

        return [name for name in dir(enum) if name.startswith("PROXQP_")]
    if solver == "clarabel":
        from clarabel import SolverStatus

        return [name for name in dir(SolverStatus) if name[0].isupper()]
    if solver == "highs":
        from highspy import HighsModelStatus

        return [name for name in dir(HighsModelStatus) if name.startswith("k")]
    if solver == "piqp":
        import piqp

        return [name for name in dir(piqp) if name.startswith("PIQP_")]
    raise AssertionError(solver)


@pytest.mark.parametrize(
    "solver", [s for s in ("osqp", "proxqp", "clarabel", "highs", "piqp") if s in INSTALLED]
)
def test_every_native_status_is_in_the_table(solver):
    statuses = _native_statuses(solver)
    assert len(statuses) >= 5
    for code in statuses:
        assert code in SOLVERS[solver].statuses, (solver, code)


def test_highs_status_is_read_not_guessed():
    """HiGHS failures were all labelled "no native status reported"."""
    if "highs" not in INSTALLED:
        pytest.skip("highspy not installed")
    C = np.array([[1.0, 1.0], [1.0, 1.0]])
    result = QPSolver("highs").solve(
        np.eye(2), np.zeros(2), C, np.array([1.0, -np.inf]), np.array([np.inf, -1.0])
    )
    assert result.status is Status.INFEASIBLE and result.native == "infeasible"
    # the time limit counts per call: HiGHS's clock runs across calls of one object
    qp = QPSolver("highs", Profile("tight", 1e-7, 1e-5, 10000, time_limit=0.05))
    rng = np.random.default_rng(0)
    for _ in range(40):
        H, f, C, lo, hi, expected = projection_qp(rng, 6, 4)
        result = qp.solve(H, f, C, lo, hi)
        assert result.status is Status.SOLVED, result.native


#: what each solver reports when the time limit given to one call stops it
TIME_LIMITED = {
    "osqp": Status.TIME_LIMIT,
    "clarabel": Status.TIME_LIMIT,
    "highs": Status.TIME_LIMIT,
    "daqp": Status.TIME_LIMIT,
    "proxqp": Status.TIME_LIMIT,
    "scs": Status.INACCURATE,  # SCS: "solved inaccurate (iteration or time limit reached)"
    "cvxpy": Status.MAX_ITER,  # cvxpy: "user_limit", iteration or time limit
}


@pytest.mark.parametrize("solver", [s for s in TIME_LIMITED if s in INSTALLED])
def test_time_limit_of_one_call_reaches_the_solver(solver):
    """The limit given to a call, not the profile's (1 s here), stops the native solver."""
    rng = np.random.default_rng(6)
    n = 120
    A = rng.standard_normal((n, n))
    H = A @ A.T / n + 1e-3 * np.eye(n)
    C = rng.standard_normal((n, n))
    lo, hi = -np.abs(rng.standard_normal(n)), np.abs(rng.standard_normal(n))
    f = rng.standard_normal(n) * 10
    qp = QPSolver(solver, Profile("precise", 1e-10, 1e-8, 10**6, time_limit=1.0))
    result = qp.solve(H, f, C, lo, hi, time_limit=1e-6)
    assert result.status is TIME_LIMITED[solver], (solver, result.native)
    assert "time" in result.native or "limit" in result.native, result.native


@pytest.mark.parametrize("solver", INSTALLED)
def test_no_time_left_calls_no_solver(solver, monkeypatch):
    qp = QPSolver(solver)

    def called(*args):
        raise AssertionError("the native solver was called with no time left")

    monkeypatch.setattr(qp, "_solve", called)
    for left in (0.0, -1.0):
        result = qp.solve(
            np.eye(2), np.zeros(2), np.eye(2), -np.ones(2), np.ones(2), time_limit=left
        )
        assert result.status is Status.TIME_LIMIT and result.x is None, result


def _qp_stack() -> list[Level]:
    """A hard box (satisfied at 0), then a level of inequalities 0 does not meet (a QP)."""
    return [
        Level(np.eye(4), lower=-np.ones(4), upper=np.ones(4), hard=True, name="box"),
        Level([[1.0, 1.0, 0.0, 0.0], [0.0, 1.0, 1.0, 0.0]], lower=[3.0, 0.5], upper=[4.0, 1.0]),
        Level(np.eye(4)[2:], [0.3, -0.2], name="posture"),
        tpqp.minimum_velocity_level(4),
    ]


@pytest.mark.parametrize("backend", [b for b in tpqp.available_backends() if b.startswith("hqp")])
def test_spent_time_limit_fails_the_level_that_needs_a_qp(backend):
    """The profile's time limit bounds the whole solve: with none left, the level
    that needs the first QP fails with TIME_LIMIT, named in the status and the error."""
    instant = Profile("instant", 1e-7, 1e-5, 10000, time_limit=1e-9)
    levels = _qp_stack()
    solution = tpqp.solve(levels, backend, profile=instant, on_failure="return")
    assert solution.status is Status.TIME_LIMIT, (backend, solution.status, solution.native_status)
    assert solution.failed_level == 1 and solution.partial
    assert "level 1" in solution.native_status and "per solve" in solution.native_status
    np.testing.assert_array_equal(solution.ydot, np.zeros(4))  # level 0 held at 0
    with pytest.raises(tpqp.SolverFailed, match="time_limit") as info:
        tpqp.solve(levels, backend, profile=instant)
    assert info.value.level == 1


@pytest.mark.parametrize("backend", ["hqp-osqp", "hqp-clarabel", "weighted-osqp"])
def test_every_qp_of_a_solve_gets_the_time_left(backend, monkeypatch):
    """One deadline per solve: each QP call is given what is left of the profile's limit."""
    if backend not in tpqp.available_backends():
        pytest.skip(f"{backend} not installed")
    given: list[float] = []
    original = QPSolver.solve

    def recording(self, H, f, C, lo, hi, slot=None, time_limit=None):
        given.append(time_limit)
        return original(self, H, f, C, lo, hi, slot, time_limit)

    monkeypatch.setattr(QPSolver, "solve", recording)
    profile = Profile("timed", 1e-7, 1e-5, 10000, time_limit=30.0)
    solver = tpqp.Solver(backend, profile=profile)
    for _ in range(2):  # the second solve starts a new deadline
        given.clear()
        solution = solver.solve(_qp_stack())
        assert solution.ok
        assert given and all(t is not None and 0.0 < t <= 30.0 for t in given), given
        assert all(b < a for a, b in zip(given, given[1:], strict=False)), given
        assert 30.0 - given[-1] <= solution.solve_time


def test_proxqp_time_limit_stops_its_iterations(monkeypatch):
    """proxsuite has no time limit: tpqp checks the clock between chunks of iterations."""
    if "proxqp" not in INSTALLED:
        pytest.skip("proxsuite not installed")
    import tpqp.qp.proxqp_ as proxqp_

    monkeypatch.setattr(proxqp_, "CHUNK", 1)
    monkeypatch.setattr(proxqp_, "FIRST", 1)
    rng = np.random.default_rng(7)
    n = 30
    A = rng.standard_normal((n, n))
    H = A @ A.T / n + 1e-3 * np.eye(n)
    C = rng.standard_normal((n, n))
    lo, hi = -np.abs(rng.standard_normal(n)), np.abs(rng.standard_normal(n))
    profile = Profile("instant", 1e-12, 1e-8, 10**6, time_limit=1e-9)
    result = QPSolver("proxqp", profile).solve(H, rng.standard_normal(n) * 10, C, lo, hi)
    assert result.status is Status.TIME_LIMIT
    done = int(result.native.split("after ")[1].split()[0])
    assert "time limit" in result.native and done < 10**6
    # with time to spare, the chunks continue to the answer (quadprog's, exact)
    f = rng.standard_normal(n)
    monkeypatch.setattr(proxqp_, "CHUNK", 3)
    chunked = QPSolver("proxqp", "high_accuracy").solve(H, f, C, lo, hi)
    reference = QPSolver("quadprog").solve(H, f, C, lo, hi)
    assert chunked.status is Status.SOLVED and reference.status is Status.SOLVED
    assert np.abs(chunked.x - reference.x).max() <= 1e-6


def test_silencing_is_thread_safe_and_stdout_survives(capsys):
    """Two threads solving with osqp left the process's stdout on /dev/null for good."""
    if "osqp" not in INSTALLED:
        pytest.skip("osqp not installed")
    before = sys.stdout
    errors = []

    def work(seed):
        rng = np.random.default_rng(seed)
        qp = QPSolver("osqp")
        for _ in range(30):
            H, f, C, lo, hi, expected = projection_qp(rng, 4, 2)
            result = qp.solve(H, f, C, lo, hi)
            if result.status is not Status.SOLVED:
                errors.append(result.native)

    threads = [threading.Thread(target=work, args=(seed,)) for seed in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert not errors
    assert sys.stdout is before
    print("still here")
    out = capsys.readouterr().out
    assert "still here" in out and "Polishing" not in out


def test_quiet_section_drops_only_its_own_thread():
    sink = io.StringIO()
    saved, sys.stdout = sys.stdout, sink
    try:
        inside, release = threading.Event(), threading.Event()

        def quiet_worker():
            with quiet_stdout():
                print("dropped")
                inside.set()
                release.wait(5)
                print("dropped too")

        worker = threading.Thread(target=quiet_worker)
        worker.start()
        inside.wait(5)
        print("kept")  # another thread, while the worker is silenced
        release.set()
        worker.join()
        assert sys.stdout is sink
    finally:
        sys.stdout = saved
    assert sink.getvalue() == "kept\n"


def test_solver_errors_never_escape_and_non_finite_is_not_solved():
    not_convex = np.diag([1.0, -1.0])
    result = QPSolver("quadprog").solve(
        not_convex, np.zeros(2), np.eye(2), -np.ones(2), np.ones(2)
    )
    assert result.status is Status.FAILED and result.x is None
    assert result.native == "matrix G is not positive definite"
    bad = QPSolver("quadprog").solve(
        np.eye(2), np.array([np.nan, 0.0]), np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    )
    assert bad.status is not Status.SOLVED


# --- daqp-hier ---------------------------------------------------------------


def test_daqp_hier_drops_zero_rows():
    """A zero row with a non-zero target is a constant violation, not infeasibility."""
    rng = np.random.default_rng(8)
    for _ in range(20):
        n = 5
        J = rng.standard_normal((3, n))
        target = rng.standard_normal(3)
        J0 = np.vstack([J, np.zeros((1, n))])
        levels = [
            Level(J0, np.r_[target, 2.0], name="with a zero row"),
            Level(rng.standard_normal((2, n)), rng.standard_normal(2)),
        ]
        without = [Level(J, target), levels[1]]
        solution = tpqp.solve(levels, "daqp-hier")
        assert solution.ok and solution.extras["dropped_rows"] == [(0, 3)]
        reference = tpqp.solve(without, "hqp-quadprog").ydot
        np.testing.assert_allclose(solution.ydot, reference, atol=1e-6)
        assert solution.qp_calls == 1 and 0.0 < solution.qp_time <= solution.solve_time
    # in a hard level the same row cannot hold: infeasible, said so
    hard = [Level(np.vstack([np.eye(2), np.zeros((1, 2))]), [0.0, 0.0, 1.0], hard=True)]
    solution = tpqp.solve(hard, "daqp-hier", on_failure="return")
    assert solution.status is Status.INFEASIBLE and "hard level" in solution.native_status
    alone = tpqp.solve(hard, "daqp-hier", fallback=None, on_failure="return")
    assert alone.status is Status.INFEASIBLE and "hard level 0" in alone.native_status


def test_daqp_hier_huge_entries_scale_out():
    """Entries near 1e160 overflowed the norms: the answer must equal the unscaled one."""
    rng = np.random.default_rng(9)
    from tpqp.backends.daqp_hier_ import row_norms

    J = rng.standard_normal((4, 3))
    np.testing.assert_allclose(row_norms(J * 1e160), np.linalg.norm(J, axis=1) * 1e160)
    for _ in range(10):
        n = 4
        levels = [Level(rng.standard_normal((2, n)), rng.standard_normal(2)) for _ in range(3)]
        scaled = [Level(lv.J * 1e160, lv.xdot * 1e160) for lv in levels]
        for raw in (False, True):
            a = tpqp.solve(levels, "daqp-hier", raw_violations=raw)
            b = tpqp.solve(scaled, "daqp-hier", raw_violations=raw)
            assert a.ok and b.ok
            np.testing.assert_allclose(b.ydot, a.ydot, rtol=1e-6, atol=1e-9)


def test_daqp_hier_raw_violations_closed_form():
    """rows x = 1 and 10 x = 0 in one level: raw least squares gives 1/101, normalized 1/2."""
    J = np.array([[1.0, 0.0], [10.0, 0.0]])
    levels = [Level(J, [1.0, 0.0])]
    normalized = tpqp.solve(levels, "daqp-hier").ydot
    raw = tpqp.solve(levels, "daqp-hier", raw_violations=True).ydot
    assert normalized[0] == pytest.approx(0.5, abs=1e-6)
    assert raw[0] == pytest.approx(1.0 / 101.0, abs=1e-8)
    with pytest.raises(tpqp.ProblemError, match="raw_violations"):
        tpqp.Solver("daqp-hier", raw_violations="yes")
    with pytest.raises(tpqp.ProblemError, match="fallback"):
        tpqp.Solver("daqp-hier", fallback="daqp-hier")


def test_daqp_hier_raw_violations_match_the_cascade():
    """With equal soft weights DAQP's hierarchy is the cascade's lexicographic optimum."""
    rng = np.random.default_rng(10)
    solver = tpqp.Solver("daqp-hier", raw_violations=True, on_failure="return")
    agree = fell_back = 0
    for _ in range(60):
        levels = mixed_stack(rng)
        solution = solver.solve(levels)
        assert solution.ok, solution.native_status
        fell_back += "fallback" in solution.extras
        reference = tpqp.solve(levels, "hqp-quadprog")
        certificate = tpqp.certify(levels, solution.ydot, tol=1e-5)
        assert certificate.ok, certificate
        ours, theirs = (
            tpqp.violations(levels, solution.ydot),
            tpqp.violations(levels, reference.ydot),
        )
        assert np.abs(ours - theirs).max() <= 1e-5 * (1 + theirs.max())
        agree += 1
    assert agree == 60 and fell_back < 60


def test_daqp_hier_rows_parallel_to_a_higher_equality_row():
    """Fuzz reproducer: DAQP answered 0.92 worse than optimal, with a success flag.

    Rows 1 and 2 of c1 are multiples of c0's equality row 2: the stack goes to
    the cascade (row-normalized in the normalized mode, so the objective is
    DAQP's), or, with no fallback, is reported as not to be trusted.
    """
    inf = np.inf
    c0 = np.array(
        [
            [0.2912777916582579, -0.9119274338497579, -0.1785102557851286, 0.16644018198854868],
            [-1.0038538860085409, 0.18664952271150467, -0.4496335149215727, -0.45319462998489546],
            [1.5454266252169133, -0.15057955672282125, 0.3892291451757625, -0.30938637081479975],
        ]
    )
    c1 = np.array(
        [
            [-1.6365492991978672, 0.3042884525791739, -0.7330224288582501, -0.738827995228488],
            [-1.4629676464223786, 0.27201390237462014, -0.65527393403131, -0.6604637292748622],
            [0.5213385714765458, -1.6321977138967592, -0.31950352690849687, 0.29790011184927995],
        ]
    )
    c2 = np.array([[0.37246430608181763, -0.3234308789565632, -1.1007334140992693, 0.1344929]])
    b0 = [-0.839377507058497, -0.7496834166863924, 0.43863270814470434]
    levels = [
        Level(c0, lower=b0, upper=b0, name="c0"),
        Level(c1, lower=[1.0, -1.3881712523724246, 1.0], upper=[inf, -1.3881712523724246, inf]),
        Level(c2, lower=[0.21062107752405873], upper=[0.8106210775240588]),
    ]
    alone = tpqp.solve(levels, "daqp-hier", fallback=None, on_failure="return")
    assert alone.status is Status.INACCURATE
    assert (1, 3) in alone.extras["parallel_rows"]
    normalized = tpqp.solve(levels, "daqp-hier")
    assert normalized.extras["fallback"] == "hqp"
    unit = []
    for level in levels:
        d = np.linalg.norm(level.J, axis=1)
        unit.append(Level(level.J / d[:, None], lower=level.lower / d, upper=level.upper / d))
    assert tpqp.certify(unit, normalized.ydot, tol=1e-5).ok
    raw = tpqp.solve(levels, "daqp-hier", raw_violations=True)
    assert raw.extras["fallback"] == "hqp"
    assert tpqp.certify(levels, raw.ydot, tol=1e-5).ok
    reference = tpqp.solve(levels, "hqp-quadprog").ydot
    np.testing.assert_allclose(
        tpqp.violations(levels, raw.ydot), tpqp.violations(levels, reference), atol=1e-7
    )


def test_daqp_hier_hard_rows_of_very_different_norms():
    """A hard box given by rows of norm 1e-6 and 1e5: each hard row is its own scale."""
    box = Level(np.diag([1e-6, 1e5]), lower=[-1e-6, -1e5], upper=[1e-6, 1e5], hard=True)
    pull = Level(np.eye(2), [3.0, -3.0])
    for raw in (False, True):
        solution = tpqp.solve([box, pull], "daqp-hier", raw_violations=raw)
        np.testing.assert_allclose(solution.ydot, [1.0, -1.0], atol=1e-6)


def test_no_path_prints_at_the_file_descriptor_level():
    """Every installed path in a fresh process: fd 1 stays empty.

    An active row, an inactive one (OSQP 1.1 then prints "Polishing not
    needed" whatever its verbose flag) and an infeasible pair.
    """
    import os
    import subprocess

    code = (
        "import numpy as np\n"
        "from tpqp.qp import QPSolver\n"
        "H, f, inf = np.eye(3), np.ones(3), np.inf\n"
        f"for solver, native in {PATHS!r}:\n"
        "    qp = QPSolver(solver, native=native)\n"
        "    qp.solve(H, f, np.ones((1, 3)), np.array([-1.0]), np.array([inf]))\n"
        "    qp.solve(H, f, np.ones((1, 3)), np.array([-100.0]), np.array([inf]))\n"
        "    C = np.array([[1.0, 0, 0], [1.0, 0, 0]])\n"
        "    qp.solve(H, f, C, np.array([1.0, -inf]), np.array([inf, 0.0]))\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    assert done.stdout == ""


def test_native_osqp_gives_qpsolvers_answers():
    """The native OSQP path builds the problem qpsolvers builds: the same bits.

    It exists for its per-call cost (no search for OSQP's CUDA and MKL builds
    on every call), so any difference in the answer is a defect; the infeasible
    QP must give the same native status on both paths.
    """
    if "osqp" not in INSTALLED:
        pytest.skip("osqp not installed")
    native, generic = QPSolver("osqp"), QPSolver("osqp", native=False)
    assert native.path == "native" and generic.path == "qpsolvers"
    rng = np.random.default_rng(11)
    for trial in range(30):
        n = 3 + trial % 6
        H, f, C, lo, hi, _ = projection_qp(rng, n, min(trial % 5, n))
        a, b = native.solve(H, f, C, lo, hi), generic.solve(H, f, C, lo, hi)
        assert a.status is b.status is Status.SOLVED, (trial, a.native, b.native)
        np.testing.assert_array_equal(a.x, b.x)
    C = np.ones((2, 1))
    lo, hi = np.array([1.0, -np.inf]), np.array([np.inf, 0.0])  # x >= 1 and x <= 0
    a, b = (
        native.solve(np.eye(1), np.zeros(1), C, lo, hi),
        generic.solve(np.eye(1), np.zeros(1), C, lo, hi),
    )
    assert a.status is b.status is Status.INFEASIBLE
    assert a.native == b.native


def test_unconverged_iterate_is_kept_only_when_it_is_an_iterate():
    """MAX_ITER / INACCURATE keep the solver's finite last point (an answer to check,
    not a solution); an infeasibility or failure status keeps none."""
    if "osqp" not in INSTALLED:
        pytest.skip("osqp not installed")
    adapter = QPSolver("osqp").adapter
    point = np.array([1.0, 2.0])
    assert adapter.failure(7, 0.0, point).status is Status.MAX_ITER
    np.testing.assert_array_equal(adapter.failure(7, 0.0, point).x, point)
    assert adapter.failure(2, 0.0, point).x is not None  # solved inaccurate
    assert adapter.failure(3, 0.0, point).x is None  # primal infeasible
    assert adapter.failure(5, 0.0, point).x is None  # dual infeasible: numerical failure
    assert adapter.failure(7, 0.0, np.array([1.0, np.nan])).x is None
    one_iteration = Profile("one", 1e-12, 1e-9, max_iter=1)
    rng = np.random.default_rng(2)
    H, f, C, lo, hi, _ = projection_qp(rng, 5, 3)
    result = QPSolver("osqp", one_iteration).solve(H, f, C, lo, hi)
    assert result.status is Status.MAX_ITER and result.x is not None
    assert np.isfinite(result.x).all() and result.x.shape == (5,)


def test_unconverged_iterate_is_polished_or_refused():
    """OSQP stopped after one iteration: the cascade's exact polish finishes its
    iterate into the level's KKT point (checked against quadprog's cascade and
    the certificate), or the level fails; never an uncertified answer solved."""
    if "osqp" not in INSTALLED:
        pytest.skip("osqp not installed")
    one_iteration = Profile("one", 1e-12, 1e-9, max_iter=1)
    levels = _qp_stack()
    solution = tpqp.solve(levels, "hqp-osqp", profile=one_iteration, on_failure="return")
    reference = tpqp.solve(levels, "hqp-quadprog")
    assert solution.ok, solution.native_status
    assert "(polished)" in solution.extras["paths"][1]
    np.testing.assert_allclose(solution.ydot, reference.ydot, atol=1e-9)
    assert tpqp.certify(levels, solution.ydot, tol=1e-5).ok
    # without the polish the iterate is not an answer: the level fails
    unpolished = tpqp.solve(
        levels, "hqp-osqp", profile=one_iteration, polish=False, on_failure="return"
    )
    assert unpolished.status is Status.MAX_ITER and unpolished.failed_level == 1


@pytest.mark.parametrize(
    "solver", [s for s in ("osqp", "scs", "clarabel", "cvxpy") if s in INSTALLED]
)
def test_set_up_time_is_taken_off_the_solvers_limit(solver):
    """The time a path spends outside the solver's own limit (cvxpy's modelling,
    qpsolvers' conversions) is measured, and taken off the next call's limit."""
    qp = QPSolver(solver)
    H, f, C, lo, hi, expected = projection_qp(np.random.default_rng(4), 6, 4)
    result = qp.solve(H, f, C, lo, hi, time_limit=5.0)
    assert result.status is Status.SOLVED, result.native
    assert 0.0 <= qp.adapter.overhead < 5.0
    key = SOLVERS[solver].limit_setting
    qp.adapter.overhead = 0.25
    assert qp.adapter.limited(1.0)[key] == pytest.approx(0.75)
    late = qp.solve(H, f, C, lo, hi, time_limit=0.2)  # less than the set-up takes
    assert late.status is Status.TIME_LIMIT and late.x is None
    assert "set-up" in late.native
