"""The backend registry, the backend base class and the reusable solver.

Each backend lives in its own module (``tp_.py``, ``icat_.py``, ...) and
registers a :class:`BackendSpec`. A spec names the Python modules it needs;
a backend whose modules are not installed stays listed as *missing* with the
pip extra that brings it, so an unknown or unavailable name gets a helpful
:class:`~tpqp.BackendNotFound`. Availability is checked with
``importlib.util.find_spec``: registering never imports an optional solver,
which keeps ``import tpqp`` light.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .._util import module_available
from ..exceptions import BackendNotFound, ProblemError, SolverFailed, TpqpError
from ..level import Level, StackedRows, as_hierarchy, stacked_source, validate_hierarchy
from ..profiles import Profile, get_profile
from ..solution import Solution, Status, all_finite

__all__ = [
    "Backend",
    "BackendSpec",
    "check_profile",
    "register_backend",
    "unregister_backend",
    "available_backends",
    "missing_backends",
    "get_spec",
    "Solver",
    "solve",
]


class Backend:
    """Base class of every backend.

    Subclasses declare their options and defaults in :attr:`defaults` and
    implement :meth:`solve`. Options are checked once, at construction: an
    unknown option or a bad value raises :class:`~tpqp.ProblemError`.

    A backend instance may keep state between calls (factorizations, solver
    objects, warm starts); :class:`Solver` holds one instance per solver.
    """

    defaults: ClassVar[dict[str, Any]] = {}

    def __init__(self, name: str, **options: Any) -> None:
        self.name = name
        unknown = sorted(set(options) - set(self.defaults))
        if unknown:
            valid = ", ".join(sorted(self.defaults)) or "none"
            raise ProblemError(
                f"backend {name!r}: unknown option(s) {', '.join(map(repr, unknown))}; "
                f"valid options: {valid}"
            )
        self.options: dict[str, Any] = {**self.defaults, **options}
        self.check_options()

    def check_options(self) -> None:
        """Validate ``self.options``; raise :class:`ProblemError` on a bad value."""

    def choice(self, option: str, allowed: Sequence[str]) -> str:
        """Return option ``option``, checking it is one of ``allowed``."""
        value = self.options[option]
        if value not in allowed:
            raise ProblemError(
                f"backend {self.name!r}: option {option}={value!r} is not one of "
                f"{', '.join(map(repr, allowed))}"
            )
        return str(value)

    def flag(self, option: str) -> bool:
        """Return option ``option``, checking it is a bool (``"no"`` or ``1`` is refused)."""
        value = self.options[option]
        if not isinstance(value, (bool, np.bool_)):
            raise ProblemError(
                f"backend {self.name!r}: option {option}={value!r} must be True or False"
            )
        return bool(value)

    def profile_option(self) -> Profile:
        """Option ``profile`` as a :class:`~tpqp.profiles.Profile` (its name recorded)."""
        profile = get_profile(self.options["profile"])
        check_profile(profile, f"backend {self.name!r}")
        self.options["profile"] = profile.name
        return profile

    def number(self, option: str, *, minimum: float = 0.0, strict: bool = False) -> float:
        """Return option ``option`` as a finite float ``>= minimum`` (``>`` if strict)."""
        value = self.options[option]
        try:
            number = float(value)
        except (TypeError, ValueError):
            number = float("nan")
        ok = np.isfinite(number) and (number > minimum if strict else number >= minimum)
        if not ok:
            sign = ">" if strict else ">="
            raise ProblemError(
                f"backend {self.name!r}: option {option}={value!r} must be a finite number "
                f"{sign} {minimum:g}"
            )
        return number

    def solve(self, levels: Sequence[Level], n: int) -> Solution:
        """Solve a validated hierarchy of ``n`` variables."""
        raise NotImplementedError

    def _solve_stacked(self, levels: Sequence[Level], stack: StackedRows) -> Solution:
        """:meth:`solve` for the levels of one split, all of them in order.

        :class:`Solver` calls this when :func:`~tpqp.level.stacked_source`
        found ``stack``, the stacked rows ``levels`` are views of (which is
        also their validation: one split's levels share one ``n``). A backend
        that reads the stacked rows directly overrides it; by default, this
        is ``solve(levels, stack.n)``.
        """
        return self.solve(levels, stack.n)


def check_profile(profile: Profile, owner: str) -> None:
    """Refuse a :class:`~tpqp.profiles.Profile` whose numbers cannot be used.

    ``tol``, ``certify_tol`` and ``time_limit`` must be finite numbers > 0
    (a NaN tolerance compares False everywhere and would accept anything; a
    negative one would never be met), ``max_iter`` an int >= 1.

    Raises:
        ProblemError: naming the owner, the profile and the field.
    """
    for field in ("tol", "certify_tol", "time_limit"):
        value = getattr(profile, field)
        ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
            value, (bool, np.bool_)
        )
        if not (ok and math.isfinite(value) and value > 0):
            raise ProblemError(
                f"{owner}: profile {profile.name!r} has {field}={value!r}; "
                "expected a finite number > 0"
            )
    max_iter = profile.max_iter
    if (
        not isinstance(max_iter, (int, np.integer))
        or isinstance(max_iter, (bool, np.bool_))
        or max_iter < 1
    ):
        raise ProblemError(
            f"{owner}: profile {profile.name!r} has max_iter={max_iter!r}; expected an int >= 1"
        )


@dataclass(frozen=True)
class BackendSpec:
    """How to build a backend.

    Attributes:
        name: registry key, e.g. ``"icat"`` or ``"hqp-osqp"``.
        factory: backend class, called as ``factory(name, **fixed, **options)``.
        description: one line for listings.
        requires: importable modules the backend needs.
        extra: the pip extra of tpqp that installs them.
        fixed: options the registry entry fixes (e.g. the QP solver).
    """

    name: str
    factory: Callable[..., Backend]
    description: str
    requires: tuple[str, ...] = ()
    extra: str | None = None
    fixed: tuple[tuple[str, Any], ...] = ()

    @property
    def available(self) -> bool:
        """All required modules are importable."""
        return all(module_available(module) for module in self.requires)

    def create(self, **options: Any) -> Backend:
        """Instantiate the backend with ``options`` on top of the fixed ones.

        Raises:
            ProblemError: a clash with a fixed option, or any error the
                backend raises on its options (a non-tpqp exception, e.g. a
                ``TypeError`` on ``solver=5``, becomes a ProblemError naming
                the backend and the options).
        """
        clash = sorted(set(options) & {key for key, _ in self.fixed})
        if clash:
            raise ProblemError(
                f"backend {self.name!r} fixes option(s) {', '.join(clash)}; "
                "use the generic backend to choose them"
            )
        try:
            return self.factory(self.name, **dict(self.fixed), **options)
        except TpqpError:
            raise
        except Exception as error:  # only tpqp exceptions leave tpqp
            given = ", ".join(f"{key}={value!r}" for key, value in options.items()) or "none"
            raise ProblemError(
                f"backend {self.name!r}: bad option value(s) ({given}): "
                f"{type(error).__name__}: {error}"
            ) from error


_REGISTRY: dict[str, BackendSpec] = {}
_SOLVED = Status.SOLVED  # a module global: Solver.solve reads it at every call
_clock = time.perf_counter


def register_backend(spec: BackendSpec) -> BackendSpec:
    """Add a backend to the registry; return ``spec``.

    A later spec of the same name replaces the earlier one (built-ins
    included). Registering imports nothing: the spec's ``requires`` are
    looked up, not imported, and an uninstalled backend is listed by
    :func:`missing_backends`. Example::

        class Zero(tpqp.Backend):
            def solve(self, levels, n):
                return tpqp.Solution(ydot=np.zeros(n), backend=self.name)

        tpqp.register_backend(tpqp.BackendSpec("zero", Zero, "always zero"))
        tpqp.solve(levels, "zero")
        tpqp.unregister_backend("zero")

    Raises:
        TpqpError: ``spec`` is not a :class:`BackendSpec`.
    """
    if not isinstance(spec, BackendSpec):
        raise TpqpError(f"register_backend takes a BackendSpec, got {type(spec).__name__}")
    _REGISTRY[spec.name] = spec
    return spec


def unregister_backend(name: str) -> BackendSpec:
    """Remove the backend ``name`` from the registry; return its spec.

    Solvers already built keep working; new ones can no longer be created.

    Raises:
        BackendNotFound: no backend of that name is registered.
    """
    try:
        return _REGISTRY.pop(name)
    except KeyError:
        known = ", ".join(_REGISTRY)
        raise BackendNotFound(f"unknown backend {name!r}; registered: {known}") from None


def available_backends() -> list[str]:
    """Names of the backends whose dependencies are installed, in registry order."""
    return [name for name, spec in _REGISTRY.items() if spec.available]


def missing_backends() -> dict[str, str | None]:
    """Registered backends that are not installed, with the extra that installs them."""
    return {name: spec.extra for name, spec in _REGISTRY.items() if not spec.available}


def get_spec(name: str) -> BackendSpec:
    """The spec of an available backend.

    Raises:
        BackendNotFound: the name is unknown, or its solver is not installed;
            the message lists the installed backends and the extra to install.
    """
    spec = _REGISTRY.get(name)
    installed = ", ".join(available_backends())
    if spec is None:
        raise BackendNotFound(f"unknown backend {name!r}; installed backends: {installed}")
    if not spec.available:
        missing = ", ".join(m for m in spec.requires if not module_available(m))
        raise BackendNotFound(
            f"backend {name!r} needs {missing}, which is not installed: "
            f"pip install 'tpqp[{spec.extra}]'; installed backends: {installed}"
        )
    return spec


class Solver:
    """A backend instance that persists between control steps.

    Reuses what the backend keeps between calls (solver objects,
    factorizations, warm starts). ``tpqp.solve(levels, backend, **options)``
    is ``Solver(backend, **options).solve(levels)``.

    Args:
        backend: registry name, see :func:`available_backends`.
        on_failure: ``"raise"`` (default) raises :class:`~tpqp.SolverFailed`
            when the solve did not succeed; ``"return"`` returns the failed
            :class:`~tpqp.Solution`, whose ``ok`` is False.
        **options: the backend's options.

    Raises:
        BackendNotFound: unknown or uninstalled backend.
        ProblemError: unknown option or bad option value.
    """

    def __init__(self, backend: str = "icat", *, on_failure: str = "raise", **options: Any):
        if on_failure not in ("raise", "return"):
            raise ProblemError(f"on_failure must be 'raise' or 'return', got {on_failure!r}")
        self.on_failure = on_failure
        self.spec = get_spec(backend)
        self.backend = self.spec.create(**options)

    @property
    def name(self) -> str:
        """The backend's registry name."""
        return self.spec.name

    def solve(self, levels: Sequence[Level]) -> Solution:
        """Solve one hierarchy, highest priority first.

        Raises:
            ProblemError: the hierarchy is malformed.
            SolverFailed: the solve failed and ``on_failure="raise"``.
        """
        if type(levels) is not list and type(levels) is not tuple:
            levels, n = as_hierarchy(levels)  # a generator is read once, into a list
            stack = None
        else:
            # one split's levels, in order, are a valid hierarchy: no second loop over them
            stack = stacked_source(levels)
            n = validate_hierarchy(levels) if stack is None else stack.n
        start = _clock()
        if stack is None:
            solution = self.backend.solve(levels, n)
        else:
            solution = self.backend._solve_stacked(levels, stack)
        solution.solve_time = _clock() - start
        solution._levels = levels
        if solution.status is _SOLVED:
            if solution._finite or all_finite(solution.ydot):
                return solution
            solution.status = Status.NON_FINITE
        if self.on_failure == "raise":
            where = "" if solution.failed_level is None else f" at level {solution.failed_level}"
            by = f" ({solution.solver}: {solution.native_status})" if solution.solver else ""
            raise SolverFailed(
                f"backend {self.name!r} failed{where}{by}: {solution.status.value}",
                level=solution.failed_level,
                solver=solution.solver,
                status=solution.native_status,
                solution=solution,
            )
        return solution


def solve(
    levels: Sequence[Level], backend: str = "icat", *, on_failure: str = "raise", **options: Any
) -> Solution:
    """Solve a hierarchy with one backend.

    Args:
        levels: the levels, highest priority first.
        backend: registry name, see :func:`available_backends`.
        on_failure: ``"raise"`` or ``"return"``, see :class:`Solver`.
        **options: the backend's options.

    Returns:
        The :class:`~tpqp.Solution`.
    """
    return Solver(backend, on_failure=on_failure, **options).solve(levels)
