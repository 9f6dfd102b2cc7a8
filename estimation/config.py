"""Typed, validated configuration of the estimation pipeline, loaded from ``configs/estimation.yaml``.

The YAML file is the one place where the numbers live, each with its source or reason; the classes here
only say what each key means, its unit (`Unit`) and its allowed range (``Field``). Loading
(`planner.schema`) checks presence, type and range of every key and rejects unknown keys, raising
`ConfigError` with the key's dotted path, the value and what is allowed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

from pydantic import Field

from planner.errors import ConfigError
from planner.schema import Bool, Float, Int, Unit, config_dataclass, read_yaml, validate

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
DEFAULT_ESTIMATION_CONFIG = CONFIG_DIR / "estimation.yaml"

T = TypeVar("T")

M = Annotated[Float, Unit("m")]
S = Annotated[Float, Unit("s")]
Px = Annotated[Float, Unit("px")]
MPerS = Annotated[Float, Unit("m/s")]
IntPx = Annotated[Int, Unit("px")]
Rad = Annotated[Float, Unit("rad")]


def load_section(cls: type[T], data: object, where: str) -> T:
    """Build the config class `cls` from the mapping `data`; errors name their keys under `where`."""
    return validate(cls, data, where)


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping, raising `ConfigError` naming the file if it is unreadable or not a mapping."""
    return read_yaml(path)


# ------------------------------------------------------------------------------------------ sections


@config_dataclass
class DetectorConfig:
    """Colour-band segmentation (HSV thresholds in OpenCV's 8-bit units: hue 0-179 = degrees / 2): the
    needle's green markers (`detector`) and, with other thresholds, the tool's orange bands (`tool.detector`)."""

    colour_order: Literal["bgr", "rgb"]
    hue_min: Annotated[Int, Field(ge=0, le=179)]
    hue_max: Annotated[Int, Field(ge=0, le=179)]
    saturation_min: Annotated[Int, Field(ge=0, le=255)]
    value_min: Annotated[Int, Field(ge=0, le=255)]
    min_area_px: Annotated[IntPx, Field(ge=1, le=10_000)]
    max_candidates: Annotated[Int, Field(ge=3, le=64)]

    def __post_init__(self) -> None:
        if self.hue_min > self.hue_max:
            raise ConfigError("hue_min", self.hue_min, f"<= hue_max = {self.hue_max}")


@config_dataclass
class TrackerConfig:
    """Association, stereo matching, initialisation and per-frame measurement."""

    pixel_sigma: Annotated[Px, Field(gt=0.0, le=10.0)]
    gate_sigma: Annotated[Float, Field(ge=1.0, le=100.0)]
    gate_min_px: Annotated[Px, Field(ge=1.0, le=500.0)]
    gate_max_px: Annotated[Px, Field(ge=1.0, le=2000.0)]
    roi_margin_px: Annotated[IntPx, Field(ge=0, le=500)]
    epipolar_max_px: Annotated[Px, Field(gt=0.0, le=100.0)]
    depth_min: Annotated[M, Field(gt=0.0, le=10.0)]
    depth_max: Annotated[M, Field(gt=0.0, le=10.0)]
    chord_tolerance: Annotated[M, Field(gt=0.0, le=0.1)]
    ambiguity_ratio: Annotated[Float, Field(ge=1.0, le=100.0)]
    ambiguity_chi2_margin: Annotated[Float, Field(ge=0.0, le=1e3)]
    partial_area_ratio: Annotated[Float, Field(ge=0.0, le=1.0)]
    merged_area_ratio: Annotated[Float, Field(ge=1.0, le=100.0)]
    fit_rms_threshold: Annotated[M, Field(gt=0.0, le=0.1)]
    consistency_probability: Annotated[Float, Field(gt=0.5, le=1.0)]
    max_consistency_drops: Annotated[Int, Field(ge=0, le=4)]
    max_iterations: Annotated[Int, Field(ge=1, le=100)]
    alternative_tilt: Annotated[Float, Unit("rad"), Field(gt=0.0, le=1.6)]
    # A partly covered band (PARTIAL) gets its centroid from its visible end and the predicted footprint
    # (`estimation.partial`) when that centre is known to `partial_max_sigma_px`; False = dropped (shipped).
    partial_correction: Bool = False
    partial_max_sigma_px: Annotated[Px, Field(gt=0.0, le=10.0)] = 1.0

    def __post_init__(self) -> None:
        if self.gate_min_px > self.gate_max_px:
            raise ConfigError("gate_min_px", self.gate_min_px, f"<= gate_max_px = {self.gate_max_px}")
        if self.depth_min >= self.depth_max:
            raise ConfigError("depth_min", self.depth_min, f"< depth_max = {self.depth_max}")


