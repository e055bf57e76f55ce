"""Hand-eye calibration, eye-in-hand and eye-to-hand, with every OpenCV method side by side, a joint
refinement on image reprojection error, and a leave-one-out uncertainty.

Frames (design/arm.md): B robot base, G gripper/flange, C camera, K calibration board.
- eye-in-hand (camera on the gripper): unknowns X_GC and X_BK, with X_BK = X_BG_i X_GC X_CK_i.
- eye-to-hand (fixed camera, board on the gripper): unknowns X_BC and X_GK, X_BC X_CK_i = X_BG_i X_GK.
The two are the same problem with the robot poses inverted (OpenCV's documented trick), so one code
path serves both, with M the camera's mount and N the board's: the unknowns are X_MC (X_GC eye-in-hand,
X_BC eye-to-hand) and X_NK (X_BK eye-in-hand, X_GK eye-to-hand).

OpenCV conventions are converted here: ``calibrateHandEye(R_gripper2base = R_BG, R_target2cam = R_CK)``
returns cam2gripper = X_GC; ``calibrateRobotWorldHandEye(world2cam = X_CK, base2gripper = X_GB)`` returns
base2world = X_KB and gripper2cam = X_CG (Shah 2013; Li, Wang & Wu 2010).

Refinement: least squares over both unknowns (rotation vector + translation each) of the reprojection
error of every board corner in every view, Huber loss (scale 1 px), started from the best linear method.
Uncertainty: leave-one-out (delete-one jackknife) spread of the refined result; for many views a
delete-group jackknife with at most ``loo_groups`` groups.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np

from edgegrasp.frames import X_from_rvec_tvec, inv_X, make_X, pose_error, rvec_from_R

Setup = Literal["eye-in-hand", "eye-to-hand"]
HAND_EYE_METHODS = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
RWHE_METHODS = {"shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, "li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}


@dataclass(frozen=True)
class HandEyeView:
    """One robot pose and what the camera saw: X_BG (4, 4) m; X_CK (4, 4) m from PnP; corners (m, 2) px
    with their board points (m, 3) m."""

    name: str
    X_BG: np.ndarray
    X_CK: np.ndarray
    corners_px: np.ndarray
    board_pts_m: np.ndarray


@dataclass(frozen=True)
class HandEyeConfig:
    setup: Setup = "eye-to-hand"
    loss_scale_px: float = 1.0
    outlier_factor: float = 3.0  # a view whose reprojection RMS exceeds this x the median is dropped
    loo_groups: int = 20
    failure_reprojection_px: float = 20.0  # a method whose reprojection RMS exceeds this has failed
    # 1-sigma uncertainty of the intrinsics (calibrate-camera's std_intrinsics: fx, fy, cx, cy in px),
    # propagated into the reported spread; the views alone cannot see a biased camera model.
    intrinsics_std: tuple[tuple[str, float], ...] = ()


@dataclass(frozen=True)
class MethodResult:
    name: str
    X_MC: np.ndarray  # X_GC (eye-in-hand) or X_BC (eye-to-hand)
    X_NK: np.ndarray  # X_BK (eye-in-hand) or X_GK (eye-to-hand)
    reprojection_rms_px: float
    rotation_consistency_deg: float  # spread of the per-view implied world unknown: rotation
    translation_consistency_m: float  # ... and translation
    failed: bool = False
    note: str = ""
    loo_spread_deg: float = math.nan  # jackknife standard error of X_MC: rotation (deg) ...
    loo_spread_m: float = math.nan  # ... and translation (m)


@dataclass(frozen=True)
class HandEyeReport:
    setup: Setup
    chosen: str
    X_MC: np.ndarray
    X_NK: np.ndarray
    reprojection_rms_px: float
    loo_spread_deg: float
    loo_spread_m: float
    methods: tuple[MethodResult, ...]
    views_used: tuple[str, ...]
    views_rejected: tuple[tuple[str, str], ...]
    degeneracy: dict[str, float]
    warnings: tuple[str, ...] = field(default_factory=tuple)


# --- small SE(3) helpers --------------------------------------------------------------------------


def _to_params(X: np.ndarray) -> np.ndarray:
    """(6,): rotation vector (rad) and translation (m) of X."""
    return np.concatenate([rvec_from_R(X[:3, :3]), X[:3, 3]])


def _from_params(p: np.ndarray) -> np.ndarray:
    return X_from_rvec_tvec(p[:3], p[3:6])


def average_pose(Xs: list[np.ndarray]) -> np.ndarray:
    """Chordal L2 mean of rotations (SVD projection of the summed matrices) and mean translation."""
    U, _, Vt = np.linalg.svd(sum(X[:3, :3] for X in Xs))
    R = U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt
    return make_X(R, np.mean([X[:3, 3] for X in Xs], axis=0))


def pose_difference(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    """(rotation deg, translation m) between two poses: frames.pose_error in the hand-eye report's units."""
    rot_rad, dist_m = pose_error(A, B)
    return math.degrees(rot_rad), dist_m


