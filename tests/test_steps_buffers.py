"""The one-pass steps of the compiled level glue against independent numpy computations.

``tpqp/kernels/steps.py`` drops the held rows that ``Z`` makes constant in
place in ``G Z``, computes a level's row norms without a division
per entry where nothing can overflow, and ``tpqp/kernels/cascade.py`` takes
the warm start and the held rows' degenerate-vertex test from one
Gram-Schmidt pass (``_guess_rows``); ``tpqp/kernels/daqp_c.py`` checks the
KKT certificate and the round-off test of a C solver's answer in one pass
(``kkt_residuals``). Each is compared here with numpy (or the separate calls
it replaces) on random, sparse, degenerate and badly scaled inputs.
"""

from __future__ import annotations

import numpy as np
import pytest

from tpqp import Level
from tpqp.backends.hqp_ import select_rows

pytest.importorskip("numba")
steps = pytest.importorskip("tpqp.kernels.steps")
cascade = pytest.importorskip("tpqp.kernels.cascade")
daqp_c = pytest.importorskip("tpqp.kernels.daqp_c")


def sparse_matrix(rng: np.random.Generator, m: int, n: int) -> np.ndarray:
    """Dense, identity-like (box rows: one entry) or with zeroed entries and rows."""
    kind = rng.integers(0, 3)
    if kind == 0:
        return rng.standard_normal((m, n))
    if kind == 1:
        A = np.zeros((m, n))
        if n:
            A[np.arange(m), rng.integers(0, n, m)] = rng.choice([-1.0, 1.0, 2.5], m)
        return A
    A = rng.standard_normal((m, n)) * (rng.random((m, n)) < 0.4)
    if m:
        A[rng.random(m) < 0.2] = 0.0
    return A


def test_held_rows_in_subspace_match_numpy_with_rows_dropped() -> None:
    rng = np.random.default_rng(3)
    for trial in range(1500):
        n = int(rng.integers(1, 14))
        r = int(rng.integers(0, n + 1))
        Z = np.ascontiguousarray(np.linalg.qr(rng.standard_normal((n, n)))[0][:, :r])
        nh = int(rng.integers(0, 12))
        G = np.zeros((nh + 3, n))  # a buffer with spare rows, as the cascade's
        G[:nh] = sparse_matrix(rng, nh, n)
        if nh and r < n and rng.random() < 0.5:  # rows that Z makes constant: dropped
            complement = np.linalg.qr(rng.standard_normal((n, n)))[0]
            P = np.eye(n) - Z @ Z.T
            G[0] = P @ complement[:, 0]
        y = rng.uniform(-1, 1, n)
        Gy = G[:nh] @ y
        hlo = np.zeros(nh + 3)
        hhi = np.zeros(nh + 3)
        hlo[:nh] = Gy - rng.uniform(0, 1, nh)
        hhi[:nh] = Gy + rng.uniform(0, 1, nh)
        if nh:
            hlo[:nh][rng.random(nh) < 0.2] = -np.inf
        row_tol = 1e-10
        C, lo, hi = steps.held_in_subspace(G, hlo, hhi, np.int64(nh), y, Z, row_tol)
        GZ = G[:nh] @ Z
        keep = (GZ * GZ).sum(axis=1) > row_tol**2
        assert C.shape == (int(keep.sum()), r), trial
        assert C.flags.c_contiguous
        np.testing.assert_allclose(C, GZ[keep], rtol=0, atol=1e-14)
        np.testing.assert_allclose(lo, hlo[:nh][keep] - Gy[keep], rtol=0, atol=1e-14)
        np.testing.assert_allclose(hi, hhi[:nh][keep] - Gy[keep], rtol=0, atol=1e-14)


