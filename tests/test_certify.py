"""tpqp.certify: the lexicographic certificate, checked against independent computations.

Every expected number here comes from outside tpqp: a lexicographic
least-squares solution built with an explicit null-space basis (SVD), closed
forms of small inequality problems, or a QP cascade written in this file.
"""

from __future__ import annotations

import importlib
import sys

import numpy as np
import pytest

import tpqp
from tpqp import BackendNotFound, Level, ProblemError
from tpqp.problems import degenerate_stack, equality_stack, random_matrix

certify_module = importlib.import_module("tpqp.certify")
certify = certify_module.certify
Certificate = certify_module.Certificate

pytest.importorskip("clarabel")

# exact lexicographic solutions: gaps at round-off level
EXACT_GAP = 1e-7
# closed-form numbers against the reference (clarabel at 1e-10, then polished)
CLOSED_FORM = 1e-8


def lexicographic_least_squares(levels: list[Level], rtol: float = 1e-10) -> np.ndarray:
    """Lexicographic minimum-norm solution of an equality stack, by explicit null spaces.

    Level by level: least squares in an orthonormal basis ``Z`` of the free
    directions, then ``Z`` shrinks to the null space of the projected rows.
    Singular values below ``rtol * ||J_k||`` count as zero.
    """
    n = levels[0].n
    y = np.zeros(n)
    Z = np.eye(n)
    for level in levels:
        if Z.shape[1] == 0:
            break
        U, s, Vt = np.linalg.svd(level.J @ Z, full_matrices=True)
        rank = int((s > rtol * np.linalg.norm(level.J)).sum())
        z = Vt[:rank].T @ ((U[:, :rank].T @ (level.xdot - level.J @ y)) / s[:rank])
        y = y + Z @ z
        Z = Z @ Vt[rank:].T
    return y


def violation(level: Level, y: np.ndarray) -> float:
    """``||max(Jy - u, 0) + max(l - Jy, 0)||`` over rows with non-zero activation."""
    Jy = level.J @ y
    v = np.maximum(Jy - level.upper, 0.0) + np.maximum(level.lower - Jy, 0.0)
    return float(np.linalg.norm(v[level.activation != 0.0]))


def null_space(J: np.ndarray, rtol: float = 1e-10) -> np.ndarray:
    U, s, Vt = np.linalg.svd(J, full_matrices=True)
    rank = int((s > rtol * max(1.0, s.max(initial=0.0))).sum())
    return Vt[rank:].T


def conflicting_stack(rng: np.random.Generator, n: int = 13) -> list[Level]:
    """Equality stack whose level 0 conflicts with itself (4 rows of rank 2): v_0 > 0."""
    return [
        Level(random_matrix(rng, 4, n, rank=2), rng.uniform(-1, 1, 4), name="conflict"),
        Level(rng.standard_normal((3, n)), rng.uniform(-1, 1, 3), name="second"),
        Level(rng.standard_normal((5, n)), rng.uniform(-1, 1, 5), name="third"),
    ]


# --- equality stacks: the lexicographic least-squares solution ---------------------


@pytest.mark.parametrize("seed", range(8))
def test_lexicographic_least_squares_has_zero_gaps(seed):
    rng = np.random.default_rng(seed)
    stacks = [degenerate_stack(rng) for _ in range(5)] + [
        equality_stack(rng, full_rank=False),
        conflicting_stack(rng),
    ]
    for levels in stacks:
        y = lexicographic_least_squares(levels)
        cert = certify(levels, y)
        assert cert.ok, cert.summary()
        assert np.abs(cert.gaps).max() <= EXACT_GAP, cert.summary()
        assert cert.failed_levels == []
        np.testing.assert_allclose(
            cert.violations, [violation(lv, y) for lv in levels], rtol=0, atol=1e-14
        )
        np.testing.assert_allclose(cert.references, cert.violations, rtol=0, atol=EXACT_GAP)


