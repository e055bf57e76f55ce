"""Replay the committed sample recording; batch over a dataset on a local Dask cluster and a process pool."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from edgegrasp.stages.replay import parse_sets, replay
from tests.rounding import differences, same_json

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "recordings" / "samples" / "sim_320x240"
CLI = [sys.executable, "-m", "edgegrasp.cli"]


def test_sample_is_small_and_intact():
    from edgegrasp.recording.layout import RunDir

    size = sum(p.stat().st_size for p in SAMPLE.rglob("*") if p.is_file())
    assert size <= 5_000_000 and RunDir.open(SAMPLE).verify() == []


def test_replay_with_unchanged_settings_reproduces_the_outputs(tmp_path):
    """The committed sample (made on another machine) comes back within rounding; a replay of that
    replay, both made here, comes back bit for bit."""
    rep = replay(SAMPLE, tmp_path / "r")
    assert set(rep.diff) == {"calibrate", "handeye", "perceive", "plan"}
    assert rep.within_rounding, rep.diff
    files = ("calibration/intrinsics.json", "handeye/handeye.json", "table/table.json")
    for rel in files:
        assert same_json(tmp_path / "r" / rel, SAMPLE / rel) == [], rel
    assert (tmp_path / "r" / "replay.json").is_file()
    assert (tmp_path / "r" / "perception" / "detections.parquet").is_file()
    again = replay(tmp_path / "r", tmp_path / "r2", figures=False)
    assert again.identical, again.diff
    for rel in files:
        assert (tmp_path / "r2" / rel).read_bytes() == (tmp_path / "r" / rel).read_bytes(), rel


def test_replay_without_figures_plans_the_same_and_writes_no_pictures(tmp_path):
    rep = replay(SAMPLE, tmp_path / "r", figures=False)
    assert rep.within_rounding, rep.diff
    trial = tmp_path / "r" / "trials" / "trial_000"
    assert not list(trial.glob("*.png"))
    row = json.loads((trial / "result.json").read_text())
    assert row["planned"] and row["success"] is None and row["trial_s"] > 0
    # the recording is linked (or copied), byte for byte
    src = SAMPLE / "trials" / "trial_000" / "capture.mcap"
    assert (trial / "capture.mcap").read_bytes() == src.read_bytes()


def test_a_trial_capture_without_the_robot_state_replays_from_the_ready_pose(tmp_path):
    """Recordings made before the joint state was recorded: the planner starts from the ready pose,
    gripper open (as a trial starts), and plans the same grasp."""
    from edgegrasp.recording.mcap_io import Recorder, summary_counts
    from edgegrasp.stages.replay import read_trial_capture

    old = tmp_path / "old"
    shutil.copytree(SAMPLE, old)
    cap_path = old / "trials" / "trial_000" / "capture.mcap"
    cap = read_trial_capture(cap_path)
    assert cap is not None and cap.joint_state is not None
    assert set(cap.joint_state) >= {"q_rad", "torso_joints"}
    assert "right_finger_left_joint" in cap.joint_state["torso_joints"]
    cap_path.unlink()
    with Recorder(cap_path) as rec:  # the capture as it was written before: no /robot/joint_state
        rec.record("/meta/scenario", cap.scenario.to_json_dict(), 0)
        rec.image_rgb("/camera/image", cap.rgb, "camera", 0)
        rec.image_depth("/camera/depth", cap.depth_m, "camera", 0)
        rec.record("/capture/frame", cap.frame, 0)
    assert "/robot/joint_state" not in summary_counts(cap_path)
    replay(old, tmp_path / "r", figures=False)
    a = json.loads((SAMPLE / "trials" / "trial_000" / "result.json").read_text())
    b = json.loads((tmp_path / "r" / "trials" / "trial_000" / "result.json").read_text())
    assert b["planned"] and b["target"] == a["target"] and differences(b["q_grasp_rad"], a["q_grasp_rad"]) == []


def test_changed_settings_are_reported_per_stage(tmp_path):
    rep = replay(SAMPLE, tmp_path / "r", parse_sets(["perceive.top_band_m=0.008", "calibrate.max_rounds=1"]))
    assert rep.settings == {"perceive": {"top_band_m": 0.008}, "calibrate": {"max_rounds": 1}}
    assert not rep.diff["plan"]["identical"]
    changed = rep.diff["plan"]["trial_0"]
    assert changed["pos_err_mm"]["changed"] and changed["pos_err_mm"]["max_abs_change"] > 0
    # one round of outlier rejection instead of three: the sample's views need no second round, and the
    # calibrate diff says so field by field (within rounding: the sample was made with another build)
    cal = rep.diff["calibrate"]
    assert cal["within_rounding"] and {"camera_matrix", "dist_coeffs", "rms_px"} <= set(cal)
    assert not any(cal[k]["changed"] and not cal[k]["rounding"] for k in ("camera_matrix", "dist_coeffs", "rms_px"))
    # a wider top band: the detections' geometry changes (the perceive stage's diff)
    per = rep.diff["perceive"]
    assert not per["identical"] and not per["detections"]["changed"] and per["length_m"]["changed"]


def test_a_stricter_outlier_rule_changes_the_calibration_by_a_few_pixels(tmp_path):
    sets = parse_sets(["calibrate.outlier_factor=1.05", "calibrate.outlier_min_excess_px=0"])
    cal = replay(SAMPLE, tmp_path / "r", sets, figures=False).diff["calibrate"]
    assert not cal["identical"] and cal["camera_matrix"]["changed"]
    assert 0 < cal["camera_matrix"]["max_abs_change"] < 5.0  # 8 views, some dropped: fx moves ~2 px


def test_the_unchanged_replay_is_also_right_against_the_recorded_truth(tmp_path):
    """Bit-identical proves determinism; beside it, the replayed trial's errors against the truth."""
    from edgegrasp.stages.run import Run
    from edgegrasp.stages.trial import read_summary

    replay(SAMPLE, tmp_path / "r", figures=False)
    (r,) = read_summary(Run.open(tmp_path / "r"))
    assert r.planned and r.pos_err_mm is not None and r.pos_err_mm < 5.0
    assert r.handeye_trans_mm is not None and r.handeye_trans_mm < 5.0 and abs(r.intrinsics_fx_rel) < 0.01


