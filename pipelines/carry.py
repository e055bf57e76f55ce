"""Prefect flow ``carry``: two-arm carries of the ``large`` suite's handled trays or squeezed boxes
(edgegrasp.stages.carry), one task per trial (plan, execute in PyBullet, measure), after one task
that analyses the dual-arm workspace every carry is gated by. Parameters are validated before any
task runs; the output folder is written as a whole (summary.parquet, carry.mcap, joint curves,
summary.json) and the flow ends with a markdown artifact (one line per trial).
"""

from __future__ import annotations

from dataclasses import asdict, replace

from prefect import flow, get_run_logger, task
from prefect.artifacts import create_markdown_artifact
from prefect.cache_policies import NO_CACHE

from edgegrasp.stages.carry import CARRY_DRAWS, CarrySummary, carry_run, draw_trials, summary_markdown


@task(cache_policy=NO_CACHE, persist_result=False)
def carry_task(out: str, seed: int, trials: int, goal_T: tuple[float, float] | None, kind: str = "tray",
               perceive: bool = False) -> dict:  # fmt: skip
    """The carries into out; the summary (JSON-able)."""
    chosen = draw_trials(seed, trials, kind)
    if goal_T is not None:
        chosen = [replace(t, goal_T=(float(goal_T[0]), float(goal_T[1]), t.start_T[2])) for t in chosen]
    return asdict(carry_run(out, seed, trials, echo=get_run_logger().info, chosen=chosen, perceive=perceive))


@flow(name="carry", persist_result=False)
def carry_flow(seed: int = 0, trials: int = 3, out: str = "recordings/carry", suite: str = "large",
               goal_T: tuple[float, float] | None = None, kind: str = "tray",
               perceive: bool = False) -> dict:  # fmt: skip
    """Carry ``trials`` seeded handled trays (kind "tray") or boxes wider than the stroke, squeezed
    between the hands ("box") with both arms (goal_T: every trial's goal x, y m in T instead;
    perceive: each carry planned from the camera's view of its object); returns the summary."""
    if suite != "large":
        raise ValueError(f"suite: the carry takes the 'large' suite's objects, got {suite!r}")
    if not 1 <= trials <= 1000:
        raise ValueError(f"trials must be within 1 .. 1000, got {trials}")
    if kind not in CARRY_DRAWS:
        raise ValueError(f"kind: seeded carries draw {', '.join(CARRY_DRAWS)}, got {kind!r}")

    summary = carry_task.submit(out, seed, trials, goal_T, kind, perceive).result()  # type: ignore[call-overload]
    md = summary_markdown(out, CarrySummary(**summary))
    create_markdown_artifact(md, key="carry-summary", description="Two-arm carry: every trial")
    return summary  # type: ignore[no-any-return]
