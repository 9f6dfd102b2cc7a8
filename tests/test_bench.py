"""`needle-pickup bench --quick` writes a complete bench.json (schema only: CI asserts no timings)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from experiments.bench import README_END, README_START, BenchConfig, markdown_table, run, update_readme
from experiments.cli import main
from experiments.config import build, read_yaml
from planner.errors import ConfigError

REPO = Path(__file__).resolve().parent.parent
REQUIRED_ITEMS = {"fk_numpy", "fk_pinocchio", "jacobian_numpy", "analytic_ik", "dls_ik", "ruckig_7dof",
                  "mpc_step_n10", "mpc_step_n20", "dls_step", "grasp_plan", "perception_640x480",
                  "perception_1280x1024"}


def test_quick_bench_schema(tmp_path: Path) -> None:
    assert main(["bench", "--quick", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "bench.json").read_text())
    assert REQUIRED_ITEMS <= set(report["items"])
    for name, item in report["items"].items():
        assert {"median", "p99", "n", "unit", "target", "pass"} <= set(item), name
        assert 0.0 < item["median"] <= item["p99"], name
        assert item["n"] >= 10
        assert (item["target"] is None) == (item["pass"] is None), name
    assert report["items"]["analytic_ik"]["target"]["median_max"] == 20.0
    assert report["items"]["mpc_step_n10"]["target"]["p99_max"] == 2.0
    # The machine-independent count: DLS converges from every benchmark seed.
    assert report["items"]["dls_ik"]["count"]["failures"] == 0
    assert {"cpu", "cores"} <= set(report["machine"])
    assert report["versions"]["ruckig"] != "not installed"
    assert report["git_commit"]


def test_unknown_target_is_a_config_error(tmp_path: Path) -> None:
    doc = read_yaml(REPO / "configs" / "bench.yaml")
    doc["targets"]["warp_drive"] = {"unit": "us", "median_max": 1.0}
    with pytest.raises(ConfigError) as info:
        run(build(BenchConfig, doc), tmp_path, quick=True)
    assert info.value.key_path == "targets.warp_drive"


def test_readme_table_is_replaced_between_markers(tmp_path: Path) -> None:
    report = {"machine": {"cpu": "cpu", "cores": 2}, "git_commit": "abc", "date": "2026-01-01",
              "items": {"x": {"what": "w", "median": 1.0, "p99": 2.0, "unit": "us", "target": None, "pass": None}}}
    readme = tmp_path / "README.md"
    readme.write_text(f"a\n{README_START}\nold\n{README_END}\nb\n")
    update_readme(readme, report)
    text = readme.read_text()
    assert "old" not in text
    assert markdown_table(report) in text
    assert text.startswith("a\n")
    assert text.endswith("b\n")
