"""What a value of a grading file (a rubric, a submission.toml) may be.

The files are read like case files (renderconf/model/case.py): strict models, unknown keys
refused, no coercion (``"5"`` or ``true`` is not a number), no NaN or infinity, and every
problem said as ``file: key: what was expected``. The rules here give a value its own
wording where the model's would be vaguer (``expected a number ≥ 0, got '5'``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from pydantic import BaseModel, ConfigDict, PlainValidator


class Strict(BaseModel):
    """A table of a grading file: no unknown keys, no coercion, no NaN or infinity."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


def is_number(value: Any) -> bool:
    """A number as a file may give one: an integer or a float, finite; never a string or a
    boolean (no coercion)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) \
        and math.isfinite(value)


def rule(expected: str, ok: Callable[[Any], bool],
         convert: Callable[[Any], Any] = lambda v: v) -> PlainValidator:
    """A field's whole validation: a non-finite number is ``expected a finite number``, a
    value that is not ``ok`` is ``EXPECTED, got VALUE`` (a missing one: ``EXPECTED``);
    else the value, ``convert``-ed."""

    def check(value: Any) -> Any:
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"expected a finite number, got {value!r}")
        if value is None or not ok(value):
            raise ValueError(expected if value is None else f"{expected}, got {value!r}")
        return convert(value)

    return PlainValidator(check)


def one_of(expected: str, choices: tuple[str, ...]) -> PlainValidator:
    """A string among ``choices``."""
    return rule(expected, lambda v: isinstance(v, str) and v in choices)


def choices(valid: Callable[[Any], bool]) -> Callable[[Any], bool]:
    """Whether a value is one value or a non-empty list of values, each ``valid``."""
    def ok(value: Any) -> bool:
        items = value if isinstance(value, list) else [value]
        return bool(items) and all(valid(v) for v in items)
    return ok


def as_choices(value: Any) -> tuple[Any, ...]:
    """One value or a list of them as a tuple, each once, in order."""
    return tuple(dict.fromkeys(value if isinstance(value, list) else [value]))


def non_finite(data: Any) -> list[tuple[str, str]]:
    """Every NaN or infinity in a parsed TOML file, as (key path, what was expected): no
    file of renderconf's may hold one. Walks the tables and arrays without recursion."""
    problems: list[tuple[str, str]] = []
    todo: list[tuple[str, Any]] = [("", data)]
    while todo:
        key, value = todo.pop()
        if isinstance(value, float) and not math.isfinite(value):
            problems.append((key, f"expected a finite number, got {value!r}"))
        elif isinstance(value, Mapping):
            todo.extend((f"{key}.{k}" if key else str(k), v) for k, v in value.items())
        elif isinstance(value, list):
            todo.extend((f"{key}[{i}]", v) for i, v in enumerate(value))
    return sorted(problems)
