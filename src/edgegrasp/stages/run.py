"""A run directory with typed readers and its recorded settings.

``Run`` is the recording layer's RunDir plus what the stages read from it: ``settings()`` (every
stage's config record, as meta/info.json holds them), ``intrinsics()``, ``handeye()``, ``table()``,
``truth_errors()``, and ``truth_B(X_WO)`` (the one definition of the ground truth perception is
measured against). No stage parses another stage's file by hand.

Settings: ``RunSettings`` holds one config record per stage (calibrate, handeye, perceive, plan,
execute, online); a replay's ``--set stage.param=value`` changes one field of one of them. Format-1
runs recorded none: they are read with the settings format 1 was made with (``FORMAT_1_SETTINGS``,
written down here, not taken from today's defaults).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from edgegrasp.camera.calibration import CalibrationConfig, CameraIntrinsics
from edgegrasp.execution import ExecutionConfig
from edgegrasp.handeye.report import HandEyeResult
from edgegrasp.handeye.solve import HandEyeConfig
from edgegrasp.perception.segment import SegmentConfig, TableModel
from edgegrasp.planning.grasp import PlanConfig
from edgegrasp.recording.layout import RunDir
from edgegrasp.records import from_json, to_json
from edgegrasp.scenario import Scenario


@dataclass(frozen=True)
class OnlineConfig:
    """The online pipeline's own settings (edgegrasp.stages.online)."""

    trials: int = 3
    objects_per_trial: int = 3
    workspace_samples: int = 500_000  # TCP-point Monte Carlo samples per arm for the workspace gate
    record_hz: float = 30.0
    # a trial's capture.mcap: uncompressed, so a replay reads a 640 x 480 frame in under 1 ms (zstd ~4 ms,
    # for a third less space); "zstd" or "lz4" where space matters more
    trial_capture_compression: str = "none"

    def __post_init__(self) -> None:
        if self.trial_capture_compression not in ("none", "zstd", "lz4"):
            got = self.trial_capture_compression
            raise ValueError(f"trial_capture_compression must be none, zstd or lz4, got {got!r}")
        if self.trials < 0:
            raise ValueError(f"trials must be >= 0, got {self.trials}")
        if not 1 <= self.objects_per_trial <= 5:
            raise ValueError(f"objects_per_trial must be 1..5, got {self.objects_per_trial}")
        if self.workspace_samples < 10_000:
            raise ValueError(f"workspace_samples must be >= 10000, got {self.workspace_samples}")
        if not 0 < self.record_hz <= 240:
            raise ValueError(f"record_hz must be in (0, 240], got {self.record_hz}")


@dataclass(frozen=True)
class RunSettings:
    """Every stage's settings of a run (meta/info.json "settings")."""

    calibrate: CalibrationConfig = field(default_factory=CalibrationConfig)
    handeye: HandEyeConfig = field(default_factory=HandEyeConfig)  # intrinsics_std (): the calibration's
    perceive: SegmentConfig = field(default_factory=SegmentConfig)
    plan: PlanConfig = field(default_factory=PlanConfig)
    execute: ExecutionConfig = field(default_factory=ExecutionConfig)
    online: OnlineConfig = field(default_factory=OnlineConfig)

    def to_json_dict(self) -> dict[str, Any]:
        return to_json(self)

    @staticmethod
    def from_json_dict(d: object) -> RunSettings:
        return from_json(RunSettings, d, "settings")

    def with_sets(self, sets: dict[str, dict[str, Any]]) -> RunSettings:
        """These settings with ``{stage: {param: value}}`` changed (values as parse_sets types them)."""
        changed = {stage: dataclasses.replace(getattr(self, stage), **params) for stage, params in sets.items()}
        return dataclasses.replace(self, **changed)


def _with_legacy(recorded: dict[str, Any]) -> dict[str, Any]:
    """Recorded settings with the perceive and plan parameters added since they were recorded set to
    what the run was made with (LEGACY_PERCEIVE: a run that recorded min_rectangularity alone knew no
    irregular objects; LEGACY_PLAN: nor planning around obstacles, nor antipodal closings), so a replay
    reproduces it."""
    out = dict(recorded)
    for stage, legacy in (("perceive", LEGACY_PERCEIVE), ("plan", LEGACY_PLAN)):
        params = recorded.get(stage)
        if isinstance(params, dict):
            extra = {k: v(params) for k, v in legacy.items() if k not in params}
            if extra:
                out[stage] = {**params, **extra}
    motion = out.get("plan", {}).get("motion") if isinstance(out.get("plan"), dict) else None
    if isinstance(motion, dict) and (extra := {k: v(motion) for k, v in LEGACY_MOTION.items() if k not in motion}):
        out["plan"] = {**out["plan"], "motion": {**motion, **extra}}
    return out


