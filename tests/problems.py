"""Shared problem factories: seeded random hierarchies with known structure.

Every factory takes a ``numpy.random.Generator`` and returns a list of
:class:`tpqp.Level`. Later tests (QP backends, certificates) reuse them.
"""

from __future__ import annotations

import numpy as np

import tpqp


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
) -> list[tpqp.Level]:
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
        out.append(tpqp.Level(rows, rng.uniform(-1, 1, m), name=f"eq{k}"))
    return out


def degenerate_stack(rng: np.random.Generator, n: int = 13) -> list[tpqp.Level]:
    """Equality stack with conflicts, rank deficiency, repeated and zero rows.

    Holds more rows than variables (lower levels conflict with higher ones),
    levels of deficient rank, a row repeating a higher level's row with
    another target, and a zero row.
    """
    out: list[tpqp.Level] = []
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
        out.append(tpqp.Level(J, rng.uniform(-1, 1, m), name=f"deg{k}"))
    return out


def activated_stack(
    rng: np.random.Generator, n: int = 13, sizes: tuple[int, ...] = (2, 3, 5, 4, 3)
) -> list[tpqp.Level]:
    """A stack with activations in (0, 1], closed by minimum velocity."""
    out = [
        tpqp.Level(
            rng.standard_normal((m, n)),
            rng.uniform(-1, 1, m),
            activation=rng.uniform(0.05, 1.0, m),
            name=f"act{k}",
        )
        for k, m in enumerate(sizes)
    ]
    return tpqp.with_minimum_velocity(out)


def lexicographic_least_squares(levels: list[tpqp.Level], rtol: float = 1e-10) -> np.ndarray:
    """Reference lexicographic minimum-norm solution of an equality stack.

    An independent algorithm from the cascades: level by level, solve the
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
) -> list[tpqp.Level]:
    """Hard box bounds, then 2-6 levels mixing one-sided inequality and equality rows.

    The box (``|ydot_i| <= b_i``, ``b_i`` in [0.3, 2]) is a hard level and
    contains 0, so it is feasible. Inequality rows are velocity dampers
    ``J ydot >= l`` (``l`` of either sign) or ``J ydot <= u``; some levels hold
    two-sided rows. Conflicts between levels are common: about 40 rows for 13
    variables.
    """
    out: list[tpqp.Level] = []
    if box:
        b = rng.uniform(0.3, 2.0, n)
        out.append(tpqp.Level(np.eye(n), lower=-b, upper=b, hard=True, name="box"))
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
        out.append(tpqp.Level(J, lower=lower, upper=upper, name=f"mix{k}"))
    return out
