"""The one config-schema library: key paths, values and "allowed" texts of its errors, strict scalars,
file keys by alias only, re-validating `dataclasses.replace`, and `base:` inheritance."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import pytest
from pydantic import Field

from planner.errors import ConfigError
from planner.schema import (
    MAX_BASE_DEPTH,
    Bool,
    Float,
    Int,
    Unit,
    config_dataclass,
    deep_merge,
    float_array,
    read_yaml,
    read_yaml_with_base,
    validate,
)


@config_dataclass
class Inner:
    x: Annotated[Float, Unit("s"), Field(gt=0.0, le=60.0)]
    n: Int = Field(3, ge=1, le=10)
    mode: Literal["a", "b"] = "a"
    flag: Bool = False
    v: tuple[Annotated[Float, Field(ge=0.0, le=1.0)], Float] = (0.0, 0.0)
    length: Float = Field(1.0, ge=0.0, validation_alias="length_m")

    def __post_init__(self) -> None:
        if self.n == 7:
            raise ConfigError("n", self.n, "not 7 (a rule of the object)")


@config_dataclass
class Outer:
    inner: Inner
    items: tuple[Inner, ...] = ()
    named: dict[str, Inner] = Field(default_factory=dict)
    q: float_array(tuple[Float, ...]) = Field(default_factory=lambda: np.zeros(2))  # type: ignore[valid-type]


@pytest.mark.parametrize(("data", "key", "value", "allowed"), [
    ({"inner": {"x": 70}}, "inner.x", 70, "a number in (0, 60] s"),
    ({"inner": {"x": "5"}}, "inner.x", "5", "a number in (0, 60] s"),  # no numeric strings
    ({"inner": {"x": True}}, "inner.x", True, "a number in (0, 60] s"),  # no bools as numbers
    ({"inner": {"x": 1, "n": 2.0}}, "inner.n", 2.0, "an integer in [1, 10]"),  # no floats as integers
    ({"inner": {"x": 1, "flag": 1}}, "inner.flag", 1, "true or false"),
    ({"inner": {"x": 1, "mode": "c"}}, "inner.mode", "c", "one of ['a', 'b']"),
    ({"inner": {"x": 1, "n": 7}}, "inner.n", 7, "not 7 (a rule of the object)"),
    ({"inner": {"x": 1, "colour": 1}}, "inner.colour", 1,
     "one of the known keys ['x', 'n', 'mode', 'flag', 'v', 'length_m']"),
    ({"inner": {"x": 1, "length": 2.0}}, "inner.length", 2.0,  # the attribute name is not the file's key
     "one of the known keys ['x', 'n', 'mode', 'flag', 'v', 'length_m']"),
    ({"inner": {}}, "inner.x", None, "a value (this key is required)"),
    ({"inner": {"x": 1, "v": [0.5]}}, "inner.v", [0.5], "a list of 2 numbers in [0, 1]"),
    ({"inner": {"x": 1, "v": [2.0, 0.0]}}, "inner.v[0]", 2.0, "a number in [0, 1]"),
    ({"inner": {"x": 1}, "items": [{"x": 1}, {"x": -1}]}, "items[1].x", -1, "a number in (0, 60] s"),
    ({"inner": {"x": 1}, "named": {"k": {"x": 0}}}, "named.k.x", 0, "a number in (0, 60] s"),
    ({"inner": {"x": 1}, "q": [1.0, float("nan")]}, "q[1]", float("nan"), "a finite number"),
    ({"inner": 3}, "inner", 3, "a mapping"),
    (None, "<root>", None, "a mapping"),
])
def test_errors_name_key_value_and_what_is_allowed(data: object, key: str, value: object, allowed: str) -> None:
    with pytest.raises(ConfigError) as info:
        validate(Outer, data)
    assert info.value.key_path == key
    assert info.value.value == value or value != value
    assert info.value.allowed == allowed
    assert f"config key {key!r}" in str(info.value)


def test_values_types_and_prefix() -> None:
    cfg = validate(Outer, {"inner": {"x": 5, "length_m": 2, "v": [1, 2]}, "q": [1, 2]})
    assert cfg.inner == Inner(x=5.0, length=2.0, v=(1.0, 2.0))
    assert type(cfg.inner.x) is float
    assert not cfg.q.flags.writeable
    with pytest.raises(ConfigError) as info:
        validate(Outer, {"inner": {"x": 0}}, "file.yaml:section")
    assert info.value.key_path == "file.yaml:section.inner.x"


def test_construction_and_replace_validate_and_keep_attribute_names() -> None:
    inner = Inner(x=1.0, length_m=3.0)  # by the file's key or the attribute name
    assert dataclasses.replace(inner, n=4).length == 3.0
    with pytest.raises(ConfigError) as info:
        dataclasses.replace(inner, x=-1.0)
    assert (info.value.key_path, info.value.value) == ("x", -1.0)
    with pytest.raises(ConfigError) as info:
        Outer(inner={"x": 1, "n": 0})
    assert info.value.key_path == "inner.n"
    with pytest.raises(dataclasses.FrozenInstanceError):
        inner.x = 2.0  # type: ignore[misc]
    assert [f.name for f in dataclasses.fields(Inner)] == ["x", "n", "mode", "flag", "v", "length"]


def test_read_yaml_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"nothing\.yaml.*an existing PSM file"):
        read_yaml(tmp_path / "nothing.yaml", "PSM file")
    (tmp_path / "bad.yaml").write_text("a: [unclosed")
    with pytest.raises(ConfigError, match="a readable YAML file"):
        read_yaml(tmp_path / "bad.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n")
    with pytest.raises(ConfigError, match="a YAML mapping at the top level"):
        read_yaml(tmp_path / "list.yaml")


def test_base_inheritance(tmp_path: Path) -> None:
    (tmp_path / "root.yaml").write_text("a: {x: 1, y: 2}\nb: [1, 2]\n")
    (tmp_path / "mid.yaml").write_text("base: root.yaml\na: {y: 3}\n")
    (tmp_path / "top.yaml").write_text("base: mid.yaml\nb: [4]\n")
    assert read_yaml_with_base(tmp_path / "top.yaml") == {"a": {"x": 1, "y": 3}, "b": [4]}
    (tmp_path / "new.yaml").write_text("base: root.yaml\na: {z: 1}\n")
    with pytest.raises(ConfigError) as info:
        read_yaml_with_base(tmp_path / "new.yaml")
    assert info.value.key_path == "a.z"
    (tmp_path / "loop.yaml").write_text("base: loop.yaml\n")
    with pytest.raises(ConfigError, match=f"a chain of at most {MAX_BASE_DEPTH} base configs"):
        read_yaml_with_base(tmp_path / "loop.yaml")
    assert deep_merge({"a": {"b": 1}}, {"a": 2}) == {"a": 2}
