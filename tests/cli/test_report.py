from __future__ import annotations

import csv
import io
import json
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from rich.cells import cell_len
from typer.testing import CliRunner

from marbctl.cli import app
from marbctl.experiment import ExperimentFile, parse_experiment
from marbctl.report.document import CELL_COLUMNS
from marbctl.report.groups import GroupRule
from marbctl.report.source import run_groups
from marbctl.store.migration import upgrade
from marbctl.store.storage import Storage
from tests.cli.tiny_study import TINY, paired_database, tiny_database, traffic_database

runner = CliRunner()


@pytest.fixture(scope="session")
def tiny_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tiny_database(tmp_path_factory)


@pytest.fixture(scope="session")
def paired_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return paired_database(tmp_path_factory)


@pytest.fixture(scope="session")
def traffic_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return traffic_database(tmp_path_factory)


def test_text_report(tiny_db: Path) -> None:
    result = runner.invoke(app, ["report", "--db", str(tiny_db)])
    assert result.exit_code == 0, result.output
    assert "16 of 16 runs finished (100.0 %)" in result.output
    assert "Success per set" in result.output and "Findings" in result.output
    assert "4 robots and 2000 cycles" in result.output


def test_markdown_report_embeds_the_figures(tiny_db: Path, tmp_path: Path) -> None:
    out = tmp_path / "rep"
    result = runner.invoke(
        app,
        [
            "report",
            "tiny-report",
            "--db",
            str(tiny_db),
            "--format",
            "markdown",
            "--out",
            str(out),
            "--cell",
            "parents=3,task=gate_passing",
        ],
    )
    assert result.exit_code == 0, result.output
    text = (out / "report.md").read_text()
    assert text.startswith("# Report: tiny-report")
    images = [line for line in text.splitlines() if line.startswith("![")]
    assert any("figures/parents_trivial.png" in line for line in images)
    assert any("figures/bars_memory_genome.png" in line for line in images)
    # The selection picks the two gate-passing cells with p = 3 (with and without MG).
    fitness = [line for line in images if "figures/fitness_" in line]
    assert len(fitness) == 2 and all("gate_passing" in line for line in fitness)
    for line in images:
        png = out / line[line.rindex("(") + 1 : -1]
        assert png.is_file() and png.with_suffix(".svg").is_file()


