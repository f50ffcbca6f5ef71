"""quadprog's ``qpgen2_`` called from compiled code (tpqp/kernels/quadprog_c.py).

Every answer is checked three ways, on over 10,000 QPs of the cascade's level
shapes (``x = [z; w]``: held rows on ``z``, inequality rows with a slack
each) and on level QPs recorded from the Python cascade:

- against ``quadprog.solve_qp`` called from Python on the one-sided rows built
  here with numpy (the same C routine on the same input: the same bits);
- against daqp (a different algorithm): the same statuses, the same point
  where it is unique;
- by the KKT conditions recomputed here from the returned point and
  multipliers.
"""

from __future__ import annotations

import importlib.metadata
from collections import Counter

import numpy as np
import pytest

import tpqp
from tpqp import ProblemError
from tpqp.backends.hqp_ import HierarchicalQP
from tpqp.problems import DriftingStack, mixed_stack, stack_of_tasks

quadprog = pytest.importorskip("quadprog")
daqp = pytest.importorskip("daqp")
qc = pytest.importorskip("tpqp.kernels.quadprog_c")

pytestmark = pytest.mark.skipif(not qc.AVAILABLE, reason=f"quadprog_c: {qc.REASON}")

FAMILIES = (
    "random",
    "equality",
    "infinite",
    "duplicated",
    "parallel",
    "near_singular",
    "infeasible",
)
PER_FAMILY = 1500  # 7 x 1500 = 10,500 QPs


def level_qp(rng: np.random.Generator, family: str):
    """A level QP in ``x = [z; w]`` of one family: ``(H, f, C, lo, hi)``.

    ``z`` (1-13 variables) has a least-squares cost ``||A_w z - b_w||^2 +
    1e-10 ||z||^2`` (full column rank; rank-deficient in ``near_singular``),
    each of the 0-6 inequality rows a slack ``w_i`` with weight in [0.01, 1].
    The 0-12 held rows contain a random ``z0``: every family but
    ``infeasible`` is feasible. ``equality``: some held rows with ``lo == hi``;
    ``infinite``: infinite sides; ``duplicated``/``parallel``: copies of held
    rows (scaled by either sign) among them; ``infeasible``: two held rows that
    exclude each other. Rows are shuffled.
    """
    r = int(rng.integers(1, 14))
    mi = int(rng.integers(0, 7))
    nh = int(rng.integers(0, 13))
    me = int(rng.integers(0, r)) if family == "near_singular" else int(rng.integers(r, r + 6))
    Aw = rng.standard_normal((me, r))
    bw = rng.standard_normal(me)
    n = r + mi
    H = np.zeros((n, n))
    H[:r, :r] = Aw.T @ Aw + 1e-10 * np.eye(r)
    H[r:, r:] = np.diag(rng.uniform(0.1, 1.0, mi) ** 2)
    f = np.zeros(n)
    f[:r] = -Aw.T @ bw
    z0 = rng.standard_normal(r)
    Ch = rng.standard_normal((nh, r))
    v = Ch @ z0
    lo = v - rng.uniform(0.0, 1.0, nh)
    hi = v + rng.uniform(0.0, 1.0, nh)
    Ji = rng.standard_normal((mi, r))
    li = Ji @ z0 - rng.uniform(1.0, 3.0, mi)
    ui = li + rng.uniform(0.0, 2.0, mi)
    if family in ("equality", "duplicated", "parallel"):
        eq = rng.random(nh) < 0.4
        lo[eq] = hi[eq] = v[eq]
    if family in ("infinite", "duplicated"):
        lo[rng.random(nh) < 0.3] = -np.inf
        hi[rng.random(nh) < 0.3] = np.inf
        li[rng.random(mi) < 0.3] = -np.inf
        ui[rng.random(mi) < 0.3] = np.inf
    if family in ("duplicated", "parallel") and nh:
        idx = rng.integers(0, nh, int(rng.integers(1, 4)))
        s = np.ones(idx.size)
        if family == "parallel":
            s = rng.uniform(0.1, 10.0, idx.size) * np.where(rng.random(idx.size) < 0.5, -1, 1)
        Ch = np.vstack([Ch, Ch[idx] * s[:, None]])
        lo, hi = (
            np.concatenate([lo, np.where(s > 0, lo[idx] * s, hi[idx] * s)]),
            np.concatenate([hi, np.where(s > 0, hi[idx] * s, lo[idx] * s)]),
        )
    if family == "infeasible":
        c = rng.standard_normal(r)
        d = rng.uniform(0.01, 1.0)
        if rng.random() < 0.5:  # c z >= 1 and c z <= 1 - d
            Cn, ln, hn = np.vstack([c, c]), [1.0, -np.inf], [np.inf, 1.0 - d]
        else:  # c z = 1 and -2 c z = -2 + 2 d
            Cn, ln, hn = np.vstack([c, -2.0 * c]), [1.0, -2.0 + 2 * d], [1.0, -2.0 + 2 * d]
        Ch = np.vstack([Ch, Cn])
        lo, hi = np.concatenate([lo, ln]), np.concatenate([hi, hn])
    C = np.zeros((Ch.shape[0] + mi, n))
    C[: Ch.shape[0], :r] = Ch
    C[Ch.shape[0] :, :r] = Ji
    C[Ch.shape[0] :, r:] = -np.eye(mi)
    lo, hi = np.concatenate([lo, li]), np.concatenate([hi, ui])
    perm = rng.permutation(C.shape[0])
    return H, f, np.ascontiguousarray(C[perm]), lo[perm], hi[perm]


