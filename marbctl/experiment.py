"""Experiment files: a declarative study, validated and expanded into runs.

An experiment file is TOML::

    name = "paper2010"
    description = "..."
    seeds = 26          # replicates per cell
    base_seed = 2010

    [settings]          # fixed settings, any field of marbctl.engine.settings.Settings
    cycles = 80000

    [grid]              # varied settings: each value is a non-empty list
    memory_genome = [true, false]
    parents = [1, 2, 3]

    [[variants]]        # optional: bundles of settings that need not form a product
    snapshot_phase = "global"

    [[variants]]
    snapshot_phase = "per_robot"
    t_snap = 25

Values are checked against the settings model's types and bounds, strictly (``"5"`` is not an
integer). ``load_experiment`` also loads every field the study names and places each swarm once
(:func:`check_worlds`), so that a missing field file or a swarm without room is refused before
anything is stored; a field file is read relative to the working directory.

The cells are the cartesian product of the ``[grid]`` lists (in the order of the settings model's
fields, whatever the order in the file) times the variants: for each combination of the grid's
values, each variant in file order. A variant is a table of settings checked like ``[settings]``;
a key it leaves out that another variant sets takes the base value (the fixed setting or the
default), so every cell has a value of every variant key. A variant key may be neither fixed nor
varied in the grid; among several variants none may be empty, and no two may resolve to the same
settings. Without ``[[variants]]`` the cells are the grid's alone. The runs are the cells times
the replicates, listed replicate by replicate so that a partly done study covers every cell.

Seeds: run ``(cell, replicate)`` gets ``derive_seed(base_seed, grid, replicate)``, the first
8 bytes of the SHA-256 of the canonical JSON text of
``{"base_seed": base_seed, "cell": {grid key: value, ...}, "replicate": replicate}`` (keys sorted,
no spaces, values as the settings model dumps them to JSON), read big-endian and shifted right by
one bit so the seed fits a signed 64-bit SQLite integer. A seed depends only on its own cell's
values of the ``[grid]`` keys, so adding a value to a grid list or a cell to the study leaves
every other run's seed as it was; adding a new key to ``[grid]`` changes the cells, and so the
seeds, of every run. The variant is not part of it: the variants of one grid combination run on
the same seeds, replicate by replicate, so a comparison of variants is paired by construction,
and adding or changing a variant leaves every seed as it was.
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import json
import math
import re
import sys
import tomllib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model, model_validator
from pydantic.fields import FieldInfo

from marbctl.engine.settings import Settings
from marbctl.errors import MarbctlError
from marbctl.world.field import FieldError, load_field
from marbctl.world.placement import PlacementError, initial_poses

#: The JSON Schema dialect of ``schemas/experiment.schema.json``.
SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"

#: The checked-in schema, relative to the repository root.
SCHEMA_PATH = Path("schemas") / "experiment.schema.json"

#: Engine throughput used by :func:`estimate_seconds`, in robot-steps (one robot, one cycle) per
#: second and per worker process. Measured with ``benchmarks/bench_store.py`` (four cells of the
#: paper's study, 26 robots x 80,000 cycles, compiled kernel) on the project's shared 2-core
#: development machine: 1.1 M robot-steps/s of wall time with other jobs running (load 4). Runs
#: differ by 2x between cells (automaton size, Cross, the gate), so the estimate is a guide.
ROBOT_STEPS_PER_SECOND = 1.0e6

#: The most runs one experiment may have. Registering stores one row per run (about 1 kB), and
#: at the paper's 80,000 cycles a million runs are some 500 CPU-days: a study beyond this is a
#: mistake in the grid, refused before anything is expanded.
MAX_RUNS = 1_000_000

#: The most cycles one run may have: 1,250 times the paper's 80,000, about an hour for a swarm of
#: 26 robots. Beyond this a run is a typo, and the kernel's 64-bit cycle counters are not far.
MAX_CYCLES = 100_000_000


class ExperimentError(MarbctlError, ValueError):
    """An experiment file that cannot be read or does not describe a valid study."""


@dataclass(frozen=True)
class Problem:
    """One thing wrong with an experiment file.

    Attributes:
        key: dotted key of the offending value, e.g. ``grid.parents[2]``; empty for the file.
        message: what was expected and what was found.
        line: 1-based line in the file where the key is written, where it can be located.
    """

    key: str
    message: str
    line: int | None = None


class ExperimentFileError(ExperimentError):
    """An experiment file with invalid TOML, unknown keys, wrong types or inconsistent tables."""

    def __init__(self, source: str, problems: list[Problem]) -> None:
        self.source = source
        self.problems = tuple(problems)
        lines = []
        for problem in self.problems:
            where = f"{source}:{problem.line}" if problem.line is not None else source
            key = f" {problem.key}:" if problem.key else ""
            lines.append(f"{where}:{key} {problem.message}")
        super().__init__("\n".join(lines))


def _item_type(info: FieldInfo) -> Any:
    """The type of one value of a setting, with its constraints (``ge``, ``le``, ...)."""
    if info.metadata:
        return Annotated[(info.annotation, *info.metadata)]
    return info.annotation


def _settings_table() -> type[BaseModel]:
    fields: dict[str, Any] = {
        name: (_item_type(info), Field(info.default, description=info.description))
        for name, info in Settings.model_fields.items()
    }
    return create_model(
        "SettingsTable",
        __config__=ConfigDict(extra="forbid", frozen=True, strict=True),
        __doc__="Settings: any setting of the engine (fixed for every run, or one variant's).",
        **fields,
    )


def _grid_table() -> type[BaseModel]:
    fields: dict[str, Any] = {
        name: (
            list[_item_type(info)],  # type: ignore[misc]
            Field(
                default_factory=list,
                min_length=1,
                description=f"Values to vary: {info.description}",
            ),
        )
        for name, info in Settings.model_fields.items()
    }
    return create_model(
        "GridTable",
        __config__=ConfigDict(extra="forbid", frozen=True, strict=True),
        __doc__="Varied settings: each key is a setting, each value a non-empty list of values.",
        **fields,
    )


if TYPE_CHECKING:
    SettingsTable = BaseModel
    GridTable = BaseModel
else:
    SettingsTable = _settings_table()
    GridTable = _grid_table()


def derive_seed(base_seed: int, grid: Mapping[str, Any], replicate: int) -> int:
    """The seed of one run, stable under changes to other cells (see the module docstring).

    Args:
        base_seed: the experiment's ``base_seed``.
        grid: the cell's values of the ``[grid]`` keys, as JSON values (never a variant's).
        replicate: the replicate index, 0-based.

    Returns:
        An integer in [0, 2**63).
    """
    text = json.dumps(
        {"base_seed": base_seed, "cell": dict(grid), "replicate": replicate},
        sort_keys=True,
        separators=(",", ":"),
    )
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "big") >> 1


@dataclass(frozen=True)
class Cell:
    """One combination of the grid's values, with one of the variants where the file has them.

    Attributes:
        index: position among the study's cells (see :meth:`Experiment.iter_cells`), 0-based.
        varied: the cell's value of each varied setting, the ``[grid]`` keys and the keys of
            any variant, as JSON values, in settings order: what the store and the report see.
        settings: the fully resolved settings of the cell's runs.
        grid: the cell's value of each ``[grid]`` key, as JSON values: what its seeds derive
            from, the same for every variant.
        variant: the position of the cell's variant in ``[[variants]]``; None without variants.
    """

    index: int
    varied: Mapping[str, Any]
    settings: Settings
    grid: Mapping[str, Any]
    variant: int | None


@dataclass(frozen=True)
class RunSpec:
    """One run of an experiment: a cell, a replicate and the derived seed."""

    cell: Cell
    replicate: int
    seed: int

    @property
    def settings(self) -> Settings:
        """The run's resolved settings."""
        return self.cell.settings


