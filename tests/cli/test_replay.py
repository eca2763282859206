from __future__ import annotations

import json
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image
from typer.testing import CliRunner

from marbctl.cli import app
from marbctl.cli.replay import mating_text
from marbctl.engine.evolution import watch_run
from marbctl.engine.settings import Settings
from marbctl.report.groups import GROUP_LABELS
from marbctl.store.storage import RunRecord, Storage
from marbctl.world.field import Field
from tests.cli.tiny_study import mating_database, tiny_database
from tests.report.test_groups_on_replays import AVOIDER

runner = CliRunner()


@pytest.fixture(scope="session")
def tiny_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tiny_database(tmp_path_factory)


@pytest.fixture(scope="session")
def mating_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return mating_database(tmp_path_factory)


@pytest.fixture
def avoider(tmp_path: Path) -> Path:
    path = tmp_path / "avoider.json"
    path.write_text(json.dumps(AVOIDER.to_json()))
    return path


def test_json_counts_per_robot(avoider: Path) -> None:
    result = runner.invoke(
        app, ["replay", str(avoider), "--robots", "3", "--cycles", "1500", "--json"]
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert set(data) == {
        "fitness",
        "collisions",
        "gate_passes",
        "moving_cycles",
        "blocked_cycles",
        "groups",
    }
    assert all(len(v) == 3 for v in data.values())
    assert all(m > 1000 for m in data["moving_cycles"])  # it drives
    assert data["gate_passes"] == [0, 0, 0]  # the empty field has no gate


def test_the_same_seed_replays_the_same_and_both_engines_run(avoider: Path) -> None:
    args = ["replay", str(avoider), "--field", "gate", "--cycles", "300", "--json"]
    first = runner.invoke(app, [*args, "--seed", "4"]).output
    assert first == runner.invoke(app, [*args, "--seed", "4"]).output
    reference = runner.invoke(app, [*args, "--seed", "4", "--engine", "pymunk"])
    assert reference.exit_code == 0, reference.output
    assert len(json.loads(reference.output)["fitness"]) == 1


@pytest.mark.parametrize("suffix", [".png", ".svg", ".gif"])
def test_pictures_and_animations(avoider: Path, tmp_path: Path, suffix: str) -> None:
    out = tmp_path / f"path{suffix}"
    result = runner.invoke(
        app, ["replay", str(avoider), "--field", "complex", "--cycles", "12", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert f"wrote {out}" in result.output
    assert "robot 0: fitness" in result.output
    if suffix == ".svg":
        assert b"<svg" in out.read_bytes()[:400]
    else:
        assert Image.open(out).format == suffix[1:].upper()


def test_replay_a_stored_robot(tiny_db: Path) -> None:
    result = runner.invoke(
        app, ["replay", "1", "0", "--db", str(tiny_db), "--cycles", "200", "--robots", "2"]
    )
    assert result.exit_code == 0, result.output
    assert result.output.startswith("run 1 robot 0 (final, fitness")
    assert "robot 1: fitness" in result.output


def test_replay_errors(avoider: Path, tmp_path: Path) -> None:
    bad_suffix = runner.invoke(app, ["replay", str(avoider), "--out", str(tmp_path / "x.mp4")])
    assert bad_suffix.exit_code == 1 and ".png, .svg or .gif" in bad_suffix.output
    bad_field = runner.invoke(app, ["replay", str(avoider), "--field", "moon"])
    assert bad_field.exit_code == 1 and "unknown field 'moon'" in bad_field.output
    no_robots = runner.invoke(app, ["replay", str(avoider), "--robots", "0"])
    assert no_robots.exit_code == 2 and "--robots" in no_robots.output


def test_a_stored_robots_picture_names_the_run_robot_fitness_and_group(
    tiny_db: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import marbctl.report.trajectory as trajectory

    titles = []
    draw = trajectory.trajectory_figure

    def spy(field: Field, poses: np.ndarray, title: str = "", radius: float = 13.0) -> Figure:
        titles.append(title)
        return draw(field, poses, title, radius=radius)

    monkeypatch.setattr(trajectory, "trajectory_figure", spy)
    out = tmp_path / "r.png"
    result = runner.invoke(
        app, ["replay", "1", "0", "--db", str(tiny_db), "--cycles", "200", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    [title] = titles
    first, cell, replayed = title.splitlines()
    assert first.startswith("run 1, robot 0, its final genome: fitness ")
    assert any(label in first for label in GROUP_LABELS.values())
    assert cell.startswith(("MG, ", "no MG, ")) and ", seed " in cell
    assert replayed.startswith("replayed alone in the ")
    assert replayed.endswith(tuple(GROUP_LABELS.values()))
    assert Image.open(out).format == "PNG"


def _mating_run(db: Path) -> RunRecord:
    """A finished run of the tiny study whose robots reproduce (p = 3)."""
    with Storage(db, create=False) as storage:
        [experiment] = storage.experiments()
        return next(r for r in storage.runs(experiment.experiment_id) if r.parents == 3)


def _copy_with(db: Path, target: Path, statement: str, *values: object) -> Path:
    """A copy of ``db`` with one UPDATE applied."""
    source = sqlite3.connect(db)
    copy = sqlite3.connect(target)
    source.backup(copy)
    source.close()
    copy.execute(statement, values)
    assert copy.total_changes > 0
    copy.commit()
    copy.close()
    return target


def test_evolution_json_lists_the_matings_watch_run_finds(tiny_db: Path) -> None:
    run = _mating_run(tiny_db)
    args = ["replay", str(run.run_id), "--evolution", "--from", "301", "--cycles", "400"]
    result = runner.invoke(app, [*args, "--json", "--db", str(tiny_db)])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    watch = watch_run(Settings.model_validate(run.settings), run.seed, 301, 400)
    assert (data["run"], data["first"], data["last"], data["cycles"]) == (run.run_id, 301, 700, 400)
    assert data["stored_fitness_matches"] is True
    assert data["matings"] == [
        {
            "cycle": m.cycle,
            "robot": m.robot,
            "parents": list(m.parents),
            "source": m.source,
            "received": m.received,
        }
        for m in watch.matings
    ]
    # Two clock reproductions (cycles 400 and 600) of all four robots, each in a group of three.
    assert [m["cycle"] for m in data["matings"]] == [400] * 4 + [600] * 4
    assert [m["robot"] for m in data["matings"]] == [0, 1, 2, 3] * 2
    assert all(len(m["parents"]) == 3 for m in data["matings"])
    robots = data["robots"]
    assert robots["fitness"] == [float(f) for f in watch.trajectory.fitness]
    assert robots["matings"] == [2, 2, 2, 2]
    assert sum(robots["genome_bytes"]) == sum(m.received for m in watch.matings)
    assert all(0 <= m <= 400 for m in robots["moving_cycles"])


def test_evolution_prints_each_robots_window(tiny_db: Path) -> None:
    run = _mating_run(tiny_db)
    result = runner.invoke(
        app, ["replay", str(run.run_id), "--evolution", "--cycles", "250", "--db", str(tiny_db)]
    )
    assert result.exit_code == 0, result.output
    header, *robots = result.stdout.splitlines()
    assert header.startswith(f"run {run.run_id}: its own evolution over cycles 1-250 of 2,000")
    assert header.endswith(" bytes of genome received") and "4 matings" in header
    assert len(robots) == 4
    assert (
        robots[2].startswith("robot 2: fitness ") and "at the window's end, 1 matings" in robots[2]
    )
    assert "% and blocked " in robots[2] and "warning" not in result.output


def test_evolution_picture_marks_every_mating(
    mating_db: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import marbctl.report.trajectory as trajectory

    figures: list[Figure] = []
    draw = trajectory.trajectory_figure

    def spy(*args: Any, **kwargs: Any) -> Figure:
        figure = draw(*args, **kwargs)
        figures.append(figure)
        return figure

    monkeypatch.setattr(trajectory, "trajectory_figure", spy)
    out = tmp_path / "watch.png"
    args = ["replay", "2", "1", "--evolution", "--from", "101", "--cycles", "600"]
    result = runner.invoke(app, [*args, "--out", str(out), "--db", str(mating_db)])
    assert result.exit_code == 0, result.output
    assert f"wrote {out}" in result.output and Image.open(out).format == "PNG"
    with Storage(mating_db, create=False) as storage:
        run = storage.get_run(2)
    watch = watch_run(Settings.model_validate(run.settings), run.seed, 101, 600)
    assert len(watch.matings) > 3
    [figure] = figures
    axes = figure.axes[0]
    [rings] = [line for line in axes.lines if line.get_gid() == "matings"]
    poses = watch.trajectory.poses
    assert rings.get_xydata().tolist() == [
        poses[m.cycle - 101 + 1, m.robot, :2].tolist() for m in watch.matings
    ]
    # Cross: the robot receives every partner's genome, a line to each.
    [partners] = [c for c in axes.collections if c.get_gid() == "mating partners"]
    assert [s.tolist() for s in partners.get_segments()] == [
        [poses[m.cycle - 100, m.robot, :2].tolist(), poses[m.cycle - 100, p, :2].tolist()]
        for m in watch.matings
        for p in m.parents[1:]
    ]
    legend = [t.get_text() for t in axes.get_legend().get_texts()]
    assert f"mating: received a child ({len(watch.matings)} in window)" in legend
    assert "partner" in legend and "robot 1's path" in legend
    title = axes.get_title().splitlines()
    assert (
        title[0]
        == f"run 2, its own evolution over cycles 101-700 of 1,000: 5 robots, seed {run.seed}"
    )
    assert title[1] == (
        "MG, Collision Avoidance, cross, p = 3, mating by encounter within 125 mm, at most every "
        "200 cycles"
    )
    received = sum(m.received for m in watch.matings)
    assert (
        title[2]
        == f"{len(watch.matings)} matings in the window, {received:,} bytes of genome received"
    )
    mine = [m for m in watch.matings if m.robot == 1]
    assert title[3].startswith("robot 1 (dark): fitness ")
    assert title[3].endswith(
        f", {len(mine)} matings, {sum(m.received for m in mine)} bytes of genome received"
    )


def test_evolution_animation(tiny_db: Path, tmp_path: Path) -> None:
    run = _mating_run(tiny_db)
    out = tmp_path / "watch.gif"
    args = ["replay", str(run.run_id), "--evolution", "--from", "1900", "--out", str(out)]
    result = runner.invoke(app, [*args, "--json", "--db", str(tiny_db)])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["cycles"] == 101  # the window ends with the run
    assert f"wrote {out} (102 frames)" in result.stderr
    assert Image.open(out).n_frames == 102


def test_evolution_warns_when_the_stored_fitness_differs(tiny_db: Path, tmp_path: Path) -> None:
    run = _mating_run(tiny_db)
    db = _copy_with(
        tiny_db,
        tmp_path / "other.db",
        "UPDATE automata SET fitness = fitness + 1 WHERE run_id = ? AND kind = 'final' "
        "AND robot = 2",
        run.run_id,
    )
    commit = "ab" * 20
    _copy_with(db, tmp_path / "older.db", "UPDATE runs SET git_commit = ?", commit)
    args = ["replay", str(run.run_id), "--evolution", "--cycles", "100", "--json"]
    result = runner.invoke(app, [*args, "--db", str(tmp_path / "older.db")])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["stored_fitness_matches"] is False
    assert result.stderr.startswith(f"warning: the re-run of run {run.run_id} does not end with")
    assert "(1 of 4 robots differ)" in result.stderr
    assert f"the run was made by commit {commit} (marbctl " in result.stderr


def test_evolution_refuses_settings_this_marbctl_does_not_take(
    tiny_db: Path, tmp_path: Path
) -> None:
    run = _mating_run(tiny_db)
    settings = json.dumps({**run.settings, "retired_setting": 1})
    db = _copy_with(
        tiny_db,
        tmp_path / "old.db",
        "UPDATE runs SET settings_json = ? WHERE run_id = ?",
        settings,
        run.run_id,
    )
    result = runner.invoke(app, ["replay", str(run.run_id), "--evolution", "--db", str(db)])
    assert result.exit_code == 1, result.output
    assert result.stderr.startswith(
        f"error: run {run.run_id} holds settings this marbctl does not take (it was made by commit "
    )
    assert "Extra inputs are not permitted" in result.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["{file}", "--evolution"], "--evolution needs RUN, the id of a stored run, not a file"),
        (["{run}", "--evolution", "--from", "0"], "--from 0: run {run} has cycles 1..2,000"),
        (["{run}", "--evolution", "--from", "2001"], "--from 2001: run {run} has cycles 1..2,000"),
        (["{run}", "--from", "5"], "--from is the first cycle of an --evolution window"),
        (["{run}", "0", "--from", "5"], "add --evolution"),
        (["{run}", "--evolution", "--robots", "3", "--seed", "2"], "leave out --robots, --seed"),
        (["{run}", "0", "--evolution", "--memory"], "leave out --memory"),
        (["{run}", "--evolution", "--field", "gate"], "leave out --field"),
        (["{run}", "4", "--evolution"], "ROBOT 4: run {run} has robots 0..3"),
        (["999", "--evolution"], "no run 999 in "),
        (["{run}", "--evolution", "--out", "x.mp4"], "x.mp4: expected a .png, .svg or .gif file"),
    ],
)
def test_evolution_errors(tiny_db: Path, avoider: Path, args: list[str], message: str) -> None:
    run = str(_mating_run(tiny_db).run_id)
    filled = [a.format(file=avoider, run=run) for a in args]
    result = runner.invoke(app, ["replay", *filled, "--db", str(tiny_db)])
    assert result.exit_code == 1, result.output
    assert result.stderr.startswith("error: ") and message.format(run=run) in result.stderr


def test_the_title_names_the_mating_mode() -> None:
    assert mating_text(Settings()) == "mating by the clock every 200 cycles"
    encounter = Settings(mating="encounter", mating_range=90.0, mating_interval=150)
    assert mating_text(encounter) == "mating by encounter within 90 mm, at most every 150 cycles"
    assert mating_text(Settings(parents=1)) == "no reproduction"
