"""The QP backends: cross-validation, certificates, failures, options.

Per-solver tolerances and measured rates live in the tables below, not in
conditionals. The certificate (tpqp.certify) is the ground truth: an
independent SOCP per level, see tpqp/certify.py.
"""

from __future__ import annotations

import numpy as np
import pytest

import tpqp
from tpqp import Level, SolverFailed, Status
from tpqp.backends.hqp_ import SOLVER_MODULES
from tpqp.problems import (
    degenerate_stack,
    equality_stack,
    lexicographic_least_squares,
    mixed_stack,
)
from tpqp.profiles import Profile, get_profile, solver_settings
from tpqp.qp import qp_solvers

INSTALLED = [s for s in SOLVER_MODULES if f"hqp-{s}" in tpqp.available_backends()]
HQP = [f"hqp-{s}" for s in INSTALLED]

#: per solver: profile it runs at in the cross-validation, agreement tolerance
#: on equality stacks, and the measured rates (failures, solved answers that
#: miss the certificate) on the 300 mixed and degenerate stacks below, with
#: margin. Interior-point and first-order solvers are accurate to their
#: tolerance only, and relaxing a higher level by d lets a lower level change
#: by about sqrt(d) on degenerate stacks: their answers can miss the 1e-5
#: certificate there, the exact active-set solvers' cannot.
SOLVERS = {
    #           profile          eq tol  max failed  max uncertified
    "daqp": ("default", 1e-5, 0.01, 0.0),
    "quadprog": ("default", 1e-7, 0.01, 0.0),
    "proxqp": ("default", 1e-5, 0.05, 0.08),
    "clarabel": ("default", 1e-6, 0.01, 0.01),
    "piqp": ("default", 1e-6, 0.01, 0.01),
    "highs": ("default", 1e-5, 0.05, 0.01),
    "osqp": ("low_accuracy", 1e-2, 0.12, 0.08),
    "scs": ("low_accuracy", 1e-2, 0.02, 0.10),
    "cvxpy": ("default", 1e-6, 0.01, 0.01),
}


def test_every_installed_solver_has_its_backends():
    names = tpqp.available_backends()
    for solver in qp_solvers():
        if solver in SOLVER_MODULES:
            assert f"hqp-{solver}" in names and f"weighted-{solver}" in names
    for name in ("hqp-cvxpy", "daqp-hier", "hqp", "weighted-cvxpy"):
        assert name in names


def forced_qp(levels):
    """Give every level one far, always satisfied inequality row: the QP path runs."""
    out = []
    for level in levels:
        J = np.vstack([level.J, np.ones((1, level.n))])
        lower = np.r_[level.lower, -1e3]
        upper = np.r_[level.upper, np.inf]
        out.append(Level(J, lower=lower, upper=upper, name=level.name))
    return out


def test_equality_stacks_all_backends_agree():
    """tp (exact), icat (A = I, no regularization), every hqp-*: the same ydot."""
    rng = np.random.default_rng(31)
    worst = {name: 0.0 for name in ["icat", *HQP, *(f"{h} (QP path)" for h in HQP)]}
    failed = dict.fromkeys(HQP, 0)
    count = 40
    for _ in range(count):
        levels = tpqp.with_minimum_velocity(equality_stack(rng, full_rank=True))
        expected = lexicographic_least_squares(levels)
        tp = tpqp.solve(levels, "tp").ydot
        np.testing.assert_allclose(tp, expected, atol=1e-10)
        icat = tpqp.solve(levels, "icat", reg_form="additive", reg_max=0.0, eta=0.0).ydot
        worst["icat"] = max(worst["icat"], np.abs(icat - tp).max())
        for name in HQP:
            profile = SOLVERS[name[4:]][0]
            sol = tpqp.solve(levels, name, profile=profile)
            worst[name] = max(worst[name], np.abs(sol.ydot - tp).max())
            sol = tpqp.solve(forced_qp(levels[:-1]), name, profile=profile, on_failure="return")
            if not sol.ok:  # no J = I level: the QP path runs
                failed[name] += 1
                continue
            reference = lexicographic_least_squares(levels[:-1])
            key = f"{name} (QP path)"
            worst[key] = max(worst[key], np.abs(sol.ydot - reference).max())
    assert worst["icat"] <= 1e-8
    for name in HQP:
        tol = SOLVERS[name[4:]][1]
        assert worst[name] <= 1e-9, (name, worst[name])  # closed-form path
        assert worst[f"{name} (QP path)"] <= tol, (name, worst[f"{name} (QP path)"])
        assert failed[name] <= SOLVERS[name[4:]][2] * count, (name, failed[name])


