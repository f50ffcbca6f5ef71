r"""Seeded test problems: stacks of levels with known structure.

Every generator is deterministic for its seed, so a test, a benchmark or a
bug report names a problem by its arguments. The families (as qpsolvers'
``problems`` module, for hierarchies):

- :func:`equality_stack`, :func:`degenerate_stack`, :func:`activated_stack`:
  equality-only stacks, full rank or not (conflicts, rank deficiency,
  repeated and zero rows), or with activations in (0, 1];
- :func:`mixed_stack`: a hard velocity box, then levels mixing equality rows,
  one-sided dampers and two-sided bands (about 40 rows for 13 variables);
  :class:`DriftingStack` moves it slowly, step by step, as a control loop
  would (the hierarchy of ``benchmarks/bench_hqp.py``);
- :func:`fuzz_case` (:data:`FUZZ_KINDS`): random, degenerate, conflicting,
  badly scaled, extreme (norms that overflow if squared), hard-box and mixed
  stacks, with what the generator knows about them (:class:`FuzzCase`);
- :func:`stack_of_tasks`: 30 variables, a box of narrow intervals, then
  equality rows that conflict with it;
- :func:`random_stack`, :func:`stack_sequence`: the stacks of the scaling
  sweep (:mod:`tpqp.bench.scaling`), any size, equality and damper rows,
  closed by the minimum-velocity level;
- :func:`demo_hierarchy`: the 13-variable, 5-level stack of ``tpqp demo``.

:func:`lexicographic_least_squares` is the known answer of an equality
stack, by an algorithm independent of the backends'. :func:`level_scaled`
and :func:`row_normalized` rescale a stack into the
units in which a certificate's tolerance is meaningful (per level, per row).

Typical use::

    import numpy as np
    from tpqp import problems, solve
    levels = problems.mixed_stack(np.random.default_rng(0), levels=6)
    solution = solve(levels, "hqp-daqp")
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._util import check_count
from .exceptions import ProblemError
from .level import Level, minimum_velocity_level, with_minimum_velocity

__all__ = [
    "DEMO_N",
    "DRIFT",
    "FUZZ_KINDS",
    "ROWS_PER_VARIABLE",
    "DriftingStack",
    "FuzzCase",
    "activated_stack",
    "degenerate_stack",
    "demo_hierarchy",
    "equality_stack",
    "fuzz_case",
    "level_scaled",
    "lexicographic_least_squares",
    "mixed_stack",
    "random_matrix",
    "random_stack",
    "row_normalized",
    "row_norms",
    "rows_per_level",
    "stack_of_tasks",
    "stack_sequence",
]

#: variables of :func:`demo_hierarchy` (7 arm joints + 6 vehicle velocities)
DEMO_N = 13
#: rows per task level, per variable, of :func:`random_stack`
ROWS_PER_VARIABLE = 0.4
#: drift per step of :func:`stack_sequence` and :class:`DriftingStack`
DRIFT = 0.01


# --- equality, degenerate and mixed stacks ------------------------------------------


def random_matrix(
    rng: np.random.Generator, m: int, n: int, rank: int | None = None, cond: float = 10.0
) -> np.ndarray:
    """An m x n matrix of the given rank, non-zero singular values in [1/cond, 1] * 2."""
    r = min(m, n) if rank is None else rank
    U, _ = np.linalg.qr(rng.standard_normal((m, m)))
    V, _ = np.linalg.qr(rng.standard_normal((n, n)))
    s = 2.0 * np.geomspace(1.0, 1.0 / cond, r) if r else np.zeros(0)
    return (U[:, :r] * s) @ V[:, :r].T


def equality_stack(
    rng: np.random.Generator, n: int = 13, levels: int = 4, full_rank: bool = True
) -> list[Level]:
    """Equality-only stack. ``full_rank``: total rows <= n, stacked J full row rank."""
    sizes = rng.integers(1, 4, levels)
    if full_rank:
        while sizes.sum() > n:
            sizes[np.argmax(sizes)] -= 1
        sizes = sizes[sizes > 0]
        J = random_matrix(rng, int(sizes.sum()), n, cond=5.0)
    else:
        J = rng.standard_normal((int(sizes.sum()), n))
    out, start = [], 0
    for k, m in enumerate(sizes):
        rows = J[start : start + m]
        start += m
        out.append(Level(rows, rng.uniform(-1, 1, m), name=f"eq{k}"))
    return out


def degenerate_stack(rng: np.random.Generator, n: int = 13) -> list[Level]:
    """Equality stack with conflicts, rank deficiency, repeated and zero rows.

    Holds more rows than variables (lower levels conflict with higher ones),
    levels of deficient rank, a row repeating a higher level's row with
    another target, and a zero row.
    """
    out: list[Level] = []
    count = int(rng.integers(3, 7))
    for k in range(count):
        m = int(rng.integers(1, 6))
        kind = rng.integers(0, 4)
        if kind == 0 and m > 1:  # rank deficient
            J = random_matrix(rng, m, n, rank=int(rng.integers(1, m)))
        elif kind == 1 and out:  # repeats a row of a higher level, conflicting target
            J = random_matrix(rng, m, n)
            J[0] = out[int(rng.integers(0, len(out)))].J[0]
        elif kind == 2:  # a zero row
            J = random_matrix(rng, m, n)
            J[-1] = 0.0
        else:
            J = random_matrix(rng, m, n)
        out.append(Level(J, rng.uniform(-1, 1, m), name=f"deg{k}"))
    return out


def activated_stack(
    rng: np.random.Generator, n: int = 13, sizes: tuple[int, ...] = (2, 3, 5, 4, 3)
) -> list[Level]:
    """A stack with activations in (0, 1], closed by minimum velocity."""
    out = [
        Level(
            rng.standard_normal((m, n)),
            rng.uniform(-1, 1, m),
            activation=rng.uniform(0.05, 1.0, m),
            name=f"act{k}",
        )
        for k, m in enumerate(sizes)
    ]
    return with_minimum_velocity(out)


def lexicographic_least_squares(levels: list[Level], rtol: float = 1e-10) -> np.ndarray:
    """The lexicographic minimum-norm solution of an equality stack, as a reference.

    An algorithm independent of every backend's: level by level, solve the
    least-squares problem in an explicit orthonormal basis ``Z`` of the
    remaining free directions, then shrink the basis to the null space of the
    projected rows. Singular values below ``rtol * ||J_k||`` (the level's own
    scale, so that a level whose space is used up sees rank 0) count as zero.
    """
    n = levels[0].n
    y = np.zeros(n)
    Z = np.eye(n)  # orthonormal basis of the free directions
    for level in levels:
        if Z.shape[1] == 0:
            break
        A = level.J @ Z
        U, s, Vt = np.linalg.svd(A, full_matrices=True)
        rank = int((s > rtol * np.linalg.norm(level.J)).sum())
        b = level.xdot - level.J @ y
        z = Vt[:rank].T @ ((U[:, :rank].T @ b) / s[:rank])
        y = y + Z @ z
        Z = Z @ Vt[rank:].T
    return y


def mixed_stack(
    rng: np.random.Generator, n: int = 13, levels: int | None = None, box: bool = True
) -> list[Level]:
    """Hard box bounds, then 2-6 levels mixing one-sided inequality and equality rows.

    The box (``|ydot_i| <= b_i``, ``b_i`` in [0.3, 2]) is a hard level and
    contains 0, so it is feasible. Inequality rows are velocity dampers
    ``J ydot >= l`` (``l`` of either sign) or ``J ydot <= u``; some levels hold
    two-sided rows. Conflicts between levels are common: about 40 rows for 13
    variables.
    """
    out: list[Level] = []
    if box:
        b = rng.uniform(0.3, 2.0, n)
        out.append(Level(np.eye(n), lower=-b, upper=b, hard=True, name="box"))
    count = int(rng.integers(2, 7)) if levels is None else levels
    for k in range(count):
        m = int(rng.integers(2, 8))
        J = rng.standard_normal((m, n))
        lower = np.full(m, -np.inf)
        upper = np.full(m, np.inf)
        kinds = rng.integers(0, 4, m)
        target = rng.uniform(-1.5, 1.5, m)
        for i, kind in enumerate(kinds):
            if kind == 0:  # equality
                lower[i] = upper[i] = target[i]
            elif kind == 1:  # J y >= l
                lower[i] = target[i]
            elif kind == 2:  # J y <= u
                upper[i] = target[i]
            else:  # two-sided band
                lower[i], upper[i] = target[i] - 0.3, target[i] + 0.3
        out.append(Level(J, lower=lower, upper=upper, name=f"mix{k}"))
    return out


# --- fuzzing: seeded stacks of every kind that breaks backends ---------------------

#: the kinds of stack :func:`fuzz_case` builds
FUZZ_KINDS = ("random", "degenerate", "conflicting", "scaled", "extreme", "hard_box", "mixed")


class FuzzCase:
    """A seeded fuzz stack and what its generator knows about it.

    Attributes:
        kind: one of :data:`FUZZ_KINDS`.
        n: number of variables.
        seed: seed of ``numpy.random.default_rng`` that built it.
        levels: the hierarchy.
        hard_feasible: the hard levels have a common point (by construction);
            False only for the stacks built with a contradictory hard level.
        equality_only: every active row of every level is an equality row and
            no level is hard (where the classic cascade ``tp`` is exact).
    """

    def __init__(self, kind: str, n: int, seed: int) -> None:
        if kind not in FUZZ_KINDS:
            raise ProblemError(f"unknown fuzz kind {kind!r}; kinds: {', '.join(FUZZ_KINDS)}")
        self.kind, self.n, self.seed = kind, int(n), int(seed)
        rng = np.random.default_rng([self.seed, FUZZ_KINDS.index(kind), self.n])
        self.hard_feasible = True
        self.levels: list[Level] = getattr(self, f"_{kind}")(rng, self.n)
        self.equality_only = all(
            not lv.hard and bool(lv.is_equality[lv.activation > 0].all()) for lv in self.levels
        )

    def __repr__(self) -> str:
        return f"fuzz_case({self.kind!r}, n={self.n}, seed={self.seed})"

    # --- the kinds ------------------------------------------------------------

    def _random(self, rng: np.random.Generator, n: int) -> list[Level]:
        """1-5 soft levels of random rows of any kind, sometimes closed by minimum velocity."""
        out = [
            _fuzz_level(rng, n, int(rng.integers(1, min(8, n + 2) + 1)), f"r{k}")
            for k in range(int(rng.integers(1, 6)))
        ]
        return with_minimum_velocity(out) if rng.random() < 0.5 else out

    def _degenerate(self, rng: np.random.Generator, n: int) -> list[Level]:
        """Rank-deficient levels, repeated rows, zero rows, zero and fractional activations."""
        out: list[Level] = []
        for k in range(int(rng.integers(2, 6))):
            m = int(rng.integers(1, min(8, n + 3) + 1))
            J, lower, upper = _fuzz_rows(rng, n, m)
            for i in range(m):
                trick = rng.integers(0, 6)
                if trick == 0:  # zero row, non-zero target
                    J[i] = 0.0
                elif trick == 1 and i > 0:  # repeats a row of this level (own target kept)
                    J[i] = J[int(rng.integers(0, i))] * rng.choice([1.0, -1.0, 2.0])
                elif trick == 2 and out:  # repeats a row of a higher level
                    above = out[int(rng.integers(0, len(out)))]
                    j = int(rng.integers(0, above.m))
                    J[i] = above.J[j]
                    if rng.random() < 0.5:  # with the same bounds: consistent
                        lower[i], upper[i] = above.lower[j], above.upper[j]
            if m > 1 and rng.random() < 0.3:  # rank deficient
                r = int(rng.integers(1, m))
                J = rng.standard_normal((m, r)) @ rng.standard_normal((r, m)) @ J / m
            activation = np.ones(m)
            for i in range(m):
                roll = rng.random()
                if roll < 0.2:
                    activation[i] = 0.0
                elif roll < 0.45:
                    activation[i] = rng.choice([1e-9, 1e-3, rng.uniform(0.0, 1.0)])
            out.append(_level(J, lower, upper, activation, name=f"d{k}"))
        return out

    def _conflicting(self, rng: np.random.Generator, n: int) -> list[Level]:
        """More rows than n, lower levels contradicting higher ones, maybe a bad hard level."""
        out: list[Level] = []
        m0 = int(rng.integers(max(1, n // 2), n + 1))
        J0 = _unit_rows(rng, m0, n)
        t0 = rng.uniform(-1, 1, m0)
        out.append(_level(J0, t0, t0, name="c0"))
        for k in range(1, int(rng.integers(2, 5))):
            m = int(rng.integers(1, n + 2))
            J, lower, upper = _fuzz_rows(rng, n, m)
            for i in range(m):  # the same row as a higher level, another target
                if rng.random() < 0.5:
                    J[i] = J0[int(rng.integers(0, m0))] * rng.uniform(0.5, 2.0)
                    if rng.random() < 0.5:  # opposite one-sided bounds
                        lower[i], upper[i] = (1.0, np.inf) if k % 2 else (-np.inf, -1.0)
            out.append(_level(J, lower, upper, name=f"c{k}"))
        if rng.random() < 0.25:  # a hard level with contradictory rows
            row = _unit_rows(rng, 1, n)
            J = np.vstack([row, row])
            out.insert(
                int(rng.integers(0, len(out) + 1)),
                _level(
                    J,
                    np.array([1.0, -1.0]),
                    np.array([1.0, -1.0]),
                    hard=True,
                    name="hard-conflict",
                ),
            )
            self.hard_feasible = False
        return out

    def _scaled(self, rng: np.random.Generator, n: int) -> list[Level]:
        """A random or mixed stack, rows (J and bounds) scaled by 10^U(-6, 6) per level.

        Within a soft level the rows differ by 10^U(-1, 1) more (a factor 100 at
        most): a certificate's round-off slack is absolute per row (1e-9), so a
        row 1e-12 times smaller than its neighbours could move ``ydot`` by 1e3
        within it, and no answer could be judged there. A hard level's rows are
        scaled independently by 10^U(-6, 6) (its feasible set does not change).
        """
        base = self._mixed(rng, n) if rng.random() < 0.5 else self._random(rng, n)
        out = []
        for level in base:
            if level.hard:
                s = 10.0 ** rng.uniform(-6, 6, level.m)
            else:
                s = 10.0 ** (rng.uniform(-6, 6) + rng.uniform(-1, 1, level.m))
            out.append(_scale_rows(level, s))
        return out

    def _extreme(self, rng: np.random.Generator, n: int) -> list[Level]:
        """Whole levels scaled by 10^U(100, 160): norms of J overflow if squared."""
        base = self._random(rng, n)
        return [
            _scale_rows(lv, np.full(lv.m, 10.0 ** rng.uniform(100, 160)))
            if rng.random() < 0.5 or k == 0
            else lv
            for k, lv in enumerate(base)
        ]

    def _hard_box(self, rng: np.random.Generator, n: int) -> list[Level]:
        """A hard velocity box (sometimes narrow) anywhere, hard dampers, soft levels."""
        b = rng.uniform(0.3, 2.0, n)
        if rng.random() < 0.3:
            b[rng.random(n) < 0.5] = 1e-3
        soft = [
            _fuzz_level(rng, n, int(rng.integers(1, min(8, n + 2) + 1)), f"s{k}")
            for k in range(int(rng.integers(1, 5)))
        ]
        hard = [_level(np.eye(n), -b, b, hard=True, name="box")]
        if rng.random() < 0.4:  # hard one-sided rows that 0 satisfies
            m = int(rng.integers(1, n + 1))
            hard.append(
                _level(
                    _unit_rows(rng, m, n),
                    np.full(m, -np.inf),
                    rng.uniform(0.0, 1.0, m),
                    hard=True,
                    name="hard-damper",
                )
            )
        if rng.random() < 0.15:  # a hard equality outside the box: infeasible
            i = int(rng.integers(0, n))
            J = np.zeros((1, n))
            J[0, i] = 1.0
            hard.append(_level(J, [2.0 * b[i]], [2.0 * b[i]], hard=True, name="hard-out"))
            self.hard_feasible = False
        out = soft
        for level in hard:
            out.insert(int(rng.integers(0, len(out) + 1)) if rng.random() < 0.3 else 0, level)
        return out

    def _mixed(self, rng: np.random.Generator, n: int) -> list[Level]:
        """A hard box first, then 2-6 levels mixing equality, one-sided and band rows."""
        b = rng.uniform(0.3, 2.0, n)
        out = [_level(np.eye(n), -b, b, hard=True, name="box")]
        for k in range(int(rng.integers(2, 7))):
            out.append(_fuzz_level(rng, n, int(rng.integers(2, 8)), f"m{k}"))
        return out


def fuzz_case(kind: str, n: int, seed: int) -> FuzzCase:
    """The fuzz stack ``kind`` of ``n`` variables built from ``seed`` (see :class:`FuzzCase`)."""
    return FuzzCase(kind, n, seed)


def _unit_rows(rng: np.random.Generator, m: int, n: int) -> np.ndarray:
    """Random directions: ``m`` rows of R^n with norms in [0.5, 2]."""
    J = rng.standard_normal((m, n))
    J /= np.linalg.norm(J, axis=1, keepdims=True)
    return J * rng.uniform(0.5, 2.0, (m, 1))


def _fuzz_rows(
    rng: np.random.Generator, n: int, m: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random rows and bounds: equality, ``>=``, ``<=`` or a band, targets in [-1.5, 1.5]."""
    J = _unit_rows(rng, m, n)
    lower = np.full(m, -np.inf)
    upper = np.full(m, np.inf)
    target = rng.uniform(-1.5, 1.5, m)
    for i, kind in enumerate(rng.integers(0, 4, m)):
        if kind == 0:
            lower[i] = upper[i] = target[i]
        elif kind == 1:
            lower[i] = target[i]
        elif kind == 2:
            upper[i] = target[i]
        else:
            lower[i], upper[i] = target[i] - 0.3, target[i] + 0.3
    return J, lower, upper


