"""``needle-pickup bench``: time every hot path in one process, write ``bench.json``, print a table.

Each item is timed call by call (``perf_counter_ns``) after a warm-up, on inputs drawn from a seeded
set so no call is a cache-friendly repeat. Where a machine-independent count exists (solver
iterations) it is recorded beside the times. Nothing here asserts a timing: CI only checks the schema.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from experiments.environment import git_commit, machine_info, versions
from experiments.results import write_json
from planner.casadi_fk import fk_function
from planner.ik import analytic_ik, dls_ik
from planner.kinematics import PSM
from planner.trajectory import JointState, MotionLimits, TrajectoryPlanner

BENCH_FILE = "bench.json"
README_START = "<!-- bench:start -->"
README_END = "<!-- bench:end -->"


@dataclass(frozen=True)
class Target:
    """Upper bounds on an item's median and/or p99, in `unit`; an omitted bound is not checked."""

    unit: Literal["us", "ms", "s"] = "us"
    median_max: float = field(default=math.inf, metadata={"range": (0.0, 1e12)})
    p99_max: float = field(default=math.inf, metadata={"range": (0.0, 1e12)})
    source: str = ""

    def as_json(self) -> dict[str, Any]:
        return {"unit": self.unit, "source": self.source,
                "median_max": None if math.isinf(self.median_max) else self.median_max,
                "p99_max": None if math.isinf(self.p99_max) else self.p99_max}

    def text(self) -> str:
        parts = [f"median <= {self.median_max:g}"] if math.isfinite(self.median_max) else []
        parts += [f"p99 <= {self.p99_max:g}"] if math.isfinite(self.p99_max) else []
        return " and ".join(parts) + f" {self.unit}"


@dataclass(frozen=True)
class BenchConfig:
    job: Literal["bench"]
    seed: int = field(default=0, metadata={"range": (0, 2**31 - 1)})
    repeats: int = field(default=3000, metadata={"range": (10, 10_000_000)})
    quick_repeats: int = field(default=100, metadata={"range": (10, 10_000_000)})
    warmup: int = field(default=200, metadata={"range": (0, 1_000_000)})
    targets: dict[str, Target] = field(default_factory=dict)


_UNIT_SCALE = {"us": 1e6, "ms": 1e3, "s": 1.0}


@dataclass
class Item:
    """One benchmark: `call(i)` runs the i-th input; `count(i)`, if given, returns its iteration count."""

    name: str
    what: str
    call: Callable[[int], Any]
    unit: str = "us"
    count_name: str | None = None
    counts: list[int] = field(default_factory=list)
    max_n: int | None = None  # cap on timed calls for slow items (each call is a full solve)
    warmup_n: int | None = None  # override of the warm-up count (0 for stateful sequences)


