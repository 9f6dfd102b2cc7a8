"""``report.md`` and its PNG plots for a run directory, built only from the run's saved inputs.

`write_report` takes the summary, the per-trial records, the resolved config, the paper's reference
numbers (``configs/paper_reference.yaml``, see `load_paper_reference`) and the environment block
(`experiments.environment.environment`). Every number in the markdown comes from those inputs; a key that
is missing is written "n/a" (never guessed), and "—" marks a quantity the paper gives no number for.

Three layouts:

- a pick-up run (``config["job"] == "pickup_trial"``): ours vs the paper, the paper's Fig. 6a per-axis
  tool-tip error boxplot, outcome classes beside the paper's, task time, estimation error at plan, one
  row per trial, the failures with their error text, the environment and the resolved config;
- an ablation (``summary["controllers"] = {name: pick-up summary + "servo" block}``): the same, one column
  and one plot group per controller, plus a side-by-side table and a plot of every numeric servo metric;
- anything else: the summary's numbers, the environment and the config.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure  # no pyplot: the Agg canvas, no global backend state
from matplotlib.patches import Patch

REPORT_FILE = "report.md"
NA = "n/a"  # a value our inputs do not hold
NO_PAPER = "—"  # a quantity the paper gives no number for

# Plot files, written next to report.md.
FIG_TIP_AXES = "fig_tip_error_per_axis.png"
FIG_OUTCOMES = "fig_outcomes.png"
FIG_TASK_TIME = "fig_task_time.png"
FIG_ESTIMATION = "fig_estimation_error_at_plan.png"
FIG_SERVO = "fig_servo_metrics.png"

# Outcome classes of sim_bridge.grasp_eval.GraspOutcome, with the paper's counts' keys where it has one.
OUTCOMES = (("success", "n_success", "success"), ("miss", "n_miss", "miss_below_4mm"),
            ("fail", "n_fail", "fail_above_20mm"), ("held_elsewhere", "n_held_elsewhere", None),
            ("no_grasp", "n_no_grasp", None))

# The servo metrics the ablation issue names, shown first (in this order); any other numeric key follows.
SERVO_FIRST = ("tracking_rms_mm", "settle_time_s", "limit_violations", "clamps", "peak_joint_speed",
               "peak_joint_jerk", "solve_time_ms.median", "solve_time_ms.p99", "time_to_grasp_s")

# z of the two-sided 95 % normal quantile, for the Wilson interval of the success rate.
Z95 = 1.959963984540054
DPI = 100  # plots for a markdown page: ~1000 px wide at the figure sizes below
MAX_ERROR_CHARS = 4000  # of an exception's text in the failures section (the full text is in trials.jsonl)


def write_report(run_dir: Path, summary: dict[str, Any], records: list[dict[str, Any]], config: dict[str, Any],
                 paper: dict[str, Any], environment: dict[str, Any]) -> Path:
    """Write ``run_dir/report.md`` and its PNG plots next to it; return the report's path."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    job = config.get("job")
    controllers = summary.get("controllers")
    if isinstance(controllers, Mapping) and controllers:
        n_text = ", ".join(f"{_num(_get(b, 'n_trials'))} ({name})" for name, b in controllers.items())
    else:
        n_text = _num(summary.get("n_trials"))
    lines = [f"# Report: {run_dir.name}", "",
             f"Job `{job if job is not None else NA}`, trials in the summary: {n_text}; "
             f"{len(records)} trial records. Every number below comes from this run's `summary.json`, "
             f"`trials.jsonl` and resolved config, or from `configs/paper_reference.yaml` (the paper, D'Ettorre "
             f"et al., ISMR 2018, on a real dVRK). `{NA}`: not in our results; `{NO_PAPER}`: the paper gives no "
             "number.", ""]
    lines += _shortcuts(summary)
    if isinstance(controllers, Mapping) and controllers:
        blocks = {str(name): dict(block) for name, block in controllers.items() if isinstance(block, Mapping)}
        groups = {name: [r for r in records if r.get("controller") == name] for name in blocks}
        lines += _pickup_sections(run_dir, blocks, groups, paper)
        lines += _servo_section(run_dir, blocks, groups)
        lines += _trials_section(records, with_controller=True)
    elif job == "pickup_trial":
        name = str(summary.get("controller", "ours"))
        lines += _pickup_sections(run_dir, {name: summary}, {name: list(records)}, paper)
        lines += _trials_section(records, with_controller=False)
    else:
        if job == "calibration":
            lines += ["## Ours vs the paper (calibration)", "", "| quantity | paper | ours | what each number is |",
                      "|---|---|---|---|"]
            lines += [f"| {label} | {p} | {ours(summary)} | {note} |"
                      for label, p, ours, note in _calibration_rows(paper)]
            lines.append("")
        elif job == "path_planning":
            lines += ["## Ours vs the paper (Table I)", "", "The row-by-row table, ours beside the paper's: "
                      "[table1.md](table1.md). Paper: mean error 3.2 mm (FK of the measured joints of a real dVRK "
                      "vs the ideal tip). Ours: `nominal_error_mm` (the same measurement in the sim) and "
                      "`true_error_mm` (the true tip, through the reality gap) below.", ""]
        lines += ["## Summary", "", "| quantity | value |", "|---|---|"]
        lines += [f"| {_cell(k)} | {_num(v)} |" for k, v in _flatten_numbers(summary).items()]
        lines.append("")
    lines += _environment_section(config, environment)
    path = run_dir / REPORT_FILE
    path.write_text("\n".join(lines) + "\n")
    return path


