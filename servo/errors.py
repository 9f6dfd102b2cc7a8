"""Exceptions of the servo: one root, and a subclass for each thing that can go wrong."""

from __future__ import annotations

from typing import TypeVar

from planner.errors import NeedlePickupError

_T = TypeVar("_T")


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


class UnsupportedSolverVersion(ServoError):
    """The installed QP solver is a version the MPC's fast path was not checked on (servo/qp.py).

    The fast path calls the solver's compiled core directly; another version may change it silently, so
    the controller refuses to start rather than solve differently.
    """

    def __init__(self, package: str, installed: str, supported: tuple[str, ...]) -> None:
        self.package = package
        self.installed = installed
        self.supported = supported
        super().__init__(f"{package} {installed} is installed; the MPC supports {package} "
                         f"{' or '.join(supported)} only (pyproject.toml pins it). For another version, check "
                         "it with tests/servo/test_mpc_qp.py and add it to servo.qp.OSQP_FAST_PATH_VERSIONS")


class TaskInvariantError(ServoError):
    """The task state machine reached a state without the data it needs: a bug, reported loudly."""


def require(value: _T | None, what: str) -> _T:
    """`value`, or a `TaskInvariantError` (a bug, not bad input) if the state machine lost it."""
    if value is None:
        raise TaskInvariantError(f"internal: the task expected {what} here")
    return value
