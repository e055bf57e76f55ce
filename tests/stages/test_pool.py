"""The online stages side by side in worker processes (edgegrasp.stages.pool): the same files as one after
the other, the order of what reads what kept, the run's info.json whole."""

import json
from dataclasses import replace
from pathlib import Path

import pytest

from edgegrasp.scenes import default_scenario
from edgegrasp.stages.online import OnlineConfig, claim_run
from edgegrasp.stages.pool import DEPENDS, StagePool, run_graph, stage_workers, waits_for
from edgegrasp.stages.run import RunSettings

SKIP = {".edgegrasp-output.json", "meta/info.lock"}  # the folder's owner marker and the lock: no output
TIMES = ("perceive_ms", "plan_ms", "motion_ms", "execute_s", "render_s", "trial_s")  # a trial's wall-clock times
# the workspace's run notes (its folder, its times, how many chunks the shared chunk store already held)
NOTES = ("workspace/manifest.json", "workspace/left/summary.json", "workspace/right/summary.json")


def _small_scenario():
    sc = default_scenario(3, 3)
    cam = replace(sc.camera, width_px=320, height_px=240, fx_px=300.0, fy_px=300.0, cx_px=161.25, cy_px=118.0)
    return replace(sc, camera=cam, calibration_views=8, handeye_views=8)


def _run(out: Path, workers: int) -> tuple[list, list[str]]:
    cfg = OnlineConfig(trials=3, workspace_samples=100_000)
    ended: list[str] = []
    with claim_run(out, _small_scenario(), RunSettings(online=cfg)) as run, StagePool(workers) as pool:
        rows = run_graph(pool, str(run.root), range(cfg.trials), lambda name, ran: ended.append(name))
    return rows, ended


def _files(folder: Path) -> dict[str, object]:
    """Every output file's bytes; a trial's result.json without its times, the workspace's notes not at
    all, and info.json without the hashes of those files."""
    out: dict[str, object] = {}
    for p in sorted(folder.rglob("*")):
        name = str(p.relative_to(folder))
        if not p.is_file() or name in SKIP or name in NOTES:
            continue
        if name.endswith("result.json"):
            out[name] = {k: v for k, v in json.loads(p.read_text()).items() if k not in TIMES}
        elif name == "meta/info.json":
            info = json.loads(p.read_text())
            for entries in info["stages"].values():
                for e in entries:
                    if e["path"].endswith("result.json") or e["path"] in NOTES:
                        e["sha256"] = e["bytes"] = None
            out[name] = info
        else:
            out[name] = p.read_bytes()
    return out


def _untimed(rows: list) -> list:
    return [replace(r, **dict.fromkeys(TIMES)) for r in rows]


def test_side_by_side_stages_write_the_same_bytes_as_one_after_the_other(tmp_path):
    serial_rows, serial_order = _run(tmp_path / "serial", 1)
    parallel_rows, parallel_order = _run(tmp_path / "parallel", 2)
    assert _untimed(serial_rows) == _untimed(parallel_rows) and [r.trial for r in parallel_rows] == [0, 1, 2]
    a, b = _files(tmp_path / "serial"), _files(tmp_path / "parallel")
    assert sorted(a) == sorted(b)
    differ = [name for name in a if a[name] != b[name]]
    assert differ == [], differ  # info.json too: every stage registered, none erased another's entry
    info = json.loads((tmp_path / "parallel" / "meta" / "info.json").read_text())
    assert set(DEPENDS) | {"trial_000", "trial_001", "trial_002"} <= set(info["stage_keys"])
    for order in (serial_order, parallel_order):  # every stage after what it waits for
        assert sorted(order) == sorted(DEPENDS)
        for name in order:
            assert all(order.index(d) < order.index(name) for d in waits_for(name))


def test_a_failing_stage_raises_and_starts_nothing_that_reads_it(tmp_path):
    out = tmp_path / "run"
    cfg = OnlineConfig(trials=1, workspace_samples=100_000)
    with claim_run(out, _small_scenario(), RunSettings(online=cfg)) as run, StagePool(2) as pool:
        (run.root / "capture.mcap").mkdir()  # the capture cannot write its recording
        ended: list[str] = []
        with pytest.raises(OSError):
            run_graph(pool, str(run.root), [0], lambda name, ran: ended.append(name))
    assert "capture" not in ended and not {"calibrate", "table", "handeye"} & set(ended)
    assert not (out / "trials").exists()


def test_stage_workers_reads_the_environment(monkeypatch):
    monkeypatch.setenv("EDGEGRASP_STAGE_WORKERS", "1")
    assert stage_workers() == 1
    monkeypatch.setenv("EDGEGRASP_STAGE_WORKERS", "two")
    with pytest.raises(ValueError, match="EDGEGRASP_STAGE_WORKERS must be a positive integer"):
        stage_workers()


def test_a_finished_run_is_current_and_a_changed_setting_is_not(online_run, tmp_path):
    """What the pool answers without a worker: every stage of a finished run is current; a changed
    calibration setting makes calibrate stale and nothing else yet (what reads it goes stale when its
    files change: their keys hold calibrate's file hashes)."""
    import shutil

    from edgegrasp.stages.online import is_current
    from edgegrasp.stages.run import Run

    root = tmp_path / "run"
    shutil.copytree(online_run["run"].root, root)
    run = Run.open(root)
    assert all(is_current(run, name) for name in DEPENDS)
    settings = run.settings()
    run.set_settings(replace(settings, calibrate=replace(settings.calibrate, outlier_factor=4.0)).to_json_dict())
    current = {name: is_current(Run.open(root), name) for name in DEPENDS}
    assert current == {"capture": True, "handeye_capture": True, "workspace": True, "calibrate": False,
                       "table": True, "handeye": True}  # fmt: skip
