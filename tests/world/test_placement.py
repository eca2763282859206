"""Initial placement: uniform, non-overlapping, clear of walls, outside boxes, reproducible."""

from __future__ import annotations

import numpy as np
import pytest

from marbctl.world.field import field_from_dict, load_field
from marbctl.world.placement import PlacementError, closed_chains, initial_poses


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
