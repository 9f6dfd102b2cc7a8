"""The ``tool_feedback_frame_640x480`` bench item (experiments/bench/tool_feedback.py) on a few MuJoCo frames:
it runs `ToolFeedback.on_frame` per frame of a moving tool, uses the bands it sees, and times every frame
(~5 s: the world, 8 stereo renders)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco

import numpy as np
import pytest

from experiments.bench.item import time_item
from experiments.bench.tool_feedback import tool_feedback_item, tool_sequence

N_FRAMES = 8


@pytest.fixture(scope="module")
def timed():
    item = tool_feedback_item(N_FRAMES)
    samples = time_item(item, repeats=100, warmup=10)  # capped at the sequence's frames, no warm-up
    return item, samples


def test_the_sequence_is_rendered_once_with_a_moving_tool() -> None:
    seq = tool_sequence(N_FRAMES)
    assert tool_sequence(N_FRAMES) is seq  # cached: rendering is not part of the timed calls
    assert len(seq.frames) == len(seq.histories) == N_FRAMES
    t = np.array([f.t for f in seq.frames])
    assert np.all(np.diff(t) > 0.0)
    assert seq.frames[0].left.shape == (480, 640, 3)
    q_first, q_last = seq.histories[0].at(t[0]), seq.histories[-1].at(t[-1])
    assert np.abs(q_last - q_first).max() > 0.05  # the arm moved between the first and the last frame [rad]


def test_every_frame_is_timed_and_uses_the_bands(timed) -> None:
    item, samples = timed
    assert samples.shape == (N_FRAMES,)
    assert np.all(np.isfinite(samples))
    assert np.all(samples > 0.0)
    counts = np.array(item.counts)
    assert counts.size == N_FRAMES
    assert np.all(counts >= 0)  # no correction refused as implausible
    assert np.count_nonzero(counts > 0) >= 0.75 * N_FRAMES  # the bands seen and used on most frames
    assert counts.max() <= 3  # three bands


def test_the_extras_count_what_the_filter_did(timed) -> None:
    item, samples = timed
    extra = item.extra(samples)
    assert extra["frames"] == N_FRAMES
    assert sum(extra["statuses"].values()) == N_FRAMES
    assert extra["frames_updated"] == extra["statuses"].get("updated", 0) >= 0.75 * N_FRAMES
    assert extra["filter_counters"]["frames"] == N_FRAMES
    assert extra["filter_counters"]["features_used"] == sum(item.counts)
    # The dVRK gap of sim_bench_dvrk_tool.yaml is ~3 mm at the tool: the filter has found a real correction.
    assert extra["final_correction_at_pivot_mm"] > 0.5
