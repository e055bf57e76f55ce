"""The run directory's typed readers, recorded settings and format versions."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from edgegrasp.stages.run import FORMAT_1_SETTINGS, Run, RunSettings

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "recordings" / "samples" / "sim_320x240"


def test_the_sample_records_every_stage_settings_and_reads_them_typed():
    run = Run.open(SAMPLE)
    assert run.info["format_version"] == 2
    assert set(run.info["settings"]) == {"calibrate", "handeye", "perceive", "plan", "execute", "online"}
    s = run.settings()
    assert s.online.trials == 1 and s.online.trial_capture_compression == "zstd"
    intr, he = run.intrinsics(), run.handeye()
    assert intr.image_size_px == (320, 240) and he.setup == "eye-to-hand"
    # the one X_BC: against the scenario's truth within the sample's hand-eye error
    X_err = np.linalg.inv(run.scenario().X_BC) @ he.X_BC
    assert np.linalg.norm(X_err[:3, 3]) < 0.005
    assert run.table(intr).plane_C.shape == (4,)
    t = run.truth_errors()
    assert abs(t.intrinsics_fx_rel) < 0.01 and t.handeye_trans_mm < 5.0
    with pytest.raises(ValueError, match="no X_GC"):
        _ = he.X_GC


def test_format_1_settings_are_todays_defaults_written_down():
    """Format 1 recorded no settings: they are read with what format 1 was made with: today's
    defaults but for the perceive parameters added since (LEGACY_PERCEIVE: irregular objects, sloped
    tops, ...), which keep the values that reproduce old runs, and the defaults changed since
    (written down here, each with the value format 1 used): a changed default must not change them."""
    import dataclasses

    from edgegrasp.stages.run import LEGACY_PERCEIVE, LEGACY_PLAN

    # max_height_m 0.20 from the real-frame work (a box on end is 0.16 m); no edge pad (the simulated frames
    # show no lost pixel at the edges: a pad made every box 3-4 mm too large)
    changed_since = {"max_height_m": 0.12, "edge_pad_m": 0.002}
    old = RunSettings.from_json_dict(FORMAT_1_SETTINGS)
    now = RunSettings()
    legacy = {k: f(FORMAT_1_SETTINGS["perceive"]) for k, f in LEGACY_PERCEIVE.items()}
    then = dataclasses.replace(now.perceive, **legacy, **changed_since)
    # 24 candidates from the clear task (more before a refusal); a straight-down grasp's TCP 12 mm above
    # the table (was 22: the fingers reached over objects lower than 17 mm); a 5 mm stroke margin (was 10:
    # the clutter suite's 75-80 mm cylinders fit the 85 mm stroke)
    # IK and OMPL stopped by wall clock (now by iterations and validity checks: deterministic under load)
    family_then = dataclasses.replace(now.plan.family, ik=dataclasses.replace(now.plan.family.ik, budget="time"))
    # ... and a start in collision refused (now left for a free configuration nearby)
    motion_then = dataclasses.replace(now.plan.motion, timeout_s=0.5, start_escape_rad=0.0)
    plan_changed_since = {"max_candidates": 12, "tcp_above_table_m": 0.022, "stroke_margin_m": 0.01,
                          "family": family_then, "motion": motion_then}  # fmt: skip
    plan_legacy = {k: f(FORMAT_1_SETTINGS["plan"]) for k, f in LEGACY_PLAN.items()}
    plan_then = dataclasses.replace(now.plan, **plan_legacy, **plan_changed_since)
    assert old == dataclasses.replace(now, perceive=then, plan=plan_then)
    assert all(getattr(old.perceive, k) != getattr(now.perceive, k) for k in [*legacy, *changed_since])
    assert all(getattr(old.plan, k) != getattr(now.plan, k) for k in [*LEGACY_PLAN, *plan_changed_since])


def test_a_format_1_recording_replays_with_the_settings_it_was_made_with(tmp_path):
    from edgegrasp.stages.replay import replay
    from edgegrasp.stages.run import LEGACY_PERCEIVE

    # a run made with what format 1 was made with (the perceive parameters added since at the values
    # that reproduce old runs), then written down as format 1 recorded it: without settings
    made = tmp_path / "made"
    legacy = {k: f(FORMAT_1_SETTINGS["perceive"]) for k, f in LEGACY_PERCEIVE.items()}
    replay(SAMPLE, made, {"perceive": legacy}, figures=False)
    old = tmp_path / "old"
    shutil.copytree(made, old)
    info = json.loads((old / "meta" / "info.json").read_text())
    info["format_version"] = 1
    del info["settings"]
    (old / "meta" / "info.json").write_text(json.dumps(info))
    assert Run.open(old).settings() == RunSettings.from_json_dict(FORMAT_1_SETTINGS)
    rep = replay(old, tmp_path / "r", figures=False)
    assert all(d["identical"] for d in rep.diff.values()), rep.diff
    assert json.loads((tmp_path / "r" / "meta" / "info.json").read_text())["format_version"] == 2


def test_an_unknown_format_or_bad_settings_are_refused_in_one_line(tmp_path):
    run = Run.create(tmp_path / "r", {"seed": 0})
    info = json.loads(run.path("meta/info.json").read_text())
    (tmp_path / "r" / "meta" / "info.json").write_text(json.dumps(info | {"format_version": 3}))
    with pytest.raises(ValueError, match="format version 3 is not supported") as exc:
        Run.open(tmp_path / "r")
    assert "\n" not in str(exc.value)
    bad = info | {"settings": {"plan": {"lift_m": "high"}}}
    (tmp_path / "r" / "meta" / "info.json").write_text(json.dumps(bad))
    with pytest.raises(ValueError, match=r"settings\.plan\.lift_m must be a number"):
        Run.open(tmp_path / "r").settings()


def test_missing_stage_outputs_name_the_stage_to_run(tmp_path):
    run = Run.create(tmp_path / "r", {"seed": 0})
    with pytest.raises(ValueError, match=r"no calibration/intrinsics\.json; run the calibrate stage first"):
        run.intrinsics()
    with pytest.raises(ValueError, match="run the hand-eye stage first"):
        run.handeye()


def test_a_hand_eye_result_that_is_not_one_is_named(tmp_path):
    from edgegrasp.handeye.report import HandEyeResult

    p = tmp_path / "handeye.json"
    for text, needle in (("{", "not a JSON file"), ('{"format": 9}', "format 9 is not supported"),
                         ('{"format": 1, "setup": "eye-to-hand", "X_BC": [[1]], "X_GK": [[1]]}', "finite 4x4"),
                         ('{"format": 1, "setup": "x"}', "unknown setup")):  # fmt: skip
        p.write_text(text)
        with pytest.raises(ValueError, match=needle):
            HandEyeResult.read(p)


def test_a_replay_starts_from_the_recorded_settings_not_todays_defaults(tmp_path):
    """Only the Scenario was recorded: a replay "with the same settings" ran today's defaults. Now a
    run made with other settings replays with them, and --set changes one field on top."""
    from edgegrasp.stages.replay import parse_sets, replay

    src = tmp_path / "src"
    shutil.copytree(SAMPLE, src)
    info = json.loads((src / "meta" / "info.json").read_text())
    info["settings"]["plan"]["max_candidates"] = 5
    (src / "meta" / "info.json").write_text(json.dumps(info))
    replay(src, tmp_path / "r", parse_sets(["perceive.grow_px=2"]), figures=False)
    got = Run.open(tmp_path / "r").settings()
    assert got.plan.max_candidates == 5 and got.perceive.grow_px == 2
    assert got.calibrate == RunSettings().calibrate


def test_a_run_recorded_before_the_start_escape_refuses_a_start_in_collision():
    """Recorded plan settings without motion.start_escape_rad read it as 0 (a start in collision refused,
    as then); today's default leaves it for a free configuration nearby."""
    from edgegrasp.stages.run import _with_legacy

    recorded = RunSettings().to_json_dict()
    del recorded["plan"]["motion"]["start_escape_rad"]
    assert RunSettings.from_json_dict(_with_legacy(recorded)).plan.motion.start_escape_rad == 0.0
    assert RunSettings().plan.motion.start_escape_rad > 0
