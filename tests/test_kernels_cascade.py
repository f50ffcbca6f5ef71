"""The compiled cascade (tpqp/kernels/cascade.py) against the Python cascade it compiles.

With ``kernel="numba"`` the whole cascade runs in one compiled call: for
``hqp`` every level QP solved by the compiled active-set method from its
feasible start, for ``hqp-daqp`` and ``hqp-quadprog`` by DAQP's or quadprog's
C routine, its answer certified by its own multipliers or polished.
``kernel="numpy"`` is the Python cascade over the same QP solver's Python API
(``hqp``: daqp, quadprog fallback) with the numpy polish. Both end every level
QP at an exact, KKT-checked point, so they must agree on the status and on
``ydot``.
"""

from __future__ import annotations

import functools
import subprocess
import sys

import numpy as np
import pytest

import tpqp
from tpqp import Level, Status
from tpqp.problems import FUZZ_KINDS, stack_of_tasks

pytest.importorskip("numba")
pytest.importorskip("daqp")
pytest.importorskip("quadprog")

#: fuzz stacks per kind (7 kinds, 3 sizes): 7 * 3 * 48 = 1008 stacks
SEEDS = range(48)
SIZES = (3, 6, 13)


#: the backends whose exact path runs compiled, and the QP solver the kernel calls
COMPILED = {"hqp": "active-set", "hqp-daqp": "daqp", "hqp-quadprog": "quadprog"}


def warmed(name: str) -> tpqp.Solver:
    """The compiled backend, warmed up (its Python reference: ``fuzz_references``)."""
    compiled = tpqp.Solver(name, on_failure="return", kernel="numba")
    compiled.backend.warmup()
    return compiled


@pytest.fixture(scope="module")
def solvers() -> tuple[tpqp.Solver, tpqp.Solver]:
    return warmed("hqp"), tpqp.Solver("hqp", on_failure="return", kernel="numpy")


@pytest.fixture(scope="module", params=list(COMPILED))
def backends(request) -> tuple[str, tpqp.Solver]:
    compiled = warmed(request.param)
    if not compiled.backend.compiled:  # the C library is not one its binding verified
        pytest.skip(f"{request.param}: no compiled cascade ({COMPILED[request.param]})")
    return request.param, compiled


def violations(levels: list[Level], ydot: np.ndarray) -> np.ndarray:
    """Each level's violation ``||A (J y - clip(J y, l, u))||`` in row-norm units.

    Computed here from the levels (not by the backend): the rows a level keeps
    (activation > 0), each soft level divided by its largest row norm, each hard
    row by its own norm, as the cascade measures them.
    """
    out = []
    for level in levels:
        keep = level.activation > 0
        J, lo, hi = level.J[keep], level.lower[keep], level.upper[keep]
        norms = np.linalg.norm(J, axis=1) if J.size else np.zeros(0)
        if level.hard:
            s = np.where(norms > 0, norms, 1.0)
        else:
            s = np.full(J.shape[0], norms.max() if norms.size and norms.max() > 0 else 1.0)
        Jy = (J / s[:, None]) @ ydot
        out.append(float(np.linalg.norm(Jy - np.clip(Jy, lo / s, hi / s))))
    return np.array(out)


