"""The sensor model: the example of the specification, formulas, and exact cones against rays."""

from __future__ import annotations

import ast
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import marbctl.world.sensors as sensors_module
from marbctl.engine.settings import Settings
from marbctl.world.field import Field, load_field
from marbctl.world.placement import initial_poses
from marbctl.world.sensors import (
    ALL_SENSORS,
    CONE_B,
    CONE_CENTRES_DEG,
    CONE_HALF_WIDTHS_DEG,
    MAX_RANGE_MM,
    SENSORS,
    SensorModel,
    heading_vectors,
    ray_angles,
    ray_directions,
    sense,
    sense_robot,
    sensor_tables,
    sensor_value,
)

EMPTY = load_field("empty")
GATE = load_field("gate")


def test_single_robot_in_the_empty_field_reads_the_example() -> None:
    assert sense(EMPTY, [(100.0, 490.0, 0.0)]) == [(0, 0, 0, 17, 26, 17, 0)]


def test_rays_mode_gives_the_example_too() -> None:
    rays = Settings(sensor_mode="rays", sensor_rays=9)
    assert sense(EMPTY, [(100.0, 490.0, 0.0)], rays) == [(0, 0, 0, 17, 26, 17, 0)]


def test_robots_see_each_other_with_a_equal_2() -> None:
    # Centres 40 mm apart, facing each other: the closest point is 27 mm ahead.
    readings = sense(EMPTY, [(100.0, 490.0, 0.0), (140.0, 490.0, 180.0)])
    assert readings[0][0] == math.floor(255 * 51 ** ((13 - 27 * 2 * 0.75) / 150))
    assert readings[0][1] == math.floor(255 * 51 ** ((13 - 27 * 2 * 1.0) / 150))
    assert readings[1][:2] == readings[0][:2]


def test_heading_rotates_the_readings() -> None:
    # Turned by 180°, the left wall lies ahead: sensor 2 sees it at 100 mm, sensor 5 sees nothing.
    back = sense(EMPTY, [(100.0, 490.0, 180.0)])[0]
    assert back == (math.floor(255 * 51 ** ((13 - 75) / 150)), 26, 17, 0, 0, 0, 17)


def test_sensor_value_formulas() -> None:
    assert sensor_value(13.0, 1.0, 1.0, False) == 255
    assert sensor_value(0.0, 2.0, 1.0, False) == 255
    assert sensor_value(100.0, 1.0, 1.0, False) == 26
    assert sensor_value(100.0, 1.0, 1.0, True) == math.floor(255 * 51 ** ((13 - 99) / 150))
    assert sensor_value(np.inf, 1.0, 1.0, False) == 0
    assert sensor_value(230.0, 1.0, 1.0, False) == 0
    assert sensor_value(230.0, 1.0, 0.75, False) > 0


def test_ray_angles_spread_over_each_cone_edges_included() -> None:
    angles = ray_angles(Settings(sensor_rays=5))
    assert angles.shape == (7, 5)
    np.testing.assert_array_equal(angles[0], [-10.0, -5.0, 0.0, 5.0, 10.0])
    np.testing.assert_array_equal(angles[6], [270.0, 285.0, 300.0, 315.0, 330.0])
    directions = ray_directions(90.0, Settings(sensor_rays=5))
    assert directions.shape == (7, 5, 2)
    np.testing.assert_allclose(np.hypot(directions[..., 0], directions[..., 1]), 1.0)
    np.testing.assert_allclose(directions[1, 2], [0.0, 1.0], atol=1e-15)
    assert MAX_RANGE_MM > 300.0


def _separated(swarm: list[tuple[float, float, float]]) -> bool:
    xy = np.array([p[:2] for p in swarm])
    d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    np.fill_diagonal(d, np.inf)
    return bool(np.all(d > 26.0))


anywhere = st.tuples(st.floats(14.0, 1426.0), st.floats(14.0, 966.0), st.floats(0.0, 359.99))
# Farther than MAX_RANGE_MM from every wall of the empty field, so only robots are seen.
middle = st.tuples(st.floats(340.0, 1100.0), st.floats(340.0, 640.0), st.floats(0.0, 359.99))
RAYS_3 = Settings(sensor_mode="rays", sensor_rays=3)
RAYS_64 = Settings(sensor_mode="rays", sensor_rays=64)