@pytest.fixture(scope="module")
def recorded() -> list[tuple]:
    """The level QPs the Python cascade (``hqp-quadprog``, numpy kernel) solves.

    ``(H, f, C, lo, hi, x0)``, ``x0`` a feasible point (``z = 0`` with the
    rows' current slack), on the 41-row hierarchy, the 30-variable stack of
    tasks and mixed stacks.
    """
    qps: list[tuple] = []
    original = HierarchicalQP._run

    def record(self, state, solver, qp, slot):
        qps.append(tuple(a.copy() for a in (qp.H, qp.f, qp.C, qp.lo, qp.hi, qp.x0)))
        return original(self, state, solver, qp, slot)

    stacks = [DriftingStack(s).levels(0) for s in range(15)]
    stacks += [stack_of_tasks(s) for s in range(10)]
    stacks += [mixed_stack(np.random.default_rng(s), levels=5) for s in range(15)]
    HierarchicalQP._run = record  # type: ignore[method-assign]
    try:
        for levels in stacks:
            tpqp.solve(levels, "hqp-quadprog", kernel="numpy", on_failure="return")
    finally:
        HierarchicalQP._run = original  # type: ignore[method-assign]
    return qps


@pytest.fixture(scope="module")
def cases(recorded) -> list[tuple[str, tuple]]:
    rng = np.random.default_rng(20261219)
    out = [(family, level_qp(rng, family)) for family in FAMILIES for _ in range(PER_FAMILY)]
    out += [("recorded", qp[:5]) for qp in recorded]
    return out


def one_sided(C, lo, hi):
    """quadprog's ``(A, b, meq)`` for ``lo <= C x <= hi``: equalities, upper, lower sides."""
    eq = lo == hi
    up = np.isfinite(hi) & ~eq
    low = np.isfinite(lo) & ~eq
    A = np.vstack([C[eq], -C[up], C[low]]).T
    b = np.concatenate([lo[eq], -hi[up], lo[low]])
    rows = np.concatenate([np.flatnonzero(eq), np.flatnonzero(up), np.flatnonzero(low)])
    sign = np.concatenate([-np.ones(eq.sum()), np.ones(up.sum()), -np.ones(low.sum())])
    return A, b, int(eq.sum()), rows, sign


def solve_qp_python(H, f, C, lo, hi):
    """``quadprog.solve_qp`` from Python: ``(x, lam, status, iterations)``."""
    A, b, meq, rows, sign = one_sided(C, lo, hi)
    try:
        if b.size:
            x, _, _, it, u, _ = quadprog.solve_qp(H, -f, A, b, meq)
        else:
            x, _, _, it, u, _ = quadprog.solve_qp(H, -f)
            u = np.zeros(0)
    except ValueError as error:
        inconsistent = str(error) == "constraints are inconsistent, no solution"
        return None, None, 1 if inconsistent else 2, 0
    lam = np.zeros(C.shape[0])
    np.add.at(lam, rows, sign * u[: rows.size])
    return x, lam, 0, int(it[0])


