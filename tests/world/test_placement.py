"""Initial placement: uniform, non-overlapping, clear of walls, outside boxes, reproducible."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from marbctl.world.field import Field, field_from_dict, load_field
from marbctl.world.placement import PlacementError, closed_chains, initial_poses

R = 13.0


def wall_distances(field: Field, xy: np.ndarray) -> np.ndarray:
    """(n,) each centre's distance in mm to its closest wall segment."""
    best = np.full(xy.shape[0], np.inf)
    for x1, y1, x2, y2 in field.segments:
        a = np.array([x1, y1])
        v = np.array([x2 - x1, y2 - y1])
        t = np.clip(((xy - a) @ v) / (v @ v), 0.0, 1.0)
        best = np.minimum(best, np.hypot(*(xy - (a + t[:, None] * v)).T))
    return best


def robot_distances(xy: np.ndarray) -> np.ndarray:
    """(n, n) centre distances in mm, infinite on the diagonal."""
    d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    np.fill_diagonal(d, np.inf)
    return d


def placement_before_the_options(field: Field, robots: int, rng: np.random.Generator) -> np.ndarray:
    """The placement as it was before start_clearance and start_region (docs/model.md)."""
    boxes = closed_chains(field.segments)
    poses = np.empty((robots, 3))
    for i in range(robots):
        while True:
            x = rng.uniform(R, field.width - R)
            y = rng.uniform(R, field.height - R)
            heading = rng.uniform(0.0, 360.0)
            xy = np.array([[x, y]])
            if wall_distances(field, xy)[0] ** 2 <= R**2:
                continue
            if i and np.any((poses[:i, 0] - x) ** 2 + (poses[:i, 1] - y) ** 2 <= (2 * R) ** 2):
                continue
            if any(_contains(polygon, x, y) for polygon in boxes):
                continue
            poses[i] = (x, y, heading)
            break
    return poses


def _contains(polygon: np.ndarray, x: float, y: float) -> bool:
    # Boxes are axis-aligned rectangles in the built-in fields.
    return bool(
        polygon[:, 0].min() < x < polygon[:, 0].max()
        and polygon[:, 1].min() < y < polygon[:, 1].max()
    )


@pytest.mark.parametrize("name", ["empty", "gate", "complex"])
def test_poses_do_not_overlap_walls_or_each_other(name: str) -> None:
    field = load_field(name)
    for seed in range(5):
        poses = initial_poses(field, 26, np.random.default_rng(seed))
        assert poses.shape == (26, 3)
        xy = poses[:, :2]
        d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
        np.fill_diagonal(d, np.inf)
        assert d.min() > 26.0
        for x1, y1, x2, y2 in field.segments:
            a = np.array([x1, y1])
            v = np.array([x2 - x1, y2 - y1])
            t = np.clip(((xy - a) @ v) / (v @ v), 0.0, 1.0)
            assert np.hypot(*(xy - (a + t[:, None] * v)).T).min() > 13.0
        assert np.all((poses[:, 2] >= 0.0) & (poses[:, 2] < 360.0))


def test_no_robot_starts_inside_a_box() -> None:
    field = field_from_dict({"boxes": [[100, 100, 1240, 780]]}, name="big box")
    assert len(closed_chains(field.segments)) == 1
    poses = initial_poses(field, 30, np.random.default_rng(1))
    inside = (poses[:, 0] > 100) & (poses[:, 0] < 1340) & (poses[:, 1] > 100) & (poses[:, 1] < 880)
    assert not inside.any()


def test_same_generator_state_same_poses() -> None:
    field = load_field("gate")
    a = initial_poses(field, 26, np.random.default_rng(42))
    b = initial_poses(field, 26, np.random.default_rng(42))
    np.testing.assert_array_equal(a, b)


def test_a_swarm_that_does_not_fit_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("marbctl.world.placement.MAX_DRAWS", 500)
    tiny = field_from_dict({"width": 60, "height": 60}, name="tiny")
    with pytest.raises(PlacementError, match="tiny"):
        initial_poses(tiny, 5, np.random.default_rng(0))


@pytest.mark.parametrize("name", ["empty", "gate", "complex"])
def test_the_default_options_place_as_before(name: str) -> None:
    field = load_field(name)
    for seed in range(4):
        old_rng, rng, explicit_rng = (np.random.default_rng(seed) for _ in range(3))
        before = placement_before_the_options(field, 26, old_rng)
        np.testing.assert_array_equal(initial_poses(field, 26, rng), before)
        np.testing.assert_array_equal(
            initial_poses(field, 26, explicit_rng, clearance=0.0, region=1.0), before
        )
        # The same number of draws too: the generator is left in the same state.
        assert rng.random() == old_rng.random() == explicit_rng.random()