# --- the model: which chain each setup uses -------------------------------------------------------


def _robot(view: HandEyeView, setup: Setup) -> np.ndarray:
    """The robot pose in the 'eye-in-hand' role: X_BG itself, or its inverse for eye-to-hand."""
    return view.X_BG if setup == "eye-in-hand" else inv_X(view.X_BG)


def predicted_X_CK(view: HandEyeView, X_MC: np.ndarray, X_NK: np.ndarray, setup: Setup) -> np.ndarray:
    """X_CK implied by the unknowns: inv(X_MC) inv(robot) X_NK (both setups)."""
    return inv_X(X_MC) @ inv_X(_robot(view, setup)) @ X_NK


def _world_from_hand(views: list[HandEyeView], X_MC: np.ndarray, setup: Setup) -> tuple[np.ndarray, list[np.ndarray]]:
    each = [_robot(v, setup) @ X_MC @ v.X_CK for v in views]
    return average_pose(each), each


def _pixels(K: np.ndarray, dist: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Points (m, 3) m in the camera frame -> pixels (m, 2): pinhole K and Brown-Conrady distortion
    (k1, k2, p1, p2, k3), OpenCV's model (Brown 1966; OpenCV calib3d docs)."""
    x, y = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
    k1, k2, p1, p2, k3 = dist
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=1)


def project(K: np.ndarray, dist: np.ndarray, X_CK: np.ndarray, pts_K: np.ndarray) -> np.ndarray:
    """Board points (m, 3) in K -> pixels (m, 2) through pose X_CK and the Brown-Conrady model."""
    return _pixels(K, dist, pts_K @ X_CK[:3, :3].T + X_CK[:3, 3])


def project_many(K: np.ndarray, dist: np.ndarray, X_CK: np.ndarray, pts_K: np.ndarray) -> np.ndarray:
    """``project`` with a pose per point: X_CK (m, 4, 4), board points (m, 3) in K -> pixels (m, 2)."""
    return _pixels(K, dist, np.einsum("mij,mj->mi", X_CK[:, :3, :3], pts_K) + X_CK[:, :3, 3])


def reprojection_residuals(
    views: list[HandEyeView], X_MC: np.ndarray, X_NK: np.ndarray, K: np.ndarray, dist: np.ndarray, setup: Setup
) -> list[np.ndarray]:
    """Per view (m, 2) residuals in px of the corners predicted through the calibrated chain."""
    return [project(K, dist, predicted_X_CK(v, X_MC, X_NK, setup), v.board_pts_m) - v.corners_px for v in views]


def _rms(res: list[np.ndarray]) -> float:
    r = np.concatenate(res)
    return float(np.sqrt(np.mean(np.sum(r * r, axis=1))))


# --- the linear methods ---------------------------------------------------------------------------


