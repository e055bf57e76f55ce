"""Regenerate recordings/samples/sim_320x240/: a small recorded run for the README's replay example and
the tests (320 x 240 camera, the active-stereo sensor, 8 calibration and 8 hand-eye views, one trial;
every file under 2 MiB).

    .venv/bin/python recordings/samples/make_sample.py

The run keeps its recordings (capture.mcap, handeye_capture.mcap, the trial's capture.mcap) and its
small outputs (intrinsics, hand-eye, table model, the scene frame's detections, the trial's result,
summary.parquet), so a replay
can be diffed against it; execution recordings, images and the workspace are dropped. Regenerate it
whenever calibration, table, hand-eye, perception or planning code changes what they compute: the
replay test asserts the sample is reproduced exactly.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from dataclasses import replace
from pathlib import Path

from edgegrasp.recording.layout import RunDir
from edgegrasp.scenario import SensorSpec
from edgegrasp.scenes import default_scenario
from edgegrasp.stages.online import OnlineConfig, run_online
from edgegrasp.stages.perceive import perceive_run

KEEP = ("capture.mcap", "handeye_capture.mcap", "summary.parquet", "calibration/intrinsics.json",
        "calibration/truth_errors.json", "handeye/handeye.json", "handeye/truth_errors.json", "table/table.json",
        "perception/detections.parquet", "perception/truth_errors.json")  # fmt: skip


def main() -> None:
    dest = Path(__file__).resolve().parent / "sim_320x240"
    sc = default_scenario(0, 3)
    cam = replace(sc.camera, width_px=320, height_px=240, fx_px=300.0, fy_px=300.0, cx_px=161.25, cy_px=118.0)
    # the active-stereo sensor: its depth is quantised to disparity steps, which compresses (the kind
    # sensor's float noise does not: capture.mcap stays under 2 MiB)
    sc = replace(sc, camera=cam, calibration_views=8, handeye_views=8, sensor=SensorSpec(model="active_stereo"))
    with tempfile.TemporaryDirectory() as tmp:
        scen = Path(tmp) / "scenario.json"
        scen.write_text(json.dumps(sc.to_json_dict()))
        # the trial's capture compressed: replay speed does not matter here, the 5 MB limit does
        cfg = OnlineConfig(trials=1, trial_capture_compression="zstd")
        run, _ = run_online(Path(tmp) / "run", 0, cfg, scenario_file=scen)
        perceive_run(str(run.root))  # the scene frame's detections: a replay's perceive diff compares them
        keep = [*KEEP, "trials/trial_000/capture.mcap", "trials/trial_000/result.json"]
        shutil.rmtree(dest, ignore_errors=True)
        for rel in ["meta/info.json", *keep]:
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(run.path(rel), dest / rel)
    out = RunDir.open(dest)  # format 2: the scenario and every stage's settings
    for stage, entries in list(out.info["stages"].items()):  # list only the files that were kept
        kept = [e for e in entries if e["path"] in keep]
        if kept:
            out.info["stages"][stage] = kept
        else:
            del out.info["stages"][stage]
    out.info.get("stage_keys", {}).clear()
    out._write()
    assert out.verify() == [], out.verify()
    size = sum(p.stat().st_size for p in dest.rglob("*") if p.is_file())
    print(f"{dest}: {size / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
