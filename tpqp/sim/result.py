"""The record of one closed-loop run: :class:`SimulationResult`.

:func:`tpqp.sim.simulate` fills it; :mod:`tpqp.sim.metrics` reads it. It
holds NumPy arrays and exports a tidy (long-format) table.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..solution import Status
from .metrics import RunMetrics, run_metrics

__all__ = ["InequalityInfo", "SimulationResult"]


@dataclass(frozen=True)
class InequalityInfo:
    """Thresholds of an inequality task, to measure its margins afterwards."""

    minimum: NDArray[np.float64]
    maximum: NDArray[np.float64]


@dataclass
class SimulationResult:
    """The record of one closed-loop run; ``N`` is the number of steps run.

    Attributes:
        scenario: scenario name.
        backend: the backend's name.
        seed: the scenario's seed.
        dt: control period [s].
        t: times of the recorded states [s], shape (N + 1,): ``t[k]`` is the
            state step ``k`` solved at, ``t[N]`` the final state (a run
            stopped by a failure ends at the failed step's state: N states).
        configuration: Pinocchio configurations, shape (N + 1, nq).
        ydot: commanded velocities (the backend's answer), shape (N, n)
            (zero on a failed step).
        applied: velocities applied to the plant (``ydot`` scaled down to
            the velocity limits when ``saturate``), shape (N, n).
        status: per step, the solver's :class:`tpqp.Status`.
        solve_time: per-step solve time [s] (the backend's own timer), shape (N,).
        step_time: per-step wall time of the ``solve`` call [s], shape (N,).
        build_time: per-step time to build the levels from the tasks [s], shape (N,).
        level_names: names of the levels, highest priority first.
        violations: per step and level, the bound violation of ``J ydot``, shape (N, L).
        residuals: per step and level, ``||A (xdot - J ydot)||``, shape (N, L).
        values: per task, its value at every recorded state, shape (N + 1, m).
        activations: per task, its row activations at every state (transition
            included), shape (N + 1, m).
        errors: per scenario error (tool position, ...), shape (N + 1,).
        tool_position: tool origin in the world, shape (N + 1, 3).
        tool_rotation: tool orientation, shape (N + 1, 3, 3).
        vehicle: vehicle pose ``eta``, shape (N + 1, 6), or None (fixed base).
        switches: ``(step, t, action)`` of every action switch.
        stopped: the run stopped early on a solver failure.
        messages: the failures' messages, ``(step, text)``.
        scenario_info: what the metrics read from the scenario (thresholds,
            safety task names, inequality thresholds, transition duration).
        plant: the plant's parameters (:meth:`tpqp.sim.Plant.describe`).
        coordination: the run used the arm-vehicle coordination scheme.
        full_ydot: with coordination, the first (full-stack) solve's answer,
            shape (N, n) (``ydot`` holds its vehicle part and the arm solve's
            ``qdot``); without, None.
        saturated: per step, the command was scaled down to the velocity
            limits, shape (N,).
        tool_split: per step, the norm of the tool's linear velocity due to
            the applied arm joint velocities and to the applied vehicle
            velocity, ``(||J_tq qdot||, ||J_tv v||)`` [m/s], shape (N, 2)
            (zeros on a fixed base).
    """

    scenario: str
    backend: str
    seed: int
    dt: float
    t: NDArray[np.float64]
    configuration: NDArray[np.float64]
    ydot: NDArray[np.float64]
    applied: NDArray[np.float64]
    status: list[Status]
    solve_time: NDArray[np.float64]
    step_time: NDArray[np.float64]
    build_time: NDArray[np.float64]
    level_names: list[str]
    violations: NDArray[np.float64]
    residuals: NDArray[np.float64]
    values: dict[str, NDArray[np.float64]]
    activations: dict[str, NDArray[np.float64]]
    errors: dict[str, NDArray[np.float64]]
    tool_position: NDArray[np.float64]
    tool_rotation: NDArray[np.float64]
    vehicle: NDArray[np.float64] | None
    switches: list[tuple[int, float, str]]
    stopped: bool
    messages: list[tuple[int, str]]
    scenario_info: dict[str, Any] = field(repr=False)
    plant: dict[str, Any] = field(default_factory=lambda: {"plant": "ideal"})
    coordination: bool = False
    full_ydot: NDArray[np.float64] | None = None
    saturated: NDArray[np.bool_] | None = None
    tool_split: NDArray[np.float64] | None = None

    @property
    def steps(self) -> int:
        """Number of control steps run."""
        return int(self.ydot.shape[0])

    @property
    def failures(self) -> int:
        """Number of steps whose solver did not return a usable answer."""
        return sum(s is not Status.SOLVED for s in self.status)

    def metrics(self, **kwargs: Any) -> RunMetrics:
        """The run's :class:`tpqp.sim.RunMetrics` (see :func:`tpqp.sim.run_metrics`)."""
        return run_metrics(self, **kwargs)

    def to_records(self) -> list[dict[str, Any]]:
        """Tidy long-format table: one row per (step, series, index).

        Columns: ``step, t, series, index, value``. Series: ``ydot``, ``applied``,
        ``configuration``, ``value:<task>``, ``activation:<task>``,
        ``error:<name>``, ``violation`` and ``residual`` (index = level),
        ``solve_time``, ``build_time``, ``step_time``, ``solved`` (1 or 0).
        Per-step series have ``N`` rows, per-state series ``N + 1``.
        """
        rows: list[dict[str, Any]] = []

        def add(series: str, array: NDArray[np.float64], states: bool) -> None:
            data = np.asarray(array, dtype=float)
            if data.ndim == 1:
                data = data[:, None]
            for k in range(data.shape[0]):
                for i in range(data.shape[1]):
                    rows.append(
                        {"step": k, "t": float(self.t[k]), "series": series, "index": i,
                         "value": float(data[k, i])}
                    )  # fmt: skip

        add("ydot", self.ydot, False)
        add("applied", self.applied, False)
        add("configuration", self.configuration, True)
        for name, values in self.values.items():
            add(f"value:{name}", values, True)
        for name, values in self.activations.items():
            add(f"activation:{name}", values, True)
        for name, values in self.errors.items():
            add(f"error:{name}", values, True)
        add("violation", self.violations, False)
        add("residual", self.residuals, False)
        add("solve_time", self.solve_time, False)
        add("build_time", self.build_time, False)
        add("step_time", self.step_time, False)
        add("solved", np.array([s is Status.SOLVED for s in self.status], dtype=float), False)
        return rows

    def write_csv(self, path: str | Path) -> Path:
        """Write :meth:`to_records` to ``path`` (CSV with a header); return the path."""
        path = Path(path)
        with path.open("w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=["step", "t", "series", "index", "value"])
            writer.writeheader()
            writer.writerows(self.to_records())
        return path

    def __repr__(self) -> str:
        return (
            f"SimulationResult({self.scenario!r}, {self.backend!r}, seed={self.seed}, "
            f"{self.steps} steps, {self.failures} failures{', stopped' if self.stopped else ''})"
        )
