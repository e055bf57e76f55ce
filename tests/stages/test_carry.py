"""The two-arm carry in PyBullet: a tray carried to its goal with the hands held to each other, the
outputs read back, refusals as rows, bad input as one line."""

import math

import numpy as np
import pyarrow.parquet as pq

from edgegrasp.cli import main
from edgegrasp.recording.mcap_io import read_topics
from edgegrasp.stages.carry import carry_run, draw_trials


def test_trays_are_carried_to_their_goals_and_the_outputs_read_back(tmp_path):
    """Two seeded trays: each ends at its goal within 1 cm and 3 degrees, never dropped, the hands'
    relative pose held within 2 mm (median under 1 mm) while carrying; summary.parquet has one row each,
    carry.mcap the TCPs' and the object's transforms and both arms' joints, each trial its 12 joint
    curves; the same seed gives the same table."""
    out = tmp_path / "carry"
    s = carry_run(out, seed=0, trials=2, echo=lambda m: None)
    rows = pq.read_table(out / "summary.parquet").to_pylist()
    assert s.trials == 2 and len(rows) == 2
    for r in rows:
        assert r["planned"] and r["success"], r
        assert r["final_pos_err_mm"] <= 10 and r["final_rot_err_deg"] <= 3 and not r["dropped"]
        assert r["rel_pos_err_median_mm"] < 1.0 and r["rel_pos_err_max_mm"] < 2.0, r
        joints = pq.read_table(out / f"trial_{r['trial']:03d}_joints.parquet")
        assert {f"{side}_q{i}_rad" for side in ("right", "left") for i in range(1, 7)} <= set(joints.column_names)
        assert (out / f"trial_{r['trial']:03d}_joints.png").stat().st_size > 10_000
    msgs, complete = read_topics(out / "carry.mcap", ["/tf", "/robot/joint_state", "/carry/trial"])
    assert complete
    children = {m.child_frame_id for topic, _, m in msgs if topic == "/tf"}
    links = {f"{side}_{n}" for side in ("right", "left") for n in [*(f"link{i}" for i in range(1, 7)), "tcp", "base"]}
    assert children == {"G_right", "G_left", "O", "torso"} | links  # the hands, the object, the robot's links
    states = [m for topic, _, m in msgs if topic == "/robot/joint_state"]
    assert states and len(states[0]["right_q_rad"]) == 6 and len(states[0]["left_q_rad"]) == 6
    assert [m["trial"] for topic, _, m in msgs if topic == "/carry/trial"] == [0, 1]
    assert draw_trials(0, 2) == draw_trials(0, 2) and draw_trials(0, 2) != draw_trials(1, 2)


