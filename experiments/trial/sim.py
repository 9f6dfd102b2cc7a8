"""The simulator a pick-up trial runs in: its config, checked against the estimator's needle and the servo.

The sim paints the needle's bands itself (``sim_config.needle``); the estimator tracks the needle of
configs/needle.yaml. A trial on a needle the estimator does not model would measure nothing, so the two
are checked to agree before any world is built.
"""

from __future__ import annotations

import dataclasses
import math

from estimation.needle import NeedleModel
from experiments.trial.config import TrialConfig
from planner.command_rules import CommandLimits, CommandRules
from planner.errors import ConfigError
from planner.kinematics import PSM
from planner.psm_params import load_psm_params
from servo.config import SafetyConfig
from sim_bridge.config import SimConfig, load_sim_config

# A painted band may be this much thicker than the wire [m]: a straight band must cover the curved wire
# (2 x the 0.09 mm sagitta of a 3 mm band on a 12 mm radius) plus the paint.
PAINTED_BAND_EXTRA_M = 0.00025


def sim_marker_fractions(model: NeedleModel) -> tuple[float, float, float]:
    """The sim's marker positions (arc fractions from the tip, increasing) that paint `model`'s bands.

    The estimator's model measures band centres as arc angles from the tail end; the sim names points by
    arc fraction from the tip: ``f = 1 - angle / arc_span``.
    """
    f = sorted(1.0 - a / model.arc_span for a in model.marker_arc)
    return (f[0], f[1], f[2])


def sim_config_for(model: NeedleModel, path: str) -> SimConfig:
    """The sim config at `path`, checked to build the needle of configs/needle.yaml (radius, wire, bands).

    A mismatch is a `ConfigError` naming the sim key: the estimator would track a needle that is not there.
    """
    cfg = load_sim_config(path)
    n = cfg.needle
    if not (math.isclose(n.radius, model.radius, rel_tol=1e-9)
            and math.isclose(n.wire_diameter, model.wire_diameter, rel_tol=1e-9)):
        raise ConfigError("sim_config.needle", {"radius": n.radius, "wire_diameter": n.wire_diameter},
                          f"the needle of configs/needle.yaml (radius {model.radius}, wire {model.wire_diameter})")
    want = sim_marker_fractions(model)
    have = tuple(sorted(n.markers.arc_fractions_from_tip))
    if not all(math.isclose(a, b, abs_tol=1e-9) for a, b in zip(have, want, strict=True)):
        raise ConfigError("sim_config.needle.markers.arc_fractions_from_tip", list(have),
                          f"the bands of configs/needle.yaml as fractions from the tip, {[round(f, 6) for f in want]}")
    if not math.isclose(n.markers.length, model.band_length, rel_tol=1e-9):
        raise ConfigError("sim_config.needle.markers.length", n.markers.length,
                          f"configs/needle.yaml's band_length {model.band_length}")
    # The bands' thickness sets the blob areas the tracker expects: painted (band_diameter 0) allows a band
    # up to PAINTED_BAND_EXTRA_M thicker than the wire, a sleeve must match band_diameter.
    lo, hi = ((model.wire_diameter, model.wire_diameter + PAINTED_BAND_EXTRA_M) if model.band_diameter == 0.0
              else (model.band_diameter * (1 - 1e-9), model.band_diameter * (1 + 1e-9)))
    if not lo <= n.markers.diameter <= hi:
        raise ConfigError("sim_config.needle.markers.diameter", n.markers.diameter,
                          f"[{lo:.6g}, {hi:.6g}] m: the bands of configs/needle.yaml (band_diameter "
                          f"{model.band_diameter:g}, wire {model.wire_diameter:g})")
    return cfg


def painted_for(sim_cfg: SimConfig, needle_features: str) -> SimConfig:
    """`sim_cfg` with its bands painted, or not for the markerless ``needle_features: wire`` (the band
    geoms stay, undrawn, so occlusion faults and segmentation counts keep their names)."""
    markers = sim_cfg.needle.markers
    painted = needle_features != "wire"
    if markers.painted == painted:
        return sim_cfg
    return dataclasses.replace(sim_cfg, needle=dataclasses.replace(
        sim_cfg.needle, markers=dataclasses.replace(markers, painted=painted)))


def prepare_sim(cfg: TrialConfig) -> SimConfig:
    """The sim config of `cfg`, checked against the estimator's needle and the servo's control rate, its
    bands painted or not as `cfg.needle_features` asks."""
    sim_cfg = painted_for(sim_config_for(NeedleModel.from_yaml(), cfg.sim_config), cfg.needle_features)
    if not math.isclose(cfg.servo.control_rate_hz, sim_cfg.physics.control_rate):
        raise ConfigError("servo.control_rate_hz", cfg.servo.control_rate_hz,
                          f"the simulator's control rate ({sim_cfg.physics.control_rate:g} Hz, {cfg.sim_config})")
    if cfg.servo.tool_feedback and not sim_cfg.arm.tool_bands:
        raise ConfigError("servo.tool_feedback", True, f"a sim config whose arm.tool_bands is true ({cfg.sim_config} "
                                                       "paints no bands; e.g. sim_bench_dvrk_tool.yaml)")
    return sim_cfg


def arm_command_rules(sim_cfg: SimConfig, safety: SafetyConfig) -> CommandRules:
    """What the simulated arm refuses, as the second line of defence behind the servo and the path check
    (docs/psm.md, "Command rules on every path"): the joint rules, the servo's cone and tip box, and the
    dVRK's full velocity limits (the servo streams at `safety.velocity_scale` of them, the paths plan to 1x).
    """
    psm = PSM(load_psm_params(sim_cfg.arm.kinematics))
    return CommandRules(psm, CommandLimits.for_psm(
        psm, velocity_scale=1.0, cone_half_angle_rad=safety.cone_half_angle_rad,
        workspace_lower_rc=safety.workspace_lower_rc, workspace_upper_rc=safety.workspace_upper_rc))
