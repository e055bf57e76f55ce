"""Prefect flow ``grasp``: the online pipeline, one task per stage, into one run directory.

capture -> calibrate -> table model, the hand-eye capture -> hand-eye, the workspace (the planner's gate),
then ``trials`` x (place objects, perceive, plan, execute): tasks submitted together, each running in the
process's stage workers as soon as what it reads is done (edgegrasp.stages.pool). The stages are thin
wrappers over ``edgegrasp.stages.online`` and read their settings from the run (recorded when the flow
claims it); each skips
itself when the run directory already holds its output for the same inputs (scenario, settings, code
version), so a rerun of the same scenario redoes only what is missing, with or without a Prefect
server. Parameters are validated before any stage runs. The flow ends with ``summary.parquet`` and a
markdown artifact (key figures, the per-trial table, the run directory).
"""

from __future__ import annotations

from prefect import flow, get_run_logger, task
from prefect.artifacts import create_markdown_artifact
from prefect.cache_policies import NO_CACHE
from prefect.futures import PrefectFuture

from edgegrasp.stages import online
from edgegrasp.stages.pool import DEPENDS, TRIAL_DEPENDS, shared_pool, waits_for
from edgegrasp.stages.run import Run, RunSettings
from edgegrasp.stages.trial import TrialResult, write_summary


@task(cache_policy=NO_CACHE, task_run_name="{stage}")
def stage_task(run_dir: str, stage: str) -> bool:
    """One online stage (edgegrasp.stages.pool.DEPENDS) in the process's stage workers; True when it ran."""
    return shared_pool().stage(run_dir, stage).result()


@task(cache_policy=NO_CACHE, task_run_name="trial-{trial}")
def trial_task(run_dir: str, trial: int) -> TrialResult:
    return shared_pool().trial(run_dir, trial).result()  # type: ignore[no-any-return]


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


def submit_stages(root: str) -> dict[str, PrefectFuture[bool]]:
    """The online stages as tasks submitted together, each waiting for what it reads
    (edgegrasp.stages.pool): the hand-eye capture and the workspace run beside the camera's chain."""
    stages: dict[str, PrefectFuture[bool]] = {}
    for name in DEPENDS:  # in dependency order
        stages[name] = stage_task.submit(root, name, wait_for=[stages[d] for d in waits_for(name)])  # type: ignore[call-overload]
    return stages


def log_stages(stages: dict[str, PrefectFuture[bool]]) -> None:
    """Wait for every stage (raising the first failure) and log whether it ran."""
    log = get_run_logger()
    for name, future in stages.items():
        log.info("%s: %s", name, "done" if future.result() else "reused from the run directory")


def _stages(run: Run, trials: int) -> dict:
    """The stages (submit_stages), then the trials side by side."""
    log = get_run_logger()
    root = str(run.root)
    stages = submit_stages(root)
    after = [stages[d] for d in TRIAL_DEPENDS]
    trial_runs = [trial_task.submit(root, k, wait_for=after) for k in range(trials)]  # type: ignore[call-overload]
    log_stages(stages)
    rows = [f.result() for f in trial_runs]
    run = Run.open(root)
    online.drop_extra_trials(run, trials)
    path = write_summary(run, rows)
    md = online.summary_markdown(run, rows)
    create_markdown_artifact(md, key="grasp-summary", description="Grasp run: error budget and outcomes")
    ok = sum(bool(r.success) for r in rows)
    log.info("grasp success %d/%d; summary %s", ok, len(rows), path)
    return {"run": root, "summary": str(path), "trials": len(rows), "successes": ok}
