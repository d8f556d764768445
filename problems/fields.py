"""Type checks for the fields of frozen option dataclasses (schedules, refinement, execution,
the SQP's options).

TOML and JSON give ``"0.5"``, ``null``, ``2.7`` or ``"no"`` as readily as numbers and
booleans; a field annotated ``float``, ``int``, ``bool`` or ``str`` accepts only its own kind
(an ``int`` also counts as a ``float``, a ``bool`` as neither). ``Literal[...]`` members,
``None`` and ``Mapping`` are checked too; a union accepts what any of its members accepts.
"""

from __future__ import annotations

import typing
from collections.abc import Mapping
from dataclasses import fields
from types import UnionType

_KINDS = {
    float: (lambda v: isinstance(v, int | float) and not isinstance(v, bool), "a number"),
    int: (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer"),
    bool: (lambda v: isinstance(v, bool), "true or false"),
    str: (lambda v: isinstance(v, str), "a string"),
    Mapping: (lambda v: isinstance(v, Mapping), "a table"),
}


def _checks(hint) -> list[tuple[typing.Callable[[object], bool], str]] | None:
    """(test, description) per alternative of an annotation; None if it has one we do not check."""
    if typing.get_origin(hint) in (typing.Union, UnionType):
        parts = [_checks(a) for a in typing.get_args(hint)]
        return None if any(p is None for p in parts) else [c for p in parts for c in p]
    if typing.get_origin(hint) is typing.Literal:
        return [(lambda v, m=m: type(v) is type(m) and v == m, repr(m)) for m in typing.get_args(hint)]
    if hint is type(None):
        return [(lambda v: v is None, "null")]
    kind = _KINDS.get(typing.get_origin(hint) or hint)
    return None if kind is None else [kind]


def check_field_types(obj: object, where: str) -> None:
    """Raise ``ValueError`` naming ``where.field`` for the first field not of its annotated kind."""
    hints = typing.get_type_hints(type(obj))
    for f in fields(obj):  # type: ignore[arg-type]
        checks = _checks(hints.get(f.name))
        value = getattr(obj, f.name)
        if checks and not any(ok(value) for ok, _ in checks):
            text = " or ".join(t for _, t in checks)
            raise ValueError(f"{where}.{f.name}: expected {text}, got {value!r}")
