"""Registry, options, failure handling, CLI."""

import numpy as np
import pytest

import tpqp
from tpqp import BackendNotFound, ProblemError, SolverFailed, Status
from tpqp.cli import main
from tpqp.problems import activated_stack


def test_analytic_backends_are_available():
    names = tpqp.available_backends()
    assert "tp" in names and "icat" in names


def test_unknown_backend_lists_installed():
    with pytest.raises(
        BackendNotFound, match=r"unknown backend 'nope'.*installed backends: .*icat"
    ):
        tpqp.solve(activated_stack(np.random.default_rng(0)), "nope")


@pytest.fixture
def fake_backends():
    class NaNBackend(tpqp.Backend):
        defaults = {"value": 0.0}

        def solve(self, levels, n):
            return tpqp.Solution(
                ydot=np.full(n, np.nan), backend=self.name, options=dict(self.options)
            )

    tpqp.register_backend(
        tpqp.BackendSpec(
            "test-missing",
            NaNBackend,
            "needs a module",
            requires=("no_such_module_tpqp",),
            extra="nothing",
        )
    )
    tpqp.register_backend(tpqp.BackendSpec("test-nan", NaNBackend, "returns NaN"))
    yield
    tpqp.unregister_backend("test-missing")
    tpqp.unregister_backend("test-nan")


def test_missing_backend_names_the_extra(fake_backends):
    assert "test-missing" not in tpqp.available_backends()
    assert tpqp.missing_backends()["test-missing"] == "nothing"
    with pytest.raises(
        BackendNotFound, match=r"no_such_module_tpqp.*pip install 'tpqp\[nothing\]'"
    ):
        tpqp.Solver("test-missing")


def test_non_finite_answer_is_never_solved(fake_backends):
    levels = activated_stack(np.random.default_rng(0))
    with pytest.raises(SolverFailed, match="non_finite") as info:
        tpqp.solve(levels, "test-nan")
    assert info.value.solution.status is Status.NON_FINITE
    solution = tpqp.solve(levels, "test-nan", on_failure="return")
    assert solution.status is Status.NON_FINITE and not solution.ok


@pytest.mark.parametrize(
    "backend, options, words",
    [
        ("tp", {"bogus": 1}, r"'bogus'; valid options: damping, hard_tol, kernel, pinv"),
        ("tp", {"pinv": "magic"}, "pinv='magic' is not one of 'exact', 'dls', 'svd'"),
        ("tp", {"damping": -1.0}, "damping=-1.0 must be a finite number >= 0"),
        ("tp", {"rtol": float("nan")}, "rtol"),
        ("icat", {"reg_form": "both"}, "reg_form"),
        ("icat", {"reg_threshold": 0.0}, "reg_threshold=0.0 must be a finite number > 0"),
        ("icat", {"eta": -0.5}, "eta"),
        ("icat", {"reg_max": "x"}, "reg_max"),
    ],
)
def test_bad_options(backend, options, words):
    with pytest.raises(ProblemError, match=words):
        tpqp.Solver(backend, **options)


def test_bad_on_failure():
    with pytest.raises(ProblemError, match="on_failure"):
        tpqp.Solver("tp", on_failure="ignore")


def test_solution_diagnostics_recomputed_from_ydot():
    levels = activated_stack(np.random.default_rng(3))
    solution = tpqp.solve(levels, "icat")
    assert solution.ok and solution.backend == "icat"
    assert solution.options == {
        "reg_form": "damped",
        "reg_threshold": 0.01,
        "reg_max": 0.01,
        "eta": 1.0,
        "kernel": "numba",
        "hard_tol": 1e-9,
    }
    assert solution.solve_time > 0
    for diag, level in zip(solution.levels, levels, strict=True):
        expected = np.linalg.norm(level.activation * (level.xdot - level.J @ solution.ydot))
        assert diag.residual == pytest.approx(expected, rel=1e-12)
        assert diag.rows == level.m and diag.name == level.name
    assert "icat: solved" in solution.summary()


def test_violations_closed_form():
    level = tpqp.Level(np.eye(3), lower=[0.0, -np.inf, 1.0], upper=[1.0, 0.0, 1.0])
    ydot = np.array([2.0, 0.5, 0.0])  # 1 above, 0.5 above, 1 below
    assert tpqp.violations([level], ydot)[0] == pytest.approx(np.sqrt(1 + 0.25 + 1))
    off = tpqp.Level(
        np.eye(3), lower=[0.0, -np.inf, 1.0], upper=[1.0, 0.0, 1.0], activation=[0.0, 1.0, 1.0]
    )
    assert tpqp.violations([off], ydot)[0] == pytest.approx(np.sqrt(0.25 + 1))


def test_reusable_solver_gives_identical_answers():
    rng = np.random.default_rng(9)
    solver = tpqp.Solver("icat")
    for _ in range(5):
        levels = activated_stack(rng)
        np.testing.assert_array_equal(solver.solve(levels).ydot, tpqp.solve(levels, "icat").ydot)


def test_cli_demo_prints_every_backend(capsys):
    assert main(["demo", "--repeat", "3"]) == 0
    out = capsys.readouterr().out
    for name in tpqp.available_backends():
        assert f"\n{name} " in out
    assert "n = 13, 5 levels" in out


