"""Metrics of a closed-loop run, and the distance between two runs.

:func:`run_metrics` reduces a :class:`~tpqp.sim.SimulationResult` to the
numbers a comparison lines up (:class:`RunMetrics`):

- convergence: the first time from which every error of the scenario stays
  below its threshold to the end of the run (errors tied to an action count
  only once it runs), and the final errors;
- safety: per inequality task, its worst margin ``min(x - x_min, x_max - x)``
  over the run (negative: crossed) and how long it was crossed; the worst
  crossing of the scenario's safety tasks;
- velocity: max ``||ydot||`` (commanded), steps the plant saturated;
- continuity: the largest step-to-step change ``||ydot(t + dt) - ydot(t)||``
  overall, in windows around action switches (from ``window`` before the
  switch to ``window`` after its transition ends) and around activation
  transitions (a row switching on or off, ``activation`` leaving or reaching
  0, +/- ``window``);
- cost: solver failures, solve time median and p95, build time median.

:func:`plant_metrics` adds what a lagging plant and the coordination scheme
change (:class:`PlantMetrics`): how much the vehicle lags its command, the
tool-position error while it lags, and how the tool's motion splits between
the arm and the vehicle.

:func:`trajectory_distance` measures how far two runs' trajectories are
apart; :func:`tpqp.sim.compare` lines up the metrics of several backends.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import TpqpError
from ..solution import Status
from .scenarios import SAFETY_TOL, make_scenario

if TYPE_CHECKING:  # the record imports these metrics for SimulationResult.metrics()
    from .result import SimulationResult

__all__ = [
    "LAG_THRESHOLD",
    "PlantMetrics",
    "RunMetrics",
    "plant_metrics",
    "run_metrics",
    "trajectory_distance",
    "METRIC_COLUMNS",
]

#: half-width of the continuity windows around transitions [s]
WINDOW = 0.5
#: the vehicle lags when ``||v_cmd - v_m||`` exceeds this [m/s and rad/s together]
LAG_THRESHOLD = 0.02


@dataclass(frozen=True)
class RunMetrics:
    """Numbers of one run (see the module docstring for their definitions).

    Attributes:
        scenario, backend, seed: what ran.
        steps: control steps run; ``dt`` [s].
        converged: every error below its threshold from ``time_to_converge`` on.
        time_to_converge: [s], NaN when not converged.
        final_errors: per error, its value at the end.
        margins: per inequality task, its worst margin (negative: crossed).
        time_violated: per inequality task, the time [s] its margin was < 0.
        safety_violation: worst crossing of a safety task beyond its
            tolerance of :data:`tpqp.sim.scenarios.SAFETY_TOL` (0: none).
        max_speed: max ``||ydot||`` commanded.
        saturated_steps: steps whose command the plant scaled down.
        max_jump: largest ``||ydot(t + dt) - ydot(t)||``.
        max_jump_action: the same within the action-switch windows (NaN: none).
        max_jump_activation: the same within activation-transition windows (NaN: none).
        failures: steps whose solver failed; ``stopped``: the run stopped on one.
        solve_median, solve_p95: per-step solve time [s].
        build_median: per-step build time [s].
    """

    scenario: str
    backend: str
    seed: int
    steps: int
    dt: float
    converged: bool
    time_to_converge: float
    final_errors: dict[str, float]
    margins: dict[str, float]
    time_violated: dict[str, float]
    safety_violation: float
    max_speed: float
    saturated_steps: int
    max_jump: float
    max_jump_action: float
    max_jump_activation: float
    failures: int
    stopped: bool
    solve_median: float
    solve_p95: float
    build_median: float

    def as_row(self) -> dict[str, Any]:
        """One flat dict: nested dicts become ``error:<name>``, ``margin:<task>``, ..."""
        row: dict[str, Any] = {}
        for key, value in asdict(self).items():
            if isinstance(value, dict):
                prefix = {"final_errors": "error", "margins": "margin"}.get(key, "violated")
                row.update({f"{prefix}:{name}": v for name, v in value.items()})
            else:
                row[key] = value
        return row

    def summary(self) -> str:
        """A few lines for a terminal."""
        errors = ", ".join(f"{k} {v:.2e}" for k, v in self.final_errors.items())
        ttc = f"{self.time_to_converge:.2f} s" if self.converged else "not converged"
        return (
            f"{self.scenario} / {self.backend} (seed {self.seed}): {ttc}; final {errors}\n"
            f"  max |ydot| {self.max_speed:.3g}, max jump {self.max_jump:.3g} "
            f"(action {self.max_jump_action:.3g}, activation {self.max_jump_activation:.3g}), "
            f"safety violation {self.safety_violation:.3g}, failures {self.failures}, "
            f"solve {self.solve_median * 1e6:.0f} us (p95 {self.solve_p95 * 1e6:.0f} us)"
        )


#: the columns of :meth:`Comparison.table` that every scenario has
METRIC_COLUMNS = (
    "backend", "converged", "time_to_converge", "safety_violation", "max_speed",
    "saturated_steps", "max_jump", "max_jump_action", "max_jump_activation", "failures",
    "solve_median", "solve_p95", "build_median",
)  # fmt: skip


def _windows(t: NDArray[np.float64], spans: Iterable[tuple[float, float]]) -> NDArray[np.bool_]:
    mask = np.zeros(t.shape, dtype=bool)
    for start, end in spans:
        mask |= (t >= start - 1e-12) & (t <= end + 1e-12)
    return mask


def _settle_time(
    t: NDArray[np.float64], error: NDArray[np.float64], threshold: float, valid: NDArray
) -> float:
    """First time from which ``error < threshold`` on every valid sample to the end."""
    ok = (error < threshold) & valid
    if not ok[-1]:
        return math.nan
    bad = np.flatnonzero(~ok)
    first = 0 if bad.size == 0 else int(bad[-1]) + 1
    return float(t[first])


def run_metrics(result: SimulationResult, window: float = WINDOW) -> RunMetrics:
    """The :class:`RunMetrics` of one run.

    Args:
        result: the run.
        window: half-width [s] of the continuity windows around transitions.
    """
    info = result.scenario_info
    t = result.t
    states = t.shape[0]
    # convergence
    switch_times = {action: time for _, time, action in result.switches}
    settle = []
    final_errors = {}
    for name, series in result.errors.items():
        measure = info["errors"][name]
        final_errors[name] = float(series[-1])
        if measure.after_action is None:
            valid = np.ones(states, dtype=bool)
        elif measure.after_action in switch_times:
            valid = t >= switch_times[measure.after_action]
        else:
            valid = np.zeros(states, dtype=bool)
        settle.append(_settle_time(t, series, measure.threshold, valid))
    converged = bool(settle) and not any(math.isnan(s) for s in settle) and not result.stopped
    time_to_converge = max(settle) if converged else math.nan
    # margins of the inequality objectives
    margins: dict[str, float] = {}
    violated: dict[str, float] = {}
    safety_violation = 0.0
    for name, thresholds in info["inequalities"].items():
        x = result.values[name]
        margin = np.minimum(x - thresholds.minimum, thresholds.maximum - x).min(axis=1)
        margins[name] = float(margin.min())
        violated[name] = float((margin < 0.0).sum() * result.dt)
        if name in info["safety"]:
            tol = SAFETY_TOL.get(name, 0.0)
            safety_violation = max(safety_violation, -margins[name] - tol)
    # velocity and continuity
    ydot = result.ydot
    speeds = np.linalg.norm(ydot, axis=1)
    jumps = np.linalg.norm(np.diff(ydot, axis=0), axis=1) if ydot.shape[0] > 1 else np.zeros(0)
    jump_t = t[1 : 1 + jumps.shape[0]]
    duration = info["transition_duration"] or 0.0
    action_mask = _windows(
        jump_t, [(time - window, time + duration + window) for time in switch_times.values()]
    )
    activation_times: list[float] = []
    for series in result.activations.values():
        on = series > 0.0
        changed = (on[1:] != on[:-1]).any(axis=1)
        activation_times.extend(t[1:][changed].tolist())
    activation_mask = _windows(jump_t, [(s - window, s + window) for s in activation_times])

    def masked_max(mask: NDArray[np.bool_]) -> float:
        return float(jumps[mask].max()) if mask.any() else math.nan

    if result.saturated is not None:
        saturated = int(result.saturated.sum())
    else:
        saturated = (
            int((np.abs(result.applied - ydot).max(axis=1) > 1e-12).sum()) if ydot.size else 0
        )
    solved = np.array([s is Status.SOLVED for s in result.status], dtype=bool)
    solve_times = result.solve_time[solved] if solved.any() else result.solve_time
    return RunMetrics(
        scenario=result.scenario,
        backend=result.backend,
        seed=result.seed,
        steps=result.steps,
        dt=result.dt,
        converged=converged,
        time_to_converge=time_to_converge,
        final_errors=final_errors,
        margins=margins,
        time_violated=violated,
        safety_violation=float(max(safety_violation, 0.0)),
        max_speed=float(speeds.max()) if speeds.size else 0.0,
        saturated_steps=saturated,
        max_jump=float(jumps.max()) if jumps.size else 0.0,
        max_jump_action=masked_max(action_mask),
        max_jump_activation=masked_max(activation_mask),
        failures=result.failures,
        stopped=result.stopped,
        solve_median=float(np.median(solve_times)) if solve_times.size else math.nan,
        solve_p95=float(np.percentile(solve_times, 95)) if solve_times.size else math.nan,
        build_median=float(np.median(result.build_time)) if result.build_time.size else math.nan,
    )


@dataclass(frozen=True)
class PlantMetrics:
    """What the plant and the coordination scheme change in a run.

    Attributes:
        plant: the plant's name; ``coordination``: the scheme was used.
        vehicle_lag_max, vehicle_lag_mean: ``||v_cmd - v_m||`` per step, the
            vehicle command (the full solve's) against the measured vehicle
            velocity (current included) [m/s and rad/s together]; 0 on a
            fixed base.
        lagging_time: time [s] the lag exceeded :data:`LAG_THRESHOLD`.
        tool_error_lagging_mean, tool_error_lagging_max: the tool-position
            error [m] at the steps the vehicle lagged, counted only where the
            scenario counts it (after its action); NaN when it never lagged
            there or the scenario has no tool-position error. The lagging
            steps differ between runs: compare runs by ``tool_error_rms``.
        tool_error_rms: RMS of the tool-position error [m] where it counts
            (the same window in every run of a scenario).
        vehicle_share: the vehicle's share of the tool's motion,
            ``sum ||J_tv v|| / sum (||J_tq qdot|| + ||J_tv v||)`` over the
            applied velocities (0 on a fixed base; NaN when nothing moved).
    """

    plant: str
    coordination: bool
    vehicle_lag_max: float
    vehicle_lag_mean: float
    lagging_time: float
    tool_error_lagging_mean: float
    tool_error_lagging_max: float
    tool_error_rms: float
    vehicle_share: float

    def as_row(self) -> dict[str, Any]:
        """The fields as a flat dict."""
        return asdict(self)


def plant_metrics(result: SimulationResult, threshold: float = LAG_THRESHOLD) -> PlantMetrics:
    """The :class:`PlantMetrics` of one run (``threshold``: see :data:`LAG_THRESHOLD`)."""
    steps = result.steps
    n = result.ydot.shape[1] if result.ydot.ndim == 2 else 0
    has_vehicle = result.vehicle is not None and n >= 6
    if has_vehicle and steps:
        command = result.full_ydot if result.full_ydot is not None else result.ydot
        lag = np.linalg.norm(command[:, n - 6 :] - result.applied[:, n - 6 :], axis=1)
    else:
        lag = np.zeros(steps)
    lagging = lag > threshold
    info = result.scenario_info
    t = result.t[:steps]
    series = result.errors.get("tool position")
    if series is not None and steps:
        measure = info["errors"]["tool position"]
        switch_times = {action: time for _, time, action in result.switches}
        if measure.after_action is None:
            valid = np.ones(steps, dtype=bool)
        elif measure.after_action in switch_times:
            valid = t >= switch_times[measure.after_action]
        else:
            valid = np.zeros(steps, dtype=bool)
        error = series[:steps]
        during = error[lagging & valid]
        lag_mean = float(during.mean()) if during.size else math.nan
        lag_max = float(during.max()) if during.size else math.nan
        rms = float(np.sqrt(np.mean(error[valid] ** 2))) if valid.any() else math.nan
    else:
        lag_mean = lag_max = rms = math.nan
    split = result.tool_split if result.tool_split is not None else np.zeros((steps, 2))
    total = float(split.sum())
    share = float(split[:, 1].sum() / total) if total > 0.0 else math.nan
    return PlantMetrics(
        plant=str(result.plant.get("plant", "ideal")),
        coordination=bool(result.coordination),
        vehicle_lag_max=float(lag.max()) if lag.size else 0.0,
        vehicle_lag_mean=float(lag.mean()) if lag.size else 0.0,
        lagging_time=float(lagging.sum() * result.dt),
        tool_error_lagging_mean=lag_mean,
        tool_error_lagging_max=lag_max,
        tool_error_rms=rms,
        vehicle_share=share,
    )


def trajectory_distance(a: SimulationResult, b: SimulationResult) -> dict[str, float]:
    """How far two runs of the same scenario are apart, over their common steps.

    Returns:
        ``joint``: max over time of ``||pin.difference(c_a, c_b)||`` (arm
        joints and vehicle pose, in the tangent space); ``tool``: max
        distance between the tool positions [m]; ``final_tool``: the distance
        at the last common state [m]; ``final_tool_orientation``: angle
        between the final tool orientations [rad].

    Raises:
        TpqpError: runs of different scenarios or seeds.
    """
    if (a.scenario, a.seed) != (b.scenario, b.seed):
        raise TpqpError(
            f"trajectory_distance compares runs of one scenario and seed, got "
            f"{a.scenario!r} seed {a.seed} and {b.scenario!r} seed {b.seed}"
        )
    import pinocchio as pin  # the robot extra: a run's record exists only with it

    model = make_scenario(a.scenario, a.seed).robot.model
    k = min(a.t.shape[0], b.t.shape[0])
    joint = max(
        float(np.linalg.norm(pin.difference(model, a.configuration[i], b.configuration[i])))
        for i in range(k)
    )
    tool = np.linalg.norm(a.tool_position[:k] - b.tool_position[:k], axis=1)
    Ra, Rb = a.tool_rotation[k - 1], b.tool_rotation[k - 1]
    return {
        "joint": joint,
        "tool": float(tool.max()),
        "final_tool": float(tool[-1]),
        "final_tool_orientation": float(np.linalg.norm(pin.log3(Ra.T @ Rb))),
    }
