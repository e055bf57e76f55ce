"""`make bench`: speed and accuracy figures, each beside its baseline in the same run, as JSON.

    python benchmarks/run.py --out benchmarks/results [--only ik_tracik,fk_vectorised] [--quick]

Each benchmark writes ``<out>/<name>.json`` (atomically) with the machine, package versions, the git
commit and its figures. Times are medians over repeats; compare ratios, not absolute numbers, across
machines (these are noisy, 2-core machines).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path

import numpy as np

from edgegrasp.arm.ik import IkConfig, solve_ik
from edgegrasp.arm.kinematics import wrist_centres
from edgegrasp.arm.model import ArmModel
from edgegrasp.arm.spec import default_arm
from edgegrasp.atomic import atomic_write_text


def _nan_for_none(row: dict) -> dict:
    """A TrialResult row with its not-reached numbers (None) as NaN, for numpy's nan-aware statistics."""
    return {k: math.nan if v is None and k not in ("success", "source_success") else v for k, v in row.items()}


def _environment() -> dict[str, object]:
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=False
        ).stdout.strip()
    except OSError:
        commit = ""
    versions = {}
    for pkg in ("numpy", "pin", "pybullet", "opencv-python-headless", "prefect", "pyarrow", "mcap"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    return {
        "timestamp_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "git_commit": commit,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "packages": versions,
    }


def bench_ik_tracik(quick: bool) -> dict[str, object]:
    """TRAC-IK's protocol: random reachable poses (FK of random q in limits), a random seed
    configuration, success = pose error < 1e-5 within a 5 ms budget. Closed form + DLS ("auto")
    beside DLS alone ("dls", the generic solver, our baseline) on the same poses and seeds."""
    n = 1000 if quick else 10_000
    arm = ArmModel(default_arm("right"))
    rng = np.random.default_rng(2024)
    targets = [arm.fk(q) for q in rng.uniform(arm.lower_rad, arm.upper_rad, (n, 6))]
    seeds = rng.uniform(arm.lower_rad, arm.upper_rad, (n, 6))
    budget_ms = 5.0
    out: dict[str, object] = {"poses": n, "budget_ms": budget_ms, "success_tol": 1e-5, "warmup_solves": 50}
    for method in ("auto", "dls"):
        cfg = IkConfig(method=method, timeout_ms=budget_ms)  # type: ignore[arg-type]
        for q in np.random.default_rng(1).uniform(arm.lower_rad, arm.upper_rad, (50, 6)):  # warm caches
            solve_ik(arm, arm.fk(q), None, cfg)
        times = np.empty(n)
        ok = np.zeros(n, dtype=bool)
        converged = np.zeros(n, dtype=bool)
        errors = np.empty(n)
        for i in range(n):
            t0 = time.perf_counter()
            res = solve_ik(arm, targets[i], seeds[i], cfg, np.random.default_rng([2024, i]))
            times[i] = (time.perf_counter() - t0) * 1e3
            converged[i] = res.success
            ok[i] = res.success and times[i] <= budget_ms
            errors[i] = res.error
        out[method] = {
            "success_rate": float(ok.mean()),
            "failures": int((~ok).sum()),
            # solved, but the wall clock exceeded the budget (scheduler noise on a shared machine)
            "failures_converged_over_budget": int((converged & ~ok).sum()),
            "median_ms": float(np.median(times)),
            "p95_ms": float(np.percentile(times, 95)),
            "mean_ms": float(times.mean()),
            "median_error": float(np.median(errors[ok])) if ok.any() else None,
        }
        print(
            f"  ik {method:>4}: {100 * ok.mean():.2f} % solved, "
            f"median {np.median(times):.3f} ms, p95 {np.percentile(times, 95):.3f} ms"
        )
    auto, dls = out["auto"], out["dls"]
    out["speedup_median_auto_vs_dls"] = dls["median_ms"] / auto["median_ms"]  # type: ignore[index]
    out["targets"] = {"success_rate_min": 0.999, "median_ms_max": 0.3}
    out["meets_targets"] = bool(auto["success_rate"] >= 0.999 and auto["median_ms"] <= 0.3)  # type: ignore[index]
    return out


def bench_fk_vectorised(quick: bool) -> dict[str, object]:
    """Wrist centres of 1,000,000 configurations: vectorised PoE (float64 and float32) vs a
    per-configuration Pinocchio loop (forwardKinematics + updateFramePlacement), in one run."""
    n = 100_000 if quick else 1_000_000
    repeats = 3
    spec = default_arm("right")
    arm = ArmModel(spec)
    Q = np.random.default_rng(7).uniform(spec.lower_rad, spec.upper_rad, (n, 6))

    def timed(fn: Callable[[], np.ndarray]) -> tuple[float, np.ndarray]:
        ts, result = [], None
        for _ in range(repeats):
            t0 = time.perf_counter()
            result = fn()
            ts.append(time.perf_counter() - t0)
        assert result is not None
        return float(np.median(ts)), result

    import pinocchio as pin

    def pin_loop() -> np.ndarray:
        out = np.empty((n, 3))
        model, data, fid = arm.model, arm.data, arm.wrist_frame
        for i in range(n):
            pin.forwardKinematics(model, data, Q[i])
            out[i] = pin.updateFramePlacement(model, data, fid).translation
        return out

    t_loop, P_loop = timed(pin_loop)
    t64, P64 = timed(lambda: wrist_centres(spec, Q))
    Q32 = Q.astype(np.float32)
    t32, P32 = timed(lambda: wrist_centres(spec, Q32))
    res = {
        "configurations": n,
        "repeats": repeats,
        "pinocchio_loop_s": t_loop,
        "pinocchio_loop_us_per_config": t_loop / n * 1e6,
        "vectorised_f64_s": t64,
        "vectorised_f32_s": t32,
        "speedup_f64": t_loop / t64,
        "speedup_f32": t_loop / t32,
        "max_diff_f64_vs_pinocchio_m": float(np.abs(P64 - P_loop).max()),
        "max_diff_f32_vs_pinocchio_m": float(np.abs(P32 - P_loop).max()),
    }
    print(
        f"  fk: pinocchio loop {t_loop:.2f} s ({res['pinocchio_loop_us_per_config']:.2f} us/config), "
        f"vectorised f64 {t64:.3f} s (x{res['speedup_f64']:.1f}), f32 {t32:.3f} s (x{res['speedup_f32']:.1f})"
    )
    return res


def bench_workspace(quick: bool) -> dict[str, object]:
    """The paper's Monte Carlo at 12,000,000 samples: FK + boundary extraction + pseudo-point removal +
    fits, in a fresh process (3 repeats, medians; peak RSS), beside a per-configuration Pinocchio loop
    doing FK alone on the same N; accuracy against arm.md's analytic shell and sphere."""
    n = 2_000_000 if quick else 12_000_000
    here = Path(__file__).resolve().parent
    env = dict(os.environ, PYTHONPATH=str(here.parent))
    runs = []
    for _ in range(3):
        res = subprocess.run(
            [sys.executable, str(here / "workspace_once.py"), str(n), "2"],
            capture_output=True,
            text=True,
            env=env,
            check=True,
        )
        runs.append(json.loads(res.stdout))
    med = {
        k: float(np.median([r[k] for r in runs])) for k in ("fk_and_extraction_s", "target_pipeline_s", "peak_rss_mb")
    }
    for k in ("merge_s", "boundary_and_pseudo_s", "fits_and_areas_s", "checks_s"):
        med[k] = float(np.median([r[k] for r in runs]))
    med["target_pipeline_min_s"] = float(min(r["target_pipeline_s"] for r in runs))
    med["target_pipeline_max_s"] = float(max(r["target_pipeline_s"] for r in runs))

    import pinocchio as pin

    spec = default_arm("right")
    arm = ArmModel(spec)
    rng = np.random.default_rng(0)
    model, data, fid = arm.model, arm.data, arm.wrist_frame
    t0 = time.perf_counter()
    done = 0
    while done < n:  # same N, generated in blocks so the baseline is not memory bound
        q = rng.uniform(spec.lower_rad, spec.upper_rad, (min(1_000_000, n - done), 6))
        for qi in q:
            pin.forwardKinematics(model, data, qi)
            pin.updateFramePlacement(model, data, fid)
        done += len(q)
    t_loop = time.perf_counter() - t0

    res: dict[str, object] = {
        "samples": n,
        "repeats": len(runs),
        "median": med,
        "runs": runs,
        "pinocchio_fk_loop_s": t_loop,
        "speedup_vs_pinocchio_loop": t_loop / med["target_pipeline_s"],
        "accuracy": runs[0]["checks"],
        "targets": {"pipeline_s_max": 1.5, "speedup_min": 10.0, "peak_rss_mb_max": 1536, "outer_to_sphere_mm_max": 2.0},
    }
    res["meets_targets"] = bool(
        med["target_pipeline_s"] <= 1.5
        and t_loop / med["target_pipeline_s"] >= 10
        and med["peak_rss_mb"] <= 1536
        and runs[0]["checks"]["inside_shell"]
        and runs[0]["checks"]["outer_distance_to_sphere_mm"]["max"] <= 2.0
    )
    print(
        f"  workspace {n:,}: pipeline {med['target_pipeline_s']:.2f} s (median of 5, range "
        f"{med['target_pipeline_min_s']:.2f}-{med['target_pipeline_max_s']:.2f}; FK+extraction "
        f"{med['fk_and_extraction_s']:.2f} s), pinocchio FK loop {t_loop:.1f} s "
        f"(x{t_loop / med['target_pipeline_s']:.1f}), "
        f"peak {med['peak_rss_mb']:.0f} MB (the Prefect flow's figures: benchmark prefect_overhead)"
    )
    return res


def _child_peak(cmd: list[str], env: dict[str, str]) -> tuple[float, float, str]:
    """(wall s, peak RSS MB, stdout) of one command in a fresh process (its own rusage, via wait4)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    assert proc.stdout is not None
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(f"{cmd[:4]} exited with {proc.returncode}")
    return time.perf_counter() - t0, usage.ru_maxrss / 1024, out


def bench_workspace_memory(quick: bool) -> dict[str, object]:
    """Peak memory of `edgegrasp workspace` (the CLI, a fresh process, its chunk cache in a temporary
    folder) at 12 M, 120 M and 1.2 B samples (the last not with --quick): the chunks merge as they
    arrive, so memory must stay flat in N. Beside it in the same run, the list-of-chunks reduction
    this replaced (every chunk held until the merge), at 12 M and 120 M."""
    import tempfile

    sizes = [12_000_000, 120_000_000] + ([] if quick else [1_200_000_000])
    here = Path(__file__).resolve().parent
    env = dict(os.environ, PYTHONPATH=str(here.parent))
    old = (
        "import sys\n"
        "from edgegrasp.arm.spec import default_arm\n"
        "from edgegrasp.workspace.analysis import analyse, run_chunks\n"
        "from edgegrasp.workspace.sampling import WorkspaceConfig\n"
        "cfg = WorkspaceConfig(samples=int(sys.argv[1]))\n"
        "chunks, _ = run_chunks(default_arm('right'), cfg, None, workers=2)\n"
        "analyse(default_arm('right'), cfg, chunks)\n"
    )
    rows = []
    for n in sizes:
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [sys.executable, "-m", "edgegrasp.cli", "workspace", "--samples", str(n), "--seed", "0",
                   "--no-reach", "--no-plots", "--cache", f"{tmp}/cache", "--out", f"{tmp}/out"]  # fmt: skip
            wall, peak, out = _child_peak(cmd, env)
            report = json.loads(out)
            row = {"samples": n, "cli_wall_s": wall, "cli_peak_rss_mb": peak,
                   "chunks": report["right"]["chunks_computed"], "volume_m3": report["right"]["volume_m3"]}  # fmt: skip
        if n <= 120_000_000:
            wall_old, peak_old, _ = _child_peak([sys.executable, "-c", old, str(n)], env)
            row |= {"list_of_chunks_wall_s": wall_old, "list_of_chunks_peak_rss_mb": peak_old}
        rows.append(row)
        extra = (
            f", list of chunks {row['list_of_chunks_peak_rss_mb']:.0f} MB"
            if "list_of_chunks_peak_rss_mb" in row
            else ""
        )
        print(f"  workspace --samples {n:,}: {wall:.1f} s, peak {peak:.0f} MB{extra}")
    peaks = [r["cli_peak_rss_mb"] for r in rows]
    return {
        "runs": rows,
        "peak_growth_ratio_largest_to_12M": peaks[-1] / peaks[0],
        "flat": bool(peaks[-1] <= 1.25 * peaks[0]),
    }


def bench_capture(quick: bool) -> dict[str, object]:
    """Simulated camera and recording. Per frame: PyBullet TinyRenderer's raw 640x480 frame (the
    baseline) beside our full frame (lens distortion, antialiasing, noise) by both renderers: the
    "supersampled" one (every pixel 3x3, before issue 16) and the "composite" one (the default).
    Calibration accuracy against the truth for each renderer on the same 20 seeded views (the
    composite frames must calibrate as well: fx/fy within 0.1 %, cx/cy within 0.7 px). The capture of
    20 views rendered serially and on 2 worker processes (the same bytes: checked). MCAP write and read
    (decode) frames/s of RGB + depth; calibration time (detection and Zhang's solve separately)."""
    import hashlib
    import tempfile
    from dataclasses import replace

    import pybullet as pb

    from edgegrasp.camera.board import BoardSpec, detect
    from edgegrasp.camera.calibration import View, calibrate
    from edgegrasp.recording.layout import RunDir
    from edgegrasp.recording.mcap_io import Recorder, read_messages
    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.camera import gl_projection_matrix, gl_view_matrix
    from edgegrasp.sim.capture import capture
    from edgegrasp.sim.cell import Cell, add_noise
    from edgegrasp.stages.calibrate import calibrate_run, calibration_images

    n = 5 if quick else 15
    base = default_scenario(0, 3)
    cam = base.camera
    res: dict[str, object] = {"frames": n, "supersample": cam.supersample}
    per_renderer: dict[str, dict] = {}
    for renderer in ("supersampled", "composite"):
        sc = replace(base, camera=replace(cam, renderer=renderer))
        with Cell(sc) as cell:
            view, proj = gl_view_matrix(cam.X_WC), gl_projection_matrix(cam.K, cam.size_px, cam.near_m, cam.far_m)
            raw, full = [], []
            for i in range(n):  # alternating, so both see the same machine load
                t0 = time.perf_counter()
                pb.getCameraImage(
                    cam.width_px, cam.height_px, view, proj, renderer=pb.ER_TINY_RENDERER, physicsClientId=cell.client
                )
                raw.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                frame = add_noise(cell.render(), sc, np.random.default_rng(i))
                full.append(time.perf_counter() - t0)
        per_renderer[renderer] = {
            "tiny_renderer_raw_640x480_ms": 1e3 * float(np.median(raw)),
            "full_frame_ms": 1e3 * float(np.median(full)),
            "full_over_raw": float(np.median(full) / np.median(raw)),
        }
    with tempfile.TemporaryDirectory() as tmp:
        for renderer, row in per_renderer.items():
            sc = replace(base, camera=replace(cam, renderer=renderer), calibration_views=20)
            run = RunDir.create(Path(tmp) / f"calib_{renderer}", sc.to_json_dict())
            capture(sc, run, scene_frames=0, workers=1)
            _, errors = calibrate_run(run.root)
            row["calibration_truth_errors"] = errors
        timing, digests = {}, {}
        for workers in (1, 2):
            sc = replace(base, calibration_views=20)
            run = RunDir.create(Path(tmp) / f"workers_{workers}", sc.to_json_dict())
            t0 = time.perf_counter()
            capture(sc, run, scene_frames=1, workers=workers)
            timing[workers] = time.perf_counter() - t0
            digests[workers] = hashlib.sha256(run.path("capture.mcap").read_bytes()).hexdigest()
        res["capture_21_frames"] = {
            "serial_s": timing[1], "workers_2_s": timing[2], "speedup": timing[1] / timing[2],
            "identical_bytes": digests[1] == digests[2],
        }  # fmt: skip
        m = 20 if quick else 100
        path = Path(tmp) / "bench.mcap"
        t0 = time.perf_counter()
        with Recorder(path) as rec:
            for i in range(m):
                rec.image_rgb("/camera/image", frame.rgb, "camera", i)
                rec.image_depth("/camera/depth", frame.depth_m, "camera", i)
        t_write = time.perf_counter() - t0
        t0 = time.perf_counter()
        k = sum(1 for _ in read_messages(path, ["/camera/image", "/camera/depth"])) // 2
        t_read = time.perf_counter() - t0
        res.update(
            mcap_write_fps=m / t_write, mcap_read_decode_fps=k / t_read, mcap_mb_per_frame=path.stat().st_size / m / 1e6
        )
        greys = calibration_images(RunDir.open(Path(tmp) / "calib_composite"))
        board = BoardSpec.parse(base.board)
        t0 = time.perf_counter()
        views = [View(name, d) for name, g in greys.items() if (d := detect(g, board)) is not None]
        t_detect = time.perf_counter() - t0
        solves = []
        for _ in range(3):
            t0 = time.perf_counter()
            calibrate(views, board, cam.size_px)
            solves.append(time.perf_counter() - t0)
    comp, sup = per_renderer["composite"], per_renderer["supersampled"]
    err = comp["calibration_truth_errors"]
    res.update(
        renderers=per_renderer,
        composite_over_supersampled=comp["full_frame_ms"] / sup["full_frame_ms"],
        calibration_views=len(views),
        calibration_detect_s=t_detect,
        calibration_solve_s=float(np.median(solves)),
        calibration_total_s=t_detect + float(np.median(solves)),
        targets={"calibration_20_views_s_max": 1.0, "full_over_raw_max": 3.0, "f_rel_max": 0.001, "c_px_max": 0.7},
        meets_targets=bool(
            comp["full_over_raw"] <= 3.0
            and max(abs(err["fx_rel"]), abs(err["fy_rel"])) <= 0.001
            and max(abs(err["cx_px"]), abs(err["cy_px"])) <= 0.7
        ),
    )
    for name, row in per_renderer.items():
        e = row["calibration_truth_errors"]
        print(
            f"  capture ({name}): raw TinyRenderer {row['tiny_renderer_raw_640x480_ms']:.0f} ms, full frame "
            f"{row['full_frame_ms']:.0f} ms ({row['full_over_raw']:.2f}x); calibration fx {100 * e['fx_rel']:+.3f} %, "
            f"fy {100 * e['fy_rel']:+.3f} %, cx {e['cx_px']:+.2f} px, cy {e['cy_px']:+.2f} px"
        )
    c = res["capture_21_frames"]
    print(
        f"  capture of 21 frames: serial {c['serial_s']:.1f} s, 2 workers {c['workers_2_s']:.1f} s "
        f"(identical bytes: {c['identical_bytes']}); MCAP write {res['mcap_write_fps']:.0f} fps, read "
        f"{res['mcap_read_decode_fps']:.0f} fps; calibration of {len(views)} views: detect {t_detect:.2f} s + "
        f"solve {res['calibration_solve_s']:.2f} s"
    )
    return res


def bench_perception(quick: bool) -> dict[str, object]:
    """Per-frame perception (segment + locate, 2D + 3D, single thread) on a rendered 640x480 scene with 3
    objects, beside the issue's baseline in the same run, alternating: a minimal OpenCV chain (HSV,
    inRange, opening, findContours) on the same frame, and the same chain after undistorting the image
    (cv2.remap with maps precomputed once, the pipeline's step 1 done on pixels; ours undistorts
    geometry through per-pixel rays instead). The table model is estimated once beforehand (a fixed
    camera). Medians of repeats (true intrinsics and X_BC: speed, not accuracy)."""
    import cv2

    from edgegrasp.camera.calibration import CameraIntrinsics
    from edgegrasp.perception.pose import locate
    from edgegrasp.perception.segment import segment, table_model
    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.cell import Cell, add_noise

    cv2.setNumThreads(1)
    sc = default_scenario(0, 3)
    with Cell(sc) as cell:
        frame = add_noise(cell.render(), sc, np.random.default_rng(0))
    intr = CameraIntrinsics(sc.camera.K, np.array(sc.camera.dist), sc.camera.size_px)
    t0 = time.perf_counter()
    table = table_model(frame.rgb, frame.depth_m, intr)
    table_ms = 1e3 * (time.perf_counter() - t0)
    n = 20 if quick else 300
    ours, base, base_u, found = [], [], [], 0
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    w, h = intr.image_size_px
    map1, map2 = cv2.initUndistortRectifyMap(intr.K, intr.dist, None, intr.K, (w, h), cv2.CV_16SC2)

    def chain(rgb: np.ndarray) -> None:
        hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
        mask = cv2.inRange(hsv, (0, 120, 40), (179, 255, 255))
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
        cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)

    X_BC = sc.X_BC  # a calibration result: fixed, not recomputed per frame (Scenario.X_BC builds it)
    for _ in range(n):
        t0 = time.perf_counter()
        dets = locate(segment(frame.rgb, frame.depth_m, intr, table), intr, X_BC)
        ours.append(time.perf_counter() - t0)
        found = len(dets)
        t0 = time.perf_counter()
        chain(frame.rgb)
        base.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        chain(cv2.remap(frame.rgb, map1, map2, cv2.INTER_LINEAR))
        base_u.append(time.perf_counter() - t0)
    res = {
        "frames": n,
        "objects": len(sc.objects),
        "detections": found,
        "table_model_once_ms": table_ms,
        "pipeline_median_ms": 1e3 * float(np.median(ours)),
        "pipeline_p90_ms": 1e3 * float(np.percentile(ours, 90)),
        "opencv_minimal_chain_median_ms": 1e3 * float(np.median(base)),
        "ratio": float(np.median(ours) / np.median(base)),
        "opencv_undistort_plus_chain_median_ms": 1e3 * float(np.median(base_u)),
        "ratio_to_undistort_plus_chain": float(np.median(ours) / np.median(base_u)),
        "targets": {"pipeline_median_ms_max": 3.0},
    }
    print(
        f"  perception: pipeline {res['pipeline_median_ms']:.2f} ms, minimal OpenCV chain "
        f"{res['opencv_minimal_chain_median_ms']:.2f} ms (x{res['ratio']:.1f}), undistort + chain "
        f"{res['opencv_undistort_plus_chain_median_ms']:.2f} ms (x{res['ratio_to_undistort_plus_chain']:.2f}); "
        f"{found} of {len(sc.objects)} found"
    )
    return res


