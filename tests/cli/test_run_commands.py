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
from marbctl.cli import run as run_command
from marbctl.cli.run import _ProgressBar, progress_columns
from marbctl.experiment import ExperimentFile, parse_experiment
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


VARIANTS = """\
[[variants]]
contact = "block"

[[variants]]
contact = "slide"
fresh_operands = "uniform"
"""


def test_validate_prints_the_variants_and_their_cells(cli: CliRunner, study: Path) -> None:
    study.write_text(STUDY + "\n" + VARIANTS)
    result = cli.invoke(app, ["validate", str(study), "--workers", "1"])
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    start = lines.index("grid         parents: 1, 2 (2)")
    assert lines[start + 1 : start + 5] == [
        'variants     [0] contact = "block", fresh_operands = "balanced"',
        '             [1] contact = "slide", fresh_operands = "uniform"',
        "cells        4 (2 grid combinations x 2 variants)",
        "seeds        2 per cell (base_seed 4; the variants of a grid combination share its seeds)",
    ]
    assert "runs         8" in result.output and "robot-steps  24,000" in result.output


def test_a_changed_variant_is_refused(cli: CliRunner, study: Path, tmp_path: Path) -> None:
    db = tmp_path / "marb.db"
    study.write_text(STUDY + "\n" + VARIANTS)
    assert cli.invoke(app, ["run", str(study), "--db", str(db), "--workers", "1"]).exit_code == 0
    study.write_text(STUDY + "\n" + VARIANTS.replace('"uniform"', '"balanced"\nt_snap = 25'))
    result = cli.invoke(app, ["run", str(study), "--db", str(db)])
    assert result.exit_code == 1, result.output
    assert "([grid] or [[variants]] changed in" in result.output
    # The same cells and varied values, with a default written out: the variants changed.
    written = VARIANTS.replace(
        'contact = "block"', 'contact = "block"\nfresh_operands = "balanced"'
    )
    study.write_text(STUDY + "\n" + written)
    result = cli.invoke(app, ["run", str(study), "--db", str(db)])
    assert result.exit_code == 1, result.output
    assert "([settings] or [[variants]] changed in" in result.output
    # The variants dropped: the registered file had them, the new one has not.
    study.write_text(STUDY)
    result = cli.invoke(app, ["run", str(study), "--db", str(db)])
    assert result.exit_code == 1 and "([grid] or [[variants]] changed in" in result.output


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
    assert "new `name`" in result.output and "registering" not in result.output


