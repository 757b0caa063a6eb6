"""Text from files and programs, made safe to print on a terminal.

Case titles and reasons, renderer names, file names and a program's stderr come from files
and programs the user does not control (a submission, a case file from elsewhere). Printed
raw, an ESC or CSI sequence in them drives the terminal: it moves the cursor, rewrites
earlier lines (a ``fail`` overwritten by a ``pass``), changes the window title. Printed
through rich, ``[red]`` or ``[/]`` in them is read as markup. The CLI prints such text
through :func:`printable`, and JSON through :func:`json_text`.
"""

from __future__ import annotations

import json
import re
from typing import Any

from rich.markup import escape

#: C0 controls but tab and newline, DEL, and the C1 controls (U+0080–U+009F: CSI is U+009B).
_CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f-\x9f]")


def printable(text: object, *, markup: bool = False) -> str:
    """``text`` (``str()`` of it) with each control character written as a visible
    ``\\xNN`` escape (newlines and tabs are kept); with ``markup``, rich markup is escaped
    too, for text printed through rich (a table cell, ``Console.print``)."""
    safe = _CONTROL.sub(lambda m: f"\\x{ord(m.group()):02x}", str(text))
    return escape(safe) if markup else safe


def json_text(value: Any) -> str:
    """``value`` as indented JSON with non-ASCII text kept readable, and every control
    character escaped as JSON allows (``\\u009b``): the same data, nothing raw on a
    terminal (``json.dumps`` escapes C0 controls itself, not DEL or C1)."""
    dumped = json.dumps(value, indent=2, ensure_ascii=False)
    return _CONTROL.sub(lambda m: f"\\u{ord(m.group()):04x}", dumped)