# ------------------------------------------------------------------------------------------ pick-up


def _pickup_sections(run_dir: Path, blocks: dict[str, dict[str, Any]], groups: dict[str, list[dict[str, Any]]],
                     paper: dict[str, Any]) -> list[str]:
    names = list(blocks)
    head = "| quantity | paper | " + " | ".join(f"ours ({n})" for n in names) + " | what each number is |"
    lines = ["## Ours vs the paper", "", head, "|---|---|" + "---|" * len(names) + "---|"]
    for label, paper_cell, ours, note in _paper_rows(paper):
        lines.append(f"| {label} | {paper_cell} | " + " | ".join(ours(blocks[n]) for n in names) + f" | {note} |")
    lines += ["", "Outcome classes (sim_bridge.grasp_eval, the paper's §IV): success = held at the desired place "
              "through a 10 mm lift after the assistant lets go; miss = not held, the jaws ended within 4 mm of "
              "the needle's wire; fail = not held, more than 20 mm away. The paper has only these three; our "
              "extra classes (held elsewhere, no grasp at 4-20 mm) are counted separately.", ""]

    lines += ["## Plots", ""]
    figs = [(FIG_TIP_AXES, "Tool-tip error per axis at the grasp (the paper's Fig. 6a)", _plot_tip_axes(groups)),
            (FIG_OUTCOMES, "Outcome classes beside the paper's", _plot_outcomes(blocks, paper)),
            (FIG_TASK_TIME, "Task time, with the paper's figure", _plot_task_time(groups, paper)),
            (FIG_ESTIMATION, "Needle estimation error when the grasp was planned", _plot_estimation(groups))]
    for fname, title, fig in figs:
        fig.savefig(run_dir / fname, dpi=DPI)
        lines += [f"### {title}", "", f"![{title}]({fname})", ""]
    return lines


