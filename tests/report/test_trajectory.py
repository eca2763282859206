from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from PIL import Image

from marbctl.engine.evolution import Mating, watch_run
from marbctl.engine.settings import Settings
from marbctl.report.trajectory import (
    MATING_FRAMES,
    MAX_FRAMES,
    MatingMark,
    TrajectoryFormatError,
    _mating_shades,
    mating_marks,
    received_from,
    save_animation,
    save_trajectory,
    trajectory_figure,
    watch_counts,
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


MARKS = [MatingMark(10, 0, (1,)), MatingMark(20, 2, (0, 1)), MatingMark(30, 1, ())]


def test_matings_are_rings_with_lines_to_their_partners(tmp_path: Path) -> None:
    poses = _circle(40, 3)
    figure = trajectory_figure(load_field("gate"), poses, "watched", matings=MARKS)
    axes = figure.axes[0]
    [rings] = [line for line in axes.lines if line.get_gid() == "matings"]
    assert rings.get_xydata().tolist() == [
        poses[10, 0, :2].tolist(),
        poses[20, 2, :2].tolist(),
        poses[30, 1, :2].tolist(),
    ]
    [partners] = [c for c in axes.collections if c.get_gid() == "mating partners"]
    assert [s.tolist() for s in partners.get_segments()] == [
        [poses[10, 0, :2].tolist(), poses[10, 1, :2].tolist()],
        [poses[20, 2, :2].tolist(), poses[20, 0, :2].tolist()],
        [poses[20, 2, :2].tolist(), poses[20, 1, :2].tolist()],
    ]
    legend = [t.get_text() for t in axes.get_legend().get_texts()]
    assert legend[-2:] == ["mating: received a child (3 in window)", "partner"]
    # The longer legend takes two rows and still fits the picture.
    canvas = FigureCanvasAgg(figure)
    canvas.draw()
    box = axes.get_legend().get_window_extent(canvas.get_renderer())
    assert box.x0 >= 0 and box.x1 <= figure.bbox.width and box.y0 >= 0
    assert Image.open(save_trajectory(figure, tmp_path / "m.png")).format == "PNG"
    # Without matings (a replay) none of their marks; with none in the window, the legend says so.
    plain = trajectory_figure(load_field("gate"), poses).axes[0]
    assert not [line for line in plain.lines if line.get_gid() == "matings"]
    none = trajectory_figure(load_field("gate"), poses, matings=[]).axes[0]
    assert "mating: received a child (0 in window)" in [
        t.get_text() for t in none.get_legend().get_texts()
    ]


def test_a_highlighted_robot_is_dark_over_gray_ones() -> None:
    figure = trajectory_figure(load_field("empty"), _circle(30, 3), highlight=1)
    axes = figure.axes[0]
    paths = [line for line in axes.lines if len(line.get_xdata()) == 31]
    assert [p.get_color() for p in paths] == ["#8c8c8c", "#1f3b73", "#8c8c8c"]
    assert paths[1].get_zorder() > paths[0].get_zorder()
    legend = [t.get_text() for t in axes.get_legend().get_texts()]
    assert legend[:2] == ["robot 1's path", "other robots' paths"]
    with pytest.raises(ValueError, match="highlight: expected a robot in 0..2, got 3"):
        trajectory_figure(load_field("empty"), _circle(30, 3), highlight=3)
    with pytest.raises(ValueError, match="mating mark"):
        trajectory_figure(load_field("empty"), _circle(30, 3), matings=[MatingMark(31, 0, ())])


def _frames(path: Path) -> list[np.ndarray]:
    """A GIF's frames as RGB arrays, cut above the legend."""
    gif = Image.open(path)
    frames = []
    for frame in range(gif.n_frames):
        gif.seek(frame)
        rgb = np.asarray(gif.convert("RGB")).astype(int)
        frames.append(rgb[: int(0.8 * rgb.shape[0])])
    return frames


def test_an_animated_mating_appears_at_its_frame_and_fades(tmp_path: Path) -> None:
    path = tmp_path / "m.gif"
    marks = [MatingMark(10, 0, (1, 2))]
    assert save_animation(load_field("empty"), _circle(24, 3), path, matings=marks) == 25
    # The palette holds the ring's colour over white from opaque to nearly gone, twelve shades.
    shades = [(r << 16) | (g << 8) | b for r, g, b in _mating_shades()]
    assert len(shades) == 2 * MATING_FRAMES
    for t, frame in enumerate(_frames(path)):
        colours = (frame[..., 0] << 16) | (frame[..., 1] << 8) | frame[..., 2]
        pixels = np.array([np.count_nonzero(colours == shade) for shade in shades])
        if 10 <= t < 10 + MATING_FRAMES:
            # Shown from its frame on, paler frame by frame.
            assert int(np.argmax(pixels)) == 2 * (t - 10), (t, pixels)
        else:
            assert not pixels.any(), (t, pixels)


def test_an_animated_window_counts_the_runs_cycles(tmp_path: Path) -> None:
    path = tmp_path / "w.gif"
    save_animation(load_field("empty"), _circle(4, 1), path, first=301, highlight=0, matings=[])
    assert Image.open(path).n_frames == 5
    with pytest.raises(ValueError, match="highlight"):
        save_animation(load_field("empty"), _circle(4, 1), path, highlight=1)


def test_the_partners_a_robot_received_genomes_from() -> None:
    kept = Mating(200, 3, (3, 1, 4), 3, 0)
    taken = Mating(200, 3, (3, 1, 4), 4, 57)
    assert received_from(kept, "trivial") == ()
    assert received_from(taken, "trivial") == (4,)
    assert received_from(kept, "cross") == (1, 4)


def test_a_watched_window_as_marks_and_counts() -> None:
    settings = Settings(robots=4, cycles=600, record_interval=200, parents=3, recombination="cross")
    watch = watch_run(settings, 3, 150, 300)
    assert [m.cycle for m in watch.matings] == [200] * 4 + [400] * 4
    marks = mating_marks(watch, "cross")
    assert [m.row for m in marks] == [51] * 4 + [251] * 4
    assert [m.partners for m in marks] == [m.parents[1:] for m in watch.matings]
    counts = watch_counts(watch)
    assert counts["matings"] == [2, 2, 2, 2]
    assert sum(counts["genome_bytes"]) == sum(m.received for m in watch.matings) > 0
    assert counts["fitness"] == watch.trajectory.fitness.tolist()
    assert set(counts) == {
        "fitness",
        "matings",
        "genome_bytes",
        "collisions",
        "gate_passes",
        "moving_cycles",
        "blocked_cycles",
    }
