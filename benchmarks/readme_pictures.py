"""The README's pictures, regenerated: `make pictures` (or python benchmarks/readme_pictures.py).

Writes small PNGs into recordings/readme/: the right arm's workspace layers with their fitted
boundaries, the cooperative area of both arms (the paper's Figure 3), a camera frame with the
detections' contours, a trial's joint curves (Figure 6), a camera frame of the cell with the arm at
a grasp, the carry cell's camera with both arms pressing a box's ends halfway along its carry, and a
push parting a cluster of touching boxes (before, halfway, after).
Everything is seeded: the same code gives the same pictures.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

OUT = Path("recordings/readme")
WIDTH_PX = 720


def _small(src: Path, dst: Path, width: int = WIDTH_PX) -> None:
    img = cv2.imread(str(src), cv2.IMREAD_COLOR)
    if img is None:
        raise SystemExit(f"readme pictures: {src} was not written")
    h, w = img.shape[:2]
    if w > width:
        img = cv2.resize(img, (width, round(h * width / w)), interpolation=cv2.INTER_AREA)
    from edgegrasp.atomic import atomic_write_bytes

    atomic_write_bytes(dst, cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 9])[1].tobytes())
    print(f"  {dst} ({dst.stat().st_size // 1024} KB)")


def _arm_grasping(dst: Path) -> None:
    """The scenario camera's frame with the right arm at the best grasp of the nearest object."""
    from edgegrasp.arm.ik import solve_grasp_ik
    from edgegrasp.arm.model import ArmModel
    from edgegrasp.arm.spec import default_arm
    from edgegrasp.frames import inv_X
    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.cell import Cell

    sc = default_scenario(0)
    arm = ArmModel(default_arm("right"))
    with Cell(sc) as cell:
        X_BW = inv_X(sc.X_WB)
        for o in sc.objects:
            X_BO = X_BW @ cell.object_poses_W()[o.name]
            p = X_BO[:3, 3] + np.array([0.0, 0.0, 0.5 * o.size_m[2] - 0.015])
            yaw = float(np.arctan2(X_BO[1, 0], X_BO[0, 0]))
            res = solve_grasp_ik(arm, p, yaw, "cylinder" if o.kind == "cylinder" else "box")
            if res.success and res.q_rad is not None:
                cell.set_torso_joints(
                    {f"right_{n}": float(a) for n, a in zip(arm.spec.joint_names, res.q_rad, strict=True)}
                )
                break
        rgb = cell.render().rgb
    from edgegrasp.atomic import atomic_write_bytes

    atomic_write_bytes(dst, cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))[1].tobytes())
    _small(dst, dst)


def _two_arms_carrying(dst: Path) -> None:
    """The carry cell's camera frame halfway along a seeded box's planned carry: both arms at the closed
    chain's middle waypoint, pressing the box's ends (squeezed: wider than the stroke), the box where
    the plan holds it (the plan's pose, set kinematically)."""
    import pybullet as pb

    from edgegrasp.arm.model import ArmModel
    from edgegrasp.arm.spec import default_arm
    from edgegrasp.frames import X_to_pybullet
    from edgegrasp.planning.carry import plan_carry
    from edgegrasp.planning.grasp import ready_configuration
    from edgegrasp.sim.cell import Cell
    from edgegrasp.stages.carry import carry_scenario, draw_trials

    sc = carry_scenario()
    (t,) = draw_trials(0, 1, "box")
    right, left = ArmModel(default_arm("right")), ArmModel(default_arm("left"))
    q0 = ready_configuration(right)
    top = sc.table.top_z_B_m
    plan = plan_carry(right, left, t.obj, t.X_TO("start", top), t.X_TO("goal", top), (q0, q0.copy()))
    if not plan.ok or plan.X_TO_path is None or plan.carry_q is None:
        raise SystemExit(f"readme pictures: the box's carry was not planned ({plan.reason})")
    k = len(plan.X_TO_path) // 2
    with Cell(sc) as cell:
        body = cell.add_carry_object("box", t.obj, sc.X_WT @ plan.X_TO_path[k])
        pb.resetBasePositionAndOrientation(body, *X_to_pybullet(sc.X_WT @ plan.X_TO_path[k]),
                                           physicsClientId=cell.client)  # fmt: skip
        for side, q in zip(("right", "left"), plan.carry_q, strict=True):
            cell.set_arm(side, q[k])
            cell.set_torso_joints({f"{side}_finger_{f}_joint": 0.0 for f in ("left", "right")})
        rgb = cell.render().rgb
    from edgegrasp.atomic import atomic_write_bytes

    atomic_write_bytes(dst, cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))[1].tobytes())
    _small(dst, dst)