@pytest.mark.parametrize("seed", range(4))
def test_perturbing_level_0_residual_fails_level_0_by_its_increase(seed):
    rng = np.random.default_rng(100 + seed)
    levels = conflicting_stack(rng)
    y = lexicographic_least_squares(levels)
    # in level 0's row space; v_0 grows to second order only (v_0(y) > 0 is flat)
    d = 3e-2 * levels[0].J.T @ rng.standard_normal(4)
    expected = violation(levels[0], y + d) - violation(levels[0], y)
    assert expected > 1e-5
    cert = certify(levels, y + d)
    assert not cert.ok
    assert not cert.level_ok(0)
    assert cert.gaps[0] == pytest.approx(expected, abs=CLOSED_FORM)
    assert cert.references[0] == pytest.approx(violation(levels[0], y), abs=CLOSED_FORM)
    assert "FAIL" in cert.summary().splitlines()[1]


@pytest.mark.parametrize("seed", range(4))
def test_null_space_perturbation_fails_level_1_by_its_increase(seed):
    rng = np.random.default_rng(200 + seed)
    levels = conflicting_stack(rng)
    y = lexicographic_least_squares(levels)
    N = null_space(levels[0].J)
    d = 1e-3 * N @ (N.T @ levels[1].J.T @ rng.standard_normal(3))  # v_0 unchanged
    assert abs(violation(levels[0], y + d) - violation(levels[0], y)) < 1e-14
    expected = violation(levels[1], y + d) - violation(levels[1], y)
    assert expected > 1e-7
    cert = certify(levels, y + d)
    assert not cert.ok
    assert cert.level_ok(0) and abs(cert.gaps[0]) <= EXACT_GAP
    assert not cert.level_ok(1)
    assert cert.gaps[1] == pytest.approx(expected, abs=CLOSED_FORM)
    # the reference point is a point that does better: recompute its violations
    point = cert.reference_points[1]
    assert violation(levels[1], point) == pytest.approx(cert.references[1], abs=1e-14)
    assert violation(levels[0], point) == pytest.approx(violation(levels[0], y), abs=1e-9)


def test_zero_residual_level_0_perturbation():
    rng = np.random.default_rng(7)
    levels = equality_stack(rng)  # full row rank: every level reaches v = 0
    y = lexicographic_least_squares(levels)
    d = 1e-4 * rng.standard_normal(levels[0].n)
    cert = certify(levels, y + d)
    assert cert.gaps[0] == pytest.approx(np.linalg.norm(levels[0].J @ d), abs=CLOSED_FORM)
    assert cert.references[0] == pytest.approx(0.0, abs=CLOSED_FORM)
    assert not cert.ok


# --- inequalities: closed forms in 2-D ---------------------------------------------


def row(a: float, b: float) -> np.ndarray:
    return np.array([[a, b]])


def damper_stack() -> list[Level]:
    """Level 0: x1 >= 1; level 1: x1 + x2 = 0; level 2: x2 = 5.

    Lexicographic optimum: x1 >= 1 and x2 = -x1 leave x2 <= -1, so level 2's
    least violation is |(-1) - 5| = 6, at (1, -1).
    """
    return [
        Level(row(1, 0), lower=[1.0], upper=[np.inf], name="x1 >= 1"),
        Level(row(1, 1), [0.0], name="x1 + x2 = 0"),
        Level(row(0, 1), [5.0], name="x2 = 5"),
    ]


@pytest.mark.parametrize(
    ("ydot", "violations", "references"),
    [
        # the optimum
        ((1.0, -1.0), (0.0, 0.0, 6.0), (0.0, 0.0, 6.0)),
        # feasible at levels 0 and 1, one unit worse at level 2
        ((2.0, -2.0), (0.0, 0.0, 7.0), (0.0, 0.0, 6.0)),
        # fails level 1 by 6; with |x1 + x2| <= 6 and x1 >= 1, x2 = 5 is reachable
        ((1.0, 5.0), (0.0, 6.0, 0.0), (0.0, 0.0, 0.0)),
        # fails level 0 by 1; with x1 >= 0, x2 = -x1 <= 0: level 2 reaches 5
        ((0.0, 0.0), (1.0, 0.0, 5.0), (0.0, 0.0, 5.0)),
    ],
)
def test_damper_stack_closed_form(ydot, violations, references):
    cert = certify(damper_stack(), ydot)
    np.testing.assert_allclose(cert.violations, violations, rtol=0, atol=1e-15)
    np.testing.assert_allclose(cert.references, references, rtol=0, atol=CLOSED_FORM)
    np.testing.assert_allclose(
        cert.gaps, np.subtract(violations, references), rtol=0, atol=CLOSED_FORM
    )
    assert cert.ok == (ydot == (1.0, -1.0))


