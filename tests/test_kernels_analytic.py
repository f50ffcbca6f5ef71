"""The compiled level loops of tp and icat against their numpy references.

The numpy loop of each backend (``kernel="numpy"``) is the specification;
the numba kernel must reproduce it on random, degenerate and conflicting
stacks: answer, partial answer and ranks. Agreement is to
``1e-10 * max(1, |ydot|_inf)``: both run the same operations in the same
order, but LAPACK's SVD and eigen decomposition are reached through two
different bindings (numpy's and numba's), which may order the work inside
the routine differently and return factors that differ in round-off (and,
for equal singular values or eigenvalues, in the basis of the eigenspace,
which cancels in the products ``V f(S) V^T``).

One exception, measured: iCAT without regularization
(``reg_form="additive", reg_max=0, eta=0``). There ``f(s) = 1/s`` is
applied to every eigenvalue above the zero cut ``max(m, n) eps ||J||^2``,
including eigenvalues of ``Y Y^T`` near 1e-11 (activations below 1e-3, whose
eigenvectors LAPACK determines only to ``eps s_max / s``, about 1e-5) and
round-off eigenvalues of levels whose space is used up, just above the cut.
The answer then depends on round-off: numpy computes ``Y @ Y.T`` with BLAS
``syrk`` and the compiled loop with ``gemm`` (2e-22 apart), the compiled
loop takes a Cholesky solve where the Gram matrix is well conditioned, and
the answers differ by up to 2e-6. That is the conditioning of the
unregularized inverse, not the kernel: such stacks (activations below 1e-3)
are left out for that configuration, and on the others a difference above
1e-10 must stay within 10x of the numpy reference's own change under a
relative perturbation of 1e-15 of ``J`` (the regularized forms agree to
3e-13 on every stack).
"""

import subprocess
import sys

import numpy as np
import pytest

import tpqp
from tpqp import Level
from tpqp.backends.tp_ import pack
from tpqp.problems import degenerate_stack, mixed_stack, random_matrix

#: (backend, options, smallest positive activation compared, round-off sensitive);
#: see the module docstring.
CONFIGS = [
    ("tp", {"pinv": "exact"}, 0.0, False),
    ("tp", {"pinv": "dls", "damping": 0.05}, 0.0, False),
    ("tp", {"pinv": "svd", "reg_threshold": 0.1, "reg_max": 0.05}, 0.0, False),
    ("icat", {}, 0.0, False),
    ("icat", {"reg_form": "additive", "eta": 1e-3}, 0.0, False),
    ("icat", {"reg_form": "additive", "reg_max": 0.0, "eta": 0.0}, 1e-3, True),
    ("icat", {"reg_form": "damped", "reg_threshold": 0.5, "reg_max": 0.2, "eta": 0.0}, 0.0, False),
]


def random_activation(rng, m):
    """Activations of every kind: ones, fractional, zeros, tiny, near iCAT's thresholds."""
    kind = int(rng.integers(0, 6))
    if kind == 0:
        return np.ones(m)
    if kind == 1:
        return rng.uniform(0.0, 1.0, m)
    if kind == 2:  # some rows off
        return np.where(rng.uniform(size=m) < 0.5, 0.0, rng.uniform(0.05, 1.0, m))
    if kind == 3:  # all off
        return np.zeros(m)
    if kind == 4:  # tiny: a^2 |J|^2 near the damped zero cut 1e-8
        return rng.choice([1e-300, 1e-12, 1e-9, 1e-8, 1.0], m)
    return rng.uniform(0.005, 0.02, m)  # a |J|^2 around the 0.01 threshold


def random_stack(rng):
    """Random sizes; conflicts (more rows than n) and zero rows included."""
    n = int(rng.choice([3, 6, 9, 13]))
    levels = []
    for k in range(int(rng.integers(1, 7))):
        m = int(rng.integers(0, 7))
        kind = int(rng.integers(0, 4))
        if kind == 0 and m > 1:
            J = random_matrix(rng, m, n, rank=int(rng.integers(0, min(m, n))))
        elif kind == 1 and m:
            J = rng.standard_normal((m, n))
            J[int(rng.integers(0, m))] = 0.0
        else:
            J = rng.standard_normal((m, n))
        levels.append(
            Level(J, rng.uniform(-1, 1, m), activation=random_activation(rng, m), name=f"r{k}")
        )
    if rng.uniform() < 0.5:
        levels = tpqp.with_minimum_velocity(levels)
    return levels


