"""Pseudo-inverses and their regularizations (damped, SVD-regularized, iCAT's).

Every inverse here is a *spectral map*: decompose, map each singular value
(or eigenvalue of a symmetric positive semi-definite matrix) through a scalar
function, recompose. The scalar maps are public so that the backends can
apply them to batched decompositions without recomputing anything.

Which Penrose conditions hold (``A A# A = A``, ``A# A A# = A#``, ``A A#`` and
``A# A`` symmetric):

==============================  ====================================================
form                            conditions that hold
==============================  ====================================================
:func:`pinv`                    all four (up to the rank tolerance)
:func:`damped_pinv`             3 and 4 (symmetry) always; 1 and 2 only as mu -> 0
:func:`svd_regularized_pinv`    3 and 4 always; 1 and 2 exactly when no non-zero
                                singular value lies below the threshold
:func:`icat_pinv`               with ``A`` binary (``A^2 = A``), ``Q = I`` and no
                                eigenvalue of ``M`` in (0, threshold): it is the
                                Moore-Penrose inverse of ``A X``, all four
==============================  ====================================================
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._util import check_regularization
from .exceptions import ProblemError

__all__ = [
    "pinv",
    "damped_pinv",
    "raised_cosine",
    "svd_regularized_pinv",
    "icat_pinv",
    "icat_spectral_map",
    "rank_tolerance",
    "frobenius_norm",
    "DAMPED_ZERO_THRESHOLD",
]

RegForm = Literal["additive", "damped"]

#: Singular values of ``M`` at or below this map to zero in the damped form
#: (the value GRAAL-Lab/rml uses).
DAMPED_ZERO_THRESHOLD = 1e-8


def rank_tolerance(singular_values: NDArray[np.float64], shape: tuple[int, ...]) -> float:
    """Default rank tolerance ``max(m, n) * eps * sigma_max`` (numpy's, LAPACK's)."""
    smax = float(singular_values.max(initial=0.0))
    return max(shape[-2:], default=1) * np.finfo(float).eps * smax


def frobenius_norm(A: NDArray[np.float64]) -> float:
    """``||A||_F`` without overflow or underflow.

    Computed as ``c ||A / c||_F`` with ``c = max |A_ij|``: ``np.linalg.norm``
    squares the entries first, which overflows to ``inf`` for entries near
    1e160 and underflows to 0 near 1e-170.

    Args:
        A: any array (all entries finite).

    Returns:
        The Frobenius (2-) norm of the flattened array, 0 for an empty one.
    """
    if A.size == 0:
        return 0.0
    c = float(np.abs(A).max())
    if c == 0.0:
        return 0.0
    return c * float(np.linalg.norm(A / c))


def _as_matrix(A: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = np.asarray(A, dtype=float)
    if arr.ndim != 2:
        raise ProblemError(f"{name} must be a 2-D matrix, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ProblemError(f"{name} has non-finite entries")
    return arr


def _compose(U: NDArray[np.float64], g: NDArray[np.float64], Vt: NDArray[np.float64]):
    """``V diag(g) U^T`` from the thin SVD factors of A."""
    return (Vt.T * g) @ U.T


def pinv(A: ArrayLike, rtol: float | None = None, atol: float = 0.0) -> NDArray[np.float64]:
    """Moore-Penrose pseudo-inverse via SVD with an explicit rank tolerance.

    Singular values ``sigma_i <= max(atol, rtol * sigma_max)`` count as zero.

    Args:
        A: matrix, shape (m, n).
        rtol: relative tolerance; default ``max(m, n) * eps``.
        atol: absolute tolerance.

    Returns:
        ``A^#``, shape (n, m).
    """
    A = _as_matrix(A, "A")
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    if rtol is None:
        tol = max(atol, rank_tolerance(s, A.shape))
    else:
        tol = max(atol, rtol * float(s.max(initial=0.0)))
    g = np.zeros_like(s)
    keep = s > tol
    g[keep] = 1.0 / s[keep]
    return _compose(U, g, Vt)


def damped_pinv(A: ArrayLike, damping: float) -> NDArray[np.float64]:
    """Damped least-squares inverse ``(A^T A + mu^2 I)^-1 A^T``.

    Minimizes ``||xdot - A ydot||^2 + mu^2 ||ydot||^2``. Computed through the
    SVD as ``V diag(sigma / (sigma^2 + mu^2)) U^T`` (no normal equations).

    Args:
        A: matrix, shape (m, n).
        damping: ``mu >= 0``.
    """
    if not damping >= 0.0:
        raise ProblemError(f"damping must be >= 0, got {damping!r}")
    A = _as_matrix(A, "A")
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    denom = s * s + damping * damping
    g = np.divide(s, denom, out=np.zeros_like(s), where=denom > 0)
    return _compose(U, g, Vt)


def raised_cosine(s: ArrayLike, threshold: float, peak: float) -> NDArray[np.float64]:
    r"""Bell-shaped regularization ``p(s)``: ``peak`` at 0, 0 for ``s >= threshold``.

    .. math:: p(s) = \lambda_{max} (1 + \cos(\pi s / s^*)) / 2,  0 <= s < s^*

    Args:
        s: non-negative values (singular values or eigenvalues).
        threshold: ``s^* > 0``, where the bell reaches zero.
        peak: ``lambda_max >= 0``, the value at ``s = 0``.
    """
    s = np.asarray(s, dtype=float)
    inside = s < threshold
    return np.where(
        inside, 0.5 * peak * (1.0 + np.cos(np.pi * np.minimum(s, threshold) / threshold)), 0.0
    )


def svd_regularized_pinv(A: ArrayLike, threshold: float, peak: float) -> NDArray[np.float64]:
    """Singular-value-oriented regularization ``V (S^T S + G)^-1 S^T U^T``.

    ``G = diag(p(sigma_i))`` with :func:`raised_cosine`: only the directions
    whose singular value is below ``threshold`` are damped; above it this is
    the exact pseudo-inverse.

    Args:
        A: matrix, shape (m, n).
        threshold: singular value below which damping starts, > 0.
        peak: damping ``lambda_max`` at ``sigma = 0``, >= 0.
    """
    check_regularization(threshold, peak)
    A = _as_matrix(A, "A")
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    tol = rank_tolerance(s, A.shape)
    denom = s * s + raised_cosine(s, threshold, peak)
    g = np.divide(s, denom, out=np.zeros_like(s), where=(s > tol) & (denom > 0))
    return _compose(U, g, Vt)


def icat_spectral_map(
    s: NDArray[np.float64],
    form: RegForm,
    reg_threshold: float,
    reg_max: float,
    zero_tol: float,
) -> NDArray[np.float64]:
    """Map the eigenvalues ``s`` of ``M`` to those of its regularized inverse.

    - ``"additive"`` (Simetti & Casalino 2016): ``1 / (s + p(s))``, and 0
      where ``s + p(s) <= zero_tol`` (the ``#`` of ``(M + V P V^T)^#``).
    - ``"damped"`` (GRAAL-Lab/tpik, rml): ``s / (s^2 + r(s))``, and 0 where
      ``s <= 1e-8``.

    ``p`` and ``r`` are :func:`raised_cosine` with ``reg_threshold`` and
    ``reg_max``. Works elementwise on any shape.
    """
    s = np.asarray(s, dtype=float)
    if form == "damped":
        denom = s * s
    elif form == "additive":
        denom = s.copy()
    else:
        raise ProblemError(f"reg_form must be 'additive' or 'damped', got {form!r}")
    low = s < reg_threshold
    if low.any():  # the bell is zero elsewhere: evaluate it only where it is not
        denom[low] += (0.5 * reg_max) * (1.0 + np.cos((np.pi / reg_threshold) * s[low]))
    out = np.zeros_like(s)
    if form == "damped":
        keep = s > DAMPED_ZERO_THRESHOLD
        out[keep] = s[keep] / denom[keep]
    else:
        keep = denom > zero_tol
        out[keep] = 1.0 / denom[keep]
    return out


def icat_pinv(
    X: ArrayLike,
    activation: ArrayLike | None = None,
    Q: ArrayLike | None = None,
    *,
    form: RegForm = "damped",
    reg_threshold: float = 0.01,
    reg_max: float = 0.01,
    eta: float = 1.0,
) -> NDArray[np.float64]:
    r"""The iCAT regularized pseudo-inverse ``X^{#,A,Q}``.

    .. math::

        M = X^T A X + \eta (I - Q)^T (I - Q) = V S V^T, \qquad
        X^{\#,A,Q} = (M + V P V^T)^\# X^T A A

    with the regularized inverse of ``M`` given by :func:`icat_spectral_map`.
    ``M`` is symmetric positive semi-definite, so its SVD is its eigen
    decomposition (eigenvalues clipped at 0 against round-off).

    Args:
        X: matrix, shape (m, n).
        activation: diagonal of ``A``, shape (m,), in [0, 1]; default ones.
        Q: projector, shape (n, n); default identity.
        form: ``"damped"`` or ``"additive"``.
        reg_threshold: eigenvalue of ``M`` below which regularization starts.
        reg_max: peak of the regularization bell.
        eta: weight of ``(I - Q)^T (I - Q)``.

    Returns:
        ``X^{#,A,Q}``, shape (n, m).
    """
    check_regularization(reg_threshold, reg_max, eta)
    X = _as_matrix(X, "X")
    m, n = X.shape
    a = np.ones(m) if activation is None else np.asarray(activation, dtype=float)
    if a.shape != (m,):
        raise ProblemError(f"activation must have shape ({m},), got {a.shape}")
    M = X.T @ (a[:, None] * X)
    if Q is not None:
        Q = _as_matrix(Q, "Q")
        if Q.shape != (n, n):
            raise ProblemError(f"Q must have shape ({n}, {n}), got {Q.shape}")
        IQ = np.eye(n) - Q
        M = M + eta * (IQ.T @ IQ)
    s, V = np.linalg.eigh(M)
    s = np.maximum(s, 0.0)
    f = icat_spectral_map(s, form, reg_threshold, reg_max, rank_tolerance(s, M.shape))
    return (V * f) @ (V.T @ (X.T * (a * a)))