@pytest.mark.parametrize("exponent", [-160, -120, -60, 0, 60, 120, 160])
def test_row_norms_and_scaling_at_extreme_scales_match_the_reference(exponent: int) -> None:
    # entries from 1e-160 to 1e160: the loops square without dividing only between
    # 1e-100 and 1e100; outside, scaled by the largest entry first as the reference
    rng = np.random.default_rng(400 + exponent)
    n = 7
    held_rows = (np.zeros((1, n)), np.zeros(1), np.zeros(1))
    for _ in range(150):
        m = int(rng.integers(1, 6))
        J = rng.standard_normal((m, n)) * 10.0 ** (exponent + rng.uniform(-3, 3, (m, 1)))
        target = rng.uniform(-1, 1, m) * 10.0**exponent
        eq = rng.random(m) < 0.5
        lower = np.where(eq, target, target - 10.0**exponent)
        upper = np.where(eq, target, target + 10.0**exponent)
        level = Level(J, lower=lower, upper=upper, hard=bool(rng.random() < 0.5))
        want = select_rows(level, 1e-10)
        assert want is not None
        got = steps.prepare_level(
            level.J, level.lower, level.upper, level.activation, bool(level.hard), 1e-10,
            False, 1e-10, np.zeros(n), np.eye(n), *held_rows, np.int64(0),
        )  # fmt: skip
        _path, _rank, row_tol, _Vt, Je, be, Ji, li, ui = got[:9]
        assert row_tol == pytest.approx(want.row_tol, rel=1e-14, abs=0.0)
        np.testing.assert_allclose(Je, want.J[want.eq], rtol=1e-14, atol=0)
        np.testing.assert_allclose(be, want.lo[want.eq], rtol=1e-14, atol=0)
        np.testing.assert_allclose(Ji, want.J[~want.eq], rtol=1e-14, atol=0)
        np.testing.assert_allclose(li, want.lo[~want.eq], rtol=1e-14, atol=0)
        np.testing.assert_allclose(ui, want.hi[~want.eq], rtol=1e-14, atol=0)
        # hard rows scaled to norm 1, a soft level's largest row to norm 1
        norms = np.linalg.norm(np.vstack([Je, Ji]), axis=1)
        if level.hard:
            np.testing.assert_allclose(norms, 1.0, rtol=1e-14)
        else:
            assert norms.max() == pytest.approx(1.0, rel=1e-14)


