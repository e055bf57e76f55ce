"""Perception against simulation ground truth: many seeded scenes, and a robustness sweep.

Each scene: 0 to 5 objects placed by ``place_objects(seed)`` where the arm can grasp them, rendered in
one PyBullet cell (distortion, supersampling, sensor noise), segmented and located through the
*estimated* intrinsics and X_BC. A true object is found when a detection lies within ``MATCH_M`` of
its centre; errors are the distance of p_BO (m) and the yaw difference modulo the object's symmetry
(a box with distinct sides: pi; a near-square box: pi/2; cylinders: none). Detections matching no
object are false positives.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from edgegrasp import streams
from edgegrasp.atomic import atomic_write_png
from edgegrasp.camera.calibration import CameraIntrinsics
from edgegrasp.perception.pose import locate, yaw_error_rad
from edgegrasp.perception.segment import SegmentConfig, segment, table_model
from edgegrasp.scenario import ObjectSpec, Scenario
from edgegrasp.scenes import grasp_reachable, place_objects

MATCH_M = 0.02


@dataclass(frozen=True)
class Condition:
    """One rendering condition of the sweep: light intensity factor, specular coefficient (None: the
    scenario's), sensor-noise factor (colour and depth)."""

    name: str
    intensity: float = 1.0
    specular: float | None = None
    noise_scale: float = 1.0


NOMINAL = Condition("nominal")
SWEEP = (
    NOMINAL,
    Condition("light x0.3", intensity=0.3),
    Condition("light x0.5", intensity=0.5),
    Condition("light x0.75", intensity=0.75),
    Condition("light x1.5", intensity=1.5),
    Condition("specular", specular=1.0),
    Condition("noise x3", noise_scale=3.0),
)


def scene_objects(scenario: Scenario, seed: int, reachable=None) -> tuple[ObjectSpec, ...]:  # type: ignore[no-untyped-def]
    """The objects of evaluation scene `seed`: 1 to 5 of them (every 10th scene: an empty table)."""
    n = 0 if seed % 10 == 9 else 1 + seed % 5
    return place_objects(scenario.seed, streams.evaluation_scene(seed), n, scenario.table, reachable)


def _scenario_for(base: Scenario, c: Condition) -> Scenario:
    light = replace(base.lighting, intensity=c.intensity)
    if c.specular is not None:
        light = replace(light, specular=c.specular)
    a, b = base.camera.depth_noise_m
    cam = replace(
        base.camera,
        colour_noise_std=base.camera.colour_noise_std * c.noise_scale,
        depth_noise_m=(a * c.noise_scale, b * c.noise_scale),
    )
    return replace(base, lighting=light, camera=cam)


def evaluate(
    scenario: Scenario,
    intr: CameraIntrinsics,
    X_BC: np.ndarray,
    seeds: Sequence[int],
    conditions: Sequence[Condition] = (NOMINAL,),
    cfg: SegmentConfig | None = None,
    progress: Callable[[int, int], None] | None = None,
    X_BC_std: tuple[float, float] | None = None,
) -> tuple[list[dict], list[dict]]:
    """(object rows, scene rows) over every condition x seed. Object rows: condition, seed, object,
    kind, found, flagged, err_m, yaw_err_deg. Scene rows: condition, seed, n_objects, n_detections,
    false_positives, pipeline_ms (segment + locate, the table model estimated once per condition).
    X_BC_std: the camera pose's 1-sigma (locate's), for the detections' position_std_m."""
    from edgegrasp.sim.cell import Cell, add_noise

    reach = grasp_reachable()
    layouts = {s: scene_objects(scenario, s, reach) for s in seeds}
    obj_rows: list[dict] = []
    scene_rows: list[dict] = []
    done, total = 0, len(seeds) * len(conditions)
    with Cell(replace(scenario, objects=())) as cell:
        for c in conditions:
            sc = _scenario_for(scenario, c)
            cell.set_lighting(sc.lighting)
            table = None
            for s in seeds:
                objs = layouts[s]
                cell.set_objects(objs)
                frame = add_noise(cell.render(), sc, streams.EVALUATION_NOISE.rng(scenario.seed, s))
                if table is None:  # the fixed camera learns its table once per condition
                    table = table_model(frame.rgb, frame.depth_m, intr, cfg)
                t0 = time.perf_counter()
                dets = locate(segment(frame.rgb, frame.depth_m, intr, table, cfg), intr, X_BC, cfg=cfg,
                              X_BC_std=X_BC_std)  # fmt: skip
                ms = (time.perf_counter() - t0) * 1e3
                rows, matched = _match(c.name, s, objs, dets, scenario.table.top_z_B_m)
                obj_rows += rows
                scene_rows.append(
                    {
                        "condition": c.name,
                        "seed": s,
                        "n_objects": len(objs),
                        "n_detections": len(dets),
                        "false_positives": len(dets) - matched,
                        "pipeline_ms": ms,
                    }
                )
                done += 1
                if progress:
                    progress(done, total)
    return obj_rows, scene_rows


def evaluate_suite(
    scenario: Scenario,
    intr: CameraIntrinsics,
    X_BC: np.ndarray,
    suite: str,
    seeds: Sequence[int],
    cfg: SegmentConfig | None = None,
    progress: Callable[[int, int], None] | None = None,
    X_BC_std: tuple[float, float] | None = None,
) -> tuple[list[dict], list[dict]]:
    """evaluate()'s rows for the scenes of a suite (edgegrasp.suites: its objects, light and the
    active-stereo sensor; scene k = streams.evaluation_scene(k) of the run's seed), seen by the run's
    camera through the estimated intrinsics and X_BC; the table model is learnt once, from an empty
    table under the suite's base light. Rows as evaluate()'s with condition = the suite's name, plus
    per object ``partly_visible`` (its top face partly outside the image), ``visible_fraction`` (of its
    silhouette, the rest hidden by other objects or the robot: Cell.visible_fractions) and, side by side on the same
    frame, the paper's pipeline as written (perception/baseline.py): per object ``paper_xy_err_m`` (NaN:
    not found within MATCH_M in x, y), per scene its detections, false positives and milliseconds."""
    from edgegrasp.perception.baseline import paper_pipeline
    from edgegrasp.sim.cell import Cell, add_noise
    from edgegrasp.suites import partly_visible, suite_scenario, suite_scene

    base = replace(suite_scenario(suite, scenario.seed), camera=scenario.camera, table=scenario.table)
    obj_rows: list[dict] = []
    scene_rows: list[dict] = []
    with Cell(replace(base, objects=())) as cell:
        empty = add_noise(cell.render(), base, streams.EVALUATION_NOISE.rng(scenario.seed, 10**6))
        table = table_model(empty.rgb, empty.depth_m, intr, cfg)
        for i, s in enumerate(seeds):
            sc = suite_scene(base, streams.evaluation_scene(s))
            cell.set_lighting(sc.lighting)
            cell.set_objects(sc.objects)
            frame = add_noise(cell.render(), sc, streams.EVALUATION_NOISE.rng(scenario.seed, s))
            visible = cell.visible_fractions()
            t0 = time.perf_counter()
            dets = locate(segment(frame.rgb, frame.depth_m, intr, table, cfg), intr, X_BC, cfg=cfg, X_BC_std=X_BC_std)
            ms = (time.perf_counter() - t0) * 1e3
            rows, matched = _match(suite, s, sc.objects, dets, sc.table.top_z_B_m)
            t0 = time.perf_counter()
            paper = [d.xy_B_m for d in paper_pipeline(frame.rgb, intr, table, X_BC)]
            paper_ms = (time.perf_counter() - t0) * 1e3
            paper_errs, paper_matched = _xy_match(sc.objects, paper)
            for r, o, pe in zip(rows, sc.objects, paper_errs, strict=True):
                r["partly_visible"] = partly_visible(sc, o)
                r["visible_fraction"] = visible.get(o.name, 0.0)
                r["paper_xy_err_m"] = pe
            obj_rows += rows
            scene_rows.append({"condition": suite, "seed": s, "n_objects": len(sc.objects), "n_detections": len(dets),
                               "false_positives": len(dets) - matched, "pipeline_ms": ms,
                               "missing_depth_fraction": float(np.isnan(frame.depth_m).mean()),
                               "paper_detections": len(paper), "paper_false_positives": len(paper) - paper_matched,
                               "paper_ms": paper_ms})  # fmt: skip
            if progress:
                progress(i + 1, len(seeds))
    return obj_rows, scene_rows


def _match(
    condition: str, seed: int, objs: Sequence[ObjectSpec], dets: list, top_z_B_m: float
) -> tuple[list[dict], int]:
    """(one row per true object: found within MATCH_M of its centre by a detection not already taken,
    its errors; how many detections were matched)."""
    used: set[int] = set()
    rows = []
    for o in objs:
        p_true = np.array([o.xy_B_m[0], o.xy_B_m[1], top_z_B_m + o.size_m[2] / 2])
        errs = [float(np.linalg.norm(d.p_BO_m - p_true)) for d in dets]
        j = int(np.argmin(errs)) if errs else -1
        found = j >= 0 and errs[j] < MATCH_M and j not in used
        if found:
            used.add(j)
        yaw = yaw_error_rad(o, dets[j].yaw_rad) if found else None
        # a box's or cylinder's horizontal sizes against the truth, longer with longer (m; NaN for a URDF
        # shape, whose detection reports principal-axis extents, not its box)
        prism = found and o.kind != "urdf"
        sides = np.sort(dets[j].size_m[:2])[::-1] - np.sort(o.size_m[:2])[::-1] if prism else None
        rows.append({"condition": condition, "seed": seed, "object": o.name, "kind": o.kind, "found": bool(found),
                     "flagged": bool(found and dets[j].flags), "err_m": errs[j] if found else math.nan,
                     "xy_err_m": float(np.hypot(*(dets[j].p_BO_m[:2] - p_true[:2]))) if found else math.nan,
                     "yaw_err_deg": math.degrees(yaw) if yaw is not None else math.nan,
                     "height_err_m": dets[j].size_m[2] - o.size_m[2] if found else math.nan,
                     "length_err_m": float(sides[0]) if sides is not None else math.nan,
                     "width_err_m": float(sides[1]) if sides is not None else math.nan,
                "route": dets[j].route if found else "",
                "position_std_m": dets[j].position_std_m if found else math.nan})  # fmt: skip
    return rows, len(used)


def summarise(obj_rows: list[dict], scene_rows: list[dict]) -> list[dict]:
    """Per condition: recall, position error median / p95 (mm), yaw error median / p95 (deg), false
    positives, false positives on empty tables, median pipeline ms."""
    out = []
    for name in dict.fromkeys(r["condition"] for r in scene_rows):
        objs = [r for r in obj_rows if r["condition"] == name]
        scenes = [r for r in scene_rows if r["condition"] == name]
        err = np.array([r["err_m"] for r in objs if r["found"]]) * 1000
        yaw = np.array([r["yaw_err_deg"] for r in objs if r["found"] and not math.isnan(r["yaw_err_deg"])])
        out.append(
            {
                "condition": name,
                "scenes": len(scenes),
                "objects": len(objs),
                "recall": float(np.mean([r["found"] for r in objs])) if objs else math.nan,
                "flagged": int(sum(r["flagged"] for r in objs)),
                "pos_err_median_mm": float(np.median(err)) if len(err) else math.nan,
                "pos_err_p95_mm": float(np.percentile(err, 95)) if len(err) else math.nan,
                "pos_err_max_mm": float(err.max()) if len(err) else math.nan,
                "yaw_err_median_deg": float(np.median(yaw)) if len(yaw) else math.nan,
                "yaw_err_p95_deg": float(np.percentile(yaw, 95)) if len(yaw) else math.nan,
                "false_positives": int(sum(r["false_positives"] for r in scenes)),
                "false_positives_empty_table": int(sum(r["false_positives"] for r in scenes if r["n_objects"] == 0)),
                "empty_scenes": int(sum(r["n_objects"] == 0 for r in scenes)),
                "pipeline_median_ms": float(np.median([r["pipeline_ms"] for r in scenes])),
            }
        )
    return out


def run_evaluation(
    run_dir: str,
    out,  # type: ignore[no-untyped-def]
    scenes: int,
    sweep: bool,
    progress: Callable[[int, int], None] | None = None,
    sweep_scenes: int | None = None,
) -> dict:
    """evaluate() through a calibrated run's intrinsics and X_BC: `scenes` nominal scenes and, with
    sweep, `sweep_scenes` (default: scenes) per robustness condition; writes out/: report.json (summary
    per condition and the targets), objects.parquet, scenes.parquet, sweep.png. Returns the report."""
    import json
    from pathlib import Path

    from edgegrasp.atomic import atomic_write_text
    from edgegrasp.recording import tables
    from edgegrasp.safety import check_output, output_folder
    from edgegrasp.stages.run import Run

    run = Run.open(run_dir)
    check_output(out, "eval-perception", [run.root])
    handeye = run.handeye()
    scenario, intr, X_BC = run.scenario(), run.intrinsics(), handeye.X_BC
    t0 = time.perf_counter()
    objs, scene_rows = evaluate(scenario, intr, X_BC, range(scenes), (NOMINAL,), progress=progress,
                                X_BC_std=handeye.X_BC_std)  # fmt: skip
    if sweep:
        more = evaluate(scenario, intr, X_BC, range(sweep_scenes or scenes), SWEEP[1:], progress=progress,
                        X_BC_std=handeye.X_BC_std)  # fmt: skip
        objs, scene_rows = objs + more[0], scene_rows + more[1]
    summary = summarise(objs, scene_rows)
    report = {
        "scenes_nominal": scenes,
        "scenes_per_sweep_condition": (sweep_scenes or scenes) if sweep else 0,
        "calibrated_run": str(run_dir),
        "match_radius_m": MATCH_M,
        "targets": {
            "pos_err_median_mm": 2.0,
            "pos_err_p95_mm": 5.0,
            "yaw_err_median_deg": 1.0,
            "recall": 0.99,
            "recall_light_x0.3": 0.95,
        },
        "summary": summary,
        "wall_s": time.perf_counter() - t0,
    }
    units = {"err_m": "m", "yaw_err_deg": "deg", "height_err_m": "m", "length_err_m": "m", "width_err_m": "m"}
    with output_folder(Path(out), "eval-perception", [run.root]) as tmp:
        tables.write(tmp / "objects.parquet", tables.table({k: [r[k] for r in objs] for k in objs[0]}, units))
        tables.write(
            tmp / "scenes.parquet",
            tables.table({k: [r[k] for r in scene_rows] for k in scene_rows[0]}, {"pipeline_ms": "ms"}),
        )
        plot_sweep(summary, tmp / "sweep.png")
        atomic_write_text(tmp / "report.json", json.dumps(report, indent=2) + "\n")
    return report


def plot_sweep(summary: list[dict], path) -> None:  # type: ignore[no-untyped-def]
    """Recall and position error (median, p95) per condition: a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [s["condition"] for s in summary]
    x = np.arange(len(names))
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    a1.bar(x, [100 * s["recall"] for s in summary], color="tab:blue")
    a1.axhline(95, color="k", ls="--", lw=0.8)
    a1.set_ylim(0, 101)
    a1.set_ylabel("recall (%)")
    a2.plot(x, [s["pos_err_median_mm"] for s in summary], "o-", label="median")
    a2.plot(x, [s["pos_err_p95_mm"] for s in summary], "s--", label="95th percentile")
    a2.set_ylabel("position error in B (mm)")
    a2.legend()
    for a in (a1, a2):
        a.set_xticks(x, names, rotation=30, ha="right")
        a.grid(alpha=0.3)
    fig.suptitle("perception robustness (simulation, estimated calibration)")
    fig.tight_layout()
    atomic_write_png(path, fig)


LIGHT_LEVELS = (0.05, 0.1, 0.2, 0.3, 0.5, 1.0, 1.5, 2.0)
GLOSS_LEVELS = (0.0, 0.25, 0.5, 0.75, 1.0)


def _xy_match(objs: Sequence[ObjectSpec], xys: list[np.ndarray]) -> tuple[list[float], int]:
    """(per true object the x, y error of the nearest unused detection within MATCH_M, NaN when none;
    how many detections were matched): greedy, objects in order."""
    used: set[int] = set()
    errs = []
    for o in objs:
        d = [float(np.hypot(*(xy - np.array(o.xy_B_m)))) if j not in used else math.inf for j, xy in enumerate(xys)]
        j = int(np.argmin(d)) if d else -1
        if j >= 0 and d[j] < MATCH_M:
            used.add(j)
            errs.append(d[j])
        else:
            errs.append(math.nan)
    return errs, len(used)


def robustness(
    scenario: Scenario,
    intr: CameraIntrinsics,
    X_BC: np.ndarray,
    seeds: Sequence[int],
    lights: Sequence[float] = LIGHT_LEVELS,
    glosses: Sequence[float] = GLOSS_LEVELS,
    progress: Callable[[int, int], None] | None = None,
) -> list[dict]:
    """Ours against the paper's pipeline as written (perception/baseline.py) on the same frames: the
    easy suite's placements seen by the active-stereo sensor, under light x ``lights`` (matte objects)
    and, at light x1, every object's gloss set to each of ``glosses``. The fixed camera learns its
    table once, from the empty table under light x1 (the light changes after set-up, as in a cell).
    One row per (sweep, level, pipeline): recall and precision by x, y within MATCH_M of the truth,
    the x, y error median / p95 (mm; the paper's route gives a position on the table plane only)."""
    from edgegrasp.perception.baseline import paper_pipeline
    from edgegrasp.sim.cell import Cell, add_noise
    from edgegrasp.suites import suite_scenario, suite_scene

    base = replace(suite_scenario("easy", scenario.seed), camera=scenario.camera, table=scenario.table)
    conditions = [("light", v) for v in lights] + [("gloss", v) for v in glosses]
    rows = []
    with Cell(replace(base, objects=())) as cell:
        empty = add_noise(cell.render(), base, streams.EVALUATION_NOISE.rng(scenario.seed, 10**6))
        table = table_model(empty.rgb, empty.depth_m, intr)
        for ci, (sweep, level) in enumerate(conditions):
            light = replace(base.lighting, intensity=level if sweep == "light" else 1.0)
            errs_of: dict[str, list[float]] = {"ours": [], "paper": []}
            dets_of, matched_of = {"ours": 0, "paper": 0}, {"ours": 0, "paper": 0}
            for s in seeds:
                sc = replace(suite_scene(base, streams.evaluation_scene(s)), lighting=light)
                if sweep == "gloss":
                    sc = replace(sc, objects=tuple(replace(o, gloss=level) for o in sc.objects))
                cell.set_lighting(sc.lighting)
                cell.set_objects(sc.objects)
                frame = add_noise(cell.render(), sc, streams.EVALUATION_NOISE.rng(scenario.seed, s))
                ours = [d.p_BO_m[:2] for d in locate(segment(frame.rgb, frame.depth_m, intr, table), intr, X_BC)]
                paper = [d.xy_B_m for d in paper_pipeline(frame.rgb, intr, table, X_BC)]
                for name, xys in (("ours", ours), ("paper", paper)):
                    errs, matched = _xy_match(sc.objects, xys)
                    errs_of[name] += errs
                    dets_of[name] += len(xys)
                    matched_of[name] += matched
            for name, errs in errs_of.items():
                e = np.array(errs)
                ok = e[np.isfinite(e)] * 1e3
                rows.append({"sweep": sweep, "level": level, "pipeline": name, "objects": len(e),
                             "recall": float(np.isfinite(e).mean()) if len(e) else math.nan,
                             "precision": matched_of[name] / dets_of[name] if dets_of[name] else math.nan,
                             "xy_err_median_mm": float(np.median(ok)) if len(ok) else math.nan,
                             "xy_err_p95_mm": float(np.percentile(ok, 95)) if len(ok) else math.nan})  # fmt: skip
            if progress:
                progress(ci + 1, len(conditions))
    return rows


def plot_robustness(rows: list[dict], path) -> None:  # type: ignore[no-untyped-def]
    """Recall and x, y error against light level and gloss, ours beside the paper's pipeline: a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    for col, sweep in enumerate(("light", "gloss")):
        for name, style in (("ours", "o-"), ("paper", "s--")):
            r = [x for x in rows if x["sweep"] == sweep and x["pipeline"] == name]
            lv = [x["level"] for x in r]
            axes[0, col].plot(lv, [100 * x["recall"] for x in r], style, label=name)
            axes[1, col].plot(lv, [x["xy_err_median_mm"] for x in r], style, label=f"{name} median")
        if sweep == "light":
            for a in axes[:, col]:
                a.set_xscale("log")
        axes[0, col].set_ylim(0, 101)
        axes[0, col].set_ylabel("recall (%)")
        axes[1, col].set_ylabel("x, y error in B (mm)")
        axes[1, col].set_xlabel("light level (x nominal)" if sweep == "light" else "object gloss")
        for a in axes[:, col]:
            a.grid(alpha=0.3)
            a.legend()
    fig.suptitle("robustness: ours (depth + colour) against the paper's colour-only pipeline, same frames")
    fig.tight_layout()
    atomic_write_png(path, fig)
