"""Test data shared by several modules, built once per test session.

The compiled-vs-numpy cross-checks of the cascade (tests/test_kernels_cascade.py)
and of the compiled glue (tests/test_kernels_steps.py) run over the same 1008
fuzz stacks (every kind of :data:`tpqp.problems.FUZZ_KINDS` at three sizes, 48
seeds each) and compare against Python cascades (``kernel="numpy"``), some of
them the same cascade: :class:`FuzzReferences` builds each stack once and solves
it once per reference cascade, whichever test asks first.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

import pytest

import tpqp
from tpqp import Solution, Status
from tpqp.problems import FuzzCase, fuzz_case


class FuzzReferences:
    """The fuzz stacks, each built once, and the numpy cascades' answers on them.

    A reference is named by a backend whose Python cascade solves it:
    ``reference("hqp-daqp", case)`` is
    ``tpqp.Solver("hqp-daqp", kernel="numpy", on_failure="return").solve(case.levels)``,
    solved at most once per session.

    ``hqp`` is the same cascade over daqp with a quadprog fallback. The
    fallback is called only after a level's daqp answer failed: unsolved after
    its proximal retry (which records an entry in ``extras["fallbacks"]``), or
    rejected by the polish (which ends the fallback-free cascade unsolved). So
    where the ``hqp-daqp`` answer is solved with no entry in its
    ``extras["fallbacks"]``, ``hqp`` makes the same calls on the same arrays
    and returns the same answer: that answer is used for both (checked, bit
    for bit, by ``test_hqp_reference_is_the_daqp_cascade_where_no_fallback_ran``
    in tests/test_kernels_cascade.py). Elsewhere ``hqp`` is solved itself.
    """

    def __init__(self) -> None:
        self._cases: dict[tuple[str, int, int], FuzzCase] = {}
        self._solvers: dict[str, tpqp.Solver] = {}
        self._answers: dict[tuple[str, str, int, int], Solution] = {}

    def case(self, kind: str, n: int, seed: int) -> FuzzCase:
        key = (kind, n, seed)
        case = self._cases.get(key)
        if case is None:
            case = self._cases[key] = fuzz_case(kind, n, seed)
        return case

    def cases(self, kind: str, sizes: Iterable[int], seeds: Iterable[int]) -> Iterator[FuzzCase]:
        """The stacks of one kind, for every size and seed, sizes outermost."""
        for n in sizes:
            for seed in seeds:
                yield self.case(kind, n, seed)

    def solver(self, name: str) -> tpqp.Solver:
        """The numpy cascade of backend ``name`` (one per session, reused for every stack)."""
        solver = self._solvers.get(name)
        if solver is None:
            solver = self._solvers[name] = tpqp.Solver(name, kernel="numpy", on_failure="return")
        return solver

    def reference(self, name: str, case: FuzzCase) -> Solution:
        """The numpy cascade ``name``'s answer on ``case`` (solved once per session)."""
        key = (name, case.kind, case.n, case.seed)
        answer = self._answers.get(key)
        if answer is None:
            if name == "hqp":
                daqp = self.reference("hqp-daqp", case)
                if daqp.status is Status.SOLVED and not daqp.extras["fallbacks"]:
                    answer = daqp
            if answer is None:
                answer = self.solver(name).solve(case.levels)
            self._answers[key] = answer
        return answer


@pytest.fixture(scope="session")
def fuzz_references() -> FuzzReferences:
    return FuzzReferences()
