"""Experiment files: validation messages, the grid's expansion, seeds and the JSON Schema."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from marbctl.engine.settings import Settings
from marbctl.experiment import (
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
