"""Exceptions of `sim_bridge`: one root, and a subclass for each thing that can go wrong.

Every error names what was wrong (the config key, joint, or resource), the offending value and what is
allowed, so a caller can log it without re-deriving the context. A bad sim config value is the project's
one `planner.errors.ConfigError`.
"""

from __future__ import annotations

from planner.errors import ConfigError, NeedlePickupError


class SimBridgeError(NeedlePickupError):
    """Root of every error raised by `sim_bridge`."""


class CameraCannotSeeNeedle(SimBridgeError, ConfigError):
    """The configured stereo endoscope does not have the whole needle in view (checked at construction)."""


class InvalidCommand(SimBridgeError, ValueError):
    """A command has the wrong shape, is not numeric, or contains NaN/inf. Nothing was sent."""


class JointLimitViolation(InvalidCommand):
    """A commanded joint value lies outside that joint's range. Nothing was sent (never clamped).

    Attributes:
        joint: the joint's name, e.g. ``insertion``.
        value: the commanded value [rad or m].
        lower, upper: the allowed range [rad or m].
    """

    def __init__(self, joint: str, value: float, lower: float, upper: float) -> None:
        self.joint = joint
        self.value = value
        self.lower = lower
        self.upper = upper
        super().__init__(f"command for joint {joint!r} = {value:.6g} is outside its limits [{lower:.6g}, {upper:.6g}]")


class CommandOutsideRules(InvalidCommand):
    """A command breaks a command rule other than a joint's range (`planner.command_rules`: ``rcm_cone``,
    ``workspace``). Nothing was sent (never clamped).

    Attributes: rule; quantity (e.g. ``tool tip z in /rc [m]``); value; lower, upper: the allowed range.
    """

    def __init__(self, rule: str, quantity: str, value: float, lower: float, upper: float) -> None:
        self.rule = rule
        self.quantity = quantity
        self.value = value
        self.lower = lower
        self.upper = upper
        super().__init__(f"command breaks rule {rule!r}: {quantity} = {value:.6g}, allowed [{lower:.6g}, {upper:.6g}]")


class RenderError(SimBridgeError, RuntimeError):
    """Offscreen rendering could not start (no usable OpenGL/EGL context) or the renderer is closed."""


class SimStateError(SimBridgeError, RuntimeError):
    """An operation is not allowed in the simulator's current state (e.g. releasing twice, world closed)."""


class InvalidEnvArgument(SimBridgeError, ValueError):
    """A `PsmNeedleEnv` argument is outside what the bench supports.

    Attributes:
        name: the argument, e.g. ``camera_names``.
        value: the offending value.
        allowed: what is allowed.
    """

    def __init__(self, name: str, value: object, allowed: str) -> None:
        self.name = name
        self.value = value
        self.allowed = allowed
        super().__init__(f"PsmNeedleEnv argument {name!r} = {value!r}: expected {allowed}")
