"""Checks of dataclass fields with one error format: ``<field> = <value> violates <constraint>``."""
from __future__ import annotations

import math
from dataclasses import fields


def is_number(value: object) -> bool:
    """A finite int or float (not a bool)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def require(ok: bool, field: str, value: object, constraint: str) -> None:
    """Raise ``ValueError`` naming the field, the value and the constraint unless ``ok``."""
    if not ok:
        raise ValueError(f"{field} = {value!r} violates {constraint}")


def require_numbers(obj: object, positive: tuple[str, ...], non_negative: tuple[str, ...]) -> None:
    """Every field of the dataclass ``obj`` a finite number; those named > 0 or >= 0."""
    for f in fields(obj):
        require(is_number(getattr(obj, f.name)), f.name, getattr(obj, f.name), "must be a finite number")
    for name in positive:
        require(getattr(obj, name) > 0, name, getattr(obj, name), f"{name} > 0")
    for name in non_negative:
        require(getattr(obj, name) >= 0, name, getattr(obj, name), f"{name} >= 0")
