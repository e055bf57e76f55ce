"""Prefect flow ``clear``: calibrate the cell (the grasp flow's stages, reused when the run holds them),
then clear the table of a scene suite into the bin (edgegrasp.stages.clear), one task for the task.

Parameters are validated before any stage runs (an unknown suite, negative retries or pushes, a bin the
arm cannot reach); the run directory is held for the whole flow. The flow ends with ``clear/attempts.parquet``,
``clear/summary.json`` and a markdown artifact (outcome and every attempt).
"""

from __future__ import annotations

from dataclasses import asdict

from prefect import flow, get_run_logger, task
from prefect.artifacts import create_markdown_artifact
from prefect.cache_policies import NO_CACHE

from edgegrasp.records import from_json
from edgegrasp.stages import online
from edgegrasp.stages.clear import ClearConfig, ClearSummary, clear_run, drop_configuration, summary_markdown
from edgegrasp.stages.run import Run, RunSettings
from pipelines.grasp import log_stages, submit_stages


@task(cache_policy=NO_CACHE, persist_result=False)
def clear_task(run_dir: str, cfg: dict) -> dict:
    """The clearing task on a calibrated run; its summary (JSON-able)."""
    return asdict(clear_run(Run.open(run_dir), from_json(ClearConfig, cfg, "clear"), get_run_logger().info))


@flow(name="clear", persist_result=False)
def clear_flow(
    suite: str = "clutter",
    seed: int = 0,
    out: str = "recordings/clear",
    objects: int = 3,
    retries: int = 1,
    max_attempts: int = 0,
    bin_xy_B_m: tuple[float, float] = ClearConfig().bin_xy_B_m,
    pushes: int = ClearConfig().pushes,
    force: bool = False,
) -> dict:
    """Calibrate (capture, calibrate, table, hand-eye, workspace), then clear the suite's scene; returns
    the task's summary."""
    cfg = ClearConfig(max_attempts=max_attempts, retries=retries, bin_xy_B_m=tuple(bin_xy_B_m), pushes=pushes)  # type: ignore[arg-type]
    online_cfg = online.OnlineConfig(trials=0, objects_per_trial=objects)
    sc = online.scenario_for(seed, online_cfg, None, suite)
    drop_configuration(cfg, sc.table.top_z_B_m)
    with online.claim_run(out, sc, RunSettings(online=online_cfg), force, get_run_logger().info) as run:
        root = str(run.root)
        stages = submit_stages(root)
        result = clear_task.submit(root, asdict(cfg), wait_for=list(stages.values()))  # type: ignore[call-overload]
        log_stages(stages)
        summary = result.result()
        md = summary_markdown(Run.open(root), ClearSummary(**summary))
        create_markdown_artifact(md, key="clear-summary", description="Clearing the table: outcome and attempts")
        return summary  # type: ignore[no-any-return]
