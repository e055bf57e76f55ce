"""A user's data is never destroyed: --out rules per command, locks between processes, stale temporaries.

Each data-loss case of the reliability issue is reproduced here as the user met it (they failed before
the rules in edgegrasp.safety existed)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from edgegrasp.cli import main
from edgegrasp.recording.layout import RunDir
from edgegrasp.safety import MARKER, OutputBusy, OutputRefused, check_output, output_kind, output_lock, write_marker
from edgegrasp.scenario import Scenario

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "recordings" / "samples" / "sim_320x240"
CLI = [sys.executable, "-m", "edgegrasp.cli"]


def cli(capsys, *args: str) -> tuple[int, str, str]:
    """The CLI in this process: (exit status, stdout, stderr). An exception escaping main() would be
    the user's traceback: the test fails on it."""
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file under folder (or the file itself) with its bytes."""
    if folder.is_file():
        return {folder.name: folder.read_bytes()}
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def refused(code: int, err: str, *words: str) -> bool:
    lines = err.strip().splitlines()
    return code == 2 and len(lines) == 1 and lines[0].startswith("edgegrasp: error:") and all(w in err for w in words)


@pytest.fixture()
def images(tmp_path, shared_data) -> Path:
    d = tmp_path / "imgs"
    shutil.copytree(shared_data / "opencv_left_chessboard", d)
    return d


@pytest.fixture()
def foreign(tmp_path) -> Path:
    """A user's folder with their own files."""
    d = tmp_path / "mine"
    (d / "notes").mkdir(parents=True)
    (d / "notes" / "todo.txt").write_text("do not delete\n")
    (d / "photo.png").write_bytes(b"\x89PNG not really")
    return d


# --- calibrate-camera ------------------------------------------------------------------------------


def test_calibrate_camera_never_replaces_its_images_a_file_or_a_users_folder(capsys, images, foreign, tmp_path):
    board = "chessboard:9x6:1.0"
    before = snapshot(images)
    code, _, err = cli(capsys, "calibrate-camera", "--images", str(images), "--board", board, "--out", str(images))
    assert refused(code, err, "is the input") and snapshot(images) == before
    code, _, err = cli(capsys, "calibrate-camera", "--images", str(images), "--board", board,
                       "--out", str(images / "calib"))  # fmt: skip
    assert refused(code, err, "inside the input") and not (images / "calib").exists()
    code, _, err = cli(capsys, "calibrate-camera", "--images", str(images), "--board", board,
                       "--out", str(images.parent))  # fmt: skip
    assert refused(code, err, "holds the input") and snapshot(images) == before
    mine = snapshot(foreign)
    code, _, err = cli(capsys, "calibrate-camera", "--images", str(images), "--board", board, "--out", str(foreign))
    assert refused(code, err, "not an edgegrasp output") and snapshot(foreign) == mine
    a_file = tmp_path / "result.json"
    a_file.write_text("{}")
    code, _, err = cli(capsys, "calibrate-camera", "--images", str(images), "--board", board, "--out", str(a_file))
    assert refused(code, err, "not a folder") and a_file.read_text() == "{}"
    # its own earlier output is replaced (atomically), and carries the command's marker
    out = tmp_path / "calib"
    for _ in range(2):
        code, _, err = cli(capsys, "calibrate-camera", "--images", str(images), "--board", board, "--out", str(out))
        assert code == 0, err
        assert output_kind(out) == "calibrate-camera" and (out / "intrinsics.json").is_file()
    assert snapshot(images) == before
    # another command's output is not this command's to replace
    code, _, err = cli(capsys, "calibrate-camera", "--images", str(images), "--board", board, "--out", str(SAMPLE))
    assert refused(code, err, "edgegrasp run")


def test_calibrate_handeye_refuses_an_out_among_its_inputs(capsys, tmp_path, foreign):
    imgs = tmp_path / "he"
    imgs.mkdir()
    poses = imgs / "poses.csv"
    poses.write_text("image,x_m,y_m,z_m,qx,qy,qz,qw\n")
    intr = tmp_path / "intrinsics.json"
    intr.write_text("{}")
    common = ["calibrate-handeye", "--images", str(imgs), "--poses", str(poses), "--intrinsics", str(intr),
              "--board", "chessboard:8x6:0.0285"]  # fmt: skip
    for out, why in ((imgs, "is the input"), (tmp_path, "holds the input"), (intr, "is the input"),
                     (foreign, "not an edgegrasp output")):  # fmt: skip
        before = snapshot(out)
        code, _, err = cli(capsys, *common, "--out", str(out))
        assert refused(code, err, why), err
        assert snapshot(out) == before


# --- workspace ------------------------------------------------------------------------------------


