"""What a benchmark ran on: BLAS thread pinning and the environment metadata.

Timings are only comparable with the machine, the versions and the thread
settings they were measured with, so every result file records
:func:`environment` next to its data.

Thread pinning
--------------
``OMP_NUM_THREADS`` and its siblings are read by a BLAS library when it is
loaded, which is when numpy is imported: setting them from Python afterwards
does nothing. :func:`pin_blas_threads` therefore limits the pools at run time
through ``threadpoolctl`` and keeps the limiter alive for the rest of the
process. It only reaches the libraries loaded when it is called: it imports
numpy, ``scipy.linalg`` and the modules of the backends it is given first;
a library loaded later (a solver imported afterwards) keeps its own default.

Schema of :func:`environment`
-----------------------------
A flat ``dict[str, str]``; the keys below are stable (:data:`ENVIRONMENT_KEYS`,
in this order). Versions are those of the installed distributions
(``importlib.metadata``), ``"not installed"`` when missing.

=========================  ===================================================
key                        value
=========================  ===================================================
``utc_date``               when :func:`environment` was called, ISO 8601 UTC,
                           seconds (``2025-01-31T12:00:00+00:00``)
``cpu_model``              ``model name`` of ``/proc/cpuinfo``, else
                           ``platform.processor()``, else ``"unknown"``
``cpu_count``              ``os.cpu_count()`` (logical CPUs)
``machine``                ``platform.machine()`` (``x86_64``, ``arm64``)
``platform``               ``platform.platform()`` (OS, kernel, libc)
``python_version``         ``platform.python_version()``
``python_implementation``  ``platform.python_implementation()``
``tpqp_version``           ``tpqp.__version__``
``git_commit``             full commit of the tpqp source checkout (the
                           directory above the ``tpqp`` package, when it is
                           a git work tree's top level), else
                           ``"none: installed package, tpqp <version>"`` (a
                           non-editable install: ``tpqp_version`` is what
                           identifies the code), or ``"unknown"`` when git
                           itself failed
``git_dirty``              ``"true"`` when ``tpqp/`` of that checkout has
                           uncommitted changes (tracked or untracked files),
                           ``"false"``, or ``"unknown"``
``<dist>_version``         for each of :data:`DISTRIBUTIONS`: numpy, scipy,
                           pin (Pinocchio), qpsolvers, threadpoolctl, osqp,
                           proxsuite, clarabel, daqp, quadprog, highspy, piqp,
                           scs, cvxpy (e.g. ``numpy_version``)
``blas_threads``           one entry per thread pool loaded in this process,
                           ``"<internal_api> <version> (<prefix>): <threads>"``
                           joined by ``"; "``; ``"none loaded"`` if none;
                           ``"threadpoolctl not installed"`` without it
``blas_num_threads``       the distinct thread counts of those pools, sorted,
                           joined by ``","`` (``"1"`` once pinned); ``""``
                           when none is loaded
``omp_num_threads``        the environment variable, ``"unset"`` if unset
``openblas_num_threads``   idem
``mkl_num_threads``        idem
=========================  ===================================================
"""

from __future__ import annotations

import importlib
import os
import platform
import subprocess
from collections.abc import Iterable
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from .._util import dist_version

__all__ = [
    "DISTRIBUTIONS",
    "ENVIRONMENT_KEYS",
    "THREAD_VARIABLES",
    "environment",
    "pin_blas_threads",
    "unpin_blas_threads",
]

#: distributions whose versions :func:`environment` records, as ``<dist>_version``
DISTRIBUTIONS: tuple[str, ...] = (
    "numpy",
    "scipy",
    "pin",
    "qpsolvers",
    "threadpoolctl",
    "osqp",
    "proxsuite",
    "clarabel",
    "daqp",
    "quadprog",
    "highspy",
    "piqp",
    "scs",
    "cvxpy",
)

#: environment variables that set thread counts when a library loads
THREAD_VARIABLES: tuple[str, ...] = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

#: every key of :func:`environment`, in order (see the module docstring)
ENVIRONMENT_KEYS: tuple[str, ...] = (
    "utc_date",
    "cpu_model",
    "cpu_count",
    "machine",
    "platform",
    "python_version",
    "python_implementation",
    "tpqp_version",
    "git_commit",
    "git_dirty",
    *(f"{dist}_version" for dist in DISTRIBUTIONS),
    "blas_threads",
    "blas_num_threads",
    *(variable.lower() for variable in THREAD_VARIABLES),
)

#: timeout of each git call [s]: a slow or hung git must not stall a benchmark
GIT_TIMEOUT = 5.0

# The active limiter: threadpoolctl applies the limit when it is created; keeping
# the object lets unpin_blas_threads() restore the original pools.
_LIMITER: Any = None


def _thread_pools() -> list[dict[str, Any]] | None:
    """``threadpoolctl.threadpool_info()``, or None without threadpoolctl."""
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return None
    return list(threadpool_info())


def _pool_key(pool: dict[str, Any]) -> str:
    return str(pool.get("filepath") or pool.get("prefix"))


