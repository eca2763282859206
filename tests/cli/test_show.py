from __future__ import annotations

import json
import shutil
import stat
from pathlib import Path

import pytest
from typer.testing import CliRunner

from marbctl.cli import app
from tests.cli.tiny_study import tiny_database
from tests.report.test_automaton_view import FIG16_LIKE

runner = CliRunner()


@pytest.fixture
def fig16(tmp_path: Path) -> Path:
    path = tmp_path / "fig16.json"
    path.write_text(json.dumps(FIG16_LIKE), encoding="utf-8")
    return path


def test_text_marks_the_initial_state_and_dead_parts(fig16: Path) -> None:
    result = runner.invoke(app, ["show-automaton", str(fig16)])
    assert result.exit_code == 0, result.output
    assert "*1 Move 5" in result.output
    assert "[never fires: unsatisfiable]" in result.output
    assert "5 Move 9   [unreachable]" in result.output


@pytest.mark.parametrize(
    ("fmt", "marker"),
    [
        ("dot", "digraph marb {"),
        ("mermaid", "flowchart LR"),
        ("json", '"initial": 1'),
    ],
)
def test_text_formats(fig16: Path, fmt: str, marker: str) -> None:
    result = runner.invoke(app, ["show-automaton", str(fig16), "--format", fmt])
    assert result.exit_code == 0, result.output
    assert marker in result.output


