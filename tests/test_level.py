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


# --- malformed inputs: every one a ProblemError naming the level and the field ---------


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(J=[["1.0", "2.0", "0", "0"]]), ["J", "real numbers", "dtype <U"]),
        (dict(J=np.ones((1, N)) * (1 + 1j)), ["J", "complex"]),
        (dict(J=np.ones((1, N)) + 0j), ["J", "complex"]),  # even with a zero imaginary part
        (dict(J=[[1.0, None, 0.0, 0.0]]), ["row 0, column 1 of J", "None"]),
        (dict(J=[[1.0, 0.0, 10**400, 0.0]]), ["row 0, column 2 of J", "too large"]),
        (dict(J=[[1.0, 2.0], [3.0]]), ["J", "real numbers"]),  # ragged
        (dict(J=np.ones((1, N)), xdot=[10**400]), ["row 0 of xdot", "too large"]),
        (dict(J=np.ones((1, N)), xdot=["0.5"]), ["xdot", "real numbers"]),
        (dict(J=np.ones((1, N)), xdot=[0.5j]), ["xdot", "complex"]),
        (dict(J=np.ones((1, N)), activation=[object()]), ["row 0 of activation", "object"]),
        (dict(J=np.ones((1, N)), lower=[0.0], upper=["1"]), ["upper", "real numbers"]),
        (dict(J=np.ones((1, N)), hard=np.array([True])), ["hard", "True or False", "ndarray"]),
        (dict(J=np.ones((1, N)), hard="False"), ["hard", "True or False", "'False'"]),
        (dict(J=np.ones((1, N)), hard=1), ["hard", "True or False"]),
        (dict(J=np.ones((1, N)), hard=None), ["hard", "True or False"]),
    ],
)
def test_malformed_input_names_level_and_field(kwargs, words):
    with pytest.raises(ProblemError) as info:
        Level(name="tool", **kwargs)
    message = str(info.value)
    assert "level 'tool'" in message, message
    for word in words:
        assert word in message, message


def test_numpy_booleans_and_numbers_are_accepted():
    level = Level(np.ones((1, N), dtype=int), [np.int64(2)], hard=np.bool_(True))
    assert level.hard is True and level.J.dtype == np.float64
    assert level.xdot[0] == 2.0
    fractions = pytest.importorskip("fractions")
    level = Level(np.array([[fractions.Fraction(1, 4), 1, True, 0.5]], dtype=object))
    np.testing.assert_array_equal(level.J, [[0.25, 1.0, 1.0, 0.5]])


def test_scipy_sparse_jacobian_is_densified():
    sparse = pytest.importorskip("scipy.sparse")
    dense = J(3)
    for matrix in (sparse.csr_matrix(dense), sparse.csc_array(dense), sparse.coo_matrix(dense)):
        level = Level(matrix, [0.1, 0.2, 0.3], name="s")
        assert type(level.J) is np.ndarray and level.J.dtype == np.float64
        np.testing.assert_array_equal(level.J, dense)
    # and it solves to the dense answer
    dense_answer = tpqp.solve([Level(dense, [0.1, 0.2, 0.3])], "tp").ydot
    sparse_answer = tpqp.solve([Level(sparse.csr_matrix(dense), [0.1, 0.2, 0.3])], "tp").ydot
    np.testing.assert_array_equal(sparse_answer, dense_answer)


@pytest.mark.parametrize("field", ["J", "xdot", "activation", "lower", "upper", "hard", "name"])
def test_level_fields_cannot_be_reassigned_or_deleted(field):
    level = Level(J(), [0.1, 0.2], name="frozen")
    before = getattr(level, field)
    with pytest.raises(ProblemError, match=rf"level 'frozen'.*field '{field}'"):
        setattr(level, field, before)
    with pytest.raises(AttributeError):  # also an AttributeError, as a frozen dataclass
        setattr(level, field, before)
    with pytest.raises(tpqp.exceptions.FrozenLevelError, match=f"'{field}'"):
        delattr(level, field)
    assert getattr(level, field) is before


def test_level_copies_and_pickles():
    import copy
    import pickle

    level = Level(J(), [0.1, 0.2], activation=[0.5, 1.0], hard=True, name="p")
    assert copy.copy(level) is level and copy.deepcopy(level) is level  # immutable
    again = pickle.loads(pickle.dumps(level))
    for field in ("J", "xdot", "activation", "lower", "upper"):
        np.testing.assert_array_equal(getattr(again, field), getattr(level, field))
        assert not getattr(again, field).flags.writeable
    assert again.hard is True and again.name == "p" and (again.m, again.n) == (2, N)