def test_workspace_never_replaces_a_users_folder_a_file_or_its_cache(capsys, tmp_path, foreign):
    cache = tmp_path / "cache"
    common = ["workspace", "--samples", "20000", "--no-reach", "--no-plots", "--cache", str(cache)]
    mine = snapshot(foreign)
    code, _, err = cli(capsys, *common, "--out", str(foreign))
    assert refused(code, err, "not an edgegrasp output") and snapshot(foreign) == mine
    a_file = tmp_path / "ws.txt"
    a_file.write_text("keep")
    code, _, err = cli(capsys, *common, "--out", str(a_file))
    assert refused(code, err, "not a folder") and a_file.read_text() == "keep"
    code, _, err = cli(capsys, *common, "--out", str(tmp_path))  # would delete the cache with it
    assert refused(code, err, "holds the input")
    out = tmp_path / "ws"
    for _ in range(2):  # a workspace output is replaced by the next workspace run
        code, _, err = cli(capsys, *common, "--out", str(out))
        assert code == 0, err
        assert output_kind(out) == "workspace"
    code, _, err = cli(capsys, *common, "--out", str(cache / "inside"))
    assert refused(code, err, "inside the input")


# --- replay ---------------------------------------------------------------------------------------


def test_replay_replaces_only_an_earlier_replay_never_a_recording(capsys, tmp_path):
    other = tmp_path / "other_recording"
    shutil.copytree(SAMPLE, other)
    before = snapshot(other)
    code, _, err = cli(capsys, "replay", str(SAMPLE), "--out", str(other), "--no-figures")
    assert refused(code, err, "edgegrasp run", "will not replace"), err
    assert snapshot(other) == before
    code, _, err = cli(capsys, "replay", str(other), "--out", str(other / "replayed"), "--no-figures")
    assert refused(code, err, "inside the input") and snapshot(other) == before
    out = tmp_path / "replayed"
    code, _, err = cli(capsys, "replay", str(other), "--out", str(out), "--no-figures")
    assert code == 0, err
    assert output_kind(out) == "replay"
    # the replay's recordings are copies: writing to one leaves the source's bytes unchanged
    with open(out / "capture.mcap", "r+b") as f:
        f.seek(100)
        f.write(b"\x00" * 64)
    assert snapshot(other) == before
    code, _, err = cli(capsys, "replay", str(other), "--out", str(out), "--no-figures")  # replay over replay
    assert code == 0, err


# --- run ------------------------------------------------------------------------------------------


def _fake_run(root: Path, seed: int) -> RunDir:
    """A run directory holding a scenario (no stages): enough for the rules that look at the scenario."""
    run = RunDir.create(root, Scenario(seed=seed).to_json_dict())
    write_marker(run.root, "run")
    (root / "capture.mcap").write_bytes(b"seed %d frames" % seed)
    return run


def test_run_refuses_a_run_of_another_scenario_and_force_moves_it_aside(capsys, tmp_path):
    from edgegrasp.stages.online import claim_run

    out = tmp_path / "run"
    _fake_run(out, 6)
    before = snapshot(out)
    code, _, err = cli(capsys, "run", "--seed", "9", "--trials", "1", "--out", str(out))
    assert refused(code, err, "another scenario", "seed 6", "--force"), err
    assert snapshot(out) == before
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "a.txt").write_text("x")
    code, _, err = cli(capsys, "run", "--out", str(mine), "--force")  # --force never touches a user's folder
    assert refused(code, err, "not an edgegrasp output") and (mine / "a.txt").read_text() == "x"
    lines: list[str] = []
    with claim_run(out, Scenario(seed=9), force=True, echo=lines.append) as run:
        assert run.info["scenario"]["seed"] == 9
    aside = [p for p in tmp_path.iterdir() if p.name.startswith("run.replaced-")]
    assert len(aside) == 1 and snapshot(aside[0]) == before and "moved the run aside" in lines[0]


def test_a_run_of_the_same_seed_made_by_another_version_is_refused_naming_what_differs(tmp_path):
    """After an upgrade the seed is the same and the scenario is not (here: the renderer): the refusal
    must say what differs, not only "another scenario (seed 0)"."""
    import dataclasses

    from edgegrasp.safety import OutputRefused
    from edgegrasp.stages.online import claim_run

    out = tmp_path / "run"
    old = Scenario(seed=0)
    old = dataclasses.replace(old, camera=dataclasses.replace(old.camera, renderer="supersampled"))
    RunDir.create(out, old.to_json_dict())
    write_marker(out, "run")
    with pytest.raises(OutputRefused, match=r'camera\.renderer: "supersampled" there, "composite" here'):
        with claim_run(out, Scenario(seed=0)):
            pass


def test_run_with_fewer_trials_keeps_only_those_and_a_replay_replays_only_those(online_run, tmp_path, capsys):
    import pyarrow.parquet as pq

    from edgegrasp.stages.online import OnlineConfig, run_online

    src = online_run["run"].root
    run_dir = tmp_path / "run"
    shutil.copytree(src, run_dir)
    assert len(list((run_dir / "trials").iterdir())) >= 2
    run, rows = run_online(run_dir, 0, OnlineConfig(trials=1), echo=lambda s: None)
    assert [r.trial for r in rows] == [0]
    assert sorted(p.name for p in (run_dir / "trials").iterdir()) == ["trial_000"]
    assert not [s for s in run.refresh().info["stages"] if s.startswith("trial_") and s != "trial_000"]
    assert run.verify() == []
    assert pq.read_table(run_dir / "summary.parquet").column("trial").to_pylist() == [0]
    code, out, err = cli(capsys, "replay", str(run_dir), "--out", str(tmp_path / "rep"), "--no-figures")
    assert code == 0, err and json.loads(out)["trials"] == 1


