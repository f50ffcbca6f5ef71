"""``daqp-hier``: its compiled glue against the numpy reference, and the check of DAQP's answer."""

from __future__ import annotations

import numpy as np
import pytest

import tpqp
from tpqp import problems
from tpqp.backends import daqp_hier_ as dh
from tpqp.exceptions import ProblemError

pytest.importorskip("daqp")

KINDS = ("random", "degenerate", "conflicting", "scaled", "extreme", "hard_box", "mixed")

#: stacks of the soak (benchmarks/soak.py) where DAQP's hierarchy answers wrong with
#: exit flag 2 ("soft optimal"), the tpqp level that is not optimal, and the kind of failure
WRONG = [
    (("degenerate", 12, 879018689), 4, "not optimal"),
    (("random", 15, 370330689), 2, "norm exceeds"),
]


def _cases(count: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    for i in range(count):
        kind = KINDS[i % len(KINDS)]
        n = int(rng.integers(1, 41))
        yield kind, n, int(rng.integers(0, 2**31))


def _members(levels):
    """The member levels stacked as the backend passes them to ``prepare``."""
    backend = tpqp.Solver("daqp-hier", kernel="numpy").backend
    stack = backend._stack(levels)
    members = [levels[k] for k in stack.order]
    return (
        np.vstack([lv.J for lv in members]),
        np.concatenate([lv.lower for lv in members]),
        np.concatenate([lv.upper for lv in members]),
        np.concatenate([lv.activation for lv in members]),
        np.array([lv.J.shape[0] for lv in members], dtype=np.int64),
        np.array([lv.hard for lv in members], dtype=np.bool_),
    )


@pytest.mark.parametrize("kernel", ["numba", "numpy"])
@pytest.mark.parametrize(("case", "level", "what"), WRONG)
def test_soak_stacks_daqp_answers_wrong_are_not_solved(kernel, case, level, what):
    """DAQP reports these solved (exit flag 2); the check finds the level, the fallback fixes."""
    levels = problems.fuzz_case(*case).levels
    alone = tpqp.solve(levels, "daqp-hier", fallback=None, kernel=kernel, on_failure="return")
    assert alone.status is tpqp.Status.INACCURATE
    assert alone.failed_level == level
    assert alone.native_status.startswith("soft optimal, but")
    assert what in alone.native_status
    assert alone.extras["exitflag"] == 2
    # the certificate (clarabel, independent of daqp) agrees DAQP's answer is wrong there
    raw = tpqp.Solver("daqp-hier", fallback=None, verify="never", kernel=kernel)
    answer = raw.solve(levels)
    assert answer.ok  # what the backend said before the check
    certificate = tpqp.certify(problems.row_normalized(levels), answer.ydot, 1e-5)
    assert not certificate.ok and level in [
        k for k, gap in enumerate(certificate.gaps) if gap > 1e-5
    ]
    fixed = tpqp.solve(levels, "daqp-hier", kernel=kernel)
    assert fixed.extras["fallback"] == "hqp"
    assert tpqp.certify(problems.row_normalized(levels), fixed.ydot, 1e-5).ok


def test_prepare_compiled_matches_numpy_reference():
    seen_parallel = seen_zero = 0
    for kind, n, seed in _cases(300):
        levels = problems.fuzz_case(kind, n, seed).levels
        args = (*_members(levels), 1e-12)
        a = dh.prepare_compiled(*args)
        b = dh.prepare_numpy(*args)
        for x, y in zip(a[:6], b[:6], strict=True):  # rows and bounds: norms summed apart
            assert x.shape == y.shape
            np.testing.assert_allclose(x, y, rtol=1e-13, atol=0.0)
        for x, y in zip(a[6:11], b[6:11], strict=True):  # levels, indices, norms, breaks
            assert x.shape == y.shape
            np.testing.assert_allclose(x, y, rtol=1e-13, atol=0.0)
        assert sorted(map(tuple, a[11].tolist())) == sorted(map(tuple, b[11].tolist()))
        assert a[12] == b[12]
        seen_parallel += bool(a[12])
        seen_zero += a[7].size > 0
    assert seen_parallel > 10 and seen_zero > 10  # both paths exercised


def test_hard_violation_compiled_matches_numpy_reference():
    from tpqp.kernels import daqp_hier as compiled

    rng = np.random.default_rng(3)
    hits = 0
    for kind, n, seed in _cases(140, seed=1):
        if kind not in ("hard_box", "conflicting", "mixed"):
            continue
        levels = problems.fuzz_case(kind, n, seed).levels
        J, lower, upper, activation, sizes, hard = _members(levels)
        out = dh.prepare_numpy(J, lower, upper, activation, sizes, hard, 1e-12)
        member = np.repeat(np.arange(sizes.size), sizes)
        x = rng.normal(size=n)
        a = compiled.hard_violation(J, lower, upper, out[8], out[9], member, x, 1e-5)
        b = dh.hard_violation_numpy(J, lower, upper, out[8], out[9], member, x, 1e-5)
        assert a[0] == b[0]
        assert a[1] == pytest.approx(b[1], rel=1e-12, abs=0.0)
        hits += a[0] >= 0
    assert hits > 5


def test_cone_projection_daqp_matches_nnls():
    """DAQP's least-distance solve and scipy's nnls give the same cone residual."""
    daqp = pytest.importorskip("daqp")
    rng = np.random.default_rng(7)
    for _ in range(300):
        n = int(rng.integers(1, 15))
        m = int(rng.integers(1, 2 * n + 3))
        C = rng.normal(size=(m, n))
        if m > 1 and rng.random() < 0.3:
            C[-1] = C[0] * rng.choice([-1.0, 1.0])  # a repeated (degenerate) row
        free = rng.random(m) < 0.3
        up = rng.random(m) < 0.5
        g = rng.normal(size=n)
        ref, lam_ref = dh._cone_nnls(C, free, up, g)
        out = dh._cone_daqp(daqp, C, free, up, g)
        assert out is not None
        res, lam = out
        assert res == pytest.approx(ref, rel=1e-7, abs=1e-9)
        # the multipliers have the signs asked for, and give the residual
        assert (lam[up & ~free] >= -1e-9).all() and (lam[~up & ~free] <= 1e-9).all()
        assert np.linalg.norm(g + C.T @ lam) == pytest.approx(res, rel=1e-7, abs=1e-9)


def test_check_closed_forms():
    """Level residual and minimum-norm gap on stacks solved by hand."""
    nnls = dh._cone_nnls
    # level 1: x1 = 1; level 2: x2 = 2. At (1, 1.9) level 2's residual is 0.1.
    B = np.eye(2)
    lo = hi = np.array([1.0, 2.0])
    level = np.array([1, 2])
    assert dh.check_levels(B, lo, hi, level, 3, np.array([1.0, 2.0]), False, 1e-5, nnls) == (
        -1,
        0.0,
    )
    k, value = dh.check_levels(B, lo, hi, level, 3, np.array([1.0, 1.9]), False, 1e-5, nnls)
    assert k == 2 and value == pytest.approx(0.1, rel=1e-12)
    # level 1: x1 + x2 >= sqrt(2) (unit row), then the minimum norm: x* = (1, 1) / sqrt(2) * 1
    a = np.array([[1.0, 1.0]]) / np.sqrt(2.0)
    lo1, hi1 = np.array([1.0]), np.array([np.inf])
    best = np.array([1.0, 1.0]) / np.sqrt(2.0)
    k, value = dh.check_levels(a, lo1, hi1, np.array([1]), 2, best, True, 1e-5, nnls)
    assert k == -1 and value < 1e-12
    # (sqrt 2, 0) is on the row's bound, norm sqrt 2 against 1: the gap bound is at least that
    other = np.array([np.sqrt(2.0), 0.0])
    k, value = dh.check_levels(a, lo1, hi1, np.array([1]), 2, other, True, 1e-5, nnls)
    assert k == 2 and value >= np.sqrt(2.0) - 1.0 - 1e-12


@pytest.mark.parametrize("kernel", ["numba", "numpy"])
def test_check_passes_only_certified_answers(kernel):
    """Every answer the check passes is certified lexicographically optimal (clarabel)."""
    solver = tpqp.Solver(
        "daqp-hier", fallback=None, verify="always", kernel=kernel, on_failure="return"
    )
    passed = flagged = 0
    for kind, n, seed in _cases(70, seed=11):
        case = problems.fuzz_case(kind, n, seed)
        if not case.hard_feasible:
            continue
        solution = solver.solve(case.levels)
        if solution.status is tpqp.Status.SOLVED:
            certificate = tpqp.certify(problems.row_normalized(case.levels), solution.ydot, 1e-5)
            assert certificate.ok, (kind, n, seed, certificate.gaps)
            passed += 1
        elif solution.status is tpqp.Status.INACCURATE:
            flagged += 1
    assert passed > 40


def test_check_kernels_agree_on_the_verdict():
    """The compiled path (DAQP's cone projection) and the numpy one (nnls): same verdicts."""
    daqp = pytest.importorskip("daqp")
    backend = tpqp.Solver("daqp-hier", fallback=None, verify="never", kernel="numpy").backend
    cone = dh.partial(dh._cone_daqp, daqp)
    for kind, n, seed in _cases(120, seed=5):
        levels = problems.fuzz_case(kind, n, seed).levels
        solution = backend.solve(levels, n)
        if not solution.ok:
            continue
        stack = backend._stack(levels)
        args = (stack.unit, stack.unit_lo, stack.unit_hi, stack.level, len(stack.breaks))
        mn = stack.min_norm >= 0
        a = dh.check_levels(*args, solution.ydot, mn, 1e-5, cone)
        b = dh.check_levels(*args, solution.ydot, mn, 1e-5, dh._cone_nnls)
        assert a[0] == b[0], (kind, n, seed, a, b)
        if a[0] >= 0 and a[0] < len(stack.breaks):  # a level's residual: unique
            assert a[1] == pytest.approx(b[1], rel=1e-6, abs=1e-9)


def test_options_are_checked():
    with pytest.raises(ProblemError, match="verify"):
        tpqp.Solver("daqp-hier", verify=True)
    with pytest.raises(ProblemError, match="kernel"):
        tpqp.Solver("daqp-hier", kernel="c")


def test_warmup_and_import_stay_light():
    import subprocess
    import sys

    code = "import sys, tpqp; tpqp.Solver('daqp-hier'); print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    solver = tpqp.Solver("daqp-hier")
    solver.backend.warmup()
    assert solver.solve([tpqp.Level(np.eye(2), np.ones(2))]).ok
