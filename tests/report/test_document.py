from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from rich.console import Console

from marbctl.report.document import (
    CELL_COLUMNS,
    TRAFFIC_NOT_RECORDED,
    Report,
    build_report,
    print_report,
    to_csv,
    to_json,
    to_markdown,
)
from marbctl.report.groups import Group
from marbctl.report.tables import CellKey, ReportRun
from marbctl.store.queries import Activity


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


def test_inside_the_runs_in_every_format() -> None:
    def run(seed: int, k: int, first: int | None) -> ReportRun:
        last = None if first is None else (80_000 if k else first + 1000)
        return ReportRun(
            False,
            "collision_avoidance",
            "trivial",
            5,
            seed,
            robots=26,
            successful_robots=k,
            first_positive=first,
            last_positive=last,
            last_record=80_000,
        )

    runs = [run(0, 26, 3000), run(1, 13, 9000), run(2, 0, None), run(3, 0, 40_000)]
    cell = CellKey("", False, "collision_avoidance", "trivial", 5)
    report = build_report(
        "inside",
        "",
        {},
        {},
        runs,
        activity={cell: Activity(4 * 26 * 10_000, 500_000, 0, 100_000)},
        successful_activity={cell: Activity(39 * 10_000, 195_000, 0, 3_900)},
    )
    (row,) = list(csv.DictReader(io.StringIO(to_csv(report))))
    assert row["positive_in_successful_pct"] == "75.0"
    assert row["paper_positive_in_successful_pct"] == "79.5"
    assert (row["failed_runs"], row["failed_never_positive"], row["failed_lost_positive"]) == (
        "2",
        "1",
        "1",
    )
    assert (row["discovery_q1"], row["discovery_median"], row["discovery_q3"]) == (
        "3000",
        "9000",
        "40000",
    )
    assert row["never_positive_pct"] == "25.0"
    assert (row["successful_moving_pct"], row["successful_blocked_pct"]) == ("50.0", "1.0")
    data = json.loads(json.dumps(to_json(report)))
    (one,) = data["sets"]
    assert one["positive_in_successful_pct"][0] == 75.0
    assert one["paper_positive_in_successful_pct"] == 79.5
    assert one["difference_positive_in_successful_pct"] == -4.5
    assert one["discovery_cycles"] == [3000, 9000, 40000]
    assert (one["failed_never_positive"], one["failed_lost_positive"]) == (1, 1)
    assert (one["successful_moving_pct"], one["successful_blocked_pct"]) == (50.0, 1.0)
    assert data["overall"]["successful_blocked_pct"] == 1.0
    text = to_markdown(report)
    for title in (
        "## Successful and failed runs per set (p >= 2)",
        "## Discovery per set (p >= 2)",
        "## Exploit guard per set (p >= 2)",
        "## Per cell: inside the runs",
    ):
        assert title in text
    inside = text[text.index("## Successful and failed") :]
    assert "| 1 | no MG, Collision Avoidance, trivial | 2/4 | 75.0 [" in inside
    assert "| 79.5 | -4.5 | 2 | 1 | 1 |" in inside
    discovery = text[text.index("## Discovery per set") :]
    assert "| 4 | 3,000 | 9,000 | 40,000 | 25.0 [" in discovery
    console = Console(file=io.StringIO(), width=250)
    print_report(report, console)
    out = console.file.getvalue()  # type: ignore[attr-defined]
    assert "Discovery per set" in out and "Per cell: inside the runs" in out and "40,000" in out


def _traffic_report(recorded: bool, unrecorded_p: int | None = None) -> Report:
    """Two cells of two runs; their traffic recorded or not, or not only for one p."""

    def run(p: int, seed: int, good: int) -> ReportRun:
        recorded_here = recorded and p != unrecorded_p
        return ReportRun(
            True,
            "gate_passing",
            "cross",
            p,
            seed,
            robots=10,
            successful_robots=good,
            cycles=5000,
            matings=25 * (p - 1) * 10 if recorded_here else None,
            genome_bytes=3_000 * (p - 1) * 10 if recorded_here else None,
            successful_genome_bytes=3_500 * good if recorded_here else None,
        )

    runs = [run(1, 0, 0), run(1, 1, 0), run(4, 0, 5), run(4, 1, 0)]
    return build_report("traffic", "", {}, {"parents": [1, 4]}, runs)


def test_genome_traffic_in_every_format() -> None:
    report = _traffic_report(recorded=True)
    text = to_markdown(report)
    assert "## Reproduction and genome traffic per set (p >= 2)" in text
    assert "## Per cell: reproduction and genome traffic" in text
    rows = [line for line in text.splitlines() if line.startswith("| MG, Gate Passing, cross |")]
    # p = 1: no matings, no successful robot; p = 4: 75 matings a robot over 5,000 cycles (15
    # per 1,000), 9 kB received a robot and 3.5 kB by each of its 5 successful robots.
    assert "| 1 | 0.0 [0.0, 0.0] | 0.0 | 0.00 | 0.00 | no successful robot |" in rows[-2]
    assert rows[-1].endswith("| 4 | 25.0 [0.0, 50.0] | 75.0 | 15.00 | 9.00 | 3.50 |")
    cell_1, cell_4 = to_json(report)["cells"]
    assert (cell_4["matings_per_robot"], cell_4["matings_per_1000_cycles"]) == (75.0, 15.0)
    assert (cell_4["genome_kb_per_robot"], cell_4["genome_kb_per_successful_robot"]) == (9.0, 3.5)
    assert cell_1["matings_per_robot"] == 0.0 and cell_1["genome_kb_per_successful_robot"] is None
    (overall_set,) = to_json(report)["sets"]
    assert overall_set["genome_kb_per_successful_robot"] == 3.5
    rows_csv = list(csv.DictReader(io.StringIO(to_csv(report))))
    assert rows_csv[1]["genome_kb_per_robot"] == "9.0" and rows_csv[0]["matings_per_robot"] == "0.0"
    console = Console(file=io.StringIO(), width=250)
    print_report(report, console)
    out = console.file.getvalue()  # type: ignore[attr-defined]
    assert "Per cell: reproduction and genome traffic" in out and "no successful robot" in out


def test_runs_without_recorded_traffic_show_not_available_never_zero() -> None:
    text = to_markdown(_traffic_report(recorded=True, unrecorded_p=4))
    rows = [line for line in text.splitlines() if line.startswith("| MG, Gate Passing, cross |")]
    assert rows[-1].endswith("| n/a | n/a | n/a | n/a |")
    assert rows[-2].endswith("| 0.0 | 0.00 | 0.00 | no successful robot |")


def test_a_study_without_recorded_traffic_says_so_instead_of_tables() -> None:
    report = _traffic_report(recorded=False)
    text = to_markdown(report)
    assert TRAFFIC_NOT_RECORDED in text
    assert "genome traffic per set" not in text and "## Per cell: reproduction" not in text
    console = Console(file=io.StringIO(), width=250)
    print_report(report, console)
    out = console.file.getvalue()  # type: ignore[attr-defined]
    assert "not recorded" in out and "Per cell: reproduction and genome traffic" not in out
    data = to_json(report)
    keys = (
        "matings_per_robot",
        "matings_per_1000_cycles",
        "genome_kb_per_robot",
        "genome_kb_per_successful_robot",
    )
    for row in [*data["cells"], *data["sets"], data["overall"]]:
        assert all(row[key] is None for key in keys)
    for row in csv.DictReader(io.StringIO(to_csv(report))):
        assert all(row[key] == "" for key in keys)