def kkt_violation(H, f, C, lo, hi, x, lam) -> float:
    """The largest KKT violation of ``(x, lam)``, each relative to its scale (numpy)."""
    Cx = C @ x
    scale = 1.0 + np.abs(C).sum(axis=1) * (1.0 + np.abs(x).max(initial=0.0))
    bound = np.where(np.isfinite(lo), np.abs(lo), 0.0) + np.where(np.isfinite(hi), np.abs(hi), 0)
    tol = scale * (1.0 + bound)
    primal = np.maximum(lo - Cx, Cx - hi) / tol
    grad = H @ x + f + C.T @ lam
    g_scale = 1.0 + np.abs(H @ x).max(initial=0.0) + np.abs(f).max(initial=0.0)
    g_scale += np.abs(C.T @ lam).max(initial=0.0)
    stationarity = np.abs(grad).max(initial=0.0) / g_scale
    # a multiplier of the wrong sign, or on a row away from that bound
    at_hi = np.abs(Cx - hi) / tol
    at_lo = np.abs(Cx - lo) / tol
    comp = np.where(lam > 0, lam * np.minimum(at_hi, 1.0), -lam * np.minimum(at_lo, 1.0))
    comp = comp / g_scale
    return float(max(primal.max(initial=0.0), stationarity, comp.max(initial=0.0)))


def compiled(H, f, C, lo, hi, ws, margin=0.0):
    x, lam, status, it = qc.solve_dense(H, f, C, lo, hi, *ws, margin)
    return x.copy(), lam.copy(), status, it


def dependent_tight_rows(C, lo, hi, x) -> bool:
    """The rows tight at ``x`` (within 1e-9 relative) are linearly dependent."""
    Cx = C @ x
    at_lo = np.abs(Cx - lo) <= 1e-9 * (1 + np.abs(lo))
    tight = at_lo | (np.abs(Cx - hi) <= 1e-9 * (1 + np.abs(hi)))
    return bool(tight.any()) and np.linalg.matrix_rank(C[tight]) < tight.sum()


@pytest.fixture(scope="module")
def answers(cases) -> list[tuple]:
    """The compiled call's ``(x, lam, status, iterations)`` on every case, computed once
    for the tests that check it (one workspace for every size)."""
    ws = qc.make_workspace(60, 80)
    return [compiled(H, f, C, lo, hi, ws) for _, (H, f, C, lo, hi) in cases]


def test_compiled_call_gives_the_bits_of_quadprog_solve_qp(cases, answers):
    statuses: Counter = Counter()
    for (family, (H, f, C, lo, hi)), (x, lam, status, it) in zip(cases, answers, strict=True):
        xp, lamp, status_p, it_p = solve_qp_python(H, f, C, lo, hi)
        assert status == status_p, family
        statuses[family, status] += 1
        if status == 0:
            np.testing.assert_array_equal(x, xp)
            np.testing.assert_array_equal(lam, lamp)
            assert it == it_p
        else:
            assert np.isnan(x).all() and np.isnan(lam).all()
    assert sum(statuses.values()) >= 10_000 + 100
    assert statuses["infeasible", 1] == PER_FAMILY