def test_one_sided_bound_requires_xdot_or_the_other_bound():
    with pytest.raises(ProblemError, match=r"level 'b'.*only lower.*upper=np.inf.*xdot"):
        Level(J(), lower=[0.0, 1.0], name="b")
    with pytest.raises(ProblemError, match=r"level 'b'.*only upper.*lower=-np.inf.*xdot"):
        Level(J(), upper=[0.0, 1.0], name="b")
    one_sided = Level(J(), lower=[0.0, 1.0], upper=[np.inf, np.inf])
    np.testing.assert_array_equal(one_sided.xdot, [0.0, 1.0])  # closest point to zero
    with_reference = Level(J(), [0.5, 2.0], lower=[0.0, 1.0])
    np.testing.assert_array_equal(with_reference.upper, [0.5, 2.0])  # the reference rate
    with pytest.raises(ProblemError, match="row 0 has lower 1.0 > upper 0.5"):
        Level(J(), [0.5, 2.0], lower=[1.0, 1.0])


def test_generators_of_levels():
    rng = np.random.default_rng(4)
    levels = [Level(rng.standard_normal((2, N)), rng.standard_normal(2)) for _ in range(3)]
    expected = tpqp.solve(levels, "tp").ydot
    solution = tpqp.solve((level for level in levels), "tp")
    np.testing.assert_array_equal(solution.ydot, expected)
    assert len(solution.levels) == 3  # the diagnostics still see every level
    with pytest.raises(ProblemError, match=r"got a generator; pass list\(levels\)"):
        tpqp.validate_hierarchy(level for level in levels)
    with pytest.raises(ProblemError, match="expected a sequence of Level"):
        tpqp.solve(5, "tp")
    with pytest.raises(ProblemError, match="level 0 is a str"):
        tpqp.solve("abc", "tp")
    assert len(tpqp.with_minimum_velocity(iter(levels))) == 4


# --- the fast constructors --------------------------------------------------------


def _fields(level):
    return [level.J, level.xdot, level.activation, level.lower, level.upper]


def test_from_arrays_is_the_constructor():
    rng = np.random.default_rng(0)
    J_ = rng.standard_normal((3, N))
    xdot = rng.standard_normal(3)
    activation = rng.uniform(0, 1, 3)
    lower, upper = xdot - 1.0, np.array([np.inf, 0.0, 2.0]) + xdot
    fast = Level.from_arrays(J_, xdot, activation, lower, upper, True, "f")
    slow = Level(J_, xdot, activation, lower, upper, True, "f")
    for a, b in zip(_fields(fast), _fields(slow), strict=True):
        np.testing.assert_array_equal(a, b)
        assert not a.flags.writeable
    J_[0, 0] = 123.0
    assert fast.J[0, 0] != 123.0  # copied
    assert (fast.hard, fast.name, fast.m, fast.n) == (True, "f", 3, N)


@pytest.mark.parametrize(
    "change, words",
    [
        (dict(J=np.array([[1.0, np.nan, 0, 0], [0, 0, 0, 0]])), ["row 0, column 1", "J", "nan"]),
        (dict(xdot=np.array([1.0, np.inf])), ["row 1", "xdot", "inf"]),
        (dict(activation=np.array([0.5, 1.5])), ["row 1", "activation"]),
        (dict(activation=np.array([np.nan, 1.0])), ["row 0", "activation"]),
        (dict(lower=np.array([0.0, 2.0])), ["row 1", "lower 2.0 > upper 1.0"]),
        (dict(lower=np.array([np.inf, 0.0])), ["row 0", "lower", "inf"]),
        (dict(upper=np.array([1.0, -np.inf])), ["row 1", "upper", "inf"]),
        (dict(upper=np.array([np.nan, 1.0])), ["row 0", "upper", "nan"]),
        (dict(xdot=np.array([1.0, 2.0, 3.0])), ["xdot", "shape (2,)"]),
        (dict(J=np.ones((2, N), dtype=np.float32) * np.nan), ["J", "nan"]),
        (dict(hard="yes"), ["hard", "True or False"]),
    ],
)
def test_fast_constructors_give_the_constructor_messages(change, words):
    fields = dict(
        J=J(),
        xdot=np.array([0.5, 0.5]),
        activation=np.array([1.0, 1.0]),
        lower=np.array([0.0, 0.0]),
        upper=np.array([1.0, 1.0]),
        hard=False,
    )
    fields.update(change)
    with pytest.raises(ProblemError) as info:
        Level.from_arrays(**fields, name="fast")
    for word in ["'fast'", *words]:
        assert word in str(info.value), str(info.value)
    if fields["J"].dtype != np.float64 or fields["xdot"].shape != (2,) or "hard" in change:
        return
    # the same through split_levels, as the second of two levels
    good = Level(np.eye(N)[:1], [0.0], name="good")
    stacked_J = np.concatenate([good.J, fields["J"]])
    keys = ["xdot", "activation", "lower", "upper"]
    V = np.array([np.concatenate([getattr(good, k), fields[k]]) for k in keys])
    with pytest.raises(ProblemError) as info:
        tpqp.level.split_levels(stacked_J, V, [1, 2], [False, False], ["good", "fast"])
    for word in ["'fast'", *words]:
        assert word in str(info.value), str(info.value)


