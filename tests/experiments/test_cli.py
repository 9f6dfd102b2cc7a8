"""The main job end to end (small), config validation with key paths, and resumable results."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from experiments.cli import main
from experiments.config import apply_overrides, build, read_yaml
from experiments.kinematics_dry_run import DryRunConfig
from planner.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]
DEFAULT = REPO / "configs" / "kinematics_dry_run.yaml"


def test_default_job_writes_results_and_picture(tmp_path: Path) -> None:
    assert main(["run", str(DEFAULT), "--set", "trials=3", "--out", str(tmp_path)]) == 0
    lines = (tmp_path / "trials.jsonl").read_text().splitlines()
    assert [json.loads(x)["trial"] for x in lines] == [0, 1, 2]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["trials"] == 3
    assert summary["tip_error_at_grasp_mm"]["max"] < 1e-3
    assert summary["peak_velocity_fraction"]["max"] <= 1.0
    assert yaml.safe_load((tmp_path / "config.yaml").read_text())["trials"] == 3
    assert (tmp_path / "dry_run.png").stat().st_size > 10_000


def test_resume_keeps_finished_trials(tmp_path: Path) -> None:
    assert main(["run", str(DEFAULT), "--set", "trials=2", "--out", str(tmp_path)]) == 0
    log = tmp_path / "trials.jsonl"
    first = log.read_text().splitlines()
    log.write_text("\n".join(first) + "\n" + '{"trial": 2, "cut by a ki')  # a run killed mid-write
    assert main(["run", str(DEFAULT), "--set", "trials=4", "--out", str(tmp_path), "--resume"]) == 0
    lines = log.read_text().splitlines()
    assert lines[:2] == first
    assert [json.loads(x)["trial"] for x in lines] == [0, 1, 2, 3]


@pytest.mark.parametrize(
    ("override", "key_path", "value", "allowed"),
    [("trials=0", "trials", 0, "an integer in [1, 10000]"), ("trials=2.5", "trials", 2.5, "an integer in [1, 10000]"),
     ("seed=abc", "seed", "abc", "an integer in [0, 2147483647]"),
     ("control_rate_hz=-1", "control_rate_hz", -1, "a number in [1, 10000]"),
     ("job=fly", "job", "fly", "one of ['kinematics_dry_run']")],
)
def test_bad_values_name_the_key(override: str, key_path: str, value: object, allowed: str) -> None:
    doc = apply_overrides(read_yaml(DEFAULT), [override])
    with pytest.raises(ConfigError) as info:
        build(DryRunConfig, doc)
    assert (info.value.key_path, info.value.value, info.value.allowed) == (key_path, value, allowed)


def test_unknown_keys_are_refused() -> None:
    with pytest.raises(ConfigError) as info:
        apply_overrides(read_yaml(DEFAULT), ["trails=3"])
    assert info.value.key_path == "trails"
    with pytest.raises(ConfigError) as info:
        build(DryRunConfig, {**read_yaml(DEFAULT), "colour": "red"})
    assert (info.value.key_path, info.value.value) == ("colour", "red")
    assert info.value.allowed.startswith("one of the known keys ['job', 'seed', 'trials', ")


def test_cli_reports_config_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", str(DEFAULT), "--set", "trials=-3", "--out", str(tmp_path)]) == 2
    assert "trials" in capsys.readouterr().err


def test_python_dash_m_is_the_same_entry_point() -> None:
    out = subprocess.run([sys.executable, "-m", "experiments", "--help"], capture_output=True, text=True,
                         check=True, cwd=REPO)
    assert "needle-pickup" in out.stdout
    assert "run" in out.stdout


def test_report_rebuilds_summary_and_report_from_the_trials_alone(tmp_path: Path) -> None:
    from experiments.config import as_dict
    from experiments.results import write_config
    from experiments.trial import TrialConfig

    cfg = build(TrialConfig, read_yaml(REPO / "configs" / "approach_grasp_40.yaml"))
    write_config(tmp_path, as_dict(cfg))
    records = [{"trial": i, "controller": "mpc", "outcome": outcome, "held": outcome == "success",
                "task_completed": outcome == "success", "tip_error_mm": 1.0 + i, "tip_error_ws_mm": [1.0 + i, 0.0, 0.0],
                "task_time_s": 4.0, "end_reason": "scripted", "calibration": {}}
               for i, outcome in enumerate(["success", "success", "miss"])]
    (tmp_path / "trials.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    assert main(["report", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert (summary["n_trials"], summary["n_success"], summary["n_miss"]) == (3, 2, 1)
    assert summary["tip_error_mm"]["mean"] == pytest.approx(2.0)
    report = (tmp_path / "report.md").read_text()
    assert "| success / trials | 32 / 40 (80.0 %) | 2 / 3 (66.7 %)" in report
    assert (tmp_path / "fig_tip_error_per_axis.png").is_file()


def test_report_of_a_folder_without_a_run_is_a_typed_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["report", str(tmp_path)]) == 2
    assert "config.yaml" in capsys.readouterr().err