def _fuzz_level(rng: np.random.Generator, n: int, m: int, name: str) -> Level:
    J, lower, upper = _fuzz_rows(rng, n, m)
    return _level(J, lower, upper, name=name)


def _level(
    J: ArrayLike,
    lower: ArrayLike,
    upper: ArrayLike,
    activation: ArrayLike | None = None,
    hard: bool = False,
    name: str = "",
) -> Level:
    return Level(J, lower=lower, upper=upper, activation=activation, hard=hard, name=name)


def _scale_rows(level: Level, s: np.ndarray) -> Level:
    """The level with row ``i`` of J, xdot and both bounds multiplied by ``s[i] > 0``."""
    return Level(
        level.J * s[:, None],
        level.xdot * s,
        activation=level.activation,
        lower=level.lower * s,
        upper=level.upper * s,
        hard=level.hard,
        name=level.name,
    )


def row_norms(J: np.ndarray) -> np.ndarray:
    """Euclidean norm of each row of J, without overflow for entries up to 1e308."""
    big = np.abs(J).max(axis=1, initial=0.0)
    safe = np.where(big > 0, big, 1.0)
    return big * np.linalg.norm(J / safe[:, None], axis=1)


def level_scaled(levels: list[Level]) -> list[Level]:
    """The stack in scale-aware units: a certificate's tolerance relative to the row norms.

    A soft level is divided by its largest row norm (one number per level
    changes neither its optimal set nor the priority order); every non-zero
    row of a hard level is divided by its own norm (the feasible set does not
    change), so a hard violation is a distance in ``ydot`` units. A
    certificate at tolerance ``t`` of this stack is one at tolerance
    ``t * max_i ||J_k,i||`` per soft level of the original stack.
    """
    out = []
    for level in levels:
        norms = row_norms(level.J)
        if level.hard:
            s = np.where(norms > 0, 1.0 / np.where(norms > 0, norms, 1.0), 1.0)
        else:
            top = float(norms.max(initial=0.0))
            s = np.full(level.m, 1.0 / top if top > 0 else 1.0)
        out.append(_scale_rows(level, s))
    return out


