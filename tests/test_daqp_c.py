"""DAQP's C API from compiled code (tpqp/kernels/daqp_c.py).

Every compiled answer is checked against daqp's own Python API (the same
solver through its Cython wrapper: same exit flags, same point and
multipliers) and against quadprog (an independent dual active-set solver: the
optimal cost, the point where the QP is well conditioned), on 10,000 QPs of
the cascade's level-QP shape; the certificate is checked by an independent
bound on the cost gap to quadprog's optimum and on points it must reject.
"""

from __future__ import annotations

import ctypes
import importlib.metadata
import importlib.util
import subprocess
import sys
from collections import Counter

import numpy as np
import pytest

daqp = pytest.importorskip("daqp")
quadprog = pytest.importorskip("quadprog")
daqp_c = pytest.importorskip("tpqp.kernels.daqp_c")

pytestmark = pytest.mark.skipif(not daqp_c.AVAILABLE, reason=daqp_c.REASON)

PLAIN = {"primal_tol": 1e-7, "iter_limit": 1000, "eps_prox": 0.0}
PROX = {"primal_tol": 1e-7, "iter_limit": 1000, "eps_prox": 1e-6}
KINDS = ("random", "wide", "degenerate", "equality", "infeasible")
REGULARIZATION = {
    "random": 1e-3,
    "wide": 1e-6,
    "degenerate": 1e-10,
    "equality": 1e-6,
    "infeasible": 1e-6,
}


def level_qp(rng: np.random.Generator, kind: str):
    """A QP of the cascade's level-QP shape in ``x = [z; w]``.

    ``H = blockdiag(A_w^T A_w + eps I, W)``, ``f = [-A_w^T b_w; 0]``; rows: held
    rows ``G z`` (one- or two-sided, infinite sides, equalities), then the
    level's inequality rows ``J z - w``. ``degenerate``: rank-deficient
    ``A_w`` with ``eps = 1e-10``, duplicated and parallel held rows, held
    equalities; ``equality``: held equality rows (more than ``r`` of them at
    times, consistent); ``infeasible``: two held rows ``0 <= g z <= 0.1`` and
    ``g z >= 0.2 + u``; ``wide``: up to 30 variables.
    """
    r = int(rng.integers(10, 31)) if kind == "wide" else int(rng.integers(1, 14))
    me, mi, mh = (int(v) for v in rng.integers(0, (8, 8, 12)))
    eps = REGULARIZATION[kind]
    Aw = rng.standard_normal((me, r))
    if kind == "degenerate" and me > 1:
        Aw[1] = Aw[0] * rng.uniform(-2, 2)
    n = r + mi
    H = np.zeros((n, n))
    H[:r, :r] = Aw.T @ Aw + eps * np.eye(r)
    H[r:, r:] = np.diag(rng.uniform(0.5, 2.0, mi)) if kind == "random" else np.eye(mi)
    f = np.zeros(n)
    f[:r] = -Aw.T @ rng.standard_normal(me)
    G = rng.standard_normal((mh, r))
    g0 = G @ (0.3 * rng.standard_normal(r))
    hlo = g0 - rng.uniform(0, 0.5, mh)
    hhi = g0 + rng.uniform(0, 0.5, mh)
    side = rng.random(mh)
    hlo[side < 0.2] = -np.inf
    hhi[(side >= 0.2) & (side < 0.4)] = np.inf
    if kind in ("equality", "degenerate"):
        eq = rng.random(mh) < 0.3
        hlo[eq] = hhi[eq] = g0[eq]
    if kind == "degenerate" and mh > 2:
        G[1], hlo[1], hhi[1] = G[0], hlo[0], hhi[0]  # duplicated
        G[2], hlo[2], hhi[2] = 2.0 * G[0], 2.0 * hlo[0], 2.0 * hhi[0]  # parallel
    if kind == "infeasible" and mh > 1:
        G[1] = G[0]
        hlo[0], hhi[0] = 0.0, 0.1
        hlo[1], hhi[1] = 0.2 + rng.uniform(0, 1), np.inf
    J = rng.standard_normal((mi, r))
    li = rng.uniform(-1.5, 0.5, mi)
    ui = li + rng.uniform(0, 1, mi)
    ui[rng.random(mi) < 0.5] = np.inf
    C = np.zeros((mh + mi, n))
    C[:mh, :r] = G
    C[mh:, :r] = J
    C[mh:, r:] = -np.eye(mi)
    return H, f, C, np.concatenate([hlo, li]), np.concatenate([hhi, ui])


