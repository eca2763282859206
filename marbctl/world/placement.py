"""Initial placement of a swarm (MODEL.md §3): uniform, non-overlapping, clear of every wall."""

from __future__ import annotations

import numpy as np

from marbctl.world.field import Field
from marbctl.world.sensors import ROBOT_RADIUS_MM

#: Draws per robot before placement gives up (a field far too crowded for the swarm).
MAX_DRAWS = 100_000


class PlacementError(ValueError):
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


def _wall_clear(segments: np.ndarray, x: float, y: float) -> bool:
    a = segments[:, :2]
    d = segments[:, 2:] - a
    t = np.clip(((x - a[:, 0]) * d[:, 0] + (y - a[:, 1]) * d[:, 1]) / np.sum(d * d, axis=1), 0, 1)
    qx = a[:, 0] + t * d[:, 0]
    qy = a[:, 1] + t * d[:, 1]
    return bool(np.all((x - qx) ** 2 + (y - qy) ** 2 > ROBOT_RADIUS_MM**2))


def initial_poses(field: Field, robots: int, rng: np.random.Generator) -> np.ndarray:
    """Uniformly random poses of a swarm, by rejection (docs/model.md, "Initial placement").

    Args:
        field: the world.
        robots: swarm size.
        rng: the run's generator; three draws per attempt (x, y, heading).

    Returns:
        (robots, 3) float64: x mm, y mm, heading degrees in [0, 360).

    Raises:
        PlacementError: a robot found no free place in MAX_DRAWS attempts.
    """
    r = ROBOT_RADIUS_MM
    boxes = closed_chains(field.segments)
    poses = np.empty((robots, 3))
    for i in range(robots):
        for _ in range(MAX_DRAWS):
            x = rng.uniform(r, field.width - r)
            y = rng.uniform(r, field.height - r)
            heading = rng.uniform(0.0, 360.0)
            if not _wall_clear(field.segments, x, y):
                continue
            if i and np.any((poses[:i, 0] - x) ** 2 + (poses[:i, 1] - y) ** 2 <= (2 * r) ** 2):
                continue
            if any(_inside(polygon, x, y) for polygon in boxes):
                continue
            poses[i] = (x, y, heading)
            break
        else:
            raise PlacementError(
                f"field {field.name!r}: no free place for robot {i} of {robots} after "
                f"{MAX_DRAWS} draws: expected a field with room for the swarm"
            )
    return poses
