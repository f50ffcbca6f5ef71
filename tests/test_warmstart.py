"""DAQP's warm start (``sense`` flags) in the compiled cascade.

- :func:`tpqp.kernels.daqp_c.solve_dense_warm` against ``daqp.solve`` from
  Python with the same ``sense`` flags (the same C solver: same exit flag,
  iterations and point), and warm against cold starts on many level QPs
  (random ones and the ones the cascade solves on the benchmark stacks): the
  same exit class, the same optimum where it is unique;
- the working-set guess of the cascade against a numpy computation of the
  rows at a bound and their rank;
- the 30-variable stack of tasks: its degenerate level QPs are pinned (a
  linear program finds no feasible direction from their start), the cascade
  solves them without a failed DAQP call, and its answers match the numpy
  reference.
"""

from __future__ import annotations

import numpy as np
import pytest

import tpqp
from tpqp.problems import DriftingStack, stack_of_tasks

daqp = pytest.importorskip("daqp")
daqp_c = pytest.importorskip("tpqp.kernels.daqp_c")
cascade = pytest.importorskip("tpqp.kernels.cascade")

pytestmark = pytest.mark.skipif(not daqp_c.AVAILABLE, reason=daqp_c.REASON)

PRIMAL_TOL = 1e-12
ITER_LIMIT = 10000


def settings() -> np.ndarray:
    """The settings the cascade gives DAQP (no proximal iterations)."""
    return daqp_c.make_settings(PRIMAL_TOL, ITER_LIMIT, 0.0, 0.0)


def random_level_qp(rng: np.random.Generator):
    """A strictly convex QP of the level-QP shape ``x = [z; w]``, held rows then level rows."""
    r = int(rng.integers(2, 16))
    me, mi, mh = (int(v) for v in rng.integers((0, 0, 1), (8, 6, 14)))
    Aw = rng.standard_normal((me, r))
    n = r + mi
    H = np.zeros((n, n))
    H[:r, :r] = Aw.T @ Aw + 1e-3 * np.eye(r)
    H[r:, r:] = np.eye(mi)
    f = np.zeros(n)
    f[:r] = -Aw.T @ rng.standard_normal(me)
    G = rng.standard_normal((mh, r))
    g0 = G @ (0.3 * rng.standard_normal(r))
    hlo = g0 - rng.uniform(0, 0.5, mh)
    hhi = g0 + rng.uniform(0, 0.5, mh)
    side = rng.random(mh)
    hlo[side < 0.2] = -np.inf
    hhi[(side >= 0.2) & (side < 0.4)] = np.inf
    eq = rng.random(mh) < 0.15
    hlo[eq] = hhi[eq] = g0[eq]
    J = rng.standard_normal((mi, r))
    li = rng.uniform(-1.5, 0.5, mi)
    ui = li + rng.uniform(0, 1, mi)
    C = np.zeros((mh + mi, n))
    C[:mh, :r] = G
    C[mh:, :r] = J
    C[mh:, r:] = -np.eye(mi)
    return H, f, C, np.concatenate([hlo, li]), np.concatenate([hhi, ui])


def recorded_level_qps():
    """The level QPs the Python cascade over daqp hands to DAQP on the benchmark stacks."""
    from tpqp.qp import daqp_ as adapter

    seen = []
    original = adapter.DAQPAdapter.solve

    def spy(self, H, f, C, lo, hi, slot, time_limit):  # type: ignore[no-untyped-def]
        seen.append(tuple(np.array(a, dtype=float, order="C") for a in (H, f, C, lo, hi)))
        return original(self, H, f, C, lo, hi, slot, time_limit)

    adapter.DAQPAdapter.solve = spy  # type: ignore[method-assign]
    try:
        # separable=False: the box of the stack of tasks solves its QP (60 variables)
        solver = tpqp.Solver("hqp-daqp", kernel="numpy", on_failure="return", separable=False)
        for seed in range(4):
            solver.solve(stack_of_tasks(seed))
            solver.solve(DriftingStack(seed).levels(0))
    finally:
        adapter.DAQPAdapter.solve = original  # type: ignore[method-assign]
    return seen


