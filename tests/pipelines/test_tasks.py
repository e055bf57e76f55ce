"""Prefect task bodies through .fn() (STYLE.md section 9): the wrapper calls its stage, nothing more."""

import shutil
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "recordings" / "samples" / "sim_320x240"


def test_the_table_task_body_estimates_the_same_table_model_then_reuses_it(tmp_path):
    from pipelines.grasp import stage_task

    run = tmp_path / "run"
    shutil.copytree(SAMPLE, run)  # the sample's stage keys are cleared: the stages run again
    (run / "table" / "table.json").unlink()
    assert stage_task.fn(str(run), "calibrate") is True
    assert (run / "calibration" / "intrinsics.json").read_bytes() == (
        SAMPLE / "calibration/intrinsics.json"
    ).read_bytes()
    assert stage_task.fn(str(run), "table") is True
    assert (run / "table" / "table.json").read_bytes() == (SAMPLE / "table" / "table.json").read_bytes()
    assert stage_task.fn(str(run), "table") is False  # the same inputs: reused, not estimated again
