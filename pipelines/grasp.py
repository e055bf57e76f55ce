"""Prefect flow ``grasp``: the online pipeline, one task per stage, into one run directory.

capture -> calibrate -> table model -> hand-eye -> workspace (the planner's gate) -> ``trials`` x (place objects,
perceive, plan, execute). The stages are thin wrappers over ``edgegrasp.stages.online`` and read their
settings from the run (recorded when the flow claims it); each skips
itself when the run directory already holds its output for the same inputs (scenario, settings, code
version), so a rerun of the same scenario redoes only what is missing, with or without a Prefect
server. Parameters are validated before any stage runs. The flow ends with ``summary.parquet`` and a
markdown artifact (key figures, the per-trial table, the run directory).
"""

from __future__ import annotations

from prefect import flow, get_run_logger, task
from prefect.artifacts import create_markdown_artifact
from prefect.cache_policies import NO_CACHE

from edgegrasp.stages import online
from edgegrasp.stages.run import Run, RunSettings
from edgegrasp.stages.trial import TrialResult, write_summary


@task(cache_policy=NO_CACHE)
def capture_task(run_dir: str) -> bool:
    return online.stage_capture(Run.open(run_dir))


@task(cache_policy=NO_CACHE)
def calibrate_task(run_dir: str) -> bool:
    return online.stage_calibrate(Run.open(run_dir))


@task(cache_policy=NO_CACHE)
def table_task(run_dir: str) -> bool:
    return online.stage_table(Run.open(run_dir))


@task(cache_policy=NO_CACHE)
def handeye_task(run_dir: str) -> bool:
    return online.stage_handeye(Run.open(run_dir))


@task(cache_policy=NO_CACHE)
def workspace_task(run_dir: str) -> bool:
    return online.stage_workspace(Run.open(run_dir))


@task(cache_policy=NO_CACHE, task_run_name="trial-{trial}")
def trial_task(run_dir: str, trial: int) -> TrialResult:
    return online.run_trial(Run.open(run_dir), trial)


@flow(name="grasp")
def grasp_flow(
    seed: int = 0,
    trials: int = 3,
    out: str = "recordings/grasp",
    objects_per_trial: int = 3,
    workspace_samples: int = 500_000,
    scenario_file: str | None = None,
    force: bool = False,
    suite: str | None = None,
) -> dict:
    """Calibrate once, then `trials` seeded placements (of a scene suite: edgegrasp.suites), each
    perceived, planned and executed. Bad parameters or a scenario file that does not validate fail the
    run before any stage. The run directory is held for the whole flow; one of another scenario is
    refused (``force``: moved aside)."""
    log = get_run_logger()
    cfg = online.OnlineConfig(trials=trials, objects_per_trial=objects_per_trial, workspace_samples=workspace_samples)
    settings = RunSettings(online=cfg)
    scenario = online.scenario_for(seed, cfg, scenario_file, suite)
    with online.claim_run(out, scenario, settings, force, log.info) as run:
        return _stages(run, trials)


def _stages(run: Run, trials: int) -> dict:
    log = get_run_logger()
    root = str(run.root)
    stages = (("capture", capture_task), ("calibrate", calibrate_task), ("table", table_task),
              ("hand-eye", handeye_task))  # fmt: skip
    for name, t in stages:
        log.info("%s: %s", name, "done" if t(root) else "reused from the run directory")
    workspace_task(root)
    rows = [trial_task(root, k) for k in range(trials)]
    run = Run.open(root)
    online.drop_extra_trials(run, trials)
    path = write_summary(run, rows)
    md = online.summary_markdown(run, rows)
    create_markdown_artifact(md, key="grasp-summary", description="Grasp run: error budget and outcomes")
    ok = sum(bool(r.success) for r in rows)
    log.info("grasp success %d/%d; summary %s", ok, len(rows), path)
    return {"run": root, "summary": str(path), "trials": len(rows), "successes": ok}
