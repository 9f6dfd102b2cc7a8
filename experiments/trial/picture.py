"""A trial's picture (``trial_XXX.png``): the left view at the grasp, the true tip and needle, the
estimate's error against the truth, and the task's states; with tool feedback, a third column: the tool
tip's error through the corrected chain against the uncorrected one (the true lumped error), over time."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from experiments.trial.observers import TrialTrace
from experiments.trial.record import TrialRecord
from experiments.trial.scorer import EstimateError
from experiments.trial.tool_log import CorrectionSample
from servo.task import TaskState


def fmt(x: float | None) -> str:
    """A measured number for humans: 2 decimals, or 'n/a' when the trial did not produce it."""
    return "n/a" if x is None else f"{x:.2f}"


def plot_trial(path: Path, record: TrialRecord, trace: TrialTrace, errors: Sequence[EstimateError],
               tool: Sequence[CorrectionSample] = ()) -> None:
    """Draw the 2x2 picture of one trial to `path` (PNG); 2x3 with tool feedback's samples `tool`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3 if tool else 2, figsize=(19 if tool else 13, 9))
    if tool:
        _plot_tool(axes[0, 2], axes[1, 2], tool, record)
    ax = axes[0, 0]
    img = trace.grasp_frame if trace.grasp_frame is not None else trace.last_frame
    if img is not None:
        ax.imshow(img)
    ax.set_title(f"left endoscope view {'at the grasp (CLOSE)' if trace.grasp_frame is not None else '(last frame)'}")
    ax.axis("off")

    ax = axes[0, 1]
    t = np.array(trace.t)
    if len(t):
        tip_ws, needle_ws = np.array(trace.tip_ws), np.array(trace.needle_ws)
        for k, name in enumerate("xyz"):
            ax.plot(t, tip_ws[:, k] * 1e3, c=f"C{k}", label=f"tip {name} (true)")
            ax.plot(t, needle_ws[:, k] * 1e3, c=f"C{k}", ls="--", label=f"needle centre {name} (true)")
    ax.set(xlabel="sim time [s]", ylabel="ws position [mm]", title="tool tip and needle (ground truth)")
    ax.legend(fontsize=7, ncol=2)

    ax = axes[1, 0]
    if errors:
        te = np.array([e.t for e in errors])
        ax.plot(te, [e.position_mm for e in errors], label="centre error [mm]")
        ax.plot(te, [e.normal_deg for e in errors], label="normal error [deg]")
        ax.plot(te, [e.in_plane_deg for e in errors], label="about the normal [deg]")
        still = np.array([e.still for e in errors])
        if still.any():
            ax.fill_between(te, 0, 1, where=still, transform=ax.get_xaxis_transform(), alpha=0.15, color="g",
                            label="still flag")
    ax.set(xlabel="sim time [s]", ylabel="error", title="needle estimate vs ground truth (rc frame)")
    ax.legend(fontsize=8)

    ax = axes[1, 1]
    tr = record.transitions
    states = [s.value for s in TaskState]
    for k, (t0, _src, dst, _r) in enumerate(tr):
        t1 = tr[k + 1][0] if k + 1 < len(tr) else record.sim_time_s
        y = states.index(dst)
        ax.broken_barh([(t0, max(t1 - t0, 0.02))], (y - 0.4, 0.8), color=f"C{y % 10}")
    ax.set_yticks(range(len(states)), states)
    outcome = record.outcome.value
    ax.set(xlabel="sim time [s]", title=f"task states; outcome: {outcome} ({record.end_reason[:60]})")
    fig.suptitle(f"trial {record.trial}: {outcome}, controller {record.controller}, "
                 f"task time {fmt(record.task_time_s)} s, tip error {fmt(record.tip_error_mm)} mm")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_tool(ax_mm: Any, ax_deg: Any, tool: Sequence[CorrectionSample], record: TrialRecord) -> None:
    """The tip's position and orientation error, through the corrected and the nominal chain (ground truth)."""
    t = np.array([x.t for x in tool])
    ax_mm.plot(t, [x.cal_corrected_mm for x in tool], c="C0", label="corrected (calibration's camera frame)")
    ax_mm.plot(t, [x.cal_nominal_mm for x in tool], c="C0", ls="--", label="uncorrected (calibration's frame)")
    ax_mm.plot(t, [x.corrected_mm for x in tool], c="C1", lw=0.8, label="corrected (true camera frame)")
    ax_mm.plot(t, [x.nominal_mm for x in tool], c="C1", ls="--", lw=0.8, label="uncorrected (true camera frame)")
    ax_deg.plot(t, [x.corrected_deg for x in tool], c="C2", label="corrected")
    ax_deg.plot(t, [x.nominal_deg for x in tool], c="C2", ls="--", label="uncorrected")
    close = next((tr[0] for tr in record.transitions if tr[2] == TaskState.CLOSE.value), None)
    for ax in (ax_mm, ax_deg):
        if close is not None:
            ax.axvline(close, c="gray", ls=":", label="jaws start closing")
        ax.legend(fontsize=7)
    ax_mm.set(xlabel="sim time [s]", ylabel="tool-tip position error [mm]",
              title="tool feedback: the tip through the chain vs the true tip")
    ax_deg.set(xlabel="sim time [s]", ylabel="tool-tip orientation error [deg]",
               title="tool feedback: the tip's orientation vs the true one")
