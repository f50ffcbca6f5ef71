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
