"""Typed state as JSON: a brain's saved state is dataclasses, written and read back by their annotations.

`to_json(value)` turns a value into JSON-able data; `from_json(type, data)` reads it back as `type`. Supported:
bool, int, float (±inf and NaN as the strings "inf", "-inf", "nan"), str, None, `X | None`, `list[X]`,
`tuple[X, ...]`, `tuple[X, Y]`, `set[X]`, `dict[K, V]` (int or str keys as JSON object keys, tuple keys as a
list of [key, value] pairs), numpy arrays (`np.ndarray` as float64, `F32Array` as float32), dataclasses (by
their fields' annotations), and classes with their own `to_json()` / `from_json(data)`. A field of another type is
a programming error, raised as TypeError when the state is written.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from typing import Annotated, Any

import numpy as np

F32Array = Annotated[np.ndarray, "float32"]  # stored as computed and counted (memory_bytes), in float32


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls, include_extras=True)


def _float_out(x: float):
    x = float(x)
    return x if math.isfinite(x) else ("nan" if math.isnan(x) else ("inf" if x > 0 else "-inf"))


def to_json(value):
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return _float_out(value)
    if isinstance(value, np.ndarray):
        return [to_json(v) for v in value.tolist()] if value.ndim else _float_out(value.item())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_json(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if hasattr(value, "to_json"):
        return value.to_json()
    if isinstance(value, dict):
        if all(isinstance(k, (str, int, np.integer)) and not isinstance(k, bool) for k in value):
            return {str(k): to_json(v) for k, v in value.items()}
        return [[to_json(k), to_json(v)] for k, v in value.items()]
    if isinstance(value, (set, frozenset)):
        return [to_json(v) for v in sorted(value)]
    if isinstance(value, (list, tuple)):
        return [to_json(v) for v in value]
    raise TypeError(f"cannot write {type(value).__name__} as state")


def _float_in(x) -> float:
    return float(x)  # float("inf"), float("-inf"), float("nan") read the strings back


def from_json(tp, data):
    if tp is Any:
        return data
    origin = typing.get_origin(tp)
    if origin is Annotated:
        base, *meta = typing.get_args(tp)
        if base is np.ndarray:
            return np.asarray(_floats(data), dtype=np.dtype(meta[0]))
        return from_json(base, data)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if data is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return from_json(inner, data)
    if tp is float:
        return _float_in(data)
    if tp in (int, bool, str):
        return tp(data)
    if tp is np.ndarray:
        return np.asarray(_floats(data), dtype=float)
    if origin is list:
        (inner,) = typing.get_args(tp)
        return [from_json(inner, v) for v in data]
    if origin is set:
        (inner,) = typing.get_args(tp)
        return {from_json(inner, v) for v in data}
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(from_json(args[0], v) for v in data)
        return tuple(from_json(a, v) for a, v in zip(args, data, strict=True))
    if origin is dict:
        kt, vt = typing.get_args(tp)
        if isinstance(data, dict):
            return {from_json(kt, k): from_json(vt, v) for k, v in data.items()}
        return {from_json(kt, k): from_json(vt, v) for k, v in data}
    if dataclasses.is_dataclass(tp):
        hints = _hints(tp)
        kw = {f.name: from_json(hints[f.name], data[f.name]) for f in dataclasses.fields(tp) if f.init}
        obj = tp(**kw)
        for f in dataclasses.fields(tp):
            if not f.init:
                object.__setattr__(obj, f.name, from_json(hints[f.name], data[f.name]))
        return obj
    if isinstance(tp, type) and hasattr(tp, "from_json"):
        return tp.from_json(data)
    raise TypeError(f"cannot read state of type {tp!r}")


def _floats(data):
    if isinstance(data, list):
        return [_floats(v) for v in data]
    return _float_in(data)


def equal(a, b) -> bool:
    """Deep equality of two states (arrays by value, NaN equal to NaN): the round-trip tests' check."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        return type(a) is type(b) and all(equal(getattr(a, f.name), getattr(b, f.name))
                                          for f in dataclasses.fields(a))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.shape == b.shape and a.dtype == b.dtype and bool(np.array_equal(a, b, equal_nan=True))
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(equal(x, y) for x, y in zip(a, b, strict=True))
    num = (int, float, np.integer, np.floating)
    if isinstance(a, num) and isinstance(b, num) and not isinstance(a, bool) and not isinstance(b, bool):
        return bool(a == b) or (math.isnan(a) and math.isnan(b))
    if hasattr(a, "to_json") and not isinstance(a, (int, float, str)):
        return type(a) is type(b) and a.to_json() == b.to_json()
    return type(a) is type(b) and a == b
