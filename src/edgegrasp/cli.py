"""The ``edgegrasp`` command line. Angles are radians and lengths metres unless a flag says otherwise.

Every command prints JSON on stdout (or a short report for ``demo``). Bad input gives one line on
stderr, ``edgegrasp: error: ...``, and exit status 2; never a traceback.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from edgegrasp.scenario import SUITE_NAMES

app = typer.Typer(
    name="edgegrasp",
    help="Vision-guided grasping with a 6-DOF humanoid arm (screw-theory kinematics, calibration, "
    "perception, workspace analysis), simulated in PyBullet. Radians and metres unless a flag says otherwise.",
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

MAX_WORKSPACE_SAMPLES = 10_000_000_000
SEED_MAX = 2**63 - 1  # numpy seeds are taken as 64-bit words; a larger one overflows after minutes of work
ArmOpt = Annotated[str, typer.Option("--arm", help="Which arm: right or left (each in its own base frame B).")]
UrdfOpt = Annotated[
    Path | None, typer.Option("--urdf", help="Any serial arm: a URDF file (with --base and --tip) instead of arm.md's.")
]
LiveOpt = Annotated[
    bool, typer.Option("--live", help="Stream the recordings to Foxglove while running (ws://127.0.0.1:PORT).")
]
LivePortOpt = Annotated[int, typer.Option("--live-port", help="--live's port (0: any free one).", min=0, max=65535)]
LiveWaitOpt = Annotated[
    float, typer.Option("--live-wait", help="--live: wait up to this many s for Foxglove to subscribe first.")
]
BaseOpt = Annotated[str, typer.Option("--base", help="With --urdf: the chain's base link (its frame is B).")]
TipOpt = Annotated[str, typer.Option("--tip", help="With --urdf: the chain's tip link (the pose FK and IK speak of).")]


class InputError(ValueError):
    """Bad user input: reported in one line with exit status 2."""


def _floats(text: str, n: int, what: str) -> np.ndarray:
    """Parse n numbers separated by spaces or commas, e.g. "0.3 0.4 0.5"."""
    parts = text.replace(",", " ").split()
    try:
        vals = np.array([float(p) for p in parts])
    except ValueError:
        raise InputError(f"{what}: expected {n} numbers, got {text!r}") from None
    if vals.shape != (n,):
        raise InputError(f"{what}: expected {n} numbers, got {len(vals)} in {text!r}")
    if not np.all(np.isfinite(vals)):
        raise InputError(f"{what}: values must be finite, got {text!r}")
    return vals


def _arm_model(arm: str):  # type: ignore[no-untyped-def]
    from edgegrasp.arm.model import ArmModel
    from edgegrasp.arm.spec import SIDES, default_arm

    if arm not in SIDES:
        raise InputError(f"--arm: unknown arm {arm!r}; expected 'right' or 'left'")
    return ArmModel(default_arm(arm))


def _chain(urdf: Path | None, base: str, tip: str):  # type: ignore[no-untyped-def]
    """The SerialChain of --urdf/--base/--tip, or None without --urdf (ChainError: one line, exit 2)."""
    if urdf is None:
        if base or tip:
            raise InputError("--base and --tip need --urdf FILE")
        return None
    if not base or not tip:
        raise InputError("--urdf needs --base LINK and --tip LINK (the chain's first and last links)")
    from edgegrasp.arm.spec import ArmSpec

    return ArmSpec.from_urdf(urdf, base, tip)


def _chain_json(chain) -> dict[str, object]:  # type: ignore[no-untyped-def]
    return {"urdf": chain.source, "base": chain.base_link, "tip": chain.tip_link,
            "joints": list(chain.joint_names), "notes": list(chain.notes)}  # fmt: skip


def _pose_json(X: np.ndarray) -> dict[str, object]:
    from edgegrasp.frames import R_to_quat_xyzw, R_to_rpy

    return {
        "X": X.tolist(),
        "xyz_m": X[:3, 3].tolist(),
        "quat_xyzw": R_to_quat_xyzw(X[:3, :3]).tolist(),
        "rpy_rad": R_to_rpy(X[:3, :3]).tolist(),
    }


def _run_root(run: Path) -> Path:
    """A --run directory that exists (checked before its lock is taken beside it)."""
    from edgegrasp.recording.layout import RunDir

    return RunDir.open(run).root


def _print(obj: object) -> None:
    sys.stdout.write(json.dumps(obj, indent=2) + "\n")


@app.command()
def fk(
    q: Annotated[
        str, typer.Option("--q", help='Joint values in rad (m if prismatic), e.g. "0.3 0.4 0.5 1.0 -0.2 0.6".')
    ],
    arm: ArmOpt = "right",
    ignore_limits: Annotated[bool, typer.Option(help="Accept angles outside the joint limits.")] = False,
    urdf: UrdfOpt = None,
    base: BaseOpt = "",
    tip: TipOpt = "",
) -> None:
    """Forward kinematics: the TCP pose X_BG and the wrist centre p_BF for joint angles q (or, with
    --urdf, the tip pose X_BE of any serial chain and every link's pose)."""
    from edgegrasp.arm.kinematics import fk_p_BF

    chain = _chain(urdf, base, tip)
    if chain is not None:
        from edgegrasp.arm.chain import fk_X_BE, link_poses

        q_c = _floats(q, chain.n_joints, "--q")
        try:
            chain.check_q(q_c, within_limits=not ignore_limits)
        except ValueError as exc:
            raise InputError(f"--q: {exc} (use --ignore-limits to evaluate anyway)") from None
        links = link_poses(chain, q_c)
        xyz = {n: X[:3, 3].tolist() for n, X in zip(chain.link_names, links, strict=False)}
        _print({**_chain_json(chain), "q": q_c.tolist(), "X_BE": _pose_json(fk_X_BE(chain, q_c)), "links_xyz_m": xyz})
        return
    model = _arm_model(arm)
    q_rad = _floats(q, 6, "--q")
    try:
        model.spec.check_q(q_rad, within_limits=not ignore_limits)
    except ValueError as exc:
        raise InputError(f"--q: {exc} (use --ignore-limits to evaluate anyway)") from None
    X_BG = model.fk(q_rad)
    _print(
        {
            "arm": arm,
            "q_rad": q_rad.tolist(),
            "X_BG": _pose_json(X_BG),
            "p_BF_m": fk_p_BF(model.spec, q_rad).tolist(),
        }
    )


@app.command()
def ik(
    xyz: Annotated[str, typer.Option("--xyz", help='TCP position in B, m: "x y z".')],
    rpy: Annotated[str, typer.Option("--rpy", help='TCP orientation in B, URDF roll-pitch-yaw, rad: "r p y".')] = "",
    arm: ArmOpt = "right",
    mode: Annotated[str, typer.Option(help="pose (position + orientation) or position (position only).")] = "pose",
    method: Annotated[str, typer.Option(help="auto (closed form + DLS) or dls (damped least squares only).")] = "auto",
    seed_q: Annotated[str, typer.Option("--seed-q", help="Initial guess, six angles in rad (default mid-range).")] = "",
    timeout_ms: Annotated[float, typer.Option(help="Wall-clock budget in milliseconds.")] = 5.0,
    seed: Annotated[int, typer.Option(help="Seed of the random restarts.", min=0, max=SEED_MAX)] = 0,
    urdf: UrdfOpt = None,
    base: BaseOpt = "",
    tip: TipOpt = "",
) -> None:
    """Inverse kinematics: joint angles that put the TCP at the pose (xyz, rpy); with --urdf, the tip of
    any serial chain (damped least squares with restarts; a 7-DOF arm's result names its start)."""
    from edgegrasp.arm.ik import IkConfig, chain_ik_config, solve_ik
    from edgegrasp.frames import make_X, rpy_to_R

    chain = _chain(urdf, base, tip)
    if chain is not None:
        from edgegrasp.arm.model import ChainModel

        model = ChainModel(chain)
    else:
        model = _arm_model(arm)
    if mode not in ("pose", "position"):
        raise InputError(f"--mode: unknown mode {mode!r}; expected 'pose' or 'position'")
    if mode == "pose" and not rpy:
        raise InputError("--rpy is required in pose mode (or use --mode position)")
    p = _floats(xyz, 3, "--xyz")
    R = rpy_to_R(_floats(rpy, 3, "--rpy")) if rpy else np.eye(3)
    q0 = _floats(seed_q, len(model.lower_rad), "--seed-q") if seed_q else None
    if chain is not None:
        cfg = chain_ik_config(mode=mode, method="dls", timeout_ms=timeout_ms, seed=seed)
        home = model.fk(0.5 * (model.lower_rad + model.upper_rad))
        solve_ik(model, home, None, cfg)  # pays the first call's one-time costs (~10 ms) outside the budget
        res = solve_ik(model, make_X(R, p), q0, cfg)
        _print(
            {**_chain_json(chain), "mode": mode, **res.to_json_dict(), "X_BE_reached": _pose_json(model.fk(res.q_rad))}
        )
        return
    cfg = IkConfig(mode=mode, method=method, timeout_ms=timeout_ms, seed=seed)  # type: ignore[arg-type]
    res = solve_ik(model, make_X(R, p), q0, cfg)
    out = {"arm": arm, "mode": mode, **res.to_json_dict(), "X_BG_reached": _pose_json(model.fk(res.q_rad))}
    _print(out)


@app.command("grasp-ik")
def grasp_ik(
    xyz: Annotated[str, typer.Option("--xyz", help='Grasp point (TCP target) in B, m: "x y z".')],
    yaw: Annotated[float, typer.Option("--yaw", help="Object yaw about z_B, rad (fingers close across it).")] = 0.0,
    symmetry: Annotated[
        str, typer.Option(help="parallel (yaw, yaw+pi), box (+pi/2 too) or cylinder (any yaw).")
    ] = "parallel",
    max_tilt_deg: Annotated[float, typer.Option(help="Largest approach tilt from vertical, degrees.")] = 45.0,
    arm: ArmOpt = "right",
) -> None:
    """Best feasible grasp of the family (approach tilt, yaw symmetries) at a point, or why none."""
    from edgegrasp.arm.ik import GraspFamilyConfig, solve_grasp_ik

    model = _arm_model(arm)
    if symmetry not in ("parallel", "box", "cylinder"):
        raise InputError(f"--symmetry: unknown {symmetry!r}; expected parallel, box or cylinder")
    if not (0.0 <= max_tilt_deg <= 90.0):
        raise InputError(f"--max-tilt-deg must be within [0, 90], got {max_tilt_deg}")
    cfg = GraspFamilyConfig(max_tilt_rad=math.radians(max_tilt_deg))
    res = solve_grasp_ik(model, _floats(xyz, 3, "--xyz"), yaw, symmetry, cfg)  # type: ignore[arg-type]
    _print({"arm": arm, "symmetry": symmetry, **res.to_json_dict()})


def _is_our_urdf(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(64).startswith(b'<robot name="edgegrasp_')
    except OSError:
        return False


@app.command()
def urdf(
    out: Annotated[Path, typer.Option("--out", help="Where to write the URDF file.")],
    variant: Annotated[str, typer.Option(help="arm (one arm with gripper) or torso (both arms).")] = "arm",
    arm: ArmOpt = "right",
) -> None:
    """Write the URDF generated from the arm spec (the file PyBullet and Pinocchio load)."""
    from edgegrasp.arm.spec import SIDES, default_arm
    from edgegrasp.arm.urdf import arm_urdf, torso_urdf, write_urdf

    if variant not in ("arm", "torso"):
        raise InputError(f"--variant: unknown {variant!r}; expected arm or torso")
    if arm not in SIDES:
        raise InputError(f"--arm: unknown arm {arm!r}; expected 'right' or 'left'")
    text = arm_urdf(default_arm(arm)) if variant == "arm" else torso_urdf()
    if out.is_dir() or (out.exists() and not _is_our_urdf(out)):
        raise InputError(f"--out {out} exists and is not a URDF written by edgegrasp; refusing to replace it")
    try:
        path = write_urdf(text, out)
    except OSError as exc:
        raise InputError(f"--out: cannot write {out}: {exc.strerror}") from None
    _print({"urdf": str(path), "variant": variant, "bytes": len(text)})


@app.command()
def workspace(
    samples: Annotated[
        int,
        typer.Option(
            help="Monte Carlo joint samples per arm (the paper: up to 12,000,000; at most 10,000,000,000: memory "
            "stays flat, time grows with N).",
            min=1,
            max=MAX_WORKSPACE_SAMPLES,
        ),
    ] = 500_000,
    seed: Annotated[int, typer.Option(help="Seed; chunk i draws from rng([seed, i]).", min=0, max=SEED_MAX)] = 0,
    out: Annotated[Path, typer.Option("--out", help="Output folder (replaced atomically when done).")] = Path(
        "recordings/workspace"
    ),
    arm: Annotated[
        str, typer.Option(help="right, left or dual (both arms and their cooperative workspace).")
    ] = "right",
    point: Annotated[
        str,
        typer.Option(help="Reference point: wrist (centre F, the paper's) or tcp; with --urdf: tip or a link's name."),
    ] = "",
    layers: Annotated[int, typer.Option(help="z layers of equal height.", min=1, max=1000)] = 25,
    sectors: Annotated[int, typer.Option(help="Fan sectors per layer.", min=3, max=7200)] = 120,
    fit: Annotated[
        str, typer.Option(help="auto (breakpoints and degrees by held-out error) or paper (3 pieces).")
    ] = "auto",
    pseudo_factor: Annotated[float, typer.Option(help="Pseudo-boundary threshold / median neighbour distance.")] = 3.0,
    chunk_size: Annotated[
        int,
        typer.Option(
            help="Samples per cached chunk (0: automatic; at most 20,000,000: a chunk is in memory at once, "
            "~100 bytes a sample).",
            min=0,
            max=20_000_000,
        ),
    ] = 0,
    workers: Annotated[int, typer.Option(help="Threads sampling chunks.", min=1, max=64)] = 2,
    cache: Annotated[Path | None, typer.Option(help="Chunk cache folder (default: ~/.cache/edgegrasp).")] = None,
    keep_points: Annotated[bool, typer.Option(help="Also write the cloud as Parquet and MCAP (large).")] = False,
    reach: Annotated[bool, typer.Option(help="Compute the grasp-reachability map on the table plane.")] = True,
    plots: Annotated[bool, typer.Option(help="Write the PNG plots.")] = True,
    prefect: Annotated[
        bool, typer.Option(help="Run as the Prefect flow 'workspace' (tasks cached by Prefect).")
    ] = False,
    urdf: UrdfOpt = None,
    base: BaseOpt = "",
    tip: TipOpt = "",
) -> None:
    """Monte Carlo workspace analysis: boundaries, fits, areas, volume, convergence, dual arm, reachability
    (with --urdf: of any serial chain's tip or one of its links; no dual arm, no grasp reachability)."""
    from edgegrasp.workspace.run import ReachConfig, arm_specs
    from edgegrasp.workspace.sampling import WorkspaceConfig
    from edgegrasp.workspace.store import ChunkStore, default_store_dir

    chain = _chain(urdf, base, tip)
    if chain is not None:
        if prefect:
            raise InputError("--urdf runs without --prefect (the workspace flow analyses arm.md's arms)")
        point = "tcp" if point in ("", "tip", "tcp", chain.tip_link) else f"link:{point}"
        reach = False
        from edgegrasp.workspace.sampling import chain_point

        chain_point(chain, point)  # a point that is not on the chain: one line, exit 2
    elif arm not in ("right", "left", "dual"):
        raise InputError(f"--arm: unknown arm {arm!r}; expected right, left or dual")
    point = point or "wrist"
    if workers < 1:
        raise InputError(f"--workers must be at least 1, got {workers}")
    cfg = WorkspaceConfig(
        samples=samples,
        seed=seed,
        point=point,  # type: ignore[arg-type]
        layers=layers,
        sectors=sectors,
        chunk_size=chunk_size,
        pseudo_factor=pseudo_factor,
        fit=fit,  # type: ignore[arg-type]
    )
    store_dir = cache or default_store_dir()
    reach_cfg = ReachConfig() if reach else None
    try:
        from edgegrasp.safety import check_output
        from edgegrasp.workspace.run import outputs_key, up_to_date

        check_output(out, "workspace", [store_dir])
        done = up_to_date(out, outputs_key(arm, cfg, reach_cfg, keep_points, plots, chain))
        if done is not None:  # the folder is the answer: no flow run, no sampling (Prefect not even imported)
            _print(done)
            return
        if prefect:
            with _prefect_api() as api:  # its server boots during the flow's imports
                from pipelines.workspace import workspace_flow

                with api.ready():
                    report = workspace_flow(
                        samples=samples, seed=seed, out=str(out), arm=arm, point=point, layers=layers,
                        sectors=sectors, fit=fit, pseudo_factor=pseudo_factor, chunk_size=chunk_size,
                        cache=str(store_dir), keep_points=keep_points, reach=reach, plots=plots,
                    )  # fmt: skip
        else:
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

            from edgegrasp.workspace.run import run_workspace

            total = cfg.samples * (1 if chain is not None else len(arm_specs(arm)))
            columns = (
                TextColumn("sampling"),
                BarColumn(),
                TextColumn("{task.completed:,}/{task.total:,}"),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
            )
            with Progress(*columns, transient=True) as bar:
                task = bar.add_task("samples", total=total)
                report = run_workspace(
                    arm, cfg, out, ChunkStore(store_dir), workers, keep_points, reach_cfg, plots,
                    progress=lambda n: bar.advance(task, n), chain=chain,
                )  # fmt: skip
    except OSError as exc:
        raise InputError(f"cannot write the workspace analysis to {out}: {exc.strerror or exc}") from None
    _print(report)


@app.command("calibrate-camera")
def calibrate_camera(
    images: Annotated[Path, typer.Option("--images", help="Folder of board images (png, jpg, ...).")],
    board: Annotated[
        str,
        typer.Option(
            "--board",
            help="chessboard:COLSxROWS:SQUARE_M (inner corners) or charuco:SQUARES_XxSQUARES_Y:SQUARE_M:MARKER_M:DICT",
        ),
    ],
    out: Annotated[Path, typer.Option("--out", help="Output folder (intrinsics.json, YAMLs, corner images, plot).")],
    outlier_factor: Annotated[float, typer.Option(help="Drop views whose RMS exceeds this x the median.")] = 3.0,
    subpix_window: Annotated[int, typer.Option(help="cornerSubPix half window, px.")] = 5,
) -> None:
    """Zhang calibration of a camera from a folder of real board images (OpenCV, outlier views dropped)."""
    from edgegrasp.camera.board import BoardSpec
    from edgegrasp.camera.calibration import CalibrationConfig
    from edgegrasp.camera.images import calibrate_images

    spec = BoardSpec.parse(board)
    if not (outlier_factor > 1.0) or subpix_window < 1:
        raise InputError("--outlier-factor must exceed 1 and --subpix-window be at least 1")
    try:
        intr = calibrate_images(images, spec, out, CalibrationConfig(outlier_factor=outlier_factor), subpix_window)
    except OSError as exc:
        raise InputError(f"cannot write to {out}: {exc.strerror or exc}") from None
    d = intr.to_json_dict()
    _print(
        {k: d[k] for k in ("camera_matrix", "dist_coeffs", "rms_px", "views_used", "views_rejected")}
        | {"out": str(out)}
    )


@app.command()
def capture(
    out: Annotated[Path, typer.Option("--out", help="Run directory to create (meta/info.json, capture.mcap).")],
    seed: Annotated[int, typer.Option(help="Scenario seed (objects, board poses, noise).", min=0, max=SEED_MAX)] = 0,
    views: Annotated[int, typer.Option(help="Calibration views of the board (4-200).", min=4, max=200)] = 20,
    objects: Annotated[int, typer.Option(help="Objects on the table (0-20).", min=0, max=20)] = 3,
    scene_frames: Annotated[int, typer.Option(help="Frames of the scene without the board.", min=0, max=100)] = 1,
) -> None:
    """Simulate the cell and record calibration views and scene frames (Foxglove-viewable MCAP)."""
    from dataclasses import replace

    from edgegrasp.scenes import default_scenario
    from edgegrasp.sim.capture import capture as run_capture

    if views < 3 or objects < 0 or scene_frames < 0:
        raise InputError("--views must be at least 3, --objects and --scene-frames non-negative")
    from edgegrasp.stages.online import claim_run
    from edgegrasp.stages.run import RunSettings

    scenario = replace(default_scenario(seed, objects), calibration_views=views)
    try:
        with claim_run(out, scenario, RunSettings(), echo=typer.echo) as r:
            s = run_capture(scenario, r, scene_frames)
    except OSError as exc:
        raise InputError(f"cannot write the run to {out}: {exc.strerror or exc}") from None
    _print(
        {
            "run": str(out),
            "capture": str(s.path),
            "calibration_frames": s.calibration_frames,
            "scene_frames": s.scene_frames,
            "seconds": s.seconds,
            "render_workers": s.render_workers,
            "occluded_views_redrawn": s.occluded_views_redrawn,
        }
    )


@app.command()
def calibrate(
    run: Annotated[Path, typer.Option("--run", help="Run directory with a capture.mcap.")],
) -> None:
    """Calibrate the camera of a recorded run (Zhang); reports the error against simulation truth."""
    from edgegrasp.recording.mcap_io import scan
    from edgegrasp.safety import output_lock
    from edgegrasp.stages.calibrate import calibrate_run

    try:
        with output_lock(_run_root(run), "calibrate"):
            intr, errors = calibrate_run(run)
    except OSError as exc:
        raise InputError(f"cannot calibrate {run}: {exc.strerror or exc}") from None
    _print(
        {
            "run": str(run),
            "rms_px": intr.rms_px,
            "camera_matrix": intr.K.tolist(),
            "dist_coeffs": intr.dist.tolist(),
            "views_used": len(intr.views_used),
            "views_rejected": intr.views_rejected,
            "truth_errors": errors,
            "capture_complete": scan(Path(run) / "capture.mcap", check_crcs=True)[1],
        }
    )


@app.command("capture-handeye")
def capture_handeye_cmd(
    run: Annotated[Path, typer.Option("--run", help="Run directory (from `edgegrasp capture`).")],
) -> None:
    """Simulate the eye-to-hand views: the board on the gripper at reachable robot poses."""
    from edgegrasp.recording.layout import RunDir
    from edgegrasp.safety import output_lock
    from edgegrasp.scenario import Scenario
    from edgegrasp.sim.handeye_capture import capture_handeye

    with output_lock(_run_root(run), "capture-handeye"):
        r = RunDir.open(run)
        occluded = capture_handeye(Scenario.from_json_dict(r.info["scenario"]), r)
    _print({"run": str(run), "capture": str(r.path("handeye_capture.mcap")), "occluded_poses_redrawn": occluded})


@app.command()
def handeye(
    run: Annotated[Path, typer.Option("--run", help="Run directory with handeye_capture.mcap and calibration/.")],
) -> None:
    """Hand-eye calibration of a simulated run (eye-to-hand), with the error against the truth."""
    from edgegrasp.safety import output_lock
    from edgegrasp.stages.handeye import handeye_run

    with output_lock(_run_root(run), "handeye"):
        rep, errors = handeye_run(str(run))
    _print(
        {
            "run": str(run),
            "chosen_method": rep.chosen,
            "X_BC": rep.X_MC.tolist(),
            "reprojection_rms_px": rep.reprojection_rms_px,
            "loo_spread_deg": rep.loo_spread_deg,
            "loo_spread_m": rep.loo_spread_m,
            "truth_errors": errors,
            "views_rejected": rep.views_rejected,
        }
    )


@app.command()
def perceive(
    run: Annotated[Path, typer.Option("--run", help="Run directory with capture.mcap, calibration/ and handeye/.")],
    debug_images: Annotated[bool, typer.Option("--debug-images", help="Save every intermediate mask.")] = False,
) -> None:
    """Contours, position and attitude of every object in the run's scene frames (perception/)."""
    from edgegrasp.safety import output_lock
    from edgegrasp.stages.perceive import perceive_run

    with output_lock(_run_root(run), "perceive"):
        summary = perceive_run(str(run), debug_images=debug_images)
    _print({"run": str(run), "out": str(Path(run) / "perception"), **summary.to_json_dict()})


@app.command("eval-perception")
def eval_perception(
    run: Annotated[Path, typer.Option("--run", help="A calibrated run (calibration/ and handeye/).")],
    out: Annotated[Path, typer.Option("--out", help="Output folder (report.json, objects/scenes Parquet, PNG).")],
    scenes: Annotated[int, typer.Option(help="Seeded scenes per condition.", min=1, max=10_000)] = 100,
    sweep: Annotated[bool, typer.Option("--sweep", help="Also the robustness conditions (light, specular, noise).")] = (
        False
    ),
) -> None:
    """Perception against simulation ground truth over seeded scenes, through the run's calibration."""
    from edgegrasp.stages.evaluate import run_evaluation

    if scenes < 1:
        raise InputError(f"--scenes must be at least 1, got {scenes}")
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    cols = (TextColumn("rendering + perceiving"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
            TimeElapsedColumn())  # fmt: skip
    with Progress(*cols, transient=True) as bar:
        task = bar.add_task("scenes", total=None)

        def tick(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        try:
            report = run_evaluation(str(run), out, scenes, sweep, progress=tick)
        except OSError as exc:
            raise InputError(f"cannot write the evaluation to {out}: {exc.strerror or exc}") from None
    _print({"out": str(out), "summary": report["summary"]})


@app.command("perceive-image")
def perceive_image_cmd(
    rgb: Annotated[Path, typer.Option("--rgb", help="8-bit colour image (PNG/JPEG).")],
    depth: Annotated[
        Path, typer.Option("--depth", help="Depth registered to it: 16-bit PNG/TIFF or float32 TIFF/.npy.")
    ],
    intrinsics: Annotated[Path, typer.Option("--intrinsics", help="The camera's intrinsics (edgegrasp JSON).")],
    out: Annotated[Path, typer.Option("--out", help="Output folder (detections.parquet, overlay.png, table.json).")],
    depth_scale: Annotated[
        float | None,
        typer.Option("--depth-scale", help="Metres per depth unit (default: 0.001 for 16-bit, 1 for float)."),
    ] = None,
    X_BC: Annotated[
        Path | None,
        typer.Option("--X-BC", help="The camera's pose in the robot base (handeye.json, JSON or 16 numbers)."),
    ] = None,
) -> None:
    """Perception on your own RGB-D frame: objects on the table, in B with --X-BC, else in C."""
    from edgegrasp.stages.perceive_image import perceive_image

    try:
        report = perceive_image(rgb, depth, intrinsics, out, depth_scale, X_BC)
    except OSError as exc:
        raise InputError(f"cannot write to {out}: {exc.strerror or exc}") from None
    _print(report)


@app.command("calibrate-handeye")
def calibrate_handeye_cmd(
    images: Annotated[Path, typer.Option("--images", help="Folder of board images, one per robot pose.")],
    poses: Annotated[
        Path,
        typer.Option(
            "--poses", help="CSV image,x,y,z,qx,qy,qz,qw (or image + 16 numbers, a 4x4 row-major): X_BG per image."
        ),
    ],
    intrinsics: Annotated[Path, typer.Option("--intrinsics", help="intrinsics.json (as calibrate-camera writes).")],
    board: Annotated[str, typer.Option("--board", help="Board SPEC, e.g. chessboard:8x6:0.0285.")],
    out: Annotated[Path, typer.Option("--out", help="Output folder (handeye.json, views.parquet, handeye.mcap).")],
    setup: Annotated[
        str, typer.Option(help="eye-to-hand (fixed camera) or eye-in-hand (camera on the gripper).")
    ] = "eye-to-hand",
    pose_units: Annotated[
        str | None, typer.Option("--pose-units", help="m or mm (default: the header's x_m / x_mm, else m).")
    ] = None,
    quat_order: Annotated[
        str | None, typer.Option("--quat-order", help="xyzw or wxyz (default: the header's names, else xyzw).")
    ] = None,
) -> None:
    """Hand-eye calibration from real images and robot poses: every OpenCV method, a refinement on
    reprojection error, and the leave-one-out spread as the uncertainty."""
    from edgegrasp.camera.board import BoardSpec
    from edgegrasp.handeye.report import calibrate_handeye, report_dict

    spec = BoardSpec.parse(board)
    if pose_units not in (None, "m", "mm"):
        raise InputError(f"--pose-units must be m or mm, got {pose_units!r}")
    if quat_order not in (None, "xyzw", "wxyz"):
        raise InputError(f"--quat-order must be xyzw or wxyz, got {quat_order!r}")
    said: list[str] = []
    try:
        rep = calibrate_handeye(images, poses, intrinsics, spec, setup, out, pose_units, quat_order, said)  # type: ignore[arg-type]
    except OSError as exc:
        raise InputError(f"cannot write to {out}: {exc.strerror or exc}") from None
    d = report_dict(rep, [])
    keep = (
        "setup",
        "chosen_method",
        "reprojection_rms_px",
        "loo_spread_deg",
        "loo_spread_m",
        "warnings",
        "views_rejected",
    )
    _print({k: d[k] for k in keep} | {"X_GC" if setup == "eye-in-hand" else "X_BC": rep.X_MC.tolist(), "out": str(out),
                                      "assumed": said})  # fmt: skip


@app.command("run")
def run_cmd(
    out: Annotated[Path, typer.Option("--out", help="Run directory (reused when it holds the same scenario).")] = Path(
        "recordings/run"
    ),
    seed: Annotated[
        int, typer.Option(help="Scenario seed (camera, calibration poses, object placements).", min=0, max=SEED_MAX)
    ] = 0,
    trials: Annotated[
        int,
        typer.Option(
            help="Seeded placements, each perceived, planned and executed (0-10,000: each ~1 s, ~2 MB).",
            min=0,
            max=10_000,
        ),
    ] = 3,
    objects: Annotated[int, typer.Option(help="Objects per trial (1-5).", min=1, max=5)] = 3,
    prefect: Annotated[bool, typer.Option("--prefect", help="Run as the Prefect flow `grasp` (embedded).")] = False,
    scenario: Annotated[
        Path | None, typer.Option("--scenario", help="Scenario JSON (a run's meta/info.json works too).")
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="If --out holds a run of another scenario, move it aside (never deleted).")
    ] = False,
    suite: Annotated[
        str | None,
        typer.Option("--suite", help=f"A scene suite: {', '.join(SUITE_NAMES)} (edgegrasp.suites)."),
    ] = None,
    live: LiveOpt = False,
    live_port: LivePortOpt = 8765,
    live_wait: LiveWaitOpt = 0.0,
) -> None:
    """The online pipeline: capture, calibrate, hand-eye, then trials of perceive, plan and execute."""
    with ExitStack() as stack:
        stack.enter_context(_live(live, live_port, live_wait))
        # the temporary Prefect server (when no PREFECT_API_URL) boots on the other core during the imports
        api = stack.enter_context(_prefect_api()) if prefect else None
        from edgegrasp.stages.online import OnlineConfig, run_online, scenario_for, summary_markdown

        try:
            cfg = OnlineConfig(trials=trials, objects_per_trial=objects)
        except ValueError as exc:
            raise InputError(str(exc).replace("trials", "--trials").replace("objects_per_trial", "--objects")) from None
        scenario_for(seed, cfg, scenario, suite)  # validate before any stage runs (raises ValueError -> exit 2)
        from edgegrasp.stages.pool import shared_pool

        if not (out / "meta" / "info.json").exists():  # a new run: its stages will need the workers
            shared_pool().warm()  # they import their libraries while Prefect's server boots
        t0 = time.perf_counter()
        try:
            if api is not None:
                from pipelines.grasp import grasp_flow

                with api.ready():
                    grasp_flow(seed=seed, trials=trials, out=str(out), objects_per_trial=objects,
                               scenario_file=None if scenario is None else str(scenario), force=force,
                               suite=suite)  # fmt: skip
                from edgegrasp.stages.run import Run
                from edgegrasp.stages.trial import read_summary

                run = Run.open(out)
                rows = read_summary(run)
            else:
                run, rows = run_online(out, seed, cfg, echo=typer.echo, scenario_file=scenario, force=force,
                                       suite=suite)  # fmt: skip
        except OSError as exc:
            raise InputError(f"--out: cannot write to {out}: {exc.strerror or exc}") from None
    typer.echo("")
    typer.echo(summary_markdown(run, rows))
    typer.echo(f"recording: {run.root} (summary.parquet, trials/*/execution.mcap) in {time.perf_counter() - t0:.1f} s")


@app.command()
def replay(
    run: Annotated[
        Path, typer.Argument(help="A recorded run directory (capture.mcap, handeye_capture.mcap, trials/).")
    ],
    out: Annotated[Path, typer.Option("--out", help="New run directory for the replayed stages.")],
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", help="stage.param=value (calibrate, handeye, perceive, plan); repeatable."),
    ] = None,
    execute: Annotated[
        bool, typer.Option("--execute", help="Re-simulate each trial's grasp from the recorded scene.")
    ] = False,
    figures: Annotated[
        bool, typer.Option("--figures/--no-figures", help="Each trial's perception overlay and joint-curve PNG.")
    ] = True,
    prefect: Annotated[bool, typer.Option("--prefect", help="Run as the Prefect flow `replay` (embedded).")] = False,
) -> None:
    """Re-run calibrate, hand-eye, perceive and plan on a recording; a per-stage diff against it."""
    from edgegrasp.stages.replay import parse_sets
    from edgegrasp.stages.replay import replay as do_replay

    sets = parse_sets(set_ or [])
    try:
        if prefect:
            with _prefect_api() as api:
                from edgegrasp.stages.replay import ReplayReport
                from pipelines.replay import replay_flow

                with api.ready():
                    replay_flow(str(run), str(out), set_ or [], execute, figures)
            rep = ReplayReport.read(Path(out) / "replay.json")
        else:
            rep = do_replay(run, out, sets, execute, figures)
    except OSError as exc:
        raise InputError(f"cannot replay {run} into {out}: {exc.strerror or exc}") from None
    changed = {s: rep.diff[s] for s in rep.changed_stages}
    _print({"out": rep.out, "settings": rep.settings, "partial": rep.partial, "damaged": rep.damaged,
            "trials": rep.trials, "identical_stages": sorted(set(rep.diff) - set(changed)),
            "within_rounding_stages": sorted(s for s in changed if changed[s].get("within_rounding")),
            "changed": changed, "seconds": rep.seconds})  # fmt: skip


@app.command()
def batch(
    dataset: Annotated[Path, typer.Argument(help="A folder of recorded run directories.")],
    out: Annotated[
        Path, typer.Option("--out", help="Output folder: one replayed run per recording + batch_summary.parquet.")
    ],
    workers: Annotated[
        int,
        typer.Option(help="Local worker processes; with --dask-address, the most recordings in flight.", min=1, max=64),
    ] = 2,
    dask_address: Annotated[
        str | None, typer.Option("--dask-address", help="Run on an existing Dask cluster, e.g. tcp://host:8786.")
    ] = None,
    set_: Annotated[list[str] | None, typer.Option("--set", help="stage.param=value for every replay.")] = None,
    execute: Annotated[bool, typer.Option("--execute", help="Re-simulate the grasps too.")] = False,
    figures: Annotated[
        bool, typer.Option("--figures/--no-figures", help="Per-trial overlay and joint-curve PNGs.")
    ] = True,
) -> None:
    """Replay every recording of a dataset (Prefect flow `batch`), one row each in batch_summary.parquet."""
    from pipelines.replay import run_batch

    t0 = time.perf_counter()
    res = run_batch(str(dataset), str(out), workers, dask_address, set_ or [], execute, figures)
    _print(res | {"seconds": time.perf_counter() - t0})


@app.command()
def demo(
    out: Annotated[Path, typer.Option("--out", help="Folder for the demo's outputs (URDFs, report).")] = Path(
        "recordings/arm_demo"
    ),
    samples: Annotated[int, typer.Option(help="Random poses for the IK round trip.", min=1, max=100_000)] = 300,
    seed: Annotated[int, typer.Option(help="Seed of the random poses.", min=0, max=SEED_MAX)] = 0,
) -> None:
    """Small, real run of the foundation: FK against arm.md, IK round trips, grasp reachability."""
    from edgegrasp.demo import run_demo

    if samples <= 0:
        raise InputError(f"--samples must be positive, got {samples}")
    t0 = time.perf_counter()
    try:
        report = run_demo(out, samples=samples, seed=seed, echo=typer.echo)
    except OSError as exc:
        raise InputError(f"--out: cannot write to {out}: {exc.strerror}") from None
    sys.stdout.write(f"\nwrote {report} in {time.perf_counter() - t0:.1f} s\n")


@app.command()
def clear(
    out: Annotated[Path, typer.Option("--out", help="Run directory (calibration, hand-eye, then clear/).")],
    suite: Annotated[
        str, typer.Option("--suite", help=f"The scene suite to clear: {', '.join(SUITE_NAMES)} (edgegrasp.suites).")
    ] = "clutter",
    seed: Annotated[int, typer.Option(help="Scenario seed (0 .. 2**32 - 1).", min=0, max=2**32 - 1)] = 0,
    objects: Annotated[int, typer.Option(help="Objects for the suites that take a count (1-5).", min=1, max=5)] = 3,
    retries: Annotated[int, typer.Option(help="Further attempts at one place after a failed one (>= 0).")] = 1,
    max_attempts: Annotated[
        int, typer.Option("--max-attempts", help="Attempts in all (0: two per object, plus two).")
    ] = 0,
    bin_xy: Annotated[
        str | None,
        typer.Option("--bin", help="The bin's centre 'x,y' m in the right arm's base B (default 0.51,-0.08)."),
    ] = None,
    pushes: Annotated[
        int, typer.Option("--pushes", help="Pushes in all of objects whose neighbours block every grasp (0: never).")
    ] = 4,
    force: Annotated[
        bool, typer.Option("--force", help="If --out holds a run of another scenario, move it aside (never deleted).")
    ] = False,
    prefect: Annotated[bool, typer.Option("--prefect", help="Run as the Prefect flow `clear` (embedded).")] = False,
    live: LiveOpt = False,
    live_port: LivePortOpt = 8765,
    live_wait: LiveWaitOpt = 0.0,
) -> None:
    """Clear a table: perceive, grasp the best object, drop it in the bin, until nothing graspable is left."""
    from dataclasses import replace as _replace

    from edgegrasp.stages.clear import ClearConfig, drop_configuration
    from edgegrasp.stages.online import OnlineConfig, claim_run, scenario_for

    try:
        cfg = ClearConfig(max_attempts=max_attempts, retries=retries, pushes=pushes)
    except ValueError as exc:
        msg = str(exc).replace("max_attempts", "--max-attempts").replace("retries", "--retries")
        raise InputError(msg.replace("pushes must", "--pushes must")) from None
    if bin_xy is not None:
        cfg = _replace(cfg, bin_xy_B_m=tuple(float(v) for v in _floats(bin_xy, 2, "--bin")))  # type: ignore[arg-type]
    online = OnlineConfig(trials=0, objects_per_trial=objects)
    sc = scenario_for(seed, online, None, suite)  # an unknown suite: ValueError -> exit 2
    try:
        drop_configuration(cfg, sc.table.top_z_B_m)
    except ValueError as exc:
        raise InputError(f"--bin: {exc}") from None
    from edgegrasp.stages.clear import clear_run, summary_markdown
    from edgegrasp.stages.pool import run_graph, shared_pool
    from edgegrasp.stages.run import RunSettings

    def said(name: str, ran: bool) -> None:
        typer.echo(f"{name}: {'done' if ran else 'reused'}")

    t0 = time.perf_counter()
    try:
        with _live(live, live_port, live_wait):
            if prefect:
                from edgegrasp.stages.clear import ClearSummary
                from edgegrasp.stages.run import Run

                with _prefect_api() as api:
                    from pipelines.clear import clear_flow

                    with api.ready():
                        d = clear_flow(suite=suite, seed=seed, out=str(out), objects=objects, retries=retries,
                                       max_attempts=max_attempts, bin_xy_B_m=cfg.bin_xy_B_m, pushes=pushes,
                                       force=force)  # fmt: skip
                run, summary = Run.open(out), ClearSummary(**d)
            else:
                with claim_run(out, sc, RunSettings(online=online), force, typer.echo) as run:
                    run_graph(shared_pool(), str(run.root), [], said)
                    summary = clear_run(run, cfg, typer.echo)
    except OSError as exc:
        raise InputError(f"--out: cannot write to {out}: {exc.strerror or exc}") from None
    typer.echo("")
    typer.echo(summary_markdown(run, summary))
    typer.echo(f"recording: {run.path('clear')} (attempts.parquet, summary.json, execution.mcap) in "
               f"{time.perf_counter() - t0:.1f} s")  # fmt: skip


@app.command()
def carry(
    out: Annotated[Path, typer.Option("--out", help="Output folder: summary.parquet, carry.mcap, joint curves.")],
    seed: Annotated[int, typer.Option(help="Trial seed (0 .. 2**32 - 1).", min=0, max=2**32 - 1)] = 0,
    trials: Annotated[int, typer.Option(help="Seeded carries (1-1000).", min=1, max=1000)] = 3,
    suite: Annotated[
        str, typer.Option("--suite", help="The objects' suite: large (trays, boxes, bars: what one hand cannot hold).")
    ] = "large",
    kind: Annotated[
        str | None,
        typer.Option(
            "--object", help="Carry this kind instead: tray, box or bar (seeded sizes), or any of them with --size."
        ),
    ] = None,
    size: Annotated[
        str | None, typer.Option("--size", help="... of this size 'width,length,height' m (with --object).")
    ] = None,
    goal: Annotated[
        str | None, typer.Option("--goal", help="Every trial's goal 'x,y[,yaw_deg]' in the torso frame T (m).")
    ] = None,
    perceive: Annotated[
        bool, typer.Option("--perceive", help="Plan each carry from the camera's view of the object, not the truth.")
    ] = False,
    live: LiveOpt = False,
    live_port: LivePortOpt = 8765,
    live_wait: LiveWaitOpt = 0.0,
) -> None:
    """Carry objects with both arms: plan (closed chain), execute in PyBullet, measure; one row per trial."""
    import math as _math
    from dataclasses import replace as _replace

    from edgegrasp.planning.carry import CarryObject
    from edgegrasp.stages.carry import CARRY_DRAWS, carry_run, draw_trials, summary_markdown

    if suite != "large":
        raise InputError(f"--suite: the carry takes the 'large' suite's objects, got {suite!r}")
    obj = None
    if size is not None:
        if kind is None:
            raise InputError("--size needs --object (tray, bar or box)")
        obj = CarryObject(kind, tuple(float(v) for v in _floats(size, 3, "--size")))  # type: ignore[arg-type]
    elif kind is not None and kind not in CARRY_DRAWS:
        raise InputError(f"--object {kind!r} needs --size: seeded carries draw {', '.join(CARRY_DRAWS)}")
    goal_T = None
    if goal is not None:
        parts = [float(v) for v in goal.replace(",", " ").split()]
        if len(parts) not in (2, 3) or not all(_math.isfinite(v) for v in parts):
            raise InputError(f"--goal: expected 'x,y' or 'x,y,yaw_deg' (finite numbers), got {goal!r}")
        goal_T = (parts[0], parts[1], _math.radians(parts[2]) if len(parts) == 3 else None)
    chosen = draw_trials(seed, trials, kind if kind in CARRY_DRAWS and obj is None else "tray")
    if obj is not None:
        chosen = [_replace(t, obj=obj) for t in chosen]
    if goal_T is not None:
        chosen = [_replace(t, goal_T=(goal_T[0], goal_T[1], t.start_T[2] if goal_T[2] is None else goal_T[2]))
                  for t in chosen]  # fmt: skip
    t0 = time.perf_counter()
    try:
        with _live(live, live_port, live_wait):
            summary = carry_run(out, seed, trials, echo=typer.echo, chosen=chosen, perceive=perceive)
    except OSError as exc:
        raise InputError(f"--out: cannot write to {out}: {exc.strerror or exc}") from None
    typer.echo("")
    typer.echo(summary_markdown(out, summary))
    typer.echo(f"carried {summary.succeeded} of {summary.trials} ({summary.planned} planned); hands held to "
               f"{summary.rel_pos_err_median_mm or float('nan'):.2f} mm median; {out} in "
               f"{time.perf_counter() - t0:.1f} s")  # fmt: skip


@contextmanager
def _live(on: bool, port: int, wait_s: float) -> Iterator[None]:
    """--live: Foxglove's WebSocket server for the block (recording/live.py); its address on stderr."""
    if not on:
        yield
        return
    if not (math.isfinite(wait_s) and 0 <= wait_s <= 3600):
        raise InputError(f"--live-wait must be within [0, 3600] s, got {wait_s}")
    from edgegrasp.recording.live import live_server
    from edgegrasp.stages.pool import WORKERS_ENV

    # every stage in this process, one after the other (the same files, bit for bit: stages/pool.py), so
    # their recorders' messages reach the server
    os.environ[WORKERS_ENV] = "1"
    with live_server(port, 0.0) as bound:
        typer.echo(f"live: ws://127.0.0.1:{bound} (Foxglove: Open connection, Foxglove WebSocket)", err=True)
        if wait_s > 0:
            from edgegrasp.recording.live import wait_for_subscriber

            wait_for_subscriber(wait_s)
        yield


def _prefect_api():  # type: ignore[no-untyped-def]
    """pipelines.temporary_server.prefect_api, its messages on stderr."""
    from pipelines.temporary_server import prefect_api

    return prefect_api(lambda line: typer.echo(line, err=True))


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the app, turning bad input into one line on stderr and exit status 2."""
    # the embedded Prefect server (and every batch worker process) must not race on its telemetry row
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    # a fresh embedded server migrates its database first: measured 21 s on a 2-core machine, past
    # Prefect's 20 s default, so a newcomer's first `make demo` would time out
    os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "180")
    command = typer.main.get_command(app)
    args = sys.argv[1:] if argv is None else argv
    try:
        command.main(args=args or ["--help"], prog_name="edgegrasp", standalone_mode=False)
    except typer.Exit as exc:
        return int(exc.exit_code or 0)
    except typer.Abort:
        sys.stderr.write("edgegrasp: aborted\n")
        return 130
    except ValueError as exc:  # InputError and validation errors from the library
        sys.stderr.write(f"edgegrasp: error: {exc}\n")
        return 2
    except OSError as exc:  # the machine, not the input: a full disk, a folder we may not write
        where = f": {exc.filename}" if exc.filename else ""
        sys.stderr.write(f"edgegrasp: error: {exc.strerror or exc}{where}\n")
        return 1
    except Exception as exc:
        # Usage errors (unknown option or command, missing value). Typer either re-exports click's
        # exceptions or vendors its own copy, so recognise them by their interface, not their class.
        exit_code = getattr(exc, "exit_code", None)
        if hasattr(exc, "format_message") and isinstance(exit_code, int):
            message = " ".join(str(exc.format_message()).split())
            sys.stderr.write(f"edgegrasp: error: {message}\n")
            return exit_code
        raise
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
