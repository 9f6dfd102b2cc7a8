"""The wire's two ends as image residuals: what fixes the needle's rotation about its normal without
markers (``features: wire``, docs/estimation.md "Markerless").

A circle's arc is invariant under a rotation about its normal, so the centre-line samples of
`estimation.wire.WireObservations` (measured across the wire) say nothing about it; only where the wire
stops does. `WireEnds` measures, in each image, where the wire's score along the predicted arc (carried
on past the end, along the circle) last exceeds `wire.RUN_THRESHOLD` going outward, and its residual is
that crossing's offset along the projected arc tangent [px] from the predicted end: the centre-line end
plus the capsule cap (the wire's radius: MuJoCo's wire is capsules, the synthetic one a round-capped
polyline). An end with no wire inside, or wire all the way out (a tool, or the far end out of the
window), is dropped (zero residual and Jacobian). Its rows use the same conventions as
`WireObservations`: ``evaluate`` gives (n_points, 2) scaled, Huber-weighted residuals and their (2 n, 6)
Jacobian; `freeze` measures once and holds the measured ends as point-to-line constraints.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from estimation.camera import StereoRig
from estimation.config import WireConfig
from estimation.needle import NeedleModel
from estimation.wire import RUN_THRESHOLD, WireEvidence, WireObservations, _to_raw

# One end's crossing is located to ~0.5 px on the renders (a 0.5-threshold edge of the 3x3-blurred score,
# the cap's shading): 1 px per end is its noise, with Huber beyond 2 sigma (a jaw over the end).
END_SIGMA_PX = 1.0
END_HUBER_K = 2.0
# The profile along the arc: +- 16 steps of 0.5 px (8 px) around the predicted end, each the max of the
# score at 3 offsets across the arc (-1.5, 0, +1.5 px) so that a prediction a pixel off the wire still finds
# it. The profile is the straight tangent, not the projected arc: at +- 8 px it stays within 0.4 px of the
# arc (8^2 / (2 x 70 px of radius at 120 mm)); +- 16 px (1.6 px off) let a lagging prediction of a moving
# needle read the tangent leaving the curved wire as its end (8-10 deg about the normal, synthetic).
END_STEPS = 16
END_STEP_PX = 0.5
END_ACROSS_PX = (-1.5, 0.0, 1.5)


class WireEnds(WireObservations):
    """The tail and tip ends of the wire in both images (module docstring): 2 rows, (left tail, left tip)
    and (right tail, right tip), as `WireObservations` stacks its samples."""

    def __init__(self, rig: StereoRig, model: NeedleModel, evidence: tuple[WireEvidence, WireEvidence],
                 config: WireConfig, pixel_sigma: float) -> None:
        super().__init__(rig, model, evidence, config, pixel_sigma, bands=False)
        a0, a1 = model.end_angles
        cap = 0.5 * model.wire_diameter / model.radius  # the cap beyond the centre-line end [rad]
        self.theta = np.array([a0 - cap, a1 + cap])
        self._outward = np.array([-1.0, 1.0, -1.0, 1.0])  # +theta is toward the tip
        t = self.theta
        self.Q = model.points_at(t)
        self.D = np.stack([-np.sin(t), np.cos(t), np.zeros_like(t)], axis=1)
        self.scale = pixel_sigma / END_SIGMA_PX
        self.radius = model.radius
        m = self.n_points
        self._f = np.vstack([np.repeat(self._f[:1], m, axis=0), np.repeat(self._f[-1:], m, axis=0)])

    def predict(self, R: NDArray[np.float64], c: NDArray[np.float64],
                normals: NDArray[np.float64] | None = None) -> tuple[NDArray[np.float64], ...]:
        """As `WireObservations.predict`, but the returned directions (and the Jacobian's) are the unit
        image tangents (toward the tip), not the normals."""
        uv, nrm, width_px, good, _ = super().predict(R, c)
        tan = np.stack([nrm[:, 1], -nrm[:, 0]], axis=1) if normals is None else normals
        _, _, _, _, J = super().predict(R, c, tan)
        return uv, tan, width_px, good, J

    def _profile(self, uv: NDArray[np.float64], nrm: NDArray[np.float64],
                 width_px: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Offset [px] along the tangent `nrm` (here: the image tangents) of each end's last wire pixel, and
        whether it was found: the profile runs from inside the wire (s < 0, outward positive) to beyond it."""
        del width_px
        s = np.arange(-END_STEPS, END_STEPS + 1, dtype=np.float64) * END_STEP_PX
        out = self._outward[:, None]
        across = np.stack([nrm[:, 1], -nrm[:, 0]], axis=1)  # any unit normal to the tangent
        P = np.zeros((uv.shape[0], s.size))
        m = self.n_points
        for a in END_ACROSS_PX:
            pts = uv[:, None, :] + (out * s[None, :])[:, :, None] * nrm[:, None, :] + a * across[:, None, :]
            left, right = self.rig.left, self.rig.right
            v = np.empty_like(P)
            v[:m] = self.evidence[0].sample(_to_raw(left, pts[:m]) if self._distorted[0] else pts[:m])
            v[m:] = self.evidence[1].sample(_to_raw(right, pts[m:]) if self._distorted[1] else pts[m:])
            P = np.maximum(P, v)
        B = P > RUN_THRESHOLD
        off = np.zeros(uv.shape[0])
        ok = np.zeros(uv.shape[0], dtype=bool)
        for i in range(uv.shape[0]):
            inside = np.flatnonzero(B[i, : END_STEPS + 1])  # wire at or before the predicted end
            if inside.size == 0:
                continue
            k = int(inside[-1])
            while k + 1 < s.size and B[i, k + 1]:
                k += 1
            if k + 1 >= s.size:  # wire all the way out: not the end
                continue
            p0, p1 = float(P[i, k]), float(P[i, k + 1])
            frac = (p0 - RUN_THRESHOLD) / max(p0 - p1, 1e-6)
            off[i] = float(self._outward[i]) * (s[k] + frac * END_STEP_PX)
            ok[i] = True
        return off, ok

    def evaluate(self, R: NDArray[np.float64], c: NDArray[np.float64]) -> tuple[NDArray[np.float64],
                                                                                 NDArray[np.float64]]:
        res, ok, J = self.measure(R, c)
        self.last_used = int(ok.sum())
        a = np.abs(res) / END_SIGMA_PX
        w = np.where(a > END_HUBER_K, np.sqrt(END_HUBER_K / np.maximum(a, END_HUBER_K)), 1.0) * self.scale
        return (res * w).reshape(-1, 2), J * w[:, None]
