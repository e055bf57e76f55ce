"""The online pipeline's stage runner, into one run directory: capture -> calibrate -> table ->
hand-eye -> workspace -> per trial (edgegrasp.stages.trial): place objects, perceive, plan, execute.

Every stage reads its settings from the run's recorded settings (meta/info.json "settings", written
when the run is claimed: ``Run.settings()``), so the recording says what it was made with and a
replay starts from the same. Each stage is skipped when the run already holds it with the same
inputs key (scenario, its settings, code version) and intact files, so a rerun of the same scenario
redoes only what is missing. A trial (``trials/trial_NNN/``) places ``objects_per_trial`` objects
(streams.PLACEMENT, scene 1 + trial); its TrialResult goes to ``summary.parquet``.
"""

from __future__ import annotations

import hashlib
import json
import math
import shutil
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, replace
from pathlib import Path

from edgegrasp import __version__, streams
from edgegrasp.atomic import atomic_write_text, output_dir
from edgegrasp.scenario import Scenario
from edgegrasp.scenes import grasp_reachable, place_objects
from edgegrasp.stages.run import OnlineConfig, Run, RunSettings
from edgegrasp.stages.trial import TrialResult, execute_trial, with_truth, write_summary

__all__ = ["OnlineConfig", "run_online", "write_summary"]


def _key(*parts: object) -> str:
    return hashlib.sha256(json.dumps([__version__, *parts], sort_keys=True, default=str).encode()).hexdigest()[:16]


def stage_key(run: Run, stage: str) -> str:
    """The inputs key of an online stage (edgegrasp.stages.pool.DEPENDS): what its output depends on
    (the scenario, its settings, the files of the stages it reads, the code version). A stage whose
    recorded key and files match is current and is skipped."""
    info = run.refresh().info["stages"]
    if stage in ("capture", "handeye_capture"):
        return _key(stage, run.scenario().to_json_dict())
    if stage == "calibrate":
        return _key("calibrate", info["capture"], asdict(run.settings().calibrate))
    if stage == "table":
        return _key("table", info["capture"], info["calibrate"], asdict(run.settings().perceive))
    if stage == "handeye":
        return _key("handeye", info["handeye_capture"], info["calibrate"], asdict(handeye_config(run)))
    if stage == "workspace":
        return _key("workspace", run.settings().online.workspace_samples)
    raise ValueError(f"unknown stage {stage!r}")


def trial_key(run: Run, trial: int) -> str:
    """A trial's inputs key (how many trials the run has does not change one of them)."""
    settings = run.settings()
    online = replace(settings.online, trials=0)
    stages = run.info["stages"]
    return _key(f"trial_{trial:03d}", asdict(online), asdict(settings.plan), asdict(settings.perceive),
                asdict(settings.execute), stages.get("handeye"), stages.get("table"))  # fmt: skip


def is_current(run: Run, stage: str) -> bool:
    """Whether an online stage's output is in the run for today's inputs (it would be skipped); False
    while a stage it reads has not run."""
    try:
        return run.is_done(stage, stage_key(run, stage))
    except KeyError:  # a stage it reads is not registered yet
        return False


def same_scenario(run: Run, scenario: Scenario) -> bool:
    return json.dumps(run.info["scenario"], sort_keys=True) == json.dumps(scenario.to_json_dict(), sort_keys=True)