def test_json_and_csv_report(tiny_db: Path) -> None:
    result = runner.invoke(app, ["report", "--db", str(tiny_db), "--format", "json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["experiment"] == "tiny-report" and data["progress"]["finished"] == 16
    assert len(data["cells"]) == 8 and not data["paper_design"]
    assert sum(c["runs"] for c in data["cells"]) == 16
    # Every final robot has a group.
    assert all(
        sum(
            c[f"group_{g}"]
            for g in (
                "trivial",
                "collision_avoidance",
                "altruistic_gate_passing",
                "egoistic_gate_passing",
            )
        )
        == c["robots"]
        for c in data["cells"]
    )
    table = runner.invoke(app, ["report", "--db", str(tiny_db), "--format", "csv"])
    rows = list(csv.DictReader(io.StringIO(table.output)))
    assert list(rows[0]) == list(CELL_COLUMNS) and len(rows) == 8
    assert {r["task"] for r in rows} == {"collision_avoidance", "gate_passing"}


def test_report_errors(tiny_db: Path, tmp_path: Path) -> None:
    missing = runner.invoke(app, ["report", "--db", str(tmp_path / "none.db")])
    assert missing.exit_code == 1 and "no database" in missing.output
    unknown = runner.invoke(app, ["report", "nope", "--db", str(tiny_db)])
    assert unknown.exit_code == 1 and "no experiment 'nope'" in unknown.output
    bad_cell = runner.invoke(
        app, ["report", "--db", str(tiny_db), "--out", str(tmp_path), "--cell", "parents=9"]
    )
    assert bad_cell.exit_code == 1 and "matches no finished cell" in bad_cell.output


def test_stored_groups_agree_with_the_rule(tiny_db: Path) -> None:
    # The worker stores each final robot's group; classifying again from the snapshots (a rule
    # that differs only in a window longer than these runs) must give the same groups.
    with Storage(tiny_db, create=False) as storage:
        for run in storage.runs(1):
            stored = [a.behaviour_group for a in storage.automata(run.run_id, kind="final")]
            assert all(g is not None for g in stored)
            again = run_groups(storage, run, GroupRule(window=10_001))
            assert [g.value for g in again] == stored


@pytest.mark.parametrize("stored", [None, "collision_avoidance"])
def test_the_report_classifies_with_its_own_rule_whatever_is_stored(
    tiny_db: Path, tmp_path: Path, stored: str | None
) -> None:
    # A run stored before schema revision 0002 has no groups; one stored by an older marbctl has
    # the groups of its rule: the report counts the groups of the rule in force either way.
    copy = tmp_path / "old.db"
    source = sqlite3.connect(tiny_db)
    target = sqlite3.connect(copy)
    source.backup(target)
    source.close()
    target.execute("UPDATE automata SET behaviour_group = ? WHERE run_id IN (1, 2)", (stored,))
    assert target.total_changes > 0
    target.commit()
    target.close()

    def cells(db: Path) -> list[dict[str, object]]:
        result = runner.invoke(app, ["report", "--db", str(db), "--format", "json"])
        assert result.exit_code == 0, result.output
        return json.loads(result.output)["cells"]

    assert cells(copy) == cells(tiny_db)


@pytest.mark.parametrize("command", ["report", "compare", "show-automaton", "replay"])
def test_the_commands_have_help(command: str) -> None:
    result = runner.invoke(app, [command, "--help"])
    assert result.exit_code == 0
    assert "Usage" in result.output and "--db" in result.output and len(result.output) > 500


def test_an_experiment_not_yet_run(tmp_path: Path) -> None:
    db = tmp_path / "fresh.db"
    with Storage(db) as storage:
        storage.register_experiment(
            ExperimentFile(Path("tiny-report.toml"), TINY, parse_experiment(TINY))
        )
    out = tmp_path / "rep"
    result = runner.invoke(
        app, ["report", "--db", str(db), "--format", "markdown", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert "(0 of 16 runs finished)" in result.output
    text = (out / "report.md").read_text()
    assert "0 of 16 runs finished (0.0 %). The experiment is not finished" in text
    assert "*no data*" in text
    # The text format says it once too, not four empty findings per variant.
    plain = runner.invoke(app, ["report", "--db", str(db)])
    assert plain.exit_code == 0, plain.output
    assert "Findings: no data: no run has finished yet." in plain.output
    assert "1. The Memory Genome" not in plain.output


def test_report_shows_the_exploit_guard(tiny_db: Path) -> None:
    result = runner.invoke(app, ["report", "--db", str(tiny_db), "--format", "json"])
    assert result.exit_code == 0, result.output
    for cell in json.loads(result.output)["cells"]:
        assert 0.0 <= cell["moving_pct"] <= 100.0
        assert cell["collisions_per_1000"] >= 0.0


def test_out_may_name_the_document(tiny_db: Path, tmp_path: Path) -> None:
    target = tmp_path / "results" / "tiny.md"
    result = runner.invoke(
        app, ["report", "--db", str(tiny_db), "--format", "markdown", "--out", str(target)]
    )
    assert result.exit_code == 0, result.output
    text = target.read_text()
    assert "](figures/" in text
    assert (tmp_path / "results" / "figures").is_dir()
    assert not (tmp_path / "results" / "tiny.md" / "report.md").exists()


TWO_CELLS = """\
name = "two-cells"
seeds = 2

[settings]
robots = 4
cycles = 1000

[grid]
parents = [1, 5]
"""


def test_a_varied_setting_is_listed_only_as_varied(tmp_path: Path) -> None:
    # The experiment's settings hold the default parents = 5, which the grid overrides: shared
    # must mean the same value in every run.
    db = tmp_path / "two.db"
    with Storage(db) as storage:
        storage.register_experiment(
            ExperimentFile(Path("two-cells.toml"), TWO_CELLS, parse_experiment(TWO_CELLS))
        )
    result = runner.invoke(
        app, ["report", "--db", str(db), "--format", "markdown", "--out", str(tmp_path / "rep")]
    )
    assert result.exit_code == 0, result.output
    markdown = (tmp_path / "rep" / "report.md").read_text()
    shared = markdown[markdown.index("Shared by every run:") : markdown.index("Varied:")]
    varied = markdown[markdown.index("Varied:") :]
    assert "| robots | 4 |" in shared and "| task | collision_avoidance |" in shared
    assert "| parents |" not in shared
    assert "| parents | 1, 5 |" in varied
    data = json.loads(runner.invoke(app, ["report", "--db", str(db), "--format", "json"]).output)
    assert "parents" not in data["settings"] and data["settings"]["robots"] == 4
    assert data["grid"] == {"parents": [1, 5]}


def test_report_reads_discovery_from_the_records(tiny_db: Path) -> None:
    # 2,000 cycles are too short for a positive robot: every run failed and never had one.
    result = runner.invoke(app, ["report", "--db", str(tiny_db), "--format", "json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    for cell in data["cells"]:
        assert cell["failed_runs"] == cell["failed_never_positive"] == cell["runs"] == 2
        assert cell["failed_lost_positive"] == 0 and cell["never_positive_pct"] == 100.0
        assert cell["discovery_median"] is None and cell["successful_blocked_pct"] is None
    assert data["overall"]["discovery_cycles"] == [None, None, None]


def test_text_report_fits_the_terminal_width_from_columns(tiny_db: Path) -> None:
    result = runner.invoke(app, ["report", "--db", str(tiny_db)], env={"COLUMNS": "80"})
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert any(line.startswith("┏") for line in lines)  # the tables are there
    assert max(cell_len(line) for line in lines) <= 80


VARIANTS_STUDY = """\
name = "variants"
seeds = 2
base_seed = 8

[settings]
robots = 4
cycles = 1000
record_interval = 500

[grid]
parents = [1, 2]

[[variants]]
snapshot_phase = "global"

[[variants]]
snapshot_phase = "per_robot"
t_snap = 25
"""


def test_a_variants_study_runs_on_paired_seeds_and_reports_its_variants(tmp_path: Path) -> None:
    study, db = tmp_path / "variants.toml", tmp_path / "variants.db"
    study.write_text(VARIANTS_STUDY)
    run = runner.invoke(app, ["run", str(study), "--db", str(db), "--workers", "1"])
    assert run.exit_code == 0, run.output
    assert "8 runs finished and 0 failed now; 8 of 8 finished" in run.output
    with sqlite3.connect(db) as connection:
        rows = connection.execute(
            "SELECT cell, replicate, seed, cell_json, settings_json FROM runs ORDER BY run_id"
        ).fetchall()
    # Cells 0 and 1 are parents = 1 under each variant, 2 and 3 parents = 2: pairs share seeds.
    seeds = {(cell, replicate): seed for cell, replicate, seed, _, _ in rows}
    assert all(seeds[(c, r)] == seeds[(c + 1, r)] for c in (0, 2) for r in (0, 1))
    assert len(set(seeds.values())) == 4
    cells = {cell: json.loads(text) for cell, _, _, text, _ in rows}
    assert cells[2] == {"parents": 2, "t_snap": 50, "snapshot_phase": "global"}
    assert cells[3] == {"parents": 2, "t_snap": 25, "snapshot_phase": "per_robot"}
    assert [json.loads(s)["t_snap"] for c, _, _, _, s in rows[:4]] == [50, 25, 50, 25]

    out = tmp_path / "report"
    report = runner.invoke(
        app, ["report", "--db", str(db), "--format", "markdown", "--out", str(out)]
    )
    assert report.exit_code == 0, report.output
    markdown = (out / "report.md").read_text()
    shared = markdown[markdown.index("Shared by every run:") : markdown.index("Varied:")]
    varied = markdown[markdown.index("Varied:") :]
    assert "| parents | 1, 2 |" in varied
    assert "| t_snap | 50, 25 |" in varied
    assert "| snapshot_phase | global, per_robot |" in varied
    assert "| t_snap |" not in shared and "| snapshot_phase |" not in shared
    assert "### Variant snapshot_phase=per_robot, t_snap=25" in markdown
    data = json.loads(runner.invoke(app, ["report", "--db", str(db), "--format", "json"]).output)
    assert {cell["variant"] for cell in data["cells"]} == {
        "snapshot_phase=global, t_snap=50",
        "snapshot_phase=per_robot, t_snap=25",
    }


def _traffic_by_hand(db: Path) -> dict[str, tuple[float, float, float, float | None]]:
    """Per variant, from the stored rows: matings per robot, per robot and 1,000 cycles, kB per
    robot and kB per successful robot (None without one), each robot's counters read off the
    run's last record and its success off its final automaton."""
    with sqlite3.connect(db) as connection:
        rows = connection.execute(
            "SELECT r.run_id, json_extract(r.cell_json, '$.mating'), "
            "  json_extract(r.settings_json, '$.cycles'), s.matings, s.genome_bytes, a.fitness "
            "FROM runs AS r JOIN snapshots AS s ON s.run_id = r.run_id "
            "  AND s.cycle = (SELECT MAX(cycle) FROM snapshots WHERE run_id = r.run_id) "
            "JOIN automata AS a ON a.run_id = s.run_id AND a.robot = s.robot AND a.kind = 'final'"
        ).fetchall()
    by_variant: dict[str, list[tuple[int, int, int, float]]] = {}
    for _, mating, cycles, matings, received, fitness in rows:
        by_variant.setdefault(f"mating={mating}", []).append((cycles, matings, received, fitness))
    expected = {}
    for variant, robots in by_variant.items():
        matings = sum(m for _, m, _, _ in robots)
        received = sum(b for _, _, b, _ in robots)
        good = [b for _, _, b, f in robots if f > 0]
        expected[variant] = (
            matings / len(robots),
            1000 * matings / sum(c for c, _, _, _ in robots),
            received / 1000 / len(robots),
            sum(good) / 1000 / len(good) if good else None,
        )
    return expected


def test_the_traffic_tables_match_the_stored_records(traffic_db: Path, tmp_path: Path) -> None:
    expected = _traffic_by_hand(traffic_db)
    assert set(expected) == {"mating=clock", "mating=encounter"}
    result = runner.invoke(app, ["report", "--db", str(traffic_db), "--format", "json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    for rows in (data["cells"], data["sets"]):
        assert sorted(row["variant"] for row in rows) == sorted(expected)
        for row in rows:
            per_robot, rate, kb, kb_good = expected[row["variant"]]
            assert per_robot > 0 and kb > 0
            assert row["matings_per_robot"] == round(per_robot, 2)
            assert row["matings_per_1000_cycles"] == round(rate, 3)
            assert row["genome_kb_per_robot"] == round(kb, 3)
            assert row["genome_kb_per_successful_robot"] == (
                None if kb_good is None else round(kb_good, 3)
            )
    # Every robot mates every reproduction_interval = 200 cycles under the clock.
    assert expected["mating=clock"][:2] == (10.0, 5.0)
    out = tmp_path / "rep"
    result = runner.invoke(
        app, ["report", "--db", str(traffic_db), "--format", "markdown", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    lines = (out / "report.md").read_text().splitlines()
    table = lines.index("## Per cell: reproduction and genome traffic")
    for variant, (per_robot, rate, kb, kb_good) in expected.items():
        row = next(line for line in lines[table:] if line.startswith("| ") and variant in line)
        good = "no successful robot" if kb_good is None else f"{kb_good:,.2f}"
        assert row.endswith(f"| {per_robot:,.1f} | {rate:,.2f} | {kb:,.2f} | {good} |")


def test_runs_stored_before_the_traffic_was_recorded_show_not_available(tmp_path: Path) -> None:
    db = tmp_path / "0004.db"
    shutil.copy(Path(__file__).parents[1] / "store" / "revisions" / "0004.db", db)
    upgrade(db)
    result = runner.invoke(app, ["report", "--db", str(db), "--format", "json"])
    assert result.exit_code == 0, result.output
    finished = [cell for cell in json.loads(result.output)["cells"] if cell["runs"]]
    assert len(finished) == 2
    for cell in finished:
        assert cell["matings_per_robot"] is None and cell["genome_kb_per_robot"] is None
        assert cell["matings_per_1000_cycles"] is None
        assert cell["genome_kb_per_successful_robot"] is None
    result = runner.invoke(app, ["report", "--db", str(db)], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    table = lines[lines.index(next(x for x in lines if "reproduction and genome traffic" in x)) :]
    rows = [line for line in table if line.startswith("│") and "n/a" in line]
    assert len(rows) == 2 and all(row.count("n/a") == 4 for row in rows)


def test_compare_pairs_the_variants_of_one_experiment(paired_db: Path, tmp_path: Path) -> None:
    base, other = "tiny-paired:memory_value=fitness", "tiny-paired:memory_value=earned"
    sides = [base, other, "--db", str(paired_db)]
    result = runner.invoke(app, ["compare", *sides, "--format", "json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    overall = data["rows"][0]
    assert overall["label"] == "all, p >= 2" and overall["pairs"] == 2
    assert data["unpaired_base"] == 0 and data["unpaired_other"] == 0
    assert [row["label"] for row in data["rows"][-2:]] == ["p = 1", "p = 3"]
    with Storage(paired_db, create=False) as storage:
        runs = storage.runs(storage.get_experiment("tiny-paired").experiment_id)
    share = {
        (r.seed, r.parents, r.cell_values["memory_value"]): (r.successful_robots or 0) / 5
        for r in runs
    }
    seeds = {r.seed for r in runs if r.parents == 3}
    expected = np.mean([share[s, 3, "earned"] - share[s, 3, "fitness"] for s in seeds])
    assert overall["difference"] == pytest.approx(100 * expected, abs=1e-6)
    # The two sides may come from two databases.
    across = runner.invoke(
        app, ["compare", *sides, "--other-db", str(paired_db), "--format", "json"]
    )
    assert json.loads(across.output) == data

    out = tmp_path / "cmp" / "paired.md"
    result = runner.invoke(app, ["compare", *sides, "--format", "markdown", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.read_text().startswith(f"# Paired comparison: {other} against {base}")
    # A side may also select on the paper's factors.
    p3 = [f"{base},parents=3", f"{other},parents=3", "--db", str(paired_db), "--format", "json"]
    rows = json.loads(runner.invoke(app, ["compare", *p3]).output)["rows"]
    assert [row["label"] for row in rows][-1] == "p = 3" and rows[0] == data["rows"][0]
    text = runner.invoke(app, ["compare", *sides], env={"COLUMNS": "200"})
    assert text.exit_code == 0 and "Exploit guard" in text.output


@pytest.mark.parametrize(
    ("sides", "message"),
    [
        (["tiny-paired:robots=5", "tiny-paired"], "does not vary robots"),
        (["tiny-paired:memory_value=never", "tiny-paired"], "no run of 'tiny-paired'"),
        (["nothing", "tiny-paired"], "no experiment 'nothing'"),
        (["tiny-paired", "tiny-paired:memory_value=earned"], "select one value"),
    ],
)
def test_compare_errors_name_the_side(paired_db: Path, sides: list[str], message: str) -> None:
    result = runner.invoke(app, ["compare", *sides, "--db", str(paired_db)])
    assert result.exit_code == 1
    assert message in result.output and "Traceback" not in result.output
