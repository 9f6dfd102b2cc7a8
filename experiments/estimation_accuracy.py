"""The ``estimation_accuracy`` job: the estimator's pose error on MuJoCo renders (issue 14, item 1).

For each `experiments.render_sequences.Scenario` (still needles face-on to edge-on at 100-150 mm, a band
under the assistant's grasper, the FOLLOW wander, the PSM's grasp), the real `NeedlePipeline` processes
the rendered stream frame by frame, with the rig a trial uses (``rig: calibrated``: the stereo calibration
from rendered boards, `experiments.calibration.calibrate`; ``ground_truth``: the sim's TRUE pinhole rig, a
shortcut that takes the calibration's error out). The ground truth only scores
(`experiments.estimation_metrics`), in the left camera's frame ``ee`` the estimator reports in, over two
windows per scenario: every frame, and the frames from `settled_after_s` on (the issue's "still needle
after 1 s").

Writes ``config.yaml``, ``frames.jsonl`` (one line per frame), ``summary.json`` (per scenario),
``environment.json`` and ``report.md`` (docs/estimation.md, "Accuracy on MuJoCo renders").
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
import zlib
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field

import sim_bridge  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from estimation.camera import StereoRig as EstimatedRig
from estimation.config import CONFIG_DIR, EstimationConfig
from estimation.needle import NeedleModel
from estimation.pipeline import NeedlePipeline
from experiments.calibration import CalibrationConfig, calibrate
from experiments.config import as_dict
from experiments.environment import environment
from experiments.estimation_metrics import PoseError, pose_error, summarise_errors
from experiments.estimation_report import write_accuracy_report
from experiments.render_sequences import MarkerVisibility, Scenario, render_sequence, scenario_sim_config
from experiments.results import ENVIRONMENT_FILE, SUMMARY_FILE, write_config, write_json
from experiments.runner import RunOptions
from experiments.stats import printable
from experiments.trial.sim import painted_for, sim_config_for
from planner.errors import ConfigError
from planner.schema import Bool, Float, Int, Str, config_dataclass, deep_merge, read_yaml, validate
from sim_bridge.config import SimConfig
from sim_bridge.world import SimWorld

FRAMES_FILE = "frames.jsonl"
TAIL_MARKER_FROM_TIP = 8.0 / 9.0  # configs/needle.yaml's tail band (165 deg of 180) as a fraction from the tip


def _still(name: str, depth_mm: int, tilt_deg: float, axis: Literal["x", "y"] = "x") -> Scenario:
    return Scenario(name=name, depth_m=depth_mm * 1e-3, tilt_deg=tilt_deg, tilt_axis=axis)


def default_scenarios() -> tuple[Scenario, ...]:
    """The issue's set: a tilt sweep at 125 mm (0-90 deg in 15 deg steps), 0/30/60 deg at 100 and 150 mm, a
    tilt about the needle's y axis, the tail band under the grasper, FOLLOW's wander and the grasp (each at
    20 deg and face-on, the trials' nominal pose: sim_default.yaml's needle faces the endoscope)."""
    sweep = [_still(f"still_125mm_tilt{t:02d}", 125, t) for t in (0, 15, 30, 45, 60, 75, 90)]
    near_far = [_still(f"still_{d}mm_tilt{t:02d}", d, t) for d in (100, 150) for t in (0, 30, 60)]
    return (*sweep, *near_far, _still("still_125mm_tilt30_y", 125, 30, "y"),
            Scenario(name="tail_band_under_grasper", depth_m=0.125, tilt_deg=20.0,
                     hold_fraction_from_tip=TAIL_MARKER_FROM_TIP),
            Scenario(name="follow_wander", kind="follow", tilt_deg=20.0, duration_s=4.0),
            Scenario(name="follow_wander_face_on", kind="follow", tilt_deg=0.0, duration_s=4.0),
            Scenario(name="grasp", kind="grasp", tilt_deg=20.0, duration_s=4.0),
            Scenario(name="grasp_face_on", kind="grasp", tilt_deg=0.0, duration_s=4.0))


@config_dataclass
class EstimationAccuracyConfig:
    job: Literal["estimation_accuracy"]
    seed: Int = Field(0, ge=0, le=2**31 - 1)
    sim_config: Str = "sim_gap.yaml"
    # calibrated: the trial's stereo calibration from rendered boards; ground_truth: the sim's pinhole (a shortcut).
    rig: Literal["calibrated", "ground_truth"] = "calibrated"
    calibration: CalibrationConfig = Field(default_factory=CalibrationConfig)
    # The image evidence (issue 14): sets `EstimationConfig.features` (estimation/config.py); the pick-up
    # trials' default (experiments.trial.config.TrialConfig).
    needle_features: Literal["markers", "markers+wire", "wire"] = "markers+wire"
    estimation_config: Str = "estimation.yaml"  # a relative name is in configs/
    # Overrides deep-merged onto the file's ``estimation:`` mapping (keys must exist there), e.g.
    # ``{filter: {flip_gate: false}}``.
    estimation: dict[str, Any] = Field(default_factory=dict)
    # The "settled" window starts this long after a sequence's first frame: the "after 1 s".
    settled_after_s: Float = Field(1.0, ge=0.0, le=60.0)
    # Count each band's visible pixels per frame (frames.jsonl ``marker_pixels``): 2 segmentation renders more.
    marker_visibility: Bool = False
    scenarios: tuple[Scenario, ...] = Field(default_factory=default_scenarios)

    def __post_init__(self) -> None:
        names = [s.name for s in self.scenarios]
        if not names:
            raise ConfigError("scenarios", [], "at least one scenario")
        if len(set(names)) != len(names):
            raise ConfigError("scenarios", names, "scenarios with distinct names")


def estimation_config(cfg: EstimationAccuracyConfig) -> EstimationConfig:
    """The estimator's settings: `estimation_config` with the `estimation` overrides and `needle_features`,
    in RGB (the simulator's images, as `experiments.trial.job.PickupWorker` sets it)."""
    path = Path(cfg.estimation_config)
    data = read_yaml(path if path.is_absolute() else CONFIG_DIR / path, "estimation config file")
    if "estimation" not in data:
        raise ConfigError(f"{cfg.estimation_config}:estimation", None, "a top-level 'estimation' mapping")
    merged = deep_merge(data["estimation"], cfg.estimation, "estimation")
    names = {f.name for f in dataclasses.fields(EstimationConfig)}
    if "features" in names:
        merged = {**merged, "features": cfg.needle_features}
    elif cfg.needle_features != "markers":  # an estimator from before issue 14's wire evidence
        raise ConfigError("needle_features", cfg.needle_features, "'markers' (this estimator has no 'features')")
    est = validate(EstimationConfig, merged, "estimation")
    return dataclasses.replace(est, detector=dataclasses.replace(est.detector, colour_order="rgb"))


def true_rig(sim_cfg: SimConfig) -> EstimatedRig:
    """The sim's TRUE stereo pinhole as the estimator's rig (`sim_bridge.camera_model`: fx = fy = (H/2) /
    tan(fovy/2), centred, parallel cameras `baseline` apart)."""
    c = sim_cfg.camera
    return EstimatedRig.parallel(c.width, c.height, 0.5 * c.height / math.tan(0.5 * c.fovy), c.baseline)


def _rig(cfg: EstimationAccuracyConfig, sim_cfg: SimConfig, world: SimWorld) -> tuple[EstimatedRig, dict[str, Any]]:
    if cfg.rig == "ground_truth":
        return true_rig(sim_cfg), {"rig": "SHORTCUT: the simulator's true pinhole rig"}
    # The rig and ee are all this job uses: T_rc_ws is not needed, so no touch registration.
    cal = calibrate(world, dataclasses.replace(cfg.calibration, registration="ground_truth"), cfg.seed)
    return cal.rig, {"rig": "calibrated from rendered boards", **cal.report}


def run_scenario(world: SimWorld, pipeline: NeedlePipeline, scenario: Scenario, episode_seed: int,
                 chord_needle: np.ndarray, settled_after_s: float,
                 visibility: MarkerVisibility | None = None) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """One sequence through `pipeline`: (its summary, its per-frame rows)."""
    errors: list[PoseError | None] = []
    statuses: list[str] = []
    times: list[float] = []
    rows: list[dict[str, Any]] = []
    wall = []
    for frame in render_sequence(world, scenario, episode_seed, visibility):
        t0 = time.perf_counter()
        est = pipeline.process(frame.left, frame.right, frame.t)
        wall.append(time.perf_counter() - t0)
        err = None if est.T_ee_needle is None else pose_error(est.T_ee_needle, frame.T_ee_needle, est.covariance,
                                                              chord_needle)
        errors.append(err)
        statuses.append(est.status.value)
        times.append(frame.t)
        rows.append(_row(scenario.name, frame.t, est.status.value, est.still, frame.hidden_markers, err))
        if frame.marker_pixels is not None:
            rows[-1]["marker_pixels"] = frame.marker_pixels.tolist()
    if not times:
        raise ConfigError(f"scenarios[{scenario.name}].duration_s", scenario.duration_s,
                          "a duration in which the camera delivers at least one frame")
    t_settled = times[0] + settled_after_s - 1e-9
    late = [k for k, t in enumerate(times) if t >= t_settled]
    summary = {"kind": scenario.kind, "depth_mm": scenario.depth_m * 1e3, "tilt_deg": scenario.tilt_deg,
               "tilt_axis": scenario.tilt_axis,
               "all": summarise_errors(errors, statuses),
               "settled": summarise_errors([errors[k] for k in late], [statuses[k] for k in late]),
               "counters": dataclasses.asdict(pipeline.counters),
               "pipeline_ms": {"median": float(np.median(wall) * 1e3), "max": float(np.max(wall) * 1e3)}}
    return summary, rows


def _row(name: str, t: float, status: str, still: bool, hidden: tuple[int, ...], e: PoseError | None) -> dict[str, Any]:
    row: dict[str, Any] = {"scenario": name, "t": t, "status": status, "still": still, "hidden_markers": list(hidden)}
    if e is not None:
        row.update(centre_ee_mm=[float(v) * 1e3 for v in e.centre_ee], normal_deg=e.normal_deg,
                   in_plane_deg=None if math.isnan(e.in_plane_deg) else e.in_plane_deg, rotation_deg=e.rotation_deg,
                   tip_tail_reversed=e.tip_tail_reversed,
                   nees_centre=None if math.isnan(e.nees_centre) else e.nees_centre,
                   nees_pose=None if math.isnan(e.nees_pose) else e.nees_pose)
    return row


def episode_seed(seed: int, name: str) -> int:
    """The episode seed of scenario `name` (camera faults, wander): from its name, not its place in the list,
    so adding or reordering scenarios leaves the others' numbers as they were."""
    return seed * 100_003 + zlib.crc32(name.encode()) % 100_003


def run(cfg: EstimationAccuracyConfig, out: Path, options: RunOptions) -> dict[str, Any]:
    """The job (module docstring). Runs in this process (`options` has no effect: ~20 sequences, minutes)."""
    del options
    model = NeedleModel.from_yaml()
    # The painted needle must be the estimator's; markerless (`wire`): the bands are not painted.
    sim_cfg = painted_for(sim_config_for(model, cfg.sim_config), cfg.needle_features)
    est_cfg = estimation_config(cfg)
    out.mkdir(parents=True, exist_ok=True)
    write_config(out, as_dict(cfg))
    tail_end, tip_end = model.points_at(np.array(model.end_angles))
    chord_needle = tip_end - tail_end
    scenarios: dict[str, Any] = {}
    worlds: dict[float | None, SimWorld] = {}
    vis: dict[float | None, MarkerVisibility] = {}
    try:
        worlds[None] = SimWorld(sim_cfg)
        rig, rig_report = _rig(cfg, sim_cfg, worlds[None])
        with (out / FRAMES_FILE).open("w") as frames:
            for sc in cfg.scenarios:
                if sc.hold_fraction_from_tip not in worlds:  # the grasper's hold is in the MJCF: its own world
                    worlds[sc.hold_fraction_from_tip] = SimWorld(scenario_sim_config(sim_cfg, sc))
                if cfg.marker_visibility and sc.hold_fraction_from_tip not in vis:
                    vis[sc.hold_fraction_from_tip] = MarkerVisibility(worlds[sc.hold_fraction_from_tip])
                t0 = time.perf_counter()
                pipeline = NeedlePipeline(rig, model, est_cfg)
                summary, rows = run_scenario(worlds[sc.hold_fraction_from_tip], pipeline, sc,
                                             episode_seed(cfg.seed, sc.name), chord_needle, cfg.settled_after_s,
                                             vis.get(sc.hold_fraction_from_tip))
                frames.writelines(json.dumps(r) + "\n" for r in rows)
                frames.flush()
                scenarios[sc.name] = summary
                print(_describe(sc.name, summary, time.perf_counter() - t0), flush=True)
    finally:
        for v in vis.values():
            v.close()
        for w in worlds.values():
            w.close()
    env = environment()
    result = {"sim_config": cfg.sim_config, "rig": rig_report, "needle_features": cfg.needle_features,
              "scenarios": scenarios}
    write_json(out / SUMMARY_FILE, result)
    write_json(out / ENVIRONMENT_FILE, env)
    write_accuracy_report(out, result, as_dict(cfg), env)
    return printable({name: _headline(s["settled"]) for name, s in scenarios.items()})


def _headline(w: dict[str, Any]) -> dict[str, Any]:
    def get(key: str, stat: str) -> Any:
        return (w.get(key) or {}).get(stat)

    return {"centre_mm_mean": get("centre_mm", "mean"), "depth_mm_mean": get("centre_z_mm", "mean"),
            "normal_deg_mean": get("normal_deg", "mean"), "normal_deg_p99": get("normal_deg", "p99"),
            "flip_rate": w.get("flip_rate"), "fraction_measured": w.get("fraction_measured")}


def _describe(name: str, s: dict[str, Any], wall_s: float) -> str:
    h = _headline(s["settled"])

    def f(v: Any) -> str:
        return "n/a" if v is None else f"{v:.3g}"

    return (f"{name}: centre {f(h['centre_mm_mean'])} mm (depth {f(h['depth_mm_mean'])}), normal "
            f"{f(h['normal_deg_mean'])} / p99 {f(h['normal_deg_p99'])} deg, flip rate {f(h['flip_rate'])}, "
            f"measured {f(h['fraction_measured'])} ({wall_s:.0f} s)")