def test_conflicting_inequalities_fix_the_optimal_violation():
    """Level 0: x1 >= 1 and x1 <= -1, least violation sqrt(2) at x1 = 0 only.

    Level 1 (x1 = 3) is then held at x1 = 0: reference 3. Level 2 (x2 = 5) is free.
    """
    levels = [
        Level(np.array([[1.0, 0.0], [1.0, 0.0]]), lower=[1.0, -np.inf], upper=[np.inf, -1.0]),
        Level(row(1, 0), [3.0]),
        Level(row(0, 1), [5.0]),
    ]
    cert = certify(levels, [0.0, 5.0])
    assert cert.ok, cert.summary()
    np.testing.assert_allclose(cert.references, [np.sqrt(2), 3.0, 0.0], atol=CLOSED_FORM)
    x1 = 0.1
    cert = certify(levels, [x1, 5.0])
    expected = np.hypot(1 - x1, x1 + 1) - np.sqrt(2)
    assert cert.gaps[0] == pytest.approx(expected, abs=CLOSED_FORM)
    assert not cert.ok


def test_two_sided_rows():
    """Level 0: -1 <= x1 - x2 <= 1; level 1: x1 = 3, x2 = -3.

    (3, -3) projects on x1 - x2 = 1 at (0.5, -0.5): distance 5 / sqrt(2).
    """
    levels = [
        Level(row(1, -1), lower=[-1.0], upper=[1.0]),
        Level(np.eye(2), [3.0, -3.0]),
    ]
    cert = certify(levels, [0.5, -0.5])
    assert cert.ok, cert.summary()
    np.testing.assert_allclose(cert.references, [0.0, 5 / np.sqrt(2)], atol=CLOSED_FORM)
    cert = certify(levels, [1.0, 0.0])  # also x1 - x2 = 1, farther from (3, -3)
    assert cert.gaps[1] == pytest.approx(np.hypot(2, 3) - 5 / np.sqrt(2), abs=CLOSED_FORM)


# --- hard levels ---------------------------------------------------------------------


def box(name: str = "box") -> Level:
    return Level(np.eye(2), lower=[-1.0, -1.0], upper=[1.0, 1.0], hard=True, name=name)


@pytest.mark.parametrize("box_first", [True, False])
def test_hard_box_with_an_infeasible_soft_level(box_first):
    """x1 = 3 cannot hold within |x_i| <= 1: least violation 2, at x1 = 1."""
    soft = [Level(row(1, 0), [3.0], name="x1 = 3"), Level(row(0, 1), [0.5], name="x2 = 0.5")]
    levels = [box(), *soft] if box_first else [*soft, box()]
    hard_index = 0 if box_first else 2
    soft_index = [1, 2] if box_first else [0, 1]

    cert = certify(levels, [1.0, 0.5])
    assert cert.ok, cert.summary()
    assert cert.hard_violation == 0.0
    np.testing.assert_allclose(cert.references[soft_index], [2.0, 0.0], atol=CLOSED_FORM)

    cert = certify(levels, [3.0, 0.5])  # leaves the box
    assert not cert.ok
    assert cert.hard_violation == pytest.approx(2.0)
    assert cert.gaps[hard_index] == pytest.approx(2.0)
    assert not cert.level_ok(hard_index)
    # the reference still holds the box: ydot looks 2 better than possible
    assert cert.gaps[soft_index[0]] == pytest.approx(-2.0, abs=CLOSED_FORM)


def test_hard_violation_within_tol_passes():
    levels = [box(), Level(row(1, 0), [3.0])]
    assert certify(levels, [1.0 + 1e-9, 0.0]).ok
    assert not certify(levels, [1.0 + 1e-5, 0.0]).ok


def test_inconsistent_hard_equalities_fail_every_reference():
    levels = [
        Level(row(1, 0), [0.0], hard=True),
        Level(row(1, 0), [1.0], hard=True),
        Level(row(0, 1), [1.0], name="soft"),
    ]
    cert = certify(levels, [0.0, 1.0])
    assert not cert.ok
    assert cert.failed_levels == [2]
    assert np.isnan(cert.gaps[2]) and np.isnan(cert.references[2])
    assert "inconsistent" in cert.statuses[2]
    assert "reference failed" in cert.summary()