# perceive parameters newer than some recordings: the values that reproduce those, from what they did record
LEGACY_PERCEIVE: dict[str, Any] = {
    "min_rectangularity_top": lambda p: p.get("min_rectangularity", 0.55),
    "irregular_below": lambda p: 0.0,
    "top_min_height_m": lambda p: 2 * p.get("min_height_m", 0.008),
    "sloped_tol_m": lambda p: 0.0,
    "whole_blob_max_rest": lambda p: 0.0,
    "merge_facets": lambda p: False,
    "reference_mm_per_px": lambda p: 0.0,
    "flood_colour_edge": lambda p: 0,
    "max_occluded_border": lambda p: 0.0,
    "table_open_px": lambda p: 9,
    "sat_edge": lambda p: (0, 0, 0),
    "area_weighted_centre": lambda p: False,
    "band_own_height": lambda p: False,
    "irregular_height_quantile": lambda p: 0.0,
    "calibration_in_std": lambda p: False,
    "containers": lambda p: False,
    "seam_value": lambda p: 0,
    "neck_depth_px": lambda p: 0.0,
    "face_open": lambda p: False,
    "small_top_step_m": lambda p: 0.0,
    "same_colour_split_regular": lambda p: 0.0,
    # prism_gap_m, under_top_reach_m: off by default, as recordings before them (an entry here, 0.0, when
    # the default turns on)
}

# plan parameters newer than some recordings, likewise
LEGACY_PLAN: dict[str, Any] = {
    "replan": lambda p: False,
    "antipodal": lambda p: False,
    "preshape_clearance_m": lambda p: 0.0,
    "short_approach_m": lambda p: 0.0,
    "lift_inward_m": lambda p: 0.0,
    "closed_fingers_check": lambda p: False,
    "tight_preshape_clearance_m": lambda p: 0.0,
    "closing_width_limit": lambda p: False,
    "level_closing_deg": lambda p: 0.0,
    "tilted_hold_m": lambda p: 0.0,
    "approach_clears_target": lambda p: False,
}

# the plan's motion parameters (PlanConfig.motion) newer than some recordings, likewise
LEGACY_MOTION: dict[str, Any] = {
    "start_escape_rad": lambda p: 0.0,
}

# What format-1 recordings were made with (edgegrasp 0.1 before settings were recorded), in format 2's
# records: PlanConfig's and OnlineConfig's grip force is ExecutionConfig's; settle 0.3 s, hold 1 s and the
# 8 cm success lift were constants of the trial then.
FORMAT_1_SETTINGS: dict[str, Any] = {
    "calibrate": {"min_views": 3, "outlier_factor": 3.0, "outlier_min_excess_px": 0.25, "max_rounds": 3,
                  "coverage_grid": [8, 6], "flags": 0},
    "handeye": {"setup": "eye-to-hand", "loss_scale_px": 1.0, "outlier_factor": 3.0, "loo_groups": 20,
                "failure_reprojection_px": 20.0, "intrinsics_std": []},
    "perceive": {"min_height_m": 0.008, "plane_inlier_m": 0.004, "ransac_iterations": 200, "min_area_px": 80,
                 "max_area_px": 20000, "min_rectangularity": 0.55, "min_width_px": 8.0, "max_height_m": 0.12,
                 "depth_edge_m": 0.006, "flat_tol_m": 0.003, "hue_edge": 20, "roi_margin_px": 8, "grow_px": 3,
                 "fine_height_m": 0.005, "kernel_px": 3, "colour_k_sigma": 5.0, "subpixel": True, "seed": 0,
                 "top_band_m": 0.004, "top_quantile": 0.95, "min_depth_pixels": 10, "round_below": 0.85,
                 "edge_pad_m": 0.002, "max_tilt_deg": 10.0, "max_missing_fraction": 0.3, "full_confidence_px": 50,
                 "min_confidence": 0.5, "min_rectangularity_top": 0.55, "irregular_below": 0.0,
                 "top_min_height_m": 0.016, "sloped_tol_m": 0.0, "whole_blob_max_rest": 0.0,
                 "merge_facets": False, "facet_hue": 10, "reference_mm_per_px": 0.0, "flood_colour_edge": 0,
                 "max_occluded_border": 0.0, "occluder_step_m": 0.02, "table_open_px": 9,
                 "sat_edge": [0, 0, 0], "area_weighted_centre": False, "band_own_height": False,
                 "irregular_height_quantile": 0.0, "calibration_in_std": False, "containers": False,
                 "rim_tol_m": 0.015, "seam_value": 0, "neck_depth_px": 0.0, "prism_gap_m": 0.0,
                 "face_open": False, "small_top_step_m": 0.0,
                 "same_colour_split_regular": 0.0, "under_top_reach_m": 0.0},
    "plan": {"approach_m": 0.08, "lift_m": 0.1, "stroke_margin_m": 0.01, "speed_fraction": 0.5,
             "approach_speed_fraction": 0.15, "accel_per_velocity_s": 2.0, "collision_margin_m": 0.003,
             "max_candidates": 12, "tcp_above_table_m": 0.022,
             "family": {"max_tilt_rad": 0.7853981633974483, "tilt_levels": 3, "azimuth_samples": 8,
                        "cylinder_yaw_samples": 6, "weight_margin": 1.0, "weight_manipulability": 0.5,
                        "weight_tilt": 0.5,
                        "ik": {"mode": "pose", "method": "auto", "dls_fallback": False, "tol": 1e-09,
                               "success_tol": 1e-05, "max_iterations": 60, "max_attempts": 4, "timeout_ms": 2.0,
                               "damping": 0.001, "min_damping": 1e-12, "max_step_rad": 1.0, "stall_ratio": 0.999,
                               "stall_window": 8, "seed": 0}},
             "replan": False, "motion": {"timeout_s": 0.5, "attempts": 2, "range_rad": 0.0, "seed": 0,
                                         "start_escape_rad": 0.0},
             "antipodal": False, "preshape_clearance_m": 0.0,
             "short_approach_m": 0.0, "lift_inward_m": 0.0, "closed_fingers_check": False,
             "tight_preshape_clearance_m": 0.0, "closing_width_limit": False,
             "level_closing_deg": 0.0, "tilted_hold_m": 0.0,
             "approach_clears_target": False},
    "execute": {"grip_force_N": 20.0, "settle_s": 0.3, "hold_s": 1.0, "success_lift_m": 0.08},
    "online": {"trials": 3, "objects_per_trial": 3, "workspace_samples": 500000, "record_hz": 30.0,
               "trial_capture_compression": "none"},
}  # fmt: skip


