"""Rendering many candidate views of one cell, in order, in worker processes when cores are free.

A capture draws candidate views (a board pose, a robot configuration) from a seeded stream and keeps the
first n whose board no part of the cell hides. Each view's frame depends only on the scenario and the
view, so workers (each with its own PyBullet world of the same scenario) can render candidates ahead
while the caller consumes them in stream order: the kept views and their frames are the same as a
serial capture's, bit for bit (tests/sim/test_views.py). Noise is the caller's (seeded by the kept
index), so it never depends on which process rendered a frame.

Workers come from a ``forkserver`` (not ``fork``: the caller may run Prefect's threads), which imports
the simulation once per process; ``EDGEGRASP_RENDER_WORKERS`` overrides how many (1: serial).
"""

from __future__ import annotations

import json
import multiprocessing
import os
import warnings
from collections import deque
from collections.abc import Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass

import cv2
import numpy as np

from edgegrasp.scenario import Scenario
from edgegrasp.sim.camera import project
from edgegrasp.sim.cell import Cell, Frame

MIN_PARALLEL_FRAMES = 8  # fewer frames than this render serially (a worker's start-up costs ~1 frame)
MAX_WORKERS = 4
WORKERS_ENV = "EDGEGRASP_RENDER_WORKERS"


@dataclass(frozen=True)
class View:
    """One candidate view: the board's pose X_WK (4, 4) in W (None: hidden) and the right arm's joints
    q_right_rad (6,) (None: as the cell was built)."""

    X_WK: np.ndarray | None
    q_right_rad: np.ndarray | None = None


def corners_visible(cell: Cell, X_WK: np.ndarray, min_fraction: float = 0.995) -> bool:
    """Nothing in front of the board (arm, fingers, torso, objects): every corner's pixel, and nearly
    every pixel inside the corners' outline, shows the board, in the fast pinhole segmentation of the
    corners' window (projected without the lens)."""
    cam = cell.scenario.camera
    obj = cell.board_spec.object_points().astype(float)
    uv = project(cam.K, np.zeros(5), cell.X_CW, (X_WK[:3, :3] @ obj.T).T + X_WK[:3, 3])
    W, H = cam.size_px
    u0, v0 = max(int(np.floor(uv[:, 0].min())) - 1, 0), max(int(np.floor(uv[:, 1].min())) - 1, 0)
    u1, v1 = min(int(np.ceil(uv[:, 0].max())) + 2, W), min(int(np.ceil(uv[:, 1].max())) + 2, H)
    seg = np.full((H, W), -1, np.int32)
    seg[v0:v1, u0:u1] = cell.pinhole_segmentation((u0, v0, u1 - u0, v1 - v0))
    iu, iv = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
    if not np.all(seg[iv, iu] == cell.board):
        return False
    mask = np.zeros(seg.shape, np.uint8)
    cv2.fillConvexPoly(mask, cv2.convexHull(np.round(uv).astype(np.int32)), 1)
    inside = mask.astype(bool)
    return bool((seg[inside] == cell.board).mean() >= min_fraction)


def render_view(cell: Cell, view: View, checker: Cell | None = None) -> Frame | None:
    """The clean frame of a view, or None when something hides its board (corners_visible, drawn in
    ``checker``, a second world of the same scenario). Measured: TinyRenderer's colour after a window
    draw depends on the poses of earlier window draws, so the checks stay out of the rendering world,
    whose frames then depend on the view alone (not on which candidates a process saw before)."""
    for c in (cell, checker) if checker is not None else (cell,):
        if view.q_right_rad is not None:
            c.set_arm("right", view.q_right_rad)
        c.set_board(view.X_WK)
    if view.X_WK is not None and not corners_visible(checker or cell, view.X_WK):
        return None
    return cell.render()


