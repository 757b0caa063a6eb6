"""The catalogue table of docs/diagnosis.md, generated from
:data:`renderconf.diagnosis.catalogue.CATALOGUE` (tests/test_diagnosis_validation.py checks
that the document holds exactly this table).

    python docs/catalogue_table.py            # print the table
    python docs/catalogue_table.py --write    # put it into docs/diagnosis.md
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from renderconf.diagnosis.catalogue import CATALOGUE
from renderconf.diagnosis.model import Mistake

DOC = Path(__file__).resolve().parent / "diagnosis.md"
BEGIN, END = "<!-- catalogue:begin -->", "<!-- catalogue:end -->"


def _cell(text: str) -> str:
    """Text for one table cell: one line, pipes escaped."""
    return " ".join(text.split()).replace("|", "\\|")


def row(m: Mistake) -> str:
    how = m.kind + (" (tie rule)" if m.precision is not None else "")
    return (f"| `{m.id}` | {m.stage} | {how} | {_cell(m.title)} | {_cell(m.looks_like)} | "
            f"{_cell(m.reads)} |")


def generated() -> str:
    """The table, one row per mistake in catalogue order."""
    lines = ["| id | stage | made by | title | what it looks like | where to read |",
             "|---|---|---|---|---|---|"]
    return "\n".join(lines + [row(m) for m in CATALOGUE])


def current(text: str) -> str:
    """The table as the document holds it (between the markers)."""
    return _block(text).group(1).strip("\n")


def _block(text: str) -> re.Match[str]:
    m = re.search(re.escape(BEGIN) + r"(.*?)" + re.escape(END), text, re.S)
    if m is None:
        raise ValueError(f"{DOC.name} has no {BEGIN} … {END} block")
    return m


def write(path: Path = DOC) -> bool:
    """Put the generated table into the document; whether it changed."""
    text = path.read_text(encoding="utf-8")
    m = _block(text)
    new = text[:m.start(1)] + "\n" + generated() + "\n" + text[m.end(1):]
    if new != text:
        path.write_text(new, encoding="utf-8")
    return new != text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--write", action="store_true", help=f"update {DOC.name} in place")
    args = parser.parse_args(argv)
    if args.write:
        print(f"{DOC}: {'updated' if write() else 'already up to date'}")
    else:
        print(generated())
    return 0


if __name__ == "__main__":
    sys.exit(main())
