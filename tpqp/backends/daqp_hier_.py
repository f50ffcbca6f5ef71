"""``daqp-hier``: DAQP's native hierarchical mode, the whole hierarchy in one call.

DAQP (Arnström, Bemporad, Axehill) solves a hierarchy of soft constraint
levels lexicographically in one active-set pass::

    daqp.solve(H, f, A, bupper, blower, sense, break_points)

with ``H = I``, ``f = 0`` here (the lexicographic minimum-norm problem: each
level minimizes its squared violation while the higher levels keep theirs,
then ``||ydot||^2`` is minimized) and ``break_points[i]`` the cumulative end
row of level ``i``. DAQP's level 0 is hard; tpqp's hard levels go there (all
of them: hard levels are constraints whatever their position) and the soft
levels follow in order. With no hard level, level 0 is empty.

**Row-normalized or raw violations.** By default DAQP measures each soft
row's slack on the *row-normalized* constraint (``a_i^T x / ||a_i||``), so
on a level whose rows have different norms it minimizes
``sum_i (v_i / ||a_i||)^2`` instead of the raw ``sum_i v_i^2`` of the
``hqp`` cascade. daqp 0.11 (the PyPI build) exposes per-row soft weights
(``Model.soft_weights(rho_l, rho_u)``: reciprocal quadratic weights of the
slack of each row *in the row's own units*); equal weights on every row make
each level minimize the raw squared violation. ``raw_violations=True`` does
that (through ``daqp.Model``). In both modes the rows are scaled first (see
*Scaling*): DAQP's own row norms overflowed on entries near 1e160 (every row
became zero and ``ydot = 0`` came back solved). Where DAQP then exits with an error, the
``fallback`` backend (default ``hqp``, the cascade) re-solves the stack.

**Rows dropped.** Rows with activation 0 or two infinite bounds impose
nothing. Rows of a soft level whose norm is below ``rtol`` times the level's largest row norm
are zero rows: their value ``a_i^T ydot`` cannot change, so a non-zero
target is a constant violation, not an infeasibility; they are dropped (as
the cascade does), DAQP's normalization would divide by their norm. Norms
are computed scaled (no overflow on entries near 1e160).

**Parallel rows.** DAQP's hierarchy (both modes, daqp 0.11) returns wrong
answers with a success flag when a row is parallel to an *equality* row of
a higher DAQP level (a task repeating a higher task's row with another
target): on random stacks of unit rows with such repeats, 28 of 60 fail the
lexicographic certificate, against 0 of 60 without; rows parallel to a
higher *inequality* row (a joint-limit row under a velocity box) were
answered right in 60 of 60. Such pairs are detected before the call
(``|a_i^T a_j| >= (1 - 1e-9) ||a_i|| ||a_j||`` on the normalized rows, in
the compiled kernel with the scaling) and listed in ``extras["parallel_rows"]``; the stack then
goes to the fallback (``extras["fallback"]`` says so; in the row-normalized
mode the fallback gets the row-normalized stack, so the objective is the
same), or, with none, the answer is reported ``INACCURATE`` (it may be
right, but DAQP cannot be trusted on it). A last soft level that is the
minimum-velocity level (``J = I``, ``ydot = 0``) is not passed to DAQP:
its ``H = I`` minimizes ``||ydot||^2`` last already (and those identity
rows would be parallel to any axis-aligned row; DAQP answered 100 of 100
such stacks right).

**Scaling.** Each soft level is divided by its largest row norm (a uniform
scale does not change its minimizers), each hard row by its own norm (the
same feasible set); exactly zero hard rows are dropped, and reported
infeasible when their bounds exclude 0.

**Checks.** A hard row violated by more than the profile's certificate
tolerance (in the row's own units: violation over row norm) is reported
``INFEASIBLE``, and a non-finite answer ``NON_FINITE``, whatever DAQP's exit
flag said. DAQP's exit flag 2 ("soft optimal") is not a proof either: on two
soak stacks it came with answers that are not the lexicographic optimum. On
one (``degenerate``, n = 12) three rows of lower levels are parallel to
*inequality* rows of higher levels (one of those left violated by its level,
so its value is fixed below as an equality row's is); DAQP's answer is
worse than the optimum at the last level by 0.7, and unstable: a change of
the input rows in the last bit moves its violation from 2.03 to 1.39
(optimum 1.33). On the other (``random``, n = 15, a minimum-velocity last
level) every row is satisfied and DAQP's ``||ydot||`` exceeds the least by
9.4e-5, one row 1e-4 inside its bound where the optimum has it active.
So the answer is checked against each level's optimality condition
(:func:`check_levels`; option ``verify``), and one that fails is
``INACCURATE`` at its level, never ``SOLVED``. By default (``"auto"``) the
check runs on the stacks of those two kinds only (rows parallel across
levels, a minimum-velocity last level): it costs a least-distance problem
per violated level, several times DAQP's own solve.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np

from ..exceptions import ProblemError
from ..level import Level
from ..qp import SOLVERS
from ..solution import Solution, Status
from .registry import Backend, BackendSpec, get_spec, register_backend

#: reciprocal soft weight of every row in ``raw_violations`` mode (rows scaled
#: per level to a largest norm of 1); small, so that the ``||ydot||^2`` term
#: DAQP keeps while solving a level biases its violation by about this much
RAW_RHO = 1e-8

#: the optimality check finds a row at its bound within this (``1 + |bound|`` times),
#: then, if a level fails, within :data:`CHECK_WIDE`
CHECK_TIGHT = 1e-6
CHECK_WIDE = 1e-3


def row_norms(J: np.ndarray) -> np.ndarray:
    """Euclidean norm of every row of ``J`` (shape (m, n)), without overflow.

    Where the plain sum of squares could have over- or underflowed (an entry
    beyond about 1e150 or below 1e-150, or a zero row), each row is divided
    by its largest magnitude before squaring: ``||a|| = s ||a / s||`` with
    ``s = max |a_j|``.
    """
    squares = np.einsum("ij,ij->i", J, J)
    if squares.size and 1e-290 < squares.min() and squares.max() < 1e290:
        return np.sqrt(squares)
    scale = np.abs(J).max(axis=1) if J.shape[1] else np.zeros(J.shape[0])
    safe = np.where(scale > 0.0, scale, 1.0)
    return scale * np.sqrt(np.einsum("ij,ij->i", J / safe[:, None], J / safe[:, None]))


@dataclass
class _Stack:
    """The rows passed to DAQP and what the checks need (stacked order)."""

    A: np.ndarray  # scaled rows, shape (m, n)
    lo: np.ndarray  # scaled lower bounds, shape (m,)
    hi: np.ndarray  # scaled upper bounds, shape (m,)
    unit: np.ndarray  # the rows of A normalized, shape (m, n)
    unit_lo: np.ndarray  # their bounds
    unit_hi: np.ndarray
    level: np.ndarray  # DAQP level of each row of A, shape (m,)
    breaks: list[int]  # cumulative end row of each DAQP level
    order: list[int]  # tpqp level of each DAQP member level, hard ones first
    dropped: list[tuple[int, int]]  # (tpqp level, row) of the zero rows dropped
    pairs: list[tuple[int, int]]  # rows (stacked order) parallel to a higher equality row
    any_parallel: bool  # some two rows of different DAQP levels are parallel
    min_norm: int  # the minimum-velocity level, not passed (DAQP's H = I), or -1
    J: np.ndarray  # the member levels stacked, unscaled (for the hard check)
    lower: np.ndarray
    upper: np.ndarray
    member: np.ndarray  # tpqp level of each stacked row of J
    hard_rows: np.ndarray  # stacked indices of the active hard rows
    hard_norm: np.ndarray  # their norms (1 for a zero row)


def _is_minimum_velocity(level: Level) -> bool:
    """``J = I``, ``ydot = 0`` as equality rows, fully active: ``||ydot||^2`` minimized."""
    J = level.J
    if J.shape[0] != J.shape[1] or level.hard:
        return False
    return (
        bool((level.activation == 1.0).all())
        and not level.lower.any()
        and not level.upper.any()
        and np.array_equal(J, np.eye(J.shape[0]))
    )


def _row_normalized(level: Level) -> Level:
    """The level with every row divided by its norm (zero rows kept as they are)."""
    norms = row_norms(level.J)
    d = np.where(norms > 0.0, norms, 1.0)
    return Level(
        level.J / d[:, None],
        level.xdot / d,
        activation=level.activation,
        lower=level.lower / d,
        upper=level.upper / d,
        hard=level.hard,
        name=level.name,
    )


def prepare_numpy(J, lower, upper, activation, sizes, hard, rtol):
    """The numpy reference of :func:`tpqp.kernels.daqp_hier.prepare` (same arguments).

    Returns:
        What :func:`prepare_compiled` returns.
    """
    nlev = 1 + int((~hard).sum())
    active = activation > 0.0
    rows = active & (np.isfinite(lower) | np.isfinite(upper))
    is_hard = np.repeat(hard, sizes)
    soft_index = np.cumsum(~hard) * ~hard  # 1, 2, ... for the soft members, 0 for hard ones
    daqp_level = np.repeat(soft_index, sizes)
    norms = row_norms(J)
    starts = np.cumsum(np.concatenate([[0], sizes[:-1]])).astype(int)
    top = np.repeat(np.maximum.reduceat(np.where(rows, norms, 0.0), starts), sizes)
    zero = rows & np.where(is_hard, norms == 0.0, norms <= rtol * top)
    scale = np.where(is_hard, norms, top)
    scale[scale == 0.0] = 1.0
    keep = rows & ~zero
    d = scale[keep]
    r = norms[keep]
    Jk = J[keep]
    A = Jk / d[:, None]
    unit = Jk / r[:, None]
    row_level = daqp_level[keep]
    breaks = np.cumsum(np.bincount(row_level, minlength=nlev))
    hard_rows = np.flatnonzero(active & is_hard)
    hard_norm = norms[hard_rows]
    hard_norm[hard_norm == 0.0] = 1.0
    lo, hi = lower[keep], upper[keep]
    ulo, uhi = lo / r, hi / r
    pairs, any_parallel = parallel_pairs_numpy(unit, ulo, uhi, row_level)
    return (
        A,
        lo / d,
        hi / d,
        ulo,
        uhi,
        unit,
        row_level,
        np.flatnonzero(zero),
        hard_rows,
        hard_norm,
        breaks,
        pairs,
        any_parallel,
    )


def parallel_pairs_numpy(unit, lo, hi, level):
    """The numpy reference of :func:`tpqp.kernels.daqp_hier.parallel_pairs`.

    One Gram matrix of the normalized rows (``|a_i^T a_j| >= 1 - 1e-9``).
    """
    parallel = (np.abs(unit @ unit.T) >= 1.0 - 1e-9) & (level[:, None] != level[None, :])
    eq = lo == hi
    higher_eq = eq[:, None] & (level[:, None] < level[None, :])
    pairs = np.argwhere(np.triu(parallel) & higher_eq)
    swapped = np.argwhere(np.tril(parallel) & higher_eq)
    both = np.concatenate([pairs, swapped])
    both = both[np.lexsort((both[:, 1], both[:, 0]))] if both.size else both
    return both.reshape(-1, 2).astype(np.int64), bool(parallel.any())


def prepare_compiled(J, lower, upper, activation, sizes, hard, rtol, prepare_into=None):
    """The compiled :func:`tpqp.kernels.daqp_hier.prepare_into` on fresh arrays.

    Returns:
        What :func:`prepare_numpy` returns (views of those arrays).
    """
    if prepare_into is None:
        from ..kernels.daqp_hier import prepare_into
    m, n = J.shape
    nlev = 1 + int(hard.size - hard.sum())
    rows = np.empty((2, m, n))
    reals = np.empty(5 * m)
    ints = np.empty(4 * m + nlev + 8, dtype=np.int64)
    c, nlev, z, h, p, anyp = prepare_into(
        J, lower, upper, activation, sizes, hard, rtol, rows, reals, ints
    )
    e = c + nlev + z + h
    if e + 2 * p > ints.shape[0]:  # more pairs than room: once more with room for them
        ints = np.empty(e + 2 * p, dtype=np.int64)
        prepare_into(J, lower, upper, activation, sizes, hard, rtol, rows, reals, ints)
    return (
        rows[0, :c],
        reals[:c],
        reals[c : 2 * c],
        reals[2 * c : 3 * c],
        reals[3 * c : 4 * c],
        rows[1, :c],
        ints[:c],
        ints[c + nlev : c + nlev + z],
        ints[c + nlev + z : e],
        reals[4 * c : 4 * c + h],
        ints[c : c + nlev],
        ints[e : e + 2 * p].reshape(p, 2),
        bool(anyp),
    )


def hard_violation_numpy(J, lower, upper, hard_rows, hard_norm, member, x, tol):
    """The numpy reference of :func:`tpqp.kernels.daqp_hier.hard_violation`."""
    if not hard_rows.size:
        return -1, 0.0
    Jy = (J[hard_rows] @ x) / hard_norm
    lo, hi = lower[hard_rows] / hard_norm, upper[hard_rows] / hard_norm
    violation = np.maximum(Jy - hi, 0.0) + np.maximum(lo - Jy, 0.0)
    bad = violation > tol
    if not bad.any():
        return -1, 0.0
    levels = member[hard_rows]
    first = int(levels[bad].min())
    return first, float(violation[levels == first].max())


def _classify(B, lo, hi, x, band):
    """Each row's value and signed violation, and whether it is fixed, at its upper, lower bound.

    A row violated by more than ``band`` is *fixed* (its value is the same at
    every optimal point of its level); a row within ``band (1 + |bound|)`` of a
    bound is at it.
    """
    r = B @ x
    v = np.maximum(r - hi, 0.0) - np.maximum(lo - r, 0.0)
    fixed = np.abs(v) > band
    with np.errstate(invalid="ignore"):  # inf - inf at an infinite bound: never at it
        up = ~fixed & (r >= hi - band * (1.0 + np.abs(hi)))
        low = ~fixed & (r <= lo + band * (1.0 + np.abs(lo)))
    return r, v, fixed, up, low


def _cone_daqp(daqp: Any, C: np.ndarray, free: np.ndarray, up: np.ndarray, g: np.ndarray):
    """``min ||g + C^T c||``: ``c_i`` free where ``free``, else of ``up``'s sign.

    ``c_i >= 0`` at an upper bound (``up``), ``c_i <= 0`` at a lower one.

    By Moreau's decomposition the residual ``-(g + C^T c)`` is the projection of
    ``-g`` on the polar cone ``{y: c_i^T y <= 0 (up), >= 0 (low), = 0 (free)}``:
    one least-distance problem, ``min 1/2 ||y||^2 + g^T y`` over that cone, which
    DAQP solves (not in its hierarchical mode); its multipliers are ``c``.

    Returns:
        ``(residual norm, c)``, or None when DAQP does not report optimal.
    """
    n = g.shape[0]
    bu = np.where(free | up, 0.0, np.inf)
    bl = np.where(free | ~up, 0.0, -np.inf)
    y, _, exitflag, info = daqp.solve(np.eye(n), g, C, bu, bl, np.zeros(C.shape[0], dtype=np.intc))
    if exitflag != 1:
        return None
    return float(np.linalg.norm(y)), np.asarray(info["lam"], dtype=float)


def _cone_nnls(C: np.ndarray, free: np.ndarray, up: np.ndarray, g: np.ndarray):
    """The reference of :func:`_cone_daqp`: scipy's non-negative least squares.

    A free multiplier is two non-negative ones (columns ``+c_i`` and ``-c_i``),
    a lower-bound row's multiplier is ``-c``, ``c >= 0``.
    """
    from scipy.optimize import nnls

    sign = np.where(up & ~free, 1.0, -1.0)
    M = np.hstack([(C * sign[:, None]).T, C[free].T])
    c, res = nnls(M, -g, maxiter=50 * M.shape[1] + 50)
    lam = c[: C.shape[0]] * sign
    lam[free] += c[C.shape[0] :]
    return float(res), lam


def check_levels(B, lo, hi, row_level, nlev, x, min_norm, tol, cone, levels=True):
    """The first DAQP level at which ``x`` is not optimal, and by how much.

    Level ``k`` (objective ``1/2 ||v_k||^2``, ``v_k`` the signed violations of
    its rows) is optimal over the optimal set of the levels above when its
    gradient ``g = B_k^T v_k`` is minus a combination of the higher rows'
    normals: of any sign for a row that is fixed (violated: its value is the
    same over the higher optimal set; or two-sided), non-negative for a row at
    its upper bound, non-positive at its lower bound. The residual of that
    cone projection over ``max(1, ||v_k||)`` must be at most ``tol``, with the
    rows at a bound found within :data:`CHECK_TIGHT` or else within
    :data:`CHECK_WIDE`. With ``min_norm``, last, ``||x||`` must be the least
    over the hierarchy's optimal set: the multipliers ``c`` of the same problem
    for the gradient ``x`` give the Lagrangian lower bound
    ``q = -1/2 ||C^T c||^2 - sum_i sigma_i(c_i)`` on ``1/2 ||x*||^2``
    (``sigma_i`` the support function of row ``i``'s admissible values: its
    value if fixed, else its bounds), so ``2 (1/2 ||x||^2 - q) / ||x||`` bounds
    ``||x|| - ||x*||`` and must be at most ``tol``.

    Args:
        B: the rows DAQP solves (stacked, shape (m, n)).
        lo: their lower bounds.
        hi: their upper bounds.
        row_level: each row's DAQP level (0: hard).
        nlev: the number of DAQP levels.
        x: DAQP's answer.
        min_norm: check the minimum norm last.
        tol: the largest residual (and norm gap) accepted.
        cone: :func:`_cone_daqp` (bound to daqp) or :func:`_cone_nnls`.
        levels: check the soft levels (else the minimum norm only).

    Returns:
        ``(level, value)``: the first failing DAQP level (``nlev`` for the
        minimum norm) and its measure, or ``(-1, worst measure)``.
    """
    worst = 0.0
    classes = {}
    for k in range(1, nlev if levels else 1):
        sel = row_level == k
        value = 0.0
        for band in (CHECK_TIGHT, CHECK_WIDE):
            if band not in classes:
                classes[band] = _classify(B, lo, hi, x, band)
            _, v, fixed, up, low = classes[band]
            g = B[sel].T @ v[sel]
            norm = max(1.0, float(np.linalg.norm(v[sel])))
            value = float(np.linalg.norm(g)) / norm
            if value <= tol:
                break
            rows = (row_level < k) & (fixed | up | low)
            if rows.any():
                out = cone(B[rows], fixed[rows] | (up[rows] & low[rows]), up[rows], g)
                if out is None:
                    out = _cone_nnls(B[rows], fixed[rows] | (up[rows] & low[rows]), up[rows], g)
                value = out[0] / norm
            if value <= tol:
                break
        if value > tol:
            return k, value
        worst = max(worst, value)
    if min_norm:
        nx = float(np.linalg.norm(x))
        if nx == 0.0:
            return -1, worst
        if CHECK_WIDE not in classes:
            classes[CHECK_WIDE] = _classify(B, lo, hi, x, CHECK_WIDE)
        r, _, fixed, up, low = classes[CHECK_WIDE]
        rows = fixed | up | low
        if not rows.any():
            gap = nx
        else:
            free = fixed[rows] | (up[rows] & low[rows])
            out = cone(B[rows], free, up[rows], x)
            if out is None:
                out = _cone_nnls(B[rows], free, up[rows], x)
            lam = out[1]
            w = B[rows].T @ lam
            rr, fx = r[rows], fixed[rows]
            top = np.where(fx, rr, hi[rows])
            bottom = np.where(fx, rr, lo[rows])
            sigma = float(
                (np.where(lam > 0.0, lam * np.where(lam > 0.0, top, 0.0), 0.0)).sum()
                + (np.where(lam < 0.0, lam * np.where(lam < 0.0, bottom, 0.0), 0.0)).sum()
            )
            gap = 2.0 * max(0.5 * float(x @ x) + 0.5 * float(w @ w) + sigma, 0.0) / nx
        if gap > tol:
            return nlev, gap
        worst = max(worst, gap)
    return -1, worst


class DAQPHierarchical(Backend):
    """DAQP's one-shot hierarchical QP.

    Options:
        profile: tolerance profile (see :mod:`tpqp.profiles`).
        raw_violations: give DAQP per-row soft weights so that every level
            minimizes its raw squared violation (the cascade's objective)
            instead of the row-normalized one.
        fallback: backend that re-solves a stack on which DAQP exits with an
            error or cannot be trusted (parallel rows, an answer that fails the
            optimality check, below); None reports the failure. ``"auto"``:
            ``hqp`` when installed. In the row-normalized mode the fallback
            solves the row-normalized stack (every row divided by its norm),
            whose raw objective is DAQP's.
        rtol: a row whose norm is at most ``rtol`` times its level's largest
            row norm is a zero row, dropped.
        kernel: ``"numba"`` (the rows and the checks compiled, see
            :mod:`tpqp.kernels.daqp_hier`; compiled on first use and cached) or
            ``"numpy"`` (the vectorized numpy reference).
        verify: check DAQP's answer against each level's optimality condition
            (:func:`check_levels`); an answer that fails is ``INACCURATE`` (or
            goes to the fallback), never ``SOLVED``. ``"always"``: every
            level, every stack. ``"auto"``: on the stacks where DAQP's
            hierarchy was found wrong, every level when two rows of different
            levels are parallel, the minimum norm when the last level is the
            minimum-velocity level; the others are not checked (the check
            costs one least-distance problem per violated level, several
            times DAQP's own solve). ``"never"``. The hard levels are checked
            always.
    """

    defaults = {
        "profile": "default",
        "raw_violations": False,
        "fallback": "auto",
        "rtol": 1e-12,
        "kernel": "numba",
        "verify": "auto",
    }

    def check_options(self) -> None:
        """Validate the options, set up DAQP's settings and build the fallback backend.

        Raises:
            ProblemError: a bad option value, or a ``fallback`` that is not another
                backend's name (nor None).
            BackendNotFound: the ``fallback`` backend is unknown or not installed.
        """
        self.profile = self.profile_option()
        self.raw = self.flag("raw_violations")
        self.rtol = self.number("rtol")
        self.kernel = self.choice("kernel", ("numba", "numpy"))
        self.verify = self.choice("verify", ("auto", "always", "never"))
        settings = SOLVERS["daqp"].settings(self.profile)
        settings.pop("eps_prox", None)  # H = I is positive definite
        self.settings = settings
        self._daqp = importlib.import_module("daqp")
        self._eyes: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._kernels: Any = None
        fallback = self.options["fallback"]
        if fallback == "auto":
            fallback = "hqp" if get_spec("hqp").available else None
        if fallback is not None:
            if not isinstance(fallback, str) or fallback == self.name or fallback == "daqp-hier":
                raise ProblemError(
                    f"backend {self.name!r}: option fallback={fallback!r} must name another "
                    "backend, or be None"
                )
            self._fallback: Backend | None = get_spec(fallback).create(profile=self.profile.name)
        else:
            self._fallback = None
        self.fallback_name = fallback

    def _functions(self) -> tuple[Any, Any, Any]:
        """``(prepare, hard_violation, cone projection)`` of the selected kernel."""
        if self._kernels is None:
            if self.kernel == "numba":
                from ..kernels import daqp_hier as compiled

                cone = partial(_cone_daqp, self._daqp)
                prepare = partial(prepare_compiled, prepare_into=compiled.prepare_into)
                self._kernels = (prepare, compiled.hard_violation, cone)
            else:
                self._kernels = (prepare_numpy, hard_violation_numpy, _cone_nnls)
        return self._kernels

    def warmup(self) -> None:
        """Compile (or load from numba's cache) the kernels now, not in the first solve."""
        if self.kernel != "numba":
            return
        box = Level(np.eye(2), np.zeros(2), lower=-np.ones(2), upper=np.ones(2), hard=True)
        levels = [box, Level(np.ones((1, 2)), np.array([3.0])), Level(np.eye(2), np.zeros(2))]
        self.solve(levels, 2)

    def _stack(self, levels: Sequence[Level]) -> _Stack:
        """DAQP's rows: every hard level first, then each soft level, zero rows dropped.

        One norm per row, one scale per soft level, each hard row by its own
        norm, and the rows parallel to a higher equality row, in one kernel call.
        """
        hard = [k for k, lv in enumerate(levels) if lv.hard]
        soft = [k for k, lv in enumerate(levels) if not lv.hard]
        min_norm = -1
        if soft and _is_minimum_velocity(levels[soft[-1]]):
            min_norm = soft.pop()  # DAQP's H = I minimizes ||ydot||^2 last already
        order = hard + soft
        members = [levels[k] for k in order]
        J = np.concatenate([lv.J for lv in members])
        lower = np.concatenate([lv.lower for lv in members])
        upper = np.concatenate([lv.upper for lv in members])
        activation = np.concatenate([lv.activation for lv in members])
        sizes = np.array([lv.J.shape[0] for lv in members], dtype=np.int64)
        flags = np.array([lv.hard for lv in members], dtype=np.bool_)
        prepare = self._functions()[0]
        out = prepare(J, lower, upper, activation, sizes, flags, self.rtol)
        A, lo, hi, ulo, uhi, unit, row_level, zeros, hard_rows, hard_norm, breaks = out[:11]
        pairs, anyp = out[11], out[12]
        member = np.repeat(np.array(order, dtype=np.int64), sizes)
        dropped: list[tuple[int, int]] = []
        if zeros.size:
            starts = np.cumsum(sizes) - sizes
            local = np.arange(J.shape[0]) - np.repeat(starts, sizes)
            dropped = [(int(member[i]), int(local[i])) for i in zeros]
        return _Stack(
            A,
            lo,
            hi,
            unit,
            ulo,
            uhi,
            row_level,
            breaks.tolist(),
            order,
            dropped,
            sorted((int(i), int(j)) for i, j in pairs) if pairs.size else [],
            bool(anyp),
            min_norm,
            J,
            lower,
            upper,
            member,
            hard_rows,
            hard_norm,
        )

    def _daqp_solve(self, A, lo, hi, breaks, n):
        eye = self._eyes.get(n)
        if eye is None:
            eye = self._eyes[n] = (np.eye(n), np.zeros(n))
        sense = np.zeros(A.shape[0], dtype=np.intc)
        bp = np.array(breaks, dtype=np.intc)
        if not self.raw:
            return self._daqp.solve(eye[0], eye[1], A, hi, lo, sense, bp, **self.settings)
        model = self._daqp.Model()
        model.settings = self.settings
        model.setup(eye[0], eye[1], A, hi, lo, sense, bp)
        rho = np.full(A.shape[0], RAW_RHO)
        model.soft_weights(rho_l=rho, rho_u=rho)
        return model.solve()

    @staticmethod
    def _hard_count(stack: _Stack) -> int:
        return len(stack.order) - (len(stack.breaks) - 1)

    def solve(self, levels: Sequence[Level], n: int) -> Solution:
        """Solve the hierarchy with one call to DAQP's hierarchical solver.

        Returns:
            The solution. DAQP's failure, a non-finite answer, a violated hard
            level, rows parallel to a higher equality row (where DAQP's
            hierarchy is unreliable) or an answer that fails the optimality
            check of a level (``INACCURATE``, with the level) give a status
            other than ``SOLVED`` with the native status; with a fallback
            backend, those stacks are solved by it instead.
        """
        stack = self._stack(levels)
        A, lo, hi, breaks, order = stack.A, stack.lo, stack.hi, stack.breaks, stack.order
        parallel = stack.pairs
        if parallel and self._fallback is not None:
            reason = {"parallel_rows": parallel, "raw_violations": self.raw, "order": order}
            return self._fall_back(levels, n, "parallel rows in different levels", 0.0, reason, 0)
        start = time.perf_counter()
        x, _, exitflag, info = self._daqp_solve(A, lo, hi, breaks, n)
        qp_time = time.perf_counter() - start
        extras: dict[str, Any] = {
            "exitflag": int(exitflag),
            "iterations": int(info["iterations"]),
            "break_points": breaks,
            "order": order,
            "dropped_rows": stack.dropped,
            "raw_violations": self.raw,
            "parallel_rows": parallel,
        }
        native, status = SOLVERS["daqp"].status(int(exitflag))
        ydot = np.array(x, dtype=float)
        failed: int | None = None
        if status is Status.SOLVED:
            status, native, failed = self._verify(stack, ydot, native, extras)
        if status is not Status.SOLVED and self._fallback is not None:
            return self._fall_back(levels, n, native, qp_time, extras)
        if status is Status.SOLVED:
            return Solution(
                ydot=ydot,
                backend=self.name,
                options=dict(self.options),
                ranks=[None] * len(levels),
                qp_time=qp_time,
                qp_calls=1,
                extras=extras,
            )
        return Solution(
            ydot=np.zeros(n),
            backend=self.name,
            status=status,
            options=dict(self.options),
            ranks=[None] * len(levels),
            failed_level=failed,
            solver="daqp",
            native_status=native,
            qp_time=qp_time,
            qp_calls=1,
            extras=extras,
        )

    def _verify(
        self, stack: _Stack, ydot: np.ndarray, native: str, extras: dict[str, Any]
    ) -> tuple[Status, str, int | None]:
        """Check DAQP's answer: finite, hard levels held, every level optimal.

        Returns:
            ``(status, native status, failed tpqp level)``.
        """
        if not np.isfinite(ydot).all():
            return Status.NON_FINITE, f"{native}, but the answer is not finite", None
        _, hard_violation, cone = self._functions()
        tol = self.profile.certify_tol
        first, worst = hard_violation(
            stack.J,
            stack.lower,
            stack.upper,
            stack.hard_rows,
            stack.hard_norm,
            stack.member,
            ydot,
            tol,
        )
        if first >= 0:
            return (
                Status.INFEASIBLE,
                f"{native}, but hard level {first} is violated by {worst:.3g}",
                int(first),
            )
        if stack.pairs:
            return (
                Status.INACCURATE,
                f"{native}, but rows {stack.pairs[0]} (stacked order) are parallel to a "
                "higher equality row, where DAQP's hierarchy is unreliable",
                None,
            )
        if self.verify == "never" or (
            self.verify == "auto" and not stack.any_parallel and stack.min_norm < 0
        ):
            return Status.SOLVED, native, None
        levels = self.verify == "always" or stack.any_parallel
        B, blo, bhi = (
            (stack.A, stack.lo, stack.hi)
            if self.raw
            else (stack.unit, stack.unit_lo, stack.unit_hi)
        )
        nlev = len(stack.breaks)
        k, value = check_levels(
            B, blo, bhi, stack.level, nlev, ydot, stack.min_norm >= 0, tol, cone, levels
        )
        extras["optimality_check"] = float(value)
        if k < 0:
            return Status.SOLVED, native, None
        hard = self._hard_count(stack)
        if k < nlev:
            level = stack.order[hard + k - 1]
            what = f"level {level} is not optimal (stationarity residual {value:.3g})"
        else:
            level = stack.min_norm
            what = f"its norm exceeds the least one by up to {value:.3g}"
        extras["failed_check"] = {"daqp_level": int(k), "level": int(level), "value": value}
        return Status.INACCURATE, f"{native}, but {what}", int(level)

    def _fall_back(self, levels, n, native, qp_time, extras, calls=1) -> Solution:
        """Re-solve with the fallback backend; the answer records why and both QP costs."""
        assert self._fallback is not None
        stack = levels if self.raw else [_row_normalized(level) for level in levels]
        solution = self._fallback.solve(stack, n)
        solution.backend = self.name
        solution.options = dict(self.options)
        solution.qp_time += qp_time
        solution.qp_calls += calls
        solution.extras = {
            **extras,
            "fallback": self.fallback_name,
            "daqp_status": native,
            "fallback_extras": solution.extras,
        }
        return solution


register_backend(
    BackendSpec(
        "daqp-hier",
        DAQPHierarchical,
        "DAQP's native one-shot hierarchical QP (break_points)",
        requires=("daqp",),
        extra="daqp",
    )
)

__all__ = ["DAQPHierarchical", "row_norms"]
