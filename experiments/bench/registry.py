"""The one registry of ``needle-pickup bench``: every item and comparison, the module that builds it, its sizes.

Items are declared in groups: a group's items share one setup (a simulator world, a rendered sequence)
and are built together just before they are timed, in the order listed here. Names are declared beside
the builders so that targets and ``--only`` are checked before anything is built.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from experiments.bench.estimation import (
    detection_item,
    kf_item,
    perception_items,
    rendered_perception_items,
    triangulation_item,
)
from experiments.bench.grasp import grasp_items
from experiments.bench.item import Item
from experiments.bench.kinematics import kinematics_items
from experiments.bench.servo import control_step_item, controller_comparison, controller_items
from experiments.bench.simulator import simulator_items
from experiments.bench.tool_feedback import tool_feedback_item
from experiments.bench.tracker import tracker_comparison
from experiments.bench.trial import whole_trial
from planner.kinematics import PSM

MIN_INPUTS = 16  # random inputs per item at least, however few the repeats
QUICK_FRAMES, FULL_FRAMES = 25, 100  # rendered 25 Hz frames: 1 s (--quick) or the 4 s sequence
QUICK_RENDERS, FULL_RENDERS = 10, 50  # timed sim stereo renders (~0.1-0.3 s each on llvmpipe)
QUICK_GRASP_CASES, FULL_GRASP_CASES = 20, 400  # random needles of `grasp_plan`
QUICK_MIL_FRAMES = 6  # --quick: MIL's 6 boxes take ~0.3-0.8 s per frame on this machine
QUICK_COMPARE_STEPS, FULL_COMPARE_STEPS = 300, 2500  # 500 Hz ticks of the MPC-vs-DLS comparison (0.6 s, 5 s)


@dataclass(frozen=True, eq=False)
class BenchRun:
    """What every builder may use: the arm model, the seed, the run's sizes and its output folder."""

    psm: PSM
    seed: int
    repeats: int
    quick: bool
    out: Path

    @property
    def n_inputs(self) -> int:
        return max(self.repeats, MIN_INPUTS)

    @property
    def n_frames(self) -> int:
        return QUICK_FRAMES if self.quick else FULL_FRAMES


@dataclass(frozen=True)
class Group:
    """Items built together by `build`, which returns exactly `names`, in that order."""

    names: tuple[str, ...]
    build: Callable[[BenchRun], list[Item]]


@dataclass(frozen=True)
class Report:
    """A block of bench.json that is not an item series (`build` returns the block)."""

    name: str
    build: Callable[[BenchRun], dict[str, Any]]


GROUPS = (
    Group(("fk_numpy", "fk_casadi", "fk_pinocchio", "jacobian_numpy", "jacobian_pinocchio", "analytic_ik", "dls_ik",
           "ruckig_7dof", "ruckig_path_3step"),
          lambda r: kinematics_items(r.psm, r.n_inputs, r.seed)),
    Group(("mpc_step_n10", "mpc_step_n20", "dls_step", "mpc_step_predicted_n10"),
          lambda r: controller_items(r.psm, r.seed)),
    Group(("control_step",), lambda r: [control_step_item(r.psm, r.repeats)]),
    Group(("grasp_plan",), lambda r: grasp_items(r.seed, QUICK_GRASP_CASES if r.quick else FULL_GRASP_CASES)),
    Group(("perception_640x480", "perception_1280x1024"), lambda r: perception_items(r.seed, r.n_frames)),
    Group(("perception_markers_640x480", "perception_markers_wire_640x480", "perception_wire_640x480"),
          lambda r: rendered_perception_items(r.n_frames)),
    Group(("tool_feedback_frame_640x480",), lambda r: [tool_feedback_item(r.n_frames)]),
    Group(("marker_detection_640x480", "triangulation_3pts", "kf_step"),
          lambda r: [detection_item(r.seed, r.n_frames), triangulation_item(r.seed, r.n_inputs),
                     kf_item(r.seed, r.repeats)]),
    Group(("sim_step", "stereo_render_640x480"),
          lambda r: simulator_items(QUICK_RENDERS if r.quick else FULL_RENDERS)),
)
# Side by side on the same inputs: the ``comparisons`` block, run after the item groups.
COMPARISONS = (
    Report("marker_tracker", lambda r: tracker_comparison(r.seed, r.n_frames,
                                                          QUICK_MIL_FRAMES if r.quick else r.n_frames)),
    Report("mpc_vs_dls", lambda r: controller_comparison(r.psm, QUICK_COMPARE_STEPS if r.quick
                                                         else FULL_COMPARE_STEPS)),
)
# Last: one whole trial (n = 1), an entry of ``items`` with its own fields.
WHOLE_TRIAL = Report("whole_trial", lambda r: whole_trial(r.out, r.quick))

# Every item, in the order they are timed.
ITEM_NAMES = (*(name for g in GROUPS for name in g.names), WHOLE_TRIAL.name)
COMPARISON_NAMES = tuple(c.name for c in COMPARISONS)