def test_infeasible_hard_inequalities_fail_the_reference():
    levels = [
        Level(row(1, 0), lower=[1.0], upper=[np.inf], hard=True),
        Level(row(1, 0), lower=[-np.inf], upper=[0.0], hard=True),
        Level(row(0, 1), [1.0]),
    ]
    cert = certify(levels, [0.5, 1.0])
    assert not cert.ok
    assert cert.failed_levels == [2]
    assert "Infeasible" in cert.statuses[2]


# --- rows that impose nothing ----------------------------------------------------------


def test_activation_zero_rows_are_ignored():
    """Level 0: x1 = 1 (activation 1) and x1 = 5 (activation 0); level 1: x1 = 5."""
    levels = [
        Level(np.array([[1.0, 0.0], [1.0, 0.0]]), [1.0, 5.0], activation=[1.0, 0.0]),
        Level(row(1, 0), [5.0]),
    ]
    cert = certify(levels, [1.0, 0.0])
    assert cert.ok, cert.summary()
    np.testing.assert_allclose(cert.violations, [0.0, 4.0])
    np.testing.assert_allclose(cert.references, [0.0, 4.0], atol=CLOSED_FORM)
    # a level whose rows all have activation 0 has no rows
    levels = [Level(row(1, 0), [1.0], activation=[0.0]), Level(row(1, 0), [5.0])]
    cert = certify(levels, [5.0, 0.0])
    assert cert.ok and cert.statuses[0] == "no rows" and cert.references[0] == 0.0


def test_partial_activation_rows_count_in_full():
    levels = [Level(row(1, 0), [1.0], activation=[0.5])]
    cert = certify(levels, [3.0, 0.0])
    assert cert.violations[0] == pytest.approx(2.0)
    assert cert.gaps[0] == pytest.approx(2.0, abs=CLOSED_FORM)


def test_infinite_bounds():
    levels = [
        # both bounds infinite: imposes nothing; x2 <= 2 one-sided
        Level(
            np.array([[1.0, 0.0], [0.0, 1.0]]),
            lower=[-np.inf, -np.inf],
            upper=[np.inf, 2.0],
        ),
        Level(row(1, 1), [10.0]),
    ]
    cert = certify(levels, [8.0, 2.0])  # x2 at its bound, x1 free: level 1 exact
    assert cert.ok, cert.summary()
    np.testing.assert_allclose(cert.references, [0.0, 0.0], atol=CLOSED_FORM)
    cert = certify(levels, [0.0, 2.0])
    assert cert.gaps[1] == pytest.approx(8.0, abs=CLOSED_FORM)
    only_free = [Level(row(1, 0), lower=[-np.inf], upper=[np.inf]), Level(row(1, 0), [1.0])]
    cert = certify(only_free, [1.0, 0.0])
    assert cert.ok and cert.statuses[0] == "no rows"


# --- an independent QP cascade on random inequality stacks --------------------------


def random_inequality_stack(rng: np.random.Generator, n: int = 13) -> list[Level]:
    """A hard box, then 5 levels of equality, one-sided and two-sided rows (~36 rows)."""
    b = rng.uniform(0.5, 2.0, n)
    out = [Level(np.eye(n), lower=-b, upper=b, hard=True, name="box")]
    for k in range(5):
        m = int(rng.integers(4, 10))
        target = rng.uniform(-1.5, 1.5, m)
        kind = rng.integers(0, 4, m)
        lower = np.where(kind == 0, target, np.where(kind == 1, target, -np.inf))
        upper = np.where(kind == 0, target, np.where(kind == 2, target, np.inf))
        lower = np.where(kind == 3, target - 0.3, lower)
        upper = np.where(kind == 3, target + 0.3, upper)
        activation = np.where(rng.random(m) < 0.1, 0.0, 1.0)
        J = rng.standard_normal((m, n))
        out.append(Level(J, lower=lower, upper=upper, activation=activation, name=f"L{k}"))
    return out


