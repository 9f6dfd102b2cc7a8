"""The reality gap's state through a trial, for its record (docs/reality-gap.md, "Presets").

A snapshot (`sim_bridge.gap_model.GapState`: command, motor, link, measured and TRUE joints, the backlash
and stop-short states, sag and grip deflection) when the jaws start to close, when VERIFY starts (the
grip is loaded) and at the end, so a tip error can be split into its parts. Ground truth: harness only.
"""

from __future__ import annotations

from typing import Any

from experiments.trial.episode import EpisodeObserver
from servo.task import TaskState
from sim_bridge.sim_arm import SimArm

SNAPSHOT_AT = {TaskState.CLOSE: "at_close", TaskState.VERIFY: "at_verify"}


class GapLog(EpisodeObserver):
    def __init__(self, arm: SimArm) -> None:
        self._arm = arm
        self._snapshots: dict[str, Any] = {}

    def on_transition(self, t: float, source: TaskState, target: TaskState) -> None:
        key = SNAPSHOT_AT.get(target)
        if key is not None and key not in self._snapshots:
            self._snapshots[key] = self._arm.gap_state().to_json()

    def report(self) -> dict[str, Any]:
        """``{at_close, at_verify, at_end}`` (the first two only if the task got there)."""
        return {**self._snapshots, "at_end": self._arm.gap_state().to_json()}
