"""Replays drawn like the paper's Fig. 12-15: the field, its walls and gate, the start, the path.

:func:`replay` runs copies of one automaton without evolution; :func:`trajectory_figure` draws a
still picture (saved as PNG or SVG), :func:`save_animation` a GIF of the swarm moving
(matplotlib's Agg canvas, written by Pillow, which comes with matplotlib).
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib import rcParams
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle
from matplotlib.transforms import ScaledTranslation
from PIL import Image

from marbctl.engine.replay import Engine, simulate
from marbctl.engine.settings import Settings
from marbctl.engine.trajectory import Trajectory
from marbctl.errors import MarbctlError
from marbctl.model.automaton import Automaton
from marbctl.report.groups import Group, classify_trajectory
from marbctl.world.field import Field
from marbctl.world.placement import initial_poses
from marbctl.world.sensors import ROBOT_RADIUS_MM

#: Path colours; the first robot, the one a replay is usually about, is drawn darkest.
_COLOURS = ("#1f3b73", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")

_GATE_COLOUR = "#2ca02c"

#: Frames of an animation by default at most; longer replays skip cycles between frames.
MAX_FRAMES = 200


class TrajectoryFormatError(MarbctlError, ValueError):
    """An output path whose suffix is not a picture or animation format."""


def _check_poses(poses: np.ndarray) -> np.ndarray:
    array = np.asarray(poses, dtype=np.float64)
    if array.ndim != 3 or array.shape[2] != 3 or array.shape[0] < 1:
        raise ValueError(f"poses: expected shape (cycles + 1, robots, 3), got {array.shape}")
    return array


def draw_field(axes: Axes, field: Field) -> None:
    """The field's walls (black) and the gate's opening (green, dotted) on ``axes``, in mm."""
    segments = list(field.segments.reshape(-1, 2, 2))
    axes.add_collection(LineCollection(segments, colors="black", linewidths=2.0, label="walls"))
    if field.gate is not None:
        gate = field.gate
        axes.plot(
            [gate.x, gate.x],
            [gate.y_low, gate.y_high],
            color=_GATE_COLOUR,
            linestyle=":",
            linewidth=2.0,
            label="gate",
        )
    margin = 20.0
    axes.set_xlim(-margin, field.width + margin)
    axes.set_ylim(-margin, field.height + margin)
    axes.set_aspect("equal")
    axes.set_xlabel("x (mm)")
    axes.set_ylabel("y (mm)")


def _legend(axes: Axes, field: Field, moving: bool) -> None:
    """A legend half an inch under the field (below its axis label) for the marks it uses."""
    handles = [
        Line2D([], [], color=_COLOURS[0], linewidth=1.0, label="trail" if moving else "path"),
        Line2D(
            [],
            [],
            color=_COLOURS[0],
            marker="x",
            markersize=8,
            markeredgewidth=2.0,
            linestyle="none",
            label="start",
        ),
        Line2D(
            [],
            [],
            marker="o",
            markersize=9,
            markerfacecolor=_COLOURS[0],
            markeredgecolor="black",
            linestyle="none",
            label="robot (to scale)" if moving else "end position (to scale)",
        ),
        Line2D([], [], color="black", linewidth=2.0, label="wall"),
    ]
    if field.gate is not None:
        handles.append(
            Line2D([], [], color=_GATE_COLOUR, linestyle=":", linewidth=2.0, label="gate opening")
        )
    below = axes.transAxes + ScaledTranslation(0, -0.5, axes.figure.dpi_scale_trans)
    axes.legend(
        handles=handles,
        loc="upper center",
        bbox_to_anchor=(0.5, 0.0),
        bbox_transform=below,
        ncol=len(handles),
        fontsize="small",
        frameon=False,
    )


def _title(text: str, width: int) -> str:
    """Each line of the title wrapped to ``width`` characters, so none runs off the figure."""
    return "\n".join(textwrap.fill(line, width) for line in text.splitlines())


def trajectory_figure(
    field: Field, poses: np.ndarray, title: str = "", radius: float = ROBOT_RADIUS_MM
) -> Figure:
    """A still picture of a replay: the field, each robot's path, its start (x) and end (disc).

    A legend under the field names the marks; the title's lines are wrapped to the figure's
    width.

    Args:
        field: the world.
        poses: (cycles + 1, robots, 3): x mm, y mm, heading degrees; row 0 is the start.
        title: the figure's title, one or more lines (for a run's robot: the run, the robot, its
            fitness and behaviour group, and what was replayed).
        radius: the robots' body radius, mm (the run's ``body_radius``).

    Raises:
        ValueError: poses of the wrong shape.
    """
    poses = _check_poses(poses)
    figure = Figure(figsize=(9, 9 * field.height / field.width + 1.4))
    axes = figure.subplots()
    draw_field(axes, field)
    robots = poses.shape[1]
    for r in range(robots):
        colour = _COLOURS[r % len(_COLOURS)]
        alpha = 1.0 if r == 0 or robots <= len(_COLOURS) else 0.5
        axes.plot(poses[:, r, 0], poses[:, r, 1], color=colour, linewidth=1.0, alpha=alpha)
        axes.plot(
            poses[0, r, 0],
            poses[0, r, 1],
            marker="x",
            markersize=10,
            markeredgewidth=2.5,
            color=colour,
        )
        axes.add_patch(
            Circle(
                (poses[-1, r, 0], poses[-1, r, 1]),
                radius,
                facecolor=colour,
                edgecolor="black",
                linewidth=0.5,
            )
        )
    cycles = poses.shape[0] - 1
    text = title or f"{robots} robot{'s' if robots > 1 else ''}, {cycles} cycles"
    axes.set_title(_title(text, 100), fontsize="medium")
    _legend(axes, field, moving=False)
    figure.tight_layout()
    return figure


def save_trajectory(figure: Figure, path: Path) -> Path:
    """Save a still picture as PNG or SVG, chosen by the path's suffix.

    Raises:
        TrajectoryFormatError: another suffix.
    """
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in ("png", "svg"):
        raise TrajectoryFormatError(f"{path}: expected a .png or .svg file for a picture")
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(
        path,
        format=fmt,
        dpi=120,
        bbox_inches="tight",
        metadata={"Date": None} if fmt == "svg" else {},
    )
    return path


def save_animation(
    field: Field,
    poses: np.ndarray,
    path: Path,
    fps: int = 20,
    trail: int = 150,
    max_frames: int = MAX_FRAMES,
    radius: float = ROBOT_RADIUS_MM,
    title: str = "",
) -> int:
    """Write a GIF of the swarm: robots as discs with a heading tick and a fading trail.

    The field, its legend and the title are drawn once; each frame restores that background and
    draws only the robots, their trails and the cycle over it (matplotlib's blitting), and Pillow
    maps every frame onto one palette taken from the last frame, so no frame pays for a full
    render or its own colour quantisation.

    Args:
        field: the world.
        poses: (cycles + 1, robots, 3) as for :func:`trajectory_figure`.
        path: the .gif file.
        fps: frames per second of the GIF.
        trail: cycles of path drawn behind each robot.
        max_frames: frames at most (plus the last pose); longer replays skip cycles.
        radius: the robots' body radius, mm (the run's ``body_radius``).
        title: the animation's title, one or more lines, as for :func:`trajectory_figure`.

    Returns:
        The number of frames written.

    Raises:
        TrajectoryFormatError: the path is not a .gif.
        ValueError: poses of the wrong shape.
    """
    if path.suffix.lower() != ".gif":
        raise TrajectoryFormatError(f"{path}: expected a .gif file for an animation")
    poses = _check_poses(poses)
    steps = poses.shape[0]
    every = max(1, -(-steps // max_frames))
    frames = list(range(0, steps, every))
    if frames[-1] != steps - 1:
        frames.append(steps - 1)
    figure = Figure(figsize=(7.2, 7.2 * field.height / field.width + 1.5), dpi=100)
    canvas = FigureCanvasAgg(figure)
    axes = figure.subplots()
    draw_field(axes, field)
    robots = poses.shape[1]
    colours = [_COLOURS[r % len(_COLOURS)] for r in range(robots)]
    for r in range(robots):
        axes.plot(
            poses[0, r, 0],
            poses[0, r, 1],
            marker="x",
            markersize=7,
            markeredgewidth=1.8,
            color=colours[r],
            alpha=0.6,
        )
    figure.suptitle(_title(title or f"{robots} robot(s)", 90), fontsize="small")
    # The axes' title keeps a line free for the cycle, drawn there frame by frame.
    axes.set_title(" ", fontsize="small")
    _legend(axes, field, moving=True)
    figure.tight_layout()
    trails = [
        axes.plot([], [], color=c, linewidth=0.9, alpha=0.6, animated=True)[0] for c in colours
    ]
    discs = [
        Circle((0.0, 0.0), radius, facecolor=c, edgecolor="black", linewidth=0.5, animated=True)
        for c in colours
    ]
    for disc in discs:
        axes.add_patch(disc)
    ticks = [axes.plot([], [], color="white", linewidth=1.5, animated=True)[0] for _ in colours]
    clock = axes.annotate(
        "",
        xy=(0.5, 1.0),
        xycoords="axes fraction",
        xytext=(0, rcParams["axes.titlepad"]),
        textcoords="offset points",
        ha="center",
        va="bottom",
        fontsize="small",
        animated=True,
    )
    canvas.draw()
    background = canvas.copy_from_bbox(figure.bbox)
    moving: list[Artist] = [*trails, *discs, *ticks, clock]

    def render(t: int) -> Image.Image:
        canvas.restore_region(background)
        start = max(0, t - trail)
        for r in range(robots):
            x, y, heading = poses[t, r]
            trails[r].set_data(poses[start : t + 1, r, 0], poses[start : t + 1, r, 1])
            discs[r].center = (x, y)
            angle = np.radians(heading)
            ticks[r].set_data([x, x + radius * np.cos(angle)], [y, y + radius * np.sin(angle)])
        clock.set_text(f"cycle {t:,} of {steps - 1:,}")
        for artist in moving:
            axes.draw_artist(artist)
        return Image.frombuffer(
            "RGBA", canvas.get_width_height(), canvas.buffer_rgba(), "raw", "RGBA", 0, 1
        ).convert("RGB")

    last = render(frames[-1])
    palette = last.quantize(colors=256, method=Image.Quantize.MEDIANCUT)
    images = [render(t).quantize(palette=palette, dither=Image.Dither.NONE) for t in frames[:-1]]
    images.append(last.quantize(palette=palette, dither=Image.Dither.NONE))
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(
        path,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        duration=round(1000 / fps),
        loop=0,
    )
    return len(frames)


@dataclass(frozen=True)
class Replay:
    """A replay of one automaton carried by every robot of a swarm.

    Attributes:
        field: the world it ran in.
        settings: the settings it ran with (task, sensor model and decisions).
        trajectory: what the engine recorded.
        groups: each robot's behaviour group, the whole replay taken as the window.
    """

    field: Field
    settings: Settings
    trajectory: Trajectory
    groups: list[Group]

    def counts(self) -> dict[str, list[float] | list[int] | list[str]]:
        """Per-robot fitness, collisions, gate passes, moving and blocked cycles and groups, as
        JSON lists."""
        t = self.trajectory
        return {
            "fitness": [float(f) for f in t.fitness],
            "collisions": [int(c) for c in t.collisions],
            "gate_passes": [int(g) for g in t.gate_passes],
            "moving_cycles": [int(m) for m in t.moving_cycles],
            "blocked_cycles": [int(b) for b in t.blocked_cycles],
            "groups": [g.value for g in self.groups],
        }


def replay(
    automaton: Automaton,
    field: Field,
    settings: Settings,
    robots: int = 1,
    cycles: int = 5000,
    seed: int = 1,
    engine: Engine = "kernel",
) -> Replay:
    """Run ``robots`` copies of an automaton without evolution, from random start poses.

    Args:
        automaton: the genome every robot carries.
        field: the world.
        settings: the run's settings (fitness by ``settings.task``).
        robots: swarm size.
        cycles: cycles to run.
        seed: seed of the start poses (uniform and non-overlapping, as in a run, with the
            settings' start_clearance and start_region).
        engine: "kernel" or "pymunk".

    Raises:
        EngineError: an unknown engine.
        PlacementError: the swarm does not fit into the field.
    """
    poses = initial_poses(
        field,
        robots,
        np.random.default_rng(seed),
        clearance=settings.start_clearance,
        region=settings.start_region,
        radius=settings.body_radius,
    )
    trajectory = simulate(field, poses, [automaton] * robots, settings, cycles, engine=engine)
    groups = classify_trajectory(
        trajectory.poses,
        trajectory.collisions,
        trajectory.gate_passes,
        trajectory.moving_cycles,
        [automaton] * robots,
        settings.record_interval,
    )
    return Replay(field, settings, trajectory, groups)
