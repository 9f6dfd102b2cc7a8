"""One schema library for every config: typed, frozen value objects validated by pydantic v2.

A config class is a pydantic dataclass made by `config_dataclass`: frozen, unknown keys refused
(``extra="forbid"``), numbers finite, ranges written as ``Field(ge=..., le=...)`` (or inside `Annotated`).
Dataclasses, not ``BaseModel``: ``dataclasses.replace``/``fields``/``asdict`` keep working where the code
derives one config from another, and ``replace`` re-validates the result. `validate` builds one from parsed
YAML; it and the constructor raise `planner.errors.ConfigError` naming the dotted key path (e.g.
``needle.markers.diameter``, ``joints[2].lower``), the value and what is allowed, never pydantic's error.

Scalars use the strict aliases below (`Float`, `Int`, `Bool`, `Str`): YAML's ``"0.3"``, ``yes`` or ``1.0`` for
an integer are errors, as a hand-written reader would refuse them. `read_yaml` reads a file;
`read_yaml_with_base` also resolves ``base: <file>`` inheritance (the sim configs').
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from enum import Enum
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar, get_args, get_origin

import annotated_types
import numpy as np
import yaml
from pydantic import AllowInfNan, BeforeValidator, ConfigDict, Strict, TypeAdapter, ValidationError
from pydantic.dataclasses import dataclass as pydantic_dataclass
from pydantic.dataclasses import is_pydantic_dataclass
from pydantic.fields import FieldInfo

from planner.errors import ConfigError

__all__ = ["Bool", "Float", "Int", "Str", "Unit", "config_dataclass", "config_error", "deep_merge", "float_array",
           "read_yaml", "read_yaml_with_base", "validate"]

T = TypeVar("T")

Float = Annotated[float, Strict(), AllowInfNan(False)]  # a finite int or float, stored as float; no bool or string
Int = Annotated[int, Strict()]  # never a bool, a float or a string
Bool = Annotated[bool, Strict()]  # true or false, not 1 or "yes"
Str = Annotated[str, Strict()]


@dataclasses.dataclass(frozen=True)
class Unit:
    """`Annotated` metadata: a number's unit, shown in errors' "allowed" text: ``Annotated[Float, Unit("s")]``."""

    symbol: str


# A field whose YAML key differs from its attribute has ``Field(validation_alias="<yaml key>")``: files must
# use the key (`validate` reads by alias only), code may use either (constructor, ``dataclasses.replace``).
CONFIG = ConfigDict(extra="forbid", allow_inf_nan=False, arbitrary_types_allowed=True, validate_by_name=True,
                    validate_by_alias=True)
MAX_BASE_DEPTH = 8  # a chain of at most this many `base:` files (the bench presets chain 5; a loop stops here)


def config_dataclass(cls: type[T]) -> type[T]:
    """Decorate a config class: a frozen pydantic dataclass whose constructor raises `ConfigError`.

    The referenced types must be defined before it (the schema is built here, once, not lazily).
    """
    out: Any = pydantic_dataclass(cls, frozen=True, config=CONFIG)
    if not out.__pydantic_complete__:
        raise TypeError(f"config schema {cls.__qualname__} refers to a type not defined yet")
    init = out.__init__

    @functools.wraps(init)
    def __init__(self: Any, *args: Any, **kwargs: Any) -> None:  # noqa: N807
        try:
            init(self, *args, **kwargs)
        except ValidationError as exc:
            raise config_error(exc, type(self)) from None

    out.__init__ = __init__
    return out


def float_array(layout: Any, *, writeable: bool = False) -> Any:
    """A numpy-array field type: the YAML list (or an array, as ``dataclasses.replace`` passes it) is checked
    item by item against `layout` (e.g. ``tuple[Float, ...]``), then stored as a float64 array, read-only
    unless `writeable`."""
    adapter = TypeAdapter(layout, config=CONFIG)

    def parse(value: Any) -> np.ndarray:
        x = np.array(adapter.validate_python(value.tolist() if isinstance(value, np.ndarray) else value),
                     dtype=np.float64)
        x.setflags(write=writeable)
        return x

    return Annotated[np.ndarray, BeforeValidator(parse), _ArrayLayout(layout)]


@dataclasses.dataclass(frozen=True)
class _ArrayLayout:
    """`Annotated` metadata of a `float_array` field: its list layout, for the errors' "allowed" text."""

    layout: Any


@functools.cache
def _adapter(schema: Any) -> TypeAdapter[Any]:
    return TypeAdapter(schema)


