"""``weighted-<solver>``: soft priorities, one QP (the baseline, as pink and mink do).

.. math::

    \\min_{\\dot y, w} \\sum_k \\beta_k \\left( \\|J_{e,k} \\dot y - l_{e,k}\\|^2
    + \\|w_{I,k}\\|^2 \\right) + \\epsilon \\|\\dot y\\|^2
    \\;\\text{s.t.}\\; l_{I,k} \\le J_{I,k} \\dot y - w_{I,k} \\le u_{I,k},
    \\; \\text{hard rows hold}

with weights ``beta_k = weight_ratio^-k`` decreasing geometrically with the
soft level's rank ``k`` (0 for the highest). Every level trades against every
other: this is what strict priorities are compared with. Hard levels are
constraints (two-sided rows, equality rows as ``l = u``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..level import Level
from ..qp import QPSolver
from ..solution import Solution, Status
from .hqp_ import SOLVER_MODULES
from .registry import Backend, BackendSpec, register_backend


class WeightedQP(Backend):
    """One weighted QP over all levels.

    Options:
        solver: the QP solver (a qpsolvers name or ``"cvxpy"``).
        profile: tolerance profile.
        weight_ratio: ratio between the weights of consecutive soft levels, > 1.
        regularization: ``epsilon``, weight of ``||ydot||^2`` (the damping of
            pink's and mink's IK), > 0.
        weight_by_activation: weight each row's cost by its activation squared.
        native: use tpqp's direct solver APIs where they exist.
    """

    defaults = {
        "solver": "daqp",
        "profile": "default",
        "weight_ratio": 100.0,
        "regularization": 1e-6,
        "weight_by_activation": False,
        "native": True,
    }

    def check_options(self) -> None:
        self.profile = self.profile_option()
        self.ratio = self.number("weight_ratio", minimum=1.0, strict=True)
        self.regularization = self.number("regularization", strict=True)
        self.qp = QPSolver(str(self.options["solver"]), self.profile, bool(self.options["native"]))

    def solve(self, levels: Sequence[Level], n: int) -> Solution:
        Hy = self.regularization * np.eye(n)
        fy = np.zeros(n)
        slack_rows: list[tuple[np.ndarray, np.ndarray, np.ndarray, float]] = []
        hard_rows: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        weights: list[float | None] = []
        rank = 0
        for level in levels:
            rows = (level.activation > 0) & (np.isfinite(level.lower) | np.isfinite(level.upper))
            J, lo, hi = level.J[rows], level.lower[rows], level.upper[rows]
            if level.hard:
                hard_rows.append((J, lo, hi))
                weights.append(None)
                continue
            beta = self.ratio ** (-rank)
            rank += 1
            weights.append(beta)
            a = level.activation[rows] if self.options["weight_by_activation"] else None
            eq = lo == hi
            Je = J[eq] if a is None else a[eq, None] * J[eq]
            be = lo[eq] if a is None else a[eq] * lo[eq]
            Hy += beta * (Je.T @ Je)
            fy -= beta * (Je.T @ be)
            if (~eq).any():
                wi = np.ones(int((~eq).sum())) if a is None else a[~eq] ** 2
                slack_rows.append((J[~eq], lo[~eq], hi[~eq], beta * wi))
        mi = sum(r[0].shape[0] for r in slack_rows)
        nv = n + mi
        H = np.zeros((nv, nv))
        H[:n, :n] = Hy
        f = np.zeros(nv)
        f[:n] = fy
        C_blocks, lo_blocks, hi_blocks = [], [], []
        for J, lo, hi in hard_rows:
            C_blocks.append(np.hstack([J, np.zeros((J.shape[0], mi))]))
            lo_blocks.append(lo)
            hi_blocks.append(hi)
        start = n
        for J, lo, hi, w in slack_rows:
            m = J.shape[0]
            idx = np.arange(start, start + m)
            H[idx, idx] = w
            block = np.zeros((m, nv))
            block[:, :n] = J
            block[:, idx] = -np.eye(m)
            C_blocks.append(block)
            lo_blocks.append(lo)
            hi_blocks.append(hi)
            start += m
        C = np.vstack(C_blocks) if C_blocks else np.zeros((0, nv))
        lo = np.concatenate(lo_blocks) if lo_blocks else np.zeros(0)
        hi = np.concatenate(hi_blocks) if hi_blocks else np.zeros(0)
        result = self.qp.solve(H, f, C, lo, hi, slot="weighted")
        extras = {"weights": weights}
        if result.x is None or result.status is not Status.SOLVED:
            return Solution(
                ydot=np.zeros(n),
                backend=self.name,
                status=result.status,
                options=dict(self.options),
                solver=self.qp.solver,
                native_status=result.native,
                extras=extras,
            )
        return Solution(
            ydot=result.x[:n], backend=self.name, options=dict(self.options), extras=extras
        )


for _solver, (_module, _extra) in SOLVER_MODULES.items():
    register_backend(
        BackendSpec(
            f"weighted-{_solver}",
            WeightedQP,
            f"one QP with geometrically weighted levels (soft priorities), {_solver}",
            requires=(_module,),
            extra=_extra,
            fixed=(("solver", _solver),),
        )
    )

__all__ = ["WeightedQP"]