def qp_cascade(levels: list[Level]) -> np.ndarray | None:
    """Lexicographic optimum by one QP per level (quadprog), each level then held at
    its optimal violation row by row. None when quadprog fails."""
    qpsolvers = pytest.importorskip("qpsolvers")
    n = levels[0].n
    G_held, h_held = np.zeros((0, n)), np.zeros(0)

    def rows_le(J, lower, upper):
        fu, fl = np.isfinite(upper), np.isfinite(lower)
        return np.vstack([J[fu], -J[fl]]), np.concatenate([upper[fu], -lower[fl]])

    for level in levels:
        keep = level.activation != 0
        J, lower, upper = level.J[keep], level.lower[keep], level.upper[keep]
        if level.hard:
            G, h = rows_le(J, lower, upper)
            G_held, h_held = np.vstack([G_held, G]), np.concatenate([h_held, h])
    y = np.zeros(n)
    for level in levels:
        keep = level.activation != 0
        J, lower, upper = level.J[keep], level.lower[keep], level.upper[keep]
        m = J.shape[0]
        if level.hard or m == 0:
            continue
        fu, fl = np.isfinite(upper), np.isfinite(lower)
        eye = np.eye(m)
        G = np.vstack(
            [
                np.hstack([G_held, np.zeros((G_held.shape[0], m))]),
                np.hstack([J[fu], -eye[fu]]),
                np.hstack([-J[fl], -eye[fl]]),
            ]
        )
        h = np.concatenate([h_held, upper[fu], -lower[fl]])
        P = np.diag(np.r_[np.full(n, 1e-9), np.ones(m)])
        x = qpsolvers.solve_qp(P, np.zeros(n + m), G, h, solver="quadprog")
        if x is None:
            return None
        y = x[:n]
        Jy = J @ y
        G1, h1 = rows_le(J, np.minimum(lower, Jy) - 1e-12, np.maximum(upper, Jy) + 1e-12)
        G_held, h_held = np.vstack([G_held, G1]), np.concatenate([h_held, h1])
    return y


def test_qp_cascade_solutions_are_certified():
    pytest.importorskip("quadprog")
    rng = np.random.default_rng(11)
    certified = 0
    while certified < 20:
        levels = random_inequality_stack(rng)
        y = qp_cascade(levels)
        if y is None:
            continue
        certified += 1
        cert = certify(levels, y, tol=1e-6)
        assert cert.ok, cert.summary()
        assert cert.references[1] == pytest.approx(violation(levels[1], y), abs=1e-6)
        # level 1 (the first soft one) sees the box only: its reference is the minimum
        # of v_1 over the box, which no point of the box beats
        for ydot in (
            np.zeros(levels[0].n),
            np.clip(y + 0.05 * rng.standard_normal(13), -0.5, 0.5),
        ):
            other = certify(levels, ydot)
            assert other.references[1] == pytest.approx(cert.references[1], abs=1e-9)
            assert other.gaps[1] == pytest.approx(
                violation(levels[1], ydot) - cert.references[1], abs=1e-9
            )
            assert other.gaps[1] >= -1e-9


# --- the certificate object and bad input ------------------------------------------------


def test_certificate_fields_and_summary():
    levels = damper_stack()
    cert = certify(levels, [2.0, -2.0], tol=1e-6)
    assert isinstance(cert, Certificate)
    assert cert.tol == 1e-6
    assert cert.names == [lv.name for lv in levels]
    assert cert.worst_gap == pytest.approx(1.0, abs=CLOSED_FORM)
    assert cert.hard_violation == 0.0 and not cert.hard.any()
    np.testing.assert_array_equal(cert.violations, tpqp.violations(levels, np.array([2.0, -2])))
    lines = cert.summary().splitlines()
    assert len(lines) == 1 + len(levels)
    assert lines[0].startswith("lexicographic certificate: FAIL")
    assert "x1 >= 1" in lines[1] and lines[1].endswith("OK")
    assert "x2 = 5" in lines[3] and lines[3].endswith("FAIL")
    with pytest.raises(ValueError):
        cert.gaps[0] = 0.0  # read-only


def test_failed_reference_solve_is_reported(monkeypatch):
    monkeypatch.setitem(certify_module.CLARABEL_SETTINGS, "max_iter", 1)
    cert = certify(damper_stack(), [2.0, -2.0])
    assert not cert.ok
    assert cert.failed_levels  # level 0 has violation 0: no solve there
    for k in cert.failed_levels:
        assert np.isnan(cert.gaps[k]) and "MaxIterations" in cert.statuses[k]
        assert cert.reference_points[k] is None
    assert "reference failed" in cert.summary()


def test_missing_clarabel_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "clarabel", None)
    with pytest.raises(BackendNotFound, match=r"pip install 'tpqp\[clarabel\]'"):
        certify(damper_stack(), [1.0, -1.0])