def test_split_levels_matches_the_constructor_and_owns_its_arrays():
    rng = np.random.default_rng(2)
    sizes = [2, 0, 3, 1]
    M = sum(sizes)
    J_ = rng.standard_normal((M, N))
    V = np.array(
        [rng.standard_normal(M), rng.uniform(0, 1, M), np.full(M, -np.inf), np.full(M, np.inf)]
    )
    levels = tpqp.level.split_levels(
        J_, V, sizes, [True, False, np.bool_(False), False], list("abcd")
    )
    start = 0
    for k, level in enumerate(levels):
        stop = start + sizes[k]
        ref = Level(
            J_[start:stop],
            V[0, start:stop],
            V[1, start:stop],
            V[2, start:stop],
            V[3, start:stop],
            bool(k == 0),
            "abcd"[k],
        )
        for a, b in zip(_fields(level), _fields(ref), strict=True):
            np.testing.assert_array_equal(a, b)
            assert not a.flags.writeable and a.flags.c_contiguous
        assert (level.hard, level.name, level.m, level.n) == (ref.hard, ref.name, ref.m, N)
        start = stop
    assert not J_.flags.writeable and not V.flags.writeable
    with pytest.raises(ProblemError, match="sizes summing to M"):
        tpqp.level.split_levels(
            rng.standard_normal((3, N)), np.zeros((4, 3)), [1, 1], [0, 0], "ab"
        )


# --- property: whatever the input, a Level or a ProblemError ------------------------------

hypothesis = pytest.importorskip("hypothesis")
st = hypothesis.strategies

_ODD_SCALARS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**400), max_value=10**400),
    st.booleans(),
    st.complex_numbers(allow_nan=True),
    st.text(max_size=3),
    st.none(),
    st.just(object()),
    st.just({}),
)
_FIELD = st.one_of(
    st.none(),
    _ODD_SCALARS,
    st.lists(_ODD_SCALARS, max_size=3),
    st.lists(st.lists(_ODD_SCALARS, min_size=2, max_size=2), min_size=1, max_size=2),
    st.lists(st.floats(-2, 2), min_size=2, max_size=2),
)


@hypothesis.settings(max_examples=150, deadline=None)
@hypothesis.given(
    J=st.one_of(_FIELD, st.just(np.ones((2, 2)))),
    xdot=_FIELD,
    activation=_FIELD,
    lower=_FIELD,
    upper=_FIELD,
    hard=st.one_of(st.booleans(), _ODD_SCALARS),
)
def test_any_input_gives_a_level_or_a_problem_error(J, xdot, activation, lower, upper, hard):
    try:
        level = Level(J, xdot, activation, lower, upper, hard, "fuzz")
    except ProblemError as error:
        assert "level 'fuzz'" in str(error)
        return
    for field in (level.J, level.xdot, level.activation, level.lower, level.upper):
        assert field.dtype == np.float64 and not field.flags.writeable
    assert np.isfinite(level.J).all() and np.isfinite(level.xdot).all()
    assert (level.lower <= level.upper).all() and isinstance(level.hard, bool)
    assert ((level.activation >= 0) & (level.activation <= 1)).all()
