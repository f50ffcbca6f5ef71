"""Runs of one scenario with several backends, their metrics lined up.

:func:`compare` runs one scenario with several backends (the same seed, so
the same start and goals) and returns a :class:`Comparison`, whose table and
Markdown rendering put the backends' :class:`~tpqp.sim.RunMetrics` side by side.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from ..exceptions import TpqpError
from .metrics import WINDOW, RunMetrics, plant_metrics, run_metrics, trajectory_distance
from .result import SimulationResult
from .simulation import simulate

__all__ = ["Comparison", "compare"]


@dataclass
class Comparison:
    """Runs of one scenario with several backends, and their metrics.

    Attributes:
        scenario, seed: what ran.
        results: per backend, its :class:`~tpqp.sim.SimulationResult`.
        metrics: per backend, its :class:`~tpqp.sim.RunMetrics`.
    """

    scenario: str
    seed: int
    results: dict[str, SimulationResult] = field(repr=False)
    metrics: dict[str, RunMetrics]

    def table(self) -> list[dict[str, Any]]:
        """One flat row per backend (:meth:`RunMetrics.as_row`).

        Runs on a non-ideal plant or with coordination also carry their
        :class:`~tpqp.sim.PlantMetrics` fields.
        """
        rows = []
        for backend, m in self.metrics.items():
            row = m.as_row()
            result = self.results[backend]
            if result.coordination or result.plant.get("plant", "ideal") != "ideal":
                row.update(plant_metrics(result).as_row())
            rows.append(row)
        return rows

    def distance(self, a: str, b: str) -> dict[str, float]:
        """:func:`~tpqp.sim.trajectory_distance` of two of the backends' runs."""
        return trajectory_distance(self.results[a], self.results[b])

    def format(self) -> str:
        """The metrics as a Markdown table (times in ms and us, NaN as "-")."""
        head = (
            "| backend | converged [s] | final errors | safety viol. | max speed | "
            "max jump | jump @ action | jump @ activation | failures | solve median "
            "[us] | solve p95 [us] |"
        )
        lines = [head, _rule(head)]
        for m in self.metrics.values():
            errors = ", ".join(f"{v:.1e}" for v in m.final_errors.values())
            ttc = f"{m.time_to_converge:.2f}" if m.converged else "no"
            lines.append(
                f"| {m.backend} | {ttc} | {errors} | {m.safety_violation:.2g} | "
                f"{m.max_speed:.3g} | {m.max_jump:.3g} | {_num(m.max_jump_action)} | "
                f"{_num(m.max_jump_activation)} | {m.failures} | "
                f"{m.solve_median * 1e6:.0f} | {m.solve_p95 * 1e6:.0f} |"
            )
        return "\n".join(lines)


def _num(value: float) -> str:
    return "-" if math.isnan(value) else f"{value:.3g}"


def _rule(head: str) -> str:
    return "|" + "---|" * (head.count("|") - 1)


def compare(
    scenario: str,
    backends: Sequence[str],
    *,
    seed: int = 0,
    steps: int | None = None,
    on_failure: str = "continue",
    options: Mapping[str, Mapping[str, Any]] | None = None,
    window: float = WINDOW,
    plant: Any = None,
    coordination: bool = False,
) -> Comparison:
    """Run ``scenario`` (fresh, same seed) with every backend and compute the metrics.

    Args:
        scenario: a scenario name.
        backends: backend names.
        seed: the scenario's seed.
        steps: number of steps (default the horizon).
        on_failure: ``"continue"`` (default: a failing step holds the robot
            and is counted) or ``"stop"``.
        options: per backend, its options.
        window: continuity window half-width [s].
        plant: the plant of every run (a name; None: the scenario's own).
        coordination: every run uses the arm-vehicle coordination scheme.
    """
    if isinstance(backends, str):
        backends = [backends]
    if len(set(backends)) != len(backends):
        raise TpqpError(f"compare: backend listed twice in {list(backends)}")
    options = dict(options or {})
    results: dict[str, SimulationResult] = {}
    for backend in backends:
        results[backend] = simulate(
            scenario, backend, seed=seed, steps=steps, on_failure=on_failure, plant=plant,
            coordination=coordination, **dict(options.get(backend, {})),
        )  # fmt: skip
    metrics = {name: run_metrics(r, window) for name, r in results.items()}
    return Comparison(scenario, seed, results, metrics)
