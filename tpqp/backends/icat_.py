r"""``icat``: the regularized cascade with activations (Simetti & Casalino 2016).

.. math::

    X_k = J_k Q_{k-1}, \quad W_k = X_k X_k^{\#,A_k,Q_{k-1}}, \quad
    T_k = X_k^{\#,A_k,I}

    Q_k = Q_{k-1} (I - T_k X_k), \quad
    \rho_k = \rho_{k-1} + Q_{k-1} T_k W_k (\bar{\dot x}_k - J_k \rho_{k-1})

How it is computed (same numbers as :func:`tpqp.linalg.icat_pinv`, fewer
flops and LAPACK calls):

- ``T_k`` in thin form. With ``Y = A^{1/2} X`` and the eigen decomposition
  ``Y Y^T = U S U^T`` (m x m instead of n x n), ``X^T A X = V S V^T`` with
  ``V S^{1/2} = Y^T U``, hence
  ``T = Y^T U diag(f(S)) U^T A^{3/2}``: no division by a singular value.
  Eigenvalues of ``X^T A X`` outside ``range(Y^T)`` contribute nothing,
  because ``X^T A A`` has no component there.
- ``W_k`` needs the n x n eigen decomposition of
  ``X^T A X + eta (I - Q)^T (I - Q)``, except while ``Q`` is still the
  identity (first levels), where ``W_k = X_k T_k``.

The level loop runs compiled (:func:`tpqp.kernels.analytic.icat_cascade`)
unless ``kernel="numpy"``; hard levels are enforced as described in
:class:`~tpqp.backends.tp_.AnalyticCascade`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.linalg import lapack

from .._util import check_regularization
from ..level import Level
from ..linalg import DAMPED_ZERO_THRESHOLD, icat_spectral_map
from .registry import BackendSpec, register_backend
from .tp_ import AnalyticCascade, compiled

_EPS = np.finfo(float).eps

#: ``max |J_ij|`` iCAT accepts is this over ``sqrt(size of the stacked J)``:
#: ``J^T A J`` and ``||J||_F^2`` must not overflow (``R n |J|^2 <= 1e300``).
#: iCAT's regularization thresholds are absolute, so a level cannot be
#: rescaled without changing its answer; larger entries give a FAILED status.
ICAT_MAX_ENTRY = 1e150


def _eigh(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigen decomposition of a symmetric matrix (LAPACK dsyevd, no checks)."""
    s, V, info = lapack.dsyevd(M, lower=1)
    if info != 0:  # pragma: no cover - LAPACK convergence failure
        s, V = np.linalg.eigh(M)
    return np.maximum(s, 0.0), V