def stacks(count=1000):
    rng = np.random.default_rng(314)
    out = []
    for i in range(count):
        if i % 4 == 3:
            levels = degenerate_stack(rng, n=int(rng.choice([6, 13])))
            if i % 8 == 7:  # fractional activations on the degenerate structure
                levels = [
                    Level(lv.J, lv.xdot, activation=random_activation(rng, lv.m)) for lv in levels
                ]
            out.append(levels)
        else:
            out.append(random_stack(rng))
    return out


STACKS = stacks()


def backend(name, kernel, options):
    return tpqp.Solver(name, kernel=kernel, **options).backend


def smallest_activation(levels):
    return min(float(lv.activation[lv.activation > 0].min(initial=1.0)) for lv in levels)


def sensitivity(ref, packed, n, rng):
    """How much the numpy reference moves under a 1e-15 relative perturbation of J."""
    J = packed[0]
    y = ref._cascade_numpy(*packed, n, 0)[0]
    moved = 0.0
    for _ in range(3):
        J2 = J * (1.0 + 1e-15 * rng.standard_normal(J.shape))
        moved = max(moved, float(np.abs(ref._cascade_numpy(J2, *packed[1:], n, 0)[0] - y).max()))
    return moved


@pytest.mark.parametrize(
    "name, options, floor, sensitive", CONFIGS, ids=[f"{c[0]}-{c[1]}" for c in CONFIGS]
)
def test_compiled_loop_equals_numpy_loop(name, options, floor, sensitive):
    fast = backend(name, "numba", options)
    ref = backend(name, "numpy", options)
    worst = 0.0
    nonzero = 0
    compared = [lv for lv in STACKS if smallest_activation(lv) >= floor]
    assert len(compared) >= 600
    for levels in compared:
        n = levels[0].n
        packed = pack([(lv.J, lv.xdot, lv.activation) for lv in levels], n)
        prefix = len(levels) // 2
        y, yp, ranks = fast._cascade_numba(*packed, n, prefix)
        y_ref, yp_ref, ranks_ref = ref._cascade_numpy(*packed, n, prefix)
        scale = max(1.0, float(np.abs(y_ref).max()))
        gap = float(np.abs(y - y_ref).max())
        if sensitive and gap > 1e-10 * scale:
            moved = sensitivity(ref, packed, n, np.random.default_rng(0))
            assert gap <= 10 * moved, (gap, moved)
            gap = 0.0
        worst = max(worst, gap / scale)
        assert np.abs(yp - yp_ref).max() <= 1e-10 * max(1.0, float(np.abs(yp_ref).max()))
        np.testing.assert_array_equal(ranks, ranks_ref)
        nonzero += bool(np.abs(y_ref).max() > 0.0)
    assert worst <= 1e-10, worst
    assert nonzero > 0.8 * len(compared)  # the stacks are not trivially zero


def structured_stacks(count=300):
    """Stacks aimed at the iCAT kernel's shortcuts, each against the numpy loop.

    Full activations while the rows so far are fewer than ``n`` (``M`` of
    rank below ``n``: the pivoted fast path), activations exactly 0 and 1
    mixed in a level, a level repeating a higher level's row (its rank
    drops), trailing levels with every activation 0 (the last active level
    is not the last level) and the closing minimum-velocity level.
    """
    rng = np.random.default_rng(2718)
    out = []
    for _ in range(count):
        n = int(rng.choice([6, 9, 13]))
        levels = []
        used = 0
        while used < n + 2:
            m = int(rng.integers(1, 4))
            J = rng.standard_normal((m, n))
            kind = int(rng.integers(0, 4))
            if kind == 1 and levels:  # repeat a row of a higher level: rank drops
                J[0] = levels[int(rng.integers(0, len(levels)))].J[0] * rng.uniform(0.5, 2.0)
            a = np.ones(m)
            if kind == 2:
                a = rng.choice([0.0, 1.0], m)
            elif kind == 3:
                a = np.where(rng.uniform(size=m) < 0.3, 0.0, rng.uniform(0.05, 1.0, m))
            levels.append(Level(J, rng.uniform(-1, 1, m), activation=a))
            used += m
        if rng.uniform() < 0.3:  # trailing levels that are off
            levels += [Level(rng.standard_normal((2, n)), np.ones(2), activation=np.zeros(2))]
        if rng.uniform() < 0.6:
            levels = tpqp.with_minimum_velocity(levels)
        out.append(levels)
    return out