@pytest.mark.parametrize("kind", FUZZ_KINDS)
def test_compiled_cascade_matches_the_python_cascade_on_fuzz_stacks(
    kind, backends, fuzz_references
):
    """Same status; ``ydot`` to 1e-10 (relative to its size) where the optimum is unique.

    The lexicographic minimum-norm optimum is unique, but each cascade holds a
    satisfied row with a margin of 1e-10 and widens it by what its own exact
    point left (round-off, about 1e-16): on a degenerate level (several optimal
    faces) that freedom moves a lower level's minimizer by up to the square root
    of the margin, so where ``ydot`` differs by more than 1e-10 the per-level
    violations, computed here, must agree to 1e-9 instead. Stacks whose rows
    overflow when squared (``extreme``) are compared in the same way, relative
    to their size. The references are shared with the other tests of the
    session that compare against the same Python cascade (tests/conftest.py).
    """
    name, compiled = backends
    unique = 0
    reruns = 0
    for case in fuzz_references.cases(kind, SIZES, SEEDS):
        a = compiled.solve(case.levels)
        b = fuzz_references.reference(name, case)
        reruns += "kernel_fallback" in a.extras
        assert a.status is b.status, (name, case, a.native_status, b.native_status)
        assert a.failed_level == b.failed_level, (name, case)
        if a.status is not Status.SOLVED:
            assert not a.ok and a.failed_level is not None, case
            continue
        assert np.isfinite(a.ydot).all(), case
        scale = 1.0 + float(np.abs(b.ydot).max())
        if np.abs(a.ydot - b.ydot).max() <= 1e-10 * scale:
            unique += 1
            continue
        va, vb = violations(case.levels, a.ydot), violations(case.levels, b.ydot)
        np.testing.assert_allclose(va, vb, rtol=0, atol=1e-9 * scale, err_msg=f"{name} {case!r}")
    # the ydot comparison is not vacuous: a third of the stacks at least agree to 1e-10
    assert unique >= len(SIZES) * len(SEEDS) // 3, unique
    # and it compares the compiled cascade: the Python path reran a tenth at most
    assert reruns <= len(SIZES) * len(SEEDS) // 10, (name, reruns)


def test_hqp_reference_is_the_daqp_cascade_where_no_fallback_ran(fuzz_references):
    """The fuzz test takes ``hqp``'s Python reference from ``hqp-daqp``'s answer where
    that one is solved with no fallback (tests/conftest.py): ``hqp`` (daqp, quadprog
    fallback) solved itself returns the same answer, bit for bit, on 4 seeds of every
    kind and size."""
    hqp = tpqp.Solver("hqp", kernel="numpy", on_failure="return")
    shared = 0
    for kind in FUZZ_KINDS:
        for case in fuzz_references.cases(kind, SIZES, range(4)):
            daqp = fuzz_references.reference("hqp-daqp", case)
            if daqp.status is not Status.SOLVED or daqp.extras["fallbacks"]:
                continue
            a = hqp.solve(case.levels)
            assert a.status is daqp.status and a.failed_level == daqp.failed_level, case
            assert a.ranks == daqp.ranks and a.extras["paths"] == daqp.extras["paths"], case
            assert a.extras["fallbacks"] == [], case
            np.testing.assert_array_equal(a.ydot, daqp.ydot, err_msg=repr(case))
            assert fuzz_references.reference("hqp", case) is daqp
            shared += 1
    assert shared >= len(FUZZ_KINDS) * len(SIZES) * 4 // 2, shared


@pytest.mark.parametrize("seed", range(5))
def test_compiled_cascade_agrees_with_daqp_and_quadprog_on_the_stack_of_tasks(seed, backends):
    """A box of 30 narrow intervals, then 3, 3, 6 and 6 equality rows: after level 1
    the optimal set is a single point. Against the quadprog cascade (where quadprog
    solves every level: it calls some of these level QPs inconsistent) and DAQP's
    one-shot hierarchy minimizing raw violations (``raw_violations=True``; its
    default minimizes row-normalized ones, another optimum here), to DAQP's
    tolerance."""
    name, compiled = backends
    levels = stack_of_tasks(seed)
    a = compiled.solve(levels)
    assert a.ok and "kernel_fallback" not in a.extras
    solver = COMPILED[name]
    accepted = (f"qp:{solver}", f"qp:{solver}->active-set", "closed-form", "separable",
                "qp:active-set (degenerate vertex start)")  # fmt: skip
    assert all(path in accepted for path in a.extras["paths"]), a.extras["paths"]
    b, c = stack_of_tasks_references(seed)
    if b.ok:
        np.testing.assert_allclose(a.ydot, b.ydot, atol=1e-9)
    np.testing.assert_allclose(a.ydot, c.ydot, atol=1e-7)


