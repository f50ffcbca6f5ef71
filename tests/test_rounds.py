"""The de-bias rounds of a level QP, solved on the working set of its exact answer.

A level QP carries ``epsilon ||z||^2`` to be strictly convex; up to three
proximal rounds ``f - epsilon [z_j; 0]`` remove its bias. Each round is solved
on the working set of the last exact point with one factorization
(:func:`tpqp.kernels.levelqp.working_set_rounds`, certified round by round); a
round that fails its certificate is solved in full (the polish, or the C
solver in the compiled cascade). Checked here: the compiled twin against the
numpy reference, the rounds against the same rounds each solved in full by
the polish (a second algorithm), their end point against the unregularized
optimum computed by quadprog, and a level whose working set changes during
the rounds (the fallback taken, its answer known in closed form).
"""

from __future__ import annotations

import numpy as np
import pytest

import tpqp
from tpqp import Level
from tpqp.kernels import levelqp

pytest.importorskip("numba")
quadprog = pytest.importorskip("quadprog")
compiled = pytest.importorskip("tpqp.kernels.levelqp_numba")

EPS = 1e-10  # the cascade's default regularization
ACT_TOL = 1e-5  # the cascade's working-set tolerance, 100 tol (default profile)


def level_qp(rng: np.random.Generator, degenerate: bool, sigma_min: float = 0.0):
    """A QP shaped as the cascade's level QPs, with its feasible start.

    ``x = [z; w]``: a least-squares cost ``||A z - b||^2`` plus ``epsilon
    ||z||^2`` in ``z`` (``r`` entries), a unit cost on one slack ``w_i`` per
    inequality row ``J_i z - w_i`` in ``[l_i, u_i]``, and held rows ``G z`` in
    bounds around 0 (``z = 0`` with the rows' current slack is feasible).
    Degenerate: rank-deficient or nearly singular ``A`` (singular values down
    to 1e-5, where the bias is of the size of ``z``), repeated and dependent
    held rows, held rows tight at 0 (a degenerate vertex). ``sigma_min > 0``:
    ``A`` of full column rank with its singular values at least ``sigma_min``.
    """
    r = int(rng.integers(1, 10))
    mi = int(rng.integers(0, 6))
    mh = int(rng.integers(0, 9))
    if sigma_min > 0.0:
        U = np.linalg.qr(rng.standard_normal((r + 2, r)))[0]
        V = np.linalg.qr(rng.standard_normal((r, r)))[0]
        A = U @ np.diag(rng.uniform(sigma_min, 3.0, r)) @ V.T
    else:
        me = int(rng.integers(1, r + 3))
        A = rng.standard_normal((me, r))
        if degenerate:
            U, s, Vt = np.linalg.svd(A, full_matrices=False)
            s = s * 10.0 ** rng.uniform(-5, 0, s.shape[0])
            s[rng.random(s.shape[0]) < 0.3] = 0.0
            A = (U * s) @ Vt
    b = 2.0 * rng.standard_normal(A.shape[0])
    nx = r + mi
    H = np.zeros((nx, nx))
    H[:r, :r] = A.T @ A + EPS * np.eye(r)
    H[r:, r:] = np.eye(mi)
    f = np.zeros(nx)
    f[:r] = -A.T @ b
    G = rng.standard_normal((mh, r))
    glo = -rng.uniform(0.0, 1.0, mh)
    ghi = rng.uniform(0.0, 1.0, mh)
    if degenerate and mh > 3:
        G[1] = G[0]
        G[2] = G[0] - G[3]
        tight = rng.random(mh) < 0.5
        glo[tight] = 0.0
        glo[1], ghi[1] = glo[0], ghi[0]
    glo[rng.random(mh) < 0.2] = -np.inf
    ghi[rng.random(mh) < 0.2] = np.inf
    J = rng.standard_normal((mi, r))
    t = rng.uniform(-1.5, 1.5, mi)
    li, ui = t - rng.uniform(0.0, 0.5, mi), t + rng.uniform(0.0, 0.5, mi)
    li[rng.random(mi) < 0.3] = -np.inf
    C = np.zeros((mh + mi, nx))
    C[:mh, :r] = G
    C[mh:, :r] = J
    C[mh:, r:] = -np.eye(mi)
    lo = np.concatenate([glo, li])
    hi = np.concatenate([ghi, ui])
    x0 = np.zeros(nx)
    x0[r:] = -np.clip(0.0, li, ui)  # J 0 - w inside [l, u]
    return H, f, C, lo, hi, x0, r


