"""Array backends so the automaton's formulas are written once for scalars and numpy arrays.

The scalar backend uses plain Python floats (a controller step costs microseconds); the numpy
backend broadcasts over arrays of states. Both expose the same few functions.
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np


def _sign(x: float) -> float:
    return (x > 0) - (x < 0)


SCALAR = SimpleNamespace(
    where=lambda cond, a, b: a if cond else b,
    maximum=max,
    minimum=min,
    sqrt=math.sqrt,
    sign=_sign,
    clip=lambda x, lo, hi: lo if x < lo else hi if x > hi else x,
)

NUMPY = SimpleNamespace(
    where=np.where,
    maximum=np.maximum,
    minimum=np.minimum,
    sqrt=np.sqrt,
    sign=np.sign,
    clip=np.clip,
)


def pick(*values: object) -> tuple[SimpleNamespace, tuple]:
    """Choose the backend for these inputs and convert them to its number type.

    Returns the backend and the inputs as floats (all scalar) or as float arrays.
    """
    if all(type(v) is float or np.ndim(v) == 0 for v in values):
        return SCALAR, tuple(float(v) for v in values)
    return NUMPY, tuple(np.asarray(v, dtype=float) for v in values)