@functools.cache
def stack_of_tasks_references(seed: int) -> tuple[tpqp.Solution, tpqp.Solution]:
    """The quadprog cascade's and DAQP's raw-violation hierarchy's answers (once per seed,
    for every compiled backend)."""
    levels = stack_of_tasks(seed)
    b = tpqp.solve(levels, "hqp-quadprog", kernel="numpy", on_failure="return")
    return b, tpqp.solve(levels, "daqp-hier", raw_violations=True)


def test_an_infeasible_hard_level_fails_at_that_level(solvers):
    compiled, reference = solvers
    box = Level(np.eye(2), lower=[-1.0, -1.0], upper=[1.0, 1.0], hard=True, name="box")
    out = Level(np.array([[1.0, 0.0]]), [2.0], hard=True, name="out")
    task = Level(np.array([[0.0, 1.0]]), [0.5], name="task")
    for solver in (compiled, reference):
        solution = solver.solve([task, box, out])
        assert solution.status is Status.INFEASIBLE
        assert solution.failed_level == 2
        assert "hard level violated by 1" in solution.native_status
        # the last good point: the box solved, nothing else
        np.testing.assert_allclose(solution.ydot, [0.0, 0.0], atol=1e-12)


def test_compiled_solution_records_paths_polish_and_qp_counts(solvers):
    compiled, _ = solvers
    box = Level(np.eye(3), lower=-np.ones(3), upper=np.ones(3), hard=True, name="box")
    eq = Level(np.array([[1.0, 1.0, 0.0]]), [3.0], name="eq")  # conflicts with the box
    free = Level(np.array([[0.0, 0.0, 1.0]]), [0.25], name="free")  # closed form
    solution = compiled.solve([box, eq, free])
    assert solution.ok
    np.testing.assert_allclose(solution.ydot, [1.0, 1.0, 0.25], atol=1e-12)
    assert solution.extras["paths"] == ["satisfied", "qp:active-set", "closed-form"]
    assert solution.qp_calls == 2  # the level QP and its one de-bias round (no bias: it stops)
    assert solution.qp_time >= 0.0
    (record,) = solution.extras["polish"]
    assert record["level"] == 1 and record["solver"] == "active-set"
    assert record["outcome"].startswith(("polished", "exact"))
    assert solution.ranks == [0, 1, 1]


def test_the_compiled_cascade_is_chosen_for_one_solver_with_the_compiled_polish():
    """The own active set for ``hqp``'s default; daqp or quadprog for every level
    (through their C entry points); the Python path otherwise."""
    assert tpqp.Solver("hqp").backend.compiled_solver == "active-set"
    assert tpqp.Solver("hqp-daqp").backend.compiled_solver == "daqp"
    assert tpqp.Solver("hqp-quadprog").backend.compiled_solver == "quadprog"
    assert tpqp.Solver("hqp", solver="quadprog").backend.compiled_solver == "quadprog"
    for name, options in (
        ("hqp-daqp", {"kernel": "numpy"}),
        ("hqp-daqp", {"polish": False}),
        ("hqp-quadprog", {"native": False}),
        ("hqp", {"solver": ["daqp", "quadprog"]}),
        ("hqp", {"solver": "osqp"}),
    ):
        backend = tpqp.Solver(name, **options).backend
        assert not backend.compiled and backend.compiled_solver is None, (name, options)
    assert not tpqp.Solver("hqp", kernel="numpy").backend.compiled


