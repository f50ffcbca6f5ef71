r"""``tp``: the classic task-priority cascade (Siciliano & Slotine 1991).

.. math::

    W = J_k Q_{k-1}, \quad
    \rho_k = \rho_{k-1} + Q_{k-1} W^\# (\bar{\dot x}_k - J_k \rho_{k-1}), \quad
    Q_k = Q_{k-1} (I - W^\# W)

Activations are binary here: a row is in the stack when its activation is
above zero and out of it otherwise, so rows switching on and off make the
solution jump (what iCAT repairs). One thin SVD of ``W`` per level gives
both ``W^#`` and ``W^# W = V diag(g(s) s) V^T``.

This module also holds :class:`AnalyticCascade`, the base of ``tp`` and
``icat``: packing the levels for the compiled kernels, the choice of kernel,
and the analytic backends' treatment of hard levels.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from threading import get_ident
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..level import Level, StackedRows, stacked_source
from ..linalg import frobenius_norm, raised_cosine
from ..solution import Solution, Status
from .registry import Backend, BackendSpec, register_backend

__all__ = ["AnalyticCascade", "TaskPriority", "HARD_BACKENDS", "PackBuffers", "pack", "compiled"]

#: Backends that enforce general hard levels (named in the analytic backends' errors).
HARD_BACKENDS = "hqp-*, daqp-hier or weighted-*"

Packed = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]


@dataclass
class HardPlan:
    """The hard levels of one hierarchy, split for an analytic cascade.

    Attributes:
        order: original level indices in cascade order (hard levels first).
        cascade: ``(J, xdot, activation)`` of each cascade level, in ``order``;
            a hard level contributes its equality rows at full activation.
        prefix: number of hard levels (they come first in ``order``).
        ineq: per hard level, ``(level index, J, lower, upper)`` of its
            inequality rows (activation > 0, at least one finite bound).
    """

    order: list[int]
    cascade: list[tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]]
    prefix: int
    ineq: list[tuple[int, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]]


#: Sets of packing buffers an analytic backend keeps (per thread and stack shape).
MAX_SHAPES = 16


class PackBuffers:
    """Arrays the levels of one stack shape are packed into, reused across solves.

    Every solve overwrites all of them (``np.concatenate(..., out=...)``
    checks the shapes; the kernel rewrites ``ranks``, which is read out at
    once), so no value of a previous solve survives into the next. A backend
    keeps one set per thread and stack shape (at most :data:`MAX_SHAPES`), so
    threads sharing a solver never share buffers.

    Attributes:
        J: the stacked Jacobians, shape (R, n).
        vectors: ``xdot`` then the activations, shape (2 R,).
        xdot: view of the first half of ``vectors``, shape (R,).
        act: view of the second half, shape (R,).
        offsets: level ``k`` holds rows ``offsets[k]:offsets[k + 1]``, int64.
        ranks: the kernel's rank of each level, int64, shape (L,).
        limit: the largest ``|J_ij|`` the backend accepts for this shape.
        size: entries of the kernel's float output, ``2 n + 1``.
        tail: the kernel's arguments after ``(J, xdot, act)`` but its output
            ``out``, in its order (built once: the hot path makes one call with
            them).
    """

    __slots__ = ("J", "vectors", "xdot", "act", "offsets", "ranks", "limit", "size", "tail")

    def __init__(
        self, n: int, rows: Sequence[int], limit: float, parameters: tuple[Any, ...] = ()
    ) -> None:
        R = int(sum(rows))
        self.J = np.empty((R, n))
        self.vectors = np.empty(2 * R)
        self.xdot = self.vectors[:R]
        self.act = self.vectors[R:]
        self.offsets = np.concatenate([[0], np.cumsum(rows, dtype=np.int64)]).astype(np.int64)
        self.ranks = np.zeros(len(rows), dtype=np.int64)
        self.limit = limit
        self.size = 2 * n + 1
        # prefix = L: the kernel's partial answer is unused on this path
        self.tail = (self.offsets, n, *parameters, len(rows), limit, self.ranks)


class AnalyticCascade(Backend):
    r"""Base of the analytic cascades: kernels, packing and hard levels.

    Options shared by ``tp`` and ``icat``:
        kernel: ``"numba"`` (default; the compiled level loop of
            :mod:`tpqp.kernels.analytic`, compiled or loaded from its cache on
            first use, see :meth:`warmup`) or ``"numpy"`` (the readable
            reference; the kernel follows it step by step and adds a Cholesky
            fast path on well-conditioned levels, and for iCAT skips what the
            answer does not need, same answers to ~1e-12).
        hard_tol: relative tolerance of the post-solve check of hard levels:
            row ``i`` may be violated by at most
            ``hard_tol * max(1, |b_i|, ||J_i|| ||ydot||)``, ``b_i`` its
            finite bounds.

    **Hard levels** (``Level.hard``) are enforced, never ignored:

    1. They are processed first, whatever their position (as the QP cascade
       does), in their order. Their equality rows (``lower == upper``) are a
       cascade level at full activation with target ``lower``; rows with
       activation 0 impose nothing.
    2. Their inequality rows are enforced by scaling, the saturation of
       GRAAL-Lab/tpik generalized to a particular point: with ``y_h`` the
       cascade's point after the hard equality rows and ``y`` its answer,
       the output is ``y_h + s (y - y_h)`` with the largest ``s`` in
       ``[0, 1]`` for which every hard inequality row holds,

       .. math::

           s = \min\Big(1, \min_{i: a_i > u_i - c_i} \frac{u_i - c_i}{a_i},
           \min_{i: a_i < l_i - c_i} \frac{l_i - c_i}{a_i}\Big),
           \quad c = J_h y_h, \; a = J_h (y - y_h).

       Without hard equality rows ``y_h = 0`` and this is tpik's uniform
       scaling of ``ydot`` into a velocity box. ``s`` is recorded in
       ``Solution.extras["hard_scale"]``. Every soft level is scaled with
       it: its residual is that of the scaled output.
    3. A hard inequality row whose interval excludes 0 while no hard level
       has equality rows cannot be reached by scaling: the solve is refused
       before the cascade runs, ``Status.FAILED`` with ``failed_level`` and a
       ``native_status`` naming the level, the row and the backends that
       enforce it (a status, not an exception, so that ``on_failure="return"``
       callers get a :class:`~tpqp.Solution`; the default raises
       :class:`~tpqp.SolverFailed` with that text).
    4. After the solve every hard row is checked on the output; a violated
       one (inconsistent hard equalities, ``y_h`` outside a hard inequality,
       a regularized inverse that does not meet a hard row) gives
       ``Status.INFEASIBLE`` with ``failed_level`` and the violation in
       ``native_status``, ``ydot`` zeros and the rejected answer in
       ``extras["rejected_ydot"]``; never ``SOLVED``.
    """

    base_defaults: dict[str, Any] = {"kernel": "numba", "hard_tol": 1e-9}
    #: the kernel's option arguments, in its order (set by ``check_options``)
    _parameters: tuple[Any, ...] = ()

    def check_common(self) -> None:
        """Validate the options shared by the analytic cascades."""
        self.kernel = self.choice("kernel", ("numba", "numpy"))
        self.hard_tol = self.number("hard_tol", strict=True)
        self._buffers: dict[tuple[int, ...], PackBuffers] = {}
        self._compiled: Any = None  # the kernel, set with the first buffers

    # --- to be provided by the cascade ----------------------------------------

    def _cascade_numpy(
        self, J: NDArray, xdot: NDArray, act: NDArray, offsets: NDArray, n: int, prefix: int
    ) -> tuple[NDArray, NDArray, NDArray]:
        raise NotImplementedError

    def _kernel_function(self) -> Any:
        """The compiled kernel of :mod:`tpqp.kernels.analytic` (imports numba)."""
        raise NotImplementedError

    def _kernel(
        self,
        J: NDArray,
        xdot: NDArray,
        act: NDArray,
        offsets: NDArray,
        n: int,
        prefix: int,
        limit: float,
    ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """The kernel's raw outputs ``(out, ranks)`` (see :mod:`tpqp.kernels.analytic`)."""
        out = np.empty(2 * n + 1)
        ranks = np.empty(offsets.size - 1, dtype=np.int64)
        self._kernel_function()(
            J, xdot, act, offsets, n, *self._parameters, prefix, limit, ranks, out
        )
        return out, ranks

    def _precheck(self, J: NDArray, levels: Sequence[Level]) -> tuple[int, str] | None:
        """Level and reason the cascade cannot run on the packed ``J`` (None: it can)."""
        return None

    def _entry_limit(self, size: int) -> float:
        """Largest ``|J_ij|`` :meth:`_precheck` accepts in a packed ``J`` of ``size`` entries."""
        return math.inf

    # --- shared machinery -------------------------------------------------------

    def warmup(self) -> None:
        """Compile (or load from numba's cache) this backend's kernel now.

        The first solve with ``kernel="numba"`` otherwise pays it: a compile
        into an empty numba cache takes about a minute for tp and icat
        together (82 s measured on a heavily loaded 2-core machine; once per
        install: the machine code is cached next to the module), a fresh
        process then imports numba and loads the cache in 1-3 s
        (``benchmarks/bench_analytic.py --compile``). A no-op
        with ``kernel="numpy"``.
        """
        if self.kernel == "numba":
            n = 2
            J = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
            self._cascade_numba(J, np.ones(3), np.ones(3), np.array([0, 2, 3]), n, 1)

    def _cascade_numba(
        self, J: NDArray, xdot: NDArray, act: NDArray, offsets: NDArray, n: int, prefix: int
    ) -> tuple[NDArray, NDArray, NDArray]:
        """The compiled loop on packed levels, same contract as :meth:`_cascade_numpy`."""
        out, ranks = self._kernel(J, xdot, act, offsets, n, prefix, math.inf)
        return compiled().split_output(out, ranks)

    def _run(
        self, J: NDArray, xdot: NDArray, act: NDArray, offsets: NDArray, n: int, prefix: int
    ) -> tuple[NDArray, NDArray, NDArray]:
        if self.kernel == "numba":
            return self._cascade_numba(J, xdot, act, offsets, n, prefix)
        return self._cascade_numpy(J, xdot, act, offsets, n, prefix)

    def solve(self, levels: Sequence[Level], n: int) -> Solution:
        """Solve the hierarchy with the analytic cascade.

        A stack with hard levels goes through the hard-level plan; otherwise the
        cascade runs compiled (``kernel="numba"``) or in numpy.

        Returns:
            The solution with each level's rank; status ``FAILED`` (with the
            reason) when the cascade refuses the rows or LAPACK does not converge.
        """
        stack = stacked_source(levels)
        if self.kernel == "numba":
            return self._solve_compiled(levels, n, stack)  # hard levels too: it sends them on
        for level in levels:
            if level.hard:
                return self._solve_hard(levels, n)
        if stack is None:
            J, xdot, act, offsets = pack([(lv.J, lv.xdot, lv.activation) for lv in levels], n)
        else:  # one split's levels in order: its stacked rows are the packed rows
            J, xdot, act = stack.J, stack.xdot, stack.activation
            offsets = np.zeros(len(levels) + 1, dtype=np.int64)
            np.cumsum([lv.m for lv in levels], out=offsets[1:])
        refused = self._precheck(J, levels)
        if refused is not None:
            return self._failure(levels, n, Status.FAILED, refused[1], level=refused[0])
        try:
            rho, _, ranks = self._run(J, xdot, act, offsets, n, len(levels))
        except np.linalg.LinAlgError as exc:  # LAPACK did not converge
            return self._failure(levels, n, Status.FAILED, f"LAPACK: {exc}")
        return Solution(
            ydot=rho, backend=self.name, options=dict(self.options), ranks=ranks.tolist()
        )

    def _solve_stacked(self, levels: Sequence[Level], stack: StackedRows) -> Solution:
        """:meth:`solve` for one split's levels in order (``stack``: their stacked rows)."""
        if self.kernel == "numba":
            return self._solve_compiled(levels, stack.n, stack)
        return self.solve(levels, stack.n)

    def _solve_compiled(
        self, levels: Sequence[Level], n: int, stack: StackedRows | None
    ) -> Solution:
        """The hot path of a soft hierarchy: one kernel call on the stacked rows.

        ``stack``: the stacked rows ``levels`` are views of, from
        :func:`~tpqp.level.stacked_source` (levels from one
        :func:`~tpqp.level.split_levels` call, in order), passed to the
        kernel as they are; None: the levels are packed into reused buffers
        first.

        The levels were validated when they were built (``Level``) and by
        :class:`~tpqp.Solver` (one ``n``): nothing is checked again here
        but the kernel's entry limit, which the kernel tests itself
        (:meth:`_precheck` then only words the refusal). A hierarchy with a
        hard level goes to :meth:`_solve_hard`: its key below holds a -1,
        for which no buffers are ever made, so the test costs nothing on the
        hot path. The kernel is called through its compiled entry for the
        buffers' argument types (:func:`~tpqp.kernels.analytic.entry_point`),
        which a split's stacked rows share (float64 C-contiguous arrays, made
        so by :func:`~tpqp.level.split_levels`); the ranks are read from the
        buffers' int64 array.
        """
        # per thread: a solver shared between threads never packs two stacks
        # into the same buffers at once
        key = (get_ident(), n, *[-1 if lv.hard else lv.m for lv in levels])
        buffers = self._buffers.get(key)
        if buffers is None:
            if -1 in key[2:]:
                return self._solve_hard(levels, n)
            buffers = self._new_buffers(key)
        out = np.empty(buffers.size)
        if stack is None:
            np.concatenate([lv.J for lv in levels], out=buffers.J)
            np.concatenate(
                [lv.xdot for lv in levels] + [lv.activation for lv in levels], out=buffers.vectors
            )
            J, xdot, act = buffers.J, buffers.xdot, buffers.act
        else:
            J, xdot, act = stack.J, stack.xdot, stack.activation
        try:
            self._compiled(J, xdot, act, *buffers.tail, out)
        except np.linalg.LinAlgError as exc:  # LAPACK did not converge
            return self._failure(levels, n, Status.FAILED, f"LAPACK: {exc}")
        # Python floats once: the limit test and the finiteness read them
        values = out.tolist()
        if values[-1] > buffers.limit:
            refused = self._precheck(J, levels)
            if refused is not None:
                return self._failure(levels, n, Status.FAILED, refused[1], level=refused[0])
        # a finite sum of every entry proves ydot (its first n) finite; a sum
        # that is not finite leaves the exact test to Solver.solve
        finite = math.isfinite(sum(values))
        return Solution._solved(
            out[:n], self.name, self.options.copy(), buffers.ranks.tolist(), finite
        )

    def _new_buffers(self, key: tuple[int, ...]) -> PackBuffers:
        if len(self._buffers) >= MAX_SHAPES:  # a stack whose shape keeps changing
            self._buffers.clear()
        n, rows = key[1], key[2:]
        buffers = PackBuffers(n, rows, self._entry_limit(sum(rows) * n), self._parameters)
        if self._compiled is None:
            # the kernel's entry for the argument types every call passes: the packing
            # buffers' and a split's stacked rows are float64 C-contiguous arrays, the
            # tail's numbers are the options' Python types
            sample = (buffers.J, buffers.xdot, buffers.act, *buffers.tail, np.empty(buffers.size))
            self._compiled = compiled().entry_point(self._kernel_function(), sample)
        self._buffers[key] = buffers
        return buffers

    def __getstate__(self) -> dict[str, Any]:
        """The backend without its buffers and kernel entry (rebuilt on the next solve)."""
        state = self.__dict__.copy()
        if "_buffers" in state:
            state["_buffers"] = {}
            state["_compiled"] = None
        return state

    def _failure(
        self,
        levels: Sequence[Level],
        n: int,
        status: Status,
        reason: str,
        level: int | None = None,
        extras: dict[str, Any] | None = None,
    ) -> Solution:
        return Solution(
            ydot=np.zeros(n),
            backend=self.name,
            status=status,
            options=dict(self.options),
            ranks=[None] * len(levels),
            failed_level=level,
            solver=self.name,  # so that SolverFailed's message carries the reason
            native_status=reason,
            extras=extras or {},
        )

    def _plan(self, levels: Sequence[Level]) -> HardPlan | tuple[int, str]:
        """Split the hierarchy for the cascade, or the level and reason it is refused."""
        hard = [k for k, lv in enumerate(levels) if lv.hard]
        soft = [k for k, lv in enumerate(levels) if not lv.hard]
        cascade = []
        ineq = []
        any_equality = False
        for k in hard:
            lv = levels[k]
            on = lv.activation > 0.0
            eq = on & (lv.lower == lv.upper)
            rows = on & ~eq & (np.isfinite(lv.lower) | np.isfinite(lv.upper))
            any_equality = any_equality or bool(eq.any())
            cascade.append((lv.J[eq], lv.lower[eq], np.ones(int(eq.sum()))))
            if rows.any():
                ineq.append((k, lv.J[rows], lv.lower[rows], lv.upper[rows]))
        if not any_equality:
            for k, _, lo, hi in ineq:
                outside = (lo > 0.0) | (hi < 0.0)
                if outside.any():
                    i = int(np.flatnonzero(outside)[0])
                    row = int(np.flatnonzero(levels[k].activation > 0.0)[i])
                    return k, (
                        f"{levels[k]._label(k)}: row {row} is a hard inequality "
                        f"{float(lo[i])!r} <= J ydot <= {float(hi[i])!r} whose interval "
                        f"excludes 0; backend {self.name!r} enforces hard inequality rows "
                        "only by scaling its output into them, which needs ydot = 0 to "
                        f"satisfy them; {HARD_BACKENDS} enforce any hard level"
                    )
        cascade += [(levels[k].J, levels[k].xdot, levels[k].activation) for k in soft]
        return HardPlan(hard + soft, cascade, len(hard), ineq)

    def _solve_hard(self, levels: Sequence[Level], n: int) -> Solution:
        plan = self._plan(levels)
        if not isinstance(plan, HardPlan):
            return self._failure(levels, n, Status.FAILED, plan[1], level=plan[0])
        J, xdot, act, offsets = pack(plan.cascade, n)
        refused = self._precheck(J, levels)
        if refused is not None:
            return self._failure(levels, n, Status.FAILED, refused[1], level=refused[0])
        try:
            y, y_h, cascade_ranks = self._run(J, xdot, act, offsets, n, plan.prefix)
        except np.linalg.LinAlgError as exc:
            return self._failure(levels, n, Status.FAILED, f"LAPACK: {exc}")
        scale = 1.0
        if plan.ineq:
            Jh = np.concatenate([rows for _, rows, _, _ in plan.ineq])
            lo = np.concatenate([b for _, _, b, _ in plan.ineq])
            hi = np.concatenate([b for _, _, _, b in plan.ineq])
            scale = saturation_scale(Jh @ y_h, Jh @ (y - y_h), lo, hi)
            y = y_h + scale * (y - y_h)
        ranks: list[int | None] = [None] * len(levels)
        for position, k in enumerate(plan.order):
            ranks[k] = int(cascade_ranks[position])
        extras: dict[str, Any] = {"hard_scale": scale}
        worst = 0.0
        for k in plan.order[: plan.prefix]:
            violation, row = hard_violation(levels[k], y, self.hard_tol)
            worst = max(worst, violation)
            if row is not None:
                extras["rejected_ydot"] = y
                return self._failure(
                    levels,
                    n,
                    Status.INFEASIBLE,
                    f"hard {levels[k]._label(k)} row {row} violated by {violation:.3g} after the "
                    f"cascade and scaling (scale {scale:.6g}); {HARD_BACKENDS} search the "
                    "whole feasible set",
                    level=k,
                    extras=extras,
                )
        extras["hard_violation"] = worst
        return Solution(
            ydot=y, backend=self.name, options=dict(self.options), ranks=ranks, extras=extras
        )


