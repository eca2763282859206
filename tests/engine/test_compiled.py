"""The records of the sources compiled into the engine's cached machine code."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from marbctl.engine import compiled, kernel
from marbctl.engine.settings import Settings
from marbctl.engine.swarm import Swarm
from marbctl.world.field import load_field


def test_every_module_records_the_sources_it_compiles_in_as_they_are() -> None:
    # numba's cache checks only the file that defines a function: a change of a file compiled
    # into another's machine code must change that other file too.
    assert compiled.stale() == []


def test_a_stale_record_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(kernel.COMPILED_IN, "world/sensors.py", "0" * 64)
    monkeypatch.setattr(compiled, "_checked", [])
    with pytest.raises(compiled.StaleKernelError, match=r"marbctl.engine.kernel records world/"):
        Swarm(load_field("empty"), np.array([[500.0, 490.0, 0.0]]), Settings(robots=1))


def test_a_changed_source_is_recorded_up_to_the_kernel(tmp_path: Path) -> None:
    package = Path(compiled.__file__).resolve().parents[1]
    copy = tmp_path / "marbctl"
    shutil.copytree(package, copy, ignore=shutil.ignore_patterns("__pycache__"))
    with (copy / "model" / "mutation.py").open("a") as f:
        f.write("# changed\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    script = "from marbctl.engine import compiled; print(compiled.stale())"
    before = subprocess.run(
        [sys.executable, "-c", script], env=env, cwd=tmp_path, capture_output=True, text=True
    )
    assert "'marbctl.engine.genome', 'model/mutation.py'" in before.stdout
    written = subprocess.run(
        [sys.executable, "-m", "marbctl.engine.compiled"],
        env=env,
        cwd=tmp_path,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    # The genome module records the model, the arena the genome module, and so on.
    for module in ("genome", "arena", "events", "kernel"):
        assert f"{copy / 'engine' / module}.py" in written
    after = subprocess.run(
        [sys.executable, "-c", script], env=env, cwd=tmp_path, capture_output=True, text=True
    )
    assert after.stdout.strip() == "[]"