def _calibrated_run(tmp: Path) -> Path:
    """A simulated run of the default cell (seed 0) in tmp/run, captured and calibrated (intrinsics and
    hand-eye): what the perception benchmarks see through."""
    from edgegrasp.recording.layout import RunDir
    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.capture import capture
    from edgegrasp.sim.handeye_capture import capture_handeye
    from edgegrasp.stages.calibrate import calibrate_run
    from edgegrasp.stages.handeye import handeye_run

    sc = default_scenario(seed=0, n_objects=3)
    run = RunDir.create(tmp / "run", sc.to_json_dict())
    capture(sc, run, scene_frames=1)
    calibrate_run(run.root)
    capture_handeye(sc, run)
    handeye_run(str(run.root))
    return run.root


def bench_perception_eval(quick: bool) -> dict[str, object]:
    """Perception against ground truth through an estimated calibration: a simulated run is captured
    and calibrated (intrinsics + hand-eye), then 100 seeded scenes (0-5 objects) and 30 per robustness
    condition (light x0.3..x1.5, specular, noise x3) are rendered and perceived. Writes
    benchmarks/results/perception_eval/ (report.json, objects/scenes Parquet, sweep.png)."""
    import shutil
    import tempfile

    from edgegrasp.stages.evaluate import run_evaluation

    tmp = Path(tempfile.mkdtemp(prefix="edgegrasp-bench-"))
    try:
        run_dir = _calibrated_run(tmp)
        out = Path(_OUT["dir"], "perception_eval")
        rep = run_evaluation(str(run_dir), out, 10 if quick else 100, True, sweep_scenes=3 if quick else 30)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    for s in rep["summary"]:
        print(
            f"  {s['condition']:12s} recall {s['recall']:.3f}  pos {s['pos_err_median_mm']:.2f}/"
            f"{s['pos_err_p95_mm']:.2f} mm  yaw {s['yaw_err_median_deg']:.2f} deg  fp {s['false_positives']}"
        )
    return {"summary": rep["summary"], "targets": rep["targets"], "out": str(out)}