def by_quadprog(H, f, C, lo, hi):
    """quadprog's optimum, or None when it declares the rows inconsistent."""
    eq = lo == hi
    low = np.isfinite(lo) & ~eq
    up = np.isfinite(hi) & ~eq
    A = np.vstack([C[eq], C[low], -C[up]])
    b = np.concatenate([lo[eq], lo[low], -hi[up]])
    if not b.size:
        return np.linalg.solve(H, -f)
    try:
        return quadprog.solve_qp(H, -f, A.T.copy(), b, int(eq.sum()))[0]
    except ValueError:
        return None


def row_tolerance(C, lo, hi, x):
    """The polish's primal tolerance of every row at its lower and upper bound."""
    base = 1e-9 * (1.0 + np.linalg.norm(C, axis=1) * (1.0 + np.abs(x).max(initial=0.0)))
    with np.errstate(invalid="ignore"):
        return base * (1.0 + np.abs(lo)), base * (1.0 + np.abs(hi))


def violation(C, lo, hi, x):
    """Per-row bound violation of ``x`` (0 inside)."""
    Cx = C @ x
    with np.errstate(invalid="ignore"):
        return np.maximum(np.maximum(lo - Cx, Cx - hi), 0.0)


def cost(H, f, x):
    return 0.5 * x @ H @ x + f @ x


def cost_gap_bound(H, f, C, lo, hi, x, lam, y):
    """Upper bound on ``cost(x) - cost(y)`` for a feasible-to-tolerance ``y``.

    Convexity: ``cost(y) >= cost(x) + g^T (y - x)`` with
    ``g = H x + f = -C^T lam + res``; on a row with ``lam_i > 0``
    (upper bound) ``C_i x >= hi_i - t_i`` and ``C_i y <= hi_i + v_i``, so
    ``-lam_i C_i (y - x) >= -lam_i (t_i + v_i)``, and likewise at a lower bound.
    """
    t_lo, t_hi = row_tolerance(C, lo, hi, x)
    v = violation(C, lo, hi, y)
    t = np.where(lam > 0, t_hi, t_lo)
    res = H @ x + f + C.T @ lam
    return float(np.abs(lam) @ (np.nan_to_num(t) + v) + np.abs(res) @ np.abs(y - x))


def test_bound_with_the_verified_layout():
    assert importlib.metadata.version("daqp") in daqp_c.VERIFIED_VERSIONS
    assert daqp_c.REASON == ""
    # make_settings with DAQP's defaults writes the bytes daqp_default_settings writes
    library = ctypes.CDLL(importlib.util.find_spec("daqp").origin)
    buffer = ctypes.create_string_buffer(136)
    library.daqp_default_settings(buffer)
    assert daqp_c.make_settings().tobytes() == buffer.raw


def test_profile_settings_are_the_solver_tables():
    from tpqp.qp.table import solver_settings

    for profile in ("default", "low_accuracy", "high_accuracy"):
        want = solver_settings("daqp", profile)
        buf = daqp_c.profile_settings(profile)
        ints = buf.view(np.int32)
        assert buf[0] == want["primal_tol"]
        assert ints[11] == want["iter_limit"]
        assert buf[7] == want["eps_prox"]
        assert buf[14] == want["time_limit"]
    assert daqp_c.profile_settings("default", time_limit=0.25)[14] == 0.25


def test_refuses_an_unverified_version(monkeypatch):
    real = importlib.metadata.version
    monkeypatch.setattr(
        importlib.metadata, "version", lambda name: "0.10.0" if name == "daqp" else real(name)
    )
    ok, reason = daqp_c._bind()
    assert not ok
    assert "daqp 0.10.0" in reason and "0.11.0" in reason