def cross_validation_stacks():
    rng = np.random.default_rng(2025)
    return [mixed_stack(rng) if i % 2 == 0 else degenerate_stack(rng) for i in range(300)]


STACKS = cross_validation_stacks()


@pytest.mark.parametrize("solver", INSTALLED)
def test_hqp_passes_the_lexicographic_certificate(solver):
    profile_name, _, max_failed, max_uncertified = SOLVERS[solver]
    profile = get_profile(profile_name)
    stacks = STACKS if solver not in ("cvxpy", "scs", "osqp") else STACKS[::3]
    backend = tpqp.Solver(f"hqp-{solver}", on_failure="return", profile=profile_name)
    failed = uncertified = 0
    worst = 0.0
    for levels in stacks:
        solution = backend.solve(levels)
        assert np.isfinite(solution.ydot).all()
        if not solution.ok:
            failed += 1
            assert solution.failed_level is not None or solution.solver
            continue
        certificate = tpqp.certify(levels, solution.ydot, tol=profile.certify_tol)
        worst = max(worst, certificate.worst_gap)
        uncertified += not certificate.ok
    assert failed <= max_failed * len(stacks), (solver, failed)
    assert uncertified <= max_uncertified * len(stacks), (solver, uncertified, worst)


def test_generic_hqp_certifies_every_stack():
    backend = tpqp.Solver("hqp")
    tol = get_profile("default").certify_tol
    worst = 0.0
    for levels in STACKS:
        solution = backend.solve(levels)  # raises on failure
        certificate = tpqp.certify(levels, solution.ydot, tol=tol)
        assert certificate.ok, certificate.summary()
        worst = max(worst, certificate.worst_gap)
    assert worst <= tol


def test_fast_paths_match_the_qpsolvers_path():
    rng = np.random.default_rng(5)
    # exact active-set solvers: the same answer. proxqp is left out: on these
    # degenerate stacks its answers (either path) are off by up to 7e-3 and miss
    # the certificate on ~6 % of them (measured in the certificate test), so
    # agreement between its two paths would test its accuracy, not tpqp's code.
    for solver, atol in (("daqp", 1e-8), ("quadprog", 1e-8)):
        if solver not in INSTALLED:
            continue
        fast = tpqp.Solver(f"hqp-{solver}", on_failure="return")
        slow = tpqp.Solver(f"hqp-{solver}", on_failure="return", native=False)
        compared = 0
        for _ in range(40):
            levels = mixed_stack(rng)
            a, b = fast.solve(levels), slow.solve(levels)
            if a.ok and b.ok:
                compared += 1
                np.testing.assert_allclose(a.ydot, b.ydot, atol=atol, err_msg=solver)
        assert compared >= 30


def test_daqp_hierarchy_normalizes_rows_minimal_example():
    """DAQP's hierarchical mode weighs each row's slack by 1 / ||row||.

    One level, two conflicting rows of one variable: x = 1 and 10 x = 0.
    The cascade minimizes (x - 1)^2 + (10 x)^2: x = 1/101. DAQP minimizes the
    normalized (x - 1)^2 + x^2: x = 1/2, which is not lexicographically optimal.
    """
    J = np.array([[1.0, 0.0], [10.0, 0.0]])
    levels = [Level(J, [1.0, 0.0], name="conflict"), tpqp.minimum_velocity_level(2)]
    hqp = tpqp.solve(levels, "hqp-quadprog").ydot
    hier = tpqp.solve(levels, "daqp-hier").ydot
    assert hqp[0] == pytest.approx(1 / 101, abs=1e-8)
    assert hier[0] == pytest.approx(0.5, abs=1e-5)
    certificate = tpqp.certify(levels, hier, tol=1e-6)
    assert not certificate.ok
    optimum = np.hypot(1 / 101 - 1, 10 / 101)
    assert certificate.gaps[0] == pytest.approx(np.hypot(0.5, 5.0) - optimum, rel=1e-5)


