"""Experiment files: validation messages, the grid's expansion, seeds and the JSON Schema."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from marbctl.engine.settings import Settings
from marbctl.experiment import (
    MAX_CYCLES,
    MAX_RUNS,
    SCHEMA_PATH,
    ExperimentFileError,
    derive_seed,
    estimate_seconds,
    load_experiment,
    parse_experiment,
    schema_text,
)

ROOT = Path(__file__).resolve().parent.parent
EXPERIMENTS = ROOT / "experiments"

SMALL = """\
name = "small"
seeds = 3
base_seed = 7

[settings]
robots = 4
cycles = 2000

[grid]
parents = [1, 5]
task = ["collision_avoidance", "gate_passing"]
"""


def error_of(text: str) -> ExperimentFileError:
    with pytest.raises(ExperimentFileError) as caught:
        parse_experiment(text, "study.toml")
    return caught.value


def test_paper_study_has_table_2s_cells_and_seeds() -> None:
    experiment = load_experiment(EXPERIMENTS / "paper2010.toml").experiment
    cells = experiment.cells()
    assert len(cells) == 80
    assert len(experiment.runs()) == 2080
    factors = {
        (c.settings.memory_genome, c.settings.task, c.settings.recombination, c.settings.parents)
        for c in cells
    }
    assert len(factors) == 80
    assert {c.settings.parents for c in cells} == set(range(1, 11))
    assert all(c.settings.cycles == 80_000 and c.settings.robots == 26 for c in cells)
    assert experiment.robot_steps() == 2080 * 26 * 80_000
    seeds = [run.seed for run in experiment.runs()]
    assert len(set(seeds)) == len(seeds)


@pytest.mark.parametrize("path", sorted(EXPERIMENTS.glob("*.toml")), ids=lambda p: p.name)
def test_shipped_experiment_files_are_valid(path: Path) -> None:
    loaded = load_experiment(path)
    assert loaded.text == path.read_text()
    assert len(loaded.experiment.runs()) >= 1


def test_shipped_experiments_have_distinct_names() -> None:
    names = [load_experiment(p).experiment.name for p in EXPERIMENTS.glob("*.toml")]
    assert len(names) == len(set(names))


def test_cells_are_the_product_in_settings_order_and_runs_replicate_major() -> None:
    experiment = parse_experiment(SMALL)
    assert experiment.varied_keys == ("task", "parents")  # the model's order, not the file's
    cells = experiment.cells()
    assert [dict(c.varied) for c in cells] == [
        {"task": "collision_avoidance", "parents": 1},
        {"task": "collision_avoidance", "parents": 5},
        {"task": "gate_passing", "parents": 1},
        {"task": "gate_passing", "parents": 5},
    ]
    assert cells[3].settings == Settings(robots=4, cycles=2000, task="gate_passing", parents=5)
    runs = experiment.runs()
    assert [(r.replicate, r.cell.index) for r in runs[:5]] == [
        (0, 0),
        (0, 1),
        (0, 2),
        (0, 3),
        (1, 0),
    ]
    assert experiment.robot_steps() == 12 * 4 * 2000


def test_no_grid_is_one_cell() -> None:
    experiment = parse_experiment('name = "one"\nseeds = 2\n')
    assert len(experiment.cells()) == 1
    assert experiment.cells()[0].settings == Settings()


def test_seed_derivation_is_pinned() -> None:
    # The documented derivation; changing it would change every stored study's seeds.
    assert derive_seed(7, {"parents": 5, "task": "gate_passing"}, 2) == 3379546074097041096
    assert derive_seed(7, {"task": "gate_passing", "parents": 5}, 2) == 3379546074097041096


def test_fingerprints_and_seeds_of_registered_studies_are_pinned() -> None:
    # Databases hold these values: a change would refuse or re-seed every registered study.
    small = parse_experiment(SMALL)
    assert small.fingerprint() == (
        "86862e2c64f5768df53a20e4b1a72f3ee2d690349db2db2be701a82a0659f4d9"
    )
    assert [r.seed for r in small.runs()[:2]] == [8309241591769761039, 4386861328959098428]
    paper = load_experiment(EXPERIMENTS / "paper2010.toml").experiment
    assert paper.fingerprint() == (
        "0433cca1770013ea2f53b6bc2984bcdae1c0447d01e3348d3610399007dc008b"
    )
    assert paper.runs()[-1].seed == 5727913498530357395


def test_adding_a_cell_leaves_other_seeds_alone() -> None:
    before = {
        (tuple(r.cell.varied.items()), r.replicate): r.seed for r in parse_experiment(SMALL).runs()
    }
    grown = SMALL.replace("parents = [1, 5]", "parents = [1, 3, 5]").replace(
        "seeds = 3", "seeds = 4"
    )
    after = {
        (tuple(r.cell.varied.items()), r.replicate): r.seed for r in parse_experiment(grown).runs()
    }
    assert len(after) == 24
    assert all(after[key] == seed for key, seed in before.items())


@settings(max_examples=50, deadline=None)
@given(
    base=st.integers(0, 2**63 - 1),
    parents=st.integers(1, 64),
    replicate=st.integers(0, 10_000),
)
def test_seeds_fit_sqlite_and_differ_by_replicate(base: int, parents: int, replicate: int) -> None:
    seed = derive_seed(base, {"parents": parents}, replicate)
    assert 0 <= seed < 2**63
    assert seed == derive_seed(base, {"parents": parents}, replicate)
    assert seed != derive_seed(base, {"parents": parents}, replicate + 1)


def test_fingerprint_ignores_description_and_layout_but_not_the_grid() -> None:
    base = parse_experiment(SMALL)
    relaid = parse_experiment(
        "# comment\n" + SMALL.replace("seeds = 3", 'description = "x"\nseeds = 3')
    )
    assert relaid.fingerprint() == base.fingerprint()
    changed = parse_experiment(SMALL.replace("parents = [1, 5]", "parents = [1, 6]"))
    assert changed.fingerprint() != base.fingerprint()


def test_unknown_keys_are_named_with_their_line() -> None:
    text = SMALL.replace("[settings]\n", "[settings]\nrobts = 3\n").replace(
        "base_seed = 7", "colour = 7"
    )
    message = str(error_of(text))
    assert "study.toml:3: colour: unknown key 'colour'" in message
    assert "study.toml:6: settings.robts: unknown setting 'robts'" in message
    assert "did you mean 'robots'" in message


def test_wrong_types_empty_lists_and_bad_values() -> None:
    text = SMALL.replace("seeds = 3", 'seeds = "3"').replace(
        "parents = [1, 5]", 'parents = [1, "5"]'
    )
    text = text.replace("cycles = 2000", "cycles = 2000\nmemory_genome = 1")
    text += "robots = []\n"
    problems = {p.key: p for p in error_of(text).problems}
    assert problems["seeds"].line == 2
    assert "valid integer" in problems["seeds"].message
    assert problems["grid.parents[1]"].line == 11
    assert problems["settings.memory_genome"].line == 8
    assert "valid boolean" in problems["settings.memory_genome"].message
    assert "at least 1 item" in problems["grid.robots"].message
    assert problems["grid.robots"].line == 13


def test_out_of_range_and_unknown_choice() -> None:
    text = SMALL.replace("parents = [1, 5]", "parents = [0, 5]").replace(
        "robots = 4", "robots = 999"
    )
    text = text.replace('"gate_passing"]', '"gate"]')
    problems = {p.key: p.message for p in error_of(text).problems}
    assert "greater than or equal to 1" in problems["grid.parents[0]"]
    assert "less than or equal to 200" in problems["settings.robots"]
    assert "'collision_avoidance' or 'gate_passing'" in problems["grid.task[1]"]


def test_a_setting_fixed_and_varied_is_refused() -> None:
    error = error_of(SMALL.replace("robots = 4", "robots = 4\nparents = 3"))
    assert str(error) == (
        "study.toml:11: grid.parents: 'parents' is both fixed in [settings] and varied in "
        "[grid]; keep each setting in one table"
    )


def test_repeated_grid_values_are_refused() -> None:
    error = error_of(SMALL.replace("parents = [1, 5]", "parents = [5, 5]"))
    assert "study.toml:10: grid.parents: expected distinct values" in str(error)


def test_missing_keys_and_invalid_toml() -> None:
    assert "seeds: missing" in str(error_of('name = "x"\n'))
    error = error_of('name = "x"\nseeds = [\n')
    assert str(error).startswith("study.toml:")
    assert "invalid TOML" in str(error)
    assert "name: String should match pattern" in str(error_of('name = "a b"\nseeds = 1\n'))


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ExperimentFileError, match="cannot read the file"):
        load_experiment(tmp_path / "absent.toml")


def test_estimate_scales_with_workers() -> None:
    assert estimate_seconds(4_000_000, 2) == pytest.approx(estimate_seconds(4_000_000, 1) / 2)


def test_checked_in_schema_is_up_to_date() -> None:
    checked_in = (ROOT / SCHEMA_PATH).read_text()
    assert checked_in == schema_text(), (
        "schemas/experiment.schema.json is stale; regenerate it with "
        "`python -m marbctl.experiment schemas/experiment.schema.json`"
    )


def test_schema_describes_every_setting_and_forbids_unknown_keys() -> None:
    schema = json.loads(schema_text())
    assert schema["additionalProperties"] is False
    assert set(schema["required"]) == {"name", "seeds"}
    for table in ("SettingsTable", "GridTable"):
        definition = schema["$defs"][table]
        assert definition["additionalProperties"] is False
        assert set(definition["properties"]) == set(Settings.model_fields)
    parents = schema["$defs"]["GridTable"]["properties"]["parents"]
    assert parents["type"] == "array" and parents["minItems"] == 1
    assert parents["items"] == {"maximum": 64, "minimum": 1, "type": "integer"}


def test_a_record_interval_beyond_the_cycles_is_refused() -> None:
    # Such runs would end without a snapshot, and storing them failed on every rerun.
    error = error_of(SMALL.replace("cycles = 2000", "cycles = 2000\nrecord_interval = 5000"))
    assert str(error).startswith("study.toml:8: settings.record_interval: record_interval 5000")
    assert "larger than cycles 2000" in str(error) and "expected record_interval <= cycles" in str(
        error
    )
    grid = SMALL.replace("cycles = 2000\n", "").replace("parents = [1, 5]", "cycles = [6000, 500]")
    (problem,) = error_of(grid).problems
    assert problem.key == "settings.record_interval"  # the default, 1000
    assert 'larger than cycles 500 in cell 1 (task = "collision_avoidance", cycles = 500)' in (
        problem.message
    )


def test_inconsistent_fixed_settings_are_refused_without_a_traceback() -> None:
    # The run-size check built the fixed settings before the cells' check could name them.
    text = SMALL.replace("cycles = 2000", 'cycles = 2000\nrobot_sensing = "centre"')
    (problem,) = error_of(text.replace("[grid]", '[grid]\nsensor_mode = ["rays"]')).problems
    assert problem.key == "settings"
    assert "a cell's settings are inconsistent" in problem.message
    assert "robot_sensing 'centre' needs sensor_mode 'cone'" in problem.message
    fixed = text.replace("robot_sensing", 'sensor_mode = "rays"\nrobot_sensing')
    assert "robot_sensing 'centre' needs" in str(error_of(fixed))


def test_a_study_beyond_the_run_limit_is_refused_before_it_is_expanded() -> None:
    # Expanding either of these took gigabytes; counting them takes nothing.
    seeds = error_of(
        SMALL.replace("seeds = 3", "seeds = 100000").replace("[1, 5]", "[1, 2, 3, 4, 5, 6]")
    )
    assert [(p.key, p.line) for p in seeds.problems] == [("grid", 9)]
    assert seeds.problems[0].message == (
        f"the study has 1,200,000 runs (12 cells x 100,000 seeds): expected at most {MAX_RUNS:,}; "
        "use fewer values or seeds, or split the study"
    )
    ten = ", ".join(str(v) for v in range(1, 11))
    names = ("t_evap", "t_snap", "mutation_interval", "memory_interval", "parents", "robots")
    lists = "\n".join(f"{name} = [{ten}]" for name in names)
    halves = ten.replace(", ", ".5, ") + ".5"
    cells = error_of(f'name = "many"\nseeds = 1\n\n[grid]\n{lists}\nevaporation = [{halves}]\n')
    assert cells.problems[0].key == "grid"
    assert cells.problems[0].message.startswith(
        f"the study has 10,000,000 runs (10,000,000 cells x 1 seeds): expected at most {MAX_RUNS:,}"
    )


def test_cycles_have_an_upper_bound() -> None:
    error = error_of(SMALL.replace("cycles = 2000", "cycles = 99999999999999999999"))
    assert str(error) == (
        f"study.toml:7: settings.cycles: expected at most {MAX_CYCLES:,} cycles per run, "
        "got 99,999,999,999,999,999,999"
    )
    text = SMALL.replace("cycles = 2000\n", "")
    varied = error_of(text.replace("parents = [1, 5]", f"cycles = [2000, {MAX_CYCLES + 1}]"))
    assert [p.key for p in varied.problems] == ["grid.cycles[1]"]


def test_equal_numbers_in_a_grid_list_are_named_as_repeated() -> None:
    # 2 and 2.0 are one value of a float setting; the message used to be empty.
    error = error_of(SMALL.replace("parents = [1, 5]", "evaporation = [2, 2.0]"))
    assert str(error) == (
        "study.toml:10: grid.evaporation: expected distinct values, got 2, 2.0 (2.0 is repeated)"
    )


def write_study(tmp_path: Path, settings: str) -> Path:
    path = tmp_path / "study.toml"
    path.write_text(SMALL.replace("cycles = 2000", f"cycles = 2000\n{settings}"))
    return path


@pytest.mark.parametrize(
    ("field_text", "expected"),
    [
        (None, "unknown field"),
        ("walls = [[", "Invalid value"),
        ("walls = [[0, 0, 5000, 0]]", "walls[0]: point (5000, 0) lies outside the field"),
        ("\udcff", "cannot read the file"),
    ],
    ids=["missing", "garbage", "wall-outside", "not-utf8"],
)
def test_a_field_that_cannot_be_loaded_is_refused_when_the_file_is_loaded(
    tmp_path: Path, field_text: str | None, expected: str
) -> None:
    field = tmp_path / "field.toml"
    if field_text == "\udcff":
        field.write_bytes(b"\xff\xfe walls")
    elif field_text is not None:
        field.write_text(field_text)
    path = write_study(tmp_path, f'field = "{field}"')
    parse_experiment(path.read_text())  # the text alone is valid
    with pytest.raises(ExperimentFileError) as caught:
        load_experiment(path)
    assert str(caught.value).startswith(f"{path}: ")
    assert expected in str(caught.value) and str(field) in str(caught.value)


def test_a_swarm_that_cannot_be_placed_is_refused_naming_its_cells(tmp_path: Path) -> None:
    path = tmp_path / "study.toml"
    path.write_text(SMALL.replace("parents = [1, 5]", "start_region = [0.5, 0.01]"))
    with pytest.raises(ExperimentFileError) as caught:
        load_experiment(path)
    message = str(caught.value)
    assert "start_region 0.01" in message and "narrower than a robot" in message
    assert message.count("\n") == 1  # one line per field: empty, gate
    assert "(cells 1)\n" in message and message.endswith("(cells 3)")
    path.write_text(SMALL)
    assert len(load_experiment(path).experiment.runs()) == 12


def test_a_study_grows_only_by_more_seeds() -> None:
    small = parse_experiment(SMALL)
    more = parse_experiment(SMALL.replace("seeds = 3", "seeds = 5"))
    assert more.grows(small.fingerprint(), small.seeds)
    assert not small.grows(more.fingerprint(), more.seeds)  # fewer
    assert not small.grows(small.fingerprint(), small.seeds)  # the same
    other = parse_experiment(SMALL.replace("seeds = 3", "seeds = 5").replace("[1, 5]", "[1, 6]"))
    assert not other.grows(small.fingerprint(), small.seeds)
    kept = {(r.cell.index, r.replicate): r.seed for r in small.runs()}
    assert kept == {(r.cell.index, r.replicate): r.seed for r in more.runs() if r.replicate < 3}


VARIANTS = """\
name = "variants"
seeds = 2
base_seed = 7

