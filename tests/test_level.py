"""Validation of the numeric problem: bad input raises ProblemError naming it."""

import numpy as np
import pytest

import tpqp
from tpqp import Level, ProblemError

N = 4


def J(m=2, n=N):
    return np.arange(m * n, dtype=float).reshape(m, n) / 10.0


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(J=np.ones(N)), ["2-D", "J"]),
        (dict(J=np.ones((2, 0))), ["no columns"]),
        (dict(J=np.array([[1.0, np.nan, 0, 0], [0, 0, 0, 0]])), ["row 0, column 1", "J", "nan"]),
        (dict(J=np.array([[1.0, 0, 0, 0], [0, 0, np.inf, 0]])), ["row 1, column 2", "J", "inf"]),
        (dict(J=J(), xdot=[1.0, np.nan]), ["row 1", "xdot", "nan"]),
        (dict(J=J(), xdot=[1.0, np.inf]), ["row 1", "xdot", "inf"]),
        (dict(J=J(), xdot=[1.0, 2.0, 3.0]), ["xdot", "shape (2,)", "(3,)"]),
        (dict(J=J(), activation=[0.5, 1.5]), ["row 1", "activation", "[0, 1]"]),
        (dict(J=J(), activation=[-0.1, 1.0]), ["row 0", "activation"]),
        (dict(J=J(), activation=[np.nan, 1.0]), ["row 0", "activation"]),
        (dict(J=J(), activation=[1.0]), ["activation", "shape (2,)"]),
        (dict(J=J(), lower=[0.0, 1.0], upper=[1.0, 0.5]), ["row 1", "lower", "upper"]),
        (dict(J=J(), lower=[np.inf, 0.0], upper=[np.inf, 1.0]), ["row 0", "lower", "inf"]),
        (dict(J=J(), lower=[0.0, 0.0], upper=[1.0, -np.inf]), ["row 1", "upper", "inf"]),
        (dict(J=J(), lower=[0.0, np.nan]), ["row 1", "lower", "nan"]),
        (dict(J=J(), upper=[np.nan, 1.0]), ["row 0", "upper", "nan"]),
        (dict(J=J(), xdot=[0.0, 2.0], upper=[1.0, 1.0]), ["row 1", "lower 2.0 > upper 1.0"]),
    ],
)
def test_bad_level_names_row_and_field(kwargs, words):
    with pytest.raises(ProblemError) as info:
        Level(name="tool", **kwargs)
    message = str(info.value)
    assert "'tool'" in message
    for word in words:
        assert word in message, message


def test_error_classes():
    assert issubclass(ProblemError, tpqp.TpqpError)
    assert issubclass(tpqp.TpqpError, ValueError)
    assert issubclass(tpqp.BackendNotFound, tpqp.TpqpError)
    assert issubclass(tpqp.SolverFailed, tpqp.TpqpError)


def test_defaults_and_immutability():
    level = Level(J(), [0.3, -0.2])
    np.testing.assert_array_equal(level.lower, [0.3, -0.2])
    np.testing.assert_array_equal(level.upper, [0.3, -0.2])
    np.testing.assert_array_equal(level.activation, [1.0, 1.0])
    assert level.is_equality.all()
    with pytest.raises(ValueError):
        level.J[0, 0] = 5.0
    source = J()
    level = Level(source)
    source[0, 0] = 99.0
    assert level.J[0, 0] == 0.0  # copied
    np.testing.assert_array_equal(level.xdot, [0.0, 0.0])


def test_default_reference_rate_is_closest_point_of_bounds_to_zero():
    level = Level(J(3), lower=[0.2, -np.inf, -1.0], upper=[np.inf, -0.5, 2.0])
    np.testing.assert_array_equal(level.xdot, [0.2, -0.5, 0.0])
    assert not level.is_equality.any()


def test_hierarchy_validation_names_level_index():
    levels = [Level(J(), name="a"), Level(np.ones((1, N + 1)), name="b")]
    with pytest.raises(ProblemError, match=r"level 1 'b'.*5 columns.*level 0 'a'.*4"):
        tpqp.solve(levels, "tp")
    with pytest.raises(ProblemError, match="empty"):
        tpqp.solve([], "tp")
    with pytest.raises(ProblemError, match="level 1 is a ndarray"):
        tpqp.solve([Level(J()), np.eye(N)], "tp")
    with pytest.raises(ProblemError, match="single Level"):
        tpqp.solve(Level(J()), "tp")


def test_minimum_velocity_only_when_asked():
    levels = [Level(J())]
    closed = tpqp.with_minimum_velocity(levels)
    assert len(levels) == 1 and len(closed) == 2
    np.testing.assert_array_equal(closed[-1].J, np.eye(N))
    np.testing.assert_array_equal(closed[-1].xdot, np.zeros(N))