def test_simplify_drops_the_dead_parts(fig16: Path, tmp_path: Path) -> None:
    out = tmp_path / "simple.json"
    result = runner.invoke(
        app, ["show-automaton", str(fig16), "--simplify", "--format", "json", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    simplified = json.loads(out.read_text())
    assert [s["id"] for s in simplified["states"]] == [1, 2]
    text = runner.invoke(app, ["show-automaton", str(fig16), "--simplify"]).output
    assert "simplified from 5 states and 8 transitions to 2 and 1" in text


def test_png_and_svg_without_graphviz_are_drawn_with_matplotlib(
    fig16: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    assert shutil.which("dot") is None
    png = tmp_path / "x.png"
    result = runner.invoke(app, ["show-automaton", str(fig16), "--out", str(png)])
    assert result.exit_code == 0, result.output
    assert "drawn with matplotlib" in result.output
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and b"digraph" not in data
    svg = tmp_path / "x.svg"
    result = runner.invoke(
        app, ["show-automaton", str(fig16), "--format", "svg", "--out", str(svg)]
    )
    assert result.exit_code == 0, result.output
    text = svg.read_text()
    assert "<svg" in text and "digraph" not in text and "#9e9e9e" in text


@pytest.mark.parametrize(
    ("name", "marker"),
    [("a.dot", "digraph marb {"), ("a.mmd", "flowchart LR"), ("a.json", '"initial": 1')],
)
def test_out_alone_takes_the_format_from_its_extension(
    fig16: Path, tmp_path: Path, name: str, marker: str
) -> None:
    out = tmp_path / name
    result = runner.invoke(app, ["show-automaton", str(fig16), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert marker in out.read_text()


def test_an_extension_that_contradicts_the_format_or_names_none_is_refused(
    fig16: Path, tmp_path: Path
) -> None:
    out = tmp_path / "a.png"
    result = runner.invoke(
        app, ["show-automaton", str(fig16), "--format", "dot", "--out", str(out)]
    )
    assert result.exit_code == 1
    assert "the extension says png, --format says dot" in result.output
    assert not out.exists()
    unknown = runner.invoke(app, ["show-automaton", str(fig16), "--out", str(tmp_path / "a.xyz")])
    assert unknown.exit_code == 1 and "no format for the extension '.xyz'" in unknown.output
    # An extension of no known format is fine when --format says what to write.
    named = runner.invoke(
        app, ["show-automaton", str(fig16), "--format", "dot", "--out", str(tmp_path / "a.xyz")]
    )
    assert named.exit_code == 0 and (tmp_path / "a.xyz").read_text().startswith("digraph")


def test_svg_and_png_go_through_dot(
    fig16: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A stand-in for Graphviz: records its arguments and input, writes a tiny "image".
    fake = tmp_path / "dot"
    fake.write_text(
        '#!/bin/sh\necho "$1" > "$(dirname "$0")/args"\n'
        'cat > "$(dirname "$0")/input"\nprintf "<svg>image</svg>"\n'
    )
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setattr(shutil, "which", lambda name: str(fake) if name == "dot" else None)
    for fmt in ("svg", "png"):
        out = tmp_path / f"fig.{fmt}"
        result = runner.invoke(app, ["show-automaton", str(fig16), "--out", str(out)])
        assert result.exit_code == 0, result.output
        assert "laid out by Graphviz" in result.output
        assert out.read_bytes() == b"<svg>image</svg>"
        assert (tmp_path / "args").read_text().strip() == f"-T{fmt}"
        assert (tmp_path / "input").read_text().startswith("digraph marb {")


def test_a_failing_dot_is_reported(
    fig16: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fake = tmp_path / "dot"
    fake.write_text('#!/bin/sh\ncat > /dev/null\necho "syntax error" >&2\nexit 3\n')
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setattr(shutil, "which", lambda name: str(fake))
    result = runner.invoke(
        app, ["show-automaton", str(fig16), "--format", "png", "--out", str(tmp_path / "x.png")]
    )
    assert result.exit_code == 1 and "syntax error" in result.output


def test_bad_arguments_are_clean_errors(tmp_path: Path) -> None:
    missing = runner.invoke(app, ["show-automaton", str(tmp_path / "nope.json")])
    assert missing.exit_code == 1 and "no automaton file" in missing.output
    bad = tmp_path / "bad.json"
    bad.write_text('{"initial": 1, "states": []}')
    invalid = runner.invoke(app, ["show-automaton", str(bad)])
    assert invalid.exit_code == 1 and "initial state 1 does not exist" in invalid.output
    run = runner.invoke(app, ["show-automaton", "abc", "3", "--db", str(tmp_path / "x.db")])
    assert run.exit_code == 1 and "RUN must be a run id" in run.output
    nodb = runner.invoke(app, ["show-automaton", "1", "0", "--db", str(tmp_path / "x.db")])
    assert nodb.exit_code == 1 and "no database" in nodb.output


@pytest.fixture(scope="session")
def tiny_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tiny_database(tmp_path_factory)


def test_a_stored_robot_and_its_memory_genome(tiny_db: Path) -> None:
    final = runner.invoke(app, ["show-automaton", "1", "2", "--db", str(tiny_db)])
    assert final.exit_code == 0, final.output
    assert final.output.startswith("run 1 robot 2 (final, fitness")
    as_json = runner.invoke(
        app, ["show-automaton", "1", "2", "--db", str(tiny_db), "--format", "json"]
    )
    assert "initial" in json.loads(as_json.output)
    memory = runner.invoke(app, ["show-automaton", "1", "2", "--memory", "--db", str(tiny_db)])
    assert memory.exit_code in (0, 1)
    if memory.exit_code == 0:
        assert "(memory, fitness" in memory.output
    else:
        assert "has no stored Memory Genome" in memory.output


def test_stored_robots_that_do_not_exist(tiny_db: Path) -> None:
    no_run = runner.invoke(app, ["show-automaton", "999", "0", "--db", str(tiny_db)])
    assert no_run.exit_code == 1 and "no run 999" in no_run.output
    no_robot = runner.invoke(app, ["show-automaton", "1", "9", "--db", str(tiny_db)])
    assert no_robot.exit_code == 1 and "robots 0..3, not robot 9" in no_robot.output


@pytest.mark.skipif(shutil.which("dot") is None, reason="Graphviz is not installed")
def test_the_real_graphviz_lays_out_the_dot_text(fig16: Path, tmp_path: Path) -> None:
    out = tmp_path / "fig16.svg"
    result = runner.invoke(
        app, ["show-automaton", str(fig16), "--format", "svg", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    svg = out.read_text()
    assert "<svg" in svg and "1: Move 5" in svg and "#9e9e9e" in svg