def test_daqp_hier_and_weighted_measured_against_the_certificate():
    """Record how far the one-shot and the soft-priority baselines are from optimal."""
    tol = get_profile("default").certify_tol
    results = {}
    for name in ("daqp-hier", "weighted-daqp"):
        backend = tpqp.Solver(name, on_failure="return")
        ok = failed = 0
        gaps = []
        for levels in STACKS[::2]:  # mixed stacks
            solution = backend.solve(levels)
            if not solution.ok:
                failed += 1
                continue
            certificate = tpqp.certify(levels, solution.ydot, tol=tol)
            ok += certificate.ok
            gaps.append(certificate.worst_gap)
        results[name] = (ok, failed, float(np.median(gaps)), float(np.max(gaps)))
    count = len(STACKS[::2])
    # soft priorities trade every level against every other: most conflicting
    # stacks are not lexicographically optimal, some by a lot
    ok, failed, median_gap, max_gap = results["weighted-daqp"]
    assert failed == 0
    assert ok < 0.5 * count and max_gap > 1e-2
    # DAQP's hierarchy differs where a level's rows have unequal norms (all
    # random rows here): it certifies on a minority of the stacks only
    ok, failed, median_gap, max_gap = results["daqp-hier"]
    assert ok < 0.5 * count and max_gap > 1e-3


def test_row_normalized_stacks_daqp_hier_agrees_more_often():
    """With unit-norm rows DAQP's objective is the cascade's: it certifies far more often."""
    rng = np.random.default_rng(8)
    tol = get_profile("default").certify_tol
    raw = normalized = 0
    for _ in range(60):
        levels = mixed_stack(rng)
        unit = []
        for lv in levels:
            s = np.linalg.norm(lv.J, axis=1)
            unit.append(
                Level(
                    lv.J / s[:, None],
                    lower=lv.lower / s,
                    upper=lv.upper / s,
                    hard=lv.hard,
                    name=lv.name,
                )
            )
        for stack, counter in ((levels, "raw"), (unit, "normalized")):
            sol = tpqp.solve(stack, "daqp-hier", on_failure="return")
            if sol.ok and tpqp.certify(stack, sol.ydot, tol=tol).ok:
                if counter == "raw":
                    raw += 1
                else:
                    normalized += 1
    assert normalized >= raw + 10


# --- failures ----------------------------------------------------------------

TINY = Profile("tiny", tol=1e-12, certify_tol=1e-9, max_iter=1)


def one_qp_stack():
    rng = np.random.default_rng(3)
    J = rng.standard_normal((3, 6))
    return [
        Level(np.eye(6), lower=-np.ones(6), upper=np.ones(6), hard=True, name="box"),
        Level(J[:2], [0.5, -0.3], name="tool"),
        Level(J[2:], lower=[2.0], upper=[np.inf], name="limit"),
        tpqp.minimum_velocity_level(6),
    ]


@pytest.mark.skipif("osqp" not in INSTALLED, reason="needs osqp")
def test_iteration_limit_is_a_failure_with_level_and_solver():
    levels = one_qp_stack()
    # unpolished: with the polish, OSQP's last iterate is finished exactly
    # (tests/test_qp_layer.py::test_unconverged_iterate_is_polished_or_refused)
    with pytest.raises(SolverFailed) as info:
        tpqp.solve(levels, "hqp-osqp", profile=TINY, polish=False)
    error = info.value
    assert error.solver == "osqp" and error.level == 2
    assert "iter" in error.status
    solution = tpqp.solve(levels, "hqp-osqp", profile=TINY, polish=False, on_failure="return")
    assert solution.status is Status.MAX_ITER and not solution.ok
    assert solution.partial and solution.failed_level == 2
    # the partial answer holds the levels above the failure: the box and the
    # tool rows (reachable: 2 rows, 6 variables) exactly
    assert np.abs(solution.ydot).max() <= 1.0 + 1e-9
    np.testing.assert_allclose(levels[1].J @ solution.ydot, levels[1].xdot, atol=1e-9)


def test_infeasible_hard_level_is_an_error():
    levels = [
        Level([[1.0, 0.0]], lower=[1.0], upper=[np.inf], hard=True, name="x >= 1"),
        Level([[1.0, 0.0]], lower=[-np.inf], upper=[0.0], hard=True, name="x <= 0"),
        tpqp.minimum_velocity_level(2),
    ]
    for name in HQP:
        solution = tpqp.solve(levels, name, on_failure="return")
        assert solution.status is Status.INFEASIBLE, (name, solution.status)
        assert solution.failed_level == 1 and solution.partial
        with pytest.raises(SolverFailed):
            tpqp.solve(levels, name)
    # DAQP's hierarchy answers exit flag 3 here (no freedom left): not a solution
    solution = tpqp.solve(levels, "daqp-hier", on_failure="return")
    assert not solution.ok and solution.native_status


