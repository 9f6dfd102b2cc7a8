"""``report.md`` of the ``estimation_accuracy`` job: one table row per scenario (docs/estimation.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from experiments.report_format import NA

REPORT_FILE = "report.md"


def _f(v: Any, digits: int = 2) -> str:
    if v is None:
        return NA
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    return f"{v:.{digits}f}"


def _get(w: dict[str, Any], key: str, stat: str) -> Any:
    block = w.get(key)
    return block.get(stat) if isinstance(block, dict) else None


def accuracy_table(scenarios: dict[str, Any], window: str) -> list[str]:
    """Markdown rows of `window` ("settled" or "all") for every scenario of the job's summary."""
    lines = [
        "| scenario | frames | centre mean / p99 [mm] | abs x / y / z mean [mm] | normal mean / median / p99 [deg] "
        "| in-plane mean [deg] | flips: rate (events) | tip/tail reversed: rate | NEES centre mean [95 % bounds] "
        "| NEES pose mean | measured / coasted / lost |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, s in scenarios.items():
        w = s[window]
        nc = w.get("nees_centre") or {}
        bounds = nc.get("mean_bounds")
        lines.append(
            f"| {name} | {w['frames']} | {_f(_get(w, 'centre_mm', 'mean'))} / {_f(_get(w, 'centre_mm', 'p99'))} "
            f"| {_f(_get(w, 'centre_x_mm', 'mean'))} / {_f(_get(w, 'centre_y_mm', 'mean'))} / "
            f"{_f(_get(w, 'centre_z_mm', 'mean'))} "
            f"| {_f(_get(w, 'normal_deg', 'mean'), 1)} / {_f(_get(w, 'normal_deg', 'median'), 1)} / "
            f"{_f(_get(w, 'normal_deg', 'p99'), 1)} | {_f(_get(w, 'in_plane_deg', 'mean'), 1)} "
            f"| {_f(w.get('flip_rate'))} ({_f(w.get('flip_events'))}) | {_f(w.get('reversed_rate'))} "
            f"| {_f(nc.get('mean'), 1)} [{NA if bounds is None else f'{bounds[0]:.2f}-{bounds[1]:.2f}'}] "
            f"| {_f(_get(w, 'nees_pose', 'mean'), 1)} "
            f"| {_f(w.get('fraction_measured'))} / {_f(w.get('fraction_coasted'))} / {_f(w.get('fraction_lost'))} |")
    return lines


def write_accuracy_report(out: Path, result: dict[str, Any], config: dict[str, Any], env: dict[str, Any]) -> Path:
    """Write ``report.md`` in `out` from the job's `result` (summary.json's content)."""
    rig = result["rig"]
    lines = [
        "# Estimation accuracy on MuJoCo renders",
        "",
        f"- commit `{env.get('git_commit', NA)}`; sim config `{result['sim_config']}`; needle features "
        f"`{result['needle_features']}`; rig: {rig.get('rig', NA)}",
        f"- estimation config `{config.get('estimation_config')}` with overrides `{config.get('estimation') or {}}`",
        "- errors in the left camera's frame `ee` (x right, y down, z depth); normal error = angle between the "
        "estimated and true plane normals (a mirror flip shows as ~180 deg); flip = normal error > 90 deg; "
        "NEES bounds: the 95 % interval of the mean of N independent chi-square(3) frames "
        "(consecutive frames are correlated, so treat them as indicative)",
        "",
        f"## Settled: from {config.get('settled_after_s')} s after each sequence's first frame",
        "",
        *accuracy_table(result["scenarios"], "settled"),
        "",
        "## All frames (including the initialisation)",
        "",
        *accuracy_table(result["scenarios"], "all"),
        "",
    ]
    path = out / REPORT_FILE
    path.write_text("\n".join(lines))
    return path