def row_normalized(levels: list[Level]) -> list[Level]:
    """Every non-zero row divided by its norm; zero rows dropped (their violation is constant).

    DAQP's hierarchical mode measures the slack of row ``a_i^T x`` as
    ``(a_i^T x - b_i) / ||a_i||``: its lexicographic problem is this stack's.
    """
    out = []
    for level in levels:
        norms = row_norms(level.J)
        keep = norms > 0
        scaled = _scale_rows(level, np.where(keep, 1.0 / np.where(keep, norms, 1.0), 1.0))
        act = np.where(keep, level.activation, 0.0)
        out.append(
            Level(
                scaled.J,
                scaled.xdot,
                activation=act,
                lower=scaled.lower,
                upper=scaled.upper,
                hard=level.hard,
                name=level.name,
            )
        )
    return out


class DriftingStack:
    """A slowly varying :func:`mixed_stack`: :meth:`levels` ``(t)`` is step ``t`` of a loop.

    Step 0 is ``mixed_stack(numpy.random.default_rng(seed), n, levels)`` (a
    hard box, then ``levels`` levels of 2-7 mixed rows, about 41 rows for 13
    variables and 6 levels). Step ``t`` drifts it: ``J + DRIFT t dJ`` and
    the soft bounds ``+ DRIFT t d`` (``d`` uniform in [-1, 1]); the box's
    half-widths scale by ``1 + DRIFT t d`` (``d`` uniform in [-0.5, 0.5], so
    the box stays non-empty for ``t < 200``). The drift is drawn from
    ``default_rng([seed, 1])``. A reusable solver fed the steps in order sees
    a control loop's nearby problems (warm starts are realistic).

    Args:
        seed: the seed of the stack and of its drift.
        n: number of variables.
        levels: soft levels after the box.
    """

    def __init__(self, seed: int, n: int = 13, levels: int = 6) -> None:
        self.seed = int(seed)
        self.n = check_count(n, "n", 1, ProblemError)
        self.base = mixed_stack(np.random.default_rng(self.seed), self.n, levels)
        rng = np.random.default_rng([self.seed, 1])
        self.drift: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
        for level in self.base:
            dJ = np.zeros_like(level.J) if level.hard else rng.standard_normal(level.J.shape)
            d = rng.uniform(-0.5, 0.5, level.m) if level.hard else rng.uniform(-1.0, 1.0, level.m)
            self.drift.append((dJ, d))

    def levels(self, t: int) -> list[Level]:
        """The stack at step ``t >= 0``."""
        s = DRIFT * check_count(t, "t", 0, ProblemError)
        out = []
        for level, (dJ, d) in zip(self.base, self.drift, strict=True):
            if level.hard:  # the box: |ydot_i| <= b_i (1 + s d_i)
                lower, upper = level.lower * (1 + s * d), level.upper * (1 + s * d)
            else:
                lower, upper = level.lower + s * d, level.upper + s * d
            out.append(
                Level(level.J + s * dJ, lower=lower, upper=upper, hard=level.hard, name=level.name)
            )
        return out

    def __repr__(self) -> str:
        return f"DriftingStack(seed={self.seed}, n={self.n}, levels={len(self.base) - 1})"


