"""The hand-eye stage's outputs: handeye.json, per-view Parquet, /tf in MCAP; and the CLI's stage."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edgegrasp.atomic import atomic_write_text
from edgegrasp.camera.board import BoardSpec
from edgegrasp.camera.calibration import CameraIntrinsics
from edgegrasp.camera.files import read_intrinsics
from edgegrasp.handeye.solve import HandEyeConfig, HandEyeReport, HandEyeView, reprojection_residuals, solve
from edgegrasp.handeye.views import PoseUnits, QuatOrder, read_pose_file, views_from_images
from edgegrasp.recording import tables
from edgegrasp.recording.mcap_io import Recorder
from edgegrasp.records import read_json_file

HANDEYE_FORMAT = 1
# handeye.json's keys for (X_MC, X_NK) by setup: the camera in its mount, the board in its mount
POSE_KEYS = {"eye-to-hand": ("X_BC", "X_GK"), "eye-in-hand": ("X_GC", "X_BK")}


@dataclass(frozen=True)
class HandEyeResult:
    """The hand-eye answer as handeye.json holds it: eye-to-hand gives X_BC (the fixed camera in the
    base) and X_GK (the board on the gripper); eye-in-hand gives X_GC and X_BK. Poses (4, 4) in metres."""

    setup: str
    X_MC: np.ndarray  # the camera in its mount M: X_BC (eye-to-hand) or X_GC (eye-in-hand)
    X_NK: np.ndarray  # the board in its mount N: X_GK (eye-to-hand) or X_BK (eye-in-hand)
    chosen_method: str
    reprojection_rms_px: float
    loo_spread_deg: float = math.nan  # the jackknife standard error of X_MC: rotation (deg) ...
    loo_spread_m: float = math.nan  # ... and translation (m); NaN when not reported

    @property
    def X_BC_std(self) -> tuple[float, float] | None:
        """(translation m, rotation rad) 1-sigma of X_BC / X_GC (the jackknife spread), or None."""
        if not (math.isfinite(self.loo_spread_m) and math.isfinite(self.loo_spread_deg)):
            return None
        return self.loo_spread_m, math.radians(self.loo_spread_deg)

    @property
    def X_BC(self) -> np.ndarray:
        if self.setup != "eye-to-hand":
            raise ValueError("an eye-in-hand result has no fixed X_BC (the camera moves with the hand: X_GC)")
        return self.X_MC

    @property
    def X_GC(self) -> np.ndarray:
        if self.setup != "eye-in-hand":
            raise ValueError("an eye-to-hand result has no X_GC (the camera is fixed: X_BC)")
        return self.X_MC

    @staticmethod
    def read(path: str | Path) -> HandEyeResult:
        """handeye.json as report_dict writes it; ValueError naming the file and the problem."""
        d = read_json_file(path, "hand-eye result", "the hand-eye stage")
        if not isinstance(d, dict) or d.get("format") != HANDEYE_FORMAT:
            raise ValueError(f"hand-eye result {path}: format {d.get('format') if isinstance(d, dict) else None!r} "
                             f"is not supported (this edgegrasp reads {HANDEYE_FORMAT})")  # fmt: skip
        setup = d.get("setup")
        keys = POSE_KEYS.get(str(setup))
        if keys is None:
            raise ValueError(f"hand-eye result {path}: unknown setup {setup!r}")
        try:
            X_MC, X_NK = (np.array(d[k], dtype=float) for k in keys)
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"hand-eye result {path}: missing or malformed {exc}") from None
        for k, X in zip(keys, (X_MC, X_NK), strict=True):
            if X.shape != (4, 4) or not np.all(np.isfinite(X)):
                raise ValueError(f"hand-eye result {path}: {k} must be a finite 4x4 transform")

        def num(key: str) -> float:
            v = d.get(key)
            return float(v) if isinstance(v, int | float) else math.nan

        return HandEyeResult(str(setup), X_MC, X_NK, str(d.get("chosen_method", "")), num("reprojection_rms_px"),
                             num("loo_spread_deg"), num("loo_spread_m"))  # fmt: skip


def report_dict(rep: HandEyeReport, fixes: list[tuple[str, str]]) -> dict[str, object]:
    hand_key, world_key = POSE_KEYS[rep.setup]
    return {
        "format": HANDEYE_FORMAT,
        "setup": rep.setup,
        hand_key: rep.X_MC.tolist(),
        world_key: rep.X_NK.tolist(),
        "units": "metres; 4x4 homogeneous transforms, X_AB = pose of frame B in frame A",
        "chosen_method": rep.chosen,
        "reprojection_rms_px": rep.reprojection_rms_px,
        "loo_spread_deg": rep.loo_spread_deg,
        "loo_spread_m": rep.loo_spread_m,
        "methods": [
            {
                "name": m.name,
                hand_key: m.X_MC.tolist() if np.all(np.isfinite(m.X_MC)) else None,
                world_key: m.X_NK.tolist() if np.all(np.isfinite(m.X_NK)) else None,
                "reprojection_rms_px": _finite_or_none(m.reprojection_rms_px),
                "rotation_consistency_deg": _finite_or_none(m.rotation_consistency_deg),
                "translation_consistency_m": _finite_or_none(m.translation_consistency_m),
                "loo_spread_deg": _finite_or_none(m.loo_spread_deg),
                "loo_spread_m": _finite_or_none(m.loo_spread_m),
                "failed": m.failed,
                "note": m.note,
            }
            for m in rep.methods
        ],
        "views_used": list(rep.views_used),
        "views_rejected": [{"view": v, "reason": r} for v, r in rep.views_rejected],
        "corner_order_fixed": [{"view": v, "note": r} for v, r in fixes],
        "degeneracy": rep.degeneracy,
        "warnings": list(rep.warnings),
    }


def _finite_or_none(x: float) -> float | None:
    """JSON has no NaN: an unknown spread is null."""
    return x if math.isfinite(x) else None


def write_outputs(
    rep: HandEyeReport, views: list[HandEyeView], intr: CameraIntrinsics, fixes: list[tuple[str, str]], folder: Path
) -> None:
    """handeye.json, views.parquet (view, rms, used, reason), handeye.mcap (/tf of the result)."""
    atomic_write_text(folder / "handeye.json", json.dumps(report_dict(rep, fixes), indent=2) + "\n")
    used = set(rep.views_used)
    kept = [v for v in views if v.name in used]
    res = dict(
        zip(
            [v.name for v in kept],
            reprojection_residuals(kept, rep.X_MC, rep.X_NK, intr.K, intr.dist, rep.setup),
            strict=True,
        )
    )
    rejected = dict(rep.views_rejected)
    names = sorted({v.name for v in views} | set(rejected))
    rms = [float(np.sqrt(np.mean(np.sum(res[n] ** 2, axis=1)))) if n in res else float("nan") for n in names]
    tables.write(
        folder / "views.parquet",
        tables.table(
            {
                "view": names,
                "used": [n in used for n in names],
                "reason": [rejected.get(n, "") for n in names],
                "rms_px": rms,
            },
            units={"rms_px": "px"},
        ),
    )
    with Recorder(folder / "handeye.mcap") as rec:
        if rep.setup == "eye-to-hand":
            rec.transform("right_base", "camera_estimated", rep.X_MC, 0)
        else:
            rec.transform("gripper", "camera_estimated", rep.X_MC, 0)


def calibrate_handeye(
    images: Path,
    poses_csv: Path,
    intrinsics: Path,
    board: BoardSpec,
    setup: str,
    out: Path | None,
    pose_units: PoseUnits | None = None,
    quat_order: QuatOrder | None = None,
    said: list[str] | None = None,
) -> HandEyeReport:
    """The CLI's whole stage over real data. An ``out`` that is not an earlier calibrate-handeye
    output, or that is, lies inside or holds an input, is refused before any work. ``said`` collects
    what was assumed reading the inputs (pose units, quaternion order, the intrinsics' format)."""
    from edgegrasp.safety import check_output, output_folder

    if setup not in ("eye-in-hand", "eye-to-hand"):
        raise ValueError(f"--setup must be eye-in-hand or eye-to-hand, got {setup!r}")
    inputs = [images, poses_csv, intrinsics]
    if out is not None:
        check_output(out, "calibrate-handeye", inputs)
    intr, intr_format = read_intrinsics(intrinsics)
    poses, how = read_pose_file(poses_csv, pose_units, quat_order)
    if said is not None:
        said.extend([how, f"intrinsics read as {intr_format}"])
    views, rejected, fixes = views_from_images(Path(images), poses, intr, board, setup)  # type: ignore[arg-type]
    rep = solve(views, intr.K, intr.dist, HandEyeConfig(setup=setup, intrinsics_std=intr.pinhole_std()), rejected)  # type: ignore[arg-type]
    if out is not None:
        with output_folder(out, "calibrate-handeye", inputs) as tmp:
            write_outputs(rep, views, intr, fixes, tmp)
    return rep