def first_difference(a: object, b: object, path: str = "") -> str:
    """Where two JSON values first differ: 'camera.renderer: "supersampled" there, "composite" here'
    ("" when equal), so a refusal says what changed (an upgrade's new field, another seed, ...)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            where = f"{path}.{k}" if path else str(k)
            if k not in a or k not in b:
                return f"{where}: {'present' if k in a else 'missing'} there, {'present' if k in b else 'missing'} here"
            if found := first_difference(a[k], b[k], where):
                return found
        return ""
    if isinstance(a, list | tuple) and isinstance(b, list | tuple) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            if found := first_difference(x, y, f"{path}[{i}]"):
                return found
        return ""
    if a == b:
        return ""
    short = [v if len(v) <= 40 else v[:37] + "..." for v in (json.dumps(a), json.dumps(b))]
    return f"{path or 'value'}: {short[0]} there, {short[1]} here"


@contextmanager
def claim_run(out: str | Path, scenario: Scenario, settings: RunSettings | None = None, force: bool = False,
              echo=print) -> Iterator[Run]:  # type: ignore[no-untyped-def]  # fmt: skip
    """The run directory for this scenario, held by this process for the block (edgegrasp.safety),
    with these settings recorded (default: the defaults): a new or empty folder, or a run of the same
    scenario (reused). A run of another scenario is refused, or with ``force`` moved aside to
    ``<out>.replaced-<time>`` (never deleted); anything else (a file, a user's folder, a replay) is
    refused and left untouched."""
    from edgegrasp.safety import OutputRefused, claim_output, move_aside, write_marker

    with claim_output(out, "run"):
        run: Run | None = None
        problem = ""
        if (Path(out) / "meta" / "info.json").exists():
            try:
                run = Run.open(out)
            except ValueError as exc:
                problem = f"holds a run that cannot be read ({exc})"
            if run is not None and not same_scenario(run, scenario):
                there, here = run.info["scenario"], scenario.to_json_dict()
                seeds = there.get("seed"), here.get("seed")
                diff = (
                    f"seed {seeds[0]} there, seed {seeds[1]} here"
                    if seeds[0] != seeds[1]
                    else first_difference(there, here)
                )
                problem = f"holds a run of another scenario ({diff})"
                run = None
        if problem and not force:
            raise OutputRefused(f"--out {out} {problem}; use another --out, or --force to move that run aside")
        if problem:
            echo(f"moved the run aside to {move_aside(out)} (it {problem})")
        if run is None:
            run = Run.create(out, scenario.to_json_dict(), (settings or RunSettings()).to_json_dict())
            write_marker(run.root, "run")
        else:
            run.set_settings((settings or RunSettings()).to_json_dict())
        yield run


def drop_extra_trials(run: Run, trials: int) -> list[str]:
    """Remove the run's trials numbered ``trials`` and above (left by an earlier run of the same
    scenario with more trials: seeded, so a run asking for them again makes the same bytes), so the
    run holds exactly the trials it reports and a replay replays; returns their names."""
    dropped = []
    for folder in sorted(run.path("trials").glob("trial_*")):
        suffix = folder.name.removeprefix("trial_")
        if folder.is_dir() and suffix.isdigit() and int(suffix) >= trials:
            shutil.rmtree(folder)
            run.unregister(folder.name)
            dropped.append(folder.name)
    return dropped


def _once(run: Run, stage: str, body: Callable[[], object]) -> bool:
    """Run a stage's body unless the run holds its output for today's inputs (stage_key), then record
    the key; True when it ran."""
    key = stage_key(run, stage)
    if run.is_done(stage, key):
        return False
    body()
    run.mark(stage, key)
    return True


def stage_capture(run: Run, render_workers: int | None = None) -> bool:
    """Calibration views and one scene frame; True when it ran (False: skipped, already done).
    render_workers: rendering processes (None: sim/views.py's choice; the file is the same for any)."""
    from edgegrasp.sim.capture import capture

    return _once(run, "capture", lambda: capture(run.scenario(), run, scene_frames=1, workers=render_workers))


def stage_calibrate(run: Run) -> bool:
    from edgegrasp.stages.calibrate import calibrate_run

    return _once(run, "calibrate", lambda: calibrate_run(run.root, run.settings().calibrate))


def handeye_config(run: Run):  # type: ignore[no-untyped-def]
    """The run's hand-eye settings; intrinsics_std () means: the calibration's own std_intrinsics."""
    cfg = run.settings().handeye
    return cfg if cfg.intrinsics_std else replace(cfg, intrinsics_std=run.intrinsics().pinhole_std())


def stage_handeye_capture(run: Run, render_workers: int | None = None) -> bool:
    """The hand-eye views (needs only the scenario); True when it ran. render_workers: as stage_capture."""
    from edgegrasp.sim.handeye_capture import capture_handeye

    return _once(run, "handeye_capture", lambda: capture_handeye(run.scenario(), run, workers=render_workers))


def stage_handeye_solve(run: Run) -> bool:
    """X_BC from the hand-eye views and the calibrated intrinsics; True when it ran."""
    from edgegrasp.stages.handeye import handeye_run

    return _once(run, "handeye", lambda: handeye_run(str(run.root), handeye_config(run)))


def stage_table(run: Run) -> bool:
    """The fixed camera's table model, estimated once from the capture's scene frame (table/table.json)
    with the run's perception settings (a replay's ``perceive.*`` settings included)."""
    from edgegrasp.perception.segment import table_model
    from edgegrasp.stages.perceive import scene_frames

    seg_cfg = run.settings().perceive
    key = stage_key(run, "table")
    if run.is_done("table", key):
        return False
    intr = run.intrinsics()
    frames = scene_frames(run)
    if not frames:
        raise ValueError(f"{run.path('capture.mcap')}: no scene frame to model the table from (a recording cut short?)")
    _, rgb, depth, _ = frames[0]
    path = atomic_write_text(
        run.path("table/table.json"), json.dumps(table_model(rgb, depth, intr, seg_cfg).to_json_dict()) + "\n"
    )
    run.register("table", [path], key)
    return True


def stage_workspace(run: Run) -> bool:
    """The dual-arm TCP workspace (voxels for the planner's gate) into run/workspace/."""
    from edgegrasp.workspace.run import run_workspace
    from edgegrasp.workspace.sampling import WorkspaceConfig
    from edgegrasp.workspace.store import ChunkStore, default_store_dir

    samples = run.settings().online.workspace_samples
    key = stage_key(run, "workspace")
    if run.is_done("workspace", key):
        return False
    cfg = WorkspaceConfig(samples=samples, seed=0, point="tcp")
    out = run.path("workspace")
    run_workspace("dual", cfg, out, ChunkStore(default_store_dir()), workers=1, plots=False)
    run.register("workspace", sorted(p for p in out.rglob("*") if p.is_file()), key)
    return True


def trial_scenario(sc: Scenario, trial: int, n_objects: int) -> Scenario:
    """The run's scenario with trial k's scene: its suite's (edgegrasp.suites: objects, for some suites
    light), or n objects placed where the arm can grasp them (scenes.place_objects)."""
    scene = streams.trial_scene(trial)
    if sc.suite:
        from edgegrasp.suites import suite_scene

        return suite_scene(sc, scene, n_objects)
    return replace(sc, objects=place_objects(sc.seed, scene, n_objects, sc.table, grasp_reachable()))


def run_trial(run: Run, trial: int) -> TrialResult:
    """One seeded trial with the run's settings; its result (also trials/trial_NNN/result.json)."""
    folder = run.path(f"trials/trial_{trial:03d}")
    stage = f"trial_{trial:03d}"
    settings = run.settings()
    online = replace(settings.online, trials=0)
    key = trial_key(run, trial)
    if run.is_done(stage, key):
        return TrialResult.from_row(json.loads((folder / "result.json").read_text()))
    t_trial = time.perf_counter()
    sc = trial_scenario(run.scenario(), trial, online.objects_per_trial)
    r = with_truth(TrialResult(trial=trial, seed=sc.seed, n_objects=len(sc.objects)), run.truth_errors())
    with output_dir(folder) as tmp:
        r = execute_trial(run, sc, settings, tmp, r)
        r = replace(r, trial_s=time.perf_counter() - t_trial)
        atomic_write_text(tmp / "result.json", json.dumps(r.to_row(), indent=2) + "\n")
    run.register(stage, sorted(p for p in folder.rglob("*") if p.is_file()), key)
    return r


def _fmt(x: float | None, spec: str) -> str:
    """x formatted, or a dash where there is no number (a cylinder's yaw, a trial that stopped early)."""
    return "-" if x is None or not math.isfinite(x) else format(x, spec)


def _f2(x: float | None) -> str:
    return _fmt(x, ".2f")


def summary_markdown(run: Run, results: list[TrialResult]) -> str:
    """The key figures and the table, for a Prefect artifact and the terminal."""
    n = len(results)
    ok = sum(bool(r.success) for r in results)
    lines = [f"# edgegrasp run `{run.root}`", "", f"grasp success: **{ok}/{n}**", ""]
    if results:
        r0 = results[0]
        fx = _fmt(None if r0.intrinsics_fx_rel is None else 100 * r0.intrinsics_fx_rel, "+.3f")
        cx = _fmt(r0.intrinsics_cx_px, "+.2f")
        lines += [
            f"camera fx error {fx} %, cx {cx} px; "
            f"hand-eye X_BC {_fmt(r0.handeye_rot_deg, '.3f')} deg / {_f2(r0.handeye_trans_mm)} mm", "",
            "| trial | target | pos err (mm) | yaw err (deg) | success | failure | perceive (ms) | plan (ms) |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |",
        ]  # fmt: skip
        for r in results:
            fail = f"{r.failure_stage}: {r.reason}" if r.failure_stage else ""
            lines.append(
                f"| {r.trial} | {r.target} | {_f2(r.pos_err_mm)} | {_f2(r.yaw_err_deg)} | "
                f"{'yes' if r.success else 'no'} | {fail} | {_f2(r.perceive_ms)} | {_f2(r.plan_ms)} |"
            )
    lines += ["", f"run directory: `{run.root}`"]
    return "\n".join(lines) + "\n"


def scenario_for(seed: int, cfg: OnlineConfig, scenario_file: str | Path | None = None,
                 suite: str | None = None) -> Scenario:  # fmt: skip
    """The run's scenario: a validated file, a suite's (edgegrasp.suites) or the default cell for the seed."""
    from edgegrasp.scenario import check_memory, load_scenario
    from edgegrasp.scenes import default_scenario
    from edgegrasp.suites import suite_scenario

    if scenario_file is not None and suite:
        raise ValueError("--suite and --scenario: give one (a scenario file can name its suite itself)")
    if scenario_file is not None:
        sc = load_scenario(scenario_file)
    elif suite:
        sc = suite_scenario(suite, seed, cfg.objects_per_trial)
    else:
        sc = default_scenario(seed, cfg.objects_per_trial)
    check_memory(sc.validate())  # before any stage: a run that cannot fit is refused, not started
    return sc


def run_online(
    out: str | Path,
    seed: int,
    cfg: OnlineConfig,
    echo=print,  # type: ignore[no-untyped-def]
    scenario_file: str | Path | None = None,
    force: bool = False,
    settings: RunSettings | None = None,
    suite: str | None = None,
) -> tuple[Run, list[TrialResult]]:
    """The whole pipeline without Prefect (the CLI and `make demo`), holding the run directory (see
    claim_run) throughout; ``settings`` (default: the defaults) with ``cfg`` as its online part."""
    sc = scenario_for(seed, cfg, scenario_file, suite)
    echo(f"memory estimate: {sc.memory_estimate_bytes() / 1e6:.0f} MB")
    settings = replace(settings or RunSettings(), online=cfg)
    with claim_run(out, sc, settings, force, echo) as run:
        return _run_stages(run, cfg, echo)


def _run_stages(run: Run, cfg: OnlineConfig, echo) -> tuple[Run, list[TrialResult]]:  # type: ignore[no-untyped-def]
    from edgegrasp.stages.pool import run_graph, shared_pool

    t0 = time.perf_counter()

    def said(name: str, ran: bool) -> None:
        echo(f"{name}: {'done' if ran else 'reused'} (at {time.perf_counter() - t0:.1f} s)")

    results = run_graph(shared_pool(), str(run.root), range(cfg.trials), said)
    for r in results:
        echo(f"trial {r.trial}: {'success' if r.success else 'FAILED ' + r.failure_stage + ': ' + r.reason}")
    drop_extra_trials(run, cfg.trials)
    write_summary(run, results)
    atomic_write_text(run.path("summary.md"), summary_markdown(run, results))
    return run, results
