"""Runs the registry: times every item (or the ``--only`` ones), writes ``bench.json``, prints the rows.

bench.json: ``items`` {name: {what, median, p99, n, unit, target, pass[, count][, item's own fields]}},
``comparisons`` (same inputs, side by side), ``paper`` (the paper's figures), the machine, versions and
commit. A run with ``--only`` also holds ``only`` (the names asked for) and cannot update the README.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from experiments.bench.config import BenchConfig
from experiments.bench.item import UNIT_SCALE, Item, stats, time_item
from experiments.bench.registry import COMPARISON_NAMES, COMPARISONS, GROUPS, ITEM_NAMES, WHOLE_TRIAL, BenchRun
from experiments.bench.table import comparison_lines, row, whole_trial_row
from experiments.environment import git_commit, machine_info, versions
from experiments.paper import load_paper_reference
from experiments.results import write_json
from planner.errors import ConfigError
from planner.kinematics import PSM

BENCH_FILE = "bench.json"


def selected_names(only: Sequence[str] | None) -> frozenset[str]:
    """The item and comparison names to run: all of them, or those of ``--only`` (comma- or space-separated)."""
    known = (*ITEM_NAMES, *COMPARISON_NAMES)
    if only is None:
        return frozenset(known)
    names = [n for arg in only for n in arg.split(",") if n]
    if not names:
        raise ConfigError("--only", ",".join(only), f"one or more of {', '.join(known)}")
    for name in names:
        if name not in known:
            raise ConfigError("--only", name, f"an item or comparison name: one of {', '.join(known)}")
    return frozenset(names)


def entry(cfg: BenchConfig, item: Item, samples: np.ndarray) -> dict[str, Any]:
    """The item's block of bench.json: sample statistics, its target and verdict, its count, its extras."""
    out: dict[str, Any] = {"what": item.what, **stats(samples, maximum=False),  # type: ignore[dict-item]
                           "n": int(samples.size), "unit": item.unit, "target": None, "pass": None}
    target = cfg.targets.get(item.name)
    if target is not None:
        to_target = UNIT_SCALE[target.unit] / UNIT_SCALE[item.unit]
        out["target"] = target.as_json()
        out["pass"] = bool(out["median"] * to_target <= target.median_max and out["p99"] * to_target <= target.p99_max)
    if item.count_name:
        c = np.array(item.counts[-samples.size:])
        ok = stats(c[c >= 0], maximum=False) or {"median": None, "p99": None}
        out["count"] = {"name": item.count_name, **ok, "max": int(c.max()), "failures": int((c < 0).sum())}
    if item.extra is not None:
        out.update(item.extra(samples))
    return out


def run(cfg: BenchConfig, out: Path, quick: bool, only: Sequence[str] | None = None) -> dict[str, Any]:
    """Time the registry's items (all, or those named in `only`), write ``out/bench.json``, return it."""
    unknown = sorted(set(cfg.targets) - set(ITEM_NAMES))
    if unknown:
        raise ConfigError(f"targets.{unknown[0]}", unknown[0], f"one of {sorted(ITEM_NAMES)}")
    chosen = selected_names(only)
    t_start = time.perf_counter()
    repeats = cfg.quick_repeats if quick else cfg.repeats
    warmup = min(cfg.warmup, repeats) if quick else cfg.warmup
    bench_run = BenchRun(PSM.default(), cfg.seed, repeats, quick, out)
    results: dict[str, Any] = {}
    # Built group by group, just before they are timed (the simulator's world lives only for its items).
    for group in GROUPS:
        if chosen.isdisjoint(group.names):
            continue
        items = group.build(bench_run)
        if tuple(i.name for i in items) != group.names:
            raise RuntimeError(f"internal: group built {[i.name for i in items]}, registered {group.names}")
        try:
            for item in items:
                if item.name not in chosen:
                    continue
                item.counts.clear()
                results[item.name] = entry(cfg, item, time_item(item, repeats, warmup))
                print(row(item.name, results[item.name]), flush=True)
        finally:
            for item in items:
                if item.finish is not None:
                    item.finish()
    comparisons = {c.name: c.build(bench_run) for c in COMPARISONS if c.name in chosen}
    print("\n".join(comparison_lines(comparisons)), flush=True)
    if WHOLE_TRIAL.name in chosen:
        results[WHOLE_TRIAL.name] = WHOLE_TRIAL.build(bench_run)
        print(whole_trial_row(results[WHOLE_TRIAL.name]), flush=True)
    paper = load_paper_reference()
    report: dict[str, Any] = {
        "items": results, "comparisons": comparisons,
        "paper": {"tracking_fps": paper["tracking_fps"], "task_time_s": paper["task_time_s"],
                  "source": "configs/paper_reference.yaml (D'Ettorre et al., ISMR 2018, real dVRK)"},
        "machine": machine_info(), "versions": versions(), "git_commit": git_commit(),
        "opencv_threads": _cv2_threads(),  # small-window cv2 calls are slower with more threads
        "quick": quick, "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "bench_wall_time_s": time.perf_counter() - t_start}
    if only is not None:
        report["only"] = sorted(chosen)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / BENCH_FILE, report)
    return report


def _cv2_threads() -> int:
    import cv2

    return int(cv2.getNumThreads())
