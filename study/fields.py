"""Type checks for the fields of frozen option dataclasses (schedules, refinement).

TOML and JSON give ``"0.5"``, ``null``, ``2.7`` or ``"no"`` as readily as numbers and
booleans; a field annotated ``float``, ``int``, ``bool`` or ``str`` accepts only its own kind
(an ``int`` also counts as a ``float``, a ``bool`` as neither).
"""

from __future__ import annotations

import typing
from dataclasses import fields

_KINDS = {
    "float": (lambda v: isinstance(v, int | float) and not isinstance(v, bool), "a number"),
    "int": (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer"),
    "bool": (lambda v: isinstance(v, bool), "true or false"),
    "str": (lambda v: isinstance(v, str), "a string"),
}


def check_field_types(obj: object, where: str) -> None:
    """Raise ``ValueError`` naming ``where.field`` for the first field not of its annotated kind."""
    hints = typing.get_type_hints(type(obj))
    for f in fields(obj):  # type: ignore[arg-type]
        kind = getattr(hints.get(f.name), "__name__", "")
        if kind in _KINDS:
            ok, text = _KINDS[kind]
            value = getattr(obj, f.name)
            if not ok(value):
                raise ValueError(f"{where}.{f.name}: expected {text}, got {value!r}")
