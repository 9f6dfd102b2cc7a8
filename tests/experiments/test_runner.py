"""The trial runner: serial and pooled runs give the same records, each written once, errors recorded,
resume runs exactly the missing trials, Ctrl-C stops cleanly."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from experiments.results import TrialLog, read_records
from experiments.runner import Interrupted, Progress, RunOptions, execute
from planner.errors import ConfigError


@dataclass(frozen=True)
class SquareSpec:
    """A picklable worker recipe: trial k's result is k^2 (3 raises; `interrupt_at` raises Ctrl-C)."""

    interrupt_at: int = -1

    def build(self) -> SquareWorker:
        return SquareWorker(self.interrupt_at)


class SquareWorker:
    def __init__(self, interrupt_at: int) -> None:
        self.interrupt_at = interrupt_at

    def run(self, key: int) -> dict[str, Any]:
        if key == self.interrupt_at:
            raise KeyboardInterrupt
        if key == 3:
            raise ValueError("trial 3 is broken")
        return {"trial": key, "outcome": "success" if key % 2 else "fail", "value": key * key}

    def close(self) -> None:
        pass


def base(key: int) -> dict[str, Any]:
    return {"trial": key}


def _run(tmp: Path, keys: list[int], options: RunOptions, spec: SquareSpec | None = None) -> TrialLog:
    log = TrialLog(tmp, options.resume)
    todo = [k for k in keys if k not in log.done]
    execute(spec or SquareSpec(), todo, base, log, options, Progress(len(keys), len(log.records), str))
    return log


def _by_trial(records: list[dict[str, Any]]) -> dict[int, dict[str, Any]]:
    out = {}
    for r in records:
        assert r["trial"] not in out, f"trial {r['trial']} written twice"
        out[r["trial"]] = {k: v for k, v in r.items() if k != "error"}
    return out


def test_pool_and_serial_runs_write_the_same_records_once(tmp_path: Path) -> None:
    keys = list(range(6))
    serial = _run(tmp_path / "serial", keys, RunOptions())
    pooled = _run(tmp_path / "pool", keys, RunOptions(workers=2))
    assert _by_trial(read_records(tmp_path / "serial")) == _by_trial(read_records(tmp_path / "pool"))
    assert sorted(r["trial"] for r in serial.records) == keys
    broken = next(r for r in pooled.records if r["trial"] == 3)
    assert broken["outcome"] == "error"
    assert "ValueError: trial 3 is broken" in broken["error"]
    assert "Traceback" in broken["error"]  # the traceback is kept, the run went on
    assert next(r for r in pooled.records if r["trial"] == 5)["value"] == 25


def test_resume_runs_only_the_missing_trials(tmp_path: Path) -> None:
    _run(tmp_path, [0, 1, 2], RunOptions())
    # A kill in the middle of writing trial 3's line: the cut line is dropped, trial 3 is redone.
    with (tmp_path / "trials.jsonl").open("a") as f:
        f.write('{"trial": 3, "outc')
    log = _run(tmp_path, list(range(6)), RunOptions(resume=True))
    lines = (tmp_path / "trials.jsonl").read_text().splitlines()
    assert [json.loads(line)["trial"] for line in lines] == [0, 1, 2, 3, 4, 5]
    assert len(log.records) == 6


def test_ctrl_c_keeps_finished_trials_and_raises_interrupted(tmp_path: Path) -> None:
    with pytest.raises(Interrupted):
        _run(tmp_path, list(range(6)), RunOptions(), SquareSpec(interrupt_at=2))
    assert [r["trial"] for r in read_records(tmp_path)] == [0, 1]
    log = _run(tmp_path, list(range(6)), RunOptions(resume=True))
    assert sorted(r["trial"] for r in log.records) == list(range(6))


def test_bad_options_name_the_flag() -> None:
    with pytest.raises(ConfigError) as info:
        RunOptions(workers=0)
    assert info.value.key_path == "--workers"
    with pytest.raises(ConfigError) as info:
        RunOptions(backend="slurm")  # type: ignore[arg-type]
    assert info.value.key_path == "--backend"


def test_ray_backend(tmp_path: Path) -> None:
    """The same trials on Ray actors (an optional extra: skipped when Ray is not installed)."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        log = _run(tmp_path / "ray", list(range(6)), RunOptions(workers=2, backend="ray"))
    finally:
        ray.shutdown()
    serial = _run(tmp_path / "serial", list(range(6)), RunOptions())
    assert _by_trial(log.records) == _by_trial(serial.records)