@pytest.mark.parametrize(
    ("ydot", "match"),
    [
        ([1.0, 2.0, 3.0], r"shape \(2,\).*got shape \(3,\)"),
        ([[1.0, 2.0]], r"shape \(2,\).*got shape \(1, 2\)"),
        ([np.nan, 0.0], r"entry 0 of ydot is nan"),
        ([0.0, np.inf], r"entry 1 of ydot is inf"),
        (["a", "b"], r"ydot must be an array of real numbers"),
        ([1.0, 1j], r"ydot has complex entries"),
        (np.array([1, 10**400], dtype=object), r"row 1 of ydot is too large"),
    ],
)
def test_bad_ydot(ydot, match):
    with pytest.raises(ProblemError, match=match):
        certify(damper_stack(), ydot)


@pytest.mark.parametrize("tol", [0.0, -1e-6, np.nan, np.inf, "1e-6", True])
def test_bad_tol(tol):
    with pytest.raises(ProblemError, match="tol must be"):
        certify(damper_stack(), [1.0, -1.0], tol=tol)


def test_bad_levels_and_solver():
    with pytest.raises(ProblemError, match="hierarchy is empty"):
        certify([], [1.0])
    with pytest.raises(ProblemError, match="expected tpqp.Level"):
        certify([np.eye(2)], [1.0, 0.0])
    with pytest.raises(ProblemError, match="unknown certify solver 'osqp'"):
        certify(damper_stack(), [1.0, -1.0], solver="osqp")


# --- traded tolerance: a lower level that beats its optimum -------------------------------


def traded_stack() -> list[Level]:
    """Level 0: ``x1 = 1`` and ``x1 = -1`` (optimum sqrt(2) at x1 = 0); level 1: ``x1 = 1``."""
    return [
        Level(np.array([[1.0, 0.0], [1.0, 0.0]]), [1.0, -1.0], name="conflict"),
        Level(np.array([[1.0, 0.0]]), [1.0], name="pull"),
        Level(np.eye(2), np.zeros(2), name="minimum velocity"),
    ]


@pytest.mark.parametrize("d", [1e-8, 1e-7, 5e-7])
def test_traded_tolerance_fails_with_its_own_field(d):
    """Level 0 exceeded by d <= tol lowers level 1 by eps = sqrt((sqrt2 + d)^2 - 2) / sqrt2.

    Closed form: at x = (eps, 0), v_0 = sqrt(2 + 2 eps^2) = sqrt(2) + d and v_1 = 1 - eps,
    while the lexicographic optimum is x1 = 0 with v_0 = sqrt(2), v_1 = 1. So the gaps are
    d (within tol) and -eps, about -2^(1/4) sqrt(d): far below -tol.
    """
    tol = 1e-6
    eps = np.sqrt(((np.sqrt(2.0) + d) ** 2 - 2.0) / 2.0)
    assert eps == pytest.approx(2**0.25 * np.sqrt(d), rel=1e-3) and eps > 10 * tol
    levels = traded_stack()
    cert = certify(levels, np.array([eps, 0.0]), tol)
    np.testing.assert_allclose(cert.references[:2], [np.sqrt(2.0), 1.0], rtol=0, atol=CLOSED_FORM)
    assert cert.gaps[0] == pytest.approx(d, abs=CLOSED_FORM)
    assert cert.gaps[1] == pytest.approx(-eps, abs=CLOSED_FORM)
    assert cert.level_ok(0) and not cert.traded[0]
    assert cert.traded[1] and not cert.level_ok(1) and cert.traded_levels == [1]
    assert not cert.ok and cert.failed_levels == []
    summary = cert.summary()
    assert "traded tolerance at levels [1]" in summary.splitlines()[0]
    assert "TRADED" in summary.splitlines()[2] and "FAIL" in summary.splitlines()[2]
    # the lexicographic optimum itself: nothing traded
    exact = certify(levels, np.zeros(2), tol)
    assert exact.ok and not exact.traded.any(), exact.summary()


def test_trade_within_tolerance_passes():
    """A trade smaller than tol is allowed: eps = tol / 2 gives gaps d ~ eps^2/sqrt2, -eps."""
    tol = 1e-6
    eps = 0.5 * tol
    cert = certify(traded_stack(), np.array([eps, 0.0]), tol)
    assert cert.gaps[1] == pytest.approx(-eps, abs=CLOSED_FORM)
    assert cert.ok and not cert.traded.any(), cert.summary()