def _paper_rows(paper: dict[str, Any]) -> list[tuple[str, str, Callable[[dict[str, Any]], str], str]]:
    """(label, paper cell, ours(block) -> cell, note) for every number the paper gives, plus ours-only rows."""
    ag = _get(paper, "approach_grasp") or {}
    n_paper = ag.get("trials")
    rows: list[tuple[str, str, Callable[[dict[str, Any]], str], str]] = []
    for cls, key, paper_key in OUTCOMES:
        paper_cell = _count(ag.get(paper_key), n_paper) if paper_key is not None else NO_PAPER
        rows.append((f"{cls.replace('_', ' ')} / trials", paper_cell,
                     lambda b, key=key: _count(b.get(key), b.get("n_trials")),
                     "paper: §IV-B, 40 trials" if paper_key is not None else "ours only"))
    rows.append(("task completed / trials", NO_PAPER, lambda b: _count(b.get("n_task_completed"), b.get("n_trials")),
                 "ours: the task's own check (the needle seen to follow the 10 mm lift) passed and the arm got home"))
    rows.append(("held but not verified / trials", NO_PAPER,
                 lambda b: _count(b.get("n_held_not_verified"), b.get("n_trials")),
                 "ours: held by ground truth, yet the vision check did not confirm it (a false alarm of VERIFY)"))
    rows.append(("success rate, 95 % interval", NO_PAPER, lambda b: _wilson(b.get("n_success"), b.get("n_trials")),
                 "ours: Wilson score interval of the success count"))
    rows.append(("mean tool-tip error [mm]", _num(_get(paper, "table1", "mean_error_mm")),
                 lambda b: _num(_get(b, "tip_error_mm", "mean")),
                 "paper: Table I, the path-planning error (reached vs ideal tip, 15 runs, /rc), not a grasp "
                 "error; ours: norm of (true tool tip - planned grasp on the TRUE needle) when the jaws start "
                 "closing (/ws)"))
    rows.append(("median / max tool-tip error [mm]", NO_PAPER,
                 lambda b: f"{_num(_get(b, 'tip_error_mm', 'median'))} / {_num(_get(b, 'tip_error_mm', 'max'))}",
                 "ours: the same grasp tip error"))
    for ax in "xyz":
        rows.append((f"tool-tip error {ax}, mean / max of abs [mm]", NO_PAPER,
                     lambda b, ax=ax: f"{_num(_get(b, 'tip_error_mm', 'per_axis', ax, 'mean'))} / "
                                      f"{_num(_get(b, 'tip_error_mm', 'per_axis', ax, 'max'))}",
                     "paper: Fig. 6a shows a boxplot, no numbers; ours: /ws axes"))
    rows.append(("task time, mean / max [s]", _num(paper.get("task_time_s")),
                 lambda b: f"{_num(_get(b, 'task_time_s', 'mean'))} / {_num(_get(b, 'task_time_s', 'max'))}",
                 "paper: end of following to grasp (mean); ours: end of the last FOLLOW to the verified grasp, "
                 "sim time, trials that verified a grasp"))
    rows.append(("tracking rate [fps]", _num(paper.get("tracking_fps")), lambda b: _num(b.get("tracking_fps")),
                 "paper: STRUCK tracker on the 25 fps endoscope stream; ours: the run's `tracking_fps`"))
    rows.append(("wall time per trial, mean [s]", NO_PAPER, lambda b: _num(_get(b, "wall_time_s", "mean")),
                 "ours: one worker's wall time for one trial (rendering, estimation, control, physics)"))
    return rows + _calibration_rows(paper)


def _calibration_rows(paper: dict[str, Any]) -> list[tuple[str, str, Callable[[dict[str, Any]], str], str]]:
    """The paper's calibration figures (§IV-B) beside ours: a calibration run's named figures at the top
    level of its summary, else a pick-up run's calibration block."""
    rows: list[tuple[str, str, Callable[[dict[str, Any]], str], str]] = []
    cal = (("T_ws_ee error [mm]", "T_ws_ee", ("T_ws_ee_error_mm",), ("T_ws_ee_position_error_mm",),
            "paper: over 20 board points; ours: a calibration run's T_ws_ee_error_mm, else (pick-up run) the "
            "translation error of the calibrated T_ws_ee vs the sim's truth"),
           ("T_rc_ws error [mm]", "T_rc_ws", ("T_rc_ws_error_mm",), ("T_rc_ws_position_error_mm",),
            "paper: touch registration, about 1 mm; ours: a calibration run's T_rc_ws_error_mm, else (pick-up "
            "run) the translation error of T_rc_ws vs the sim's truth"),
           ("plane scan D_mean [mm]", "plane_scan_d_mean", ("plane_scan_mean_mm",), (),
            "paper: eq. (6); ours: the calibration run's plane_scan_mean_mm"))
    for label, paper_key, top, in_cal, note in cal:
        rows.append((label, _num(_get(paper, "calibration_mm", paper_key)),
                     lambda b, top=top, in_cal=in_cal: _num(_first(b, top, in_cal)), note))
    return rows


