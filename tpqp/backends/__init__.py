"""Backends: one module per backend, one registry.

Importing this package registers the built-in backends. Optional solvers
are never imported here: a backend checks for its modules with
``importlib.util.find_spec`` and imports them when it is first built.
"""

from . import daqp_hier_, hqp_, icat_, tp_, weighted_  # noqa: F401  (register built-ins)
from .registry import (
    Backend,
    BackendSpec,
    Solver,
    available_backends,
    get_spec,
    missing_backends,
    register_backend,
    solve,
    unregister_backend,
)

__all__ = [
    "Backend",
    "BackendSpec",
    "Solver",
    "available_backends",
    "get_spec",
    "missing_backends",
    "register_backend",
    "solve",
    "unregister_backend",
]
