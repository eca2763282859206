from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image
from typer.testing import CliRunner

from marbctl.cli import app
from marbctl.report.groups import GROUP_LABELS
from marbctl.world.field import Field
from tests.cli.tiny_study import tiny_database
from tests.report.test_groups_on_replays import AVOIDER

runner = CliRunner()


@pytest.fixture(scope="session")
def tiny_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tiny_database(tmp_path_factory)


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
