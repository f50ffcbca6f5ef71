"""The fast paths of the control step: the manipulability QR, lazy level fields, batched checks.

- ``_product_gradient_qr`` (the manipulability kernel's path away from
  singularities) against independent computations: ``sqrt(det(J J^T))`` and
  ``mu (J^+)^T`` by numpy, and the SVD formulas of the numpy reference, on
  random states of both arms and every row choice; the task's value and
  gradient against finite differences.
- The levels of a split make their array fields on first read: the same
  read-only views as built eagerly, whatever is read first, and
  :func:`tpqp.level.stacked_source` still tells one split's levels from
  anything else.
- The compiled build's checks, now C-level passes over recorded lists:
  every change they guard (a gain, a ``max_rate``, a target's shape, the
  thresholds, a rebinding, a transition outside [0, 1]) still takes the full
  path, with its answer or its error.
"""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

import tpqp
from tpqp import tasks
from tpqp.exceptions import FrozenLevelError
from tpqp.level import Level, split_levels, stacked_source
from tpqp.robots import StateError, load_uvms
from tpqp.tasks import TaskError
from tpqp.tasks._kernels import (
    QR_CONDITION_LIMIT,
    _product_gradient_qr,
    _product_gradient_svd,
)

FIELDS = ("J", "xdot", "activation", "lower", "upper")
ROWS = {"all": slice(0, 6), "linear": slice(0, 3), "angular": slice(3, 6)}


@pytest.fixture(scope="module", params=["uvms7", "uvms4"])
def robot(request):
    return load_uvms(request.param)


def _mid(robot):
    return 0.5 * (robot.joint_lower + robot.joint_upper)