# --- locks and temporaries -------------------------------------------------------------------------


def _holder_process(out: Path, extra: str = "") -> subprocess.Popen:
    code = (
        "import sys, time\n"
        "from edgegrasp.safety import output_lock\n"
        "from edgegrasp.atomic import output_dir\n"
        f"with output_lock({str(out)!r}, 'test-holder'):\n"
        f"    {extra or 'pass'}\n"
        "    print('held', flush=True)\n"
        "    time.sleep(120)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, start_new_session=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
    return proc


def test_a_second_process_is_told_who_holds_the_output_and_a_dead_holders_lock_is_taken_over(tmp_path):
    out = tmp_path / "ws"
    holder = _holder_process(out)
    try:
        args = [*CLI, "workspace", "--samples", "20000", "--no-reach", "--no-plots",
                "--cache", str(tmp_path / "cache"), "--out", str(out)]  # fmt: skip
        r = subprocess.run(args, capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, r.stderr
        assert r.stderr.strip().splitlines() == [r.stderr.strip()] and f"in use by pid {holder.pid}" in r.stderr
        assert not out.exists()
        run = subprocess.run([*CLI, "run", "--trials", "1", "--out", str(out)], capture_output=True, text=True,
                             timeout=120)  # fmt: skip
        assert run.returncode == 2 and f"in use by pid {holder.pid}" in run.stderr and not out.exists(), run.stderr
    finally:
        os.killpg(holder.pid, signal.SIGKILL)  # kill -9: its lock file stays behind, with its pid in it
        holder.wait()
    assert (tmp_path / ".ws.lock").exists()
    r = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert output_kind(out) == "workspace" and not (tmp_path / ".ws.lock").exists()


def test_the_lock_is_reentrant_in_one_process_and_exclusive_between_processes(tmp_path):
    out = tmp_path / "x"
    with output_lock(out), output_lock(out):  # a command running a flow on the same output
        code = f"from edgegrasp.safety import output_lock\nwith output_lock({str(out)!r}): pass\n"
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
        assert r.returncode != 0 and "OutputBusy" in r.stderr and f"pid {os.getpid()}" in r.stderr
    with output_lock(out):
        pass
    with pytest.raises(OutputBusy):
        holder = _holder_process(out)
        try:
            with output_lock(out):
                pass
        finally:
            os.killpg(holder.pid, signal.SIGKILL)
            holder.wait()


def test_killed_writers_temporaries_are_removed_by_the_next_holder(tmp_path):
    from edgegrasp.safety import claim_output

    out = tmp_path / "run"
    out.mkdir()
    write_marker(out, "run")
    # a writer killed halfway through a nested stage folder and a whole replacement of out
    extra = (
        f"ctx1 = output_dir({str(out / 'calibration')!r}); t1 = ctx1.__enter__(); (t1 / 'a').write_text('half')\n"
        f"    ctx2 = output_dir({str(out)!r}); t2 = ctx2.__enter__(); (t2 / 'b').write_text('half')"
    )
    for _ in range(3):  # one after another, each killed with -9 while writing
        h = _holder_process(out, extra)
        os.killpg(h.pid, signal.SIGKILL)
        h.wait()
    temps = [p for p in [*tmp_path.iterdir(), *out.iterdir()] if p.name.endswith(".tmp")]
    assert len(temps) == 6
    live = tmp_path / f".run.{os.getpid()}@{_host()}.keepme.tmp"  # a live process's temporary: kept
    live.mkdir()
    with claim_output(out, "run"):
        pass
    left = [p for p in [*tmp_path.iterdir(), *out.iterdir()] if p.name.endswith(".tmp")]
    assert left == [live]


def _host() -> str:
    from edgegrasp.atomic import _host as host

    return host()


def test_check_output_rules(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    check_output(empty, "replay")  # empty folders and new paths are fine
    check_output(tmp_path / "new", "replay")
    run = _fake_run(tmp_path / "r", 0).root
    with pytest.raises(OutputRefused, match="edgegrasp run"):
        check_output(run, "replay")
    (run / MARKER).write_text("not json")
    assert output_kind(run) == "run"  # a damaged marker falls back to the run's own files
    old_ws = tmp_path / "ws_from_an_older_version"  # written before markers: known by its files
    (old_ws / "right").mkdir(parents=True)
    for f in ("summary.json", "boundary.parquet", "fit.json"):
        (old_ws / "right" / f).write_text("{}")
    assert output_kind(old_ws) == "workspace"
    check_output(old_ws, "workspace")
    with pytest.raises(OutputRefused):
        check_output(old_ws, "calibrate-camera")
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "missing")
    with pytest.raises(OutputRefused):
        check_output(link, "workspace")