def test_statuses_and_points_match_daqp_and_every_answer_meets_kkt(cases, answers):
    by_point: Counter = Counter()
    by_cost: Counter = Counter()
    daqp_failed: Counter = Counter()
    wrong_infeasible: Counter = Counter()
    for (family, (H, f, C, lo, hi)), (x, lam, status, _) in zip(cases, answers, strict=True):
        xd, _, exitflag, info = daqp.solve(H, f, C, hi, lo)
        daqp_lam = info["lam"]
        if family == "infeasible":
            assert status == 1 and exitflag < 0
            continue
        if status == 1 and family == "recorded":
            continue  # feasible: see test_margin_solves_every_level_qp_of_the_cascade
        if status == 1:
            # quadprog's known limit: "no solution" on a feasible QP (daqp's
            # point proves it), only when the rows tight at the optimum are
            # linearly dependent
            assert exitflag == 1, family
            assert kkt_violation(H, f, C, lo, hi, xd, daqp_lam) <= 1e-9
            assert dependent_tight_rows(C, lo, hi, xd), family
            wrong_infeasible[family] += 1
            continue
        assert status == 0, family
        assert kkt_violation(H, f, C, lo, hi, x, lam) <= 1e-9, family
        ill = np.linalg.cond(H) > 1e6
        if exitflag != 1:
            # daqp 0.11 declares some feasible near-singular QPs infeasible or cycling
            assert ill, (family, exitflag)
            daqp_failed[family] += 1
            continue
        if ill:  # the point is ill-determined: compare costs
            cost = 0.5 * x @ H @ x + f @ x
            cost_d = 0.5 * xd @ H @ xd + f @ xd
            assert abs(cost - cost_d) <= 1e-9 * max(1.0, abs(cost)), family
            by_cost[family] += 1
        else:
            err = np.linalg.norm(x - xd) / max(1.0, np.linalg.norm(x))
            assert err <= 1e-9, family
            by_point[family] += 1
    # only the families with copies of rows or many equality rows meet it, and
    # then on a few percent of their QPs (seen: about 0.5 % of "equality",
    # 3 % of "duplicated", 19 % of "parallel")
    assert set(wrong_infeasible) <= {"equality", "duplicated", "parallel"}
    assert by_cost["near_singular"] > 1000
    # the point is compared on most QPs of the five well-conditioned families
    assert sum(by_point.values()) > 4.5 * PER_FAMILY


def test_margin_solves_every_level_qp_of_the_cascade(recorded):
    """The cascade's held rows are often dependent where they are tight."""
    ws = qc.make_workspace(60, 80)
    no_solution = 0
    for H, f, C, lo, hi, x0 in recorded:
        Cx0 = C @ x0
        assert (Cx0 >= lo - 1e-15).all() and (Cx0 <= hi + 1e-15).all()  # feasible
        no_solution += qc.solve_dense(H, f, C, lo, hi, *ws)[2] == 1
        x, lam, status, _ = compiled(H, f, C, lo, hi, ws, margin=1e-10)
        assert status == 0
        # optimal for the original bounds, to within the margin
        assert kkt_violation(H, f, C, lo, hi, x, lam) <= 1e-9
        xd, _, exitflag, _ = daqp.solve(H, f, C, hi, lo)
        if exitflag == 1:
            cost = 0.5 * x @ H @ x + f @ x
            cost_d = 0.5 * xd @ H @ xd + f @ xd
            assert cost <= cost_d + 1e-9 * max(1.0, abs(cost_d))
    assert len(recorded) > 200
    assert no_solution > 0  # without the margin, quadprog's limit shows
    # margins must be finite and >= 0
    H, f, C, lo, hi, _ = recorded[0]
    for bad in (-1e-10, np.inf, np.nan):
        with pytest.raises(ProblemError, match="margin:"):
            qc.solve_dense(H, f, C, lo, hi, *ws, margin=bad)


def test_no_constraints_is_the_unconstrained_minimum():
    rng = np.random.default_rng(3)
    M = rng.standard_normal((7, 7))
    H = M @ M.T + np.eye(7)
    f = rng.standard_normal(7)
    empty = np.zeros((0, 7))
    ws = qc.make_workspace(7, 0)
    x, lam, status, it = qc.solve_dense(H, f, empty, np.zeros(0), np.zeros(0), *ws)
    assert status == 0 and lam.shape == (0,) and it == 1
    np.testing.assert_allclose(x, np.linalg.solve(H, -f), rtol=1e-12, atol=1e-12)
    # rows with no finite side constrain nothing
    C = rng.standard_normal((3, 7))
    inf = np.full(3, np.inf)
    x2, lam2, status2, _ = qc.solve_dense(H, f, C, -inf, inf, *qc.make_workspace(7, 3))
    assert status2 == 0
    np.testing.assert_array_equal(x2, x)
    np.testing.assert_array_equal(lam2, np.zeros(3))


