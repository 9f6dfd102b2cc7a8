"""Exceptions of `estimation`: one root, and a subclass for each thing that can go wrong.

Every error names what was wrong (the argument, key or image), the offending value, and what is allowed,
so that a caller can log it without re-deriving the context. Nothing in this package clamps bad input
silently or lets a NaN out: it raises one of these instead.
"""

from __future__ import annotations

from planner.errors import NeedlePickupError


class EstimationError(NeedlePickupError):
    """Root of every error raised by `estimation`."""


class InvalidInput(EstimationError, ValueError):
    """An argument has the wrong shape, dtype or type, is not finite, or is outside its allowed range."""


class InvalidImage(InvalidInput):
    """An image is not an (H, W, 3) uint8 array of the size the camera model expects."""


class ConfigError(EstimationError, ValueError):
    """A configuration value is missing, of the wrong type, unknown or out of range.

    Attributes:
        key_path: dotted path of the offending key, e.g. ``filter.lost_timeout``.
        value: the offending value (``None`` if missing).
        allowed: a human-readable description of what is allowed.
    """

    def __init__(self, key_path: str, value: object, allowed: str) -> None:
        self.key_path = key_path
        self.value = value
        self.allowed = allowed
        super().__init__(f"config key {key_path!r} = {value!r}: expected {allowed}")


class CalibrationError(EstimationError):
    """A calibration could not be computed: board not found, too few views, or a degenerate result."""


class RegistrationError(EstimationError):
    """Point sets cannot be registered: too few pairs, or the points are collinear or coincident."""


class DegenerateGeometry(EstimationError):
    """A geometric fit has no unique answer: e.g. three markers that are (nearly) collinear."""


class TimestampError(InvalidInput):
    """A timestamp is not finite or goes backwards in time."""