def _random_state(robot, rng, k):
    q = rng.uniform(robot.joint_lower, robot.joint_upper)
    if k % 4 == 0:  # stretched: some joints straight (near-singular, ill-conditioned)
        q[rng.choice(robot.n_arm, size=robot.n_arm // 2, replace=False)] = 0.0
    robot.set_state([0.5, -1.0, -20.0, rng.uniform(-1, 1), rng.uniform(-0.5, 0.5),
                     rng.uniform(-3, 3)], q)  # fmt: skip


# --- the manipulability from a QR ----------------------------------------------------------


@pytest.mark.parametrize("rows", ["all", "linear", "angular"])
def test_qr_product_and_gradient_are_those_of_det_and_pseudo_inverse(robot, rows):
    """1000 states: mu = sqrt(det(J J^T)) (or of J^T J), G = mu pinv(J)^T, by numpy.

    The determinant of ``J J^T`` loses accuracy with the square of the
    condition number of ``J``: it is the reference where ``J`` is well
    conditioned (cond <= 100, its own error about 1e-12); the pseudo-inverse
    (an SVD) everywhere the QR answers.
    """
    rng = np.random.default_rng(11)
    answered = refused = 0
    for k in range(1000):
        _random_state(robot, rng, k)
        Jr = np.ascontiguousarray(robot.frame_jacobian("tool")[ROWS[rows], : robot.n_arm])
        G = np.full(Jr.shape, np.nan)
        mu = _product_gradient_qr(Jr, G)
        s = np.linalg.svd(Jr, compute_uv=False)
        if mu < 0.0:
            refused += 1
            assert np.isnan(G).all()  # not written
            # refused only where J is ill-conditioned (||R||_F ||R^-1||_F >= cond_2(J))
            assert s[0] > QR_CONDITION_LIMIT / np.sqrt(Jr.size) * s[-1]
            continue
        answered += 1
        assert s[0] / s[-1] <= QR_CONDITION_LIMIT  # a bound on the condition number
        product = float(np.prod(s))
        assert abs(mu - product) <= 1e-10 * product
        expected_G = product * np.linalg.pinv(Jr).T
        assert np.abs(G - expected_G).max() <= 1e-10 * np.abs(expected_G).max()
        if s[0] <= 100.0 * s[-1]:
            A = Jr @ Jr.T if Jr.shape[0] <= Jr.shape[1] else Jr.T @ Jr
            det_mu = np.sqrt(np.linalg.det(A))
            assert abs(mu - det_mu) <= 1e-10 * det_mu
    assert answered > 500
    if rows != "angular":  # (straight joints leave the angular rows well conditioned)
        assert refused > 0  # stretched states refused: the SVD answers there


@pytest.mark.parametrize("rows", ["all", "linear", "angular"])
def test_qr_and_svd_paths_agree_where_both_answer(robot, rows):
    rng = np.random.default_rng(12)
    for k in range(1000):
        _random_state(robot, rng, k)
        Jr = np.ascontiguousarray(robot.frame_jacobian("tool")[ROWS[rows], : robot.n_arm])
        G_qr, G_svd = np.zeros(Jr.shape), np.zeros(Jr.shape)
        mu_qr = _product_gradient_qr(Jr, G_qr)
        mu_svd = _product_gradient_svd(Jr, G_svd)
        if mu_qr < 0.0:
            continue
        assert abs(mu_qr - mu_svd) <= 1e-10 * mu_svd
        assert np.abs(G_qr - G_svd).max() <= 1e-10 * np.abs(G_svd).max()


@pytest.mark.parametrize("rows", ["all", "linear", "angular"])
def test_manipulability_task_matches_the_numpy_reference_on_1000_states(robot, rows):
    """The task's compiled value and gradient against the SVD reference.

    Where the QR answers: to 1e-10 relative. Elsewhere the compiled SVD runs
    the reference's formulas: the tolerances of the kernel's test in
    test_tasks (near a singularity ``mu`` is round-off, relative errors mean
    nothing there).
    """
    rng = np.random.default_rng(13)
    compiled = tasks.ManipulabilityTask(rows=rows)
    reference = tasks.ManipulabilityTask(rows=rows, kernel="numpy")
    compiled.bind(robot)
    reference.bind(robot)
    by_qr = 0
    for k in range(1000):
        _random_state(robot, rng, k)
        x, J = compiled._evaluate(robot)
        x_ref, J_ref = reference._evaluate(robot)
        Jr = np.ascontiguousarray(robot.frame_jacobian("tool")[ROWS[rows], : robot.n_arm])
        scale = float(np.abs(J_ref).max())
        if _product_gradient_qr(Jr, np.zeros(Jr.shape)) >= 0.0:
            by_qr += 1
            assert abs(x[0] - x_ref[0]) <= 1e-10 * x_ref[0]
            assert np.abs(J - J_ref).max() <= 1e-10 * scale
        else:
            assert abs(x[0] - x_ref[0]) <= 1e-13 * max(1.0, abs(x_ref[0]))
            assert np.abs(J - J_ref).max() <= 1e-12 * max(1.0, scale)
    assert by_qr > 500


def test_manipulability_gradient_against_finite_differences(robot):
    """The compiled gradient (QR path) against central differences of mu over each joint."""
    rng = np.random.default_rng(14)
    task = tasks.ManipulabilityTask()
    task.bind(robot)
    checked = 0
    for _ in range(40):
        q = rng.uniform(robot.joint_lower + 0.3, robot.joint_upper - 0.3)
        eta = [0.0, 0.0, -20.0, 0.1, -0.2, 0.5]
        robot.set_state(eta, q)
        Jr = np.ascontiguousarray(robot.frame_jacobian("tool")[:, : robot.n_arm])
        if _product_gradient_qr(Jr, np.zeros(Jr.shape)) < 0.0:
            continue  # the SVD path: its own finite-difference test (test_jacobians)
        mu, J = task._evaluate(robot)
        h = 1e-6
        fd = np.empty(robot.n_arm)
        for j in range(robot.n_arm):
            step = np.zeros(robot.n_arm)
            step[j] = h
            robot.set_state(eta, q + step)
            up = task._evaluate(robot)[0][0]
            robot.set_state(eta, q - step)
            down = task._evaluate(robot)[0][0]
            fd[j] = (up - down) / (2 * h)
        assert np.abs(J[0, : robot.n_arm] - fd).max() <= 1e-6 * max(1e-3, np.abs(fd).max())
        checked += 1
    assert checked > 20


# --- levels whose fields are made on first read ------------------------------------------


def _split(rng, sizes=(2, 0, 3, 1), n=4, hard_level=1):
    M = sum(sizes)
    J = rng.normal(size=(M, n))
    lower = rng.uniform(-1, 0, M)
    V = np.array([rng.normal(size=M), rng.uniform(0, 1, M), lower, lower + 0.5])
    hard = [k == hard_level for k in range(len(sizes))]
    levels = split_levels(J.copy(), V.copy(), list(sizes), hard,
                          [f"l{k}" for k in range(len(sizes))])  # fmt: skip
    return levels, J, V, sizes


@pytest.mark.parametrize("first", [*FIELDS, "repr", "pickle"])
def test_lazy_fields_are_the_constructor_fields_whatever_is_read_first(first):
    rng = np.random.default_rng(21)
    levels, J, V, sizes = _split(rng)
    start = 0
    for level, size in zip(levels, sizes, strict=True):
        rows = slice(start, start + size)
        start += size
        if first == "repr":
            repr(level)
        elif first == "pickle":
            level = pickle.loads(pickle.dumps(level))
        else:
            getattr(level, first)
        expected = Level(J[rows], V[0, rows], V[1, rows], V[2, rows], V[3, rows],
                         level.hard, level.name)  # fmt: skip
        for field in FIELDS:
            value = getattr(level, field)
            np.testing.assert_array_equal(value, getattr(expected, field))
            assert not value.flags.writeable
            assert getattr(level, field) is value  # made once, then kept
        assert (level.m, level.n) == (size, 4)


def test_lazy_fields_stay_frozen_and_unknown_attributes_raise():
    levels, *_ = _split(np.random.default_rng(22))
    level = levels[0]
    with pytest.raises(FrozenLevelError):
        level.J = np.zeros((2, 4))
    with pytest.raises(FrozenLevelError):
        level.xdot = np.zeros(2)  # not read yet: still frozen
    with pytest.raises(ValueError):
        level.lower[0] = 5.0
    with pytest.raises(AttributeError, match="nope"):
        level.nope  # noqa: B018
    assert not hasattr(level, "nope")
    alone = Level(np.eye(2), [1.0, 2.0])
    with pytest.raises(AttributeError):
        alone.missing  # noqa: B018


def test_stacked_source_tells_one_split_whatever_fields_were_read():
    rng = np.random.default_rng(23)
    levels, *_ = _split(rng)
    other, *_ = _split(rng)
    stack = stacked_source(levels)
    assert stack is not None and stack.n == 4
    levels[1].J  # noqa: B018 - a field made: the identity does not change
    assert stacked_source(levels) is stack
    assert stacked_source([copy.copy(lv) for lv in levels]) is stack
    for sequence in (
        levels[:-1],
        levels[::-1],
        [levels[0], *other[1:]],
        [*levels, levels[0]],
        [pickle.loads(pickle.dumps(lv)) for lv in levels],
    ):
        assert stacked_source(sequence) is None
    # the stacked arrays hold the same numbers as the levels' own fields
    np.testing.assert_array_equal(stack.J, np.concatenate([lv.J for lv in levels]))
    np.testing.assert_array_equal(stack.upper, np.concatenate([lv.upper for lv in levels]))


def test_solving_lazy_levels_gives_the_constructor_levels_answer():
    rng = np.random.default_rng(24)
    for backend in ("icat", "hqp"):
        solver = tpqp.Solver(backend)
        for _ in range(20):
            levels, J, V, sizes = _split(rng, sizes=(2, 3, 1), n=5, hard_level=-1)
            offsets = np.cumsum((0, *sizes))
            eager = [
                Level(J[a:b], V[0, a:b], V[1, a:b], V[2, a:b], V[3, a:b], name=lv.name)
                for lv, a, b in zip(levels, offsets[:-1], offsets[1:], strict=True)
            ]
            np.testing.assert_allclose(
                solver.solve(levels).ydot, solver.solve(eager).ydot, rtol=0, atol=1e-12
            )


# --- the compiled build's checks -------------------------------------------------------------


def _stack(robot):
    limits = tasks.JointLimitsTask(band=0.2)
    tool = tasks.ToolPositionTask([0.5, 0.2, -20.5], gain=0.8, max_rate=0.3)
    attitude = tasks.HorizontalAttitudeTask(maximum=0.3, band=0.1)
    return tasks.PriorityStack(
        [[limits], [attitude], [tool], [tasks.MinimumVelocityTask()]], robot=robot
    )


def _reference(stack, robot, t=None):
    reference = tasks.PriorityStack(
        stack.groups, actions=stack.actions, robot=robot, kernel="numpy"
    )
    return reference.build(robot, t)


def _same(problem, reference):
    for level, ref in zip(problem.levels, reference.levels, strict=True):
        for field in FIELDS:
            np.testing.assert_array_equal(getattr(level, field), getattr(ref, field))


def test_every_guarded_change_applies_at_the_next_build(robot):
    robot.set_state([0.0, 0.0, -20.0, 0.2, 0.0, 0.0], _mid(robot))
    stack = _stack(robot)
    limits, attitude, tool, _ = stack.tasks
    stack.build(robot)
    stack.build(robot)
    assert stack._plan is not None

    def check():
        problem = stack.build(robot)
        _same(problem, _reference(stack, robot))
        stack.build(robot)
        assert stack._plan is not None  # recorded again

    tool.gain = 0.5
    check()
    tool.max_rate = 0.01
    check()
    tool.set_goal([0.1, 0.1, -21.0])  # a new target: read at every build, no new plan needed
    problem = stack.build(robot)
    _same(problem, _reference(stack, robot))
    attitude._set_thresholds(1)  # new thresholds (a new _row_constants)
    check()
    other = load_uvms(robot.name)  # another model: every task rebinds
    other.set_configuration(robot.configuration)
    _same(stack.build(other), _reference(stack, other))


@pytest.mark.parametrize("bad", [-0.5, 1.5, float("nan")])
def test_a_transition_outside_0_1_raises_the_tasks_error(robot, bad, monkeypatch):
    robot.set_state([0.0, 0.0, -20.0, 0.0, 0.0, 0.0], _mid(robot))
    tool = tasks.ToolPositionTask([0.5, 0.2, -20.5])
    hold = tasks.ArmFixedTask()
    actions = tasks.ActionManager(
        [tasks.Action("a", [tool]), tasks.Action("b", [hold])], initial="a", duration=1.0
    )
    stack = tasks.PriorityStack([[tool], [hold], [tasks.MinimumVelocityTask()]],
                                actions=actions, robot=robot)  # fmt: skip
    stack.build(robot, 0.0)
    stack.build(robot, 0.0)
    assert stack._plan is not None
    monkeypatch.setattr(actions, "transition_activations", lambda t: {id(tool): bad})
    with pytest.raises(TaskError, match="transition activation"):
        stack.build(robot, 0.0)


# --- the configuration's finiteness test -------------------------------------------------------


def test_set_configuration_names_a_non_finite_entry_and_accepts_huge_finite_ones(robot):
    c = robot.configuration
    for index, bad in ((0, np.nan), (8, np.inf), (9, -np.inf)):
        wrong = c.copy()
        wrong[index] = bad
        with pytest.raises(StateError, match=rf"configuration\[{index}\]"):
            robot.set_configuration(wrong)
    huge = c.copy()
    huge[0] = huge[1] = 1e308  # finite entries whose sum overflows: the full check accepts
    robot.set_configuration(huge)
    assert robot.configuration[0] == 1e308
    robot.set_configuration(c)
    np.testing.assert_array_equal(robot.configuration, c)
