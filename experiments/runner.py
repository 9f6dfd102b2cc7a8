"""Runs a job's trials one by one, in a local process pool, or on Ray; records each as it finishes.

A job hands `execute` a picklable `WorkerSpec` (what each worker builds once: its simulator, planner and
estimator) and the keys of the trials still to do. Each finished record goes to the `TrialLog` (fsynced)
at once, whatever the order trials finish in, so a killed run loses only the trials in flight and
``--resume`` runs exactly the missing ones. An exception in one trial becomes a record with the error
and its traceback; the run goes on. Ctrl-C stops the pool and raises `Interrupted`.

Results do not depend on the number of workers: each trial seeds everything it draws from its own key
(see `experiments.trial`), and every worker's world is reset before each trial.
"""

from __future__ import annotations

import multiprocessing
import sys
import time
import traceback
from collections.abc import Callable, Hashable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

from experiments.errors import Interrupted
from experiments.results import TrialLog
from planner.errors import ConfigError


@dataclass(frozen=True)
class RunOptions:
    """How a job runs (command-line flags, not part of the experiment's config)."""

    resume: bool = False
    workers: int = field(default=1, metadata={"range": (1, 256)})
    backend: Literal["local", "ray"] = "local"

    def __post_init__(self) -> None:
        if not 1 <= self.workers <= 256:
            raise ConfigError("--workers", self.workers, "an integer in [1, 256]")
        if self.backend not in ("local", "ray"):
            raise ConfigError("--backend", self.backend, "one of ['local', 'ray']")


class TrialWorker(Protocol):
    def run(self, key: Any) -> dict[str, Any]: ...

    def close(self) -> None: ...


class WorkerSpec(Protocol):
    """Picklable recipe of a worker: `build()` runs once in the worker process."""

    def build(self) -> TrialWorker: ...


def error_record(key: Any, exc: BaseException, base: dict[str, Any]) -> dict[str, Any]:
    """The record of a trial that raised outside the trial's own error handling."""
    return {**base, "outcome": "error", "error": f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}",
            "end_reason": f"exception: {type(exc).__name__}: {exc}"}


class Progress:
    """One line per finished trial: count, successes so far, elapsed time and the ETA."""

    def __init__(self, total: int, already: int, describe: Callable[[dict[str, Any]], str]) -> None:
        self.total, self.done, self.new = total, already, 0
        self.successes = 0
        self._describe = describe
        self._t0 = time.perf_counter()

    def update(self, record: dict[str, Any]) -> None:
        self.done += 1
        self.new += 1
        self.successes += record.get("outcome") == "success"
        elapsed = time.perf_counter() - self._t0
        eta = elapsed / self.new * (self.total - self.done)
        print(f"[{self.done:3d}/{self.total}] success {self.successes}/{self.new} this run  "
              f"elapsed {_clock(elapsed)}  ETA {_clock(eta)}  | {self._describe(record)}", flush=True)


def _clock(seconds: float) -> str:
    m, s = divmod(round(seconds), 60)
    return f"{m}:{s:02d}"


def execute(spec: WorkerSpec, keys: Sequence[Hashable], base_record: Callable[[Any], dict[str, Any]],
            log: TrialLog, options: RunOptions, progress: Progress,
            local_worker: TrialWorker | None = None) -> None:
    """Run the trials `keys`; `local_worker` (already built, e.g. the one that calibrated) serves a
    one-worker local run. `base_record(key)` gives the identifying fields of an error record."""
    if not keys:
        return

    def finish(key: Any, record: dict[str, Any]) -> None:
        log.append(record)
        progress.update(record)

    try:
        if options.backend == "ray":
            _execute_ray(spec, keys, base_record, options.workers, finish)
        elif options.workers == 1:
            worker = local_worker or spec.build()
            try:
                for key in keys:
                    finish(key, _guarded(worker, key, base_record))
            finally:
                if local_worker is None:
                    worker.close()
        else:
            _execute_pool(spec, keys, base_record, options.workers, finish)
    except KeyboardInterrupt:
        print(f"\ninterrupted: {progress.done} of {progress.total} trials are saved in {log.path}; "
              "run again with --resume to continue", file=sys.stderr, flush=True)
        raise Interrupted("interrupted by the user (Ctrl-C); --resume continues") from None


def _guarded(worker: TrialWorker, key: Any, base_record: Callable[[Any], dict[str, Any]]) -> dict[str, Any]:
    try:
        return worker.run(key)
    except Exception as exc:  # one bad trial is recorded, the run goes on (issue 7)
        return error_record(key, exc, base_record(key))


# ---------------------------------------------------------------------------------------- local pool

_POOL_WORKER: TrialWorker | None = None


def _pool_init(spec: WorkerSpec) -> None:
    global _POOL_WORKER
    _POOL_WORKER = spec.build()


def _pool_run(key: Any, base_record: Callable[[Any], dict[str, Any]]) -> dict[str, Any]:
    if _POOL_WORKER is None:
        raise RuntimeError("worker not initialised")
    return _guarded(_POOL_WORKER, key, base_record)


def _execute_pool(spec: WorkerSpec, keys: Sequence[Hashable], base_record: Callable[[Any], dict[str, Any]],
                  workers: int, finish: Callable[[Any, dict[str, Any]], None]) -> None:
    # "spawn": a forked child would share the parent's OpenGL (EGL) context and MuJoCo state.
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=min(workers, len(keys)), mp_context=ctx, initializer=_pool_init,
                               initargs=(spec,))
    try:
        pending: dict[Future[dict[str, Any]], Any] = {pool.submit(_pool_run, k, base_record): k for k in keys}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                key = pending.pop(fut)
                try:
                    record = fut.result()
                except Exception as exc:  # the worker process itself died (e.g. in its set-up)
                    record = error_record(key, exc, base_record(key))
                finish(key, record)
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.terminate()
        raise
    pool.shutdown(wait=True)


# ---------------------------------------------------------------------------------------- Ray


def _execute_ray(spec: WorkerSpec, keys: Sequence[Hashable], base_record: Callable[[Any], dict[str, Any]],
                 workers: int, finish: Callable[[Any, dict[str, Any]], None]) -> None:
    try:
        import ray
    except ImportError as exc:
        raise ConfigError("--backend", "ray", "an installed Ray (pip install '.[ray]'), or --backend local") from exc
    if not ray.is_initialized():
        ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)

    @ray.remote(num_cpus=1)
    class RayWorker:
        def __init__(self, spec: WorkerSpec) -> None:
            self.worker = spec.build()

        def run(self, key: Any) -> dict[str, Any]:
            return _guarded(self.worker, key, base_record)

    actors = [RayWorker.remote(spec) for _ in range(min(workers, len(keys)))]
    queue = list(keys)
    running: dict[Any, tuple[Any, Any]] = {}
    for actor in actors:
        if queue:
            key = queue.pop(0)
            running[actor.run.remote(key)] = (key, actor)
    try:
        while running:
            ready, _ = ray.wait(list(running), num_returns=1)
            key, actor = running.pop(ready[0])
            try:
                record = ray.get(ready[0])
            except Exception as exc:  # the actor died
                record = error_record(key, exc, base_record(key))
            finish(key, record)
            if queue:
                nxt = queue.pop(0)
                running[actor.run.remote(nxt)] = (nxt, actor)
    finally:
        for actor in actors:
            ray.kill(actor)