@pytest.mark.parametrize(
    "options",
    [{}, {"reg_form": "additive", "eta": 1e-3}, {"reg_threshold": 0.5, "reg_max": 0.2}],
    ids=["damped", "additive", "wide-threshold"],
)
def test_icat_kernel_shortcuts_equal_numpy_loop(options):
    fast = backend("icat", "numba", options)
    ref = backend("icat", "numpy", options)
    rng = np.random.default_rng(1)
    for levels in structured_stacks():
        n = levels[0].n
        packed = pack([(lv.J, lv.xdot, lv.activation) for lv in levels], n)
        prefix = int(rng.integers(0, len(levels) + 1))
        y, yp, ranks = fast._cascade_numba(*packed, n, prefix)
        y_ref, yp_ref, ranks_ref = ref._cascade_numpy(*packed, n, prefix)
        assert np.abs(y - y_ref).max() <= 1e-10 * max(1.0, float(np.abs(y_ref).max()))
        assert np.abs(yp - yp_ref).max() <= 1e-10 * max(1.0, float(np.abs(yp_ref).max()))
        np.testing.assert_array_equal(ranks, ranks_ref)


@pytest.mark.parametrize("name", ["tp", "icat"])
def test_compiled_and_numpy_backends_agree_with_hard_boxes(name):
    rng = np.random.default_rng(27)
    scaled = 0
    for _ in range(150):
        levels = mixed_stack(rng, n=int(rng.choice([6, 13])))
        levels = levels[1:] + levels[:1]  # the box last: it is still processed first
        fast = tpqp.solve(levels, name, on_failure="return")
        ref = tpqp.solve(levels, name, kernel="numpy", on_failure="return")
        assert fast.status is ref.status
        scale = max(1.0, float(np.abs(ref.ydot).max()))
        assert np.abs(fast.ydot - ref.ydot).max() <= 1e-10 * scale
        assert fast.extras["hard_scale"] == pytest.approx(ref.extras["hard_scale"], abs=1e-10)
        scaled += fast.extras["hard_scale"] < 1.0
    assert scaled > 30  # the boxes do bind


def test_kernel_option_is_checked():
    with pytest.raises(tpqp.ProblemError, match="kernel"):
        tpqp.Solver("icat", kernel="c++")
    with pytest.raises(tpqp.ProblemError, match="hard_tol"):
        tpqp.Solver("tp", hard_tol=-1.0)