def _pushing_apart(dst: Path) -> None:
    """Clutter scene 4's cluster of three touching boxes (no grasp of any of them plans: each one's
    fingers meet another), the push planned for one of them (planning.push) run in PyBullet: the scene
    camera's frames as the closed fingers reach the box, halfway along the push and after it, side by
    side."""
    from dataclasses import replace

    from edgegrasp.arm.model import ArmModel
    from edgegrasp.planning.grasp import ready_configuration
    from edgegrasp.planning.push import PushConfig, footprint_B_m, plan_push, push_directions
    from edgegrasp.planning.world import scene_obstacles
    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.arm import PyBulletArm
    from edgegrasp.sim.cell import Cell
    from edgegrasp.sim.collision import arm_collision_world, body_obstacles
    from edgegrasp.stages.clear import ClearConfig, Site, clear_scenario, oracle_detections
    from edgegrasp.suites import suite_scenario

    cluster = ("red_box_2", "yellow_box_6", "wood_box_4")
    sc = clear_scenario(suite_scenario("clutter", 0, 3), ClearConfig(), 4)[0]
    sc = replace(sc, objects=tuple(o for o in sc.objects if o.name in cluster), sensor=default_scenario(0, 0).sensor)
    arm, cfg = ArmModel(), PushConfig()
    q0 = ready_configuration(arm)
    with Cell(sc) as cell:
        X_WO = cell.object_poses_W()
        dets = {o.name: d for o in sc.objects for d in oracle_detections(sc, X_WO, {o.name})}
        feet = {n: footprint_B_m(d) for n, d in dets.items()}
        site = Site.of(sc, ClearConfig())
        target = cluster[0]
        others = [f for n, f in feet.items() if n != target]
        dirs = push_directions(feet[target], others, site.table_lo, site.table_hi, site.bin_lo, site.bin_hi, cfg)
        placed = scene_obstacles(sc.objects, X_WO, sc.table, sc.X_WB)[0]
        obstacles = {"table": site.table_shape, **body_obstacles(cell, "right"),
                     **{n: b for n, b in placed.items() if n != target}}  # fmt: skip
        world = arm_collision_world(cell, "right", 0.003)
        plan = plan_push(arm, feet[target], dirs, sc.table.top_z_B_m, q0, world, obstacles, placed[target], cfg)
        if not plan.ok or plan.push is None or plan.approach is None:
            raise SystemExit(f"readme pictures: the cluster's push was not planned ({plan.reason})")
        robot = PyBulletArm(cell, "right", None, 4, q0)
        robot.connect()
        robot.enable()
        robot.reset()
        robot.open_gripper(0.0)
        robot.move_joints(plan.approach)
        frames = [cell.render().rgb]
        half = len(plan.push.t_s) // 2
        from edgegrasp.robot.interface import JointTrajectory

        first = JointTrajectory(plan.push.t_s[:half], plan.push.q_rad[:half], plan.push.qd_rad_s[:half])
        rest = JointTrajectory(plan.push.t_s[half - 1:] - plan.push.t_s[half - 1], plan.push.q_rad[half - 1:],
                               plan.push.qd_rad_s[half - 1:])  # fmt: skip
        robot.move_joints(first)
        frames.append(cell.render().rgb)
        robot.move_joints(rest)
        robot.wait(0.3)
        frames.append(cell.render().rgb)
    h, w = frames[0].shape[:2]
    crop = [f[h // 4 : round(0.7 * h), round(0.28 * w) : round(0.66 * w)] for f in frames]  # around the cluster
    img = cv2.cvtColor(np.hstack(crop), cv2.COLOR_RGB2BGR)
    from edgegrasp.atomic import atomic_write_bytes

    atomic_write_bytes(dst, cv2.imencode(".png", img)[1].tobytes())
    _small(dst, dst, 900)


def main() -> int:
    from edgegrasp.stages.online import OnlineConfig, run_online
    from edgegrasp.workspace.run import run_workspace
    from edgegrasp.workspace.sampling import WorkspaceConfig

    OUT.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        print("workspace (dual, 4,000,000 samples per arm):")
        run_workspace("dual", WorkspaceConfig(samples=4_000_000), tmp / "ws", None, 2, reach=None)
        _small(tmp / "ws" / "right" / "layers.png", OUT / "workspace_layers.png", 900)
        _small(tmp / "ws" / "dual" / "cooperative_layers.png", OUT / "cooperative_area.png", 900)
        print("one trial (capture, calibrate, hand-eye, perceive, plan, grasp):")
        run, _ = run_online(tmp / "run", 0, OnlineConfig(trials=1), echo=lambda _line: None)
        trial = run.path("trials/trial_000")
        _small(trial / "perception.png", OUT / "contours.png")
        _small(trial / "joint_curves.png", OUT / "joint_curves.png")
        print("the arm at a grasp:")
        _arm_grasping(OUT / "arm_grasping.png")
        print("two arms carrying a box:")
        _two_arms_carrying(OUT / "two_arms_carrying.png")
        print("a push parting a cluster:")
        _pushing_apart(OUT / "pushing_apart.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
