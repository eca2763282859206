"""The source files compiled into the engine's cached machine code, and a check that it is current.

numba caches a compiled function with a stamp of the file that defines it, and of that file
only: a function that calls a compiled function of another module, or reads another module's
tables as compile-time constants, keeps the old machine code of that other code after its file
changed. So each engine module that does records, in ``COMPILED_IN``, the SHA-256 of each file it
compiles in directly (paths from the ``marbctl`` package). A changed file then needs a new digest
in the modules that record it; the change of their text makes numba compile them afresh, and so
the modules that record those need new digests in turn, up to the kernel. :func:`check` refuses
a stale record, once per process on a swarm's first use; ``python -m marbctl.engine.compiled``
writes every record as it should be, in dependency order.
"""

from __future__ import annotations

import hashlib
import importlib
import re
import sys
from pathlib import Path

from marbctl.errors import MarbctlError

#: The modules with a ``COMPILED_IN`` record, each after the modules it records.
MODULES = (
    "marbctl.engine.genome",
    "marbctl.engine.arena",
    "marbctl.engine.events",
    "marbctl.engine.kernel",
)

PACKAGE = Path(__file__).resolve().parents[1]


class StaleKernelError(MarbctlError, RuntimeError):
    """A source file compiled into another's cached machine code changed, but that other's record
    of it did not."""


def digest(path: str) -> str:
    """The SHA-256 of the package file ``path`` (from the ``marbctl`` package)."""
    return hashlib.sha256((PACKAGE / path).read_bytes()).hexdigest()


def stale() -> list[tuple[str, str, str]]:
    """(module, path, digest it should record) of every stale record."""
    out = []
    for name in MODULES:
        record: dict[str, str] = importlib.import_module(name).COMPILED_IN
        for path, recorded in record.items():
            actual = digest(path)
            if actual != recorded:
                out.append((name, path, actual))
    return out


_checked: list[bool] = []


def check() -> None:
    """Refuse to run machine code that numba's cache may hold of older sources.

    Raises:
        StaleKernelError: a module's ``COMPILED_IN`` does not match a file's digest.
    """
    if _checked:
        return
    found = stale()
    if found:
        listed = "; ".join(f"{name} records {path} as it was" for name, path, _ in found)
        raise StaleKernelError(
            f"{listed}: run `python -m marbctl.engine.compiled` to record the sources as they "
            "are, so that numba compiles the engine afresh"
        )
    _checked.append(True)


def write() -> list[str]:
    """Rewrite every stale record in place, in dependency order; the files rewritten."""
    written = []
    for name in MODULES:
        module = importlib.import_module(name)
        source = Path(module.__file__ or "")
        text = source.read_text()
        for path in module.COMPILED_IN:
            text, count = re.subn(
                rf'("{re.escape(path)}": )"[0-9a-f]{{64}}"', rf'\g<1>"{digest(path)}"', text
            )
            if count != 1:
                raise RuntimeError(f"{source}: no single COMPILED_IN entry for {path}")
        if text != source.read_text():
            source.write_text(text)
            written.append(str(source))
    return written


if __name__ == "__main__":
    for path in write():
        print(f"recorded the sources compiled into {path}")
    sys.exit(0)