def test_import_tpqp_does_not_import_numba():
    code = (
        "import sys, tpqp, numpy as np; "
        "tpqp.solve([tpqp.Level(np.eye(2), [1.0, 2.0])], 'icat', kernel='numpy'); "
        "assert 'numba' not in sys.modules, 'numba imported'; "
        "assert 'tpqp.kernels.analytic' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("name", ["tp", "icat"])
def test_warmup_loads_the_kernel(name):
    solver = tpqp.Solver(name)
    solver.backend.warmup()
    assert "tpqp.kernels.analytic" in sys.modules
    levels = [Level(np.eye(3), [1.0, -2.0, 0.5])]
    np.testing.assert_allclose(solver.solve(levels).ydot, [1.0, -2.0, 0.5], atol=1e-14)


@pytest.mark.parametrize("name", ["tp", "icat"])
def test_solver_hot_path_equals_numpy_backend(name):
    """``Solver.solve`` (packing into reused buffers, one kernel call) vs the numpy backend."""
    fast = tpqp.Solver(name, on_failure="return")
    ref = tpqp.Solver(name, kernel="numpy", on_failure="return")
    for levels in STACKS[::3]:
        got, want = fast.solve(levels), ref.solve(levels)
        assert got.status is want.status
        scale = max(1.0, float(np.abs(want.ydot).max()))
        assert np.abs(got.ydot - want.ydot).max() <= 1e-10 * scale
        assert got.ranks == want.ranks
    assert len(fast.backend._buffers) > 1  # the stacks came in several shapes


@pytest.mark.parametrize("name", ["tp", "icat"])
def test_reused_buffers_never_leak_a_previous_solve(name):
    """Stacks of different shapes, and of one shape split differently, through one solver.

    Each answer must be the one a fresh solver gives (bit for bit: same
    kernel, same inputs), whatever was solved before; an answer already
    returned must not change when the next solve reuses the buffers.
    """
    rng = np.random.default_rng(5)

    def make(rows, n, big=False):
        levels = []
        for m in rows:
            J = rng.standard_normal((m, n)) * (1e160 if big else 1.0)
            levels.append(Level(J, rng.uniform(-1, 1, m), activation=rng.uniform(0.1, 1, m)))
        return levels

    stacks = [
        make((2, 3), 6),
        make((3, 2), 6),  # same total rows, other split: other offsets
        make((2, 3), 6),
        make((4, 0, 1), 9),
        make((2, 3), 9),  # same rows as the first, other n
        make((2, 3), 6, big=True),  # icat refuses it (entries too large), tp solves it
        make((2, 3), 6),
    ]
    solver = tpqp.Solver(name, on_failure="return")
    answers = []
    for levels in stacks * 2:
        got = solver.solve(levels)
        fresh = tpqp.Solver(name, on_failure="return").solve(levels)
        assert got.status is fresh.status
        np.testing.assert_array_equal(got.ydot, fresh.ydot)
        assert got.ranks == fresh.ranks
        answers.append((got, got.ydot.copy()))
    for got, copy in answers:
        np.testing.assert_array_equal(got.ydot, copy)
    refused = answers[5][0]
    assert (refused.status is tpqp.Status.FAILED) == (name == "icat")


@pytest.mark.parametrize("n", [1, 2, 6, 13, 30])
def test_symmetric_eigh_against_lapack(n):
    """The compiled eigen solver: eigenvalues as LAPACK's, ``V diag(d) V^T = A``, V orthonormal."""
    kernels = pytest.importorskip("tpqp.kernels.analytic")
    rng = np.random.default_rng(n)
    for trial in range(60):
        rank = int(rng.integers(0, n + 1))
        X = rng.standard_normal((rank, n))
        A = X.T @ X
        if trial % 4 == 1:  # repeated eigenvalues
            V, _ = np.linalg.qr(rng.standard_normal((n, n)))
            A = (V * rng.choice([0.0, 1.0, 2.0], n)) @ V.T
        # tiny and huge scales, the entries kept normal numbers (a subnormal
        # entry carries fewer than 53 bits: no relative accuracy to check)
        A = (A + A.T) * (0.5 * [1.0, 1e-200, 1e150, 1e-6][trial % 4])
        d, V, ok = kernels.symmetric_eigh(A)
        assert ok
        size = max(float(np.abs(A).max()), 1e-308)
        np.testing.assert_allclose(d, np.linalg.eigvalsh(A), rtol=0, atol=1e-13 * n * size)
        assert np.abs((V * d) @ V.T - A).max() <= 1e-13 * n * size
        assert np.abs(V.T @ V - np.eye(n)).max() <= 1e-13 * n


def test_threads_sharing_a_solver_do_not_share_buffers():
    """Two threads solve different stacks of one shape through one solver, interleaved."""
    import threading

    rng = np.random.default_rng(8)
    stacks = [
        [Level(rng.standard_normal((m, 6)), rng.uniform(-1, 1, m)) for m in (2, 3, 6)]
        for _ in range(2)
    ]
    solver = tpqp.Solver("icat")
    expected = [tpqp.Solver("icat").solve(levels).ydot for levels in stacks]
    wrong = []

    def work(which):
        for _ in range(300):
            if not np.array_equal(solver.solve(stacks[which]).ydot, expected[which]):
                wrong.append(which)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(2)]
    previous = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as possible
    try:
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    finally:
        sys.setswitchinterval(previous)
    assert not wrong
    assert len(solver.backend._buffers) == 2  # one set per thread


def test_solver_finite_check_agrees_with_the_entrywise_test():
    """``all_finite`` (``Solver.solve``'s NaN/inf test of an answer) against ``np.isfinite``."""
    from tpqp.solution import all_finite

    rng = np.random.default_rng(3)
    for size in (0, 1, 2, 6, 64, 65, 200):
        for kind in range(6):
            x = rng.standard_normal(size)
            if size and kind == 1:
                x[rng.integers(size)] = np.nan
            elif size and kind == 2:
                x[rng.integers(size)] = np.inf * rng.choice([-1.0, 1.0])
            elif kind == 3:  # finite entries whose sum overflows
                x = np.full(size, 1.5e308)
            elif size and kind == 4:  # +inf and -inf: the sum is NaN
                x[0], x[-1] = np.inf, -np.inf
            elif kind == 5:
                x = x[::2]  # a strided view
            with np.errstate(over="ignore", invalid="ignore"):  # all_finite's reduction
                assert all_finite(x) is bool(np.isfinite(x).all()), (size, kind)
    assert all_finite(np.array([1, 2])) and not all_finite(
        np.array([1.0, np.nan], dtype=np.float32)
    )
