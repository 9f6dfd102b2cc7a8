"""The `robustness` job (issue 7): pick-up success against each source of error, one factor at a time.

Each sweep point is a whole pick-up run (`experiments.trial.run_on`): the base trial config with one
factor set to one value, the others at the base's values, recalibrated (a kinematic error changes what
the touches record), `trials` trials on the same seeds at every point. Points live in their own run
directories (``<factor>/<value>/``), so a killed sweep resumes point by point, trial by trial.

Factors (each a named, typed change of the simulator or of the calibration the pipeline uses):

- ``pixel_noise_sigma``: Gaussian pixel noise of the endoscope [intensity levels];
- ``drop_probability``: probability that a frame is lost [-];
- ``latency_s``: capture-to-delivery delay of every frame [s];
- ``marker_occlusion_probability``: per marker and frame, the chance that something starts hiding it from
  both cameras for the base's ``marker_occlusion_frames`` frames [-];
- ``kinematic_error_scale``: the base's reality gap times this [-]: joint offsets, insertion scale error and,
  under a preset, its backlash, stop-short, grip deflection, sag and per-episode offsets;
- ``calibration_error_mm``: ``T_rc_ws`` displaced by this much along a seeded random direction [mm] (an
  error of the touch registration, on top of what it really made);
- ``tool_occlusion_probability``: the same as the markers' for each painted tool band (issue 15) [-].

Two optional axes multiply the points (issue 15's tool-feedback sweep, `configs/robustness_tool_feedback.yaml`):
``sim_configs``, the gap presets the whole sweep runs under (``<preset>/`` folders), and ``arms``, named
lists of ``key.path=value`` overrides of the base config (``--set``'s form: each key must exist in the
base), each point run once per arm on identical seeds (``<arm>/`` folders), e.g. tool feedback on and off.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field

from experiments.calibration import Calibration
from experiments.config import apply_overrides, as_dict, build, read_yaml
from experiments.environment import environment
from experiments.errors import Interrupted
from experiments.paper import load_paper_reference
from experiments.results import ENVIRONMENT_FILE, SUMMARY_FILE, read_records, write_config, write_json
from experiments.runner import RunOptions
from experiments.trial import TrialConfig, prepare_sim, run_on, summarise
from planner.errors import ConfigError, NeedlePickupError
from planner.schema import Float, Int, Str, config_dataclass
from sim_bridge.config import SimConfig

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
FIGURE_FILE = "fig_robustness.png"
REPORT_FILE = "report.md"


@config_dataclass
class RobustnessConfig:
    job: Literal["robustness"]
    seed: Int = Field(0, ge=0, le=2**31 - 1)
    trials: Int = Field(4, ge=1, le=10_000)  # per sweep point
    base: Str = "approach_grasp_40.yaml"  # the pick-up trial config every point starts from
    sim_config: Str | None = None  # replaces the base's sim_config (a gap preset, docs/reality-gap.md)
    video_trials: Int = Field(0, ge=0, le=10_000)
    sweeps: dict[str, tuple[Float, ...]] = Field(default_factory=dict)
    sim_configs: tuple[Str, ...] = ()  # run the whole sweep under each of these presets (replaces sim_config)
    arms: dict[str, tuple[Str, ...]] = Field(default_factory=dict)  # arm name -> key.path=value overrides

    def __post_init__(self) -> None:
        for name, values in self.sweeps.items():
            if name not in FACTORS:
                raise ConfigError(f"sweeps.{name}", list(values), f"one of the factors {sorted(FACTORS)}")
            factor = FACTORS[name]
            for k, v in enumerate(values):
                if not factor.lo <= v <= factor.hi:
                    raise ConfigError(f"sweeps.{name}[{k}]", v, f"a value in [{factor.lo}, {factor.hi}] {factor.unit}")
        if not self.sweeps:
            raise ConfigError("sweeps", {}, "at least one factor with values")
        if self.sim_configs and self.sim_config is not None:
            raise ConfigError("sim_configs", list(self.sim_configs), "empty when sim_config is given (one or the "
                              "other)")
        for name in self.arms:
            if not name or "/" in name or name in FACTORS:
                raise ConfigError(f"arms.{name}", name, "a folder name (no '/') that is not a factor's")


# ------------------------------------------------------------------------------------------ factors


@dataclass(frozen=True)
class Factor:
    name: str
    unit: str
    lo: float
    hi: float
    sim: Callable[[SimConfig, float], SimConfig] | None = None
    calibration: Callable[[Calibration, float, int], Calibration] | None = None


def _faults(sim: SimConfig, **changes: float) -> SimConfig:
    cam = sim.camera
    return dataclasses.replace(sim, camera=dataclasses.replace(cam, faults=dataclasses.replace(cam.faults, **changes)))


def _kinematic_scale(sim: SimConfig, scale: float) -> SimConfig:
    """Every part of the base's gap times `scale`: the rigid map and, for a preset, the non-rigid parts."""
    gap = sim.reality_gap

    def times(values: tuple[float, ...]) -> tuple[float, ...]:
        return tuple(scale * v for v in values)

    return dataclasses.replace(sim, reality_gap=dataclasses.replace(
        gap, joint_offsets=times(gap.joint_offsets), insertion_scale=1.0 + scale * (gap.insertion_scale - 1.0),
        backlash=times(gap.backlash), servo_stop_short=times(gap.servo_stop_short),
        grip_deflection=times(gap.grip_deflection), shaft_sag_m=scale * gap.shaft_sag_m,
        random_offsets=times(gap.random_offsets)))


