"""``FIELD=VALUE`` command-line overrides of a framework's config (BenchMARL's dataclasses, RLlib's
``PPOConfig``), checked against the config's current values."""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from typing import Any

__all__ = ["parse_overrides"]


def parse_overrides(items: Iterable[str], fields: Mapping[str, Any], option: str, owner: str) -> dict[str, Any]:
    """``FIELD=VALUE`` strings as overrides of the fields ``fields`` (name to current value) of the
    config named ``owner``: each value a Python literal (a bare word is a string) of the type of the
    field's current value (an int where a float is expected; anything where the value is None).
    A bad item raises a ValueError naming ``option``, the item and what was expected."""
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name:
            raise ValueError(f"{option} {item!r} is invalid: expected FIELD=VALUE")
        if name not in fields:
            raise ValueError(f"{option} {item!r} is invalid: {owner} has no field {name!r}")
        try:
            value = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            value = text
        current = fields[name]
        if isinstance(current, bool) or isinstance(value, bool):
            ok = isinstance(value, bool) and isinstance(current, bool)
        elif isinstance(current, float):
            ok = isinstance(value, (int, float))
            value = float(value) if ok else value
        else:
            ok = current is None or isinstance(value, type(current))
        if not ok:
            raise ValueError(f"{option} {item!r} is invalid: expected type {type(current).__name__}, like {current!r}")
        out[name] = value
    return out