def _first(block: dict[str, Any], top: tuple[str, ...], in_cal: tuple[str, ...]) -> Any:
    for k in top:
        if _is_number(block.get(k)):
            return block[k]
    for k in in_cal:
        v = _get(block, "calibration", k)
        if _is_number(v):
            return v
    return None


def _shortcuts(summary: dict[str, Any]) -> list[str]:
    found = list(summary.get("shortcuts") or [])
    for name, block in (summary.get("controllers") or {}).items():
        if isinstance(block, Mapping):
            found += [f"{name}: {s}" for s in (block.get("shortcuts") or [])]
    if not found:
        return []
    return ["**Ground-truth shortcuts in this run** (results are not from the pixels alone):", "",
            *[f"- {_cell(s)}" for s in found], ""]


# ------------------------------------------------------------------------------------------ servo (ablation)


def _servo_section(run_dir: Path, blocks: dict[str, dict[str, Any]],
                   groups: dict[str, list[dict[str, Any]]]) -> list[str]:
    names = list(blocks)
    summary_metrics = {n: _flatten_numbers(blocks[n].get("servo") or {}) for n in names}
    trial_metrics = {n: [_flatten_numbers(r.get("servo") or {}) for r in groups[n]] for n in names}
    # Keys whose value is None (e.g. a settle time never reached) still get a row, written n/a.
    keys = _ordered_keys([*(_flatten_numbers(blocks[n].get("servo") or {}, keep_none=True) for n in names),
                          *(m for ms in trial_metrics.values() for m in ms)])
    lines = ["## Servo metrics, side by side", "",
             "| metric | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for k in keys:
        lines.append(f"| {_cell(k)} | " + " | ".join(_num(summary_metrics[n].get(k)) for n in names) + " |")
    lines += ["", "Values from each controller's `servo` block of the summary. The plot shows the per-trial "
              "values (box, points) where the records hold them, else the summary value (bar).", ""]
    if any(summary_metrics[n] or any(trial_metrics[n]) for n in names):
        _plot_servo(keys, names, summary_metrics, trial_metrics).savefig(run_dir / FIG_SERVO, dpi=DPI)
        lines += [f"![servo metrics per controller]({FIG_SERVO})", ""]
    return lines


def _ordered_keys(metric_dicts: Iterable[dict[str, float]]) -> list[str]:
    seen: set[str] = set()
    for d in metric_dicts:
        seen.update(d)
    return [k for k in SERVO_FIRST if k in seen] + sorted(seen - set(SERVO_FIRST))


# ------------------------------------------------------------------------------------------ trials


def _trials_section(records: list[dict[str, Any]], with_controller: bool) -> list[str]:
    ctl_head, ctl_sep = ("controller | ", "---|") if with_controller else ("", "")
    lines = ["## Trials", "",
             f"| trial | {ctl_head}outcome | task time [s] | tip error [mm] | est. error at plan [mm / deg] | "
             "end reason |", f"|---|{ctl_sep}---|---|---|---|---|"]
    ordered = sorted(records, key=lambda r: (str(r.get("controller", "")), _sort_int(r.get("trial"))))
    for r in ordered:
        ctl = f"{_cell(r.get('controller', NA))} | " if with_controller else ""
        est = r.get("estimation_error_at_plan") or {}
        lines.append(f"| {_num(r.get('trial'))} | {ctl}{_cell(r.get('outcome', NA))} | {_num(r.get('task_time_s'))} "
                     f"| {_num(r.get('tip_error_mm'))} | {_num(est.get('position_error_mm'))} / "
                     f"{_num(est.get('rotation_error_deg'))} | {_cell(r.get('end_reason', NA))} |")
    lines.append("")
    bad = [r for r in ordered if r.get("outcome") != "success" or r.get("error")]
    lines += ["## Failures", ""]
    if not bad:
        return [*lines, "Every trial succeeded." if ordered else "No trial records.", ""]
    for r in bad:
        ctl = f" ({r.get('controller')})" if with_controller else ""
        lines.append(f"- trial {_num(r.get('trial'))}{ctl}: {_cell(r.get('outcome', NA))}, "
                     f"{_cell(r.get('end_reason', NA))}")
        err = r.get("error")
        if err:
            text = str(err)
            if len(text) > MAX_ERROR_CHARS:
                text = text[:MAX_ERROR_CHARS] + f"\n... ({len(str(err)) - MAX_ERROR_CHARS} more characters in "
                text += "trials.jsonl)"
            lines += ["", "  <details><summary>error</summary>", "", "  ```text",
                      *[f"  {s}" for s in text.replace("```", "'''").splitlines()], "  ```", "", "  </details>", ""]
    lines.append("")
    return lines


# ------------------------------------------------------------------------------------------ environment


def _environment_section(config: dict[str, Any], environment: dict[str, Any]) -> list[str]:
    machine = environment.get("machine") or {}
    versions = environment.get("versions") or {}
    lines = ["## Environment", "", "| | |", "|---|---|",
             f"| seed | {_num(config.get('seed'))} |",
             f"| git commit | `{_cell(environment.get('git_commit', NA))}` |"]
    lines += [f"| {_cell(k)} | {_cell(v)} |" for k, v in machine.items()]
    lines += [f"| {_cell(k)} | {_cell(v)} |" for k, v in versions.items()]
    lines += ["", "<details><summary>resolved config</summary>", "", "```json",
              json.dumps(config, indent=2, default=str), "```", "", "</details>", ""]
    return lines


# ------------------------------------------------------------------------------------------ plots


def _legend(ax: Any) -> None:
    if ax.get_legend_handles_labels()[0]:  # nothing plotted (no data): no empty legend
        ax.legend(fontsize=8)


def _colours(names: Iterable[str]) -> dict[str, str]:
    return {n: f"C{k}" for k, n in enumerate(names)}


def _plot_tip_axes(groups: dict[str, list[dict[str, Any]]]) -> Figure:
    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.add_subplot()
    names = list(groups)
    width = 0.8 / max(len(names), 1)
    colours = _colours(names)
    for g, name in enumerate(names):
        errs = np.array([r["tip_error_ws_mm"] for r in groups[name] if _is_vec3(r.get("tip_error_ws_mm"))],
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


def _plot_outcomes(blocks: dict[str, dict[str, Any]], paper: dict[str, Any]) -> Figure:
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.add_subplot()
    ag = _get(paper, "approach_grasp") or {}
    series: list[tuple[str, list[float | None], float | None]] = [
        ("paper", [ag.get(pk) if pk is not None else None for _c, _k, pk in OUTCOMES], ag.get("trials"))]
    series += [(f"ours ({n})", [b.get(k) for _c, k, _pk in OUTCOMES], b.get("n_trials")) for n, b in blocks.items()]
    width = 0.8 / len(series)
    handles: list[Patch] = []
    for s, (label, counts, n) in enumerate(series):
        x = np.arange(len(OUTCOMES)) + (s - (len(series) - 1) / 2) * width
        colour = "0.6" if s == 0 else f"C{s - 1}"
        handles.append(Patch(color=colour, label=f"{label}, n = {_num(n)}"))
        for k, c in enumerate(counts):
            if _is_number(c) and _is_number(n) and n > 0:
                ax.bar(x[k], 100.0 * c / n, width * 0.9, color=colour)
                ax.annotate(f"{c:g}/{n:g}", (x[k], 100.0 * c / n), ha="center", va="bottom", fontsize=7)
    ax.set_xticks(range(len(OUTCOMES)), [c.replace("_", " ") for c, _k, _pk in OUTCOMES])
    ax.set(ylabel="trials [%]", title="Outcome classes (labels: count / trials); the paper has only 3 classes")
    ax.legend(handles=handles, fontsize=8)
    return fig


def _plot_task_time(groups: dict[str, list[dict[str, Any]]], paper: dict[str, Any]) -> Figure:
    fig = Figure(figsize=(7, 4), layout="constrained")
    ax = fig.add_subplot()
    colours = _colours(groups)
    times = {name: [float(r["task_time_s"]) for r in recs if _is_number(r.get("task_time_s"))]
             for name, recs in groups.items()}
    pooled = [t for ts in times.values() for t in ts]
    # Shared bins, so the groups compare bar for bar: 5 to 20 of them, about one per trial.
    bins = np.histogram_bin_edges(pooled, bins=max(5, min(20, len(pooled)))) if pooled else 5
    for name, t in times.items():
        if t:
            ax.hist(t, bins=bins, alpha=0.5, color=colours[name], label=f"{name} (n = {len(t)})")
    if _is_number(paper.get("task_time_s")):
        ax.axvline(float(paper["task_time_s"]), c="k", ls="--", label=f"paper: {paper['task_time_s']:g} s")
    ax.set(xlabel="task time [s] (end of following to verified grasp, sim time)", ylabel="trials",
           title="Task time")
    _legend(ax)
    return fig


def _plot_estimation(groups: dict[str, list[dict[str, Any]]]) -> Figure:
    fig = Figure(figsize=(9, 4), layout="constrained")
    axes = fig.subplots(1, 2)
    colours = _colours(groups)
    for name, recs in groups.items():
        for ax, key in zip(axes, ("position_error_mm", "rotation_error_deg"), strict=True):
            pts = [(r.get("trial"), (r.get("estimation_error_at_plan") or {}).get(key)) for r in recs]
            pts = [(float(i), float(v)) for i, v in pts if _is_number(i) and _is_number(v)]
            if pts:
                ax.plot(*zip(*pts, strict=True), "o", c=colours[name], label=f"{name} (n = {len(pts)})")
    axes[0].set(xlabel="trial", ylabel="centre position error [mm]", title="needle position error at plan")
    axes[1].set(xlabel="trial", ylabel="rotation error [deg]", title="needle rotation error at plan")
    for ax in axes:
        ax.set_ylim(bottom=0.0)
        _legend(ax)
    return fig


def _plot_servo(keys: list[str], names: list[str], summary_metrics: dict[str, dict[str, float]],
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
                ax.annotate(_num(v), (g, v), ha="center", va="bottom", fontsize=8)  # a zero bar is still read
        ax.set_xticks(range(len(names)), names)
        ax.set_title(key, fontsize=9)
    for ax in axes[len(keys):]:
        ax.set_visible(False)
    return fig


# ------------------------------------------------------------------------------------------ formatting


def _get(d: Any, *keys: str) -> Any:
    for k in keys:
        if not isinstance(d, Mapping):
            return None
        d = d.get(k)
    return d


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _is_vec3(v: Any) -> bool:
    return isinstance(v, list | tuple) and len(v) == 3 and all(_is_number(x) for x in v)


def _sort_int(v: Any) -> float:
    return float(v) if _is_number(v) else math.inf


def _num(v: Any) -> str:
    """A number for the tables: ints as they are, floats to 3 significant digits; anything else "n/a"."""
    if isinstance(v, bool) or v is None:
        return NA if v is None else str(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return NA
        return f"{v:.0f}" if abs(v) >= 1000 else f"{v:.3g}"
    return NA


def _count(k: Any, n: Any) -> str:
    if not (_is_number(k) and _is_number(n)):
        return NA
    return f"{_num(k)} / {_num(n)} ({100.0 * k / n:.1f} %)" if n > 0 else f"{_num(k)} / {_num(n)}"


def _wilson(k: Any, n: Any) -> str:
    if not (_is_number(k) and _is_number(n)) or n <= 0:
        return NA
    p = k / n
    centre = (p + Z95**2 / (2 * n)) / (1 + Z95**2 / n)
    half = Z95 * math.sqrt(p * (1 - p) / n + Z95**2 / (4 * n * n)) / (1 + Z95**2 / n)
    return f"{100 * max(0.0, centre - half):.1f} - {100 * min(1.0, centre + half):.1f} %"


def _cell(v: Any) -> str:
    """Text safe inside a markdown table cell: one line, pipes escaped."""
    return str(v).replace("|", "\\|").replace("\n", " ")


def _flatten_numbers(d: Mapping[str, Any], prefix: str = "", keep_none: bool = False) -> dict[str, Any]:
    """The numeric leaves of a nested mapping, keys joined with dots (booleans and text left out; None
    leaves kept only with `keep_none`)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, Mapping):
            out.update(_flatten_numbers(v, f"{prefix}{k}.", keep_none))
        elif _is_number(v) or (keep_none and v is None):
            out[f"{prefix}{k}"] = v
    return out
