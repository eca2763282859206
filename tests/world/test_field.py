"""Fields: the built-in worlds and fields declared in files, with their validation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from marbctl.world.field import (
    GATE_OPENING_MM,
    FieldError,
    field_from_dict,
    load_field,
)


def test_empty_field_is_the_border() -> None:
    field = load_field("empty")
    assert (field.width, field.height) == (1440.0, 980.0)
    assert field.gate is None
    assert field.segments.shape == (4, 4)
    assert not field.segments.flags.writeable


def test_gate_field_has_a_centred_opening_in_the_middle_wall() -> None:
    field = load_field("gate")
    gate = field.gate
    assert gate is not None and gate.x == 720.0
    assert gate.y_high - gate.y_low == GATE_OPENING_MM
    assert (gate.y_low + gate.y_high) / 2 == 490.0
    middle = field.segments[4:]
    assert np.array_equal(middle[:, 0], [720.0, 720.0])
    assert middle[0, 3] == gate.y_low and middle[1, 1] == gate.y_high


def test_complex_field_adds_boxes_to_the_gate_field() -> None:
    field = load_field("complex")
    assert field.gate == load_field("gate").gate
    assert len(field.segments) > len(load_field("gate").segments)
    assert len(field.segments[6:]) % 4 == 0  # boxes are closed chains of four walls


def test_a_field_file(tmp_path: Path) -> None:
    path = tmp_path / "arena.toml"
    path.write_text(
        "width = 1000\nheight = 800\nwalls = [[100, 100, 400, 100]]\nboxes = [[500, 500, 50, 60]]\n"
    )
    field = load_field(path)
    assert field.name == "arena"
    assert (field.width, field.height) == (1000.0, 800.0)
    assert field.segments.shape == (4 + 1 + 4, 4)
    assert field.segments[4].tolist() == [100.0, 100.0, 400.0, 100.0]
    assert field.gate is None
    assert field_from_dict({"gate": True}, name="g").gate == load_field("gate").gate


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"door": 1}, "unknown key 'door'"),
        ({"width": 0}, "width: expected a positive number of mm, got 0"),
        ({"height": "tall"}, "height: expected a positive number of mm"),
        ({"gate": "yes"}, "gate: expected true or false"),
        ({"gate": True, "width": 1000}, "the gate field needs width 1440"),
        ({"walls": [[1, 2, 3]]}, "walls[0]: expected 4 numbers, got [1, 2, 3]"),
        ({"walls": [[10, 10, 10, 10]]}, "walls[0]: a wall needs two distinct end points"),
        ({"walls": [[10, 10, 2000, 10]]}, "walls[0]: point (2000, 10) lies outside the field"),
        ({"boxes": [[10, 10, 0, 5]]}, "boxes[0]: width and height must be > 0"),
        ({"boxes": [[1400, 10, 100, 5]]}, "boxes[0]: point (1500, 15) lies outside the field"),
        ({"walls": "none"}, "walls: expected an array"),
    ],
)
def test_invalid_fields_name_the_entry(data: dict[str, object], message: str) -> None:
    with pytest.raises(FieldError) as error:
        field_from_dict(data, name="f", source="f.toml")
    assert str(error.value).startswith("f.toml: ")
    assert message in str(error.value)


def test_unknown_names_and_bad_files(tmp_path: Path) -> None:
    with pytest.raises(FieldError, match="unknown field 'maze': expected one of"):
        load_field("maze")
    broken = tmp_path / "broken.toml"
    broken.write_text("walls = [[1, 2\n")
    with pytest.raises(FieldError, match="broken.toml"):
        load_field(broken)
