from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from marbctl.report.figures import (
    fitness_over_time_figure,
    grouped_bars_figure,
    parent_count_figure,
    save,
)
from marbctl.report.tables import ReportRun, success_tables


def test_parent_count_figure_has_one_line_per_memory_genome_and_task(
    paper_runs: list[ReportRun], tmp_path: Path
) -> None:
    tables = success_tables(paper_runs)
    figure = parent_count_figure(tables, "trivial")
    fitness_axes, robots_axes = figure.axes
    assert len(fitness_axes.lines) == len(robots_axes.lines) == 4
    for line in robots_axes.lines:
        assert list(line.get_xdata()) == list(range(1, 11))
    # p = 1 never succeeds in the synthetic study: the first point of every line is 0.
    assert all(line.get_ydata()[0] == 0 for line in robots_axes.lines)
    paths = save(figure, tmp_path / "figs", "fig8")
    assert [p.name for p in paths] == ["fig8.png", "fig8.svg"]
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"<svg" in paths[1].read_bytes()[:500]


def test_grouped_bars_show_both_sides_with_intervals(paper_runs: list[ReportRun]) -> None:
    tables = success_tables(paper_runs)
    for factor in ("memory_genome", "recombination"):
        figure = grouped_bars_figure(tables, factor)
        assert len(figure.axes) == 3
        runs_axes = figure.axes[0]
        heights = [bar.get_height() for bar in runs_axes.patches]
        assert len(heights) == 8
        expected = sorted(100 * row.summary.run_rate.estimate for row in tables.sets)
        assert sorted(heights) == pytest.approx(expected)
    with pytest.raises(ValueError, match="factor"):
        grouped_bars_figure(tables, "parents")


def test_grouped_bars_of_a_partial_experiment_draw_missing_sets_as_zero() -> None:
    runs = [
        ReportRun(True, "gate_passing", "cross", 5, s, robots=4, successful_robots=2)
        for s in range(3)
    ]
    figure = grouped_bars_figure(success_tables(runs), "memory_genome")
    heights = [bar.get_height() for bar in figure.axes[1].patches]
    assert heights.count(50.0) == 1 and heights.count(0.0) == 7


def test_fitness_over_time_draws_seeds_faint_and_the_mean_bold(tmp_path: Path) -> None:
    cycles = np.arange(1000, 6000, 1000)
    series = {1: (cycles, np.array([0.0, 1, 2, 3, 4])), 2: (cycles[:3], np.array([2.0, 3, 4]))}
    figure = fitness_over_time_figure(series, "MG, Gate Passing, trivial, p = 6")
    axes = figure.axes[0]
    faint, bold = axes.lines[:2], axes.lines[2]
    assert all(line.get_alpha() == pytest.approx(0.2) for line in faint)
    assert bold.get_linewidth() == 2.0
    # The mean at each cycle is over the seeds that recorded it.
    assert list(bold.get_ydata()) == [1.0, 2.0, 3.0, 3.0, 4.0]
    save(figure, tmp_path, "fig6", formats=("png",))
    assert (tmp_path / "fig6.png").stat().st_size > 1000


def test_svg_output_is_byte_stable(tmp_path: Path) -> None:
    def draw(directory: Path) -> bytes:
        figure = Figure()
        figure.add_subplot().bar([1, 2], [3, 4])
        (path,) = save(figure, directory, "bars", formats=("svg",))
        return path.read_bytes()

    assert draw(tmp_path / "a") == draw(tmp_path / "b")