def test_bad_data_and_inconsistent_bounds_are_statuses_without_a_call():
    H, f = np.eye(2), np.zeros(2)
    C = np.array([[1.0, 0.0]])
    ws = qc.make_workspace(2, 1)
    # quadprog's own: not positive definite
    assert qc.solve_dense(-H, f, C, np.zeros(1), np.ones(1), *ws)[2] == 2
    with pytest.raises(ValueError, match="not positive definite"):
        quadprog.solve_qp(-H, f, C.T, np.zeros(1))
    nan_H = H.copy()
    nan_H[0, 1] = np.nan
    assert qc.solve_dense(nan_H, f, C, np.zeros(1), np.ones(1), *ws)[2] == 2
    assert qc.solve_dense(H, f, C, np.array([np.nan]), np.ones(1), *ws)[2] == 2
    assert qc.solve_dense(H, np.array([np.inf, 0.0]), C, np.zeros(1), np.ones(1), *ws)[2] == 2
    for lo, hi in ((1.0, 0.0), (np.inf, np.inf), (-np.inf, -np.inf)):
        x, lam, status, it = qc.solve_dense(H, f, C, np.array([lo]), np.array([hi]), *ws)
        assert status == 1 and it == 0 and np.isnan(x).all()


def test_bad_shapes_and_small_buffers_raise_problem_error():
    H, f = np.eye(3), np.zeros(3)
    C, lo, hi = np.ones((2, 3)), np.zeros(2), np.ones(2)
    ws = qc.make_workspace(3, 2)
    with pytest.raises(ProblemError, match="H:"):
        qc.solve_dense(np.eye(3)[:2], f, C, lo, hi, *ws)
    with pytest.raises(ProblemError, match="f:"):
        qc.solve_dense(H, f[:2], C, lo, hi, *ws)
    with pytest.raises(ProblemError, match="C:"):
        qc.solve_dense(H, f, np.ones((2, 2)), lo, hi, *ws)
    with pytest.raises(ProblemError, match="lo, hi:"):
        qc.solve_dense(H, f, C, lo[:1], hi, *ws)
    small = qc.make_workspace(3, 1)
    with pytest.raises(ProblemError, match="fwork, iwork:"):
        qc.solve_dense(H, f, C, lo, hi, *small)
    fw, iw, _, _ = ws
    with pytest.raises(ProblemError, match="x, lam:"):
        qc.solve_dense(H, f, C, lo, hi, fw, iw, np.zeros(2), np.zeros(2))


def test_the_caller_s_arrays_are_not_changed():
    rng = np.random.default_rng(8)
    H, f, C, lo, hi = level_qp(rng, "equality")
    before = [a.copy() for a in (H, f, C, lo, hi)]
    qc.solve_dense(H, f, C, lo, hi, *qc.make_workspace(*C.shape[::-1]))
    for a, b in zip((H, f, C, lo, hi), before, strict=True):
        np.testing.assert_array_equal(a, b)


def test_another_quadprog_version_is_refused(monkeypatch):
    real = importlib.metadata.version

    def version(name):
        return "0.1.13" if name == "quadprog" else real(name)

    monkeypatch.setattr(importlib.metadata, "version", version)
    available, reason = qc._find_qpgen2()
    assert not available and "quadprog 0.1.13" in reason and qc.VERIFIED_VERSION in reason

    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "version", missing)
    available, reason = qc._find_qpgen2()
    assert not available and "not installed" in reason


def test_an_unverified_version_returns_unavailable_in_a_fresh_process():
    """The cached call into quadprog is not loaded where quadprog is refused."""
    import subprocess
    import sys

    code = """
import importlib.metadata, numpy as np
real = importlib.metadata.version
importlib.metadata.version = lambda name: "0.1.13" if name == "quadprog" else real(name)
from tpqp.kernels import quadprog_c as qc
ws = qc.make_workspace(2, 1)
out = qc.solve_dense(np.eye(2), np.ones(2), np.ones((1, 2)), np.zeros(1), np.ones(1), *ws)
print(qc.AVAILABLE, out[2], np.isnan(out[0]).all())
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", str(qc.STATUS_UNAVAILABLE), "True"]


def test_import_tpqp_does_not_import_this_module():
    import subprocess
    import sys

    code = (
        "import sys, tpqp; print('tpqp.kernels.quadprog_c' in sys.modules, 'numba' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
