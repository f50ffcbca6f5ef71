"""Property-based fuzzing of every backend family over random, degenerate,
conflicting, badly scaled and hard-box stacks (``problems.fuzz_case``).

For every answer of every backend family:

1. no exception other than a :class:`tpqp.TpqpError` leaves tpqp;
2. an answer with status SOLVED is finite;
3. an answer with status SOLVED holds every hard level (violation at most
   the default profile's certificate tolerance);
4. a strict answer (``hqp*``, ``daqp-hier``; ``tp`` on equality-only stacks
   without hard levels) with status SOLVED passes :func:`tpqp.certify` at
   that tolerance.

Tolerances are scale-aware (``problems.level_scaled``): each soft level is
divided by its largest row norm before it is checked (one number per level
changes neither the level's optimal set nor the priority order) and each
hard row by its own norm (the feasible set stays), so the tolerance is
relative to the row norms and a hard violation is a distance in ``ydot``.
``daqp-hier`` is certified on the row-normalized stack: DAQP's hierarchical
mode measures each row's slack divided by the row's norm, by design.

Hypothesis runs derandomized (the same examples on every run, no example
database) with a bounded number of examples per family, so the module takes
about a minute on two cores when every property holds. A failing property
prints the shrunk ``fuzz_case(kind, n, seed)`` and the backend: that call
rebuilds the stack exactly.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import tpqp
from tpqp.problems import FUZZ_KINDS, FuzzCase, fuzz_case, level_scaled, row_normalized
from tpqp.profiles import get_profile

TOL = get_profile("default").certify_tol
INSTALLED = tpqp.available_backends()
#: first-order solvers: the issue's targets allow them more failures, not wrong answers
APPROXIMATE = ("hqp-osqp", "hqp-scs")

FAMILIES: dict[str, list[str]] = {
    "tp": [b for b in INSTALLED if b == "tp"],
    "icat": [b for b in INSTALLED if b == "icat"],
    "hqp-exact": [b for b in INSTALLED if b.startswith("hqp") and b not in APPROXIMATE],
    "hqp-approximate": [b for b in INSTALLED if b in APPROXIMATE],
    "daqp-hier": [b for b in INSTALLED if b == "daqp-hier"],
    "weighted": [b for b in INSTALLED if b.startswith("weighted-")],
}
#: examples per family: about a minute in all on two cores (cvxpy, scs and
#: highs solves take 0.1-1 s each, the analytic ones a millisecond)
EXAMPLES = {
    "tp": 100,
    "icat": 100,
    "hqp-exact": 40,
    "hqp-approximate": 40,
    "daqp-hier": 100,
    "weighted": 80,
}

cases = st.builds(
    fuzz_case,
    kind=st.sampled_from(FUZZ_KINDS),
    n=st.integers(1, 20),
    seed=st.integers(0, 2**16),
)


def is_strict(backend: str, case: FuzzCase) -> bool:
    """The backend promises the lexicographic optimum on this stack."""
    if backend.startswith("hqp") or backend == "daqp-hier":
        return True
    return backend == "tp" and case.equality_only


def check_answer(backend: str, case: FuzzCase) -> None:
    """Assert the four properties of the module docstring for one solve."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # overflow warnings are not the point
        try:
            solution = tpqp.solve(case.levels, backend, on_failure="return")
        except tpqp.TpqpError:
            return  # property 1 allows a tpqp exception (a refused stack)
    where = f"{backend} on {case!r}"
    if solution.status is not tpqp.Status.SOLVED:
        return
    assert np.isfinite(solution.ydot).all(), f"{where}: non-finite ydot reported solved"
    scaled = level_scaled(case.levels)
    vio = tpqp.violations(scaled, solution.ydot)
    for k, level in enumerate(scaled):
        if level.hard:
            assert vio[k] <= TOL, (
                f"{where}: hard level {k} ({level.name!r}) violated by {vio[k]:.3e} "
                "(scaled units) with status solved"
            )
    if not is_strict(backend, case):
        return
    reference = row_normalized(case.levels) if backend == "daqp-hier" else scaled
    certificate = tpqp.certify(reference, solution.ydot, TOL)
    assert certificate.ok, f"{where}: solved but not certified\n{certificate.summary()}"


def run_family(family: str) -> None:
    backends = FAMILIES[family]
    if not backends:
        pytest.skip(f"no {family} backend installed")

    @settings(
        max_examples=EXAMPLES[family],
        derandomize=True,
        database=None,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(backend=st.sampled_from(backends), case=cases)
    def prop(backend: str, case: FuzzCase) -> None:
        check_answer(backend, case)

    prop()


@pytest.mark.parametrize("family", list(FAMILIES))
def test_fuzz_properties(family: str) -> None:
    run_family(family)


# --- the fuzz stacks themselves --------------------------------------------------------


@pytest.mark.parametrize("kind", FUZZ_KINDS)
def test_fuzz_case_is_reproducible(kind: str) -> None:
    a, b = fuzz_case(kind, 7, 123), fuzz_case(kind, 7, 123)
    assert len(a.levels) == len(b.levels)
    for la, lb in zip(a.levels, b.levels, strict=True):
        np.testing.assert_array_equal(la.J, lb.J)
        np.testing.assert_array_equal(la.lower, lb.lower)
        np.testing.assert_array_equal(la.upper, lb.upper)
        np.testing.assert_array_equal(la.activation, lb.activation)
        assert la.hard == lb.hard


def test_level_scaled_keeps_the_lexicographic_optimum() -> None:
    """Scaling a level by one number leaves the optimum: the reference on an equality stack."""
    from tpqp.problems import lexicographic_least_squares

    for seed in range(20):
        case = fuzz_case("conflicting", 6, seed)
        levels = [lv for lv in case.levels if not lv.hard]
        big = [
            tpqp.Level(lv.J * 10.0**k, lv.xdot * 10.0**k, name=lv.name)
            for k, lv in enumerate(levels)
            if lv.is_equality.all()
        ]
        if not big:
            continue
        y_big = lexicographic_least_squares(big)
        y_scaled = lexicographic_least_squares(level_scaled(big))
        np.testing.assert_allclose(y_scaled, y_big, atol=1e-8)


def test_row_norms_do_not_overflow() -> None:
    J = np.array([[1e200, 1e200], [0.0, 0.0], [3.0, 4.0]])
    norms = __import__("problems").row_norms(J)
    np.testing.assert_allclose(norms, [np.sqrt(2.0) * 1e200, 0.0, 5.0])


def test_hard_feasible_flag_matches_a_feasibility_solve() -> None:
    """``hard_feasible`` agrees with an LP on the hard rows (scipy's HiGHS, independent)."""
    from scipy.optimize import linprog

    checked = 0
    for seed in range(60):
        for kind in ("conflicting", "hard_box"):
            case = fuzz_case(kind, 5, seed)
            hard = [lv for lv in case.levels if lv.hard]
            if not hard:
                continue
            A = np.vstack([lv.J for lv in hard])
            lo = np.concatenate([lv.lower for lv in hard])
            hi = np.concatenate([lv.upper for lv in hard])
            A_ub = np.vstack([A[np.isfinite(hi)], -A[np.isfinite(lo)]])
            b_ub = np.concatenate([hi[np.isfinite(hi)], -lo[np.isfinite(lo)]])
            lp = linprog(np.zeros(5), A_ub=A_ub, b_ub=b_ub, bounds=(None, None), method="highs")
            assert (lp.status == 0) == case.hard_feasible, f"{case!r}: LP status {lp.status}"
            checked += 1
    assert checked > 30
