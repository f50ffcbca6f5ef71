"""The built-in demo hierarchy: a vehicle-arm-like stack of 13 variables.

Five levels as a UVMS controller would stack them (7 arm joints + 6 vehicle
velocities), with random but seeded Jacobians:

0. joint limits: 2 inequality rows, partly activated (safety);
1. horizontal attitude: 2 inequality rows, partly activated (prerequisite);
2. tool pose: 6 equality rows (action-defining);
3. vehicle alignment: 1 inequality row, partly activated (optional);
4. minimum velocity: ``J = I, xdot = 0`` (13 rows).

Inequality rows carry a velocity-damper lower bound (``J ydot >= xdot``,
``upper = +inf``) for the QP backends and their activation for the analytic
ones.
"""

from __future__ import annotations

import numpy as np

from .level import Level, minimum_velocity_level

__all__ = ["demo_hierarchy", "DEMO_N"]

DEMO_N = 13


def demo_hierarchy(seed: int = 0) -> list[Level]:
    """Return the demo hierarchy (13 variables, 5 levels) for ``seed``."""
    rng = np.random.default_rng(seed)
    n = DEMO_N

    def inequality(m: int, name: str, activation: list[float]) -> Level:
        J = rng.standard_normal((m, n))
        xdot = rng.uniform(0.05, 0.3, m)
        return Level(
            J, xdot, activation=activation, lower=xdot, upper=np.full(m, np.inf), name=name
        )

    joint_limits = np.zeros((2, n))
    joint_limits[0, 1] = 1.0  # shoulder joint near its limit
    joint_limits[1, 3] = -1.0  # elbow near its other limit
    levels = [
        Level(
            joint_limits,
            [0.2, 0.1],
            activation=[1.0, 0.4],
            lower=[0.2, 0.1],
            upper=[np.inf, np.inf],
            name="joint limits",
        ),
        inequality(2, "horizontal attitude", [0.7, 0.3]),
        Level(rng.standard_normal((6, n)), rng.uniform(-0.5, 0.5, 6), name="tool pose"),
        inequality(1, "vehicle alignment", [0.5]),
        minimum_velocity_level(n),
    ]
    return levels
