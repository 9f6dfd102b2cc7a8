"""The scripted surgical assistant of a trial: presents the needle, moves it about, then holds it still.

Per trial (seeded by ``(seed, trial)``): the assistant carries the needle from the scene's nominal pose to a
random start pose within ``start_position_spread_m`` / ``start_angle_spread_rad`` (the paper's assistant
never hands the needle over in the same place twice), moves it about that pose with a slow random wander
for ``wander_s`` (the paper's "needle moved by the assistant"), then holds it still until the task's
VERIFY state, when it lets go (`release`): the lift then tests the PSM's own grasp.

A hand-off (`grip_felt`, with the task's `grasp_moving`): a hand still moving the needle stops the moment
it feels the PSM's jaws grip it, as a human's does, and holds still until it lets go. The harness gives it
the ground truth's grip (both blades touching the needle): here the ground truth plays the human.

With ``start_offsets_ws_m`` the start pose of trial k is also moved by offsets[k % len] (ws axes): chosen
poses where the servo's limits bind (configs/limits_edge.yaml); empty keeps the random spread alone.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from planner.errors import ConfigError
from planner.frames import so3_exp, transform
from planner.schema import Float, config_dataclass
from sim_bridge.grasper import AssistantGrasper

Array = NDArray[np.float64]

# A chosen start offset along one ws axis [m]: within +-50 mm, about the half-width of the endoscope's view
# at the needle (sim_default.yaml's camera); a needle beyond it would not be seen at all.
StartOffset = Annotated[Float, Field(ge=-0.05, le=0.05)]


@config_dataclass
class AssistantConfig:
    # Time to carry the needle to this trial's start pose [s] (rest to rest); 0 = start at the nominal pose.
    present_s: Float = Field(0.0, ge=0.0, le=10.0)
    # Start pose offsets, uniform per ws axis in [-spread, spread] [m] (z: half of it, the depth the endoscope
    # resolves worst), and a rotation of uniform angle in [0, spread] about a random axis [rad].
    start_position_spread_m: Float = Field(0.0, ge=0.0, le=0.03)
    start_angle_spread_rad: Float = Field(0.0, ge=0.0, le=0.8)
    # Chosen start offsets (x, y, z) along ws axes [m]: trial k starts at the nominal pose + offsets[k % len]
    # (then the random spread above, as without them). Empty: the random spread alone (bit-identical).
    start_offsets_ws_m: list[tuple[StartOffset, StartOffset, StartOffset]] = Field(default_factory=list)
    # Then it moves the needle about that pose (the paper's operator), then holds it still.
    wander_s: Float = Field(2.0, ge=0.0, le=60.0)
    # 3 mm and 3 deg at up to 0.3 Hz: a slow hand, within the estimator's constant-velocity model.
    wander_amplitude_m: Float = Field(0.003, ge=0.0, le=0.03)
    wander_angle_rad: Float = Field(0.05, ge=0.0, le=0.5)
    wander_max_frequency_hz: Float = Field(0.3, ge=0.0, le=5.0)

    def __post_init__(self) -> None:
        if self.start_offsets_ws_m and self.present_s == 0.0:  # with no presentation the needle never moves there
            raise ConfigError("start_offsets_ws_m", self.start_offsets_ws_m, "empty when present_s is 0")


def start_pose(T_world_needle0: Array, R_world_ws: Array, cfg: AssistantConfig,
               rng: np.random.Generator, trial: int = 0) -> Array:
    """Trial `trial`'s start pose of the needle in world [m]: the nominal pose offset along ws axes (the
    chosen offset of this trial, if any, plus the random spread) and rotated about its own centre."""
    s = cfg.start_position_spread_m
    d_ws = rng.uniform(-1.0, 1.0, 3) * np.array([s, s, 0.5 * s])
    if cfg.start_offsets_ws_m:  # added after the draws: the random stream is the same with or without it
        d_ws = d_ws + np.array(cfg.start_offsets_ws_m[trial % len(cfg.start_offsets_ws_m)])
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(0.0, cfg.start_angle_spread_rad)
    R = so3_exp(axis * angle) @ T_world_needle0[:3, :3]
    return transform(R, T_world_needle0[:3, 3] + R_world_ws @ d_ws)


class AssistantScript:
    """Drives `grasper` through present -> wander -> still, by sim time; `t_still` is when it stopped [s],
    `presented_at` when the presentation ended [s], `released_at` when it let go of the needle [s] (then
    `update` does nothing)."""

    def __init__(self, grasper: AssistantGrasper, cfg: AssistantConfig, T_world_needle_start: Array,
                 wander_seed: int, grip_felt: Callable[[], bool] | None = None) -> None:
        self._g = grasper
        self._grip_felt = grip_felt  # None: the hand never feels a grip (the paper's protocol)
        self._cfg = cfg
        self._T_start = T_world_needle_start
        self._seed = wander_seed
        self._phase = "idle"
        self.t_still: float | None = None
        self.presented_at: float | None = None  # the end of the presentation: the needle at its start pose [s]
        self.released_at: float | None = None

    def start(self, t: float) -> None:
        if self._cfg.present_s > 0.0:
            self._g.move_needle_to(self._T_start, t, self._cfg.present_s)
            self._phase = "present"
        else:
            self._begin_wander(t)
        self._t_phase = t

    def update(self, t: float) -> None:
        if self._phase == "released":
            return
        if self._grip_felt is not None and self._phase in ("present", "wander") and self._grip_felt():
            self.feel_grasp(t)
            return
        if self._phase == "present" and t >= self._t_phase + self._cfg.present_s:
            self._begin_wander(t)
        elif self._phase == "wander" and t >= self._t_phase + self._cfg.wander_s:
            self._g.hold_still()
            self._phase, self.t_still = "still", t

    def feel_grasp(self, t: float) -> None:
        """The PSM's jaws grip the needle: a hand moving it stops, as a human's does in a hand-off (it feels
        the grip), and holds still until `release`. A still or released hand is left as it is."""
        if self._phase in ("present", "wander"):
            self._g.hold_still()
            self._phase, self.t_still = "still", t

    def release(self, t: float) -> None:
        """Let go of the needle (the weld opens, the hand backs away) and stop the script."""
        self._g.release(t)
        self._phase, self.released_at = "released", t

    def _begin_wander(self, t: float) -> None:
        c = self._cfg
        self._t_phase = t
        self.presented_at = t
        if c.wander_s > 0.0:
            self._g.wander(t, c.wander_amplitude_m, c.wander_angle_rad, c.wander_max_frequency_hz, self._seed)
            self._phase = "wander"
        else:
            self._g.hold_still()
            self._phase, self.t_still = "still", t
