"""Prefect task bodies through .fn() (STYLE.md section 9): the wrapper calls its stage, nothing more."""

import shutil
from pathlib import Path

from tests.rounding import same_json

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "recordings" / "samples" / "sim_320x240"


def test_the_table_task_body_estimates_the_same_table_model_then_reuses_it(tmp_path):
    from pipelines.grasp import stage_task

    run = tmp_path / "run"
    shutil.copytree(SAMPLE, run)  # the sample's stage keys are cleared: the stages run again
    (run / "table" / "table.json").unlink()
    assert stage_task.fn(str(run), "calibrate") is True
    assert same_json(run / "calibration" / "intrinsics.json", SAMPLE / "calibration/intrinsics.json") == []
    assert stage_task.fn(str(run), "table") is True
    assert same_json(run / "table" / "table.json", SAMPLE / "table" / "table.json") == []
    assert stage_task.fn(str(run), "table") is False  # the same inputs: reused, not estimated again
