"""tpqp.bench.scaling: the seeded stacks, the sweeps and their long-format rows."""

from __future__ import annotations

import math

import numpy as np
import pytest

import tpqp
from tpqp.backends import registry
from tpqp.bench import scaling

#: written here, not read from the module: the columns the CLI and report rely on
EXPECTED_COLUMNS = (
    "sweep",
    "backend",
    "n",
    "n_levels",
    "rows",
    "seed",
    "solves",
    "failures",
    "median_s",
    "p95_s",
    "max_s",
    "ratio_to_baseline",
    "baseline",
    "failure",
)


# --- the stacks -------------------------------------------------------------------


def same_levels(a: list[tpqp.Level], b: list[tpqp.Level]) -> bool:
    fields = ("J", "xdot", "activation", "lower", "upper")
    return len(a) == len(b) and all(
        all(np.array_equal(getattr(x, f), getattr(y, f)) for f in fields)
        for x, y in zip(a, b, strict=True)
    )


@pytest.mark.parametrize(("n", "n_levels"), [(6, 1), (13, 5), (50, 5), (13, 10)])
def test_random_stack_shape_and_fields(n: int, n_levels: int) -> None:
    stack = scaling.random_stack(n, n_levels, seed=3)
    assert tpqp.validate_hierarchy(stack) == n
    assert len(stack) == n_levels + 1
    m = max(1, round(0.4 * n))
    assert scaling.rows_per_level(n) == m
    for level in stack[:-1]:
        assert level.J.shape == (m, n)
        assert ((level.activation > 0) & (level.activation <= 1)).all()
        eq = level.is_equality
        # equality rows: fully active, xdot = lower = upper
        assert (level.activation[eq] == 1.0).all()
        np.testing.assert_array_equal(level.xdot[eq], level.lower[eq])
        # inequality rows: velocity dampers J ydot >= l, xdot = l, upper = +inf
        assert np.isposinf(level.upper[~eq]).all()
        np.testing.assert_array_equal(level.xdot[~eq], level.lower[~eq])
        assert ((level.lower[~eq] >= 0.05) & (level.lower[~eq] <= 0.3)).all()
    closing = stack[-1]
    np.testing.assert_array_equal(closing.J, np.eye(n))
    np.testing.assert_array_equal(closing.xdot, np.zeros(n))


def test_random_stack_mixes_equality_and_inequality_rows() -> None:
    rows = np.concatenate([lv.is_equality for lv in scaling.random_stack(50, 5, seed=0)[:-1]])
    assert 0.3 < rows.mean() < 0.7


def test_random_stack_is_deterministic() -> None:
    assert same_levels(scaling.random_stack(13, 5, seed=4), scaling.random_stack(13, 5, seed=4))
    assert not same_levels(
        scaling.random_stack(13, 5, seed=4), scaling.random_stack(13, 5, seed=5)
    )


def test_more_levels_extend_the_same_stack() -> None:
    five = scaling.random_stack(13, 5, seed=2)
    six = scaling.random_stack(13, 6, seed=2)
    assert same_levels(five[:-1], six[:5])


def test_stack_sequence_drifts() -> None:
    sequence = scaling.stack_sequence(10, 3, seed=1, steps=4)
    assert len(sequence) == 4
    for t, stack in enumerate(sequence):
        assert same_levels(stack, scaling.random_stack(10, 3, seed=1, step=t))
    first, second = sequence[0][0], sequence[1][0]
    assert 0 < np.abs(first.J - second.J).max() < 0.1
    np.testing.assert_array_equal(first.activation, second.activation)


@pytest.mark.parametrize("bad", [0, -3, 2.5, True])
def test_random_stack_rejects_bad_sizes(bad) -> None:
    with pytest.raises(ValueError, match="n must be"):
        scaling.random_stack(bad, 3)
    with pytest.raises(ValueError, match="n_levels must be"):
        scaling.random_stack(5, bad)


# --- the sweeps --------------------------------------------------------------------


def test_scaling_columns() -> None:
    assert scaling.SCALING_COLUMNS == EXPECTED_COLUMNS
    for column in scaling.SCALING_COLUMNS:
        assert f"``{column}``" in scaling.__doc__, column


def test_default_sweeps_cover_6_to_50_variables_and_1_to_10_levels() -> None:
    calls = []
    rows = scaling.run_scaling(
        ["tp", "icat"], repeats=2, warmup=1, seeds=(0,), progress=lambda *a: calls.append(a)
    )
    assert all(tuple(row) == EXPECTED_COLUMNS for row in rows)
    variables = [row for row in rows if row["sweep"] == "variables"]
    levels = [row for row in rows if row["sweep"] == "levels"]
    assert len(rows) == len(variables) + len(levels)
    ns = sorted({row["n"] for row in variables})
    assert ns[0] == 6 and ns[-1] >= 50 and len(ns) >= 5
    assert {row["n_levels"] for row in variables} == {scaling.VARIABLES_SWEEP_LEVELS}
    assert sorted({row["n_levels"] for row in levels}) == list(range(1, 11))
    assert {row["n"] for row in levels} == {13}
    assert len(rows) == 2 * (len(ns) + 10)
    total = len(ns) + 10
    assert calls == [(k, total) for k in range(1, total + 1)]
    for row in rows:
        stack = scaling.random_stack(row["n"], row["n_levels"], seed=row["seed"])
        assert row["rows"] == sum(level.m for level in stack[:-1])
        assert row["solves"] == 2 and row["failures"] == 0 and row["failure"] == ""
        assert row["backend"] in ("tp", "icat") and row["baseline"] == "tp"
        assert 0 < row["median_s"] <= row["p95_s"] <= row["max_s"]