def test_traded_hard_level_is_flagged():
    """A hard row x1 <= 0 violated by d lowers the soft level x1 = 1 by d (linear, no sqrt)."""
    levels = [
        Level(np.array([[1.0, 0.0]]), lower=[-np.inf], upper=[0.0], hard=True, name="x1 <= 0"),
        Level(np.array([[1.0, 0.0]]), [1.0], name="pull"),
    ]
    cert = certify(levels, np.array([1e-3, 0.0]), 1e-2)  # hard violation within tol: d < tol
    assert cert.hard_violation == pytest.approx(1e-3, abs=1e-12)
    assert cert.gaps[1] == pytest.approx(-1e-3, abs=CLOSED_FORM)
    assert cert.ok and not cert.traded.any()
    cert = certify(levels, np.array([1e-3, 0.0]), 1e-4)  # d > tol: hard fails, level 1 traded
    assert not cert.ok and cert.traded_levels == [1] and not cert.traded[0]


def test_huge_rows_certify_without_overflow():
    """Rows near 1e160: violations without overflow, references on the scaled level.

    Level 0 ``1e160 y = (0, 1e160)``, optimum 0 at y = (0, 1); level 1 ``y_0 = 1`` then has
    the optimum 1 (y_0 is fixed at 0). At ydot = (3, -4): v_0 = 1e160 * sqrt(9 + 25), level 0
    fails, and level 1 is compared under the budget v_0 <= v_0(ydot), which y = (1, 1) meets
    with v_1 = 0: reference 0.
    """
    levels = [
        Level(np.eye(2) * 1e160, [0.0, 1e160], name="huge"),
        Level(np.array([[1.0, 0.0]]), [1.0], name="after"),
    ]
    cert = certify(levels, np.array([3.0, -4.0]), 1e-6)
    assert cert.violations[0] == pytest.approx(1e160 * np.sqrt(34.0), rel=1e-12)
    np.testing.assert_allclose(cert.references, [0.0, 0.0], rtol=0, atol=CLOSED_FORM)
    assert cert.failed_levels == [] and not cert.ok and not cert.level_ok(0)
    exact = certify(levels, np.array([0.0, 1.0]), 1e-6)
    assert exact.ok, exact.summary()
    np.testing.assert_allclose(exact.references, [0.0, 1.0], rtol=0, atol=CLOSED_FORM)
    np.testing.assert_allclose(exact.gaps, [0.0, 0.0], rtol=0, atol=CLOSED_FORM)


def test_certify_accepts_a_generator_of_levels():
    levels = traded_stack()
    cert = certify((level for level in levels), np.zeros(2))
    assert cert.ok and len(cert.names) == 3


def test_round_off_slack_is_relative_to_the_row():
    """A free row of norm 1e-8 (``1e-8 y_0 <= 0``) must not let the reference move y_0.

    Lexicographic optimum of [1e-8 y_0 <= 0], [y_0 = 1], [y = 0]: y = 0, level 1 at
    violation 1. An absolute slack of 1e-9 on the first row would allow y_0 up to 0.1 and a
    reference 0.9 for level 1, failing the exact answer by a gap of 0.1.
    """
    levels = [
        Level(np.array([[1e-8, 0.0]]), lower=[-np.inf], upper=[0.0], name="tiny"),
        Level(np.array([[1.0, 0.0]]), [1.0], name="pull"),
        Level(np.eye(2), np.zeros(2), name="minimum velocity"),
    ]
    cert = certify(levels, np.zeros(2), 1e-6)
    assert cert.ok, cert.summary()
    np.testing.assert_allclose(cert.references, [0.0, 1.0, 0.0], rtol=0, atol=CLOSED_FORM)


def _row_violation(J, lower, upper, y):
    a = J @ y
    return np.maximum(a - upper, 0.0) + np.maximum(lower - a, 0.0)