def opencv_methods(views: list[HandEyeView], setup: Setup) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every OpenCV solution as (X_MC, X_NK)."""
    robot = [_robot(v, setup) for v in views]
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    Rg = [X[:3, :3] for X in robot]
    tg = [X[:3, 3].reshape(3, 1) for X in robot]
    Rt = [v.X_CK[:3, :3] for v in views]
    tt = [v.X_CK[:3, 3].reshape(3, 1) for v in views]
    for name, flag in HAND_EYE_METHODS.items():
        try:
            R, t = cv2.calibrateHandEye(Rg, tg, Rt, tt, method=flag)
        except cv2.error:
            continue
        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
            continue  # a method that broke down on these poses (NaN) has no result to report
        X_MC = make_X(R, t.ravel())
        out[name] = (X_MC, _world_from_hand(views, X_MC, setup)[0])
    inv_robot = [inv_X(X) for X in robot]
    for name, flag in RWHE_METHODS.items():
        try:
            # base2world = X_KN (the board's frame K, OpenCV's "world"), gripper2cam = X_CM (module docstring)
            R_KN, p_KN, R_CM, p_CM = cv2.calibrateRobotWorldHandEye(
                Rt, tt, [X[:3, :3] for X in inv_robot], [X[:3, 3].reshape(3, 1) for X in inv_robot], method=flag
            )
        except cv2.error:
            continue
        if not all(np.all(np.isfinite(a)) for a in (R_KN, p_KN, R_CM, p_CM)):
            continue
        out[name] = (inv_X(make_X(R_CM, p_CM.ravel())), inv_X(make_X(R_KN, p_KN.ravel())))
    return out


def refine(
    views: list[HandEyeView],
    X_MC: np.ndarray,
    X_NK: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray,
    setup: Setup,
    loss_scale_px: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Minimise the corners' reprojection error over both unknowns (Huber loss)."""
    from scipy.optimize import least_squares

    # every view's corners in one array, so each of the solver's ~900 evaluations is a few vectorised
    # products instead of a Python loop over the views: view index (m,), board points (m, 3) in K,
    # the inverse robot poses (n, 4, 4)
    which = np.concatenate([np.full(len(v.board_pts_m), i) for i, v in enumerate(views)])
    pts_K = np.concatenate([v.board_pts_m for v in views])
    corners_px = np.concatenate([v.corners_px for v in views])
    inv_robot = np.stack([inv_X(_robot(v, setup)) for v in views])

    def fun(p: np.ndarray) -> np.ndarray:
        X_CK = inv_X(_from_params(p[:6])) @ inv_robot @ _from_params(p[6:])  # (n, 4, 4)
        return (project_many(K, dist, X_CK[which], pts_K) - corners_px).ravel()

    p0 = np.concatenate([_to_params(X_MC), _to_params(X_NK)])
    sol = least_squares(fun, p0, loss="huber", f_scale=loss_scale_px, x_scale="jac", method="trf")
    return _from_params(sol.x[:6]), _from_params(sol.x[6:])


# --- diagnostics ----------------------------------------------------------------------------------


def degeneracy(views: list[HandEyeView], setup: Setup) -> dict[str, float]:
    """How well the relative robot motions constrain the problem: the spread of their rotation axes
    (ratio of the smallest to the largest singular value of the axis matrix, 0 = all parallel, 1 =
    isotropic), the median relative rotation angle, and the condition number of the Tsai-Lenz system."""
    robot = [_robot(v, setup) for v in views]
    axes, angles = [], []
    for i in range(len(robot)):
        for j in range(i + 1, len(robot)):
            R = robot[i][:3, :3].T @ robot[j][:3, :3]
            rvec = rvec_from_R(R)
            a = float(np.linalg.norm(rvec))
            if a > math.radians(1.0):
                axes.append(rvec / a)
                angles.append(a)
    if len(axes) < 2:
        return {"axis_spread": 0.0, "median_angle_deg": 0.0, "condition": math.inf}
    A = np.array(axes)
    s = np.linalg.svd(A.T @ A, compute_uv=False)
    return {
        "axis_spread": float(math.sqrt(s[-1] / s[0])),
        "median_angle_deg": math.degrees(float(np.median(angles))),
        "condition": float(math.sqrt(s[0] / max(s[-1], 1e-300))),
    }


