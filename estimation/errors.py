"""Exceptions of `estimation`: one root, and a subclass for each thing that can go wrong.

A bad config value is the project's one `planner.errors.ConfigError` (not an `EstimationError`).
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


class CalibrationError(EstimationError):
    """A calibration could not be computed: board not found, too few views, or a degenerate result."""


class RegistrationError(EstimationError):
    """Point sets cannot be registered: too few pairs, or the points are collinear or coincident."""


class DegenerateGeometry(EstimationError):
    """A geometric fit has no unique answer: e.g. three markers that are (nearly) collinear."""


class TimestampError(InvalidInput):
    """A timestamp is not finite or goes backwards in time."""
