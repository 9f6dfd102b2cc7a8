"""How bench results read: the console rows and the README's table, both from bench.json's blocks.

Everything here works on the JSON (not on live items), so the README can be rebuilt from a stored report.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from experiments.bench.item import UNIT_SCALE
from experiments.paper import load_paper_reference
from planner.errors import ConfigError

README_START = "<!-- bench:start -->"
README_END = "<!-- bench:end -->"


def target_text(t: dict[str, Any]) -> str:
    """A target block as ``median <= 0.5 and p99 <= 2 ms`` (unchecked bounds are None in JSON)."""
    parts = [f"median <= {t['median_max']:g}"] if t["median_max"] is not None else []
    parts += [f"p99 <= {t['p99_max']:g}"] if t["p99_max"] is not None else []
    return " and ".join(parts) + f" {t['unit']}"


def row(name: str, e: dict[str, Any]) -> str:
    """One console line of an item."""
    t = e["target"]
    verdict = "" if t is None else f"{target_text(t)}: {'pass' if e['pass'] else 'MISS'}"
    count = f"  {e['count']['name']} median {e['count']['median']}" if "count" in e else ""
    u = e["unit"]
    return f"{name:20s} median {e['median']:9.2f} {u}  p99 {e['p99']:9.2f} {u}  n {e['n']}  {verdict}{count}"


def whole_trial_row(wt: dict[str, Any]) -> str:
    """The console line of `whole_trial` (wall against sim time)."""
    return (f"{'whole_trial':20s} wall {wt['median']:.1f} s  sim {wt['sim_time_s']:.2f} s  real-time factor "
            f"{wt['real_time_factor']:.2f}  n 1{'  (SMOKE RUN)' if wt.get('smoke_run') else ''}")


def markdown_table(report: dict[str, Any]) -> str:
    """The README's bench section: the items with their targets, our figures beside the paper's, the comparisons."""
    m = report["machine"]
    lines = [
        f"Measured by `needle-pickup bench` on {m['cpu']} ({m['cores']} cores), commit "
        f"`{report['git_commit'][:12]}`, {report['date'][:10]}. One process, after warm-up, per call.",
        "",
        "| item | what | median | p99 | target | |",
        "|---|---|---|---|---|---|",
    ]
    for name, e in report["items"].items():
        t = e["target"]
        target = "" if t is None else target_text(t)
        verdict = "" if t is None else ("pass" if e["pass"] else "**miss**")
        extra = f" ({e['count']['name']}: median {e['count']['median']:g})" if "count" in e else ""
        lines.append(f"| `{name}` | {e['what']}{extra} | {e['median']:.2f} {e['unit']} | {e['p99']:.2f} {e['unit']} "
                     f"| {target} | {verdict} |")
    lines += _paper_lines(report)
    lines += comparison_lines(report.get("comparisons"))
    return "\n".join(lines)


def _paper_lines(report: dict[str, Any]) -> list[str]:
    """Our perception rate and whole-trial task time beside the paper's 8 fps and 8 s."""
    paper = report.get("paper")
    if paper is None:
        paper = load_paper_reference()
    items = report["items"]
    perc, trial = items.get("perception_640x480"), items.get("whole_trial")
    ours_rate = "not measured"
    if perc is not None:
        ours_rate = (f"**{1.0 / (perc['median'] / UNIT_SCALE[perc['unit']]):.0f} Hz** (640x480 stereo pair -> "
                     f"filtered pose, median {perc['median']:.2f} {perc['unit']}, one core)")
    ours_task = "not measured"
    if trial is not None:
        task = trial.get("task_time_s")
        smoke = " (SMOKE RUN: `--quick`, not a measurement)" if trial.get("smoke_run") else ""
        ours_task = (f"**{task:.1f} s**" if isinstance(task, int | float) else "no task time (task not completed)")
        ours_task += (f" in one trial ({trial.get('outcome')}), sim; the trial took {trial['median']:.1f} s wall for "
                      f"{trial['sim_time_s']:.1f} s sim (real-time factor {trial['real_time_factor']:.2f}){smoke}")
    return ["", "Beside the paper (D'Ettorre et al., real dVRK; `configs/paper_reference.yaml`):", "",
            "| | paper | ours |", "|---|---|---|",
            f"| needle tracking rate | **{paper['tracking_fps']:g} fps** (STRUCK, 25 fps stream) | {ours_rate} |",
            f"| task time (end of following to grasp) | **{paper['task_time_s']:g} s** | {ours_task} |"]


def comparison_lines(c: dict[str, Any] | None) -> list[str]:
    """The comparisons as bullet lines (those present: an ``--only`` run may hold some or none)."""
    if not c:
        return []
    out = ["", "Side by side on the same inputs (`comparisons` in bench.json):", ""]
    if "marker_tracker" in c:
        out += _tracker_lines(c["marker_tracker"])
    if "mpc_vs_dls" in c:
        out += _controller_lines(c["mpc_vs_dls"])
    return out


def _tracker_lines(mt: dict[str, Any]) -> list[str]:
    out = []
    for name, label in (("ours", "our marker tracker (pipeline, stereo pair)"), ("mil", "OpenCV TrackerMIL (6 boxes)")):
        r = mt[name]
        if not r.get("available", True):
            out.append(f"- {label}: not available ({r['reason']})")
            continue
        err = r["centroid_error_px"]
        err_text = ("no views found" if err is None
                    else f"centroid error median {err['median']:.2f} px, p95 {err['p95']:.2f} px")
        out.append(f"- {label}: {r['frame_ms']['median']:.2f} ms per frame median, {err_text}, "
                   f"{r['lost_views']}/{r['views']} views lost")
    return out


def _controller_lines(mc: dict[str, Any]) -> list[str]:
    out = []
    for name in ("mpc", "dls"):
        s, cl = mc["same_states"][name], mc["closed_loop"][name]
        out.append(f"- {name.upper()} at 500 Hz: step {s['step_ms']['median']:.3f} ms median (p99 "
                   f"{s['step_ms']['p99']:.3f} ms) on the same states; closed-loop tip error median "
                   f"{cl['tip_error_mm']['median']:.2f} mm (max {cl['tip_error_mm']['max']:.2f} mm), same target path")
    return out


def update_readme(readme: Path, report: dict[str, Any]) -> None:
    """Replace the text between the README's bench markers with `markdown_table` of a full run's report."""
    if "only" in report:
        raise ConfigError("--update-readme", str(readme),
                          f"a full bench run (this report holds only {', '.join(report['only'])})")
    text = readme.read_text()
    start, end = text.find(README_START), text.find(README_END)
    if start < 0 or end < start:
        raise ConfigError(str(readme), None, f"a README with {README_START} ... {README_END} markers")
    new = text[: start + len(README_START)] + "\n" + markdown_table(report) + "\n" + text[end:]
    readme.write_text(new)