# the hard-world issue's targets (recall, precision, position error in mm, perception ms per frame)
SUITE_TARGETS = {
    "recall_clutter": 0.99, "recall_dark_reflective": 0.97, "precision": 0.99,
    "pos_err_median_mm_dark_reflective": 3.0, "pos_err_p95_mm_dark_reflective": 8.0,
    "pos_err_median_mm_other": 2.0, "perception_ms_clutter": 5.0,
}  # fmt: skip


VISIBLE_FRACTION = 0.5  # an object counts towards recall_visible when at least this much of it is in view


def bench_suites(quick: bool) -> dict[str, object]:
    """Perception on every scene suite (edgegrasp.suites, the active-stereo sensor) through an
    estimated calibration: 50 scenes per suite (quick: 5): recall, precision, position error median /
    p95 / max, yaw error, partly-visible objects found unflagged, missing depth, milliseconds per frame;
    and the sensor model's cost per 640x480 frame against the render. Writes
    benchmarks/results/suites/ (report.json, objects.parquet, suites.png). The baseline, before the
    outline route: recall dark 0.64, reflective 0.63 (4e97328's report); per
    suite also the fraction located by the outline route (depth missing) and its position error, and
    how often the reported position_std_m covers the error."""
    import json
    import shutil
    import tempfile

    from edgegrasp.atomic import atomic_write_text
    from edgegrasp.recording import tables
    from edgegrasp.sim.cell import Cell, add_noise
    from edgegrasp.stages.evaluate import evaluate_suite, plot_sweep, summarise
    from edgegrasp.stages.run import Run
    from edgegrasp.suites import SUITES, suite_scenario

    n = 5 if quick else 50
    tmp = Path(tempfile.mkdtemp(prefix="edgegrasp-bench-"))
    try:
        run = Run.open(_calibrated_run(tmp))
        sc, intr, handeye = run.scenario(), run.intrinsics(), run.handeye()
        X_BC = handeye.X_BC
        objs: list[dict] = []
        scenes: list[dict] = []
        for name in SUITES:
            o, sr = evaluate_suite(sc, intr, X_BC, name, range(n), X_BC_std=handeye.X_BC_std)
            objs, scenes = objs + o, scenes + sr
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    summary = summarise(objs, scenes)
    for row in summary:
        mine = [r for r in objs if r["condition"] == row["condition"]]
        dets = sum(r["n_detections"] for r in scenes if r["condition"] == row["condition"])
        fp = row["false_positives"]
        row["precision"] = (dets - fp) / dets if dets else float("nan")
        row["partly_visible"] = sum(r["partly_visible"] for r in mine)
        # recall over what one camera can see: objects at least half visible (the rest hidden behind a
        # taller neighbour or the arm, Cell.visible_fractions); hidden ones are counted apart
        seen = [r for r in mine if r["visible_fraction"] >= VISIBLE_FRACTION]
        hidden = [r for r in mine if r["visible_fraction"] < VISIBLE_FRACTION]
        row["recall_visible"] = float(np.mean([r["found"] for r in seen])) if seen else float("nan")
        row["hidden_objects"] = len(hidden)
        row["hidden_found"] = sum(r["found"] for r in hidden)
        row["hidden_found_unflagged"] = sum(r["found"] and not r["flagged"] for r in hidden)
        row["hidden_found_err_max_mm"] = (1e3 * max(r["err_m"] for r in hidden if r["found"])
                                          if row["hidden_found"] else None)  # fmt: skip
        row["partly_visible_found_unflagged"] = sum(r["partly_visible"] and r["found"] and not r["flagged"]
                                                    for r in mine)  # fmt: skip
        row["missing_depth_fraction"] = float(np.mean([r["missing_depth_fraction"] for r in scenes
                                                       if r["condition"] == row["condition"]]))  # fmt: skip
        found = [r for r in mine if r["found"]]
        fallback = [r for r in found if r["route"] != "depth"]
        row["fallback_fraction"] = len(fallback) / len(found) if found else float("nan")
        row["fallback_pos_err_median_mm"] = 1e3 * float(np.median([r["err_m"] for r in fallback])) if fallback else None
        # the reported 1-sigma against the error: the fraction of found objects whose error is within
        # 2 position_std_m (an honest per-axis sigma of a 3-D Gaussian error gives 0.74)
        row["within_2_sigma"] = (
            float(np.mean([r["err_m"] <= 2 * r["position_std_m"] for r in found])) if found else None
        )
        row["xy_err_median_mm"] = 1e3 * float(np.median([r["xy_err_m"] for r in found])) if found else None
        # boxes' and cylinders' length and width (a URDF shape's are NaN): the bias and the spread (mm)
        sides = 1e3 * np.array([r[k] for r in found for k in ("length_err_m", "width_err_m")], float)
        sides = sides[np.isfinite(sides)]
        row["size_err_median_mm"] = float(np.median(sides)) if len(sides) else None
        row["size_abs_err_p95_mm"] = float(np.percentile(np.abs(sides), 95)) if len(sides) else None
        # the paper's pipeline as written, on the same frames (x, y on the table plane only)
        mine_scenes = [r for r in scenes if r["condition"] == row["condition"]]
        pe = np.array([r["paper_xy_err_m"] for r in mine]) * 1e3
        pd = sum(r["paper_detections"] for r in mine_scenes)
        row["paper_recall"] = float(np.isfinite(pe).mean()) if len(pe) else None
        row["paper_precision"] = (pd - sum(r["paper_false_positives"] for r in mine_scenes)) / pd if pd else None
        row["paper_xy_err_median_mm"] = float(np.median(pe[np.isfinite(pe)])) if np.isfinite(pe).any() else None
        row["paper_median_ms"] = float(np.median([r["paper_ms"] for r in mine_scenes]))
    # the sensor's cost per frame, against the render of the same frame
    clutter = suite_scenario("clutter", 0)
    render_s, sensor_s = [], []
    with Cell(clutter) as cell:
        for i in range(3 if quick else 9):
            t0 = time.perf_counter()
            clean = cell.render()
            render_s.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            add_noise(clean, clutter, np.random.default_rng(i))
            sensor_s.append(time.perf_counter() - t0)
    report = {
        "scenes_per_suite": n,
        "summary": summary,
        "render_ms": 1e3 * float(np.median(render_s)),
        "sensor_model_ms": 1e3 * float(np.median(sensor_s)),
        "targets": SUITE_TARGETS,
    }
    out = Path(_OUT["dir"], "suites")
    out.mkdir(parents=True, exist_ok=True)
    units = {
        "err_m": "m",
        "yaw_err_deg": "deg",
        "height_err_m": "m",
        "position_std_m": "m",
        "length_err_m": "m",
        "width_err_m": "m",
    }
    tables.write(out / "objects.parquet", tables.table({k: [r[k] for r in objs] for k in objs[0]}, units))
    plot_sweep(summary, out / "suites.png")
    atomic_write_text(out / "report.json", json.dumps(report, indent=2) + "\n")
    print(f"  sensor model {report['sensor_model_ms']:.0f} ms per frame (render {report['render_ms']:.0f} ms)")
    for row in summary:
        print(f"  {row['condition']:10s} recall {row['recall']:.3f} (at least half visible "
              f"{row['recall_visible']:.3f}; hidden found {row['hidden_found']}/{row['hidden_objects']}, "
              f"{row['hidden_found_unflagged']} unflagged) "
              f"precision {row['precision']:.3f} pos "
              f"{row['pos_err_median_mm']:.2f}/{row['pos_err_p95_mm']:.2f} mm  size "
              f"{row['size_err_median_mm'] or float('nan'):+.2f} "
              f"(|p95| {row['size_abs_err_p95_mm'] or float('nan'):.2f}) mm  partly visible "
              f"{row['partly_visible']} ({row['partly_visible_found_unflagged']} unflagged)  "
              f"fallback {row['fallback_fraction']:.2f}  within 2 sigma {row['within_2_sigma']:.2f}  "
              f"{row['pipeline_median_ms']:.1f} ms  | paper: recall {row['paper_recall']:.3f} precision "
              f"{row['paper_precision'] or float('nan'):.3f} xy {row['paper_xy_err_median_mm'] or float('nan'):.1f} mm "
              f"(ours {row['xy_err_median_mm'] or float('nan'):.1f} mm)")  # fmt: skip
    return report


REAL_FRAME_ENV = "EDGEGRASP_REAL_FRAME"  # a folder with color.png, depth.png and meta.mat (GraspNet's layout)


