"""The validate, run, status and db commands through typer's CliRunner."""

from __future__ import annotations

import io
import sqlite3
from pathlib import Path

import pytest
from rich.console import Console
from rich.progress import Progress
from typer.testing import CliRunner

from marbctl.cli import app
from marbctl.cli.run import _ProgressBar, progress_columns
from marbctl.store import migration
from marbctl.store.migration import head_revision

ROOT = Path(__file__).resolve().parents[2]

STUDY = """\
name = "cli"
seeds = 2
base_seed = 4

[settings]
robots = 3
cycles = 1000
record_interval = 500

[grid]
parents = [1, 2]
"""


@pytest.fixture
def cli() -> CliRunner:
    return CliRunner()


@pytest.fixture
def study(tmp_path: Path) -> Path:
    path = tmp_path / "cli.toml"
    path.write_text(STUDY)
    return path


def test_validate_prints_the_grid_runs_steps_and_estimate(cli: CliRunner) -> None:
    result = cli.invoke(
        app, ["validate", str(ROOT / "experiments" / "paper2010.toml"), "--workers", "2"]
    )
    assert result.exit_code == 0, result.output
    out = result.output
    assert "valid" in out
    assert "parents: 1, 2, 3, 4, 5, 6, 7, 8, 9, 10 (10)" in out
    assert "cells        80" in out and "runs         2080" in out
    assert "robot-steps  4,326,400,000" in out
    assert "on 2 workers" in out and "robot-steps/s per worker" in out