_KERNELS: Any = None


def compiled() -> Any:
    """The module :mod:`tpqp.kernels.analytic`, imported (with numba) on first use."""
    global _KERNELS
    if _KERNELS is None:
        from ..kernels import analytic

        _KERNELS = analytic
    return _KERNELS


def pack(
    cascade: Sequence[tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]],
    n: int,
) -> Packed:
    """Stack the levels' ``(J, xdot, activation)`` for a kernel.

    Returns:
        ``J`` (R, n), ``xdot`` (R,), ``activation`` (R,), all fresh
        C-contiguous float64 arrays, and ``offsets`` (L + 1,) int64: level
        ``k`` holds rows ``offsets[k]:offsets[k + 1]``.
    """
    bounds = [0]
    for J, _, _ in cascade:
        bounds.append(bounds[-1] + J.shape[0])
    offsets = np.array(bounds, dtype=np.int64)
    if bounds[-1] == 0:
        return np.zeros((0, n)), np.zeros(0), np.zeros(0), offsets
    J = np.concatenate([J for J, _, _ in cascade])
    xdot = np.concatenate([x for _, x, _ in cascade])
    act = np.concatenate([a for _, _, a in cascade])
    return J, xdot, act, offsets


def saturation_scale(
    c: NDArray[np.float64],
    a: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
) -> float:
    """Largest ``s`` in [0, 1] with ``lower <= c + s a <= upper`` row-wise.

    Args:
        c: ``J_h y_h``, the rows at the start point, shape (p,); rows it
            already violates are left to the post-solve check (they give 0).
        a: ``J_h (y - y_h)``, the rows' change along the step, shape (p,).
        lower: lower bounds, shape (p,), ``-inf`` allowed.
        upper: upper bounds, shape (p,), ``+inf`` allowed.
    """
    s = 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        up = c + a > upper
        if up.any():
            s = min(s, float(np.min((upper[up] - c[up]) / a[up])))
        down = c + a < lower
        if down.any():
            s = min(s, float(np.min((lower[down] - c[down]) / a[down])))
    return float(min(max(s, 0.0), 1.0))