def stack_of_tasks(seed: int = 0) -> list[Level]:
    """30 variables: a box of 30 narrow intervals, then 3, 3, 6 and 6 equality rows.

    The equality rows conflict with the box: level 1 ends on a vertex region
    of the box, and the lower levels live on what is left.
    """
    rng = np.random.default_rng(seed)
    n = 30
    c = rng.uniform(-1, 1, n)
    levels = [Level(np.eye(n), lower=c - 0.01, upper=c + 0.01, name="box")]
    for k, m in enumerate((3, 3, 6, 6)):
        J = rng.standard_normal((m, n))
        levels.append(Level(J, J @ c + rng.uniform(-5, 5, m), name=f"eq{k}"))
    return levels


def demo_hierarchy(seed: int = 0) -> list[Level]:
    """The demo hierarchy of ``tpqp demo``: a vehicle-arm-like stack, 13 variables, 5 levels.

    Five levels as a UVMS controller would stack them (7 arm joints + 6
    vehicle velocities), with random but seeded Jacobians:

    0. joint limits: 2 inequality rows, partly activated (safety);
    1. horizontal attitude: 2 inequality rows, partly activated (prerequisite);
    2. tool pose: 6 equality rows (action-defining);
    3. vehicle alignment: 1 inequality row, partly activated (optional);
    4. minimum velocity: ``J = I, xdot = 0`` (13 rows).

    Inequality rows carry a velocity-damper lower bound (``J ydot >= xdot``,
    ``upper = +inf``) for the QP backends and their activation for the
    analytic ones.
    """
    rng = np.random.default_rng(seed)
    n = DEMO_N

    def inequality(m: int, name: str, activation: list[float]) -> Level:
        J = rng.standard_normal((m, n))
        xdot = rng.uniform(0.05, 0.3, m)
        return Level(
            J, xdot, activation=activation, lower=xdot, upper=np.full(m, np.inf), name=name
        )

    joint_limits = np.zeros((2, n))
    joint_limits[0, 1] = 1.0  # shoulder joint near its limit
    joint_limits[1, 3] = -1.0  # elbow near its other limit
    return [
        Level(
            joint_limits,
            [0.2, 0.1],
            activation=[1.0, 0.4],
            lower=[0.2, 0.1],
            upper=[np.inf, np.inf],
            name="joint limits",
        ),
        inequality(2, "horizontal attitude", [0.7, 0.3]),
        Level(rng.standard_normal((6, n)), rng.uniform(-0.5, 0.5, 6), name="tool pose"),
        inequality(1, "vehicle alignment", [0.5]),
        minimum_velocity_level(n),
    ]