def bench_real_frame(quick: bool) -> dict[str, object]:
    """perceive-image on a real RGB-D frame with ground-truth object poses: GraspNet-1Billion's example
    frame (github.com/graspnet/graspnet-baseline, doc/example_data: a RealSense 1280 x 720 frame of 9
    everyday objects on a table beside a robot's mount, meta.mat with the intrinsics, the depth factor
    and each object's pose in C). Its licence is non-commercial, so the frame is not in this
    repository: point EDGEGRASP_REAL_FRAME at a copy of that folder (or any folder in its layout).
    Reports how many objects a detection centre lies within 3 cm of (the pose's translation), the
    detections matching none, the routes, and the milliseconds. The issue's baseline on this frame
    (before metric sizes, the colour-bounded robot flood and the 0.2 m height cap, at 82093c3): 9
    detections, 4 of 9 objects matched."""
    import shutil
    import tempfile

    from edgegrasp.camera.calibration import CameraIntrinsics
    from edgegrasp.stages.perceive_image import perceive_image

    folder = Path(os.environ.get(REAL_FRAME_ENV, "")) if os.environ.get(REAL_FRAME_ENV) else None
    if folder is None or not (folder / "meta.mat").is_file():
        print(f"  skipped: set {REAL_FRAME_ENV} to a folder with color.png, depth.png, meta.mat")
        return {"skipped": f"{REAL_FRAME_ENV} not set"}
    import pyarrow.parquet as pq
    import scipy.io

    meta = scipy.io.loadmat(str(folder / "meta.mat"))
    gt_C = meta["poses"][:, 3, :].T  # (n, 3) m: each object's frame origin in C
    tmp = Path(tempfile.mkdtemp(prefix="edgegrasp-real-"))
    try:
        depth = cv2_imread_any(folder / "depth.png")
        h, w = depth.shape
        intr_path = tmp / "intrinsics.json"
        CameraIntrinsics(meta["intrinsic_matrix"].astype(float), np.zeros(5), (w, h)).write_json(intr_path)
        times = []
        for rep in range(1 if quick else 5):
            t0 = time.perf_counter()
            perceive_image(folder / "color.png", folder / "depth.png", intr_path, tmp / f"out{rep}",
                           1.0 / float(meta["factor_depth"].ravel()[0]))  # fmt: skip
            times.append(time.perf_counter() - t0)
        rows = pq.read_table(tmp / "out0" / "detections.parquet").to_pylist()
        overlay = Path(tempfile.gettempdir(), "edgegrasp-real-frame-overlay.png")  # not in the results: not ours
        shutil.copyfile(tmp / "out0" / "overlay.png", overlay)
        print(f"  overlay: {overlay}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    P = np.array([[r["x_m"], r["y_m"], r["z_m"]] for r in rows]).reshape(-1, 3)
    used: set[int] = set()
    errors_mm: list[float | None] = []
    for g in gt_C:
        e = np.linalg.norm(P - g, axis=1) if len(P) else np.zeros(0)
        j = int(np.argmin(e)) if len(e) else -1
        if j >= 0 and e[j] < 0.03 and j not in used:
            used.add(j)
            errors_mm.append(1e3 * float(e[j]))
        else:
            errors_mm.append(None)
    report = {
        "objects": len(gt_C), "detections": len(rows), "matched_within_3cm": len(used),
        "unmatched_detections": len(rows) - len(used), "matched_error_mm": errors_mm,
        "routes": {r: sum(1 for x in rows if x["route"] == r) for r in sorted({x["route"] for x in rows})},
        "median_s": float(np.median(times)), "frame_px": [w, h],
    }  # fmt: skip
    print(f"  {len(used)} of {len(gt_C)} objects within 3 cm of a detection; {len(rows) - len(used)} of "
          f"{len(rows)} detections match none; {report['median_s']:.2f} s per frame (whole command)")  # fmt: skip
    return report


def cv2_imread_any(path: Path) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise SystemExit(f"benchmarks: cannot read {path}")
    return img  # type: ignore[no-any-return]


def bench_robustness(quick: bool) -> dict[str, object]:
    """Ours against the paper's pipeline as written (HSV coarse / fine thresholds, morphology,
    contours, colour only, the table plane: perception/baseline.py) on the same frames, over light
    x0.05 .. x2 and object gloss 0 .. 1 (stages/evaluate.robustness: the easy suite's placements, the
    active-stereo sensor, an estimated calibration), 20 scenes per level (quick: 3). Writes
    benchmarks/results/robustness/ (report.json, robustness.png)."""
    import json
    import shutil
    import tempfile

    from edgegrasp.atomic import atomic_write_text
    from edgegrasp.stages.evaluate import plot_robustness, robustness
    from edgegrasp.stages.run import Run

    n = 3 if quick else 20
    tmp = Path(tempfile.mkdtemp(prefix="edgegrasp-bench-"))
    try:
        run = Run.open(_calibrated_run(tmp))
        rows = robustness(run.scenario(), run.intrinsics(), run.handeye().X_BC, range(n))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    out = Path(_OUT["dir"], "robustness")
    out.mkdir(parents=True, exist_ok=True)
    plot_robustness(rows, out / "robustness.png")
    atomic_write_text(out / "report.json", json.dumps({"scenes_per_level": n, "rows": rows}, indent=2) + "\n")
    for r in rows:
        print(f"  {r['sweep']:5s} {r['level']:5.2f} {r['pipeline']:5s} recall {r['recall']:.3f} precision "
              f"{r['precision']:.3f} xy {r['xy_err_median_mm']:.1f}/{r['xy_err_p95_mm']:.1f} mm")  # fmt: skip
    return {"scenes_per_level": n, "rows": rows}


def bench_grasp(quick: bool) -> dict[str, object]:
    """The whole online pipeline: one calibrated run (seed 0), then 200 seeded trials (3 objects each),
    each perceived through the estimated calibration, planned and executed in PyBullet. Success rate,
    every failure with its stage and reason, and perception + planning per trial (simulation excluded).
    The run directory is benchmarks/results/grasp_run/ (summary.parquet; trial recordings deleted to
    keep the results small)."""
    import shutil

    from edgegrasp.stages.online import OnlineConfig, run_online

    out = Path(_OUT["dir"], "grasp_run")
    shutil.rmtree(out, ignore_errors=True)
    trials = 10 if quick else 200
    t0 = time.perf_counter()
    run, results = run_online(out, 0, OnlineConfig(trials=trials), echo=lambda s: None)
    wall = time.perf_counter() - t0
    rows = [_nan_for_none(r.to_row()) for r in results]
    shutil.rmtree(run.path("trials"), ignore_errors=True)
    for name in ("capture.mcap", "handeye_capture.mcap"):
        run.path(name).unlink(missing_ok=True)
    pp = [r["perceive_ms"] + r["plan_ms"] for r in rows if r["failure_stage"] != "perceive"]
    failures = [{k: r[k] for k in ("trial", "target", "failure_stage", "reason")} for r in rows if not r["success"]]
    res = {
        "trials": trials,
        "successes": sum(bool(r["success"]) for r in rows),
        "success_rate": float(np.mean([bool(r["success"]) for r in rows])),
        "failures": failures,
        "perceive_plus_plan_median_ms": float(np.median(pp)),
        "perceive_median_ms": float(np.median([r["perceive_ms"] for r in rows])),
        "plan_median_ms": float(np.median([r["plan_ms"] for r in rows])),
        "pos_err_median_mm": float(np.nanmedian([r["pos_err_mm"] for r in rows])),
        "execute_median_s": float(np.nanmedian([r["execute_s"] for r in rows])),
        "wall_s": wall,
        "targets": {"success_rate_min": 0.98, "perceive_plus_plan_median_ms_max": 50.0},
    }
    print(
        f"  grasp: {res['successes']}/{trials} ({100 * res['success_rate']:.1f} %), perception + planning median "
        f"{res['perceive_plus_plan_median_ms']:.1f} ms (plan {res['plan_median_ms']:.1f}); {len(failures)} failures"
    )
    return res


def _dataset(root: Path, n: int, trials: int) -> Path:
    """n recorded runs (seeds 0..n-1, 640x480, `trials` trials each) under root/dataset/."""
    from edgegrasp.stages.online import OnlineConfig, run_online

    d = root / "dataset"
    for seed in range(n):
        run_online(d / f"seed_{seed}", seed, OnlineConfig(trials=trials), echo=lambda s: None)
    return d


@contextlib.contextmanager
def _one_core() -> Iterator[int]:
    """Run the block on one core: the process pinned to one CPU (os.sched_setaffinity) and OpenCV
    single-threaded; both restored afterwards. Yields the CPU."""
    import cv2

    cpus, threads = os.sched_getaffinity(0), cv2.getNumThreads()
    cpu = min(cpus)
    os.sched_setaffinity(0, {cpu})
    cv2.setNumThreads(1)
    try:
        yield cpu
    finally:
        os.sched_setaffinity(0, cpus)
        cv2.setNumThreads(threads)


def bench_replay(quick: bool) -> dict[str, object]:
    """Replay of perception + planning on recorded frames, on one core (the process pinned to one CPU):
    one recording of 30 trial frames (640 x 480, 3 objects each), replayed without figures. Per frame
    (median): the whole trial replay (read the trial's capture.mcap, perceive, plan with the collision
    check, write result.json) and perceive + plan alone; the trials stage's frames/s including its
    set-up (one collision world, the run's calibration); the same with figures (overlay and joint-curve
    PNGs); reading the MCAP alone, with our scan and with the mcap library's reader (a baseline)."""
    import tempfile

    from edgegrasp.recording.mcap_io import read_messages
    from edgegrasp.stages.replay import TRIAL_TOPICS, read_trial_capture, replay

    trials = 5 if quick else 30
    with tempfile.TemporaryDirectory(prefix="edgegrasp-bench-") as tmp:
        src = _dataset(Path(tmp), 1, trials) / "seed_0"
        caps = sorted(src.glob("trials/*/capture.mcap"))
        reads, lib_reads = [], []
        with _one_core():
            for _ in range(3):  # alternating, so both see the same host
                for c in caps:
                    t0 = time.perf_counter()
                    read_trial_capture(c)
                    reads.append(time.perf_counter() - t0)
                    t0 = time.perf_counter()
                    list(read_messages(c, list(TRIAL_TOPICS)))  # the same topics, decoded
                    lib_reads.append(time.perf_counter() - t0)
            rep = replay(src, Path(tmp) / "replayed", figures=False)
            rows = [_nan_for_none(json.loads(p.read_text()))
                    for p in sorted((Path(tmp) / "replayed").glob("trials/*/result.json"))]  # fmt: skip
            rep_fig = replay(src, Path(tmp) / "replayed_figures", figures=True)
    trial_ms = [1e3 * r["trial_s"] for r in rows]
    compute_ms = [r["perceive_ms"] + r["plan_ms"] for r in rows]
    res = {
        "frames": len(rows),
        "replay_per_frame_median_ms": float(np.median(trial_ms)),
        "replay_fps": float(1e3 / np.median(trial_ms)),
        "perceive_plus_plan_median_ms": float(np.median(compute_ms)),
        "perceive_plus_plan_fps": float(1e3 / np.median(compute_ms)),
        "perceive_median_ms": float(np.median([r["perceive_ms"] for r in rows])),
        "plan_median_ms": float(np.median([r["plan_ms"] for r in rows])),
        "trials_stage_fps": float(len(rows) / rep.seconds["trials"]),
        "trials_stage_fps_with_figures": float(len(rows) / rep_fig.seconds["trials"]),
        "mcap_read_median_ms": float(1e3 * np.median(reads)),
        "mcap_read_fps": float(1.0 / np.median(reads)),
        "mcap_library_read_median_ms": float(1e3 * np.median(lib_reads)),
        "mcap_read_speedup_vs_library": float(np.median(lib_reads) / np.median(reads)),
        "cores": 1,
        "stage_seconds": rep.seconds,
        "identical": rep.identical,
        "targets": {"replay_fps_min": 100.0},
    }
    print(
        f"  replay: {res['replay_fps']:.0f} frames/s per frame (median {res['replay_per_frame_median_ms']:.1f} ms: "
        f"read + perceive {res['perceive_median_ms']:.1f} + plan {res['plan_median_ms']:.1f} + write); trials stage "
        f"{res['trials_stage_fps']:.0f} frames/s incl. set-up, {res['trials_stage_fps_with_figures']:.1f} with "
        f"figures; MCAP read {res['mcap_read_fps']:.0f} frames/s (x{res['mcap_read_speedup_vs_library']:.2f} the mcap "
        f"library's reader); identical to the recording: {res['identical']}"
    )
    return res


def _start_prefect_server(home: Path) -> tuple[subprocess.Popen, str]:
    """`prefect server start` on a free 127.0.0.1 port with PREFECT_HOME=home, as a user runs one;
    (process, API URL) once it answers."""
    import socket
    import urllib.request

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    env = dict(os.environ, PREFECT_HOME=str(home), PREFECT_SERVER_ANALYTICS_ENABLED="false")
    env.pop("PREFECT_API_URL", None)
    prefect = str(Path(sys.executable).parent / "prefect")
    proc = subprocess.Popen(
        [prefect, "server", "start", "--host", "127.0.0.1", "--port", str(port)], env=env,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    api = f"http://127.0.0.1:{port}/api"
    deadline = time.time() + 180
    while time.time() < deadline:
        try:
            with urllib.request.urlopen(f"{api}/health", timeout=2) as r:
                if r.status == 200:
                    return proc, api
        except OSError:
            time.sleep(0.5)
    proc.kill()
    raise TimeoutError("prefect server did not start within 180 s")


def _workspace_on_dask(n: int, tmp: Path, api: str) -> dict[str, float]:
    """The workspace flow (no reach map, no plots: the chunks dominate) on a distributed LocalCluster of
    1 and of 2 worker processes (prefect-dask's DaskTaskRunner, 4 chunk tasks, a fresh store each):
    the flow's seconds and the 2-worker speed-up."""
    from distributed import LocalCluster
    from prefect.settings import PREFECT_API_URL, temporary_settings
    from prefect_dask import DaskTaskRunner

    from pipelines.workspace import workspace_flow

    walls: dict[str, float] = {}
    with temporary_settings(updates={PREFECT_API_URL: api}):  # the running server, not a temporary one
        for workers in (1, 2):
            with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                              host="127.0.0.1") as cluster:  # fmt: skip
                flow = workspace_flow.with_options(task_runner=DaskTaskRunner(address=cluster.scheduler_address))
                t0 = time.perf_counter()
                out, store = str(tmp / f"dask_{workers}"), str(tmp / f"dask_store_{workers}")
                flow(samples=n, seed=300 + workers, out=out, cache=store, reach=False, plots=False, chunk_tasks=4)
                walls[f"workers_{workers}_s"] = time.perf_counter() - t0
    return {**walls, "speedup_2_workers": walls["workers_1_s"] / walls["workers_2_s"]}


# figures measured on the machine that filed issue 16 (its text): a raw 640x480 TinyRenderer frame and
# the plain `edgegrasp workspace --samples 12000000` whole process
ISSUE_16_REFERENCE = {"raw_frame_s": 0.05, "workspace_plain_12M_s": 8.0}


def _raw_frame_s(n: int = 9) -> float:
    """Median seconds of one raw 640x480 TinyRenderer frame of the default cell (this machine's speed)."""
    import pybullet as pb

    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.camera import gl_projection_matrix, gl_view_matrix
    from edgegrasp.sim.cell import Cell

    sc = default_scenario(0, 3)
    cam = sc.camera
    view, proj = gl_view_matrix(cam.X_WC), gl_projection_matrix(cam.K, cam.size_px, cam.near_m, cam.far_m)
    times = []
    with Cell(sc) as cell:
        for _ in range(n):
            t0 = time.perf_counter()
            pb.getCameraImage(cam.width_px, cam.height_px, view, proj, renderer=pb.ER_TINY_RENDERER,
                              physicsClientId=cell.client)  # fmt: skip
            times.append(time.perf_counter() - t0)
    return float(np.median(times))


def bench_prefect_overhead(quick: bool) -> dict[str, object]:
    """What orchestration costs: the same job as a whole process (`edgegrasp ...`), plain, as the Prefect
    flow on the embedded temporary server, and as the flow against a running `prefect server`; each
    cold, then rerun. Workspace (12 M samples; quick: 2 M): cold (an empty chunk cache; the median of 3
    runs alternating the modes), chunks cached (a new output folder), up to date (the same folder again).
    Grasp (`edgegrasp run`, 3 trials): cold, then rerun into the same run directory (every stage reused).
    Also the cost of `import prefect` and of a trivial flow on each server (the embedded server's
    start-up, paid once per process)."""
    import tempfile

    n = 2_000_000 if quick else 12_000_000
    trials = 1 if quick else 3
    exe = str(Path(sys.executable).parent / "edgegrasp")
    trivial = "from prefect import flow\n@flow\ndef trivial():\n    return 1\ntrivial()\n"
    with tempfile.TemporaryDirectory(prefix="edgegrasp-bench-") as tmp_s:
        tmp = Path(tmp_s)
        server, api = _start_prefect_server(tmp / "server_home")
        base = dict(os.environ, PREFECT_SERVER_ANALYTICS_ENABLED="false", PYTHONPATH=str(Path.cwd()),
                    PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS="180")  # fmt: skip
        base.pop("PREFECT_API_URL", None)
        modes = {
            "plain": ([], dict(base)),
            "embedded": (["--prefect"], dict(base, PREFECT_HOME=str(tmp / "embedded_home"))),
            "server": (["--prefect"], dict(base, PREFECT_HOME=str(tmp / "client_home"), PREFECT_API_URL=api)),
        }
        try:
            res: dict[str, object] = {"samples": n, "trials": trials}
            res["import_prefect_s"] = float(np.median([
                _child_peak([sys.executable, "-c", "import prefect"], base)[0] for _ in range(3)
            ]))  # fmt: skip
            # the first trivial flow of a fresh PREFECT_HOME also creates its database: reported apart, the
            # start-up is the median of the next three (a user's warm home, as make demo's)
            res["trivial_flow_first_process_s"] = {
                m: _child_peak([sys.executable, "-c", trivial], env)[0] for m, (_, env) in modes.items() if m != "plain"
            }
            res["trivial_flow_process_s"] = {
                m: float(np.median([_child_peak([sys.executable, "-c", trivial], env)[0] for _ in range(3)]))
                for m, (_, env) in modes.items() if m != "plain"
            }  # fmt: skip
            ws: dict[str, dict[str, float]] = {}
            colds: dict[str, list[float]] = {m: [] for m in modes}
            for rep in range(1 if quick else 3):  # the cold runs alternate (the same load for each), medians
                for i, (m, (flag, env)) in enumerate(modes.items()):
                    seed, cache = str(100 + 10 * rep + i), str(tmp / f"cache_{m}_{rep}")
                    cmd = [exe, "workspace", "--samples", str(n), "--seed", seed, "--cache", cache, *flag]
                    colds[m].append(_child_peak([*cmd, "--out", str(tmp / f"ws_{m}_{rep}")], env)[0])
            for m, (flag, env) in modes.items():
                cmd = [exe, "workspace", "--samples", str(n), "--seed", str(100 + list(modes).index(m)), "--cache",
                       str(tmp / f"cache_{m}_0"), *flag]  # fmt: skip
                ws[m] = {
                    "cold_s": float(np.median(colds[m])),
                    "chunks_cached_s": _child_peak([*cmd, "--out", str(tmp / f"ws_{m}_again")], env)[0],
                    "up_to_date_s": _child_peak([*cmd, "--out", str(tmp / f"ws_{m}_0")], env)[0],
                }
                ws[m]["cold_runs_s"] = colds[m]  # type: ignore[assignment]
            res["dask"] = _workspace_on_dask(n, tmp, api)
            # grasp: cold runs alternate the modes (medians of 3); "chain" is the same job with its stages one
            # after the other in one process (EDGEGRASP_STAGE_WORKERS=1, as before edgegrasp.stages.pool)
            gmodes = {**modes, "plain_chain": (modes["plain"][0], dict(modes["plain"][1], EDGEGRASP_STAGE_WORKERS="1")),
                      "embedded_chain": (modes["embedded"][0],
                                         dict(modes["embedded"][1], EDGEGRASP_STAGE_WORKERS="1"))}  # fmt: skip
            gcolds: dict[str, list[float]] = {m: [] for m in gmodes}
            for rep in range(1 if quick else 3):
                for m, (flag, env) in gmodes.items():
                    out = tmp / f"grasp_{m}_{rep}"
                    cmd = [exe, "run", "--seed", "0", "--trials", str(trials), "--out", str(out), *flag]
                    gcolds[m].append(_child_peak(cmd, env)[0])
            gr: dict[str, dict[str, float]] = {}
            for m, (flag, env) in gmodes.items():
                cmd = [exe, "run", "--seed", "0", "--trials", str(trials), "--out", str(tmp / f"grasp_{m}_0"), *flag]
                gr[m] = {"cold_s": float(np.median(gcolds[m])), "rerun_s": _child_peak(cmd, env)[0]}
                gr[m]["cold_runs_s"] = gcolds[m]  # type: ignore[assignment]
        finally:
            server.terminate()
            try:
                server.wait(30)
            except subprocess.TimeoutExpired:
                server.kill()
    plain_ws, plain_gr = ws["plain"]["cold_s"], gr["plain"]["cold_s"]
    startup = res["trivial_flow_process_s"]["embedded"] - res["trivial_flow_process_s"]["server"]  # type: ignore[index]
    # make demo is `edgegrasp run --prefect --seed 0 --trials 3` on the embedded server (warm venv). The
    # issue's 35 s target was set on a faster machine; its own figures give this machine's speed ratio
    # (the smaller of the two, i.e. the less flattering scaling)
    raw_s = _raw_frame_s()
    speed = min(raw_s / ISSUE_16_REFERENCE["raw_frame_s"], plain_ws / ISSUE_16_REFERENCE["workspace_plain_12M_s"])
    res["make_demo"] = {
        "seconds": gr["embedded"]["cold_s"] if not quick else math.nan,
        "stages_in_a_chain_s": gr["embedded_chain"]["cold_s"] if not quick else math.nan,
        "raw_tiny_renderer_frame_s": raw_s,
        "issue_reference": ISSUE_16_REFERENCE,
        "this_machine_slower_by": speed if not quick else math.nan,
        "scaled_to_the_issue_machine_s": gr["embedded"]["cold_s"] / speed if not quick else math.nan,
        "target_s": 35.0,
    }
    res.update(
        workspace=ws,
        grasp=gr,
        embedded_server_startup_s=startup,
        ratios={
            "workspace_server_cold_over_plain_cold": ws["server"]["cold_s"] / plain_ws,
            "workspace_server_cached_over_plain_cold": ws["server"]["up_to_date_s"] / plain_ws,
            "workspace_embedded_cold_minus_startup_over_plain_cold": (ws["embedded"]["cold_s"] - startup) / plain_ws,
            "grasp_server_cold_over_plain_cold": gr["server"]["cold_s"] / plain_gr,
            "grasp_embedded_cold_minus_startup_over_plain_cold": (gr["embedded"]["cold_s"] - startup) / plain_gr,
            "grasp_embedded_cold_over_plain_cold": gr["embedded"]["cold_s"] / plain_gr,
            "grasp_plain_over_plain_chain": plain_gr / gr["plain_chain"]["cold_s"],
            "grasp_embedded_over_embedded_chain": gr["embedded"]["cold_s"] / gr["embedded_chain"]["cold_s"],
        },
        targets={"cold_over_plain_max": 1.3, "workspace_cached_rerun_s_max": 2.0},
    )
    r = res["ratios"]
    res["meets_targets"] = bool(
        r["workspace_server_cold_over_plain_cold"] <= 1.3  # type: ignore[index]
        and ws["server"]["up_to_date_s"] <= 2.0
        and ws["server"]["up_to_date_s"] < plain_ws
        and r["grasp_embedded_cold_minus_startup_over_plain_cold"] <= 1.3  # type: ignore[index]
    )
    print(f"  import prefect {res['import_prefect_s']:.2f} s; embedded server start-up {startup:.1f} s")
    md = res["make_demo"]
    print(f"  make demo's job {md['seconds']:.1f} s here ({md['stages_in_a_chain_s']:.1f} s with its stages "  # type: ignore[index]
          f"in a chain); this machine is {md['this_machine_slower_by']:.2f}x slower than the issue's: "  # type: ignore[index]
          f"{md['scaled_to_the_issue_machine_s']:.1f} s there (target 35 s)")  # type: ignore[index]  # fmt: skip
    dk = res["dask"]
    print(f"  workspace flow on a Dask LocalCluster: 1 worker {dk['workers_1_s']:.1f} s, 2 workers "  # type: ignore[index]
          f"{dk['workers_2_s']:.1f} s (x{dk['speedup_2_workers']:.2f})")  # type: ignore[index]  # fmt: skip
    print("  | job | plain | embedded | running server |")
    print("  | --- | --- | --- | --- |")
    for job, table in (("workspace", ws), ("grasp", gr)):
        for k in (k for k, v in table["plain"].items() if isinstance(v, float)):
            print(f"  | {job} {k} | " + " | ".join(f"{table[m][k]:.1f} s" for m in modes) + " |")
    print(
        f"  grasp cold with the stages in a chain: plain {gr['plain_chain']['cold_s']:.1f} s, embedded "
        f"{gr['embedded_chain']['cold_s']:.1f} s"
    )
    return res


def bench_batch(quick: bool) -> dict[str, object]:
    """Batch of 8 recordings (2 trials each) on 1 and then 2 local worker processes (Prefect's process
    pool, one thread per worker), against one Prefect server started here for both runs (as a user's
    server would be): wall time and speed-up, in the same run."""
    import tempfile

    from prefect.server.api.server import SubprocessASGIServer

    from pipelines.replay import run_batch

    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    n = 2 if quick else 8
    with tempfile.TemporaryDirectory(prefix="edgegrasp-bench-") as tmp:
        d = _dataset(Path(tmp), n, 1 if quick else 2)
        server = SubprocessASGIServer()
        server.start()
        os.environ["PREFECT_API_URL"] = server.api_url
        walls = {}
        try:
            for workers in (1, 2):
                t0 = time.perf_counter()
                res = run_batch(str(d), str(Path(tmp) / f"out_{workers}"), workers=workers)
                walls[workers] = time.perf_counter() - t0
                assert res["failed"] == 0, res
        finally:
            os.environ.pop("PREFECT_API_URL", None)
            server.stop()
    speedup = walls[1] / walls[2]
    out = {"recordings": n, "wall_s": walls, "speedup_2_workers": speedup, "targets": {"speedup_min": 1.7}}
    print(f"  batch: {n} recordings, 1 worker {walls[1]:.1f} s, 2 workers {walls[2]:.1f} s (x{speedup:.2f})")
    return out


CLEAR_SUITES = ("easy", "clutter", "shapes", "edge", "large")


def bench_clear(quick: bool) -> dict[str, object]:
    """Clearing the table (edgegrasp.stages.clear) on seeded scenes of each suite, and the same scenes by
    an oracle that plans from the true poses and shapes (no perception, no calibration error), in the
    same run: objects in the bin (pipeline, oracle, their ratio; and of the objects the oracle removed,
    the share the pipeline removed too), attempts per object removed (pushes among them), how many
    attempts went to objects outside the arm's workspace or wider than the stroke (their narrowest width
    over the stroke: each must be a refusal) and how many to objects within the planner's stroke margin
    (they fit, with less room than it keeps), samples with the arm
    touching an object on the table other than the target (approach and lift; carry and return),
    returns that needed a reset, tasks stopped with an object stuck in the open hand and grasps not lifted
    because the fingers stopped at the stroke, perception + planning milliseconds per attempt (median)
    and OMPL's share and planning time (median, p95). Scenes per suite: 10 (EDGEGRASP_CLEAR_SCENES overrides;
    quick: 1), on every usable core (EDGEGRASP_CLEAR_WORKERS overrides), every suite of CLEAR_SUITES
    (EDGEGRASP_CLEAR_SUITES: a comma-separated choice); one calibrated run per suite
    (seed 0). Writes benchmarks/results/clear/ (attempts.parquet: every attempt of both, report.json)."""
    import shutil
    import tempfile
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    from edgegrasp.atomic import atomic_write_text
    from edgegrasp.recording import tables
    from edgegrasp.sim.views import env_workers, usable_cores
    from edgegrasp.stages.clear import STUCK
    from edgegrasp.stages.online import OnlineConfig, claim_run, scenario_for
    from edgegrasp.stages.pool import StagePool, run_graph
    from edgegrasp.stages.run import RunSettings

    n = 1 if quick else int(os.environ.get("EDGEGRASP_CLEAR_SCENES", "10"))
    workers = env_workers("EDGEGRASP_CLEAR_WORKERS") or usable_cores()
    chosen = os.environ.get("EDGEGRASP_CLEAR_SUITES", "").split(",") if os.environ.get("EDGEGRASP_CLEAR_SUITES") else []
    unknown = sorted(set(chosen) - set(CLEAR_SUITES))
    if unknown:
        raise ValueError(f"EDGEGRASP_CLEAR_SUITES: unknown suites {unknown}; known: {', '.join(CLEAR_SUITES)}")
    suites = tuple(x for x in CLEAR_SUITES if not chosen or x in chosen)
    rows: list[dict] = []
    report: dict[str, object] = {"scenes_per_suite": n, "workers": workers, "suites": list(suites)}
    tmp = Path(tempfile.mkdtemp(prefix="edgegrasp-bench-"))
    try:
        for suite in suites:
            online = OnlineConfig(trials=0)
            sc = scenario_for(0, online, None, suite)
            with (
                claim_run(tmp / suite, sc, RunSettings(online=online), echo=lambda s: None) as run,
                StagePool() as pool,
            ):
                run_graph(pool, str(run.root), [])
        jobs = [(str(tmp / suite), str(tmp / f"{suite}_{who}_{scene}"), who, scene)
                for suite in suites for who in ("pipeline", "oracle") for scene in range(n)]  # fmt: skip
        t0 = time.perf_counter()
        with ProcessPoolExecutor(workers, mp_context=get_context("forkserver")) as ex:
            done = list(ex.map(_clear_job, jobs))
        report["clearing_s"] = time.perf_counter() - t0
        results = {(Path(j[0]).name, j[2], j[3]): r for j, r in zip(jobs, done, strict=True)}
        for suite in suites:
            per: dict[str, dict[str, float]] = {}
            for who in ("pipeline", "oracle"):
                mine_s = [results[(suite, who, k)] for k in range(n)]
                mine = [r for res in mine_s for r in res["rows"]]
                rows += [{"suite": suite, "who": who, **r} for r in mine]
                objects = sum(res["summary"]["objects"] for res in mine_s)
                removed = sum(res["summary"]["removed"] for res in mine_s)
                attempts = sum(res["summary"]["attempts"] for res in mine_s)
                grasps = sum(r["outcome"] in ("removed", "missed", "dropped") for r in mine)  # closed on an object
                pushes = sum(r["outcome"] == "pushed" for r in mine)
                ompl = [r["motion_ms"] for r in mine if r["planner"] == "ompl" and r["motion_ms"] is not None]
                work = [(r["perceive_ms"] or 0.0) + (r["plan_ms"] or 0.0) - (r["motion_ms"] or 0.0)
                        for r in mine if r["plan_ms"] is not None]  # fmt: skip
                per[who] = {
                    "objects": objects, "removed": removed,
                    "removed_fraction": removed / objects if objects else math.nan,
                    "attempts": attempts, "attempts_per_removed": attempts / removed if removed else math.nan,
                    "grasps": grasps, "pushes": pushes,
                    "grasps_per_removed": grasps / removed if removed else math.nan,
                    "attempts_on_unreachable_or_too_wide": sum(
                        r["outcome"] not in ("refused", "pushed") and (r["too_wide"] or r["outside"]) for r in mine),
                    "attempts_within_the_stroke_margin": sum(
                        r["outcome"] not in ("refused", "pushed") and r["within_margin"] for r in mine),
                    "refusals_of_unreachable_or_too_wide": sum(
                        r["outcome"] == "refused" and (r["too_wide"] or r["outside"]) for r in mine),
                    "arm_contact_samples": sum(res["summary"]["arm_contacts_with_others"] for res in mine_s),
                    "carry_contact_samples": sum(res["summary"]["carry_contacts_with_others"] for res in mine_s),
                    "returns_reset": sum(r["return_planner"].startswith("reset") for r in mine),
                    # tasks stopped with an object jammed in the open hand; grasps not lifted, the fingers
                    # stopped at the stroke (execution.ExecutionConfig.stroke_clearance_m)
                    "tasks_stopped_stuck": sum(res["summary"]["stopped"].startswith(STUCK) for res in mine_s),
                    "grasps_at_the_stroke": sum("stopped at the stroke" in r["reason"] for r in mine),
                    "perceive_plan_ms_median": float(np.median(work)) if work else math.nan,
                    "ompl_fraction": len(ompl) / len(mine) if mine else math.nan,
                    "ompl_ms_median": float(np.median(ompl)) if ompl else math.nan,
                    "ompl_ms_p95": float(np.percentile(ompl, 95)) if ompl else math.nan,
                }  # fmt: skip
            both = [(set(results[(suite, "pipeline", k)]["removed"]), set(results[(suite, "oracle", k)]["removed"]))
                    for k in range(n)]  # fmt: skip
            by_oracle = sum(len(o) for _, o in both)
            p, o = per["pipeline"], per["oracle"]
            per["pipeline_over_oracle"] = {
                "removed": p["removed"] / o["removed"] if o["removed"] else math.nan,
                "of_oracle_removed": sum(len(p_ & o_) for p_, o_ in both) / by_oracle if by_oracle else math.nan,
            }
            report[suite] = per
            ratio = per["pipeline_over_oracle"]
            print(f"  {suite}: pipeline {p['removed']}/{p['objects']} in {p['attempts']} attempts, oracle "
                  f"{o['removed']}/{o['objects']} in {o['attempts']}; grasps per removed {p['grasps_per_removed']:.2f} "
                  f"(oracle {o['grasps_per_removed']:.2f}), pushes {p['pushes']} (oracle {o['pushes']}); "
                  f"ratio {ratio['removed']:.3f} "
                  f"(of the oracle's {ratio['of_oracle_removed']:.3f}); wrong attempts "
                  f"{p['attempts_on_unreachable_or_too_wide']}, contacts {p['arm_contact_samples']} "
                  f"(carry {p['carry_contact_samples']}), stuck {p['tasks_stopped_stuck']} (oracle "
                  f"{o['tasks_stopped_stuck']}); perceive+plan {p['perceive_plan_ms_median']:.0f} ms, "
                  f"OMPL {p['ompl_fraction']:.2f} (p95 {p['ompl_ms_p95']:.0f} ms)")  # fmt: skip
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    out_dir = _OUT["dir"] / "clear"
    out_dir.mkdir(parents=True, exist_ok=True)
    tables.write(out_dir / "attempts.parquet", tables.table({k: [r[k] for r in rows] for k in rows[0]}, {}))
    atomic_write_text(out_dir / "report.json", json.dumps(report, indent=2) + "\n")
    return report


def _narrowest_m(o) -> float:  # type: ignore[no-untyped-def]
    """An object's narrowest horizontal width (m): a cylinder's diameter, a box's width, a URDF object's
    footprint (a convex hull) across its narrowest direction (the least of its widths normal to each
    edge: rotating calipers, Toussaint 1983)."""
    if o.kind == "cylinder":
        return float(o.size_m[0])
    if o.kind != "urdf":
        return float(min(o.size_m[:2]))
    hull = np.asarray(o.geometry().footprint_O_m, float)
    e = np.roll(hull, -1, axis=0) - hull
    n = np.stack([-e[:, 1], e[:, 0]], axis=1) / np.maximum(np.linalg.norm(e, axis=1), 1e-12)[:, None]
    proj = hull @ n.T
    return float(np.min(proj.max(axis=0) - proj.min(axis=0)))


def _clear_job(job: tuple[str, str, str, int]) -> dict:  # type: ignore[type-arg]
    """One clear_table of the benchmark in a worker: (run folder, out folder, "pipeline" | "oracle",
    scene) -> {"summary", "removed" (names), "rows" (attempts, each with too_wide and outside)}."""
    import shutil

    import pyarrow.parquet as pq

    from edgegrasp.stages.clear import ClearConfig, clear_scenario, clear_table
    from edgegrasp.stages.run import Run
    from edgegrasp.stages.trial import TrialInputs

    root, out, who, scene = job
    run = Run.open(root)
    cfg = ClearConfig()
    summary = clear_table(run, out, cfg, echo=lambda s: None, scene=scene, oracle=who == "oracle")
    sc = clear_scenario(run.scenario(), cfg, scene)[0]
    inp = TrialInputs.load(run)
    stroke, margin = inp.arm.spec.gripper.stroke_m, run.settings().plan.stroke_margin_m
    top = sc.table.top_z_B_m
    rows = []
    for r in pq.read_table(Path(out) / "attempts.parquet").to_pylist():
        o = next((x for x in sc.objects if x.name == r["target"]), None)
        # wider than the stroke: its narrowest width (a URDF object's footprint across its narrowest
        # direction, not its box) does not fit between the open fingers; within the margin: it fits, but
        # with less room than the planner keeps (stroke less stroke_margin_m)
        width = _narrowest_m(o) if o is not None else math.nan
        too_wide = width > stroke
        in_margin = stroke - margin < width <= stroke
        p_B = np.array([*o.xy_B_m, top + o.size_m[2] / 2]) if o is not None else None
        outside = p_B is not None and not bool(inp.workspace.in_workspace(p_B)[0])
        rows.append({"scene": scene, **r, "too_wide": too_wide, "within_margin": in_margin, "outside": outside})
    removed = sorted({o.name for o in sc.objects} - set(summary.left))
    shutil.rmtree(out, ignore_errors=True)
    return {"summary": dataclasses.asdict(summary), "removed": removed, "rows": rows}


def _carry_job(args: tuple[str, int, str, bool, str]) -> dict:  # type: ignore[type-arg]
    """One carry trial in a worker process: (workspace folder, trial index, set, closed chain, seed) ->
    its row (stages.carry.CarryRow as a dict)."""
    import dataclasses

    from edgegrasp.planning.carry import CarryConfig
    from edgegrasp.stages import carry as C

    folder, k, which, closed, seed = args
    gate = _CARRY_GATE.get(folder)
    if gate is None:
        gate = _CARRY_GATE[folder] = C.workspace_gate(Path(folder))
    if which == "infeasible":
        trials = C.draw_infeasible(int(seed), k + 1)
    else:  # "feasible" trays ("tray_seen": planned from what the camera sees), or "box" / "box_seen":
        # boxes wider than the stroke, squeezed
        trials = C.draw_trials(int(seed), k + 1, which.split("_")[0] if which != "feasible" else "tray")
    cfg = dataclasses.replace(CarryConfig(), closed_chain=closed)
    row, _ = C.run_trial(C.carry_scenario(), trials[k], cfg, gate=gate, perceive=which.endswith("_seen"))
    return {**dataclasses.asdict(row), "closed_chain": closed, "set": which}


_CARRY_GATE: dict[str, object] = {}


def _squeeze_figures(pressed: list[dict]) -> dict[str, object]:  # type: ignore[type-arg]
    """The squeezes' force (N: median, min) and depth past the planned contact (mm: median, max)."""
    if not pressed:
        return {"squeeze_force_N": None, "squeeze_depth_mm": None}
    f, d = [r["squeeze_force_N"] for r in pressed], [r["squeeze_depth_mm"] for r in pressed]
    return {"squeeze_force_N": {"median": float(np.median(f)), "min": min(f)},
            "squeeze_depth_mm": {"median": float(np.median(d)), "max": max(d)}}  # fmt: skip


def _perceived_figures(rows: list[dict]) -> dict[str, object]:  # type: ignore[type-arg]
    """What the camera got wrong about the carried boxes: start x, y error (mm), largest size error (mm),
    yaw error (deg): median and max over the trials that saw one."""
    out: dict[str, object] = {}
    for key in ("perceived_xy_err_mm", "perceived_size_err_mm", "perceived_yaw_err_deg"):
        xs = [r[key] for r in rows if r[key] is not None]
        out[key] = {"median": float(np.median(xs)), "max": max(xs)} if xs else None
    out["not_seen"] = sum(r["stage"] == "perceive" for r in rows)
    return out


def bench_carry(quick: bool) -> dict[str, object]:
    """Two-arm carrying (edgegrasp.stages.carry) in PyBullet: 100 seeded feasible carries (draw_trials:
    handled trays moved up to 16 cm and turned up to 10 degrees) and 50 seeded infeasible ones
    (draw_infeasible: start or goal out of reach, trays too long or too short for two hands, boards too
    low to press), and,
    side by side, the same feasible carries without the closed chain (each arm straight in joint space
    between each leg's ends: the baseline the constraint is measured against). Figures: success (at the
    goal within 1 cm and 3 degrees, never dropped) of all feasible and of the planned ones; the hands'
    relative pose during the carry (per-carry median, p95 and max: their median and worst over the
    carries, mm and degrees); the final object error; the internal force peak; infeasible refused
    before any motion (each with its stage and reason); planning ms (median, p95). Trials: 100 + 50
    (EDGEGRASP_CARRY_TRIALS scales the feasible count, the infeasible half of it; quick: 4 + 5), on
    every usable core. Also 40 seeded boxes wider than the stroke (draw_trials "box", squeezed between the
    hands force-limited; EDGEGRASP_CARRY_BOXES, quick: 2): the same figures and the squeeze's force and
    depth; and the same boxes, and the first 40 trays, planned from what the carry cell's camera sees
    (run_trial perceive): the perceived start, size and yaw errors; and 40 seeded bars (their ends
    pressed: no pinch reaches them), from the truth and from the camera. Writes benchmarks/results/carry/
    (trials.parquet, report.json)."""
    import tempfile
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    import pyarrow as pa

    from edgegrasp.atomic import atomic_write_text
    from edgegrasp.recording import tables
    from edgegrasp.sim.views import usable_cores
    from edgegrasp.stages.carry import analyse_workspace

    n = 4 if quick else int(os.environ.get("EDGEGRASP_CARRY_TRIALS", "100"))
    m = 5 if quick else max(5, n // 2)
    nb = 2 if quick else int(os.environ.get("EDGEGRASP_CARRY_BOXES", "40"))
    workers = usable_cores()
    with tempfile.TemporaryDirectory(prefix="edgegrasp-carry-") as tmp:
        folder = str(analyse_workspace(Path(tmp) / "workspace"))
        jobs = [(folder, k, "feasible", True, "0") for k in range(n)]
        jobs += [(folder, k, "infeasible", True, "0") for k in range(m)]
        jobs += [(folder, k, "feasible", False, "0") for k in range(n)]
        sets = ("box", "box_seen", "tray_seen", "bar", "bar_seen")
        jobs += [(folder, k, which, True, "0") for which in sets for k in range(nb)]
        with ProcessPoolExecutor(workers, mp_context=get_context("forkserver")) as ex:
            rows = list(ex.map(_carry_job, jobs))
    out_dir = _OUT["dir"] / "carry"
    tables.write(out_dir / "trials.parquet", pa.Table.from_pylist(rows))

    def figures(rs: list[dict]) -> dict[str, object]:  # type: ignore[type-arg]
        done = [r for r in rs if r["planned"]]

        def f(k: str) -> list[float]:
            return [r[k] for r in done if r[k] is not None]

        def q(xs: list[float], p: float) -> float | None:
            return float(np.percentile(xs, p)) if xs else None

        def spread(key: str) -> dict[str, float | None]:  # per-carry median, p95, max -> over the carries
            return {"median_of_medians": q(f(f"{key}_median_{u(key)}"), 50),
                    "worst_median": max(f(f"{key}_median_{u(key)}"), default=None),
                    "p95_of_p95": q(f(f"{key}_p95_{u(key)}"), 95),
                    "max": max(f(f"{key}_max_{u(key)}"), default=None)}  # fmt: skip

        def u(key: str) -> str:
            return "mm" if "pos" in key else "deg"

        ms = [r["plan_ms"] for r in rs if r["plan_ms"] is not None]
        return {
            "trials": len(rs), "planned": len(done), "succeeded": sum(r["success"] for r in rs),
            "success_fraction": sum(r["success"] for r in rs) / len(rs) if rs else None,
            "success_fraction_of_planned": sum(r["success"] for r in done) / len(done) if done else None,
            "dropped": sum(r["dropped"] for r in rs),
            "rel_pos_err_mm": spread("rel_pos_err"), "rel_rot_err_deg": spread("rel_rot_err"),
            "final_pos_err_mm": {"median": q(f("final_pos_err_mm"), 50),
                                 "max": max(f("final_pos_err_mm"), default=None)},
            "final_rot_err_deg": {"median": q(f("final_rot_err_deg"), 50),
                                  "max": max(f("final_rot_err_deg"), default=None)},
            "internal_force_peak_N": {"median": q(f("internal_force_peak_N"), 50),
                                      "max": max(f("internal_force_peak_N"), default=None)},
            "plan_ms": {"median": q(ms, 50), "p95": q(ms, 95)},
            "failures": sorted({f"{r['stage']}: {r['reason'][:90]}" for r in rs if not r["success"]}),
        }  # fmt: skip

    feasible = [r for r in rows if r["set"] == "feasible" and r["closed_chain"]]
    baseline = [r for r in rows if r["set"] == "feasible" and not r["closed_chain"]]
    infeasible = [r for r in rows if r["set"] == "infeasible"]
    boxes = [r for r in rows if r["set"] == "box"]
    pressed = [r for r in boxes if r["squeeze_force_N"] is not None]
    seen = [r for r in rows if r["set"] == "box_seen"]
    trays_seen = [r for r in rows if r["set"] == "tray_seen"]
    bars = [r for r in rows if r["set"] == "bar"]
    bars_seen = [r for r in rows if r["set"] == "bar_seen"]
    refused = {c: [f"{r['stage']}: {r['reason'][:100]}" for r in infeasible if r["expect"] == c]
               for c in sorted({r["expect"] for r in infeasible})}  # fmt: skip
    report = {
        "trials": {"feasible": n, "infeasible": m}, "workers": workers,
        "closed_chain": figures(feasible), "joint_space_baseline": figures(baseline),
        "squeezed_boxes": {**figures(boxes), "boxes": nb, **_squeeze_figures(pressed)},
        "squeezed_boxes_perceived": {**figures(seen), **_perceived_figures(seen)},
        "trays_perceived": {**figures(trays_seen), **_perceived_figures(trays_seen)},
        "bars_pressed": {**figures(bars), **_squeeze_figures([r for r in bars if r["squeeze_force_N"] is not None])},
        "bars_perceived": {**figures(bars_seen), **_perceived_figures(bars_seen)},
        "infeasible": {"refused_before_motion": sum(not r["planned"] for r in infeasible), "of": len(infeasible),
                       "by_kind": refused,
                       "plan_ms_median": float(np.median([r["plan_ms"] for r in infeasible])) if infeasible else None},
    }  # fmt: skip
    atomic_write_text(out_dir / "report.json", json.dumps(report, indent=2) + "\n")
    c, b = report["closed_chain"], report["joint_space_baseline"]
    print(f"  feasible: {c['succeeded']}/{n} carried ({c['planned']} planned); hands {c['rel_pos_err_mm']} mm; "
          f"baseline {b['succeeded']}/{n}, hands {b['rel_pos_err_mm']} mm; infeasible refused "
          f"{report['infeasible']['refused_before_motion']}/{m}; plan {c['plan_ms']} ms")  # fmt: skip
    x = report["squeezed_boxes"]
    print(f"  boxes squeezed: {x['succeeded']}/{nb} carried ({x['planned']} planned); hands {x['rel_pos_err_mm']} mm; "
          f"force {x['squeeze_force_N']} N, peak {x['internal_force_peak_N']} N")  # fmt: skip
    z = report["bars_pressed"]
    print(f"  bars pressed at their ends: {z['succeeded']}/{nb} carried ({z['planned']} planned); hands "
          f"{z['rel_pos_err_mm']} mm")  # fmt: skip
    for key, what in (("squeezed_boxes_perceived", "boxes"), ("trays_perceived", "trays"), ("bars_perceived", "bars")):
        y = report[key]
        print(f"  {what} from the camera: {y['succeeded']}/{nb} carried ({y['planned']} planned); "
              f"start {y['perceived_xy_err_mm']} mm, size {y['perceived_size_err_mm']} mm")  # fmt: skip
    return report


# Published maximum reach, and the point each maker measures it to (from the shoulder, axes 1 and 2):
# Franka Emika, "Panda datasheet" (2019): reach 855 mm (to the flange, panda_link8);
# KUKA, "LBR iiwa" specification (2016): LBR iiwa 14 R820 820 mm, LBR iiwa 7 R800 800 mm (to the wrist
# point A6: pybullet_data's kuka_iiwa/model.urdf has the R820's 0.42 + 0.40 m links, so it is compared
# with the R820's figure; the issue's R800 figure is listed beside it);
# Universal Robots, "UR5e technical specifications": reach 850 mm (the point is not given);
# UFACTORY, "xArm 6 specifications": reach 700 mm (the point is not given).
PUBLISHED_REACH = {
    "panda": [("panda_link8", 0.855, "Franka Panda datasheet, to the flange")],
    "iiwa": [
        ("lbr_iiwa_link_6", 0.820, "KUKA LBR iiwa 14 R820, to the wrist point A6 (this URDF's geometry)"),
        ("lbr_iiwa_link_6", 0.800, "KUKA LBR iiwa 7 R800 (the issue's figure; other link lengths)"),
    ],
    "ur5e": [
        ("tip", 0.850, "UR5e technical specifications, to the flange"),
        ("link5", 0.850, "... to the wrist-2 centre"),
        ("link4", 0.850, "... to the wrist-1 centre"),
    ],
    "xarm6": [
        ("tip", 0.700, "UFACTORY xArm 6 specifications, to the flange"),
        ("link5", 0.700, "... to the wrist centre"),
    ],
}


def _arm_chains(tmp: Path) -> dict[str, tuple[object, str, str, str]]:
    """name -> (chain, urdf for TRAC-IK, its base, its tip). The Panda and the UR5e go to TRAC-IK as our
    canonical chain URDF: pytracik 0.0.3 reads pybullet_data's panda.urdf joint limits as [0, 0] (its
    <safety_controller> elements), and the UR5e exists here only as its DH table."""
    import pybullet_data

    from edgegrasp.arm.chain import chain_from_urdf, chain_tip_frame, chain_urdf
    from edgegrasp.arm.dh import ur5e_chain

    data = Path(pybullet_data.getDataPath())
    out: dict[str, tuple[object, str, str, str]] = {}
    for name, rel, base, tip in (
        ("panda", "franka_panda/panda.urdf", "panda_link0", "panda_link8"),
        ("iiwa", "kuka_iiwa/model.urdf", "lbr_iiwa_link_0", "lbr_iiwa_link_7"),
        ("xarm6", "xarm/xarm6_robot.urdf", "link_base", "link6"),
    ):
        chain = chain_from_urdf(data / rel, base, tip)
        urdf = str(data / rel)
        if name == "panda":
            urdf = str(tmp / "panda_chain.urdf")
            Path(urdf).write_text(chain_urdf(chain))
        out[name] = (chain, urdf, base, chain_tip_frame(chain) if name == "panda" else tip)
    ur = ur5e_chain()
    (tmp / "ur5e.urdf").write_text(chain_urdf(ur))
    out["ur5e"] = (ur, str(tmp / "ur5e.urdf"), ur.base_link, chain_tip_frame(ur))
    return out


def _ik_side_by_side(model, fk, urdf: str, base: str, tip: str, n: int, cfg, seed: int) -> dict[str, object]:  # type: ignore[no-untyped-def]
    """Ours and TRAC-IK on the same n poses (FK of uniform q) from the same uniform seeds; success: the
    returned joints' pose within 1e-5 m and 1e-5 rad of the target (our FK) and within 5 ms."""
    from trac_ik import TracIK

    from edgegrasp.frames import pose_error

    lo, hi = model.lower_rad, model.upper_rad
    rng = np.random.default_rng(seed)
    targets = [fk(q) for q in rng.uniform(lo, hi, (n, len(lo)))]
    seeds = rng.uniform(lo, hi, (n, len(lo)))
    budget_ms = cfg.timeout_ms
    tk = TracIK(base, tip, urdf, timeout=budget_ms * 1e-3, epsilon=1e-5)
    for q in np.random.default_rng(1).uniform(lo, hi, (50, len(lo))):  # warm both up
        solve_ik(model, fk(q), None, cfg)
        X = fk(q)
        tk.ik(X[:3, 3], X[:3, :3], seed_jnt_values=q)
    rows: dict[str, dict[str, list[float]]] = {"ours": {"ms": [], "ok": []}, "trac_ik": {"ms": [], "ok": []}}
    for i in range(n):
        X = targets[i]
        t0 = time.perf_counter()
        res = solve_ik(model, X, seeds[i], cfg, np.random.default_rng([seed, i]))
        dt = (time.perf_counter() - t0) * 1e3
        rot, dist = pose_error(fk(res.q_rad), X)
        rows["ours"]["ms"].append(dt)
        rows["ours"]["ok"].append(float(dist < 1e-5 and rot < 1e-5 and dt <= budget_ms))
        t0 = time.perf_counter()
        q = tk.ik(X[:3, 3], X[:3, :3], seed_jnt_values=seeds[i])
        dt = (time.perf_counter() - t0) * 1e3
        ok = False
        if q is not None:
            rot, dist = pose_error(fk(np.asarray(q, dtype=float)), X)
            ok = dist < 1e-5 and rot < 1e-5 and dt <= budget_ms
        rows["trac_ik"]["ms"].append(dt)
        rows["trac_ik"]["ok"].append(float(ok))
    out: dict[str, object] = {"poses": n, "budget_ms": budget_ms}
    for who, r in rows.items():
        ms = np.array(r["ms"])
        out[who] = {"success_rate": float(np.mean(r["ok"])), "median_ms": float(np.median(ms)),
                    "p95_ms": float(np.percentile(ms, 95))}  # fmt: skip
    ours, tk_ = out["ours"], out["trac_ik"]
    out["solve_rate_ours_minus_trac_ik"] = ours["success_rate"] - tk_["success_rate"]  # type: ignore[index]
    out["median_time_ours_over_trac_ik"] = ours["median_ms"] / tk_["median_ms"]  # type: ignore[index]
    return out


def bench_arms(quick: bool) -> dict[str, object]:
    """Any arm (issue 20): per arm, IK on TRAC-IK's protocol beside TRAC-IK itself (pytracik, 'Speed',
    5 ms, 1e-5), the outer reach against the maker's figure, and the 7-DOF Panda's workspace sampled at
    12 M configurations: vectorised PoE against a per-configuration Pinocchio loop, and the whole
    analysis."""
    import tempfile

    import pinocchio as pin

    from edgegrasp.arm.chain import fk_X_BE, outer_reach_m, point_columns
    from edgegrasp.arm.ik import chain_ik_config
    from edgegrasp.arm.model import ChainModel
    from edgegrasp.arm.urdf import arm_urdf

    n = 1000 if quick else 10_000
    out: dict[str, object] = {}
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        # arm.md's arm: closed form + DLS against TRAC-IK on the URDF we generate
        (tmp / "edgegrasp.urdf").write_text(arm_urdf(default_arm("right")))
        arm = ArmModel(default_arm("right"))
        ik = {"edgegrasp_right": _ik_side_by_side(arm, arm.fk, str(tmp / "edgegrasp.urdf"), "right_base",
                                                  "right_tcp", n, IkConfig(timeout_ms=5.0), 2024)}  # fmt: skip
        reach: dict[str, object] = {}
        for name, (chain, urdf, base, tip) in _arm_chains(tmp).items():
            model = ChainModel(chain)  # type: ignore[arg-type]
            ik[name] = _ik_side_by_side(
                model, lambda q, c=chain: fk_X_BE(c, q), urdf, base, tip, n, chain_ik_config(timeout_ms=5.0), 2027
            )  # fmt: skip  (2024 tuned it)
            rows = []
            for point, published, source in PUBLISHED_REACH[name]:
                link = None if point == "tip" else point
                r = outer_reach_m(chain, link, samples=200_000 if quick else 1_000_000)  # type: ignore[arg-type]
                rows.append({"point": point, "reach_m": r, "published_m": published, "source": source,
                             "error_pct": 100 * (r - published) / published})  # fmt: skip
            reach[name] = rows
            print(
                f"  {name}: ik ours {ik[name]['ours']} trac-ik {ik[name]['trac_ik']}; reach "  # type: ignore[index]
                + ", ".join(f"{r['point']} {1e3 * r['reach_m']:.1f} mm ({r['error_pct']:+.1f} %)" for r in rows)
            )  # type: ignore[index]
        out["ik"] = ik
        out["reach"] = reach
        # 7-DOF workspace speed: the Panda's flange, 12 M samples
        panda = _arm_chains(tmp)["panda"][0]
        m = 1_000_000 if quick else 12_000_000
        chunk = 500_000
        rng = np.random.default_rng(0)
        lo, hi = panda.lower_rad, panda.upper_rad  # type: ignore[attr-defined]
        t_vec = 0.0
        for start in range(0, m, chunk):
            Q = rng.uniform(lo, hi, (min(chunk, m - start), 7)).astype(np.float32)
            t0 = time.perf_counter()
            point_columns(panda, Q)  # type: ignore[arg-type]
            t_vec += time.perf_counter() - t0
        pm = pin.buildModelFromUrdf(str(Path(_pybullet_data()) / "franka_panda/panda.urdf"))
        pd = pm.createData()
        fid = pm.getFrameId("panda_link8")
        qn = pin.neutral(pm)
        Q = rng.uniform(lo, hi, (m, 7))
        t0 = time.perf_counter()
        for i in range(m):
            qn[:7] = Q[i]
            pin.forwardKinematics(pm, pd, qn)
            pin.updateFramePlacement(pm, pd, fid)
        t_loop = time.perf_counter() - t0
        from edgegrasp.workspace.run import run_workspace
        from edgegrasp.workspace.sampling import WorkspaceConfig

        t0 = time.perf_counter()
        run_workspace("right", WorkspaceConfig(samples=m, point="tcp"), tmp / "ws", None, 2, plots=False,
                      chain=panda)  # type: ignore[arg-type]  # fmt: skip
        t_full = time.perf_counter() - t0
    out["workspace_7dof"] = {
        "arm": "panda (flange)",
        "samples": m,
        "vectorised_fk_s": t_vec,
        "pinocchio_loop_fk_s": t_loop,
        "speedup": t_loop / t_vec,
        "whole_analysis_s": t_full,
    }
    print(f"  panda workspace {m:,}: vectorised {t_vec:.1f} s, pinocchio loop {t_loop:.1f} s "
          f"(x{t_loop / t_vec:.1f}), whole analysis {t_full:.1f} s")  # fmt: skip
    return out


def _pybullet_data() -> str:
    import pybullet_data

    return str(pybullet_data.getDataPath())


def bench_cooperative_fit(quick: bool) -> dict[str, object]:
    """The cooperative workspace's fitted area against its cells' (workspace/dual.py), per layer with
    at least 0.01 m^2 of cells, at 500,000 and 12,000,000 samples per arm (the auto grid: 2-2.5 cm and
    5 mm cells), for the wrist centre and the TCP."""
    import tempfile

    from edgegrasp.workspace.run import run_workspace
    from edgegrasp.workspace.sampling import WorkspaceConfig

    out: dict[str, object] = {}
    for point in ("wrist", "tcp"):
        for n in (500_000,) if quick else (500_000, 12_000_000):
            with tempfile.TemporaryDirectory() as tmp:
                cfg = WorkspaceConfig(samples=n, point=point)
                run_workspace("dual", cfg, Path(tmp) / "ws", None, 2, plots=False)
                d = json.loads((Path(tmp) / "ws" / "dual" / "summary.json").read_text())
            a, f = np.array(d["area_m2"]), np.array(d["area_fit_m2"])
            m = a >= 0.01
            r = f[m] / a[m]
            key = f"{point}_{n}"
            out[key] = {"grid_cell_m": d["grid_cell_m"], "layers": int(m.sum()), "median_ratio": float(np.median(r)),
                        "p10_ratio": float(np.percentile(r, 10)), "p90_ratio": float(np.percentile(r, 90)),
                        "min_ratio": float(r.min()), "max_ratio": float(r.max())}  # fmt: skip
            print(f"  cooperative fit, {point}, {n:,} samples per arm: {out[key]}")
    return out


BENCHMARKS: dict[str, Callable[[bool], dict[str, object]]] = {
    "ik_tracik": bench_ik_tracik,
    "fk_vectorised": bench_fk_vectorised,
    "workspace": bench_workspace,
    "workspace_memory": bench_workspace_memory,
    "capture": bench_capture,
    "perception": bench_perception,
    "perception_eval": bench_perception_eval,
    "suites": bench_suites,
    "real_frame": bench_real_frame,
    "robustness": bench_robustness,
    "grasp": bench_grasp,
    "replay": bench_replay,
    "batch": bench_batch,
    "prefect_overhead": bench_prefect_overhead,
    "clear": bench_clear,
    "carry": bench_carry,
    "arms": bench_arms,
    "cooperative_fit": bench_cooperative_fit,
}


_OUT = {"dir": Path("benchmarks/results")}  # main()'s --out: where the benchmarks' folders of figures go


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    parser.add_argument("--only", default="", help="comma-separated benchmark names: " + ", ".join(BENCHMARKS))
    parser.add_argument("--quick", action="store_true", help="smaller sizes, for a smoke run")
    args = parser.parse_args(argv)
    names = [n for n in args.only.split(",") if n] or list(BENCHMARKS)
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        print(f"benchmarks: unknown benchmark(s) {unknown}; known: {list(BENCHMARKS)}", file=sys.stderr)
        return 2
    env = _environment()
    _OUT["dir"] = args.out
    for name in names:
        print(f"{name}:")
        t0 = time.perf_counter()
        figures = BENCHMARKS[name](args.quick)
        record = {
            "benchmark": name,
            "quick": args.quick,
            "wall_s": time.perf_counter() - t0,
            "environment": env,
            **figures,
        }
        path = atomic_write_text(args.out / f"{name}.json", json.dumps(record, indent=2) + "\n")
        print(f"  -> {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