[settings]
robots = 4
cycles = 2000

[grid]
memory_genome = [true, false]
parents = [2, 5]

[[variants]]
snapshot_phase = "global"

[[variants]]
snapshot_phase = "per_robot"
t_snap = 25
"""


def test_cells_are_each_grid_combination_times_the_variants_in_file_order() -> None:
    experiment = parse_experiment(VARIANTS)
    assert experiment.cell_count() == 8 and experiment.run_count() == 16
    cells = experiment.cells()
    assert [(dict(c.grid), c.variant) for c in cells[:3]] == [
        ({"memory_genome": True, "parents": 2}, 0),
        ({"memory_genome": True, "parents": 2}, 1),
        ({"memory_genome": True, "parents": 5}, 0),
    ]
    # The omitted t_snap takes the base value (the default, 50) in the cells and their settings.
    assert [dict(c.varied) for c in cells[:2]] == [
        {"memory_genome": True, "parents": 2, "t_snap": 50, "snapshot_phase": "global"},
        {"memory_genome": True, "parents": 2, "t_snap": 25, "snapshot_phase": "per_robot"},
    ]
    assert cells[7].settings == Settings(
        robots=4, cycles=2000, memory_genome=False, parents=5, snapshot_phase="per_robot", t_snap=25
    )
    assert experiment.varied_keys == ("memory_genome", "parents", "t_snap", "snapshot_phase")
    assert experiment.varied == {
        "memory_genome": [True, False],
        "parents": [2, 5],
        "t_snap": [50, 25],
        "snapshot_phase": ["global", "per_robot"],
    }
    assert [r.cell.index for r in experiment.runs()] == list(range(8)) * 2
    assert experiment.robot_steps() == 16 * 4 * 2000


def test_variants_alone_make_one_cell_each() -> None:
    text = VARIANTS.replace("[grid]\nmemory_genome = [true, false]\nparents = [2, 5]\n", "")
    cells = parse_experiment(text).cells()
    assert [(dict(c.grid), c.variant, c.settings.t_snap) for c in cells] == [
        ({}, 0, 50),
        ({}, 1, 25),
    ]


def test_variants_of_a_grid_combination_share_its_seeds() -> None:
    experiment = parse_experiment(VARIANTS)
    seeds: dict[tuple[int, int], list[int]] = {}
    for run in experiment.runs():
        seeds.setdefault((run.cell.index // 2, run.replicate), []).append(run.seed)
        grid = dict(run.cell.grid)
        assert run.seed == derive_seed(7, grid, run.replicate)
    assert all(len(pair) == 2 and pair[0] == pair[1] for pair in seeds.values())
    distinct = {pair[0] for pair in seeds.values()}
    assert len(distinct) == 8  # 4 grid combinations x 2 replicates
    # Without the variants, each grid combination runs on the same seeds as its variants do.
    plain = parse_experiment(VARIANTS[: VARIANTS.index("[[variants]]")])
    assert [r.seed for r in plain.runs()] == [r.seed for r in experiment.runs()][::2]


def test_variants_count_robots_and_cycles_of_their_own() -> None:
    text = VARIANTS.replace("robots = 4\ncycles = 2000\n", "").replace(
        "t_snap = 25", "t_snap = 25\nrobots = 6\ncycles = 3000"
    )
    experiment = parse_experiment(text)
    assert experiment.robot_steps() == 2 * 4 * (26 * 80_000 + 6 * 3000)
    assert sum(r.settings.robots * r.settings.cycles for r in experiment.runs()) == (
        experiment.robot_steps()
    )


def test_the_fingerprint_includes_variants_only_where_the_file_has_them() -> None:
    experiment = parse_experiment(VARIANTS)
    assert experiment.definition()["variants"] == [
        {"snapshot_phase": "global"},
        {"snapshot_phase": "per_robot", "t_snap": 25},
    ]
    plain = parse_experiment(VARIANTS[: VARIANTS.index("[[variants]]")])
    assert "variants" not in plain.definition()
    assert plain.fingerprint() != experiment.fingerprint()
    changed = parse_experiment(VARIANTS.replace("t_snap = 25", "t_snap = 30"))
    assert changed.fingerprint() != experiment.fingerprint()
    grown = parse_experiment(VARIANTS.replace("seeds = 2", "seeds = 3"))
    assert grown.grows(experiment.fingerprint(), experiment.seeds)
    assert not changed.model_copy(update={"seeds": 3}).grows(experiment.fingerprint(), 2)


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        (
            "t_snap = 25",
            "t_snap = 25\nrobots = 5",
            "study.toml:19: variants[1].robots: 'robots' is both fixed in [settings] and set in "
            "[[variants]]; keep each setting in one table",
        ),
        (
            "t_snap = 25",
            "t_snap = 25\nparents = 3",
            "study.toml:19: variants[1].parents: 'parents' is both varied in [grid] and set in "
            "[[variants]]; keep each setting in one table",
        ),
        (
            'snapshot_phase = "global"\n',
            "",
            "study.toml:13: variants[0]: empty variant: each of several variants needs a setting "
            "of its own; to compare with the base settings, write out the base value of a key "
            "that another variant sets",
        ),
        (
            'snapshot_phase = "per_robot"\nt_snap = 25',
            'snapshot_phase = "global"\nt_snap = 50',  # the default: variants[0]'s settings
            "study.toml:16: variants[1]: expected distinct variants, got the settings of "
            "variants[0] again",
        ),
        (
            "t_snap = 25",
            "t_snp = 25",
            "study.toml:18: variants[1].t_snp: unknown setting 't_snp': expected a field of the "
            "settings model; did you mean 't_snap'?",
        ),
        (
            "t_snap = 25",
            't_snap = "25"',
            "study.toml:18: variants[1].t_snap: Input should be a valid integer (got '25')",
        ),
        (
            "t_snap = 25",
            "t_snap = 0",
            "study.toml:18: variants[1].t_snap: Input should be greater than or equal to 1 (got 0)",
        ),
        (
            "t_snap = 25",
            't_snap = 25\nrobot_sensing = "centre"\nsensor_mode = "rays"',
            "study.toml:16: variants[1]: the variant's settings are inconsistent: Value error, "
            "robot_sensing 'centre' needs sensor_mode 'cone': a ray hits a robot's disc "
            "wherever it lies",
        ),
    ],
    ids=["fixed", "varied", "empty", "same", "unknown", "type", "bound", "inconsistent"],
)
def test_bad_variants_are_refused_with_file_line_and_key(old: str, new: str, expected: str) -> None:
    assert old in VARIANTS
    assert str(error_of(VARIANTS.replace(old, new))) == expected


def test_a_variant_inconsistent_with_a_grid_value_is_named() -> None:
    text = VARIANTS.replace("parents = [2, 5]", 'sensor_mode = ["cone", "rays"]')
    (problem,) = error_of(text.replace("t_snap = 25", 'robot_sensing = "centre"')).problems
    assert (problem.key, problem.line) == ("variants[1]", 16)
    # Fixed settings inconsistent with the grid are blamed on them, not on the first variant.
    fixed = text.replace("cycles = 2000", 'cycles = 2000\nrobot_sensing = "centre"')
    (problem,) = error_of(fixed).problems
    assert problem.key == "settings" and "a cell's settings are inconsistent" in problem.message


def test_one_empty_variant_and_inline_variants() -> None:
    # A single empty variant is the base settings: the grid's cells on the grid's seeds.
    plain = parse_experiment(VARIANTS[: VARIANTS.index("[[variants]]")])
    one = parse_experiment(VARIANTS[: VARIANTS.index("[[variants]]")] + "[[variants]]\n")
    assert [r.seed for r in one.runs()] == [r.seed for r in plain.runs()]
    assert [c.settings for c in one.cells()] == [c.settings for c in plain.cells()]
    assert one.fingerprint() == plain.fingerprint()
    inline = VARIANTS[: VARIANTS.index("[[variants]]")].replace(
        "[settings]", "variants = [{t_snap = 25}, {t_snap = 25.0}]\n\n[settings]"
    )
    assert str(error_of(inline)) == (
        "study.toml:5: variants[1].t_snap: Input should be a valid integer (got 25.0)"
    )
    same = inline.replace("25.0", "25")
    assert str(error_of(same)) == (
        "study.toml:5: variants[1]: expected distinct variants, got the settings of "
        "variants[0] again"
    )


def test_limits_name_the_variant_that_exceeds_them() -> None:
    text = VARIANTS.replace("cycles = 2000\n", "")
    cycles = error_of(text.replace("t_snap = 25", f"cycles = {MAX_CYCLES + 1}"))
    assert [(p.key, p.line) for p in cycles.problems] == [("variants[1].cycles", 17)]
    record = error_of(text.replace("t_snap = 25", "cycles = 500"))
    (problem,) = record.problems
    assert (problem.key, problem.line) == ("settings.record_interval", None)  # the default
    assert "in cell 1 (memory_genome = true, parents = 2, cycles = 500" in problem.message
    own = error_of(text.replace("t_snap = 25", "record_interval = 90000"))
    assert [(p.key, p.line) for p in own.problems] == [("variants[1].record_interval", 17)]


def test_schema_describes_variants_as_settings_tables() -> None:
    variants = json.loads(schema_text())["properties"]["variants"]
    assert variants["type"] == "array"
    assert variants["items"] == {"$ref": "#/$defs/SettingsTable"}