# --- the scaling sweep's stacks -------------------------------------------------------


def rows_per_level(n: int) -> int:
    """Rows of each task level of an ``n``-variable stack: ``max(1, round(0.4 n))``."""
    return max(1, round(ROWS_PER_VARIABLE * n))


def _check_size(value: Any, what: str) -> int:
    return check_count(value, what, 1, ProblemError)


def _draw(n: int, n_levels: int, seed: int) -> list[dict[str, np.ndarray]]:
    """The arrays of each task level and their drift, level after level."""
    rng = np.random.default_rng(seed)
    m = rows_per_level(n)
    out = []
    for _ in range(n_levels):
        inequality = rng.random(m) < 0.5
        out.append(
            {
                "J": rng.standard_normal((m, n)),
                "inequality": inequality,
                "rate": np.where(inequality, rng.uniform(0.05, 0.3, m), rng.uniform(-0.5, 0.5, m)),
                "activation": np.where(inequality, rng.uniform(0.05, 1.0, m), 1.0),
                "dJ": rng.standard_normal((m, n)),
                "d": rng.uniform(-1.0, 1.0, m),
            }
        )
    return out


def _levels(drawn: list[dict[str, np.ndarray]], n: int, step: int) -> list[Level]:
    s = DRIFT * step
    out = []
    for k, level in enumerate(drawn):
        rate = level["rate"] + s * level["d"]
        upper = np.where(level["inequality"], np.inf, rate)
        out.append(
            Level(
                level["J"] + s * level["dJ"],
                rate,
                activation=level["activation"],
                lower=rate,
                upper=upper,
                name=f"mixed{k}",
            )
        )
    out.append(minimum_velocity_level(n))
    return out


