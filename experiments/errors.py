"""Exceptions of `experiments`, under the project's one root (`planner.errors.NeedlePickupError`)."""

from __future__ import annotations

from planner.errors import NeedlePickupError


class ExperimentError(NeedlePickupError):
    """Root of every error raised by `experiments`."""


class Interrupted(ExperimentError):
    """The run was stopped by the user (Ctrl-C); finished trials are saved, ``--resume`` continues.

    Not a planner error: the CLI maps it to exit code 130, every other project error to 2.
    """