def test_status_mapping_of_native_texts():
    from tpqp.qp import classify_native_status as classify

    assert classify("solved inaccurate") is Status.INACCURATE
    assert classify("AlmostSolved") is Status.INACCURATE
    assert classify("PROXQP_MAX_ITER_REACHED") is Status.MAX_ITER
    assert classify("solved (inaccurate - reached max_iters)") is Status.INACCURATE
    assert classify("primal infeasible") is Status.INFEASIBLE
    assert classify("PIQP_MAX_ITER_REACHED") is Status.MAX_ITER
    assert classify("NumericalError") is Status.FAILED


def test_no_backend_returns_non_finite_as_solved():
    rng = np.random.default_rng(77)
    names = [n for n in tpqp.available_backends() if not n.endswith("cvxpy")]
    stacks = []
    for _ in range(1000):
        n = int(rng.integers(2, 6))
        levels = []
        for _ in range(int(rng.integers(1, 4))):
            m = int(rng.integers(1, 4))
            J = rng.standard_normal((m, n)) * 10.0 ** rng.integers(-8, 8)
            if rng.uniform() < 0.3:
                J[0] = 0.0
            lower = rng.uniform(-1, 1, m) * 10.0 ** rng.integers(-6, 6)
            upper = np.where(rng.uniform(size=m) < 0.5, lower, np.inf)
            levels.append(Level(J, lower=lower, upper=upper, hard=bool(rng.uniform() < 0.1)))
        stacks.append(levels)
    fast = ("tp", "icat", "hqp", "hqp-daqp", "hqp-quadprog", "daqp-hier", "weighted-daqp")
    for name in names:
        solver = tpqp.Solver(name, on_failure="return")
        # the iterative solvers run into their limits on these badly scaled
        # stacks (seconds each): a sample of 50 for them
        for levels in stacks if name in fast else stacks[::20]:
            solution = solver.solve(levels)
            if solution.status is Status.SOLVED:
                assert np.isfinite(solution.ydot).all(), name
                assert solution.ok


# --- options -----------------------------------------------------------------


def test_activation_zero_rows_impose_nothing_and_weighting():
    J = np.array([[1.0, 0.0], [1.0, 0.0]])
    closing = tpqp.minimum_velocity_level(2)
    off = [Level(J, [1.0, 3.0], activation=[1.0, 0.0]), closing]
    assert tpqp.solve(off, "hqp-quadprog").ydot[0] == pytest.approx(1.0, abs=1e-9)
    # fractional activations: default, rows fully enforced (least squares mean)
    frac = [Level(J, [1.0, 3.0], activation=[1.0, 0.5]), closing]
    assert tpqp.solve(frac, "hqp-quadprog").ydot[0] == pytest.approx(2.0, abs=1e-9)
    # weight_by_activation: min sum a_i^2 (x - b_i)^2 -> x = (1 * 1 + 0.25 * 3) / 1.25
    x = tpqp.solve(frac, "hqp-quadprog", weight_by_activation=True).ydot[0]
    assert x == pytest.approx((1.0 + 0.25 * 3.0) / 1.25, abs=1e-9)


def test_per_level_solver_choice():
    levels = one_qp_stack()
    chosen = ["quadprog", "daqp", "quadprog", "daqp"]
    solution = tpqp.solve(levels, "hqp", solver=chosen)
    used = [p for p in solution.extras["paths"] if p.startswith("qp:")]
    assert used and all(p.split(":")[1].split("->")[0] in ("quadprog", "daqp") for p in used)
    reference = tpqp.solve(levels, "hqp-quadprog").ydot
    np.testing.assert_allclose(solution.ydot, reference, atol=1e-7)
    mapping = tpqp.solve(levels, "hqp", solver={"default": "daqp", 2: "quadprog"})
    assert mapping.extras["paths"][2] in ("qp:quadprog", "satisfied", "closed-form")
    np.testing.assert_allclose(mapping.ydot, reference, atol=1e-7)
    with pytest.raises(tpqp.ProblemError, match="unknown QP solver 'gurobi'"):
        tpqp.Solver("hqp", solver="gurobi")
    with pytest.raises(tpqp.ProblemError, match="fixes option"):
        tpqp.Solver("hqp-daqp", solver="quadprog")
    with pytest.raises(tpqp.ProblemError, match="lists 1 solvers"):
        tpqp.solve(levels, "hqp", solver=["daqp"])


