"""``report.md`` and its PNG plots for a run directory, built only from the run's saved inputs.

`write_report` takes the summary, the per-trial records, the resolved config, the paper's reference
numbers (``configs/paper_reference.yaml``, see `load_paper_reference`) and the environment block
(`experiments.environment.environment`). Every number in the markdown comes from those inputs; a key that
is missing is written "n/a" (never guessed), and "—" marks a quantity the paper gives no number for.

Three layouts:

- a pick-up run (``config["job"] == "pickup_trial"``): ours vs the paper (success and suture-ready side by
  side, docs/scoring.md), the suture-ready checks that failed, the paper's Fig. 6a per-axis tool-tip error
  boxplot, outcome classes beside the paper's, task time, estimation error at plan, one row per trial, the
  failures with their error text, the environment and the resolved config;
- an ablation (``summary["controllers"] = {name: pick-up summary + "servo" block}``): the same, one column
  and one plot group per controller, plus a side-by-side table and a plot of every numeric servo metric;
- anything else: the summary's numbers, the environment and the config.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from experiments.report_format import (
    COMPARED,
    NA,
    cell,
    flatten_numbers,
    fmt_count,
    fmt_num,
    fmt_wilson,
    int_sort_key,
    is_number,
    lookup,
)
from experiments.report_plots import plot_estimation, plot_outcomes, plot_servo, plot_task_time, plot_tip_axes

REPORT_FILE = "report.md"
NO_PAPER = "—"  # a quantity the paper gives no number for

# Plot files, written next to report.md.
FIG_TIP_AXES = "fig_tip_error_per_axis.png"
FIG_OUTCOMES = "fig_outcomes.png"
FIG_TASK_TIME = "fig_task_time.png"
FIG_ESTIMATION = "fig_estimation_error_at_plan.png"
FIG_SERVO = "fig_servo_metrics.png"

# The servo metrics the ablation issue names, shown first (in this order); any other numeric key follows.
SERVO_FIRST = ("tracking_rms_mm", "settle_time_s", "limit_violations", "clamps", "peak_joint_speed",
               "peak_joint_jerk", "solve_time_ms.median", "solve_time_ms.p99", "time_to_grasp_s")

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
        n_text = ", ".join(f"{fmt_num(lookup(b, 'n_trials'))} ({name})" for name, b in controllers.items())
    else:
        n_text = fmt_num(summary.get("n_trials"))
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
        lines += [f"| {cell(k)} | {fmt_num(v)} |" for k, v in flatten_numbers(summary).items()]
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
              "extra classes (held elsewhere, no grasp at 4-20 mm, error = the loop raised) are counted "
              "separately. Suture-ready is stricter than success and the paper has no such number "
              "(docs/scoring.md): held through the lift at the PLANNED arc fraction, the jaws square to the "
              "needle plane, the tip on the planned side, the task's vision check passed, no exception.", ""]
    lines += _suture_section(blocks)

    lines += ["## Plots", ""]
    figs = [(FIG_TIP_AXES, "Tool-tip error per axis at the grasp (the paper's Fig. 6a)", plot_tip_axes(groups)),
            (FIG_OUTCOMES, "Outcome classes beside the paper's", plot_outcomes(blocks, paper)),
            (FIG_TASK_TIME, "Task time, with the paper's figure", plot_task_time(groups, paper)),
            (FIG_ESTIMATION, "Needle estimation error when the grasp was planned", plot_estimation(groups))]
    for fname, title, fig in figs:
        fig.savefig(run_dir / fname, dpi=DPI)
        lines += [f"### {title}", "", f"![{title}]({fname})", ""]
    return lines


def _paper_rows(paper: dict[str, Any]) -> list[tuple[str, str, Callable[[dict[str, Any]], str], str]]:
    """(label, paper cell, ours(block) -> cell, note) for every number the paper gives, plus ours-only rows."""
    ag = lookup(paper, "approach_grasp") or {}
    n_paper = ag.get("trials")
    rows: list[tuple[str, str, Callable[[dict[str, Any]], str], str]] = []
    for cls, key, paper_key in COMPARED:
        paper_cell = fmt_count(ag.get(paper_key), n_paper) if paper_key is not None else NO_PAPER
        rows.append((f"{_LABELS.get(cls, cls.replace('_', ' '))} / trials", paper_cell,
                     lambda b, key=key: fmt_count(b.get(key), b.get("n_trials")),
                     "paper: §IV-B, 40 trials" if paper_key is not None else _NOTES.get(cls, "ours only")))
    rows.append(("task completed / trials", NO_PAPER, lambda b: fmt_count(b.get("n_task_completed"), b.get("n_trials")),
                 "ours: the task's own check (the needle seen to follow the 10 mm lift) passed and the arm got home"))
    rows.append(("held but not verified / trials", NO_PAPER,
                 lambda b: fmt_count(b.get("n_held_not_verified"), b.get("n_trials")),
                 "ours: held by ground truth, yet the vision check did not confirm it (a false alarm of VERIFY)"))
    rows.append(("success rate, 95 % interval", NO_PAPER, lambda b: fmt_wilson(b.get("n_success"), b.get("n_trials")),
                 "ours: Wilson score interval of the success count"))
    rows.append(("suture-ready rate, 95 % interval", NO_PAPER,
                 lambda b: fmt_wilson(b.get("n_suture_ready"), b.get("n_trials")),
                 "ours: Wilson score interval of the suture-ready count"))
    rows.append(("mean tool-tip error [mm]", fmt_num(lookup(paper, "table1", "mean_error_mm")),
                 lambda b: fmt_num(lookup(b, "tip_error_mm", "mean")),
                 "paper: Table I, the path-planning error (reached vs ideal tip, 15 runs, /rc), not a grasp "
                 "error; ours: norm of (true tool tip - planned grasp on the TRUE needle) when the jaws start "
                 "closing (/ws)"))
    rows.append(("median / max tool-tip error [mm]", NO_PAPER,
                 lambda b: f"{fmt_num(lookup(b, 'tip_error_mm', 'median'))} / "
                           f"{fmt_num(lookup(b, 'tip_error_mm', 'max'))}",
                 "ours: the same grasp tip error"))
    for ax in "xyz":
        rows.append((f"tool-tip error {ax}, mean / max of abs [mm]", NO_PAPER,
                     lambda b, ax=ax: f"{fmt_num(lookup(b, 'tip_error_mm', 'per_axis', ax, 'mean'))} / "
                                      f"{fmt_num(lookup(b, 'tip_error_mm', 'per_axis', ax, 'max'))}",
                     "paper: Fig. 6a shows a boxplot, no numbers; ours: /ws axes"))
    rows.append(("task time, mean / max [s]", fmt_num(paper.get("task_time_s")),
                 lambda b: f"{fmt_num(lookup(b, 'task_time_s', 'mean'))} / {fmt_num(lookup(b, 'task_time_s', 'max'))}",
                 "paper: end of following to grasp (mean); ours: end of the last FOLLOW to the verified grasp, "
                 "sim time, trials that verified a grasp"))
    rows.append(("tracking rate [fps]", fmt_num(paper.get("tracking_fps")), lambda b: fmt_num(b.get("tracking_fps")),
                 "paper: STRUCK tracker on the 25 fps endoscope stream; ours: `tracking_fps`, frames with a "
                 "MEASURED pose (a measurement accepted that frame) per second of sim time"))
    rows.append(("coasted / lost frames [fps]", NO_PAPER,
                 lambda b: f"{fmt_num(b.get('coasted_fps'))} / {fmt_num(b.get('lost_fps'))}",
                 "ours: frames the filter only predicted / frames with no track, per second of sim time"))
    rows.append(("wall time per trial, mean [s]", NO_PAPER, lambda b: fmt_num(lookup(b, "wall_time_s", "mean")),
                 "ours: one worker's wall time for one trial (rendering, estimation, control, physics)"))
    return rows + _calibration_rows(paper)


# Row labels and notes of the classes without a paper number (`COMPARED`).
_LABELS = {"suture_ready": "suture-ready"}
_NOTES = {"suture_ready": "ours: every check of docs/scoring.md#suture-ready held; stricter than success",
          "error": "ours: the loop raised; never scored as success or miss"}


def _suture_section(blocks: dict[str, dict[str, Any]]) -> list[str]:
    """How many trials failed each suture-ready check, per controller (a trial may fail several)."""
    names = list(blocks)
    failed = {n: blocks[n].get("suture_ready_failed") for n in names}
    checks = list(next((f for f in failed.values() if isinstance(f, Mapping)), {}) or {})
    if not checks:
        return []
    lines = ["### Suture-ready checks: trials that failed each", "",
             "| check | " + " | ".join(f"ours ({n})" for n in names) + " |", "|---|" + "---|" * len(names)]
    for c in checks:
        lines.append(f"| {cell(c)} | " + " | ".join(
            fmt_count(lookup(failed[n], c), blocks[n].get("n_trials")) for n in names) + " |")
    return [*lines, ""]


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
        rows.append((label, fmt_num(lookup(paper, "calibration_mm", paper_key)),
                     lambda b, top=top, in_cal=in_cal: fmt_num(_first(b, top, in_cal)), note))
    return rows


def _first(block: dict[str, Any], top: tuple[str, ...], in_cal: tuple[str, ...]) -> Any:
    for k in top:
        if is_number(block.get(k)):
            return block[k]
    for k in in_cal:
        v = lookup(block, "calibration", k)
        if is_number(v):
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
            *[f"- {cell(s)}" for s in found], ""]


# ------------------------------------------------------------------------------------------ servo (ablation)


def _pair(block: dict[str, Any], key: str, a: str, b: str) -> str:
    """'a / b' of the servo block's `key` (e.g. its median and max)."""
    return f"{fmt_num(lookup(block, 'servo', key, a))} / {fmt_num(lookup(block, 'servo', key, b))}"


