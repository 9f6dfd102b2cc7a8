"""The PNG figures of ``report.md``: tool-tip error per axis, outcomes beside the paper's, task time,
estimation error at plan, and the servo metrics of an ablation. matplotlib's Agg canvas, no pyplot.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np
from matplotlib.figure import Figure  # no pyplot: the Agg canvas, no global backend state
from matplotlib.patches import Patch

from experiments.report_format import COMPARED, fmt_num, is_number, is_vec3, lookup


def _legend(ax: Any) -> None:
    if ax.get_legend_handles_labels()[0]:  # nothing plotted (no data): no empty legend
        ax.legend(fontsize=8)


def _colours(names: Iterable[str]) -> dict[str, str]:
    return {n: f"C{k}" for k, n in enumerate(names)}


def plot_tip_axes(groups: dict[str, list[dict[str, Any]]]) -> Figure:
    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.add_subplot()
    names = list(groups)
    width = 0.8 / max(len(names), 1)
    colours = _colours(names)
    for g, name in enumerate(names):
        errs = np.array([r["tip_error_ws_mm"] for r in groups[name] if is_vec3(r.get("tip_error_ws_mm"))],
                        dtype=float).reshape(-1, 3)
        pos = np.arange(3) + (g - (len(names) - 1) / 2) * width
        if len(errs):
            bp = ax.boxplot([errs[:, k] for k in range(3)], positions=pos, widths=width * 0.8, patch_artist=True,
                            manage_ticks=False)
            for box in bp["boxes"]:
                box.set(facecolor=colours[name], alpha=0.4)
            for k in range(3):
                ax.plot(np.full(len(errs), pos[k]), errs[:, k], ".", c=colours[name], ms=4)
        ax.plot([], [], "s", c=colours[name], alpha=0.6, label=f"{name} (n = {len(errs)})")
    ax.axhline(0.0, c="k", lw=0.5)
    ax.set_xticks(range(3), ["x", "y", "z"])
    ax.set(ylabel="tool-tip error [mm] (true tip - planned grasp, /ws)",
           title="Tool-tip error per axis at the grasp (cf. the paper's Fig. 6a)")
    _legend(ax)
    return fig


def plot_outcomes(blocks: dict[str, dict[str, Any]], paper: dict[str, Any]) -> Figure:
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.add_subplot()
    ag = lookup(paper, "approach_grasp") or {}
    series: list[tuple[str, list[float | None], float | None]] = [
        ("paper", [ag.get(pk) if pk is not None else None for _c, _k, pk in COMPARED], ag.get("trials"))]
    series += [(f"ours ({n})", [b.get(k) for _c, k, _pk in COMPARED], b.get("n_trials")) for n, b in blocks.items()]
    width = 0.8 / len(series)
    handles: list[Patch] = []
    for s, (label, counts, n) in enumerate(series):
        x = np.arange(len(COMPARED)) + (s - (len(series) - 1) / 2) * width
        colour = "0.6" if s == 0 else f"C{s - 1}"
        handles.append(Patch(color=colour, label=f"{label}, n = {fmt_num(n)}"))
        for k, c in enumerate(counts):
            if is_number(c) and is_number(n) and n > 0:
                ax.bar(x[k], 100.0 * c / n, width * 0.9, color=colour)
                ax.annotate(f"{c:g}/{n:g}", (x[k], 100.0 * c / n), ha="center", va="bottom", fontsize=7)
    ax.set_xticks(range(len(COMPARED)), [c.replace("_", " ") for c, _k, _pk in COMPARED])
    ax.set(ylabel="trials [%]", title="Outcome classes and suture-ready (labels: count / trials); "
                                      "the paper has only 3 classes")
    ax.legend(handles=handles, fontsize=8)
    return fig


def plot_task_time(groups: dict[str, list[dict[str, Any]]], paper: dict[str, Any]) -> Figure:
    fig = Figure(figsize=(7, 4), layout="constrained")
    ax = fig.add_subplot()
    colours = _colours(groups)
    times = {name: [float(r["task_time_s"]) for r in recs if is_number(r.get("task_time_s"))]
             for name, recs in groups.items()}
    pooled = [t for ts in times.values() for t in ts]
    # Shared bins, so the groups compare bar for bar: 5 to 20 of them, about one per trial.
    bins = np.histogram_bin_edges(pooled, bins=max(5, min(20, len(pooled)))) if pooled else 5
    for name, t in times.items():
        if t:
            ax.hist(t, bins=bins, alpha=0.5, color=colours[name], label=f"{name} (n = {len(t)})")
    if is_number(paper.get("task_time_s")):
        ax.axvline(float(paper["task_time_s"]), c="k", ls="--", label=f"paper: {paper['task_time_s']:g} s")
    ax.set(xlabel="task time [s] (end of following to verified grasp, sim time)", ylabel="trials",
           title="Task time")
    _legend(ax)
    return fig


def plot_estimation(groups: dict[str, list[dict[str, Any]]]) -> Figure:
    fig = Figure(figsize=(9, 4), layout="constrained")
    axes = fig.subplots(1, 2)
    colours = _colours(groups)
    for name, recs in groups.items():
        for ax, key in zip(axes, ("position_error_mm", "rotation_error_deg"), strict=True):
            pts = [(r.get("trial"), (r.get("estimation_error_at_plan") or {}).get(key)) for r in recs]
            pts = [(float(i), float(v)) for i, v in pts if is_number(i) and is_number(v)]
            if pts:
                ax.plot(*zip(*pts, strict=True), "o", c=colours[name], label=f"{name} (n = {len(pts)})")
    axes[0].set(xlabel="trial", ylabel="centre position error [mm]", title="needle position error at plan")
    axes[1].set(xlabel="trial", ylabel="rotation error [deg]", title="needle rotation error at plan")
    for ax in axes:
        ax.set_ylim(bottom=0.0)
        _legend(ax)
    return fig


def plot_servo(keys: list[str], names: list[str], summary_metrics: dict[str, dict[str, float]],
                trial_metrics: dict[str, list[dict[str, float]]]) -> Figure:
    cols = min(3, len(keys))
    rows = math.ceil(len(keys) / cols)
    fig = Figure(figsize=(4.0 * cols, 3.0 * rows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    for ax, key in zip(axes, keys, strict=False):
        for g, name in enumerate(names):
            per_trial = [m[key] for m in trial_metrics[name] if key in m]
            if per_trial:
                ax.boxplot([per_trial], positions=[g], widths=0.6, manage_ticks=False)
                ax.plot(np.full(len(per_trial), g), per_trial, ".", c=f"C{g}", ms=4)
            elif key in summary_metrics[name]:
                v = summary_metrics[name][key]
                ax.bar(g, v, 0.6, color=f"C{g}")
                ax.annotate(fmt_num(v), (g, v), ha="center", va="bottom", fontsize=8)  # a zero bar is still read
        ax.set_xticks(range(len(names)), names)
        ax.set_title(key, fontsize=9)
    for ax in axes[len(keys):]:
        ax.set_visible(False)
    return fig


# ------------------------------------------------------------------------------------------ formatting
