"""The suture-ready score of one trial (docs/scoring.md#suture-ready): six checks, all of which must hold.

A held needle is not enough for a surgeon: it must be held where the plan meant, the jaws square to
the needle's plane and the tip on the planned side, and the task must know it (its own vision check)
without anything having gone wrong. `suture_ready` decides this from the numbers the scorer measured
(`experiments.trial.scorer`); it reads nothing itself, so it is tested on synthetic values.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from sim_bridge.grasp_eval import GraspPlacement


@dataclass(frozen=True)
class SutureReadyChecks:
    """The six criteria, each True when it holds (the record's ``suture_ready_checks``)."""

    held_through_lift: bool  # the hold monitor: released by the assistant, held by friction through VERIFY
    at_planned_fraction: bool  # |arc fraction at the end of the lift - the plan's s| <= the tolerance
    jaw_perpendicular: bool  # the jaws within the tolerance of perpendicular to the needle plane, end of lift
    tip_on_planned_side: bool  # the needle's tip on the side of the jaws the plan put it (its flip branch)
    vision_check_passed: bool  # the task's own VERIFY (the needle seen to follow the lift) passed
    no_exception: bool  # nothing raised in the loop

    @property
    def all_hold(self) -> bool:
        return all(dataclasses.astuple(self))

    def failed(self) -> tuple[str, ...]:
        """The names of the checks that do not hold, in field order."""
        return tuple(f.name for f in dataclasses.fields(self) if not getattr(self, f.name))


@dataclass(frozen=True)
class SutureReadyMeasures:
    """The values the checks were decided on (the record's ``suture_ready_measures``); None where the
    trial never got there (no plan at CLOSE, or no end of the lift)."""

    planned_fraction: float | None  # the grasp plan's s, on the estimated needle [-]
    fraction_at_lift_end: float | None  # the true arc fraction from the tip between the jaws [-]
    fraction_error: float | None  # fraction_at_lift_end - planned_fraction [-]
    jaw_plane_angle_deg: float | None  # between the jaw axis and the true needle plane, 90 = perpendicular
    jaw_off_perpendicular_deg: float | None  # 90 - jaw_plane_angle_deg: angle of the jaw axis from the normal
    tip_side_planned: int | None  # +1 / -1: the tip along +x_tip / -x_tip (`sim_bridge.grasp_eval.tip_side`)
    tip_side_at_lift_end: int | None  # the same, measured on the true needle


@dataclass(frozen=True)
class SutureReady:
    """The verdict: `ready` is True exactly when every check holds."""

    ready: bool
    checks: SutureReadyChecks
    measures: SutureReadyMeasures


def suture_ready(held: bool, at_lift_end: GraspPlacement | None, planned_fraction: float | None,
                 tip_side_planned: int | None, vision_check_passed: bool, error: str | None,
                 fraction_tolerance: float, perpendicular_tolerance_deg: float) -> SutureReady:
    """The six checks of docs/scoring.md from what was measured.

    `at_lift_end`: the true placement as VERIFY ended (None if it never did); `planned_fraction` and
    `tip_side_planned`: of the plan the jaws closed on (None without one); `error`: the episode's
    exception text, if any. A check whose input is missing does not hold.
    """
    s_true = None if at_lift_end is None else at_lift_end.arc_fraction_from_tip
    angle = None if at_lift_end is None else at_lift_end.jaw_plane_angle_deg
    off = None if angle is None else 90.0 - angle
    side = None if at_lift_end is None else at_lift_end.tip_side
    fraction_error = None if s_true is None or planned_fraction is None else s_true - planned_fraction
    checks = SutureReadyChecks(
        held_through_lift=bool(held),
        at_planned_fraction=fraction_error is not None and abs(fraction_error) <= fraction_tolerance,
        jaw_perpendicular=off is not None and off <= perpendicular_tolerance_deg,
        tip_on_planned_side=side is not None and tip_side_planned is not None and side == tip_side_planned,
        vision_check_passed=bool(vision_check_passed),
        no_exception=error is None,
    )
    measures = SutureReadyMeasures(planned_fraction, s_true, fraction_error, angle, off, tip_side_planned, side)
    return SutureReady(checks.all_hold, checks, measures)