class Run(RunDir):
    """A run directory read through typed records (see the module docstring)."""

    def scenario(self) -> Scenario:
        return Scenario.from_json_dict(self.info["scenario"])

    def settings(self) -> RunSettings:
        """The recorded settings (format 1: FORMAT_1_SETTINGS); ValueError naming a bad field."""
        recorded = FORMAT_1_SETTINGS if self.info.get("format_version") == 1 else self.info.get("settings") or {}
        recorded = _with_legacy(recorded)
        try:
            return RunSettings.from_json_dict(recorded)
        except ValueError as exc:
            raise ValueError(f"{self.root}: meta/info.json {exc}") from None

    def _need(self, rel: str, stage: str) -> Any:
        p = self.path(rel)
        if not p.is_file():
            raise ValueError(f"{self.root}: no {rel}; run the {stage} stage first")
        return p

    def intrinsics(self) -> CameraIntrinsics:
        """The estimated camera (calibration/intrinsics.json)."""
        return CameraIntrinsics.read(self._need("calibration/intrinsics.json", "calibrate"))

    def handeye(self) -> HandEyeResult:
        """The hand-eye result (handeye/handeye.json): X_BC or X_GC by its setup."""
        return HandEyeResult.read(self._need("handeye/handeye.json", "hand-eye"))

    def table(self, intr: CameraIntrinsics | None = None) -> TableModel:
        """The fixed camera's table model (table/table.json) for these intrinsics (default: the run's)."""
        import json

        p = self._need("table/table.json", "table")
        intr = intr or self.intrinsics()
        try:
            return TableModel.from_json_dict(json.loads(p.read_text()), intr)
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{p}: not a table model ({exc})") from None

    def truth_errors(self) -> CalibrationTruth:
        """The calibration and hand-eye errors against the simulation's truth (the trials' summary)."""
        import json

        cal = json.loads(self._need("calibration/truth_errors.json", "calibrate").read_text())
        he = json.loads(self._need("handeye/truth_errors.json", "hand-eye").read_text())
        return CalibrationTruth(float(cal["fx_rel"]), float(cal["cx_px"]), float(he["X_BC_rotation_deg"]),
                                1000 * float(he["X_BC_translation_m"]))  # fmt: skip


@dataclass(frozen=True)
class CalibrationTruth:
    """How far the run's estimated camera and X_BC are from the truth."""

    intrinsics_fx_rel: float = field(default=math.nan, metadata={"unit": "1"})
    intrinsics_cx_px: float = field(default=math.nan, metadata={"unit": "px"})
    handeye_rot_deg: float = field(default=math.nan, metadata={"unit": "deg"})
    handeye_trans_mm: float = field(default=math.nan, metadata={"unit": "mm"})


def truth_B(X_WO: dict[str, np.ndarray], X_WB: np.ndarray) -> dict[str, tuple[np.ndarray, float]]:
    """{object: (p_BO (3,) m, yaw about z_B rad)} of poses X_WO (4, 4): the ground truth perception is
    measured against (the online trial reads X_WO from the simulation, its replay from the recording)."""
    from edgegrasp.frames import inv_X

    X_BW = inv_X(X_WB)
    out = {}
    for name, X in X_WO.items():
        X_BO = X_BW @ X
        out[name] = (X_BO[:3, 3].copy(), math.atan2(X_BO[1, 0], X_BO[0, 0]))
    return out