def _consistency(views: list[HandEyeView], X_MC: np.ndarray, setup: Setup) -> tuple[float, float]:
    mean, each = _world_from_hand(views, X_MC, setup)
    d = [pose_difference(mean, X) for X in each]
    return float(np.sqrt(np.mean([a * a for a, _ in d]))), float(np.sqrt(np.mean([t * t for _, t in d])))


def _leave_out_groups(views: list[HandEyeView], groups: int) -> tuple[int, list[list[HandEyeView]]]:
    """(k, the k view subsets): each leaves out every k-th view from a different offset."""
    k = min(len(views), groups)
    return k, [[v for i, v in enumerate(views) if i % k != g] for g in range(k)]


def _jackknife_error(diffs: list[tuple[float, float]], k: int) -> tuple[float, float]:
    """sqrt((k - 1) / k * sum d_i^2) for the rotation and translation changes d_i (degrees, metres)."""
    a = np.array(diffs, dtype=float).reshape(-1, 2)
    scale = (k - 1) / k
    return math.sqrt(scale * float(np.sum(a[:, 0] ** 2))), math.sqrt(scale * float(np.sum(a[:, 1] ** 2)))


def _loo_spread(
    views: list[HandEyeView],
    X_MC: np.ndarray,
    X_NK: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray,
    cfg: HandEyeConfig,
) -> tuple[float, float]:
    """Jackknife standard error of the refined hand unknown (degrees, metres): refit without each view
    (or, for more than loo_groups views, without each of loo_groups interleaved groups), then
    sqrt((k - 1) / k * sum d_i^2), d_i the change from the full-data estimate."""
    k, subsets = _leave_out_groups(views, cfg.loo_groups)
    diffs = []
    for keep in subsets:
        H, _ = refine(keep, X_MC, X_NK, K, dist, cfg.setup, cfg.loss_scale_px)
        diffs.append(pose_difference(X_MC, H))
    return _jackknife_error(diffs, k)


def _linear_loo_spread(views: list[HandEyeView], setup: Setup, groups: int) -> dict[str, tuple[float, float]]:
    """Jackknife standard error of every linear method's hand unknown (degrees, metres), the same
    grouping as _loo_spread: how far each method's answer moves when a few views are left out."""
    k, subsets = _leave_out_groups(views, groups)
    full = opencv_methods(views, setup)
    d: dict[str, list[tuple[float, float]]] = {name: [] for name in full}
    for keep in subsets:
        if len(keep) < 3:
            continue
        for name, (H, _) in opencv_methods(keep, setup).items():
            if name in d:
                d[name].append(pose_difference(full[name][0], H))
    return {name: _jackknife_error(diffs, k) if len(diffs) == k else (math.nan, math.nan) for name, diffs in d.items()}


def _intrinsics_spread(
    views: list[HandEyeView],
    X_MC: np.ndarray,
    X_NK: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray,
    cfg: HandEyeConfig,
) -> tuple[float, float]:
    """Linear propagation of the intrinsics' 1-sigma errors: refit with each of fx, fy, cx, cy moved
    by its sigma and add the changes in quadrature (degrees, metres)."""
    where = {"fx": (0, 0), "fy": (1, 1), "cx": (0, 2), "cy": (1, 2)}
    rot2 = trans2 = 0.0
    for name, sigma in cfg.intrinsics_std:
        if name not in where or not (sigma > 0 and math.isfinite(sigma)):
            continue
        Kp = K.copy()
        Kp[where[name]] += sigma
        H, _ = refine(views, X_MC, X_NK, Kp, dist, cfg.setup, cfg.loss_scale_px)
        dr, dt = pose_difference(X_MC, H)
        rot2 += dr * dr
        trans2 += dt * dt
    return math.sqrt(rot2), math.sqrt(trans2)