def test_a_multi_trial_replay_whose_first_trial_fails_keeps_every_column(tmp_path):
    """The defect: the summary took its columns from the first row, so a failed first trial (a short
    row) dropped the others' columns. Two trials: the first's capture is unreadable, the second plans."""
    src = tmp_path / "two"
    shutil.copytree(SAMPLE, src)
    shutil.copytree(src / "trials" / "trial_000", src / "trials" / "trial_001")
    (src / "trials" / "trial_000" / "capture.mcap").write_bytes(b"not an mcap file")
    rep = replay(src, tmp_path / "r", figures=False)
    assert rep.trials == 2
    t = pq.read_table(tmp_path / "r" / "summary.parquet")
    first, second = t.to_pylist()
    assert first["failure_stage"] == "replay" and first["pos_err_mm"] is None
    assert second["planned"] and second["pos_err_mm"] is not None and second["q_grasp_rad"]
    assert {"pos_err_mm", "plan_ms", "q_grasp_rad", "yaw_err_deg"} <= set(t.column_names)


def test_perceive_settings_reach_the_trials_table_model(tmp_path):
    """The trials read table/table.json, which was estimated with the default SegmentConfig whatever
    --set perceive.* said (two table models in one replay)."""
    from edgegrasp.perception.segment import SegmentConfig

    replay(SAMPLE, tmp_path / "r", parse_sets(["perceive.colour_k_sigma=2.0"]), figures=False)
    src, got = (json.loads((d / "table" / "table.json").read_text()) for d in (SAMPLE, tmp_path / "r"))
    assert SegmentConfig().colour_k_sigma != 2.0
    assert differences(got["plane_C"], src["plane_C"]) == []
    assert got["hsv_ranges"] != src["hsv_ranges"]  # the colour range narrowed


