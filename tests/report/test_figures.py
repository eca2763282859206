from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from matplotlib.container import ErrorbarContainer
from matplotlib.figure import Figure

from marbctl.report.figures import (
    fitness_over_time_figure,
    fitness_point_description,
    grouped_bars_figure,
    parent_count_figure,
    phase_mean,
    phase_period,
    save,
)
from marbctl.report.tables import ReportRun, success_tables


def test_parent_count_figure_has_one_line_per_memory_genome_and_task(
    paper_runs: list[ReportRun], tmp_path: Path
) -> None:
    tables = success_tables(paper_runs)
    figure = parent_count_figure(tables, "trivial")
    fitness_axes, robots_axes = figure.axes
    assert len(fitness_axes.lines) == 4
    bars = [c for c in robots_axes.containers if isinstance(c, ErrorbarContainer)]
    assert len(bars) == 4
    for bar in bars:
        line = bar.lines[0]
        assert list(line.get_xdata()) == list(range(1, 11))
        # p = 1 never succeeds in the synthetic study: the first point of every line is 0.
        assert line.get_ydata()[0] == 0
    paths = save(figure, tmp_path / "figs", "fig8")
    assert [p.name for p in paths] == ["fig8.png", "fig8.svg"]
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"<svg" in paths[1].read_bytes()[:500]


def test_parent_count_figure_draws_the_tables_intervals_and_the_published_sets(
    paper_runs: list[ReportRun],
) -> None:
    tables = success_tables(paper_runs)
    figure = parent_count_figure(tables, "cross")
    robots_axes = figure.axes[1]
    rows = sorted(
        (
            r
            for r in tables.cells
            if r.cell.recombination == "cross"
            and r.cell.memory_genome
            and r.cell.task == "gate_passing"
        ),
        key=lambda r: r.cell.parents,
    )
    per_run = [r.summary.successful_robots / r.summary.runs for r in rows]
    bars = [c for c in robots_axes.containers if isinstance(c, ErrorbarContainer)]
    [bar] = [b for b in bars if list(b.lines[0].get_ydata()) == pytest.approx(per_run)]
    segments = bar.lines[2][0].get_segments()
    robots = rows[0].summary.robots / rows[0].summary.runs
    for segment, row in zip(segments, rows, strict=True):
        assert segment[0][1] == pytest.approx(row.summary.robot_rate.low * robots)
        assert segment[1][1] == pytest.approx(row.summary.robot_rate.high * robots)
    # One published level per set of Table 2, over p = 2..10.
    error_bars = {b.lines[2][0] for b in bars}
    levels = [c for c in robots_axes.collections if c not in error_bars]
    published = sorted(
        row.published[0] / 100 * robots
        for row in tables.sets
        if row.key.recombination == "cross" and row.published is not None
    )
    assert len(published) == 4
    assert sorted(float(c.get_segments()[0][0][1]) for c in levels) == pytest.approx(published)
    assert all(c.get_segments()[0][:, 0].tolist() == [2, 10] for c in levels)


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


def test_grouped_bars_of_a_partial_experiment_say_no_data_where_a_set_has_no_run() -> None:
    runs = [
        ReportRun(True, "gate_passing", "cross", 5, s, robots=4, successful_robots=2)
        for s in range(3)
    ]
    figure = grouped_bars_figure(success_tables(runs), "memory_genome")
    for axes in figure.axes:
        # One set of eight has runs: one bar, seven "no data" marks, no zero bars.
        assert len(axes.patches) == 1
        assert [t.get_text() for t in axes.texts].count("no data") == 7
    assert figure.axes[1].patches[0].get_height() == 50.0
    assert figure.axes[1].get_ylim() == (0.0, 105.0)


def test_fitness_over_time_draws_seeds_faint_and_the_mean_bold(tmp_path: Path) -> None:
    cycles = np.arange(1000, 6000, 1000)
    series = {1: (cycles, np.array([0.0, 1, 2, 3, 4])), 2: (cycles[:3], np.array([2.0, 3, 4]))}
    figure = fitness_over_time_figure(series, "MG, Gate Passing, trivial, p = 6")
    axes = figure.axes[0]
    faint, bold = axes.lines[:2], axes.lines[2]
    assert all(line.get_alpha() == pytest.approx(0.2) for line in faint)
    assert bold.get_linewidth() == 2.0
    # Records every 1000 cycles, evaporation every 300: a point is the mean of the three records
    # of the 3000 cycles up to it, and the bold mean at each cycle is over the seeds there.
    assert list(bold.get_xdata()) == [3000, 4000, 5000]
    assert list(bold.get_ydata()) == [2.0, 2.0, 3.0]
    assert "mean of the 3 records" in " ".join(t.get_text() for t in figure.texts)
    save(figure, tmp_path, "fig6", formats=("png",))
    assert (tmp_path / "fig6.png").stat().st_size > 1000


def test_fitness_over_time_shows_no_sawtooth_of_the_evaporation_phase() -> None:
    # The population does not change, but records fall 0, 100 and 200 cycles after an
    # evaporation in turn (cycle mod 3000 = 0, 1000, 2000), as in the paper's schedule.
    cycles = np.arange(1000, 81_000, 1000)
    sawtooth = np.array([1.4, 2.0, 2.6])[(cycles // 1000) % 3]
    figure = fitness_over_time_figure({1: (cycles, sawtooth)}, "flat")
    bold = figure.axes[0].lines[-1]
    assert np.ptp(bold.get_ydata()) == pytest.approx(0.0, abs=1e-12)
    assert bold.get_ydata()[0] == pytest.approx(2.0)


@given(
    interval=st.sampled_from([50, 100, 250, 300, 500, 1000, 1500]),
    t_evap=st.sampled_from([100, 150, 300, 400]),
    phases=st.lists(st.floats(0, 10), min_size=30, max_size=30),
)
def test_a_pattern_of_the_phase_averages_to_a_constant(
    interval: int, t_evap: int, phases: list[float]
) -> None:
    # A value that depends only on the record's place in the period: every point is the same.
    period = phase_period(interval, t_evap)
    n = period // interval
    cycles = np.arange(1, 3 * n + 2) * interval
    values = np.array([phases[(c // interval) % n % 30] for c in cycles])
    points, means = phase_mean(cycles, values, t_evap)
    assert len(points) == len(cycles) - n + 1
    assert np.allclose(means, means[0])


def test_the_point_description_says_when_no_averaging_is_needed() -> None:
    assert fitness_point_description(600, 300).startswith("each point is one record")
    assert "mean of the 10 records" in fitness_point_description(30, 300)


def test_svg_output_is_byte_stable(tmp_path: Path) -> None:
    def draw(directory: Path) -> bytes:
        figure = Figure()
        figure.add_subplot().bar([1, 2], [3, 4])
        (path,) = save(figure, directory, "bars", formats=("svg",))
        return path.read_bytes()

    assert draw(tmp_path / "a") == draw(tmp_path / "b")