@pytest.mark.parametrize("name", ["hqp-daqp", "hqp-quadprog"])
def test_a_c_solver_answer_is_certified_and_timed_apart_from_the_overhead(name):
    """A box, a conflicting equality level, a band: every QP answered by the C solver
    and certified by its multipliers; ``qp_time`` is inside the solve."""
    solver = tpqp.Solver(name, on_failure="return")
    solver.backend.warmup()
    if not solver.backend.compiled:
        pytest.skip(f"{name}: no compiled cascade")
    box = Level(np.eye(3), lower=-np.ones(3), upper=np.ones(3), hard=True, name="box")
    eq = Level(np.array([[1.0, 1.0, 0.0]]), [3.0], name="eq")  # conflicts with the box
    band = Level(np.array([[0.0, 1.0, 1.0]]), lower=[2.5], upper=[3.0], name="band")
    solution = solver.solve([box, eq, band])
    assert solution.ok and "kernel_fallback" not in solution.extras
    # by hand: eq pins y0 = y1 = 1 (the box); the band y1 + y2 >= 2.5 wants y2 = 1.5,
    # the box allows 1; the freedom left, along (1, -1, 1), is blocked by the box (a
    # third QP: the minimum-norm step)
    np.testing.assert_allclose(solution.ydot, [1.0, 1.0, 1.0], atol=1e-12)
    solver_name = COMPILED[name]
    assert solution.extras["paths"] == ["satisfied", f"qp:{solver_name}", f"qp:{solver_name}"]
    records = solution.extras["polish"]
    assert [r["level"] for r in records] == [1, 2, None]
    for record in records:
        assert record["solver"] == solver_name
        assert record["outcome"].startswith("certified")
        assert record["polish_iterations"] == 0 and record["iterations"] > 0
        assert record["exitflag"] == (1 if solver_name == "daqp" else 0)
    # every solver call counts: the two level QPs are answered at a box vertex in
    # their z-coordinates that the epsilon ||z||^2 term does not move (y2 = 0 there),
    # so one proximal round each finds no bias and stops; the minimum-norm QP has none
    assert solution.qp_calls == 2 * 2 + 1
    assert 0.0 < solution.qp_time <= solution.solve_time


def test_an_unbound_c_solver_keeps_the_python_path(monkeypatch):
    """If the binding did not verify the installed library, hqp-daqp solves as before."""
    from tpqp.kernels import cascade

    monkeypatch.setattr(cascade, "DAQP_AVAILABLE", False)
    solver = tpqp.Solver("hqp-daqp", on_failure="return")
    box = Level(np.eye(3), lower=-np.ones(3), upper=np.ones(3), hard=True, name="box")
    eq = Level(np.array([[1.0, 1.0, 0.0]]), [3.0], name="eq")
    solution = solver.solve([box, eq])
    assert not solver.backend.compiled and solver.backend.compiled_solver is None
    assert solution.ok and "kernel_fallback" not in solution.extras
    assert solution.extras["paths"] == ["satisfied", "qp:daqp"]
    np.testing.assert_allclose(solution.ydot, [1.0, 1.0, 0.0], atol=1e-12)


