"""The `reality_gap:` section of a sim config: how the TRUE robot differs from the nominal model
(docs/reality-gap.md, "Presets"). Split from `sim_bridge.config`; the model itself is `sim_bridge.gap_model`.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from planner.schema import Float, Int, config_dataclass
from sim_bridge.config_types import NonNegative

Joint6 = tuple[Float, Float, Float, Float, Float, Float]  # [rad, rad, m, rad, rad, rad] in the joint order
NonNegative6 = tuple[NonNegative, NonNegative, NonNegative, NonNegative, NonNegative, NonNegative]
ZERO6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@config_dataclass
class RealityGap:
    """How the TRUE robot differs from the nominal model (docs/reality-gap.md, "Presets"). Zero gap: every
    key 0, scale 1.

    The static map (every preset): ``q_true = q_link + joint_offsets`` (insertion: ``insertion_scale *
    q_link + offset``). The non-rigid parts (all 0 by default, so a file without them behaves as before):
    the servo stops short of the command (`servo_stop_short`), the link lags the motor through a dead band
    (`backlash`), the wrist deflects under the grip (`grip_deflection`), the shaft sags (`shaft_sag_m`),
    and joints 1-3 get per-episode random offsets (`random_offsets`, the SRC's hidden error).
    """

    joint_offsets: Joint6  # [rad, rad, m, rad, rad, rad]
    insertion_scale: Annotated[Float, Field(ge=0.5, le=1.5)]  # [-]
    # Full width of each joint's dead band between motor and link [rad, m]: the link lags the motor by half
    # of it, on the side the motor last moved from (a play operator: hysteresis that reverses with motion).
    backlash: NonNegative6 = ZERO6
    # The largest amount the joint servo stops short of its set-point [rad, m] (friction, stiction): a
    # dead band between command and motor whose half width is drawn in [0, max] from the episode's seed,
    # again at each reversal of the commanded direction. `measured_js` reads the motor side.
    servo_stop_short: NonNegative6 = ZERO6
    # TRUE joint deflection when the jaws squeeze at their full torque (cable stretch) [rad, m]; it
    # scales with the jaw servo's closing torque over its limit.
    grip_deflection: Joint6 = ZERO6
    # The tool tip sags along gravity (across the shaft) by this much at `shaft_sag_insertion_m`, with the
    # square of the insertion (docs/reality-gap.md feasibility study); applied as a pivot of joints 1-2.
    shaft_sag_m: Float = Field(0.0, ge=0.0, le=0.01)  # [m]
    shaft_sag_insertion_m: Float = Field(0.15, gt=0.0, le=0.3)  # [m]
    # Per-episode offsets on joints 1-3, uniform in +-these [rad, rad, m], drawn from (seed, episode seed)
    # as the surgical_robotics_challenge's joint_errors_model draws them; on top of `joint_offsets`.
    random_offsets: tuple[NonNegative, NonNegative, NonNegative] = (0.0, 0.0, 0.0)  # [rad, rad, m]
    seed: Int = Field(0, ge=0)  # the gap's own random stream (stop-short, random offsets)

    @property
    def is_rigid(self) -> bool:
        """Only the static joint map (offsets and the insertion scale): today's `JointGap`, no state."""
        return (all(b == 0.0 for b in self.backlash) and all(s == 0.0 for s in self.servo_stop_short)
                and all(g == 0.0 for g in self.grip_deflection) and self.shaft_sag_m == 0.0
                and all(r == 0.0 for r in self.random_offsets))

    @property
    def is_zero(self) -> bool:
        return all(o == 0.0 for o in self.joint_offsets) and self.insertion_scale == 1.0 and self.is_rigid