@settings(max_examples=30, deadline=None)
@given(
    name=st.sampled_from(["empty", "gate", "complex"]),
    robots=st.integers(1, 20),
    clearance=st.floats(0.0, 40.0),
    region=st.floats(0.5, 1.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_every_robot_keeps_the_clearance_inside_the_region(
    name: str, robots: int, clearance: float, region: float, seed: int
) -> None:
    field = load_field(name)
    poses = initial_poses(
        field, robots, np.random.default_rng(seed), clearance=clearance, region=region
    )
    xy = poses[:, :2]
    margin_x = (1 - region) * field.width / 2
    margin_y = (1 - region) * field.height / 2
    assert np.all((xy[:, 0] >= margin_x + R) & (xy[:, 0] <= field.width - margin_x - R))
    assert np.all((xy[:, 1] >= margin_y + R) & (xy[:, 1] <= field.height - margin_y - R))
    assert wall_distances(field, xy).min() > R + clearance - 1e-9
    assert robot_distances(xy).min() > 2 * R + clearance - 1e-9
    assert not any(_contains(p, x, y) for p in closed_chains(field.segments) for x, y in xy)
    assert np.all((poses[:, 2] >= 0.0) & (poses[:, 2] < 360.0))


def test_a_small_region_concentrates_the_swarm_and_fills_it() -> None:
    field = load_field("empty")
    xy = np.concatenate(
        [initial_poses(field, 26, np.random.default_rng(s), region=0.4)[:, :2] for s in range(8)]
    )
    # The centred 576 mm x 392 mm rectangle, shrunk by R: x in [445, 995], y in [307, 673].
    assert xy[:, 0].min() >= 432 + R and xy[:, 0].max() <= 1008 - R
    assert xy[:, 1].min() >= 294 + R and xy[:, 1].max() <= 686 - R
    # ... and uniformly over all of it: 208 robots come within 20 mm of each side.
    assert xy[:, 0].min() < 445 + 20 and xy[:, 0].max() > 995 - 20
    assert xy[:, 1].min() < 307 + 20 and xy[:, 1].max() > 673 - 20


def test_clearance_keeps_robots_apart_and_off_the_walls() -> None:
    field = load_field("empty")
    xy = initial_poses(field, 26, np.random.default_rng(3), clearance=30.0)[:, :2]
    assert robot_distances(xy).min() > 56.0
    assert wall_distances(field, xy).min() > 43.0
    # Without the clearance the same seed puts some robot nearer than that.
    plain = initial_poses(field, 26, np.random.default_rng(3))[:, :2]
    assert robot_distances(plain).min() <= 56.0 or wall_distances(field, plain).min() <= 43.0


def test_a_region_that_cannot_hold_the_swarm_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("marbctl.world.placement.MAX_DRAWS", 500)
    field = load_field("empty")
    # Centres in 118 mm x 72 mm, 66 mm apart: discs of radius 33 mm around 8 centres cover
    # 27,370 mm^2, more than the 184 mm x 138 mm they would have to fit in.
    with pytest.raises(PlacementError, match=r"start_region 0\.1, start_clearance 40 mm"):
        initial_poses(field, 8, np.random.default_rng(0), clearance=40.0, region=0.1)
    with pytest.raises(PlacementError, match=r"start_region 0\.01, .*narrower than a robot"):
        initial_poses(field, 1, np.random.default_rng(0), region=0.01)


@pytest.mark.parametrize(
    ("clearance", "region", "message"),
    [
        (-1.0, 1.0, "start_clearance"),
        (float("nan"), 1.0, "start_clearance"),
        (float("inf"), 1.0, "start_clearance"),
        (0.0, 0.0, "start_region"),
        (0.0, 1.5, "start_region"),
        (0.0, float("nan"), "start_region"),
    ],
)
def test_invalid_options_are_refused(clearance: float, region: float, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        initial_poses(
            load_field("empty"), 3, np.random.default_rng(0), clearance=clearance, region=region
        )


def test_a_larger_body_keeps_its_radius_to_walls_and_twice_it_to_robots() -> None:
    radius = 18.38
    field = load_field("complex")
    poses = initial_poses(field, 40, np.random.default_rng(5), radius=radius)
    assert robot_distances(poses[:, :2]).min() > 2 * radius
    assert wall_distances(field, poses[:, :2]).min() > radius