def test_bad_settings_and_recordings_are_one_line_errors(tmp_path):
    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=120)

    cases = (("perceive.nope=1", "no parameter"), ("nostage.x=1", "unknown stage"),
             ("perceive.min_height_m=abc", "not a valid float"), ("garbage", "stage.param=value"),
             ("plan.approach_target_inset_m=-0.01", "approach_target_inset_m must be within"))  # fmt: skip
    for item, needle in cases:
        r = run("replay", str(SAMPLE), "--out", str(tmp_path / "o"), "--set", item)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and needle in r.stderr, r.stderr
        assert not (tmp_path / "o").exists()
    # an unknown recording format version
    bad = tmp_path / "bad"
    shutil.copytree(SAMPLE, bad)
    info = json.loads((bad / "meta" / "info.json").read_text())
    info["format_version"] = 99
    (bad / "meta" / "info.json").write_text(json.dumps(info))
    r = run("replay", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "format version" in r.stderr and r.stderr.count("\n") == 1
    # a capture truncated to nothing usable
    trunc = tmp_path / "trunc"
    shutil.copytree(SAMPLE, trunc)
    (trunc / "capture.mcap").write_bytes((SAMPLE / "capture.mcap").read_bytes()[:100])
    r = run("replay", str(trunc), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "capture.mcap" in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert not (tmp_path / "o" / "calibration").exists()
    (tmp_path / "empty").mkdir()
    r = run("batch", str(tmp_path / "empty"), "--out", str(tmp_path / "b"))
    assert r.returncode == 2 and "no recordings" in r.stderr and r.stderr.count("\n") == 1


def test_damaged_recordings_replay_their_recoverable_messages_as_a_partial_run(tmp_path):
    """capture.mcap cut inside its summary (every message intact): repaired into the replay, the
    calibration reproduced; a trial capture cut in half (its first messages recovered, the frame not):
    that trial alone fails, named in the report and the diff; the run is marked partial."""
    from edgegrasp.recording.mcap_io import summary_counts

    cut = tmp_path / "cut"
    shutil.copytree(SAMPLE, cut)
    blob = (SAMPLE / "capture.mcap").read_bytes()
    (cut / "capture.mcap").write_bytes(blob[: len(blob) - 2000])
    trial = (SAMPLE / "trials" / "trial_000" / "capture.mcap").read_bytes()
    # cut inside the image: zstd gives back whole 128 KB blocks, so the messages before it are recovered
    (cut / "trials" / "trial_000" / "capture.mcap").write_bytes(trial[: len(trial) * 7 // 10])
    rep = replay(cut, tmp_path / "r", figures=False)
    assert rep.partial and set(rep.damaged) == {"capture.mcap", "trials/trial_000/capture.mcap"}
    n = sum(c for _, c in summary_counts(SAMPLE / "capture.mcap").values())
    assert rep.damaged["capture.mcap"] == f"{n} messages recovered"
    assert summary_counts(tmp_path / "r" / "capture.mcap") == summary_counts(SAMPLE / "capture.mcap")
    assert rep.diff["calibrate"]["within_rounding"] and rep.diff["handeye"]["within_rounding"]
    assert rep.diff["plan"]["trial_0"]["replayed"]["note"] == "no frame in the trial's capture"
    assert not rep.diff["plan"]["identical"]
    row = pq.read_table(tmp_path / "r" / "summary.parquet").to_pylist()[0]
    assert row["failure_stage"] == "replay"


def test_a_failed_replay_leaves_nothing_and_a_foreign_out_is_never_replaced(tmp_path):
    """A capture cut before its scene frame: a one-line error naming the source's file, exit 2, no
    output directory (and none of its temporary name); a previous replay at --out survives a failed
    one; an --out that is not an edgegrasp run is refused and left as it was."""

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=120)

    cut = tmp_path / "cut"
    shutil.copytree(SAMPLE, cut)
    blob = (SAMPLE / "capture.mcap").read_bytes()
    (cut / "capture.mcap").write_bytes(blob[: int(len(blob) * 0.7)])  # calibration views, no scene frame
    r = run("replay", str(cut), "--out", str(tmp_path / "o"), "--no-figures")
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert str(cut / "capture.mcap") in r.stderr and "no scene frame" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut"]
    assert run("replay", str(SAMPLE), "--out", str(tmp_path / "o"), "--no-figures").returncode == 0
    before = (tmp_path / "o" / "replay.json").read_bytes()
    again = run("replay", str(cut), "--out", str(tmp_path / "o"), "--no-figures")
    assert again.returncode == 2 and "no scene frame" in again.stderr and again.stderr.count("\n") == 1
    assert (tmp_path / "o" / "replay.json").read_bytes() == before
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    r = run("replay", str(SAMPLE), "--out", str(mine))
    assert r.returncode == 2 and "not an edgegrasp output" in r.stderr and r.stderr.count("\n") == 1
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]


@pytest.fixture()
def dataset(tmp_path):
    d = tmp_path / "dataset"
    for name in ("a", "b"):
        shutil.copytree(SAMPLE, d / name)
    (d / "broken" / "meta").mkdir(parents=True)
    (d / "broken" / "meta" / "info.json").write_text(json.dumps({"format_version": 1, "scenario": {}, "stages": {}}))
    return d


def _check(out: Path) -> None:
    rows = {r["recording"]: r for r in pq.read_table(out / "batch_summary.parquet").to_pylist()}
    assert set(rows) == {"a", "b", "broken"}
    assert rows["a"]["ok"] and rows["b"]["ok"] and rows["a"]["within_rounding_of_source"]
    assert not rows["broken"]["ok"] and "capture.mcap is missing" in rows["broken"]["reason"]


@pytest.mark.service  # a Dask LocalCluster of 2 workers: `make test-services`
def test_batch_on_a_local_dask_cluster_of_two_workers(dataset, tmp_path, monkeypatch):
    from distributed import LocalCluster

    from pipelines.replay import run_batch

    monkeypatch.setenv("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None, host="127.0.0.1"
    ) as cluster:
        res = run_batch(str(dataset), str(tmp_path / "out"), dask_address=cluster.scheduler_address)
    assert res == {"summary": str(tmp_path / "out" / "batch_summary.parquet"), "recordings": 3, "failed": 1}
    _check(tmp_path / "out")


@pytest.mark.slow  # ~25 s of Prefect process-pool start-up; `make test-slow` (the Dask test covers the mapping)
def test_batch_cli_on_a_process_pool(dataset, tmp_path):
    r = subprocess.run([*CLI, "batch", str(dataset), "--out", str(tmp_path / "out"), "--workers", "2"],
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    _check(tmp_path / "out")
    # the workers' logs reached the temporary server before it stopped (they used to retry for ~80 s
    # against a server already gone, at exit)
    assert "Error logging to API" not in r.stderr and "connection attempts failed" not in r.stderr
    # a batch replay is a direct replay, bit for bit (the BLAS thread count once differed)
    d = subprocess.run([*CLI, "replay", str(dataset / "a"), "--out", str(tmp_path / "direct")],
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    assert d.returncode == 0, d.stderr[-3000:]
    for rel in ("calibration/intrinsics.json", "handeye/handeye.json", "table/table.json"):
        assert (tmp_path / "out" / "a" / rel).read_bytes() == (tmp_path / "direct" / rel).read_bytes(), rel
    rows = [pq.read_table(d / "summary.parquet").to_pylist() for d in (tmp_path / "out" / "a", tmp_path / "direct")]
    clock = ("_ms", "_s")  # wall-clock fields differ between any two runs
    a, b = ([repr({k: v for k, v in r.items() if not k.endswith(clock)}) for r in rs] for rs in rows)  # NaN == NaN
    assert a == b


def test_replay_with_execute_resimulates_the_grasp_as_recorded(tmp_path):
    """--execute: the trial is planned and executed again in a cell built from its recorded scene;
    the plan and the outcome are the recording's."""
    rep = replay(SAMPLE, tmp_path / "r", execute=True, figures=False)
    assert rep.execute and rep.diff["plan"]["within_rounding"], rep.diff["plan"]
    a = json.loads((SAMPLE / "trials" / "trial_000" / "result.json").read_text())
    b = json.loads((tmp_path / "r" / "trials" / "trial_000" / "result.json").read_text())
    assert b["success"] is True and b["success"] == a["success"] and b["source_success"] == a["success"]
    assert differences(b["q_grasp_rad"], a["q_grasp_rad"]) == [] and b["lift_m"] == pytest.approx(a["lift_m"], abs=1e-4)
    assert (tmp_path / "r" / "trials" / "trial_000" / "execution.mcap").is_file()


@pytest.mark.service  # a real Prefect API (the session's harness): `make test-services`
def test_the_batch_concurrency_limit_bounds_the_tasks_in_flight(prefect_harness):
    """bounded_map on a real Prefect thread pool of 4: with a limit of 2, never more than 2 tasks run
    at once (and 2 do), results in the items' order; a limit below 1 is refused."""
    import threading
    import time

    from prefect import flow, task
    from prefect.cache_policies import NO_CACHE
    from prefect.task_runners import ThreadPoolTaskRunner

    from pipelines.replay import bounded_map

    lock, state = threading.Lock(), {"now": 0, "most": 0}

    @task(cache_policy=NO_CACHE)
    def work(x: int) -> int:
        with lock:
            state["now"] += 1
            state["most"] = max(state["most"], state["now"])
        time.sleep(0.3)
        with lock:
            state["now"] -= 1
        return x * x

    @flow(task_runner=ThreadPoolTaskRunner(max_workers=4))
    def mapped(limit: int) -> list[int]:
        return bounded_map(work.submit, list(range(6)), limit)

    assert mapped(2) == [0, 1, 4, 9, 16, 25] and state["most"] == 2
    with pytest.raises(ValueError, match="at least 1"):
        bounded_map(work.submit, [1], 0)
