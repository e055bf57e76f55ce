"""Eye-to-hand capture: the board on the gripper, shown to the fixed camera at M robot poses.

Configurations are drawn uniformly within the joint limits (rng([seed, 3])) and kept when the board
faces the camera (within 50 deg), sits 0.35 m or more in front of it, projects inside the image, and
no part of the robot hides a corner (checked on the rendered segmentation). Every kept configuration
is reachable by construction; the relative rotations' axis spread is reported by the solver.

Writes ``handeye_capture.mcap``: /camera/image, /robot/joint_state (JSON: q_rad, X_BG from FK),
/capture/frame (JSON: truth X_WK), /tf; registers stage "handeye_capture".
"""

from __future__ import annotations

import math

import numpy as np

from edgegrasp import streams
from edgegrasp.arm.kinematics import fk_X_BG
from edgegrasp.arm.spec import default_arm
from edgegrasp.frames import inv_X
from edgegrasp.recording.layout import RunDir
from edgegrasp.recording.mcap_io import Recorder
from edgegrasp.scenario import Scenario
from edgegrasp.sim.camera import project
from edgegrasp.sim.capture import FRAME_PERIOD_NS, corners_visible
from edgegrasp.sim.cell import Cell, add_noise

JOINT_SCHEMA = {
    "title": "edgegrasp.JointState",
    "type": "object",
    "properties": {"arm": {"type": "string"}, "q_rad": {"type": "array"}, "X_BG": {"type": "array"}},
}


def handeye_configurations(scenario: Scenario, rng: np.random.Generator, max_tries: int = 200_000):  # type: ignore[no-untyped-def]
    """Yield joint configurations (6,) whose board pose passes the geometric checks."""
    spec = default_arm("right")
    cam = scenario.camera
    X_CB = inv_X(scenario.X_BC)
    X_GK = scenario.X_GK
    from edgegrasp.camera.board import BoardSpec

    obj = BoardSpec.parse(scenario.board).object_points().astype(float)
    W, H = cam.size_px
    for _ in range(max_tries):
        q = rng.uniform(spec.lower_rad, spec.upper_rad)
        X_CK = X_CB @ fk_X_BG(spec, q) @ X_GK
        if X_CK[2, 2] < math.cos(math.radians(50)) or X_CK[2, 3] < 0.35:
            continue
        uv = project(cam.K, np.array(cam.dist), X_CK, obj)
        if np.all((uv[:, 0] > 12) & (uv[:, 0] < W - 12) & (uv[:, 1] > 12) & (uv[:, 1] < H - 12)):
            yield q


def capture_handeye(scenario: Scenario, run: RunDir) -> int:
    """Render scenario.handeye_views views; returns how many candidates the robot occluded."""
    spec = default_arm("right")
    configs = handeye_configurations(scenario, streams.HANDEYE_CONFIGURATIONS.rng(scenario.seed))
    occluded = 0
    with Cell(scenario) as cell, Recorder(run.path("handeye_capture.mcap")) as rec:
        for i in range(scenario.handeye_views):
            t = i * FRAME_PERIOD_NS
            while True:
                q = next(configs)
                X_BG = fk_X_BG(spec, q)
                X_WK = cell.X_WB @ X_BG @ scenario.X_GK
                cell.set_arm("right", q)
                cell.set_board(X_WK)
                if corners_visible(cell, X_WK):
                    break
                occluded += 1
            clean = cell.render()
            frame = add_noise(clean, scenario, streams.HANDEYE_NOISE.rng(scenario.seed, i))
            rec.image_rgb("/camera/image", frame.rgb, "camera", t)
            rec.record(
                "/robot/joint_state", {"arm": "right", "q_rad": q.tolist(), "X_BG": X_BG.tolist()}, t, JOINT_SCHEMA
            )
            rec.record("/capture/frame", {"index": i, "kind": "handeye", "X_WK": X_WK.tolist(), "objects": []}, t)
            rec.transform("world", "camera", scenario.camera.X_WC, t)
            rec.transform("world", "right_base", cell.X_WB, t)
        path = rec.close()
    run.register("handeye_capture", [path])
    return occluded
