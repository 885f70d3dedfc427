"""The one JSON reader: every JSON file the suite reads goes through `parse_json_bytes`.

A file is refused in one line naming it when it is missing, a folder, not UTF-8, empty,
truncated or malformed, nests absurdly deep, is not the expected container, or lacks a
required key or has one of the wrong type. Files the suite wrote itself (run config, run
metadata, feature-cache metadata, key lists) are read strictly: NaN / Infinity tokens and
numbers that overflow to infinity are refused. Dataset files are read with
`allow_non_finite=True`, since Python's `json` writes NaN that way, and the coordinate rule
of the adapter (`bench.core.validate`) decides what such a value means.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from bench.core.errors import DataFormatError, MissingDataError

JsonType = type | tuple[type, ...]
"""The type(s) a JSON value may have: `float` admits integers too (any JSON number), `int`
only integers, `bool` is never a number, `type(None)` admits null. The one rule for every
JSON file the suite reads, its own and the datasets' alike: where a number is asked for, an
integer such as `1` is one; where an integer is asked for (a count, an epoch), `1.0` is not."""


@dataclass(frozen=True)
class JsonRule:
    """A field's JSON type and a further rule on its value, for what a type alone cannot say
    (a count is an integer >= 0; an object has exactly these keys).

    Attributes:
        type: the JSON type(s) the value must have first (see `JsonType`).
        test: whether a value of that type is acceptable.
        description: what the value must be, for the message (`a count`).
    """

    type: JsonType
    test: Callable[[Any], bool]
    description: str


FieldSpec = JsonType | JsonRule
"""What `check_fields` asks of one field: a JSON type, or a type and a rule."""

_JSON_NAMES: Final[dict[type, str]] = {
    dict: "object",
    list: "array",
    str: "string",
    int: "integer",
    float: "number",
    bool: "boolean",
    type(None): "null",
}


def json_kind(value: Any) -> str:
    """The JSON name of `value`'s type (`object`, `array`, `string`, `number`, ...)."""
    if isinstance(value, bool):
        return "boolean"
    return next((name for t, name in _JSON_NAMES.items() if isinstance(value, t)), type(value).__name__)


def json_type_name(spec: JsonType) -> str:
    """The JSON name(s) of the type(s) `spec` admits, for a message (`integer or null`)."""
    types = spec if isinstance(spec, tuple) else (spec,)
    return " or ".join(_JSON_NAMES.get(t, t.__name__) for t in types)


def json_type_ok(value: Any, spec: JsonType) -> bool:
    """Whether the parsed JSON `value` has a type `spec` admits (see `JsonType`)."""
    types = spec if isinstance(spec, tuple) else (spec,)
    if isinstance(value, bool):
        return bool in types
    if isinstance(value, int) and float in types:
        return True
    return isinstance(value, types)


def _refuse_constant(token: str) -> Any:
    raise ValueError(f"non-standard JSON token {token}")


def _finite_float(token: str) -> float:
    value = float(token)
    if not math.isfinite(value):
        raise ValueError(f"number {token} overflows to infinity")
    return value