def random_stack(n: int, n_levels: int, seed: int = 0, step: int = 0) -> list[Level]:
    """Step ``step`` of a seeded random stack of any size.

    ``n_levels`` task levels of :func:`rows_per_level` rows each (about
    ``2 n`` rows over 5 levels, so lower levels conflict with higher ones),
    closed by the minimum-velocity level. Each row is, with probability 1/2,
    an equality row ``J ydot = xdot`` (``xdot`` uniform in [-0.5, 0.5],
    activation 1) or a velocity damper ``J ydot >= l`` (``l`` uniform in
    [0.05, 0.3], the analytic backends' reference rate ``xdot = l``,
    activation uniform in [0.05, 1)). ``J`` is standard normal. Step ``t``
    drifts it: ``J + DRIFT t dJ`` and every bound and rate ``+ DRIFT t d``.
    Levels are drawn one after the other: with the same ``n`` and seed, the
    stack of ``L + 1`` levels is the stack of ``L`` levels plus one. No hard
    level: every backend, analytic or QP, solves the same stack.

    Args:
        n: number of variables, ``>= 1``.
        n_levels: task levels, ``>= 1``; the minimum-velocity level is appended.
        seed: seed of ``numpy.random.default_rng``.
        step: step of the slow drift (0: the stack as drawn).

    Returns:
        ``n_levels + 1`` levels of ``n`` variables: ``n_levels`` task levels of
        :func:`rows_per_level` rows, then the minimum-velocity level.
    """
    n = _check_size(n, "n")
    n_levels = _check_size(n_levels, "n_levels")
    return _levels(_draw(n, n_levels, seed), n, step)


def stack_sequence(n: int, n_levels: int, seed: int, steps: int) -> list[list[Level]]:
    """Steps ``0 .. steps - 1`` of :func:`random_stack` (drawn once)."""
    n = _check_size(n, "n")
    n_levels = _check_size(n_levels, "n_levels")
    steps = _check_size(steps, "steps")
    drawn = _draw(n, n_levels, seed)
    return [_levels(drawn, n, t) for t in range(steps)]
