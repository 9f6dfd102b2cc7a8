"""Typed, validated configuration of the estimation pipeline, loaded from ``configs/estimation.yaml``.

The YAML file is the one place where the numbers live, each with its source or reason; the dataclasses
here only say what each key means, its unit and its allowed range (``field(metadata=...)``). Loading
checks presence, type and range of every key and rejects unknown keys, raising `ConfigError` with the
key's dotted path, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import yaml

from estimation.errors import ConfigError

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
DEFAULT_ESTIMATION_CONFIG = CONFIG_DIR / "estimation.yaml"

T = TypeVar("T")


def spec(lo: float = -math.inf, hi: float = math.inf, unit: str = "", *, lo_open: bool = False,
         choices: tuple[str, ...] = (), length: int = 0) -> dict[str, Any]:
    """Field metadata: allowed range [lo, hi] (or (lo, hi] if `lo_open`), unit, string choices, tuple length."""
    return {"lo": lo, "hi": hi, "unit": unit, "lo_open": lo_open, "choices": choices, "length": length}


def _check_number(v: object, where: str, meta: dict[str, Any], integer: bool) -> float:
    kind = "an integer" if integer else "a number"
    ok_type = isinstance(v, int) if integer else isinstance(v, int | float)
    lo, hi, lo_open = meta["lo"], meta["hi"], meta["lo_open"]
    allowed = f"{kind} in {'(' if lo_open else '['}{lo:g}, {hi:g}]" + (f" {meta['unit']}" if meta["unit"] else "")
    if isinstance(v, bool) or not ok_type:
        raise ConfigError(where, v, allowed)
    x = float(v)
    if not math.isfinite(x) or (x <= lo if lo_open else x < lo) or x > hi:
        raise ConfigError(where, v, allowed)
    return x


def load_section(cls: type[T], data: object, where: str) -> T:
    """Build the frozen dataclass `cls` from the mapping `data`, validating every field's metadata."""
    if not isinstance(data, dict):
        raise ConfigError(where, data, "a mapping")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ConfigError(f"{where}.{unknown[0]}", data[unknown[0]], f"one of the keys {names}")
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        key = f"{where}.{f.name}"
        if f.name not in data:
            raise ConfigError(key, None, "present")
        v, meta, hint = data[f.name], f.metadata, hints[f.name]
        if dataclasses.is_dataclass(hint):
            kwargs[f.name] = load_section(hint, v, key)  # type: ignore[type-var]
        elif hint is bool:
            if not isinstance(v, bool):
                raise ConfigError(key, v, "true or false")
            kwargs[f.name] = v
        elif hint is str:
            if not isinstance(v, str) or (meta.get("choices") and v not in meta["choices"]):
                raise ConfigError(key, v, f"one of {list(meta.get('choices') or ['<string>'])}")
            kwargs[f.name] = v
        elif hint is int:
            kwargs[f.name] = int(_check_number(v, key, meta, integer=True))
        elif hint is float:
            kwargs[f.name] = _check_number(v, key, meta, integer=False)
        elif typing.get_origin(hint) is tuple:
            n = meta["length"]
            if not isinstance(v, list | tuple) or len(v) != n:
                raise ConfigError(key, v, f"a list of {n} numbers" + (f" [{meta['unit']}]" if meta["unit"] else ""))
            kwargs[f.name] = tuple(_check_number(x, f"{key}[{i}]", meta, integer=False) for i, x in enumerate(v))
        else:  # pragma: no cover - a programming error in a config dataclass
            raise TypeError(f"unsupported config field type {hint!r} for {key}")
    try:
        return cls(**kwargs)
    except ConfigError as exc:  # a cross-field rule in __post_init__, naming its field
        raise ConfigError(f"{where}.{exc.key_path}", exc.value, exc.allowed) from exc
    except ValueError as exc:
        raise ConfigError(where, data, str(exc)) from exc


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping, raising `ConfigError` naming the file if it is unreadable or not a mapping."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(str(path), None, f"a readable YAML file ({exc})") from exc
    if not isinstance(data, dict):
        raise ConfigError(str(path), data, "a YAML mapping")
    return data


# ------------------------------------------------------------------------------------------ sections


@dataclass(frozen=True)
class DetectorConfig:
    """Green-marker segmentation (HSV thresholds in OpenCV's 8-bit units: hue 0-179 = degrees / 2)."""

    colour_order: str = field(metadata=spec(choices=("bgr", "rgb")))
    hue_min: int = field(metadata=spec(0, 179))
    hue_max: int = field(metadata=spec(0, 179))
    saturation_min: int = field(metadata=spec(0, 255))
    value_min: int = field(metadata=spec(0, 255))
    min_area_px: int = field(metadata=spec(1, 10_000, "px"))
    max_candidates: int = field(metadata=spec(3, 64))

    def __post_init__(self) -> None:
        if self.hue_min > self.hue_max:
            raise ConfigError("hue_min", self.hue_min, f"<= hue_max = {self.hue_max}")