@settings(max_examples=60, deadline=None)
@given(anywhere)
def test_walls_exact_cone_is_never_farther_than_a_ray_and_dense_rays_approach_it(
    pose: tuple[float, float, float],
) -> None:
    # Same kind of object: a closer point reads at least as high, so "never farther" is
    # "never lower".
    exact = np.array(sense(EMPTY, [pose]))
    few = np.array(sense(EMPTY, [pose], RAYS_3))
    dense = np.array(sense(EMPTY, [pose], RAYS_64))
    assert np.all(exact >= dense)
    assert np.all(exact >= few)
    assert np.all(exact - dense <= 2)


@settings(max_examples=60, deadline=None)
@given(st.lists(middle, min_size=2, max_size=6))
def test_robots_exact_cone_is_never_farther_than_a_ray(
    swarm: list[tuple[float, float, float]],
) -> None:
    if not _separated(swarm):
        return
    exact = np.array(sense(EMPTY, swarm))
    few = np.array(sense(EMPTY, swarm, RAYS_3))
    dense = np.array(sense(EMPTY, swarm, RAYS_64))
    assert np.all(exact >= few)
    assert np.all(exact >= dense)
    assert np.all(exact - dense <= 3)


def test_a_robot_between_sensor_and_wall_hides_the_wall() -> None:
    # Robot 0 faces the right wall 100 mm away; robot 1 sits 60 mm ahead, closer than the wall,
    # so it decides the reading, with a = 2.
    alone = sense(EMPTY, [(1340.0, 490.0, 0.0)])[0]
    hidden = sense(EMPTY, [(1340.0, 490.0, 0.0), (1400.0, 490.0, 90.0)])[0]
    assert alone[1] == 26
    assert hidden[1] == math.floor(255 * 51 ** ((13 - 47 * 2) / 150))


# An independent, slow statement of the exact cones: the closest point of a segment inside a
# wedge is an end point, the foot of the perpendicular or a crossing of an edge ray; that of a
# disc is along its centre's direction or on an edge ray.
def _inside(u1: np.ndarray, u2: np.ndarray, q: np.ndarray) -> bool:
    return bool(u1[0] * q[1] - u1[1] * q[0] >= -1e-12 and u2[0] * q[1] - u2[1] * q[0] <= 1e-12)


def _segment_in_cone(a: np.ndarray, b: np.ndarray, u1: np.ndarray, u2: np.ndarray) -> float:
    d = b - a
    points = [a, b]
    t = -(a @ d) / (d @ d)
    if 0 <= t <= 1:
        points.append(a + t * d)
    found = [float(np.hypot(*q)) for q in points if _inside(u1, u2, q)]
    for u in (u1, u2):
        den = u[0] * d[1] - u[1] * d[0]
        if den != 0:
            along = (a[0] * d[1] - a[1] * d[0]) / den
            s = (a[0] * u[1] - a[1] * u[0]) / den
            if 0 <= s <= 1 and along >= 0:
                found.append(along)
    return min(found, default=math.inf)


def _disc_in_cone(
    c: np.ndarray, u1: np.ndarray, u2: np.ndarray, radius: float, centre_only: bool
) -> float:
    found = [float(np.hypot(*c)) - radius] if _inside(u1, u2, c) else []
    if centre_only:
        return min(found, default=math.inf)
    for u in (u1, u2):
        p = u @ c
        h = u[0] * c[1] - u[1] * c[0]
        if p > 0 and h * h <= radius * radius:
            found.append(p - math.sqrt(radius * radius - h * h))
    return min(found, default=math.inf)


def _brute_force(
    field: Field, poses: np.ndarray, radius: float = 13.0, centre_only: bool = False
) -> list[tuple[int, ...]]:
    readings = []
    for i, (x, y, heading) in enumerate(poses):
        p = np.array([x, y])
        row = []
        for s in range(7):
            edges = [
                math.radians(heading + CONE_CENTRES_DEG[s] + side * CONE_HALF_WIDTHS_DEG[s])
                for side in (-1, 1)
            ]
            u1, u2 = (np.array([math.cos(e), math.sin(e)]) for e in edges)
            best, a = math.inf, 1.0
            for x1, y1, x2, y2 in field.segments:
                d = _segment_in_cone(np.array([x1, y1]) - p, np.array([x2, y2]) - p, u1, u2)
                if d < best:
                    best, a = d, 1.0
            for j, (xj, yj, _) in enumerate(poses):
                c = np.array([xj, yj]) - p
                d = _disc_in_cone(c, u1, u2, radius, centre_only) if j != i else math.inf
                if d < best:
                    best, a = d, 2.0
            row.append(sensor_value(best, a, CONE_B[s], False))
        readings.append(tuple(row))
    return readings


@pytest.mark.parametrize("name", ["empty", "gate", "complex"])
def test_exact_cones_agree_with_a_brute_force_statement(name: str) -> None:
    field = load_field(name)
    for seed in range(3):
        poses = initial_poses(field, 30, np.random.default_rng(seed))
        assert sense(field, poses) == _brute_force(field, poses)


