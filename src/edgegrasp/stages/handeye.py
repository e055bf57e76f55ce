"""The hand-eye stage on a run: board views on the gripper -> X_BC, with the error against the truth.

Reads handeye_capture.mcap and the calibrate stage's intrinsics; X_BG comes from the recorded joint
angles through the arm's forward kinematics. Writes ``handeye/`` (handeye.json, views.parquet,
handeye.mcap, truth_errors.json) and registers it.
"""

from __future__ import annotations

import json

import cv2
import numpy as np

from edgegrasp.arm.kinematics import fk_X_BG
from edgegrasp.arm.spec import default_arm
from edgegrasp.atomic import atomic_write_text, output_dir
from edgegrasp.camera.board import BoardSpec
from edgegrasp.handeye.report import write_outputs
from edgegrasp.handeye.solve import HandEyeConfig, HandEyeReport, pose_difference, solve
from edgegrasp.handeye.views import fix_corner_order, make_view
from edgegrasp.recording.mcap_io import read_topics
from edgegrasp.stages.run import Run


def handeye_run(run_dir: str, config: HandEyeConfig | None = None) -> tuple[HandEyeReport, dict[str, float]]:
    run = Run.open(run_dir)
    scenario = run.scenario()
    intr = run.intrinsics()
    board = BoardSpec.parse(scenario.board)
    spec = default_arm("right")
    imgs: dict[int, np.ndarray] = {}
    qs: dict[int, np.ndarray] = {}
    msgs, complete = read_topics(run.path("handeye_capture.mcap"), ["/camera/image", "/robot/joint_state"])
    for topic, t, msg in msgs:
        if topic == "/camera/image" and isinstance(msg, np.ndarray) and msg.ndim == 3:
            imgs[t] = cv2.cvtColor(msg, cv2.COLOR_RGB2GRAY)
        elif topic == "/robot/joint_state" and isinstance(msg, dict):
            q = np.asarray(msg.get("q_rad", []), dtype=float)
            if q.shape == (6,) and np.all(np.isfinite(q)):
                qs[t] = q
    views, rejected = [], []
    for i, t in enumerate(sorted(imgs)):
        name = f"view_{i:03d}"
        if t not in qs:  # a recording cut short between a view's image and its joint state
            rejected.append((name, "no joint state recorded with this image (a damaged recording?)"))
            continue
        view = make_view(name, imgs[t], fk_X_BG(spec, qs[t]), intr, board)
        if isinstance(view, str):
            rejected.append((name, view))
        else:
            views.append(view)
    cfg = config or HandEyeConfig(setup="eye-to-hand", intrinsics_std=intr.pinhole_std())
    views, fixes = fix_corner_order(views, intr, board, cfg.setup)
    try:
        rep = solve(views, intr.K, intr.dist, cfg, rejected)
    except ValueError as exc:
        damage = "" if complete else " (handeye_capture.mcap is damaged: only its intact part was read)"
        raise ValueError(f"{exc}{damage}") from None
    rot, trans = pose_difference(rep.X_MC, scenario.X_BC)
    w_rot, w_trans = pose_difference(rep.X_NK, scenario.X_GK)
    errors = {
        "X_BC_rotation_deg": rot,
        "X_BC_translation_m": trans,
        "X_GK_rotation_deg": w_rot,
        "X_GK_translation_m": w_trans,
    }
    per_method = {
        m.name: dict(zip(("rotation_deg", "translation_m"), pose_difference(m.X_MC, scenario.X_BC), strict=True))
        for m in rep.methods
        if np.all(np.isfinite(m.X_MC))
    }
    out = run.path("handeye")
    with output_dir(out) as tmp:
        write_outputs(rep, views, intr, fixes, tmp)
        atomic_write_text(tmp / "truth_errors.json", json.dumps({**errors, "methods": per_method}, indent=2) + "\n")
    run.register("handeye", sorted(p for p in out.rglob("*") if p.is_file()))
    return rep, errors