def sense_of(lo, hi, start):
    """DAQP's ``sense`` for a guess, as the daqp 0.11.0 constants define it."""
    sense = np.zeros(lo.shape[0], dtype=np.intc)
    sense[start > 0] = 1  # DAQP_ACTIVE
    sense[start < 0] = 3  # DAQP_ACTIVE + DAQP_LOWER
    sense[(start > 0) & ~np.isfinite(hi)] = 0
    sense[(start < 0) & ~np.isfinite(lo)] = 0
    sense[lo == hi] = 5  # DAQP_ACTIVE + DAQP_IMMUTABLE
    return sense


def cold(H, f, C, lo, hi, work, s):
    x, lam, flag, iters = daqp_c.solve_dense(H, f, C, lo, hi, s, *work)
    return x.copy(), lam.copy(), flag, iters


def warm(H, f, C, lo, hi, work, s, start):
    x, lam, flag, iters = daqp_c.solve_dense_warm(H, f, C, lo, hi, s, *work, start)
    return x.copy(), lam.copy(), flag, iters


def guesses(rng, lam):
    """The cold answer's working set, a random guess, and every row flagged."""
    exact = np.sign(lam).astype(np.int64)
    noise = rng.integers(-1, 2, lam.shape[0]).astype(np.int64)
    every = np.where(rng.random(lam.shape[0]) < 0.5, 1, -1).astype(np.int64)
    return {"exact": exact, "random": noise, "every": every}


@pytest.fixture(scope="module")
def cases():
    rng = np.random.default_rng(11)
    return [random_level_qp(rng) for _ in range(1500)]


@pytest.fixture(scope="module")
def recorded():
    return recorded_level_qps()


def test_the_binding_warm_start_is_daqp_solve_with_the_same_sense(cases, recorded):
    rng = np.random.default_rng(3)
    s = settings()
    work = daqp_c.make_workspace(80, 80)
    compared = 0
    for H, f, C, lo, hi in cases[:500] + recorded:
        start = rng.integers(-1, 2, C.shape[0]).astype(np.int64)
        x, lam, flag, iters = warm(H, f, C, lo, hi, work, s, start)
        xp, _fval, flagp, info = daqp.solve(
            H, f, C, hi, lo, sense_of(lo, hi, start), primal_tol=PRIMAL_TOL,
            iter_limit=ITER_LIMIT, eps_prox=0.0,
        )  # fmt: skip
        assert flag == flagp
        assert iters == info["iterations"]
        if flag > 0:
            np.testing.assert_array_equal(x, xp)
            np.testing.assert_array_equal(lam, info["lam"])
            compared += 1
    assert compared > 400


def test_warm_and_cold_agree_on_random_level_qps(cases):
    rng = np.random.default_rng(5)
    s = settings()
    work = daqp_c.make_workspace(80, 80)
    certified = 0
    iters_cold = iters_exact = 0
    for H, f, C, lo, hi in cases:
        xc, lc, fc, ic = cold(H, f, C, lo, hi, work, s)
        ok_cold = fc == 1 and bool(daqp_c.certify_kkt(H, f, C, lo, hi, xc, lc)[0])
        for name, start in guesses(rng, lc).items():
            xw, lw, fw, iw = warm(H, f, C, lo, hi, work, s, start)
            assert (fw > 0) == (fc > 0), name  # the same exit class
            if not ok_cold:
                continue
            assert fw == 1
            assert daqp_c.certify_kkt(H, f, C, lo, hi, xw, lw)[0], name
            # H is positive definite: the optimum is unique
            np.testing.assert_allclose(xw, xc, rtol=0, atol=1e-10 * (1 + np.abs(xc).max()))
            if name == "exact":
                iters_exact += iw
        if ok_cold:
            certified += 1
            iters_cold += ic
    assert certified > 1400
    assert iters_exact < iters_cold / 3  # the optimal working set takes few iterations