def test_failed_runs_give_a_non_zero_exit(
    cli: CliRunner, study: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A field that only the workers cannot read: the coordinator's world check is skipped.
    monkeypatch.setattr(
        run_command,
        "load_experiment",
        lambda path: ExperimentFile(path, path.read_text(), parse_experiment(path.read_text())),
    )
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


def damaged(good: Path, kind: str, path: Path) -> Path:
    """A copy of the finished database ``good``, spoilt as ``kind`` says."""
    with sqlite3.connect(good) as shell:
        shell.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    content = bytearray(good.read_bytes())
    if kind == "text":
        content = bytearray(b"these are not the runs you are looking for\n")
    elif kind == "random-bytes":
        content = bytearray(bytes(range(256)) * 64)
    elif kind == "truncated":
        content = content[: len(content) // 2]
    elif kind == "damaged-pages":
        for page in range(2, len(content) // 4096):
            content[page * 4096 + 8 : page * 4096 + 4000] = b"\xff" * 3992
    path.write_bytes(bytes(content))
    return path


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("finished")
    (folder / "cli.toml").write_text(STUDY)
    db = folder / "marb.db"
    result = CliRunner().invoke(
        app, ["run", str(folder / "cli.toml"), "--db", str(db), "--workers", "1"]
    )
    assert result.exit_code == 0, result.output
    return db


@pytest.mark.parametrize("kind", ["text", "random-bytes", "truncated", "damaged-pages"])
@pytest.mark.parametrize(
    "command",
    [["status"], ["report", "cli"], ["db", "current"], ["db", "upgrade"], ["run", "STUDY"]],
    ids=["status", "report", "db-current", "db-upgrade", "run"],
)
def test_a_bad_database_file_is_one_line_of_error(
    cli: CliRunner, finished: Path, study: Path, tmp_path: Path, kind: str, command: list[str]
) -> None:
    db = damaged(finished, kind, tmp_path / "bad.db")
    before = db.read_bytes()
    args = [str(study) if part == "STUDY" else part for part in command]
    result = cli.invoke(app, [*args, "--db", str(db)])
    assert result.exit_code == 1, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
    errors = [line for line in result.output.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and "Traceback" not in result.output, result.output
    assert str(db) in errors[0] or "database" in errors[0]
    if kind != "damaged-pages":
        assert db.read_bytes() == before


def test_db_upgrade_of_an_unknown_revision(cli: CliRunner, finished: Path, tmp_path: Path) -> None:
    db = tmp_path / "newer.db"
    db.write_bytes(finished.read_bytes())
    with sqlite3.connect(db) as shell:
        shell.execute("UPDATE alembic_version SET version_num = 'abcd'")
    result = cli.invoke(app, ["db", "upgrade", "--db", str(db)])
    assert (
        result.exit_code == 1
        and result.exception is None
        or isinstance(result.exception, SystemExit)
    )
    assert f"error: {db} is at schema revision 'abcd', unknown to this marbctl" in result.output


@pytest.mark.parametrize(
    ("old", "new", "fragment"),
    [
        ("record_interval = 500", "record_interval = 5000", "would record no snapshot"),
        ("parents = [1, 2]", 'field = ["/nonexistent/field.toml"]', "unknown field"),
        ("robots = 3", "robots = 3\nstart_region = 0.01", "narrower than a robot"),
        ("parents = [1, 2]", "evaporation = [2, 2.0]", "(2.0 is repeated)"),
        ("cycles = 1000", "cycles = 99999999999999999999", "expected at most 100,000,000"),
        ("seeds = 2", "seeds = 100000", "the study has 1,100,000 runs (11 cells x 100,000"),
    ],
    ids=["no-snapshot", "missing-field", "no-room", "repeated", "cycles", "too-many-runs"],
)
def test_run_refuses_a_bad_file_before_it_creates_the_database(
    cli: CliRunner, study: Path, tmp_path: Path, old: str, new: str, fragment: str
) -> None:
    study.write_text(STUDY.replace(old, new).replace("[1, 2]", str(list(range(1, 12)))))
    db = tmp_path / "marb.db"
    for command in (["validate", str(study)], ["run", str(study), "--db", str(db)]):
        result = cli.invoke(app, command)
        assert result.exit_code == 1, result.output
        assert result.output.startswith(f"error: {study}") and fragment in result.output
        assert "Traceback" not in result.output
    assert not db.exists()


def test_run_says_what_it_does_before_the_first_run_ends(
    cli: CliRunner, study: Path, tmp_path: Path
) -> None:
    result = cli.invoke(
        app, ["run", str(study), "--db", str(tmp_path / "marb.db"), "--workers", "1"]
    )
    assert result.exit_code == 0, result.output
    out = result.output
    assert "registering 4 runs in" in out
    assert "starting 1 workers: loading the engine and its kernel takes some seconds" in out
    assert out.index("registering") < out.index("starting") < out.index("4 runs finished")


def test_more_seeds_add_runs_and_leave_the_finished_ones(
    cli: CliRunner, study: Path, tmp_path: Path
) -> None:
    db = tmp_path / "marb.db"
    assert cli.invoke(app, ["run", str(study), "--db", str(db), "--workers", "1"]).exit_code == 0
    with sqlite3.connect(db) as shell:
        before = shell.execute("SELECT run_id, seed, finished_at FROM runs").fetchall()
    study.write_text(STUDY.replace("seeds = 2", "seeds = 3"))
    grown = cli.invoke(app, ["run", str(study), "--db", str(db), "--workers", "1"])
    assert grown.exit_code == 0, grown.output
    assert "registering 2 runs" in grown.output
    assert "2 runs of the new seeds were added to the experiment" in grown.output
    assert "2 runs finished and 0 failed now; 6 of 6 finished" in grown.output
    with sqlite3.connect(db) as shell:
        after = shell.execute("SELECT run_id, seed, finished_at FROM runs").fetchall()
    assert after[:4] == before and len(after) == 6
