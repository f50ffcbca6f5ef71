"""The stacked hand-off: levels of one ``split_levels`` call go to the backends as they are.

A backend given exactly the levels of one :func:`tpqp.level.split_levels`
call, all of them in order, reads the stacked arrays they are views of
instead of concatenating their rows again (``tp``, ``icat``, the ``hqp``
cascades). These tests check that this changes nothing but the time:

- the answer is bit for bit the packing path's (the same levels built one by
  one) on 315 fuzz stacks of every kind, for ``tp``, ``icat`` (compiled and
  numpy) and ``hqp-daqp``, and the fast path is the one taken;
- sequences that only look like one split's levels (two splits mixed, out of
  order, a level left out, given twice, one added) are packed, with the
  packing path's answer;
- nothing is written to the levels' arrays by any solve, and a later build of
  a ``PriorityStack`` never changes a Solution returned before;
- ``Solution._solved``, the hot path's constructor, builds the same object as
  ``Solution(...)``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import tpqp
from tests.problems import split_copy
from tpqp import Level, ProblemError, Solution, Status
from tpqp.backends.hqp_ import HierarchicalQP
from tpqp.exceptions import FrozenLevelError
from tpqp.level import stacked_source
from tpqp.problems import FUZZ_KINDS, fuzz_case

FIELDS = ("xdot", "activation", "lower", "upper")
SIZES = (4, 7, 13)
SEEDS = range(15)  # 7 kinds x 3 sizes x 15 seeds = 315 stacks
CASES = [(kind, n, seed) for kind in FUZZ_KINDS for n in SIZES for seed in SEEDS]


def one_by_one(levels: list[Level]) -> list[Level]:
    """The same levels built one by one (each its own arrays: the packing path)."""
    return [
        Level(lv.J, lv.xdot, lv.activation, lv.lower, lv.upper, lv.hard, lv.name) for lv in levels
    ]


def assert_same(a: Solution, b: Solution, where: str) -> None:
    """Two answers of the same hierarchy are the same, bit for bit."""
    assert a.status is b.status, where
    assert np.array_equal(a.ydot, b.ydot), f"{where}: {np.abs(a.ydot - b.ydot).max()}"
    assert a.ranks == b.ranks, where
    assert (a.failed_level, a.native_status, a.partial) == (
        b.failed_level,
        b.native_status,
        b.partial,
    ), where
    assert a.qp_calls == b.qp_calls, where
    for key in ("paths", "order", "hard_scale"):
        assert a.extras.get(key) == b.extras.get(key), f"{where}: extras[{key!r}]"


# --- the split is recognized, and only the split ------------------------------------------


def test_stacked_source_recognizes_one_split_in_order_and_nothing_else():
    rng = np.random.default_rng(0)
    levels = split_copy(tpqp.problems.activated_stack(rng, n=6, sizes=(2, 3, 1)))
    other = split_copy(levels)
    stack = stacked_source(levels)
    assert stack is not None and stack.n == 6
    assert stacked_source(tuple(levels)) is stack and stacked_source(list(levels)) is stack
    np.testing.assert_array_equal(stack.J, np.concatenate([lv.J for lv in levels]))
    for field in FIELDS:
        stacked = np.concatenate([getattr(lv, field) for lv in levels])
        np.testing.assert_array_equal(getattr(stack, field), stacked)
    lookalikes = {
        "two splits mixed": [levels[0], *other[1:]],
        "out of order": [levels[1], levels[0], *levels[2:]],
        "the last left out": levels[:-1],
        "the first left out": levels[1:],
        "a level twice": [levels[0], levels[0], *levels[2:]],
        "a level added": [*levels, tpqp.minimum_velocity_level(6)],
        "built one by one": one_by_one(levels),
        "empty": [],
        "not levels": ["a", "b", "c", "d"],
        "a level copied": [Level.from_arrays(*_fields(levels[0])), *levels[1:]],
    }
    for what, sequence in lookalikes.items():
        assert stacked_source(sequence) is None, what


def _fields(level: Level) -> tuple:
    arrays = (level.J, level.xdot, level.activation, level.lower, level.upper)
    return (*arrays, level.hard, level.name)


def test_the_kernels_see_the_split_as_they_see_packed_rows():
    # writeable views of the stacked arrays: numba would compile every kernel once more
    # for read-only arrays (another type)
    from tpqp.kernels import analytic

    one = tpqp.problems.activated_stack(np.random.default_rng(7), n=5)
    split = split_copy(one)
    stack = stacked_source(split)
    for array in (stack.J, stack.xdot, stack.activation, stack.lower, stack.upper):
        assert array.flags.writeable and array.flags.c_contiguous
    for name, kernel in (("tp", analytic.tp_cascade), ("icat", analytic.icat_cascade)):
        solver = tpqp.Solver(name)
        solver.solve(one)
        compiled = list(kernel.signatures)
        solver.solve(split)
        assert kernel.signatures == compiled, name


def test_a_split_level_remembers_its_split_and_a_pickled_one_does_not():
    import copy
    import pickle

    levels = split_copy(tpqp.problems.activated_stack(np.random.default_rng(1), n=5))
    stack = stacked_source(levels)
    assert stacked_source([copy.copy(lv) for lv in levels]) is stack  # a Level copies as itself
    assert stacked_source(copy.deepcopy(levels)) is stack
    clones = pickle.loads(pickle.dumps(levels))
    assert stacked_source(clones) is None
    for clone, level in zip(clones, levels, strict=True):
        np.testing.assert_array_equal(clone.J, level.J)


# --- the fast path answers as the packing path -----------------------------------------

BACKENDS = [
    ("tp", {}),
    ("icat", {}),
    ("tp", {"kernel": "numpy"}),
    ("icat", {"kernel": "numpy"}),
    ("hqp-daqp", {}),
]


@pytest.mark.parametrize(("backend", "options"), BACKENDS, ids=lambda v: str(v or ""))
def test_the_split_gives_the_packing_paths_answer_on_fuzz_stacks(backend, options, monkeypatch):
    if backend not in tpqp.available_backends():
        pytest.skip(f"{backend} not installed")
    packing = tpqp.Solver(backend, on_failure="return", **options)
    fast = tpqp.Solver(backend, on_failure="return", **options)
    taken = []
    if backend.startswith("hqp"):
        packed = HierarchicalQP._packed

        def spy(self, levels, n):  # the fast path hands the split's own arrays on
            out = packed(self, levels, n)
            stack = stacked_source(levels)
            if stack is not None:  # a split: its J, not a concatenation
                taken.append(out[0] is stack.J)
            return out

        monkeypatch.setattr(HierarchicalQP, "_packed", spy)
    soft = 0
    for kind, n, seed in CASES:
        levels = fuzz_case(kind, n, seed).levels
        split = split_copy(levels)
        assert stacked_source(split) is not None
        where = f"{backend} {options} on fuzz_case({kind!r}, {n}, {seed})"
        reference = packing.solve(levels)
        if options.get("kernel") != "numpy" and not backend.startswith("hqp"):
            # poison the packing buffers of this shape (made by a solve of the levels one
            # by one): a split solve that packed would overwrite them
            fast.solve(levels)
            for buffers in fast.backend._buffers.values():
                buffers.J[:] = np.nan
                buffers.vectors[:] = np.nan
        answer = fast.solve(split)
        assert_same(answer, reference, where)
        if options.get("kernel") != "numpy" and not backend.startswith("hqp"):
            if not any(lv.hard for lv in levels):
                soft += 1
                for buffers in fast.backend._buffers.values():
                    assert np.isnan(buffers.J).all() and np.isnan(buffers.vectors).all(), where
    if backend.startswith("hqp"):
        assert len(taken) == len(CASES) and all(taken), f"{taken.count(False)} packed"
    elif options.get("kernel") != "numpy":
        assert soft > 100  # the fast path was taken on many soft stacks


def test_lookalikes_are_packed_and_answer_right():
    rng = np.random.default_rng(3)
    levels = split_copy(tpqp.problems.activated_stack(rng, n=7, sizes=(2, 3, 2, 4)))
    other = split_copy(tpqp.problems.activated_stack(rng, n=7, sizes=(2, 3, 2, 4)))
    lookalikes = {
        "two splits mixed": [levels[0], *other[1:]],
        "out of order": [levels[2], levels[0], levels[1], *levels[3:]],
        "a level left out": [levels[0], *levels[2:]],
        "a level twice": [levels[0], levels[1], levels[1], *levels[3:]],
        "a level added": tpqp.with_minimum_velocity(levels),
    }
    names = ["tp", "icat"] + [b for b in ("hqp-daqp",) if b in tpqp.available_backends()]
    for backend in names:
        solver = tpqp.Solver(backend)
        for what, sequence in lookalikes.items():
            assert stacked_source(sequence) is None
            answer = solver.solve(sequence)
            # the same sequence of levels, each with its own arrays
            assert_same(answer, tpqp.Solver(backend).solve(one_by_one(sequence)), what)
        # and the split itself still takes its path with its own answer
        assert_same(solver.solve(levels), tpqp.Solver(backend).solve(one_by_one(levels)), backend)


def test_a_split_with_a_hard_level_or_empty_levels_solves_as_packed():
    rng = np.random.default_rng(4)
    box = Level(np.eye(5), lower=-np.ones(5), upper=np.ones(5), hard=True, name="box")
    empty = Level(np.zeros((0, 5)), name="empty")
    levels = [box, empty, *tpqp.problems.activated_stack(rng, n=5, sizes=(2, 2)), empty]
    split = split_copy(levels)
    assert stacked_source(split) is not None
    for backend in ["tp", "icat"] + [b for b in ("hqp-daqp",) if b in tpqp.available_backends()]:
        assert_same(tpqp.Solver(backend).solve(split), tpqp.Solver(backend).solve(levels), backend)


def test_solver_still_refuses_a_bad_hierarchy_around_a_split():
    levels = split_copy(tpqp.problems.activated_stack(np.random.default_rng(5), n=4))
    solver = tpqp.Solver("icat")
    with pytest.raises(ProblemError, match="level 1 is a str"):
        solver.solve([levels[0], "x"])
    with pytest.raises(ProblemError, match="columns"):
        solver.solve([*levels, Level(np.eye(3))])
    # a generator of the split's levels: read into a list, then solved
    assert_same(solver.solve(lv for lv in levels), solver.solve(levels), "generator")


# --- nothing changes what a Solution holds ----------------------------------------------


@pytest.mark.parametrize("backend", ["tp", "icat", "hqp-daqp"])
def test_no_solve_writes_to_the_levels(backend):
    if backend not in tpqp.available_backends():
        pytest.skip(f"{backend} not installed")
    solver = tpqp.Solver(backend, on_failure="return")
    for kind in FUZZ_KINDS:
        for seed in range(4):
            split = split_copy(fuzz_case(kind, 6, seed).levels)
            stack = stacked_source(split)
            before = [stack.J.copy()] + [getattr(stack, field).copy() for field in FIELDS]
            solver.solve(split)
            after = [stack.J] + [getattr(stack, field) for field in FIELDS]
            for a, b in zip(before, after, strict=True):
                np.testing.assert_array_equal(a, b)  # NaN-free: fuzz levels are valid


def test_split_levels_stay_read_only():
    levels = split_copy(tpqp.problems.activated_stack(np.random.default_rng(6), n=4))
    for level in levels:
        for array in _fields(level)[:5]:
            with pytest.raises(ValueError):
                array[...] = 0.0
        with pytest.raises(FrozenLevelError):
            level.J = np.zeros_like(level.J)
        with pytest.raises(FrozenLevelError):
            level._stack = None


def test_a_later_build_never_changes_a_returned_solution():
    from tpqp.sim import make_scenario
    from tpqp.sim.scenarios import ScenarioNotFound

    try:
        scenario = make_scenario("uvms-navigate-grasp", 0)
    except ScenarioNotFound as error:
        pytest.skip(str(error))
    robot, stack = scenario.robot, scenario.stack
    backends = ["tp", "icat"] + [b for b in ("hqp-daqp",) if b in tpqp.available_backends()]
    solvers = {name: tpqp.Solver(name, on_failure="return") for name in backends}
    kept = []
    t = 0.0
    for _ in range(6):
        problem = stack.build(robot, t)
        assert stacked_source(problem.levels) is not None  # PriorityStack's levels: the split
        for name, solver in solvers.items():
            solution = solver.solve(problem.levels)
            # the same levels one by one: the packing path's answer
            assert_same(solution, solvers[name].solve(one_by_one(problem.levels)), name)
            kept.append((solution, solution.ydot.copy(), [lv.J.copy() for lv in problem.levels]))
        robot.integrate_inplace(kept[-len(solvers)][1], scenario.dt)  # a new state, rebuilt
        t += scenario.dt
    for solution, ydot, Js in kept:
        np.testing.assert_array_equal(solution.ydot, ydot)
        for level, J in zip(solution._levels, Js, strict=True):
            np.testing.assert_array_equal(level.J, J)
    # and the builds did differ: the kept answers are not all one
    assert len({tuple(ydot) for _, ydot, _ in kept}) > len(solvers)


# --- Solution._solved --------------------------------------------------------------------


def test_solved_constructor_builds_what_the_dataclass_builds():
    ydot = np.arange(3.0)
    options = {"a": 1}
    fast = Solution._solved(ydot, "icat", options, [1, None, 2])
    full = Solution(ydot=ydot, backend="icat", options=options, ranks=[1, None, 2])
    assert fast == full
    assert set(vars(fast)) == {field.name for field in dataclasses.fields(Solution)}
    for field in dataclasses.fields(Solution):
        assert getattr(fast, field.name) is getattr(full, field.name) or (
            getattr(fast, field.name) == getattr(full, field.name)
        ), field.name
    assert fast.status is Status.SOLVED and fast.extras == {} and fast.extras is not full.extras
    assert Solution._solved(ydot, "icat", options, []).extras is not fast.extras
    assert fast.levels == [] and fast.ok
