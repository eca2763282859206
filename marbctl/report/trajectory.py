"""Replays drawn like the paper's Fig. 12-15: the field, its walls and gate, the start, the path.

:func:`replay` runs copies of one automaton without evolution; :func:`trajectory_figure` draws a
still picture (saved as PNG or SVG), :func:`save_animation` a GIF of the swarm moving
(matplotlib's Agg canvas, written by Pillow, which comes with matplotlib). A window of a run's own
evolution (:func:`marbctl.engine.evolution.watch_run`) is drawn the same way, with its matings
marked (:func:`mating_marks`).
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import rcParams
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle
from matplotlib.transforms import ScaledTranslation
from PIL import Image

from marbctl.engine.evolution import Mating, Watch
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

#: The paths of the robots beside a highlighted one.
_OTHER_COLOUR = "#8c8c8c"

#: Matings: a ring where the receiving robot was, thin lines to the partners it received from.
_MATING_COLOUR = "#c51b7d"
#: How a mating is marked: a ring where the robot that received the child was.
_MATING_MARK: dict[str, Any] = {
    "marker": "o",
    "markersize": 7,
    "markerfacecolor": "none",
    "markeredgecolor": _MATING_COLOUR,
    "markeredgewidth": 1.2,
    "linestyle": "none",
}

#: Frames over which a mating's ring fades in an animation.
MATING_FRAMES = 6

#: Frames of an animation by default at most; longer replays skip cycles between frames.
MAX_FRAMES = 200


class TrajectoryFormatError(MarbctlError, ValueError):
    """An output path whose suffix is not a picture or animation format."""


def check_replay_path(path: Path | None) -> None:
    """Refuse, before anything runs, an output path a replay cannot write (None: no output).

    Raises:
        TrajectoryFormatError: a suffix other than .png, .svg or .gif.
    """
    if path is not None and path.suffix.lower() not in (".png", ".svg", ".gif"):
        raise TrajectoryFormatError(f"{path}: expected a .png, .svg or .gif file")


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


@dataclass(frozen=True)
class MatingMark:
    """A mating as it is drawn.

    Attributes:
        row: the row of the poses at which it happened (the poses after its cycle).
        robot: the robot that received a child.
        partners: the robots whose genomes it received.
    """

    row: int
    robot: int
    partners: tuple[int, ...]


def received_from(mating: Mating, recombination: str) -> tuple[int, ...]:
    """The partners whose genomes a robot received in a mating (docs/spec.md §6).

    Under trivial reproduction the robot receives the genome of the best parent, nothing when
    that is itself; under Cross it receives every partner's genome.
    """
    if recombination == "cross":
        return mating.parents[1:]
    return () if mating.source == mating.robot else (mating.source,)


def mating_marks(watch: Watch, recombination: str) -> list[MatingMark]:
    """The matings of a watched window, at the rows of its poses.

    Args:
        watch: the window.
        recombination: the run's reproduction operator ("trivial" or "cross").
    """
    return [
        MatingMark(m.cycle - watch.first + 1, m.robot, received_from(m, recombination))
        for m in watch.matings
    ]


def _path_colours(robots: int, highlight: int | None) -> list[tuple[str, float]]:
    """Each robot's path colour and opacity: a colour each, the first the darkest (the others
    paler when colours repeat), or the highlighted robot dark and the others gray."""
    if highlight is None:
        return [
            (_COLOURS[r % len(_COLOURS)], 1.0 if r == 0 or robots <= len(_COLOURS) else 0.5)
            for r in range(robots)
        ]
    return [(_COLOURS[0], 1.0) if r == highlight else (_OTHER_COLOUR, 0.6) for r in range(robots)]


def _mating_handles(matings: int) -> list[Artist]:
    """The legend's entries for the marks of matings."""
    return [
        Line2D([], [], **_MATING_MARK, label=f"mating: received a child ({matings:,} in window)"),
        Line2D([], [], color=_MATING_COLOUR, linewidth=0.8, label="partner"),
    ]