def _time_item(item: Item, repeats: int, warmup: int) -> np.ndarray:
    if item.max_n is not None:
        repeats, warmup = min(repeats, item.max_n), min(warmup, max(item.max_n // 10, 1))
    if item.warmup_n is not None:
        warmup = item.warmup_n
    for i in range(warmup):
        item.call(i)
    out = np.empty(repeats)
    clock = time.perf_counter_ns
    for i in range(repeats):
        t0 = clock()
        item.call(i)
        out[i] = clock() - t0
    return out * 1e-9 * _UNIT_SCALE[item.unit]


def planner_items(psm: PSM, n_inputs: int, seed: int) -> list[Item]:
    import pinocchio as pin

    rng = np.random.default_rng(seed)
    lo = psm.cartesian_lower.copy()
    lo[psm.insertion_index] = 0.05
    Q = rng.uniform(lo, psm.upper, size=(n_inputs, psm.n_joints))
    Ts = [psm.fk(q) for q in Q]
    noise = rng.uniform(-0.2, 0.2, size=Q.shape)
    noise[:, psm.insertion_index] *= 0.1
    seeds = np.clip(Q + noise, psm.cartesian_lower, psm.upper)
    model, data, fid = psm.pinocchio.model, psm.pinocchio.data, psm.pinocchio.tip_frame_id
    fk_ca = fk_function(psm.params)
    planner = TrajectoryPlanner(MotionLimits.for_psm(psm))
    jaw = psm.params.jaw
    W = np.column_stack([Q, rng.uniform(jaw.lower, jaw.upper, n_inputs)])
    z7 = np.zeros(7)
    starts = [JointState(w, z7, z7) for w in W]
    n = n_inputs

    def pin_fk(i: int) -> None:
        pin.framesForwardKinematics(model, data, Q[i % n])

    def pin_jac(i: int) -> None:
        pin.computeFrameJacobian(model, data, Q[i % n], fid, pin.LOCAL_WORLD_ALIGNED)

    dls_item = Item("dls_ik", "DLS IK (Pinocchio) to 1e-9 m / 1e-9 rad from a seed within 0.2 rad",
                    lambda i: None, count_name="iterations")

    def dls(i: int) -> None:
        r = dls_ik(psm, Ts[i % n], seeds[i % n])
        dls_item.counts.append(r.iterations if r.converged else -1)

    dls_item.call = dls
    return [
        Item("fk_numpy", "numpy FK, T_rc_tip", lambda i: psm.fk(Q[i % n])),
        Item("fk_casadi", "CasADi FK (compiled Function call)", lambda i: fk_ca(Q[i % n])),
        Item("fk_pinocchio", "Pinocchio framesForwardKinematics", pin_fk),
        Item("jacobian_numpy", "numpy geometric Jacobian", lambda i: psm.jacobian(Q[i % n])),
        Item("jacobian_pinocchio", "Pinocchio computeFrameJacobian (LOCAL_WORLD_ALIGNED)", pin_jac),
        Item("analytic_ik", "closed-form IK incl. input and limit checks", lambda i: analytic_ik(psm, Ts[i % n])),
        dls_item,
        Item("ruckig_7dof", "Ruckig rest-to-rest segment, 6 joints + jaw, incl. checks",
             lambda i: planner.segment(starts[i % n], W[(i + 1) % n])),
        Item("ruckig_path_3step", "home, pre-grasp, grasp, home: 3 chained 7-DoF segments",
             lambda i: planner.through_waypoints([W[i % n], W[(i + 1) % n], W[(i + 2) % n], W[i % n]])),
    ]


def servo_items(psm: PSM, n_inputs: int, seed: int) -> list[Item]:
    """Controller steps inside closed-loop runs toward random reachable targets (warm starts as in use).

    Every 500 steps the target jumps to a new random point, so transients (many active constraints)
    and steady tracking both appear in the sample. Counts: OSQP iterations; -1 marks a DLS fallback.
    """
    from servo import make_controller
    from servo.config import MPCConfig, ServoConfig
    from servo.types import ServoTarget

    rng = np.random.default_rng(seed)
    lo = psm.cartesian_lower.copy()
    lo[psm.insertion_index] = 0.08
    goals = [ServoTarget.position(psm.fk(q)[:3, 3]) for q in rng.uniform(lo * 0.5, psm.upper * 0.5, (64, 6))]

    def make(kind: str, horizon: int) -> Item:
        ctrl = make_controller(kind, ServoConfig(mpc=MPCConfig(horizon=horizon)), psm)  # type: ignore[arg-type]
        ctrl.reset(psm.q_home)
        item = Item(f"{kind}_step" + (f"_n{horizon}" if kind == "mpc" else ""),
                    f"{kind.upper()} control step incl. safety filter" + (f", N={horizon}" if kind == "mpc" else ""),
                    lambda i: None, count_name="osqp_iterations" if kind == "mpc" else None)

        def call(i: int) -> None:
            cmd = ctrl.step(goals[(i // 500) % len(goals)])
            if kind == "mpc":
                item.counts.append(cmd.iterations if cmd.source.value == "mpc" else -1)

        item.call = call
        return item

    return [make("mpc", 10), make("mpc", 20), make("dls", 10)]


def perception_items(seed: int, n_frames: int = 100) -> list[Item]:
    """Stereo pair -> filtered needle estimate, frame by frame over a rendered 25 Hz sequence.

    The sequence (synthetic renderer of `estimation.synthetic`, tissue background, 125 mm away): the
    needle moves for 2 s, then rests for 2 s. Timed per frame from the first (full-image initialisation)
    frame on, so the p99 includes initialisation and the still-pose batch fit; no warm-up.
    """
    import math

    from estimation import frames
    from estimation.camera import StereoRig
    from estimation.config import EstimationConfig
    from estimation.needle import NeedleModel
    from estimation.pipeline import NeedlePipeline
    from estimation.synthetic import render_stereo, tissue_background

    rate_hz = 25.0  # the paper's stream; 100 frames = 4 s

    def pose(t: float) -> np.ndarray:
        s = min(t, 2.0)
        c = np.array([0.006 * math.sin(math.pi * s), 0.004 * math.sin(2 * math.pi * s / 3.0), 0.125])
        w = np.array([math.pi + 0.3 * math.sin(math.pi * s), 0.25 * math.sin(2 * math.pi * s / 3.0), 0.4 * s])
        return frames.transform(frames.so3_exp(w), c)

    items = []
    for width, height in ((640, 480), (1280, 1024)):
        rig = StereoRig.parallel(width, height, 800.0 * width / 640.0, 0.005)
        model = NeedleModel.from_yaml()
        config = EstimationConfig.from_yaml()
        rng = np.random.default_rng(seed)
        bg = (tissue_background(width, height, rng), tissue_background(width, height, rng))
        seq = [render_stereo(rig, model, pose(k / rate_hz), bg, rng=rng) for k in range(n_frames)]
        pipe = NeedlePipeline(rig, model, config)

        def call(i: int, seq=seq, pipe=pipe) -> None:  # noqa: ANN001 - bound per resolution
            left, right = seq[i % len(seq)]
            pipe.process(left, right, i / rate_hz)

        items.append(Item(f"perception_{width}x{height}", f"stereo pair -> filtered needle estimate, {width}x{height}",
                          call, unit="ms", max_n=n_frames, warmup_n=0))
    return items


def grasp_items(seed: int, n_cases: int = 400) -> list[Item]:
    """One grasp plan per call, each on a new random needle with a reachable grasp, from home.

    Count: NLP iterations; -1 marks a plan that came from the grid fallback.
    """
    from planner.grasp_bench import scenarios
    from planner.grasp_plan import GraspPlanner, PlanSolver

    planner = GraspPlanner()
    cases = scenarios(planner, n_cases, seed)
    item = Item("grasp_plan", "grasp optimisation (NLP, warm-started), random reachable needle",
                lambda i: None, unit="ms", count_name="nlp_iterations", max_n=200)

    def call(i: int) -> None:
        c = cases[i % len(cases)]
        plan = planner.plan(c.T_rc_needle, c.needle)
        item.counts.append(plan.iterations if plan.solver is PlanSolver.NLP else -1)

    item.call = call
    return [item]


def run(cfg: BenchConfig, out: Path, quick: bool) -> dict[str, Any]:
    repeats = cfg.quick_repeats if quick else cfg.repeats
    warmup = min(cfg.warmup, repeats) if quick else cfg.warmup
    psm = PSM.default()
    items = (planner_items(psm, n_inputs=max(repeats, 16), seed=cfg.seed) + servo_items(psm, repeats, cfg.seed)
             + grasp_items(cfg.seed, 20 if quick else 400) + perception_items(cfg.seed, 25 if quick else 100))
    unknown = sorted(set(cfg.targets) - {it.name for it in items})
    if unknown:
        from planner.errors import ConfigError

        raise ConfigError(f"targets.{unknown[0]}", unknown[0], f"one of {sorted(it.name for it in items)}")
    results: dict[str, Any] = {}
    for item in items:
        item.counts.clear()
        samples = _time_item(item, repeats, warmup)
        entry: dict[str, Any] = {
            "what": item.what,
            "median": float(np.median(samples)),
            "p99": float(np.percentile(samples, 99)),
            "n": int(samples.size),
            "unit": item.unit,
            "target": None,
            "pass": None,
        }
        target = cfg.targets.get(item.name)
        if target is not None:
            to_target = _UNIT_SCALE[target.unit] / _UNIT_SCALE[item.unit]
            entry["target"] = target.as_json()
            entry["pass"] = bool(entry["median"] * to_target <= target.median_max
                                 and entry["p99"] * to_target <= target.p99_max)
        if item.count_name:
            c = np.array(item.counts[-samples.size:])
            ok = c[c >= 0]
            entry["count"] = {"name": item.count_name, "median": float(np.median(ok)) if ok.size else None,
                              "p99": float(np.percentile(ok, 99)) if ok.size else None,
                              "max": int(c.max()), "failures": int((c < 0).sum())}
        results[item.name] = entry
        print(_row(item.name, entry), flush=True)
    report = {"items": results, "machine": machine_info(), "versions": versions(), "git_commit": git_commit(),
              "quick": quick, "date": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / BENCH_FILE, report)
    return report


def _row(name: str, e: dict[str, Any]) -> str:
    t = e["target"]
    verdict = "" if t is None else f"{_target_text(t)}: {'pass' if e['pass'] else 'MISS'}"
    count = f"  {e['count']['name']} median {e['count']['median']}" if "count" in e else ""
    u = e["unit"]
    return f"{name:20s} median {e['median']:9.2f} {u}  p99 {e['p99']:9.2f} {u}  n {e['n']}  {verdict}{count}"


def _target_text(t: dict[str, Any]) -> str:
    parts = [f"median <= {t['median_max']:g}"] if t["median_max"] is not None else []
    parts += [f"p99 <= {t['p99_max']:g}"] if t["p99_max"] is not None else []
    return " and ".join(parts) + f" {t['unit']}"


def markdown_table(report: dict[str, Any]) -> str:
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
        target = "" if t is None else _target_text(t)
        verdict = "" if t is None else ("pass" if e["pass"] else "**miss**")
        extra = f" ({e['count']['name']}: median {e['count']['median']:g})" if "count" in e else ""
        lines.append(f"| `{name}` | {e['what']}{extra} | {e['median']:.2f} {e['unit']} | {e['p99']:.2f} {e['unit']} "
                     f"| {target} | {verdict} |")
    perc = report["items"].get("perception_640x480")
    if perc is not None:
        hz = 1e3 / perc["median"] if perc["unit"] == "ms" else float("nan")
        lines += ["", f"Beside the paper (real dVRK): its tracker ran at **8 fps** on a 25 fps stream; ours handles a "
                  f"640x480 stereo pair in {perc['median']:.2f} ms median (**{hz:.0f} Hz**, one core). The paper's "
                  f"task took **8 s**; ours took 3.8 s in the main job's one trial (`make demo`; statistics over 40 "
                  f"trials are issue 7)."]
    return "\n".join(lines)


def update_readme(readme: Path, report: dict[str, Any]) -> None:
    text = readme.read_text()
    start, end = text.find(README_START), text.find(README_END)
    if start < 0 or end < start:
        from planner.errors import ConfigError

        raise ConfigError(str(readme), None, f"a README with {README_START} ... {README_END} markers")
    new = text[: start + len(README_START)] + "\n" + markdown_table(report) + "\n" + text[end:]
    readme.write_text(new)
