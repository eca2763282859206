"""Write the automaton file format's JSON Schema: ``python -m marbctl.model.schema [PATH]``.

Without PATH it writes ``schemas/automaton.schema.json`` of the source tree this module lives in.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from marbctl.model.automaton import automaton_json_schema

SCHEMA_PATH = Path(__file__).resolve().parents[2] / "schemas" / "automaton.schema.json"
"""Where the checked-in schema lives in a source checkout."""


def schema_text() -> str:
    """The schema file's exact content (indented JSON with a final newline)."""
    return json.dumps(automaton_json_schema(), indent=2, ensure_ascii=False) + "\n"


def main(argv: list[str] | None = None) -> None:
    """Write the schema to the path given as the only argument, or to :data:`SCHEMA_PATH`."""
    args = sys.argv[1:] if argv is None else argv
    path = Path(args[0]) if args else SCHEMA_PATH
    path.write_text(schema_text(), encoding="utf-8")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