def test_import_tpqp_does_not_load_the_compiled_cascade():
    code = (
        "import sys, tpqp; tpqp.Solver('hqp');"
        "print('numba' in sys.modules, 'tpqp.kernels.cascade' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_a_level_the_kernel_cannot_certify_reruns_on_the_python_path(solvers):
    """The kernel's failure codes (here one injected at level 1) hand the solve to the
    Python cascade (daqp, quadprog fallback); the answer records why."""
    from tpqp.kernels.cascade import CASCADE_QP_FAILED, run_cascade
    from tpqp.kernels.levelqp import POLISH_MAX_ITER

    def failing(*args):
        y, _, _, _, ranks, paths, calls, qp_time, polish = run_cascade(*args)
        return (
            y,
            CASCADE_QP_FAILED,
            1,
            float(POLISH_MAX_ITER),
            ranks,
            paths,
            calls,
            qp_time,
            polish,
        )

    backend = tpqp.Solver("hqp", on_failure="return").backend
    backend._run_cascade = failing
    box = Level(np.eye(3), lower=-np.ones(3), upper=np.ones(3), hard=True, name="box")
    eq = Level(np.array([[1.0, 1.0, 0.0]]), [3.0], name="eq")
    solution = backend.solve([box, eq], 3)
    assert solution.ok
    np.testing.assert_allclose(solution.ydot, [1.0, 1.0, 0.0], atol=1e-12)
    assert solution.extras["paths"] == ["satisfied", "qp:daqp"]
    fallback = solution.extras["kernel_fallback"]
    assert fallback["level"] == 1
    assert "active-set QP not certified" in fallback["reason"]
    assert "did not finish" in fallback["reason"]
    assert solution.qp_calls == 3  # the kernel's QP, its de-bias round, and daqp's


def test_warmup_compiles_the_cascade_kernel(solvers):
    from tpqp.kernels.cascade import run_cascade

    assert run_cascade.signatures  # compiled (or loaded from the cache) by the fixture
    tpqp.Solver("hqp", kernel="numpy").backend.warmup()  # a no-op
    tpqp.Solver("hqp-daqp").backend.warmup()  # its compiled cascade over DAQP


def test_cached_kernels_serve_an_installation_without_the_c_solvers(solvers):
    """The machine code is the same with and without DAQP/quadprog bound.

    In a fresh process where both bindings refuse the installed versions, the
    cascade is loaded from the cache this test process filled (no compile:
    every signature a cache hit), ``hqp`` solves there as here, and
    ``hqp-daqp`` takes its Python path. Before, the kernels calling a C solver
    were cached only where both were bound: a machine without one recompiled
    them (minutes) in every process.
    """
    levels = stack_of_tasks(2)
    here = solvers[0].solve(levels).ydot
    code = (
        "import importlib.metadata as m\n"
        "real = m.version\n"
        "m.version = lambda name: '0.0.1' if name in ('daqp', 'quadprog') else real(name)\n"
        "import numpy as np, tpqp\n"
        "from tpqp.problems import stack_of_tasks\n"
        "from tpqp.kernels import cascade\n"
        "assert not cascade.DAQP_AVAILABLE and not cascade.QUADPROG_AVAILABLE\n"
        "levels = stack_of_tasks(2)\n"
        "s = tpqp.Solver('hqp'); s.backend.warmup()\n"
        "ydot = s.solve(levels).ydot\n"
        "stats = cascade.run_cascade.stats\n"
        "assert sum(stats.cache_misses.values()) == 0, stats\n"
        "assert sum(stats.cache_hits.values()) >= 1, stats\n"
        "other = tpqp.Solver('hqp-daqp')\n"
        "assert not other.backend.compiled or other.backend._compiled_kernel() is None\n"
        "assert other.solve(levels).ok\n"
        "print(' '.join(repr(float(v)) for v in ydot))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    there = np.array([float(v) for v in done.stdout.split()])
    np.testing.assert_array_equal(there, here)


def test_compiled_qp_calls_count_every_solver_call():
    """``qp_calls`` counts each QP solved, the proximal rounds included.

    A level QP whose first answer is exact gets one to three proximal rounds
    (the first round always runs: it measures the bias). A round solved on
    the answer's working set is one QP; one that fails its certificate there
    and is solved again in full counts twice, so a level's rounds are 1 to 6
    QPs whichever solver answered it (the C solver, or the active set from a
    degenerate vertex); an active-set retry after the C solver gave no answer
    is one more. The minimum-norm step has no rounds. So the count lies
    between ``2 * levels + finishes`` and ``7 * levels + 2 * finishes +
    retries``, counted from the per-QP records and paths. Before, each level
    counted once whatever its rounds.
    """
    if "hqp-daqp" not in COMPILED:
        pytest.skip("DAQP's C API is not bound")
    compiled = tpqp.Solver("hqp-daqp", on_failure="return")
    for seed in range(5):
        solution = compiled.solve(stack_of_tasks(seed))
        assert solution.ok and "kernel_fallback" not in solution.extras
        records = solution.extras["polish"]
        levels = sum(r["level"] is not None for r in records)
        finishes = len(records) - levels
        assert levels > 0
        retries = sum(p.endswith("->active-set") for p in solution.extras["paths"])
        low, high = 2 * levels + finishes, 7 * levels + 2 * finishes + retries
        assert low <= solution.qp_calls <= high
