from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, cast

import pytest

from marbctl.report.document import build_report
from marbctl.report.generate import DEFAULT_TIME_SETS, MAX_FIGURE_VARIANTS, _figures, _time_cells
from marbctl.report.source import ExperimentData, ReportSourceError
from marbctl.report.tables import ReportRun


def _data(variants: int) -> ExperimentData:
    runs = [
        ReportRun(True, "collision_avoidance", "trivial", p, 1, robots=4, varied=(("k", str(v)),))
        for v in range(variants)
        for p in (2, 5, 8)
    ]
    # _time_cells reads only the runs; the store's side is not needed.
    return ExperimentData(cast(Any, None), [], runs)


def test_by_default_one_cell_per_set_at_the_papers_p_or_below() -> None:
    cells = _time_cells(_data(3), [])
    assert [(c.variant, c.parents) for c in cells] == [("k=0", 5), ("k=1", 5), ("k=2", 5)]


def test_a_screening_with_many_sets_draws_none_unless_cells_are_named() -> None:
    data = _data(DEFAULT_TIME_SETS + 1)
    assert _time_cells(data, []) == []
    named = _time_cells(data, ["variant=k=3,parents=8"])
    assert [(c.variant, c.parents) for c in named] == [("k=3", 8)]
    with pytest.raises(ReportSourceError, match="matches no finished cell"):
        _time_cells(data, ["parents=3"])


def test_a_screening_with_many_variants_draws_no_per_variant_figure(tmp_path: Path) -> None:
    # Within the limit the CLI's report tests draw them; past it, none at all.
    variants = MAX_FIGURE_VARIANTS + 1
    runs = [
        dataclasses.replace(r, memory_genome=m, successful_robots=s)
        for r in _data(variants).runs
        for m, s in ((True, 2), (False, 1))
    ]
    data = ExperimentData(cast(Any, None), [], runs)
    report = build_report("screen", "", {}, {"k": list(range(variants))}, runs)
    assert len(report.variants) == variants
    _figures(cast(Any, None), data, report, tmp_path, Path("figures"), [])
    assert list(tmp_path.iterdir()) == [] and report.figures == {}
