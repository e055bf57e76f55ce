"""Inverse kinematics on the Pinocchio model: damped least squares on SE(3), and the grasp family.

Numerical IK (Levenberg-Marquardt / damped least squares, Sugihara 2011 damping): the error is the
body twist e = log6(X_BG(q)^-1 X_BG*) (Pinocchio ``pin.log6``), its Jacobian -Jlog6 J_local, the step
dq = (J^T J + lambda I)^-1 J^T e with lambda = damping * |e|^2 + min_damping, applied with
``pin.integrate`` and projected onto the joint limits. Random restarts (seeded RNG) when progress
stalls; a wall-clock budget, or only the iteration budget (``budget="iterations"``: the same answer
on a loaded machine as on an idle one, which planners that must replay bit for bit need). Never
raises for an unreachable target: the result says why.

The grasp family (design/arm.md): approach z_G tilted up to 45 deg from straight down, yaw from the
object's symmetries; every candidate is solved and the best feasible one is chosen by joint-limit
margin, manipulability and tilt.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import pinocchio as pin

from edgegrasp.arm.analytic import cross3
from edgegrasp.arm.chain import SerialChain
from edgegrasp.arm.model import ArmModel, ChainModel
from edgegrasp.frames import make_X, pin_from_X, pose_error

IkMode = Literal["pose", "position"]
IkMethod = Literal["auto", "dls"]
IkBudget = Literal["time", "iterations"]
Symmetry = Literal["parallel", "box", "cylinder"]


@dataclass(frozen=True)
class IkConfig:
    """Solver settings. tol is on |log6| (m and rad together) for 'pose', on metres for 'position'."""

    mode: IkMode = "pose"
    method: IkMethod = "auto"  # auto: closed-form branches (when the arm allows) polished by DLS; dls: DLS only
    dls_fallback: bool = True  # auto mode: if no closed-form branch is within limits, still search by DLS
    tol: float = 1e-9
    success_tol: float = 1e-5  # the TRAC-IK protocol's success threshold
    max_iterations: int = 60  # per attempt
    max_attempts: int = 200  # the seed plus random restarts
    timeout_ms: float = 5.0
    # "time": stop at timeout_ms of wall clock (the TRAC-IK protocol); "iterations": stop only at
    # max_attempts x max_iterations, so the answer does not depend on the machine's load (deterministic)
    budget: IkBudget = "time"
    damping: float = 1e-3
    min_damping: float = 1e-12
    max_step_rad: float = 1.0  # largest joint-space step norm per iteration
    stall_ratio: float = 0.999  # restart if |e| shrinks less than this over stall_window iterations
    stall_window: int = 8
    seed: int = 0

    def __post_init__(self) -> None:
        if self.mode not in ("pose", "position"):
            raise ValueError(f"unknown IK mode {self.mode!r}; expected 'pose' or 'position'")
        if self.method not in ("auto", "dls"):
            raise ValueError(f"unknown IK method {self.method!r}; expected 'auto' or 'dls'")
        if self.budget not in ("time", "iterations"):
            raise ValueError(f"unknown IK budget {self.budget!r}; expected 'time' or 'iterations'")
        for name in ("tol", "success_tol", "timeout_ms", "max_step_rad"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"IkConfig.{name} must be positive and finite, got {v}")
        if self.max_iterations < 1 or self.max_attempts < 1:
            raise ValueError("IkConfig.max_iterations and max_attempts must be >= 1")


@dataclass(frozen=True)
class IkResult:
    """Outcome of one IK solve. q_rad (6,) is the best configuration found (within limits)."""

    q_rad: np.ndarray
    success: bool
    error: float  # |log6| for pose mode, position error (m) for position mode
    position_error_m: float
    rotation_error_rad: float
    iterations: int
    attempts: int
    time_ms: float
    reason: str
    start: str = ""  # which start the returned solution came from: "seed", "closed-form branch k", "restart k"
    redundancy: int = 0  # joints beyond the task's 6 (pose) or 3 (position): the self-motion's dimension

    def to_json_dict(self) -> dict[str, object]:
        return {
            "success": self.success,
            "reason": self.reason,
            "start": self.start,
            "redundancy": self.redundancy,
            "q_rad": self.q_rad.tolist(),
            "error": self.error,
            "position_error_m": self.position_error_m,
            "rotation_error_rad": self.rotation_error_rad,
            "iterations": self.iterations,
            "attempts": self.attempts,
            "time_ms": self.time_ms,
        }


def _check_target(X_target: np.ndarray) -> np.ndarray:
    X = np.asarray(X_target, dtype=float)
    if X.shape != (4, 4):
        raise ValueError(f"target pose must be a (4, 4) transform, got shape {X.shape}")
    if not np.isfinite(X).all():
        raise ValueError("target pose contains NaN or inf")
    # on Python floats: numpy's per-call cost dominates on a 3 x 3
    (a, b, c, _), (d, e, f, _), (g, h, i, _) = X[:3].tolist()
    cols = ((a, d, g), (b, e, h), (c, f, i))
    gram_err = max(
        abs(sum(u[k] * v[k] for k in range(3)) - (1.0 if m == n else 0.0))
        for m, u in enumerate(cols)
        for n, v in enumerate(cols)
        if n >= m
    )
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if gram_err > 1e-6 or det < 0:
        raise ValueError("target pose rotation is not a proper rotation matrix")
    return X


_EYE = {m: np.eye(m) for m in (3, 6)}
try:  # numpy's gufunc behind np.linalg.solve, without its per-call checks (6 us instead of 20 on a 6 x 6)
    from numpy.linalg import _umath_linalg

    def _solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
        return _umath_linalg.solve1(A, b)  # type: ignore[no-any-return]

except (ImportError, AttributeError):  # pragma: no cover - another numpy layout
    _solve = np.linalg.solve  # type: ignore[assignment]


def chain_ik_config(**overrides: Any) -> IkConfig:
    """IkConfig for a chain without a closed form: shorter attempts restarted sooner (15 iterations; a
    stall is < 20 % progress over 4), damping 1e-2 and steps up to 2 rad. Tuned on pybullet_data's
    Panda, xArm6 and iiwa, 400 poses each, TRAC-IK's protocol interleaved with TRAC-IK itself: within
    5 ms 0.91 / 0.94 / 0.96 solved (the defaults: 0.87 / 0.92 / 0.96; TRAC-IK 0.86 / 0.93 / 0.93).
    The benchmark on 10,000 held-out seeds: benchmarks/run.py --only arms."""
    base: dict[str, Any] = {"max_iterations": 15, "stall_window": 4, "stall_ratio": 0.8, "damping": 1e-2,
                            "max_step_rad": 2.0}  # fmt: skip
    return IkConfig(**{**base, **overrides})


def reach_check(arm: ArmModel | ChainModel, X_target: np.ndarray, mode: IkMode) -> str | None:
    """Cheap necessary condition from the spec: the wrist centre must lie in the reachable shell.

    Joints 1-3 intersect at the shoulder q_1 and joints 5-6 at F, so |p_BF - q_1| lies in
    [inner_radius, L1 + L2]. Any other chain: the tip within its reach bound of the shoulder
    (SerialChain.reach_bound_m). Returns a reason string when the target is certainly unreachable.
    """
    spec = arm.spec
    if isinstance(spec, SerialChain):
        r = float(np.linalg.norm(X_target[:3, 3] - spec.shoulder_m))
        if r > spec.tip_reach_bound_m + 1e-9:
            bound = spec.tip_reach_bound_m
            return f"unreachable: target {r:.4f} m from the shoulder, beyond the chain's reach bound {bound:.4f} m"
        return None
    shoulder = spec.q_points_m[0]
    if mode == "pose":
        p_BF = X_target[:3, :3] @ spec.p_GF_m + X_target[:3, 3]
        d = p_BF - shoulder
        r = math.sqrt(float(d @ d))
        if r > spec.reach_m + 1e-9:
            return (
                f"unreachable: target wrist centre {r:.4f} m from the shoulder, beyond the reach {spec.reach_m:.4f} m"
            )
        if r < spec.inner_radius_m - 1e-9:
            return (
                f"unreachable: target wrist centre {r:.4f} m from the shoulder, inside the elbow-limited "
                f"cavity (radius {spec.inner_radius_m:.5f} m)"
            )
    else:
        r = float(np.linalg.norm(X_target[:3, 3] - shoulder))
        if r > spec.reach_m + spec.hand_m + 1e-9:
            reach = spec.reach_m + spec.hand_m
            return f"unreachable: target {r:.4f} m from the shoulder, beyond the TCP reach {reach:.4f} m"
    return None


def _ik_starts(
    arm: ArmModel | ChainModel, X_t: np.ndarray, q: np.ndarray, cfg: IkConfig
) -> tuple[list[np.ndarray], int] | str:
    """The deterministic starts of the search: the closed-form branches (auto, pose mode, an arm with
    a closed form), nearest the seed first, then the seed q; with the number of branches. A reason
    string when no closed-form branch lies within the limits and no DLS fallback is allowed."""
    if not (cfg.method == "auto" and cfg.mode == "pose" and arm.closed_form is not None):
        return [q], 0
    branches = arm.closed_form.solve(X_t)
    if len(branches) == 0 and not cfg.dls_fallback:
        return "no closed-form IK branch within the joint limits"
    order = np.argsort(np.abs(branches - q).sum(axis=1))
    return [branches[i] for i in order] + [q], len(branches)


@dataclass
class _DlsSearch:
    """The state of one IK search across its attempts: the best configuration and error so far, the
    iterations spent, the deadline (perf_counter seconds; inf for an iteration budget)."""

    arm: ArmModel | ChainModel
    cfg: IkConfig
    pin_X_target: Any  # pin.SE3 of X_target
    p_target_m: np.ndarray  # (3,)
    deadline_s: float
    best_q: np.ndarray
    best_err: float = math.inf
    iterations: int = 0
    attempt_no: int = 0  # the attempt running now (1-based)
    best_attempt: int = 0  # the attempt that found best_q

    def error(self, q: np.ndarray) -> tuple[np.ndarray, Any]:
        """(error vector, X_GT: the target in the TCP's frame as pin.SE3, pose mode only): log6(X_GT)
        in pose mode, the position error p_target - p_BG in B in position mode."""
        model, data = self.arm.model, self.arm.data
        pin.forwardKinematics(model, data, q)
        X_BG = pin.updateFramePlacement(model, data, self.arm.tcp_frame)
        if self.cfg.mode == "pose":
            X_GT = X_BG.actInv(self.pin_X_target)
            return pin.log6(X_GT).vector, X_GT
        return self.p_target_m - X_BG.translation, None

    def step(self, q: np.ndarray, e: np.ndarray, X_GT: Any, err: float) -> np.ndarray:
        """One damped least-squares step from q (Nakamura & Hanafusa damping lam = damping err^2 + min)."""
        model, data, fid, cfg = self.arm.model, self.arm.data, self.arm.tcp_frame, self.cfg
        pin.computeJointJacobians(model, data, q)
        if cfg.mode == "pose":
            J = -pin.Jlog6(X_GT.inverse()) @ pin.getFrameJacobian(model, data, fid, pin.LOCAL)
            e = -e
        else:
            J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        lam = cfg.damping * err * err + cfg.min_damping
        m = J.shape[0]
        # dq = J^T (J J^T + lam I)^-1 e: the task-space (m x m, m <= 6) form of the same damped step
        dq = J.T @ _solve(J @ J.T + lam * _EYE[m], e)
        step = float(np.sqrt(dq @ dq))
        if step > cfg.max_step_rad:
            dq *= cfg.max_step_rad / step
        q_new = q + dq if model.nq == model.nv else pin.integrate(model, q, dq)  # revolute/prismatic: a sum
        return np.minimum(np.maximum(q_new, self.arm.lower_rad), self.arm.upper_rad)  # type: ignore[no-any-return]

    def attempt(self, q: np.ndarray) -> None:
        """Iterate from q until converged, stalled, out of iterations or out of time."""
        cfg = self.cfg
        history: list[float] = []
        for _ in range(cfg.max_iterations):
            self.iterations += 1
            e, X_GT = self.error(q)
            err = float(np.sqrt(e @ e))
            if err < self.best_err:
                self.best_err, self.best_q, self.best_attempt = err, q.copy(), self.attempt_no
            if err < cfg.tol:
                return
            q = self.step(q, e, X_GT, err)
            history.append(err)
            if len(history) > cfg.stall_window and history[-1] > cfg.stall_ratio * history[-1 - cfg.stall_window]:
                return
            if time.perf_counter() > self.deadline_s:
                return


def solve_ik(
    arm: ArmModel | ChainModel,
    X_target: np.ndarray,
    q_seed_rad: np.ndarray | None = None,
    config: IkConfig | None = None,
    rng: np.random.Generator | None = None,
) -> IkResult:
    """Solve X_BG(q) = X_target (pose mode) or p_BG(q) = p_target (position mode): the closed-form
    branches (where the arm has them) polished by damped least squares, then DLS from the seed and
    random restarts until converged, out of attempts or out of time.

    X_target: (4, 4) in B. q_seed_rad: (n,) first guess (clipped into limits; default mid-range).
    Deterministic for a given seed, config and rng with ``budget="iterations"``; with the wall-clock
    budget, unless it cuts the search (more often on a loaded machine).
    A redundant chain (n > 6 in pose mode) has a self-motion: DLS's damped minimum-norm steps return
    the solution reached from the start that converged, which the result names (``start``).
    """
    cfg = config or IkConfig()
    X_t = _check_target(X_target)
    lo, hi = arm.lower_rad, arm.upper_rad
    t0 = time.perf_counter()
    q0 = 0.5 * (lo + hi) if q_seed_rad is None else arm.spec.check_q(q_seed_rad)
    if q0.ndim != 1:
        raise ValueError(f"seed must be one configuration ({len(lo)},), got {q0.shape}")
    q = np.clip(q0, lo, hi)
    why = reach_check(arm, X_t, cfg.mode)
    starts = _ik_starts(arm, X_t, q, cfg) if why is None else why
    if isinstance(starts, str):
        return _ik_result(arm, X_t, q, math.inf, False, 0, 0, starts, t0, "", cfg.mode)
    starts_q, n_branches = starts
    deadline_s = t0 + cfg.timeout_ms * 1e-3 if cfg.budget == "time" else math.inf
    search = _DlsSearch(arm, cfg, pin_from_X(X_t), X_t[:3, 3].copy(), deadline_s, q.copy())
    rng = rng if rng is not None else np.random.default_rng(cfg.seed)
    attempt = 0
    q = starts_q.pop(0)
    while attempt < cfg.max_attempts:
        attempt += 1
        search.attempt_no = attempt
        search.attempt(q)
        if search.best_err < cfg.tol or time.perf_counter() > search.deadline_s:
            break
        q = starts_q.pop(0) if starts_q else rng.uniform(lo, hi)
    best = search.best_err
    success = best < cfg.success_tol
    k = search.best_attempt
    start = (
        f"closed-form branch {k}"
        if k <= n_branches
        else ("seed" if k == n_branches + 1 else f"restart {k - n_branches - 1}")
    )
    if success:
        reason = "converged from a closed-form branch" if k <= n_branches else "converged by DLS"
    elif time.perf_counter() > search.deadline_s:
        reason = f"time budget {cfg.timeout_ms:g} ms spent after {attempt} attempts; best error {best:.3g}"
    else:
        reason = f"no solution within joint limits after {attempt} attempts; best error {best:.3g}"
    return _ik_result(arm, X_t, search.best_q, best, success, search.iterations, attempt, reason, t0, start, cfg.mode)


def _ik_result(arm: ArmModel | ChainModel, X_t: np.ndarray, q: np.ndarray, err: float, success: bool, iterations: int,
               attempts: int, reason: str, t0: float, start: str = "", mode: IkMode = "pose") -> IkResult:  # fmt: skip
    """The IkResult of configuration q: its pose error against X_t measured again by FK."""
    pin.forwardKinematics(arm.model, arm.data, q)
    rot, dist = pose_error(pin.updateFramePlacement(arm.model, arm.data, arm.tcp_frame).homogeneous, X_t)
    return IkResult(q_rad=q.copy(), success=success, error=err, position_error_m=dist, rotation_error_rad=rot,
                    iterations=iterations, attempts=attempts, time_ms=(time.perf_counter() - t0) * 1e3,
                    reason=reason, start=start, redundancy=max(0, len(q) - (6 if mode == "pose" else 3)))  # fmt: skip


# --- grasp family -------------------------------------------------------------------------------


@dataclass(frozen=True)
class GraspFamilyConfig:
    """The grasp family of design/arm.md and how candidates are ranked."""

    max_tilt_rad: float = math.pi / 4  # approach up to 45 deg from straight down
    tilt_levels: int = 3  # tilt samples above zero: max_tilt * k / tilt_levels, k = 1..tilt_levels
    azimuth_samples: int = 8  # directions of the tilt around the vertical
    cylinder_yaw_samples: int = 12  # yaw samples over [0, pi) for a rotationally symmetric object
    weight_margin: float = 1.0  # joint-limit margin (fraction of range, normalised to 0..1)
    weight_manipulability: float = 0.5  # Yoshikawa measure, normalised by the best candidate
    weight_tilt: float = 0.5  # penalty per max_tilt of tilt
    # The closed-form branches are exhaustive, so a candidate without one is infeasible: no DLS search.
    ik: IkConfig = field(
        default_factory=lambda: IkConfig(timeout_ms=2.0, max_attempts=4, dls_fallback=False, budget="iterations")
    )

    def __post_init__(self) -> None:
        if not (0.0 <= self.max_tilt_rad <= math.pi / 2):
            raise ValueError("GraspFamilyConfig.max_tilt_rad must be within [0, pi/2]")
        if self.tilt_levels < 0 or self.azimuth_samples < 1 or self.cylinder_yaw_samples < 1:
            raise ValueError("GraspFamilyConfig sample counts must be positive")


@dataclass(frozen=True)
class GraspCandidate:
    """One member of the family: TCP pose X_BG with its yaw (closing-axis direction) and tilt."""

    X_BG: np.ndarray
    yaw_rad: float
    tilt_rad: float
    azimuth_rad: float


@dataclass(frozen=True)
class GraspIkResult:
    """Best feasible grasp of the family, or why none is feasible."""

    success: bool
    reason: str
    q_rad: np.ndarray | None
    X_BG: np.ndarray | None
    yaw_rad: float
    tilt_rad: float
    azimuth_rad: float
    score: float
    margin: float  # smallest joint-limit distance as a fraction of that joint's range, 0..0.5
    manipulability: float
    n_candidates: int
    n_in_reach: int
    n_feasible: int
    time_ms: float

    def to_json_dict(self) -> dict[str, object]:
        return {
            "success": self.success,
            "reason": self.reason,
            "q_rad": None if self.q_rad is None else self.q_rad.tolist(),
            "X_BG": None if self.X_BG is None else self.X_BG.tolist(),
            "yaw_rad": self.yaw_rad,
            "tilt_rad": self.tilt_rad,
            "azimuth_rad": self.azimuth_rad,
            "score": self.score,
            "margin": self.margin,
            "manipulability": self.manipulability,
            "n_candidates": self.n_candidates,
            "n_in_reach": self.n_in_reach,
            "n_feasible": self.n_feasible,
            "time_ms": self.time_ms,
        }


def grasp_yaws(yaw_rad: float, symmetry: Symmetry, cfg: GraspFamilyConfig) -> np.ndarray:
    """Closing-axis yaws equivalent for the object: a parallel gripper grasps at yaw and yaw + pi;
    a box also across its other side (yaw + pi/2, yaw + 3pi/2); a cylinder at any yaw (sampled)."""
    if symmetry == "parallel":
        steps = np.array([0.0, math.pi])
    elif symmetry == "box":
        steps = np.arange(4) * (math.pi / 2)
    elif symmetry == "cylinder":
        steps = np.arange(2 * cfg.cylinder_yaw_samples) * (math.pi / cfg.cylinder_yaw_samples)
    else:
        raise ValueError(f"unknown symmetry {symmetry!r}; expected 'parallel', 'box' or 'cylinder'")
    return np.mod(yaw_rad + steps, 2 * math.pi)


def grasp_pose(p_BG: np.ndarray, yaw_rad: float, tilt_rad: float, azimuth_rad: float) -> np.ndarray:
    """TCP pose X_BG of one grasp: approach z_G tilted by tilt from -z_B towards azimuth, fingers
    closing along the horizontal direction at yaw, made orthogonal to the approach."""
    st, ct = math.sin(tilt_rad), math.cos(tilt_rad)
    z_G = np.array([st * math.cos(azimuth_rad), st * math.sin(azimuth_rad), -ct])
    c0 = np.array([-math.sin(yaw_rad), math.cos(yaw_rad), 0.0])  # R_z(yaw) e_y
    y_G = c0 - (c0 @ z_G) * z_G
    y_G /= math.sqrt(float(y_G @ y_G))
    x_G = cross3(y_G, z_G)
    return make_X(np.column_stack([x_G, y_G, z_G]), p_BG)


def grasp_candidates(
    p_BG: np.ndarray, yaw_rad: float, symmetry: Symmetry, cfg: GraspFamilyConfig
) -> list[GraspCandidate]:
    """All members of the family for a grasp point p_BG (3,) m in B, ordered by tilt."""
    out = []
    tilts = [cfg.max_tilt_rad * k / cfg.tilt_levels for k in range(1, cfg.tilt_levels + 1)] if cfg.tilt_levels else []
    for yaw in grasp_yaws(yaw_rad, symmetry, cfg):
        out.append(GraspCandidate(grasp_pose(p_BG, yaw, 0.0, 0.0), float(yaw), 0.0, 0.0))
    for tilt in tilts:
        for yaw in grasp_yaws(yaw_rad, symmetry, cfg):
            for k in range(cfg.azimuth_samples):
                az = 2 * math.pi * k / cfg.azimuth_samples
                out.append(GraspCandidate(grasp_pose(p_BG, yaw, tilt, az), float(yaw), tilt, az))
    return out


def joint_margin(arm: ArmModel, q_rad: np.ndarray) -> float:
    """Smallest distance to a joint limit as a fraction of that joint's range (0 .. 0.5)."""
    rng_ = arm.upper_rad - arm.lower_rad
    return float(np.min(np.minimum(q_rad - arm.lower_rad, arm.upper_rad - q_rad) / rng_))


def manipulability(arm: ArmModel, q_rad: np.ndarray) -> float:
    """Yoshikawa's measure sqrt(det(J J^T)) of the TCP's local frame Jacobian."""
    J = arm.frame_jacobian(q_rad)
    return float(math.sqrt(max(np.linalg.det(J @ J.T), 0.0)))


@dataclass(frozen=True)
class _Feasible:
    """A candidate with its IK solution, joint margin (0..0.5) and manipulability."""

    candidate: GraspCandidate
    q_rad: np.ndarray
    margin: float
    manipulability: float


def _feasible_grasps(arm: ArmModel, in_reach: list[GraspCandidate], q_seed_rad: np.ndarray | None,
                     cfg: GraspFamilyConfig, first_only: bool = False) -> list[_Feasible]:  # fmt: skip
    """The candidates IK solves within the limits, each warm-started from the last solution (with
    ``first_only``, the first of them: the same one, as a candidate's solve depends only on those before it)."""
    feasible = []
    seed = q_seed_rad
    rng = np.random.default_rng(cfg.ik.seed)
    for c in in_reach:
        res = solve_ik(arm, c.X_BG, seed, cfg.ik, rng)
        if res.success:
            feasible.append(_Feasible(c, res.q_rad, joint_margin(arm, res.q_rad), manipulability(arm, res.q_rad)))
            if first_only:
                break
            seed = res.q_rad
    return feasible


def grasp_feasible(arm: ArmModel, p_BG: np.ndarray, yaw_rad: float, symmetry: Symmetry = "parallel",
                   config: GraspFamilyConfig | None = None) -> bool:  # fmt: skip
    """Whether :func:`solve_grasp_ik` finds a feasible grasp at p_BG (3,) m in B, yaw_rad about z_B:
    the same candidates and IK streams, stopped at the first solution (scene placement asks this of
    every candidate position: measured ~6x fewer IK solves)."""
    cfg = config or GraspFamilyConfig()
    p = np.asarray(p_BG, dtype=float)
    cands = grasp_candidates(p, yaw_rad, symmetry, cfg)
    in_reach = [c for c in cands if reach_check(arm, c.X_BG, "pose") is None]
    return bool(_feasible_grasps(arm, in_reach, None, cfg, first_only=True))


def _no_grasp(arm: ArmModel, n_candidates: int, n_in_reach: int, elapsed_ms: float) -> GraspIkResult:
    """The refusal: every wrist centre outside the reachable shell, or no IK within the limits."""
    if n_in_reach == 0:
        reason = (
            f"no grasp: for all {n_candidates} candidates the wrist centre is outside the reachable shell "
            f"[{arm.spec.inner_radius_m:.4f}, {arm.spec.reach_m:.4f}] m"
        )
    else:
        reason = (
            f"no grasp: {n_in_reach} of {n_candidates} candidates are within reach but IK found no "
            "solution inside the joint limits"
        )
    nan = math.nan
    return GraspIkResult(False, reason, None, None, nan, nan, nan, nan, nan, nan, n_candidates, n_in_reach, 0,
                         elapsed_ms)  # fmt: skip


def solve_grasp_ik(
    arm: ArmModel,
    p_BG: np.ndarray,
    yaw_rad: float,
    symmetry: Symmetry = "parallel",
    config: GraspFamilyConfig | None = None,
    q_seed_rad: np.ndarray | None = None,
    ranked_out: list[GraspIkResult] | None = None,
) -> GraspIkResult:
    """Best feasible grasp of the family at TCP point p_BG (3,) m in B, object yaw yaw_rad about z_B
    (every feasible one, best first, appended to ranked_out when given).

    Each candidate's wrist centre is checked against the reachable shell, then solved by
    :func:`solve_ik` warm-started from the last solution. Returns the candidate maximising
    w_m * margin/0.5 + w_j * manip/manip_max - w_t * tilt/max_tilt, or the reason none is feasible.
    """
    cfg = config or GraspFamilyConfig()
    p = np.asarray(p_BG, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"grasp point must be a finite (3,) position in metres, got {p!r}")
    if not math.isfinite(yaw_rad):
        raise ValueError("grasp yaw must be finite")
    t0 = time.perf_counter()
    cands = grasp_candidates(p, yaw_rad, symmetry, cfg)
    in_reach = [c for c in cands if reach_check(arm, c.X_BG, "pose") is None]
    feasible = _feasible_grasps(arm, in_reach, q_seed_rad, cfg)
    elapsed = (time.perf_counter() - t0) * 1e3
    if not feasible:
        return _no_grasp(arm, len(cands), len(in_reach), elapsed)
    manip_max = max(f.manipulability for f in feasible) or 1.0
    tilt_norm = cfg.max_tilt_rad or 1.0

    def score(f: _Feasible) -> float:
        return (
            cfg.weight_margin * f.margin / 0.5
            + cfg.weight_manipulability * f.manipulability / manip_max
            - cfg.weight_tilt * f.candidate.tilt_rad / tilt_norm
        )

    def result(f: _Feasible) -> GraspIkResult:
        c = f.candidate
        return GraspIkResult(True, "feasible", f.q_rad, c.X_BG, c.yaw_rad, c.tilt_rad, c.azimuth_rad, score(f),
                             f.margin, f.manipulability, len(cands), len(in_reach), len(feasible), elapsed)  # fmt: skip

    ranked = sorted(feasible, key=score, reverse=True)
    if ranked_out is not None:
        ranked_out.extend(result(f) for f in ranked)
    return result(ranked[0])