def _best_other_setup_rms(views: list[HandEyeView], K: np.ndarray, dist: np.ndarray, setup: Setup) -> float:
    """Best linear method's reprojection RMS with the robot poses inverted (the other setup)."""
    other: Setup = "eye-to-hand" if setup == "eye-in-hand" else "eye-in-hand"
    rms = [_rms(reprojection_residuals(views, H, W, K, dist, other)) for H, W in opencv_methods(views, other).values()]
    return min((r for r in rms if math.isfinite(r)), default=math.inf)


def _check_motion(views: list[HandEyeView], setup: Setup) -> tuple[dict[str, float], list[str]]:
    """(degeneracy measures, warnings): refuses too few views or rotations about parallel axes only
    (Tsai & Lenz: two non-parallel rotation axes are needed); warns of translations in millimetres."""
    if len(views) < 3:
        raise ValueError(f"only {len(views)} usable views; hand-eye calibration needs at least 3")
    deg = degeneracy(views, setup)
    if deg["axis_spread"] < 0.02:
        raise ValueError(
            "degenerate motion: the robot's relative rotations are about parallel axes only "
            f"(axis spread {deg['axis_spread']:.3f}); "
            "rotate the gripper about at least two different axes"
        )
    warnings = []
    median_t = float(np.median([np.linalg.norm(v.X_BG[:3, 3]) for v in views]))
    if median_t > 10.0:
        warnings.append(
            f"robot translations look like millimetres (median |t| = {median_t:.0f}); poses must be in metres"
        )
    return deg, warnings


def _linear_methods(
    views: list[HandEyeView], K: np.ndarray, dist: np.ndarray, cfg: HandEyeConfig
) -> list[MethodResult]:
    """Every OpenCV method on the views, scored by reprojection RMS (failed: not finite or over
    failure_reprojection_px); ValueError, with a hint at inverted poses, when every method failed."""
    sols = opencv_methods(views, cfg.setup)
    methods = []
    for name, (X_MC, X_NK) in sols.items():
        rms = _rms(reprojection_residuals(views, X_MC, X_NK, K, dist, cfg.setup))
        rc, tc = _consistency(views, X_MC, cfg.setup)
        failed = not math.isfinite(rms) or rms > cfg.failure_reprojection_px
        note = f"failed: reprojection RMS {rms:.1f} px; result not usable" if failed else ""
        methods.append(MethodResult(name, X_MC, X_NK, rms, rc, tc, failed, note))
    for name in (*HAND_EYE_METHODS, *RWHE_METHODS):
        if name not in sols:
            nan = np.full((4, 4), math.nan)
            note = "failed: OpenCV raised an error or returned NaN on these poses"
            methods.append(MethodResult(name, nan, nan, math.nan, math.nan, math.nan, True, note))
    if not any(not m.failed for m in methods):
        alt = _best_other_setup_rms(views, K, dist, cfg.setup)
        hint = (
            f"; inverted, the poses fit ({alt:.2f} px): are they X_GB instead of X_BG, or is the setup the other one?"
            if alt < cfg.failure_reprojection_px
            else ": wrong units, intrinsics or board?"
        )
        raise ValueError(
            f"every hand-eye method failed (reprojection RMS over {cfg.failure_reprojection_px:g} px){hint}"
        )
    return methods


def _outlier_views(views: list[HandEyeView], X_MC: np.ndarray, X_NK: np.ndarray, K: np.ndarray, dist: np.ndarray,
                   cfg: HandEyeConfig) -> list[tuple[int, str]]:  # fmt: skip
    """(index, reason) of the views whose reprojection RMS exceeds outlier_factor x the median (and
    the median by 1 px); none when dropping them would leave fewer than 3."""
    per_view = [float(np.sqrt(np.mean(np.sum(r * r, axis=1))))
                for r in reprojection_residuals(views, X_MC, X_NK, K, dist, cfg.setup)]  # fmt: skip
    med = float(np.median(per_view))
    bad = [i for i, e in enumerate(per_view) if e > cfg.outlier_factor * med and e > med + 1.0]
    if len(views) - len(bad) < 3:
        return []
    return [(i, f"outlier: reprojection RMS {per_view[i]:.2f} px vs median {med:.2f} px") for i in bad]