def test_validate_reports_errors_with_file_and_line(cli: CliRunner, tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(STUDY.replace("parents = [1, 2]", "parents = []"))
    result = cli.invoke(app, ["validate", str(bad)])
    assert result.exit_code == 1
    assert f"{bad}:11: grid.parents: List should have at least 1 item" in result.output
    assert "Traceback" not in result.output


def test_run_then_status_then_a_no_op(cli: CliRunner, study: Path, tmp_path: Path) -> None:
    db = tmp_path / "marb.db"
    first = cli.invoke(app, ["run", str(study), "--db", str(db), "--workers", "1"])
    assert first.exit_code == 0, first.output
    assert "4 runs finished and 0 failed now; 4 of 4 finished" in first.output
    again = cli.invoke(app, ["run", str(study), "--db", str(db)])
    assert again.exit_code == 0
    assert "is finished: all 4 runs are in" in again.output and "nothing to do" in again.output
    status = cli.invoke(app, ["status", "--db", str(db)])
    assert status.exit_code == 0
    line = next(row for row in status.output.splitlines() if "cli" in row and "%" in row)
    assert line.split() == ["cli", "4", "0", "0", "4", "0", "0", "100.0", "%"]


def test_a_changed_file_is_refused(cli: CliRunner, study: Path, tmp_path: Path) -> None:
    db = tmp_path / "marb.db"
    assert cli.invoke(app, ["run", str(study), "--db", str(db), "--workers", "1"]).exit_code == 0
    study.write_text(STUDY.replace("parents = [1, 2]", "parents = [1, 3]"))
    result = cli.invoke(app, ["run", str(study), "--db", str(db)])
    assert result.exit_code == 1
    assert "error: experiment 'cli'" in result.output and "[grid]" in result.output
    assert "new `name`" in result.output


def test_failed_runs_give_a_non_zero_exit(cli: CliRunner, study: Path, tmp_path: Path) -> None:
    study.write_text(STUDY.replace("parents = [1, 2]", 'field = ["/nowhere/field.toml"]'))
    result = cli.invoke(
        app, ["run", str(study), "--db", str(tmp_path / "marb.db"), "--workers", "1"]
    )
    assert result.exit_code == 1
    assert "2 runs failed" in result.output and "--retry-failed" in result.output


def test_scheduler_needs_the_dask_executor(cli: CliRunner, study: Path) -> None:
    result = cli.invoke(app, ["run", str(study), "--scheduler", "tcp://127.0.0.1:1"])
    assert result.exit_code == 2
    assert "--scheduler needs --executor dask" in result.output


def test_status_of_a_missing_database(cli: CliRunner, tmp_path: Path) -> None:
    result = cli.invoke(app, ["status", "--db", str(tmp_path / "none.db")])
    assert result.exit_code == 1
    assert "no database at" in result.output


def test_db_current_and_upgrade(cli: CliRunner, study: Path, tmp_path: Path) -> None:
    db = tmp_path / "marb.db"
    cli.invoke(app, ["run", str(study), "--db", str(db), "--workers", "1"])
    current = cli.invoke(app, ["db", "current", "--db", str(db)])
    assert current.exit_code == 0
    assert current.output.strip() == f"{db}: revision {head_revision()} (head)"
    upgrade = cli.invoke(app, ["db", "upgrade", "--db", str(db)])
    assert upgrade.exit_code == 0
    assert f"already at revision {head_revision()}" in upgrade.output


def test_an_old_database_is_refused_and_upgraded(
    cli: CliRunner, study: Path, tmp_path: Path
) -> None:
    old = sorted((ROOT / "tests" / "store" / "revisions").glob("*.db"))[0]
    db = tmp_path / "old.db"
    db.write_bytes(old.read_bytes())
    if old.stem != head_revision():
        refused = cli.invoke(app, ["run", str(study), "--db", str(db)])
        assert refused.exit_code == 1
        assert f"upgrade it with: marbctl db upgrade --db {db}" in refused.output
        current = cli.invoke(app, ["db", "current", "--db", str(db)])
        assert current.exit_code == 1 and f"revision {old.stem}, head is" in current.output
    upgraded = cli.invoke(app, ["db", "upgrade", "--db", str(db)])
    assert upgraded.exit_code == 0, upgraded.output
    with sqlite3.connect(db) as connection:
        assert connection.execute("SELECT version_num FROM alembic_version").fetchone() == (
            head_revision(),
        )
    assert cli.invoke(app, ["status", "--db", str(db)]).exit_code == 0


def test_db_commands_on_a_missing_file(cli: CliRunner, tmp_path: Path) -> None:
    for command in ("current", "upgrade"):
        result = cli.invoke(app, ["db", command, "--db", str(tmp_path / "none.db")])
        assert result.exit_code == 1 and "no database at" in result.output


def test_refusal_message_without_a_real_old_revision(
    cli: CliRunner, study: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    db = tmp_path / "marb.db"
    cli.invoke(app, ["run", str(study), "--db", str(db), "--workers", "1"])
    head = head_revision()
    monkeypatch.setattr(migration, "head_revision", lambda: "9999")
    monkeypatch.setattr(migration, "known_revisions", lambda: [head, "9999"])
    result = cli.invoke(app, ["status", "--db", str(db)])
    assert result.exit_code == 1
    assert f"error: {db} is at schema revision {head}, this marbctl needs 9999" in result.output
    assert f"marbctl db upgrade --db {db}" in result.output


@pytest.mark.parametrize(
    "command", [["validate"], ["run"], ["status"], ["db"], ["db", "upgrade"], ["db", "current"]]
)
def test_every_command_has_help(cli: CliRunner, command: list[str]) -> None:
    result = cli.invoke(app, [*command, "--help"])
    assert result.exit_code == 0
    assert "Usage" in result.output and len(result.output) > 200


def test_the_progress_bar_shows_done_failed_throughput_and_eta() -> None:
    out = io.StringIO()
    console = Console(file=out, force_terminal=True, width=120)
    with Progress(*progress_columns(), console=console, auto_refresh=False) as progress:
        bar = _ProgressBar(progress)
        bar.begin(to_run=4, total=6, finished=2)
        bar.run_done(None, "finished", 1.0)  # type: ignore[arg-type]
        bar.run_done(None, "failed", 1.0)  # type: ignore[arg-type]
        progress.refresh()
    text = out.getvalue()
    assert "2/4" in text and "1 failed" in text
    assert "runs/min" in text and "ETA" in text