def test_a_row_nearly_parallel_to_the_optimal_set_cannot_buy_a_lower_level():
    """fuzz_case("conflicting", 32, 629894073): every strict solver agreed, the
    certificate called them 7.3e-6 / 3.4e-5 worse than optimal at levels 2 and 3.

    Decided independently on the level-0 line: level 0 is 31 independent
    equality rows in 32 variables (exactly met on ``y_p + t v``); along it two
    rows of level 1 are constant (``|J v|`` at round-off), the others confine
    ``t`` to an interval, the level's optimal set; level 2 is then a scalar
    convex problem on that interval (scipy's bounded minimization), whose
    minimizer is the interval's end, where all the solvers are. The old
    certificate's reference had moved ``t`` 3.7e-4 past that end, spending
    the 1e-9 relative widening of a level-1 row (4.9e-7 of violation there,
    2.6e-13 of level-1 norm) to gain 7.3e-6 at level 2.
    """
    from problems import fuzz_case, level_scaled
    from scipy.optimize import minimize_scalar

    case = fuzz_case("conflicting", 32, 629894073)
    levels = level_scaled(case.levels)
    y = tpqp.solve(case.levels, "hqp-quadprog").ydot

    J0, b0 = levels[0].J, levels[0].lower
    assert levels[0].m == 31 and (levels[0].lower == levels[0].upper).all()
    _, s, Vt = np.linalg.svd(J0)
    assert s.min() > 1e-2  # full row rank: the optimal set of level 0 is a line
    v = Vt[-1]
    y_p = np.linalg.lstsq(J0, b0, rcond=None)[0]
    assert np.abs(J0 @ y_p - b0).max() <= 1e-12

    def point(t):
        return y_p + t * v

    L1 = levels[1]
    slope, offset = L1.J @ v, L1.J @ y_p
    constant = np.abs(slope) <= 1e-12
    assert constant.sum() == 2
    # the moving rows: each finite bound is a half-line of t
    lo_t, hi_t = -np.inf, np.inf
    for i in np.flatnonzero(~constant):
        for bound, upper in ((L1.lower[i], False), (L1.upper[i], True)):
            if np.isfinite(bound):
                t = (bound - offset[i]) / slope[i]
                if (slope[i] > 0) != upper:
                    lo_t = max(lo_t, t)
                else:
                    hi_t = min(hi_t, t)
    assert lo_t < hi_t
    level1 = np.linalg.norm(
        _row_violation(L1.J[constant], L1.lower[constant], L1.upper[constant], y_p)
    )

    def f2(t):
        return np.linalg.norm(
            _row_violation(levels[2].J, levels[2].lower, levels[2].upper, point(t))
        )

    best = minimize_scalar(f2, bounds=(lo_t, hi_t), method="bounded", options={"xatol": 1e-12})
    t_opt = min([best.x, lo_t, hi_t], key=f2)
    assert abs(t_opt - lo_t) <= 1e-6  # level 2 pushes against level 1's end
    t_answer = float(v @ (y - y_p))
    assert np.abs(y - point(t_answer)).max() <= 1e-9
    assert abs(t_answer - lo_t) <= 1e-6
    vio = tpqp.violations(levels, y)
    assert abs(vio[1] - level1) <= 1e-9
    # the cascade holds rows within a 1e-10 margin: t_answer is past the end by
    # 1e-10 / |J v| = 7.5e-8, worth 1.5e-9 at level 2 (gradient 0.02)
    assert abs(vio[2] - f2(t_opt)) <= 1e-8

    certificate = certify(levels, y, tol=1e-5)
    assert certificate.ok, certificate.summary()
    assert np.abs(certificate.gaps).max() <= EXACT_GAP
    # the references stay in level 1's optimal set: no level-1 row spent
    reference = certificate.reference_points[2]
    assert _row_violation(L1.J, L1.lower, L1.upper, reference)[~constant].max() <= 1e-9


def test_a_level_without_interior_is_solved_again_on_widened_rows():
    """The 30-variable stack of tasks (a box of 30 narrow intervals, then 3+3+6+6
    equality rows): its last level's admissible set, with the frozen rows widened
    by round-off only, had no interior for clarabel ("insufficient progress"); the
    certificate solves it again with the rows widened to 1e-9 instead of failing
    the level. The answer is the exact cascade's (quadprog)."""
    from tpqp.problems import stack_of_tasks

    levels = stack_of_tasks()
    ydot = tpqp.solve(levels, "hqp-quadprog").ydot
    certificate = certify(levels, ydot, tol=1e-6)
    assert certificate.ok, certificate.summary()
    assert not certificate.failed_levels
