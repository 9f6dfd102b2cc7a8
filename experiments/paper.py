"""The paper's numbers and its grasp path: one reader of ``configs/paper_reference.yaml`` for every job.

D'Ettorre et al., ISMR 2018, on a real dVRK. `load_paper_reference` gives the whole file (reports print
ours beside it); `Table1` is its path-planning table in SI units; `grasp_path_poses` is the paper's
three-step path target (pre-grasp backed off along the tool's approach axis, then the grasp), shared by
the simulator-free dry run and the simulated Table I job.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from planner.frames import transform

Array = NDArray[np.float64]

PAPER_REFERENCE = Path(__file__).resolve().parent.parent / "configs" / "paper_reference.yaml"


def load_paper_reference(path: Path = PAPER_REFERENCE) -> dict[str, Any]:
    """The paper's numbers (``configs/paper_reference.yaml``) as a dict (units as in the file)."""
    doc = yaml.safe_load(Path(path).read_text())
    return doc if isinstance(doc, dict) else {}


@dataclass(frozen=True)
class Table1:
    """The paper's Table I [m] (/rc frame): ideal and reached positions (15, 3), errors (15,)."""

    ideal: Array
    reached: Array
    error: Array
    mean_error: float

    @classmethod
    def load(cls, path: Path = PAPER_REFERENCE) -> Table1:
        t = load_paper_reference(path)["table1"]
        return cls(np.array(t["ideal_position_mm"], dtype=float) / 1e3,
                   np.array(t["reached_position_mm"], dtype=float) / 1e3,
                   np.array(t["error_mm"], dtype=float) / 1e3, float(t["mean_error_mm"]) / 1e3)


def grasp_path_poses(R_rc_tip: Array, p_goal_rc: Array, pregrasp_backoff_m: float) -> tuple[Array, Array]:
    """(T_rc_pregrasp, T_rc_grasp) for a tip position `p_goal_rc` [m] with orientation `R_rc_tip`: the
    pre-grasp is backed off along the tool's approach axis (tip z) by `pregrasp_backoff_m` [m]."""
    return (transform(R_rc_tip, p_goal_rc - pregrasp_backoff_m * R_rc_tip[:, 2]), transform(R_rc_tip, p_goal_rc))
