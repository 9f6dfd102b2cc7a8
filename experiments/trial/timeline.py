"""A trial's timeline: figures derived from the task's transitions alone (no ground truth)."""

from __future__ import annotations

# One transition of `servo.task.PickupTask` as a record stores it: (t [s], source, target, reason).
TransitionRow = tuple[float, str, str, str]


def state_durations(transitions: list[TransitionRow], t_end: float) -> dict[str, float]:
    """Time spent in each state [s] from the transition list (t, source, target, reason)."""
    out: dict[str, float] = {}
    for k, (t, _src, dst, _reason) in enumerate(transitions):
        t_next = transitions[k + 1][0] if k + 1 < len(transitions) else t_end
        out[dst] = out.get(dst, 0.0) + (t_next - t)
    return out


def task_time(transitions: list[TransitionRow]) -> float | None:
    """From the end of the last FOLLOW to the verified grasp (VERIFY -> RETURN) [s], None if never verified."""
    t_verified = next((t for t, s, d, _ in transitions if s == "verify" and d == "return"), None)
    if t_verified is None:
        return None
    ends = [t for t, s, _d, _ in transitions if s == "follow" and t <= t_verified]
    return t_verified - ends[-1] if ends else None
