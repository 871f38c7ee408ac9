"""Checks of dataclass fields with one error format: ``<field> = <value> violates <constraint>``."""
from __future__ import annotations

import math


def is_number(value: object) -> bool:
    """A finite int or float (not a bool)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def require(ok: bool, field: str, value: object, constraint: str) -> None:
    """Raise ``ValueError`` naming the field, the value and the constraint unless ``ok``."""
    if not ok:
        raise ValueError(f"{field} = {value!r} violates {constraint}")
