"""Settings: the candidates' fields, their defaults and bounds."""

from __future__ import annotations

import inspect
from typing import get_args

import pytest
from pydantic import ValidationError

from marbctl.engine.settings import Settings
from marbctl.model.mutation import FRESH_OPERANDS, mutate


def test_the_candidates_defaults() -> None:
    s = Settings()
    # Balanced fresh comparisons won the reproduction study's screening and check (docs/model.md).
    assert (s.fresh_operands, s.start_clearance, s.start_region) == ("balanced", 0.0, 1.0)
    assert (s.body_radius, s.robot_sensing) == (13.0, "body")


def test_mutate_defaults_to_the_settings_reading() -> None:
    # A caller of mutate() without settings gets the run's default reading.
    default = inspect.signature(mutate).parameters["fresh_operands"].default
    assert default == Settings().fresh_operands


def test_fresh_operands_offers_what_mutate_accepts() -> None:
    annotation = Settings.model_fields["fresh_operands"].annotation
    assert get_args(annotation) == FRESH_OPERANDS


@pytest.mark.parametrize(
    "change",
    [
        {"fresh_operands": "skewed"},
        {"start_clearance": -0.5},
        {"start_region": 0.0},
        {"start_region": 1.01},
    ],
)
def test_out_of_range_candidates_are_refused(change: dict[str, object]) -> None:
    (name,) = change
    with pytest.raises(ValidationError, match=name):
        Settings.model_validate(change)


def test_the_bounds_themselves_are_allowed() -> None:
    s = Settings(start_clearance=0.0, start_region=1.0, fresh_operands="balanced")
    assert Settings(start_region=1e-3).start_region == 1e-3
    assert s.fresh_operands == "balanced"