def test_warm_and_cold_agree_on_the_cascade_level_qps(recorded):
    rng = np.random.default_rng(7)
    s = settings()
    work = daqp_c.make_workspace(80, 80)
    both = 0
    for H, f, C, lo, hi in recorded:
        xc, lc, fc, _ = cold(H, f, C, lo, hi, work, s)
        ok_cold = fc == 1 and bool(daqp_c.certify_kkt(H, f, C, lo, hi, xc, lc)[0])
        if not ok_cold:
            continue
        for name, start in guesses(rng, lc).items():
            xw, lw, fw, _ = warm(H, f, C, lo, hi, work, s, start)
            if fw == 1 and daqp_c.certify_kkt(H, f, C, lo, hi, xw, lw)[0]:
                # two certified points of one convex QP: the same optimal cost (the
                # points themselves are determined only as well as H's Tikhonov
                # term of 1e-10 conditions them)
                cw, cc = 0.5 * xw @ H @ xw + f @ xw, 0.5 * xc @ H @ xc + f @ xc
                assert abs(cw - cc) <= 1e-9 * (1 + abs(cc)), name
                both += 1
            else:
                assert name != "exact"  # from its own optimal working set DAQP must stop there
    assert both > len(recorded)


def test_working_guess_is_the_independent_rows_at_a_bound(cases):
    rng = np.random.default_rng(9)
    for _H, _f, C, lo, hi in cases[:300]:
        m, n = C.shape
        # a point on some rows' bounds: solve for x with a random subset at a side
        x = rng.standard_normal(n)
        pick = rng.random(m) < 0.4
        up = pick & (rng.random(m) < 0.5) & np.isfinite(hi)
        low = pick & ~up & np.isfinite(lo)
        lo2, hi2 = lo.copy(), hi.copy()
        hi2[up] = C[up] @ x
        lo2[low] = C[low] @ x
        eq = lo2 == hi2
        start = np.full(m, 7, dtype=np.int64)
        tight, rank = cascade._working_guess(C, lo2, hi2, x, 1e-9, start)
        # at a bound or past it (the start is feasible in the cascade: at a bound)
        with np.errstate(invalid="ignore"):
            at_upper = ~eq & np.isfinite(hi2) & (hi2 - C @ x <= 1e-9 * (1 + np.abs(hi2)))
            at_lower = ~eq & ~at_upper & np.isfinite(lo2)
            at_lower &= C @ x - lo2 <= 1e-9 * (1 + np.abs(lo2))
        rows = eq | at_upper | at_lower
        assert tight == rows.sum()
        assert rank == (np.linalg.matrix_rank(C[rows]) if rows.any() else 0)
        flagged = start != 0
        assert not (flagged & ~(at_upper | at_lower)).any()
        assert (start[flagged & at_upper] == 1).all() and (start[flagged & at_lower] == -1).all()

        # the flagged rows are independent of each other and of the equality rows,
        # and with those they span the tight rows
        def rank_of(mask, C=C):
            return int(np.linalg.matrix_rank(C[mask])) if mask.any() else 0

        assert rank_of(flagged | eq) == rank_of(eq) + int(flagged.sum())
        assert rank_of(flagged | eq) == rank


def pinned(C, lo, hi):
    """Whether no direction leaves ``z = 0`` feasibly: a linear program (scipy's HiGHS)."""
    from scipy.optimize import linprog

    up = np.abs(hi) <= 1e-9
    low = np.abs(lo) <= 1e-9
    sign = np.where(low, 1.0, 0.0) - np.where(up & ~low, 1.0, 0.0)
    rows = sign != 0
    B = sign[rows, None] * C[rows]
    n = C.shape[1]
    res = linprog(-B.sum(0), A_ub=-B, b_ub=np.zeros(B.shape[0]), bounds=[(-1, 1)] * n)
    assert res.status == 0
    return -res.fun <= 1e-9


def test_the_stack_of_tasks_degenerate_levels_are_pinned_vertices(recorded):
    # the recorded QPs of the stack of tasks below its first two levels: n = 27, 24, 18
    # free variables, 30 held box rows at a bound at z = 0, no slack rows
    vertex = [q for q in recorded if q[0].shape[0] in (27, 24, 18) and q[2].shape[0] == 30]
    assert len(vertex) >= 12
    for H, _f, C, lo, hi in vertex:
        start = np.zeros(C.shape[0], dtype=np.int64)
        tight, rank = cascade._working_guess(C, lo, hi, np.zeros(H.shape[0]), 1e-9, start)
        assert tight > H.shape[0] and rank == H.shape[0]  # a degenerate vertex
        assert pinned(C, lo, hi)


