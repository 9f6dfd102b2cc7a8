"""The project's one error root, its shared config error, and the planner's own errors.

`NeedlePickupError` is the root of every error any package raises (`PlannerError`, `ServoError`,
`EstimationError`, `SimBridgeError`, `ExperimentError`), so the CLI catches one class. It lives here because
planner is the base of the import graph (docs/architecture.md): every other package may import it.

Every error names what was wrong (the key, joint or rule), the offending value, and what is allowed, so
that a caller can log it or show it without re-deriving the context.
"""

from __future__ import annotations


class NeedlePickupError(Exception):
    """Root of every error raised by this project's packages."""


class PlannerError(NeedlePickupError):
    """Root of every error raised by `planner`."""


class InvalidInput(PlannerError, ValueError):
    """An argument has the wrong shape or type, is not finite, or is not a valid transform."""


class ConfigError(NeedlePickupError, ValueError):
    """A configuration value is missing, of the wrong type, unknown or out of range (any package's config).

    Attributes:
        key_path: dotted path of the offending key, e.g. ``joints[2].lower``.
        value: the offending value (``None`` if missing).
        allowed: a human-readable description of what is allowed.
    """

    def __init__(self, key_path: str, value: object, allowed: str) -> None:
        self.key_path = key_path
        self.value = value
        self.allowed = allowed
        super().__init__(f"config key {key_path!r} = {value!r}: expected {allowed}")


class Unreachable(PlannerError):
    """A target cannot be reached within the PSM's joint limits or its RCM safety rules."""


class JointLimitError(Unreachable):
    """A joint value needed for the target lies outside that joint's range.

    Attributes:
        joint: the joint's name, e.g. ``wrist_pitch``.
        value: the value that was needed [rad or m].
        lower, upper: the allowed range [rad or m].
    """

    def __init__(self, joint: str, value: float, lower: float, upper: float, context: str = "") -> None:
        self.joint = joint
        self.value = value
        self.lower = lower
        self.upper = upper
        where = f" ({context})" if context else ""
        super().__init__(
            f"joint {joint!r} would need {value:.6g}, outside its limits [{lower:.6g}, {upper:.6g}]{where}"
        )


class RCMLimitError(Unreachable):
    """A target breaks a remote-centre-of-motion safety rule.

    Attributes:
        rule: the rule's name, e.g. ``min_insertion`` or ``min_goal_distance_from_rcm``.
        value: the value the target implies [m].
        limit: the rule's bound [m].
    """

    def __init__(self, rule: str, value: float, limit: float, meaning: str) -> None:
        self.rule = rule
        self.value = value
        self.limit = limit
        super().__init__(f"RCM rule {rule!r} broken: {meaning} is {value:.6g} m, must be >= {limit:.6g} m")


class TrajectoryError(PlannerError):
    """The trajectory generator could not produce a trajectory (Ruckig returned an error)."""


class PathOutsideLimits(TrajectoryError):
    """A planned path would break a command rule (planner.command_rules) at one of its samples.

    It is refused before it starts, never clipped in flight (docs/psm.md, "Command rules").

    Attributes:
        path: which path, e.g. ``pregrasp``.
        rule: the rule broken, e.g. ``rcm_cone`` (`planner.command_rules.RULES`).
        quantity: the joint or quantity, e.g. ``insertion`` or ``tool tip z in /rc [m]``.
        value: its value at the sample; lower, upper: the allowed range; limit: the bound it crossed.
        t: the sample's time from the path's start [s]; duration: the path's [s].
    """

    def __init__(self, path: str, rule: str, quantity: str, value: float, lower: float, upper: float,
                 limit: float, t: float, duration: float) -> None:
        self.path = path
        self.rule = rule
        self.quantity = quantity
        self.value = value
        self.lower = lower
        self.upper = upper
        self.limit = limit
        self.t = t
        self.duration = duration
        super().__init__(
            f"{path} path refused before it starts: rule {rule!r} broken at t = {t:.4f} s of {duration:.4f} s: "
            f"{quantity} = {value:.6g}, beyond its limit {limit:.6g} (allowed [{lower:.6g}, {upper:.6g}])")