def validate(schema: type[T], data: Any, where: str = "") -> T:
    """`data` (parsed YAML) as a `schema` object; a bad value raises `ConfigError` with key paths under `where`."""
    try:
        return _adapter(schema).validate_python(data, by_alias=True, by_name=False)
    except ValidationError as exc:
        raise config_error(exc, schema, where) from None


# ------------------------------------------------------------------------------------------ YAML files


def read_yaml(path: str | Path, what: str = "YAML config file") -> dict[str, Any]:
    """The YAML mapping in `path`; a missing, unreadable or non-mapping file is a `ConfigError` naming it."""
    p = Path(path)
    try:
        doc = yaml.safe_load(p.read_text())
    except FileNotFoundError:
        raise ConfigError(str(p), None, f"an existing {what}") from None
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(str(p), None, f"a readable YAML file ({exc})") from None
    if not isinstance(doc, dict):
        raise ConfigError(str(p), doc, "a YAML mapping at the top level")
    return doc


def read_yaml_with_base(path: str | Path, what: str = "YAML config file", _depth: int = 0) -> dict[str, Any]:
    """`read_yaml`, where a top-level ``base: <file>`` (relative to `path`) is read first and this file's keys
    override it (deep merge). An override of a key the base does not have is an error."""
    p = Path(path)
    doc = read_yaml(p, what)
    if "base" not in doc:
        return doc
    if _depth >= MAX_BASE_DEPTH:
        raise ConfigError("base", doc["base"], f"a chain of at most {MAX_BASE_DEPTH} base configs")
    base = doc.pop("base")
    if not isinstance(base, str):
        raise ConfigError("base", base, "a config file name")
    return deep_merge(read_yaml_with_base(p.parent / base, what, _depth + 1), doc)


def deep_merge(base: Any, over: Any, path: str = "") -> Any:
    """`over` laid on `base`: mappings merge key by key, anything else replaces; new keys are refused."""
    if not (isinstance(base, dict) and isinstance(over, dict)):
        return over
    out = dict(base)
    for key, value in over.items():
        where = _join(path, str(key))
        if key not in base:
            raise ConfigError(where, value, "a key of the base config (no such key)")
        out[key] = deep_merge(base[key], value, where)
    return out


# ------------------------------------------------------------------------------------------ errors


def config_error(exc: ValidationError, schema: Any, where: str = "") -> ConfigError:
    """The first error of `exc` as a `ConfigError`: its location as a dotted key path, the input and an
    "allowed" text built from the schema's field at that location (type, range, unit, choices, keys)."""
    err = exc.errors(include_url=False)[0]
    loc, kind, value = tuple(err["loc"]), err["type"], err.get("input")
    cause = (err.get("ctx") or {}).get("error")
    if isinstance(cause, ConfigError):  # a rule of the object itself, naming its key relative to the object
        key = _join(where, _key_path(loc))
        sub = "" if cause.key_path == "<root>" else cause.key_path
        return ConfigError(f"{key}{sub}" if sub.startswith("[") else _join(key, sub), cause.value, cause.allowed)
    if kind == "missing" and loc and isinstance(loc[-1], int):  # a fixed-length list one item short
        loc, kind = loc[:-1], "too_short"
    elif kind == "missing":
        value = None
    tp, meta = _resolve(schema, loc)
    return ConfigError(_join(where, _key_path(loc)) or "<root>", value,
                       _allowed(kind, tp, meta, schema, loc, err["msg"], err.get("ctx") or {}, cause))


def _allowed(kind: str, tp: Any, meta: Sequence[Any], schema: Any, loc: tuple[Any, ...], msg: str,
             ctx: dict[str, Any], cause: object) -> str:
    if kind in ("unexpected_keyword_argument", "extra_forbidden"):
        owner, _ = _resolve(schema, loc[:-1])
        known = list(_fields_by_key(owner)) if is_pydantic_dataclass(owner) else []
        return f"one of the known keys {known}"
    if get_origin(tp) is tuple and kind in ("too_short", "too_long", "tuple_type"):
        for bound, word in (("min_length", "at least"), ("max_length", "at most")):
            if get_args(tp)[-1] is Ellipsis and bound in ctx:
                return f"a list of {word} {ctx[bound]} item{'' if ctx[bound] == 1 else 's'}"
        return _list_text(tp)
    if kind == "missing":
        return "a value (this key is required)"
    if cause is not None:  # a ValueError of a validator: its message says what is allowed
        return str(cause)
    if tp is bool:
        return "true or false"
    if tp in (int, float):
        return _number_text(tp, meta)
    choices = _choices(tp)
    if choices is not None:
        return f"one of {choices}"
    if kind in ("dataclass_type", "dataclass_args_type", "dict_type", "model_type"):
        return "a mapping"
    if kind == "string_type":
        return "a string"
    return msg.removeprefix("Input should be ").removeprefix("Value error, ")


