"""The flip gate (estimation.flips): a reversed needle is gated and counted, a persistent one believed."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from estimation.camera import StereoRig
from estimation.config import EstimationConfig
from estimation.flips import FlipGate, FlipVerdict, orientation_known, reversal
from estimation.needle import NeedleModel
from estimation.pipeline import NeedlePipeline
from estimation.state import TrackStatus
from estimation.synthetic import project_detections
from planner import frames
from tests.estimation.helpers import facing_pose

DT = 0.04  # 25 Hz
TIGHT = np.eye(3) * 0.01  # rotation covariance of a tracked needle [rad^2]: 0.1 rad (6 deg) 1 sigma


def test_reversal_is_a_normal_or_a_tail_tip_direction_beyond_90_deg() -> None:
    R = frames.so3_exp(np.array([0.3, -0.2, 0.1]))
    assert reversal(R, R @ frames.rot_x(np.radians(80.0))) is None  # a big tilt, but no reversal
    assert reversal(R, R @ frames.rot_x(np.radians(100.0))) == "normal"
    assert reversal(R, R @ frames.rot_y(np.pi)) == "normal"  # tail / tip swapped: the arc turned over
    assert reversal(R, R @ frames.rot_z(np.radians(100.0))) == "direction"  # in-plane, tail -> tip reversed
    assert orientation_known(TIGHT)
    assert not orientation_known(np.eye(3) * 0.3)  # 3 x 0.55 rad > 90 deg: the prediction cannot tell


def test_gate_counts_consecutive_reversals_and_believes_the_nth() -> None:
    T = frames.transform(frames.rot_x(np.pi), np.array([0.0, 0.0, 0.12]))
    flipped = T @ frames.transform(frames.rot_y(np.pi), np.zeros(3))
    gate = FlipGate(True, 3)
    assert [gate.check(T, TIGHT, flipped) for _ in range(2)] == [FlipVerdict.GATED] * 2
    assert gate.check(T, TIGHT, T) is FlipVerdict.SAME  # agreeing evidence ends the run
    assert [gate.check(T, TIGHT, flipped) for _ in range(3)] == [FlipVerdict.GATED] * 2 + [FlipVerdict.ACCEPTED]
    assert gate.check(T, np.eye(3), flipped) is FlipVerdict.SAME  # an uninformed prediction does not judge
    assert FlipGate(False, 3).check(T, TIGHT, flipped) is FlipVerdict.SAME  # off: today's behaviour


def _run(rig: StereoRig, model: NeedleModel, config: EstimationConfig, flipped_frames: int, gate: bool):
    """30 frames of a still needle, then the needle turned over (normal and tail -> tip reversed) for
    `flipped_frames` frames, then the original needle again for 20 frames. Returns the pipeline, the two
    poses and the estimates."""
    rng = np.random.default_rng(11)
    T = facing_pose(rng)
    T[:3, :3] = frames.so3_exp(np.array([0.5, 0.0, 0.0])) @ T[:3, :3]  # tilted 30 deg: no mirror ambiguity
    T_flip = T @ frames.transform(frames.rot_y(np.pi), np.zeros(3))
    cfg = dataclasses.replace(config, filter=dataclasses.replace(config.filter, flip_gate=gate))
    pipe = NeedlePipeline(rig, model, cfg)
    ests = []
    for k in range(30 + flipped_frames + 20):
        pose = T_flip if 30 <= k < 30 + flipped_frames else T
        ests.append(pipe.process_detections(*project_detections(rig, model, pose, rng=rng), k * DT))
    return pipe, T, T_flip, ests


def _normal_error_deg(est, T) -> float:
    return float(np.degrees(frames.angle_between(est.T_ee_needle[:3, 2], T[:3, 2])))


def test_a_short_reversal_is_gated_counted_and_never_output(rig: StereoRig, model: NeedleModel,
                                                            config: EstimationConfig) -> None:
    """The reversed needle's markers leave the gates: the track coasts, goes LOST after 0.5 s, and the
    full-image re-initialisations on the reversed triple are gated (the LOST track's prediction still
    knows the orientation); the original needle is picked up again, unflipped."""
    N = config.filter.flip_persistence_frames
    n_flip = 12 + N - 2  # LOST after 12 coasting frames, then N - 2 gated re-initialisations: not persistent
    _pipe, T, _, ests = _run(rig, model, config, n_flip, gate=True)
    c = ests[-1].counters
    assert c.flips_gated == N - 2
    assert c.flips_accepted == 0
    for e in ests:
        if e.T_ee_needle is not None:
            assert _normal_error_deg(e, T) < 10.0  # no output ever jumped to the reversed needle
    assert ests[-1].status is TrackStatus.TRACKING


def test_without_the_gate_the_reversal_is_taken_at_once(rig: StereoRig, model: NeedleModel,
                                                        config: EstimationConfig) -> None:
    """Today's behaviour (flip_gate false): the first re-initialisation takes the reversed needle."""
    N = config.filter.flip_persistence_frames
    _, _T, T_flip, ests = _run(rig, model, config, 12 + N - 2, gate=False)
    assert ests[-1].counters.flips_gated == 0
    assert any(e.T_ee_needle is not None and _normal_error_deg(e, T_flip) < 10.0 for e in ests)


def test_a_persistent_reversal_is_believed(rig: StereoRig, model: NeedleModel, config: EstimationConfig) -> None:
    """Seen in N frames in a row, the reversed needle re-initialises the filter (flips_accepted)."""
    N = config.filter.flip_persistence_frames
    n_flip = 12 + N + 5
    _pipe, T, T_flip, ests = _run(rig, model, config, n_flip, gate=True)
    c = ests[30 + n_flip - 1].counters
    assert c.flips_gated == N - 1
    assert c.flips_accepted == 1
    # The original needle coming back is a reversal of the new track in its turn: gated, then believed.
    assert ests[-1].counters.flips_accepted == 2
    assert _normal_error_deg(ests[-1], T) < 5.0
    k_accept = 30 + 12 + N - 1  # the N-th re-initialisation on the reversed needle
    assert ests[k_accept].status is TrackStatus.TRACKING
    assert _normal_error_deg(ests[k_accept], T_flip) < 5.0
    assert all(e.T_ee_needle is None for e in ests[30 + 12:k_accept])  # LOST while gated: no pose, no jump


@pytest.mark.parametrize("n", [0])
def test_gate_off_changes_nothing(rig: StereoRig, model: NeedleModel, config: EstimationConfig, n: int) -> None:
    """On a sequence with no reversal the gate, on or off, gives the same estimates."""
    a = _run(rig, model, config, n, gate=True)[3]
    b = _run(rig, model, config, n, gate=False)[3]
    for ea, eb in zip(a, b, strict=True):
        np.testing.assert_array_equal(ea.T_ee_needle, eb.T_ee_needle)