def level_qp_rows(rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """A level QP's rows at ``x``: held rows zero past column ``r``, then slack rows."""
    r = int(rng.integers(1, 8))
    mi = int(rng.integers(0, 5))
    nc = int(rng.integers(0, 12))
    nx = r + mi
    C = np.zeros((nc + mi, nx))
    C[:nc, :r] = sparse_matrix(rng, nc, r)
    if nc > 2 and rng.random() < 0.4:
        C[1] = -2.0 * C[0]  # dependent held rows
    C[nc:, :r] = rng.standard_normal((mi, r))
    C[nc + np.arange(mi), r + np.arange(mi)] = -1.0
    x = rng.standard_normal(nx) * (rng.random(nx) < 0.7)
    Cx = C @ x
    lo = Cx - rng.uniform(0.0, 1.0, nc + mi)
    hi = Cx + rng.uniform(0.0, 1.0, nc + mi)
    at_lo = rng.random(nc + mi) < 0.35
    at_hi = ~at_lo & (rng.random(nc + mi) < 0.35)
    lo[at_lo] = Cx[at_lo] - rng.choice([0.0, 1e-12], int(at_lo.sum()))
    hi[at_hi] = Cx[at_hi] + rng.choice([0.0, 1e-12], int(at_hi.sum()))
    lo[rng.random(nc + mi) < 0.15] = -np.inf
    hi[rng.random(nc + mi) < 0.15] = np.inf
    if nc and rng.random() < 0.15:
        lo[0] = hi[0] = Cx[0]  # an equality row first: the held rows' counts are separate
    return C, lo, hi, x, np.int64(nc), r


def test_one_guess_pass_gives_the_held_rows_vertex_test() -> None:
    rng = np.random.default_rng(5)
    with_equalities = 0
    vertices = 0
    for trial in range(3000):
        C, lo, hi, x, nc, r = level_qp_rows(rng)
        m = C.shape[0]
        start = np.full(m + 1, 7, dtype=np.int64)
        tight, rank, held_tight, held_rank, equalities = cascade._guess_rows(
            C, lo, hi, x, 1e-9, start, nc
        )
        alone = np.full(m + 1, 7, dtype=np.int64)
        want = cascade._working_guess(C, lo, hi, x, 1e-9, alone)
        assert (tight, rank) == want, trial
        np.testing.assert_array_equal(start, alone)
        assert equalities == int((lo == hi).sum())
        if equalities:
            with_equalities += 1
            continue  # taken before the held rows: the cascade counts those alone
        pin = np.zeros(m + 1, dtype=np.int64)
        held = cascade._working_guess(
            np.ascontiguousarray(C[:nc, :r]), lo[:nc], hi[:nc], x[:r], 1e-9, pin
        )
        assert (held_tight, held_rank) == held, trial
        # and against numpy: the tight held rows and their rank in z
        with np.errstate(invalid="ignore"):
            Cx = C[:nc] @ x
            up = np.isfinite(hi[:nc]) & (hi[:nc] - Cx <= 1e-9 * (1 + np.abs(hi[:nc])))
            low = np.isfinite(lo[:nc]) & (Cx - lo[:nc] <= 1e-9 * (1 + np.abs(lo[:nc])))
        rows = up | low
        assert held_tight == int(rows.sum())
        assert held_rank == (np.linalg.matrix_rank(C[:nc, :r][rows]) if rows.any() else 0)
        vertices += held_rank == r and held_tight > r
    assert with_equalities > 100 and vertices > 100  # both branches exercised


def kkt_reference(H, f, C, lo, hi, x, lam) -> tuple[bool, bool]:
    """The KKT certificate and the round-off test, in numpy (the docstrings' formulas)."""
    x_inf = np.abs(x).max(initial=0.0)
    Hx = H @ x
    t_d = 1e-10 * (1.0 + np.abs(Hx).max(initial=0.0) + np.abs(f).max(initial=0.0))
    stationary = np.abs(Hx + f + C.T @ lam).max(initial=0.0) <= t_d
    Cx = C @ x
    norms = np.linalg.norm(C, axis=1)
    scale = 1e-9 * (1.0 + norms * (1.0 + x_inf))
    tight = 1e-12 * (1.0 + norms * x_inf)
    with np.errstate(invalid="ignore"):
        t_lo = scale * (1.0 + np.abs(lo))
        t_hi = scale * (1.0 + np.abs(hi))
        primal = np.all(~np.isfinite(lo) | (lo - Cx <= t_lo)) and np.all(
            ~np.isfinite(hi) | (Cx - hi <= t_hi)
        )
        at_lo = np.isfinite(lo) & (Cx - lo <= t_lo)
        at_hi = np.isfinite(hi) & (hi - Cx <= t_hi)
        exact = np.all(~np.isfinite(lo) | (lo - Cx <= tight * (1.0 + np.abs(lo)))) and np.all(
            ~np.isfinite(hi) | (Cx - hi <= tight * (1.0 + np.abs(hi)))
        )
    ineq = lo != hi
    wrong = ineq & (((lam > t_d) & ~at_hi) | ((lam < -t_d) & ~at_lo))
    return bool(stationary and primal and not wrong.any()), bool(exact)


def test_kkt_residuals_are_the_certificate_and_the_round_off_test() -> None:
    rng = np.random.default_rng(6)
    counts = np.zeros((2, 2), dtype=int)
    for trial in range(3000):
        C, lo, hi, x, _nc, _r = level_qp_rows(rng)
        m, nx = C.shape
        A = rng.standard_normal((nx, nx))
        H = A @ A.T + 1e-3 * np.eye(nx)
        # multipliers on some rows at a bound (the right sign, or not), the gradient
        # that makes them stationary, then perturbations of x, lam or f
        Cx = C @ x
        lam = np.zeros(m)
        at_hi = np.isfinite(hi) & (hi - Cx <= 1e-12)
        at_lo = ~at_hi & np.isfinite(lo) & (Cx - lo <= 1e-12)
        lam[at_hi] = rng.uniform(0, 1, int(at_hi.sum()))
        lam[at_lo] = -rng.uniform(0, 1, int(at_lo.sum()))
        f = -(H @ x + C.T @ lam)
        kind = rng.integers(0, 5)
        if kind == 1:  # a point past a bound by 1e-11 (fails the round-off test only)
            x = x + 1e-11 * rng.standard_normal(nx)
        elif kind == 4:  # by 1e-5: fails both
            x = x + 1e-5 * rng.standard_normal(nx)
        elif kind == 2 and m:
            lam[rng.integers(0, m)] *= -1.0  # a wrong sign
        elif kind == 3:
            f = f + 1e-6 * rng.standard_normal(nx)
        got = daqp_c.kkt_residuals(H, f, C, lo, hi, x, lam)
        assert tuple(daqp_c.certify_kkt(H, f, C, lo, hi, x, lam)) == tuple(got[:4])
        passed, exact = kkt_reference(H, f, C, lo, hi, x, lam)
        assert (bool(got[0]), bool(got[4])) == (passed, exact), trial
        counts[int(passed), int(exact)] += 1
    assert (counts > 50).all(), counts  # every combination exercised