def test_a_goal_out_of_reach_is_a_refusal_row_and_bad_objects_exit_2(tmp_path, capsys):
    out = tmp_path / "far"
    assert main(["carry", "--out", str(out), "--trials", "1", "--goal", "0.8,0"]) == 0
    (row,) = pq.read_table(out / "summary.parquet").to_pylist()
    assert not row["planned"] and row["stage"] in ("goal", "path", "workspace") and row["reason"]
    assert row["execute_s"] is None and math.isnan(row["final_pos_err_mm"] or math.nan)
    for args, says in ((["--object", "plate", "--size", "0.1,0.3,0.05"], "unknown object kind"),
                       (["--object", "tray", "--size", "0.1,-0.3,0.05"], "positive"),
                       (["--object", "plate"], "needs --size"),
                       (["--size", "0.1,0.3,0.05"], "needs --object"), (["--goal", "0.3"], "--goal"),
                       (["--suite", "clutter"], "--suite")):  # fmt: skip
        bad = tmp_path / "bad"
        assert main(["carry", "--out", str(bad), *args]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and says in err[0], err
        assert not bad.exists()
    assert np.isfinite(row["plan_ms"])


def test_the_dual_collision_check_finds_the_table_the_torso_and_the_other_arm():
    """sim.collision.DualCollision on the carry cell: both arms at the ready pose are clear; the right
    hand pushed 2 cm into the table, both hands brought to one point, and a tray held against the
    torso are each reported, naming what they touch; the object is back where it stood."""
    import pybullet as pb

    from edgegrasp.arm.ik import IkConfig, grasp_pose, solve_ik
    from edgegrasp.arm.model import ArmModel
    from edgegrasp.arm.spec import default_arm
    from edgegrasp.frames import make_X
    from edgegrasp.planning.carry import CarryObject
    from edgegrasp.planning.grasp import ready_configuration
    from edgegrasp.sim.cell import Cell
    from edgegrasp.sim.collision import DualCollision
    from edgegrasp.stages.carry import carry_scenario

    sc = carry_scenario()
    right = ArmModel(default_arm("right"))
    q = ready_configuration(right)
    top = sc.table.top_z_B_m
    obj = CarryObject("tray", (0.14, 0.26, 0.05))
    with Cell(sc) as cell:
        body = cell.add_carry_object("object", obj, sc.X_WT @ make_X(np.eye(3), np.array([0.3, 0.0, top + 0.025])))
        check = DualCollision(cell, body, 0.003)
        X_OG = np.eye(4)
        both = np.array([q, q])
        assert check("approach", both, both, X_OG) is None
        low = solve_ik(
            right, grasp_pose(np.array([0.30, -0.15, top - 0.02]), 0.0, 0.0, 0.0), q, IkConfig(timeout_ms=20.0)
        )  # the TCP 2 cm into the table
        assert low.success
        why = check("approach", np.array([q, low.q_rad]), both, X_OG)
        assert why is not None and "right arm touches the table" in why, why
        # both hands at one point on the torso's mid-plane (the left arm's same joints: the mirror image)
        mid = solve_ik(
            right, make_X(np.eye(3), np.array([0.30, 0.20, -0.20])), q, IkConfig(mode="position", timeout_ms=20.0)
        )
        assert mid.success
        why = check("approach", np.array([q, mid.q_rad]), np.array([q, mid.q_rad]), X_OG)
        assert why is not None and "arms touch each other" in why, why
        # held 4 cm in front of the torso's face: the tray's far wall inside it
        X_GO = np.linalg.inv(right.fk(q)) @ np.linalg.inv(default_arm("right").X_TB) @ make_X(
            np.eye(3), np.array([0.0, 0.0, -0.15]))  # fmt: skip
        why = check("move", both, both, np.linalg.inv(X_GO))
        assert why is not None and "object touches the torso" in why, why
        pos0 = pb.getBasePositionAndOrientation(body, physicsClientId=cell.client)[0]
    assert np.allclose(pos0, (sc.X_WT @ np.array([0.3, 0.0, top + 0.025, 1.0]))[:3], atol=1e-6)  # restored


def test_a_box_wider_than_the_stroke_is_squeezed_force_limited_and_carried(tmp_path):
    """A seeded box 10-16 cm wide (no hand closes across it): the hands press its end faces until each
    feels the squeeze force (an admittance loop on PyBullet's contact forces), then carry it to its goal
    within 1 cm and 3 degrees; the internal force stays below the bound and the rows say how hard and how
    deep the hands pressed."""
    from edgegrasp.stages.carry import SQUEEZE_FORCE_N, SQUEEZE_MAX_DEPTH_M, SQUEEZE_MAX_FORCE_N

    out = tmp_path / "box"
    (trial,) = draw_trials(0, 1, "box")
    assert trial.obj.kind == "box" and trial.obj.size_m[0] > 0.085
    s = carry_run(out, seed=0, trials=1, echo=lambda m: None, chosen=[trial])
    (r,) = pq.read_table(out / "summary.parquet").to_pylist()
    assert s.succeeded == 1 and r["success"] and not r["dropped"], r
    assert r["final_pos_err_mm"] <= 10 and r["final_rot_err_deg"] <= 3
    assert SQUEEZE_FORCE_N <= r["squeeze_force_N"] < SQUEEZE_MAX_FORCE_N
    assert 0 < r["squeeze_depth_mm"] <= 1e3 * SQUEEZE_MAX_DEPTH_M
    assert SQUEEZE_FORCE_N * 0.5 < r["internal_force_peak_N"] < SQUEEZE_MAX_FORCE_N
    assert r["rel_pos_err_median_mm"] < 1.0


def test_a_box_is_carried_from_what_the_camera_sees():
    """perceive=True: the carry cell's camera (the active-stereo sensor model, its noise seeded) sees the
    box on the carry table; the plan starts from the detection (size, pose, yaw: errors in the row, each
    under a centimetre / a degree), the box is squeezed and carried to its goal all the same."""
    from edgegrasp.planning.carry import CarryConfig
    from edgegrasp.stages.carry import carry_scenario, run_trial

    (trial,) = draw_trials(0, 1, "box")
    row, samples = run_trial(carry_scenario(), trial, CarryConfig(), perceive=True)
    assert row.perceived and row.success, row
    assert row.perceived_xy_err_mm < 10 and row.perceived_size_err_mm < 10 and row.perceived_yaw_err_deg < 1
    assert samples is not None and "squeeze" in set(samples["phase"])


def test_a_tray_is_carried_from_the_footprint_the_camera_sees():
    """A tray has no top face to detect (its floor is too low to tell from the table): the carry takes
    the largest raised blob's footprint (perception.pose.blob_footprints) less its handles, plans from
    it and carries the tray to its goal; the start is seen within 3 mm and 1 degree."""
    from edgegrasp.planning.carry import CarryConfig
    from edgegrasp.stages.carry import carry_scenario, run_trial

    (trial,) = draw_trials(0, 1)
    row, _ = run_trial(carry_scenario(), trial, CarryConfig(), perceive=True)
    assert trial.obj.kind == "tray" and row.perceived and row.success, row
    assert row.perceived_xy_err_mm < 3 and row.perceived_yaw_err_deg < 1 and row.perceived_size_err_mm < 15


def test_a_bar_lying_across_the_torso_is_carried_by_pressing_its_ends():
    """This wrist closes across no bar lying along y_T at table height (the pinch plan is refused), so
    run_trial presses its ends as it squeezes a wide box; a seeded bar reaches its goal."""
    from edgegrasp.planning.carry import CarryConfig
    from edgegrasp.stages.carry import carry_scenario, run_trial

    (trial,) = draw_trials(0, 1, "bar")
    row, samples = run_trial(carry_scenario(), trial, CarryConfig())
    assert trial.obj.kind == "bar" and row.success and row.squeeze_force_N is not None, row
    assert samples is not None and "squeeze" in set(samples["phase"])
