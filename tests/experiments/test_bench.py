"""`needle-pickup bench --quick` writes a complete bench.json (schema and machine-independent counts: CI
asserts no timings); `--only` times a subset with the same counts."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from experiments.bench import (
    COMPARISON_NAMES,
    ITEM_NAMES,
    README_END,
    README_START,
    BenchConfig,
    markdown_table,
    run,
    update_readme,
)
from experiments.cli import main
from experiments.config import build, read_yaml
from planner.errors import ConfigError
from servo.config import MPCConfig

REPO = Path(__file__).resolve().parents[2]
# Written out (not taken from experiments.bench), so that dropping an item fails here.
REQUIRED_ITEMS = {"fk_numpy", "fk_casadi", "fk_pinocchio", "jacobian_numpy", "jacobian_pinocchio", "analytic_ik",
                  "dls_ik", "ruckig_7dof", "ruckig_path_3step", "mpc_step_n10", "mpc_step_n20", "dls_step",
                  "mpc_step_predicted_n10",
                  "control_step", "grasp_plan", "perception_640x480", "perception_1280x1024",
                  "perception_markers_640x480", "perception_markers_wire_640x480", "perception_wire_640x480",
                  "tool_feedback_frame_640x480", "marker_detection_640x480", "triangulation_3pts", "kf_step",
                  "sim_step", "stereo_render_640x480", "whole_trial"}
SINGLE_RUN_ITEMS = {"whole_trial"}  # n = 1 by design (one whole trial)
# Items whose counts do not depend on what ran before them in the process (each builds its own inputs).
ISOLATED = ("dls_ik", "mpc_step_n10", "control_step", "kf_step")


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """One full `bench --quick` run for the module: its folder and its bench.json."""
    out = tmp_path_factory.mktemp("bench")
    assert main(["bench", "--quick", "--out", str(out)]) == 0
    return out, json.loads((out / "bench.json").read_text())


def test_item_list_is_complete() -> None:
    assert set(ITEM_NAMES) == REQUIRED_ITEMS
    assert len(ITEM_NAMES) == len(REQUIRED_ITEMS)  # each registered once
    assert set(COMPARISON_NAMES) == {"marker_tracker", "mpc_vs_dls"}


def test_quick_bench_schema(quick: tuple[Path, dict]) -> None:
    tmp_path, report = quick
    assert "only" not in report
    items = report["items"]
    assert set(items) == REQUIRED_ITEMS
    for name, item in items.items():
        assert {"median", "p99", "n", "unit", "target", "pass"} <= set(item), name
        assert 0.0 < item["median"] <= item["p99"], name
        assert item["n"] == 1 if name in SINGLE_RUN_ITEMS else item["n"] >= 10, name
        assert (item["target"] is None) == (item["pass"] is None), name
    assert items["analytic_ik"]["target"]["median_max"] == 20.0
    assert items["mpc_step_n10"]["target"]["p99_max"] == 2.0
    assert items["control_step"]["target"]["median_max"] == 1.0
    assert items["sim_step"]["target"]["median_max"] == 0.2
    # Machine-independent counts: DLS converges from every benchmark seed; every control tick is an MPC
    # solve that OSQP solved, and the task stayed in FOLLOW; the detector finds the 3 markers in every frame;
    # the filter fuses every frame.
    assert items["dls_ik"]["count"]["failures"] == 0
    assert items["dls_ik"]["count"]["max"] <= 10  # Newton-like steps from within 0.2 rad
    # Every MPC step of the controller items is an OSQP solve (no DLS fallback), within the iteration cap.
    for name in ("mpc_step_n10", "mpc_step_n20"):
        count = items[name]["count"]
        assert count["name"] == "osqp_iterations", name
        assert count["failures"] == 0, name
        assert 1 <= count["median"] <= count["max"] <= MPCConfig().max_iter, name
    control = items["control_step"]
    assert control["count"]["failures"] == 0
    assert control["osqp_status"] == {"solved": control["n"]}
    assert control["stayed_in_follow"]
    assert items["marker_detection_640x480"]["count"]["failures"] == 0
    for name in ("perception_markers_640x480", "perception_markers_wire_640x480", "perception_wire_640x480"):
        # a pose in every MuJoCo frame
        assert items[name]["count"]["failures"] == 0, name
    assert items["tool_feedback_frame_640x480"]["count"]["failures"] == 0  # no correction refused
    assert items["kf_step"]["count"] == {"name": "points_fused", "median": 6.0, "p99": 6.0, "max": 6, "failures": 0}
    # The simulator ticks without rendering; its real-time factor is period / median.
    sim = items["sim_step"]
    assert sim["camera_rendering"] is False
    assert sim["physics_steps_per_tick"] == 2
    assert sim["real_time_factor"] == pytest.approx(sim["period_ms"] / sim["median"])
    # The whole trial ran (a smoke run in --quick) and reports its own wall and sim time.
    trial = items["whole_trial"]
    assert trial["smoke_run"] is True
    assert trial["unit"] == "s"
    assert trial["sim_time_s"] > 0.0
    assert trial["real_time_factor"] == pytest.approx(trial["sim_time_s"] / trial["median"])
    assert (tmp_path / "whole_trial" / "trials.jsonl").is_file()
    # Side by side on the same inputs.
    tracker = report["comparisons"]["marker_tracker"]
    assert tracker["ours"]["views"] == tracker["mil"]["views"] == 6 * tracker["timed_frames"]
    assert tracker["mil"]["available"] is True  # cv2.TrackerMIL is in opencv-python-headless 5.x
    assert tracker["ours"]["lost_views"] == 0
    # Sub-pixel centroids on an unoccluded synthetic needle (the detector's weighted centroid).
    assert tracker["ours"]["centroid_error_px"]["p95"] < 0.5
    for name in ("mpc", "dls"):
        same = report["comparisons"]["mpc_vs_dls"]["same_states"][name]
        loop = report["comparisons"]["mpc_vs_dls"]["closed_loop"][name]
        assert same["error_closed_per_step_um"]["median"] > 0.0, name  # each step moves toward the target
        assert loop["tip_error_mm"]["median"] < 5.0, name  # both follow the 20 mm/s path
    assert report["comparisons"]["mpc_vs_dls"]["same_states"]["mpc"]["osqp_iterations"]["fallbacks"] == 0
    assert report["paper"] == {"tracking_fps": 8.0, "task_time_s": 8.0, "source": report["paper"]["source"]}
    assert {"cpu", "cores"} <= set(report["machine"])
    assert report["versions"]["ruckig"] != "not installed"
    assert report["git_commit"]
    table = markdown_table(report)
    assert "**8 fps**" in table
    assert "**8 s**" in table
    assert "SMOKE RUN" in table


def test_only_times_just_those_items_with_the_same_counts(quick: tuple[Path, dict], tmp_path: Path) -> None:
    """`--only` (comma- or space-separated) times only the named items, marks bench.json, and cannot
    update the README; each item's counts equal those of the full run (same inputs, same solver work)."""
    _, full = quick
    argv = ["bench", "--quick", "--out", str(tmp_path), "--only", ",".join(ISOLATED[:2]), *ISOLATED[2:]]
    assert main(argv) == 0
    report = json.loads((tmp_path / "bench.json").read_text())
    assert set(report["items"]) == set(ISOLATED)
    assert report["comparisons"] == {}
    assert report["only"] == sorted(ISOLATED)
    for name in ISOLATED:
        assert report["items"][name]["count"] == full["items"][name]["count"], name
    readme = tmp_path / "README.md"
    readme.write_text(f"{README_START}\n{README_END}\n")
    with pytest.raises(ConfigError) as info:
        update_readme(readme, report)
    assert info.value.key_path == "--update-readme"