def test_cli_default_is_bench_and_list(capsys, monkeypatch):
    from tpqp import cli

    seen = []
    monkeypatch.setattr(cli, "cmd_bench", lambda args: seen.append(args) or 0)
    assert main([]) == 0  # the embedded benchmark (run for real in tests/test_cli_bench.py)
    assert seen and seen[0].out == "bench-results" and not seen[0].quick and not seen[0].scenario
    assert main(["demo", "--repeat", "3"]) == 0
    assert "demo hierarchy" in capsys.readouterr().out
    assert main(["list"]) == 0
    assert "icat" in capsys.readouterr().out


def test_cli_bad_arguments(capsys):
    assert main(["demo", "--backend", "nope"]) == 2
    assert "unknown backend 'nope'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["demo", "--repeat", "-3"])
    assert info.value.code == 2


@pytest.mark.parametrize(
    "change, field",
    [
        (dict(tol=float("nan")), "tol"),
        (dict(tol=-1e-7), "tol"),
        (dict(tol=0.0), "tol"),
        (dict(certify_tol=float("inf")), "certify_tol"),
        (dict(time_limit=-1.0), "time_limit"),
        (dict(tol="1e-7"), "tol"),
        (dict(max_iter=0), "max_iter"),
        (dict(max_iter=10.5), "max_iter"),
        (dict(max_iter=True), "max_iter"),
    ],
)
def test_bad_profile_numbers_are_refused(change, field):
    from dataclasses import replace

    from tpqp.profiles import PROFILES

    profile = replace(PROFILES["default"], name="mine", **change)
    for backend in ("hqp", "daqp-hier"):
        with pytest.raises(
            ProblemError, match=rf"backend '{backend}': profile 'mine' has {field}="
        ):
            tpqp.Solver(backend, profile=profile)


def test_a_good_custom_profile_is_used():
    from dataclasses import replace

    from tpqp.profiles import PROFILES

    profile = replace(PROFILES["default"], name="mine", tol=1e-8)
    solver = tpqp.Solver("hqp", profile=profile)
    assert solver.backend.options["profile"] == "mine"


def test_stable_norm_closed_forms():
    from tpqp.solution import stable_norm

    for scale in (1.0, 1e200, 1e-200, 1e300, 1e-310):
        x = np.array([3.0, 0.0, -4.0]) * scale
        assert stable_norm(x) == pytest.approx(5.0 * scale, rel=1e-15)
    assert stable_norm(np.zeros(3)) == 0.0 and stable_norm(np.zeros(0)) == 0.0
    assert stable_norm(np.array([1.0, np.inf])) == np.inf
    assert np.isnan(stable_norm(np.array([np.inf, np.nan])))
    assert np.isnan(stable_norm(np.array([1.0, np.nan])))


def test_violations_of_huge_rows_do_not_overflow():
    level = tpqp.Level(np.eye(2) * 1e160, [0.0, 0.0])
    ydot = np.array([3.0, -4.0])  # J ydot = [3e160, -4e160]: squares overflow
    assert tpqp.violations([level], ydot)[0] == pytest.approx(5e160, rel=1e-15)
    assert tpqp.residuals([level], ydot)[0] == pytest.approx(5e160, rel=1e-15)


def test_huge_finite_answer_is_not_called_non_finite():
    """The finiteness test sums ydot; a sum that overflows must not mislabel a finite answer."""

    class Huge(tpqp.Backend):
        def solve(self, levels, n):
            return tpqp.Solution(ydot=np.full(n, 1.5e308), backend=self.name)

    tpqp.register_backend(tpqp.BackendSpec("test-huge", Huge, "returns 1.5e308"))
    try:
        levels = [tpqp.Level(np.eye(3), np.zeros(3))]
        with np.errstate(over="ignore"):
            solution = tpqp.solve(levels, "test-huge")
            assert solution.status is Status.SOLVED and solution.ok
        assert solution.ydot[0] == 1.5e308
    finally:
        tpqp.unregister_backend("test-huge")


def test_a_backend_option_error_is_a_problem_error():
    class Picky(tpqp.Backend):
        defaults = {"size": 1}

        def check_options(self):
            len(self.options["size"])  # a TypeError on an int

    tpqp.register_backend(tpqp.BackendSpec("test-picky", Picky, "rejects ints"))
    try:
        with pytest.raises(
            ProblemError, match=r"backend 'test-picky': bad option.*size=5.*TypeError"
        ):
            tpqp.Solver("test-picky", size=5)
    finally:
        tpqp.unregister_backend("test-picky")


def test_register_and_unregister_a_backend():
    class Zero(tpqp.Backend):
        def solve(self, levels, n):
            return tpqp.Solution(ydot=np.zeros(n), backend=self.name)

    spec = tpqp.BackendSpec("test-zero", Zero, "always zero")
    assert tpqp.register_backend(spec) is spec
    try:
        assert "test-zero" in tpqp.available_backends()
        solver = tpqp.Solver("test-zero")
        levels = [tpqp.Level(np.eye(2), [1.0, 2.0])]
        assert np.array_equal(solver.solve(levels).ydot, np.zeros(2))
    finally:
        assert tpqp.unregister_backend("test-zero") is spec
    assert "test-zero" not in tpqp.available_backends()
    assert "test-zero" not in tpqp.missing_backends()
    with pytest.raises(BackendNotFound, match="unknown backend 'test-zero'"):
        tpqp.Solver("test-zero")
    # a solver built before keeps working
    assert np.array_equal(solver.solve(levels).ydot, np.zeros(2))
    with pytest.raises(BackendNotFound, match=r"unknown backend 'test-zero'; registered: .*icat"):
        tpqp.unregister_backend("test-zero")
    with pytest.raises(tpqp.TpqpError, match="register_backend takes a BackendSpec, got str"):
        tpqp.register_backend("test-zero")
