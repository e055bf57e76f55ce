"""The online stages side by side: a dependency graph and a pool of worker processes that runs it.

Run as a chain, the online pipeline keeps one core busy: the calibration capture, then calibrate, then
the hand-eye capture... Yet the hand-eye capture and the workspace analysis need only the scenario, and
the trials need each other not at all, so on two cores they can run beside the chain::

    capture -> calibrate -> table --------------------.
    handeye_capture ------> handeye (+ calibrate) ----+--> trial 0, trial 1, ... (side by side)
                   `-> workspace ---------------------'

Each stage reads and writes only the run directory (info.json is locked while a stage registers:
edgegrasp.recording.layout) and its output depends on its inputs alone, so the files are the same, bit
for bit, whatever ran beside it (tests/stages/test_pool.py compares them with a serial run). The
worker processes fork from a ``forkserver`` that imports the stages' libraries once (PyBullet, OpenCV,
SciPy, Matplotlib); it can be started early (``warm``), e.g. while a Prefect server boots. The two
captures then render in their own process (sim/views.py's workers would only compete with each other).

``EDGEGRASP_STAGE_WORKERS`` sets the number of processes; 1 runs every stage in the calling process,
one after the other (the chain above, as before).
"""

from __future__ import annotations

import atexit
import multiprocessing
import os
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from edgegrasp.stages.run import Run

__all__ = [
    "DEPENDS",
    "STAGE_NAMES",
    "TRIAL_DEPENDS",
    "StagePool",
    "run_graph",
    "shared_pool",
    "stage_workers",
    "waits_for",
]

WORKERS_ENV = "EDGEGRASP_STAGE_WORKERS"
MAX_WORKERS = 2  # more than two worker processes gained nothing measurable on this graph

# stage -> the stages whose output it reads; every trial reads TRIAL_DEPENDS
DEPENDS: dict[str, tuple[str, ...]] = {
    "capture": (),
    "handeye_capture": (),
    "workspace": (),
    "calibrate": ("capture",),
    "table": ("calibrate",),
    "handeye": ("calibrate", "handeye_capture"),
}
TRIAL_DEPENDS = ("table", "handeye", "workspace")
STAGE_NAMES = tuple(DEPENDS)
# scheduling only (not data): with two workers, the two long captures start first; the workspace (~2 s)
# then runs while calibrate does, off the path to the trials
AFTER: dict[str, tuple[str, ...]] = {"workspace": ("handeye_capture",)}


def waits_for(stage: str) -> tuple[str, ...]:
    """The stages that must end before ``stage`` starts: what it reads (DEPENDS) and AFTER."""
    return DEPENDS[stage] + AFTER.get(stage, ())


# what the worker processes import once, in the forkserver, before any of them forks
PRELOAD = ["edgegrasp.stages.online", "edgegrasp.stages.calibrate", "edgegrasp.stages.handeye",
           "edgegrasp.sim.capture", "edgegrasp.sim.handeye_capture", "edgegrasp.workspace.run",
           "edgegrasp.camera.images", "scipy.optimize", "matplotlib.pyplot"]  # fmt: skip


def stage_workers() -> int:
    """Processes for the online stages: WORKERS_ENV if set, else the cores this process may use (at
    most MAX_WORKERS; 1 on a single core: every stage in this process)."""
    from edgegrasp.sim.views import env_workers, usable_cores

    env = env_workers(WORKERS_ENV)
    return env if env is not None else max(1, min(usable_cores(), MAX_WORKERS))


def run_stage(run_dir: str, stage: str, render_workers: int | None = None) -> bool:
    """Run one stage of DEPENDS on a run (edgegrasp.stages.online); True when it ran, False when the
    run already held its output. render_workers: the captures' rendering processes (None: their own
    choice)."""
    from edgegrasp.stages import online

    run = Run.open(run_dir)
    if stage == "capture":
        return online.stage_capture(run, render_workers)
    if stage == "handeye_capture":
        return online.stage_handeye_capture(run, render_workers)
    fns: dict[str, Callable[[Run], bool]] = {"calibrate": online.stage_calibrate, "table": online.stage_table,
                                            "handeye": online.stage_handeye_solve,
                                            "workspace": online.stage_workspace}  # fmt: skip
    if stage not in fns:
        raise ValueError(f"unknown stage {stage!r} (one of {', '.join(STAGE_NAMES)})")
    return fns[stage](run)