def test_only_an_unknown_name_is_a_config_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = build(BenchConfig, read_yaml(REPO / "configs" / "bench.yaml"))
    with pytest.raises(ConfigError) as info:
        run(cfg, tmp_path, quick=True, only=["dls_ik,warp_drive"])
    assert (info.value.key_path, info.value.value) == ("--only", "warp_drive")
    assert "mpc_vs_dls" in info.value.allowed
    assert main(["bench", "--quick", "--out", str(tmp_path), "--only", "warp_drive"]) == 2
    assert "warp_drive" in capsys.readouterr().err
    assert not (tmp_path / "bench.json").exists()


def test_unknown_target_is_a_config_error(tmp_path: Path) -> None:
    doc = read_yaml(REPO / "configs" / "bench.yaml")
    doc["targets"]["warp_drive"] = {"unit": "us", "median_max": 1.0}
    with pytest.raises(ConfigError) as info:
        run(build(BenchConfig, doc), tmp_path, quick=True)
    assert info.value.key_path == "targets.warp_drive"


def test_readme_table_is_replaced_between_markers(tmp_path: Path) -> None:
    report = {"machine": {"cpu": "cpu", "cores": 2}, "git_commit": "abc", "date": "2026-01-01",
              "items": {"x": {"what": "w", "median": 1.0, "p99": 2.0, "unit": "us", "target": None, "pass": None},
                        "perception_640x480": {"what": "w", "median": 4.0, "p99": 5.0, "unit": "ms", "target": None,
                                               "pass": None},
                        "whole_trial": {"what": "w", "median": 20.0, "p99": 20.0, "n": 1, "unit": "s", "target": None,
                                        "pass": None, "sim_time_s": 5.0, "real_time_factor": 0.25,
                                        "task_time_s": 3.5, "outcome": "success", "smoke_run": False}}}
    readme = tmp_path / "README.md"
    readme.write_text(f"a\n{README_START}\nold\n{README_END}\nb\n")
    update_readme(readme, report)
    text = readme.read_text()
    assert "old" not in text
    assert markdown_table(report) in text
    assert text.startswith("a\n")
    assert text.endswith("b\n")


def test_readme_table_sets_our_rate_and_task_time_beside_the_papers() -> None:
    report = {"machine": {"cpu": "cpu", "cores": 2}, "git_commit": "abc", "date": "2026-01-01",
              "items": {"perception_640x480": {"what": "w", "median": 4.0, "p99": 5.0, "unit": "ms", "target": None,
                                               "pass": None},
                        "whole_trial": {"what": "w", "median": 20.0, "p99": 20.0, "n": 1, "unit": "s", "target": None,
                                        "pass": None, "sim_time_s": 5.0, "real_time_factor": 0.25,
                                        "task_time_s": 3.5, "outcome": "success", "smoke_run": False}}}
    table = markdown_table(report)  # no "paper" block: read from configs/paper_reference.yaml
    rate = next(line for line in table.splitlines() if line.startswith("| needle tracking rate"))
    task = next(line for line in table.splitlines() if line.startswith("| task time"))
    assert "**8 fps**" in rate
    assert "**250 Hz**" in rate  # 1 / 4 ms
    assert "**8 s**" in task
    assert "**3.5 s**" in task
    assert "0.25" in task
    assert "SMOKE RUN" not in table