class ICAT(AnalyticCascade):
    """The iCAT cascade.

    Options:
        reg_form: ``"damped"`` (GRAAL-Lab/tpik: ``s / (s^2 + r(s))``) or
            ``"additive"`` (the paper: ``1 / (s + p(s))``), see
            :func:`tpqp.linalg.icat_spectral_map`.
        reg_threshold: eigenvalue of ``M`` below which regularization starts.
        reg_max: peak of the raised-cosine regularization.
        eta: weight of ``(I - Q)^T (I - Q)`` in ``M``.
        kernel, hard_tol: see :class:`~tpqp.backends.tp_.AnalyticCascade`
            (hard levels too).

    A stack with an entry ``|J_ij| > 1e150 / sqrt(R n)`` (``ICAT_MAX_ENTRY``,
    ``R`` rows in all) gives ``Status.FAILED`` naming the level: ``J^T A J``
    would overflow, and iCAT's absolute thresholds forbid rescaling it
    silently.

    The defaults are tpik's (damped, 0.01, 0.01, 1.0). ``reg_form="additive",
    reg_max=0, eta=0`` gives the classic cascade with weighted rows.
    """

    defaults = {
        "reg_form": "damped",
        "reg_threshold": 0.01,
        "reg_max": 0.01,
        "eta": 1.0,
        **AnalyticCascade.base_defaults,
    }

    def check_options(self) -> None:
        """Validate the iCAT options (regularization form and numbers, kernel, hard tolerance).

        Raises:
            ProblemError: a bad option value; the message names the option.
        """
        self.form = self.choice("reg_form", ("damped", "additive"))
        self.reg_threshold = self.number("reg_threshold", strict=True)
        self.reg_max = self.number("reg_max")
        self.eta = self.number("eta")
        check_regularization(self.reg_threshold, self.reg_max, self.eta)
        self.check_common()
        self._parameters = (self.form == "damped", self.reg_threshold, self.reg_max, self.eta)

    def _entry_limit(self, size: int) -> float:
        return ICAT_MAX_ENTRY / math.sqrt(max(size, 1))

    def _precheck(self, J: np.ndarray, levels: Sequence[Level]) -> tuple[int, str] | None:
        limit = self._entry_limit(J.size)
        if J.size == 0 or (J.max() <= limit and J.min() >= -limit):
            return None
        big = float(np.abs(J).max())
        k = next(k for k, lv in enumerate(levels) if lv.J.size and np.abs(lv.J).max() == big)
        return k, (
            f"{levels[k]._label(k)}: max |J| = {big:.3g} exceeds {limit:.3g}; J^T A J "
            "would overflow and iCAT's absolute regularization thresholds forbid rescaling "
            "it: scale the task's rows (tp is scale-invariant with pinv='exact')"
        )

    def _map(self, s: np.ndarray, tol: float) -> np.ndarray:
        """:func:`~tpqp.linalg.icat_spectral_map` for ascending ``s`` (eigh's order).

        Above the threshold both forms are ``1 / s``; the bell and the zero cut
        only touch the first few eigenvalues, found by bisection, so a
        well-conditioned level costs two numpy calls.
        """
        cut = DAMPED_ZERO_THRESHOLD if self.form == "damped" else tol
        low = int(np.searchsorted(s, max(self.reg_threshold, cut), side="right"))
        if low == 0:
            return 1.0 / s
        f = np.empty_like(s)
        f[low:] = 1.0 / s[low:]
        f[:low] = icat_spectral_map(s[:low], self.form, self.reg_threshold, self.reg_max, tol)  # type: ignore[arg-type]
        return f

    def _cascade_numpy(self, J, xdot, act, offsets, n, prefix):
        """The reference level loop on packed levels (see :func:`~tpqp.backends.tp_.pack`).

        Returns ``(ydot, rho after the first prefix levels, ranks)``.
        """
        rho = np.zeros(n)
        rho_prefix = rho
        Q = np.eye(n)
        identity = True  # Q is still exactly I
        ranks = np.zeros(offsets.size - 1, dtype=np.int64)
        for k in range(offsets.size - 1):
            if k == prefix:
                rho_prefix = rho
            Jk, a = J[offsets[k] : offsets[k + 1]], act[offsets[k] : offsets[k + 1]]
            m = Jk.shape[0]
            if m == 0 or not a.any():
                continue
            X = Jk if identity else Jk @ Q
            sqrt_a = np.sqrt(a)
            Y = sqrt_a[:, None] * X
            s, U = _eigh(Y @ Y.T)
            # Rank tolerance on eigenvalues (squared singular values), scaled by
            # the level's own J: once higher levels used up the space, X is
            # round-off and its own largest eigenvalue must not set the scale.
            flat = Jk.ravel()
            scale = float(flat @ flat)
            tol = max(m, n) * _EPS * scale
            f = self._map(s, tol)
            ranks[k] = m - int(np.searchsorted(s, tol, side="right"))  # s ascending
            T = ((Y.T @ U) * f) @ (U.T * (a * sqrt_a))  # X^{#,A,I}, shape (n, m)
            if identity:
                W = X @ T
            else:
                IQ = -Q
                IQ.flat[:: n + 1] += 1.0
                M = X.T @ (a[:, None] * X) + self.eta * (IQ.T @ IQ)
                s2, V = _eigh(M)
                tol2 = n * _EPS * max(scale, float(s2[-1]))
                XV = X @ V
                W = (XV * self._map(s2, tol2)) @ (XV.T * (a * a))
            error = xdot[offsets[k] : offsets[k + 1]] - Jk @ rho
            QT = T if identity else Q @ T
            rho = rho + QT @ (W @ error)
            Q = Q - QT @ X
            identity = False
        if prefix >= offsets.size - 1:
            rho_prefix = rho
        return rho, rho_prefix, ranks

    def _kernel_function(self) -> Any:
        return compiled().icat_cascade


register_backend(
    BackendSpec("icat", ICAT, "iCAT regularized cascade with activations (Simetti & Casalino)")
)