def hard_violation(level: Level, y: NDArray[np.float64], tol: float) -> tuple[float, int | None]:
    """Largest violation of a hard level's active rows and the first row beyond tolerance.

    Row ``i`` is violated when ``max(J_i y - u_i, l_i - J_i y, 0)`` exceeds
    ``tol * max(1, |l_i|, |u_i|, ||J_i|| ||y||)`` (infinite bounds left out).
    """
    Jy = level.J @ y
    v = np.maximum(np.maximum(Jy - level.upper, level.lower - Jy), 0.0)
    v[level.activation == 0.0] = 0.0
    bounds = np.where(np.isfinite(level.lower), np.abs(level.lower), 0.0)
    bounds = np.maximum(bounds, np.where(np.isfinite(level.upper), np.abs(level.upper), 0.0))
    scale = np.maximum(
        np.maximum(1.0, bounds), np.linalg.norm(level.J, axis=1) * np.linalg.norm(y)
    )
    bad = np.flatnonzero(v > tol * scale)
    return float(v.max(initial=0.0)), (int(bad[0]) if bad.size else None)


class TaskPriority(AnalyticCascade):
    """Classic cascade with a choice of pseudo-inverse.

    Options:
        pinv: ``"exact"`` (Moore-Penrose, rank tolerance ``rtol``), ``"dls"``
            (damped least squares with ``damping``) or ``"svd"``
            (singular-value-oriented regularization: raised-cosine bell of peak
            ``reg_max`` below singular value ``reg_threshold``).
        rtol: rank tolerance on the singular values of ``W = J Q``, relative
            to the Frobenius norm of the level's own ``J`` (not of ``W``: once
            higher levels have used up the space, ``W`` is round-off whose
            largest singular value must not set the scale). The norm is
            computed as ``c ||J / c||_F`` with ``c = max |J_ij|``, so entries
            near 1e160 do not overflow it. Every form maps singular values
            below it to zero. Default ``1e-10``: the projector ``Q`` carries
            round-off that grows with depth (about ``eps / sigma_min`` per
            level), and a level whose space is used up must see rank 0, not
            the rank of that round-off; ``max(m, n) * eps`` is too tight for
            that on 6-level stacks.
        damping: ``mu`` of the damped least squares.
        reg_threshold: singular value of ``W`` below which ``"svd"`` damps.
        reg_max: the bell's peak (``lambda_max``, added to ``sigma^2``).
        kernel, hard_tol: see :class:`AnalyticCascade` (hard levels too).
    """

    defaults = {
        "pinv": "exact",
        "rtol": 1e-10,
        "damping": 1e-2,
        "reg_threshold": 1e-2,
        "reg_max": 1e-2,
        **AnalyticCascade.base_defaults,
    }

    def check_options(self) -> None:
        """Validate the TP options: pseudo-inverse form, tolerances, damping, kernel.

        Raises:
            ProblemError: a bad option value; the message names the option.
        """
        self.form = self.choice("pinv", ("exact", "dls", "svd"))
        self.rtol = self.number("rtol")
        self.damping = self.number("damping")
        self.reg_threshold = self.number("reg_threshold", strict=True)
        self.reg_max = self.number("reg_max")
        self.check_common()
        # FORM_EXACT, FORM_DLS, FORM_SVD and the numbers, in the kernel's order
        form = ("exact", "dls", "svd").index(self.form)
        self._parameters = (form, self.rtol, self.damping, self.reg_threshold, self.reg_max)

    def _inverse_spectrum(self, s: np.ndarray, tol: float) -> np.ndarray:
        """Map singular values of ``W`` to those of ``W^#`` (0 at or below tol)."""
        if self.form == "exact":
            denom = s
        elif self.form == "dls":
            denom = s + self.damping**2 / np.where(s > 0, s, 1.0)
        else:
            denom = s + raised_cosine(s, self.reg_threshold, self.reg_max) / np.where(
                s > 0, s, 1.0
            )
        return np.divide(1.0, denom, out=np.zeros_like(s), where=s > tol)

    def _cascade_numpy(self, J, xdot, act, offsets, n, prefix):
        """The reference level loop on packed levels (see :func:`pack`).

        Returns ``(ydot, rho after the first prefix levels, ranks)``.
        """
        rho = np.zeros(n)
        rho_prefix = rho
        Q = np.eye(n)
        ranks = np.zeros(offsets.size - 1, dtype=np.int64)
        for k in range(offsets.size - 1):
            if k == prefix:
                rho_prefix = rho
            rows = slice(offsets[k], offsets[k + 1])
            active = act[rows] > 0.0
            if not active.any():
                continue
            Jk = J[rows][active]
            error = xdot[rows][active] - Jk @ rho
            W = Jk @ Q
            U, s, Vt = np.linalg.svd(W, full_matrices=False)
            tol = self.rtol * frobenius_norm(Jk)
            g = self._inverse_spectrum(s, tol)
            ranks[k] = int((s > tol).sum())
            rho = rho + Q @ (Vt.T @ (g * (U.T @ error)))
            Q = Q - ((Q @ Vt.T) * (g * s)) @ Vt
        if prefix >= offsets.size - 1:
            rho_prefix = rho
        return rho, rho_prefix, ranks

    def _kernel_function(self) -> Any:
        return compiled().tp_cascade


register_backend(
    BackendSpec("tp", TaskPriority, "classic task-priority cascade (Siciliano & Slotine)")
)