def exact_answer(qp):
    """The level QP's exact optimum: the numpy primal active set from ``x0``."""
    H, f, C, lo, hi, x0, _ = qp
    x, code, _, _ = levelqp.polish_qp(H, f, C, lo, hi, x0, x0, ACT_TOL, 0, 20 * (len(f) + len(lo)))
    return x if code in levelqp.POLISH_EXACT else None


def full_rounds(qp, x):
    """The rounds before this change: each solved in full by the numpy polish."""
    H, f, C, lo, hi, x0, r = qp
    for _ in range(3):
        g = f.copy()
        g[:r] -= EPS * x[:r]
        xr, code, _, _ = levelqp.polish_qp(H, g, C, lo, hi, x, x0, ACT_TOL, 8, 20 * len(f))
        if code not in levelqp.POLISH_EXACT:
            break
        step = np.abs(xr - x).max()
        x = xr
        if step <= 1e-14 * (1.0 + np.abs(x).max()):
            break
    return x


def unregularized_cost(qp, x) -> float:
    """The level's cost without ``epsilon ||z||^2``, which the rounds never increase.

    Each round is a proximal step, ``x_{j+1} = argmin c(x) + epsilon/2 ||z - z_j||^2``
    over the level QP's feasible set (on the working set it is certified on, or in
    full), so ``c(x_{j+1}) + epsilon/2 ||z_{j+1} - z_j||^2 <= c(x_j)``.
    """
    H, f, _, _, _, _, r = qp
    H0 = H.copy()
    H0[:r, :r] -= EPS * np.eye(r)
    return float(0.5 * x @ H0 @ x + f @ x)


def feasible(qp, x) -> bool:
    _, _, C, lo, hi, _, _ = qp
    Cx = C @ x
    t = 1e-9 * (1.0 + np.abs(x).max()) * (1.0 + np.linalg.norm(C, axis=1))
    return bool(
        np.all(Cx >= lo - t * (1 + np.abs(lo))) and np.all(Cx <= hi + t * (1 + np.abs(hi)))
    )


def descends(qp, x, xr) -> bool:
    """``xr`` is feasible and no worse than ``x`` for the unregularized cost."""
    c, cr = unregularized_cost(qp, x), unregularized_cost(qp, xr)
    return feasible(qp, xr) and cr <= c + 1e-10 * (1.0 + abs(c))


def cases(seed: int, count: int):
    """``count`` level QPs with an exact answer, random and degenerate ones alternating."""
    rng = np.random.default_rng(seed)
    found = 0
    while found < count:
        qp = level_qp(rng, degenerate=bool(found % 2))
        x = exact_answer(qp)
        if x is None:
            continue
        found += 1
        yield qp, x


#: below this condition number of ``H`` the round-off of two factorizations of the
#: same QP stays under 1e-10 of the point; above it (degenerate levels, ``sigma^2``
#: near ``epsilon``) two exact solvers' points differ by about ``cond(H) 1e-16``
WELL_CONDITIONED = 1e6