def test_ratio_is_against_the_baseline_of_the_same_group() -> None:
    backends = ["icat", "tp"]
    if "hqp-daqp" in tpqp.available_backends():
        backends.append("hqp-daqp")
    rows = scaling.run_scaling(
        backends, variables=(6, 20), levels=(3,), repeats=3, warmup=1, seeds=(0, 1)
    )
    assert len(rows) == len(backends) * 3 * 2
    groups: dict[tuple, dict[str, dict]] = {}
    for row in rows:
        key = (row["sweep"], row["n"], row["n_levels"], row["seed"])
        groups.setdefault(key, {})[row["backend"]] = row
    assert len(groups) == 6
    for group in groups.values():
        assert set(group) == set(backends)
        base = group["tp"]["median_s"]
        for row in group.values():
            assert row["baseline"] == "tp"  # the default when tp is timed
            assert row["ratio_to_baseline"] == pytest.approx(row["median_s"] / base, rel=1e-12)
        assert group["tp"]["ratio_to_baseline"] == 1.0
    explicit = scaling.run_scaling(
        ["icat", "tp"],
        variables=(6,),
        levels=(),
        repeats=2,
        warmup=0,
        seeds=(0,),
        baseline="icat",
    )
    assert [row["baseline"] for row in explicit] == ["icat", "icat"]
    assert explicit[0]["ratio_to_baseline"] == 1.0


def test_default_baseline_without_tp_is_the_first_backend() -> None:
    rows = scaling.run_scaling(["icat"], variables=(6,), levels=(), repeats=1, warmup=0)
    assert {row["baseline"] for row in rows} == {"icat"}
    assert [row["seed"] for row in rows] == [0, 1, 2]


# --- failures ----------------------------------------------------------------------


class AlwaysFails(tpqp.Backend):
    """Returns a failed solution at level 0."""

    def solve(self, levels, n):
        return tpqp.Solution(
            np.zeros(n),
            self.name,
            status=tpqp.Status.FAILED,
            failed_level=0,
            solver="fake",
            native_status="gave up",
        )


class AlwaysRaises(tpqp.Backend):
    """Raises a foreign exception, as a buggy solver binding would."""

    def solve(self, levels, n):
        raise RuntimeError("segfault avoided")


@pytest.fixture
def failing_backends(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Two failing backends, registered for this test only."""
    for name, factory in (("bench-fails", AlwaysFails), ("bench-raises", AlwaysRaises)):
        spec = tpqp.BackendSpec(name, factory, "fails, for tests")
        monkeypatch.setitem(registry._REGISTRY, name, spec)
    return ["bench-fails", "bench-raises"]


def test_failing_backends_are_recorded_not_raised(failing_backends: list[str]) -> None:
    rows = scaling.run_scaling(
        ["tp", *failing_backends], variables=(6,), levels=(2,), repeats=3, warmup=1, seeds=(0, 1)
    )
    assert len(rows) == 3 * 2 * 2
    for row in rows:
        assert tuple(row) == EXPECTED_COLUMNS
        assert row["solves"] == 3
        if row["backend"] == "tp":
            assert row["failures"] == 0 and row["ratio_to_baseline"] == 1.0
            continue
        assert row["failures"] == 3
        assert all(math.isnan(row[c]) for c in ("median_s", "p95_s", "max_s"))
        assert math.isnan(row["ratio_to_baseline"])
    reasons = {row["backend"]: row["failure"] for row in rows}
    assert reasons["bench-fails"] == "rejected: status failed at level 0 (fake: gave up)"
    assert reasons["bench-raises"] == "RuntimeError: segfault avoided"


def test_a_failing_baseline_gives_nan_ratios(failing_backends: list[str]) -> None:
    rows = scaling.run_scaling(
        ["tp", "bench-fails"],
        variables=(6,),
        levels=(),
        repeats=2,
        warmup=0,
        seeds=(0,),
        baseline="bench-fails",
    )
    assert len(rows) == 2
    assert all(math.isnan(row["ratio_to_baseline"]) for row in rows)
    assert rows[0]["failures"] == 0 and rows[0]["median_s"] > 0


def test_bad_arguments_fail_before_timing() -> None:
    calls = []
    with pytest.raises(tpqp.BackendNotFound):
        scaling.run_scaling(["tp", "no-such-backend"], progress=lambda *a: calls.append(a))
    assert calls == []
    with pytest.raises(ValueError, match="not among the backends"):
        scaling.run_scaling(["tp"], baseline="icat")
    with pytest.raises(ValueError, match="twice"):
        scaling.run_scaling(["tp", "tp"])
    with pytest.raises(ValueError, match="no backends"):
        scaling.run_scaling([])
    with pytest.raises(ValueError, match="repeats"):
        scaling.run_scaling(["tp"], repeats=0)
    with pytest.raises(ValueError, match="n must be"):
        scaling.run_scaling(["tp"], variables=(0,))
