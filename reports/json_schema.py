"""The JSON Schema of ``results.json`` (``renderconf/schema/results-1.json``, draft 2020-12).

:func:`validate_results` checks a document against it with the ``jsonschema`` package,
one of renderconf's own dependencies (pyproject.toml), since this is public API.
"""

from __future__ import annotations

import json
from importlib import resources
from typing import Any

from renderconf.running.results import SCHEMA_ID

#: The schema file for each ``schema`` value of results.json.
SCHEMA_FILES = {SCHEMA_ID: "results-1.json"}


def load_schema(schema_id: str = SCHEMA_ID) -> dict[str, Any]:
    """The JSON Schema (a dict) for ``schema_id`` (default: the current version)."""
    try:
        name = SCHEMA_FILES[schema_id]
    except KeyError:
        known = ", ".join(sorted(SCHEMA_FILES))
        raise ValueError(f"unknown results schema {schema_id!r}; known: {known}") from None
    text = resources.files("renderconf").joinpath("schema", name).read_text(encoding="utf-8")
    schema: dict[str, Any] = json.loads(text)
    return schema


def validate_results(document: Any) -> None:
    """Raise ``jsonschema.ValidationError`` when ``document`` (parsed results.json) does not
    follow its schema (chosen by its ``schema`` field; the current one when absent)."""
    import jsonschema

    schema_id = document.get("schema", SCHEMA_ID) if isinstance(document, dict) else SCHEMA_ID
    schema = load_schema(schema_id if schema_id in SCHEMA_FILES else SCHEMA_ID)
    jsonschema.Draft202012Validator(schema).validate(document)
