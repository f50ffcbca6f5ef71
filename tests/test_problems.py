"""The public problem generators (tpqp.problems) and the shared private helpers (tpqp._util)."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

import tpqp
from tpqp import ProblemError, TpqpError, problems
from tpqp._util import (
    check_count,
    check_flag,
    check_rotation,
    check_vector,
    dist_version,
    module_available,
    quiet,
    readonly,
)


def same(a: list[tpqp.Level], b: list[tpqp.Level]) -> bool:
    fields = ("J", "xdot", "activation", "lower", "upper")
    return len(a) == len(b) and all(
        x.hard == y.hard
        and x.name == y.name
        and all(np.array_equal(getattr(x, f), getattr(y, f)) for f in fields)
        for x, y in zip(a, b, strict=True)
    )


@pytest.mark.parametrize("seed", [0, 7])
def test_drifting_stack_starts_at_the_mixed_stack_and_drifts_linearly(seed):
    stack = problems.DriftingStack(seed)
    start = stack.levels(0)
    assert same(start, problems.mixed_stack(np.random.default_rng(seed), 13, 6))
    assert same(stack.levels(5), problems.DriftingStack(seed).levels(5))  # deterministic
    one, two = stack.levels(3), stack.levels(6)
    for k, (a, b, c) in enumerate(zip(start, one, two, strict=True)):
        # J(t) = J + 0.01 t dJ: the change over 6 steps is twice the change over 3
        np.testing.assert_allclose(c.J - a.J, 2.0 * (b.J - a.J), atol=1e-12)
        if a.hard:  # the box: J fixed, half-widths scaled by 1 + 0.01 t d, still around 0
            assert k == 0 and np.array_equal(a.J, np.eye(13)) and np.array_equal(b.J, a.J)
            assert (b.lower < 0).all() and (b.upper > 0).all()
            np.testing.assert_allclose(b.upper, -b.lower)
        else:
            assert not np.array_equal(b.J, a.J)
            finite = np.isfinite(a.lower)
            lo_a, lo_b, lo_c = a.lower[finite], b.lower[finite], c.lower[finite]
            np.testing.assert_allclose(lo_c - lo_a, 2.0 * (lo_b - lo_a), atol=1e-12)
    assert sum(level.m for level in problems.DriftingStack(0).levels(0)) == 41


def test_drifting_stack_rejects_a_negative_step():
    with pytest.raises(ProblemError, match=r"t must be an integer >= 0, got -1"):
        problems.DriftingStack(0).levels(-1)


def test_stack_of_tasks_is_a_narrow_box_then_conflicting_equalities():
    levels = problems.stack_of_tasks()
    assert [level.m for level in levels] == [30, 3, 3, 6, 6]
    assert {level.n for level in levels} == {30}
    np.testing.assert_allclose(levels[0].upper - levels[0].lower, 0.02)
    assert all(level.is_equality.all() for level in levels[1:])


def test_demo_hierarchy_is_the_uvms_like_stack():
    levels = problems.demo_hierarchy()
    assert [level.name for level in levels] == [
        "joint limits",
        "horizontal attitude",
        "tool pose",
        "vehicle alignment",
        "minimum velocity",
    ]
    assert {level.n for level in levels} == {problems.DEMO_N}
    assert np.array_equal(levels[-1].J, np.eye(13)) and not levels[-1].xdot.any()


def test_lexicographic_reference_of_a_full_rank_stack_is_the_minimum_norm_solution():
    rng = np.random.default_rng(3)
    levels = problems.equality_stack(rng, n=13, levels=4, full_rank=True)
    J = np.vstack([level.J for level in levels])
    xdot = np.concatenate([level.xdot for level in levels])
    assert J.shape[0] <= 13
    # every row is met, and the answer is the pseudo-inverse's (independent of the cascade)
    np.testing.assert_allclose(
        problems.lexicographic_least_squares(levels), np.linalg.pinv(J) @ xdot, atol=1e-10
    )


def test_unknown_fuzz_kind_is_a_problem_error_listing_the_kinds():
    with pytest.raises(ProblemError, match=r"unknown fuzz kind 'nope'; kinds: random, "):
        problems.fuzz_case("nope", 5, 0)


def test_tests_problems_re_exports_the_package_module():
    sys.path.insert(0, os.path.dirname(__file__))
    try:
        import problems as shim
    finally:
        sys.path.remove(os.path.dirname(__file__))
    assert shim.fuzz_case is problems.fuzz_case
    assert set(shim.__all__) == set(problems.__all__)


# --- tpqp._util ------------------------------------------------------------------


@pytest.mark.parametrize("value", [1, 0, "no", None, 1.0])
def test_check_flag_refuses_what_is_not_a_bool(value):
    with pytest.raises(ProblemError, match=r"^lvl: hard must be True or False, got "):
        check_flag(value, "hard", "lvl", ProblemError)


def test_check_flag_accepts_numpy_bools():
    assert check_flag(np.bool_(True), "hard", "lvl") is True


def test_check_vector_names_the_bad_entry_and_the_shape():
    with pytest.raises(TpqpError, match=r"^task: goal\[1\] is nan, expected a finite number$"):
        check_vector([0.0, np.nan, 1.0], "goal", "task", 3)
    with pytest.raises(TpqpError, match=r"goal must have shape \(3,\), got shape \(2,\)"):
        check_vector([0.0, 1.0], "goal", "task", 3)


def test_check_rotation_refuses_a_reflection():
    with pytest.raises(TpqpError, match="not a rotation matrix"):
        check_rotation(np.diag([1.0, 1.0, -1.0]), "goal", "task")


def test_check_count_refuses_bools_and_floats():
    for bad in (True, 2.0, -1):
        with pytest.raises(TpqpError, match=r"repeats must be an integer >= 0"):
            check_count(bad, "repeats", 0)
    assert check_count(np.int64(3), "repeats", 0) == 3


def test_readonly_returns_the_same_array_marked_read_only():
    array = np.zeros(3)
    assert readonly(array) is array and not array.flags.writeable


def test_module_and_distribution_lookups():
    assert module_available("numpy") and not module_available("no_such_module_tpqp")
    assert dist_version("numpy") == np.__version__
    assert dist_version("no-such-distribution-tpqp", "?") == "?"


def test_quiet_drops_python_and_file_descriptor_output(capfd):
    with quiet(descriptor=True):
        print("from python")
        print("to stderr", file=sys.stderr)
        os.write(1, b"from C\n")
    print("after")
    out, err = capfd.readouterr()
    assert out == "after\n" and err == ""
