"""``needle-pickup bench``: time every hot path in one process, write ``bench.json``, print a table.

Each item is timed call by call (``perf_counter_ns``) after a warm-up, on inputs drawn from a seeded
set so no call is a cache-friendly repeat. Where a machine-independent count exists (solver
iterations) it is recorded beside the times. Nothing here asserts a timing: CI checks the schema and
the counts. ``--only NAME[,NAME...]`` times a subset (items or comparisons) and marks bench.json so.

Module map:

- `registry`: the one list of items and comparisons, in timing order, with their sizes (``--quick``).
- `runner`: `run` times the registry and writes bench.json; `entry` is one item's block.
- `item`: `Item`, `time_item`, `timed` and `stats`: how everything is timed and summarised.
- `table`: the console rows and the README's table (`markdown_table`, `update_readme`).
- `config`: `BenchConfig` and `Target` (configs/bench.yaml).
- One module per domain: `kinematics` (FK, Jacobians, IK, Ruckig), `grasp` (the grasp plan), `servo`
  (controller steps, the task's control step, MPC vs DLS), `estimation` (perception, detection,
  triangulation, KF), `tracker` (ours vs OpenCV MIL), `simulator` (sim tick, stereo render), `trial`
  (one whole trial, n = 1; a smoke run with ``--quick``).
"""

from __future__ import annotations

from experiments.bench.config import BenchConfig, Target
from experiments.bench.registry import COMPARISON_NAMES, ITEM_NAMES
from experiments.bench.runner import BENCH_FILE, run
from experiments.bench.table import README_END, README_START, markdown_table, update_readme

__all__ = ["BENCH_FILE", "COMPARISON_NAMES", "ITEM_NAMES", "README_END", "README_START", "BenchConfig", "Target",
           "markdown_table", "run", "update_readme"]