@config_dataclass
class FilterConfig:
    """Constant-velocity Kalman filter on the needle pose (white-noise acceleration model)."""

    accel_psd: Annotated[Float, Unit("m^2/s^3"), Field(gt=0.0, le=1e3)]
    angular_accel_psd: Annotated[Float, Unit("rad^2/s^3"), Field(gt=0.0, le=1e4)]
    gate_probability: Annotated[Float, Field(gt=0.5, le=1.0)]
    lost_timeout: Annotated[S, Field(gt=0.0, le=60.0)]
    reacquire_timeout: Annotated[S, Field(ge=0.0, le=60.0)]
    initial_velocity_std: Annotated[MPerS, Field(gt=0.0, le=10.0)]
    initial_angular_velocity_std: Annotated[Float, Unit("rad/s"), Field(gt=0.0, le=100.0)]
    # The flip gate (`estimation.flips`); configs/estimation.yaml turns it on (measured on the renders, issue 14).
    flip_gate: Bool = False
    flip_persistence_frames: Annotated[Int, Field(ge=1, le=250)] = 8


@config_dataclass
class StillnessConfig:
    """Stillness decision with hysteresis on the markers' apparent speed over a `dwell`-long window
    (still below `speed_enter`, moving again above `speed_exit`), a coarse second test on the filter's
    centre speed (`filter_speed_enter` / `_exit`, for fast motion in depth), and the batch fit of the still pose over
    at most `batch_frames` frames (started also from `tracker.alternative_tilt`'s alternative poses)."""

    speed_enter: Annotated[MPerS, Field(gt=0.0, le=1.0)]
    speed_exit: Annotated[MPerS, Field(gt=0.0, le=1.0)]
    filter_speed_enter: Annotated[MPerS, Field(gt=0.0, le=10.0)]
    filter_speed_exit: Annotated[MPerS, Field(gt=0.0, le=10.0)]
    dwell: Annotated[S, Field(gt=0.0, le=60.0)]
    batch_frames: Annotated[Int, Field(ge=1, le=10_000)]

    def __post_init__(self) -> None:
        if self.speed_exit < self.speed_enter:
            raise ConfigError("speed_exit", self.speed_exit, f">= speed_enter = {self.speed_enter}")
        if self.filter_speed_exit < self.filter_speed_enter:
            raise ConfigError("filter_speed_exit", self.filter_speed_exit,
                              f">= filter_speed_enter = {self.filter_speed_enter}")


@config_dataclass
class WireConfig:
    """The wire's image evidence (`estimation.wire`): a soft wire score per pixel, ramping from 0 to 1 as
    blue-minus-red rises from `blue_minus_red_min` to `blue_minus_red_full` and as the value (max of the
    channels) rises from `value_min` to `value_full` (8-bit levels, after a 3x3 box blur; blue - red is held
    in -128..127); `samples` points
    along the arc centre line, each measured by the centroid of the wire's score profile across the
    projected arc within +- `search_px`; noise `sigma_px` per sample, Huber beyond `huber_k` sigma (the markers'
    centroids, fitted with it, get `marker_sigma_px` instead of `tracker.pixel_sigma`); samples
    within `band_margin` of a marker band or an end of the wire are not used."""

    blue_minus_red_min: Annotated[Int, Field(ge=-127, le=127)]
    blue_minus_red_full: Annotated[Int, Field(ge=-127, le=127)]
    value_min: Annotated[Int, Field(ge=0, le=255)]
    value_full: Annotated[Int, Field(ge=0, le=255)]
    samples: Annotated[Int, Field(ge=8, le=256)]
    search_px: Annotated[IntPx, Field(ge=2, le=100)]
    sigma_px: Annotated[Px, Field(gt=0.0, le=20.0)]
    marker_sigma_px: Annotated[Px, Field(gt=0.0, le=20.0)]
    huber_k: Annotated[Float, Field(gt=0.0, le=100.0)]
    band_margin: Annotated[M, Field(ge=0.0, le=0.01)]

    def __post_init__(self) -> None:
        if self.blue_minus_red_full <= self.blue_minus_red_min:
            raise ConfigError("blue_minus_red_full", self.blue_minus_red_full,
                              f"> blue_minus_red_min = {self.blue_minus_red_min}")
        if self.value_full <= self.value_min:
            raise ConfigError("value_full", self.value_full, f"> value_min = {self.value_min}")


@config_dataclass
class ExposureConfig:
    """The image exposure test (`estimation.exposure`), on every `stride_px`-th pixel of each image's max
    channel: blown out if more than `overexposed_fraction` of them are at or above `clipped_level`; too
    dark if their `dark_percentile` percentile is below the detector's ``value_min`` (no marker could
    pass its value threshold)."""

    stride_px: Annotated[IntPx, Field(ge=1, le=64)]
    clipped_level: Annotated[Int, Field(ge=1, le=255)]
    overexposed_fraction: Annotated[Float, Field(gt=0.0, le=1.0)]
    dark_percentile: Annotated[Float, Field(gt=0.0, le=100.0)]


