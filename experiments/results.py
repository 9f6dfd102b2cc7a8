"""Trial results on disk: one JSON line per trial, appended (and flushed) as each trial finishes.

A killed run loses at most the trial in progress, and ``--resume`` skips the trials already written.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Hashable
from pathlib import Path
from typing import Any

import yaml

TRIALS_FILE = "trials.jsonl"
CONFIG_FILE = "config.yaml"  # the resolved config of the run (defaults filled in)
SUMMARY_FILE = "summary.json"
ENVIRONMENT_FILE = "environment.json"  # machine, versions and commit of the run (for rebuilt reports)


def trial_index(record: dict[str, Any]) -> Hashable:
    return int(record["trial"])


class TrialLog:
    """`key(record)` identifies a trial (default: its index; the ablation adds the controller)."""

    def __init__(self, run_dir: Path, resume: bool,
                 key: Callable[[dict[str, Any]], Hashable] = trial_index) -> None:
        self.key = key
        self.path = run_dir / TRIALS_FILE
        run_dir.mkdir(parents=True, exist_ok=True)
        if not resume and self.path.exists():
            self.path.unlink()
        self.records: list[dict[str, Any]] = self._read() if resume else []
        if resume:  # drop a line cut by a kill, so new records do not append to it
            self.path.write_text("".join(json.dumps(r) + "\n" for r in self.records))

    def _read(self) -> list[dict[str, Any]]:
        return read_records(self.path.parent)

    @property
    def done(self) -> set[Hashable]:
        return {self.key(r) for r in self.records}

    def append(self, record: dict[str, Any]) -> None:
        with self.path.open("a") as f:
            f.write(json.dumps(record) + "\n")
            f.flush()
            os.fsync(f.fileno())
        self.records.append(record)


def read_records(run_dir: Path) -> list[dict[str, Any]]:
    """The finished trials of a run directory, in file order (a line cut by a kill ends the list: that
    trial is redone on resume)."""
    path = run_dir / TRIALS_FILE
    if not path.exists():
        return []
    records = []
    for line in path.read_text().splitlines():
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return records


def write_config(run_dir: Path, config: dict[str, Any]) -> None:
    """The resolved config as YAML in `run_dir` (`CONFIG_FILE`); tuples become lists."""
    run_dir.mkdir(parents=True, exist_ok=True)
    tmp = run_dir / (CONFIG_FILE + ".tmp")
    tmp.write_text(yaml.safe_dump(json.loads(json.dumps(config)), sort_keys=False))
    tmp.replace(run_dir / CONFIG_FILE)


def read_config(run_dir: Path) -> dict[str, Any]:
    """The resolved config a run saved (`write_config`)."""
    doc = yaml.safe_load((run_dir / CONFIG_FILE).read_text())
    return doc if isinstance(doc, dict) else {}


def write_json(path: Path, data: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)