def test_an_unverified_version_returns_unavailable_without_a_call():
    code = (
        "import importlib.metadata as m\n"
        "real = m.version\n"
        "m.version = lambda name: '0.10.0' if name == 'daqp' else real(name)\n"
        "import numpy as np\n"
        "from tpqp.kernels import daqp_c as d\n"
        "assert not d.AVAILABLE and '0.10.0' in d.REASON\n"
        "w = d.make_workspace(2, 1)\n"
        "out = d.solve_dense(np.eye(2), np.ones(2), np.ones((1, 2)), np.zeros(1),"
        " np.ones(1), d.make_settings(), *w)\n"
        "print(out[2])\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert int(done.stdout.split()[-1]) == daqp_c.EXIT_UNAVAILABLE


def test_matches_daqp_and_quadprog_on_10000_level_qps():
    rng = np.random.default_rng(20261219)
    settings = daqp_c.make_settings(**PLAIN)
    work = daqp_c.make_workspace(40, 40)
    seen = Counter()
    for k in range(10_000):
        kind = KINDS[k % len(KINDS)]
        H, f, C, lo, hi = level_qp(rng, kind)
        x, lam, flag, _ = daqp_c.solve_dense(H, f, C, lo, hi, settings, *work)
        x, lam = x.copy(), lam.copy()
        sense = np.where(lo == hi, daqp_c.SENSE_EQUALITY, 0).astype(np.intc)
        x_py, _, flag_py, info = daqp.solve(H, f, C, hi, lo, sense, **PLAIN)
        assert flag == flag_py, (k, kind)
        seen[kind, flag] += 1
        xq = by_quadprog(H, f, C, lo, hi)
        if kind == "infeasible" and flag != 1:
            assert flag == -1 and xq is None, k  # infeasible by construction
            continue
        if flag != 1:
            continue  # DAQP's failure on a degenerate QP: the same as daqp.solve's
        scale = 1.0 + np.abs(x_py).max(initial=0.0)
        assert np.abs(x - x_py).max(initial=0.0) <= 1e-9 * scale, k
        assert np.abs(lam - info["lam"]).max(initial=0.0) <= 1e-9 * (
            1 + np.abs(lam).max(initial=0.0)
        ), k
        passed, stationarity, primal, dual = daqp_c.certify_kkt(H, f, C, lo, hi, x, lam)
        # the certificate's residuals, recomputed
        t_lo, t_hi = row_tolerance(C, lo, hi, x)
        Cx = C @ x
        with np.errstate(invalid="ignore"):
            over = np.maximum(lo - t_lo - Cx, Cx - hi - t_hi)
        assert primal == pytest.approx(max(over.max(initial=0.0), 0.0), rel=1e-6, abs=1e-13), k
        residual = np.abs(H @ x + f + C.T @ lam).max(initial=0.0)
        terms = 1.0 + np.abs(H @ x).max(initial=0.0) + np.abs(C.T @ lam).max(initial=0.0)
        assert abs(stationarity - residual) <= 1e-13 * (terms + np.abs(f).max(initial=0.0)), k
        if not passed:
            # DAQP's optimum off by more than the polish's tolerances (a row
            # past its bound, a multiplier on a row not at its bound): the
            # cascade polishes these
            seen[kind, "not certified"] += 1
            assert kind == "degenerate", (k, kind, stationarity, primal, dual)
            continue
        if xq is None:
            seen[kind, "quadprog inconsistent, certified feasible"] += 1
            continue
        # no feasible point is cheaper than the certified one (up to the bound)
        gap = cost(H, f, x) - cost(H, f, xq)
        assert gap <= cost_gap_bound(H, f, C, lo, hi, x, lam, xq) + 1e-13 * scale, k
        if kind == "random":  # well conditioned: the optimum is unique
            assert np.abs(x - xq).max(initial=0.0) <= 1e-9 * (1.0 + np.abs(xq).max()), k
    assert sum(v for key, v in seen.items() if key[1] == 1) >= 8000, seen
    assert seen["infeasible", -1] >= 1000, seen
    assert seen["degenerate", "not certified"] <= 20, seen


def test_proximal_mode_matches_daqp_and_its_certified_answers_are_optimal():
    rng = np.random.default_rng(7)
    settings = daqp_c.make_settings(**PROX)
    work = daqp_c.make_workspace(40, 40)
    certified = 0
    for k in range(1500):
        kind = ("degenerate", "equality", "wide")[k % 3]
        H, f, C, lo, hi = level_qp(rng, kind)
        x, lam, flag, _ = daqp_c.solve_dense(H, f, C, lo, hi, settings, *work)
        x, lam = x.copy(), lam.copy()
        sense = np.where(lo == hi, daqp_c.SENSE_EQUALITY, 0).astype(np.intc)
        x_py, _, flag_py, _ = daqp.solve(H, f, C, hi, lo, sense, **PROX)
        assert flag == flag_py, k
        if flag != 1:
            continue
        assert np.abs(x - x_py).max(initial=0.0) <= 1e-9 * (1.0 + np.abs(x_py).max(initial=0.0)), k
        passed = daqp_c.certify_kkt(H, f, C, lo, hi, x, lam)[0]
        xq = by_quadprog(H, f, C, lo, hi)
        if passed and xq is not None:
            certified += 1
            gap = cost(H, f, x) - cost(H, f, xq)
            assert gap <= cost_gap_bound(H, f, C, lo, hi, x, lam, xq) + 1e-13, k
    # the proximal iterate's stationarity is off by eps_prox (x - x_prev): some
    # answers are not certified (the cascade polishes those), most are
    assert certified >= 600


def test_certificate_rejects_what_is_not_optimal():
    rng = np.random.default_rng(3)
    settings = daqp_c.make_settings(**PLAIN)
    work = daqp_c.make_workspace(40, 40)
    checked = Counter()
    for _ in range(600):
        H, f, C, lo, hi = level_qp(rng, "random")
        x, lam, flag, _ = daqp_c.solve_dense(H, f, C, lo, hi, settings, *work)
        if flag != 1:
            continue
        x, lam = x.copy(), lam.copy()
        xq = by_quadprog(H, f, C, lo, hi)
        # a step off the optimum: costlier or infeasible (quadprog's optimum
        # says which), and never certified
        y = x + 1e-3 * rng.standard_normal(x.shape[0])
        worse = (
            cost(H, f, y) > cost(H, f, xq) + 1e-12 or violation(C, lo, hi, y).max(initial=0.0) > 0
        )
        assert worse
        assert not daqp_c.certify_kkt(H, f, C, lo, hi, y, lam)[0]
        checked["moved"] += 1
        # a multiplier of the wrong sign on an inequality row at its bound
        rows = np.flatnonzero((np.abs(lam) > 1e-6) & (lo != hi))
        if rows.size:
            bad = lam.copy()
            bad[rows[0]] = -bad[rows[0]]
            passed, _, _, dual = daqp_c.certify_kkt(H, f, C, lo, hi, x, bad)
            assert not passed and dual > 0
            checked["sign"] += 1
        # a point outside a bound
        if C.shape[0] and np.isfinite(hi[0]):
            out = np.linalg.lstsq(C[:1], hi[:1] + 1e-3, rcond=None)[0]
            passed, _, primal, _ = daqp_c.certify_kkt(H, f, C, lo, hi, out, lam)
            assert not passed and primal > 0
            checked["outside"] += 1
    assert min(checked.values()) >= 100, checked


def test_infinite_bounds_and_no_rows():
    H = np.diag([2.0, 4.0])
    f = np.array([-2.0, 4.0])
    work = daqp_c.make_workspace(2, 2)
    settings = daqp_c.make_settings(**PLAIN)
    # no rows: the unconstrained optimum -H^-1 f
    x, lam, flag, _ = daqp_c.solve_dense(
        H, f, np.zeros((0, 2)), np.zeros(0), np.zeros(0), settings, *work
    )
    assert flag == 1 and np.allclose(x, [1.0, -1.0], rtol=0, atol=1e-15) and lam.shape == (0,)
    # x1 + x2 >= 1 (upper +inf), x1 <= 0.5 (lower -inf): closed form by hand
    C = np.array([[1.0, 1.0], [1.0, 0.0]])
    lo = np.array([1.0, -np.inf])
    hi = np.array([np.inf, 0.5])
    x, lam, flag, _ = daqp_c.solve_dense(H, f, C, lo, hi, settings, *work)
    # both rows active: x = (0.5, 0.5); H x + f + C^T lam = 0 gives lam
    assert flag == 1
    assert np.allclose(x, [0.5, 0.5], rtol=0, atol=1e-14)
    assert np.allclose(lam, [-6.0, 7.0], rtol=0, atol=1e-12)
    assert daqp_c.certify_kkt(H, f, C, lo, hi, x, lam)[0]


def test_arrays_daqp_cannot_read_are_refused():
    H = np.eye(3)
    f = np.ones(3)
    C = np.ones((2, 3))
    lo, hi = np.zeros(2), np.ones(2)
    settings = daqp_c.make_settings(**PLAIN)
    work = daqp_c.make_workspace(3, 2)
    bad = daqp_c.EXIT_BAD_INPUT
    assert daqp_c.solve_dense(H, f, C, lo, hi, settings, *work)[2] == 1
    wide = np.ones((2, 6))[:, ::2]  # a strided view: DAQP would read the wrong entries
    assert daqp_c.solve_dense(H, f, wide, lo, hi, settings, *work)[2] == bad
    single = np.ones((2, 3), dtype=np.float32)
    assert daqp_c.solve_dense(H, f, single, lo, hi, settings, *work)[2] == bad
    assert daqp_c.solve_dense(H, f[:2], C, lo, hi, settings, *work)[2] == bad
    assert daqp_c.solve_dense(H, f, C, lo, hi, settings[:10], *work)[2] == bad
    small = daqp_c.make_workspace(2, 2)
    assert daqp_c.solve_dense(H, f, C, lo, hi, settings, *small)[2] == bad
    problem, result, x, lam, sense = work
    wrong = sense.astype(np.int64)
    assert daqp_c.solve_dense(H, f, C, lo, hi, settings, problem, result, x, lam, wrong)[2] == bad


def test_set_time_limit_writes_the_time_limit():
    settings = daqp_c.make_settings(**PLAIN)
    daqp_c.set_time_limit(settings, 0.125)
    assert settings[14] == 0.125
    assert (
        daqp_c.make_settings(time_limit=0.125).tobytes()
        == daqp_c.make_settings(0.000001, 10000, -1e-6, 0.125).tobytes()
    )