def run_trial(run_dir: str, trial: int) -> Any:
    """One trial (edgegrasp.stages.online.run_trial); its TrialResult."""
    from edgegrasp.stages import online

    return online.run_trial(Run.open(run_dir), trial)


def _current(run_dir: str, stage: str) -> bool:
    """Whether a stage (or "trial_NNN") would only be skipped: its output is in the run for today's inputs."""
    from edgegrasp.stages import online

    run = Run.open(run_dir)
    if stage.startswith("trial_"):
        return run.is_done(stage, online.trial_key(run, int(stage.removeprefix("trial_"))))
    return online.is_current(run, stage)


def _now(fn: Callable[..., Any], *args: Any) -> Future[Any]:
    done: Future[Any] = Future()
    try:
        done.set_result(fn(*args))
    except BaseException as exc:
        done.set_exception(exc)
    return done


class StagePool:
    """Runs stages and trials: in worker processes (workers > 1) or in this process (workers == 1). A
    context manager; ``submit`` returns a Future either way."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = stage_workers() if workers is None else max(1, int(workers))
        self._pool: ProcessPoolExecutor | None = None
        if self.workers > 1:
            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(PRELOAD)
            self._pool = ProcessPoolExecutor(self.workers, mp_context=ctx)

    def warm(self) -> None:
        """Start the worker processes now (their imports run while the caller does something else)."""
        if self._pool is not None:
            for f in [self._pool.submit(os.getpid) for _ in range(self.workers)]:
                f.add_done_callback(lambda _: None)

    def stage(self, run_dir: str, stage: str) -> Future[bool]:
        """The stage's future (its result: whether it ran). A stage that is current (its output is in
        the run for today's inputs) is answered here, False, without starting a worker."""
        if self._pool is None or _current(run_dir, stage):
            return _now(run_stage, run_dir, stage)
        # side by side, the two captures each render in their own process (see the module doc)
        return self._submit(run_stage, run_dir, stage, 1)

    def trial(self, run_dir: str, trial: int) -> Future[Any]:
        """The trial's future (its TrialResult); a finished trial is read here, from its result.json."""
        if self._pool is None or _current(run_dir, f"trial_{trial:03d}"):
            return _now(run_trial, run_dir, trial)
        return self._submit(run_trial, run_dir, trial)

    def _submit(self, fn: Callable[..., Any], *args: Any) -> Future[Any]:
        assert self._pool is not None
        try:
            return self._pool.submit(fn, *args)
        except BrokenProcessPool:  # a worker died (killed, out of memory): start new ones once
            self.close()
            self.__init__(self.workers)  # type: ignore[misc]
            assert self._pool is not None
            return self._pool.submit(fn, *args)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> StagePool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_SHARED: StagePool | None = None
_SHARED_LOCK = threading.Lock()


def shared_pool() -> StagePool:
    """This process's StagePool, started on first use and closed at exit: the CLI warms it before a
    Prefect server is up, and the grasp flow's tasks (threads) and later flow runs of a served
    deployment use the same worker processes."""
    global _SHARED
    with _SHARED_LOCK:
        if _SHARED is None:
            _SHARED = StagePool()
            atexit.register(_SHARED.close)
        return _SHARED


def run_graph(pool: StagePool, run_dir: str, trials: Iterable[int],
              on_stage: Callable[[str, bool], object] = lambda name, ran: None) -> list[Any]:  # fmt: skip
    """Every stage of DEPENDS, then the trials, each as soon as what it reads is done; ``on_stage(name,
    ran)`` as each stage ends (in the order they end). Returns the TrialResults in trial order. The first
    stage to fail raises here (nothing later is started)."""
    pending = {name: waits_for(name) for name in DEPENDS}
    done: set[str] = set()
    running: dict[Future[Any], str] = {}
    trial_list = list(trials)
    trial_futures: list[Future[Any]] = []
    while pending or running:
        for name in [n for n, deps in pending.items() if set(deps) <= done]:
            running[pool.stage(run_dir, name)] = name
            del pending[name]
        if not running:
            break
        finished, _ = wait(running, return_when=FIRST_COMPLETED)
        for f in finished:
            name = running.pop(f)
            ran = f.result()  # raises the stage's exception
            done.add(name)
            on_stage(name, ran)
        if not trial_futures and set(TRIAL_DEPENDS) <= done:
            trial_futures = [pool.trial(run_dir, k) for k in trial_list]
    if not trial_futures:
        trial_futures = [pool.trial(run_dir, k) for k in trial_list]
    return [f.result() for f in trial_futures]
