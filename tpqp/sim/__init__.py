"""Vehicle-arm scenarios, closed-loop simulation and comparison metrics.

Needs the ``robot`` extra (Pinocchio). Typical use::

    from tpqp import sim
    result = sim.simulate("uvms-reach", "icat", seed=0)
    print(result.metrics().summary())
    table = sim.compare("uvms-navigate-grasp", ["tp", "icat", "hqp-daqp"])
    print(table.format())
    lagging = sim.simulate("uvms-navigate-grasp", "icat", plant="vehicle-lag", coordination=True)
    print(sim.plant_metrics(lagging))
"""

from __future__ import annotations

from .comparison import Comparison, compare
from .coordination import arm_levels
from .metrics import (
    METRIC_COLUMNS,
    PlantMetrics,
    RunMetrics,
    plant_metrics,
    run_metrics,
    trajectory_distance,
)
from .plant import PLANTS, IdealPlant, Plant, VehicleLagPlant, make_plant
from .result import SimulationResult
from .scenarios import (
    ActionSwitch,
    ErrorMeasure,
    Scenario,
    ScenarioNotFound,
    available_scenarios,
    describe_scenarios,
    make_scenario,
    scenario_names,
)
from .simulation import ON_FAILURE, Run, simulate, velocity_limits

__all__ = [
    "METRIC_COLUMNS",
    "PLANTS",
    "IdealPlant",
    "Plant",
    "PlantMetrics",
    "VehicleLagPlant",
    "arm_levels",
    "make_plant",
    "plant_metrics",
    "ActionSwitch",
    "Comparison",
    "Run",
    "RunMetrics",
    "compare",
    "run_metrics",
    "trajectory_distance",
    "ErrorMeasure",
    "ON_FAILURE",
    "Scenario",
    "ScenarioNotFound",
    "SimulationResult",
    "available_scenarios",
    "describe_scenarios",
    "make_scenario",
    "scenario_names",
    "simulate",
    "velocity_limits",
]