def displace_T_rc_ws(cal: Calibration, mm: float, seed: int) -> Calibration:
    """`cal` with ``T_rc_ws`` moved by `mm` [mm] along a seeded random unit direction of /rc."""
    d = np.random.default_rng([seed, 7919]).normal(size=3)
    T = cal.T_rc_ws.copy()
    T[:3, 3] += mm * 1e-3 * d / np.linalg.norm(d)
    report = {**cal.report, "robustness_T_rc_ws_displacement_mm": mm}
    return dataclasses.replace(cal, T_rc_ws=T, report=report)


FACTORS: dict[str, Factor] = {f.name: f for f in (
    Factor("pixel_noise_sigma", "[intensity levels]", 0.0, 100.0,
           sim=lambda s, v: _faults(s, pixel_noise_sigma=v)),
    Factor("drop_probability", "[-]", 0.0, 0.9, sim=lambda s, v: _faults(s, drop_probability=v)),  # the sim's range
    Factor("latency_s", "[s]", 0.0, 1.0, sim=lambda s, v: _faults(s, latency=v)),
    Factor("marker_occlusion_probability", "[-]", 0.0, 0.5,
           sim=lambda s, v: _faults(s, marker_occlusion_probability=v)),
    Factor("kinematic_error_scale", "[x the base gap]", 0.0, 20.0, sim=_kinematic_scale),
    Factor("calibration_error_mm", "[mm]", 0.0, 50.0, calibration=displace_T_rc_ws),
    Factor("tool_occlusion_probability", "[-]", 0.0, 0.5, sim=lambda s, v: _faults(s, tool_occlusion_probability=v)),
)}


def point_dir(out: Path, factor: str, value: float, preset: str = "", arm: str = "") -> Path:
    return out / preset / arm / factor / f"{value:g}"  # an empty part adds no folder


# ------------------------------------------------------------------------------------------ run


def _base_trial_config(cfg: RobustnessConfig, sim_config: str | None = None,
                       overrides: tuple[str, ...] = ()) -> TrialConfig:
    path = Path(cfg.base)
    if not path.is_absolute() and not path.exists():
        path = CONFIG_DIR / path
    doc = read_yaml(path)
    if doc.get("job") != "pickup_trial":
        raise ConfigError("base", cfg.base, "a pickup_trial config (e.g. approach_grasp_40.yaml)")
    base = build(TrialConfig, apply_overrides(doc, list(overrides)))
    if base.controller == "both":
        raise ConfigError("base", cfg.base, "a config with one controller (mpc or dls)")
    sim = sim_config or cfg.sim_config or base.sim_config
    return dataclasses.replace(base, seed=cfg.seed, trials=cfg.trials, video_trials=cfg.video_trials, sim_config=sim)


