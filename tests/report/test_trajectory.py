from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from PIL import Image

from marbctl.report.trajectory import (
    MAX_FRAMES,
    TrajectoryFormatError,
    save_animation,
    save_trajectory,
    trajectory_figure,
)
from marbctl.world.field import load_field


def _circle(cycles: int, robots: int) -> np.ndarray:
    t = np.arange(cycles + 1)[:, None]
    r = np.arange(robots)[None, :]
    angle = np.radians(5.0 * t + 40 * r)
    return np.stack(
        [720 + 200 * np.cos(angle) - 60 * r, 490 + 200 * np.sin(angle), np.degrees(angle) + 90],
        axis=-1,
    )


def test_still_picture_draws_walls_gate_start_and_path(tmp_path: Path) -> None:
    field = load_field("gate")
    poses = _circle(200, 2)
    figure = trajectory_figure(field, poses, "two circlers")
    axes = figure.axes[0]
    assert axes.get_title() == "two circlers"
    assert len(axes.collections[0].get_segments()) == len(field.segments)
    paths = [line for line in axes.lines if len(line.get_xdata()) == 201]
    assert len(paths) == 2
    starts = [line for line in axes.lines if line.get_marker() == "x"]
    assert [tuple(s.get_xydata()[0]) for s in starts] == [tuple(poses[0, r, :2]) for r in (0, 1)]
    assert any(line.get_label() == "gate" for line in axes.lines)
    png = save_trajectory(figure, tmp_path / "t.png")
    svg = save_trajectory(figure, tmp_path / "t.svg")
    assert Image.open(png).format == "PNG" and b"<svg" in svg.read_bytes()[:400]
    with pytest.raises(TrajectoryFormatError, match=r"\.png or \.svg"):
        save_trajectory(figure, tmp_path / "t.jpg")


def test_animation_is_a_gif_with_bounded_frames(tmp_path: Path) -> None:
    field = load_field("empty")
    frames = save_animation(field, _circle(12, 3), tmp_path / "a.gif", fps=10)
    assert frames == 13
    gif = Image.open(tmp_path / "a.gif")
    assert gif.format == "GIF" and gif.n_frames == 13
    # 101 poses at most 10 frames: every 11th cycle, and the last pose.
    assert save_animation(field, _circle(100, 1), tmp_path / "b.gif", max_frames=10) == 11
    assert 0 < MAX_FRAMES <= 300
    with pytest.raises(TrajectoryFormatError, match=r"\.gif"):
        save_animation(field, _circle(3, 1), tmp_path / "a.mp4")


def test_poses_of_the_wrong_shape_are_refused() -> None:
    with pytest.raises(ValueError, match=r"\(cycles \+ 1, robots, 3\)"):
        trajectory_figure(load_field("empty"), np.zeros((5, 2)))


def test_end_discs_have_the_runs_body_radius() -> None:
    poses = _circle(10, 2)
    default = trajectory_figure(load_field("empty"), poses)
    large = trajectory_figure(load_field("empty"), poses, radius=18.38)
    assert [p.get_radius() for p in default.axes[0].patches] == [13.0, 13.0]
    assert [p.get_radius() for p in large.axes[0].patches] == [18.38, 18.38]


def test_still_picture_has_a_legend_and_a_title_that_fits(tmp_path: Path) -> None:
    title = "run 7, robot 3, its final genome: " + "a long description, " * 12
    figure = trajectory_figure(load_field("gate"), _circle(50, 1), title + "\nsecond line")
    axes = figure.axes[0]
    legend = [t.get_text() for t in axes.get_legend().get_texts()]
    assert legend == ["path", "start", "end position (to scale)", "wall", "gate opening"]
    lines = axes.get_title().splitlines()
    assert len(lines) > 2 and lines[-1] == "second line"
    assert max(len(line) for line in lines) <= 100
    # Saved tight: nothing of the title or the legend is cut at the picture's edge.
    png = save_trajectory(figure, tmp_path / "t.png")
    width, height = Image.open(png).size
    canvas = FigureCanvasAgg(figure)
    canvas.draw()
    renderer = canvas.get_renderer()
    for artist in (axes.title, axes.get_legend()):
        box = artist.get_window_extent(renderer)
        assert box.x0 >= 0 and box.x1 <= figure.bbox.width
    assert width > 1000 and height > 700
    empty = [
        t.get_text()
        for t in trajectory_figure(load_field("empty"), _circle(5, 1))
        .axes[0]
        .get_legend()
        .get_texts()
    ]
    assert "gate opening" not in empty


def test_animation_frames_show_the_cycle_under_a_title(tmp_path: Path) -> None:
    path = tmp_path / "a.gif"
    assert save_animation(load_field("gate"), _circle(40, 2), path, title="run 1, robot 0") == 41
    gif = Image.open(path)
    assert gif.size[0] >= 700
    first = np.asarray(gif.convert("RGB"))
    gif.seek(gif.n_frames - 1)
    last = np.asarray(gif.convert("RGB"))
    assert first.shape == last.shape and np.any(first != last)