def pin_blas_threads(n: int = 1, *, backends: Iterable[str] = ()) -> dict[str, Any]:
    """Limit every loaded BLAS/OpenMP thread pool to ``n`` threads, for good.

    Imports numpy, ``scipy.linalg`` and the modules the given backends need
    (their :attr:`tpqp.BackendSpec.requires`) first, so that their thread
    pools are loaded and limited; then applies ``threadpoolctl``'s
    ``threadpool_limits(n)`` and keeps the limiter at module level. Calling it
    again replaces the limit. Environment variables are recorded, not set:
    they act only when a library loads.

    Args:
        n: threads per pool, ``>= 1``.
        backends: registry names whose solver modules to load before limiting.

    Returns:
        A record of what was set (JSON-serializable)::

            {"requested": n,
             "pools": [{"user_api", "internal_api", "prefix", "version",
                        "filepath", "num_threads_before", "num_threads_after"}, ...],
             "environment_variables": {"OMP_NUM_THREADS": "unset", ...}}

    Raises:
        TpqpError: ``n < 1``, or threadpoolctl is not installed.
        BackendNotFound: a backend is unknown or not installed.
    """
    from ..backends import get_spec
    from ..exceptions import TpqpError

    global _LIMITER
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise TpqpError(f"pin_blas_threads: n must be an integer >= 1, got {n!r}")
    modules = ["numpy", "scipy.linalg"]
    for backend in backends:
        modules.extend(get_spec(backend).requires)
    try:
        from threadpoolctl import threadpool_info, threadpool_limits
    except ImportError as error:
        raise TpqpError(
            "pin_blas_threads needs threadpoolctl: pip install threadpoolctl"
        ) from error
    for module in dict.fromkeys(modules):
        importlib.import_module(module)

    before = {_pool_key(pool): pool for pool in threadpool_info()}
    _LIMITER = threadpool_limits(limits=n)
    after = {_pool_key(pool): pool for pool in threadpool_info()}
    pools = []
    for key, pool in after.items():
        old = before.get(key, pool)
        pools.append(
            {
                "user_api": str(pool.get("user_api")),
                "internal_api": str(pool.get("internal_api")),
                "prefix": str(pool.get("prefix")),
                "version": str(pool.get("version")),
                "filepath": str(pool.get("filepath")),
                "num_threads_before": int(old["num_threads"]),
                "num_threads_after": int(pool["num_threads"]),
            }
        )
    return {
        "requested": n,
        "pools": pools,
        "environment_variables": {v: os.environ.get(v, "unset") for v in THREAD_VARIABLES},
    }


def unpin_blas_threads() -> None:
    """Restore the thread pools :func:`pin_blas_threads` limited (no-op if none)."""
    global _LIMITER
    if _LIMITER is not None:
        _LIMITER.restore_original_limits()
        _LIMITER = None


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``, else ``platform.processor()``)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as cpuinfo:
            for line in cpuinfo:
                key, sep, value = line.partition(":")
                if sep and key.strip() == "model name" and value.strip():
                    return value.strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _git(root: Path, *args: str) -> str:
    return subprocess.run(
        ["git", "-C", str(root), *args],
        capture_output=True,
        text=True,
        check=True,
        timeout=GIT_TIMEOUT,
    ).stdout.strip()


def _installed() -> str:
    from .. import __version__

    return f"none: installed package, tpqp {__version__}"


def _git_state() -> tuple[str, str]:
    """(commit, dirty) of the checkout holding this tpqp, or ("unknown", "unknown")."""
    package = Path(__file__).resolve().parent.parent  # .../tpqp
    root = package.parent
    try:
        # an installed tpqp inside some other repository is not a tpqp checkout
        if Path(_git(root, "rev-parse", "--show-toplevel")).resolve() != root:
            return _installed(), "unknown"
        commit = _git(root, "rev-parse", "HEAD")
    except subprocess.CalledProcessError:  # not inside any git work tree
        return _installed(), "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown", "unknown"
    try:
        dirty = "true" if _git(root, "status", "--porcelain", "--", package.name) else "false"
    except (OSError, subprocess.SubprocessError):
        dirty = "unknown"
    return commit, dirty


def _blas_threads() -> tuple[str, str]:
    pools = _thread_pools()
    if pools is None:
        return "threadpoolctl not installed", ""
    if not pools:
        return "none loaded", ""
    described = "; ".join(
        f"{pool.get('internal_api')} {pool.get('version')} ({pool.get('prefix')}): "
        f"{pool.get('num_threads')}"
        for pool in pools
    )
    counts = ",".join(str(c) for c in sorted({int(pool["num_threads"]) for pool in pools}))
    return described, counts


def environment() -> dict[str, str]:
    """The metadata of this run, a flat ``dict[str, str]`` (schema in the module docstring).

    Reads versions from the installed distributions without importing them;
    the thread pools are those loaded so far (call it after
    :func:`pin_blas_threads` and after the backends were built).
    """
    from .. import __version__

    commit, dirty = _git_state()
    blas, counts = _blas_threads()
    out = {
        "utc_date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "cpu_model": cpu_model(),
        "cpu_count": str(os.cpu_count() or "unknown"),
        "machine": platform.machine() or "unknown",
        "platform": platform.platform(),
        "python_version": platform.python_version(),
        "python_implementation": platform.python_implementation(),
        "tpqp_version": __version__,
        "git_commit": commit,
        "git_dirty": dirty,
        **{f"{dist}_version": dist_version(dist) for dist in DISTRIBUTIONS},
        "blas_threads": blas,
        "blas_num_threads": counts,
        **{variable.lower(): os.environ.get(variable, "unset") for variable in THREAD_VARIABLES},
    }
    return out