def solve(
    views: list[HandEyeView],
    K: np.ndarray,
    dist: np.ndarray,
    cfg: HandEyeConfig | None = None,
    rejected: list[tuple[str, str]] | None = None,
) -> HandEyeReport:
    """Every method, the refinement, outlier views, the LOO spread; chooses by reprojection error."""
    cfg = cfg or HandEyeConfig()
    rejected = list(rejected or [])
    views = sorted(views, key=lambda v: v.name)  # the result must not depend on input order
    deg, warnings = _check_motion(views, cfg.setup)
    for _ in range(3):  # linear methods, refinement from the best; drop outlier views and again
        methods = _linear_methods(views, K, dist, cfg)
        start = min((m for m in methods if not m.failed), key=lambda m: m.reprojection_rms_px)
        X_MC, X_NK = refine(views, start.X_MC, start.X_NK, K, dist, cfg.setup, cfg.loss_scale_px)
        bad = _outlier_views(views, X_MC, X_NK, K, dist, cfg)
        if not bad:
            break
        for i, why in sorted(bad, reverse=True):
            rejected.append((views[i].name, why))
            del views[i]
    alt = _best_other_setup_rms(views, K, dist, cfg.setup)
    if alt < 0.5 * start.reprojection_rms_px:
        warnings.append(
            f"the robot poses fit far better inverted ({alt:.2f} px vs {start.reprojection_rms_px:.2f} px): "
            "are they X_GB instead of X_BG, or is the setup the other one?"
        )
    every, best = _choose(views, methods, start.name, X_MC, X_NK, K, dist, cfg)
    return HandEyeReport(
        setup=cfg.setup, chosen=best.name, X_MC=best.X_MC, X_NK=best.X_NK,
        reprojection_rms_px=best.reprojection_rms_px, loo_spread_deg=best.loo_spread_deg,
        loo_spread_m=best.loo_spread_m, methods=every, views_used=tuple(v.name for v in views),
        views_rejected=tuple(rejected), degeneracy=deg, warnings=tuple(warnings),
    )  # fmt: skip


def _choose(
    views: list[HandEyeView],
    methods: list[MethodResult],
    start: str,
    X_MC: np.ndarray,
    X_NK: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray,
    cfg: HandEyeConfig,
) -> tuple[tuple[MethodResult, ...], MethodResult]:
    """(every method with its jackknife spread, and the refined result; the chosen one, least
    reprojection RMS). The chosen one's spread adds the intrinsics' uncertainty (cfg.intrinsics_std)."""
    rms = _rms(reprojection_residuals(views, X_MC, X_NK, K, dist, cfg.setup))
    rc, tc = _consistency(views, X_MC, cfg.setup)
    lin_spread = _linear_loo_spread(views, cfg.setup, cfg.loo_groups)
    methods = [
        dataclasses.replace(m, loo_spread_deg=lin_spread.get(m.name, (math.nan,) * 2)[0],
                            loo_spread_m=lin_spread.get(m.name, (math.nan,) * 2)[1])
        for m in methods
    ]  # fmt: skip
    refined = MethodResult(f"refined (from {start})", X_MC, X_NK, rms, rc, tc)
    best = min((m for m in (*methods, refined) if not m.failed), key=lambda m: m.reprojection_rms_px)
    loo_deg, loo_m = _loo_spread(views, best.X_MC, best.X_NK, K, dist, cfg)
    k_deg, k_m = _intrinsics_spread(views, best.X_MC, best.X_NK, K, dist, cfg)
    loo_deg, loo_m = math.hypot(loo_deg, k_deg), math.hypot(loo_m, k_m)
    if best is refined:
        refined = dataclasses.replace(refined, loo_spread_deg=loo_deg, loo_spread_m=loo_m)
        best = refined
    else:
        best = dataclasses.replace(best, loo_spread_deg=loo_deg, loo_spread_m=loo_m)
    return (*methods, refined), best
