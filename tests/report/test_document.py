from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from rich.console import Console

from marbctl.report.document import (
    CELL_COLUMNS,
    Report,
    build_report,
    print_report,
    to_csv,
    to_json,
    to_markdown,
)
from marbctl.report.groups import Group
from marbctl.report.tables import CellKey, ReportRun


def _report(runs: list[ReportRun]) -> Report:
    groups = {CellKey("", True, "gate_passing", "cross", 5): {Group.EGOISTIC: 3, Group.TRIVIAL: 1}}
    return build_report(
        "paper2010",
        "The study.",
        {"robots": 26, "action_restart": "on_change"},
        {"parents": list(range(1, 11))},
        runs,
        groups,
    )


def test_markdown_has_the_tables_findings_figures_and_settings(
    paper_runs: list[ReportRun],
) -> None:
    report = _report(paper_runs)
    report.figures["Fig. 4"] = [Path("figures/bars.png")]
    text = to_markdown(report)
    assert text.startswith("# Report: paper2010\n")
    assert "2080 of 2080 runs finished (100.0 %)." in text
    assert "| set | Memory Genome, task, recombination | runs |" in text
    # Set 2 with the paper's 99.5 / 87.6 beside it.
    row = next(line for line in text.splitlines() if line.startswith("| 2 |"))
    assert "| 99.5 | 87.6 |" in row
    assert "**1. The Memory Genome is better in every set.** *supported*" in text
    assert "![Fig. 4](figures/bars.png)" in text
    assert "| action_restart | on_change |" in text
    assert "Wilson" in text and "bootstrap over runs" in text


def test_json_and_csv_give_the_per_cell_numbers(paper_runs: list[ReportRun]) -> None:
    report = _report(paper_runs)
    data = json.loads(json.dumps(to_json(report)))
    assert data["progress"] == {"finished": 2080, "runs": 2080} and data["paper_design"]
    assert len(data["cells"]) == 80 and len(data["sets"]) == 8
    cell = next(c for c in data["cells"] if c["set"] == 8 and c["parents"] == 5)
    assert cell["group_egoistic_gate_passing"] == 3 and cell["group_trivial"] == 1
    assert set(cell) == set(CELL_COLUMNS)
    assert data["overall"]["published_robot_pct"] == 78.3
    assert [f["number"] for f in data["findings"][""]] == [1, 2, 3, 4]
    rows = list(csv.DictReader(io.StringIO(to_csv(report))))
    assert len(rows) == 80 and list(rows[0]) == list(CELL_COLUMNS)
    first = rows[0]
    runs = [
        r
        for r in paper_runs
        if (r.memory_genome, r.task, r.recombination, r.parents)
        == (False, "collision_avoidance", "trivial", 1)
    ]
    assert int(first["runs"]) == len(runs) and first["parents"] == "1"
    assert int(first["successful_robots"]) == sum(r.successful_robots for r in runs)
    assert first["group_trivial"] == ""  # no groups known for this cell


def test_an_unfinished_experiment_says_how_far_it_is() -> None:
    runs = [
        ReportRun(
            True,
            "collision_avoidance",
            "trivial",
            5,
            s,
            status="finished" if s < 3 else "pending",
            robots=4 if s < 3 else 0,
            successful_robots=2 if s < 3 else 0,
            mean_fitness=1.0,
        )
        for s in range(10)
    ]
    report = _report(runs)
    assert "3 of 10 runs finished (30.0 %). The experiment is not finished" in to_markdown(report)
    console = Console(file=io.StringIO(), width=160)
    print_report(report, console)
    out = console.file.getvalue()  # type: ignore[attr-defined]
    assert "3 of 10 runs finished" in out and "Success per set" in out and "Findings" in out


def test_a_screening_report_has_the_per_setting_table() -> None:
    runs = [
        ReportRun(
            True,
            "collision_avoidance",
            "trivial",
            5,
            seed,
            robots=10,
            successful_robots=seed if contact == "contact" else 0,
            varied=(("collision_count", contact),),
        )
        for contact in ("blocked_cycle", "contact")
        for seed in range(4)
    ]
    report = build_report("screen", "", {}, {"collision_count": ["blocked_cycle", "contact"]}, runs)
    text = to_markdown(report)
    assert "## Per setting (p >= 2)" in text
    row = next(line for line in text.splitlines() if line.startswith("| collision_count | contact"))
    assert "| 4/4 | 75.0 [" in row
    data = json.loads(json.dumps(to_json(report)))
    assert [(e["setting"], e["value"], e["successful_runs"]) for e in data["effects"]] == [
        ("collision_count", "blocked_cycle", 0),
        ("collision_count", "contact", 3),
    ]
    # Without recorded activity the guard's columns stay empty.
    assert data["effects"][0]["moving_pct"] is None


def test_the_grid_is_never_listed_as_shared() -> None:
    runs = [ReportRun(True, "collision_avoidance", "trivial", p, 0, robots=4) for p in (1, 5)]
    report = build_report("two", "", {"robots": 4, "parents": 5}, {"parents": [1, 5]}, runs)
    assert report.settings == {"robots": 4}
    assert to_json(report)["settings"] == {"robots": 4}