class Experiment(BaseModel):
    """A study: fixed settings, a grid of varied settings, variants, and replicates per cell."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    name: str = Field(
        pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$",
        max_length=100,
        description="Unique name of the study in a database (letters, digits, '_', '.', '-').",
    )
    description: str = Field("", description="What the study is for.")
    seeds: int = Field(ge=1, le=100_000, description="Replicates (seeds) per cell.")
    base_seed: int = Field(
        0, ge=0, lt=2**63, description="Root of every run's seed (see derive_seed)."
    )
    settings: SettingsTable = Field(default_factory=SettingsTable, description="Fixed settings.")
    grid: GridTable = Field(
        default_factory=GridTable, description="Varied settings; cells are their product."
    )
    variants: list[SettingsTable] = Field(
        default_factory=list,
        description=(
            "Bundles of settings, each a table like [settings]: every combination of the grid "
            "runs once per variant, every variant on the same seeds."
        ),
    )

    @model_validator(mode="after")
    def _check_tables(self) -> Experiment:
        problems = _table_problems(self.fixed, self.grid_values, self.variant_tables)
        if problems:
            raise ValueError("; ".join(f"{p.key}: {p.message}" for p in problems))
        return self

    @property
    def fixed_keys(self) -> set[str]:
        """Settings given in ``[settings]``."""
        return set(self.settings.model_fields_set)

    @property
    def grid_keys(self) -> tuple[str, ...]:
        """Settings given in ``[grid]``, in the settings model's field order."""
        given = self.grid.model_fields_set
        return tuple(name for name in Settings.model_fields if name in given)

    @property
    def variant_keys(self) -> tuple[str, ...]:
        """Settings given in any ``[[variants]]`` table, in the settings model's field order."""
        given = {key for table in self.variants for key in table.model_fields_set}
        return tuple(name for name in Settings.model_fields if name in given)

    @property
    def varied_keys(self) -> tuple[str, ...]:
        """Settings that differ between cells: the grid's and the variants' keys, in the settings
        model's field order."""
        given = {*self.grid_keys, *self.variant_keys}
        return tuple(name for name in Settings.model_fields if name in given)

    @property
    def fixed(self) -> dict[str, Any]:
        """The fixed settings as JSON values."""
        return self.settings.model_dump(mode="json", include=self.fixed_keys)

    @property
    def grid_values(self) -> dict[str, list[Any]]:
        """The grid as JSON values, in the settings model's field order."""
        dumped = self.grid.model_dump(mode="json")
        return {key: dumped[key] for key in self.grid_keys}

    @property
    def variant_tables(self) -> list[dict[str, Any]]:
        """Each variant's settings as written, as JSON values."""
        return [
            table.model_dump(mode="json", include=table.model_fields_set) for table in self.variants
        ]

    @property
    def variant_values(self) -> list[dict[str, Any]]:
        """Each variant's value of every variant key, as JSON values in the settings model's field
        order: its own value, else the base value (the fixed setting or the default)."""
        keys = self.variant_keys
        base = self.settings.model_dump(mode="json", include=set(keys))
        return [{key: table.get(key, base[key]) for key in keys} for table in self.variant_tables]

    @property
    def varied(self) -> dict[str, list[Any]]:
        """Each varied setting's values as JSON values, in the settings model's field order: the
        grid's lists, and each variant key's distinct values over the variants."""
        values = dict(self.grid_values)
        variants = self.variant_values
        for key in self.variant_keys:
            distinct: list[Any] = []
            for variant in variants:
                if variant[key] not in distinct:
                    distinct.append(variant[key])
            values[key] = distinct
        return {key: values[key] for key in self.varied_keys}

    @property
    def base_settings(self) -> Settings:
        """The defaults with the fixed settings applied."""
        return Settings(**self.settings.model_dump(include=self.fixed_keys))

    def cell_count(self) -> int:
        """How many cells the study has (grid combinations x variants), counted without
        expanding the grid."""
        combinations = math.prod(len(values) for values in self.grid_values.values())
        return combinations * max(1, len(self.variants))

    def run_count(self) -> int:
        """How many runs the study has: cells times seeds."""
        return self.cell_count() * self.seeds

    def iter_cells(self) -> Iterator[Cell]:
        """The cells, one at a time: for each combination of the grid's values (their cartesian
        product; without a grid, one), each variant in file order (without variants, the
        combination alone)."""
        keys = self.grid_keys
        native = {key: list(getattr(self.grid, key)) for key in keys}
        dumped = self.grid_values
        fixed = self.settings.model_dump(include=self.fixed_keys)
        variants = self._variant_parts()
        order = self.varied_keys
        positions = itertools.product(*(range(len(native[key])) for key in keys))
        index = itertools.count()
        for position in positions:
            values = {key: native[key][i] for key, i in zip(keys, position, strict=True)}
            grid = {key: dumped[key][i] for key, i in zip(keys, position, strict=True)}
            for number, written, own in variants:
                merged = grid | own
                varied = {key: merged[key] for key in order}
                yield Cell(
                    next(index), varied, Settings(**fixed, **values, **written), grid, number
                )

    def _variant_parts(self) -> list[tuple[int | None, dict[str, Any], dict[str, Any]]]:
        """Each variant's position, its settings as written, and its value of every variant key
        (see :attr:`variant_values`); without variants, one part that changes nothing."""
        if not self.variants:
            return [(None, {}, {})]
        written = [table.model_dump(include=table.model_fields_set) for table in self.variants]
        return list(zip(range(len(written)), written, self.variant_values, strict=True))

    def cells(self) -> tuple[Cell, ...]:
        """Every cell (see :meth:`iter_cells`)."""
        return tuple(self.iter_cells())

    def iter_runs(self, first_replicate: int = 0) -> Iterator[RunSpec]:
        """Every run, replicate-major: replicate 0 of every cell first, then replicate 1, ...

        The variants of a grid combination share its seeds (see :func:`derive_seed`).

        Args:
            first_replicate: start at this replicate (the runs a grown study adds).
        """
        for replicate in range(first_replicate, self.seeds):
            for cell in self.iter_cells():
                yield RunSpec(cell, replicate, derive_seed(self.base_seed, cell.grid, replicate))

    def runs(self) -> tuple[RunSpec, ...]:
        """Every run (see :meth:`iter_runs`)."""
        return tuple(self.iter_runs())

    def robot_steps(self) -> int:
        """Total simulated robot-cycles of the study: sum over runs of robots x cycles.

        Summed over the grid's lists and the variants rather than the cells, so a large grid is
        not expanded.
        """
        base = self.base_settings
        grid = self.grid_values
        others = math.prod(
            len(values) for key, values in grid.items() if key not in ("robots", "cycles")
        )
        total = 0
        for variant in self.variant_values or [{}]:
            robots = grid.get("robots", [variant.get("robots", base.robots)])
            cycles = grid.get("cycles", [variant.get("cycles", base.cycles)])
            total += sum(robots) * sum(cycles)
        return total * others * self.seeds

    def definition(self) -> dict[str, Any]:
        """What makes two files the same study: seeds, base seed, fixed settings, grid and, where
        the file has them, the variants as written.

        The name, the description, comments and layout are not part of it, nor are the settings
        left at their defaults, nor a single empty variant (its cells are the grid's alone).
        """
        definition = {
            "seeds": self.seeds,
            "base_seed": self.base_seed,
            "settings": dict(sorted(self.fixed.items())),
            "grid": self.grid_values,
        }
        if any(self.variant_tables):
            definition["variants"] = self.variant_tables
        return definition

    def fingerprint(self) -> str:
        """SHA-256 hex digest of :meth:`definition` as canonical JSON."""
        text = json.dumps(self.definition(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def grows(self, fingerprint: str, seeds: int) -> bool:
        """Whether this study is the one of ``fingerprint`` and ``seeds`` with more seeds.

        The one change a registered study may take: its new replicates are new runs, and every
        other run keeps its seed (see :func:`derive_seed`).
        """
        same = self.model_copy(update={"seeds": seeds}).fingerprint() == fingerprint
        return self.seeds > seeds and same


def _table_problems(
    fixed: Mapping[str, Any], grid: Mapping[str, list[Any]], variants: Sequence[Mapping[str, Any]]
) -> list[Problem]:
    """Settings in two tables, grid lists with a repeated value, and variants that are empty
    or the same as another.

    Args:
        fixed: the fixed settings, by key.
        grid: the grid's lists, by key.
        variants: each variant's settings as written.
    """
    problems = []
    for key in grid:
        if key in fixed:
            problems.append(
                Problem(
                    f"grid.{key}",
                    f"{key!r} is both fixed in [settings] and varied in [grid]; "
                    "keep each setting in one table",
                )
            )
        values = list(grid[key])
        # By equality, not by text: the file's 2 and 2.0 are one value of a float setting.
        repeated = [value for i, value in enumerate(values) if value in values[:i]]
        if repeated:
            texts = ", ".join(json.dumps(value, sort_keys=True) for value in values)
            problems.append(
                Problem(
                    f"grid.{key}",
                    f"expected distinct values, got {texts} "
                    f"({json.dumps(repeated[0], sort_keys=True)} is repeated)",
                )
            )
    return problems + _variant_problems(fixed, grid, variants)


def _variant_problems(
    fixed: Mapping[str, Any], grid: Mapping[str, list[Any]], variants: Sequence[Mapping[str, Any]]
) -> list[Problem]:
    """Variant keys also fixed or varied, empty variants among several, and variants that
    resolve to the settings of an earlier one (see :func:`_table_problems`)."""
    problems = []
    for i, variant in enumerate(variants):
        if not variant and len(variants) > 1:
            problems.append(
                Problem(
                    f"variants[{i}]",
                    "empty variant: each of several variants needs a setting of its own; to "
                    "compare with the base settings, write out the base value of a key that "
                    "another variant sets",
                )
            )
        for key in variant:
            if key in fixed or key in grid:
                table = "fixed in [settings]" if key in fixed else "varied in [grid]"
                problems.append(
                    Problem(
                        f"variants[{i}].{key}",
                        f"{key!r} is both {table} and set in [[variants]]; "
                        "keep each setting in one table",
                    )
                )
    keys = {key for variant in variants for key in variant}
    base = {key: fixed.get(key, Settings.model_fields[key].default) for key in keys}
    resolved = [base | dict(variant) for variant in variants]
    for i, values in enumerate(resolved):
        if variants[i] and values in resolved[:i]:
            problems.append(
                Problem(
                    f"variants[{i}]",
                    f"expected distinct variants, got the settings of "
                    f"variants[{resolved.index(values)}] again",
                )
            )
    return problems


def estimate_seconds(robot_steps: int, workers: int) -> float:
    """Wall time for ``robot_steps`` on ``workers`` processes at :data:`ROBOT_STEPS_PER_SECOND`."""
    return robot_steps / (ROBOT_STEPS_PER_SECOND * max(1, workers))


@dataclass(frozen=True)
class ExperimentFile:
    """An experiment as read from a file: where it came from, its text and its model."""

    path: Path
    text: str
    experiment: Experiment


_TABLE_RE = re.compile(r"^\s*\[\s*([A-Za-z0-9_.\-\"' ]+?)\s*\]\s*(#.*)?$")
_ARRAY_TABLE_RE = re.compile(r"^\s*\[\[\s*([A-Za-z0-9_.\-\"' ]+?)\s*\]\]\s*(#.*)?$")
_KEY_RE = re.compile(r"^\s*[\"']?([A-Za-z0-9_\-]+)[\"']?\s*=")


def _key_lines(text: str) -> dict[tuple[str, str], int]:
    """Line of each ``key =`` and table header of the file, by (table, key); the top level is
    table '', and the i-th table of an array ``[[name]]`` is table ``name[i]``."""
    lines: dict[tuple[str, str], int] = {}
    counts: dict[str, int] = {}
    table = ""
    for number, line in enumerate(text.splitlines(), start=1):
        array = _ARRAY_TABLE_RE.match(line)
        header = array or _TABLE_RE.match(line)
        if header:
            table = header.group(1).strip().strip("\"'")
            lines.setdefault(("", table), number)
            if array:
                counts[table] = counts.get(table, 0) + 1
                table = f"{table}[{counts[table] - 1}]"
                lines.setdefault(("", table), number)
            continue
        key = _KEY_RE.match(line)
        if key:
            lines.setdefault((table, key.group(1)), number)
    return lines


def _dotted(loc: Sequence[int | str]) -> str:
    """A location in the file as a dotted key: ``grid.parents[2]``, ``variants[1].t_snap``."""
    text = ""
    for part in loc:
        text += f"[{part}]" if isinstance(part, int) else f".{part}" if text else part
    return text


def _line_of(key: str, lines: Mapping[tuple[str, str], int]) -> int | None:
    """The line of a dotted key, else of its table (``[[variants]]``, then ``variants =``)."""
    table, _, name = key.partition(".")
    places = [(table, name.partition("[")[0]), ("", table), ("", table.partition("[")[0])]
    return next((lines[place] for place in places if place in lines), None)


def _problem(error: Mapping[str, Any], lines: Mapping[tuple[str, str], int]) -> Problem:
    loc = error["loc"]
    dotted = _dotted(loc)
    if error["type"] == "extra_forbidden":
        key = str(loc[-1])
        if len(loc) > 1:
            close = difflib.get_close_matches(key, list(Settings.model_fields), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            message = f"unknown setting {key!r}: expected a field of the settings model{hint}"
        else:
            known = ", ".join(Experiment.model_fields)
            message = f"unknown key {key!r}: expected one of {known}"
    elif error["type"] == "value_error":
        message = str(error.get("ctx", {}).get("error", error["msg"]))
    elif error["type"] == "missing":
        message = "missing: this key is required"
    else:
        message = f"{error['msg']} (got {error['input']!r})"
    return Problem(dotted, message, _line_of(dotted, lines))


def parse_experiment(text: str, source: str = "<experiment>") -> Experiment:
    """Validate the text of an experiment file.

    Args:
        text: the TOML text.
        source: the file's name, used in error messages.

    Raises:
        ExperimentFileError: naming the source, the key, the line and what was expected.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        match = re.search(r"line (\d+)", str(error))
        line = int(match.group(1)) if match else None
        raise ExperimentFileError(source, [Problem("", f"invalid TOML: {error}", line)]) from None
    lines = _key_lines(text)
    try:
        experiment = Experiment.model_validate(data)
    except ValidationError as error:
        problems = [_problem(detail, lines) for detail in error.errors() if detail["loc"]]
        if len(problems) < len(error.errors()):
            # The whole-model check failed: redo it on the raw tables to name keys and lines.
            tables = data.get("settings", {}), data.get("grid", {}), data.get("variants", [])
            for problem in _table_problems(*tables):
                problems.append(Problem(problem.key, problem.message, _line_of(problem.key, lines)))
        if not problems:
            problems = [Problem("", str(detail["msg"])) for detail in error.errors()]
        raise ExperimentFileError(source, problems) from None
    problems = _size_problems(experiment, lines) or _cell_problems(experiment, lines)
    if problems:
        raise ExperimentFileError(source, problems)
    return experiment


def _size_problems(experiment: Experiment, lines: Mapping[tuple[str, str], int]) -> list[Problem]:
    """A study beyond :data:`MAX_RUNS`, or a cycles value beyond :data:`MAX_CYCLES`."""
    problems = []
    cells, runs = experiment.cell_count(), experiment.run_count()
    if runs > MAX_RUNS:
        problems.append(
            Problem(
                "grid",
                f"the study has {runs:,} runs ({cells:,} cells x {experiment.seeds:,} seeds): "
                f"expected at most {MAX_RUNS:,}; use fewer values or seeds, or split the study",
                lines.get(("", "grid"), lines.get(("", "seeds"))),
            )
        )
    for table, key, cycles in _cycles_given(experiment):
        if cycles > MAX_CYCLES:
            problems.append(
                Problem(
                    key,
                    f"expected at most {MAX_CYCLES:,} cycles per run, got {cycles:,}",
                    lines.get((table, "cycles")),
                )
            )
    return problems


def _cycles_given(experiment: Experiment) -> list[tuple[str, str, int]]:
    """Each cycles value of the study as (table, dotted key, value): the grid's list, else the
    variants that set it, else the fixed or default value."""
    if "cycles" in experiment.grid_values:
        return [
            ("grid", f"grid.cycles[{i}]", cycles)
            for i, cycles in enumerate(experiment.grid_values["cycles"])
        ]
    variants = [
        (f"variants[{i}]", f"variants[{i}].cycles", table["cycles"])
        for i, table in enumerate(experiment.variant_tables)
        if "cycles" in table
    ]
    return variants or [("settings", "settings.cycles", experiment.settings.model_dump()["cycles"])]


def _table_of(experiment: Experiment, cell: Cell, key: str) -> str:
    """The table that gives a cell its value of a setting: ``grid``, its variant (e.g.
    ``variants[1]``), else ``settings`` (also for a default)."""
    if key in experiment.grid_values:
        return "grid"
    if cell.variant is not None and key in experiment.variants[cell.variant].model_fields_set:
        return f"variants[{cell.variant}]"
    return "settings"


def _cell_problems(experiment: Experiment, lines: Mapping[tuple[str, str], int]) -> list[Problem]:
    """The first cell whose settings are inconsistent or record nothing, one cell at a time."""
    try:
        for cell in experiment.iter_cells():
            settings = cell.settings
            if settings.record_interval > settings.cycles:
                table = _table_of(experiment, cell, "record_interval")
                return [
                    Problem(
                        f"{table}.record_interval",
                        f"record_interval {settings.record_interval} is larger than cycles "
                        f"{settings.cycles}{_cell_text(cell)}: the run would record no "
                        "snapshot; expected record_interval <= cycles",
                        lines.get((table, "record_interval")),
                    )
                ]
    except ValidationError as error:
        return _inconsistency_problems(experiment, error, lines)
    return []


def _inconsistency_problems(
    experiment: Experiment, error: ValidationError, lines: Mapping[tuple[str, str], int]
) -> list[Problem]:
    """A cell's settings that the settings model refuses, blamed on the first variant that makes
    them so, or on the fixed settings and the grid where they do so without a variant.

    Args:
        experiment: the study.
        error: the refusal of the first inconsistent cell.
        lines: the file's lines by (table, key), see :func:`_key_lines`.
    """
    if _first_refusal(experiment.model_copy(update={"variants": []})) is None:
        for i, variant in enumerate(experiment.variants):
            alone = _first_refusal(experiment.model_copy(update={"variants": [variant]}))
            if alone is not None:
                key = f"variants[{i}]"
                line = _line_of(key, lines)
                return [
                    Problem(key, f"the variant's settings are inconsistent: {detail['msg']}", line)
                    for detail in alone.errors()
                ]
    return [
        Problem("settings", f"a cell's settings are inconsistent: {detail['msg']}")
        for detail in error.errors()
    ]


def _first_refusal(experiment: Experiment) -> ValidationError | None:
    """The settings model's refusal of the first inconsistent cell of a study, or None."""
    try:
        for _cell in experiment.iter_cells():
            pass
    except ValidationError as error:
        return error
    return None


def _cell_text(cell: Cell) -> str:
    if not cell.varied:
        return ""
    values = ", ".join(f"{key} = {json.dumps(value)}" for key, value in cell.varied.items())
    return f" in cell {cell.index} ({values})"


def check_worlds(experiment: Experiment) -> list[str]:
    """Load every field the study names and place its swarm as its first run would.

    The workers do both at the start of each run; a missing or broken field file, walls outside
    the field, or a swarm with no room would otherwise fail every run of its cells. Each
    distinct world is tried once, with the seed of the first run of the first cell that uses
    it, which draws exactly that run's placement.

    Returns:
        One message per world that cannot be built, naming the cells that use it.
    """
    tried: dict[tuple[Any, ...], str | None] = {}
    users: dict[tuple[Any, ...], list[int]] = {}
    for cell in experiment.iter_cells():
        s = cell.settings
        world = (s.field_name, s.robots, s.start_clearance, s.start_region, s.body_radius)
        users.setdefault(world, []).append(cell.index)
        if world in tried:
            continue
        try:
            field = load_field(s.field_name)
            seed = derive_seed(experiment.base_seed, cell.grid, 0)
            initial_poses(
                field,
                s.robots,
                np.random.default_rng(seed),
                clearance=s.start_clearance,
                region=s.start_region,
                radius=s.body_radius,
            )
        except (OSError, UnicodeDecodeError) as error:
            tried[world] = f"field {s.field_name!r}: cannot read the file: {error}"
        except (FieldError, PlacementError, ValueError) as error:
            tried[world] = str(error)
        else:
            tried[world] = None
    messages = []
    for world, message in tried.items():
        if message is not None:
            cells = users[world]
            if len(cells) < experiment.cell_count():
                shown = ", ".join(str(cell) for cell in cells[:10])
                message += f" (cells {shown}{', ...' if len(cells) > 10 else ''})"
            messages.append(message)
    return messages


def load_experiment(path: str | Path) -> ExperimentFile:
    """Read and validate an experiment file, and build the world of each of its cells.

    Raises:
        ExperimentFileError: the file is missing, unreadable or invalid, or names a field that
            cannot be loaded or a swarm that cannot be placed (see :func:`check_worlds`).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        problem = Problem("", f"cannot read the file: {error}")
        raise ExperimentFileError(str(path), [problem]) from None
    experiment = parse_experiment(text, str(path))
    problems = [Problem("", message) for message in check_worlds(experiment)]
    if problems:
        raise ExperimentFileError(str(path), problems)
    return ExperimentFile(path, text, experiment)


def experiment_json_schema() -> dict[str, Any]:
    """The JSON Schema of experiment files, for editors (e.g. Taplo's ``#:schema`` directive)."""
    schema = Experiment.model_json_schema()
    schema = {"$schema": SCHEMA_DIALECT} | {
        **schema,
        "title": "marbctl experiment file",
    }
    return schema


def schema_text() -> str:
    """:func:`experiment_json_schema` as the text checked in at :data:`SCHEMA_PATH`."""
    return json.dumps(experiment_json_schema(), indent=2, sort_keys=False) + "\n"


if __name__ == "__main__":
    # python -m marbctl.experiment [PATH]: write the schema to PATH (default: stdout).
    if len(sys.argv) > 1:
        Path(sys.argv[1]).write_text(schema_text(), encoding="utf-8")
    else:
        sys.stdout.write(schema_text())
