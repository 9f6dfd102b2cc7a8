"""``needle-pickup`` (also ``python -m experiments``): run experiment configs."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from experiments import (
    bench,
    calibration_experiment,
    estimation_accuracy,
    kinematics_dry_run,
    path_planning,
    report,
    robustness,
    trial,
)
from experiments.config import apply_overrides, build, read_yaml
from experiments.environment import environment
from experiments.errors import Interrupted
from experiments.paper import load_paper_reference
from experiments.results import CONFIG_FILE, ENVIRONMENT_FILE, SUMMARY_FILE, read_config, read_records, write_json
from experiments.runner import RunOptions
from planner.errors import ConfigError, NeedlePickupError

# Each job name maps to its config schema and its runner.
JOBS = {
    "kinematics_dry_run": (kinematics_dry_run.DryRunConfig, kinematics_dry_run.run),
    "pickup_trial": (trial.TrialConfig, trial.run),
    "calibration": (calibration_experiment.CalibrationExperimentConfig, calibration_experiment.run),
    "path_planning": (path_planning.PathPlanningConfig, path_planning.run),
    "robustness": (robustness.RobustnessConfig, robustness.run),
    "estimation_accuracy": (estimation_accuracy.EstimationAccuracyConfig, estimation_accuracy.run),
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
    run.add_argument("--workers", type=int, default=1, metavar="N",
                     help="run trials in N worker processes (each builds its own simulator)")
    run.add_argument("--backend", choices=("local", "ray"), default="local",
                     help="local process pool, or Ray actors (pip install '.[ray]')")
    rep = sub.add_parser("report", help="rebuild summary.json and report.md of a run from its trials.jsonl")
    rep.add_argument("run_dir", type=Path, help="a run's output folder, e.g. results/approach_grasp_40")
    b = sub.add_parser("bench", help="time every hot path; write bench.json and print a table")
    b.add_argument("--config", type=Path, default=Path(__file__).resolve().parent.parent / "configs" / "bench.yaml")
    b.add_argument("--out", type=Path, default=Path("results") / "bench")
    b.add_argument("--quick", action="store_true", help="few repeats: a smoke test of the schema, not a measurement")
    b.add_argument("--update-readme", type=Path, default=None, metavar="README",
                   help="rewrite the performance table between the bench markers of README")
    b.add_argument("--only", nargs="+", default=None, metavar="NAME",
                   help="time only these items or comparisons (names as in bench.json, comma- or space-separated)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command == "bench":
        return _bench(args)
    if args.command == "report":
        return _report(args.run_dir)
    try:
        doc = apply_overrides(read_yaml(args.config), args.overrides)
        job = doc.get("job")
        if job not in JOBS:
            raise ConfigError("job", job, f"one of {sorted(JOBS)}")
        schema, runner = JOBS[job]
        cfg = build(schema, doc)
        out = args.out or Path("results") / args.config.stem
        options = RunOptions(resume=args.resume, workers=args.workers, backend=args.backend)
        summary = runner(cfg, out, options)
    except Interrupted as exc:
        print(f"needle-pickup: {exc}", file=sys.stderr)
        return 130
    except NeedlePickupError as exc:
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


# Jobs whose summary is a function of their trial records (and config) alone.
REBUILDERS = {"pickup_trial": trial.summarise}


def _report(run_dir: Path) -> int:
    try:
        config_path = run_dir / CONFIG_FILE
        if not config_path.is_file():
            raise ConfigError(str(config_path), None, "the resolved config of a run (run it first)")
        config = read_config(run_dir)
        job = config.get("job")
        if job not in REBUILDERS:
            raise ConfigError(f"{config_path}: job", job,
                              f"a job whose report rebuilds from trials: {sorted(REBUILDERS)}")
        cfg = build(JOBS[job][0], config)
        records = read_records(run_dir)
        summary = REBUILDERS[job](records, cfg)
        write_json(run_dir / SUMMARY_FILE, summary)
        env_path = run_dir / ENVIRONMENT_FILE  # the run's own environment; today's if the run predates it
        env = json.loads(env_path.read_text()) if env_path.is_file() else environment()
        path = report.write_report(run_dir, summary, records, config, load_paper_reference(), env)
    except NeedlePickupError as exc:
        print(f"needle-pickup: error: {exc}", file=sys.stderr)
        return 2
    print(f"Rebuilt {run_dir / SUMMARY_FILE} and {path} from {len(records)} trial records")
    return 0


def _bench(args: argparse.Namespace) -> int:
    try:
        cfg = build(bench.BenchConfig, read_yaml(args.config))
        report = bench.run(cfg, args.out, args.quick, args.only)
        if args.update_readme is not None:
            bench.update_readme(args.update_readme, report)
    except NeedlePickupError as exc:
        print(f"needle-pickup: error: {exc}", file=sys.stderr)
        return 2
    print(f"\nWrote {args.out / bench.BENCH_FILE}")
    return 0
