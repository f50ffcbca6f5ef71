"""The Python around the compiled analytic kernels: the kernel's entry, the ranks, pickling.

``tp`` and ``icat`` call their kernel through its compiled entry for the
argument types of their packing buffers (no dispatcher typing per call) and
read the ranks from an int64 array. These tests check, on random,
degenerate, conflicting and badly scaled stacks, both hot paths (levels one by one, and one
``split_levels`` call) against the kernel called through numba's dispatcher
(bit for bit: the same machine code must see the same numbers) and the ranks
against the numpy reference loop; that the entry is the overload the
dispatcher compiled for those types, so a split's stacked rows and the
packing buffers share it; and that a solver that has solved still pickles.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import tpqp
from tests.problems import split_copy, stacked_arrays
from tpqp.backends.tp_ import pack
from tpqp.level import split_checked, stacked_source
from tpqp.problems import fuzz_case

kernels = pytest.importorskip("tpqp.kernels.analytic")

KINDS = ("random", "degenerate", "conflicting", "scaled")


def soft_stacks(count=120):
    stacks = []
    for seed in range(400):
        kind = KINDS[seed % len(KINDS)]
        levels = fuzz_case(kind, (3, 6, 9)[seed % 3], seed).levels
        if not any(lv.hard for lv in levels):
            stacks.append(levels)
        if len(stacks) == count:
            break
    assert len(stacks) == count
    return stacks


STACKS = soft_stacks()


@pytest.mark.parametrize("name", ["tp", "icat"])
def test_both_hot_paths_give_the_dispatcher_kernel_bits_and_the_numpy_ranks(name):
    fast = tpqp.Solver(name, on_failure="return")
    reference = tpqp.Solver(name, kernel="numpy", on_failure="return")
    dispatcher = fast.backend._kernel_function()
    for levels in STACKS:
        n = levels[0].n
        packed = pack([(lv.J, lv.xdot, lv.activation) for lv in levels], n)  # fresh arrays
        L = len(levels)
        out = np.empty(2 * n + 1)
        ranks = np.empty(L, dtype=np.int64)
        dispatcher(*packed, n, *fast.backend._parameters, L, np.inf, ranks, out)
        want = reference.solve(levels)
        for given in (levels, split_copy(levels)):
            got = fast.solve(given)
            assert got.status is tpqp.Status.SOLVED
            np.testing.assert_array_equal(got.ydot, out[:n])
            assert got.ranks == ranks.tolist() == want.ranks
            assert all(type(rank) is int for rank in got.ranks)
            scale = max(1.0, float(np.abs(want.ydot).max()))
            assert np.abs(got.ydot - want.ydot).max() <= 1e-10 * scale


@pytest.mark.parametrize("name", ["tp", "icat"])
def test_the_entry_is_the_dispatchers_overload_for_the_buffers_and_the_split(name):
    from numba import typeof

    levels = STACKS[0]
    split = split_copy(levels)
    solver = tpqp.Solver(name)
    solver.solve(levels)
    backend = solver.backend
    (buffers,) = backend._buffers.values()
    dispatcher = backend._kernel_function()
    stack = stacked_source(split)
    out = np.empty(buffers.size)
    for rows in ((buffers.J, buffers.xdot, buffers.act), (stack.J, stack.xdot, stack.activation)):
        types = tuple(typeof(value) for value in (*rows, *buffers.tail, out))
        assert dispatcher.overloads[types].entry_point is backend._compiled
    before = list(dispatcher.signatures)
    np.testing.assert_array_equal(solver.solve(split).ydot, solver.solve(levels).ydot)
    assert dispatcher.signatures == before  # no new compile for the split


@pytest.mark.parametrize("name", ["tp", "icat"])
def test_ranks_of_a_refused_or_failed_solve_never_come_from_a_stale_buffer(name):
    rng = np.random.default_rng(2)
    good = [tpqp.Level(rng.standard_normal((2, 4)), rng.uniform(-1, 1, 2)) for _ in range(2)]
    huge = [tpqp.Level(lv.J * 1e160, lv.xdot) for lv in good]
    solver = tpqp.Solver(name, on_failure="return")
    first = solver.solve(good)
    assert first.ranks == [2, 2]
    refused = solver.solve(huge)
    if name == "icat":  # entries past ICAT_MAX_ENTRY: refused, no ranks
        assert refused.status is tpqp.Status.FAILED and refused.ranks == [None, None]
    else:  # tp is scale-invariant: same ranks, the answer scaled back
        assert refused.ok and refused.ranks == [2, 2]
        np.testing.assert_allclose(refused.ydot * 1e160, first.ydot, rtol=1e-9)
    assert first.ranks == [2, 2]  # a list of its own, not a view of the buffer


@pytest.mark.parametrize("name", ["tp", "icat"])
def test_a_solver_that_solved_pickles_and_solves_again(name):
    levels = STACKS[1]
    solver = tpqp.Solver(name)
    answer = solver.solve(levels)
    clone = pickle.loads(pickle.dumps(solver))
    assert clone.backend._buffers == {} and clone.backend._compiled is None
    again = clone.solve(levels)
    np.testing.assert_array_equal(again.ydot, answer.ydot)
    assert again.ranks == answer.ranks
    np.testing.assert_array_equal(clone.solve(split_copy(levels)).ydot, answer.ydot)


def test_with_numba_jit_disabled_the_backends_run_the_kernels_as_python():
    """``NUMBA_DISABLE_JIT=1`` (numba's debugging switch): njit returns the Python function."""
    import os
    import subprocess
    import sys

    code = (
        "import numpy as np, tpqp\n"
        "from tpqp.kernels import analytic\n"
        "assert not hasattr(analytic.icat_cascade, 'compile')\n"
        "rng = np.random.default_rng(4)\n"
        "levels = [tpqp.Level(rng.standard_normal((m, 4)), rng.uniform(-1, 1, m),\n"
        "                     activation=rng.uniform(0.2, 1, m)) for m in (2, 1, 3)]\n"
        "for name in ('tp', 'icat'):\n"
        "    got = tpqp.Solver(name).solve(levels)\n"
        "    want = tpqp.Solver(name, kernel='numpy').solve(levels)\n"
        "    assert np.abs(got.ydot - want.ydot).max() <= 1e-10, name\n"
        "    assert got.ranks == want.ranks, name\n"
        "print('ok')\n"
    )
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    run = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "ok"


@pytest.mark.parametrize("backend", ["tp", "icat"])
def test_split_checked_arrays_in_fortran_order_give_the_packing_answer(backend):
    """The compiled entry reads C-ordered float64 rows unchecked: other orders are copied.

    On Fortran-ordered stacked arrays the entry once read the memory as C
    order and returned wrong answers marked solved. The reference is the
    numpy kernel on the same levels built one by one.
    """
    for levels in STACKS[:60]:
        reference = tpqp.Solver(backend, kernel="numpy").solve(levels)
        for order in ("F", "C"):
            J, V, slices = stacked_arrays(levels, order)
            hard, names = [lv.hard for lv in levels], [lv.name for lv in levels]
            split = split_checked(J, V, slices, hard, names)
            solution = tpqp.Solver(backend).solve(split)
            assert solution.status is reference.status
            assert solution.ranks == reference.ranks
            np.testing.assert_allclose(solution.ydot, reference.ydot, rtol=1e-10, atol=1e-10)


def test_split_checked_refuses_arrays_that_are_not_float64():
    levels = STACKS[0]
    J, V, slices = stacked_arrays(levels)
    hard, names = [lv.hard for lv in levels], [lv.name for lv in levels]
    with pytest.raises(tpqp.ProblemError, match="J must be a float64 array, got float32"):
        split_checked(J.astype(np.float32), V, slices, hard, names)
    with pytest.raises(tpqp.ProblemError, match="V must be a float64 array, got float32"):
        split_checked(J, V.astype(np.float32), slices, hard, names)
