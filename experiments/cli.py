"""``needle-pickup`` (also ``python -m experiments``): run experiment configs."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from experiments import bench, kinematics_dry_run, trial
from experiments.config import apply_overrides, build, read_yaml
from planner.errors import ConfigError, PlannerError

# Each job name maps to its config schema and its runner.
JOBS = {
    "kinematics_dry_run": (kinematics_dry_run.DryRunConfig, kinematics_dry_run.run),
    "pickup_trial": (trial.TrialConfig, trial.run),
}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="needle-pickup", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run an experiment config")
    run.add_argument("config", type=Path, help="YAML config, e.g. configs/default.yaml")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                     help="override a config value (repeatable), e.g. --set trials=3")
    run.add_argument("--out", type=Path, default=None, help="output folder (default results/<config name>)")
    run.add_argument("--resume", action="store_true", help="keep finished trials in OUT and run the rest")
    b = sub.add_parser("bench", help="time every hot path; write bench.json and print a table")
    b.add_argument("--config", type=Path, default=Path(__file__).resolve().parent.parent / "configs" / "bench.yaml")
    b.add_argument("--out", type=Path, default=Path("results") / "bench")
    b.add_argument("--quick", action="store_true", help="few repeats: a smoke test of the schema, not a measurement")
    b.add_argument("--update-readme", type=Path, default=None, metavar="README",
                   help="rewrite the performance table between the bench markers of README")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command == "bench":
        return _bench(args)
    try:
        doc = apply_overrides(read_yaml(args.config), args.overrides)
        job = doc.get("job")
        if job not in JOBS:
            raise ConfigError("job", job, f"one of {sorted(JOBS)}")
        schema, runner = JOBS[job]
        cfg = build(schema, doc)
        out = args.out or Path("results") / args.config.stem
        summary = runner(cfg, out, args.resume)
    except PlannerError as exc:
        print(f"needle-pickup: error: {exc}", file=sys.stderr)
        return 2
    print(_format_summary(summary, out))
    return 0


def _format_summary(summary: dict[str, object], out: Path) -> str:
    lines = [f"\nResults in {out}/"]
    for key, value in summary.items():
        if isinstance(value, dict):
            parts = ", ".join(f"{k} {v:.4g}" for k, v in value.items())
            lines.append(f"  {key:32s} {parts}")
        else:
            lines.append(f"  {key:32s} {value}")
    return "\n".join(lines)


def _bench(args: argparse.Namespace) -> int:
    try:
        cfg = build(bench.BenchConfig, read_yaml(args.config))
        report = bench.run(cfg, args.out, args.quick)
        if args.update_readme is not None:
            bench.update_readme(args.update_readme, report)
    except PlannerError as exc:
        print(f"needle-pickup: error: {exc}", file=sys.stderr)
        return 2
    print(f"\nWrote {args.out / bench.BENCH_FILE}")
    return 0
