"""The paper's Table I job (experiments/path_planning.py): config errors, pure helpers, a small run, resume."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from experiments.cli import JOBS, main
from experiments.config import apply_overrides, build, read_yaml
from experiments.paper import Table1
from experiments.path_planning import (
    ROW5_INDEX,
    TABLE_FILE,
    PathPlanningConfig,
    summarise,
    table_rows,
    target_for,
)
from planner.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "configs" / "path_planning_15.yaml"
# Fields that legitimately differ between two runs of the same config (machine time).
NONDETERMINISTIC = {"wall_time_s"}


def test_config_is_registered_and_valid() -> None:
    assert JOBS["path_planning"][0] is PathPlanningConfig
    cfg = build(PathPlanningConfig, read_yaml(CONFIG))
    assert cfg.trials == 15
    assert cfg.sim_config == "sim_gap.yaml"


@pytest.mark.parametrize(("override", "key_path"),
                         [("needle=floating", "needle"), ("settle_s=-1", "settle_s"), ("trials=0", "trials"),
                          ("row5_typo_check=maybe", "row5_typo_check"), ("jaw_open_rad=3", "jaw_open_rad")])
def test_bad_values_name_the_key(override: str, key_path: str) -> None:
    with pytest.raises(ConfigError) as info:
        build(PathPlanningConfig, apply_overrides(read_yaml(CONFIG), [override]))
    assert info.value.key_path == key_path


def test_targets_are_table1_rows_and_the_row5_check_is_separate() -> None:
    table = Table1.load()
    assert table.ideal.shape == (15, 3)
    # The paper's own error column is |ideal - reached| (eq. 8) to its printed 0.1 mm rounding.
    assert np.abs(np.linalg.norm(table.ideal - table.reached, axis=1) - table.error).max() < 0.6e-3
    row, variant, p = target_for(table, 16, 15)
    assert (row, variant) == (1, "as_printed")
    np.testing.assert_array_equal(p, table.ideal[1])
    row, variant, p = target_for(table, 15, 15)
    assert (row, variant) == (ROW5_INDEX, "row5_x_typo_check")
    assert p[0] == pytest.approx(-0.0108)
    np.testing.assert_array_equal(p[1:], table.ideal[ROW5_INDEX, 1:])


def _record(trial: int, row: int, variant: str, true_err: float, axis_err: list[float]) -> dict[str, Any]:
    return {"trial": trial, "table1_row": row, "variant": variant, "reachable": True,
            "ideal_rc_mm": [1.0, 2.0, -150.0], "paper_reached_rc_mm": [1.5, 2.0, -150.0], "paper_error_mm": 0.5,
            "reached_nominal_rc_mm": [1.0, 2.0, -150.0], "reached_true_rc_mm": [1.0, 2.0, -150.0 + true_err],
            "nominal_error_mm": 0.0, "true_error_mm": true_err, "true_error_rc_mm": axis_err,
            "true_error_at_path_end_mm": true_err, "max_path_tracking_error_mm": 0.1, "path_duration_s": 1.5}


def test_summary_and_table_count_the_printed_rows_only() -> None:
    cfg = build(PathPlanningConfig, read_yaml(CONFIG))
    records = [_record(0, 1, "as_printed", 1.0, [0.0, 0.0, 1.0]), _record(1, 5, "as_printed", 3.0, [0.0, -3.0, 0.0]),
               _record(2, 5, "row5_x_typo_check", 100.0, [100.0, 0.0, 0.0])]
    s = summarise(records, Table1.load(), cfg)
    assert s["n_trials"] == 2
    assert s["true_error_mm"]["mean"] == pytest.approx(2.0)
    assert s["true_error_mm"]["max"] == pytest.approx(3.0)
    assert s["true_error_per_axis_mm"]["y"] == {"mean": pytest.approx(1.5), "max": pytest.approx(3.0)}
    assert s["without_row5"]["true_error_mm"]["mean"] == pytest.approx(1.0)
    assert s["row5_typo_check"][0]["true_error_mm"] == 100.0
    assert s["paper_error_mm"] == {"mean": 3.2, "max": pytest.approx(8.1)}
    lines = table_rows(records)
    assert len(lines) == 2 + 3
    assert "x typo check" in lines[-1]
    assert "| 2 | 5 |" in lines[3]
    assert "3.00 |" in lines[3]


def _run(tmp_path: Path, *extra: str) -> list[dict[str, Any]]:
    args = ["run", str(CONFIG), "--out", str(tmp_path), "--set", "settle_s=0.1", *extra]
    assert main(args) == 0
    return [json.loads(x) for x in (tmp_path / "trials.jsonl").read_text().splitlines()]


def test_small_run_ideal_and_gap(tmp_path: Path) -> None:
    ideal = _run(tmp_path / "ideal", "--set", "trials=2", "--set", "row5_typo_check=false",
                 "--set", "sim_config=sim_default.yaml")
    for r in ideal:  # no gap: the true tip is the nominal reading, both on the ideal position
        assert r["nominal_error_mm"] < 1e-3
        np.testing.assert_allclose(r["reached_true_rc_mm"], r["reached_nominal_rc_mm"], atol=1e-6)
    gap = _run(tmp_path / "gap", "--set", "trials=1")
    assert [(r["table1_row"], r["variant"]) for r in gap] == [(1, "as_printed"), (5, "row5_x_typo_check")]
    for r in gap:  # the gap is invisible to the nominal reading and visible at the true tip
        assert r["nominal_error_mm"] < 1e-3
        assert r["true_error_mm"] > 0.1
    summary = json.loads((tmp_path / "gap" / "summary.json").read_text())
    assert summary["true_error_mm"]["mean"] == pytest.approx(gap[0]["true_error_mm"])
    assert "environment" in summary
    assert summary["config"]["trials"] == 1
    assert "| 1 | 1 |" in (tmp_path / "gap" / TABLE_FILE).read_text()


def test_resume_loses_and_duplicates_nothing(tmp_path: Path) -> None:
    fresh = _run(tmp_path / "fresh", "--set", "trials=3")
    out = tmp_path / "killed"
    first = _run(out, "--set", "trials=3")
    log = out / "trials.jsonl"
    kept = log.read_text().splitlines()[:1]
    log.write_text(kept[0] + "\n" + '{"trial": 1, "cut by a ki')  # a run killed while writing repetition 1
    resumed = _run(out, "--set", "trials=3", "--resume")
    assert log.read_text().splitlines()[0] == kept[0]
    assert [r["trial"] for r in resumed] == [0, 1, 2, 3]
    assert len(first) == len(resumed)
    for a, b in zip(fresh, resumed, strict=True):  # the same repetitions, the same numbers
        assert {k: v for k, v in a.items() if k not in NONDETERMINISTIC} == \
               {k: v for k, v in b.items() if k not in NONDETERMINISTIC}
