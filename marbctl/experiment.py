"""Experiment files: a declarative factorial study, validated and expanded into runs.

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

Values are checked against the settings model's types and bounds, strictly (``"5"`` is not an
integer); a field file named in ``field`` is read by the worker that computes the run, relative to
its working directory.

The cells are the cartesian product of the ``[grid]`` lists (in the order of the settings model's
fields, whatever the order in the file); the runs are the cells times the replicates, listed
replicate by replicate so that a partly done study covers every cell.

Seeds: run ``(cell, replicate)`` gets ``derive_seed(base_seed, varied, replicate)``, the first
8 bytes of the SHA-256 of the canonical JSON text of
``{"base_seed": base_seed, "cell": {grid key: value, ...}, "replicate": replicate}`` (keys sorted,
no spaces, values as the settings model dumps them to JSON), read big-endian and shifted right by
one bit so the seed fits a signed 64-bit SQLite integer. A seed depends only on its own cell's
values, so adding a value to a grid list or a cell to the study leaves every other run's seed as
it was; adding a new key to ``[grid]`` changes the cells, and so the seeds, of every run.
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import json
import re
import sys
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model, model_validator
from pydantic.fields import FieldInfo

from marbctl.engine.settings import Settings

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


class ExperimentError(ValueError):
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
        __doc__="Fixed settings: any setting of the engine, the same for every run.",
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


def derive_seed(base_seed: int, varied: Mapping[str, Any], replicate: int) -> int:
    """The seed of one run, stable under changes to other cells (see the module docstring).

    Args:
        base_seed: the experiment's ``base_seed``.
        varied: the cell's values of the ``[grid]`` keys, as JSON values.
        replicate: the replicate index, 0-based.

    Returns:
        An integer in [0, 2**63).
    """
    text = json.dumps(
        {"base_seed": base_seed, "cell": dict(varied), "replicate": replicate},
        sort_keys=True,
        separators=(",", ":"),
    )
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "big") >> 1


@dataclass(frozen=True)
class Cell:
    """One combination of the grid's values.

    Attributes:
        index: position in the cartesian product, 0-based.
        varied: the cell's value of each ``[grid]`` key, as JSON values, in settings order.
        settings: the fully resolved settings of the cell's runs.
    """

    index: int
    varied: Mapping[str, Any]
    settings: Settings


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
    """A factorial study: fixed settings, a grid of varied settings and replicates per cell."""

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

    @model_validator(mode="after")
    def _check_tables(self) -> Experiment:
        problems = _table_problems(self.fixed_keys, self.varied)
        if problems:
            raise ValueError("; ".join(f"{p.key}: {p.message}" for p in problems))
        return self

    @property
    def fixed_keys(self) -> set[str]:
        """Settings given in ``[settings]``."""
        return set(self.settings.model_fields_set)

    @property
    def varied_keys(self) -> tuple[str, ...]:
        """Settings given in ``[grid]``, in the settings model's field order."""
        given = self.grid.model_fields_set
        return tuple(name for name in Settings.model_fields if name in given)

    @property
    def fixed(self) -> dict[str, Any]:
        """The fixed settings as JSON values."""
        return self.settings.model_dump(mode="json", include=self.fixed_keys)

    @property
    def varied(self) -> dict[str, list[Any]]:
        """The grid as JSON values, in the settings model's field order."""
        dumped = self.grid.model_dump(mode="json")
        return {key: dumped[key] for key in self.varied_keys}

    @property
    def base_settings(self) -> Settings:
        """The defaults with the fixed settings applied."""
        return Settings(**self.settings.model_dump(include=self.fixed_keys))

    def cells(self) -> tuple[Cell, ...]:
        """The cartesian product of the grid; a study without a grid has one cell."""
        keys = self.varied_keys
        native = {key: list(getattr(self.grid, key)) for key in keys}
        dumped = self.varied
        fixed = self.settings.model_dump(include=self.fixed_keys)
        cells = []
        positions = itertools.product(*(range(len(native[key])) for key in keys))
        for index, position in enumerate(positions):
            values = {key: native[key][i] for key, i in zip(keys, position, strict=True)}
            varied = {key: dumped[key][i] for key, i in zip(keys, position, strict=True)}
            cells.append(Cell(index, varied, Settings(**fixed, **values)))
        return tuple(cells)

    def runs(self) -> tuple[RunSpec, ...]:
        """Every run, replicate-major: replicate 0 of every cell first, then replicate 1, ..."""
        cells = self.cells()
        return tuple(
            RunSpec(cell, replicate, derive_seed(self.base_seed, cell.varied, replicate))
            for replicate in range(self.seeds)
            for cell in cells
        )

    def robot_steps(self) -> int:
        """Total simulated robot-cycles of the study: sum over runs of robots x cycles."""
        per_cell = sum(cell.settings.robots * cell.settings.cycles for cell in self.cells())
        return per_cell * self.seeds

    def definition(self) -> dict[str, Any]:
        """What makes two files the same study: seeds, base seed, fixed settings and grid.

        The name, the description, comments and layout are not part of it, nor are the settings
        left at their defaults.
        """
        return {
            "seeds": self.seeds,
            "base_seed": self.base_seed,
            "settings": dict(sorted(self.fixed.items())),
            "grid": self.varied,
        }

    def fingerprint(self) -> str:
        """SHA-256 hex digest of :meth:`definition` as canonical JSON."""
        text = json.dumps(self.definition(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def _table_problems(fixed: set[str], grid: Mapping[str, list[Any]]) -> list[Problem]:
    """Settings both fixed and varied, and grid lists with a repeated value."""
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
        texts = [json.dumps(value, sort_keys=True) for value in grid[key]]
        if len(set(texts)) != len(texts):
            problems.append(
                Problem(f"grid.{key}", f"expected distinct values, got {', '.join(texts)}")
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
_KEY_RE = re.compile(r"^\s*[\"']?([A-Za-z0-9_\-]+)[\"']?\s*=")


def _key_lines(text: str) -> dict[tuple[str, str], int]:
    """Line of each ``key =`` of the file, by (table, key); the top level is table ''."""
    lines: dict[tuple[str, str], int] = {}
    table = ""
    for number, line in enumerate(text.splitlines(), start=1):
        header = _TABLE_RE.match(line)
        if header:
            table = header.group(1).strip().strip("\"'")
            lines.setdefault(("", table), number)
            continue
        key = _KEY_RE.match(line)
        if key:
            lines.setdefault((table, key.group(1)), number)
    return lines


def _problem(error: Mapping[str, Any], lines: Mapping[tuple[str, str], int]) -> Problem:
    loc = [str(part) for part in error["loc"]]
    if loc and loc[0] in ("settings", "grid") and len(loc) > 1:
        table, key = loc[0], loc[1]
        line = lines.get((table, key), lines.get(("", table)))
    elif loc:
        table, key = "", loc[0]
        line = lines.get(("", key))
    else:
        table, key, line = "", "", None
    dotted = ".".join(loc[:2]) + "".join(f"[{part}]" for part in loc[2:])
    if error["type"] == "extra_forbidden":
        if table:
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
    return Problem(dotted, message, line)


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
            settings, grid = data.get("settings", {}), data.get("grid", {})
            for problem in _table_problems(set(settings), grid):
                table, key = problem.key.split(".", 1)
                problems.append(Problem(problem.key, problem.message, lines.get((table, key))))
        raise ExperimentFileError(source, problems) from None
    try:
        experiment.cells()
    except ValidationError as error:
        problems = [
            Problem("settings", f"a cell's settings are inconsistent: {detail['msg']}")
            for detail in error.errors()
        ]
        raise ExperimentFileError(source, problems) from None
    return experiment


def load_experiment(path: str | Path) -> ExperimentFile:
    """Read and validate an experiment file.

    Raises:
        ExperimentFileError: the file is missing, unreadable or invalid.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        problem = Problem("", f"cannot read the file: {error}")
        raise ExperimentFileError(str(path), [problem]) from None
    return ExperimentFile(path, text, parse_experiment(text, str(path)))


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