@pytest.mark.parametrize("act_tol", [1e-9, ACT_TOL])
def test_compiled_rounds_match_the_numpy_reference(act_tol):
    """Same rounds taken, same stop, same working set and the same point (to 1e-10)
    where ``H`` is well conditioned, on 1200 random and degenerate level QPs; the
    whole de-bias loop too. On every QP both kernels' points are feasible and
    descend the unregularized cost."""
    settled = compared = 0
    for qp, x in cases(0, 1200):
        H, f, C, lo, hi, x0, r = qp
        scale = 1.0 + np.abs(x).max()
        well = np.linalg.cond(H) < WELL_CONDITIONED
        a = levelqp.working_set_rounds(H, f, C, lo, hi, x.copy(), f, act_tol, EPS, r, 3)
        b = compiled.working_set_rounds(H, f, C, lo, hi, x.copy(), f, act_tol, EPS, r, 3)
        assert descends(qp, x, a[0]) and descends(qp, x, b[0])
        if well:
            assert a[1:] == b[1:], (a[1:], b[1:])
            np.testing.assert_allclose(b[0], a[0], rtol=0, atol=1e-10 * scale)
        settled += bool(a[2])
        a = levelqp.unbias_level(H, f, C, lo, hi, x.copy(), x0, act_tol, EPS, r)
        b = compiled.unbias_level(H, f, C, lo, hi, x.copy(), x0, act_tol, EPS, r)
        assert descends(qp, x, a[0]) and descends(qp, x, b[0])
        if well:
            assert a[1:] == b[1:], (a[1:], b[1:])
            np.testing.assert_allclose(b[0], a[0], rtol=0, atol=1e-10 * scale)
            compared += 1
    # the rounds settled on the working set on most QPs (the fallback: tests below)
    assert settled > 600 and compared > 300, (settled, compared)


def test_rounds_on_the_working_set_match_rounds_solved_in_full():
    """The same three rounds, each solved in full by the polish (its own QR, phase 1
    and phase 2: a second algorithm): the same point where ``H`` is well
    conditioned; both feasible and descending the unregularized cost everywhere."""
    compared = 0
    for qp, x in cases(1, 1000):
        H, f, C, lo, hi, x0, r = qp
        fast, _, _, _ = compiled.unbias_level(H, f, C, lo, hi, x.copy(), x0, ACT_TOL, EPS, r)
        slow = full_rounds(qp, x.copy())
        assert descends(qp, x, fast) and descends(qp, x, slow)
        if np.linalg.cond(H) < WELL_CONDITIONED:
            scale = 1.0 + np.abs(slow).max()
            np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-10 * scale)
            compared += 1
    assert compared > 300, compared


def test_rounds_end_at_the_unregularized_optimum():
    """Where ``A`` has full column rank (singular values >= 0.05), the level QP
    without ``epsilon ||z||^2`` is strictly convex: three rounds shrink the bias by
    ``(epsilon / sigma^2)^3`` to round-off, so the end point is quadprog's optimum
    of the unregularized QP. The exact answer before the rounds is not."""
    rng = np.random.default_rng(2)
    compared = biased = 0
    while compared < 300:
        qp = level_qp(rng, degenerate=False, sigma_min=0.05)
        x = exact_answer(qp)
        if x is None:
            continue
        H, f, C, lo, hi, x0, r = qp
        H0 = H.copy()
        H0[:r, :r] -= EPS * np.eye(r)
        upper, lower = np.isfinite(hi), np.isfinite(lo)
        Gq = np.vstack([-C[upper], C[lower]]).T
        bq = np.concatenate([-hi[upper], lo[lower]])
        if not bq.size:  # no finite bound: the unconstrained optimum
            optimum = np.linalg.solve(H0, -f)
        else:
            try:
                optimum = quadprog.solve_qp(H0, -f, np.ascontiguousarray(Gq), bq, 0)[0]
            except ValueError:  # quadprog's "inconsistent" on tight rows: not compared
                continue
        xr, _, _, _ = compiled.unbias_level(H, f, C, lo, hi, x.copy(), x0, ACT_TOL, EPS, r)
        scale = 1.0 + np.abs(optimum).max()
        np.testing.assert_allclose(xr, optimum, rtol=0, atol=1e-9 * scale)
        biased += np.abs(x - optimum).max() > 1e-11 * scale
        compared += 1
    assert biased > 0  # the rounds have a bias to remove