@pytest.mark.parametrize(
    ("radius", "sensing"), [(18.38, "body"), (13.0, "centre"), (9.0, "centre")]
)
def test_body_radius_and_robot_sensing_agree_with_the_brute_force_statement(
    radius: float, sensing: str
) -> None:
    settings = Settings(body_radius=radius, robot_sensing=sensing)
    for seed in range(3):
        # A crowded swarm (60 robots) so that many robots straddle cone edges.
        poses = initial_poses(EMPTY, 60, np.random.default_rng(seed))
        expected = _brute_force(EMPTY, poses, radius, sensing == "centre")
        assert sense(EMPTY, poses, settings) == expected


def test_a_robot_straddling_a_cone_edge_is_seen_by_its_body_not_its_centre() -> None:
    # Robot 1 lies 40 mm away at 35 degrees: its centre is in sensor 3's cone (30..90 degrees),
    # and part of its disc reaches into sensor 2's (-30..30).
    other = (100.0 + 40.0 * math.cos(math.radians(35)), 490.0 + 40.0 * math.sin(math.radians(35)))
    poses = [(100.0, 490.0, 0.0), (*other, 0.0)]
    body = sense(EMPTY, poses)[0]
    centre = sense(EMPTY, poses, Settings(robot_sensing="centre"))[0]
    assert body[1] > 0 and centre[1] == 0
    assert body[2] == centre[2] == math.floor(255 * 51 ** ((13 - 27 * 2) / 150))


def test_robot_sensing_centre_needs_exact_cones() -> None:
    with pytest.raises(ValueError, match="robot_sensing 'centre' needs sensor_mode 'cone'"):
        Settings(robot_sensing="centre", sensor_mode="rays")


@settings(max_examples=80, deadline=None)
@given(
    st.integers(0, 2**32),
    st.integers(2, 12),
    st.integers(1, ALL_SENSORS),
    st.sampled_from(["cone", "rays"]),
)
def test_a_masked_reading_is_the_full_reading(seed: int, robots: int, mask: int, mode: str) -> None:
    model = SensorModel(sensor_mode=mode)
    poses = initial_poses(GATE, robots, np.random.default_rng(seed))
    full = np.array(sense(GATE, poses, model))
    edges, rays = sensor_tables(model)
    ch = np.empty(robots)
    sh = np.empty(robots)
    heading_vectors(poses, ch, sh)
    masked = np.full((robots, SENSORS), -1, dtype=np.int64)
    for i in range(robots):
        sense_robot(
            i,
            poses,
            ch,
            sh,
            np.ascontiguousarray(GATE.segments, dtype=np.float64),
            edges,
            rays,
            mode == "rays",
            False,
            model.body_radius,
            False,
            mask,
            np.empty((8, 8)),
            np.empty((2, SENSORS * rays.shape[1])),
            masked,
        )
    columns = [s for s in range(SENSORS) if mask >> s & 1]
    others = [s for s in range(SENSORS) if not mask >> s & 1]
    np.testing.assert_array_equal(masked[:, columns], full[:, columns])
    assert (masked[:, others] == -1).all()


def test_the_sensor_models_defaults_are_the_run_settings_defaults() -> None:
    defaults = Settings()
    for name, value in vars(SensorModel()).items():
        assert getattr(defaults, name) == value, name


def test_the_world_imports_nothing_of_the_engine() -> None:
    world = Path(sensors_module.__file__).parent
    files = sorted(world.glob("*.py"))
    assert files
    for path in files:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            for name in names:
                assert not name.startswith("marbctl.engine"), f"{path.name} imports {name}"


def test_the_sensor_model_loads_numba_without_scipy_linalg_or_cffi() -> None:
    # numba would import scipy.linalg (a third of a worker's start) to look for a BLAS, and cffi
    # for its cffi support; both are importable afterwards.
    script = (
        "import sys\n"
        "from marbctl.world.field import load_field\n"
        "from marbctl.world.sensors import sense\n"
        "sense(load_field('empty'), [(100.0, 490.0, 0.0)])\n"
        "print('scipy.linalg' in sys.modules, 'cffi' in sys.modules)\n"
        "import scipy.linalg\n"
        "print(scipy.linalg.norm([3.0, 4.0]))\n"
        "import cffi\n"
        "print(cffi.FFI().sizeof('int'))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", script], check=True, capture_output=True, text=True
    ).stdout
    assert out.split() == ["False", "False", "5.0", "4"]
