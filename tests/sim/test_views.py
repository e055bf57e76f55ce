"""Rendering views: the composite renderer against the whole-canvas supersampled one, and parallel captures
against serial ones (the same bytes)."""

import hashlib
from dataclasses import replace

import cv2
import numpy as np
import pytest

from edgegrasp.frames import make_X, rot_x, rot_y
from edgegrasp.recording.layout import RunDir
from edgegrasp.scenes import default_scenario
from edgegrasp.sim.capture import capture
from edgegrasp.sim.cell import Cell
from edgegrasp.sim.handeye_capture import capture_handeye
from edgegrasp.sim.views import WORKERS_ENV, render_workers


def _frames(spec: str) -> dict:
    out = {}
    for renderer in ("supersampled", "composite"):
        sc = default_scenario(0, 3)
        sc = replace(sc, board=spec, camera=replace(sc.camera, renderer=renderer))
        with Cell(sc) as cell:
            X_WC = sc.camera.X_WC
            ctr = cell.board_spec.object_points().mean(axis=0)
            R = X_WC[:3, :3] @ rot_y(np.radians(25)) @ rot_x(np.radians(-15))
            cell.set_board(make_X(R, X_WC[:3, 3] + X_WC[:3, :3] @ np.array([0.03, 0.02, 0.55]) - R @ ctr))
            with_board = cell.render()
            cell.set_board(None)
            out[renderer] = (with_board, cell.render(), cell.board, set(cell.objects.values()))
    return out


@pytest.mark.parametrize(("spec", "board_mean_max"), [("chessboard:9x6:0.03", 0.5),
                                                      ("charuco:6x5:0.04:0.03:DICT_5X5_100", 3.0)])  # fmt: skip
def test_the_composite_frame_is_the_supersampled_frame_at_a_fraction_of_the_pixels(spec, board_mean_max):
    """Depth and segmentation are the same samples; colour differs by under a level on the chessboard
    (ChArUco: the print is sampled bilinearly, TinyRenderer's texture by nearest texel), and objects'
    edges stay antialiased (their windows are drawn s x s)."""
    frames = _frames(spec)
    (sup, sup_scene, board, objects), (comp, comp_scene, _, _) = frames["supersampled"], frames["composite"]
    for a, b in ((sup, comp), (sup_scene, comp_scene)):
        assert np.array_equal(a.seg, b.seg)
        assert np.abs(a.depth_m - b.depth_m).max() < 1e-5
    diff = np.abs(sup.rgb.astype(int) - comp.rgb.astype(int)).max(axis=2)
    on_board = sup.seg == board
    assert on_board.sum() > 10_000 and diff[on_board].mean() < board_mean_max, diff[on_board].mean()
    diff = np.abs(sup_scene.rgb.astype(int) - comp_scene.rgb.astype(int)).max(axis=2)
    near_objects = cv2.dilate(np.isin(sup_scene.seg, list(objects)).astype(np.uint8), np.ones((5, 5))) > 0
    assert near_objects.sum() > 500 and diff[near_objects].mean() < 0.5, diff[near_objects].mean()


def _small(views: int):  # a fast scenario: 320 x 240, few views
    sc = default_scenario(3, 2)
    cam = replace(sc.camera, width_px=320, height_px=240, fx_px=300.0, fy_px=300.0, cx_px=161.0, cy_px=118.5)
    return replace(sc, camera=cam, calibration_views=views, handeye_views=views)


def test_a_parallel_capture_writes_the_serial_capture_bytes(tmp_path):
    sc = _small(8)
    digests = []
    for workers in (1, 2):
        run = RunDir.create(tmp_path / f"w{workers}", sc.to_json_dict())
        s = capture(sc, run, scene_frames=1, workers=workers)
        capture_handeye(sc, run, workers=workers)
        assert s.render_workers == workers
        digests.append([hashlib.sha256(run.path(n).read_bytes()).hexdigest()
                        for n in ("capture.mcap", "handeye_capture.mcap")])  # fmt: skip
    assert digests[0] == digests[1]


def test_render_workers_follow_the_cores_and_the_environment(monkeypatch):
    monkeypatch.delenv(WORKERS_ENV, raising=False)
    assert render_workers(2) == 1  # too few frames to pay a worker's start-up
    monkeypatch.setenv(WORKERS_ENV, "3")
    assert render_workers(2) == 3
    monkeypatch.setenv(WORKERS_ENV, "many")
    with pytest.raises(ValueError, match=WORKERS_ENV):
        render_workers(20)


def test_a_views_frame_does_not_depend_on_the_candidates_checked_before_it():
    """The property the parallel capture rests on: a worker that saw other candidates first renders a
    view as a fresh world does (the checks run in a second world, so the rendering world never sees
    them; and Cell.render evens TinyRenderer's shadowless-draw state, the next test)."""
    from edgegrasp import streams
    from edgegrasp.arm.kinematics import fk_X_BG
    from edgegrasp.arm.spec import default_arm
    from edgegrasp.sim.handeye_capture import handeye_configurations
    from edgegrasp.sim.views import View, render_view

    sc = _small(8)
    spec = default_arm("right")
    qs = handeye_configurations(sc, streams.HANDEYE_CONFIGURATIONS.rng(sc.seed))
    views = [View(sc.X_WB @ fk_X_BG(spec, q) @ sc.X_GK, q) for q, _ in zip(qs, range(12), strict=False)]

    def digest(frame):
        return None if frame is None else hashlib.sha256(frame.rgb.tobytes() + frame.depth_m.tobytes()).hexdigest()

    with Cell(sc) as cell, Cell(sc) as checker:
        in_order = [digest(render_view(cell, v, checker)) for v in views]
    fresh = []
    for v in views:
        with Cell(sc) as cell, Cell(sc) as checker:
            fresh.append(digest(render_view(cell, v, checker)))
    assert sum(d is not None for d in fresh) >= 2 and in_order == fresh


def test_a_frame_does_not_depend_on_how_many_shadowless_draws_came_before():
    """pybullet 3.2.7's TinyRenderer: each draw without shadows toggles a state that moves a few shaded
    pixels by 1 (measured on this view of the sample's scenario: 1 pixel). Before Cell.render evened
    the count, a parallel capture's frame depended on which worker drew it (the sample's
    handeye_capture.mcap flipped between two versions)."""
    import itertools

    from edgegrasp import streams
    from edgegrasp.arm.kinematics import fk_X_BG
    from edgegrasp.arm.spec import default_arm
    from edgegrasp.scenario import SensorSpec
    from edgegrasp.sim.handeye_capture import handeye_configurations

    sc = default_scenario(0, 3)
    cam = replace(sc.camera, width_px=320, height_px=240, fx_px=300.0, fy_px=300.0, cx_px=161.25, cy_px=118.0)
    sc = replace(sc, camera=cam, sensor=SensorSpec(model="active_stereo"))
    q = next(itertools.islice(handeye_configurations(sc, streams.HANDEYE_CONFIGURATIONS.rng(sc.seed)), 31, None))
    frames = []
    for extra in range(3):
        with Cell(sc) as cell:
            cell.set_arm("right", q)
            cell.set_board(sc.X_WB @ fk_X_BG(default_arm("right"), q) @ sc.X_GK)
            for _ in range(extra):
                cell._draw((2, 2), np.eye(3), lit=False)
            frames.append(cell.render().rgb)
    assert all(np.array_equal(frames[0], f) for f in frames[1:])