def _variants(cfg: RobustnessConfig) -> list[tuple[str, str, TrialConfig]]:
    """(preset folder, arm, base trial config) for every preset and arm; '' where the axis is not used.
    Every arm's overrides are checked here, before any trial runs."""
    presets = list(cfg.sim_configs) or [None]
    arms = dict(cfg.arms) or {"": ()}
    return [(Path(p).stem if p else "", arm, _base_trial_config(cfg, p, overrides))
            for p in presets for arm, overrides in arms.items()]


def point_row(factor: str, value: float, summary: dict[str, Any], preset: str = "", arm: str = "") -> dict[str, Any]:
    """One line of the sweep table from a point's summary."""
    tip = summary.get("tip_error_mm", {})
    tt = summary.get("task_time_s", {})
    return {"factor": factor, "value": value, "preset": preset, "arm": arm, "n_trials": summary.get("n_trials"),
            "n_success": summary.get("n_success"), "success_rate": summary.get("success_rate"),
            "n_suture_ready": summary.get("n_suture_ready"), "n_error": summary.get("n_error"),
            "n_task_completed": summary.get("n_task_completed"), "tip_error_mean_mm": tip.get("mean"),
            "task_time_mean_s": tt.get("mean")}


def failed_point_row(factor: str, value: float, trials: int, error: Exception, preset: str = "",
                     arm: str = "") -> dict[str, Any]:
    """A point whose set-up (e.g. the calibration under that much kinematic error) raised: every trial of it
    is an `error`, never a success or a miss (docs/scoring.md)."""
    return {"factor": factor, "value": value, "preset": preset, "arm": arm, "n_trials": trials, "n_success": 0,
            "success_rate": 0.0, "n_suture_ready": 0, "n_error": trials, "n_task_completed": 0,
            "tip_error_mean_mm": None, "task_time_mean_s": None, "setup_error": f"{type(error).__name__}: {error}"}


def run(cfg: RobustnessConfig, out: Path, options: RunOptions) -> dict[str, Any]:
    variants = _variants(cfg)
    out.mkdir(parents=True, exist_ok=True)
    write_config(out, as_dict(cfg))
    rows: dict[str, list[dict[str, Any]]] = {}
    for preset, arm, base in variants:
        sim0 = prepare_sim(base)
        for name, values in cfg.sweeps.items():
            factor = FACTORS[name]
            for value in values:
                d = point_dir(out, name, value, preset, arm)
                sim = factor.sim(sim0, value) if factor.sim else sim0
                perturb = (lambda c, f=factor, v=value: f.calibration(c, v, cfg.seed)) if factor.calibration else None
                print(f"--- {'/'.join(x for x in (preset, arm) if x)} {name} = {value:g} {factor.unit}", flush=True)
                try:
                    run_on(base, sim, d, options, perturb)  # type: ignore[arg-type]
                except Interrupted:
                    raise
                except NeedlePickupError as e:  # the point's set-up failed (its calibration): all trials are errors
                    print(f"    this point's set-up failed, its {cfg.trials} trials count as errors: {e}", flush=True)
                    rows.setdefault(name, []).append(failed_point_row(name, value, cfg.trials, e, preset, arm))
                    continue
                rows.setdefault(name, []).append(point_row(name, value, summarise(read_records(d), base), preset, arm))
    sim_config = ", ".join(cfg.sim_configs) or variants[0][2].sim_config
    summary = {"job": "robustness", "trials_per_point": cfg.trials, "base": cfg.base,
               "sim_config": sim_config, "arms": {k: list(v) for k, v in cfg.arms.items()}, "sweeps": rows}
    write_json(out / SUMMARY_FILE, summary)
    env = environment()
    write_json(out / ENVIRONMENT_FILE, env)
    write_robustness_report(out, summary, as_dict(cfg), env)
    return {f"{_label(r)}{name} = {r['value']:g}": {
        "success_rate": r["success_rate"] if r["success_rate"] is not None else math.nan, "n": r["n_trials"]}
        for name, rs in rows.items() for r in rs}