def test_the_stack_of_tasks_needs_no_retry_and_matches_numpy():
    compiled = tpqp.Solver("hqp-daqp", on_failure="return")
    reference = tpqp.Solver("hqp", kernel="numpy", on_failure="return")
    compiled.backend.warmup()
    for seed in range(8):
        levels = stack_of_tasks(seed)
        got = compiled.solve(levels)
        want = reference.solve(levels)
        assert got.ok and want.ok
        assert "kernel_fallback" not in got.extras
        paths = got.extras["paths"]
        assert not any("->active-set" in p for p in paths), paths
        assert paths[:2] == ["separable", "qp:daqp"]  # the box: its closed form
        assert paths[2:] == ["qp:active-set (degenerate vertex start)"] * 3
        np.testing.assert_allclose(got.ydot, want.ydot, rtol=0, atol=1e-10)
        # the DAQP levels: answered (exit flag 1), no retry
        daqp_levels = [p for p in got.extras["polish"] if p["level"] in (0, 1)]
        assert len(daqp_levels) == 1 and all(p["exitflag"] == 1 for p in daqp_levels)
        assert all(p["solver"] == "daqp" for p in daqp_levels)
        # the vertex levels' records name the solver that solved them
        vertex = [p for p in got.extras["polish"] if p["level"] in (2, 3, 4)]
        assert [p["solver"] for p in vertex] == ["active-set"] * 3


def descent_sides(H, f, C, lo, hi, x, start):
    """numpy: a guessed two-sided row whose band the Cauchy step crosses, at its other bound."""
    g = H @ x + f
    gHg = g @ H @ g
    t = (g @ g) / gHg if gHg > 0 else np.inf
    d = -(C @ g)
    out = start.copy()
    with np.errstate(invalid="ignore"):
        band = np.isfinite(lo) & np.isfinite(hi) & (lo != hi)
        leaving = ((start > 0) & (d < 0)) | ((start < 0) & (d > 0))
        across = t * np.abs(d) >= hi - lo
    flip = band & leaving & across
    out[flip] = -start[flip]
    return out


def test_descent_sides_turn_only_the_sides_of_bands_the_cauchy_step_crosses(cases, recorded):
    rng = np.random.default_rng(21)
    flipped = 0
    for H, f, C, lo, hi in cases[:500] + recorded:
        m, n = C.shape
        x = rng.standard_normal(n) * (rng.random() < 0.7)
        start = rng.integers(-1, 2, m).astype(np.int64)
        want = descent_sides(H, f, C, lo, hi, x, start)
        got = start.copy()
        cascade._descent_sides(H, f, C, lo, hi, x, got)
        np.testing.assert_array_equal(got, want)
        assert ((got != 0) == (start != 0)).all()  # the same rows started
        flipped += int((got != start).sum())
    assert flipped > 100


def test_the_stack_of_tasks_second_level_starts_daqp_near_its_working_set(recorded):
    """Below the box, the 3 equality rows pull the 30 held rows across their bands of
    0.02: a guess at the bound each row starts on needs about 40 DAQP iterations, the
    descent's sides a few; the same certified optimum either way."""
    s = settings()
    work = daqp_c.make_workspace(80, 80)
    second = [q for q in recorded if q[0].shape[0] == 30 and q[2].shape[0] == 30]
    second = [q for q in second if not np.any(q[3] == q[4])]  # the 30 held rows, no slack
    assert len(second) >= 4
    tight_iters = descent_iters = 0
    for H, f, C, lo, hi in second:
        x0 = np.zeros(H.shape[0])
        start = np.zeros(C.shape[0], dtype=np.int64)
        cascade._working_guess(C, lo, hi, x0, 1e-9, start)
        sides = start.copy()
        cascade._descent_sides(H, f, C, lo, hi, x0, sides)
        xt, lt, ft, it = warm(H, f, C, lo, hi, work, s, start)
        xd, ld, fd, iw = warm(H, f, C, lo, hi, work, s, sides)
        assert ft == fd == 1
        assert daqp_c.certify_kkt(H, f, C, lo, hi, xd, ld)[0]
        ct, cd = 0.5 * xt @ H @ xt + f @ xt, 0.5 * xd @ H @ xd + f @ xd
        assert abs(ct - cd) <= 1e-9 * (1 + abs(ct))
        tight_iters += it
        descent_iters += iw
    assert descent_iters * 3 < tight_iters, (descent_iters, tight_iters)