def moving_face(sigma: float, bias: float):
    """Two variables, ``min (z_1)^2 + (sigma z_2 - sigma)^2 + epsilon ||z||^2`` under a
    held row ``z_2 <= 1 - bias / 2``.

    The regularized optimum ``z_2 = sigma^2 / (sigma^2 + epsilon)``, about
    ``1 - bias`` for ``bias = epsilon / sigma^2``, leaves the row inactive; the
    first round moves ``z_2`` to about ``1 - bias^2``, past it: the working set
    changes, and the unregularized optimum is ``(0, 1 - bias / 2)`` on the row.
    """
    A = np.diag([1.0, sigma])
    b = np.array([0.0, sigma])
    H = A.T @ A + EPS * np.eye(2)
    f = -A.T @ b
    C = np.array([[0.0, 1.0]])
    lo, hi = np.array([-np.inf]), np.array([1.0 - bias / 2])
    return H, f, C, lo, hi, np.zeros(2), 2


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
def test_a_round_that_changes_the_working_set_is_solved_in_full(kernel):
    sigma = 5e-4
    bias = EPS / sigma**2  # 4e-4
    qp = moving_face(sigma, bias)
    H, f, C, lo, hi, x0, r = qp
    x = exact_answer(qp)
    assert x is not None and hi[0] - x[1] > 2 * ACT_TOL * (1 + hi[0])  # inactive: not in W
    functions = levelqp if kernel == "numpy" else compiled
    # on the answer's working set (empty) the first round leaves the row: refused
    xw, taken, settled, active = functions.working_set_rounds(
        H, f, C, lo, hi, x.copy(), f, ACT_TOL, EPS, r, 3
    )
    assert (taken, settled, active) == (0, False, 0)
    np.testing.assert_array_equal(xw, x)
    # the polish solves that round (onto the row), then one round on the new
    # working set finds nothing to move: the failed attempt, its polish and the
    # settled round are three QPs
    xr, used, calls, active = functions.unbias_level(
        H, f, C, lo, hi, x.copy(), x0, ACT_TOL, EPS, r
    )
    assert calls == 3 and used > 0 and active == 1
    np.testing.assert_allclose(xr, [0.0, 1.0 - bias / 2], rtol=0, atol=1e-15)


@pytest.mark.parametrize("name", ["hqp", "hqp-daqp", "hqp-quadprog"])
def test_the_compiled_cascade_takes_the_fallback_round(name):
    """The same level QP in a cascade: a satisfied hard row ``y_2 <= 1 - bias / 2``
    (held), then ``y_1 = 0`` and ``sigma y_2 = sigma``. Compiled (the C solver's
    round solved by that solver) and the numpy reference end at the same known
    point; the QP count is the first answer, the failed round, its full solve and
    the settled round."""
    sigma = 5e-4
    bias = EPS / sigma**2
    levels = [
        Level(
            np.array([[0.0, 1.0]]), lower=[-np.inf], upper=[1.0 - bias / 2], hard=True, name="wall"
        ),
        Level(np.diag([1.0, sigma]), [0.0, sigma], name="target"),
    ]
    solver = tpqp.Solver(name, on_failure="return")
    if not solver.backend.compiled:
        pytest.skip(f"{name}: no compiled cascade")
    solver.backend.warmup()
    a = solver.solve(levels)
    b = tpqp.Solver(name, on_failure="return", kernel="numpy").solve(levels)
    assert a.ok and b.ok and "kernel_fallback" not in a.extras
    # the wall is held with the cascade's margin for exact answers, 1e-10
    expected = [0.0, 1.0 - bias / 2 + 1e-10]
    np.testing.assert_allclose(a.ydot, expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(b.ydot, expected, rtol=0, atol=1e-15)
    assert a.extras["paths"][1].startswith("qp:")
    assert a.qp_calls == 4