def parse_json_bytes(
    data: bytes,
    *,
    what: str,
    path: Path | str | None = None,
    dataset: str | None = None,
    allow_non_finite: bool = False,
) -> Any:
    """JSON from UTF-8 `data` (a BOM is allowed): strict RFC 8259 with finite numbers, or
    with NaN / Infinity tokens admitted when `allow_non_finite`."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataFormatError(
            f"{what} is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start})", dataset=dataset, path=path
        ) from None
    try:
        if allow_non_finite:
            return json.loads(text)
        return json.loads(text, parse_constant=_refuse_constant, parse_float=_finite_float)
    except ValueError as exc:  # json.JSONDecodeError is a ValueError
        problem = "is empty" if not text.strip() else f"is truncated or malformed JSON ({exc})"
        raise DataFormatError(f"{what} {problem}", dataset=dataset, path=path) from None
    except RecursionError:
        raise DataFormatError(f"{what} nests too deeply to read", dataset=dataset, path=path) from None


def require_file(path: Path | str, *, what: str, dataset: str | None = None) -> Path:
    """`path`, when it is a regular file; missing or a folder -> one line naming it."""
    p = Path(path)
    if not p.exists():
        raise MissingDataError(f"{what} does not exist", dataset=dataset, path=p)
    if not p.is_file():
        kind = "a folder" if p.is_dir() else "not a regular file"
        raise DataFormatError(f"is {kind}, expected the {what}", dataset=dataset, path=p)
    return p


def read_file_bytes(path: Path | str, *, what: str, dataset: str | None = None) -> bytes:
    """The bytes of the regular file `path` (`require_file`); unreadable -> one line."""
    p = require_file(path, what=what, dataset=dataset)
    try:
        return p.read_bytes()
    except OSError as exc:
        raise DataFormatError(f"cannot read the {what} ({exc.strerror})", dataset=dataset, path=p) from None


def read_json(path: Path | str, *, what: str, dataset: str | None = None, allow_non_finite: bool = False) -> Any:
    """The JSON value in the file `path`; `what` names the file's role in messages."""
    data = read_file_bytes(path, what=what, dataset=dataset)
    return parse_json_bytes(data, what=what, path=path, dataset=dataset, allow_non_finite=allow_non_finite)


def check_fields(
    obj: Mapping[str, Any],
    required: Mapping[str, FieldSpec],
    *,
    what: str,
    path: Path | str | None = None,
    dataset: str | None = None,
    error: type[DataFormatError] = DataFormatError,
) -> None:
    """Refuse `obj` (a parsed JSON object) unless it has every key of `required`, each of
    the JSON type given there (see `JsonType`) and, for a `JsonRule`, passing its test.

    The refusal is an `error` (a `DataFormatError` or a subclass the caller handles apart,
    such as a damaged cache that is read again) naming the first missing or bad key.
    """
    missing = [k for k in required if k not in obj]
    if missing:
        raise error(
            f"{what} lacks {'key' if len(missing) == 1 else 'keys'} {', '.join(missing)}", dataset=dataset, path=path
        )
    for key, spec in required.items():
        value = obj[key]
        rule = spec if isinstance(spec, JsonRule) else None
        json_type = spec.type if isinstance(spec, JsonRule) else spec
        if not json_type_ok(value, json_type):
            expected = json_type_name(json_type) if rule is None else rule.description
            raise error(f"{what}: {key} is a JSON {json_kind(value)}, expected {expected}", dataset=dataset, path=path)
        if rule is not None and not rule.test(value):
            raise error(f"{what}: {key} is not {rule.description}", dataset=dataset, path=path)


def read_json_object(
    path: Path | str, required: Mapping[str, JsonType] | None = None, *, what: str, dataset: str | None = None
) -> dict[str, Any]:
    """The JSON object in `path`, with the `required` keys and types checked."""
    data = read_json(path, what=what, dataset=dataset)
    if not isinstance(data, dict):
        raise DataFormatError(f"{what} holds a JSON {json_kind(data)}, not an object", dataset=dataset, path=path)
    check_fields(data, required or {}, what=what, path=path, dataset=dataset)
    return data


def read_json_list(
    path: Path | str, item: JsonType, *, what: str, length: int | None = None, dataset: str | None = None
) -> list[Any]:
    """The JSON array in `path`, each entry of type `item`, of `length` entries when given."""
    data = read_json(path, what=what, dataset=dataset)
    if not isinstance(data, list):
        raise DataFormatError(f"{what} holds a JSON {json_kind(data)}, not an array", dataset=dataset, path=path)
    bad = next((i for i, v in enumerate(data) if not json_type_ok(v, item)), None)
    if bad is not None:
        raise DataFormatError(
            f"{what}: entry {bad} is a JSON {json_kind(data[bad])}, expected {json_type_name(item)}",
            dataset=dataset,
            path=path,
        )
    if length is not None and len(data) != length:
        raise DataFormatError(f"{what} has {len(data)} entries, expected {length}", dataset=dataset, path=path)
    return data
