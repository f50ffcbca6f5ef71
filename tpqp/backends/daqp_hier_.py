"""``daqp-hier``: DAQP's native hierarchical mode, the whole hierarchy in one call.

DAQP (Arnström, Bemporad, Axehill) solves a hierarchy of soft constraint
levels lexicographically in one active-set pass::

    daqp.solve(H, f, A, bupper, blower, sense, break_points)

with ``H = I``, ``f = 0`` here (the lexicographic minimum-norm problem of
MATH.md 6) and ``break_points[i]`` the cumulative end row of level ``i``.
DAQP's level 0 is hard; tpqp's hard levels go there (all of them: hard
levels are constraints whatever their position) and the soft levels follow
in order. With no hard level, level 0 is empty.

DAQP measures each level's slack on *row-normalized* constraints
(``a_i^T x / ||a_i||``), so on a level whose rows have different norms it
minimizes a differently weighted violation than MATH.md 6's ``||w_k||^2``:
the tests measure by how much with :func:`tpqp.certify`.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence

import numpy as np

from ..level import Level
from ..profiles import solver_settings
from ..qp import _DAQP_EXIT, classify_native_status
from ..solution import Solution
from .registry import Backend, BackendSpec, register_backend


class DAQPHierarchical(Backend):
    """DAQP's one-shot hierarchical QP.

    Options:
        profile: tolerance profile (see :mod:`tpqp.profiles`).
    """

    defaults = {"profile": "default"}

    def check_options(self) -> None:
        self.profile = self.profile_option()
        self.settings = solver_settings("daqp", self.profile)
        self.settings.pop("eps_prox", None)  # H = I is positive definite
        self._daqp = importlib.import_module("daqp")

    def solve(self, levels: Sequence[Level], n: int) -> Solution:
        order = [k for k, lv in enumerate(levels) if lv.hard]
        soft = [k for k, lv in enumerate(levels) if not lv.hard]
        blocks_A, blocks_lo, blocks_hi, breaks = [], [], [], []
        count = 0
        for members in [order] + [[k] for k in soft]:  # DAQP level 0: every hard level
            for k in members:
                level = levels[k]
                rows = (level.activation > 0) & (
                    np.isfinite(level.lower) | np.isfinite(level.upper)
                )
                blocks_A.append(level.J[rows])
                blocks_lo.append(level.lower[rows])
                blocks_hi.append(level.upper[rows])
                count += int(rows.sum())
            breaks.append(count)
        A = np.ascontiguousarray(np.vstack(blocks_A))
        lo = np.ascontiguousarray(np.concatenate(blocks_lo))
        hi = np.ascontiguousarray(np.concatenate(blocks_hi))
        sense = np.zeros(A.shape[0], dtype=np.intc)
        x, _, exitflag, info = self._daqp.solve(
            np.eye(n),
            np.zeros(n),
            A,
            hi,
            lo,
            sense,
            np.array(breaks, dtype=np.intc),
            **self.settings,
        )
        extras = {
            "exitflag": int(exitflag),
            "iterations": int(info["iterations"]),
            "break_points": breaks,
            "order": order + soft,
        }
        if exitflag in (1, 2):  # optimal, or optimal with soft levels' slack
            return Solution(
                ydot=np.array(x),
                backend=self.name,
                options=dict(self.options),
                ranks=[None] * len(levels),
                extras=extras,
            )
        native = _DAQP_EXIT.get(exitflag, f"exitflag {exitflag}")
        return Solution(
            ydot=np.zeros(n),
            backend=self.name,
            status=classify_native_status(native),
            options=dict(self.options),
            ranks=[None] * len(levels),
            solver="daqp",
            native_status=native,
            extras=extras,
        )


register_backend(
    BackendSpec(
        "daqp-hier",
        DAQPHierarchical,
        "DAQP's native one-shot hierarchical QP (break_points)",
        requires=("daqp",),
        extra="daqp",
    )
)

__all__ = ["DAQPHierarchical"]
