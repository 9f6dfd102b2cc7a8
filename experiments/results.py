"""Trial results on disk: one JSON line per trial, appended (and flushed) as each trial finishes.

A killed run loses at most the trial in progress, and ``--resume`` skips the trials already written.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

TRIALS_FILE = "trials.jsonl"
CONFIG_FILE = "config_resolved.json"
SUMMARY_FILE = "summary.json"


class TrialLog:
    def __init__(self, run_dir: Path, resume: bool) -> None:
        self.path = run_dir / TRIALS_FILE
        run_dir.mkdir(parents=True, exist_ok=True)
        if not resume and self.path.exists():
            self.path.unlink()
        self.records: list[dict[str, Any]] = self._read() if resume else []
        if resume:  # drop a line cut by a kill, so new records do not append to it
            self.path.write_text("".join(json.dumps(r) + "\n" for r in self.records))

    def _read(self) -> list[dict[str, Any]]:
        if not self.path.exists():
            return []
        records = []
        for line in self.path.read_text().splitlines():
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError:
                break  # a line cut by a kill: that trial is redone
        return records

    @property
    def done(self) -> set[int]:
        return {int(r["trial"]) for r in self.records}

    def append(self, record: dict[str, Any]) -> None:
        with self.path.open("a") as f:
            f.write(json.dumps(record) + "\n")
            f.flush()
            os.fsync(f.fileno())
        self.records.append(record)


def write_json(path: Path, data: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)