def _legend(
    axes: Axes,
    field: Field,
    moving: bool,
    highlight: int | None = None,
    matings: int | None = None,
) -> None:
    """A legend half an inch under the field (below its axis label) for the marks it uses.

    Args:
        axes: the field's axes.
        field: the world (its gate gets an entry).
        moving: an animation (trails and robots) rather than a still picture (paths and ends).
        highlight: the robot drawn dark among gray ones, if any.
        matings: the number of matings marked, None where none are.
    """
    path = "trail" if moving else "path"
    handles: list[Artist] = [
        Line2D(
            [],
            [],
            color=_COLOURS[0],
            linewidth=1.0,
            label=path if highlight is None else f"robot {highlight}'s {path}",
        ),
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
    if highlight is not None:
        handles.insert(
            1, Line2D([], [], color=_OTHER_COLOUR, linewidth=1.0, label=f"other robots' {path}s")
        )
    if field.gate is not None:
        handles.append(
            Line2D([], [], color=_GATE_COLOUR, linestyle=":", linewidth=2.0, label="gate opening")
        )
    if matings is not None:
        handles.extend(_mating_handles(matings))
    below = axes.transAxes + ScaledTranslation(0, -0.5, axes.figure.dpi_scale_trans)
    axes.legend(
        handles=handles,
        loc="upper center",
        bbox_to_anchor=(0.5, 0.0),
        bbox_transform=below,
        # One row as long as it fits the field's width, rows of four beyond.
        ncol=len(handles) if len(handles) <= 5 else 4,
        fontsize="small",
        frameon=False,
    )


def _title(text: str, width: int) -> str:
    """Each line of the title wrapped to ``width`` characters, so none runs off the figure."""
    return "\n".join(textwrap.fill(line, width) for line in text.splitlines())


def _check_marks(
    poses: np.ndarray, highlight: int | None, marks: Sequence[MatingMark] | None
) -> None:
    steps, robots = poses.shape[:2]
    if highlight is not None and not 0 <= highlight < robots:
        raise ValueError(f"highlight: expected a robot in 0..{robots - 1}, got {highlight}")
    for mark in marks or ():
        if not 0 <= mark.row < steps or not all(
            0 <= r < robots for r in (mark.robot, *mark.partners)
        ):
            raise ValueError(f"mating mark {mark}: outside poses of shape {poses.shape}")


def _draw_matings(axes: Axes, poses: np.ndarray, marks: Sequence[MatingMark]) -> None:
    """Each mating as a ring where the receiving robot was and thin lines to its partners."""
    segments = [[poses[m.row, m.robot, :2], poses[m.row, p, :2]] for m in marks for p in m.partners]
    axes.add_collection(
        LineCollection(
            segments, colors=_MATING_COLOUR, linewidths=0.7, alpha=0.8, gid="mating partners"
        )
    )
    axes.plot(
        [poses[m.row, m.robot, 0] for m in marks],
        [poses[m.row, m.robot, 1] for m in marks],
        **_MATING_MARK,
        gid="matings",
    )


def trajectory_figure(
    field: Field,
    poses: np.ndarray,
    title: str = "",
    radius: float = ROBOT_RADIUS_MM,
    highlight: int | None = None,
    matings: Sequence[MatingMark] | None = None,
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
        highlight: a robot to draw dark, on top of the others drawn gray.
        matings: the matings of a watched window of evolution, drawn as rings where the
            receiving robot was and lines to its partners; None for a replay without evolution.

    Raises:
        ValueError: poses of the wrong shape, a highlight or mating outside them.
    """
    poses = _check_poses(poses)
    _check_marks(poses, highlight, matings)
    robots = poses.shape[1]
    figure = Figure(figsize=(9, 9 * field.height / field.width + 1.4))
    axes = figure.subplots()
    draw_field(axes, field)
    colours = _path_colours(robots, highlight)
    for r in range(robots):
        colour, alpha = colours[r]
        # The highlighted robot's path over the others' and the matings' marks.
        axes.plot(
            poses[:, r, 0],
            poses[:, r, 1],
            color=colour,
            linewidth=1.0,
            alpha=alpha,
            zorder=3 if r == highlight else 2,
        )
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
    if matings is not None:
        _draw_matings(axes, poses, matings)
    cycles = poses.shape[0] - 1
    text = title or f"{robots} robot{'s' if robots > 1 else ''}, {cycles} cycles"
    axes.set_title(_title(text, 100), fontsize="medium")
    _legend(axes, field, moving=False, highlight=highlight, matings=_count(matings))
    figure.tight_layout()
    return figure


def _count(matings: Sequence[MatingMark] | None) -> int | None:
    return None if matings is None else len(matings)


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
    highlight: int | None = None,
    matings: Sequence[MatingMark] | None = None,
    first: int | None = None,
) -> int:
    """Write a GIF of the swarm: robots as discs with a heading tick and a fading trail.

    The field, its legend and the title are drawn once; each frame restores that background and
    draws only the robots, their trails, the matings and the cycle over it (matplotlib's
    blitting), and Pillow maps every frame onto one palette taken from the last frame, so no
    frame pays for a full render or its own colour quantisation. A mating appears in the first
    frame at or after it, as a ring where the receiving robot was with lines to its partners,
    and fades out over :data:`MATING_FRAMES` frames.

    Args:
        field: the world.
        poses: (cycles + 1, robots, 3) as for :func:`trajectory_figure`.
        path: the .gif file.
        fps: frames per second of the GIF.
        trail: cycles of path drawn behind each robot.
        max_frames: frames at most (plus the last pose); longer replays skip cycles.
        radius: the robots' body radius, mm (the run's ``body_radius``).
        title: the animation's title, one or more lines, as for :func:`trajectory_figure`.
        highlight: a robot to draw dark, the others gray.
        matings: the matings of a watched window of evolution; None for a replay without it.
        first: for a watched window, the run's cycle of the poses' row 1: the clock then shows
            the run's cycles.

    Returns:
        The number of frames written.

    Raises:
        TrajectoryFormatError: the path is not a .gif.
        ValueError: poses of the wrong shape, a highlight or mating outside them.
    """
    if path.suffix.lower() != ".gif":
        raise TrajectoryFormatError(f"{path}: expected a .gif file for an animation")
    poses = _check_poses(poses)
    steps = poses.shape[0]
    robots = poses.shape[1]
    _check_marks(poses, highlight, matings)
    marks = list(matings or ())
    every = max(1, -(-steps // max_frames))
    frames = list(range(0, steps, every))
    if frames[-1] != steps - 1:
        frames.append(steps - 1)
    figure = Figure(figsize=(7.2, 7.2 * field.height / field.width + 1.5), dpi=100)
    canvas = FigureCanvasAgg(figure)
    axes = figure.subplots()
    draw_field(axes, field)
    if highlight is None:
        colours = [_COLOURS[r % len(_COLOURS)] for r in range(robots)]
    else:
        colours = [_COLOURS[0] if r == highlight else _OTHER_COLOUR for r in range(robots)]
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
    _legend(axes, field, moving=True, highlight=highlight, matings=_count(matings))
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
    rings = axes.scatter(
        np.empty(0), np.empty(0), s=120.0, facecolors="none", linewidths=1.5, animated=True
    )
    partners = LineCollection([], linewidths=0.8, animated=True)
    axes.add_collection(partners)
    # A mating shows from the first frame at or after it for MATING_FRAMES frames.
    fade = MATING_FRAMES * every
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
    moving: list[Artist] = [partners, rings, *trails, *discs, *ticks, clock]
    red, green, blue = to_rgb(_MATING_COLOUR)

    def show_matings(t: int) -> None:
        """The rings and partner lines of the matings shown at pose row t, older ones paler and
        wider."""
        shown = [m for m in marks if m.row <= t < m.row + fade]
        ages = [(t - m.row) / fade for m in shown]
        faded = [(red, green, blue, 1.0 - age) for age in ages]
        rings.set_offsets(np.array([poses[m.row, m.robot, :2] for m in shown]).reshape(-1, 2))
        rings.set_edgecolor(faded)
        rings.set_sizes(120.0 * (1.0 + np.array(ages)))
        partners.set_segments(
            [[poses[m.row, m.robot, :2], poses[m.row, p, :2]] for m in shown for p in m.partners]
        )
        partners.set_colors([faded[i] for i, m in enumerate(shown) for _ in m.partners])

    def render(t: int) -> Image.Image:
        canvas.restore_region(background)
        show_matings(t)
        start = max(0, t - trail)
        for r in range(robots):
            x, y, heading = poses[t, r]
            trails[r].set_data(poses[start : t + 1, r, 0], poses[start : t + 1, r, 1])
            discs[r].center = (x, y)
            angle = np.radians(heading)
            ticks[r].set_data([x, x + radius * np.cos(angle)], [y, y + radius * np.sin(angle)])
        if first is None:
            clock.set_text(f"cycle {t:,} of {steps - 1:,}")
        else:
            clock.set_text(f"cycle {first + t - 1:,} ({t:,} of {steps - 1:,} in the window)")
        for artist in moving:
            axes.draw_artist(artist)
        return Image.frombuffer(
            "RGBA", canvas.get_width_height(), canvas.buffer_rgba(), "raw", "RGBA", 0, 1
        ).convert("RGB")

    last = render(frames[-1])
    palette = _palette(last, _mating_shades() if matings is not None else [])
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


def _mating_shades(count: int = 2 * MATING_FRAMES) -> list[tuple[int, int, int]]:
    """The colours of a fading mating over white, from opaque to nearly gone."""
    rgb = np.array(to_rgb(_MATING_COLOUR))
    shades = [255 * (a * rgb + (1 - a)) for a in np.linspace(1.0, 1.0 / count, count)]
    return [(round(r), round(g), round(b)) for r, g, b in shades]


def _palette(last: Image.Image, extra: Sequence[tuple[int, int, int]]) -> Image.Image:
    """An animation's one palette: the last frame's colours (median cut), and ``extra`` colours
    that other frames show and the last may lack."""
    palette = last.quantize(colors=256 - len(extra), method=Image.Quantize.MEDIANCUT)
    if extra:
        colours = (palette.getpalette() or [])[: 3 * (256 - len(extra))]
        palette.putpalette(colours + [c for rgb in extra for c in rgb])
    return palette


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


def watch_counts(watch: Watch) -> dict[str, list[float] | list[int]]:
    """Per robot over a watched window of evolution, as JSON lists: fitness at its end, matings
    it received a child in, bytes of genome received, collisions, gate passes, moving and
    blocked cycles."""
    t = watch.trajectory
    robots = t.poses.shape[1]
    matings = [0] * robots
    received = [0] * robots
    for m in watch.matings:
        matings[m.robot] += 1
        received[m.robot] += m.received
    return {
        "fitness": [float(f) for f in t.fitness],
        "matings": matings,
        "genome_bytes": received,
        "collisions": [int(c) for c in t.collisions],
        "gate_passes": [int(g) for g in t.gate_passes],
        "moving_cycles": [int(m) for m in t.moving_cycles],
        "blocked_cycles": [int(b) for b in t.blocked_cycles],
    }