@dataclass(frozen=True)
class TrackerConfig:
    """Association, stereo matching, initialisation and per-frame measurement."""

    pixel_sigma: float = field(metadata=spec(0.0, 10.0, "px", lo_open=True))
    gate_sigma: float = field(metadata=spec(1.0, 100.0))
    gate_min_px: float = field(metadata=spec(1.0, 500.0, "px"))
    gate_max_px: float = field(metadata=spec(1.0, 2000.0, "px"))
    roi_margin_px: int = field(metadata=spec(0, 500, "px"))
    epipolar_max_px: float = field(metadata=spec(0.0, 100.0, "px", lo_open=True))
    depth_min: float = field(metadata=spec(0.0, 10.0, "m", lo_open=True))
    depth_max: float = field(metadata=spec(0.0, 10.0, "m", lo_open=True))
    chord_tolerance: float = field(metadata=spec(0.0, 0.1, "m", lo_open=True))
    ambiguity_ratio: float = field(metadata=spec(1.0, 100.0))
    ambiguity_chi2_margin: float = field(metadata=spec(0.0, 1e3))
    partial_area_ratio: float = field(metadata=spec(0.0, 1.0))
    merged_area_ratio: float = field(metadata=spec(1.0, 100.0))
    fit_rms_threshold: float = field(metadata=spec(0.0, 0.1, "m", lo_open=True))
    consistency_probability: float = field(metadata=spec(0.5, 1.0, lo_open=True))
    max_consistency_drops: int = field(metadata=spec(0, 4))
    max_iterations: int = field(metadata=spec(1, 100))
    alternative_tilt: float = field(metadata=spec(0.0, 1.6, "rad", lo_open=True))

    def __post_init__(self) -> None:
        if self.gate_min_px > self.gate_max_px:
            raise ConfigError("gate_min_px", self.gate_min_px, f"<= gate_max_px = {self.gate_max_px}")
        if self.depth_min >= self.depth_max:
            raise ConfigError("depth_min", self.depth_min, f"< depth_max = {self.depth_max}")


@dataclass(frozen=True)
class FilterConfig:
    """Constant-velocity Kalman filter on the needle pose (white-noise acceleration model)."""

    accel_psd: float = field(metadata=spec(0.0, 1e3, "m^2/s^3", lo_open=True))
    angular_accel_psd: float = field(metadata=spec(0.0, 1e4, "rad^2/s^3", lo_open=True))
    gate_probability: float = field(metadata=spec(0.5, 1.0, lo_open=True))
    lost_timeout: float = field(metadata=spec(0.0, 60.0, "s", lo_open=True))
    reacquire_timeout: float = field(metadata=spec(0.0, 60.0, "s"))
    initial_velocity_std: float = field(metadata=spec(0.0, 10.0, "m/s", lo_open=True))
    initial_angular_velocity_std: float = field(metadata=spec(0.0, 100.0, "rad/s", lo_open=True))


@dataclass(frozen=True)
class StillnessConfig:
    """Stillness decision with hysteresis on the markers' apparent speed over a `dwell`-long window
    (still below `speed_enter`, moving again above `speed_exit`), a coarse second test on the filter's
    centre speed (`filter_speed_enter` / `_exit`, for fast motion in depth), and the batch fit of the still pose over
    at most `batch_frames` frames (started also from `tracker.alternative_tilt`'s alternative poses)."""

    speed_enter: float = field(metadata=spec(0.0, 1.0, "m/s", lo_open=True))
    speed_exit: float = field(metadata=spec(0.0, 1.0, "m/s", lo_open=True))
    filter_speed_enter: float = field(metadata=spec(0.0, 10.0, "m/s", lo_open=True))
    filter_speed_exit: float = field(metadata=spec(0.0, 10.0, "m/s", lo_open=True))
    dwell: float = field(metadata=spec(0.0, 60.0, "s", lo_open=True))
    batch_frames: int = field(metadata=spec(1, 10_000))

    def __post_init__(self) -> None:
        if self.speed_exit < self.speed_enter:
            raise ConfigError("speed_exit", self.speed_exit, f">= speed_enter = {self.speed_enter}")
        if self.filter_speed_exit < self.filter_speed_enter:
            raise ConfigError("filter_speed_exit", self.filter_speed_exit,
                              f">= filter_speed_enter = {self.filter_speed_enter}")


@dataclass(frozen=True)
class EstimationConfig:
    """The whole `configs/estimation.yaml`."""

    detector: DetectorConfig
    tracker: TrackerConfig
    filter: FilterConfig
    stillness: StillnessConfig

    @classmethod
    def from_yaml(cls, path: str | Path = DEFAULT_ESTIMATION_CONFIG) -> EstimationConfig:
        data = load_yaml(path)
        if "estimation" not in data:
            raise ConfigError(f"{path}:estimation", None, "a top-level 'estimation' mapping")
        return load_section(cls, data["estimation"], f"{path}:estimation")
