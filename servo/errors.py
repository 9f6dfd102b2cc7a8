"""Exceptions of the servo: one root, and a subclass for each thing that can go wrong."""

from __future__ import annotations

from planner.errors import NeedlePickupError


class ServoError(NeedlePickupError):
    """Root of every error raised by `servo`."""


class StateOutsideLimits(ServoError):
    """The measured joint state handed to a controller is outside the limits it must keep.

    A controller cannot start from there without its first command breaking a limit, so it refuses;
    the caller must recover the arm (on a dVRK: the arm faults) rather than servo from it.
    """

    def __init__(self, what: str, value: float, allowed: str) -> None:
        self.what = what
        self.value = value
        self.allowed = allowed
        super().__init__(f"{what} = {value:.6g} is outside the allowed range {allowed}")


class ControllerNotReset(ServoError):
    """`step` was called before `reset` gave the controller its starting setpoint."""


class TaskInvariantError(ServoError):
    """The task state machine reached a state without the data it needs: a bug, reported loudly."""