def _na(v: object) -> str:
    return "n/a" if v is None else str(v)


def _label(row: dict[str, Any]) -> str:
    """'preset/arm: ' for a row of a sweep with those axes, '' otherwise."""
    tag = "/".join(x for x in (row.get("preset", ""), row.get("arm", "")) if x)
    return f"{tag}: " if tag else ""


def write_robustness_report(out: Path, summary: dict[str, Any], config: dict[str, Any],
                            env: dict[str, Any]) -> Path:
    """report.md and fig_robustness.png: success rate against each factor (one panel per factor)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sweeps = summary["sweeps"]
    paper = load_paper_reference().get("approach_grasp", {})
    paper_rate = paper["success"] / paper["trials"] if paper.get("trials") else None
    fig, axes = plt.subplots(1, len(sweeps), figsize=(4.2 * len(sweeps), 3.6), squeeze=False)
    for ax, (name, rows) in zip(axes[0], sweeps.items(), strict=True):
        for tag in dict.fromkeys(_label(r) for r in rows):  # one line per preset and arm, in run order
            mine = [r for r in rows if _label(r) == tag]
            x = [r["value"] for r in mine]
            y = [100.0 * r["success_rate"] if r["success_rate"] is not None else np.nan for r in mine]
            ax.plot(x, y, "o-", label=tag.rstrip(": ") or "ours")
        if paper_rate is not None:
            ax.axhline(100.0 * paper_rate, ls="--", c="gray", label="paper (real dVRK, 32/40)")
        ax.set(xlabel=f"{name} {FACTORS[name].unit}", ylabel="success [%]", ylim=(-5, 105))
        ax.legend(fontsize=7)
    fig.suptitle(f"pick-up success vs each error source ({summary['trials_per_point']} trials per point)")
    fig.tight_layout()
    fig.savefig(out / FIGURE_FILE, dpi=90)
    plt.close(fig)
    lines = ["# Robustness sweep", "",
             f"Base config `{summary['base']}` under `{summary.get('sim_config')}`; "
             f"{summary['trials_per_point']} trials per point on the same seeds; "
             "one factor changed at a time. Each point's own report is in its folder.", "",
             f"![success vs factor]({FIGURE_FILE})", "",
             "| factor | value | preset / arm | success | suture-ready | error | tasks completed "
             "| mean tip error [mm] | mean task time [s] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, rows in sweeps.items():
        for r in rows:
            tip = "n/a" if r["tip_error_mean_mm"] is None else f"{r['tip_error_mean_mm']:.2f}"
            tt = "n/a" if r["task_time_mean_s"] is None else f"{r['task_time_mean_s']:.2f}"
            lines.append(f"| {name} {FACTORS[name].unit} | {r['value']:g} | {_label(r).rstrip(': ') or '-'} | "
                         f"{r['n_success']} / {r['n_trials']} | "
                         f"{_na(r.get('n_suture_ready'))} | {_na(r.get('n_error'))} | "
                         f"{r['n_task_completed']} | {tip} | {tt} |")
    failed = [(name, r) for name, rows in sweeps.items() for r in rows if r.get("setup_error")]
    if failed:
        lines += ["", "Points whose set-up raised (their trials count as errors):", ""]
        lines += [f"- {_label(r)}{name} = {r['value']:g}: {r['setup_error']}" for name, r in failed]
    lines += ["", f"Commit `{env.get('git_commit')}`, seed {config.get('seed')}.", ""]
    path = out / REPORT_FILE
    path.write_text("\n".join(lines))
    return path