def render_workers(frames: int) -> int:
    """How many processes render ``frames`` frames: WORKERS_ENV if set, else the cores this process may
    use (at most MAX_WORKERS), or 1 for fewer than MIN_PARALLEL_FRAMES frames or a single core."""
    env = env_workers(WORKERS_ENV)
    if env is not None:
        return env
    cores = usable_cores()
    return 1 if frames < MIN_PARALLEL_FRAMES or cores < 2 else min(cores, MAX_WORKERS)


def usable_cores() -> int:
    """The cores this process may run on (its affinity where the OS tells it)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def env_workers(name: str) -> int | None:
    """A worker count from environment variable ``name`` (None when unset or blank); ValueError unless a
    positive integer."""
    env = os.environ.get(name, "").strip()
    if not env:
        return None
    if not env.isdigit() or int(env) < 1:
        raise ValueError(f"{name} must be a positive integer, got {env!r}")
    return int(env)


_WORKER_CELLS: tuple[Cell, Cell] | None = None


def _start_worker(scenario_json: str) -> None:
    global _WORKER_CELLS
    sc = Scenario.from_json_dict(json.loads(scenario_json))
    _WORKER_CELLS = (Cell(sc), Cell(sc))


def _render_in_worker(view: View) -> Frame | None:
    assert _WORKER_CELLS is not None, "worker started without its cells"
    return render_view(_WORKER_CELLS[0], view, _WORKER_CELLS[1])


class Renderer:
    """Renders views of one scenario: in this process (workers == 1) or in worker processes, each with
    its own Cell. A context manager (closes the cell or the workers)."""

    def __init__(self, scenario: Scenario, workers: int = 1) -> None:
        self.workers = max(1, int(workers))
        self.hidden = 0
        self.scenario = scenario
        self._cell: Cell | None = None
        self._checker: Cell | None = None
        self._pool: ProcessPoolExecutor | None = None
        if self.workers == 1:
            self._cell, self._checker = Cell(scenario), Cell(scenario)
        else:
            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(["edgegrasp.sim.views"])
            self._pool = ProcessPoolExecutor(
                self.workers, mp_context=ctx, initializer=_start_worker, initargs=(scenario.to_json(),)
            )

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        for c in (self._cell, self._checker):
            if c is not None:
                c.close()
        self._cell = self._checker = None
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def first(self, views: Iterable[View], n: int) -> Iterator[tuple[View, Frame]]:
        """The first n views of the stream whose board is visible, in stream order, each with its clean
        frame; ``hidden`` counts the candidates passed over. Workers render up to 2 per worker ahead;
        the stream is not drawn past that."""
        it = iter(views)
        ahead = 2 * self.workers if self._pool is not None else 1
        pending: deque[tuple[View, Future[Frame | None]]] = deque()
        kept = 0
        try:
            while kept < n:
                while len(pending) < ahead and (view := next(it, None)) is not None:
                    pending.append((view, self._submit(view)))
                if not pending:
                    return
                view, future = pending.popleft()
                try:
                    frame = future.result()
                except BrokenProcessPool:  # workers could not start (e.g. a script without a main guard)
                    self._go_serial()
                    pending = deque((v, self._submit(v)) for v, _ in pending)
                    frame = render_view(self._cell, view, self._checker)  # type: ignore[arg-type]
                if frame is None:
                    self.hidden += 1
                    continue
                kept += 1
                yield view, frame
        finally:
            for _, future in pending:
                future.cancel()

    def _go_serial(self) -> None:
        """Render in this process from now on (the frames are the same; only slower)."""
        warnings.warn("render workers failed to start; rendering in this process", RuntimeWarning, stacklevel=3)
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
        self.workers = 1
        self._cell, self._checker = Cell(self.scenario), Cell(self.scenario)

    def _submit(self, view: View) -> Future[Frame | None]:
        if self._pool is not None:
            return self._pool.submit(_render_in_worker, view)
        assert self._cell is not None
        done: Future[Frame | None] = Future()
        done.set_result(render_view(self._cell, view, self._checker))
        return done
