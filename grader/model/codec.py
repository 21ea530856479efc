"""The report's JSON codec, derived from the data classes' own fields (grader/model/results.py).

Written with the standard library's `dataclasses.fields` and `typing.get_type_hints` and a small
generic converter rather than cattrs or pydantic: the model is imported by the student kit's
self-check and by the Gradescope image, where a new dependency would have to be installed too,
and what the report needs of a library is little (a key renamed, a key left out when empty, a
float rounded, a key order). So each class declares only that, beside its fields:

- `json_field(name=..., omit=..., digits=..., missing=...)`: the field's key in the JSON (when it
  is not the field's name), when it is left out (`"empty"`: a falsy value; `"none"`: None), the
  digits its number is rounded to when written, and its value when a report lacks the key (else
  the field's default, None for an optional field, or the key is required);
- `JSON_KEYS`, a class variable: the attributes written, in the report's key order (the fields,
  by default); a property named there is written too and ignored when read back (a question's
  score is the sum of its tests'), under its own name or the one `JSON_NAMES` gives it;
- `json_upgrade`, a class method: what an older report wrote differently, put in today's shape
  before it is read.

Written: tuples become lists, data classes dicts, everything else as it is (an int score stays
an int, so the text is what the hand-written codec wrote: tests/test_report_codec.py). Read: a
value of a plain `float`/`int`/`str`/`bool` field is converted to it (an int score becomes a
float); optional values are kept as they are; an optional data class given as a falsy value
(`{}`) is None.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from typing import Any, Literal, TypeVar, Union

T = TypeVar("T")

_KEY = "json"  # the metadata's key


def json_field(
    default: Any = dataclasses.MISSING,
    *,
    name: str | None = None,
    omit: Literal["empty", "none"] | None = None,
    digits: int | None = None,
    missing: Any = dataclasses.MISSING,
    **kwargs: Any,
) -> Any:
    """A data class field with what the JSON codec needs to know of it (see the module)."""
    spec = {"name": name, "omit": omit, "digits": digits, "missing": missing}
    metadata = {**kwargs.pop("metadata", {}), _KEY: spec}
    return dataclasses.field(default=default, metadata=metadata, **kwargs)


def _spec(f: dataclasses.Field) -> dict[str, Any]:
    return f.metadata.get(
        _KEY, {"name": None, "omit": None, "digits": None, "missing": dataclasses.MISSING}
    )


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _keys(cls: type) -> tuple[str, ...]:
    return getattr(cls, "JSON_KEYS", None) or tuple(f.name for f in dataclasses.fields(cls))


@functools.cache
def _written(cls: type) -> tuple[tuple[str, str, str | None, int | None], ...]:
    """What `encode` writes of a `cls`, worked out once a class (a report has a few hundred
    values): (attribute, key, omit, digits) for each attribute written, in the report's order."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    names = getattr(cls, "JSON_NAMES", {})
    plan = []
    for attr in _keys(cls):
        spec = _spec(fields[attr]) if attr in fields else {}
        key = spec.get("name") or names.get(attr, attr)
        plan.append((attr, key, spec.get("omit"), spec.get("digits")))
    return tuple(plan)


def encode(value: Any) -> Any:
    """A value of the model as JSON's plain values (see the module)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out: dict[str, Any] = {}
        for attr, key, omit, digits in _written(type(value)):
            item = getattr(value, attr)
            if omit == "empty" and not item:
                continue
            if omit == "none" and item is None:
                continue
            if digits is not None and item is not None:
                item = round(item, digits)
            out[key] = encode(item)
        return out
    if isinstance(value, (tuple, list)):
        return [encode(v) for v in value]
    if isinstance(value, dict):
        return {k: encode(v) for k, v in value.items()}
    return value


def _optional(hint: Any) -> tuple[bool, Any]:
    """(whether `hint` admits None, the hint without None)."""
    if typing.get_origin(hint) in (Union, types.UnionType):
        rest = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(rest) < len(typing.get_args(hint)):
            return True, rest[0] if len(rest) == 1 else Union[tuple(rest)]  # noqa: UP007
    return False, hint


def _decode_value(hint: Any, data: Any) -> Any:
    optional, hint = _optional(hint)
    if optional:
        if data is None or (dataclasses.is_dataclass(hint) and not data):
            return None
        if not dataclasses.is_dataclass(hint) and typing.get_origin(hint) is not tuple:
            return data  # an optional number or text: kept as written
    if dataclasses.is_dataclass(hint):
        return decode(hint, data)
    origin = typing.get_origin(hint)
    if origin is tuple:
        (item, *_) = typing.get_args(hint)
        return tuple(_decode_value(item, v) for v in data)
    if origin is dict or hint is dict:
        return dict(data)
    if hint in (float, int, str, bool):
        return hint(data)
    return data


def decode(cls: type[T], data: dict[str, Any], **given: Any) -> T:
    """The value of data class `cls` that `data` (a dict `encode` wrote) was written from;
    `given`: fields that the JSON does not hold (the lab of a report). A required key missing
    raises KeyError, as a report that is not one should."""
    upgrade = getattr(cls, "json_upgrade", None)
    if upgrade is not None:
        data = upgrade(data)
    values: dict[str, Any] = {}
    for name, key, hint, missing, required in _read(cls):
        if name in given:
            values[name] = given[name]
        elif key is None:
            continue  # not in the JSON: the field's default
        elif key in data:
            values[name] = _decode_value(hint, data[key])
        elif missing is not dataclasses.MISSING:
            values[name] = missing
        elif required is not None:
            if required:
                raise KeyError(key)
            values[name] = None
    return cls(**values)


@functools.cache
def _read(cls: type) -> tuple[tuple[str, str | None, Any, Any, bool | None], ...]:
    """What `decode` reads into a `cls`, worked out once a class: for each field, (its name, its
    key (None: not in the JSON), its type hint, its value when the key is missing (MISSING: none
    given), and, when it has no default either, whether it is required (else None is read))."""
    hints, keys = _hints(cls), _keys(cls)
    plan = []
    for f in dataclasses.fields(cls):
        spec = _spec(f)
        key = (spec["name"] or f.name) if f.name in keys else None
        no_default = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        required = (not _optional(hints[f.name])[0]) if no_default else None
        plan.append((f.name, key, hints[f.name], spec["missing"], required))
    return tuple(plan)