def _servo_count(block: dict[str, Any], key: str, old_key: str | None = None) -> str:
    v = lookup(block, "servo", key)
    return fmt_num(v if v is not None or old_key is None else lookup(block, "servo", old_key))


# The ablation's per-controller table (issue 16): (label, cell(block), what it is).
_ABLATION_ROWS: tuple[tuple[str, Callable[[dict[str, Any]], str], str], ...] = (
    ("success (n of N)", lambda b: fmt_count(b.get("n_success"), b.get("n_trials")),
     "held at the desired place through the lift (docs/scoring.md)"),
    ("suture-ready (n of N)", lambda b: fmt_count(b.get("n_suture_ready"), b.get("n_trials")),
     "every suture-ready check held (docs/scoring.md#suture-ready)"),
    ("time to grasp after presentation, median / max [s]",
     lambda b: _pair(b, "time_to_grasp_after_present_s", "median", "max"),
     "from the end of the assistant's presentation to CLOSE entered, trials that closed"),
    ("tracking RMS, median / max [mm]", lambda b: _pair(b, "tracking_rms_mm", "median", "max"),
     "per trial: RMS of |FK(setpoint) - target| over the controller's FOLLOW steps"),
    ("constraint activity, mean / max [-]", lambda b: _pair(b, "constraint_activity", "mean", "max"),
     "per trial: share of controller steps with an active QP row or a safety-filter event"),
    ("QP rows active, mean / max [-]", lambda b: _pair(b, "qp_active_share", "mean", "max"),
     "per trial: share of controller steps with an MPC inequality row active (0 for DLS)"),
    ("filter interventions, total [steps]", lambda b: _servo_count(b, "filter_interventions", "clamps"),
     "controller steps whose command the safety filter changed, over all trials"),
    ("peak / p99 jerk, stream, max / median [x max_jerk]",
     lambda b: f"{fmt_num(lookup(b, 'servo', 'peak_joint_jerk_frac', 'max'))} / "
               f"{fmt_num(lookup(b, 'servo', 'p99_joint_jerk_frac', 'median'))}",
     "every streamed setpoint (controller, Ruckig paths, brake); the worst trial's peak / the median p99"),
    ("peak / p99 jerk, servo only, max / median [x max_jerk]",
     lambda b: f"{fmt_num(lookup(b, 'servo', 'servo_peak_joint_jerk_frac', 'max'))} / "
               f"{fmt_num(lookup(b, 'servo', 'servo_p99_joint_jerk_frac', 'median'))}",
     "third differences of 4 consecutive controller steps only"),
    ("peak jerk, filter's own / law's own, max [x max_jerk]",
     lambda b: f"{fmt_num(lookup(b, 'servo', 'filter_peak_joint_jerk_frac', 'max'))} / "
               f"{fmt_num(lookup(b, 'servo', 'law_peak_joint_jerk_frac', 'max'))}",
     "controller-step windows with a filter event / without one"),
    ("peak jerk, OSQP-solved steps only, max [x max_jerk]",
     lambda b: fmt_num(lookup(b, "servo", "solved_peak_joint_jerk_frac", "max")),
     "windows of 4 OSQP-solved MPC steps without a filter event: what the MPC's jerk rows allow (n/a: DLS)"),
    ("filter events by kind, total [steps]",
     lambda b: cell(", ".join(f"{k} {v}" for k, v in (lookup(b, "servo", "filter_event_steps") or {}).items())
                    or NA),
     "controller steps with each kind of safety-filter event (scale:rcm_cone / scale:workspace: the cone / box)"),
    ("peak jerk, brake, max [x max_jerk]", lambda b: fmt_num(lookup(b, "servo", "brake_peak_joint_jerk_frac", "max")),
     "windows of consecutive controller or brake outputs with a brake step"),
    ("solve time, median / p99 [ms]", lambda b: _pair(b, "solve_time_ms", "median", "p99"),
     "median of the per-trial medians / max of the per-trial p99s (wall time of the law, this machine)"),
    ("OSQP solved share, mean / min [-]", lambda b: _pair(b, "osqp_solved_share", "mean", "min"),
     "per trial: steps OSQP solved over the MPC's steps (n/a: DLS)"),
    ("fallbacks, total / trials with one", lambda b: f"{_servo_count(b, 'fallbacks')} / "
                                                     f"{_servo_count(b, 'trials_with_fallback')}",
     "MPC steps that fell back to DLS (each one's time and OSQP status: trials.jsonl servo.fallback_log)"),
    ("limit violations, total", lambda b: _servo_count(b, "limit_violations"),
     "streamed setpoints outside a joint limit, the RCM insertion rule or the velocity limit (must be 0)"),
)


