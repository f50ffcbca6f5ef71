"""``tp``: the classic task-priority cascade (Siciliano & Slotine 1991, MATH.md 4).

.. math::

    W = J_k Q_{k-1}, \\quad
    \\rho_k = \\rho_{k-1} + Q_{k-1} W^\\# (\\bar{\\dot x}_k - J_k \\rho_{k-1}), \\quad
    Q_k = Q_{k-1} (I - W^\\# W)

Activations are binary here: a row is in the stack when its activation is
above zero and out of it otherwise, so rows switching on and off make the
solution jump (what iCAT repairs). One thin SVD of ``W`` per level gives
both ``W^#`` and ``W^# W = V diag(g(s) s) V^T``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..level import Level
from ..linalg import raised_cosine
from ..solution import Solution
from .registry import Backend, BackendSpec, register_backend


class TaskPriority(Backend):
    """Classic cascade with a choice of pseudo-inverse.

    Options:
        pinv: ``"exact"`` (Moore-Penrose, rank tolerance ``rtol``), ``"dls"``
            (damped least squares with ``damping``) or ``"svd"``
            (singular-value-oriented regularization: raised-cosine bell of peak
            ``reg_max`` below singular value ``reg_threshold``).
        rtol: rank tolerance on the singular values of ``W = J Q``, relative
            to the Frobenius norm of the level's own ``J`` (not of ``W``: once
            higher levels have used up the space, ``W`` is round-off whose
            largest singular value must not set the scale). Every form maps
            singular values below it to zero. Default ``1e-10``: the
            projector ``Q`` carries round-off that grows with depth (about
            ``eps / sigma_min`` per level), and a level whose space is used up
            must see rank 0, not the rank of that round-off;
            ``max(m, n) * eps`` is too tight for that on 6-level stacks.
        damping: ``mu`` of the damped least squares.
        reg_threshold: singular value of ``W`` below which ``"svd"`` damps.
        reg_max: the bell's peak (``lambda_max``, added to ``sigma^2``).
    """

    defaults = {
        "pinv": "exact",
        "rtol": 1e-10,
        "damping": 1e-2,
        "reg_threshold": 1e-2,
        "reg_max": 1e-2,
    }

    def check_options(self) -> None:
        self.form = self.choice("pinv", ("exact", "dls", "svd"))
        self.rtol = self.number("rtol")
        self.damping = self.number("damping")
        self.reg_threshold = self.number("reg_threshold", strict=True)
        self.reg_max = self.number("reg_max")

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

    def solve(self, levels: Sequence[Level], n: int) -> Solution:
        rho = np.zeros(n)
        Q = np.eye(n)
        ranks: list[int | None] = []
        for level in levels:
            active = level.activation > 0.0
            if not active.any():
                ranks.append(0)
                continue
            J = level.J if active.all() else level.J[active]
            error = level.xdot[active] - J @ rho
            W = J @ Q
            U, s, Vt = np.linalg.svd(W, full_matrices=False)
            tol = self.rtol * float(np.linalg.norm(J))
            g = self._inverse_spectrum(s, tol)
            ranks.append(int((s > tol).sum()))
            rho = rho + Q @ (Vt.T @ (g * (U.T @ error)))
            Q = Q - ((Q @ Vt.T) * (g * s)) @ Vt
        return Solution(ydot=rho, backend=self.name, options=dict(self.options), ranks=ranks)


register_backend(
    BackendSpec("tp", TaskPriority, "classic task-priority cascade (Siciliano & Slotine)")
)
