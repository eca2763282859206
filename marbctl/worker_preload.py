"""Imported by the runner's fork server: load the engine and its compiled kernel once.

The local executor's workers fork from a server process that imports this module first, so each
worker inherits the kernel already compiled (or loaded from numba's cache) instead of loading it
again, which takes about a second per worker and per pool. The server is the coordinator's
child and ends with it (:func:`marbctl.worker.die_with_parent`).
"""

from __future__ import annotations

from marbctl.engine.evolution import run_simulation
from marbctl.engine.settings import Settings
from marbctl.worker import die_with_parent


def warm_up() -> None:
    """Run tiny simulations so the compiled functions the runs need are in memory: the kernel
    and the genome operators, trivial reproduction's and Cross's."""
    try:
        for recombination in ("trivial", "cross"):
            settings = {"robots": 3, "cycles": 200, "recombination": recombination}
            run_simulation(Settings.model_validate(settings), 0)
    except Exception:
        # Only a speed-up: a broken engine is reported by the runs themselves, with tracebacks.
        return


die_with_parent()
warm_up()
