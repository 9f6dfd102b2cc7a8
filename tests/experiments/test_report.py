"""experiments/report.py: the numbers in report.md come from the inputs, and the plots are real PNGs."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from experiments.paper import load_paper_reference
from experiments.report import write_report

OUTCOMES = ("success", "miss", "fail", "held_elsewhere", "no_grasp")
ENVIRONMENT = {"machine": {"cpu": "test cpu", "cores": 2}, "versions": {"numpy": "9.9.9"}, "git_commit": "abc123"}
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def synthetic_records(n: int, controller: str, seed: int) -> list[dict[str, Any]]:
    """Trials with random outcomes and errors, shaped like the records of experiments.trial (`TrialRecord.to_json`)."""
    rng = np.random.default_rng(seed)
    records = []
    for i in range(n):
        outcome = str(rng.choice(OUTCOMES, p=[0.6, 0.1, 0.1, 0.1, 0.1]))
        tip = rng.normal(0.0, 1.5, 3)
        records.append({
            "trial": i, "controller": controller, "outcome": outcome,
            "task_time_s": float(rng.uniform(3.0, 6.0)) if outcome == "success" else None,
            "tip_error_mm": float(np.linalg.norm(tip)), "tip_error_ws_mm": tip.tolist(),
            "end_reason": "home with a verified grasp" if outcome == "success" else f"ended | as {outcome}",
            "estimation_error_at_plan": {"position_error_mm": float(rng.uniform(0.2, 2.0)),
                                         "rotation_error_deg": float(rng.uniform(1.0, 20.0))},
            "servo": {"tracking_rms_mm": float(rng.uniform(0.1, 1.0)), "clamps": int(rng.integers(0, 5)),
                      "solve_time_ms": {"median": float(rng.uniform(0.5, 1.0)), "p99": float(rng.uniform(1, 3))}},
            "error": "ValueError: synthetic failure\nTraceback line" if i == 1 else None,
        })
    return records


def summarise(records: list[dict[str, Any]], controller: str) -> dict[str, Any]:
    """The pick-up summary fields (issue 7) of synthetic records, computed here independently of report.py."""
    n = len(records)
    tips = np.array([r["tip_error_ws_mm"] for r in records])
    norms = np.array([r["tip_error_mm"] for r in records])
    tt = [r["task_time_s"] for r in records if r["task_time_s"] is not None]
    counts = {o: sum(r["outcome"] == o for r in records) for o in OUTCOMES}
    return {
        "n_trials": n, "n_success": counts["success"], "n_miss": counts["miss"], "n_fail": counts["fail"],
        "n_held_elsewhere": counts["held_elsewhere"], "n_no_grasp": counts["no_grasp"],
        "success_rate": counts["success"] / n,
        "tip_error_mm": {"mean": float(norms.mean()), "median": float(np.median(norms)), "max": float(norms.max()),
                         "per_axis": {a: {"mean": float(np.abs(tips[:, k]).mean()),
                                          "max": float(np.abs(tips[:, k]).max())} for k, a in enumerate("xyz")}},
        "task_time_s": {"mean": float(np.mean(tt)) if tt else None, "max": float(np.max(tt)) if tt else None},
        "controller": controller,
        "calibration": {"T_ws_ee_position_error_mm": 0.1234},
        "shortcuts": [],
    }


def table_row(report: str, label: str) -> list[str]:
    """The cells of the markdown table row whose first cell is `label`."""
    for line in report.splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
        if cells and cells[0] == label:
            return cells
    raise AssertionError(f"no table row {label!r}")


def assert_valid_pngs(report: str, run_dir: Path) -> list[str]:
    names = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", report)
    assert names, "the report links no plot"
    for name in names:
        data = (run_dir / name).read_bytes()
        assert data[:8] == PNG_SIGNATURE
        with Image.open(run_dir / name) as im:
            im.verify()
        with Image.open(run_dir / name) as im:
            assert min(im.size) > 200
            # A real plot, not a blank canvas: more than a handful of distinct colours.
            assert len(np.unique(np.asarray(im.convert("RGB")).reshape(-1, 3), axis=0)) > 10
    return names


@pytest.fixture(scope="module")
def paper() -> dict[str, Any]:
    return load_paper_reference()


def test_pickup_report_has_the_papers_and_our_numbers(tmp_path: Path, paper: dict[str, Any]) -> None:
    records = synthetic_records(9, "mpc", seed=3)
    summary = summarise(records, "mpc")
    config = {"job": "pickup_trial", "seed": 1234, "trials": 9}
    path = write_report(tmp_path, summary, records, config, paper, ENVIRONMENT)
    assert path == tmp_path / "report.md"
    report = path.read_text()

    ag = paper["approach_grasp"]
    row = table_row(report, "success / trials")
    assert row[1] == f"{ag['success']} / {ag['trials']} ({100 * ag['success'] / ag['trials']:.1f} %)"
    assert row[2] == f"{summary['n_success']} / 9 ({100 * summary['n_success'] / 9:.1f} %)"
    assert table_row(report, "miss / trials")[2].startswith(f"{summary['n_miss']} / 9")
    assert table_row(report, "fail / trials")[1].startswith(f"{ag['fail_above_20mm']} / {ag['trials']}")
    assert table_row(report, "mean tool-tip error [mm]")[1:3] == [
        f"{paper['table1']['mean_error_mm']:.3g}", f"{summary['tip_error_mm']['mean']:.3g}"]
    assert table_row(report, "task time, mean / max [s]")[2] == (
        f"{summary['task_time_s']['mean']:.3g} / {summary['task_time_s']['max']:.3g}")
    # No tracking_fps in the summary: n/a, beside the paper's 8 fps.
    assert table_row(report, "tracking rate [fps]")[1:3] == [f"{paper['tracking_fps']:.3g}", "n/a"]
    assert table_row(report, "T_ws_ee error [mm]")[2] == "0.123"
    assert table_row(report, "plane scan D_mean [mm]")[2] == "n/a"
    # One row per trial, the failure's text, the environment and the seed.
    for r in records:
        assert table_row(report, str(r["trial"]))[1] == r["outcome"]
    assert "ValueError: synthetic failure" in report
    assert "abc123" in report
    assert "9.9.9" in report
    assert table_row(report, "seed")[1] == "1234"
    assert len(assert_valid_pngs(report, tmp_path)) == 4


def test_a_tracking_rate_in_the_summary_is_shown(tmp_path: Path, paper: dict[str, Any]) -> None:
    records = synthetic_records(3, "mpc", seed=4)
    summary = {**summarise(records, "mpc"), "tracking_fps": 23.75}
    config = {"job": "pickup_trial", "seed": 0}
    report = write_report(tmp_path, summary, records, config, paper, ENVIRONMENT).read_text()
    assert table_row(report, "tracking rate [fps]")[2] == "23.8"


def test_missing_summary_keys_are_na_not_invented(tmp_path: Path, paper: dict[str, Any]) -> None:
    summary = {"n_trials": 2, "n_success": 1, "controller": "mpc"}
    records = [{"trial": 0, "outcome": "success"}, {"trial": 1, "outcome": "fail", "error": "RuntimeError: boom"}]
    report = write_report(tmp_path, summary, records, {"job": "pickup_trial"}, paper, ENVIRONMENT).read_text()
    assert table_row(report, "success / trials")[2] == "1 / 2 (50.0 %)"
    assert table_row(report, "miss / trials")[2] == "n/a"
    assert table_row(report, "mean tool-tip error [mm]")[2] == "n/a"
    assert table_row(report, "task time, mean / max [s]")[2] == "n/a / n/a"
    assert table_row(report, "seed")[1] == "n/a"
    assert "RuntimeError: boom" in report


def test_ablation_report_puts_both_controllers_side_by_side(tmp_path: Path, paper: dict[str, Any]) -> None:
    rec_mpc = synthetic_records(6, "mpc", seed=5)
    rec_dls = synthetic_records(6, "dls", seed=6)
    blocks = {}
    for name, recs, rms in (("mpc", rec_mpc, 0.2468), ("dls", rec_dls, 1.357)):
        blocks[name] = {**summarise(recs, name), "servo": {
            "tracking_rms_mm": rms, "settle_time_s": None, "clamps": 7 if name == "dls" else 0,
            "solve_time_ms": {"median": 0.61, "p99": 2.5}, "extra_metric": 42.0}}
    summary = {"controllers": blocks}
    report = write_report(tmp_path, summary, rec_mpc + rec_dls, {"job": "ablation", "seed": 7}, paper,
                          ENVIRONMENT).read_text()
    assert table_row(report, "metric")[1:] == ["mpc", "dls"]
    assert table_row(report, "tracking_rms_mm")[1:] == ["0.247", "1.36"]
    assert table_row(report, "settle_time_s")[1:] == ["n/a", "n/a"]
    assert table_row(report, "clamps")[1:] == ["0", "7"]
    assert table_row(report, "solve_time_ms.p99")[1:] == ["2.5", "2.5"]
    assert table_row(report, "extra_metric")[1:] == ["42", "42"]
    # The named metrics come first, in the order; the rest after.
    order = [line.split("|")[1].strip() for line in report.splitlines()
             if line.startswith("| ") and line.split("|")[1].strip() in
             ("tracking_rms_mm", "settle_time_s", "clamps", "solve_time_ms.median", "extra_metric")]
    assert order == ["tracking_rms_mm", "settle_time_s", "clamps", "solve_time_ms.median", "extra_metric"]
    # Ours vs the paper gets a column per controller.
    row = table_row(report, "success / trials")
    assert row[2].startswith(f"{blocks['mpc']['n_success']} / 6")
    assert row[3].startswith(f"{blocks['dls']['n_success']} / 6")
    # Per-trial rows name the controller.
    assert sum(line.startswith("| 0 | dls |") for line in report.splitlines()) == 1
    names = assert_valid_pngs(report, tmp_path)
    assert "fig_servo_metrics.png" in names


def test_a_run_without_trials_shows_its_calibration_figures_beside_the_papers(tmp_path: Path,
                                                                               paper: dict[str, Any]) -> None:
    summary = {"T_ws_ee_error_mm": 0.4567, "plane_scan_mean_mm": 1.25, "stereo_rms_px": 0.0912}
    report = write_report(tmp_path, summary, [], {"job": "calibration", "seed": 3}, paper, ENVIRONMENT).read_text()
    assert table_row(report, "T_ws_ee error [mm]")[1:3] == [f"{paper['calibration_mm']['T_ws_ee']:.3g}", "0.457"]
    assert table_row(report, "T_rc_ws error [mm]")[2] == "n/a"
    assert table_row(report, "plane scan D_mean [mm]")[2] == "1.25"
    assert table_row(report, "stereo_rms_px")[1] == "0.0912"


def test_success_and_suture_ready_side_by_side_the_paper_has_no_suture_ready_number(tmp_path: Path,
                                                                                     paper: dict[str, Any]) -> None:
    checks = ("held_through_lift", "at_planned_fraction", "jaw_perpendicular", "tip_on_planned_side",
              "vision_check_passed", "no_exception")
    records = synthetic_records(4, "mpc", seed=7)
    for r, ready, off in zip(records, (True, False, False, True), (2.0, 61.5, 4.0, 9.0), strict=True):
        r.update(outcome="success", error=None, suture_ready=ready,
                 suture_ready_checks={c: ready or c != "jaw_perpendicular" for c in checks},
                 suture_ready_measures={"jaw_off_perpendicular_deg": off})
    records[2].update(outcome="error", error="RuntimeError: injected")
    summary = {**summarise(records, "mpc"), "n_success": 3, "n_error": 1, "n_suture_ready": 2,
               "suture_ready_failed": {c: (2 if c == "jaw_perpendicular" else 0) for c in checks},
               "tracking_fps": 20.0, "coasted_fps": 3.5, "lost_fps": 0.25}
    report = write_report(tmp_path, summary, records, {"job": "pickup_trial", "seed": 0}, paper,
                          ENVIRONMENT).read_text()
    lines = report.splitlines()
    labels = [line.split("|")[1].strip() for line in lines if line.startswith("| ")]
    assert labels.index("suture-ready / trials") == labels.index("success / trials") + 1
    assert table_row(report, "success / trials")[2] == "3 / 4 (75.0 %)"
    assert table_row(report, "suture-ready / trials")[1:3] == ["—", "2 / 4 (50.0 %)"]
    assert table_row(report, "error / trials")[1:3] == ["—", "1 / 4 (25.0 %)"]
    assert table_row(report, "suture-ready rate, 95 % interval")[1] == "—"
    assert table_row(report, "tracking rate [fps]")[2] == "20"
    assert table_row(report, "coasted / lost frames [fps]")[1:3] == ["—", "3.5 / 0.25"]
    assert table_row(report, "jaw_perpendicular")[1] == "2 / 4 (50.0 %)"
    # Each trial's row says whether it is suture-ready and how far the jaws were from perpendicular.
    assert table_row(report, "1")[2:4] == ["no", "61.5"]
    assert table_row(report, "0")[2:4] == ["yes", "2"]
    # A success that is not suture-ready is listed among the failures, with the check it failed.
    assert any(line.startswith("- trial 1: success") and "not suture-ready: jaw_perpendicular" in line
               for line in lines)
    assert not any(line.startswith("- trial 0:") for line in lines)


def test_ablation_table_has_one_column_per_controller(tmp_path: Path, paper: dict[str, Any]) -> None:
    """The DLS-vs-MPC table (issue 16) shows each controller's own summary numbers, n/a where one has none."""
    def stats(median: float, mx: float) -> dict[str, float]:
        return {"mean": median, "median": median, "min": median / 2, "max": mx}

    no_stats = {"mean": None, "median": None, "min": None, "max": None}

    servo = {
        "mpc": {"time_to_grasp_after_present_s": stats(3.25, 7.5), "tracking_rms_mm": stats(0.42, 1.5),
                "constraint_activity": stats(0.125, 0.5), "qp_active_share": stats(0.1, 0.25),
                "filter_interventions": 12, "peak_joint_jerk_frac": stats(0.5, 2.5),
                "p99_joint_jerk_frac": stats(0.0625, 0.1), "servo_peak_joint_jerk_frac": stats(0.25, 0.75),
                "servo_p99_joint_jerk_frac": stats(0.03125, 0.05), "filter_peak_joint_jerk_frac": stats(0.5, 0.875),
                "law_peak_joint_jerk_frac": stats(0.2, 0.375), "brake_peak_joint_jerk_frac": stats(1.0, 1.25),
                "solve_time_ms": {"median": 0.61, "p99": 2.5}, "osqp_solved_share": stats(0.99, 1.0),
                "fallbacks": 3, "trials_with_fallback": 2, "limit_violations": 0,
                "filter_event_steps": {"scale:rcm_cone": 5, "trim:velocity": 7},
                "solved_peak_joint_jerk_frac": stats(0.5, 0.625)},
        "dls": {"time_to_grasp_after_present_s": stats(4.5, 9.0), "tracking_rms_mm": stats(1.25, 3.0),
                "constraint_activity": stats(0.375, 0.625), "qp_active_share": stats(0.0, 0.0), "clamps": 40,
                "solve_time_ms": {"median": 0.05, "p99": 0.125}, "osqp_solved_share": no_stats,
                "fallbacks": 0, "trials_with_fallback": 0, "limit_violations": 0},
    }
    recs = {n: synthetic_records(4, n, seed=k) for k, n in enumerate(servo)}
    blocks = {n: {**summarise(recs[n], n), "n_suture_ready": 3 - k, "servo": servo[n]} for k, n in enumerate(servo)}
    report = write_report(tmp_path, {"controllers": blocks}, recs["mpc"] + recs["dls"],
                          {"job": "pickup_trial", "seed": 0}, paper, ENVIRONMENT).read_text()
    assert table_row(report, "figure")[1:3] == ["mpc", "dls"]
    assert "## DLS vs MPC" in report
    assert table_row(report, "success (n of N)")[1] == f"{blocks['mpc']['n_success']} / 4 " \
        f"({100 * blocks['mpc']['n_success'] / 4:.1f} %)"
    assert table_row(report, "suture-ready (n of N)")[1:3] == ["3 / 4 (75.0 %)", "2 / 4 (50.0 %)"]
    assert table_row(report, "time to grasp after presentation, median / max [s]")[1:3] == ["3.25 / 7.5", "4.5 / 9"]
    assert table_row(report, "tracking RMS, median / max [mm]")[1:3] == ["0.42 / 1.5", "1.25 / 3"]
    assert table_row(report, "constraint activity, mean / max [-]")[1:3] == ["0.125 / 0.5", "0.375 / 0.625"]
    # DLS's block has the old name only (clamps): the same count.
    assert table_row(report, "filter interventions, total [steps]")[1:3] == ["12", "40"]
    assert table_row(report, "peak / p99 jerk, stream, max / median [x max_jerk]")[1:3] == ["2.5 / 0.0625", "n/a / n/a"]
    assert table_row(report, "peak / p99 jerk, servo only, max / median [x max_jerk]")[1] == "0.75 / 0.0312"
    assert table_row(report, "peak jerk, filter's own / law's own, max [x max_jerk]")[1] == "0.875 / 0.375"
    assert table_row(report, "peak jerk, brake, max [x max_jerk]")[1] == "1.25"
    assert table_row(report, "solve time, median / p99 [ms]")[1:3] == ["0.61 / 2.5", "0.05 / 0.125"]
    assert table_row(report, "OSQP solved share, mean / min [-]")[1:3] == ["0.99 / 0.495", "n/a / n/a"]
    assert table_row(report, "fallbacks, total / trials with one")[1:3] == ["3 / 2", "0 / 0"]
    assert table_row(report, "limit violations, total")[1:3] == ["0", "0"]
    assert table_row(report, "filter events by kind, total [steps]")[1:3] == ["scale:rcm_cone 5, trim:velocity 7",
                                                                              "n/a"]
    assert table_row(report, "peak jerk, OSQP-solved steps only, max [x max_jerk]")[1:3] == ["0.625", "n/a"]
    assert len(table_row(report, "tracking RMS, median / max [mm]")) == 4  # the note's |...| is escaped
    # The side-by-side table of every servo number is still there, and so is its plot.
    assert table_row(report, "metric")[1:] == ["mpc", "dls"]
    assert "fig_servo_metrics.png" in assert_valid_pngs(report, tmp_path)