@config_dataclass
class ToolConfig:
    """Tool feedback (issue 15; docs/estimation.md, "Tool feedback: the lumped-error filter").

    The orange bands' detector (`estimation.tool_features`): `detector`'s HSV thresholds; a feature is
    searched within a gate of `gate_probability` around its predicted centroid, `gate_min_px`..`gate_max_px`
    wide, in a window `window_margin_px` larger than gate + the band's predicted half-extent; its blob is
    MERGED above `merged_area_ratio` x, PARTIAL below `partial_area_ratio` x the band's predicted area.

    The lumped-error filter on ``T_corr`` (`estimation.lumped_error`): centroid noise `pixel_sigma`; the
    per-feature Mahalanobis gate at `gate_probability`; random-walk spectral densities `position_psd` and
    `rotation_psd` of the error at the features' pivot, and per metre of their travel (`position_psd_per_m`,
`rotation_psd_per_m`); the initial standard deviations; the largest move of
    one update (`max_step_m`, `max_step_rad`); the plausibility bound of the correction
    (`plausible_position_m`, `plausible_rotation_rad`); LOST after `lost_timeout` without an accepted update.
    """

    detector: DetectorConfig
    pixel_sigma: Annotated[Px, Field(gt=0.0, le=10.0)]
    gate_probability: Annotated[Float, Field(gt=0.5, lt=1.0)]
    gate_min_px: Annotated[Px, Field(ge=1.0, le=500.0)]
    gate_max_px: Annotated[Px, Field(ge=1.0, le=2000.0)]
    window_margin_px: Annotated[IntPx, Field(ge=0, le=500)]
    merged_area_ratio: Annotated[Float, Field(ge=1.0, le=100.0)]
    partial_area_ratio: Annotated[Float, Field(ge=0.0, le=1.0)]
    position_psd: Annotated[Float, Unit("m^2/s"), Field(gt=0.0, le=1e-2)]
    rotation_psd: Annotated[Float, Unit("rad^2/s"), Field(gt=0.0, le=1.0)]
    position_psd_per_m: Annotated[Float, Unit("m^2/m"), Field(ge=0.0, le=1.0)]
    rotation_psd_per_m: Annotated[Float, Unit("rad^2/m"), Field(ge=0.0, le=100.0)]
    initial_position_std: Annotated[M, Field(gt=0.0, le=0.1)]
    initial_rotation_std: Annotated[Rad, Field(gt=0.0, le=1.0)]
    max_step_m: Annotated[M, Field(gt=0.0, le=0.1)]
    max_step_rad: Annotated[Rad, Field(gt=0.0, le=1.0)]
    plausible_position_m: Annotated[M, Field(gt=0.0, le=0.1)]
    plausible_rotation_rad: Annotated[Rad, Field(gt=0.0, le=1.6)]
    lost_timeout: Annotated[S, Field(gt=0.0, le=60.0)]

    def __post_init__(self) -> None:
        if self.gate_min_px > self.gate_max_px:
            raise ConfigError("gate_min_px", self.gate_min_px, f"<= gate_max_px = {self.gate_max_px}")


@config_dataclass
class EstimationConfig:
    """The whole `configs/estimation.yaml`."""

    detector: DetectorConfig
    tracker: TrackerConfig
    filter: FilterConfig
    stillness: StillnessConfig
    # The image evidence the pose is fitted to (docs/estimation.md): the markers' centroids ("markers",
    # today's), the markers and the wire's image ("markers+wire", needs `wire`), the wire alone ("wire",
    # markerless: `estimation.wire_track`, needs `wire`; the sim must paint no bands).
    features: Literal["markers", "markers+wire", "wire"] = "markers"
    wire: WireConfig | None = None
    # Frames whose images are blown out or too dark are not searched (the filter coasts, counted); None =
    # no test (the shipped behaviour: such frames find no markers and coast anyway, uncounted).
    exposure: ExposureConfig | None = None
    # Tool feedback (issue 15): the orange bands' detector and the lumped-error filter; None = not configured.
    tool: ToolConfig | None = None

    def __post_init__(self) -> None:
        if self.features != "markers" and self.wire is None:
            raise ConfigError("features", self.features, "'markers', or a 'wire' section for the wire evidence")

    @classmethod
    def from_yaml(cls, path: str | Path = DEFAULT_ESTIMATION_CONFIG) -> EstimationConfig:
        data = read_yaml(path, "estimation config file")
        if "estimation" not in data:
            raise ConfigError(f"{path}:estimation", None, "a top-level 'estimation' mapping")
        return validate(cls, data["estimation"], f"{path}:estimation")
