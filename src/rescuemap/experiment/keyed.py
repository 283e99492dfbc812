"""Frozen dataclasses as flat JSON objects: each field under a key of its own, nested records spliced in.

The experiment's records (``runs/RUN.json``, ``results.json``) are flat objects whose keys are the names of the
report's columns (``abs_error_mean``, ``reference_f1``). A dataclass that holds one names its keys once, in its
fields' metadata, and :class:`Keyed` writes and reads them in the order of the fields:

* ``field(metadata=key("common_voxels"))``: the field's key (by default its name);
* ``field(metadata=splice(MapRecord, "reference_"))``: a nested record whose keys are written into this one,
  prefixed; a field typed ``X | None`` is an optional part, its keys left out when it is None;
* ``field(metadata=codec(encode, decode))``: a value that JSON does not hold as it is (a fusion method, a list
  of records), with the two functions that turn it into JSON and back.

Any other field typed ``X | None`` is left out when it is None, and read as None when its key is absent.

Tuples are written as lists and read back as tuples, everything else as it is. Reading is strict, so that
what is read is what was written: every key must be there and none left over, and numbers, strings and booleans
must be of their field's type, a ``Literal`` one of its values (an int where a float is declared is kept as an
int: a float is written with its point, so an int was written as one).
"""

from __future__ import annotations

import functools
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import Field, fields
from typing import Any, Self

from rescuemap.errors import MapFormatError, RescuemapError

__all__ = ["Keyed", "codec", "key", "splice"]

_KEY = "rescuemap.keyed.key"
_SPLICE = "rescuemap.keyed.splice"
_CODEC = "rescuemap.keyed.codec"


def key(name: str) -> dict[str, Any]:
    """Field metadata: the field is written under ``name``."""
    return {_KEY: name}


def splice(kind: type[Keyed], prefix: str = "") -> dict[str, Any]:
    """Field metadata: the field is a ``kind`` record whose keys are written into the parent's, after ``prefix``."""
    return {_SPLICE: (kind, prefix)}


def codec(encode: Callable[[Any], Any], decode: Callable[[Any], Any]) -> dict[str, Any]:
    """Field metadata: the field is written as ``encode(value)`` and read back as ``decode(json_value)``."""
    return {_CODEC: (encode, decode)}


class Keyed:
    """Mixin of frozen dataclasses written as flat JSON objects (see the module docstring)."""

    def to_dict(self) -> dict[str, Any]:
        """The record as a JSON object: its keys in the order of the fields, spliced records in their place."""
        return _write(self, "")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Self:
        """The record that :meth:`to_dict` wrote as ``data``.

        Raises:
            MapFormatError: a key is missing or left over, a value has the wrong type, or a field's decoder
                refused its value; the message names the key.
        """
        taken: set[str] = set()
        record: Self = _read(cls, data, "", taken)
        left = [k for k in data if k not in taken]
        if left:
            raise MapFormatError(f"unknown key{'s' if len(left) > 1 else ''} {', '.join(map(repr, left))}")
        return record

    @classmethod
    def keys(cls, prefix: str = "") -> list[str]:
        """Every key a record of this type may have, in order (those of optional parts included)."""
        out: list[str] = []
        for f in fields(cls):  # type: ignore[arg-type]
            if _SPLICE in f.metadata:
                kind, sub = f.metadata[_SPLICE]
                out += kind.keys(prefix + sub)
            else:
                out.append(prefix + _key_of(f))
        return out


def _key_of(f: Field[Any]) -> str:
    return str(f.metadata.get(_KEY, f.name))


def _plain(value: Any) -> Any:
    return [_plain(v) for v in value] if isinstance(value, tuple) else value


def _write(record: Any, prefix: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    hints = _hints(record.__class__)
    for f in fields(record):
        value = getattr(record, f.name)
        if value is None and _optional(hints[f.name]):
            continue
        if _SPLICE in f.metadata:
            out.update(_write(value, prefix + f.metadata[_SPLICE][1]))
        elif _CODEC in f.metadata:
            out[prefix + _key_of(f)] = f.metadata[_CODEC][0](value)
        else:
            out[prefix + _key_of(f)] = _plain(value)
    return out


@functools.cache
def _hints(cls: Any) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _optional(hint: Any) -> bool:
    return isinstance(hint, types.UnionType) and type(None) in typing.get_args(hint)


def _read(cls: Any, data: Mapping[str, Any], prefix: str, taken: set[str]) -> Any:
    hints = _hints(cls)
    values: dict[str, Any] = {}
    for f in fields(cls):
        if _SPLICE in f.metadata:
            kind, sub = f.metadata[_SPLICE]
            if _optional(hints[f.name]) and not any(k in data for k in kind.keys(prefix + sub)):
                values[f.name] = None
            else:
                values[f.name] = _read(kind, data, prefix + sub, taken)
            continue
        name = prefix + _key_of(f)
        if name not in data and _optional(hints[f.name]):
            values[f.name] = None
            continue
        if name not in data:
            raise MapFormatError(f"missing key {name!r}")
        taken.add(name)
        if _CODEC in f.metadata:
            try:
                values[f.name] = f.metadata[_CODEC][1](data[name])
            except (RescuemapError, TypeError, ValueError, KeyError) as err:
                raise MapFormatError(f"{name}: {err}") from err
        else:
            values[f.name] = _checked(name, data[name], hints[f.name])
    return cls(**values)


def _checked(name: str, value: Any, hint: Any) -> Any:
    """``value`` as the field's type ``hint`` wants it (lists become tuples), or a MapFormatError."""
    if _optional(hint):
        # ``X | None`` (an F1 curve, the statistic by prior): a present value must be an X, read as an X (a
        # list a tuple), or the record read back would not equal the one written.
        if value is None:
            return None
        (hint,) = (a for a in typing.get_args(hint) if a is not type(None))
    if typing.get_origin(hint) is typing.Literal:
        if value not in typing.get_args(hint):
            raise MapFormatError(f"{name} must be one of {', '.join(map(repr, typing.get_args(hint)))}, got {value!r}")
        return value
    if typing.get_origin(hint) is tuple:
        if not isinstance(value, list):
            raise MapFormatError(f"{name} must be a list, got {value!r}")
        item = typing.get_args(hint)[0]
        return tuple(_checked(f"{name}[{i}]", v, item) for i, v in enumerate(value))
    ok = {
        bool: isinstance(value, bool),
        int: isinstance(value, int) and not isinstance(value, bool),
        float: isinstance(value, int | float) and not isinstance(value, bool),
        str: isinstance(value, str),
    }.get(hint, True)
    if not ok:
        raise MapFormatError(f"{name} must be a {getattr(hint, '__name__', hint)}, got {value!r}")
    return value
