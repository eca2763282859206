"""Initial placement of a swarm (docs/spec.md §3): uniform, non-overlapping, clear of every wall.

Two options vary the start (docs/spec.md §10's "robots' starting density"): a clearance every robot
keeps to walls and robots, and a centred start region smaller than the field.
"""

from __future__ import annotations

import math

import numpy as np

from marbctl.errors import MarbctlError
from marbctl.world.field import Field
from marbctl.world.sensors import ROBOT_RADIUS_MM

#: Draws per robot before placement gives up (a field far too crowded for the swarm).
MAX_DRAWS = 100_000


class PlacementError(MarbctlError, ValueError):
    """The swarm does not fit into the field's free space."""


def closed_chains(segments: np.ndarray) -> list[np.ndarray]:
    """The closed polygons among a field's segments after its border (its boxes).

    A chain is a run of consecutive segments, each starting where the previous one ended, whose
    last segment ends where the first one started (how boxes are stored).

    Args:
        segments: (n, 4) x1, y1, x2, y2 in mm; the first four are the border.

    Returns:
        The polygons' vertices, each (k, 2) in mm.
    """
    polygons = []
    start = 4
    n = segments.shape[0]
    while start < n:
        end = start
        while end + 1 < n and np.array_equal(segments[end, 2:], segments[end + 1, :2]):
            end += 1
        if end > start and np.array_equal(segments[end, 2:], segments[start, :2]):
            polygons.append(segments[start : end + 1, :2].copy())
        start = end + 1
    return polygons


def _inside(polygon: np.ndarray, x: float, y: float) -> bool:
    # Even-odd rule with a ray towards +x.
    inside = False
    k = polygon.shape[0]
    for i in range(k):
        x1, y1 = polygon[i]
        x2, y2 = polygon[(i + 1) % k]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def _wall_clear(segments: np.ndarray, x: float, y: float, distance: float) -> bool:
    """Whether the point (x, y) is farther than ``distance`` mm from every segment."""
    a = segments[:, :2]
    d = segments[:, 2:] - a
    t = np.clip(((x - a[:, 0]) * d[:, 0] + (y - a[:, 1]) * d[:, 1]) / np.sum(d * d, axis=1), 0, 1)
    qx = a[:, 0] + t * d[:, 0]
    qy = a[:, 1] + t * d[:, 1]
    return bool(np.all((x - qx) ** 2 + (y - qy) ** 2 > distance**2))


def initial_poses(
    field: Field,
    robots: int,
    rng: np.random.Generator,
    *,
    clearance: float = 0.0,
    region: float = 1.0,
    radius: float = ROBOT_RADIUS_MM,
) -> np.ndarray:
    """Uniformly random poses of a swarm, by rejection (docs/model.md, "Initial placement").

    Args:
        field: the world.
        robots: swarm size.
        rng: the run's generator; three draws per attempt (x, y, heading).
        clearance: free space in mm each robot keeps to every wall and every other robot beyond
            touching: centre distance > R + clearance to walls, > 2R + clearance to robots
            (setting ``start_clearance``).
        region: robots start in the centred rectangle of ``region`` × width by ``region`` ×
            height, 0 < region <= 1 (setting ``start_region``). The defaults (0, 1) give the
            same draws and poses as a placement without these options.
        radius: the robots' body radius R, mm (setting ``body_radius``).

    Returns:
        (robots, 3) float64: x mm, y mm, heading degrees in [0, 360).

    Raises:
        ValueError: ``clearance`` is negative or not finite, or ``region`` is not in (0, 1].
        PlacementError: the start region is narrower than a robot, or a robot found no free
            place in MAX_DRAWS attempts.
    """
    if not (math.isfinite(clearance) and clearance >= 0.0):
        raise ValueError(f"start_clearance: expected a finite number of mm >= 0, got {clearance}")
    if not 0.0 < region <= 1.0:
        raise ValueError(f"start_region: expected a fraction in (0, 1], got {region}")
    r = radius
    wall_distance = r + clearance
    robot_distance_sq = (2 * r + clearance) ** 2
    # The region's margins; with region = 1 they are exactly 0.0, so the bounds are (R, width - R)
    # and (R, height - R) to the last bit, as without a region.
    margin_x = (1.0 - region) * field.width / 2
    margin_y = (1.0 - region) * field.height / 2
    x_low, x_high = margin_x + r, field.width - margin_x - r
    y_low, y_high = margin_y + r, field.height - margin_y - r
    options = f"start_region {region:g}, start_clearance {clearance:g} mm"
    if x_low >= x_high or y_low >= y_high:
        raise PlacementError(
            f"field {field.name!r}: {options}: the start region "
            f"{region * field.width:g} mm × {region * field.height:g} mm is narrower than a "
            f"robot: expected at least {2 * r:g} mm each way (a larger start_region)"
        )
    boxes = closed_chains(field.segments)
    poses = np.empty((robots, 3))
    for i in range(robots):
        for _ in range(MAX_DRAWS):
            x = rng.uniform(x_low, x_high)
            y = rng.uniform(y_low, y_high)
            heading = rng.uniform(0.0, 360.0)
            if not _wall_clear(field.segments, x, y, wall_distance):
                continue
            if i and np.any((poses[:i, 0] - x) ** 2 + (poses[:i, 1] - y) ** 2 <= robot_distance_sq):
                continue
            if any(_inside(polygon, x, y) for polygon in boxes):
                continue
            poses[i] = (x, y, heading)
            break
        else:
            raise PlacementError(
                f"field {field.name!r}: no free place for robot {i} of {robots} after "
                f"{MAX_DRAWS} draws with {options}: expected a start region with room for the "
                "swarm (a larger start_region, a smaller start_clearance or fewer robots)"
            )
    return poses
