"""Fields: the rectangle of the experiments, its walls, the gate and declared obstacles.

A field is a set of wall segments in millimetres, origin at the lower-left corner, x to the right,
y up. Boxes and the field's border are stored as their segments, so the sensor model and both
engines see one kind of obstacle only.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from marbctl.errors import MarbctlError

WIDTH_MM = 1440.0
HEIGHT_MM = 980.0
GATE_X_MM = 720.0
GATE_OPENING_MM = 190.0


class FieldError(MarbctlError, ValueError):
    """A field name or field file that cannot be used."""


@dataclass(frozen=True)
class Gate:
    """The line a robot's centre must cross for a gate pass: x = ``x``, ``y_low < y < y_high``."""

    x: float
    y_low: float
    y_high: float


@dataclass(frozen=True, eq=False)
class Field:
    """A rectangular field with wall segments.

    Attributes:
        name: the field's name ('empty', 'gate', 'complex' or a file's stem).
        width: size along x in mm.
        height: size along y in mm.
        segments: wall segments, shape (n, 4) as (x1, y1, x2, y2) in mm; the border comes first.
        gate: the gate line, or None where the field has no gate.
    """

    name: str
    width: float
    height: float
    segments: np.ndarray
    gate: Gate | None = None


def _border(width: float, height: float) -> list[tuple[float, float, float, float]]:
    return [
        (0.0, 0.0, width, 0.0),
        (width, 0.0, width, height),
        (width, height, 0.0, height),
        (0.0, height, 0.0, 0.0),
    ]


def _box(x: float, y: float, w: float, h: float) -> list[tuple[float, float, float, float]]:
    return [
        (x, y, x + w, y),
        (x + w, y, x + w, y + h),
        (x + w, y + h, x, y + h),
        (x, y + h, x, y),
    ]


def _gate_wall(height: float) -> tuple[list[tuple[float, float, float, float]], Gate]:
    low = height / 2 - GATE_OPENING_MM / 2
    high = height / 2 + GATE_OPENING_MM / 2
    walls = [(GATE_X_MM, 0.0, GATE_X_MM, low), (GATE_X_MM, high, GATE_X_MM, height)]
    return walls, Gate(GATE_X_MM, low, high)


def _make(
    name: str,
    segments: list[tuple[float, float, float, float]],
    gate: Gate | None,
    width: float = WIDTH_MM,
    height: float = HEIGHT_MM,
) -> Field:
    array = np.array(segments, dtype=np.float64).reshape(-1, 4)
    array.setflags(write=False)
    return Field(name, width, height, array, gate)


def empty_field() -> Field:
    """The Collision Avoidance field: 1440 mm x 980 mm, walls on the border (§4, Fig. 3a)."""
    return _make("empty", _border(WIDTH_MM, HEIGHT_MM), None)


def gate_field() -> Field:
    """The Gate Passing field: a wall at x = 720 mm with a 190 mm opening centred (Fig. 3b)."""
    walls, gate = _gate_wall(HEIGHT_MM)
    return _make("gate", _border(WIDTH_MM, HEIGHT_MM) + walls, gate)


def complex_field() -> Field:
    """The gate field plus a few box obstacles, for transfer tests like the paper's Fig. 13."""
    walls, gate = _gate_wall(HEIGHT_MM)
    boxes = (
        _box(330.0, 440.0, 60.0, 100.0)
        + _box(1050.0, 200.0, 120.0, 40.0)
        + _box(1000.0, 700.0, 40.0, 120.0)
    )
    return _make("complex", _border(WIDTH_MM, HEIGHT_MM) + walls + boxes, gate)


BUILTIN_FIELDS = {"empty": empty_field, "gate": gate_field, "complex": complex_field}


def load_field(name_or_path: str | Path) -> Field:
    """A built-in field by name, or a field declared in a TOML file.

    A field file has ``width`` and ``height`` (mm, optional, default 1440 x 980), an optional
    ``gate = true`` (the middle wall with its opening), and arrays ``walls = [[x1, y1, x2, y2],
    ...]`` and ``boxes = [[x, y, w, h], ...]``. Every wall and box must lie inside the field and
    have non-zero extent.

    Raises:
        FieldError: the name is unknown or the file is invalid; the message names the file and the
            entry.
    """
    key = str(name_or_path)
    if key in BUILTIN_FIELDS:
        return BUILTIN_FIELDS[key]()
    path = Path(key)
    if not path.is_file():
        raise FieldError(
            f"unknown field {key!r}: expected one of {sorted(BUILTIN_FIELDS)} or a field file"
        )
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise FieldError(f"{path}: {exc}") from exc
    return field_from_dict(data, name=path.stem, source=str(path))


def field_from_dict(data: dict[str, object], name: str, source: str = "<field>") -> Field:
    """Build and validate a field from a field file's parsed content (see :func:`load_field`)."""
    unknown = set(data) - {"width", "height", "gate", "walls", "boxes"}
    if unknown:
        raise FieldError(
            f"{source}: unknown key {sorted(unknown)[0]!r}: expected width, height, gate, "
            "walls or boxes"
        )
    width = _positive(data.get("width", WIDTH_MM), "width", source)
    height = _positive(data.get("height", HEIGHT_MM), "height", source)
    segments = _border(width, height)
    gate = None
    if data.get("gate", False) is True:
        if width != WIDTH_MM:
            raise FieldError(f"{source}: gate: the gate field needs width {WIDTH_MM:g} mm")
        walls, gate = _gate_wall(height)
        segments += walls
    elif data.get("gate", False) is not False:
        raise FieldError(f"{source}: gate: expected true or false, got {data['gate']!r}")
    for i, wall in enumerate(_rows(data.get("walls", []), "walls", source)):
        x1, y1, x2, y2 = wall
        where = f"{source}: walls[{i}]"
        _inside(where, width, height, (x1, y1), (x2, y2))
        if x1 == x2 and y1 == y2:
            raise FieldError(f"{where}: a wall needs two distinct end points, got {wall}")
        segments.append((x1, y1, x2, y2))
    for i, box in enumerate(_rows(data.get("boxes", []), "boxes", source)):
        x, y, w, h = box
        where = f"{source}: boxes[{i}]"
        if w <= 0 or h <= 0:
            raise FieldError(f"{where}: width and height must be > 0, got {w:g} x {h:g}")
        _inside(where, width, height, (x, y), (x + w, y + h))
        segments += _box(x, y, w, h)
    return _make(name, segments, gate, width, height)


def _positive(value: object, key: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or value <= 0:
        raise FieldError(f"{source}: {key}: expected a positive number of mm, got {value!r}")
    return float(value)


def _rows(value: object, key: str, source: str) -> list[tuple[float, float, float, float]]:
    if not isinstance(value, list):
        raise FieldError(f"{source}: {key}: expected an array of [a, b, c, d] arrays")
    rows = []
    for i, row in enumerate(value):
        if (
            not isinstance(row, list)
            or len(row) != 4
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in row)
        ):
            raise FieldError(f"{source}: {key}[{i}]: expected 4 numbers, got {row!r}")
        rows.append((float(row[0]), float(row[1]), float(row[2]), float(row[3])))
    return rows


def _inside(where: str, width: float, height: float, *points: tuple[float, float]) -> None:
    for x, y in points:
        if not (0 <= x <= width and 0 <= y <= height):
            raise FieldError(
                f"{where}: point ({x:g}, {y:g}) lies outside the field 0..{width:g} x 0..{height:g}"
            )