def _ablation_table(blocks: dict[str, dict[str, Any]]) -> list[str]:
    """One column per controller: the issue-16 figures that separate the laws."""
    names = list(blocks)
    lines = ["## DLS vs MPC", "", "| figure | " + " | ".join(names) + " | what each number is |",
             "|---|" + "---|" * len(names) + "---|"]
    for label, ours, note in _ABLATION_ROWS:
        lines.append(f"| {label} | " + " | ".join(ours(blocks[n]) for n in names) + f" | {cell(note)} |")
    return [*lines, "", "Jerk as a share of each joint's max_jerk (configs/psm_lnd400006.yaml), the largest joint.", ""]


def _servo_section(run_dir: Path, blocks: dict[str, dict[str, Any]],
                   groups: dict[str, list[dict[str, Any]]]) -> list[str]:
    names = list(blocks)
    summary_metrics = {n: flatten_numbers(blocks[n].get("servo") or {}) for n in names}
    trial_metrics = {n: [flatten_numbers(r.get("servo") or {}) for r in groups[n]] for n in names}
    # Keys whose value is None (e.g. a settle time never reached) still get a row, written n/a.
    keys = _ordered_keys([*(flatten_numbers(blocks[n].get("servo") or {}, keep_none=True) for n in names),
                          *(m for ms in trial_metrics.values() for m in ms)])
    lines = [*_ablation_table(blocks), "## Servo metrics, side by side", "",
             "| metric | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for k in keys:
        lines.append(f"| {cell(k)} | " + " | ".join(fmt_num(summary_metrics[n].get(k)) for n in names) + " |")
    lines += ["", "Values from each controller's `servo` block of the summary. The plot shows the per-trial "
              "values (box, points) where the records hold them, else the summary value (bar).", ""]
    if any(summary_metrics[n] or any(trial_metrics[n]) for n in names):
        # Per-trial metrics where the records hold them (one panel each), else the summary's numbers.
        per_trial = {k for ms in trial_metrics.values() for m in ms for k in m}
        plot_keys = [k for k in keys if k in per_trial] or keys
        plot_servo(plot_keys, names, summary_metrics, trial_metrics).savefig(run_dir / FIG_SERVO, dpi=DPI)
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
             f"| trial | {ctl_head}outcome | suture-ready | jaws off perpendicular [deg] | task time [s] "
             "| tip error [mm] | est. error at plan [mm / deg] | end reason |",
             f"|---|{ctl_sep}---|---|---|---|---|---|---|"]
    ordered = sorted(records, key=lambda r: (str(r.get("controller", "")), int_sort_key(r.get("trial"))))
    for r in ordered:
        ctl = f"{cell(r.get('controller', NA))} | " if with_controller else ""
        est = r.get("estimation_error_at_plan") or {}
        lines.append(f"| {fmt_num(r.get('trial'))} | {ctl}{cell(r.get('outcome', NA))} "
                     f"| {_yes_no(r.get('suture_ready'))} "
                     f"| {fmt_num(lookup(r, 'suture_ready_measures', 'jaw_off_perpendicular_deg'))} "
                     f"| {fmt_num(r.get('task_time_s'))} "
                     f"| {fmt_num(r.get('tip_error_mm'))} | {fmt_num(est.get('position_error_mm'))} / "
                     f"{fmt_num(est.get('rotation_error_deg'))} | {cell(r.get('end_reason', NA))} |")
    lines.append("")
    # Not a success, raised, or (where the record has the score) not suture-ready.
    bad = [r for r in ordered if r.get("outcome") != "success" or r.get("error") or r.get("suture_ready") is False]
    lines += ["## Failures", ""]
    if not bad:
        return [*lines, "Every trial succeeded." if ordered else "No trial records.", ""]
    for r in bad:
        ctl = f" ({r.get('controller')})" if with_controller else ""
        checks = r.get("suture_ready_checks")
        failed = [k for k, v in checks.items() if not v] if isinstance(checks, Mapping) else []
        not_ready = f"; not suture-ready: {', '.join(failed)}" if failed else ""
        lines.append(f"- trial {fmt_num(r.get('trial'))}{ctl}: {cell(r.get('outcome', NA))}, "
                     f"{cell(r.get('end_reason', NA))}{cell(not_ready)}")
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


def _yes_no(v: Any) -> str:
    return NA if not isinstance(v, bool) else ("yes" if v else "no")


# ------------------------------------------------------------------------------------------ environment


def _environment_section(config: dict[str, Any], environment: dict[str, Any]) -> list[str]:
    machine = environment.get("machine") or {}
    versions = environment.get("versions") or {}
    lines = ["## Environment", "", "| | |", "|---|---|",
             f"| seed | {fmt_num(config.get('seed'))} |",
             f"| git commit | `{cell(environment.get('git_commit', NA))}` |"]
    lines += [f"| {cell(k)} | {cell(v)} |" for k, v in machine.items()]
    lines += [f"| {cell(k)} | {cell(v)} |" for k, v in versions.items()]
    lines += ["", "<details><summary>resolved config</summary>", "", "```json",
              json.dumps(config, indent=2, default=str), "```", "", "</details>", ""]
    return lines


# ------------------------------------------------------------------------------------------ plots