def _number_text(tp: Any, meta: Sequence[Any]) -> str:
    lo = hi = None
    lo_open = hi_open = False
    unit = ""
    for m in _flat(meta):
        if isinstance(m, annotated_types.Ge):
            lo = m.ge
        elif isinstance(m, annotated_types.Gt):
            lo, lo_open = m.gt, True
        elif isinstance(m, annotated_types.Le):
            hi = m.le
        elif isinstance(m, annotated_types.Lt):
            hi, hi_open = m.lt, True
        elif isinstance(m, Unit):
            unit = f" {m.symbol}"
    kind = "an integer" if tp is int else "a number"
    if lo is not None and hi is not None:
        bounds = f" in {'(' if lo_open else '['}{_num(lo)}, {_num(hi)}{')' if hi_open else ']'}"
    elif lo is not None:
        bounds = f" {'>' if lo_open else '>='} {_num(lo)}"
    elif hi is not None:
        bounds = f" {'<' if hi_open else '<='} {_num(hi)}"
    else:
        bounds, kind = "", "an integer" if tp is int else "a finite number"
    return f"{kind}{bounds}{unit}"


def _list_text(tp: Any) -> str:
    args = get_args(tp)
    if len(args) == 2 and args[1] is Ellipsis:
        return "a list"
    item, meta = _strip(args[0])
    if item not in (int, float):
        return f"a list of {len(args)} items"
    what = _number_text(item, meta).removeprefix("a ").removeprefix("an ")  # "finite number", "integer in [0, 9]"
    noun = "number" if "number" in what else "integer"
    return f"a list of {len(args)} {what.replace(noun, noun + 's', 1)}"


def _choices(tp: Any) -> list[Any] | None:
    if get_origin(tp) is Literal:
        return list(get_args(tp))
    if isinstance(tp, type) and issubclass(tp, Enum):
        return [m.value for m in tp]
    return None


def _resolve(schema: Any, loc: tuple[Any, ...]) -> tuple[Any, list[Any]]:
    """The type at `loc` inside `schema` (Annotated stripped) and the metadata on it; (None, []) if unknown."""
    tp, meta = _strip(schema)
    for part in loc:
        origin, args = get_origin(tp), get_args(tp)
        if isinstance(part, str) and is_pydantic_dataclass(tp):
            info = _fields_by_key(tp).get(part)
            if info is None:
                return None, []
            tp, meta = info.annotation, list(info.metadata)
        elif isinstance(part, int) and origin is tuple and args:
            tp, meta = (args[0] if args[-1] is Ellipsis else args[min(part, len(args) - 1)]), []
        elif origin is dict and args:
            tp, meta = args[1], []
        elif origin is tuple and args and args[-1] is Ellipsis:  # a mapping a validator reads into a tuple
            tp, meta = args[0], []
        else:
            return None, []
        tp, more = _strip(tp)
        meta = meta + more
        layout = next((m.layout for m in meta if isinstance(m, _ArrayLayout)), None)
        if layout is not None:  # a `float_array`: its items are checked as the layout's
            tp, meta = _strip(layout)
    return tp, meta


def _fields_by_key(cls: Any) -> dict[str, FieldInfo]:
    """A config class's fields by their YAML key (the validation alias, else the name)."""
    return {info.validation_alias if isinstance(info.validation_alias, str) else name: info
            for name, info in cls.__pydantic_fields__.items()}


def _strip(tp: Any) -> tuple[Any, list[Any]]:
    meta: list[Any] = []
    while get_origin(tp) is Annotated:
        tp, *more = get_args(tp)
        meta = [*more, *meta]
    return tp, meta


def _flat(meta: Sequence[Any]) -> list[Any]:
    out: list[Any] = []
    for m in meta:
        out.extend(_flat(m.metadata) if isinstance(m, FieldInfo) else [m])
    return out


def _num(x: float) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def _key_path(loc: tuple[Any, ...]) -> str:
    """``("joints", 2, "lower")`` -> ``joints[2].lower``."""
    out = ""
    for part in loc:
        out = f"{out}[{part}]" if isinstance(part, int) else _join(out, str(part))
    return out


def _join(*parts: str) -> str:
    return ".".join(p for p in parts if p)