def test_profiles_translate_into_solver_settings():
    high = solver_settings("osqp", "high_accuracy")
    assert high["eps_abs"] == 1e-9 and high["eps_rel"] == 0.0
    low = solver_settings("proxqp", "low_accuracy")
    assert low["eps_abs"] == 1e-3 and low["eps_rel"] == 0.0
    assert solver_settings("clarabel", "high_accuracy")["tol_gap_rel"] == 0.0
    solution = tpqp.solve(one_qp_stack(), "hqp-daqp", profile="high_accuracy")
    assert solution.options["profile"] == "high_accuracy"
    assert solution.extras["regularization"] == 1e-10
    with pytest.raises(tpqp.ProblemError, match="unknown tolerance profile 'exact'"):
        tpqp.Solver("hqp-daqp", profile="exact")


@pytest.mark.parametrize("backend", ["hqp-daqp", "hqp-quadprog", "hqp-osqp"])
def test_regularization_bias_does_not_fix_the_wrong_face(backend):
    """The ``epsilon ||z||^2`` bias (1.8e-7 here) once made a satisfied row of level 0
    look violated: fixed there, level 2 ended 2.1e-2 worse than its optimum. The
    reference is the certificate's independent conic solve, in level-scaled units."""
    from tpqp.problems import fuzz_case, level_scaled

    if backend.removeprefix("hqp-") not in tpqp.qp.qp_solvers():
        pytest.skip(f"{backend} is not installed")
    case = fuzz_case("scaled", 5, 13)
    solution = tpqp.solve(case.levels, backend)
    certificate = tpqp.certify(level_scaled(case.levels), solution.ydot, 1e-6)
    assert certificate.ok, certificate.summary()
    assert certificate.violations[2] == pytest.approx(3.8078927, rel=1e-6)


@pytest.mark.parametrize("solver", INSTALLED)
def test_compiled_glue_and_numpy_glue_give_the_same_answers(solver):
    """``kernel="numba"`` (compiled level steps and polish) against ``kernel="numpy"``
    on 20 of the cross-validation stacks, for every installed QP solver: the same
    status and failed level, and the same per-level violations, computed here, to
    1e-9 (``ydot`` itself is unique only on non-degenerate levels)."""
    profile = SOLVERS[solver][0]
    compiled = tpqp.Solver(f"hqp-{solver}", profile=profile, on_failure="return")
    reference = tpqp.Solver(f"hqp-{solver}", profile=profile, on_failure="return", kernel="numpy")
    assert compiled.backend.kernel == "numba"  # the default
    for levels in STACKS[:20]:
        a, b = compiled.solve(levels), reference.solve(levels)
        assert a.status is b.status and a.failed_level == b.failed_level
        if not a.ok:
            continue
        va = [float(np.linalg.norm(r)) for r in level_violations(levels, a.ydot)]
        vb = [float(np.linalg.norm(r)) for r in level_violations(levels, b.ydot)]
        scale = 1.0 + float(np.abs(b.ydot).max())
        np.testing.assert_allclose(va, vb, rtol=0, atol=1e-9 * scale)


def level_violations(levels: list[Level], ydot: np.ndarray) -> list[np.ndarray]:
    """Each level's rows outside their bounds at ``ydot``, each level scaled as the
    cascade scales it (a soft level by its largest row norm, a hard row by its own)."""
    out = []
    for level in levels:
        keep = level.activation > 0
        J, lo, hi = level.J[keep], level.lower[keep], level.upper[keep]
        norms = np.linalg.norm(J, axis=1)
        if level.hard:
            s = np.where(norms > 0, norms, 1.0)
        else:
            s = np.full(J.shape[0], norms.max() if norms.size and norms.max() > 0 else 1.0)
        Jy = (J / s[:, None]) @ ydot
        out.append(Jy - np.clip(Jy, lo / s, hi / s))
    return out
