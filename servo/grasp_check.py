"""VERIFY's measure of the lift (`servo.task`): how far the needle rose with the tool, in /ws, between the
measured estimates before and after the lift."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from estimation.state import NeedleEstimate
from servo.errors import TaskInvariantError


def needle_rise_ws(before: NeedleEstimate, after: NeedleEstimate, T_rc_ee: NDArray[np.float64],
                   T_rc_ws: NDArray[np.float64],
                   marker_points_needle: NDArray[np.float64] | None) -> tuple[NDArray[np.float64], str]:
    """The needle's displacement in ws [m] between two estimates, and what measured it: the mean over the
    markers seen in both images in both estimates (`marker_points_needle` (3, 3) [m], the markers in the
    needle frame in `MarkerId` order), else the centre's, which drifts when the jaws hide a marker (the pose
    then turns freely about the line through the two markers still seen, and the centre is off that line)."""
    if before.T_ee_needle is None or after.T_ee_needle is None:
        raise TaskInvariantError("internal: the task expected a needle pose before and after the lift")
    Tb, Ta = T_rc_ee @ before.T_ee_needle, T_rc_ee @ after.T_ee_needle
    seen = []
    if marker_points_needle is not None:
        both_b = {o.marker for o in before.observations if o.in_both}
        seen = sorted(o.marker for o in after.observations if o.in_both and o.marker in both_b)
    if seen:
        m = np.c_[marker_points_needle[seen], np.ones(len(seen))].T  # (4, k) homogeneous
        d_rc = ((Ta @ m)[:3] - (Tb @ m)[:3]).mean(axis=1)
        measure = "markers " + ", ".join(k.name for k in seen)
    else:
        d_rc = Ta[:3, 3] - Tb[:3, 3]
        measure = "centre"
    return T_rc_ws[:3, :3].T @ d_rc, measure
