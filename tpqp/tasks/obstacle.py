"""Obstacle avoidance between spheres on the robot and spherical obstacles [I, safety]."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._util import check_vector
from .exceptions import TaskError
from .geometry import so3
from .robot import Robot
from .task import Category, InequalityTask

__all__ = ["Obstacle", "BodySphere", "ObstacleAvoidanceTask"]


@dataclass(frozen=True)
class Obstacle:
    """A spherical obstacle fixed in the world.

    Attributes:
        center: centre, world [m], shape (3,).
        radius: radius [m], >= 0.
    """

    center: tuple[float, float, float]
    radius: float


@dataclass(frozen=True)
class BodySphere:
    """A sphere attached to a robot frame.

    Attributes:
        frame: frame name.
        radius: radius [m], >= 0.
        offset: centre in the frame's coordinates [m], shape (3,).
    """

    frame: str
    radius: float
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _radius(value: Any, owner: str, what: str) -> float:
    radius = float(check_vector([value], what, owner, 1, error=TaskError)[0])
    if radius < 0.0:
        raise TaskError(f"{owner}: {what} must be >= 0, got {value!r}")
    return radius


class ObstacleAvoidanceTask(InequalityTask):
    """Distance between robot spheres and obstacles ``>= minimum`` [I, safety].

    One row per (body sphere, obstacle) pair, body-major:
    ``x = ||p - c|| - r_body - r_obstacle`` (surface-to-surface distance [m]),
    with ``p = p_f + wRf offset`` the sphere centre. For a point of the rigid
    body ``v_P = v_f + omega x (wRf offset)`` (the velocity of a point fixed
    to a rigid body), hence ``J = n^T (J_v - [wRf offset x] J_omega)`` with
    ``n = (p - c) / ||p - c||``.

    Args:
        obstacles: :class:`Obstacle` or ``(center, radius)`` pairs.
        bodies: :class:`BodySphere` or ``(frame, radius[, offset])``; default
            a 0.1 m sphere on the tool frame.
        minimum: minimum distance [m].
        band: activation band [m].
        **kwargs: ``gain``, ``max_rate`` [m/s], ``category``, ``name``.

    Raises:
        TaskError: no obstacle, bad centre or radius, ``band <= 0``; at
            evaluation, a sphere centre on an obstacle centre.
    """

    default_category = Category.SAFETY
    default_name = "obstacle avoidance"

    def __init__(
        self,
        obstacles: Sequence[Obstacle | tuple[ArrayLike, float]],
        bodies: Sequence[BodySphere | tuple[Any, ...]] | None = None,
        minimum: float = 0.2,
        band: float = 0.3,
        **kwargs: Any,
    ) -> None:
        super().__init__(minimum=minimum, band=band, **kwargs)
        owner = self._label()
        if len(obstacles) == 0:
            raise TaskError(f"{owner}: give at least one obstacle")
        centers, radii = [], []
        for k, obstacle in enumerate(obstacles):
            center, radius = (
                (obstacle.center, obstacle.radius) if isinstance(obstacle, Obstacle) else obstacle
            )
            centers.append(check_vector(center, f"obstacle {k} center", owner, 3, error=TaskError))
            radii.append(_radius(radius, owner, f"obstacle {k} radius"))
        self.obstacle_centers = np.array(centers)
        self.obstacle_radii = np.array(radii)
        self.bodies: list[BodySphere] = []
        for k, body in enumerate(bodies if bodies is not None else [(None, 0.1)]):
            if not isinstance(body, BodySphere):
                body = BodySphere(*body)
            offset = check_vector(body.offset, f"body {k} offset", owner, 3, error=TaskError)
            radius = _radius(body.radius, owner, f"body {k} radius")
            self.bodies.append(BodySphere(body.frame, radius, tuple(offset)))

    def _bind(self, robot: Robot) -> None:
        self._fids = [
            robot.frame_id(body.frame if body.frame is not None else robot.tool_frame)
            for body in self.bodies
        ]
        self._offsets = [np.array(body.offset) for body in self.bodies]
        self._body_radii = np.array([body.radius for body in self.bodies])
        self._check_rows(len(self.bodies) * len(self.obstacle_radii))

    def _evaluate(self, robot: Robot) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        skew = so3().skew
        xs, rows = [], []
        for fid, offset, radius in zip(self._fids, self._offsets, self._body_radii, strict=True):
            R, p_f = robot.frame_pose(fid)
            J6 = robot.frame_jacobian(fid)
            r = R @ offset
            J_point = J6[:3] - skew(r) @ J6[3:]
            d = (p_f + r) - self.obstacle_centers  # (k, 3)
            dist = np.linalg.norm(d, axis=1)
            if (dist < 1e-12).any():
                raise TaskError(f"{self._label()}: a sphere centre is on an obstacle centre")
            normals = d / dist[:, None]
            xs.append(dist - radius - self.obstacle_radii)
            rows.append(normals @ J_point)
        return np.concatenate(xs), np.concatenate(rows, axis=0)
